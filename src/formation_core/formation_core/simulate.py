"""A ROS-free batch simulator of a whole scenario, built from the same functions as the nodes.

Each tick of ``dt = 1 / control_hz`` mirrors one round of the node graph:

1. sense (range_sensor_sim): the scenario's :class:`formation_core.sensor_models.SensorModel`
   (``sensing``; by default the paper's ideal threshold, the digraph ``|x_i - x_j| <= delta_i`` on
   true positions) applied to the world as it was ``latency`` ago (:class:`DelayLine`), with
   ``np.random.default_rng(sensing.seed)`` the only source of randomness: the same seed gives the
   same sensing events. Each robot's measurement of a neighbour is taken to the leader frame with
   the leader's position at the instant the measured world was (the node's pose stamps), and
   placed around the robot's own reference (:func:`place_relative`);
2. rho_i = |x_i - x_id| (robot_agent), rho_a = sum rho_i (eq. 8) and s0 by eq. (9) (leader);
3. every robot advances its reference with its coordination law (``Scenario.robot_laws``), in
   the leader frame, and places it at ``x_id = x0 + x~_id``: the gradient law by eqs. (4)-(7)
   against the sensed positions of its formation partners
   (:func:`formation_core.reference.advance_references`), the social potential of Section 3.3
   against every sensed neighbour (:func:`formation_core.potentials.advance_social`), both with
   the path advance of eq. (7);
4. every robot's plant tracks its reference (or sits on it under perfect tracking): over the
   tick it is driven toward the reference of the tick's start, with the reference's velocity
   over the tick as feed-forward. Each robot has its own model (``Scenario.robot_models``:
   heterogeneous teams); robots with the same model step together, vectorised.

Headings (for a field of view): a unicycle's own heading; any other robot faces its direction of
motion (:func:`motion_heading`), starting from ``Scenario.initial_headings``.

The result holds every tick's arrays, so tests, the analysis and sweeps read it the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .formation import formation_value
from .paths import advance_leader
from .plants import PerfectTracking, Unicycle
from .potentials import advance_social, min_pairwise_distance, neighbour_terms
from .reference import LocalTerms, advance_references, path_rate
from .scenario import PERFECT_MODEL, RobotModel, Scenario
from .sensing import GraphClass, classify
from .sensor_models import DelayLine, SensorModel

#: Below this speed [m/s] a robot without a heading of its own keeps its last direction of motion.
MIN_HEADING_SPEED = 1e-3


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
    robot adds that to its own reference, ``p_j = x~_id + (x~_j - x~_i)``, so a pair term of F is
    evaluated on the measured body-to-body vector, the same one both robots of the pair see.
    Under perfect tracking (``x_i = x_id``) this is the paper's gradient exactly; with a bounded
    tracking error that is common to the team (a unicycle's look-ahead offset, Corollary 2.1, or a
    double integrator's lag) the formation of the references still converges, where adding the
    measurement to the robot's true position would pull every reference towards the partners'
    lagging bodies and distort the shape (an Example 2.1 triangle of unicycles with a 0.2 m
    look-ahead ends with F at 85 % of its start that way).

    Args:
        sensed_tilde: ``(m, K, n)`` what each of m robots senses [m; leader frame].
        own_reference_tilde: ``(m, n)`` x~_id [m; leader frame].
        own_position_tilde: ``(m, n)`` x~_i, the robot's own pose [m; leader frame].

    Returns:
        ``(m, K, n)`` [m; leader frame].
    """
    offset = np.asarray(own_reference_tilde, dtype=float) - np.asarray(own_position_tilde, dtype=float)
    return np.asarray(sensed_tilde, dtype=float) + offset[:, None, :]


@dataclass(frozen=True, eq=False)
class _PlantGroup:
    """Robots (``rows``, indices) that share one plant and so step together."""

    plant: object
    rows: np.ndarray

    @property
    def has_heading(self) -> bool:
        return isinstance(self.plant, Unicycle)


def _plant_groups(models: tuple[RobotModel, ...]) -> list[_PlantGroup]:
    """Group robots by model (first appearance order), one plant object per group."""
    order: dict[tuple, list[int]] = {}
    first: dict[tuple, RobotModel] = {}
    for k, model in enumerate(models):
        order.setdefault(model.key, []).append(k)
        first.setdefault(model.key, model)
    return [_PlantGroup(first[key].plant(), np.array(rows, dtype=np.int64)) for key, rows in order.items()]


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Arrays over T recorded ticks (the initial state included), m robots, n dimensions.

    Attributes:
        time: ``(T,)`` [s]. positions, references: ``(T, m, n)`` [m; world frame].
        leader: ``(T, n)`` x0 [m; world frame]. s0: ``(T,)``.
        tracking_error: ``(T, m)`` rho_i [m]. adjacency: ``(T, m, m)`` bool sensing digraph.
        formation_value_reference: ``(T,)`` F(x~_d) [m^4]. formation_value_true: ``(T,)`` F(x~) [m^4].
        graph_class: ``(T,)`` int, :class:`GraphClass` values. limited: ``(T, m)`` bool, step cut by the curvature bound.
        pair_distance_min: ``(T,)`` the smallest distance between two robots' true positions [m]
            (:func:`formation_core.potentials.min_pairwise_distance`), the collision metric.
        headings: ``(T, m)`` theta_i [rad; world frame]: a unicycle's heading, else the direction of motion.
        adjacency is what the sensor detected (with an imperfect sensor: after dropout, field of view
        and latency), the digraph the robots acted on.
    """

    time: np.ndarray
    positions: np.ndarray
    references: np.ndarray
    leader: np.ndarray
    s0: np.ndarray
    tracking_error: np.ndarray
    adjacency: np.ndarray
    formation_value_reference: np.ndarray
    formation_value_true: np.ndarray
    graph_class: np.ndarray
    limited: np.ndarray
    pair_distance_min: np.ndarray
    headings: np.ndarray

    @property
    def tracking_error_bound(self) -> np.ndarray:
        """``(m,)`` max over the run of rho_i [m]: the bound rho of Corollary 2.1 each robot kept."""
        return self.tracking_error.max(axis=0)

    @property
    def final_class(self) -> GraphClass:
        return GraphClass(int(self.graph_class[-1]))

    @property
    def min_distance(self) -> float:
        """The closest approach of two robots over the whole run [m] (``inf`` for one robot)."""
        return float(self.pair_distance_min.min())


def simulate(
    scenario: Scenario,
    *,
    duration: float | None = None,
    perfect_tracking: bool = False,
    full_sensing: bool = False,
    initial_positions: np.ndarray | None = None,
    ideal_sensor: bool = False,
    seed: int | None = None,
) -> SimulationResult:
    """Run ``scenario`` for ``duration`` [s] (default: the scenario's) and return every tick.

    Args:
        perfect_tracking: if true, robots sit on their references (Theorem 2.1's assumption) whatever
            the scenario's robot models; if false, each robot's model is used.
        full_sensing: every robot senses every other (infinite ranges), the global setting of Sec. 2.
            A social-potential robot's energy is still cut off at its scenario range delta_i.
        initial_positions: ``(m, n)`` override of x_i(0) [m; world frame].
        ideal_sensor: ignore the scenario's ``sensing`` section and use the paper's ideal threshold
            (no noise, dropout, field of view or latency): the reference outcome to compare with.
        seed: override of the scenario's ``sensing.seed``.
    """
    duration = scenario.duration if duration is None else float(duration)
    dt = 1.0 / scenario.rates.control_hz
    steps = int(round(duration / dt))
    form = scenario.formation
    m, n = scenario.size, scenario.dimension
    groups = _plant_groups((PERFECT_MODEL,) * m if perfect_tracking else scenario.robot_models)
    sensor = SensorModel() if ideal_sensor else scenario.sensing.model
    rng = np.random.default_rng(scenario.sensing.seed if seed is None else int(seed))
    history = DelayLine(sensor.latency)
    ranges = np.full(m, np.inf) if full_sensing else scenario.sensing_ranges
    alphas = scenario.alphas
    lead = scenario.leader
    w_pairs, a_pairs = form.weight_matrix(), form.distance_matrix()
    laws = scenario.robot_laws
    grad_rows = np.array([k for k, law in enumerate(laws) if law.type == 'gradient'], dtype=np.int64)
    social_rows = np.array([k for k, law in enumerate(laws) if law.type == 'social_potential'], dtype=np.int64)
    if social_rows.size:   # the parameters once; the neighbours every tick
        social_template = neighbour_terms(np.zeros((social_rows.size, m, n)), np.zeros((social_rows.size, m), bool),
                                          scenario.sensing_ranges[social_rows],
                                          [laws[k].potential for k in social_rows])

    perfect_rows = np.zeros(m, dtype=bool)
    for g in groups:
        perfect_rows[g.rows] = isinstance(g.plant, PerfectTracking)
    x0_pos = scenario.initial_positions if initial_positions is None else np.asarray(initial_positions, float)
    heading = scenario.initial_headings
    states = [g.plant.initial_state(x0_pos[g.rows], heading[g.rows]) if g.has_heading
              else g.plant.initial_state(x0_pos[g.rows]) for g in groups]

    def positions_and_headings(previous_pos, previous_heading):
        pos_, head_ = np.empty((m, n)), np.array(previous_heading, dtype=float)
        for g, st in zip(groups, states):
            pos_[g.rows] = g.plant.position(st)
        if previous_pos is not None:
            head_ = motion_heading(previous_pos, pos_, head_, dt)
        for g, st in zip(groups, states):
            if g.has_heading:
                head_[g.rows] = g.plant.heading(st)
        return pos_, head_

    def sense(t, pos_, head_, x0_):
        """What every robot senses at ``t``: adjacency (m, m) and measurements (m, m, n) [m; leader frame]."""
        history.push(t, (pos_, head_, x0_))
        # Tick times k dt carry rounding: a sample exactly `latency` old must count as that old.
        pos_d, head_d, x0_d = history.delayed(t + 1e-9)
        adj_, measured = sensor.sense(pos_d, ranges, rng, head_d)
        return adj_, measured - x0_d

    s0 = float(lead.s0_initial)
    x0 = lead.path.position(s0)
    pos, heading = positions_and_headings(None, heading)
    ref_tilde = pos - x0          # references start on the robots

    out = {k: [] for k in ('time', 'positions', 'references', 'leader', 's0', 'tracking_error',
                           'adjacency', 'limited', 'headings')}

    def record(*values):
        for key, val in zip(out, values):
            out[key].append(np.copy(val))

    adj, sensed_tilde = sense(0.0, pos, heading, x0)
    record(0.0, pos, x0 + ref_tilde, x0, s0, np.zeros(m), adj, np.zeros(m, dtype=bool), heading)
    for k in range(1, steps + 1):
        rho = np.linalg.norm(pos - (x0 + ref_tilde), axis=1)
        s0_new = advance_leader(lead.path, s0, float(rho.sum()), lead.c0, lead.alpha0, dt)
        x0_new = lead.path.position(s0_new)
        advance = path_rate(scenario.c, alphas, rho) * dt
        new_tilde, limited = np.empty_like(ref_tilde), np.zeros(m, dtype=bool)
        # Perfect tracking has no offset by definition: keep it exactly zero (Theorem 2.1's gradient).
        own = np.where(perfect_rows[:, None], ref_tilde, pos - x0)
        sensed_tilde = place_relative(sensed_tilde, ref_tilde, own)
        if grad_rows.size:
            g = grad_rows
            terms = LocalTerms(
                others=sensed_tilde[g],
                weights=(w_pairs * adj)[g],
                distances=a_pairs[g],
                leader_weights=form.leader_weights[g],
                leader_distances=form.leader_distances[g],
            )
            stepped = advance_references(ref_tilde[g], terms, advance[g])
            new_tilde[g], limited[g] = stepped.references, stepped.limited
        if social_rows.size:
            q = social_rows
            terms = dataclasses.replace(social_template, others=sensed_tilde[q], sensed=adj[q])
            stepped = advance_social(ref_tilde[q], terms, advance[q])
            new_tilde[q], limited[q] = stepped.references, stepped.limited
        ref_old, ref_new = x0 + ref_tilde, x0_new + new_tilde
        # The plant tracks r_k with feed-forward (r_{k+1} - r_k) / dt: its error contracts by
        # (1 - k dt) per tick instead of settling one tick off the reference.
        ref_vel = (ref_new - ref_old) / dt
        states = [g.plant.step(st, ref_old[g.rows], ref_vel[g.rows], dt) for g, st in zip(groups, states)]
        ref_tilde, s0, x0 = new_tilde, s0_new, x0_new
        pos, heading = positions_and_headings(pos, heading)
        adj, sensed_tilde = sense(k * dt, pos, heading, x0)
        record(k * dt, pos, x0 + ref_tilde, x0, s0, np.linalg.norm(pos - (x0 + ref_tilde), axis=1), adj, limited,
               heading)

    arrays = {key: np.array(val) for key, val in out.items()}
    ref_tilde_all = arrays['references'] - arrays['leader'][:, None, :]
    true_tilde_all = arrays['positions'] - arrays['leader'][:, None, :]
    classes = classify_all(arrays['adjacency'], form)
    return SimulationResult(
        formation_value_reference=formation_value(ref_tilde_all, form),
        formation_value_true=formation_value(true_tilde_all, form),
        graph_class=classes,
        pair_distance_min=min_pairwise_distance(arrays['positions']),
        **arrays,
    )


def classify_all(adjacency: np.ndarray, formation) -> np.ndarray:
    """``(T,)`` int :class:`GraphClass` of each of T sensing digraphs ``(T, m, m)``.

    The digraph changes rarely over a run, so each distinct one is classified once.
    """
    adj = np.asarray(adjacency, dtype=bool)
    if adj.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    packed = np.packbits(adj.reshape(adj.shape[0], -1), axis=1)
    _, first, inverse = np.unique(packed, axis=0, return_index=True, return_inverse=True)
    labels = np.array([int(classify(adj[k], formation)) for k in first], dtype=np.int64)
    return labels[inverse.reshape(-1)]
