"""The formation function F of eq. (1), its gradient, and formation shapes.

Weights convention. Eq. (1) sums over *ordered* pairs, ``sum_i sum_{j != i} tau_ij (...)^2`` with
``tau_ij = tau_ji``, so every unordered pair appears twice. Here a formation lists each unordered
pair once with weight ``w_ij = 2 tau_ij``; Example 2.1 (triangle, every term with weight one) is
then ``w_ij = 1``, and Section 3.1's ``F(x(0)) = 2 tau_ij (eps^2 - a^2)^2`` reads
``w_ij (eps^2 - a^2)^2``. Robot-to-leader terms ``w_i0 (|x~_i|^2 - a_i0^2)^2`` (Example 2.1,
whose leader is the triangle's mid-point) are optional per robot.

Positions are ``(..., m, n)`` float64 arrays (one row per robot, n = 2 or 3) in the leader's
moving frame, ``x~ = x - x0`` [m]; functions accept any leading batch shape (e.g. a time axis).
Robots are addressed by *index* 0..m-1 here; scenario ids are mapped to indices once, on loading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Formation:
    """A formation: weighted pairs (w_ij, a_ij) and optional leader terms (w_i0, a_i0).

    Attributes:
        pairs: ``(P, 2)`` int, robot indices ``i < j`` of each pair, no duplicates.
        weights: ``(P,)`` ``w_ij >= 0`` (``= 2 tau_ij`` of eq. (1)) [1].
        distances: ``(P,)`` desired distances ``a_ij > 0`` [m].
        leader_weights: ``(m,)`` ``w_i0 >= 0`` of the robot-to-leader terms [1].
        leader_distances: ``(m,)`` desired distances ``a_i0 >= 0`` to the leader x0 [m].
    """

    pairs: np.ndarray
    weights: np.ndarray
    distances: np.ndarray
    leader_weights: np.ndarray
    leader_distances: np.ndarray

    def __post_init__(self) -> None:
        m = self.size
        pairs = np.asarray(self.pairs, dtype=np.int64).reshape(-1, 2)
        if pairs.size and (pairs.min() < 0 or pairs.max() >= m):
            raise ValueError(f'pairs must index robots 0..{m - 1}, got {pairs.tolist()}')
        if np.any(pairs[:, 0] == pairs[:, 1]):
            raise ValueError('pairs must join two different robots')
        key = np.sort(pairs, axis=1)
        if len(np.unique(key, axis=0)) != len(key):
            raise ValueError('pairs must not repeat a pair')
        fields = {'weights': self.weights, 'distances': self.distances}
        for name, value in fields.items():
            if np.shape(value) != (len(pairs),):
                raise ValueError(f'{name} must have one entry per pair ({len(pairs)}), got shape {np.shape(value)}')
        for name in ('weights', 'distances', 'leader_weights', 'leader_distances'):
            value = np.array(getattr(self, name), dtype=float)   # a copy: the caller's array stays writeable
            if not np.all(np.isfinite(value)):
                raise ValueError(f'{name} must be finite, got {value.tolist()}')
            object.__setattr__(self, name, value)
        if np.shape(self.leader_distances) != (m,):
            raise ValueError(f'leader_distances must have shape ({m},), got {np.shape(self.leader_distances)}')
        if np.any(self.weights < 0):
            raise ValueError(f'weights must be >= 0, got {self.weights.tolist()}')
        if np.any(self.leader_weights < 0):
            raise ValueError(f'leader_weights must be >= 0, got {self.leader_weights.tolist()}')
        if np.any(self.distances <= 0):
            raise ValueError(f'distances must be > 0, got {self.distances.tolist()}')
        if np.any(self.leader_distances < 0):
            raise ValueError(f'leader_distances must be >= 0, got {self.leader_distances.tolist()}')
        object.__setattr__(self, 'pairs', key)
        for name in ('pairs', 'weights', 'distances', 'leader_weights', 'leader_distances'):
            getattr(self, name).setflags(write=False)

    @property
    def size(self) -> int:
        """Number of robots m."""
        return int(np.shape(self.leader_weights)[0])

    def weight_matrix(self) -> np.ndarray:
        """``(m, m)`` symmetric matrix of ``w_ij`` (zero where no pair) [1]."""
        w = np.zeros((self.size, self.size))
        w[self.pairs[:, 0], self.pairs[:, 1]] = self.weights
        w[self.pairs[:, 1], self.pairs[:, 0]] = self.weights
        return w

    def distance_matrix(self) -> np.ndarray:
        """``(m, m)`` symmetric matrix of ``a_ij`` (zero where no pair) [m]."""
        a = np.zeros((self.size, self.size))
        a[self.pairs[:, 0], self.pairs[:, 1]] = self.distances
        a[self.pairs[:, 1], self.pairs[:, 0]] = self.distances
        return a

    def partners(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Robot i's partners: ``(indices, weights, distances)`` over the pairs containing i."""
        mask = (self.pairs == i).any(axis=1)
        sel = self.pairs[mask]
        other = np.where(sel[:, 0] == i, sel[:, 1], sel[:, 0])
        return other, self.weights[mask], self.distances[mask]

    def directed_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every pair seen from both robots: ``(rows (2P,), partners (2P,), w (2P,), a (2P,))``.

        Grouped by robot in index order; a robot's entries are in pair order, as :meth:`partners`
        lists them (vectorised: no loop over robots).
        """
        rows = self.pairs.reshape(-1)
        other = self.pairs[:, ::-1].reshape(-1)
        order = np.argsort(rows, kind='stable')
        return (rows[order], other[order], np.repeat(self.weights, 2)[order],
                np.repeat(self.distances, 2)[order])

    def active_pairs(self) -> np.ndarray:
        """``(P', 2)`` the pairs with ``w_ij > 0``: those that shape the formation."""
        return self.pairs[self.weights > 0]


def formation_value(x_tilde: np.ndarray, formation: Formation) -> np.ndarray:
    """F of eq. (1) (with Example 2.1's leader terms) at ``x_tilde`` ``(..., m, n)`` [m]; ``(...)`` [m^4].

    ``F = sum_pairs w_ij (|x~_i - x~_j|^2 - a_ij^2)^2 + sum_i w_i0 (|x~_i|^2 - a_i0^2)^2``.
    """
    x = np.asarray(x_tilde, dtype=float)
    pairs = formation.pairs
    d = x.take(pairs[:, 0], axis=-2) - x.take(pairs[:, 1], axis=-2)
    e = _square_norm(d) - formation.distances**2
    value = (formation.weights * e**2).sum(axis=-1)
    if (formation.leader_weights != 0).any():
        e0 = _square_norm(x) - formation.leader_distances**2
        value = value + (formation.leader_weights * e0**2).sum(axis=-1)
    return value


def _square_norm(v: np.ndarray) -> np.ndarray:
    """``|v|^2`` over the last axis, one coordinate at a time (fast for n = 2, 3)."""
    s = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k] * v[..., k]
    return s


def formation_gradient(x_tilde: np.ndarray, formation: Formation) -> np.ndarray:
    """The analytic gradient dF/dx~ of eq. (6), ``(..., m, n)`` [m^3], at ``x_tilde`` ``(..., m, n)``.

    ``dF/dx~_i = sum_{j: (i,j) pair} 4 w_ij (|d_ij|^2 - a_ij^2) d_ij + 4 w_i0 (|x~_i|^2 - a_i0^2) x~_i``
    with ``d_ij = x~_i - x~_j``.
    """
    x = np.asarray(x_tilde, dtype=float)
    m = formation.size
    i, j = formation.pairs[:, 0], formation.pairs[:, 1]
    d = x[..., i, :] - x[..., j, :]
    e = np.einsum('...pk,...pk->...p', d, d) - formation.distances**2
    g_pair = 4.0 * (formation.weights * e)[..., None] * d
    # Scatter +g to i and -g to j with an incidence matrix: vectorised over batch axes.
    incidence = np.zeros((m, len(i)))
    incidence[i, np.arange(len(i))] = 1.0
    incidence[j, np.arange(len(j))] = -1.0
    grad = np.einsum('mp,...pk->...mk', incidence, g_pair)
    e0 = np.einsum('...mk,...mk->...m', x, x) - formation.leader_distances**2
    return grad + 4.0 * (formation.leader_weights * e0)[..., None] * x


def pair_distances(x: np.ndarray, formation: Formation) -> np.ndarray:
    """``|x_i - x_j|`` for every pair of the formation, ``(..., P)`` [m]."""
    x = np.asarray(x, dtype=float)
    d = x[..., formation.pairs[:, 0], :] - x[..., formation.pairs[:, 1], :]
    return np.linalg.norm(d, axis=-1)


def all_pairs(m: int) -> np.ndarray:
    """``(m (m-1) / 2, 2)`` every pair ``i < j`` of m robots."""
    i, j = np.triu_indices(m, k=1)
    return np.stack([i, j], axis=1)


def ring_pairs(m: int) -> np.ndarray:
    """``(m, 2)`` the pairs between consecutive robots of a ring (polygon sides); m >= 3."""
    if m < 3:
        raise ValueError(f'a ring needs m >= 3 robots, got {m}')
    i = np.arange(m)
    return np.sort(np.stack([i, (i + 1) % m], axis=1), axis=1)


def regular_polygon_positions(m: int, side: float, dimension: int = 2, rotation: float = 0.0) -> np.ndarray:
    """Vertices of a regular m-gon of side ``side`` [m], centred on the origin, ``(m, dimension)``.

    The first vertex lies at angle ``rotation`` [rad] from the x axis; in 3-D the polygon is in
    the z = 0 plane.
    """
    if m < 2:
        raise ValueError(f'a polygon needs m >= 2 robots, got {m}')
    if not side > 0:
        raise ValueError(f'side must be > 0, got {side}')
    if dimension not in (2, 3):
        raise ValueError(f'dimension must be 2 or 3, got {dimension}')
    radius = side / (2.0 * np.sin(np.pi / m))
    angle = rotation + 2.0 * np.pi * np.arange(m) / m
    pos = np.zeros((m, dimension))
    pos[:, 0] = radius * np.cos(angle)
    pos[:, 1] = radius * np.sin(angle)
    return pos


def formation_from_positions(
    targets: np.ndarray,
    pairs: np.ndarray | None = None,
    weight: float | np.ndarray = 1.0,
    leader_weight: float | np.ndarray = 0.0,
) -> Formation:
    """A formation whose target shape is ``targets`` ``(m, n)`` [m; leader frame].

    ``a_ij = |t_i - t_j|`` over ``pairs`` (default: all pairs), ``a_i0 = |t_i|`` (distance to the
    leader at the origin of the leader frame). F is zero exactly on ``targets`` and on its
    rotations about the leader (translations too when ``leader_weight`` is 0).
    """
    t = np.asarray(targets, dtype=float)
    if t.ndim != 2 or t.shape[1] not in (2, 3):
        raise ValueError(f'targets must have shape (m, 2) or (m, 3), got {t.shape}')
    m = t.shape[0]
    p = all_pairs(m) if pairs is None else np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)
    dist = np.linalg.norm(t[p[:, 0]] - t[p[:, 1]], axis=1)
    if np.any(dist <= 0):
        raise ValueError('targets must not place two paired robots at the same point')
    return Formation(
        pairs=p,
        weights=np.broadcast_to(np.asarray(weight, dtype=float), (len(p),)).copy(),
        distances=dist,
        leader_weights=np.broadcast_to(np.asarray(leader_weight, dtype=float), (m,)).copy(),
        leader_distances=np.linalg.norm(t, axis=1),
    )


def regular_polygon(
    m: int,
    side: float,
    pairs: str | np.ndarray = 'all',
    weight: float = 1.0,
    leader_weight: float = 0.0,
    dimension: int = 2,
) -> Formation:
    """A regular m-gon of side ``side`` [m] with the leader at its centre.

    ``pairs`` is ``'all'`` (every pair, distances from the polygon), ``'ring'`` (the sides only),
    or an explicit ``(P, 2)`` array of robot indices. The triangle of Example 2.1 is
    ``regular_polygon(3, 1.0, 'all', 1.0, leader_weight=1.0)`` (``a_i0^2 = 1/3``); Figure 2's
    hexagon is ``regular_polygon(6, side)``.
    """
    if isinstance(pairs, str):
        if pairs == 'all':
            chosen = all_pairs(m)
        elif pairs == 'ring':
            chosen = ring_pairs(m)
        else:
            raise ValueError(f"pairs must be 'all', 'ring' or a list of pairs, got {pairs!r}")
    else:
        chosen = pairs
    return formation_from_positions(regular_polygon_positions(m, side, dimension), chosen, weight, leader_weight)
