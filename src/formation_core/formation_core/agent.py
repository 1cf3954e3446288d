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

A robot's neighbours arrive as padded lists: ``ids (r, J)`` (``-1`` where a row has fewer than J)
with ``positions (r, J, n)``. The gradient law finds its partners among them by id, so the same
function serves one robot with its own neighbour message and a whole team with a dense or a
sparse neighbour table. Padding contributes exact zeros, so one robot computes the same numbers
alone as in a batch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .potentials import NeighbourTerms, SocialPotential, advance_social, neighbour_terms
from .reference import LocalTerms, advance_references, path_rate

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
    """
    d = np.asarray(current, dtype=float)[..., :2] - np.asarray(previous, dtype=float)[..., :2]
    moving = np.linalg.norm(d, axis=-1) > min_speed * dt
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

    @property
    def size(self) -> int:
        return int(self.ids.shape[0])

    @property
    def partners_total(self) -> np.ndarray:
        """``(r,)`` number of formation partners of each robot."""
        return np.sum(self.partner_ids >= 0, axis=1)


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
    r = ids.shape[0]
    k_max = max((len(p[0]) for p in partners), default=0)
    pid = np.full((r, k_max), -1, dtype=np.int64)
    pw, pa = np.zeros((r, k_max)), np.ones((r, k_max))
    for row, (j, w, a) in enumerate(partners):
        pid[row, :len(j)], pw[row, :len(j)], pa[row, :len(j)] = j, w, a
    social = np.array([law == SOCIAL_POTENTIAL for law in laws], dtype=bool)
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
    partners = []
    for k in range(scenario.size):
        j, w, a = form.partners(k)
        partners.append((ids[j], w, a))
    laws = scenario.robot_laws
    models = scenario.robot_models
    return make_team(ids, scenario.c, scenario.alphas, partners, form.leader_weights, form.leader_distances,
                     [law.type for law in laws], [law.potential for law in laws], scenario.sensing_ranges,
                     [perfect_tracking or model.type == 'perfect' for model in models])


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
        neighbours_used: ``(r, J)`` bool, the sensed neighbours the law used.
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
    neighbours_used: np.ndarray
    reference_world: np.ndarray
    reference_velocity: np.ndarray


def tracking_error(positions: np.ndarray, x0: np.ndarray, references_tilde: np.ndarray) -> np.ndarray:
    """``(r,)`` rho_i = |x_i - (x0 + x~_id)| [m] of positions and references ``(r, n)`` [m]."""
    return np.linalg.norm(np.asarray(positions, dtype=float) - (np.asarray(x0, dtype=float) + references_tilde),
                          axis=1)


def aggregate_error(rho: np.ndarray) -> float:
    """rho_a = sum_i rho_i of eq. (8) [m] (the leader's, the simulator's and the analysis' sum)."""
    return float(np.sum(np.asarray(rho, dtype=float)))


def agent_step(team: Team, references: np.ndarray, positions: np.ndarray, neighbour_ids: np.ndarray,
               neighbour_tilde: np.ndarray, x0: np.ndarray, x0_next: np.ndarray, dt: float) -> AgentStep:
    """One tick of r robots: implements eqs. (4)-(7) in the leader frame, then the plant input.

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
    x0 = np.asarray(x0, dtype=float)
    rho = tracking_error(positions, x0, y)
    rate = path_rate(team.c, team.alpha, rho)
    advance = rate * dt
    own = np.where(team.perfect[:, None], y, np.asarray(positions, dtype=float) - x0)
    placed = place_relative(neighbour_tilde, y, own)
    nid = np.asarray(neighbour_ids, dtype=np.int64)
    present = nid >= 0
    r, n = y.shape
    new = np.empty_like(y)
    value, gnorm = np.zeros(r), np.zeros(r)
    limited, advanced = np.zeros(r, dtype=bool), np.zeros(r)
    used = np.zeros(nid.shape, dtype=bool)
    # Formation partners among the sensed: (r, K, J) matches by id.
    match = (team.partner_ids[:, :, None] == nid[:, None, :]) & present[:, None, :]
    found = match.any(axis=2)
    partners_sensed = found.sum(axis=1)
    grad_rows = np.flatnonzero(~team.social)
    if grad_rows.size:
        g = grad_rows
        slot = np.argmax(match[g], axis=2)                                    # (g, K)
        others = np.take_along_axis(placed[g], slot[:, :, None], axis=1) if nid.shape[1] else \
            np.zeros(slot.shape + (n,))
        terms = LocalTerms(others=others, weights=np.where(found[g], team.partner_weights[g], 0.0),
                           distances=team.partner_distances[g], leader_weights=team.leader_weights[g],
                           leader_distances=team.leader_distances[g])
        step = advance_references(y[g], terms, advance[g])
        new[g], limited[g], advanced[g], value[g] = step.references, step.limited, step.advanced, step.value
        gnorm[g] = np.linalg.norm(step.gradient, axis=1)
        used[g] = match[g].any(axis=1)
    social_rows = np.flatnonzero(team.social)
    if social_rows.size:
        q = social_rows
        terms = dataclasses.replace(team.social_terms, others=placed[q], sensed=present[q])
        step = advance_social(y[q], terms, advance[q])
        new[q], limited[q], advanced[q], value[q] = step.references, step.limited, step.advanced, step.value
        gnorm[q] = np.linalg.norm(step.gradient, axis=1)
        used[q] = present[q]
    ref_world = x0 + y
    velocity = (np.asarray(x0_next, dtype=float) + new - ref_world) / dt
    return AgentStep(references=new, tracking_error=rho, s_rate=rate, value=value, gradient_norm=gnorm,
                     partners_sensed=partners_sensed, limited=limited, path_advance=advanced,
                     neighbours_used=used, reference_world=ref_world, reference_velocity=velocity)
