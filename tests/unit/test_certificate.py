"""Unit tests of formation_core.certificate: Section 3.1's sufficient condition for global keeping."""

import numpy as np
import pytest

from formation_core.certificate import global_keeping_certificate
from formation_core.formation import (
    Formation,
    formation_from_positions,
    formation_value,
    pair_distances,
    regular_polygon,
    regular_polygon_positions,
)
from formation_core.paths import StraightLine
from formation_core.scenario import LeaderSpec, Rates, RobotModel, RobotSpec, Scenario
from formation_core.sensing import GraphClass, mutually_sensed_pairs
from formation_core.simulate import simulate


def make_scenario(formation: Formation, positions: np.ndarray, ranges: np.ndarray, c: float,
                  model: str = 'perfect') -> Scenario:
    """A Scenario from its dataclasses (straight leader path, 20 Hz), robot k has id k."""
    m, n = positions.shape
    robots = tuple(RobotSpec(id=k, initial_position=positions[k].copy(), sensing_range=float(ranges[k]),
                             alpha=1.0) for k in range(m))
    path = StraightLine(start=np.zeros(n), direction=np.eye(n)[0])
    return Scenario(
        name='unit', dimension=n, robots=robots, formation=formation,
        leader=LeaderSpec(path=path, s0_initial=0.0, c0=0.2, alpha0=0.5), c=c,
        robot_model=RobotModel(type=model, tracking_gain=2.0, max_speed=1.0),
        rates=Rates(control_hz=20.0, leader_hz=20.0, sensor_hz=20.0, monitor_hz=1.0),
        duration=20.0, stale_timeout=1.0)


# --- margins by hand ------------------------------------------------------------------------

def test_two_robot_margins_by_hand():
    # One pair a = 1, w = 1 at distance 1.5: F0 = (2.25 - 1)^2 = 1.5625, eps = sqrt(1 + 1.25) = 1.5.
    form = formation_from_positions(np.array([[0.0, 0.0], [1.0, 0.0]]))
    x = np.array([[0.0, 0.0], [1.5, 0.0]])
    ranges = np.array([3.0, 2.0])
    cert = global_keeping_certificate(x, form, ranges)
    assert cert.holds
    np.testing.assert_allclose(cert.initial_value, 1.5625, rtol=1e-14)
    np.testing.assert_array_equal(cert.pairs, [[0, 1]])
    np.testing.assert_allclose(cert.bound, [1.5], rtol=1e-14)
    np.testing.assert_allclose(cert.allowed, [2.0], rtol=1e-14)
    np.testing.assert_allclose(cert.margin, [0.5], rtol=1e-13)
    # A tracking bound rho eats 2 rho of the smaller range.
    cert = global_keeping_certificate(x, form, ranges, tracking_bound=0.1)
    assert cert.holds
    np.testing.assert_allclose(cert.allowed, [1.8], rtol=1e-14)
    np.testing.assert_allclose(cert.margin, [0.3], rtol=1e-12)
    cert = global_keeping_certificate(x, form, ranges, tracking_bound=0.3)
    assert not cert.holds
    np.testing.assert_allclose(cert.margin, [-0.1], rtol=1e-11)
    # The condition is strict: margin exactly 0 does not hold.
    assert not global_keeping_certificate(x, form, np.array([1.5, 1.5])).holds


def test_three_robot_margins_by_hand():
    # Pairs (0,1) w=2 a=1, (1,2) w=0.5 a=2, (0,2) w=0 (ignored); leader term on robot 2.
    form = Formation(pairs=np.array([[0, 1], [1, 2], [0, 2]]), weights=np.array([2.0, 0.5, 0.0]),
                     distances=np.array([1.0, 2.0, 1.0]), leader_weights=np.array([0.0, 0.0, 1.0]),
                     leader_distances=np.array([0.0, 0.0, 1.0]))
    x = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    # F0 = 2 (1 - 1)^2 + 0.5 (9 - 4)^2 + 1 (10 - 1)^2 = 12.5 + 81 = 93.5
    cert = global_keeping_certificate(x, form, np.array([4.0, 10.0, 4.5]), tracking_bound=0.25)
    np.testing.assert_allclose(cert.initial_value, 93.5, rtol=1e-14)
    np.testing.assert_allclose(formation_value(x, form), 93.5, rtol=1e-14)
    np.testing.assert_array_equal(cert.pairs, [[0, 1], [1, 2]])
    # eps_01 = sqrt(1 + sqrt(93.5 / 2)) = 2.79954, eps_12 = sqrt(4 + sqrt(93.5 / 0.5)) = 4.20414.
    np.testing.assert_allclose(cert.bound, [2.7995351695573807, 4.2041401417147535], rtol=1e-13)
    # allowed = min(delta_i, delta_j) - 2 rho: 4 - 0.5 and 4.5 - 0.5.
    np.testing.assert_allclose(cert.allowed, [3.5, 4.0], rtol=1e-14)
    np.testing.assert_allclose(cert.margin, [3.5 - 2.7995351695573807, 4.0 - 4.2041401417147535], rtol=1e-12)
    assert not cert.holds  # pair (1, 2) may drift out of robot 2's range
    # With robot 2's range 6, both margins are positive.
    assert global_keeping_certificate(x, form, np.array([4.0, 10.0, 6.0]), tracking_bound=0.25).holds


def test_three_robot_margins_hold():
    form = Formation(pairs=np.array([[0, 1], [1, 2]]), weights=np.array([2.0, 0.5]),
                     distances=np.array([1.0, 2.0]), leader_weights=np.zeros(3), leader_distances=np.zeros(3))
    x = np.array([[0.0, 0.0], [1.1, 0.0], [1.1, 2.1]])
    cert = global_keeping_certificate(x, form, np.array([3.0, 3.0, 3.0]))
    f0 = 2.0 * (1.21 - 1.0) ** 2 + 0.5 * (4.41 - 4.0) ** 2
    np.testing.assert_allclose(cert.initial_value, f0, rtol=1e-12)
    np.testing.assert_allclose(cert.bound, np.sqrt([1.0 + np.sqrt(f0 / 2.0), 4.0 + np.sqrt(f0 / 0.5)]), rtol=1e-12)
    assert cert.holds
    assert np.all(cert.margin > 0.0)


def test_certificate_on_target_shape():
    # On the target shape F0 = 0, eps_ij = a_ij: holds iff every a_ij < min(delta_i, delta_j).
    form = regular_polygon(6, 1.0, 'all')
    x = regular_polygon_positions(6, 1.0)
    cert = global_keeping_certificate(x, form, np.full(6, 2.1))
    np.testing.assert_allclose(cert.initial_value, 0.0, atol=1e-25)
    np.testing.assert_allclose(cert.bound, form.distances, rtol=1e-6)
    assert cert.holds
    assert not global_keeping_certificate(x, form, np.full(6, 1.9)).holds


def test_certificate_rejects_negative_tracking_bound():
    form = regular_polygon(3, 1.0, 'all')
    with pytest.raises(ValueError, match='tracking_bound'):
        global_keeping_certificate(regular_polygon_positions(3, 1.0), form, np.full(3, 2.0), tracking_bound=-0.1)


def test_bound_holds_along_any_descent():
    # eps_ij bounds |x_i - x_j| wherever F <= F0: check on random points with F <= F0.
    form = regular_polygon(4, 1.0, 'all', leader_weight=0.3)
    rng = np.random.default_rng(501)
    x0 = regular_polygon_positions(4, 1.0) + rng.normal(scale=0.3, size=(4, 2))
    cert = global_keeping_certificate(x0, form, np.full(4, 10.0))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=20000)
    rot = np.stack([np.stack([np.cos(angle), -np.sin(angle)], -1), np.stack([np.sin(angle), np.cos(angle)], -1)], -2)
    shape = np.einsum('tab,mb->tma', rot, regular_polygon_positions(4, 1.0))
    pts = shape + rng.normal(size=(20000, 4, 2)) * rng.uniform(0.0, 0.6, size=(20000, 1, 1))
    inside = formation_value(pts, form) <= cert.initial_value
    assert 1000 < inside.sum() < 19000
    assert np.all(pair_distances(pts[inside], form) <= cert.bound)


# --- the certificate against the batch simulator ---------------------------------------------

HEXAGON = regular_polygon(6, 1.0, 'all')


def random_start(seed: int):
    """A perturbed hexagon (side 1) with random per-robot ranges; about half of these hold."""
    rng = np.random.default_rng(seed)
    shape = regular_polygon_positions(6, 1.0, rotation=rng.uniform(0.0, 2.0 * np.pi))
    start = shape + rng.normal(scale=rng.uniform(0.02, 0.2), size=(6, 2))
    ranges = rng.uniform(2.2, 3.5, size=6)
    return start, ranges


def test_certificate_keeps_every_pair_sensed_under_perfect_tracking():
    held = 0
    seeds = range(520, 540)
    for seed in seeds:
        start, ranges = random_start(seed)
        cert = global_keeping_certificate(start, HEXAGON, ranges)
        if not cert.holds:
            continue
        held += 1
        result = simulate(make_scenario(HEXAGON, start, ranges, c=0.1), duration=20.0, perfect_tracking=True)
        assert np.all(mutually_sensed_pairs(result.adjacency, HEXAGON)), seed
        assert np.all(result.graph_class == int(GraphClass.GLOBAL))
        f = result.formation_value_reference
        assert np.all(np.diff(f) <= 1e-12 * f[0])
        # Every reference pair distance stays within its eps_ij.
        x_tilde = result.references - result.leader[:, None, :]
        assert np.all(pair_distances(x_tilde, HEXAGON) <= cert.bound * (1.0 + 1e-12))
    assert held >= 5, held  # the generator must exercise the certificate


def test_certificate_with_observed_tracking_bound_single_integrator():
    # A posteriori: with rho = the run's observed max tracking error, a holding certificate
    # means the true positions never leave mutual range.
    held = 0
    lagged = 0
    for seed in range(540, 556):
        start, ranges = random_start(seed)
        if not global_keeping_certificate(start, HEXAGON, ranges).holds:
            continue
        result = simulate(make_scenario(HEXAGON, start, ranges, c=0.1, model='single_integrator'), duration=20.0)
        rho = float(result.tracking_error.max())
        lagged += rho > 1e-3
        cert = global_keeping_certificate(start, HEXAGON, ranges, tracking_bound=rho)
        if not cert.holds:
            continue
        held += 1
        assert np.all(mutually_sensed_pairs(result.adjacency, HEXAGON)), seed
        # True pair distances stay within eps_ij + 2 rho.
        x_true = result.positions - result.leader[:, None, :]
        assert np.all(pair_distances(x_true, HEXAGON) <= cert.bound + 2.0 * rho + 1e-12)
    assert held >= 3, held
    assert lagged >= 1, lagged
