"""Robot models that track a reference: the plant interface and its implementations.

The paper's coordination is model independent: a plant only has to track the reference with a
bounded error (Corollary 2.1). Every plant has the same pure interface, vectorised over robots::

    plant.step(state, reference, reference_velocity, dt) -> state
    plant.position(state) -> (m, n)

``state`` is plant specific (the single integrator's state is its position); ``reference`` is
the reference at the start of the step and ``reference_velocity`` its velocity over the step,
both ``(m, n)`` [m, m/s; world frame]; ``dt`` [s]. With that convention a plant that follows the
command exactly keeps a zero tracking error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class PerfectTracking:
    """The robot is at its reference after every step (Theorem 2.1's assumption)."""

    def initial_state(self, position: np.ndarray) -> np.ndarray:
        return np.array(position, dtype=float)

    def step(self, state, reference, reference_velocity, dt):
        return np.asarray(reference, dtype=float) + dt * np.asarray(reference_velocity, dtype=float)

    def position(self, state) -> np.ndarray:
        return state


@dataclass(frozen=True, eq=False)
class SingleIntegrator:
    """``dx/dt = u``, ``u = v_ref + k (x_ref - x)`` saturated to ``|u| <= max_speed``.

    Attributes:
        gain: tracking gain k [1/s]; with ``k dt <= 1`` the Euler step is stable.
        max_speed: speed limit [m/s].
    """

    gain: float
    max_speed: float

    def __post_init__(self) -> None:
        for name in ('gain', 'max_speed'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {v!r}')

    def initial_state(self, position: np.ndarray) -> np.ndarray:
        return np.array(position, dtype=float)

    def command(self, position, reference, reference_velocity) -> np.ndarray:
        """The saturated velocity command ``(m, n)`` [m/s; world frame]."""
        u = np.asarray(reference_velocity, dtype=float) + self.gain * (np.asarray(reference) - position)
        speed = np.linalg.norm(u, axis=-1, keepdims=True)
        scale = np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))
        return u * scale

    def step(self, state, reference, reference_velocity, dt):
        return state + dt * self.command(state, reference, reference_velocity)

    def position(self, state) -> np.ndarray:
        return state
