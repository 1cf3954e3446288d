"""The collision barrier (formation_core.safety): its unit properties, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from formation_core.plants import DoubleIntegrator, Unicycle
from formation_core.safety import (Motion, SafetyBarrier, barrier_filter, motion_step, nominal_motion, plant_resteer,
                                   reaction_range)

D, GAMMA, DT = 0.3, 5.0, 0.05


def velocity_filter(barrier, x, u, sensed, valid, max_speed):
    """The filter on velocity commands ``u (m, n)`` with speed limits ``max_speed (m,)``."""
    return barrier_filter(barrier, x, Motion(np.asarray(u, dtype=float), np.asarray(max_speed, dtype=float)),
                          sensed, valid)


def constraints_hold(x, u, sensed, valid, gamma=GAMMA, radius=D) -> np.ndarray:
    """``2 d . u_i >= -gamma h / 2`` for every valid neighbour, per robot (to 1e-9 of the scale)."""
    d = x[:, None, :] - sensed
    h = np.sum(d * d, axis=-1) - radius**2
    lhs = 2.0 * np.einsum('mjn,mn->mj', d, u)
    return np.all((lhs >= -0.5 * gamma * h - 1e-9) | ~valid, axis=1)


def test_no_change_when_no_constraint_is_active():
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[0.0, 0.0], [2.0, 0.0]])
    u = np.array([[0.1, 0.3], [-0.2, 0.1]])                 # slow, and far apart
    step = velocity_filter(barrier, x, u, x[::-1][:, None, :], np.ones((2, 1), bool), np.full(2, 1.0))
    assert np.array_equal(step.commands, u)
    assert not step.changed.any() and not step.infeasible.any()
    assert np.allclose(step.closest, 2.0)


def test_head_on_pair_is_held_to_the_barrier_and_closes_no_further_than_d():
    """Two robots driven at each other at full speed: every tick keeps the constraint, the
    distance never drops below D, and the symmetric deadlock is broken by the keep-right rule."""
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[-1.0, 0.0], [1.0, 0.0]])
    goal = x[::-1].copy()
    closest, deadlocks = np.inf, 0
    for _ in range(400):
        u0 = goal - x
        u0 *= np.minimum(1.0, 1.0 / np.linalg.norm(u0, axis=1))[:, None]
        step = velocity_filter(barrier, x, u0, x[::-1][:, None, :], np.ones((2, 1), bool), np.full(2, 1.0))
        assert constraints_hold(x, step.commands, x[::-1][:, None, :], np.ones((2, 1), bool)).all()
        assert not step.infeasible.any()
        deadlocks += int(step.deadlocked.any())
        x = x + DT * step.commands
        closest = min(closest, float(np.linalg.norm(x[0] - x[1])))
    assert closest >= D * (1 - 1e-6), closest
    assert deadlocks > 0                                    # the line is symmetric: it had to be broken
    assert np.linalg.norm(x - goal, axis=1).max() < 0.05    # and the robots swapped sides


@pytest.mark.parametrize('n', [2, 3])
def test_the_filter_is_the_closest_feasible_command_and_every_constraint_holds(n):
    """Random dense neighbourhoods in 2-D and 3-D: the result keeps every constraint and no
    feasible command sampled around it is closer to the nominal one (the projection), when the
    speed limit does not bind and the deadlock rule does not act."""
    rng = np.random.default_rng(7)
    barrier = SafetyBarrier(D, GAMMA)
    checked = 0
    for _ in range(200):
        j = rng.integers(1, 9)
        x = np.zeros((1, n))
        sensed = rng.uniform(-1.2, 1.2, size=(1, j, n))
        sensed = sensed[:, np.linalg.norm(sensed[0], axis=1) > D * 1.01]
        if sensed.shape[1] == 0:
            continue
        valid = np.ones(sensed.shape[:2], bool)
        u0 = rng.normal(size=(1, n))
        step = velocity_filter(barrier, x, u0, sensed, valid, np.array([np.inf]))
        assert constraints_hold(x, step.commands, sensed, valid).all()
        if step.deadlocked.any():
            continue
        # Any feasible point sampled near the answer is no closer to u0.
        best = float(np.sum((step.commands - u0)**2))
        samples = step.commands + rng.normal(scale=0.05, size=(400, n))
        ok = np.array([constraints_hold(x, s[None], sensed, valid)[0] for s in samples])
        assert np.all(np.sum((samples[ok] - u0)**2, axis=1) >= best - 1e-9)
        checked += 1
    assert checked > 100


def test_the_speed_limit_holds_and_keeps_the_constraints():
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[0.0, 0.0]])
    sensed = np.array([[[0.5, 0.0], [0.0, 0.5]]])
    valid = np.ones((1, 2), bool)
    step = velocity_filter(barrier, x, np.array([[3.0, 3.0]]), sensed, valid, np.array([0.8]))
    assert np.linalg.norm(step.commands) <= 0.8 + 1e-12
    assert constraints_hold(x, step.commands, sensed, valid).all()


def test_a_pair_inside_the_radius_with_opposite_pushes_stops_and_is_counted():
    """Neighbours on both sides closer than D: no command keeps both constraints within the speed
    limit; the robot stops (a finite zero command), counted as infeasible."""
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[0.0, 0.0]])
    sensed = np.array([[[0.1, 0.0], [-0.1, 0.0]]])
    step = velocity_filter(barrier, x, np.array([[0.5, 0.0]]), sensed, np.ones((1, 2), bool), np.array([1.0]))
    assert step.infeasible.tolist() == [True]
    assert np.array_equal(step.commands, np.zeros((1, 2))) and np.isfinite(step.commands).all()


def test_rows_are_independent_so_one_robot_alone_equals_its_batch_row():
    rng = np.random.default_rng(3)
    barrier = SafetyBarrier(D, GAMMA)
    m, j, n = 12, 5, 3
    x = rng.uniform(-1, 1, size=(m, n))
    sensed = x[:, None, :] + rng.uniform(-0.8, 0.8, size=(m, j, n))
    valid = rng.random((m, j)) < 0.8
    u0 = rng.normal(size=(m, n))
    vmax = np.full(m, 1.0)
    batch = velocity_filter(barrier, x, u0, sensed, valid, vmax)
    for i in range(m):
        one = velocity_filter(barrier, x[i:i + 1], u0[i:i + 1], sensed[i:i + 1], valid[i:i + 1], vmax[i:i + 1])
        assert np.allclose(one.commands, batch.commands[i:i + 1], rtol=0, atol=1e-12)
        assert one.changed[0] == batch.changed[i] and one.deadlocked[0] == batch.deadlocked[i]


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match='radius must be a finite number > 0'):
        SafetyBarrier(0.0, 1.0)
    with pytest.raises(ValueError, match='gain must be a finite number > 0'):
        SafetyBarrier(0.2, float('nan'))


def test_reaction_range_is_d_plus_what_a_pair_closes_in_one_period():
    assert reaction_range(0.3, 1.0, 0.05) == pytest.approx(0.4)


def test_deadlock_rule_only_acts_on_a_robot_held_nearly_still():
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[0.0, 0.0]])
    sensed = np.array([[[0.0, 1.0]]])                       # a neighbour to the side: no hold
    step = velocity_filter(barrier, x, np.array([[1.0, 0.0]]), sensed, np.ones((1, 1), bool), np.array([1.0]))
    assert not step.deadlocked.any()
    held = velocity_filter(barrier, x, np.array([[0.0, 1.0]]), np.array([[[0.0, D * 1.001]]]),
                          np.ones((1, 1), bool), np.array([1.0]))
    assert held.deadlocked.tolist() == [True]
    assert held.commands[0, 0] > 0.0                        # it turned right (clockwise from +y)
    assert constraints_hold(x, held.commands, np.array([[[0.0, D * 1.001]]]), np.ones((1, 1), bool)).all()


# --- the barrier in scenarios, the batch simulator and the robot's parameters -------------------

CONFIG = __import__('pathlib').Path(__file__).resolve().parents[2] / 'config'


@pytest.mark.parametrize('name', ['hexagon_swap', 'dense_spread', 'swarm_30'])
def test_the_shipped_crossings_come_within_the_radius_only_without_the_barrier(name):
    """Each shipped crossing: without ``safety`` robots pass closer than D; with it the closest
    distance is >= D at every tick, no tick is infeasible, and the team still forms."""
    import dataclasses

    from formation_core.scenario import load_scenario
    from formation_core.simulate import simulate

    scenario = load_scenario(CONFIG / f'{name}.yaml')
    radius = scenario.safety.radius
    safe = simulate(scenario)
    bare = simulate(dataclasses.replace(scenario, safety=None))
    assert bare.min_distance < radius and bare.barrier_held is None
    assert safe.pair_distance_min.min() >= radius * (1 - 1e-6)
    assert safe.barrier_held.any() and not safe.barrier_infeasible.any()
    f = safe.formation_value_true
    assert f[-1] <= 1e-3 * f[0]


@pytest.mark.parametrize('section, message', [
    ({'radius': 0.0, 'gain': 1.0}, 'safety.radius: must be a finite number > 0, got 0.0'),
    ({'radius': 0.3, 'gain': 40.0}, 'safety.gain: must be <= rates.control_hz = 20 1/s'),
    ({'radius': 0.3}, 'safety.gain: required field missing'),
    ({'radius': 0.3, 'gain': 1.0, 'margin': 1}, 'safety.margin: unknown key'),
])
def test_bad_safety_sections_are_named_with_their_field(section, message):
    import yaml

    from formation_core.scenario import ScenarioError, scenario_from_dict

    data = yaml.safe_load((CONFIG / 'hexagon_swap.yaml').read_text())
    data['safety'] = section
    with pytest.raises(ScenarioError, match=message.replace('.', r'\.').replace('(', r'\(')):
        scenario_from_dict(data, 'swap.yaml')


def test_an_acceleration_limited_plant_needs_a_gain_it_can_brake_to():
    import yaml

    from formation_core.scenario import ScenarioError, scenario_from_dict

    data = yaml.safe_load((CONFIG / 'hexagon_swap.yaml').read_text())
    data['robots'][2]['robot_model'] = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0}
    with pytest.raises(ScenarioError, match=r'safety\.gain: must be <= max_accel / max_speed = 2 1/s for robot 2 '
                                            r'\(double_integrator'):
        scenario_from_dict(data, 'swap.yaml')
    data['safety']['gain'] = 2.0
    assert scenario_from_dict(data, 'swap.yaml').safety.gain == 2.0


# --- every plant: the filter on the motion of its position -------------------------------------

PLANTS = {
    'double_integrator': (DoubleIntegrator(gain=4.0, damping=4.0, max_speed=1.0, max_accel=2.0),
                          lambda p: np.concatenate([p, np.zeros_like(p)], axis=-1)),
    'unicycle': (Unicycle(look_ahead=0.2, gain=2.0, max_speed=1.0, max_accel=2.0, max_turn_rate=3.0),
                 lambda p: np.concatenate([p, [[0.0, 0.0], [np.pi, 0.0]]], axis=-1)),
}


def plant_step(barrier, plant, state, reference, sensed, valid):
    """One barrier step of ``plant``'s robots: (the new state, the BarrierStep)."""
    velocity = np.zeros_like(reference)
    motion = nominal_motion(plant, state, reference, velocity, DT)
    step = barrier_filter(barrier, plant.position(state), motion, sensed, valid, plant_resteer(plant, state, DT))
    return motion_step(plant, state, step, DT), step


@pytest.mark.parametrize('kind', sorted(PLANTS))
def test_with_no_constraint_active_the_barrier_step_is_the_plants_own_step(kind):
    plant, initial = PLANTS[kind]
    state = initial(np.array([[-2.0, 0.0], [2.0, 0.0]]))
    goal = np.array([[-1.0, 0.5], [1.5, -0.5]])
    for _ in range(20):
        x = plant.position(state)
        new, step = plant_step(SafetyBarrier(D, 2.0), plant, state, goal, x[::-1][:, None, :], np.ones((2, 1), bool))
        assert not step.changed.any()
        assert np.array_equal(new, plant.step(state, goal, np.zeros_like(goal), DT))
        state = new


@pytest.mark.parametrize('kind', sorted(PLANTS))
def test_a_head_on_pair_of_each_plant_never_closes_below_d_and_swaps(kind):
    """Two robots of the plant driven at each other: the distance stays >= D at every tick, no
    tick is infeasible (the gain obeys max_accel / max_speed and they start beyond the braking
    range), and the pair passes (the deadlock rule) and reaches the other's start."""
    plant, initial = PLANTS[kind]
    barrier = SafetyBarrier(D, 2.0)
    start = np.array([[-1.5, 0.0], [1.5, 0.0]])
    state, goal = initial(start), start[::-1].copy()
    closest, deadlocks = np.inf, 0
    for _ in range(600):
        x = plant.position(state)
        state, step = plant_step(barrier, plant, state, goal, x[::-1][:, None, :], np.ones((2, 1), bool))
        assert not step.infeasible.any() and np.isfinite(state).all()
        deadlocks += int(step.deadlocked.any())
        x = plant.position(state)
        closest = min(closest, float(np.linalg.norm(x[0] - x[1])))
    assert closest >= D * (1 - 1e-6), closest
    assert deadlocks > 0
    offset = 0.2 + 0.01 if kind == 'unicycle' else 0.01      # a unicycle's body settles L behind its point
    assert np.linalg.norm(plant.position(state) - goal, axis=1).max() < offset


def test_a_double_integrator_in_3d_keeps_its_constraint_on_the_velocity_it_moves_with():
    plant = DoubleIntegrator(gain=4.0, damping=4.0, max_speed=1.0, max_accel=2.0)
    barrier = SafetyBarrier(D, 2.0)
    start = np.array([[-1.2, 0.1, -0.9], [1.2, -0.1, 0.9]])
    state, goal = np.concatenate([start, np.zeros_like(start)], axis=-1), start[::-1].copy()
    closest = np.inf
    for _ in range(400):
        x = plant.position(state)
        state, step = plant_step(barrier, plant, state, goal, x[::-1][:, None, :], np.ones((2, 1), bool))
        assert constraints_hold(x, state[:, 3:], x[::-1][:, None, :], np.ones((2, 1), bool), gamma=2.0).all()
        x = plant.position(state)
        closest = min(closest, float(np.linalg.norm(x[0] - x[1])))
    assert closest >= D * (1 - 1e-6)
    assert np.linalg.norm(plant.position(state) - goal, axis=1).max() < 0.01


def test_a_double_integrator_too_fast_to_brake_brakes_as_hard_as_it_can_and_is_counted():
    """At full speed just outside D, no reachable velocity keeps the constraint: the robot takes
    the reachable velocity closest to zero (max_accel dt less speed), finite, counted infeasible."""
    plant = DoubleIntegrator(gain=4.0, damping=4.0, max_speed=1.0, max_accel=2.0)
    state = np.array([[0.0, 0.0, 1.0, 0.0]])                  # at 1 m/s towards a neighbour D + 1 cm ahead
    sensed = np.array([[[D + 0.01, 0.0]]])
    _, step = plant_step(SafetyBarrier(D, 2.0), plant, state, np.array([[5.0, 0.0]]), sensed, np.ones((1, 1), bool))
    assert step.infeasible.tolist() == [True]
    assert np.allclose(step.commands, [[1.0 - 2.0 * DT, 0.0]], rtol=0, atol=1e-12)


def test_reaction_range_adds_both_robots_braking_distance_with_an_acceleration_limit():
    assert reaction_range(0.3, 1.0, 0.05, max_accel=2.0) == pytest.approx(0.3 + 2 * (0.05 + 0.25))


@pytest.mark.parametrize('kind', ['double_integrator', 'unicycle', 'mixed'])
@pytest.mark.parametrize('name', ['hexagon_swap', 'dense_spread'])
def test_the_shipped_crossings_hold_d_on_every_plant(name, kind):
    """The crossings with double integrators, unicycles, or a team of all three velocity plants:
    >= D at every tick, and the team forms (a unicycle's body tracks L behind its point, so its
    F of true positions ends near, not at, 0)."""
    import dataclasses

    import yaml

    from formation_core.scenario import scenario_from_dict
    from formation_core.simulate import simulate

    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    kinds = ['double_integrator', 'unicycle', 'single_integrator']
    for k, robot in enumerate(data['robots']):
        model = kind if kind != 'mixed' else kinds[k % 3]
        robot['robot_model'] = {'type': model, 'tracking_gain': 5.0 if model == 'single_integrator' else 2.0,
                                'max_speed': 0.5}
    data['safety']['gain'] = 4.0
    scenario = scenario_from_dict(data, name)
    safe = simulate(scenario)
    assert simulate(dataclasses.replace(scenario, safety=None)).min_distance < scenario.safety.radius
    assert safe.pair_distance_min.min() >= scenario.safety.radius * (1 - 1e-6)
    assert safe.barrier_held.any()
    f = safe.formation_value_true
    assert f[-1] <= 1e-3 * f[0]


def test_a_robot_gets_the_scenarios_barrier_and_checks_it_with_the_same_rules():
    from formation_core.scenario import load_scenario
    from formation_ros.config import ConfigError
    from robot_agent.config import RobotAgentConfig, robot_parameters

    scenario = load_scenario(CONFIG / 'hexagon_swap.yaml')
    params = robot_parameters(scenario, 3)
    assert (params['safety_radius_m'], params['safety_gain_per_s']) == (0.3, 5.0)
    base = dict(robot_id=1, initial_position=np.zeros(2), control_rate_hz=20.0, path_rate_c=0.5, alpha=1.0,
                partner_ids=[2], partner_weights=[1.0], partner_distances=[1.0], leader_weight=0.0,
                leader_distance=0.0, plant_model='single_integrator', tracking_gain=2.0, max_speed=1.0,
                stale_timeout=1.0)
    assert RobotAgentConfig(**base).barrier is None
    assert RobotAgentConfig(**base, safety_radius=0.3, safety_gain=5.0).barrier == SafetyBarrier(0.3, 5.0)
    with pytest.raises(ConfigError, match='safety_gain_per_s must be <= rates.control_hz = 20'):
        RobotAgentConfig(**base, safety_radius=0.3, safety_gain=25.0)
    with pytest.raises(ConfigError, match='safety_gain_per_s must be <= max_accel / max_speed = 2 1/s'):
        RobotAgentConfig(**{**base, 'plant_model': 'unicycle'}, safety_radius=0.3, safety_gain=5.0)
    assert RobotAgentConfig(**{**base, 'plant_model': 'unicycle'}, safety_radius=0.3, safety_gain=2.0).barrier


def test_formation_check_says_which_robot_cannot_stop_in_its_range(tmp_path, capsys):
    """`formation check` prints each robot's range against D plus both robots' stopping distance:
    a double integrator with a short range and a low acceleration limit is flagged, by its margin."""
    import argparse

    import yaml

    from formation_coordinator.cli.check import run_check

    data = yaml.safe_load((CONFIG / 'hexagon_swap.yaml').read_text())
    data['robots'][2]['robot_model'] = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0,
                                        'max_accel': 0.5}
    data['robots'][2]['sensing_range'] = 2.0
    data['safety']['gain'] = 0.5
    path = tmp_path / 'swap.yaml'
    path.write_text(yaml.safe_dump(data))
    assert run_check(argparse.Namespace(scenario=str(path), tracking_bound=0.0)) == 0
    out = capsys.readouterr().out
    need = reaction_range(0.3, 1.0, 0.05, max_accel=0.5)                    # 0.3 + 2 (0.05 + 1.0) = 2.4 m
    assert f'    2       2.0000  {need:10.4f}  {2.0 - need:+10.4f}' in out
    assert f'    1       2.6000  {reaction_range(0.3, 1.0, 0.05):10.4f}' in out     # a single integrator: D + 2 v dt
    assert 'some robot cannot react in time' in out
