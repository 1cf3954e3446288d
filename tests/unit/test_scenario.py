"""Scenario loading and validation (formation_core.scenario), and the shipped config/ files."""

from __future__ import annotations

import copy
import math
import pathlib
import re

import numpy as np
import pytest
import yaml

from formation_core.formation import formation_value, regular_polygon
from formation_core.paths import Circle, Polyline, Sinusoid, StraightLine
from formation_core.scenario import MAX_ROBOTS, Scenario, ScenarioError, load_scenario, scenario_from_dict
from formation_core.sensor_models import SensorModel
from formation_core.sensing import GraphClass
from formation_core.simulate import simulate

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config'
# Scenarios only: sweep specs (sweep_*.yaml) have their own schema and tests (test_sweep.py).
SHIPPED = sorted(p for p in CONFIG.glob('*.yaml') if not p.name.startswith('sweep_'))


def valid() -> dict:
    """A valid scenario dict (Example 2.1's triangle), fresh for every mutation."""
    return {
        'name': 'triangle',
        'dimension': 2,
        'duration': 40.0,
        'stale_timeout': 1.0,
        'robots': [
            {'id': 1, 'initial_position': [0.4, -0.3], 'sensing_range': 3.0, 'alpha': 1.0},
            {'id': 2, 'initial_position': [0.1, 0.8], 'sensing_range': 3.0},
            {'id': 3, 'initial_position': [-0.7, -0.2], 'sensing_range': 3.0, 'alpha': 1.0},
        ],
        'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all', 'weight': 1.0,
                      'leader_weight': 1.0},
        'leader': {'path': {'type': 'sinusoid', 'origin': [0.0, 0.0], 'amplitude': 1.0, 'period': 8.0},
                   's0_initial': 0.0, 'c0': 0.2, 'alpha0': 1.0},
        'reference': {'c': 0.5},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
    }


def explicit_pairs() -> dict:
    d = valid()
    d['formation'] = {
        'shape': 'pairs',
        'pairs': [{'between': [1, 2], 'distance': 1.0, 'weight': 1.0},
                  {'between': [2, 3], 'distance': 1.0},
                  {'between': [3, 1], 'distance': 1.0, 'weight': 1.0}],
        'leader_terms': [{'robot': 1, 'distance': 0.577, 'weight': 1.0}, {'robot': 3, 'distance': 0.577}],
    }
    return d


def with_(d: dict, path: str, value) -> dict:
    """``d`` with the value at ``path`` (``a.b[1].c``) replaced; ``...`` deletes it."""
    keys = [int(k) if k.isdigit() else k for k in re.findall(r'[^.\[\]]+', path)]
    node = d
    for k in keys[:-1]:
        node = node[k]
    if value is ...:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


# ---------------------------------------------------------------------------------- loading

def test_valid_dict_loads_with_ids_mapped_to_indices_and_defaults():
    sc = scenario_from_dict(valid())
    assert isinstance(sc, Scenario)
    assert sc.size == 3 and sc.dimension == 2 and sc.ids.tolist() == [1, 2, 3]
    assert sc.index_of(3) == 2
    assert sc.robots[1].alpha == 1.0
    np.testing.assert_allclose(sc.initial_positions, [[0.4, -0.3], [0.1, 0.8], [-0.7, -0.2]], rtol=0, atol=0)
    want = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)
    np.testing.assert_allclose(sc.formation.distances, want.distances, rtol=1e-12)
    np.testing.assert_allclose(sc.formation.leader_distances**2, np.full(3, 1.0 / 3.0), rtol=1e-12)
    assert isinstance(sc.leader.path, Sinusoid)
    assert sc.c == 0.5 and sc.robot_model.tracking_gain == 2.0 and sc.rates.control_hz == 20.0


def test_loader_does_not_mutate_input_and_accepts_ints_for_floats():
    d = valid()
    d['duration'] = 40
    d['robots'][0]['initial_position'] = [0, 1]
    d['robots'][0]['sensing_range'] = 3
    before = copy.deepcopy(d)
    sc = scenario_from_dict(d)
    assert d == before
    assert isinstance(sc.duration, float) and isinstance(sc.robots[0].sensing_range, float)
    assert sc.robots[0].initial_position.dtype == np.float64
    assert not sc.robots[0].initial_position.flags.writeable


def test_defaults():
    d = valid()
    for path in ('stale_timeout', 'robots[0].alpha', 'formation.pairs', 'formation.weight',
                 'formation.leader_weight', 'leader.s0_initial', 'leader.alpha0'):
        with_(d, path, ...)
    sc = scenario_from_dict(d)
    assert sc.stale_timeout == 1.0 and sc.robots[0].alpha == 1.0
    assert sc.leader.s0_initial == 0.0 and sc.leader.alpha0 == 1.0
    assert len(sc.formation.pairs) == 3 and np.all(sc.formation.weights == 1.0)
    assert np.all(sc.formation.leader_weights == 0.0)


def test_explicit_pairs_name_ids_and_unlisted_leader_terms_are_zero():
    d = explicit_pairs()
    d['robots'][0]['id'] = 7                     # index 0 is id 7 now
    d['formation']['pairs'][0]['between'] = [7, 2]
    d['formation']['pairs'][2]['between'] = [3, 7]
    d['formation']['leader_terms'][0]['robot'] = 7
    sc = scenario_from_dict(d)
    assert sc.formation.pairs.tolist() == [[0, 1], [1, 2], [0, 2]]
    np.testing.assert_allclose(sc.formation.leader_weights, [1.0, 0.0, 1.0], rtol=0, atol=0)
    np.testing.assert_allclose(sc.formation.leader_distances, [0.577, 0.0, 0.577], rtol=0, atol=0)


def test_positions_shape_and_id_pairs():
    d = valid()
    d['formation'] = {'shape': 'positions', 'targets': {3: [0.0, 1.0], 1: [1.0, 0.0], 2: [0.0, 0.0]},
                      'pairs': [[1, 2], [2, 3]], 'weight': 2.0}
    sc = scenario_from_dict(d)
    assert sc.formation.pairs.tolist() == [[0, 1], [1, 2]]
    np.testing.assert_allclose(sc.formation.distances, [1.0, 1.0], rtol=1e-12)
    np.testing.assert_allclose(sc.formation.weights, [2.0, 2.0], rtol=0, atol=0)
    x = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    assert formation_value(x, sc.formation) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('path, cls', [
    ({'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, StraightLine),
    ({'type': 'circle', 'center': [0.0, 0.0], 'radius': 2.0}, Circle),
    ({'type': 'polyline', 'waypoints': [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]}, Polyline),
])
def test_every_path_type(path, cls):
    assert isinstance(scenario_from_dict(with_(valid(), 'leader.path', path)).leader.path, cls)


def test_three_dimensions_and_perfect_model():
    d = valid()
    d['dimension'] = 3
    for r in d['robots']:
        r['initial_position'] = r['initial_position'] + [0.0]
    d['leader']['path']['origin'] = [0.0, 0.0, 0.0]
    d['robot_model'] = {'type': 'perfect'}
    sc = scenario_from_dict(d)
    assert sc.initial_positions.shape == (3, 3) and sc.initial_leader_position().shape == (3,)
    assert sc.robot_model.type == 'perfect'


@pytest.mark.parametrize('path', SHIPPED, ids=lambda p: p.name)
def test_every_shipped_config_loads(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.size >= 1 and sc.duration <= 40.0


def test_shipped_hexagons_have_six_robots_and_float_literals():
    for name in ('hexagon_global', 'hexagon_weak', 'hexagon_disconnected'):
        sc = load_scenario(CONFIG / f'{name}.yaml')
        assert sc.size == 6
        np.testing.assert_allclose(np.sort(sc.formation.distances)[[0, -1]], [1.0, 2.0], rtol=1e-12)
    for path in SHIPPED:
        # every number that is not an id or the dimension is written with a decimal point
        text = re.sub(r'(id|robot|dimension|seed): \d+', '', path.read_text())
        text = re.sub(r'^\s+\d+: ', '', text, flags=re.M)     # the ids keying a formation's targets
        text = re.sub(r'#.*', '', text)
        assert not re.findall(r'(?<![\w.])-?\d+(?![\w.])', text), path.name


def test_readme_example_loads_and_matches_triangle():
    text = (CONFIG / 'README.md').read_text()
    block = re.search(r'```yaml\n(.*?)```', text, re.S).group(1)
    example = scenario_from_dict(yaml.safe_load(block), 'README.md')
    triangle = load_scenario(CONFIG / 'triangle.yaml')
    np.testing.assert_allclose(example.formation.weight_matrix(), triangle.formation.weight_matrix(), rtol=0)
    np.testing.assert_allclose(example.formation.distance_matrix(), triangle.formation.distance_matrix(),
                               rtol=1e-12)
    np.testing.assert_allclose(example.formation.leader_distances, triangle.formation.leader_distances,
                               rtol=1e-5)


# ------------------------------------------------------------------------------- rejection

def _dup_id(d):
    d['robots'][2]['id'] = 1
    return d


def _nan_position(d):
    d['robots'][1]['initial_position'] = [0.0, math.nan]
    return d


INVALID = [
    # (test id, mutation, field path the message must name)
    ('missing_id', lambda d: with_(d, 'robots[1].id', ...), 'robots[1].id'),
    ('duplicate_id', _dup_id, 'robots[2].id'),
    ('negative_id', lambda d: with_(d, 'robots[0].id', -1), 'robots[0].id'),
    ('bool_id', lambda d: with_(d, 'robots[0].id', True), 'robots[0].id'),
    ('float_id', lambda d: with_(d, 'robots[0].id', 1.5), 'robots[0].id'),
    ('pair_unknown_robot', lambda d: with_(d, 'formation.pairs', [[1, 2], [2, 9]]), 'formation.pairs[1][1]'),
    ('pair_same_robot', lambda d: with_(d, 'formation.pairs', [[1, 1]]), 'formation.pairs[0]'),
    ('pair_repeated', lambda d: with_(d, 'formation.pairs', [[1, 2], [2, 1]]), 'formation.pairs[1]'),
    ('unknown_pairs_word', lambda d: with_(d, 'formation.pairs', 'star'), 'formation.pairs'),
    ('side_zero', lambda d: with_(d, 'formation.side', 0.0), 'formation.side'),
    ('sensing_range_negative', lambda d: with_(d, 'robots[2].sensing_range', -1.0), 'robots[2].sensing_range'),
    ('sensing_range_zero', lambda d: with_(d, 'robots[0].sensing_range', 0), 'robots[0].sensing_range'),
    ('sensing_range_string', lambda d: with_(d, 'robots[0].sensing_range', '3.0'), 'robots[0].sensing_range'),
    ('alpha_zero', lambda d: with_(d, 'robots[0].alpha', 0.0), 'robots[0].alpha'),
    ('weight_negative', lambda d: with_(d, 'formation.weight', -1.0), 'formation.weight'),
    ('leader_weight_negative', lambda d: with_(d, 'formation.leader_weight', -1.0), 'formation.leader_weight'),
    ('nan_position', _nan_position, 'robots[1].initial_position[1]'),
    ('inf_gain', lambda d: with_(d, 'robot_model.tracking_gain', math.inf), 'robot_model.tracking_gain'),
    ('nan_c', lambda d: with_(d, 'reference.c', math.nan), 'reference.c'),
    ('inf_s0', lambda d: with_(d, 'leader.s0_initial', -math.inf), 'leader.s0_initial'),
    ('short_position', lambda d: with_(d, 'robots[0].initial_position', [1.0]), 'robots[0].initial_position'),
    ('long_position', lambda d: with_(d, 'robots[2].initial_position', [1.0, 2.0, 3.0]),
     'robots[2].initial_position'),
    ('path_vector_length', lambda d: with_(d, 'leader.path.origin', [0.0, 0.0, 0.0]), 'leader.path.origin'),
    ('dimension_4', lambda d: with_(d, 'dimension', 4), 'dimension'),
    ('unknown_path_type', lambda d: with_(d, 'leader.path.type', 'spiral'), 'leader.path.type'),
    ('path_extra_key', lambda d: with_(d, 'leader.path.radius', 1.0), 'leader.path.radius'),
    ('path_zero_direction', lambda d: with_(d, 'leader.path', {'type': 'straight_line', 'start': [0.0, 0.0],
                                                               'direction': [0.0, 0.0]}), 'leader.path.direction'),
    ('path_repeated_waypoint', lambda d: with_(d, 'leader.path', {'type': 'polyline', 'waypoints': [
        [0.0, 0.0], [0.0, 0.0]]}), 'leader.path'),
    ('unknown_model', lambda d: with_(d, 'robot_model.type', 'tank'), 'robot_model.type'),
    ('unknown_top_key', lambda d: with_(d, 'colour', 'red'), 'colour'),
    ('unknown_robot_key', lambda d: with_(d, 'robots[1].range', 2.0), 'robots[1].range'),
    ('unknown_formation_key', lambda d: with_(d, 'formation.sides', 1.0), 'formation.sides'),
    ('unknown_shape', lambda d: with_(d, 'formation.shape', 'star'), 'formation.shape'),
    ('zero_rate', lambda d: with_(d, 'rates.sensor_hz', 0.0), 'rates.sensor_hz'),
    ('negative_rate', lambda d: with_(d, 'rates.monitor_hz', -10.0), 'rates.monitor_hz'),
    ('missing_rate', lambda d: with_(d, 'rates.leader_hz', ...), 'rates.leader_hz'),
    ('negative_duration', lambda d: with_(d, 'duration', -1.0), 'duration'),
    ('zero_stale_timeout', lambda d: with_(d, 'stale_timeout', 0.0), 'stale_timeout'),
    ('stale_timeout_below_period', lambda d: with_(d, 'stale_timeout', 0.01), 'stale_timeout'),
    ('negative_c0', lambda d: with_(d, 'leader.c0', -0.2), 'leader.c0'),
    ('zero_c', lambda d: with_(d, 'reference.c', 0.0), 'reference.c'),
    ('gain_dt_above_one', lambda d: with_(d, 'robot_model.tracking_gain', 25.0), 'robot_model.tracking_gain'),
    ('zero_max_speed', lambda d: with_(d, 'robot_model.max_speed', 0.0), 'robot_model.max_speed'),
    ('no_robots', lambda d: with_(d, 'robots', []), 'robots'),
    ('robots_not_list', lambda d: with_(d, 'robots', {'id': 1}), 'robots'),
    ('bad_name', lambda d: with_(d, 'name', 'a/b'), 'name'),
    ('missing_formation', lambda d: with_(d, 'formation', ...), 'formation'),
]


@pytest.mark.parametrize('mutate, field', [pytest.param(m, f, id=i) for i, m, f in INVALID])
def test_invalid_field_raises_naming_the_field(mutate, field):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(mutate(valid()), 'test.yaml')
    message = str(info.value)
    assert field in message
    assert message.startswith('test.yaml: ')


INVALID_PAIRS = [
    ('distance_zero', lambda d: with_(d, 'formation.pairs[1].distance', 0.0), 'formation.pairs[1].distance'),
    ('distance_negative', lambda d: with_(d, 'formation.pairs[0].distance', -1.0), 'formation.pairs[0].distance'),
    ('weight_negative', lambda d: with_(d, 'formation.pairs[2].weight', -1.0), 'formation.pairs[2].weight'),
    ('unknown_robot', lambda d: with_(d, 'formation.pairs[1].between', [2, 5]), 'formation.pairs[1].between[1]'),
    ('repeated_pair', lambda d: with_(d, 'formation.pairs[2].between', [2, 1]), 'formation.pairs[2].between'),
    ('missing_distance', lambda d: with_(d, 'formation.pairs[0].distance', ...), 'formation.pairs[0].distance'),
    ('leader_unknown_robot', lambda d: with_(d, 'formation.leader_terms[1].robot', 4),
     'formation.leader_terms[1].robot'),
    ('leader_repeated_robot', lambda d: with_(d, 'formation.leader_terms[1].robot', 1),
     'formation.leader_terms[1].robot'),
    ('leader_weight_negative', lambda d: with_(d, 'formation.leader_terms[0].weight', -1.0),
     'formation.leader_terms[0].weight'),
    ('leader_distance_nan', lambda d: with_(d, 'formation.leader_terms[0].distance', math.nan),
     'formation.leader_terms[0].distance'),
]


@pytest.mark.parametrize('mutate, field', [pytest.param(m, f, id=i) for i, m, f in INVALID_PAIRS])
def test_invalid_explicit_pair_raises_naming_the_field(mutate, field):
    scenario_from_dict(explicit_pairs())  # the unmutated dict is valid
    with pytest.raises(ScenarioError, match=re.escape(field)):
        scenario_from_dict(mutate(explicit_pairs()))


def test_positions_must_cover_every_robot_and_only_them():
    d = valid()
    d['formation'] = {'shape': 'positions', 'targets': {1: [1.0, 0.0], 2: [0.0, 0.0]}}
    with pytest.raises(ScenarioError, match=r'formation\.targets.*missing ids \[3\]'):
        scenario_from_dict(d)
    d['formation']['targets'].update({3: [0.0, 1.0], 4: [1.0, 1.0]})
    with pytest.raises(ScenarioError, match=r'formation\.targets\[4\]'):
        scenario_from_dict(d)


def test_message_carries_value_and_rule():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(with_(valid(), 'robots[2].sensing_range', -1.0))
    assert str(info.value) == '<dict>: robots[2].sensing_range: must be a finite number > 0, got -1.0'
    with pytest.raises(ScenarioError, match=r'<dict>: robots\[1\]\.range: unknown key \(allowed here: id, '):
        scenario_from_dict(with_(valid(), 'robots[1].range', 2.0))
    with pytest.raises(ScenarioError, match=r"<dict>: robots\[1\]: unknown keys 'range', 'colour'"):
        scenario_from_dict(with_(with_(valid(), 'robots[1].range', 2.0), 'robots[1].colour', 'red'))
    with pytest.raises(ScenarioError, match=r'25 \* 0\.05 = 1\.25'):
        scenario_from_dict(with_(valid(), 'robot_model.tracking_gain', 25.0))


def test_gain_dt_exactly_one_is_allowed():
    sc = scenario_from_dict(with_(valid(), 'robot_model.tracking_gain', 20.0))
    assert sc.robot_model.tracking_gain * (1.0 / sc.rates.control_hz) == 1.0


def test_top_level_must_be_mapping():
    with pytest.raises(ScenarioError, match='must be a mapping'):
        scenario_from_dict([1, 2, 3])


def test_load_scenario_file_errors(tmp_path):
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(bad)
    dup = tmp_path / 'dup.yaml'
    dup.write_text(yaml.safe_dump(valid(), sort_keys=False) + 'duration: 5.0\n')
    with pytest.raises(ScenarioError, match="duplicate key 'duration'"):
        load_scenario(dup)
    nan = tmp_path / 'nan.yaml'
    nan.write_text(yaml.safe_dump(valid(), sort_keys=False).replace('sensing_range: 3.0', 'sensing_range: .nan', 1))
    with pytest.raises(ScenarioError, match=re.escape(f'{nan}: robots[0].sensing_range')):
        load_scenario(nan)
    good = tmp_path / 'good.yaml'
    good.write_text(yaml.safe_dump(valid(), sort_keys=False))
    assert load_scenario(good).size == 3
    assert load_scenario(str(good)).size == 3


# ------------------------------------------------------------------- shipped outcomes (Fig. 1, 2)

@pytest.mark.parametrize('name, expected', [
    ('hexagon_global', GraphClass.GLOBAL),
    ('hexagon_weak', GraphClass.WEAKLY_CONNECTED),
    ('hexagon_disconnected', GraphClass.DISCONNECTED),
])
def test_hexagon_outcomes_of_figure_2(name, expected):
    result = simulate(load_scenario(CONFIG / f'{name}.yaml'))
    assert result.final_class == expected
    f = result.formation_value_reference
    if expected == GraphClass.GLOBAL:
        assert np.all(result.graph_class == int(GraphClass.GLOBAL))
        assert f[-1] < 1e-6 * f[0]
    else:
        assert f[-1] > 0.1  # the hexagon is not reached


def test_triangle_converges_globally():
    result = simulate(load_scenario(CONFIG / 'triangle.yaml'))
    assert np.all(result.graph_class == int(GraphClass.GLOBAL))
    f = result.formation_value_reference
    assert f[-1] < 1e-3 * f[0]
    assert np.all(np.diff(f) <= 1e-12 * f[0])  # eq. (11): F non-increasing in discrete time


# ------------------------------------------------------ robot models, headings and sensing

UNICYCLE = {'type': 'unicycle', 'tracking_gain': 1.0, 'max_speed': 0.5}
DOUBLE = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0}


def three_d(d: dict) -> dict:
    d['dimension'] = 3
    for r in d['robots']:
        r['initial_position'] = r['initial_position'] + [0.0]
    d['leader']['path']['origin'] = [0.0, 0.0, 0.0]
    return d


def test_robot_model_defaults_and_per_robot_override():
    d = valid()
    d['robot_model'] = dict(UNICYCLE)
    d['robots'][1]['robot_model'] = dict(DOUBLE)
    d['robots'][2]['robot_model'] = {'type': 'perfect'}
    sc = scenario_from_dict(d)
    uni, dbl, perfect = sc.robot_models
    assert sc.robot_model is uni and sc.robots[0].robot_model is None
    assert (uni.type, uni.tracking_gain, uni.max_speed) == ('unicycle', 1.0, 0.5)
    assert (uni.look_ahead, uni.max_turn_rate, uni.max_accel) == (0.2, 3.0, 2.0)        # documented defaults
    assert dbl.type == 'double_integrator' and dbl.damping == 4.0 and dbl.max_accel == 2.0   # critical: 2 k
    assert perfect.type == 'perfect'
    plant = dbl.plant()
    assert plant.gain == 4.0 and plant.damping == 4.0          # k_p = k^2 [1/s^2]
    assert uni.plant().look_ahead == 0.2 and uni.plant().gain == 1.0
    assert uni.key != dbl.key and sc.robot_models[0].key == uni.key


def test_initial_headings_default_to_the_paths_direction():
    d = valid()                                       # sinusoid: p0'(0) = (1, 2 pi / 8)
    d['robots'][2]['initial_heading'] = -1.0
    sc = scenario_from_dict(d)
    np.testing.assert_allclose(sc.initial_headings, [math.atan2(2 * math.pi / 8, 1.0)] * 2 + [-1.0], rtol=1e-12)
    line = with_(valid(), 'leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [0.0, 2.0]})
    np.testing.assert_allclose(scenario_from_dict(line).initial_headings, math.pi / 2, rtol=1e-12)
    vertical = three_d(valid())
    vertical['leader']['path'] = {'type': 'straight_line', 'start': [0.0, 0.0, 0.0], 'direction': [0.0, 0.0, 1.0]}
    np.testing.assert_array_equal(scenario_from_dict(vertical).initial_headings, 0.0)   # no xy direction: 0


def test_sensing_section_maps_to_the_sensor_model():
    assert scenario_from_dict(valid()).sensing.model.ideal and scenario_from_dict(valid()).sensing.seed == 0
    d = valid()
    d['sensing'] = {'noise_std': 0.02, 'noise_std_per_m': 0.01, 'p_near': 0.9, 'p_far': 0.5, 'fov': 3.0,
                    'latency': 0.1, 'seed': 4}
    sensing = scenario_from_dict(d).sensing
    assert isinstance(sensing.model, SensorModel) and not sensing.model.ideal and sensing.seed == 4
    assert (sensing.model.noise_std, sensing.model.noise_std_per_m, sensing.model.p_near, sensing.model.p_far,
            sensing.model.fov, sensing.model.latency) == (0.02, 0.01, 0.9, 0.5, 3.0, 0.1)
    assert scenario_from_dict(with_(valid(), 'sensing', {'p_far': 0.7})).sensing.model.p_near == 1.0
    assert scenario_from_dict(with_(valid(), 'sensing', {'fov': 2 * math.pi})).sensing.model.fov == 2 * math.pi


def test_three_dimensional_models_other_than_the_unicycle():
    d = three_d(valid())
    d['robot_model'] = dict(DOUBLE)
    assert scenario_from_dict(d).robot_models[0].type == 'double_integrator'


def _model(d, robot, model):
    d['robots'][robot]['robot_model'] = model
    return d


INVALID_MODELS_AND_SENSING = [
    # robot models
    ('unicycle_in_3d', lambda d: with_(three_d(d), 'robot_model', dict(UNICYCLE)), 'robot_model.type'),
    ('robot_unicycle_in_3d', lambda d: _model(three_d(d), 2, dict(UNICYCLE)), 'robots[2].robot_model.type'),
    ('robot_unknown_model', lambda d: _model(d, 1, {'type': 'tank'}), 'robots[1].robot_model.type'),
    ('robot_model_not_mapping', lambda d: _model(d, 0, 'unicycle'), 'robots[0].robot_model'),
    ('robot_model_no_type', lambda d: _model(d, 0, {'tracking_gain': 1.0}), 'robots[0].robot_model.type'),
    ('unicycle_missing_max_speed', lambda d: _model(d, 0, {'type': 'unicycle', 'tracking_gain': 1.0}),
     'robots[0].robot_model.max_speed'),
    ('unicycle_zero_look_ahead', lambda d: _model(d, 0, dict(UNICYCLE, look_ahead=0.0)),
     'robots[0].robot_model.look_ahead'),
    ('unicycle_negative_turn_rate', lambda d: with_(d, 'robot_model', dict(UNICYCLE, max_turn_rate=-1.0)),
     'robot_model.max_turn_rate'),
    ('unicycle_nan_accel', lambda d: with_(d, 'robot_model', dict(UNICYCLE, max_accel=math.nan)),
     'robot_model.max_accel'),
    ('unicycle_gain_dt_above_one', lambda d: with_(d, 'robot_model', dict(UNICYCLE, tracking_gain=25.0)),
     'robot_model.tracking_gain'),
    ('unicycle_damping', lambda d: with_(d, 'robot_model', dict(UNICYCLE, damping=1.0)), 'robot_model.damping'),
    ('double_look_ahead', lambda d: with_(d, 'robot_model', dict(DOUBLE, look_ahead=0.2)), 'robot_model.look_ahead'),
    ('double_zero_damping', lambda d: _model(d, 1, dict(DOUBLE, damping=0.0)), 'robots[1].robot_model.damping'),
    ('double_unstable_damping', lambda d: with_(d, 'robot_model', dict(DOUBLE, damping=50.0)),
     'robot_model.damping'),
    ('double_unstable_gain', lambda d: with_(d, 'robot_model', dict(DOUBLE, tracking_gain=40.0, damping=1.0)),
     'robot_model.damping'),
    ('double_unstable_default_damping', lambda d: with_(d, 'robot_model', dict(DOUBLE, tracking_gain=30.0)),
     'robot_model.tracking_gain'),
    ('single_max_accel', lambda d: with_(d, 'robot_model.max_accel', 1.0), 'robot_model.max_accel'),
    # headings
    ('heading_nan', lambda d: with_(d, 'robots[2].initial_heading', math.nan), 'robots[2].initial_heading'),
    ('heading_string', lambda d: with_(d, 'robots[0].initial_heading', 'north'), 'robots[0].initial_heading'),
    ('heading_bool', lambda d: with_(d, 'robots[1].initial_heading', True), 'robots[1].initial_heading'),
    # sensing
    ('sensing_not_mapping', lambda d: with_(d, 'sensing', 0.1), 'sensing'),
    ('sensing_unknown_key', lambda d: with_(d, 'sensing', {'range_noise': 0.1}), 'sensing.range_noise'),
    ('noise_negative', lambda d: with_(d, 'sensing', {'noise_std': -0.1}), 'sensing.noise_std'),
    ('noise_per_m_inf', lambda d: with_(d, 'sensing', {'noise_std_per_m': math.inf}), 'sensing.noise_std_per_m'),
    ('p_near_above_one', lambda d: with_(d, 'sensing', {'p_near': 1.5}), 'sensing.p_near'),
    ('p_far_negative', lambda d: with_(d, 'sensing', {'p_far': -0.1}), 'sensing.p_far'),
    ('fov_zero', lambda d: with_(d, 'sensing', {'fov': 0.0}), 'sensing.fov'),
    ('fov_above_two_pi', lambda d: with_(d, 'sensing', {'fov': 7.0}), 'sensing.fov'),
    ('latency_negative', lambda d: with_(d, 'sensing', {'latency': -0.05}), 'sensing.latency'),
    ('seed_negative', lambda d: with_(d, 'sensing', {'seed': -1}), 'sensing.seed'),
    ('seed_float', lambda d: with_(d, 'sensing', {'seed': 1.5}), 'sensing.seed'),
    ('seed_bool', lambda d: with_(d, 'sensing', {'seed': True}), 'sensing.seed'),
]


@pytest.mark.parametrize('mutate, field', [pytest.param(m, f, id=i) for i, m, f in INVALID_MODELS_AND_SENSING])
def test_invalid_model_heading_or_sensing_field_names_the_field(mutate, field):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(mutate(valid()), 'test.yaml')
    message = str(info.value)
    assert message.startswith(f'test.yaml: {field}: '), message


def test_model_and_sensing_messages_carry_the_rule_and_value():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(with_(three_d(valid()), 'robot_model', dict(UNICYCLE)))
    assert 'planar' in str(info.value) and 'dimension 3' in str(info.value)
    with pytest.raises(ScenarioError, match=r'sensing\.p_near: must be a probability in \[0, 1\], got 1\.5'):
        scenario_from_dict(with_(valid(), 'sensing', {'p_near': 1.5}))
    with pytest.raises(ScenarioError, match=r'robot_model\.damping: .*< 4.* = 5'):
        scenario_from_dict(with_(valid(), 'robot_model', dict(DOUBLE, damping=50.0)))


@pytest.mark.parametrize('name', ['triangle_unicycle', 'hexagon_mixed', 'triangle_noisy'])
def test_model_and_sensing_configs_load_with_their_models_and_sensing(name):
    sc = load_scenario(CONFIG / f'{name}.yaml')
    types = [model.type for model in sc.robot_models]
    if name == 'triangle_unicycle':
        assert types == ['unicycle'] * 3 and sc.sensing.model.ideal
    elif name == 'hexagon_mixed':
        assert types == ['single_integrator'] * 2 + ['double_integrator'] * 2 + ['unicycle'] * 2
        assert sc.initial_headings[5] == pytest.approx(math.pi / 2, abs=1e-4)
    else:
        assert types == ['single_integrator'] * 3 and not sc.sensing.model.ideal and sc.sensing.seed == 7


# --------------------------------------------------------------- bounds on what is meaningful

SOCIAL = {'type': 'social_potential', 'spacing': 1.0}


def _set(*changes):
    """A mutation applying ``(path, value)`` changes in order (``with_`` paths)."""
    def mutate(d):
        for path, value in changes:
            with_(d, path, value)
        return d
    return mutate


def _sensor_rate(hz):
    return _set(('rates.sensor_hz', hz), ('rates.leader_hz', hz), ('stale_timeout', 1.0 / hz + 1.0))


def _n_robots(m):
    def mutate(d):
        d['robots'] = [{'id': k, 'initial_position': [float(k), 0.0], 'sensing_range': 3.0} for k in range(m)]
        d['formation'] = {'shape': 'pairs', 'pairs': []}
        return d
    return mutate


BOUNDS = [
    # (test id, mutation at the bound (must load), mutation just beyond it, field the message must name)
    ('position', _set(('robots[0].initial_position', [1e6, -1e6])), _set(('robots[0].initial_position[0]', 1.000001e6)),
     'robots[0].initial_position[0]'),
    ('position_negative', _set(('robots[1].initial_position[1]', -1e6)),
     _set(('robots[1].initial_position[1]', -2**70)),
     'robots[1].initial_position[1]'),
    ('target', _set(('formation', {'shape': 'positions', 'targets': {1: [1e6, 0.0], 2: [0.0, 0.0], 3: [0.0, 1.0]}})),
     _set(('formation', {'shape': 'positions', 'targets': {1: [1e6 + 1.0, 0.0], 2: [0.0, 0.0], 3: [0.0, 1.0]}})),
     'formation.targets[1][0]'),
    ('path_origin', _set(('leader.path.origin', [0.0, 1e6])), _set(('leader.path.origin', [0.0, 1e308])),
     'leader.path.origin[1]'),
    ('waypoint', _set(('leader.path', {'type': 'polyline', 'waypoints': [[0.0, 0.0], [1e6, 0.0]]})),
     _set(('leader.path', {'type': 'polyline', 'waypoints': [[0.0, 0.0], [2e6, 0.0]]})), 'leader.path.waypoints[1][0]'),
    ('direction_small', _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1e-3, 0.0]})),
     _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [9e-4, 0.0]})),
     'leader.path.direction'),
    ('direction_large', _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1e6, 0.0]})),
     _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.1e6, 0.0]})),
     'leader.path.direction[0]'),
    ('radius_small', _set(('leader.path', {'type': 'circle', 'center': [0.0, 0.0], 'radius': 1e-3})),
     _set(('leader.path', {'type': 'circle', 'center': [0.0, 0.0], 'radius': 9e-4})), 'leader.path.radius'),
    ('radius_large', _set(('leader.path', {'type': 'circle', 'center': [0.0, 0.0], 'radius': 1e6})),
     _set(('leader.path', {'type': 'circle', 'center': [0.0, 0.0], 'radius': 2e6})), 'leader.path.radius'),
    ('amplitude', _set(('leader.path.amplitude', -1e6)), _set(('leader.path.amplitude', -2e6)),
     'leader.path.amplitude'),
    ('period_small', _set(('leader.path.period', 1e-3)), _set(('leader.path.period', 5e-4)), 'leader.path.period'),
    ('period_large', _set(('leader.path.period', 1e6)), _set(('leader.path.period', 1e7)), 'leader.path.period'),
    ('s0_initial', _set(('leader.s0_initial', -1e6)), _set(('leader.s0_initial', 1.5e6)), 'leader.s0_initial'),
    ('s0_leader_start', _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [10.0, 0.0]}),
                             ('leader.s0_initial', 1e5)),
     _set(('leader.path', {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [10.0, 0.0]}),
          ('leader.s0_initial', 2e5)), 'leader.s0_initial'),
    ('c0', _set(('leader.c0', 1e3)), _set(('leader.c0', 1001.0)), 'leader.c0'),
    ('alpha0', _set(('leader.alpha0', 1e6)), _set(('leader.alpha0', 2e6)), 'leader.alpha0'),
    ('c', _set(('reference.c', 1e6)), _set(('reference.c', 1e300)), 'reference.c'),
    ('alpha', _set(('robots[0].alpha', 1e6)), _set(('robots[0].alpha', 2e6)), 'robots[0].alpha'),
    ('sensing_range_small', _set(('robots[2].sensing_range', 1e-3)), _set(('robots[2].sensing_range', 9e-4)),
     'robots[2].sensing_range'),
    ('sensing_range_large', _set(('robots[2].sensing_range', 1e6)), _set(('robots[2].sensing_range', 2e6)),
     'robots[2].sensing_range'),
    ('heading', _set(('robots[0].initial_heading', -4 * math.pi)), _set(('robots[0].initial_heading', 13.0)),
     'robots[0].initial_heading'),
    ('side_small', _set(('formation.side', 1e-3)), _set(('formation.side', 5e-4)), 'formation.side'),
    ('side_large', _set(('formation.side', 1e6)), _set(('formation.side', 2e6)), 'formation.side'),
    ('weight', _set(('formation.weight', 1e6)), _set(('formation.weight', 2e6)), 'formation.weight'),
    ('leader_weight', _set(('formation.leader_weight', 1e6)), _set(('formation.leader_weight', 1e7)),
     'formation.leader_weight'),
    ('pair_distance_small', lambda d: with_(explicit_pairs(), 'formation.pairs[1].distance', 1e-3),
     lambda d: with_(explicit_pairs(), 'formation.pairs[1].distance', 5e-4), 'formation.pairs[1].distance'),
    ('pair_distance_large', lambda d: with_(explicit_pairs(), 'formation.pairs[1].distance', 1e6),
     lambda d: with_(explicit_pairs(), 'formation.pairs[1].distance', 2e6), 'formation.pairs[1].distance'),
    ('pair_weight', lambda d: with_(explicit_pairs(), 'formation.pairs[0].weight', 1e6),
     lambda d: with_(explicit_pairs(), 'formation.pairs[0].weight', 2e6), 'formation.pairs[0].weight'),
    ('leader_term_distance', lambda d: with_(explicit_pairs(), 'formation.leader_terms[0].distance', 1e6),
     lambda d: with_(explicit_pairs(), 'formation.leader_terms[0].distance', 2e6),
     'formation.leader_terms[0].distance'),
    ('leader_term_weight', lambda d: with_(explicit_pairs(), 'formation.leader_terms[1].weight', 1e6),
     lambda d: with_(explicit_pairs(), 'formation.leader_terms[1].weight', 2e6), 'formation.leader_terms[1].weight'),
    ('spacing_small', _set(('law', dict(SOCIAL, spacing=1e-3))), _set(('law', dict(SOCIAL, spacing=5e-4))),
     'law.spacing'),
    ('spacing_large', _set(('law', dict(SOCIAL, spacing=1e6))), _set(('law', dict(SOCIAL, spacing=2e6))),
     'law.spacing'),
    ('repulsion_width', _set(('law', dict(SOCIAL, repulsion_width=1e6))),
     _set(('law', dict(SOCIAL, repulsion_width=5e299))), 'law.repulsion_width'),
    ('potential_gain', _set(('law', dict(SOCIAL, gain=1e6))), _set(('law', dict(SOCIAL, gain=2e6))), 'law.gain'),
    ('leader_gain', _set(('robots[1].law', dict(SOCIAL, leader_gain=1e6))),
     _set(('robots[1].law', dict(SOCIAL, leader_gain=2e6))), 'robots[1].law.leader_gain'),
    ('taper_small', _set(('law', dict(SOCIAL, taper=0.01))), _set(('law', dict(SOCIAL, taper=0.005))), 'law.taper'),
    ('taper_large', _set(('law', dict(SOCIAL, taper=0.99))), _set(('law', dict(SOCIAL, taper=0.995))), 'law.taper'),
    ('max_speed', _set(('robot_model.max_speed', 1e3)), _set(('robot_model.max_speed', 1001.0)),
     'robot_model.max_speed'),
    ('tracking_gain', _set(('robot_model', dict(DOUBLE, tracking_gain=2.0))),
     _set(('robot_model', dict(DOUBLE, tracking_gain=2e300))), 'robot_model.tracking_gain'),
    ('damping', _set(('robot_model', dict(DOUBLE, damping=39.0))), _set(('robot_model', dict(DOUBLE, damping=2e6))),
     'robot_model.damping'),
    ('max_accel', _set(('robot_model', dict(DOUBLE, max_accel=1e4))),
     _set(('robot_model', dict(DOUBLE, max_accel=2e4))),
     'robot_model.max_accel'),
    ('look_ahead_small', _set(('robots[0].robot_model', dict(UNICYCLE, look_ahead=1e-3))),
     _set(('robots[0].robot_model', dict(UNICYCLE, look_ahead=5e-4))), 'robots[0].robot_model.look_ahead'),
    ('look_ahead_large', _set(('robot_model', dict(UNICYCLE, look_ahead=1e6))),
     _set(('robot_model', dict(UNICYCLE, look_ahead=2e6))), 'robot_model.look_ahead'),
    ('max_turn_rate', _set(('robot_model', dict(UNICYCLE, max_turn_rate=1e3))),
     _set(('robot_model', dict(UNICYCLE, max_turn_rate=2e3))), 'robot_model.max_turn_rate'),
    ('control_rate', _set(('rates.control_hz', 1000.0)), _set(('rates.control_hz', 1001.0)), 'rates.control_hz'),
    ('monitor_rate_low', _set(('rates.monitor_hz', 0.01)), _set(('rates.monitor_hz', 0.005)), 'rates.monitor_hz'),
    ('sensor_rate_low', _sensor_rate(0.01), _set(('rates.sensor_hz', 0.005), ('stale_timeout', 201.0)),
     'rates.sensor_hz'),
    ('sensor_rate_high', _set(('rates.sensor_hz', 1000.0)), _set(('rates.sensor_hz', 1e6)), 'rates.sensor_hz'),
    ('duration', _set(('duration', 86400.0)), _set(('duration', 86401.0)), 'duration'),
    ('stale_timeout', _set(('stale_timeout', 3600.0)), _set(('stale_timeout', 3601.0)), 'stale_timeout'),
    ('noise_std', _set(('sensing', {'noise_std': 3.0})), _set(('sensing', {'noise_std': 1e308})), 'sensing.noise_std'),
    ('noise_std_per_m', _set(('sensing', {'noise_std_per_m': 1.0})), _set(('sensing', {'noise_std_per_m': 1.01})),
     'sensing.noise_std_per_m'),
    ('latency', _set(('sensing', {'latency': 10.0})), _set(('sensing', {'latency': 10.5})), 'sensing.latency'),
    ('seed', _set(('sensing', {'seed': 2**63 - 1})), _set(('sensing', {'seed': 2**63})), 'sensing.seed'),
    ('robot_id', _set(('robots[1].id', 2**32 - 1)), _set(('robots[1].id', 2**32)), 'robots[1].id'),
    ('robot_count', _n_robots(MAX_ROBOTS), _n_robots(MAX_ROBOTS + 1), 'robots'),
    ('name_length', _set(('name', 'n' * 100)), _set(('name', 'n' * 101)), 'name'),
]


@pytest.mark.parametrize('at_bound, beyond, field', [pytest.param(a, b, f, id=i) for i, a, b, f in BOUNDS])
def test_bound_admits_its_limit_and_names_the_field_beyond_it(at_bound, beyond, field):
    scenario_from_dict(at_bound(valid()), 'test.yaml')           # the limit itself is valid
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(beyond(valid()), 'test.yaml')
    message = str(info.value)
    assert message.startswith(f'test.yaml: {field}: '), message
    assert re.search(r'must (be|have|list)|\|value\| must|puts the leader', message), message


def test_bounded_scenarios_stay_finite_at_their_limits():
    """The extremes the bounds admit together still give a finite 2 s simulation without a warning."""
    d = valid()
    for path, value in (('robots[0].initial_position', [1e6, -1e6]), ('robots[1].initial_position', [-1e6, 1e6]),
                        ('formation.weight', 1e6), ('formation.leader_weight', 1e6), ('reference.c', 1e6),
                        ('leader.c0', 1e3), ('leader.path.amplitude', 1e6), ('leader.path.period', 1e-3),
                        ('robot_model.max_speed', 1e3), ('rates.control_hz', 1000.0), ('robots[2].sensing_range', 1e6),
                        ('sensing', {'noise_std': 1e6, 'noise_std_per_m': 1.0, 'latency': 0.01})):
        with_(d, path, value)
    sc = scenario_from_dict(d)
    result = simulate(sc, duration=2.0)
    for name in ('positions', 'references', 'leader', 's0', 'formation_value_reference', 'formation_value_true'):
        assert np.all(np.isfinite(getattr(result, name))), name


def test_bound_messages_state_the_limit_and_the_value():
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(with_(valid(), 'robots[0].initial_position', [1e308, 0.0]))
    assert str(info.value) == ('<dict>: robots[0].initial_position[0]: |value| must be <= 1e+06 m (bound on what is '
                               'physically meaningful), got 1e+308')
    with pytest.raises(ScenarioError, match=r'rates\.control_hz: must be <= 1000 Hz .*, got 1000000\.0$'):
        scenario_from_dict(with_(valid(), 'rates.control_hz', 1e6))
    with pytest.raises(ScenarioError, match=r'sensing\.noise_std: must be <= the largest robots\[k\]\.sensing_range '
                                            r'= 3 m .*got 1e\+308$'):
        scenario_from_dict(with_(valid(), 'sensing', {'noise_std': 1e308}))


def test_message_of_a_huge_or_deeply_nested_value_is_one_short_line():
    nested = 1.0
    for _ in range(5000):
        nested = [nested]
    for value in (nested, list(range(10**5)), 'x' * 10**5, {str(k): k for k in range(1000)}):
        with pytest.raises(ScenarioError) as info:
            scenario_from_dict(with_(valid(), 'duration', value))
        message = str(info.value)
        assert message.startswith('<dict>: duration: must be a finite number > 0, got ')
        assert '\n' not in message and len(message) < 300, message[:400]


def test_load_scenario_refuses_binary_and_too_deep_files(tmp_path):
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'name: x\n\xff\xfe\x00\x81garbage')
    with pytest.raises(ScenarioError, match=re.escape(f'{binary}: not a text file (not UTF-8 at byte 8)')):
        load_scenario(binary)
    deep = tmp_path / 'deep.yaml'
    deep.write_text('name: ' + '[' * 5000 + ']' * 5000 + '\n')
    with pytest.raises(ScenarioError, match='nested too deeply|maximum nesting depth'):   # PyYAML's or libyaml's limit
        load_scenario(deep)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    with pytest.raises(ScenarioError, match=re.escape(f'{empty}: <top level>: must be a mapping, got None')):
        load_scenario(empty)
    with pytest.raises(ScenarioError, match='cannot read the scenario file: Is a directory'):
        load_scenario(tmp_path)
