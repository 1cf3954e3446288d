"""The benchmark ring (formation_core.ring) is a valid scenario: a regular m-gon of side 1 m."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from formation_core.ring import ring_scenario_data, ring_start
from formation_core.scenario import load_scenario


@pytest.mark.parametrize('m', [3, 6, 40])
def test_the_ring_loads_and_its_unjittered_start_has_side_1(m, tmp_path):
    path = tmp_path / 'ring.yaml'
    path.write_text(yaml.safe_dump(ring_scenario_data(m, 2.0, 20.0, jitter_m=0.0)))
    sc = load_scenario(path)
    assert sc.size == m and sc.rates.control_hz == 20.0 and sc.stale_timeout == 1.0
    start = np.array([r.initial_position for r in sc.robots])
    sides = np.linalg.norm(start - np.roll(start, -1, axis=0), axis=1)
    np.testing.assert_allclose(sides, 1.0, atol=1e-12)


def test_the_jitter_is_seeded_and_bounded():
    base = ring_start(10, jitter_m=0.0)
    a, b, c = ring_start(10, seed=1), ring_start(10, seed=1), ring_start(10, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 0 < np.max(np.abs(a - base)) <= 0.05


def test_slow_rates_get_a_stable_gain_and_a_longer_stale_timeout():
    data = ring_scenario_data(5, 1.0, 1.0)
    assert data['robot_model']['tracking_gain'] == 1.0 and data['stale_timeout'] == 5.0
