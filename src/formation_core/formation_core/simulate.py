"""A ROS-free batch simulator of a whole scenario, built from the same functions as the nodes.

Each tick of ``dt = 1 / control_hz`` mirrors one round of the node graph:

1. sense: the digraph ``|x_i - x_j| <= delta_i`` on true positions (range_sensor_sim);
2. rho_i = |x_i - x_id| (robot_agent), rho_a = sum rho_i (eq. 8) and s0 by eq. (9) (leader);
3. every robot advances its reference with its coordination law (``Scenario.robot_laws``), in
   the leader frame, and places it at ``x_id = x0 + x~_id``: the gradient law by eqs. (4)-(7)
   against the sensed positions of its formation partners
   (:func:`formation_core.reference.advance_references`), the social potential of Section 3.3
   against every sensed neighbour (:func:`formation_core.potentials.advance_social`), both with
   the path advance of eq. (7);
4. every robot's plant tracks its reference (or sits on it under perfect tracking): over the
   tick it is driven toward the reference of the tick's start, with the reference's velocity
   over the tick as feed-forward.

The result holds every tick's arrays, so tests, the analysis and sweeps read it the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .formation import formation_value
from .paths import advance_leader
from .plants import PerfectTracking
from .potentials import advance_social, min_pairwise_distance, neighbour_terms
from .reference import LocalTerms, advance_references, path_rate
from .scenario import Scenario
from .sensing import GraphClass, classify, sensing_adjacency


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
) -> SimulationResult:
    """Run ``scenario`` for ``duration`` [s] (default: the scenario's) and return every tick.

    Args:
        perfect_tracking: if true, robots sit on their references (Theorem 2.1's assumption) whatever
            the scenario's robot model; if false, the scenario's model is used.
        full_sensing: every robot senses every other (infinite ranges), the global setting of Sec. 2.
            A social-potential robot's energy is still cut off at its scenario range delta_i.
        initial_positions: ``(m, n)`` override of x_i(0) [m; world frame].
    """
    duration = scenario.duration if duration is None else float(duration)
    dt = 1.0 / scenario.rates.control_hz
    steps = int(round(duration / dt))
    form = scenario.formation
    m, n = scenario.size, scenario.dimension
    plant = PerfectTracking() if perfect_tracking else scenario.robot_model.plant()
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

    x0_pos = scenario.initial_positions if initial_positions is None else np.asarray(initial_positions, float)
    state = plant.initial_state(x0_pos)
    s0 = float(lead.s0_initial)
    x0 = lead.path.position(s0)
    ref_tilde = plant.position(state) - x0          # references start on the robots

    out = {k: [] for k in ('time', 'positions', 'references', 'leader', 's0', 'tracking_error',
                           'adjacency', 'limited')}

    def record(t, pos, ref, x0_, s0_, rho, adj, sub):
        for key, val in zip(out, (t, pos, ref, x0_, s0_, rho, adj, sub)):
            out[key].append(np.copy(val))

    pos = plant.position(state)
    adj = sensing_adjacency(pos, ranges)
    record(0.0, pos, x0 + ref_tilde, x0, s0, np.zeros(m), adj, np.zeros(m, dtype=bool))
    for k in range(1, steps + 1):
        rho = np.linalg.norm(pos - (x0 + ref_tilde), axis=1)
        s0_new = advance_leader(lead.path, s0, float(rho.sum()), lead.c0, lead.alpha0, dt)
        x0_new = lead.path.position(s0_new)
        advance = path_rate(scenario.c, alphas, rho) * dt
        new_tilde, limited = np.empty_like(ref_tilde), np.zeros(m, dtype=bool)
        sensed_tilde = pos - x0
        if grad_rows.size:
            g = grad_rows
            terms = LocalTerms(
                others=np.broadcast_to(sensed_tilde, (g.size, m, n)),
                weights=(w_pairs * adj)[g],
                distances=a_pairs[g],
                leader_weights=form.leader_weights[g],
                leader_distances=form.leader_distances[g],
            )
            stepped = advance_references(ref_tilde[g], terms, advance[g])
            new_tilde[g], limited[g] = stepped.references, stepped.limited
        if social_rows.size:
            q = social_rows
            terms = dataclasses.replace(social_template, others=np.broadcast_to(sensed_tilde, (q.size, m, n)),
                                        sensed=adj[q])
            stepped = advance_social(ref_tilde[q], terms, advance[q])
            new_tilde[q], limited[q] = stepped.references, stepped.limited
        ref_old, ref_new = x0 + ref_tilde, x0_new + new_tilde
        # The plant tracks r_k with feed-forward (r_{k+1} - r_k) / dt: its error contracts by
        # (1 - k dt) per tick instead of settling one tick off the reference.
        state = plant.step(state, ref_old, (ref_new - ref_old) / dt, dt)
        ref_tilde, s0, x0 = new_tilde, s0_new, x0_new
        pos = plant.position(state)
        adj = sensing_adjacency(pos, ranges)
        record(k * dt, pos, x0 + ref_tilde, x0, s0, np.linalg.norm(pos - (x0 + ref_tilde), axis=1), adj, limited)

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
