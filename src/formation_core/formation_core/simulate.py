"""A ROS-free batch simulator of a whole scenario: the node graph's lock-step dynamics, in one process.

Each tick ``t_k = k dt``, ``dt = 1 / control_hz``, performs the arithmetic of one round of the
lock-step graph (README, "Lock-step and wall time"), in the graph's order:

1. every robot's pose of t_k -> sense (range_sensor_sim): :class:`formation_core.sensor_models.SensingStage`,
   the scenario's :class:`~formation_core.sensor_models.SensorModel` (by default the paper's ideal
   threshold ``|x_i - x_j| <= delta_i``) on the world as it was ``latency`` ago, with
   ``np.random.default_rng(sensing.seed)`` the only randomness, drawn in the node's order. Each
   measurement is taken to the leader frame with x0 of the instant the measured world was (the
   node: the pose stamps);
2. every robot's status of t_k (rho_i, :func:`formation_core.agent.tracking_error`) -> the leader:
   rho_a (eq. 8, :func:`formation_core.agent.aggregate_error`) and s0(t_{k+1}) by eq. (9);
3. neighbours of t_k and the leader of t_{k+1} -> every robot's step,
   :func:`formation_core.agent.agent_step` (its law, partner selection, ``place_relative``, the
   plant input), the same function the robot node calls with one row;
4. every robot's plant tracks the reference of t_k with the reference's velocity over the tick as
   feed-forward, and gives the pose of t_{k+1}. Robots with the same model step together.

The order changed from the first round's simulator in one place: the leader now advances from the
statuses of t_k, before the robots step (it used to be computed inside the robots' tick). The
numbers are the same; the order is the graph's, so a lock-step run equals this simulator.

Headings (for a field of view): a unicycle's own heading; any other robot faces its direction of
motion (:func:`formation_core.agent.motion_heading`), starting from ``Scenario.initial_headings``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .agent import MIN_HEADING_SPEED, agent_step, aggregate_error, motion_heading, place_relative, \
    team_from_scenario, tracking_error
from .formation import formation_value
from .paths import advance_leader
from .plants import Unicycle
from .potentials import min_pairwise_distance
from .scenario import PERFECT_MODEL, RobotModel, Scenario
from .sensing import GraphClass, classify
from .sensor_models import SensingStage, SensorModel

__all__ = ['MIN_HEADING_SPEED', 'SimulationResult', 'classify_all', 'motion_heading', 'place_relative', 'simulate']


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
    team = team_from_scenario(scenario, perfect_tracking)
    ids = scenario.ids
    stage = SensingStage(SensorModel() if ideal_sensor else scenario.sensing.model,
                         np.full(m, np.inf) if full_sensing else scenario.sensing_ranges,
                         scenario.sensing.seed if seed is None else int(seed))
    lead = scenario.leader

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
        """What every robot senses at ``t``: adjacency (m, m), ids (m, m) and measurements (m, m, n) [m; leader frame]."""
        adj_, measured, x0_d = stage.sense(t, pos_, head_, x0_)
        return adj_, np.where(adj_, ids[None, :], -1), measured - x0_d

    s0 = float(lead.s0_initial)
    x0 = lead.path.position(s0)
    pos, heading = positions_and_headings(None, heading)
    ref_tilde = pos - x0          # references start on the robots

    out = {k: [] for k in ('time', 'positions', 'references', 'leader', 's0', 'tracking_error',
                           'adjacency', 'limited', 'headings')}

    def record(*values):
        for key, val in zip(out, values):
            out[key].append(np.copy(val))

    adj, sensed_ids, sensed_tilde = sense(0.0, pos, heading, x0)
    record(0.0, pos, x0 + ref_tilde, x0, s0, np.zeros(m), adj, np.zeros(m, dtype=bool), heading)
    for k in range(1, steps + 1):
        # The graph's order: statuses of t_{k-1} -> the leader's s0(t_k) -> every robot's step.
        rho_a = aggregate_error(tracking_error(pos, x0, ref_tilde))
        s0_new = advance_leader(lead.path, s0, rho_a, lead.c0, lead.alpha0, dt)
        x0_new = lead.path.position(s0_new)
        step = agent_step(team, ref_tilde, pos, sensed_ids, sensed_tilde, x0, x0_new, dt)
        states = [g.plant.step(st, step.reference_world[g.rows], step.reference_velocity[g.rows], dt)
                  for g, st in zip(groups, states)]
        ref_tilde, s0, x0 = step.references, s0_new, x0_new
        pos, heading = positions_and_headings(pos, heading)
        adj, sensed_ids, sensed_tilde = sense(k * dt, pos, heading, x0)
        record(k * dt, pos, x0 + ref_tilde, x0, s0, tracking_error(pos, x0, ref_tilde), adj, step.limited, heading)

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
