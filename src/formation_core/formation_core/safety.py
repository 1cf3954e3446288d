"""A decentralised collision barrier on what each robot senses (a control barrier function).

Each robot filters its own velocity command ``u_i`` with one constraint per neighbour ``j`` it
senses in that tick. With ``d = x_i - x_j`` and ``h_ij = |d|^2 - D^2`` (``D``: the safety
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
the less binding constraints) is shrunk towards zero until every constraint holds: zero satisfies
all of them while every pair is at least ``D`` apart, so the result is always safe.

Infeasible: a pair already closer than ``D`` (a start inside the radius, or sensing noise) makes
``0`` infeasible, and opposite constraints may leave no command at all; the robot then stops
(``u = 0``), the defined safe command, and the tick is counted (:attr:`BarrierStep.infeasible`).

Deadlock: symmetric starts (two robots head-on along a line) can hold a pair still with non-zero
nominal commands, a known weakness of these filters. The rule that breaks it: a robot the filter
holds to less than :data:`DEADLOCK_FRACTION` of its nominal speed turns its nominal command by
adding :data:`DEADLOCK_TURN` of it rotated 90 degrees clockwise (about z; in 3-D a command along
z turns about x) and is filtered once more: both robots of a head-on pair turn to their own right
and pass each other (the keep-right rule of traffic). It needs no state, so a restarted robot
behaves as one that ran on.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from .plants import PerfectTracking, SingleIntegrator, check_positive

#: The robot models whose command the barrier filters: a velocity of the robot's position.
SAFETY_MODEL_TYPES = ('perfect', 'single_integrator')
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
class BarrierStep:
    """What the filter did for ``m`` robots in one tick."""

    commands: np.ndarray      # (m, n) the filtered velocity commands [m/s; world]
    changed: np.ndarray       # (m,) bool: the command differs from the nominal one
    infeasible: np.ndarray    # (m,) bool: no command kept every constraint; the robot stops
    deadlocked: np.ndarray    # (m,) bool: the deadlock rule turned the nominal command
    closest: np.ndarray       # (m,) closest sensed distance |x_i - x_j| [m]; inf: nothing sensed


def safety_problem(radius, gain, control_hz: float, model_types: dict[int, str]) -> tuple[str, str, object] | None:
    """The first rule ``safety: {radius, gain}`` breaks, as ``(field, rule, value)``, or None: the
    one source of the rules for scenarios and robot parameters. ``model_types``: robot id -> its
    model's type."""
    for name, value in (('radius', radius), ('gain', gain)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            return name, 'must be a finite number > 0', value
    if gain > control_hz:
        return 'gain', (f'must be <= rates.control_hz = {control_hz:g} 1/s (the discrete step keeps a pair apart '
                        'only with gain x control period <= 1)'), gain
    for robot_id, kind in model_types.items():
        if kind not in SAFETY_MODEL_TYPES:
            return '', (f'filters a velocity command: every robot must be one of {", ".join(SAFETY_MODEL_TYPES)}; '
                        f'robot {robot_id} is {kind}'), None
    return None


def reaction_range(radius: float, max_speed: float, dt: float) -> float:
    """The sensing range a robot needs for the barrier's guarantee [m]: ``D + 2 v_max dt``.

    Single-integrator commands stop at once, so the only distance two robots need to react is what
    they close in one control period at their speed limits before they first sense each other: a
    pair sensed at ``delta >= D + 2 v_max dt`` still has ``h > 0`` at that tick, and from then on
    both robots hold their halves of the constraint.
    """
    return radius + 2.0 * max_speed * dt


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
        r = b[:, sets] - np.einsum('mckn,mn->mck', A, u0)         # (m, C, k)
        G = np.einsum('mckn,mcjn->mckj', A, A)                    # (m, C, k, k)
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
            lam = np.einsum('mcij,mcj->mci', adj, r) / np.where(regular, det, 1.0)[..., None]
        candidates.append(u0[:, None, :] + np.einsum('mckn,mck->mcn', A, lam))
        ok.append((np.abs(det) > 0) & np.all(lam >= 0.0, axis=-1))
    return np.concatenate(candidates, axis=1), np.concatenate(ok, axis=1)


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
    lhs = np.einsum('mjn,mcn->mcj', a, u)
    tol = FEASIBILITY_TOLERANCE * (np.linalg.norm(a, axis=-1)[:, None, :] * np.linalg.norm(u, axis=-1)[..., None]
                                   + np.abs(b)[:, None, :] + 1.0)
    return np.all((lhs >= b[:, None, :] - tol) | ~valid[:, None, :], axis=-1)


def _filter(u0: np.ndarray, a: np.ndarray, b: np.ndarray, valid: np.ndarray,
            max_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The filtered commands ``(m, n)`` and the infeasible rows ``(m,)`` for nominal ``u0``."""
    m, j, n = a.shape
    slack = np.einsum('mjn,mn->mj', a, u0) - b
    norm = np.linalg.norm(a, axis=-1)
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
    speed = np.linalg.norm(u, axis=-1)
    u = u * np.minimum(1.0, max_speed / np.maximum(speed, 1e-300))[:, None]
    # Shrink towards 0 (feasible while every b <= 0) until every constraint holds.
    lhs = np.einsum('mjn,mn->mj', a, u)
    apart = np.all((b <= 0.0) | ~valid, axis=1)
    ratio = np.where(valid & (lhs < b) & (lhs < 0.0), b / np.where(lhs < 0.0, lhs, -1.0), np.inf)
    u = u * np.clip(np.min(ratio, axis=1, initial=np.inf), 0.0, 1.0)[:, None]
    infeasible = ~(apart | _feasible(u[:, None, :], a, b, valid)[:, 0])
    return np.where(infeasible[:, None], 0.0, u), infeasible


def _turn_right(u: np.ndarray) -> np.ndarray:
    """``u (m, n)`` rotated 90 degrees clockwise about z (3-D: a command along z turns about x)."""
    right = np.zeros_like(u)
    right[:, 0], right[:, 1] = u[:, 1], -u[:, 0]
    if u.shape[1] == 3:
        along_z = np.hypot(u[:, 0], u[:, 1]) <= 1e-12 * np.maximum(np.abs(u[:, 2]), 1e-300)
        right[along_z] = np.stack([np.zeros(along_z.sum()), u[along_z, 2], -u[along_z, 1]], axis=-1)
    return right


def barrier_filter(barrier: SafetyBarrier, positions: np.ndarray, commands: np.ndarray, sensed: np.ndarray,
                   valid: np.ndarray, max_speed: np.ndarray, radius: np.ndarray | None = None) -> BarrierStep:
    """Filter the velocity commands of ``m`` robots, each on the neighbours it senses.

    Args:
        barrier: D and gamma.
        positions: ``(m, n)`` each robot's reference point x_i [m; world] (a unicycle's look-ahead point).
        commands: ``(m, n)`` nominal velocity commands of those points [m/s; world].
        sensed: ``(m, J, n)`` the positions robot i senses [m; world], padded.
        valid: ``(m, J)`` bool, which entries of ``sensed`` are neighbours.
        max_speed: ``(m,)`` speed limits [m/s] (inf: none).
        radius: ``(m,)`` per-robot D [m] (a unicycle's D + 2L); None: ``barrier.radius``.
    """
    x = np.asarray(positions, dtype=float)
    u0 = np.asarray(commands, dtype=float)
    m, n = x.shape
    sensed = np.asarray(sensed, dtype=float).reshape(m, -1, n)
    valid = np.asarray(valid, dtype=bool).reshape(m, -1)
    vmax = np.broadcast_to(np.asarray(max_speed, dtype=float), (m,))
    if n == 3 and not (x[:, 2].any() or u0[:, 2].any() or sensed[..., 2].any()):
        # A planar world in 3-D (a robot node's, z = 0): the problem of the plane, as the batch
        # simulator solves it in 2-D (and half the candidate sets).
        flat = barrier_filter(barrier, x[:, :2], u0[:, :2], sensed[..., :2], valid, max_speed, radius)
        return dataclasses.replace(flat, commands=np.concatenate([flat.commands, np.zeros((m, 1))], axis=1))
    D = np.full(m, barrier.radius) if radius is None else np.broadcast_to(np.asarray(radius, dtype=float), (m,))
    d = x[:, None, :] - sensed
    dist2 = _dot_last(d, d)
    closest = np.sqrt(np.min(np.where(valid, dist2, np.inf), axis=1, initial=np.inf))
    no = np.zeros(m, dtype=bool)
    if sensed.shape[1] == 0 or not valid.any():
        return BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest)
    b_all = -0.5 * barrier.gain * (dist2 - D[:, None]**2)
    lhs = 2.0 * _dot_last(d, u0[:, None, :])
    # Rows whose nominal command keeps every constraint (most rows, most ticks) end here.
    slack = FEASIBILITY_TOLERANCE * (2.0 * np.sqrt(dist2 * _dot_last(u0, u0)[:, None]) + np.abs(b_all) + 1.0)
    active = np.flatnonzero(np.any(valid & (lhs < b_all - slack), axis=1))
    if active.size == 0:
        return BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest)
    u, infeasible = u0.copy(), no.copy()
    va = valid[active]
    a = np.where(va[..., None], 2.0 * d[active], 0.0)
    b = np.where(va, b_all[active], 0.0)
    u[active], infeasible[active] = _filter(u0[active], a, b, va, vmax[active])
    nominal_speed = np.linalg.norm(u0[active], axis=-1)
    stuck = (~infeasible[active] & (nominal_speed > 0.0)
             & (np.linalg.norm(u[active], axis=-1) < DEADLOCK_FRACTION * nominal_speed))
    deadlocked = no.copy()
    deadlocked[active] = stuck
    if stuck.any():
        rows = np.flatnonzero(stuck)                      # within ``active``
        turned = u0[active[rows]] + DEADLOCK_TURN * _turn_right(u0[active[rows]])
        speed = np.linalg.norm(turned, axis=-1)
        turned = turned * np.minimum(1.0, vmax[active[rows]] / np.maximum(speed, 1e-300))[:, None]
        u2, inf2 = _filter(turned, a[rows], b[rows], va[rows], vmax[active[rows]])
        u[active[rows]], infeasible[active[rows]] = u2, inf2
    changed = np.any(u != u0, axis=-1)
    return BarrierStep(u, changed, infeasible, deadlocked, closest)


def barrier_filter_edges(barrier: SafetyBarrier, positions: np.ndarray, commands: np.ndarray, src: np.ndarray,
                         measured: np.ndarray, max_speed: np.ndarray) -> BarrierStep:
    """:func:`barrier_filter` of every robot on a sensing edge list (the batch simulator's): ``src
    (E,)`` the observers, sorted, ``measured (E, n)`` what each measured. The same numbers, but
    only the robots whose nominal command breaks a constraint are laid out and filtered."""
    x = np.asarray(positions, dtype=float)
    u0 = np.asarray(commands, dtype=float)
    m = x.shape[0]
    src = np.asarray(src, dtype=np.int64)
    closest = np.full(m, np.inf)
    no = np.zeros(m, dtype=bool)
    if src.size == 0:
        return BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest)
    d = x[src] - measured
    dist2 = _dot_last(d, d)
    starts = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
    closest[src[starts]] = np.sqrt(np.minimum.reduceat(dist2, starts))
    b = -0.5 * barrier.gain * (dist2 - barrier.radius**2)
    lhs = 2.0 * _dot_last(d, u0[src])
    slack = FEASIBILITY_TOLERANCE * (2.0 * np.sqrt(dist2 * _dot_last(u0, u0)[src]) + np.abs(b) + 1.0)
    rows = np.unique(src[lhs < b - slack])
    u, out = u0.copy(), BarrierStep(u0.copy(), no, no.copy(), no.copy(), closest)
    if rows.size == 0:
        return out
    mine = np.isin(src, rows)
    sensed, valid = pad_edges(np.searchsorted(rows, src[mine]), measured[mine], rows.size)
    step = barrier_filter(barrier, x[rows], u0[rows], sensed, valid, np.asarray(max_speed, dtype=float)[rows])
    u[rows] = step.commands
    for name in ('changed', 'infeasible', 'deadlocked'):
        getattr(out, name)[rows] = getattr(step, name)
    return dataclasses.replace(out, commands=u)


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


def nominal_velocity(plant, state: np.ndarray, reference: np.ndarray, reference_velocity: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """What a plant of :data:`SAFETY_MODEL_TYPES` would do over the step, as a velocity: ``(u (m, n)
    [m/s], the speed limit (m,) [m/s])``. A single integrator's saturated command; a perfect tracker's
    ``(x_ref + dt v_ref - x) / dt``, the velocity that puts it on its reference, unlimited."""
    m = state.shape[0]
    if isinstance(plant, SingleIntegrator):
        return plant.command(state, reference, reference_velocity), np.full(m, plant.max_speed)
    if isinstance(plant, PerfectTracking):
        target = np.asarray(reference, dtype=float) + dt * np.asarray(reference_velocity, dtype=float)
        return (target - state) / dt, np.full(m, np.inf)
    raise TypeError(f'the barrier filters the velocity of a perfect or single-integrator plant, not {type(plant).__name__}')


def velocity_step(state: np.ndarray, velocity: np.ndarray, dt: float) -> np.ndarray:
    """The state of a plant of :data:`SAFETY_MODEL_TYPES` (its position) after moving at ``velocity`` for ``dt``."""
    return state + dt * velocity


def noise_margin(noise_std: float, noise_std_per_m: float, radius: float, dimension: int) -> float:
    """How much D must grow for sensing noise [m]: ``3 sigma sqrt(n)`` at distance D, with
    ``sigma = noise_std + noise_std_per_m D`` the per-axis std there. A measured position off by
    ``e`` makes the measured distance short or long by up to ``|e|``, and ``|e| <= 3 sigma sqrt(n)``
    for all but about 1 % of draws (Gaussian per axis), so a barrier of ``D + margin`` on the
    measurements keeps the true distance >= D but for those."""
    return 3.0 * (noise_std + noise_std_per_m * radius) * math.sqrt(dimension)
