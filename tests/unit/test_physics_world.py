"""The MuJoCo world of the robots' bodies, without ROS: a diff-drive and a holonomic body driven by
Twist commands move as such bases do (speed limits, odometry frames), contacts and saturated
motors are reported, two worlds under the same commands agree bit for bit, bad world parameters
are refused by name, and the shipped physics scenarios converge in the batch simulator."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
import yaml

from formation_core.external_base import odom_to_world
from formation_core.scenario import ScenarioError, load_scenario, scenario_from_dict
from formation_core.simulate import simulate
from formation_core.world import Wheels, WorldSpec, world_summary
from physics_world.plant import WorldPlant
from physics_world.world import Body, World

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config'
STEPS = 25                                # 0.002 s each: one 20 Hz control period


def _drive(world: World, robot_id: int, twist, periods: int):
    world.command(robot_id, *twist)
    reports = [world.advance() for _ in range(periods)]
    return reports


def test_a_diff_drive_body_driven_straight_moves_forward_at_the_commanded_speed():
    world = World(WorldSpec(), [Body(0, 'diff_drive', (1.0, 2.0), math.pi / 2)], STEPS)
    _drive(world, 0, (0.3, 0.0, 0.0), 40)                     # 2 s
    position, heading = world.pose(0)
    assert position[0] == pytest.approx(1.0, abs=1e-3)         # facing +y: it moved along y only
    assert 0.55 < position[1] - 2.0 < 0.6                      # 0.3 m/s for 2 s, less the servo's start
    assert heading == pytest.approx(math.pi / 2, abs=1e-3)
    linear, omega = world.velocity(0)
    # A proportional velocity servo under the floor's rolling friction keeps a small steady error.
    assert linear[0] == pytest.approx(0.3, rel=0.01) and abs(linear[1]) < 1e-3 and abs(omega) < 1e-3
    # REP-105: the odom frame is the start pose, so the robot went forward along odom x.
    p_odom, q_odom, v_body, _ = world.odometry(0)
    assert p_odom[0] == pytest.approx(position[1] - 2.0, abs=1e-9) and abs(p_odom[1]) < 1e-3
    world_xy, world_heading = odom_to_world(p_odom, q_odom, [1.0, 2.0, 0.0], math.pi / 2, True)
    np.testing.assert_allclose(world_xy[:2], position, atol=1e-12)
    assert world_heading == pytest.approx(heading, abs=1e-12)
    assert v_body[0] == pytest.approx(0.3, rel=0.01)


def test_a_diff_drive_body_turns_at_the_commanded_rate_and_its_wheels_limit_its_speed():
    world = World(WorldSpec(), [Body(0, 'diff_drive', (0.0, 0.0), 0.0)], STEPS)
    _drive(world, 0, (0.0, 0.0, 1.0), 20)
    linear, omega = world.velocity(0)
    # Turning in place, the wheels scrub sideways on the floor: the servos fall a few per cent short.
    assert omega == pytest.approx(1.0, rel=0.08) and np.linalg.norm(linear) < 0.01
    reports = _drive(world, 0, (5.0, 0.0, 0.0), 40)           # beyond what the wheels can: r * max_speed
    wheels = Wheels()
    linear, _ = world.velocity(0)
    assert linear[0] <= wheels.radius * wheels.max_speed + 1e-6
    assert linear[0] > 0.9 * wheels.radius * wheels.max_speed
    assert 0 in reports[0].saturated                            # the motors at their torque limit to get there
    assert not reports[-1].saturated                            # cruising at the speed limit


def test_a_holonomic_body_moves_sideways_in_its_own_frame():
    world = World(WorldSpec(base='holonomic'), [Body(3, 'holonomic', (0.0, 0.0), math.pi / 2)], STEPS)
    _drive(world, 3, (0.0, 0.2, 0.0), 40)                       # body y = world -x when facing +y
    position, heading = world.pose(3)
    assert position[0] == pytest.approx(-0.4, abs=0.02) and abs(position[1]) < 1e-3
    assert heading == pytest.approx(math.pi / 2, abs=1e-6)
    linear, _ = world.velocity(3)
    assert linear[1] == pytest.approx(0.2, abs=1e-3) and abs(linear[0]) < 1e-3


def test_bodies_driven_into_each_other_touch_and_the_report_names_the_pair():
    world = World(WorldSpec(), [Body(0, 'diff_drive', (0.0, 0.0), 0.0), Body(7, 'diff_drive', (0.6, 0.0), math.pi),
                                Body(2, 'diff_drive', (0.0, 3.0), 0.0)], STEPS)
    world.command(0, 0.3, 0.0, 0.0)
    world.command(7, 0.3, 0.0, 0.0)
    reports = [world.advance() for _ in range(40)]
    touching = [r.contacts for r in reports]
    assert not touching[0] and {(0, 7)} in touching and all(c <= {(0, 7)} for c in touching)
    summary = world_summary(touching, [r.saturated for r in reports], [0, 7, 2], 0.05)
    assert summary['contact_periods'] == sum(1 for c in touching if c) > 0
    assert summary['contact_pairs'] == {'0-7': summary['contacts']}
    (a, _), (b, _) = world.pose(0), world.pose(7)
    assert np.linalg.norm(b - a) == pytest.approx(2 * WorldSpec().chassis.half_length, abs=0.01)   # chassis to chassis


def test_two_worlds_under_the_same_commands_agree_bit_for_bit():
    bodies = [Body(0, 'diff_drive', (0.0, 0.0), 0.3), Body(1, 'holonomic', (1.0, 0.0), 0.0)]
    spec = WorldSpec(bases={1: 'holonomic'})
    worlds = [World(spec, bodies, STEPS) for _ in range(2)]
    rng = np.random.default_rng(3)
    for _ in range(30):
        twists = rng.uniform(-0.5, 0.5, size=(2, 3))
        for w in worlds:
            w.command(0, *twists[0])
            w.command(1, *twists[1])
            w.advance()
    for robot_id in (0, 1):
        a, b = (w.odometry(robot_id) for w in worlds)
        for x, y in zip(a, b):
            assert np.array_equal(np.asarray(x), np.asarray(y))


def _scenario(**world) -> dict:
    data = yaml.safe_load((CONFIG / 'hexagon_mujoco.yaml').read_text())
    data['world'] = {**data['world'], **world}
    return data


@pytest.mark.parametrize('change, field', [
    (dict(engine='bullet'), 'world.engine'),
    (dict(timestep=0.003), 'world.timestep'),                 # 0.05 s is not a whole number of 3 ms steps
    (dict(timestep=0.5), 'world.timestep'),
    (dict(base='tracked'), 'world.base'),
    (dict(base='holonomic'), 'world.base'),                   # unicycle models steer diff-drive bodies
    (dict(bases={9: 'holonomic'}), 'world.bases.9'),
    (dict(bases={2: 'holonomic'}), 'world.bases.2'),          # robot 2's model is a unicycle
    (dict(wheels={'max_torque': -1.0}), 'world.wheels.max_torque'),
    (dict(wheels={'radius': 0.02}), 'world.wheels.radius'),   # below the chassis' half height
    (dict(wheels={'separation': 0.01}), 'world.wheels.separation'),
    (dict(chassis={'mass': float('nan')}), 'world.chassis.mass'),
    (dict(chassis={'weight': 2.0}), 'world.chassis.weight'),
    (dict(floor_friction=0.0), 'world.floor_friction'),
    (dict(gravity=9.8), 'world.gravity'),
])
def test_bad_world_parameters_are_refused_naming_the_field(change, field):
    with pytest.raises(ScenarioError, match=field.replace('.', r'\.')):
        scenario_from_dict(_scenario(**change), 'hexagon_mujoco.yaml')


def test_with_the_barrier_crossing_bodies_never_touch_and_without_it_they_collide():
    """hexagon_swap_mujoco: robots 0 and 3 cross the centre head-on as diff-drive bodies. Each
    robot's command to its body through the barrier keeps every pair at least D apart and the bodies
    out of contact, and the team still forms; without the barrier the bodies collide."""
    data = yaml.safe_load((CONFIG / 'hexagon_swap_mujoco.yaml').read_text())
    runs = {}
    for label, scenario_data in (('on', data), ('off', {k: v for k, v in data.items() if k != 'safety'})):
        scenario = scenario_from_dict(scenario_data, f'hexagon_swap_mujoco ({label})')
        plant = WorldPlant(scenario)
        runs[label] = (simulate(scenario, world_plant=plant), plant.reports)
    on, on_reports = runs['on']
    off, off_reports = runs['off']
    assert on.pair_distance_min.min() >= data['safety']['radius']
    assert not any(r.contacts for r in on_reports) and on.barrier_held.any()
    assert on.formation_value_true[-1] <= 1e-3 * on.formation_value_true[0]
    assert sum(1 for r in off_reports if r.contacts) > 10 and off.pair_distance_min.min() < 0.3
    print(f'\nclosest with the barrier {on.pair_distance_min.min():.3f} m (D {data["safety"]["radius"]}), without '
          f'{off.pair_distance_min.min():.3f} m and {sum(1 for r in off_reports if r.contacts)} periods in contact')


def test_a_world_needs_a_planar_scenario_and_its_plant_in_the_batch():
    data = _scenario()
    data['dimension'] = 3
    data['robot_model'] = {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0}
    for r in data['robots']:
        r['initial_position'] = [*r['initial_position'], 0.0]
    data['leader']['path'] = {'type': 'straight_line', 'start': [0.0, 0.0, 0.0], 'direction': [1.0, 0.0, 0.0]}
    with pytest.raises(ScenarioError, match='world.engine: needs a planar scenario'):
        scenario_from_dict(data, 'x.yaml')
    with pytest.raises(ValueError, match='world_plant'):
        simulate(load_scenario(CONFIG / 'hexagon_mujoco.yaml'), duration=0.1)


@pytest.mark.parametrize('name', ['hexagon_mujoco', 'hexagon_mujoco_mixed'])
def test_the_shipped_physics_scenarios_converge(name):
    """The bodies reach the hexagon: F of their true positions <= 1e-3 F(0) by the end, with
    every tracking error bounded (Corollary 2.1) and no body touching another."""
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    plant = WorldPlant(scenario)
    result = simulate(scenario, world_plant=plant)
    f = result.formation_value_true
    assert f[-1] <= 1e-3 * f[0], (f[0], f[-1])
    assert result.tracking_error.max() < 0.5
    assert not any(r.contacts for r in plant.reports)
    print(f'\n{name}: F(true) {f[0]:.4g} -> {f[-1]:.3g}, max rho {result.tracking_error.max():.3f} m')


def test_formation_check_says_whether_the_barrier_keeps_the_bodies_apart(tmp_path, capsys):
    import argparse

    from formation_coordinator.cli.check import run_check

    touch = 2.0 * WorldSpec().body_radius                               # 2 hypot(0.10, 0.11) = 0.297 m
    data = yaml.safe_load((CONFIG / 'hexagon_swap_mujoco.yaml').read_text())
    for radius, verdict in ((0.4, 'keeps the bodies apart'), (0.25, 'does not keep the bodies out of contact')):
        data['safety']['radius'] = radius
        path = tmp_path / 'swap.yaml'
        path.write_text(yaml.safe_dump(data))
        assert run_check(argparse.Namespace(scenario=str(path), tracking_bound=0.0)) == 0
        out = capsys.readouterr().out
        assert (f'physics world (mujoco): 6 diff-drive and 0 holonomic bodies, 25 steps of 0.002 s per control period; '
                f'two bodies touch at {touch:.3f} m between centres') in out
        assert f'D = {radius:g} m ' in out and verdict in out
