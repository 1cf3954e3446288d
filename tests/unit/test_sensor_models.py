"""Imperfect sensing: the ideal default, noise, range-dependent detection, field of view, latency."""

import numpy as np
import pytest

from formation_core.sensing import sensing_adjacency
from formation_core.sensor_models import DelayLine, SensorModel

X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]])
RANGES = np.array([2.5, 1.5, 2.5, 3.5])


def test_default_is_the_papers_ideal_threshold():
    model = SensorModel()
    assert model.ideal
    adj, sensed = model.sense(X, RANGES, np.random.default_rng(0))
    np.testing.assert_array_equal(adj, sensing_adjacency(X, RANGES))
    np.testing.assert_array_equal(sensed, np.broadcast_to(X, (4, 4, 2)))


def test_noise_has_the_stated_std_and_grows_with_range():
    model = SensorModel(noise_std=0.01, noise_std_per_m=0.02)
    rng = np.random.default_rng(1)
    samples = np.array([model.sense(X, RANGES, rng)[1][0, 2] for _ in range(4000)])  # robot 0 sees 2 at 2 m
    np.testing.assert_allclose(samples.mean(axis=0), X[2], atol=3e-3)
    np.testing.assert_allclose(samples.std(axis=0), 0.01 + 0.02 * 2.0, rtol=0.05)


def test_detection_probability_falls_linearly_with_range():
    model = SensorModel(p_near=1.0, p_far=0.2)
    rng = np.random.default_rng(2)
    hits = np.mean([model.sense(X, RANGES, rng)[0][0, 2] for _ in range(4000)])   # r / delta = 2 / 2.5
    assert abs(hits - (1.0 + (0.2 - 1.0) * 0.8)) < 0.03
    never = SensorModel(p_near=0.0, p_far=0.0)
    assert not never.sense(X, RANGES, rng)[0].any()


def test_detections_never_exceed_the_range():
    model = SensorModel(noise_std=0.5, p_near=0.9, p_far=0.5)
    rng = np.random.default_rng(3)
    ideal = sensing_adjacency(X, RANGES)
    for _ in range(200):
        adj, _ = model.sense(X, RANGES, rng)
        assert not np.any(adj & ~ideal)


def test_field_of_view_uses_headings():
    model = SensorModel(fov=np.pi / 2)                # +-45 degrees
    headings = np.array([0.0, np.pi, 0.0, 0.0])     # robot 0 looks along +x, robot 1 back along -x
    adj, _ = model.sense(X, np.full(4, 10.0), np.random.default_rng(0), headings)
    assert adj[0, 1] and not adj[0, 2] and not adj[0, 3]
    assert adj[1, 0] and adj[1, 3]
    with pytest.raises(ValueError, match='headings'):
        model.sense(X, RANGES, np.random.default_rng(0))


def test_same_seed_same_sensing_events():
    model = SensorModel(noise_std=0.05, p_near=0.9, p_far=0.3)
    a = [model.sense(X, RANGES, r)[0] for r in [np.random.default_rng(7)] * 20]
    b = [model.sense(X, RANGES, r)[0] for r in [np.random.default_rng(7)] * 20]
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_delay_line_returns_the_world_latency_ago():
    line = DelayLine(0.1)
    assert line.delayed(0.0) is None
    for k in range(10):
        line.push(0.05 * k, k)
    assert line.delayed(0.47) == 7                   # the newest sample at or before 0.37 s (0.35 s)
    assert DelayLine(0.0).delayed(1.0) is None


@pytest.mark.parametrize('field, value', [('noise_std', -1.0), ('p_near', 1.5), ('p_far', float('nan')),
                                          ('fov', 0.0), ('latency', -0.1)])
def test_invalid_sensor_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SensorModel(**{field: value})
