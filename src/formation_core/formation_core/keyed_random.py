"""Random numbers keyed by what they are for, not by how many were drawn before them.

The sensor's draws (detection and noise) must not depend on the history of the generator: a
sensor restarted at tick k, a batch simulator started from tick k, or a sensor that skipped a
robot for a tick must draw for the pair (i, j) at tick k what an uninterrupted run draws. So each
number is a pure function of its key::

    (seed, stamp [ns], observer id, target id, stream)

``stamp`` is the instant of the sensing round (a lock-step tick's exact stamp, the batch
simulator's ``tick_nanoseconds``); ``stream`` tells the draws of one pair apart (0: detection,
1, 2, ...: noise). This is a counter-based generator, as Philox is: the key is hashed into 64
random bits, here by chaining the SplitMix64 finaliser (Steele, Lea and Flood, 2014; the
bijective 64-bit mixer that seeds numpy's and Java's generators), vectorised over pairs with
numpy's wrapping uint64 arithmetic. A uniform takes the top 53 bits; a normal is Box-Muller on two
uniforms of consecutive streams.
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = 0x9E3779B97F4A7C15
_MASK = (1 << 64) - 1


def _mix(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser on uint64 arrays (a bijection of 64-bit words; arithmetic wraps)."""
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def _word(value: int) -> np.uint64:
    """A Python integer as a 64-bit word (two's complement for a negative one)."""
    return np.uint64(int(value) & _MASK)


def tick_nanoseconds(k: int, control_hz: float) -> int:
    """The exact stamp of lock-step tick k [ns]: ``round(k 1e9 / control_hz)`` (formation_ros.lockstep.Ticks)."""
    return round(k * 1e9 / float(control_hz))


class KeyedDraws:
    """The keyed generator of one seed: :meth:`uniform` and :meth:`normal` of ``(stamp, observer, target)``.

    Args:
        seed: an integer >= 0 (the scenario's ``sensing.seed``).
    """

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)
        self._base = _mix(np.array([_word(self.seed) ^ _word(_GOLDEN)], dtype=np.uint64))[0]

    def pairs(self, stamp_ns: int, observers: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The keys of the pairs ``(seed, stamp_ns, observers[e], targets[e])``, hashed: ``(E,)`` uint64."""
        with np.errstate(over='ignore'):
            head = _mix(np.array([self._base ^ _word(stamp_ns)], dtype=np.uint64))
            h = _mix(head ^ np.asarray(observers, dtype=np.int64).astype(np.uint64))
            return _mix(h ^ np.asarray(targets, dtype=np.int64).astype(np.uint64))

    @staticmethod
    def uniform_of(pairs: np.ndarray, stream: int) -> np.ndarray:
        """Uniform numbers in [0, 1) ``(E,)`` of hashed pair keys (:meth:`pairs`) and a stream (53 bits each)."""
        with np.errstate(over='ignore'):
            bits = _mix(pairs ^ _word(_GOLDEN * (int(stream) + 1)))
        return (bits >> np.uint64(11)).astype(np.float64) * 2.0**-53

    def uniform(self, stamp_ns: int, observers: np.ndarray, targets: np.ndarray, stream: int) -> np.ndarray:
        """Uniform numbers in [0, 1) ``(E,)``, one per pair."""
        return self.uniform_of(self.pairs(stamp_ns, observers, targets), stream)

    def normal(self, stamp_ns: int, observers: np.ndarray, targets: np.ndarray, n: int,
               first_stream: int = 1) -> np.ndarray:
        """Standard normal numbers ``(E, n)``, one row per pair: Box-Muller on the uniforms of
        streams ``first_stream, first_stream + 1, ...`` (two per pair of columns)."""
        keys = self.pairs(stamp_ns, observers, targets)
        out = np.empty((keys.size, n))
        for col in range(0, n, 2):
            stream = first_stream + col
            radius = np.sqrt(-2.0 * np.log(1.0 - self.uniform_of(keys, stream)))
            angle = 2.0 * np.pi * self.uniform_of(keys, stream + 1)
            out[:, col] = radius * np.cos(angle)
            if col + 1 < n:
                out[:, col + 1] = radius * np.sin(angle)
        return out
