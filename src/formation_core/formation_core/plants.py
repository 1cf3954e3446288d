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
        check_positive(self, 'gain', 'max_speed')

    def initial_state(self, position: np.ndarray) -> np.ndarray:
        return np.array(position, dtype=float)

    def command(self, position, reference, reference_velocity) -> np.ndarray:
        """The saturated velocity command ``(m, n)`` [m/s; world frame]."""
        u = np.asarray(reference_velocity, dtype=float) + self.gain * (np.asarray(reference) - position)
        return _saturate(u, self.max_speed)

    def step(self, state, reference, reference_velocity, dt):
        return state + dt * self.command(state, reference, reference_velocity)

    def position(self, state) -> np.ndarray:
        return state


def unstable_step(kind: str, gain: float, damping: float, dt: float) -> float | None:
    """The quantity by which a plant's discrete step of ``dt`` [s] is unstable, or None if it is stable.

    ``'double_integrator'``: semi-implicit Euler of x'' = -k^2 x - k_d x' is stable iff
    (k dt)^2 + 2 k_d dt < 4 (Jury's criterion on its 2x2 step matrix, which also gives k_d dt < 2);
    returns (k dt)^2 + 2 k_d dt when it is >= 4. Every other model's Euler step of
    x' = k (x_ref - x) is stable iff k dt <= 1; returns k dt when it is > 1.
    """
    if kind == 'double_integrator':
        jury = (gain * dt)**2 + 2.0 * damping * dt
        return None if jury < 4.0 else jury
    return None if gain * dt <= 1.0 else gain * dt


def _norm_last(v: np.ndarray) -> np.ndarray:
    """``|v|`` over the last axis (kept, length 1), summed one coordinate at a time (fast for n = 2, 3)."""
    s = v[..., 0:1] * v[..., 0:1]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k:k + 1] * v[..., k:k + 1]
    return np.sqrt(s)


def _saturate(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of ``v`` ``(m, n)`` down to norm <= limit."""
    return v * np.minimum(1.0, limit / np.maximum(_norm_last(v), 1e-300))


def check_positive(obj, *names: str) -> None:
    """ValueError naming the first of ``names`` whose attribute of ``obj`` is not a finite number > 0."""
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f'{name} must be a finite number > 0, got {v!r}')


@dataclass(frozen=True, eq=False)
class DoubleIntegrator:
    """``d2x/dt2 = a``, ``a = k_p (x_ref - x) + k_d (v_ref - v)`` with ``|a| <= max_accel``, ``|v| <= max_speed``.

    State ``(m, 2n)``: position then velocity [m, m/s; world frame]. Semi-implicit Euler: the
    velocity is updated first and the position moves with the new velocity.

    Attributes:
        gain: position gain k_p [1/s^2]. damping: velocity gain k_d [1/s].
        max_speed: [m/s]. max_accel: [m/s^2].
    """

    gain: float
    damping: float
    max_speed: float
    max_accel: float

    def __post_init__(self) -> None:
        check_positive(self, 'gain', 'damping', 'max_speed', 'max_accel')

    def initial_state(self, position: np.ndarray) -> np.ndarray:
        p = np.array(position, dtype=float)
        return np.concatenate([p, np.zeros_like(p)], axis=-1)

    def step(self, state, reference, reference_velocity, dt):
        n = state.shape[-1] // 2
        x, v = state[..., :n], state[..., n:]
        a = self.gain * (np.asarray(reference) - x) + self.damping * (np.asarray(reference_velocity) - v)
        v_new = _saturate(v + dt * _saturate(a, self.max_accel), self.max_speed)
        return np.concatenate([x + dt * v_new, v_new], axis=-1)

    def position(self, state) -> np.ndarray:
        return state[..., : state.shape[-1] // 2]


@dataclass(frozen=True, eq=False)
class Unicycle:
    """A differential-drive robot (planar) tracking its reference with a look-ahead point.

    State ``(m, 4)``: ``x, y, heading theta, forward speed v`` [m, m, rad, m/s; world frame].
    The point ``q = (x, y) + L (cos theta, sin theta)`` is feedback-linearised: the commanded
    ``dq/dt = v_ref + k (x_ref - q)`` maps to ``(v, omega)`` through the invertible matrix
    ``[[cos, sin], [-sin / L, cos / L]]``, then v is limited in rate (``max_accel``) and size
    (``max_speed``) and omega to ``max_turn_rate``. The robot's position is its body centre, so
    its tracking error rho_i = |x_i - x_id| settles near L: Corollary 2.1's look-ahead rho > 0.

    Attributes:
        look_ahead: L [m]. gain: k [1/s]. max_speed: [m/s]. max_accel: [m/s^2].
        max_turn_rate: [rad/s].
    """

    look_ahead: float
    gain: float
    max_speed: float
    max_accel: float
    max_turn_rate: float

    def __post_init__(self) -> None:
        check_positive(self, 'look_ahead', 'gain', 'max_speed', 'max_accel', 'max_turn_rate')

    def initial_state(self, position: np.ndarray, heading: np.ndarray | float = 0.0) -> np.ndarray:
        p = np.array(position, dtype=float)
        if p.shape[-1] != 2:
            raise ValueError(f'a unicycle is planar: position must have 2 coordinates, got {p.shape[-1]}')
        th = np.broadcast_to(np.asarray(heading, dtype=float), p.shape[:-1])
        return np.concatenate([p, th[..., None], np.zeros_like(th)[..., None]], axis=-1)

    def look_ahead_point(self, state) -> np.ndarray:
        th = state[..., 2]
        return state[..., :2] + self.look_ahead * np.stack([np.cos(th), np.sin(th)], axis=-1)

    def look_ahead_command(self, state, reference, reference_velocity) -> np.ndarray:
        """The look-ahead point's commanded velocity ``v_ref + k (x_ref - q)`` ``(m, 2)`` [m/s; world]."""
        q = self.look_ahead_point(state)
        return np.asarray(reference_velocity, dtype=float)[..., :2] + self.gain * (np.asarray(reference)[..., :2] - q)

    def speed_and_turn(self, state, u, dt) -> tuple[np.ndarray, np.ndarray]:
        """The forward speed after the step and the yaw rate over it [m/s, rad/s] that realise the
        look-ahead velocity ``u`` ``(m, 2)``, with every limit."""
        th, v = state[..., 2], state[..., 3]
        c, s = np.cos(th), np.sin(th)
        v_cmd = c * u[..., 0] + s * u[..., 1]
        w_cmd = (-s * u[..., 0] + c * u[..., 1]) / self.look_ahead
        v_new = np.clip(v + np.clip(v_cmd - v, -self.max_accel * dt, self.max_accel * dt),
                        -self.max_speed, self.max_speed)
        return v_new, np.clip(w_cmd, -self.max_turn_rate, self.max_turn_rate)

    def move(self, state, speed, turn_rate, dt) -> np.ndarray:
        """The state after turning at ``turn_rate`` and then moving at ``speed`` along the new heading for ``dt``."""
        th_new = state[..., 2] + dt * turn_rate
        xy = state[..., :2] + dt * speed[..., None] * np.stack([np.cos(th_new), np.sin(th_new)], axis=-1)
        return np.concatenate([xy, th_new[..., None], speed[..., None]], axis=-1)

    def step(self, state, reference, reference_velocity, dt):
        u = self.look_ahead_command(state, reference, reference_velocity)
        speed, turn_rate = self.speed_and_turn(state, u, dt)
        return self.move(state, speed, turn_rate, dt)

    def position(self, state) -> np.ndarray:
        return state[..., :2]

    def heading(self, state) -> np.ndarray:
        """Heading theta [rad; world frame]."""
        return state[..., 2]
