"""Unit tests of formation_core.reference: local terms, the curvature bound and the bounded step."""

import numpy as np
import pytest

from formation_core.formation import (
    Formation,
    formation_from_positions,
    formation_gradient,
    formation_value,
    regular_polygon,
)
from formation_core.reference import (
    LocalTerms,
    advance_references,
    curvature_bound,
    local_value_and_gradient,
    path_rate,
    terms_for_robot,
)


def full_terms(y: np.ndarray, form: Formation) -> LocalTerms:
    """Full sensing with perfect tracking: every robot senses every partner at its reference."""
    m, n = y.shape
    return LocalTerms(
        others=np.broadcast_to(y, (m, m, n)),
        weights=form.weight_matrix(),
        distances=form.distance_matrix(),
        leader_weights=form.leader_weights,
        leader_distances=form.leader_distances,
    )


def random_3d_formation(seed: int) -> Formation:
    rng = np.random.default_rng(seed)
    targets = rng.normal(size=(5, 3))
    weights = rng.uniform(0.5, 2.0, size=10)
    return formation_from_positions(targets, weight=weights, leader_weight=rng.uniform(0.0, 1.5, size=5))


FORMATIONS = {
    'triangle_example_2_1': (lambda: regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0), 2),
    'hexagon_all': (lambda: regular_polygon(6, 1.0, 'all'), 2),
    'hexagon_ring': (lambda: regular_polygon(6, 1.0, 'ring'), 2),
    'random_3d_leader': (lambda: random_3d_formation(5), 3),
    'pentagon_3d_pairs_only': (lambda: regular_polygon(5, 1.0, 'all', dimension=3), 3),
}


def numerical_hessian(x: np.ndarray, form: Formation, h: float) -> np.ndarray:
    """``(m, n, m, n)`` Hessian of F by central differences of the analytic gradient (oracle)."""
    m, n = x.shape
    hess = np.zeros((m, n, m, n))
    for j in range(m):
        for b in range(n):
            xp, xm = x.copy(), x.copy()
            xp[j, b] += h
            xm[j, b] -= h
            hess[:, :, j, b] = (formation_gradient(xp, form) - formation_gradient(xm, form)) / (2.0 * h)
    return hess


def block_row_sums(hess: np.ndarray) -> np.ndarray:
    """``(m,)`` sum over j of the spectral norms of the (i, j) blocks."""
    m = hess.shape[0]
    return np.array([sum(np.linalg.norm(hess[i, :, j, :], ord=2) for j in range(m)) for i in range(m)])


# --- local terms ----------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_local_gradient_with_full_sensing_equals_formation_gradient(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(101)
    for _ in range(20):
        y = rng.normal(scale=2.0, size=(form.size, n))
        value, grad = local_value_and_gradient(y, full_terms(y, form))
        np.testing.assert_allclose(grad, formation_gradient(y, form), rtol=1e-12, atol=1e-12)
        # f_i by a loop oracle: robot i's pair terms and its leader term.
        expected = np.zeros(form.size)
        for i in range(form.size):
            others, w, a = form.partners(i)
            expected[i] = sum(wk * (np.sum((y[i] - y[k]) ** 2) - ak**2) ** 2 for k, wk, ak in zip(others, w, a))
            expected[i] += form.leader_weights[i] * (y[i] @ y[i] - form.leader_distances[i] ** 2) ** 2
        np.testing.assert_allclose(value, expected, rtol=1e-12, atol=1e-14)
        # Every pair term appears in two robots' f_i, every leader term in one.
        leader_part = np.sum(form.leader_weights * (np.sum(y**2, axis=1) - form.leader_distances**2) ** 2)
        np.testing.assert_allclose(value.sum(), 2.0 * formation_value(y, form) - leader_part, rtol=1e-11)


def test_local_gradient_matches_finite_differences_of_local_value():
    form = random_3d_formation(6)
    rng = np.random.default_rng(102)
    y = rng.normal(size=(5, 3))
    terms = LocalTerms(others=rng.normal(size=(5, 5, 3)),
                       weights=form.weight_matrix() * (rng.random((5, 5)) < 0.6),
                       distances=form.distance_matrix(), leader_weights=form.leader_weights,
                       leader_distances=form.leader_distances)
    _, grad = local_value_and_gradient(y, terms)
    h = 1e-6
    fd = np.zeros_like(y)
    for b in range(3):
        e = np.zeros(3)
        e[b] = h
        vp, _ = local_value_and_gradient(y + e, terms)
        vm, _ = local_value_and_gradient(y - e, terms)
        fd[:, b] = (vp - vm) / (2.0 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-7 * np.abs(grad).max())


def test_unsensed_partner_drops_out():
    form = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)
    rng = np.random.default_rng(103)
    y = rng.normal(size=(3, 2))
    terms = full_terms(y, form)
    w = terms.weights.copy()
    w[0, 2] = 0.0  # robot 0 does not sense robot 2
    value, grad = local_value_and_gradient(y, LocalTerms(terms.others, w, terms.distances,
                                                         terms.leader_weights, terms.leader_distances))
    d = y[0] - y[1]
    expected = 4.0 * (d @ d - 1.0) * d + 4.0 * (y[0] @ y[0] - 1.0 / 3.0) * y[0]
    np.testing.assert_allclose(grad[0], expected, rtol=1e-12)
    np.testing.assert_allclose(grad[1:], formation_gradient(y, form)[1:], rtol=1e-12)
    np.testing.assert_allclose(value[0], (d @ d - 1.0) ** 2 + (y[0] @ y[0] - 1.0 / 3.0) ** 2, rtol=1e-12)


def test_terms_for_robot_matches_row_of_full_terms():
    form = random_3d_formation(7)
    rng = np.random.default_rng(104)
    y = rng.normal(size=(5, 3))
    full_v, full_g = local_value_and_gradient(y, full_terms(y, form))
    for i in range(5):
        others, w, a = form.partners(i)
        t = terms_for_robot(w, a, y[others], form.leader_weights[i], form.leader_distances[i])
        v, g = local_value_and_gradient(y[i:i + 1], t)
        np.testing.assert_allclose(v, full_v[i:i + 1], rtol=1e-12)
        np.testing.assert_allclose(g, full_g[i:i + 1], rtol=1e-12, atol=1e-13)


def test_path_rate_is_eq_7():
    alpha = np.array([0.5, 1.0, 2.0])
    rho = np.array([0.0, 0.3, 1.2])
    np.testing.assert_allclose(path_rate(0.8, alpha, rho), 0.8 * np.exp(-alpha * rho), rtol=1e-15)
    np.testing.assert_allclose(path_rate(0.8, alpha, np.zeros(3)), 0.8, rtol=1e-15)


# --- curvature bound ------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_curvature_bound_bounds_numerical_hessian_row_sums(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(111)
    for _ in range(15):
        y = rng.normal(scale=rng.uniform(0.05, 5.0), size=(form.size, n))
        hess = numerical_hessian(y, form, h=1e-6 * (1.0 + np.abs(y).max()))
        full = hess.reshape(form.size * n, form.size * n)
        np.testing.assert_allclose(full, full.T, rtol=1e-5, atol=1e-6 * np.abs(full).max())
        rows = block_row_sums(hess)
        bound = curvature_bound(y, full_terms(y, form))
        assert bound.shape == (form.size,)
        assert np.all(rows <= bound * (1.0 + 1e-6)), (rows, bound)


def test_curvature_bound_is_tight_for_one_stretched_pair():
    # A single pair at |d| > a: Hessian block norm 12|d|^2 - 4a^2 on the diagonal and off it.
    form = formation_from_positions(np.array([[0.0, 0.0], [1.0, 0.0]]))
    y = np.array([[0.0, 0.0], [2.0, 0.0]])
    rows = block_row_sums(numerical_hessian(y, form, h=1e-6))
    expected = 2.0 * (12.0 * 4.0 - 4.0)
    np.testing.assert_allclose(curvature_bound(y, full_terms(y, form)), [expected, expected], rtol=1e-12)
    np.testing.assert_allclose(rows, [expected, expected], rtol=1e-6)


def test_curvature_bound_with_reach_covers_nearby_points():
    # R_i(y, reach) bounds the Hessian row sums wherever each robot is within reach/2 of y
    # (so every pair distance and every |x~_i| changes by at most reach).
    form = random_3d_formation(8)
    rng = np.random.default_rng(112)
    for _ in range(10):
        y = rng.normal(scale=1.5, size=(5, 3))
        reach = rng.uniform(0.1, 2.0)
        bound = curvature_bound(y, full_terms(y, form), reach)
        assert np.all(bound >= curvature_bound(y, full_terms(y, form)))
        for _ in range(5):
            u = rng.normal(size=(5, 3))
            u *= (0.5 * reach * rng.uniform(0.0, 1.0, size=(5, 1))) / np.linalg.norm(u, axis=1, keepdims=True)
            rows = block_row_sums(numerical_hessian(y + u, form, h=1e-6))
            assert np.all(rows <= bound * (1.0 + 1e-6)), (rows, bound)


# --- advance_references ---------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_one_step_never_increases_value_from_far_off_starts(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(121)
    limited_seen = 0
    for _ in range(200):
        y = rng.normal(scale=10.0, size=(form.size, n))
        want = np.full(form.size, 1.0)
        step = advance_references(y, full_terms(y, form), want)
        f0 = formation_value(y, form)
        f1 = formation_value(step.references, form)
        g = formation_gradient(y, form)
        # The descent lemma: F drops by at least 1/2 sum_i h_i |grad_i F|^2 (and never rises).
        decrease = 0.5 * np.sum(step.advanced * np.sum(g**2, axis=1))
        assert f1 <= f0
        assert f1 <= f0 - decrease + 1e-12 * f0
        assert decrease > 0.0
        np.testing.assert_allclose(step.references, y - step.advanced[:, None] * step.gradient, rtol=1e-14)
        np.testing.assert_allclose(step.gradient, g, rtol=1e-12, atol=1e-12 * np.abs(g).max())
        assert np.all(step.advanced <= want)
        assert np.all(step.advanced > 0.0)
        np.testing.assert_array_equal(step.limited, step.advanced < want)
        limited_seen += int(np.all(step.limited))
    assert limited_seen == 200  # 10 m spread with a unit advance: the bound always binds


def test_step_is_stable_at_any_rate_from_very_far():
    form = regular_polygon(6, 1.0, 'all')
    rng = np.random.default_rng(122)
    y = rng.normal(scale=100.0, size=(6, 2))
    values = [formation_value(y, form)]
    for _ in range(300):
        y = advance_references(y, full_terms(y, form), np.full(6, 1e6)).references
        values.append(formation_value(y, form))
    values = np.array(values)
    assert np.all(np.isfinite(values))
    assert np.all(np.diff(values) <= 1e-12 * values[0])
    assert values[-1] < 1e-6 * values[0]


def test_unlimited_step_advances_exactly_path_advance():
    form = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)
    rng = np.random.default_rng(123)
    for _ in range(50):
        y = rng.normal(scale=1.0, size=(3, 2))
        want = rng.uniform(1e-6, 1e-5, size=3)
        step = advance_references(y, full_terms(y, form), want)
        assert not np.any(step.limited)
        np.testing.assert_array_equal(step.advanced, want)
        np.testing.assert_allclose(step.references, y - want[:, None] * formation_gradient(y, form), rtol=1e-14)
        assert formation_value(step.references, form) < formation_value(y, form)


def test_mixed_limited_and_unlimited_robots():
    form = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)
    y = np.random.default_rng(124).normal(scale=3.0, size=(3, 2))
    want = np.array([1e-9, 1.0, 1e-9])
    step = advance_references(y, full_terms(y, form), want)
    np.testing.assert_array_equal(step.limited, [False, True, False])
    np.testing.assert_array_equal(step.advanced[[0, 2]], want[[0, 2]])
    assert step.advanced[1] < 1.0


def test_zero_advance_and_no_terms_leave_references():
    form = regular_polygon(3, 1.0, 'all')
    y = np.random.default_rng(125).normal(size=(3, 2))
    step = advance_references(y, full_terms(y, form), np.zeros(3))
    np.testing.assert_array_equal(step.references, y)
    # A robot that senses nobody and has no leader term does not move, even with a large advance.
    terms = full_terms(y, form)
    alone = LocalTerms(terms.others, np.zeros((3, 3)), terms.distances, np.zeros(3), np.zeros(3))
    step = advance_references(y, alone, np.full(3, 5.0))
    np.testing.assert_array_equal(step.references, y)
    np.testing.assert_array_equal(step.limited, [False, False, False])


def test_advance_references_does_not_mutate_inputs():
    form = regular_polygon(6, 1.0, 'all')
    rng = np.random.default_rng(126)
    y = rng.normal(size=(6, 2))
    others = np.array(np.broadcast_to(y, (6, 6, 2)))
    terms = LocalTerms(others, form.weight_matrix(), form.distance_matrix(), form.leader_weights,
                       form.leader_distances)
    want = np.full(6, 0.5)
    copies = [y.copy(), others.copy(), want.copy()]
    advance_references(y, terms, want)
    for before, after in zip(copies, (y, others, want)):
        np.testing.assert_array_equal(before, after)
