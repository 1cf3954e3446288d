"""Imperfect sensing: the ideal default, noise, range-dependent detection, field of view, latency."""

import numpy as np
import pytest

from formation_core.sensing import sensing_adjacency
from formation_core.keyed_random import KeyedDraws
from formation_core.sensor_models import DelayLine, SensingStage, SensorModel

X = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]])
RANGES = np.array([2.5, 1.5, 2.5, 3.5])


def test_default_is_the_papers_ideal_threshold():
    model = SensorModel()
    assert model.ideal
    adj, sensed = model.sense(X, RANGES, KeyedDraws(0))
    np.testing.assert_array_equal(adj, sensing_adjacency(X, RANGES))
    np.testing.assert_array_equal(sensed, np.broadcast_to(X, (4, 4, 2)))


def test_noise_has_the_stated_std_and_grows_with_range():
    model = SensorModel(noise_std=0.01, noise_std_per_m=0.02)
    draws = KeyedDraws(1)
    samples = np.array([model.sense(X, RANGES, draws, k)[1][0, 2] for k in range(4000)])  # robot 0 sees 2 at 2 m
    np.testing.assert_allclose(samples.mean(axis=0), X[2], atol=3e-3)
    np.testing.assert_allclose(samples.std(axis=0), 0.01 + 0.02 * 2.0, rtol=0.05)


def test_detection_probability_falls_linearly_with_range():
    model = SensorModel(p_near=1.0, p_far=0.2)
    draws = KeyedDraws(2)
    hits = np.mean([model.sense(X, RANGES, draws, k)[0][0, 2] for k in range(4000)])   # r / delta = 2 / 2.5
    assert abs(hits - (1.0 + (0.2 - 1.0) * 0.8)) < 0.03
    never = SensorModel(p_near=0.0, p_far=0.0)
    assert not never.sense(X, RANGES, draws)[0].any()


def test_detections_never_exceed_the_range():
    model = SensorModel(noise_std=0.5, p_near=0.9, p_far=0.5)
    draws = KeyedDraws(3)
    ideal = sensing_adjacency(X, RANGES)
    for k in range(200):
        adj, _ = model.sense(X, RANGES, draws, k)
        assert not np.any(adj & ~ideal)


def test_field_of_view_uses_headings():
    model = SensorModel(fov=np.pi / 2)                # +-45 degrees
    headings = np.array([0.0, np.pi, 0.0, 0.0])     # robot 0 looks along +x, robot 1 back along -x
    adj, _ = model.sense(X, np.full(4, 10.0), KeyedDraws(0), headings=headings)
    assert adj[0, 1] and not adj[0, 2] and not adj[0, 3]
    assert adj[1, 0] and adj[1, 3]
    with pytest.raises(ValueError, match='headings'):
        model.sense(X, RANGES, KeyedDraws(0))


def test_same_seed_same_sensing_events():
    model = SensorModel(noise_std=0.05, p_near=0.9, p_far=0.3)
    a = [model.sense(X, RANGES, KeyedDraws(7), k)[0] for k in range(20)]
    b = [model.sense(X, RANGES, KeyedDraws(7), k)[0] for k in range(20)]
    np.testing.assert_array_equal(np.array(a), np.array(b))
    c = [model.sense(X, RANGES, KeyedDraws(8), k)[0] for k in range(20)]
    assert not np.array_equal(np.array(a), np.array(c))


def test_a_draw_depends_only_on_its_pair_and_round_not_on_the_draws_before():
    """What robot i measures of robot j at a round is a function of (seed, stamp, i, j): a stage
    that starts at round k (a restarted sensor), or senses a team without some robot, or in
    another order, draws the same numbers for the pairs they share."""
    model = SensorModel(noise_std=0.05, p_near=0.95, p_far=0.4)
    x = np.random.default_rng(0).uniform(-2.0, 2.0, (8, 2))
    ids = np.array([3, 9, 4, 17, 5, 11, 2, 8])
    stamps = [k * 50_000_000 for k in range(12)]
    full = SensingStage(model, np.full(8, 3.0), 21, ids=ids)
    runs = [full.sense(0.05 * k, x, np.zeros(8), stamp_ns=s)[:2] for k, s in enumerate(stamps)]
    late = SensingStage(model, np.full(8, 3.0), 21, ids=ids)                       # restarted at round 7
    for k in range(7, 12):
        adj, measured, _ = late.sense(0.05 * k, x, np.zeros(8), stamp_ns=stamps[k])
        np.testing.assert_array_equal(adj, runs[k][0])
        np.testing.assert_array_equal(measured[adj], runs[k][1][adj])
    keep = np.array([0, 2, 3, 5, 6])[::-1]                                         # fewer robots, reversed
    part = SensingStage(model, np.full(5, 3.0), 21, ids=ids[keep])
    adj, measured, _ = part.sense(0.0, x[keep], np.zeros(5), stamp_ns=stamps[0])
    np.testing.assert_array_equal(adj, runs[0][0][np.ix_(keep, keep)])
    np.testing.assert_array_equal(measured[adj], runs[0][1][np.ix_(keep, keep)][adj])
    assert not np.array_equal(runs[1][1][runs[1][0]], runs[2][1][runs[2][0]])     # the rounds differ


def test_keyed_draws_are_uniform_and_normal():
    from scipy import stats

    draws = KeyedDraws(5)
    observers, targets = np.repeat(np.arange(60), 60), np.tile(np.arange(60), 60)
    u = draws.uniform(123_000_000, observers, targets, 0)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u, 'uniform').pvalue > 1e-3
    z = draws.normal(123_000_000, observers, targets, 3)
    for col in range(3):
        assert stats.kstest(z[:, col], 'norm').pvalue > 1e-3
    assert np.abs(np.corrcoef(z.T) - np.eye(3)).max() < 0.05
    assert abs(np.corrcoef(u, draws.uniform(173_000_000, observers, targets, 0))[0, 1]) < 0.05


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
