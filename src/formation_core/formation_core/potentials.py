"""Section 3.3's local interactions: a social potential cut off at the sensing range.

The paper's direct approach descends a global formation function F; under limited sensing a
robot cannot evaluate F's terms for partners it does not sense, and F's unsensed terms are not
zero, so the gradient it follows is wrong exactly when it matters (Sec. 3.2). Section 3.3
proposes the *inverse* approach: design the local interactions first, "an attractive potential
field that draws the robots together, augmented with a short-range repelling component in order
to avoid collisions", reshaped "in such a way that they cut off at a given thresholding value",
and see what global formation comes out. This module is that law.

The pair energy
---------------
Robot i (the observer, range delta_i) and a neighbour j at distance ``r = |x~_id - p_j|`` [m]::

    U_i(r) = k [J(r) - J(delta_i)] s_i(r)    for r < delta_i,        U_i(r) = 0 for r >= delta_i,
    J(r)   = r^2 / 2 + (l^2 / 2) E(r),       E(r) = exp((d^2 - r^2) / l^2),

the attraction/repulsion potential of Gazi and Passino (the paper's ref. [11]: a quadratic
attraction ``a r^2 / 2`` and a Gaussian repulsion ``(b c / 2) exp(-r^2 / c)`` with ``a = 1``,
``c = l^2`` and ``b = exp(d^2 / l^2)``, so that its minimum is at ``r = d``), shifted by its value
at the cut-off and multiplied by the C^2 smootherstep cut-off

    s_i(r) = 1                                  for r <= r_on = (1 - w) delta_i,
    s_i(r) = 1 - (10 t^3 - 15 t^4 + 6 t^5),     t = (r - r_on) / (w delta_i),  for r_on < r < delta_i,
    s_i(r) = 0                                  for r >= delta_i,

so ``U_i``, ``U_i'`` and ``U_i''`` all vanish at ``delta_i``: the energy is C^2 everywhere and
exactly zero beyond the cut-off. Parameters (:class:`SocialPotential`): spacing d [m], repulsion
width l [m], gain k [1], taper w in (0, 1) [1], leader gain k0 [1]. Energies are in m^2, their
gradients in m, so ``dx~_id/dt = -c exp(-alpha_i rho_i) grad f_i`` is a velocity as in eq. (7).

The force on i is the exact negative gradient, cut-off term included::

    -dU_i/dx~_id = -(U_i'(r) / r) (x~_id - p_j),
    U_i'(r) / r  = k [(1 - E(r)) s_i(r) + (J(r) - J(delta_i)) s_i'(r) / r].

Shape of the force (each claim is tested):

* zero for ``r >= delta_i``;
* repulsive (pushes i away from j) for ``0 < r < r_min = min(d, (1 - w) delta_i)``: there
  ``s = 1`` and ``J' = r (1 - E) < 0``;
* attractive for ``d < r < delta_i``: ``J' > 0``, ``J - J(delta_i) < 0`` and ``s' <= 0``;
* if ``delta_i <= d`` it is repulsive on all of ``(0, delta_i)`` (a robot that cannot see as far
  as the spacing only keeps clear of what it sees);
* the pair equilibrium is exactly ``r = d`` when ``d <= (1 - w) delta_i``; otherwise it lies in
  ``[(1 - w) delta_i, d]``.

Choose ``d`` = the formation's desired distance a_ij to make the pair equilibrium the formation's
spacing. Unlike F, the energy of a pair that is *not* sensed is zero, so what a robot cannot see
contributes nothing it is missing: with a uniform range delta the law is exact gradient descent of
``Phi = sum_{i<j} U(|x~_i - x~_j|) + sum_i k0/2 |x~_i|^2`` whatever the sensing graph.

Neighbours and the leader
-------------------------
The law uses **every** sensed neighbour, not only formation partners: that is the inverse
approach (the interactions are local and uniform; the formation is whatever emerges). Robot i's
local energy::

    f_i(y) = sum_{j sensed by i} U_i(|y - p_j|) + (k0 / 2) |y|^2,

where ``y = x~_id`` is its reference in the leader frame and the optional tether ``k0/2 |y|^2``
pulls the group's centre onto the virtual leader (the references live in the leader's moving
frame, so the group follows the leader with or without it; the tether stops it drifting).

Step (the scheme of :mod:`formation_core.reference`)
----------------------------------------------------
One gradient step per tick with the advance bounded by the curvature::

    y <- y - h_i grad f_i(y),     h_i = min(c exp(-alpha_i rho_i) dt, 1 / R_i),

``R_i = sum_j 2 B_ij + k0``, where ``B_ij`` bounds the Hessian norm of ``U_i(|y - p_j|)`` over
distances within ``reach`` of the current one (:func:`social_curvature_bound`). The Hessian of
``U(|x|)`` has eigenvalues ``U''(r)`` (radial) and ``U'(r) / r`` (transverse); both are bounded
on ``[0, delta_i]`` (no singularity at r = 0 because ``J'(r) / r`` is smooth), and the bound
below is an interval bound, so the step cannot overshoot: with neighbours frozen ``f_i`` never
increases (descent lemma), and with a uniform range the simultaneous step of all robots lowers
Phi by block Gershgorin, as for F (with reference.py's caveat that a robot allows for
neighbours moving as far as itself).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import defaults as D
from .reference import ReferenceStep, bounded_step
from .sensing import DENSE_MAX_ROBOTS, min_pair_distance

# max over t in [0, 1] of |d/dt smootherstep| = 30 t^2 (1 - t)^2 (at t = 1/2) and of
# |d^2/dt^2 smootherstep| = 60 |t (1 - t) (1 - 2 t)| (at t = 1/2 -+ 1/sqrt(12)).
_S1_MAX = 30.0 / 16.0
_S2_MAX = 60.0 * math.sqrt(3.0) / 18.0

#: The narrowest repulsion allowed, as a fraction of the spacing: exp(d^2 / l^2) <= exp(16).
MIN_WIDTH_FRACTION = 0.25


@dataclass(frozen=True)
class SocialPotential:
    """Parameters of one robot's social potential (see the module docstring for the energy).

    Attributes:
        spacing: d > 0, the pair equilibrium distance [m].
        repulsion_width: l >= d / 4, width of the Gaussian repulsion core [m]; default d / 2.
        gain: k > 0, energy scale [1].
        taper: w in (0, 1): the cut-off tapers the energy over ``[(1 - w) delta_i, delta_i]`` [1].
        leader_gain: k0 >= 0, gain of the tether ``k0/2 |x~_id|^2`` to the virtual leader [1].
    """

    spacing: float
    repulsion_width: float | None = None
    gain: float = D.DEFAULT_POTENTIAL_GAIN
    taper: float = D.DEFAULT_POTENTIAL_TAPER
    leader_gain: float = D.DEFAULT_POTENTIAL_LEADER_GAIN

    def __post_init__(self) -> None:
        def finite(name, value):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
            return float(value)

        d = finite('spacing', self.spacing)
        if not d > 0:
            raise ValueError(f'spacing must be > 0, got {d}')
        width = (D.default_repulsion_width(d) if self.repulsion_width is None
                 else finite('repulsion_width', self.repulsion_width))
        if not width >= MIN_WIDTH_FRACTION * d:
            raise ValueError(f'repulsion_width must be >= spacing / 4 = {MIN_WIDTH_FRACTION * d:g} m, got {width}')
        gain = finite('gain', self.gain)
        if not gain > 0:
            raise ValueError(f'gain must be > 0, got {gain}')
        taper = finite('taper', self.taper)
        if not 0.0 < taper < 1.0:
            raise ValueError(f'taper must be in (0, 1), got {taper}')
        leader_gain = finite('leader_gain', self.leader_gain)
        if not leader_gain >= 0:
            raise ValueError(f'leader_gain must be >= 0, got {leader_gain}')
        for name, value in (('spacing', d), ('repulsion_width', width), ('gain', gain), ('taper', taper),
                            ('leader_gain', leader_gain)):
            object.__setattr__(self, name, value)

    def repulsive_below(self, sensing_range: float) -> float:
        """``r_min = min(d, (1 - w) delta_i)`` [m]: the force is repulsive for ``0 < r < r_min``."""
        return min(self.spacing, (1.0 - self.taper) * float(sensing_range))


@dataclass(frozen=True, eq=False)
class NeighbourTerms:
    """What each of m robots senses, and its potential, vectorised like :class:`~formation_core.reference.LocalTerms`.

    Attributes:
        others: ``(m, K, n)`` positions p_j of sensed neighbours [m; leader frame]; padded rows
            (and the observer itself) have ``sensed`` false.
        sensed: ``(m, K)`` bool, row i lists the robots i senses.
        ranges: ``(m,)`` delta_i, the observer's range and the potential's cut-off [m].
        spacing, width, gain, taper, leader_gain: ``(m,)`` each robot's
            :class:`SocialPotential` parameters d [m], l [m], k, w, k0 [1].
    """

    others: np.ndarray
    sensed: np.ndarray
    ranges: np.ndarray
    spacing: np.ndarray
    width: np.ndarray
    gain: np.ndarray
    taper: np.ndarray
    leader_gain: np.ndarray


def neighbour_terms(others: np.ndarray, sensed: np.ndarray, ranges: np.ndarray,
                    potentials: SocialPotential | Sequence[SocialPotential]) -> NeighbourTerms:
    """:class:`NeighbourTerms` from arrays and one :class:`SocialPotential` per robot (or one for all).

    Args:
        others: ``(m, K, n)`` [m; leader frame]. sensed: ``(m, K)`` bool. ranges: ``(m,)`` delta_i [m], > 0.
    """
    others = np.asarray(others, dtype=float)
    m = others.shape[0]
    pots = [potentials] * m if isinstance(potentials, SocialPotential) else list(potentials)
    if len(pots) != m:
        raise ValueError(f'potentials must give one SocialPotential per robot ({m}), got {len(pots)}')
    ranges = np.array(np.broadcast_to(np.asarray(ranges, dtype=float), (m,)))
    if not np.all(np.isfinite(ranges) & (ranges > 0)):
        raise ValueError(f'ranges must be finite and > 0 (the cut-off), got {ranges.tolist()}')

    def field(name):
        return np.array([getattr(p, name) for p in pots], dtype=float)

    return NeighbourTerms(others=others, sensed=np.asarray(sensed, dtype=bool), ranges=ranges,
                          spacing=field('spacing'), width=field('repulsion_width'), gain=field('gain'),
                          taper=field('taper'), leader_gain=field('leader_gain'))


def social_terms_for_robot(sensed_positions: np.ndarray, sensing_range: float,
                           potential: SocialPotential) -> NeighbourTerms:
    """:class:`NeighbourTerms` for one robot (m = 1) from the K neighbours it senses.

    Args:
        sensed_positions: ``(K, n)`` every sensed neighbour's position p_j [m; leader frame].
        sensing_range: delta_i > 0 [m].
    """
    p = np.asarray(sensed_positions, dtype=float)
    return neighbour_terms(p[None, :, :], np.ones((1, p.shape[0]), dtype=bool), [sensing_range], [potential])


# --- the pair energy ------------------------------------------------------------------------

def _cutoff(r, delta, taper):
    """``(s, s')`` of the smootherstep cut-off at distances ``r`` [m]; ``s'`` in [1/m]."""
    r_on = (1.0 - taper) * delta
    span = taper * delta
    t = np.clip((r - r_on) / span, 0.0, 1.0)
    s = 1.0 - t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = -30.0 * t**2 * (1.0 - t)**2 / span
    return s, ds


def pair_energy(r, delta, spacing, width, gain=1.0, taper=0.2):
    """``(U, U' / r)`` of the cut-off pair energy at distances ``r`` [m] (numpy broadcasting).

    ``U`` [m^2] as in the module docstring; ``U' / r`` [1] is finite at ``r = 0`` and the force on
    the observer is ``-(U' / r) (x~_i - p_j)``. Both are exactly 0 for ``r >= delta``.

    Args:
        r: distances >= 0 [m]. delta: cut-off delta_i [m]. spacing: d [m]. width: l [m].
        gain: k [1]. taper: w in (0, 1) [1].
    """
    r = np.asarray(r, dtype=float)
    c = np.asarray(width, dtype=float)**2
    d2 = np.asarray(spacing, dtype=float)**2
    delta = np.asarray(delta, dtype=float)
    inside = r < delta
    e = np.exp((d2 - r**2) / c)
    j_rel = 0.5 * (r**2 - delta**2) + 0.5 * c * (e - np.exp((d2 - delta**2) / c))   # J(r) - J(delta)
    s, ds = _cutoff(r, delta, taper)
    r_on = (1.0 - np.asarray(taper, dtype=float)) * delta
    # s' / r: s' vanishes below r_on > 0, so divide only there.
    ds_over_r = np.divide(ds, r, out=np.zeros(np.broadcast(ds, r).shape), where=r > 0.5 * r_on)
    value = np.where(inside, gain * j_rel * s, 0.0)
    slope = np.where(inside, gain * ((1.0 - e) * s + j_rel * ds_over_r), 0.0)
    return value, slope


def social_value_and_gradient(y: np.ndarray, terms: NeighbourTerms) -> tuple[np.ndarray, np.ndarray]:
    """f_i and grad f_i at own references ``y`` ``(m, n)``: ``((m,) [m^2], (m, n) [m])``."""
    y = np.asarray(y, dtype=float)
    return _SocialGeometry(y, edge_terms(terms)).value_and_gradient(y)


def pair_hessian_bound(lo, hi, delta, spacing, width, gain=1.0, taper=0.2):
    """Bound on the Hessian norm of ``x -> U(|x|)`` for ``lo <= |x| <= hi`` [1] (broadcasting).

    The Hessian has eigenvalues ``U''`` (radial) and ``U'/r`` (transverse). With ``E`` decreasing
    in r, ``|1 - E|`` is at most its value at an end of the interval; ``(2 r^2 / l^2) E(r)`` peaks
    at ``r^2 = l^2``; on the taper ``[r_on, delta]``, ``|s'| <= 1.875 / (w delta)``,
    ``|s''| <= 5.774 / (w delta)^2`` and ``|J(r) - J(delta)| <= (delta - r) sup |J'|``. Then

        |U'/r| <= k [sup|1 - E| + sup|J - J(delta)| sup|s'| / r_lo],
        |U''|  <= k [sup|1 - E| + sup (2 r^2/l^2) E + 2 sup|J'| sup|s'| + sup|J - J(delta)| sup|s''|],

    the taper terms only where ``[lo, hi]`` meets the taper. Zero if ``lo >= delta``. The bound
    grows with the interval, so a longer reach never gives a larger step.
    """
    lo = np.maximum(np.asarray(lo, dtype=float), 0.0)
    delta = np.asarray(delta, dtype=float)
    hi = np.minimum(np.asarray(hi, dtype=float), delta)
    c = np.asarray(width, dtype=float)**2
    d2 = np.asarray(spacing, dtype=float)**2
    taper = np.asarray(taper, dtype=float)

    def one_minus_e(r):
        return np.abs(1.0 - np.exp((d2 - r**2) / c))

    a1 = np.maximum(one_minus_e(lo), one_minus_e(hi))               # sup |1 - E| = sup |J'/r|
    q = np.clip(c, lo**2, hi**2)
    peak = 2.0 * (q / c) * np.exp((d2 - q) / c)                      # sup (2 r^2 / c) E(r)
    r_on = (1.0 - taper) * delta
    span = taper * delta
    lo_t = np.maximum(lo, r_on)
    a1_t = np.maximum(one_minus_e(lo_t), one_minus_e(delta))         # sup |1 - E| on [lo_t, delta]
    j_dev = (delta - lo_t) * delta * a1_t                            # sup |J - J(delta)| on [lo_t, delta]
    dj = hi * a1_t                                                   # sup |J'| on [lo_t, hi]
    in_taper = hi > r_on
    s1, s2 = _S1_MAX / span, _S2_MAX / span**2
    transverse = a1 + np.where(in_taper, j_dev * s1 / lo_t, 0.0)
    radial = a1 + peak + np.where(in_taper, 2.0 * dj * s1 + j_dev * s2, 0.0)
    return np.where(lo < delta, gain * np.maximum(transverse, radial), 0.0)


def social_curvature_bound(y: np.ndarray, terms: NeighbourTerms, reach: np.ndarray | float = 0.0) -> np.ndarray:
    """``(m,)`` R_i = sum_j 2 B_ij + k0 for positions within ``reach`` [m] of ``y`` ``(m, n)`` [1].

    ``B_ij`` is :func:`pair_hessian_bound` over ``|r_ij - reach| .. r_ij + reach``; unsensed
    neighbours contribute nothing.
    """
    y = np.asarray(y, dtype=float)
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (y.shape[0],))
    return _SocialGeometry(y, edge_terms(terms)).curvature(reach)


def advance_social(references: np.ndarray, terms: NeighbourTerms, path_advance: np.ndarray) -> ReferenceStep:
    """Advance m references one control tick under the social potential, with the bounded step.

    Same contract as :func:`formation_core.reference.advance_references` (the robot node and the
    batch simulator call either): ``y - h_i grad f_i(y)`` with ``h_i = min(path_advance_i, 1 / R_i)``,
    ``R_i`` from :func:`social_curvature_bound` first at ``y`` and then over twice the step's length.

    Args:
        references: ``(m, n)`` x~_id [m; leader frame]. Not mutated.
        terms: what each robot senses (:class:`NeighbourTerms`).
        path_advance: ``(m,)`` ds_i = c exp(-alpha_i rho_i) dt of eq. (7) [1], >= 0.

    Returns:
        A :class:`~formation_core.reference.ReferenceStep`; ``value`` is f_i [m^2] and ``gradient``
        grad f_i [m] before the step.
    """
    return advance_social_edges(references, edge_terms(terms), path_advance)


# --- the sparse form: one entry per (robot, sensed neighbour) --------------------------------------

@dataclass(frozen=True, eq=False)
class EdgeNeighbourTerms:
    """:class:`NeighbourTerms` as a flat edge list (memory grows with the sensed edges, not m x max K).

    Attributes:
        rows: ``(E,)`` int, the observing robot (0..m-1) of each edge.
        others: ``(E, n)`` the sensed neighbour's position p_j [m; leader frame].
        ranges, spacing, width, gain, taper, leader_gain: ``(m,)`` per robot, as in :class:`NeighbourTerms`.
    """

    rows: np.ndarray
    others: np.ndarray
    ranges: np.ndarray
    spacing: np.ndarray
    width: np.ndarray
    gain: np.ndarray
    taper: np.ndarray
    leader_gain: np.ndarray


def edge_terms(terms: NeighbourTerms) -> EdgeNeighbourTerms:
    """The sensed entries of the padded :class:`NeighbourTerms`, row-major, as :class:`EdgeNeighbourTerms`."""
    sensed = np.asarray(terms.sensed, dtype=bool)
    rows, cols = np.nonzero(sensed)
    others = np.asarray(terms.others, dtype=float)
    return EdgeNeighbourTerms(rows=rows, others=others[rows, cols].reshape(rows.size, others.shape[-1]),
                              ranges=terms.ranges, spacing=terms.spacing, width=terms.width, gain=terms.gain,
                              taper=terms.taper, leader_gain=terms.leader_gain)


def _sum_rows(rows: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    return np.bincount(rows, weights=values, minlength=m)[:m]


class _SocialGeometry:
    """Per-edge distances and potential parameters at own references y, computed once per step."""

    def __init__(self, y: np.ndarray, terms: EdgeNeighbourTerms) -> None:
        self.m, self.n = y.shape
        self.terms = terms
        self.rows = rows = np.asarray(terms.rows, dtype=np.intp)
        self.d = y.take(rows, axis=0) - terms.others
        s = self.d[:, 0] * self.d[:, 0]
        for k in range(1, self.n):
            s = s + self.d[:, k] * self.d[:, k]
        self.r = np.sqrt(s)
        self.params = tuple(np.asarray(v, dtype=float).take(rows) for v in
                            (terms.ranges, terms.spacing, terms.width, terms.gain, terms.taper))

    def value_and_gradient(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, slope = pair_energy(self.r, *self.params)
        k0 = np.asarray(self.terms.leader_gain, dtype=float)
        y2 = y[:, 0] * y[:, 0]
        for k in range(1, self.n):
            y2 = y2 + y[:, k] * y[:, k]
        value = _sum_rows(self.rows, u, self.m) + 0.5 * k0 * y2
        grad = np.empty((self.m, self.n))
        for k in range(self.n):
            grad[:, k] = _sum_rows(self.rows, slope * self.d[:, k], self.m) + k0 * y[:, k]
        return value, grad

    def curvature(self, reach: np.ndarray | None) -> np.ndarray:
        delta, spacing, width, gain, taper = self.params
        reach_e = 0.0 if reach is None else reach.take(self.rows)
        b = pair_hessian_bound(self.r - reach_e, self.r + reach_e, delta, spacing, width, gain, taper)
        return 2.0 * _sum_rows(self.rows, b, self.m) + self.terms.leader_gain


def social_value_and_gradient_edges(y: np.ndarray, terms: EdgeNeighbourTerms) -> tuple[np.ndarray, np.ndarray]:
    """:func:`social_value_and_gradient` from an edge list."""
    y = np.asarray(y, dtype=float)
    return _SocialGeometry(y, terms).value_and_gradient(y)


def advance_social_edges(references: np.ndarray, terms: EdgeNeighbourTerms, path_advance: np.ndarray) -> ReferenceStep:
    """:func:`advance_social` with the sensed neighbours as an edge list (the same step)."""
    y = np.asarray(references, dtype=float)
    return bounded_step(y, _SocialGeometry(y, terms), path_advance)


def total_potential(x: np.ndarray, delta: float, potential: SocialPotential) -> np.ndarray:
    """Phi of a uniform range ``delta`` [m] at positions ``(..., m, n)`` [m; leader frame]: ``(...)`` [m^2].

    ``Phi = sum_{i<j} U(|x_i - x_j|) + sum_i k0/2 |x_i|^2``; with a uniform range the law is
    exact gradient descent of Phi (every robot's grad f_i is dPhi/dx_i).
    """
    x = np.asarray(x, dtype=float)
    m = x.shape[-2]
    i, j = np.triu_indices(m, k=1)
    r = np.linalg.norm(x[..., i, :] - x[..., j, :], axis=-1)
    u, _ = pair_energy(r, delta, potential.spacing, potential.repulsion_width, potential.gain, potential.taper)
    return u.sum(axis=-1) + 0.5 * potential.leader_gain * np.einsum('...mn,...mn->...', x, x)


# --- metrics ----------------------------------------------------------------------------------

def min_pairwise_distance(positions: np.ndarray) -> np.ndarray:
    """``(T,)`` the smallest distance between two robots at each time, of positions ``(T, m, n)`` [m].

    The collision metric of either law: its minimum over a run is the closest approach. With one
    robot (no pair) it is ``inf``.
    """
    x = np.asarray(positions, dtype=float)
    m = x.shape[-2]
    if m < 2:
        return np.full(x.shape[:-2], np.inf)
    if m > DENSE_MAX_ROBOTS:                   # a grid search per time: no m^2 pairs
        flat = x.reshape((-1,) + x.shape[-2:])
        return np.array([min_pair_distance(frame) for frame in flat]).reshape(x.shape[:-2])
    i, j = np.triu_indices(m, k=1)
    return np.linalg.norm(x[..., i, :] - x[..., j, :], axis=-1).min(axis=-1)
