"""Imperfect range sensors: noise, range-dependent detection, latency and field of view.

The paper's model (Section 3) is an ideal threshold: robot i knows robot j exactly iff
``|x_i - x_j| <= delta_i``. :class:`SensorModel` keeps that as its default and optionally adds,
each seeded through an explicit ``rng``:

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
from dataclasses import dataclass

import numpy as np

from .sensing import distance_matrix, sensing_adjacency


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

    noise_std: float = 0.0
    noise_std_per_m: float = 0.0
    p_near: float = 1.0
    p_far: float = 1.0
    fov: float = 2.0 * np.pi
    latency: float = 0.0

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

    def sense(self, positions: np.ndarray, ranges: np.ndarray, rng: np.random.Generator,
              headings: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One sensing round over all robots.

        Args:
            positions: ``(m, n)`` true positions [m; world frame] (already delayed by the caller
                if there is latency). ranges: ``(m,)`` delta_i [m].
            rng: the random generator (the only source of randomness).
            headings: ``(m,)`` headings [rad; world frame], needed when ``fov < 2 pi``.

        Returns:
            ``(adjacency (m, m) bool, sensed (m, m, n))``: ``sensed[i, j]`` is robot i's
            measurement of robot j's position [m; world frame] (meaningful where adjacent).
        """
        x = np.asarray(positions, dtype=float)
        m = x.shape[0]
        adj = sensing_adjacency(x, ranges)
        dist = distance_matrix(x)
        r = np.asarray(ranges, dtype=float)[:, None]
        if self.p_near < 1 or self.p_far < 1:
            p = self.p_near + (self.p_far - self.p_near) * np.clip(dist / r, 0.0, 1.0)
            adj &= rng.random((m, m)) < p
        if self.fov < 2.0 * np.pi:
            if headings is None:
                raise ValueError('a field of view below 2 pi needs the robots\' headings')
            d = x[None, :, :2] - x[:, None, :2]
            bearing = np.arctan2(d[..., 1], d[..., 0]) - np.asarray(headings, dtype=float)[:, None]
            off = np.abs((bearing + np.pi) % (2.0 * np.pi) - np.pi)
            adj &= off <= 0.5 * self.fov
        sensed = np.broadcast_to(x[None, :, :], (m, m, x.shape[1])).copy()
        std = self.noise_std + self.noise_std_per_m * dist
        if np.any(std > 0):
            sensed += rng.standard_normal(sensed.shape) * std[..., None]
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

    Holds the :class:`DelayLine` of the world and the seeded generator, so that the node and the
    simulator, fed the same ticks, draw the same numbers in the same order.

    Args:
        model: the :class:`SensorModel`. ranges: ``(m,)`` delta_i [m].
        seed: seed of ``np.random.default_rng`` (the only source of randomness).
    """

    def __init__(self, model: SensorModel, ranges: np.ndarray, seed: int) -> None:
        self.model = model
        self.ranges = np.asarray(ranges, dtype=float)
        self.rng = np.random.default_rng(int(seed))
        self._history = DelayLine(model.latency)

    def sense(self, t: float, positions: np.ndarray, headings: np.ndarray, tag=None):
        """Sense the world of ``t - latency``: ``(adjacency (m, m), measured (m, m, n) [m; world], tag)``.

        Args:
            t: the tick's time [s]. positions: ``(m, n)`` true positions at ``t`` [m; world frame]
                (NaN rows: robots not known, never sensed). headings: ``(m,)`` [rad].
            tag: anything that describes this world sample (the simulator passes x0, the node the
                pose stamps); returned with the delayed sample, so the caller knows which instant
                it measured.
        """
        self._history.push(t, (np.array(positions, dtype=float), np.array(headings, dtype=float), tag))
        # Tick times k dt carry rounding: a sample exactly `latency` old must count as that old.
        pos_d, head_d, tag_d = self._history.delayed(t + 1e-9)
        adj, measured = self.model.sense(pos_d, self.ranges, self.rng, head_d)
        return adj, measured, tag_d
