"""The collision barrier (formation_core.safety): its unit properties, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from formation_core.safety import SafetyBarrier, barrier_filter, reaction_range

D, GAMMA, DT = 0.3, 5.0, 0.05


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
    step = barrier_filter(barrier, x, u, x[::-1][:, None, :], np.ones((2, 1), bool), np.full(2, 1.0))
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
        step = barrier_filter(barrier, x, u0, x[::-1][:, None, :], np.ones((2, 1), bool), np.full(2, 1.0))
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
        step = barrier_filter(barrier, x, u0, sensed, valid, np.array([np.inf]))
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
    step = barrier_filter(barrier, x, np.array([[3.0, 3.0]]), sensed, valid, np.array([0.8]))
    assert np.linalg.norm(step.commands) <= 0.8 + 1e-12
    assert constraints_hold(x, step.commands, sensed, valid).all()


def test_a_pair_inside_the_radius_with_opposite_pushes_stops_and_is_counted():
    """Neighbours on both sides closer than D: no command keeps both constraints within the speed
    limit; the robot stops (a finite zero command), counted as infeasible."""
    barrier = SafetyBarrier(D, GAMMA)
    x = np.array([[0.0, 0.0]])
    sensed = np.array([[[0.1, 0.0], [-0.1, 0.0]]])
    step = barrier_filter(barrier, x, np.array([[0.5, 0.0]]), sensed, np.ones((1, 2), bool), np.array([1.0]))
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
    batch = barrier_filter(barrier, x, u0, sensed, valid, vmax)
    for i in range(m):
        one = barrier_filter(barrier, x[i:i + 1], u0[i:i + 1], sensed[i:i + 1], valid[i:i + 1], vmax[i:i + 1])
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
    step = barrier_filter(barrier, x, np.array([[1.0, 0.0]]), sensed, np.ones((1, 1), bool), np.array([1.0]))
    assert not step.deadlocked.any()
    held = barrier_filter(barrier, x, np.array([[0.0, 1.0]]), np.array([[[0.0, D * 1.001]]]),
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


def test_the_barrier_needs_a_velocity_commanded_plant():
    import yaml

    from formation_core.scenario import ScenarioError, scenario_from_dict

    data = yaml.safe_load((CONFIG / 'hexagon_swap.yaml').read_text())
    data['robots'][2]['robot_model'] = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0}
    with pytest.raises(ScenarioError, match='safety: filters a velocity command: .* robot 2 is double_integrator'):
        scenario_from_dict(data, 'swap.yaml')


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
    with pytest.raises(ConfigError, match='safety_radius_m filters a velocity command.*plant_model unicycle'):
        RobotAgentConfig(**{**base, 'plant_model': 'unicycle'}, safety_radius=0.3, safety_gain=5.0)
