"""formation_core.validation: a non-finite state is refused with an error naming the quantity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_core.validation import NonFiniteState, require_finite


def test_finite_values_come_back_as_float_arrays_of_the_same_shape():
    x = np.arange(6.0).reshape(3, 2)
    out = require_finite('positions', x)
    assert out is x                                      # no copy of a float64 array
    np.testing.assert_array_equal(require_finite('ids', [1, 2, 3]), [1.0, 2.0, 3.0])
    assert require_finite('ids', [1, 2, 3]).dtype == np.float64
    assert require_finite('s0', 2.5).shape == () and float(require_finite('s0', 2.5)) == 2.5
    assert require_finite('flags', [True, False]).tolist() == [1.0, 0.0]
    assert require_finite('empty', []).shape == (0,)
    assert require_finite('huge but finite', 1.7976931348623157e308) == 1.7976931348623157e308


def test_input_is_not_mutated():
    x = np.array([[1.0, math.nan]])
    with pytest.raises(NonFiniteState):
        require_finite('x', x)
    assert math.isnan(x[0, 1]) and x[0, 0] == 1.0


@pytest.mark.parametrize('value, index, bad', [
    (np.array([[0.0, 1.0], [math.nan, 2.0], [math.inf, 3.0]]), (1, 0), math.nan),
    ([0.0, -math.inf], (1,), -math.inf),
    (np.float64('inf'), (), math.inf),
    (math.nan, (), math.nan),
])
def test_non_finite_raises_naming_the_quantity_where_and_what(value, index, bad):
    with pytest.raises(NonFiniteState) as info:
        require_finite('robot 3 reference', value)
    exc = info.value
    assert isinstance(exc, ValueError)
    assert exc.name == 'robot 3 reference' and exc.index == index
    assert (math.isnan(exc.value) and math.isnan(bad)) or exc.value == bad
    message = str(exc)
    assert message.startswith('robot 3 reference must be finite')
    if index:
        assert f'at index {list(index)}' in message


def test_message_counts_the_bad_elements():
    with pytest.raises(NonFiniteState, match=r'^positions must be finite: 2 of 6 values are NaN or infinite, '
                                             r'the first at index \[0, 1\]: inf$'):
        require_finite('positions', [[0.0, math.inf, 0.0], [0.0, 0.0, math.nan]])
    with pytest.raises(NonFiniteState, match=r'^s0 must be finite, got nan$'):
        require_finite('s0', math.nan)


@pytest.mark.parametrize('value', ['abc', None, [1.0, [2.0]], 1 + 2j, np.array([1j]), 10**400, {'x': 1}])
def test_not_numeric_raises_naming_the_quantity(value):
    with pytest.raises(NonFiniteState, match=r'^leader position must be numeric, got ') as info:
        require_finite('leader position', value)
    assert info.value.name == 'leader position' and info.value.index is None


def test_simulate_refuses_a_non_finite_state_with_its_name():
    """A state that goes non-finite (here a NaN start, which no scenario file can give) is named, not propagated."""
    import pathlib

    from formation_core.scenario import load_scenario
    from formation_core.simulate import simulate

    config = pathlib.Path(__file__).resolve().parents[2] / 'config'
    scenario = load_scenario(config / 'triangle.yaml')
    start = scenario.initial_positions.copy()
    start[1, 0] = np.nan
    with pytest.raises(NonFiniteState, match=r'robot positions at t = 0\.000 s'):
        simulate(scenario, duration=1.0, initial_positions=start)


# --- configuration: one checker, one home for each default and rule ---------------------------

def test_checker_errors_name_source_path_rule_and_value():
    from formation_core.validation import Checker, FieldError

    class FileError(FieldError):
        pass

    ck = Checker('spec.yaml', FileError)
    with pytest.raises(FileError) as info:
        ck.positive(-1.5, 'robots[2].sensing_range')
    assert str(info.value) == 'spec.yaml: robots[2].sensing_range: must be a finite number > 0, got -1.5'
    exc = info.value
    assert (exc.source, exc.path, exc.rule, exc.value, exc.shown) == (
        'spec.yaml', 'robots[2].sensing_range', 'must be a finite number > 0', -1.5, True)
    with pytest.raises(FileError, match=r"^spec.yaml: seeds: must be an integer >= 1, got True$"):
        ck.integer(True, 'seeds', 1)
    with pytest.raises(FileError, match=r'^spec.yaml: <top level>: must be a mapping, got \[1\]$'):
        ck.mapping([1], '', ('name',))
    with pytest.raises(FileError, match=r'^spec.yaml: a.b: unknown key \(allowed here: c\)$'):
        ck.mapping({'b': 1}, 'a', ('c',))
    with pytest.raises(FieldError, match=r'^x\[1\]: must be a finite number >= 0, got -1$'):
        Checker().numbers([0, -1], 'x', Checker().non_negative)
    with pytest.raises(FileError, match=r'^spec.yaml: law.gain: must be a finite number > 0, got 0$'):
        try:
            Checker().positive(0, 'gain')
        except FieldError as value_error:
            raise ck.within('law', value_error) from None


def test_long_values_are_shortened_in_messages():
    from formation_core.validation import Checker, FieldError

    with pytest.raises(FieldError) as info:
        Checker('f').number(list(range(10_000)), 'x')
    assert len(str(info.value)) < 120 and '...' in str(info.value)


def test_a_robot_model_has_one_set_of_defaults():
    from formation_core import defaults as D
    from formation_core.models import RobotModel, validate_robot_model

    model = validate_robot_model('double_integrator', control_hz=20.0, dimension=2)
    plain = RobotModel('double_integrator')
    for m in (model, plain):
        assert (m.tracking_gain, m.max_speed, m.max_accel, m.look_ahead, m.max_turn_rate) == (
            D.DEFAULT_TRACKING_GAIN, D.DEFAULT_MAX_SPEED, D.DEFAULT_MAX_ACCEL, D.DEFAULT_LOOK_AHEAD,
            D.DEFAULT_MAX_TURN_RATE)
        assert m.damping == D.critical_damping(D.DEFAULT_TRACKING_GAIN) == 2.0 * D.DEFAULT_TRACKING_GAIN
    assert validate_robot_model('double_integrator', 3.0, control_hz=20.0, dimension=2).damping == 6.0
    assert validate_robot_model('perfect', control_hz=50.0, dimension=3).tracking_gain == 50.0   # k dt = 1


@pytest.mark.parametrize('kwargs, field, rule', [
    ({'type': 'bicycle'}, 'type', 'must be one of single_integrator, double_integrator, unicycle, perfect'),
    ({'type': 'unicycle', 'dimension': 3}, 'type', 'a unicycle is planar'),
    ({'tracking_gain': -1.0}, 'tracking_gain', 'must be a finite number > 0'),
    ({'max_speed': True}, 'max_speed', 'must be a finite number > 0'),
    ({'max_speed': 2e3}, 'max_speed', 'must be <= 1000 m/s (bound on what is physically meaningful)'),
    ({'damping': 0.0}, 'damping', 'must be a finite number > 0'),
    ({'look_ahead': 1e-4}, 'look_ahead', 'must be >= 0.001 m'),
    ({'tracking_gain': 25.0, 'type': 'single_integrator'}, 'tracking_gain', 'must be <= 1 for a stable Euler'),
    ({'damping': 50.0}, 'damping', 'must be < 4 for a stable plant step (dt = 1 / control_hz = 0.05 s)'),
    ({'tracking_gain': 30.0}, 'tracking_gain', 'must be < 4 for a stable plant step'),
])
def test_robot_model_rules_name_field_rule_and_value(kwargs, field, rule):
    from formation_core.models import validate_robot_model
    from formation_core.validation import FieldError

    args = {'type': 'double_integrator', 'control_hz': 20.0, 'dimension': 2, **kwargs}
    with pytest.raises(FieldError) as info:
        validate_robot_model(**args)
    assert info.value.path == field and rule in info.value.rule, str(info.value)
    assert str(info.value).startswith(f'{field}: ')
    if info.value.shown:
        assert info.value.value == kwargs[field]


def test_the_scenario_reports_the_core_rule_under_its_field_path():
    import pathlib

    import yaml

    from formation_core.models import validate_robot_model
    from formation_core.scenario import ScenarioError, load_scenario, scenario_from_dict
    from formation_core.validation import FieldError

    config = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'triangle.yaml'
    data = yaml.safe_load(config.read_text())
    data['robots'][1]['robot_model'] = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0,
                                        'damping': 90.0}
    with pytest.raises(ScenarioError) as scenario_error:
        scenario_from_dict(data, 'triangle.yaml')
    with pytest.raises(FieldError) as core_error:
        validate_robot_model('double_integrator', 2.0, 1.0, 90.0, control_hz=load_scenario(config).rates.control_hz,
                             dimension=data['dimension'], rate_name='rates.control_hz')
    assert str(scenario_error.value) == f'triangle.yaml: robots[1].robot_model.{core_error.value}'


def test_laws_and_sensing_take_their_defaults_from_one_place():
    from formation_core import defaults as D
    from formation_core.models import GRADIENT_LAW, IDEAL_SENSING, validate_law, validate_sensing
    from formation_core.potentials import SocialPotential
    from formation_core.sensor_models import SensorModel
    from formation_core.validation import FieldError

    assert validate_law() is GRADIENT_LAW
    law = validate_law('social_potential', spacing=2.0)
    assert law.potential.repulsion_width == D.default_repulsion_width(2.0) == 1.0
    plain = SocialPotential(spacing=2.0)
    for pot in (law.potential, plain):
        assert (pot.gain, pot.taper, pot.leader_gain) == (D.DEFAULT_POTENTIAL_GAIN, D.DEFAULT_POTENTIAL_TAPER,
                                                          D.DEFAULT_POTENTIAL_LEADER_GAIN)
    assert validate_law('social_potential').potential.spacing == D.DEFAULT_POTENTIAL_SPACING
    with pytest.raises(FieldError, match=r"^spacing: is only for the 'social_potential' law$"):
        validate_law('gradient', spacing=1.0)
    with pytest.raises(FieldError, match=r'^taper: must be a number in \(0, 1\)'):
        validate_law('social_potential', spacing=1.0, taper=1.0)
    sensing = validate_sensing()
    assert sensing.seed == IDEAL_SENSING.seed == D.DEFAULT_SEED and sensing.model.ideal
    for name in ('noise_std', 'noise_std_per_m', 'p_near', 'p_far', 'fov', 'latency'):
        assert getattr(sensing.model, name) == getattr(SensorModel(), name) == getattr(D, f'DEFAULT_{name.upper()}')
    with pytest.raises(FieldError, match=r'^noise_std: must be <= range 2 = 2 m .*, got 3$'):
        validate_sensing(noise_std=3, max_range=2.0, range_name='range 2')
    with pytest.raises(FieldError, match=r'^p_far: must be a probability in \[0, 1\], got 1.5$'):
        validate_sensing(p_far=1.5)
