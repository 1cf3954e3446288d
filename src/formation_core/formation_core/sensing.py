"""The sensing digraph of Section 3 and its classification.

Robot i knows robot j only if ``|x_i - x_j| <= delta_i`` (the observer's range; not symmetric).
The digraph has an edge i -> j exactly then. Section 3's three outcomes are told apart by
:func:`classify`, with this rule (checked in this order):

* ``DISCONNECTED``: the digraph has more than one weakly connected component (Sec. 3.2, Fig. 2c);
* ``GLOBAL``: every formation pair (w_ij > 0) is sensed both ways, i -> j and j -> i, so every
  robot evaluates its exact part of dF/dx~ and Theorem 2.1 applies (Sec. 3.1, Fig. 2a);
* ``WEAKLY_CONNECTED``: otherwise: one weakly connected component, every robot observed at
  least implicitly through a semipath, but some formation pair unsensed (Sec. 3.2, Fig. 2b).
"""

from __future__ import annotations

import enum

import numpy as np
from scipy.sparse.csgraph import connected_components

from .formation import Formation


class GraphClass(enum.IntEnum):
    """The three formation behaviours of Section 3; values match formation_msgs/FormationStatus."""

    GLOBAL = 0
    WEAKLY_CONNECTED = 1
    DISCONNECTED = 2

    @property
    def label(self) -> str:
        """``'global'``, ``'weakly_connected'`` or ``'disconnected'``."""
        return self.name.lower()


def distance_matrix(x: np.ndarray) -> np.ndarray:
    """``(..., m, m)`` pairwise distances ``|x_i - x_j|`` of positions ``(..., m, n)`` [m]."""
    x = np.asarray(x, dtype=float)
    d = x[..., :, None, :] - x[..., None, :, :]
    return np.sqrt(np.einsum('...ijk,...ijk->...ij', d, d))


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
    count, labels = connected_components(np.asarray(adjacency, dtype=bool), directed=True, connection='weak')
    return int(count), labels.astype(np.int64)


def strong_components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Strongly connected components of a digraph: ``(count, labels (m,))``."""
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
