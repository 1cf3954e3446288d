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
