"""Section 3.1's sufficient condition for global formation keeping, checked before a run.

Theorem 2.1's proof (eq. 11) makes F non-increasing while every robot evaluates its exact part
of the gradient, i.e. while every formation pair is sensed both ways. Then for every pair,
``w_ij (|x~_i - x~_j|^2 - a_ij^2)^2 <= F(t) <= F(0)`` (eq. 13 generalised: the paper takes all
other terms zero at t = 0, here any start is allowed), so

    |x~_i(t) - x~_j(t)| <= eps_ij = sqrt(a_ij^2 + sqrt(F(0) / w_ij))    for all t >= 0.

If ``eps_ij + 2 rho < min(delta_i, delta_j)`` for every pair (rho: a bound on each robot's
tracking error |x_i - x_id|, 0 under perfect tracking), no pair can ever leave mutual range, so
by induction the gradient stays exact and global formation keeping is guaranteed. The margin
``min(delta_i, delta_j) - eps_ij - 2 rho`` is reported per pair; the guarantee holds iff all
margins are > 0. The condition is sufficient, not necessary. With ``rho > 0`` the argument is
approximate: robots sense their partners' true positions, which differ from the references by
up to rho, so the gradient they descend is perturbed and F is monotone only up to that
perturbation; the 2 rho allowance covers the true distances, not that perturbation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .formation import Formation, formation_value


@dataclass(frozen=True, eq=False)
class Certificate:
    """Outcome of :func:`global_keeping_certificate`.

    Attributes:
        holds: whether global formation keeping is guaranteed.
        pairs: ``(P', 2)`` the formation pairs checked (w_ij > 0), robot indices.
        bound: ``(P',)`` eps_ij, the largest distance the pair can reach [m].
        allowed: ``(P',)`` min(delta_i, delta_j) - 2 rho [m].
        margin: ``(P',)`` allowed - bound [m]; > 0 for every pair iff ``holds``.
        initial_value: F(x~(0)) [m^4].
    """

    holds: bool
    pairs: np.ndarray
    bound: np.ndarray
    allowed: np.ndarray
    margin: np.ndarray
    initial_value: float


def global_keeping_certificate(
    x_tilde0: np.ndarray,
    formation: Formation,
    ranges: np.ndarray,
    tracking_bound: float = 0.0,
) -> Certificate:
    """Check Section 3.1's condition at the initial references ``x_tilde0`` ``(m, n)`` [m; leader frame].

    Args:
        formation: the formation. ranges: ``(m,)`` delta_i [m].
        tracking_bound: rho >= 0, a bound on every robot's tracking error [m].
    """
    if not tracking_bound >= 0:
        raise ValueError(f'tracking_bound must be >= 0, got {tracking_bound}')
    f0 = float(formation_value(x_tilde0, formation))
    active = formation.weights > 0
    pairs = formation.pairs[active]
    w = formation.weights[active]
    a = formation.distances[active]
    bound = np.sqrt(a**2 + np.sqrt(f0 / w))
    r = np.asarray(ranges, dtype=float)
    allowed = np.minimum(r[pairs[:, 0]], r[pairs[:, 1]]) - 2.0 * tracking_bound
    margin = allowed - bound
    return Certificate(holds=bool(np.all(margin > 0)), pairs=pairs, bound=bound, allowed=allowed,
                       margin=margin, initial_value=f0)
