"""A decentralised collision barrier on what each robot senses (a control barrier function).

Each robot filters the velocity ``u_i`` its position moves with over the step (for each plant,
below) with one constraint per neighbour ``j`` it senses in that tick. With ``d = x_i - x_j`` and ``h_ij = |d|^2 - D^2`` (``D``: the safety
radius), the pair keeps ``dh_ij/dt >= -gamma h_ij`` if each robot takes half (the decentralised
form of Wang, Ames and Egerstedt, 2017)::

    2 d . u_i >= -gamma h_ij / 2

so robot i needs only the positions it senses, never its neighbours' commands. Among the commands
that satisfy every constraint, the filter takes the one closest to the nominal (a small quadratic
programme), then scales it into the speed limit. On the control period ``dt`` the discrete step
keeps ``h_ij(t + dt) >= (1 - gamma dt) h_ij(t)`` (the square term of the step only adds), so with
``gamma dt <= 1`` a pair that starts apart never comes closer than ``D``, provided both robots
sense each other before they are ``D`` apart (:func:`reaction_range`).

The solver is exact for these small problems: the solution of ``min |u - u0|^2`` over ``J``
half-spaces in R^n has at most ``n`` active constraints, so the filter enumerates every set of at
most ``n`` of the :data:`CANDIDATES` most binding constraints (smallest slack at ``u0``; 21 sets in
2-D, 41 in 3-D), solves each set's equality projection in closed form, and keeps the feasible one
(non-negative multipliers) closest to ``u0``. Enumeration has no iteration count and no
tolerance to tune, and it runs vectorised over robots, so the batch simulator and a robot node
compute the same numbers. A command that still violates a constraint (the optimum needs one of
the less binding constraints) is shrunk towards zero (with an acceleration limit, towards the
reachable command closest to zero) until every constraint holds: zero satisfies all of them while
every pair is at least ``D`` apart, so the result is safe whenever zero is in reach.

Infeasible: a pair already closer than ``D`` (a start inside the radius, or sensing noise) makes
``0`` infeasible, and opposite constraints may leave no command at all; the robot then stops
(``u = 0``), the defined safe command, and the tick is counted (:attr:`BarrierStep.infeasible`).

Every plant: the filter acts on the velocity the robot's position moves with over the step, which
is all the pair's constraint involves, so the same argument holds for each plant:

* a perfect tracker and a single integrator: the velocity command itself;
* a double integrator: the velocity the step ends at (the position moves with it, semi-implicit
  Euler). A step reaches only velocities within ``max_accel dt`` of the current one, so the
  filtered velocity is taken into that ball (relative degree two, in the braking form): a robot
  must brake before its allowed closing speed falls below its speed, which
  :func:`safety_problem` guarantees with ``gamma <= max_accel / max_speed`` (the allowed closing
  speed ``gamma (|d|^2 - D^2) / (4 |d|)`` falls at most at ``gamma`` times itself), and the
  sensing range must cover the braking distance (:func:`reaction_range`);
* a unicycle: its body centre moves along its heading, ``x_i' = v (cos theta, sin theta)``, so
  after the look-ahead controller has chosen the turn, the constraint is one on the forward speed
  ``v`` along the new heading (a problem in one dimension), within the speed's rate limit as for the
  double integrator. The Robotarium filters the look-ahead point against D + 2L instead, which
  needs every neighbour's look-ahead point (its heading and L); a range sensor gives positions, and
  on the body centre the decentralised half of the pair's constraint is exact.

Infeasible with an acceleration limit: the robot brakes as hard as it can (the reachable velocity
closest to zero), counted.

Deadlock: symmetric starts (two robots head-on along a line) can hold a pair still with non-zero
nominal commands, a known weakness of these filters. The rule that breaks it: a robot the filter
holds to less than :data:`DEADLOCK_FRACTION` of its nominal speed turns its nominal command by
adding :data:`DEADLOCK_TURN` of it rotated 90 degrees clockwise (about z; in 3-D a command along
z turns about x; a unicycle's look-ahead command is filtered so first) and is filtered once more: both robots of a head-on pair turn to their own right
and pass each other (the keep-right rule of traffic). It needs no state, so a restarted robot
behaves as one that ran on.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .plants import DoubleIntegrator, PerfectTracking, SingleIntegrator, Unicycle, check_positive

#: The robot models whose motion the barrier filters (every simulated plant).
SAFETY_MODEL_TYPES = ('perfect', 'single_integrator', 'double_integrator', 'unicycle')
#: The models whose velocity changes at a bounded rate (``max_accel``): they need braking room.
ACCELERATION_LIMITED = ('double_integrator', 'unicycle')
#: The constraints (the most binding at the nominal command) whose active sets the solver enumerates.
CANDIDATES = 6
#: A robot held below this fraction of its nominal speed is deadlocked (the module docstring).
DEADLOCK_FRACTION = 0.1
#: The part of its nominal command a deadlocked robot adds, turned to its right.
DEADLOCK_TURN = 0.5
#: Slack under which a constraint counts as satisfied [relative to |a| |u0| + |b|].
FEASIBILITY_TOLERANCE = 1e-12


@dataclass(frozen=True)
class SafetyBarrier:
    """The barrier's parameters: ``radius`` D [m] (the closest two robots' reference points may
    come) and ``gain`` gamma [1/s] (how fast a pair may close in on D; ``gamma dt <= 1``)."""

    radius: float
    gain: float

    def __post_init__(self) -> None:
        check_positive(self, 'radius', 'gain')


@dataclass(frozen=True)
class Motion:
    """How ``m`` robots' positions would move over one control step: the command the barrier filters.

    Attributes:
        command: ``(m, n)`` the nominal velocity of x_i over the step [m/s; world]; with ``axis``,
            ``(m, 1)`` the signed speed along it [m/s].
        max_speed: ``(m,)`` the speed limit [m/s] (inf: none).
        current: ``(m, c)`` the command the plant moves with now (same space as ``command``): with
            ``max_change`` ``(m,)``, one step reaches only commands within ``max_change`` of it (an
            acceleration limit times dt). None: any command.
        axis: ``(m, n)`` unit vectors the position moves along (a unicycle's heading after the
            step): velocity = command * axis. None: the command is the velocity.
        turn_rate: ``(m,)`` with ``axis``: the unicycle's yaw rate over the step [rad/s].
        steer: ``(m, n)`` with ``axis``: the unicycle's look-ahead command that chose the turn and
            the speed [m/s; world].
    """

    command: np.ndarray
    max_speed: np.ndarray
    current: np.ndarray | None = None
    max_change: np.ndarray | None = None
    axis: np.ndarray | None = None
    turn_rate: np.ndarray | None = None
    steer: np.ndarray | None = None

    def take(self, rows: np.ndarray) -> Motion:
        """The motion of robots ``rows``."""
        return Motion(*(None if v is None else v[rows]
                        for v in (getattr(self, f.name) for f in dataclasses.fields(self))))

    def velocity(self, command: np.ndarray) -> np.ndarray:
        """The velocity of x_i ``(m, n)`` [m/s; world] of ``command`` (this motion's space)."""
        return command if self.axis is None else command * self.axis


@dataclass(frozen=True)
class BarrierStep:
    """What the filter did for ``m`` robots in one tick."""

    commands: np.ndarray      # (m, c) the filtered commands (the Motion's space: a velocity [m/s; world] or a speed)
    changed: np.ndarray       # (m,) bool: the command differs from the nominal one
    infeasible: np.ndarray    # (m,) bool: no command kept every constraint; the robot stops or brakes
    deadlocked: np.ndarray    # (m,) bool: the deadlock rule turned the nominal command
    closest: np.ndarray       # (m,) closest sensed distance |x_i - x_j| [m]; inf: nothing sensed
    turn_rate: np.ndarray | None = None   # (m,) a unicycle's yaw rate over the step [rad/s] (after any deadlock turn)


def safety_problem(radius, gain, control_hz: float,
                   models: Mapping[int, tuple[str, float, float]]) -> tuple[str, str, object] | None:
    """The first rule ``safety: {radius, gain}`` breaks, as ``(field, rule, value)``, or None: the
    one source of the rules for scenarios and robot parameters. ``models``: robot id -> its
    model's ``(type, max_speed [m/s], max_accel [m/s^2])``.

    Rules: radius and gain finite and > 0; ``gain <= control_hz`` (the discrete step); every robot
    a simulated plant; and for a double integrator or a unicycle ``gain <= max_accel / max_speed``
    (it can brake as fast as its allowed closing speed falls, the module docstring)."""
    for name, value in (('radius', radius), ('gain', gain)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            return name, 'must be a finite number > 0', value
    if gain > control_hz:
        return 'gain', (f'must be <= rates.control_hz = {control_hz:g} 1/s (the discrete step keeps a pair apart '
                        'only with gain x control period <= 1)'), gain
    for robot_id, (kind, max_speed, max_accel) in models.items():
        if kind not in SAFETY_MODEL_TYPES:
            return '', (f'filters a simulated plant\'s motion: every robot must be one of '
                        f'{", ".join(SAFETY_MODEL_TYPES)}; robot {robot_id} is {kind}'), None
        if kind in ACCELERATION_LIMITED and gain > max_accel / max_speed:
            return 'gain', (f'must be <= max_accel / max_speed = {max_accel / max_speed:g} 1/s for robot {robot_id} '
                            f'({kind}: it must brake as fast as its allowed closing speed falls)'), gain
    return None


def stopping_distance(max_speed: float, dt: float, max_accel: float = math.inf) -> float:
    """How far a robot at its speed limit travels before it stands still [m]: one control period
    (it reacts at the next tick) plus, with an acceleration limit, its braking distance
    ``v_max^2 / (2 a_max)``."""
    return max_speed * dt + (0.0 if math.isinf(max_accel) else max_speed**2 / (2.0 * max_accel))


def reaction_range(radius: float, max_speed: float, dt: float, max_accel: float = math.inf) -> float:
    """The sensing range a robot needs for the barrier's guarantee [m]: ``D`` plus the stopping
    distance of both robots of a pair (:func:`stopping_distance`), ``D + 2 (v_max dt + v_max^2 /
    (2 a_max))``; ``D + 2 v_max dt`` for a plant that stops at once.

    A pair sensed at that range still has room to stop short of D however both were moving when
    they first sensed each other, and from then on both robots hold their halves of the constraint.
    """
    return radius + 2.0 * stopping_distance(max_speed, dt, max_accel)


@functools.lru_cache(maxsize=None)
def _subsets(k: int, n: int) -> list[np.ndarray]:
    """Index arrays of every subset of 1..n of ``range(k)``, grouped by size."""
    return [np.array(list(itertools.combinations(range(k), size)), dtype=np.int64).reshape(-1, size)
            for size in range(1, min(n, k) + 1)]


def _project(u0: np.ndarray, a: np.ndarray, b: np.ndarray, subsets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """For rows ``(m,)``: every candidate ``(m, C, n)`` (the equality projections of ``u0`` on the
    constraint sets ``subsets``, columns of ``a (m, K, n)`` and ``b (m, K)``) and whether each is a
    KKT point of its set ``(m, C)`` (non-singular, multipliers >= 0)."""
    candidates, ok = [], []
    for sets in subsets:
        if sets.shape[0] == 0:
            continue
        A = a[:, sets]                                            # (m, C, k, n)
        r = b[:, sets] - _dot_last(A, u0[:, None, None, :])         # (m, C, k)
        G = _dot_last(A[..., :, None, :], A[..., None, :, :])                   # (m, C, k, k)
        k = sets.shape[1]
        if k == 1:
            det = G[..., 0, 0]
            lam = r / np.where(det > 0, det, 1.0)[..., None]
        else:
            adj = _adjugate(G)                                    # G^-1 = adj / det, in closed form
            det = np.sum(G[..., 0, :] * adj[..., :, 0], axis=-1)
            scale = np.maximum(np.trace(G, axis1=-2, axis2=-1), 1e-300)
            regular = np.abs(det) > 1e-9 * scale**k
            det = np.where(regular, det, 0.0)
            lam = _dot_last(adj, r[..., None, :]) / np.where(regular, det, 1.0)[..., None]
        candidates.append(u0[:, None, :] + _combine(A, lam))
        ok.append((np.abs(det) > 0) & np.all(lam >= 0.0, axis=-1))
    return np.concatenate(candidates, axis=1), np.concatenate(ok, axis=1)


def _combine(A: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``sum_k lam[..., k] A[..., k, :]`` for ``A (..., k, n)``, ``lam (..., k)``, one k at a time."""
    out = A[..., 0, :] * lam[..., 0, None]
    for k in range(1, A.shape[-2]):
        out = out + A[..., k, :] * lam[..., k, None]
    return out


def _norm(v: np.ndarray) -> np.ndarray:
    """``|v|`` over the last axis (:func:`_dot_last`)."""
    return np.sqrt(_dot_last(v, v))


def _dot_last(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``sum(a * b, axis=-1)`` one coordinate at a time (n = 2, 3: faster than a reduction over a short axis)."""
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def _adjugate(G: np.ndarray) -> np.ndarray:
    """The adjugate of symmetric ``(..., k, k)`` matrices, k = 2 or 3 (``G @ adj = det I``)."""
    if G.shape[-1] == 2:
        a, b, d = G[..., 0, 0], G[..., 0, 1], G[..., 1, 1]
        return np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2)
    g = G
    c00 = g[..., 1, 1] * g[..., 2, 2] - g[..., 1, 2] * g[..., 2, 1]
    c01 = g[..., 0, 2] * g[..., 2, 1] - g[..., 0, 1] * g[..., 2, 2]
    c02 = g[..., 0, 1] * g[..., 1, 2] - g[..., 0, 2] * g[..., 1, 1]
    c11 = g[..., 0, 0] * g[..., 2, 2] - g[..., 0, 2] * g[..., 2, 0]
    c12 = g[..., 0, 2] * g[..., 1, 0] - g[..., 0, 0] * g[..., 1, 2]
    c22 = g[..., 0, 0] * g[..., 1, 1] - g[..., 0, 1] * g[..., 1, 0]
    return np.stack([np.stack([c00, c01, c02], -1), np.stack([c01, c11, c12], -1),
                     np.stack([c02, c12, c22], -1)], -2)


def _feasible(u: np.ndarray, a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Whether commands ``u (m, C, n)`` keep every valid constraint ``a (m, J, n)``, ``b (m, J)``: ``(m, C)``."""
    lhs = _dot_last(a[:, None, :, :], u[:, :, None, :])
    tol = FEASIBILITY_TOLERANCE * (_norm(a)[:, None, :] * _norm(u)[..., None] + np.abs(b)[:, None, :] + 1.0)
    return np.all((lhs >= b[:, None, :] - tol) | ~valid[:, None, :], axis=-1)


def _filter(u0: np.ndarray, a: np.ndarray, b: np.ndarray, valid: np.ndarray, max_speed: np.ndarray,
            current: np.ndarray | None, max_change: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The filtered commands ``(m, n)`` and the infeasible rows ``(m,)`` for nominal ``u0``; with
    ``current`` ``(m, n)`` and ``max_change`` ``(m,)`` the commands stay within reach of the current one."""
    m, j, n = a.shape
    slack = _dot_last(a, u0[:, None, :]) - b
    norm = _norm(a)
    rank = np.where(valid, slack / np.maximum(norm, 1e-300), np.inf)
    k = min(CANDIDATES, j)
    order = np.argsort(rank, axis=1, kind='stable')[:, :k]
    a_k = np.take_along_axis(a, order[..., None], axis=1)
    b_k = np.where(np.take_along_axis(valid, order, axis=1), np.take_along_axis(b, order, axis=1), -np.inf)
    b_k = np.where(np.isfinite(b_k), b_k, -1e300)
    cands, kkt = _project(u0, a_k, b_k, _subsets(k, n))
    cands = np.concatenate([u0[:, None, :], cands], axis=1)
    kkt = np.concatenate([np.ones((m, 1), dtype=bool), kkt], axis=1)
    good = kkt & _feasible(cands, a, b, valid)
    cost = np.where(good, np.sum((cands - u0[:, None, :])**2, axis=-1), np.inf)
    best = np.argmin(cost, axis=1)
    u = cands[np.arange(m), best]
    found = np.isfinite(cost[np.arange(m), best])
    # No feasible candidate among the enumerated sets: the least-cost KKT point, shrunk below.
    fallback_cost = np.where(kkt, np.sum((cands - u0[:, None, :])**2, axis=-1), np.inf)
    u = np.where(found[:, None], u, cands[np.arange(m), np.argmin(fallback_cost, axis=1)])
    speed = _norm(u)
    u = u * np.minimum(1.0, max_speed / np.maximum(speed, 1e-300))[:, None]
    # The safest command in reach: 0, or with an acceleration limit the reachable command closest
    # to 0 (hardest braking). Shrink towards it until every constraint holds.
    z = np.zeros_like(u)
    if current is not None:
        u, z = _reach(current, u, max_change), _reach(current, z, max_change)
    alpha = _dot_last(a, z[:, None, :]) - b
    beta = _dot_last(a, (u - z)[:, None, :])
    violated = valid & (alpha + beta < 0.0) & (beta < 0.0)
    ratio = np.where(violated, np.maximum(alpha, 0.0) / np.where(violated, -beta, 1.0), np.inf)
    u = z + (u - z) * np.clip(np.min(ratio, axis=1, initial=np.inf), 0.0, 1.0)[:, None]
    infeasible = ~_feasible(u[:, None, :], a, b, valid)[:, 0]
    return np.where(infeasible[:, None], z, u), infeasible


def _reach(current: np.ndarray, u: np.ndarray, max_change: np.ndarray) -> np.ndarray:
    """``u (m, n)`` taken into the ball of radius ``max_change (m,)`` around ``current (m, n)``."""
    change = u - current
    size = _norm(change)
    return current + change * np.minimum(1.0, max_change / np.maximum(size, 1e-300))[:, None]


def _turn_right(u: np.ndarray) -> np.ndarray:
    """``u (m, n)`` rotated 90 degrees clockwise about z (3-D: a command along z turns about x)."""
    right = np.zeros_like(u)
    right[:, 0], right[:, 1] = u[:, 1], -u[:, 0]
    if u.shape[1] == 3:
        along_z = np.hypot(u[:, 0], u[:, 1]) <= 1e-12 * np.maximum(np.abs(u[:, 2]), 1e-300)
        right[along_z] = np.stack([np.zeros(along_z.sum()), u[along_z, 2], -u[along_z, 1]], axis=-1)
    return right


def barrier_filter(barrier: SafetyBarrier, positions: np.ndarray, motion: Motion, sensed: np.ndarray,
                   valid: np.ndarray, resteer: Callable[[np.ndarray, np.ndarray], Motion] | None = None) -> BarrierStep:
    """Filter the motion of ``m`` robots over one step, each on the neighbours it senses.

    Args:
        barrier: D and gamma.
        positions: ``(m, n)`` each robot's position x_i [m; world].
        motion: the nominal :class:`Motion` of those positions (:func:`nominal_motion`).
        sensed: ``(m, J, n)`` the positions robot i senses [m; world], padded.
        valid: ``(m, J)`` bool, which entries of ``sensed`` are neighbours.
        resteer: for a motion along an ``axis`` (a unicycle): ``(rows, steer (r, n))`` -> the
            :class:`Motion` of those rows steered by that look-ahead command
            (:func:`plant_resteer`). The look-ahead command is filtered as a velocity first (with
            the deadlock rule), so a held unicycle turns to slide past its neighbour, and then its
            forward speed along the new heading, exactly.
    """
    x = np.asarray(positions, dtype=float)
    u0 = np.asarray(motion.command, dtype=float)
    m, n = x.shape
    sensed = np.asarray(sensed, dtype=float).reshape(m, -1, n)
    valid = np.asarray(valid, dtype=bool).reshape(m, -1)
    if n == 3 and motion.axis is None and not (x[:, 2].any() or u0[:, 2].any() or sensed[..., 2].any()
                                               or (motion.current is not None and motion.current[:, 2].any())):
        # A planar world in 3-D (a robot node's, z = 0): the problem of the plane, as the batch
        # simulator solves it in 2-D (and half the candidate sets).
        flat = Motion(u0[:, :2], motion.max_speed, None if motion.current is None else motion.current[:, :2],
                      motion.max_change)
        step = barrier_filter(barrier, x[:, :2], flat, sensed[..., :2], valid)
        return dataclasses.replace(step, commands=np.concatenate([step.commands, np.zeros((m, 1))], axis=1))
    d = x[:, None, :] - sensed
    dist2 = _dot_last(d, d)
    closest = np.sqrt(np.min(np.where(valid, dist2, np.inf), axis=1, initial=np.inf))
    no = np.zeros(m, dtype=bool)
    unchanged = BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest,
                            None if motion.turn_rate is None else motion.turn_rate.copy())
    if sensed.shape[1] == 0 or not valid.any():
        return unchanged
    b_all = -0.5 * barrier.gain * (dist2 - barrier.radius**2)
    normal = _normals(d, motion.axis)
    lhs = _dot_last(normal, u0[:, None, :])
    # Rows whose nominal command keeps every constraint (most rows, most ticks) end here.
    slack = FEASIBILITY_TOLERANCE * (np.sqrt(_dot_last(normal, normal) * _dot_last(u0, u0)[:, None])
                                     + np.abs(b_all) + 1.0)
    active = np.flatnonzero(np.any(valid & (lhs < b_all - slack), axis=1))
    if active.size == 0:
        return unchanged
    u, infeasible, deadlocked, turn_rate = u0.copy(), no.copy(), no.copy(), unchanged.turn_rate
    va = valid[active]
    b = np.where(va, b_all[active], 0.0)
    mine = motion.take(active)
    if motion.axis is not None:
        # Steer first: the look-ahead command filtered as a velocity; then the speed along the new heading.
        steered = barrier_filter(barrier, x[active], Motion(mine.steer, mine.max_speed), sensed[active], va)
        mine = resteer(active, steered.commands)
        deadlocked[active] = steered.deadlocked
        turn_rate[active] = mine.turn_rate
        a = np.where(va[..., None], _normals(d[active], mine.axis), 0.0)
        u[active], infeasible[active] = _filter(mine.command, a, b, va, mine.max_speed, mine.current, mine.max_change)
    else:
        a = np.where(va[..., None], normal[active], 0.0)
        u[active], infeasible[active] = _filter(mine.command, a, b, va, mine.max_speed, mine.current, mine.max_change)
        nominal_speed = _norm(mine.command)
        stuck = (~infeasible[active] & (nominal_speed > 0.0) & (_norm(u[active]) < DEADLOCK_FRACTION * nominal_speed))
        deadlocked[active] = stuck
        if stuck.any():
            rows = np.flatnonzero(stuck)                  # within ``active``
            turned = _turned(mine.take(rows))
            u[active[rows]], infeasible[active[rows]] = _filter(turned.command, a[rows], b[rows], va[rows],
                                                                turned.max_speed, turned.current, turned.max_change)
    changed = np.any(u != u0, axis=-1)
    return BarrierStep(u, changed, infeasible, deadlocked, closest, turn_rate)


def _normals(d: np.ndarray, axis: np.ndarray | None) -> np.ndarray:
    """The constraints' normals on the command, ``2 d`` ``(m, J, n)`` (the command is the velocity)
    or ``2 d . axis`` ``(m, J, 1)`` (the command is a speed along ``axis (m, n)``)."""
    return 2.0 * d if axis is None else (2.0 * _dot_last(d, axis[:, None, :]))[..., None]


def _turned(motion: Motion) -> Motion:
    """The deadlock rule on a velocity: ``u + DEADLOCK_TURN * (u turned right)``, within the speed limit."""
    u = motion.command
    turned = u + DEADLOCK_TURN * _turn_right(u)
    turned = turned * np.minimum(1.0, motion.max_speed / np.maximum(_norm(turned), 1e-300))[:, None]
    return dataclasses.replace(motion, command=turned)


def barrier_filter_edges(barrier: SafetyBarrier, positions: np.ndarray, motion: Motion, src: np.ndarray,
                         measured: np.ndarray,
                         resteer: Callable[[np.ndarray, np.ndarray], Motion] | None = None) -> BarrierStep:
    """:func:`barrier_filter` of every robot on a sensing edge list (the batch simulator's): ``src
    (E,)`` the observers, sorted, ``measured (E, n)`` what each measured. The same numbers, but
    only the robots whose nominal command breaks a constraint are laid out and filtered."""
    x = np.asarray(positions, dtype=float)
    u0 = np.asarray(motion.command, dtype=float)
    m = x.shape[0]
    src = np.asarray(src, dtype=np.int64)
    closest = np.full(m, np.inf)
    no = np.zeros(m, dtype=bool)
    out = BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest,
                      None if motion.turn_rate is None else motion.turn_rate.copy())
    if src.size == 0:
        return out
    d = np.take(x, src, axis=0) - measured    # np.take: many times faster than x[src] here
    dist2 = _dot_last(d, d)
    starts = np.flatnonzero(np.concatenate(([True], src[1:] != src[:-1])))
    closest[src[starts]] = np.sqrt(np.minimum.reduceat(dist2, starts))
    b = -0.5 * barrier.gain * (dist2 - barrier.radius**2)
    if motion.axis is None:
        lhs = 2.0 * _dot_last(d, np.take(u0, src, axis=0))
    else:
        lhs = 2.0 * _dot_last(d, np.take(motion.axis, src, axis=0)) * np.take(u0[:, 0], src)
    # The tolerance of barrier_filter, on the few edges that break their constraint at all.
    near = np.flatnonzero(lhs < b)
    if near.size == 0:
        return out
    normal = _normals(d[near][:, None, :], None if motion.axis is None else motion.axis[src[near]])[:, 0]
    u_near = u0[src[near]]
    slack = FEASIBILITY_TOLERANCE * (np.sqrt(_dot_last(normal, normal) * _dot_last(u_near, u_near))
                                     + np.abs(b[near]) + 1.0)
    rows = np.unique(src[near[lhs[near] < b[near] - slack]])
    if rows.size == 0:
        return out
    mine = np.isin(src, rows)
    sensed, valid = pad_edges(np.searchsorted(rows, src[mine]), measured[mine], rows.size)
    step = barrier_filter(barrier, x[rows], motion.take(rows), sensed, valid,
                          None if resteer is None else (lambda r, steer: resteer(rows[r], steer)))
    out.commands[rows] = step.commands
    for name in ('changed', 'infeasible', 'deadlocked'):
        getattr(out, name)[rows] = getattr(step, name)
    if out.turn_rate is not None:
        out.turn_rate[rows] = step.turn_rate
    return out


def pad_edges(src: np.ndarray, measured: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``src (E,)`` (sorted observers) with the measured positions ``(E, n)`` as each robot's
    neighbour rows: ``(sensed (m, J, n), valid (m, J))``, J the most neighbours a robot has."""
    src = np.asarray(src, dtype=np.int64)
    measured = np.asarray(measured, dtype=float)
    n = measured.shape[1] if measured.ndim == 2 else 0
    counts = np.bincount(src, minlength=m)
    width = int(counts.max(initial=0))
    sensed, valid = np.zeros((m, width, n)), np.zeros((m, width), dtype=bool)
    if src.size:
        column = np.arange(src.size) - (np.cumsum(counts) - counts)[src]
        sensed[src, column], valid[src, column] = measured, True
    return sensed, valid


def nominal_motion(plant, state: np.ndarray, reference: np.ndarray, reference_velocity: np.ndarray,
                   dt: float) -> Motion:
    """What a plant would do over the step of ``dt`` [s], as the :class:`Motion` of its position
    (``m`` robots of one plant; ``reference``, ``reference_velocity`` ``(m, n)`` as for
    ``plant.step``):

    * perfect tracker: ``(x_ref + dt v_ref - x) / dt``, the velocity that puts it on its reference, unlimited;
    * single integrator: its saturated command;
    * double integrator: the velocity its step ends at, within ``max_accel dt`` of the current one;
    * unicycle: its look-ahead controller's turn and forward speed (along the heading after the
      turn), the speed within ``max_accel dt`` of the current one (:func:`steered_motion`).
    """
    reference = np.asarray(reference, dtype=float)
    reference_velocity = np.asarray(reference_velocity, dtype=float)
    m = state.shape[0]
    if isinstance(plant, SingleIntegrator):
        return Motion(plant.command(state, reference, reference_velocity), np.full(m, plant.max_speed))
    if isinstance(plant, PerfectTracking):
        return Motion((reference + dt * reference_velocity - state) / dt, np.full(m, np.inf))
    if isinstance(plant, DoubleIntegrator):
        n = state.shape[-1] // 2
        v = state[:, n:]
        v_new = plant.step(state, reference, reference_velocity, dt)[:, n:]
        return Motion(v_new, np.full(m, plant.max_speed), v, np.full(m, plant.max_accel * dt))
    if isinstance(plant, Unicycle):
        return steered_motion(plant, state, plant.look_ahead_command(state, reference, reference_velocity), dt)
    raise TypeError(f'the barrier filters the motion of a simulated plant, not {type(plant).__name__}')


def motion_step(plant, state: np.ndarray, step: BarrierStep, dt: float) -> np.ndarray:
    """The state of ``m`` robots of ``plant`` after moving for ``dt`` [s] with the filtered
    commands of ``step`` (as :func:`nominal_motion` describes them)."""
    commands = step.commands
    if isinstance(plant, DoubleIntegrator):
        n = state.shape[-1] // 2
        return np.concatenate([state[:, :n] + dt * commands, commands], axis=-1)
    if isinstance(plant, Unicycle):
        return plant.move(state, commands[:, 0], step.turn_rate, dt)
    return state + dt * commands


def steered_motion(plant: Unicycle, state: np.ndarray, steer: np.ndarray, dt: float) -> Motion:
    """The :class:`Motion` of unicycles ``state (m, 4)`` whose look-ahead command is ``steer (m, 2)``
    [m/s; world]: the turn and the forward speed it asks for, with the plant's limits."""
    m = state.shape[0]
    speed, turn_rate = plant.speed_and_turn(state, steer, dt)
    heading = state[:, 2] + dt * turn_rate
    return Motion(speed[:, None], np.full(m, plant.max_speed), state[:, 3:4], np.full(m, plant.max_accel * dt),
                  np.stack([np.cos(heading), np.sin(heading)], axis=-1), turn_rate, steer)


def plant_resteer(plant, state: np.ndarray, dt: float) -> Callable[[np.ndarray, np.ndarray], Motion] | None:
    """The ``resteer`` of :func:`barrier_filter` for robots ``state`` of ``plant`` over a step of
    ``dt``: a unicycle's :func:`steered_motion`; None for every other plant."""
    if not isinstance(plant, Unicycle):
        return None
    return lambda rows, steer: steered_motion(plant, state[rows], steer, dt)


def noise_margin(noise_std: float, noise_std_per_m: float, radius: float, dimension: int) -> float:
    """How much D must grow for sensing noise [m]: ``3 sigma sqrt(n)`` at distance D, with
    ``sigma = noise_std + noise_std_per_m D`` the per-axis std there. A measured position off by
    ``e`` makes the measured distance short or long by up to ``|e|``, and ``|e| <= 3 sigma sqrt(n)``
    for all but about 1 % of draws (Gaussian per axis), so a barrier of ``D + margin`` on the
    measurements keeps the true distance >= D but for those."""
    return 3.0 * (noise_std + noise_std_per_m * radius) * math.sqrt(dimension)
