"""Unit tests of formation_core.formation: F of eq. (1), its gradient (eq. 6), shapes."""

import numpy as np
import pytest

from formation_core.formation import (
    Formation,
    all_pairs,
    formation_from_positions,
    formation_gradient,
    formation_value,
    pair_distances,
    regular_polygon,
    regular_polygon_positions,
    ring_pairs,
)


def example_2_1() -> Formation:
    """The triangle of Example 2.1: sides 1, leader terms with a_i0^2 = 1/3, all weights 1."""
    return regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)


def example_2_1_by_hand(x: np.ndarray) -> float:
    """Example 2.1's F written out term by term, for x of shape (3, n)."""
    x1, x2, x3 = x
    sq = lambda v: float(np.dot(v, v))  # noqa: E731
    return ((sq(x1 - x2) - 1.0) ** 2 + (sq(x2 - x3) - 1.0) ** 2 + (sq(x3 - x1) - 1.0) ** 2
            + (sq(x1) - 1.0 / 3.0) ** 2 + (sq(x2) - 1.0 / 3.0) ** 2 + (sq(x3) - 1.0 / 3.0) ** 2)


def random_formation_3d(rng: np.random.Generator, m: int = 5, leader_weight: float = 0.7):
    targets = rng.normal(size=(m, 3))
    weights = rng.uniform(0.5, 2.0, size=m * (m - 1) // 2)
    return targets, formation_from_positions(targets, weight=weights, leader_weight=leader_weight)


def random_rotation(rng: np.random.Generator, n: int) -> np.ndarray:
    """A uniformly random proper rotation matrix (det +1) of size n."""
    q, r = np.linalg.qr(rng.normal(size=(n, n)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def numerical_gradient(x: np.ndarray, formation: Formation, h: float = 1e-5) -> np.ndarray:
    """Central finite differences of formation_value, coordinate by coordinate (test oracle)."""
    g = np.zeros_like(x)
    for idx in np.ndindex(*x.shape):
        xp, xm = x.copy(), x.copy()
        xp[idx] += h
        xm[idx] -= h
        g[idx] = (formation_value(xp, formation) - formation_value(xm, formation)) / (2.0 * h)
    return g


FORMATIONS = {
    'triangle_example_2_1': (example_2_1, 2),
    'hexagon_all': (lambda: regular_polygon(6, 1.0, 'all'), 2),
    'hexagon_ring': (lambda: regular_polygon(6, 1.0, 'ring'), 2),
    'pentagon_3d_leader': (lambda: regular_polygon(5, 1.3, 'all', 1.5, leader_weight=0.5, dimension=3), 3),
    'random_3d_leader': (lambda: random_formation_3d(np.random.default_rng(7))[1], 3),
}


# --- F >= 0 and F = 0 on the target shape ------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_value_nonnegative_on_random_configurations(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(1)
    x = rng.normal(scale=rng.uniform(0.01, 5.0, size=(500, 1, 1)), size=(500, form.size, n))
    values = formation_value(x, form)
    assert values.shape == (500,)
    assert np.all(values >= 0.0)
    assert np.all(values > 0.0)  # random points are (almost surely) not on the target shape


def test_value_zero_on_example_2_1_triangle():
    form = example_2_1()
    np.testing.assert_allclose(form.leader_distances**2, np.full(3, 1.0 / 3.0), rtol=1e-12)
    np.testing.assert_allclose(form.distances, np.ones(3), rtol=1e-12)
    for rotation in (0.0, 0.3, 2.0):
        x = regular_polygon_positions(3, 1.0, rotation=rotation)
        np.testing.assert_allclose(formation_value(x, form), 0.0, atol=1e-28)
        np.testing.assert_allclose(formation_gradient(x, form), 0.0, atol=1e-14)


@pytest.mark.parametrize('pairs', ['all', 'ring'])
def test_value_zero_on_hexagon(pairs):
    form = regular_polygon(6, 1.0, pairs)
    expected_pairs = all_pairs(6) if pairs == 'all' else ring_pairs(6)
    np.testing.assert_array_equal(form.pairs, expected_pairs)
    x = regular_polygon_positions(6, 1.0)
    np.testing.assert_allclose(pair_distances(x, form), form.distances, rtol=1e-12)
    np.testing.assert_allclose(formation_value(x, form), 0.0, atol=1e-26)
    np.testing.assert_allclose(formation_gradient(x, form), 0.0, atol=1e-13)
    if pairs == 'ring':
        np.testing.assert_allclose(form.distances, np.ones(6), rtol=1e-12)
    else:
        # Hexagon of side 1: neighbours 1, second neighbours sqrt(3), opposite vertices 2.
        np.testing.assert_allclose(sorted(set(np.round(form.distances, 9))), [1.0, np.sqrt(3.0), 2.0],
                                   rtol=1e-9)


def test_value_zero_on_3d_from_positions():
    targets, form = random_formation_3d(np.random.default_rng(3))
    np.testing.assert_allclose(formation_value(targets, form), 0.0, atol=1e-24)
    np.testing.assert_allclose(formation_gradient(targets, form), 0.0, atol=1e-11)
    # Any other point has F > 0.
    moved = targets.copy()
    moved[2, 1] += 0.1
    assert formation_value(moved, form) > 1e-4


def test_value_matches_example_2_1_by_hand():
    form = example_2_1()
    rng = np.random.default_rng(11)
    for n in (2, 3):
        if n == 3:
            form = regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0, dimension=3)
        for _ in range(50):
            x = rng.normal(scale=1.5, size=(3, n))
            np.testing.assert_allclose(formation_value(x, form), example_2_1_by_hand(x), rtol=1e-12)


def test_weights_count_unordered_pairs_once():
    # w_ij = 2 tau_ij: eq. (1) summed over ordered pairs with tau equals F with w = 2 tau.
    rng = np.random.default_rng(12)
    targets = rng.normal(size=(4, 2))
    tau = rng.uniform(0.2, 1.0, size=6)
    form = formation_from_positions(targets, weight=2.0 * tau)
    x = rng.normal(size=(4, 2))
    tau_m = np.zeros((4, 4))
    a_m = form.distance_matrix()
    p = form.pairs
    tau_m[p[:, 0], p[:, 1]] = tau
    tau_m[p[:, 1], p[:, 0]] = tau
    eq1 = sum(tau_m[i, j] * (np.sum((x[i] - x[j]) ** 2) - a_m[i, j] ** 2) ** 2
              for i in range(4) for j in range(4) if j != i)
    np.testing.assert_allclose(formation_value(x, form), eq1, rtol=1e-12)


# --- invariances -----------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_value_invariant_under_rotation_about_leader(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(21)
    for _ in range(20):
        x = rng.normal(scale=2.0, size=(form.size, n))
        rot = random_rotation(rng, n)
        f = formation_value(x, form)
        np.testing.assert_allclose(formation_value(x @ rot.T, form), f, rtol=1e-10)
        # The gradient rotates with the configuration (equivariance).
        np.testing.assert_allclose(formation_gradient(x @ rot.T, form), formation_gradient(x, form) @ rot.T,
                                   rtol=1e-9, atol=1e-9 * (1.0 + f))


def test_leader_terms_break_translation_invariance():
    form = example_2_1()
    x = regular_polygon_positions(3, 1.0)
    assert formation_value(x + np.array([0.5, 0.0]), form) > 0.1


@pytest.mark.parametrize('n', [2, 3])
@pytest.mark.parametrize('pairs', ['all', 'ring'])
def test_value_invariant_under_translation_without_leader_terms(n, pairs):
    form = regular_polygon(6, 1.0, pairs, dimension=n)
    assert np.all(form.leader_weights == 0.0)
    rng = np.random.default_rng(31)
    for _ in range(20):
        x = rng.normal(scale=2.0, size=(6, n))
        shift = rng.normal(scale=10.0, size=n)
        f = formation_value(x, form)
        np.testing.assert_allclose(formation_value(x + shift, form), f, rtol=1e-9)
        g = formation_gradient(x, form)
        np.testing.assert_allclose(formation_gradient(x + shift, form), g, rtol=1e-7, atol=1e-9 * (1.0 + f))
        # Translation invariance means the gradient rows sum to zero.
        np.testing.assert_allclose(g.sum(axis=0), 0.0, atol=1e-10 * (1.0 + np.abs(g).max()))


# --- gradient --------------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_gradient_matches_central_differences(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(41)
    for _ in range(10):
        x = rng.normal(scale=1.5, size=(form.size, n))
        g = formation_gradient(x, form)
        g_fd = numerical_gradient(x, form)
        np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-6 * np.abs(g).max())


def test_gradient_matches_formula_loop_oracle():
    targets, form = random_formation_3d(np.random.default_rng(42))
    rng = np.random.default_rng(43)
    x = rng.normal(size=targets.shape)
    g = np.zeros_like(x)
    for (i, j), w, a in zip(form.pairs, form.weights, form.distances):
        d = x[i] - x[j]
        g[i] += 4.0 * w * (d @ d - a**2) * d
        g[j] -= 4.0 * w * (d @ d - a**2) * d
    for i in range(form.size):
        g[i] += 4.0 * form.leader_weights[i] * (x[i] @ x[i] - form.leader_distances[i] ** 2) * x[i]
    np.testing.assert_allclose(formation_gradient(x, form), g, rtol=1e-12, atol=1e-12)


def test_small_step_along_negative_gradient_lowers_value():
    form = example_2_1()
    rng = np.random.default_rng(44)
    for _ in range(20):
        x = rng.normal(size=(3, 2))
        g = formation_gradient(x, form)
        step = 1e-4 / (1.0 + np.abs(g).max())
        assert formation_value(x - step * g, form) < formation_value(x, form)


# --- batch shapes ----------------------------------------------------------------------------

@pytest.mark.parametrize('name', sorted(FORMATIONS))
def test_batch_shapes(name):
    make, n = FORMATIONS[name]
    form = make()
    rng = np.random.default_rng(51)
    x = rng.normal(size=(7, form.size, n))
    values = formation_value(x, form)
    grads = formation_gradient(x, form)
    dists = pair_distances(x, form)
    assert values.shape == (7,)
    assert grads.shape == (7, form.size, n)
    assert dists.shape == (7, len(form.pairs))
    for t in range(7):
        np.testing.assert_allclose(values[t], formation_value(x[t], form), rtol=1e-13)
        np.testing.assert_allclose(grads[t], formation_gradient(x[t], form), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dists[t], pair_distances(x[t], form), rtol=1e-13)
    x2 = rng.normal(size=(2, 3, form.size, n))
    assert formation_value(x2, form).shape == (2, 3)
    assert formation_gradient(x2, form).shape == (2, 3, form.size, n)


def test_functions_do_not_mutate_input():
    form = example_2_1()
    x = np.random.default_rng(52).normal(size=(3, 2))
    before = x.copy()
    formation_value(x, form)
    formation_gradient(x, form)
    pair_distances(x, form)
    np.testing.assert_array_equal(x, before)


# --- Formation validation and shapes ---------------------------------------------------------

def test_regular_polygon_positions_side_and_centre():
    for m in (2, 3, 5, 6, 9):
        pos = regular_polygon_positions(m, 1.7)
        np.testing.assert_allclose(np.linalg.norm(pos - np.roll(pos, -1, axis=0), axis=1), 1.7, rtol=1e-12)
        np.testing.assert_allclose(pos.mean(axis=0), 0.0, atol=1e-12)
    pos3 = regular_polygon_positions(4, 1.0, dimension=3)
    assert pos3.shape == (4, 3)
    np.testing.assert_array_equal(pos3[:, 2], 0.0)


@pytest.mark.parametrize('kwargs, field', [
    (dict(pairs=[[0, 3]]), 'pairs'),
    (dict(pairs=[[1, 1]]), 'pairs'),
    (dict(pairs=[[0, 1], [1, 0]], weights=[1.0, 1.0], distances=[1.0, 1.0]), 'pairs'),
    (dict(weights=[1.0, 1.0]), 'weights'),
    (dict(distances=[0.0]), 'distances'),
    (dict(weights=[np.nan]), 'weights'),
    (dict(leader_distances=[1.0, 1.0]), 'leader_distances'),
    (dict(leader_distances=[1.0, -1.0, 1.0]), 'leader_distances'),
    (dict(weights=[-1.0]), 'weights'),
])
def test_formation_rejects_bad_fields(kwargs, field):
    base = dict(pairs=[[0, 1]], weights=[1.0], distances=[1.0], leader_weights=[0.0, 0.0, 0.0],
                leader_distances=[0.0, 0.0, 0.0])
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        Formation(**base)


def test_partners_and_matrices():
    form = regular_polygon(4, 1.0, 'ring')
    others, w, a = form.partners(0)
    np.testing.assert_array_equal(np.sort(others), [1, 3])
    np.testing.assert_allclose(w, 1.0)
    np.testing.assert_allclose(a, 1.0, rtol=1e-12)
    wm = form.weight_matrix()
    np.testing.assert_array_equal(wm, wm.T)
    assert wm[0, 2] == 0.0 and wm[0, 1] == 1.0
    am = form.distance_matrix()
    np.testing.assert_allclose(am[0, 1], 1.0, rtol=1e-12)
    assert am[0, 2] == 0.0


def test_formation_does_not_freeze_caller_arrays():
    """Formation must not mutate its inputs (STYLE: inputs not mutated).

    Found: ``Formation.__post_init__`` converts with ``np.asarray`` (no copy for float64/int64
    arrays) and then calls ``setflags(write=False)`` on the result, i.e. on the caller's own
    arrays, which become read-only as a side effect of building a Formation.
    """
    pairs = np.array([[0, 1]], dtype=np.int64)
    weights, distances = np.ones(1), np.ones(1)
    leader_weights, leader_distances = np.zeros(2), np.zeros(2)
    form = Formation(pairs=pairs, weights=weights, distances=distances, leader_weights=leader_weights,
                     leader_distances=leader_distances)
    flags = {name: arr.flags.writeable for name, arr in (
        ('pairs', pairs), ('weights', weights), ('distances', distances), ('leader_weights', leader_weights),
        ('leader_distances', leader_distances))}
    assert all(flags.values()), f'caller arrays made read-only: {[k for k, v in flags.items() if not v]}'
    weights[0] = 5.0  # the caller may reuse its array; the formation keeps its own value
    assert form.weights[0] == 1.0
