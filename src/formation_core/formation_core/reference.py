"""Reference (virtual vehicle) dynamics of eqs. (4)-(7), from what each robot can sense.

In the leader's moving frame every robot's reference descends F (eq. 5) at the speed of its
path parameter (eq. 7)::

    dx~_id/dt = -dF/dx~_id * ds_i/dt,     ds_i/dt = c exp(-alpha_i rho_i).

Under limited sensing robot i evaluates only its own terms of F, against what it senses: its
own reference ``y = x~_id`` and the sensed positions ``p_j`` (in the leader frame) of its
formation partners j, plus its leader term::

    f_i(y) = sum_{j sensed} w_ij (|y - p_j|^2 - a_ij^2)^2 + w_i0 (|y|^2 - a_i0^2)^2,

whose gradient equals dF/dx~_id whenever all of i's partners are sensed and track perfectly
(``p_j = x~_jd``). A range sensor measures partners relative to the robot; the batch simulator
and the robot node place them around the robot's own reference,
``p_j = x~_id + (x~_j - x~_i)`` (:func:`formation_core.simulate.place_relative`).

Integration scheme (why not plain Euler). F is quartic: its curvature grows with the square of
the distances, so an Euler step of fixed size diverges from far-off starts; and the robots step
simultaneously, each against the others' positions of the previous tick (a Jacobi iteration),
so a robot that follows its own f_i to the bottom overshoots as its partners do the same. Each
robot therefore takes one gradient step per tick with its path-parameter advance bounded::

    y <- y - h_i grad f_i(y),      h_i = min(c exp(-alpha_i rho_i) dt, 1 / R_i),

where ``R_i`` bounds the sum of the norms of row i of F's Hessian blocks on the step's segment
(:func:`curvature_bound`: each pair term bounds both the diagonal block and the off-diagonal
block, hence the factor 2). With ``h_i R_i <= 1`` for every robot, the spectral radius of
``diag(h) H`` is at most one (block Gershgorin), so by the descent lemma the simultaneous step
lowers F by at least ``1/2 sum_i h_i |grad_i F|^2`` whenever the gradients are exact (full or
global sensing, perfect tracking): the scheme is stable from any start, at any rate, and F is
non-increasing (Theorem 2.1's eq. 11 in discrete time). When the bound binds (far-off starts, or
a tick too coarse for the formation's stiffness) the reference advances less than eq. (7) asks
this tick; ``ReferenceStep.limited`` says so. Only a robot's own step is known to it, so the
segment allowance is twice its own step length (partners are assumed to move comparably).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

@dataclass(frozen=True, eq=False)
class LocalTerms:
    """Each robot's terms of F against what it senses, vectorised over m robots.

    Attributes:
        others: ``(m, K, n)`` sensed partner positions p_j [m; leader frame]; rows padded
            with zero weight where a robot senses fewer than K partners.
        weights: ``(m, K)`` w_ij of each listed partner (0 for padding or unsensed) [1].
        distances: ``(m, K)`` a_ij of each listed partner [m].
        leader_weights: ``(m,)`` w_i0 [1].
        leader_distances: ``(m,)`` a_i0 [m].
    """

    others: np.ndarray
    weights: np.ndarray
    distances: np.ndarray
    leader_weights: np.ndarray
    leader_distances: np.ndarray


@dataclass(frozen=True, eq=False)
class ReferenceStep:
    """Result of :func:`advance_references` for m robots.

    Attributes:
        references: ``(m, n)`` the new references x~_id [m; leader frame].
        advanced: ``(m,)`` path-parameter advance h_i actually taken, ``<= ds_i`` [1].
        limited: ``(m,)`` bool, the curvature bound cut the advance below ds_i.
        value: ``(m,)`` f_i before the step [m^4].
        gradient: ``(m, n)`` grad f_i before the step [m^3].
        gradient_norm: ``(m,)`` |grad f_i| [m^3] when the step computed it, else None.
    """

    references: np.ndarray
    advanced: np.ndarray
    limited: np.ndarray
    value: np.ndarray
    gradient: np.ndarray
    gradient_norm: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class PairTerms:
    """Each robot's terms of F as a flat list, one entry per (robot, sensed partner): the sparse form.

    :class:`LocalTerms` pads every robot to K partners; here a robot has as many entries as it has
    partners (CSR-like, entries of a robot need not be contiguous), so memory grows with the
    formation's pairs, not with m x max K. Entries with weight 0 (a partner not sensed)
    contribute exact zeros.

    Attributes:
        rows: ``(S,)`` int, the robot (0..m-1) each entry belongs to.
        others: ``(S, n)`` the sensed partner position p_j [m; leader frame].
        weights: ``(S,)`` w_ij (0 where not sensed) [1]. distances: ``(S,)`` a_ij [m].
        leader_weights: ``(m,)`` w_i0 [1]. leader_distances: ``(m,)`` a_i0 [m].
        uniform: K > 0 if ``rows`` is ``repeat(arange(m), K)`` (every robot's K entries together),
            else 0. Only a hint for speed: the per-robot sums are the same numbers either way
            (added in entry order, starting from 0).
    """

    rows: np.ndarray
    others: np.ndarray
    weights: np.ndarray
    distances: np.ndarray
    leader_weights: np.ndarray
    leader_distances: np.ndarray
    uniform: int = 0


def pair_terms(terms: LocalTerms) -> PairTerms:
    """The padded :class:`LocalTerms` ``(m, K)`` as :class:`PairTerms` (row-major, padding kept with weight 0)."""
    others = np.asarray(terms.others, dtype=float)
    m, k = others.shape[:2]
    return PairTerms(rows=np.repeat(np.arange(m), k), others=others.reshape(m * k, -1),
                     weights=np.asarray(terms.weights, dtype=float).reshape(-1),
                     distances=np.asarray(terms.distances, dtype=float).reshape(-1),
                     leader_weights=np.asarray(terms.leader_weights, dtype=float),
                     leader_distances=np.asarray(terms.leader_distances, dtype=float), uniform=k)


#: Up to this many entries per robot, uniform layouts are summed column by column.
_COLUMN_SUM_MAX = 8


def sum_rows(rows: np.ndarray, values: np.ndarray, m: int, uniform: int = 0) -> np.ndarray:
    """``(m, ...)`` the sum of ``values`` ``(S,)`` or ``(S, n)`` per robot ``rows`` ``(S,)``, added in
    entry order from 0 (each column of a 2-D ``values`` on its own).

    ``np.bincount``; with a uniform layout of K <= 8 entries per robot (``uniform = K``, see
    :class:`PairTerms`) the same additions entry by entry, which is faster for small K.
    """
    if 0 < uniform <= _COLUMN_SUM_MAX and values.shape[0] == m * uniform:
        v = values.reshape(m, uniform, *values.shape[1:])
        total = 0.0 + v[:, 0]
        for k in range(1, uniform):
            total = total + v[:, k]
        return total
    if values.shape[0] == 0:                               # np.bincount of nothing is int64
        return np.zeros((m, *values.shape[1:]))
    if values.ndim == 2:
        return np.column_stack([np.bincount(rows, weights=values[:, k], minlength=m)[:m]
                                for k in range(values.shape[1])])
    return np.bincount(rows, weights=values, minlength=m)[:m]


def _sq(v: np.ndarray) -> np.ndarray:
    """``|v|^2`` over the last axis, one coordinate at a time."""
    s = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k] * v[..., k]
    return s


class _Geometry:
    """The per-entry quantities of :class:`PairTerms` at own references y, computed once per step."""

    def __init__(self, y: np.ndarray, terms: PairTerms) -> None:
        self.m, self.n = y.shape
        self.rows = np.asarray(terms.rows, dtype=np.intp)
        self.uniform = terms.uniform
        self.d = y.take(self.rows, axis=0) - terms.others                 # (S, n) y_i - p_j
        self.d2 = _sq(self.d)
        self.a2 = terms.distances ** 2
        self.four_a2 = 4.0 * self.a2
        self.w = terms.weights
        self.w0 = terms.leader_weights
        self.leader = bool((self.w0 != 0).any())                              # else the leader terms are exact 0
        self.r = None
        if self.leader:
            self.y2 = _sq(y)
            self.a02 = terms.leader_distances ** 2

    def value_and_gradient(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = self.d2 - self.a2
        we = self.w * e
        value = sum_rows(self.rows, we * e, self.m, self.uniform)
        grad = 4.0 * sum_rows(self.rows, we[:, None] * self.d, self.m, self.uniform)
        if self.leader:
            e0 = self.y2 - self.a02
            value = value + self.w0 * e0 ** 2
            grad += 4.0 * (self.w0 * e0)[:, None] * y
        return value, grad

    def curvature(self, reach: np.ndarray | None) -> np.ndarray:
        """R_i of :func:`curvature_bound` with ``reach`` ``(m,)`` [m] (None: 0)."""
        if self.r is None:
            self.r = np.sqrt(self.d2)
        r = self.r if reach is None else self.r + reach.take(self.rows)
        pair = self.w * np.maximum(12.0 * (r * r) - self.four_a2, self.four_a2)
        total = 2.0 * sum_rows(self.rows, pair, self.m, self.uniform)
        if self.leader:
            r0 = np.sqrt(self.y2) if reach is None else np.sqrt(self.y2) + reach
            total = total + self.w0 * np.maximum(12.0 * r0 ** 2 - 4.0 * self.a02, 4.0 * self.a02)
        return total


def pair_value_and_gradient(y: np.ndarray, terms: PairTerms) -> tuple[np.ndarray, np.ndarray]:
    """f_i and grad f_i at own references ``y`` ``(m, n)``: ``((m,) [m^4], (m, n) [m^3])``."""
    y = np.asarray(y, dtype=float)
    return _Geometry(y, terms).value_and_gradient(y)


def pair_curvature_bound(y: np.ndarray, terms: PairTerms, reach: np.ndarray | float = 0.0) -> np.ndarray:
    """``(m,)`` R_i of :func:`curvature_bound` from each robot's own entries of :class:`PairTerms`."""
    y = np.asarray(y, dtype=float)
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (y.shape[0],))
    return _Geometry(y, terms).curvature(reach)


def bounded_step(references: np.ndarray, geometry, path_advance) -> ReferenceStep:
    """The bounded gradient step of the module docstring, for any law given as a ``geometry``.

    ``geometry`` has ``value_and_gradient(y) -> ((m,), (m, n))`` and ``curvature(reach) -> (m,)``
    (R_i, with ``reach`` None for the bound at ``y``): one step ``y - h_i grad f_i(y)`` with
    ``h_i = min(path_advance_i, 1 / R_i)``, R_i first at ``y`` and then over twice the step's length.
    Used by :func:`advance_pairs` (gradient law) and
    :func:`formation_core.potentials.advance_social_edges` (social potential).
    """
    y = references
    want = path_advance if (isinstance(path_advance, np.ndarray) and path_advance.shape == (y.shape[0],)
                            and path_advance.dtype == float) else \
        np.array(np.broadcast_to(path_advance, (y.shape[0],)), dtype=float)
    value, grad = geometry.value_and_gradient(y)
    gnorm = np.sqrt(_sq(grad))
    with np.errstate(divide='ignore'):
        h0 = np.minimum(want, 1.0 / geometry.curvature(None))
        h = np.minimum(want, 1.0 / geometry.curvature(2.0 * h0 * gnorm))
    return ReferenceStep(references=y - h[:, None] * grad, advanced=h, limited=h < want,
                         value=value, gradient=grad, gradient_norm=gnorm)


def advance_pairs(references: np.ndarray, terms: PairTerms, path_advance: np.ndarray) -> ReferenceStep:
    """:func:`advance_references` with the terms as :class:`PairTerms` (the sparse form; the same step)."""
    y = np.asarray(references, dtype=float)
    return bounded_step(y, _Geometry(y, terms), path_advance)


def local_value_and_gradient(y: np.ndarray, terms: LocalTerms) -> tuple[np.ndarray, np.ndarray]:
    """f_i and grad f_i at own references ``y`` ``(m, n)``: ``((m,) [m^4], (m, n) [m^3])``."""
    return pair_value_and_gradient(y, pair_terms(terms))


def curvature_bound(y: np.ndarray, terms: LocalTerms, reach: np.ndarray | float = 0.0) -> np.ndarray:
    """``(m,)`` bound R_i on the block-row sum of F's Hessian norms within ``reach`` [m] of ``y`` [m^2].

    The Hessian of ``w (|d|^2 - a^2)^2`` is ``w (4 (|d|^2 - a^2) I + 8 d d^T)``, with eigenvalues
    ``w (12 |d|^2 - 4 a^2)`` (along d) and ``w (4 |d|^2 - 4 a^2)`` (across), so on ``|d| <= r``
    its norm is at most ``b = w max(12 r^2 - 4 a^2, 4 a^2)``. A pair term enters robot i's
    diagonal block and its off-diagonal block with partner j, each with norm <= b; the leader
    term only the diagonal block. ``R_i = sum_j 2 b_ij + b_i0`` with ``r = |d| + reach``.
    """
    return pair_curvature_bound(y, pair_terms(terms), reach)


def path_rate(c: float, alpha: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """``ds_i/dt = c exp(-alpha_i rho_i)`` of eq. (7), ``(m,)`` [1/s], for rho_i [m] and alpha_i [1/m]."""
    return c * np.exp(-np.asarray(alpha, dtype=float) * np.asarray(rho, dtype=float))


def advance_references(references: np.ndarray, terms: LocalTerms, path_advance: np.ndarray) -> ReferenceStep:
    """Advance m references by eqs. (4)-(7) over one control tick, with the stable bounded step.

    Implements eqs. (4), (5) and (7) as described in the module docstring: one step
    ``y - h_i grad f_i(y)`` with ``h_i = min(path_advance_i, 1 / R_i)``.

    Args:
        references: ``(m, n)`` current references x~_id [m; leader frame]. Not mutated.
        terms: what each robot senses (:class:`LocalTerms`), from the previous tick.
        path_advance: ``(m,)`` ds_i = c exp(-alpha_i rho_i) dt for this tick [1], >= 0.

    Returns:
        A :class:`ReferenceStep`.
    """
    return advance_pairs(references, pair_terms(terms), path_advance)


def terms_for_robot(
    partner_weights: np.ndarray,
    partner_distances: np.ndarray,
    sensed_positions: np.ndarray,
    leader_weight: float,
    leader_distance: float,
) -> LocalTerms:
    """:class:`LocalTerms` for one robot (m = 1) from its K sensed partners.

    Args:
        partner_weights: ``(K,)`` w_ij of the sensed partners [1].
        partner_distances: ``(K,)`` a_ij [m].
        sensed_positions: ``(K, n)`` their sensed positions p_j [m; leader frame].
        leader_weight: w_i0 [1].
        leader_distance: a_i0 [m].
    """
    p = np.asarray(sensed_positions, dtype=float)
    return LocalTerms(
        others=p[None, :, :],
        weights=np.asarray(partner_weights, dtype=float)[None, :],
        distances=np.asarray(partner_distances, dtype=float)[None, :],
        leader_weights=np.array([leader_weight], dtype=float),
        leader_distances=np.array([leader_distance], dtype=float),
    )
