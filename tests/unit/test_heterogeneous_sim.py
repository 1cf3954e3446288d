"""The batch simulator with every robot model, heterogeneous teams and imperfect, seeded sensing.

Each model tracks with a bounded error and the formation converges with it
(Corollary 2.1); with noise and dropout the metrics stay finite and the same seed gives the same
sensing events.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib

import numpy as np
import pytest
import yaml

from formation_core.formation import pair_distances
from formation_core.scenario import Sensing, load_scenario, scenario_from_dict
from formation_core.sensing import GraphClass, sensing_adjacency
from formation_core.sensor_models import SensorModel
from formation_core.simulate import motion_heading, place_relative, simulate

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config'

MODELS = {
    'single_integrator': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
    'double_integrator': {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0, 'max_accel': 2.0},
    'unicycle': {'type': 'unicycle', 'tracking_gain': 1.0, 'max_speed': 0.5, 'max_accel': 1.0, 'look_ahead': 0.2,
                 'max_turn_rate': 2.0},
    'perfect': {'type': 'perfect'},
}

# Observed on Example 2.1 (40 s at 20 Hz, the start of triangle.yaml): F(x~_d) start 0.694, end
# 2.9e-23 (single integrator), 1.7e-22 (double integrator), 1.5e-19 (unicycle), 2.8e-23 (perfect);
# max rho_i 0.016 m, 0.21 m (the start from rest), 0.45 m (turning onto the path), 0; the
# unicycles' rho settles at their 0.2 m look-ahead. The bounds below leave about a factor 1.5.
MAX_RHO_M = {'single_integrator': 0.03, 'double_integrator': 0.32, 'unicycle': 0.7, 'perfect': 1e-12}


def triangle_with(model: dict, **top) -> dict:
    data = yaml.safe_load((CONFIG / 'triangle.yaml').read_text())
    data['robot_model'] = copy.deepcopy(model)
    data.update(top)
    return data


@pytest.mark.parametrize('name', sorted(MODELS))
def test_example_2_1_converges_with_every_model_and_bounded_tracking(name):
    sc = scenario_from_dict(triangle_with(MODELS[name]))
    result = simulate(sc)
    f = result.formation_value_reference
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(result.positions))
    assert f[-1] < 1e-12 * f[0], f[-1] / f[0]
    assert np.all(result.graph_class == int(GraphClass.GLOBAL))
    bound = result.tracking_error_bound
    assert bound.shape == (3,)
    np.testing.assert_array_equal(bound, result.tracking_error.max(axis=0))
    assert np.all(bound <= MAX_RHO_M[name]), bound
    final_rho = result.tracking_error[-1]
    if name == 'unicycle':
        # The body trails the look-ahead point, which sits on the reference: rho -> L.
        np.testing.assert_allclose(final_rho, 0.2, atol=2e-3)
        # Every reference is in the triangle and every body 0.2 m behind it, all facing one way,
        # so the bodies form the same triangle.
        np.testing.assert_allclose(pair_distances(result.positions[-1], sc.formation), 1.0, atol=1e-3)
    else:
        assert np.all(final_rho < 5e-3), final_rho


def test_hexagon_mixed_team_reaches_the_hexagon():
    sc = load_scenario(CONFIG / 'hexagon_mixed.yaml')
    result = simulate(sc)
    assert np.all(result.graph_class == int(GraphClass.GLOBAL))
    # The bodies reach the hexagon: F(true) 1.42 -> 1e-15 (observed).
    f_true = result.formation_value_true
    assert f_true[-1] < 1e-9 * f_true[0], f_true[-1] / f_true[0]
    np.testing.assert_allclose(pair_distances(result.positions[-1], sc.formation), sc.formation.distances,
                               atol=1e-6)
    # Tracking: zero for the integrators (a straight path, constant speed), the look-ahead for the
    # unicycles; observed max rho 0, 0, 0.029, 0.096, 0.218, 0.201 m.
    rho = result.tracking_error[-1]
    np.testing.assert_allclose(rho[:4], 0.0, atol=1e-3)
    np.testing.assert_allclose(rho[4:], 0.2, atol=2e-3)
    assert np.all(result.tracking_error_bound <= [0.01, 0.01, 0.06, 0.15, 0.33, 0.3]), result.tracking_error_bound
    # Everyone moves along the path (+x) at the end: unicycles by their heading, the others by
    # their direction of motion.
    np.testing.assert_allclose(result.headings[-1], 0.0, atol=1e-2)
    assert result.headings[0, 5] == pytest.approx(math.pi / 2, abs=1e-4)
    # A unicycle's reference leads its body by the look-ahead, so F of the references keeps that
    # offset's residual (observed 1.49 m^4); the team is still no further from it than at the start.
    ahead = result.references[-1] - result.positions[-1]
    np.testing.assert_allclose(ahead[4:], [[0.2, 0.0], [0.2, 0.0]], atol=2e-3)


def test_perfect_tracking_overrides_every_model():
    result = simulate(load_scenario(CONFIG / 'hexagon_mixed.yaml'), perfect_tracking=True, duration=10.0)
    np.testing.assert_allclose(result.tracking_error, 0.0, atol=1e-12)


def test_models_step_vectorised_by_group_like_alone():
    """A robot's trajectory does not depend on which other robots share its model group."""
    data = yaml.safe_load((CONFIG / 'hexagon_mixed.yaml').read_text())
    together = simulate(scenario_from_dict(data), duration=5.0)
    for robot in data['robots'][:2]:        # give the two single integrators equal but separate models
        robot['robot_model'] = {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0}
    apart = simulate(scenario_from_dict(data), duration=5.0)
    np.testing.assert_allclose(apart.positions, together.positions, rtol=0, atol=1e-12)


def test_motion_heading_and_relative_placement():
    previous = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    current = previous + np.array([[0.0, 0.01], [-0.01, 0.0], [1e-6, 0.0]])
    np.testing.assert_allclose(motion_heading(previous, current, np.array([0.3, 0.3, 0.3]), 0.05),
                               [math.pi / 2, math.pi, 0.3])          # below 1 mm/s: keep the last one
    sensed = np.arange(12.0).reshape(2, 3, 2)
    np.testing.assert_array_equal(place_relative(sensed, np.zeros((2, 2)), np.zeros((2, 2))), sensed)
    placed = place_relative(sensed, np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 2.0]]))
    np.testing.assert_array_equal(placed[0], sensed[0] + [1.0, 0.0])
    np.testing.assert_array_equal(placed[1], sensed[1] + [0.0, -2.0])


# ---------------------------------------------------------------------------- imperfect sensing

NOISY = CONFIG / 'triangle_noisy.yaml'


def test_noise_and_dropout_keep_the_metrics_finite_and_the_formation_close():
    sc = load_scenario(NOISY)
    result = simulate(sc)
    for name in ('positions', 'references', 'tracking_error', 'formation_value_reference', 'formation_value_true',
                 'headings', 'pair_distance_min'):
        assert np.all(np.isfinite(getattr(result, name))), name
    f = result.formation_value_reference
    # Observed: F 0.694 -> 3.9e-3 m^4, at most 1.1e-2 over the last quarter: the noise floor of
    # 0.02-0.03 m measurements, not zero.
    assert f[-len(f) // 4:].max() < 0.03 * f[0]
    assert result.min_distance > 0.8
    ideal = sensed_world_adjacency(sc, result)
    assert np.any(result.adjacency != ideal)                  # detections were dropped ...
    assert not np.any(result.adjacency & ~ideal)             # ... and none beyond the range
    assert 0.8 < result.adjacency.sum() / ideal.sum() < 0.95    # p(1 m) = 0.88


def sensed_world_adjacency(sc, result) -> np.ndarray:
    """``(T, m, m)`` the ideal digraph of the world each tick senses: ``latency`` old (the first tick before that)."""
    lag = round(sc.sensing.model.latency * sc.rates.control_hz)
    world = result.positions[np.maximum(np.arange(len(result.time)) - lag, 0)]
    return sensing_adjacency(world, sc.sensing_ranges)


def test_no_detection_beyond_the_range_of_the_sensed_world():
    """With ranges that cut the triangle's sides (about 1 m), pairs leave and enter the range during
    the run; a robot detects only robots within its range in the world it senses (latency old)."""
    data = yaml.safe_load(NOISY.read_text())
    for robot, delta in zip(data['robots'], (1.0, 1.15, 0.95)):
        robot['sensing_range'] = delta
    sc = scenario_from_dict(data)
    result = simulate(sc, duration=20.0)
    ideal = sensed_world_adjacency(sc, result)
    off_diagonal = ~np.eye(sc.size, dtype=bool)
    assert np.any(~ideal & off_diagonal) and np.any(ideal), 'the ranges must cut some pairs and keep others'
    assert not np.any(result.adjacency & ~ideal)
    assert np.any(result.adjacency != ideal)                  # and some in range were dropped


def test_same_seed_same_sensing_events_and_another_seed_others():
    sc = load_scenario(NOISY)
    a, b = simulate(sc, duration=10.0), simulate(sc, duration=10.0)
    np.testing.assert_array_equal(a.adjacency, b.adjacency)
    np.testing.assert_array_equal(a.positions, b.positions)
    other = simulate(sc, duration=10.0, seed=sc.sensing.seed + 1)
    assert np.any(other.adjacency != a.adjacency)
    replaced = simulate(dataclasses.replace(sc, sensing=dataclasses.replace(sc.sensing, seed=sc.sensing.seed + 1)),
                        duration=10.0)
    np.testing.assert_array_equal(replaced.adjacency, other.adjacency)


def test_ideal_sensor_option_gives_the_ideal_run():
    noisy = load_scenario(NOISY)
    ideal = simulate(noisy, ideal_sensor=True, duration=10.0)
    reference = simulate(load_scenario(CONFIG / 'triangle.yaml'), duration=10.0)   # the same file without sensing
    np.testing.assert_array_equal(ideal.positions, reference.positions)
    np.testing.assert_array_equal(ideal.adjacency, reference.adjacency)
    assert np.any(simulate(noisy, duration=10.0).positions[-1] != ideal.positions[-1])


def _line_scenario(**sensing) -> dict:
    """Two robots on a line; robot 1 leaves robot 0's 1.5 m range (pairs of 2 m wanted)."""
    return {
        'name': 'pair', 'dimension': 2, 'duration': 10.0,
        'robots': [{'id': 0, 'initial_position': [0.0, 0.0], 'sensing_range': 1.5},
                   {'id': 1, 'initial_position': [1.0, 0.0], 'sensing_range': 3.0}],
        'formation': {'shape': 'pairs', 'pairs': [{'between': [0, 1], 'distance': 2.0}]},
        'leader': {'path': {'type': 'straight_line', 'start': [0.5, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.05},
        'reference': {'c': 0.5},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
        'sensing': sensing,
    }


def test_latency_senses_the_world_as_it_was():
    """With a 0.1 s latency at 20 Hz the digraph of tick k is the range test on tick k - 2's positions."""
    result = simulate(scenario_from_dict(_line_scenario(latency=0.1)))
    ranges = np.array([1.5, 3.0])
    delayed = sensing_adjacency(result.positions[:-2], ranges)
    np.testing.assert_array_equal(result.adjacency[2:], delayed)
    np.testing.assert_array_equal(result.adjacency[:2], sensing_adjacency(result.positions[:1], ranges).repeat(2, 0))
    assert not np.array_equal(result.adjacency[2:], sensing_adjacency(result.positions[2:], ranges))


def test_field_of_view_uses_the_headings():
    """Both face along the path (+x): robot 0 senses robot 1 ahead, not the reverse; turned round, the reverse."""
    ahead = simulate(scenario_from_dict(_line_scenario(fov=1.0)), duration=1.0)
    assert ahead.adjacency[0, 0, 1] and not ahead.adjacency[0, 1, 0]
    data = _line_scenario(fov=1.0)
    for robot in data['robots']:
        robot['initial_heading'] = math.pi
    behind = simulate(scenario_from_dict(data), duration=1.0)
    assert not behind.adjacency[0, 0, 1] and behind.adjacency[0, 1, 0]


def test_sensing_dataclass_default_is_ideal():
    assert Sensing().model.ideal and isinstance(Sensing().model, SensorModel)


# ---------------------------------------------------------------------- the robot node's parameters

def test_robot_parameters_carry_each_robots_model_and_heading():
    from robot_agent import config
    sc = load_scenario(CONFIG / 'hexagon_mixed.yaml')
    params = {int(i): config.robot_parameters(sc, int(i)) for i in sc.ids}
    assert [params[i]['plant_model'] for i in range(6)] == (['single_integrator'] * 2 + ['double_integrator'] * 2
                                                            + ['unicycle'] * 2)
    assert params[2]['damping_per_s'] == 4.0 and params[2]['max_accel_mps2'] == 2.0
    assert params[5]['look_ahead_m'] == 0.2 and params[5]['max_turn_rate_radps'] == 2.0
    assert params[5]['initial_heading_rad'] == 1.5708 and params[0]['initial_heading_rad'] == 0.0
    for p in params.values():
        assert all(isinstance(p[k], float) for k in ('tracking_gain_per_s', 'max_speed_mps', 'damping_per_s',
                                                     'max_accel_mps2', 'look_ahead_m', 'max_turn_rate_radps',
                                                     'initial_heading_rad'))
        cfg = build_config(config, p)
        assert cfg.robot_model().key == sc.robot_models[sc.index_of(p['robot_id'])].key


def build_config(config, params: dict, **override):
    """RobotAgentConfig from robot_parameters' dict (names as the node's parameters), with overrides."""
    p = dict(params)
    p.update(override)
    names = {'robot_id': 'robot_id', 'initial_position_m': 'initial_position', 'control_rate_hz': 'control_rate_hz',
             'path_rate_c_per_s': 'path_rate_c', 'alpha_per_m': 'alpha', 'partner_ids': 'partner_ids',
             'partner_weights': 'partner_weights', 'partner_distances_m': 'partner_distances',
             'leader_weight': 'leader_weight', 'leader_distance_m': 'leader_distance', 'plant_model': 'plant_model',
             'tracking_gain_per_s': 'tracking_gain', 'max_speed_mps': 'max_speed', 'stale_timeout_s': 'stale_timeout',
             'coordination_law': 'coordination_law', 'sensing_range_m': 'sensing_range', 'damping_per_s': 'damping',
             'max_accel_mps2': 'max_accel', 'look_ahead_m': 'look_ahead', 'max_turn_rate_radps': 'max_turn_rate',
             'initial_heading_rad': 'initial_heading', 'pose_source': 'pose_source',
             'external_kinematics': 'external_kinematics', 'odom_frame': 'odom_frame', 'odom_origin_m': 'odom_origin',
             'odom_yaw_rad': 'odom_yaw'}
    return config.RobotAgentConfig(**{names[k]: v for k, v in p.items() if k in names})


@pytest.mark.parametrize('override, name', [
    ({'plant_model': 'tank'}, 'plant_model'),
    ({'damping_per_s': 0.0}, 'damping_per_s'),
    ({'plant_model': 'double_integrator', 'damping_per_s': 50.0}, 'damping_per_s'),
    ({'max_accel_mps2': -1.0}, 'max_accel_mps2'),
    ({'look_ahead_m': float('nan')}, 'look_ahead_m'),
    ({'max_turn_rate_radps': 0.0}, 'max_turn_rate_radps'),
    ({'initial_heading_rad': float('inf')}, 'initial_heading_rad'),
    ({'plant_model': 'unicycle', 'initial_position_m': [0.0, 0.0, 0.0]}, 'planar'),
    ({'plant_model': 'external', 'pose_source': 'gps'}, 'pose_source'),
    ({'plant_model': 'external', 'external_kinematics': 'tracked'}, 'external_kinematics'),
    ({'plant_model': 'external', 'odom_frame': ''}, 'odom_frame'),
    ({'plant_model': 'external', 'odom_frame': '/odom'}, 'odom_frame'),
    ({'plant_model': 'external', 'odom_origin_m': [0.0]}, 'odom_origin_m'),
    ({'plant_model': 'external', 'odom_yaw_rad': float('nan')}, 'odom_yaw_rad'),
    ({'plant_model': 'external', 'initial_position_m': [0.0, 0.0, 1.0]}, 'planar'),
])
def test_robot_config_rejects_bad_plant_parameters_by_name(override, name):
    from robot_agent import config
    params = config.robot_parameters(load_scenario(CONFIG / 'triangle_unicycle.yaml'), 1)
    build_config(config, params)                     # valid as emitted
    with pytest.raises(ValueError, match=name):
        build_config(config, params, **override)


def test_external_controllers_are_the_core_plants():
    from robot_agent import config
    from formation_core.plants import SingleIntegrator, Unicycle
    params = config.robot_parameters(load_scenario(CONFIG / 'triangle_unicycle.yaml'), 1)
    uni = build_config(config, params, plant_model='external').external_controller()
    assert isinstance(uni, Unicycle) and uni.look_ahead == 0.2 and uni.max_turn_rate == 2.0
    holo = build_config(config, params, plant_model='external', external_kinematics='holonomic',
                        initial_position_m=[0.0, 0.0, 1.0], odom_origin_m=[0.0, 0.0, 1.0]).external_controller()
    assert isinstance(holo, SingleIntegrator) and holo.max_speed == 0.5
