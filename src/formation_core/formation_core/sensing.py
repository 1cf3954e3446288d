"""The sensing digraph of Section 3 and its classification, dense and as edge lists.

Robot i knows robot j only if ``|x_i - x_j| <= delta_i`` (the observer's range; not symmetric).
The digraph has an edge i -> j exactly then. Section 3's three outcomes are told apart by
:func:`classify`, with this rule (checked in this order):

* ``DISCONNECTED``: the digraph has more than one weakly connected component (Sec. 3.2, Fig. 2c);
* ``GLOBAL``: every formation pair (w_ij > 0) is sensed both ways, i -> j and j -> i, so every
  robot evaluates its exact part of dF/dx~ and Theorem 2.1 applies (Sec. 3.1, Fig. 2a);
* ``WEAKLY_CONNECTED``: otherwise: one weakly connected component, every robot observed at
  least implicitly through a semipath, but some formation pair unsensed (Sec. 3.2, Fig. 2b).

Two forms of the same digraph:

* dense: an ``(m, m)`` bool adjacency (:func:`sensing_adjacency`, :func:`classify`), for small
  teams and for the sensor node's messages;
* edge lists: ``src (E,)``, ``dst (E,)`` robot indices, sorted by ``(src, dst)`` (the order of
  ``np.nonzero`` on the dense matrix), for swarms: :class:`NeighbourSearch` finds the candidate
  pairs without an m x m matrix (all pairs below :data:`DENSE_MAX_ROBOTS` robots, else a
  numpy cell grid, :func:`grid_pairs`, kept as a Verlet list with a skin), and :class:`EdgeClassifier` classifies from
  the edges (``scipy.sparse.csgraph`` on a CSR graph, and a shortcut that needs no graph search
  when the formation pairs alone connect the team).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .formation import Formation

#: At most this many robots, :class:`NeighbourSearch` ('auto') lists all m (m - 1) ordered pairs.
DENSE_MAX_ROBOTS = 64

#: The spatial index queries ``max(delta) * (1 + SKIN_FRACTION)``; it is rebuilt once two robots
#: may have closed the skin (the largest displacement since the build, common drift removed).
SKIN_FRACTION = 0.3


class GraphClass(enum.IntEnum):
    """The three formation behaviours of Section 3; values match formation_msgs/FormationStatus."""

    GLOBAL = 0
    WEAKLY_CONNECTED = 1
    DISCONNECTED = 2

    @property
    def label(self) -> str:
        """``'global'``, ``'weakly_connected'`` or ``'disconnected'``."""
        return self.name.lower()


def _square(d: np.ndarray) -> np.ndarray:
    """``|d|^2`` over the last axis, one coordinate at a time (the same rounding for every shape)."""
    s = d[..., 0] * d[..., 0]
    for k in range(1, d.shape[-1]):
        s = s + d[..., k] * d[..., k]
    return s


def _norm(d: np.ndarray) -> np.ndarray:
    """``|d|`` over the last axis, one coordinate at a time (the same rounding for every shape)."""
    return np.sqrt(_square(d))


def distance_matrix(x: np.ndarray) -> np.ndarray:
    """``(..., m, m)`` pairwise distances ``|x_i - x_j|`` of positions ``(..., m, n)`` [m]."""
    x = np.asarray(x, dtype=float)
    return _norm(x[..., :, None, :] - x[..., None, :, :])


def sensing_adjacency(x: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """``(..., m, m)`` bool, ``A[i, j] = |x_i - x_j| <= delta_i`` for ``i != j``.

    Args:
        x: ``(..., m, n)`` true positions [m; world frame].
        ranges: ``(m,)`` sensing ranges delta_i [m].
    """
    dist = distance_matrix(x)
    adj = dist <= np.asarray(ranges, dtype=float)[:, None]
    m = adj.shape[-1]
    adj[..., np.arange(m), np.arange(m)] = False
    return adj


def weak_components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Weakly connected components of a digraph: ``(count, labels (m,))``."""
    from scipy.sparse.csgraph import connected_components
    count, labels = connected_components(np.asarray(adjacency, dtype=bool), directed=True, connection='weak')
    return int(count), labels.astype(np.int64)


def strong_components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Strongly connected components of a digraph: ``(count, labels (m,))``."""
    from scipy.sparse.csgraph import connected_components
    count, labels = connected_components(np.asarray(adjacency, dtype=bool), directed=True, connection='strong')
    return int(count), labels.astype(np.int64)


def mutually_sensed_pairs(adjacency: np.ndarray, formation: Formation) -> np.ndarray:
    """``(P', )`` bool over :meth:`Formation.active_pairs`: pair sensed both ways."""
    p = formation.active_pairs()
    adj = np.asarray(adjacency, dtype=bool)
    return adj[..., p[:, 0], p[:, 1]] & adj[..., p[:, 1], p[:, 0]]


def classify(adjacency: np.ndarray, formation: Formation) -> GraphClass:
    """Section 3's class of the sensing digraph ``(m, m)``, by the rule in the module docstring."""
    count, _ = weak_components(adjacency)
    if count > 1:
        return GraphClass.DISCONNECTED
    if np.all(mutually_sensed_pairs(adjacency, formation)):
        return GraphClass.GLOBAL
    return GraphClass.WEAKLY_CONNECTED


# --- edge lists --------------------------------------------------------------------------------

def edges_from_adjacency(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(src (E,), dst (E,))`` int64 of a dense ``(m, m)`` digraph, sorted by ``(src, dst)``."""
    src, dst = np.nonzero(np.asarray(adjacency, dtype=bool))
    return src.astype(np.int64), dst.astype(np.int64)


def adjacency_from_edges(src: np.ndarray, dst: np.ndarray, m: int) -> np.ndarray:
    """The dense ``(m, m)`` bool digraph of edges ``src -> dst``."""
    adj = np.zeros((m, m), dtype=bool)
    adj[np.asarray(src, dtype=np.int64), np.asarray(dst, dtype=np.int64)] = True
    return adj


def _csr_graph(src: np.ndarray, dst: np.ndarray, m: int):
    """A ``scipy.sparse.csr_matrix`` ``(m, m)`` of the edges (built from the row counts, no m x m array)."""
    import scipy.sparse as sp
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    if src.size and np.any(src[1:] < src[:-1]):
        order = np.argsort(src, kind='stable')
        src, dst = src[order], dst[order]
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=m), out=indptr[1:])
    return sp.csr_matrix((np.ones(src.size, dtype=np.int8), dst, indptr), shape=(m, m))


def weak_components_edges(src: np.ndarray, dst: np.ndarray, m: int) -> tuple[int, np.ndarray]:
    """Weakly connected components of the digraph ``src -> dst`` on m robots: ``(count, labels (m,))``."""
    from scipy.sparse.csgraph import connected_components
    count, labels = connected_components(_csr_graph(src, dst, m), directed=True, connection='weak')
    return int(count), labels.astype(np.int64)


def strong_components_edges(src: np.ndarray, dst: np.ndarray, m: int) -> tuple[int, np.ndarray]:
    """Strongly connected components of the digraph ``src -> dst`` on m robots: ``(count, labels (m,))``."""
    from scipy.sparse.csgraph import connected_components
    count, labels = connected_components(_csr_graph(src, dst, m), directed=True, connection='strong')
    return int(count), labels.astype(np.int64)


def has_edges(keys: np.ndarray, query: np.ndarray) -> np.ndarray:
    """``(Q,)`` bool: which ``query`` keys are among the sorted edge ``keys`` (both int64, ``src * m + dst``)."""
    keys = np.asarray(keys, dtype=np.int64)
    query = np.asarray(query, dtype=np.int64)
    if keys.size == 0:
        return np.zeros(query.shape, dtype=bool)
    pos = np.minimum(np.searchsorted(keys, query), keys.size - 1)
    return keys[pos] == query


class EdgeClassifier:
    """:func:`classify` of one formation's digraphs given as edge lists, without an m x m matrix.

    The rule is the module docstring's. Shortcut: when the active formation pairs alone connect
    all m robots (a ring, a polygon with all pairs) and every pair is sensed at least one way,
    the digraph is weakly connected and no graph search is needed; otherwise the weak components
    come from ``scipy.sparse.csgraph.connected_components`` on the CSR graph of the edges.

    Args:
        formation: the formation (its active pairs, w_ij > 0, and its size m).
    """

    def __init__(self, formation: Formation) -> None:
        self.size = m = formation.size
        p = formation.active_pairs()
        self.pairs = p
        self.forward_keys = p[:, 0] * m + p[:, 1]
        self.backward_keys = p[:, 1] * m + p[:, 0]
        self.pairs_span = m <= 1 or (len(p) > 0 and union_components(p[:, 0], p[:, 1], m) == 1)

    def classify_sensed(self, forward: np.ndarray, backward: np.ndarray, src=None, dst=None) -> GraphClass:
        """The class, given which active pairs are sensed i -> j (``forward``) and j -> i (``backward``).

        ``src`` and ``dst`` (the whole edge list, or a callable returning it) are read only when
        the shortcut does not decide.
        """
        mutual = bool((forward & backward).all())
        if not (self.pairs_span and (forward | backward).all()):
            if callable(src):
                src, dst = src()
            if weak_components_edges(src, dst, self.size)[0] > 1:
                return GraphClass.DISCONNECTED
        return GraphClass.GLOBAL if mutual else GraphClass.WEAKLY_CONNECTED

    def classify(self, src: np.ndarray, dst: np.ndarray) -> GraphClass:
        """The class of the digraph ``src -> dst`` (any order)."""
        src = np.asarray(src, dtype=np.int64)
        dst = np.asarray(dst, dtype=np.int64)
        keys = np.sort(src * self.size + dst)
        return self.classify_sensed(has_edges(keys, self.forward_keys), has_edges(keys, self.backward_keys),
                                    src, dst)


def classify_edges(src: np.ndarray, dst: np.ndarray, formation: Formation) -> GraphClass:
    """Section 3's class of the digraph ``src -> dst`` over ``formation.size`` robots (= :func:`classify`)."""
    return EdgeClassifier(formation).classify(src, dst)


# --- neighbour search --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Candidates:
    """Ordered pairs ``src -> dst`` (``src != dst``) that may be within range, sorted by ``(src, dst)``.

    Attributes:
        src, dst: ``(C,)`` int64 robot indices. key: ``(C,)`` ``src * m + dst``.
        src_range: ``(C,)`` delta of the observer ``src`` [m].
        version: changes whenever the list does (a rebuild).
        complete_within: every pair *not* listed is farther apart than this at the positions the
            list was returned for [m] (``inf`` for the all-pairs list).
    """

    src: np.ndarray
    dst: np.ndarray
    key: np.ndarray
    src_range: np.ndarray
    version: int
    complete_within: float


class NeighbourSearch:
    """The candidate pairs of a range query, for m robots with ranges delta_i (one instance per stream).

    ``'dense'`` lists every ordered pair (no m x m matrix, but m (m - 1) entries); ``'spatial'``
    finds the pairs within ``max(delta) + skin`` on a cell grid (:func:`grid_pairs`) and reuses the
    list (a Verlet list) until some pair may have closed the skin: robots' displacements since
    the build, their mean removed (the distances do not change under a common translation, e.g.
    the leader's), bound how much closer any two can have come. ``'auto'`` is dense up to
    :data:`DENSE_MAX_ROBOTS` robots or with an infinite range, else spatial. Both give the same
    pairs within range; the sensor model then tests every candidate exactly.

    Args:
        ranges: ``(m,)`` delta_i [m], >= 0 (``inf``: senses everyone).
        method: ``'auto'``, ``'dense'`` or ``'spatial'``.
        skin: the Verlet skin [m] (default ``SKIN_FRACTION * max(delta)``).
    """

    METHODS = ('auto', 'dense', 'spatial')

    def __init__(self, ranges: np.ndarray, method: str = 'auto', skin: float | None = None) -> None:
        self.ranges = np.asarray(ranges, dtype=float).reshape(-1)
        m = self.ranges.size
        if method not in self.METHODS:
            raise ValueError(f'neighbour_search must be one of {", ".join(self.METHODS)}, got {method!r}')
        finite = bool(np.all(np.isfinite(self.ranges)))
        if method == 'spatial' and not finite:
            raise ValueError('neighbour_search spatial needs finite sensing ranges (full sensing: use dense or auto)')
        if method == 'auto':
            method = 'dense' if (m <= DENSE_MAX_ROBOTS or not finite) else 'spatial'
        self.method = method
        r_max = float(self.ranges.max()) if m and finite else 0.0
        self.skin = SKIN_FRACTION * r_max if skin is None else float(skin)
        if not (np.isfinite(self.skin) and self.skin >= 0):
            raise ValueError(f'skin must be a finite number >= 0, got {skin!r}')
        self._query_radius = r_max + self.skin
        self._version = 0
        self._cached: Candidates | None = None
        self._built_at: np.ndarray | None = None
        self.rebuilds = 0

    @property
    def size(self) -> int:
        return int(self.ranges.size)

    def _make(self, src: np.ndarray, dst: np.ndarray, complete_within: float) -> Candidates:
        self._version += 1
        m = self.size
        return Candidates(src=src, dst=dst, key=src * m + dst, src_range=np.take(self.ranges, src),
                          version=self._version, complete_within=complete_within)

    def _all_pairs(self) -> Candidates:
        m = self.size
        src = np.repeat(np.arange(m, dtype=np.int64), max(m - 1, 0))
        col = np.tile(np.arange(max(m - 1, 0), dtype=np.int64), m)
        dst = col + (col >= src)                      # skip the diagonal, keep (src, dst) order
        return self._make(src, dst, np.inf)

    def _tree_pairs(self, x: np.ndarray, rows: np.ndarray | None) -> np.ndarray:
        """Sorted keys of the ordered pairs within the query radius (rows: the finite rows, or None: all)."""
        pts = x if rows is None else x[rows]
        keys = grid_pairs(pts, self._query_radius)
        if rows is None:
            return keys
        k = pts.shape[0]                                 # rows ascending: the order is kept
        return rows[keys // k] * self.size + rows[keys % k]

    def candidates(self, x: np.ndarray) -> Candidates:
        """The candidate pairs at positions ``x`` ``(m, n)`` [m] (NaN rows: robots not known, never sensed)."""
        if self.method == 'dense':
            if self._cached is None:
                self._cached = self._all_pairs()
            return self._cached
        x = np.asarray(x, dtype=float)
        m = self.size
        finite = np.isfinite(x).all(axis=1)
        if not finite.all():                         # robots not known: a fresh query, nothing cached
            self._cached, self._built_at = None, None
            keys = self._tree_pairs(x, np.flatnonzero(finite))
            return self._make(keys // m, keys % m, self._query_radius * (1.0 - 1e-12))
        if self._cached is not None:
            moved = x - self._built_at
            moved -= (np.ones(m) @ moved) / m            # any common shift will do: take the mean
            drift = float(np.sqrt(_square(moved).max())) if m else 0.0
            within = self._query_radius * (1.0 - 1e-12) - 2.0 * drift
            if within >= float(self.ranges.max()) * (1.0 + 1e-12):
                c = self._cached
                return Candidates(c.src, c.dst, c.key, c.src_range, c.version, within)
        keys = self._tree_pairs(x, None)
        self._built_at = x.copy()
        self.rebuilds += 1
        self._cached = self._make(keys // m, keys % m, self._query_radius * (1.0 - 1e-12))
        return self._cached


def _offsets(n: int) -> np.ndarray:
    """``(3^n, n)`` every cell offset in {-1, 0, 1}^n."""
    return np.stack(np.meshgrid(*([np.arange(-1, 2)] * n), indexing='ij'), axis=-1).reshape(-1, n)


def grid_pairs(x: np.ndarray, radius: float) -> np.ndarray:
    """Sorted keys ``i * m + j`` of every ordered pair ``i != j`` with ``|x_i - x_j| <= radius`` [m].

    A uniform cell grid of side ``radius`` in numpy: the points are sorted by cell, and each point
    meets the points of its 3^n neighbouring cells (``O(m + pairs)``, no m x m array). Falls back
    to ``scipy.spatial.cKDTree`` when the grid's index would not fit an int64 (a spread of more
    than ~10^6 radii per axis in 3-D).

    Args:
        x: ``(m, n)`` finite positions [m]. radius: > 0 [m].
    """
    x = np.asarray(x, dtype=float)
    m, n = x.shape
    if m < 2:
        return np.zeros(0, dtype=np.int64)
    cell = np.floor((x - x.min(axis=0)) / radius).astype(np.int64) + 1
    dims = cell.max(axis=0) + 2
    if float(np.prod(dims.astype(float))) > 2.0 ** 62:
        from scipy.spatial import cKDTree
        half = cKDTree(x).query_pairs(radius, output_type='ndarray').astype(np.int64)
        a, b = half[:, 0], half[:, 1]
        return np.sort(np.concatenate([a * m + b, b * m + a]))
    stride = np.concatenate([np.cumprod(dims[::-1])[::-1][1:], [1]]).astype(np.int64)
    key = cell @ stride
    order = np.argsort(key, kind='stable')
    sorted_key = key[order]
    target = (key[:, None] + (_offsets(n) @ stride)[None, :]).reshape(-1)
    lo = np.searchsorted(sorted_key, target, 'left')
    count = np.searchsorted(sorted_key, target, 'right') - lo
    total = int(count.sum())
    src = np.repeat(np.repeat(np.arange(m, dtype=np.int64), 3 ** n), count)
    first = np.repeat(lo - (np.cumsum(count) - count), count)
    dst = order[first + np.arange(total)]
    keep = src != dst
    src, dst = src[keep], dst[keep]
    near = _norm(np.take(x, src, axis=0) - np.take(x, dst, axis=0)) <= radius
    return np.sort(src[near] * m + dst[near])


def union_components(a: np.ndarray, b: np.ndarray, m: int) -> int:
    """Number of connected components of the undirected graph with edges ``a - b`` on m nodes.

    Hook-and-compress label propagation in numpy (every label only decreases, so it ends):
    no scipy import, for the one-off checks of a formation's pairs.
    """
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    parent = np.arange(m, dtype=np.int64)
    while True:
        pa, pb = parent[a], parent[b]
        differ = pa != pb
        if not differ.any():
            return int(np.count_nonzero(parent == np.arange(m)))
        np.minimum.at(parent, np.maximum(pa, pb)[differ], np.minimum(pa, pb)[differ])
        while True:                                      # point every node at its root
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped


def candidate_distances(x: np.ndarray, candidates: Candidates) -> np.ndarray:
    """``(C,)`` ``|x_src - x_dst|`` of the candidate pairs [m] (the same rounding as :func:`distance_matrix`)."""
    x = np.asarray(x, dtype=float)
    return _norm(x.take(candidates.src, axis=0) - x.take(candidates.dst, axis=0))


def min_pair_distance(x: np.ndarray, candidates: Candidates | None = None,
                      distances: np.ndarray | None = None) -> float:
    """The smallest distance between two robots at positions ``x`` ``(m, n)`` [m] (``inf`` below 2 robots).

    With the candidate list of ``x`` (and its :func:`candidate_distances`) it is the smallest
    listed distance whenever that is within ``complete_within``; otherwise a grid search of growing radius.
    """
    x = np.asarray(x, dtype=float)
    m = x.shape[0]
    if m < 2:
        return float('inf')
    if candidates is not None:
        if distances is None:
            distances = candidate_distances(x, candidates)
        if distances.size:
            best = float(distances.min())
            if best <= candidates.complete_within:
                return best
    if m <= DENSE_MAX_ROBOTS:
        i, j = np.triu_indices(m, k=1)
        return float(_norm(x[i] - x[j]).min())
    spread = float(np.max(np.ptp(x, axis=0)))
    radius = max(spread / np.sqrt(m), 1e-9 * max(spread, 1.0), 1e-300)
    while True:                                          # widen until some pair is found
        keys = grid_pairs(x, radius)
        if keys.size:
            return float(_norm(np.take(x, keys // m, axis=0) - np.take(x, keys % m, axis=0)).min())
        radius *= 2.0
