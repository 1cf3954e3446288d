"""Leader paths p0(s) and the virtual leader's s0 law, eqs. (3) and (9).

A path maps the scalar path parameter s to a point ``p0(s)`` in R^n [m; world frame]; its
derivative ``p0'(s)`` never vanishes (the paper's smoothness assumption). The leader is
``x0 = p0(s0)`` with ``ds0/dt = c0 / |p0'(s0)| * exp(-alpha0 rho_a)`` (eq. 9): with rho_a = 0 it
moves at c0 metres of path per second whatever the parameterisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _vector(name: str, value, dimension: int | None = None) -> np.ndarray:
    v = np.array(value, dtype=float)          # a copy: the caller's array stays writeable
    if v.ndim != 1 or v.shape[0] not in (2, 3) or (dimension is not None and v.shape[0] != dimension):
        want = f'{dimension}' if dimension is not None else '2 or 3'
        raise ValueError(f'{name} must be a vector of {want} numbers, got {np.asarray(value).tolist()}')
    if not np.all(np.isfinite(v)):
        raise ValueError(f'{name} must be finite, got {v.tolist()}')
    v.setflags(write=False)
    return v


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
    return v


@dataclass(frozen=True, eq=False)
class StraightLine:
    """``p0(s) = start + s * direction``; ``|p0'| = |direction|`` [m per unit s]."""

    start: np.ndarray
    direction: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, 'start', _vector('start', self.start))
        object.__setattr__(self, 'direction', _vector('direction', self.direction, self.start.shape[0]))
        if np.linalg.norm(self.direction) == 0:
            raise ValueError('direction must be non-zero (the path must be smooth: |p0\'| != 0)')

    @property
    def dimension(self) -> int:
        return self.start.shape[0]

    def position(self, s):
        s = np.asarray(s, dtype=float)[..., None]
        return self.start + s * self.direction

    def derivative(self, s):
        s = np.asarray(s, dtype=float)[..., None]
        return np.broadcast_to(self.direction, s.shape[:-1] + self.direction.shape).copy()


@dataclass(frozen=True, eq=False)
class Circle:
    """``p0(s) = center + radius (cos s, sin s[, 0])``, s in radians; ``|p0'| = radius``."""

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', _vector('center', self.center))
        object.__setattr__(self, 'radius', _positive('radius', self.radius))

    @property
    def dimension(self) -> int:
        return self.center.shape[0]

    def _planar(self, a, b):
        out = np.zeros(np.shape(a) + (self.dimension,))
        out[..., 0], out[..., 1] = a, b
        return out

    def position(self, s):
        s = np.asarray(s, dtype=float)
        return self.center + self.radius * self._planar(np.cos(s), np.sin(s))

    def derivative(self, s):
        s = np.asarray(s, dtype=float)
        return self.radius * self._planar(-np.sin(s), np.cos(s))


@dataclass(frozen=True, eq=False)
class Sinusoid:
    """``p0(s) = origin + (s, amplitude sin(2 pi s / period)[, 0])`` (Figure 1's path); s in m along x."""

    origin: np.ndarray
    amplitude: float
    period: float

    def __post_init__(self) -> None:
        object.__setattr__(self, 'origin', _vector('origin', self.origin))
        amp = float(self.amplitude)
        if not np.isfinite(amp):
            raise ValueError(f'amplitude must be finite, got {self.amplitude!r}')
        object.__setattr__(self, 'amplitude', amp)
        object.__setattr__(self, 'period', _positive('period', self.period))

    @property
    def dimension(self) -> int:
        return self.origin.shape[0]

    def position(self, s):
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape + (self.dimension,))
        out[..., 0] = s
        out[..., 1] = self.amplitude * np.sin(2.0 * np.pi * s / self.period)
        return self.origin + out

    def derivative(self, s):
        s = np.asarray(s, dtype=float)
        out = np.zeros(s.shape + (self.dimension,))
        out[..., 0] = 1.0
        out[..., 1] = self.amplitude * 2.0 * np.pi / self.period * np.cos(2.0 * np.pi * s / self.period)
        return out


@dataclass(frozen=True, eq=False)
class Polyline:
    """The polyline through ``waypoints`` ``(k, n)``, parameterised by arc length s [m].

    ``|p0'| = 1`` everywhere; before the first and after the last waypoint the path continues
    along the first and last segments, so the leader never stops.
    """

    waypoints: np.ndarray

    def __post_init__(self) -> None:
        w = np.array(self.waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2 or w.shape[1] not in (2, 3):
            raise ValueError(f'waypoints must be a list of at least 2 points of 2 or 3 numbers, got shape {w.shape}')
        if not np.all(np.isfinite(w)):
            raise ValueError('waypoints must be finite')
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if np.any(seg == 0):
            raise ValueError('waypoints must not repeat consecutively (|p0\'| must be non-zero)')
        w.setflags(write=False)
        object.__setattr__(self, 'waypoints', w)
        object.__setattr__(self, '_cumulative', np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def dimension(self) -> int:
        return self.waypoints.shape[1]

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self._cumulative[-1])

    def _segment(self, s):
        k = np.searchsorted(self._cumulative, s, side='right') - 1
        return np.clip(k, 0, len(self.waypoints) - 2)

    def derivative(self, s):
        s = np.asarray(s, dtype=float)
        k = self._segment(s)
        d = self.waypoints[k + 1] - self.waypoints[k]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def position(self, s):
        s = np.asarray(s, dtype=float)
        k = self._segment(s)
        return self.waypoints[k] + (s - self._cumulative[k])[..., None] * self.derivative(s)


Path = StraightLine | Circle | Sinusoid | Polyline


def leader_rate(path: Path, s0: float, rho_a: float, c0: float, alpha0: float) -> float:
    """``ds0/dt = c0 / |p0'(s0)| exp(-alpha0 rho_a)``, eq. (9) [units of s per second].

    Args:
        s0: path parameter. rho_a: aggregate tracking error of eq. (8) [m].
        c0: leader speed along the path with rho_a = 0 [m/s]. alpha0: slow-down gain [1/m].
    """
    return float(c0 / np.linalg.norm(path.derivative(s0)) * np.exp(-alpha0 * rho_a))


def advance_leader(path: Path, s0: float, rho_a: float, c0: float, alpha0: float, dt: float) -> float:
    """s0 after ``dt`` [s] of eq. (9) with rho_a held, by the explicit midpoint rule."""
    mid = s0 + 0.5 * dt * leader_rate(path, s0, rho_a, c0, alpha0)
    return s0 + dt * leader_rate(path, mid, rho_a, c0, alpha0)


def leader_velocity(path: Path, s0: float, s0_rate: float) -> np.ndarray:
    """``dx0/dt = p0'(s0) ds0/dt`` ``(n,)`` [m/s; world frame]."""
    return path.derivative(s0) * s0_rate
