"""Imperfect range sensors: noise, range-dependent detection, latency and field of view.

The paper's model (Section 3) is an ideal threshold: robot i knows robot j exactly iff
``|x_i - x_j| <= delta_i``. :class:`SensorModel` keeps that as its default and optionally adds,
each drawn from :class:`formation_core.keyed_random.KeyedDraws`, keyed by (seed, the round's
stamp, observer id, target id), so no draw depends on the draws before it:

* Gaussian noise on sensed positions, ``std = noise_std + noise_std_per_m * r`` per axis [m];
* a detection probability falling linearly with range, ``p(r) = p_near + (p_far - p_near) r / delta_i``
  (both 1 by default), drawn independently per pair and tick;
* a field of view: j is visible only if the angle between robot i's heading and ``x_j - x_i``
  is at most ``fov / 2`` (default 2 pi: all around; needs headings, planar);
* a latency: what is sensed at t is the world at ``t - latency`` (:class:`DelayLine`).

The range test is applied to the true distance, then detection, then noise, so a detected
neighbour is always one within range.
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass

import numpy as np

from . import defaults as D
from .keyed_random import KeyedDraws
from .sensing import Candidates, NeighbourSearch, candidate_distances


@dataclass(frozen=True, eq=False)
class SensorModel:
    """Sensor imperfections (all optional; defaults give the paper's ideal threshold).

    Attributes:
        noise_std: position noise std per axis at zero range [m], >= 0.
        noise_std_per_m: additional std per metre of range [m/m], >= 0.
        p_near: detection probability at zero range, in [0, 1].
        p_far: detection probability at the range delta_i, in [0, 1].
        fov: field of view [rad], in (0, 2 pi].
        latency: delay of the sensed world [s], >= 0.
    """

    noise_std: float = D.DEFAULT_NOISE_STD
    noise_std_per_m: float = D.DEFAULT_NOISE_STD_PER_M
    p_near: float = D.DEFAULT_P_NEAR
    p_far: float = D.DEFAULT_P_FAR
    fov: float = D.DEFAULT_FOV
    latency: float = D.DEFAULT_LATENCY

    def __post_init__(self) -> None:
        for name in ('noise_std', 'noise_std_per_m', 'latency'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be a finite number >= 0, got {v!r}')
        for name in ('p_near', 'p_far'):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f'{name} must be in [0, 1], got {v!r}')
        if not (np.isfinite(self.fov) and 0.0 < self.fov <= 2.0 * np.pi + 1e-12):
            raise ValueError(f'fov must be in (0, 2 pi] rad, got {self.fov!r}')

    @property
    def ideal(self) -> bool:
        """The paper's perfect threshold (no randomness, no latency, all-round view)."""
        return (self.noise_std == 0 and self.noise_std_per_m == 0 and self.p_near == 1 and self.p_far == 1
                and self.fov >= 2.0 * np.pi and self.latency == 0)

    @property
    def random(self) -> bool:
        """The model draws random numbers (detection below 1 or noise)."""
        return self.p_near < 1 or self.p_far < 1 or self.noise_std > 0 or self.noise_std_per_m > 0

    def sense_edges(self, positions: np.ndarray, ranges: np.ndarray, draws: KeyedDraws, stamp_ns: int = 0,
                    headings: np.ndarray | None = None, candidates: Candidates | None = None,
                    ids: np.ndarray | None = None) -> EdgeSensing:
        """One sensing round over all robots, as an edge list.

        Every draw is keyed by the pair and the round (:class:`~formation_core.keyed_random.KeyedDraws`
        of ``(stamp_ns, ids[observer], ids[target])``), so the numbers drawn depend only on who
        senses whom and when, not on how the candidates were found, on the other pairs, or on the
        rounds before: stream 0 a uniform for detection (when ``p_near`` or ``p_far`` is below
        1), streams 1.. the n normals of the noise on a detected pair (when a noise std is above
        0). :meth:`sense` is this function made dense.

        Args:
            positions: ``(m, n)`` true positions [m; world frame] (already delayed by the caller
                if there is latency; NaN rows: robots not known, never sensed). ranges: ``(m,)`` delta_i [m].
            draws: the keyed generator (the only source of randomness). stamp_ns: the round's stamp [ns].
            headings: ``(m,)`` headings [rad; world frame], needed when ``fov < 2 pi``.
            candidates: the pairs to test (:meth:`formation_core.sensing.NeighbourSearch.candidates`
                of ``positions``); default every ordered pair.
            ids: ``(m,)`` the robots' ids (the draws' keys); default ``0..m-1``.
        """
        x = np.asarray(positions, dtype=float)
        ids = np.arange(x.shape[0]) if ids is None else np.asarray(ids, dtype=np.int64)
        if candidates is None:
            candidates = NeighbourSearch(ranges, 'dense').candidates(x)
        dist = candidate_distances(x, candidates)
        ok = dist <= candidates.src_range
        if self.p_near < 1 or self.p_far < 1 or self.fov < 2.0 * np.pi:
            inside = np.flatnonzero(ok)
            keep = np.ones(inside.size, dtype=bool)
            src_in = candidates.src[inside]
            if self.p_near < 1 or self.p_far < 1:
                d_in = dist[inside]
                p = self.p_near + (self.p_far - self.p_near) * np.clip(d_in / candidates.src_range[inside], 0.0, 1.0)
                keys = draws.pairs(stamp_ns, np.take(ids, src_in), np.take(ids, candidates.dst[inside]))
                keep &= draws.uniform_of(keys, 0) < p
            if self.fov < 2.0 * np.pi:
                if headings is None:
                    raise ValueError('a field of view below 2 pi needs the robots\' headings')
                dst_in = candidates.dst[inside]
                d = np.take(x[:, :2], dst_in, axis=0) - np.take(x[:, :2], src_in, axis=0)
                bearing = np.arctan2(d[:, 1], d[:, 0]) - np.take(np.asarray(headings, dtype=float), src_in)
                off = np.abs((bearing + np.pi) % (2.0 * np.pi) - np.pi)
                keep &= off <= 0.5 * self.fov
            ok = np.zeros_like(ok)
            ok[inside[keep]] = True
        measured = None
        if self.noise_std > 0 or self.noise_std_per_m > 0:
            edge = np.flatnonzero(ok)
            std = self.noise_std + self.noise_std_per_m * dist[edge]
            dst = candidates.dst[edge]
            measured = x.take(dst, axis=0)
            measured += draws.normal(stamp_ns, np.take(ids, candidates.src[edge]), np.take(ids, dst),
                                     measured.shape[1]) * std[:, None]
        return EdgeSensing(candidates=candidates, detected=ok, distance=dist, positions=x, noisy=measured)

    def sense(self, positions: np.ndarray, ranges: np.ndarray, draws: KeyedDraws, stamp_ns: int = 0,
              headings: np.ndarray | None = None, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One sensing round over all robots, dense (:meth:`sense_edges`, the same draws).

        Args:
            positions: ``(m, n)`` true positions [m; world frame] (already delayed by the caller
                if there is latency). ranges: ``(m,)`` delta_i [m].
            draws, stamp_ns, headings, ids: as for :meth:`sense_edges`.

        Returns:
            ``(adjacency (m, m) bool, sensed (m, m, n))``: ``sensed[i, j]`` is robot i's
            measurement of robot j's position [m; world frame] (meaningful where adjacent).
        """
        return self.sense_edges(positions, ranges, draws, stamp_ns, headings, ids=ids).dense()


@dataclass(frozen=True, eq=False)
class EdgeSensing:
    """One sensing round as an edge list over the candidate pairs.

    Attributes:
        candidates: the pairs tested (:class:`formation_core.sensing.Candidates`, sorted by
            ``(src, dst)``).
        detected: ``(C,)`` bool: the candidate is an edge (within range, detected, in view).
        distance: ``(C,)`` true distance of each candidate [m].
        positions: ``(m, n)`` the world that was sensed [m; world frame].
        noisy: ``(E, n)`` the measured positions of the edges in order [m; world frame], or None
            when the model adds no noise (a measurement is then the true position).
    """

    candidates: Candidates
    detected: np.ndarray
    distance: np.ndarray
    positions: np.ndarray
    noisy: np.ndarray | None

    @functools.cached_property
    def keys(self) -> np.ndarray:
        """``(E,)`` int64 ``src * m + dst`` of the edges, sorted."""
        return self.candidates.key[self.detected]

    @functools.cached_property
    def src(self) -> np.ndarray:
        """``(E,)`` the observing robot of each edge (sorted with ``dst`` by ``(src, dst)``)."""
        return self.candidates.src[self.detected]

    @functools.cached_property
    def dst(self) -> np.ndarray:
        """``(E,)`` the observed robot of each edge."""
        return self.candidates.dst[self.detected]

    @property
    def measured(self) -> np.ndarray:
        """``(E, n)`` robot src[e]'s measurement of robot dst[e] [m; world frame]."""
        if self.noisy is not None:
            return self.noisy
        return self.positions.take(self.dst, axis=0)

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """``(adjacency (m, m) bool, sensed (m, m, n))`` as :meth:`SensorModel.sense` returns them."""
        x = self.positions
        m = x.shape[0]
        adj = np.zeros((m, m), dtype=bool)
        adj[self.src, self.dst] = True
        sensed = np.broadcast_to(x[None, :, :], (m, m, x.shape[1])).copy()
        if self.noisy is not None:
            sensed[self.src, self.dst] = self.noisy
        return adj, sensed


class DelayLine:
    """Samples ``(t, value)`` kept for ``latency`` seconds; :meth:`at` returns the newest sample at or before ``t``."""

    def __init__(self, latency: float) -> None:
        self.latency = float(latency)
        self._samples: collections.deque = collections.deque()

    def push(self, t: float, value) -> None:
        self._samples.append((float(t), value))
        while len(self._samples) > 1 and self._samples[1][0] <= t - self.latency:
            self._samples.popleft()

    def delayed(self, t: float):
        """The value at ``t - latency`` (the oldest kept if none is that old yet); None if empty."""
        if not self._samples:
            return None
        target = t - self.latency
        best = self._samples[0][1]
        for ts, value in self._samples:
            if ts <= target:
                best = value
            else:
                break
        return best


class SensingStage:
    """One sensing round per tick, as the sensor simulator node and the batch simulator do it.

    Holds the :class:`DelayLine` of the world, the keyed generator and the neighbour search, so
    that the node (:meth:`sense`, dense) and the simulator (:meth:`sense_edges`, edge lists), fed
    the same ticks, draw the same numbers: both run :meth:`SensorModel.sense_edges`, whose draws
    are keyed by the round's stamp and the pair, not by the search method or what came before.

    Args:
        model: the :class:`SensorModel`. ranges: ``(m,)`` delta_i [m].
        seed: seed of the :class:`~formation_core.keyed_random.KeyedDraws` (the only source of randomness).
        neighbour_search: :class:`formation_core.sensing.NeighbourSearch` method (``'auto'``,
            ``'dense'`` or ``'spatial'``).
        ids: ``(m,)`` the robots' ids, the draws' keys (default ``0..m-1``).
    """

    def __init__(self, model: SensorModel, ranges: np.ndarray, seed: int, neighbour_search: str = 'auto',
                 ids: np.ndarray | None = None) -> None:
        self.model = model
        self.ranges = np.asarray(ranges, dtype=float)
        self.draws = KeyedDraws(int(seed))
        self.ids = np.arange(self.ranges.size) if ids is None else np.asarray(ids, dtype=np.int64)
        self.search = NeighbourSearch(self.ranges, neighbour_search)
        self._history = DelayLine(model.latency)

    def remember(self, t: float, positions: np.ndarray, headings: np.ndarray, tag=None) -> None:
        """Take the world of ``t`` into the delay line without sensing it (a restarted sensor's past
        ticks, which the sensor before it sensed): the rounds after see it as they would have."""
        self._history.push(t, (np.array(positions, dtype=float), np.array(headings, dtype=float), tag))

    def sense_edges(self, t: float, positions: np.ndarray, headings: np.ndarray, tag=None,
                    stamp_ns: int | None = None):
        """Sense the world of ``t - latency``: ``(EdgeSensing, headings (m,) [rad], tag)`` of that world.

        Args: as :meth:`sense`.
        """
        self.remember(t, positions, headings, tag)
        # Tick times k dt carry rounding: a sample exactly `latency` old must count as that old.
        pos_d, head_d, tag_d = self._history.delayed(t + 1e-9)
        edges = self.model.sense_edges(pos_d, self.ranges, self.draws, round(t * 1e9) if stamp_ns is None else stamp_ns,
                                       head_d, self.search.candidates(pos_d), self.ids)
        return edges, head_d, tag_d

    def sense(self, t: float, positions: np.ndarray, headings: np.ndarray, tag=None, stamp_ns: int | None = None):
        """Sense the world of ``t - latency``: ``(adjacency (m, m), measured (m, m, n) [m; world], tag)``.

        Args:
            t: the tick's time [s]. positions: ``(m, n)`` true positions at ``t`` [m; world frame]
                (NaN rows: robots not known, never sensed). headings: ``(m,)`` [rad].
            tag: anything that describes this world sample (the simulator passes x0, the node the
                pose stamps); returned with the delayed sample, so the caller knows which instant
                it measured.
            stamp_ns: the round's stamp [ns], the draws' key (a lock-step tick's exact stamp);
                None: ``round(t 1e9)``.
        """
        edges, _, tag_d = self.sense_edges(t, positions, headings, tag, stamp_ns)
        adj, measured = edges.dense()
        return adj, measured, tag_d
