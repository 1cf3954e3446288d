"""One control tick of r robots: the step that the robot node and the batch simulator share.

Everything a robot does between receiving its inputs for tick k and commanding its plant is
here, vectorised over a batch of robots (one row per robot: the robot node passes one row, the
batch simulator all m):

1. rho_i = |x_i - x_id| (the tracking error) and the path rate ds_i/dt = c exp(-alpha_i rho_i)
   of eq. (7);
2. what it senses is taken to the leader frame by the caller (x~_j = x_j - x0 at the instant the
   measured world was) and placed around its own reference (:func:`place_relative`);
3. its coordination law advances x~_id: the gradient law of eqs. (4)-(7) against the sensed
   formation partners (:func:`formation_core.reference.advance_references`), or the social
   potential of Section 3.3 against every sensed neighbour
   (:func:`formation_core.potentials.advance_social`);
4. the plant input: the reference at the tick's start and its velocity over the tick,
   ``(x0(t_{k+1}) + x~_id(t_{k+1}) - x_id(t_k)) / dt`` (the plant tracks it with feed-forward).

Two entry points, one computation. :func:`agent_step` takes a robot's neighbours as padded lists,
``ids (r, J)`` (``-1`` where a row has fewer than J) with ``positions (r, J, n)``: the robot node
passes its own neighbour message (r = 1). It finds each formation partner among them by id (a
sorted-key lookup, ``O((rJ + S) log rJ)``) and hands over to :func:`agent_step_edges`, which takes
the sensed partners per formation slot and the social law's neighbours as flat edge lists: the
batch simulator calls it with all m robots and memory that grows with the edges. Padding and
unsensed partners contribute exact zeros, so one robot computes the same numbers alone as in a batch.
One robot on the gradient law (a robot node's own step) is computed in Python floats by the same
operations in the same order (:func:`_one_gradient_robot`): numpy's cost per call on arrays of 1-3
elements was most of its time, and the numbers stay the batch's bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from .potentials import EdgeNeighbourTerms, NeighbourTerms, SocialPotential, advance_social_edges, neighbour_terms
from .reference import PairTerms, advance_pairs, path_rate, sum_rows

#: Below this speed [m/s] a robot without a heading of its own keeps its last direction of motion.
MIN_HEADING_SPEED = 1e-3

GRADIENT = 'gradient'
SOCIAL_POTENTIAL = 'social_potential'


def motion_heading(previous: np.ndarray, current: np.ndarray, heading: np.ndarray, dt: float,
                   min_speed: float = MIN_HEADING_SPEED) -> np.ndarray:
    """Heading [rad; world frame, about z] of robots without one: their direction of motion.

    Args:
        previous, current: ``(..., n)`` positions one tick apart [m; world frame].
        heading: ``(...)`` the last heading [rad], kept where the xy speed is below ``min_speed`` [m/s].
        dt: the tick [s], > 0.

    One robot (``heading`` a scalar) is computed in Python floats, a float out: the same rule
    without numpy's per-call cost on 2-element arrays (a robot node calls it twice a tick).
    """
    if np.ndim(heading) == 0:
        px, py = np.asarray(previous, dtype=float).reshape(-1)[:2].tolist()
        cx, cy = np.asarray(current, dtype=float).reshape(-1)[:2].tolist()
        dx, dy = cx - px, cy - py
        return math.atan2(dy, dx) if math.sqrt(dx * dx + dy * dy) > min_speed * dt else float(heading)
    d = np.asarray(current, dtype=float)[..., :2] - np.asarray(previous, dtype=float)[..., :2]
    moving = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) > min_speed * dt
    return np.where(moving, np.arctan2(d[..., 1], d[..., 0]), heading)


def place_relative(sensed_tilde: np.ndarray, own_reference_tilde: np.ndarray,
                   own_position_tilde: np.ndarray) -> np.ndarray:
    """Robot i's sensed neighbours placed around its own reference: ``p_j + (x~_id - x~_i)``.

    A range sensor measures where a neighbour is *relative to the robot* (``x_j - x_i``); the
    robot adds that to its own reference, so a pair term of F is evaluated on the measured
    body-to-body vector, the one both robots of the pair see. Under perfect tracking this is the
    paper's gradient exactly; with a tracking error common to the team (a unicycle's look-ahead,
    a double integrator's lag) the formation of the references still converges (see
    docs/design.md, "Relative sensing").

    Args:
        sensed_tilde: ``(r, J, n)`` what each of r robots senses [m; leader frame].
        own_reference_tilde: ``(r, n)`` x~_id [m; leader frame].
        own_position_tilde: ``(r, n)`` x~_i, the robot's own pose [m; leader frame].

    Returns:
        ``(r, J, n)`` [m; leader frame].
    """
    offset = np.asarray(own_reference_tilde, dtype=float) - np.asarray(own_position_tilde, dtype=float)
    return np.asarray(sensed_tilde, dtype=float) + offset[:, None, :]


@dataclass(frozen=True, eq=False)
class Team:
    """The fixed coordination parameters of r robots, one row per robot.

    Attributes:
        ids: ``(r,)`` robot ids.
        c: c of eq. (7) [1/s].
        alpha: ``(r,)`` alpha_i of eq. (7) [1/m].
        partner_ids: ``(r, K)`` ids of each robot's formation partners, ``-1`` padding.
        partner_weights: ``(r, K)`` w_ij [1] (0 on padding). partner_distances: ``(r, K)`` a_ij [m].
        leader_weights, leader_distances: ``(r,)`` w_i0 [1], a_i0 [m].
        social: ``(r,)`` bool, the robot runs the social potential of Sec. 3.3 (else the gradient law).
        social_terms: the potentials' parameters of the social rows (:class:`NeighbourTerms` with
            empty neighbour arrays), or None when no row is social.
        perfect: ``(r,)`` bool, perfect tracking: the robot's own position is its reference.
        slot_rows, slot_ids, slot_weights, slot_distances: ``(S,)`` the partner table's entries
            as flat slots, row-major (derived; what :func:`agent_step_edges` indexes).
    """

    ids: np.ndarray
    c: float
    alpha: np.ndarray
    partner_ids: np.ndarray
    partner_weights: np.ndarray
    partner_distances: np.ndarray
    leader_weights: np.ndarray
    leader_distances: np.ndarray
    social: np.ndarray
    social_terms: NeighbourTerms | None
    perfect: np.ndarray
    slot_rows: np.ndarray = dataclasses.field(init=False, repr=False)
    slot_ids: np.ndarray = dataclasses.field(init=False, repr=False)
    slot_weights: np.ndarray = dataclasses.field(init=False, repr=False)
    slot_distances: np.ndarray = dataclasses.field(init=False, repr=False)
    slot_uniform: int = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        # The partner table as flat slots, row-major (a robot's partners in its table order):
        # slot s is robot slot_rows[s]'s partner slot_ids[s] with w_ij, a_ij.
        valid = np.asarray(self.partner_ids) >= 0
        rows, cols = np.nonzero(valid)
        object.__setattr__(self, 'slot_rows', rows.astype(np.intp))
        object.__setattr__(self, 'slot_ids', np.asarray(self.partner_ids, dtype=np.int64)[rows, cols])
        object.__setattr__(self, 'slot_weights', np.asarray(self.partner_weights, dtype=float)[rows, cols])
        object.__setattr__(self, 'slot_distances', np.asarray(self.partner_distances, dtype=float)[rows, cols])
        object.__setattr__(self, 'slot_uniform', _uniform(rows, valid.shape[0]))

    @functools.cached_property
    def _split(self):
        """Rows and slots of each law, and each row's index within its law's subset."""
        social = np.asarray(self.social, dtype=bool)
        grad_rows, social_rows = np.flatnonzero(~social), np.flatnonzero(social)
        index = np.empty(social.size, dtype=np.intp)
        index[grad_rows] = np.arange(grad_rows.size)
        index[social_rows] = np.arange(social_rows.size)
        grad_slots = np.flatnonzero(~social[self.slot_rows])
        grad_slot_rows = index[self.slot_rows[grad_slots]]
        return grad_rows, social_rows, index, grad_slots, grad_slot_rows, _uniform(grad_slot_rows, grad_rows.size)

    @functools.cached_property
    def _max_slot_id(self) -> int:
        """The largest partner id (-1 without partners)."""
        return int(self.slot_ids.max()) if self.slot_ids.size else -1

    @functools.cached_property
    def _slot_id_list(self) -> list[int]:
        """``slot_ids`` as Python ints (a one-robot step looks its partners up in a dict)."""
        return self.slot_ids.tolist()

    @functools.cached_property
    def _any_perfect(self) -> bool:
        return bool(np.any(self.perfect))

    @property
    def size(self) -> int:
        return int(self.ids.shape[0])

    @property
    def partners_total(self) -> np.ndarray:
        """``(r,)`` number of formation partners of each robot."""
        return np.sum(self.partner_ids >= 0, axis=1)


def _uniform(rows: np.ndarray, r: int) -> int:
    """K if ``rows`` is ``repeat(arange(r), K)`` with K > 0, else 0 (:attr:`PairTerms.uniform`)."""
    if r == 0 or rows.size == 0 or rows.size % r:
        return 0
    k = rows.size // r
    return k if np.array_equal(rows, np.repeat(np.arange(r), k)) else 0


def make_team(ids, c: float, alpha, partners: list[tuple[np.ndarray, np.ndarray, np.ndarray]], leader_weights,
              leader_distances, laws: list[str], potentials: list[SocialPotential | None], ranges,
              perfect) -> Team:
    """A :class:`Team` from per-robot lists.

    Args:
        ids: ``(r,)`` robot ids. c: c of eq. (7) [1/s]. alpha: ``(r,)`` [1/m].
        partners: per robot ``(partner ids (K_i,), w_ij (K_i,), a_ij (K_i,) [m])``.
        leader_weights, leader_distances: ``(r,)`` w_i0, a_i0 [m].
        laws: per robot ``'gradient'`` or ``'social_potential'``; potentials: its SocialPotential (or None).
        ranges: ``(r,)`` delta_i [m] (the social potential's cut-off). perfect: ``(r,)`` bool.
    """
    ids = np.asarray(ids, dtype=np.int64)
    counts = np.array([len(p[0]) for p in partners], dtype=np.intp)
    cat = (lambda k, dtype: np.concatenate([np.asarray(p[k], dtype=dtype).reshape(-1) for p in partners])
           if partners else np.zeros(0, dtype))
    return _team(ids, c, alpha, np.repeat(np.arange(ids.shape[0]), counts), cat(0, np.int64), cat(1, float),
                 cat(2, float), leader_weights, leader_distances, laws, potentials, ranges, perfect)


def _team(ids, c, alpha, slot_rows, slot_ids, slot_weights, slot_distances, leader_weights, leader_distances,
          laws, potentials, ranges, perfect) -> Team:
    """A :class:`Team` from flat partner slots sorted by row (vectorised; see :func:`make_team`)."""
    ids = np.asarray(ids, dtype=np.int64)
    r = ids.shape[0]
    slot_rows = np.asarray(slot_rows, dtype=np.intp)
    counts = np.bincount(slot_rows, minlength=r)
    k_max = int(counts.max()) if r else 0
    col = np.arange(slot_rows.size) - (np.cumsum(counts) - counts)[slot_rows]
    pid = np.full((r, k_max), -1, dtype=np.int64)
    pw, pa = np.zeros((r, k_max)), np.ones((r, k_max))
    pid[slot_rows, col], pw[slot_rows, col], pa[slot_rows, col] = slot_ids, slot_weights, slot_distances
    social = np.array([law == SOCIAL_POTENTIAL for law in laws], dtype=bool).reshape(r)
    terms = None
    if np.any(social):
        rows = np.flatnonzero(social)
        terms = neighbour_terms(np.zeros((rows.size, 0, 1)), np.zeros((rows.size, 0), bool),
                                np.asarray(ranges, dtype=float)[rows], [potentials[k] for k in rows])
    return Team(ids=ids, c=float(c), alpha=np.asarray(alpha, dtype=float).reshape(r), partner_ids=pid,
                partner_weights=pw, partner_distances=pa,
                leader_weights=np.asarray(leader_weights, dtype=float).reshape(r),
                leader_distances=np.asarray(leader_distances, dtype=float).reshape(r), social=social,
                social_terms=terms, perfect=np.asarray(perfect, dtype=bool).reshape(r))


def team_from_scenario(scenario, perfect_tracking: bool = False) -> Team:
    """The whole team of a validated :class:`formation_core.scenario.Scenario`, in index order."""
    ids = scenario.ids
    form = scenario.formation
    rows, partners, w, a = form.directed_pairs()          # each robot's partners in form.partners order
    laws = scenario.robot_laws
    models = scenario.robot_models
    return _team(ids, scenario.c, scenario.alphas, rows, ids[partners], w, a, form.leader_weights,
                 form.leader_distances, [law.type for law in laws], [law.potential for law in laws],
                 scenario.sensing_ranges, [perfect_tracking or model.type == 'perfect' for model in models])


@dataclass(frozen=True, eq=False)
class AgentStep:
    """What r robots do in one control tick (all arrays one row per robot).

    Attributes:
        references: ``(r, n)`` the new references x~_id(t_{k+1}) [m; leader frame].
        tracking_error: ``(r,)`` rho_i(t_k) [m]. s_rate: ``(r,)`` ds_i/dt of eq. (7) [1/s].
        value: ``(r,)`` f_i before the step (gradient law [m^4]; social potential [m^2]).
        gradient_norm: ``(r,)`` |grad f_i| before the step ([m^3]; social [m]).
        partners_sensed: ``(r,)`` formation partners among the sensed neighbours.
        limited: ``(r,)`` bool, the curvature bound cut the advance. path_advance: ``(r,)`` h_i [1].
        neighbours_used: ``(r, J)`` bool, the sensed neighbours the law used (:func:`agent_step`;
            None from :func:`agent_step_edges`).
        reference_world: ``(r, n)`` x_id(t_k) = x0(t_k) + x~_id(t_k) [m; world], the plant's reference.
        reference_velocity: ``(r, n)`` its velocity over the tick [m/s; world], the plant's feed-forward.
    """

    references: np.ndarray
    tracking_error: np.ndarray
    s_rate: np.ndarray
    value: np.ndarray
    gradient_norm: np.ndarray
    partners_sensed: np.ndarray
    limited: np.ndarray
    path_advance: np.ndarray
    neighbours_used: np.ndarray | None
    reference_world: np.ndarray
    reference_velocity: np.ndarray


def _row_norm(v: np.ndarray) -> np.ndarray:
    """``(r,)`` the norm of each row of ``v`` ``(r, n)``, summed one coordinate at a time."""
    s = v[:, 0] * v[:, 0]
    for k in range(1, v.shape[1]):
        s = s + v[:, k] * v[:, k]
    return np.sqrt(s)


def tracking_error(positions: np.ndarray, x0: np.ndarray, references_tilde: np.ndarray) -> np.ndarray:
    """``(r,)`` rho_i = |x_i - (x0 + x~_id)| [m] of positions and references ``(r, n)`` [m]."""
    return _row_norm(np.asarray(positions, dtype=float) - (np.asarray(x0, dtype=float) + references_tilde))


def aggregate_error(rho: np.ndarray) -> float:
    """rho_a = sum_i rho_i of eq. (8) [m] (the leader's, the simulator's and the analysis' sum)."""
    return float(np.asarray(rho, dtype=float).sum())


def agent_step(team: Team, references: np.ndarray, positions: np.ndarray, neighbour_ids: np.ndarray,
               neighbour_tilde: np.ndarray, x0: np.ndarray, x0_next: np.ndarray, dt: float) -> AgentStep:
    """One tick of r robots: implements eqs. (4)-(7) in the leader frame, then the plant input.

    Finds each robot's formation partners among its sensed neighbours by id and calls
    :func:`agent_step_edges`.

    Args:
        team: the robots' parameters (:class:`Team`, r rows).
        references: ``(r, n)`` x~_id(t_k) [m; leader frame]. Not mutated.
        positions: ``(r, n)`` x_i(t_k), the robots' true positions [m; world frame].
        neighbour_ids: ``(r, J)`` ids of the sensed robots, ``-1`` padding.
        neighbour_tilde: ``(r, J, n)`` their measured positions in the leader frame (x0 of the
            measured instant subtracted) [m].
        x0, x0_next: ``(n,)`` x0(t_k) and x0(t_{k+1}) [m; world frame].
        dt: the tick [s], > 0.
    """
    y = np.asarray(references, dtype=float)
    r, n = y.shape
    nid = np.asarray(neighbour_ids, dtype=np.int64).reshape(r, -1)
    j_max = nid.shape[1]
    if r == 1 and not team.social[0]:
        return _one_gradient_robot(team, y, positions, nid, np.asarray(neighbour_tilde, dtype=float).reshape(j_max, n),
                                   x0, x0_next, dt)
    tilde = np.asarray(neighbour_tilde, dtype=float).reshape(r * j_max, n)
    present = nid >= 0
    slots = team.slot_rows.size
    sensed = np.zeros(slots, dtype=bool)
    flat = np.zeros(slots, dtype=np.intp)
    partner_tilde = np.zeros((slots, n))
    if slots and j_max and present.any():
        sensed, flat = _find_partners(team, nid, present)
        partner_tilde[sensed] = tilde[flat[sensed]]
    social_mask = present & team.social[:, None]
    social_flat = np.flatnonzero(social_mask.reshape(-1))
    used = social_mask.reshape(-1)                         # a new array: the mask is not kept
    used[flat[sensed & ~team.social[team.slot_rows]]] = True
    return agent_step_edges(team, y, positions, sensed, partner_tilde, social_flat // max(j_max, 1),
                            tilde[social_flat], x0, x0_next, dt, neighbours_used=used.reshape(r, j_max))


def _sq(v: list[float]) -> float:
    """``|v|^2``, one coordinate at a time (the order of reference._sq and :func:`_row_norm`)."""
    s = v[0] * v[0]
    for x in v[1:]:
        s = s + x * x
    return s


def _one_gradient_robot(team: Team, y: np.ndarray, positions, nid: np.ndarray, tilde: np.ndarray, x0, x0_next,
                        dt: float) -> AgentStep:
    """:func:`agent_step` of one robot on the gradient law (a robot node's own step), in Python floats.

    The operations of :func:`agent_step_edges` (``reference.bounded_step`` on ``_Geometry``) in
    the same order, unsensed partner slots included with weight 0, and the rate by the same numpy
    call, so the numbers are equal bit for bit (tests/unit/test_agent_single.py). It saves some 80
    numpy calls on arrays of 1 to 3 elements, which cost more than their arithmetic
    (bench/tick_costs.py). ``nid`` ``(1, J)``, ``tilde`` ``(J, n)``.
    """
    yl = y[0].tolist()
    x0l = np.asarray(x0, dtype=float).tolist()
    pos = np.asarray(positions, dtype=float).reshape(-1).tolist()
    ref_world = [a + b for a, b in zip(x0l, yl)]
    rho = math.sqrt(_sq([p - q for p, q in zip(pos, ref_world)]))
    rate = path_rate(team.c, team.alpha, np.array([rho]))
    want = float(rate[0]) * dt
    own = yl if team.perfect[0] else [p - q for p, q in zip(pos, x0l)]
    offset = [a - b for a, b in zip(yl, own)]

    first: dict[int, int] = {}
    for col, j in enumerate(nid[0].tolist()):
        if j >= 0:
            first.setdefault(j, col)
    rows = tilde.tolist()
    zero = [0.0] * len(yl)
    used = [False] * nid.shape[1]
    sensed = 0
    slots = []                                             # (w, |d|, 4 a^2) per partner slot
    value, grad = 0.0, [0.0] * len(yl)
    for j, w, a in zip(team._slot_id_list, team.slot_weights.tolist(), team.slot_distances.tolist()):
        col = first.get(j, -1)
        if col >= 0:
            used[col] = True
            sensed += 1
        else:
            w = 0.0
        d = [yk - (t + o) for yk, t, o in zip(yl, rows[col] if col >= 0 else zero, offset)]
        d2 = _sq(d)
        a2 = a * a
        e = d2 - a2
        we = w * e
        value = value + we * e
        grad = [g + we * dk for g, dk in zip(grad, d)]
        slots.append((w, math.sqrt(d2), 4.0 * a2))
    grad = [4.0 * g for g in grad]
    w0, a0 = float(team.leader_weights[0]), float(team.leader_distances[0])
    leader = w0 != 0.0
    if leader:
        y2 = _sq(yl)
        y_norm = math.sqrt(y2)
        a02 = a0 * a0
        e0 = y2 - a02
        value = value + w0 * (e0 * e0)
        grad = [g + 4.0 * (w0 * e0) * yk for g, yk in zip(grad, yl)]
    gnorm = math.sqrt(_sq(grad))

    def curvature(reach: float) -> float:
        """R_i over ``reach`` [m] of y (0: at y; r + 0.0 is r, so the same numbers as ``reach=None``)."""
        total = 0.0
        for w, dist, four_a2 in slots:
            r = dist + reach
            total = total + w * max(12.0 * (r * r) - four_a2, four_a2)
        total = 2.0 * total
        if leader:
            r0 = y_norm + reach
            total = total + w0 * max(12.0 * (r0 * r0) - 4.0 * a02, 4.0 * a02)
        return total

    bound = curvature(0.0)
    h0 = min(want, 1.0 / bound if bound else math.inf)
    bound = curvature(2.0 * h0 * gnorm)
    h = min(want, 1.0 / bound if bound else math.inf)
    new = [yk - h * g for yk, g in zip(yl, grad)]
    velocity = [(a + b - c) / dt for a, b, c in zip(np.asarray(x0_next, dtype=float).tolist(), new, ref_world)]
    return AgentStep(references=np.array([new]), tracking_error=np.array([rho]), s_rate=rate,
                     value=np.array([value]), gradient_norm=np.array([gnorm]),
                     partners_sensed=np.array([sensed], dtype=np.int64), limited=np.array([h < want]),
                     path_advance=np.array([h]), neighbours_used=np.array([used], dtype=bool),
                     reference_world=np.array([ref_world]), reference_velocity=np.array([velocity]))


def _find_partners(team: Team, nid: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every partner slot's sensed neighbour by id: ``(sensed (S,) bool, flat (S,))``, ``flat`` the
    index into the ``(r * J)`` sensed entries of ``nid`` ``(r, J)`` (meaningful where sensed). An id
    sensed twice by a robot: its first column, as listed."""
    r = nid.shape[0]
    if r == 1:
        # One robot (a social-potential node's own step; the gradient law's goes by
        # _one_gradient_robot): a dict of its few sensed ids is cheaper than the sort (agent_step
        # 169 against 256 us on the benchmark ring's robot).
        first: dict[int, int] = {}
        for col, j in enumerate(nid[0].tolist()):
            if j >= 0:
                first.setdefault(j, col)
        flat = np.array([first.get(j, -1) for j in team._slot_id_list], dtype=np.intp)
        return flat >= 0, flat
    # Sort the (row, id) keys of what was sensed, look every slot up.
    span = max(int(nid.max()), team._max_slot_id) + 1
    keys = np.where(present, np.arange(r)[:, None] * span + nid, -1).reshape(-1)
    order = np.argsort(keys, kind='stable')                  # equal ids: the first column, as listed
    sorted_keys = keys[order]
    query = team.slot_rows * span + team.slot_ids
    pos = np.minimum(np.searchsorted(sorted_keys, query), sorted_keys.size - 1)
    return sorted_keys[pos] == query, order[pos]


def agent_step_edges(team: Team, references: np.ndarray, positions: np.ndarray, partner_sensed: np.ndarray,
                     partner_tilde: np.ndarray, neighbour_rows: np.ndarray, neighbour_tilde: np.ndarray,
                     x0: np.ndarray, x0_next: np.ndarray, dt: float, rho: np.ndarray | None = None,
                     neighbours_used: np.ndarray | None = None) -> AgentStep:
    """One tick of r robots from edge lists: implements eqs. (4)-(7) in the leader frame, then the plant input.

    The computation of :func:`agent_step` (which calls this), with what was sensed given per
    formation slot and per edge instead of padded tables: memory and time grow with the slots
    and edges, not with r x J.

    Args:
        team: the robots' parameters (:class:`Team`, r rows, S = ``team.slot_rows.size`` partner slots).
        references: ``(r, n)`` x~_id(t_k) [m; leader frame]. Not mutated.
        positions: ``(r, n)`` x_i(t_k) [m; world frame].
        partner_sensed: ``(S,)`` bool, robot ``slot_rows[s]`` senses its partner ``slot_ids[s]``.
        partner_tilde: ``(S, n)`` that partner's measured position in the leader frame [m] (any
            finite value where not sensed).
        neighbour_rows: ``(Q,)`` the observing row of each sensed neighbour of a social-potential
            robot (rows of gradient robots are not allowed), in the order of the neighbours' sum.
        neighbour_tilde: ``(Q, n)`` its measured position in the leader frame [m].
        x0, x0_next: ``(n,)`` x0(t_k) and x0(t_{k+1}) [m; world frame]. dt: the tick [s], > 0.
        rho: ``(r,)`` :func:`tracking_error` of these positions and references, if the caller has it.
        neighbours_used: the result's :attr:`AgentStep.neighbours_used` (:func:`agent_step` has it).
    """
    y = np.asarray(references, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    pos = np.asarray(positions, dtype=float)
    r, n = y.shape
    rho = tracking_error(pos, x0, y) if rho is None else rho
    rate = path_rate(team.c, team.alpha, rho)
    advance = rate * dt
    own = pos - x0
    if team._any_perfect:
        own = np.where(team.perfect[:, None], y, own)
    offset = y - own                                       # place_relative: sensed + (x~_id - x~_i)
    partner_sensed = np.asarray(partner_sensed, dtype=bool)
    partners_sensed = sum_rows(team.slot_rows, partner_sensed, r, team.slot_uniform).astype(np.int64)
    grad_rows, social_rows, index, grad_slots, grad_slot_rows, grad_uniform = team._split
    if social_rows.size == 0:                              # every robot on the gradient law
        step = advance_pairs(y, _partner_terms(team, offset, team.slot_rows, team.slot_rows, partner_sensed,
                                               partner_tilde, slice(None), None, team.slot_uniform), advance)
        return _agent_result(step, rho, rate, partners_sensed, x0, x0_next, y, dt, neighbours_used)
    new = np.empty_like(y)
    value, gnorm = np.zeros(r), np.zeros(r)
    limited, advanced = np.zeros(r, dtype=bool), np.zeros(r)
    if grad_rows.size:
        g = grad_rows
        step = advance_pairs(y[g], _partner_terms(team, offset, team.slot_rows[grad_slots], grad_slot_rows,
                                                  partner_sensed[grad_slots], partner_tilde[grad_slots], g,
                                                  grad_slots, grad_uniform), advance[g])
        new[g], limited[g], advanced[g], value[g] = step.references, step.limited, step.advanced, step.value
        gnorm[g] = _row_norm(step.gradient)
    q = social_rows
    rows = np.asarray(neighbour_rows, dtype=np.intp)
    placed = np.asarray(neighbour_tilde, dtype=float).reshape(rows.size, n) + offset.take(rows, axis=0)
    st = team.social_terms
    terms = EdgeNeighbourTerms(rows=index[rows], others=placed, ranges=st.ranges, spacing=st.spacing,
                               width=st.width, gain=st.gain, taper=st.taper, leader_gain=st.leader_gain)
    step = advance_social_edges(y[q], terms, advance[q])
    new[q], limited[q], advanced[q], value[q] = step.references, step.limited, step.advanced, step.value
    gnorm[q] = _row_norm(step.gradient)
    ref_world = x0 + y
    velocity = (np.asarray(x0_next, dtype=float) + new - ref_world) / dt
    return AgentStep(references=new, tracking_error=rho, s_rate=rate, value=value, gradient_norm=gnorm,
                     partners_sensed=partners_sensed, limited=limited, path_advance=advanced,
                     neighbours_used=neighbours_used, reference_world=ref_world, reference_velocity=velocity)


def _partner_terms(team: Team, offset, team_rows, rows, sensed, tilde, robots, slots, uniform) -> PairTerms:
    """The gradient law's :class:`PairTerms`: sensed partners placed around the own reference."""
    sl = slice(None) if slots is None else slots
    placed = np.asarray(tilde, dtype=float) + offset.take(team_rows, axis=0)
    return PairTerms(rows=rows, others=placed, weights=np.where(sensed, team.slot_weights[sl], 0.0),
                     distances=team.slot_distances[sl], leader_weights=team.leader_weights[robots],
                     leader_distances=team.leader_distances[robots], uniform=uniform)


def _agent_result(step, rho, rate, partners_sensed, x0, x0_next, y, dt, neighbours_used) -> AgentStep:
    ref_world = x0 + y
    velocity = (np.asarray(x0_next, dtype=float) + step.references - ref_world) / dt
    return AgentStep(references=step.references, tracking_error=rho, s_rate=rate, value=step.value,
                     gradient_norm=step.gradient_norm if step.gradient_norm is not None else _row_norm(step.gradient),
                     partners_sensed=partners_sensed, limited=step.limited, path_advance=step.advanced,
                     neighbours_used=neighbours_used, reference_world=ref_world, reference_velocity=velocity)
