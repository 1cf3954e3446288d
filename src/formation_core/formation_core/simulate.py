"""A ROS-free batch simulator of a whole scenario: the node graph's lock-step dynamics, in one process.

Each tick ``t_k = k dt``, ``dt = 1 / control_hz``, performs the arithmetic of one round of the
lock-step graph (README, "Lock-step and wall time"), in the graph's order:

1. every robot's pose of t_k -> sense (range_sensor_sim): :class:`formation_core.sensor_models.SensingStage`,
   the scenario's :class:`~formation_core.sensor_models.SensorModel` (by default the paper's ideal
   threshold ``|x_i - x_j| <= delta_i``) on the world as it was ``latency`` ago, with
   :class:`~formation_core.keyed_random.KeyedDraws` of ``sensing.seed`` the only randomness, each
   draw keyed by (the tick's stamp, observer id, target id) as the node keys it. Each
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

Scale: nothing in a tick is m x m or loops over robots or pairs in Python. The sensor
tests candidate pairs from :class:`formation_core.sensing.NeighbourSearch` (all pairs for small
teams, a cKDTree Verlet list for swarms; ``neighbour_search``); each robot's formation partners
are looked up among them once per rebuild of that list; the law runs on partner slots and edge
lists (:func:`formation_core.agent.agent_step_edges`, the computation the node's
:func:`~formation_core.agent.agent_step` runs); the class comes from the edges
(:class:`formation_core.sensing.EdgeClassifier`), recomputed only when the digraph changed. The
result stores the recorded ticks (``record_every``, ``record``) and the sensing digraph as edge
lists, one per change, so its memory is robots x recorded ticks + edges.
"""

from __future__ import annotations

import functools
import time as _time
from dataclasses import dataclass

import numpy as np

from .agent import MIN_HEADING_SPEED, agent_step_edges, aggregate_error, motion_heading, place_relative, \
    team_from_scenario, tracking_error
from .formation import formation_value
from .paths import advance_leader
from .plants import Unicycle
from .safety import BarrierStep, barrier_filter_edges, motion_step, nominal_motion, plant_resteer
from .scenario import PERFECT_MODEL, RobotModel, Scenario
from .sensing import EdgeClassifier, GraphClass, classify, min_pair_distance
from .keyed_random import tick_nanoseconds
from .sensor_models import SensingStage, SensorModel
from .validation import require_finite

__all__ = ['MIN_HEADING_SPEED', 'RECORDABLE', 'SimulationResult', 'classify_all', 'motion_heading', 'place_relative',
           'simulate']

#: The per-robot arrays :func:`simulate` can record (``record``); 'edges' is the sensing digraph.
RECORDABLE = ('positions', 'references', 'tracking_error', 'limited', 'headings', 'edges')

#: :attr:`SimulationResult.adjacency` is built only up to this many booleans (T x m x m).
ADJACENCY_MAX_CELLS = 1 << 28


@dataclass(frozen=True, eq=False)
class _PlantGroup:
    """Robots (``rows``, indices) that share one plant and so step together."""

    plant: object
    rows: np.ndarray

    @property
    def has_heading(self) -> bool:
        return isinstance(self.plant, Unicycle) or bool(getattr(self.plant, 'has_heading', False))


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
        time: ``(T,)`` [s]. ticks: ``(T,)`` int, the tick k of each record (t = k dt).
        positions, references: ``(T, m, n)`` [m; world frame].
        leader: ``(T, n)`` x0 [m; world frame]. s0: ``(T,)``.
        tracking_error: ``(T, m)`` rho_i [m].
        formation_value_reference: ``(T,)`` F(x~_d) [m^4]. formation_value_true: ``(T,)`` F(x~) [m^4].
        graph_class: ``(T,)`` int, :class:`GraphClass` values. limited: ``(T, m)`` bool, step cut by the curvature bound.
        pair_distance_min: ``(T,)`` the smallest distance between two robots' true positions [m], the
            collision metric (``inf`` for one robot).
        headings: ``(T, m)`` theta_i [rad; world frame]: a unicycle's heading, else the direction of motion.
        size: m. final_positions, final_references: ``(m, n)`` at the last tick [m; world frame]
            (always kept, whatever was recorded).
        graph_index: ``(T,)`` int: record k's sensing digraph is ``graphs[graph_index[k]]``.
        barrier_held, barrier_infeasible: ``(T, m)`` bool with ``safety`` (else None): the collision
            barrier changed robot i's command in the step that led to the record; it found no
            safe command and stopped the robot (:mod:`formation_core.safety`).
        graphs: the distinct consecutive digraphs (:class:`EdgeHistory`: one per change, each
            ``(E,)`` int64 sorted keys ``from * m + to``). :meth:`edges` reads them;
            :attr:`adjacency` makes them dense.
        The sensing digraph is what the sensor detected (with an imperfect sensor: after dropout,
        field of view and latency), the digraph the robots acted on. An array that was not recorded
        (``simulate(record=...)``) is None.
    """

    time: np.ndarray
    ticks: np.ndarray
    positions: np.ndarray | None
    references: np.ndarray | None
    leader: np.ndarray
    s0: np.ndarray
    tracking_error: np.ndarray | None
    formation_value_reference: np.ndarray
    formation_value_true: np.ndarray
    graph_class: np.ndarray
    limited: np.ndarray | None
    pair_distance_min: np.ndarray
    headings: np.ndarray | None
    size: int
    final_positions: np.ndarray
    final_references: np.ndarray
    graph_index: np.ndarray | None
    graphs: EdgeHistory | None
    barrier_held: np.ndarray | None = None
    barrier_infeasible: np.ndarray | None = None

    @property
    def tracking_error_bound(self) -> np.ndarray:
        """``(m,)`` max over the run of rho_i [m]: the bound rho of Corollary 2.1 each robot kept."""
        return self._recorded('tracking_error').max(axis=0)

    @property
    def final_class(self) -> GraphClass:
        return GraphClass(int(self.graph_class[-1]))

    @property
    def min_distance(self) -> float:
        """The closest approach of two robots over the recorded ticks [m] (``inf`` for one robot)."""
        return float(self.pair_distance_min.min())

    def _recorded(self, name: str) -> np.ndarray:
        value = getattr(self, name)
        if value is None:
            asked = 'edges' if name == 'graph_index' else name
            raise ValueError(f'{asked} was not recorded (simulate(record=...) must include {asked!r})')
        return value

    def edges(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(src (E,), dst (E,))`` int64: the sensing digraph of record ``k``, sorted by (src, dst)."""
        keys = self.graphs[int(self._recorded('graph_index')[k])]
        return keys // self.size, keys % self.size

    @property
    def edge_counts(self) -> np.ndarray:
        """``(T,)`` number of sensed edges at each record."""
        index = self._recorded('graph_index')
        return self.graphs.counts[index]

    @functools.cached_property
    def adjacency(self) -> np.ndarray:
        """``(T, m, m)`` bool sensing digraph of every record, built from the edge lists on first use.

        Raises ValueError when the edges were not recorded or T x m x m exceeds
        :data:`ADJACENCY_MAX_CELLS` (use :meth:`edges` for large teams).
        """
        index = self._recorded('graph_index')
        t_len, m = index.shape[0], self.size
        if t_len * m * m > ADJACENCY_MAX_CELLS:
            raise ValueError(f'adjacency of {t_len} records x {m} x {m} robots exceeds {ADJACENCY_MAX_CELLS} '
                             'booleans: read the edge lists with SimulationResult.edges(k)')
        dense = np.zeros((len(self.graphs), m * m), dtype=bool)
        for g, keys in enumerate(self.graphs):
            dense[g, keys] = True
        return dense.reshape(-1, m, m)[index]


class EdgeHistory:
    """The distinct consecutive sensing digraphs of a run, compactly: a full edge list now and then
    (every :attr:`SNAPSHOT_EVERY` changes, and whenever the candidate pairs were rebuilt) and the
    edges gained and lost in between, so memory grows with the changes, not with edges x ticks.

    ``history[g]`` is digraph g as ``(E,)`` int64 sorted keys ``from * m + to``; ``counts[g]`` its
    number of edges; ``len(history)`` the number of digraphs.
    """

    SNAPSHOT_EVERY = 64

    def __init__(self, m: int) -> None:
        self.size = m
        self._full: dict[int, np.ndarray] = {}
        self._added: list = []
        self._removed: list = []
        self._counts: list[int] = []
        self._since_full = 0
        self._last: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._counts)

    @property
    def snapshot_due(self) -> bool:
        return self._since_full + 1 >= self.SNAPSHOT_EVERY

    @property
    def counts(self) -> np.ndarray:
        return np.array(self._counts, dtype=np.int64)

    def append_full(self, keys: np.ndarray) -> None:
        self._full[len(self._counts)] = np.asarray(keys, dtype=np.int64)
        self._added.append(None)
        self._removed.append(None)
        self._counts.append(int(keys.size))
        self._since_full = 0

    def append_change(self, added: np.ndarray, removed: np.ndarray) -> None:
        """The next digraph: the previous one plus ``added`` minus ``removed`` keys (disjoint from it / in it)."""
        self._added.append(np.asarray(added, dtype=np.int64))
        self._removed.append(np.asarray(removed, dtype=np.int64))
        self._counts.append(self._counts[-1] + int(added.size) - int(removed.size))
        self._since_full += 1

    def __getitem__(self, g: int) -> np.ndarray:
        g = int(g)
        if not 0 <= g < len(self._counts):
            raise IndexError(f'digraph {g} of {len(self._counts)}')
        base = max(k for k in self._full if k <= g)
        keys = self._full[base]
        if self._last is not None and base <= self._last[0] <= g:     # go on from the last one read
            base, keys = self._last
        for h in range(base + 1, g + 1):
            keys = np.union1d(np.setdiff1d(keys, self._removed[h], assume_unique=True), self._added[h])
        self._last = (g, keys)
        return keys

    def __iter__(self):
        keys = None
        for g in range(len(self._counts)):
            if g in self._full:
                keys = self._full[g]
            else:
                keys = np.union1d(np.setdiff1d(keys, self._removed[g], assume_unique=True), self._added[g])
            yield keys


def _check_record(record) -> frozenset:
    if record is None:
        return frozenset(RECORDABLE)
    if isinstance(record, str):
        record = (record,)
    chosen = frozenset(record)
    unknown = sorted(chosen - set(RECORDABLE))
    if unknown:
        raise ValueError(f'record must name arrays among {", ".join(RECORDABLE)}, got {unknown}')
    return chosen


def _formation_values(world: np.ndarray, leader: np.ndarray, form) -> np.ndarray:
    """``(T,)`` F of ``world - leader`` ``(T, m, n)``, a cache-sized block of ticks at a time."""
    t_len = world.shape[0]
    chunk = max(1, (1 << 15) // max(1, (len(form.pairs) + world.shape[1]) * world.shape[2]))
    out = np.empty(t_len)
    for lo in range(0, t_len, chunk):
        hi = min(t_len, lo + chunk)
        out[lo:hi] = formation_value(world[lo:hi] - leader[lo:hi, None, :], form)
    return out


def _refuse_non_finite(t: float, positions: np.ndarray, references: np.ndarray, s0: float) -> None:
    """Raise :class:`~formation_core.validation.NonFiniteState` naming what went non-finite at ``t``."""
    require_finite(f'robot positions at t = {t:.3f} s [m; world]', positions)
    require_finite(f'references at t = {t:.3f} s [m; world]', references)
    require_finite(f'leader path parameter s0 at t = {t:.3f} s', s0)
    rho = np.linalg.norm(positions - references, axis=1)
    require_finite(f'tracking errors at t = {t:.3f} s [m]', rho)
    require_finite(f'rho_a (eq. 8) at t = {t:.3f} s [m]', float(np.sum(rho)) + s0 - s0)


def simulate(
    scenario: Scenario,
    *,
    duration: float | None = None,
    perfect_tracking: bool = False,
    full_sensing: bool = False,
    initial_positions: np.ndarray | None = None,
    ideal_sensor: bool = False,
    seed: int | None = None,
    record_every: int = 1,
    record=None,
    neighbour_search: str = 'auto',
    profile: dict | None = None,
    world_plant=None,
) -> SimulationResult:
    """Run ``scenario`` for ``duration`` [s] (default: the scenario's) and return the recorded ticks.

    Args:
        perfect_tracking: if true, robots sit on their references (Theorem 2.1's assumption) whatever
            the scenario's robot models; if false, each robot's model is used.
        full_sensing: every robot senses every other (infinite ranges), the global setting of Sec. 2.
            A social-potential robot's energy is still cut off at its scenario range delta_i.
        initial_positions: ``(m, n)`` override of x_i(0) [m; world frame].
        ideal_sensor: ignore the scenario's ``sensing`` section and use the paper's ideal threshold
            (no noise, dropout, field of view or latency): the reference outcome to compare with.
        seed: override of the scenario's ``sensing.seed``.
        record_every: record every this many ticks (int >= 1); tick 0 and the last tick always.
        record: the per-robot arrays to keep, a subset of :data:`RECORDABLE` (default all); the
            others are None in the result. The scalar series (time, leader, s0, F, class, closest
            approach) are always kept.
        neighbour_search: ``'auto'``, ``'dense'`` or ``'spatial'``
            (:class:`formation_core.sensing.NeighbourSearch`); all give the same run.
        profile: a dict that receives the wall time [s] spent in 'setup', 'sensing', 'descent'
            (leader, law, plants, headings), 'classification' and 'recording' (added to any
            values it holds).
        world_plant: the plant of every robot at once, for a scenario with a ``world`` (the robots'
            bodies in one physics world: ``physics_world.plant.WorldPlant``, made for this
            scenario); it is stepped as the robots' own plants are, after each tick's step.
    """
    clock = _time.perf_counter
    t_start = clock()
    duration = scenario.duration if duration is None else float(duration)
    dt = 1.0 / scenario.rates.control_hz
    steps = int(round(duration / dt))
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or record_every < 1:
        raise ValueError(f'record_every must be an integer >= 1, got {record_every!r}')
    keep = _check_record(record)
    form = scenario.formation
    m, n = scenario.size, scenario.dimension
    if scenario.world is not None and world_plant is None and not perfect_tracking:
        raise ValueError(f'scenario {scenario.name!r} has a world ({scenario.world.engine}): its robots are bodies '
                         'in it, so simulate needs its world_plant (physics_world.plant.WorldPlant), or '
                         'perfect_tracking')
    if world_plant is not None and not perfect_tracking:
        groups = [_PlantGroup(world_plant, np.arange(m, dtype=np.int64))]
    else:
        groups = _plant_groups((PERFECT_MODEL,) * m if perfect_tracking else scenario.robot_models)
    team = team_from_scenario(scenario, perfect_tracking)
    model = SensorModel() if ideal_sensor else scenario.sensing.model
    stage = SensingStage(model, np.full(m, np.inf) if full_sensing else scenario.sensing_ranges,
                         scenario.sensing.seed if seed is None else int(seed), neighbour_search, scenario.ids)
    lead = scenario.leader
    classifier = EdgeClassifier(form)
    record_ticks = np.unique(np.append(np.arange(0, steps + 1, int(record_every)), steps))
    t_len = record_ticks.size
    is_recorded = np.zeros(steps + 1, dtype=bool)
    is_recorded[record_ticks] = True

    # Partner slots in robot indices; each active formation pair's two slots (i -> j, j -> i).
    ids = scenario.ids
    by_id = np.argsort(ids)
    slot_partner = by_id[np.searchsorted(ids[by_id], team.slot_ids)]
    slot_key = team.slot_rows * m + slot_partner
    slot_order = np.argsort(slot_key, kind='stable')
    pairs = classifier.pairs
    pair_forward = slot_order[np.searchsorted(slot_key[slot_order], pairs[:, 0] * m + pairs[:, 1])]
    pair_backward = slot_order[np.searchsorted(slot_key[slot_order], pairs[:, 1] * m + pairs[:, 0])]
    social = np.asarray(team.social, dtype=bool)
    any_social, all_social = bool(social.any()), bool(social.all())

    single = len(groups) == 1
    need_headings = 'headings' in keep or model.fov < 2.0 * np.pi
    x_start = scenario.initial_positions if initial_positions is None else np.asarray(initial_positions, float)
    heading = scenario.initial_headings
    states = [g.plant.initial_state(x_start[g.rows], heading[g.rows]) if g.has_heading
              else g.plant.initial_state(x_start[g.rows]) for g in groups]

    def positions_and_headings(previous_pos, previous_heading):
        if single:
            pos_ = np.array(groups[0].plant.position(states[0]), dtype=float)
        else:
            pos_ = np.empty((m, n))
            for g, st in zip(groups, states):
                pos_[g.rows] = g.plant.position(st)
        head_ = previous_heading
        if need_headings:
            if previous_pos is not None:
                head_ = motion_heading(previous_pos, pos_, head_, dt)
            for g, st in zip(groups, states):
                if g.has_heading:
                    head_ = np.array(head_, dtype=float)
                    head_[g.rows] = g.plant.heading(st)
        return pos_, head_

    slot_lookup = {'version': None}

    def sense(k, pos_, head_, x0_):
        """Tick k's sensing, per partner slot and (social robots) per edge, in the leader frame."""
        es, _, x0_d = stage.sense_edges(k * dt, pos_, head_, x0_, tick_nanoseconds(k, scenario.rates.control_hz))
        cand = es.candidates
        if slot_lookup['version'] != cand.version:       # the candidates changed: find the slots again
            where = np.searchsorted(cand.key, slot_key)
            where = np.minimum(where, max(cand.key.size - 1, 0))
            listed = cand.key[where] == slot_key if cand.key.size else np.zeros(slot_key.size, dtype=bool)
            slot_lookup.update(version=cand.version, where=where, listed=listed)
        where, listed = slot_lookup['where'], slot_lookup['listed']
        sensed_ = es.detected[where] & listed if es.detected.size else np.zeros(slot_key.size, dtype=bool)
        if es.noisy is None:
            partner_tilde = es.positions.take(slot_partner, axis=0) - x0_d
        elif es.noisy.shape[0]:
            edge_of = np.cumsum(es.detected) - 1
            partner_tilde = es.noisy.take(np.maximum(edge_of[where], 0), axis=0) - x0_d
        else:
            partner_tilde = np.zeros((slot_key.size, n))
        rows_q, tilde_q = np.zeros(0, dtype=np.intp), np.zeros((0, n))
        if any_social:
            rows_q, measured = es.src, es.measured
            if not all_social:
                mine = social[rows_q]
                rows_q, measured = rows_q[mine], measured[mine]
            tilde_q = measured - x0_d
        return es, sensed_, partner_tilde, rows_q, tilde_q

    spent = dict.fromkeys(('setup', 'sensing', 'descent', 'classification', 'recording'), 0.0)
    s0 = float(lead.s0_initial)
    x0 = lead.path.position(s0)
    pos, heading = positions_and_headings(None, heading)
    ref_tilde = pos - x0          # references start on the robots

    rec = {'time': np.empty(t_len), 'leader': np.empty((t_len, n)), 's0': np.empty(t_len),
           'graph_class': np.empty(t_len, dtype=np.int64), 'pair_distance_min': np.empty(t_len)}
    shapes = {'positions': (t_len, m, n), 'references': (t_len, m, n), 'tracking_error': (t_len, m),
              'limited': (t_len, m), 'headings': (t_len, m)}
    for name, shape in shapes.items():
        if name in keep:
            rec[name] = np.empty(shape, dtype=bool if name == 'limited' else float)
    rec['formation_value_reference'], rec['formation_value_true'] = np.empty(t_len), np.empty(t_len)
    barrier = scenario.safety
    if barrier is not None:
        rec['barrier_held'], rec['barrier_infeasible'] = np.zeros((t_len, m), bool), np.zeros((t_len, m), bool)
    bulk_values = 'positions' in keep and 'references' in keep    # F from the records at the end, else per tick
    graphs = {'index': np.empty(t_len, dtype=np.int64), 'history': EdgeHistory(m)}
    last = {'graph': None, 'class': None}                           # the previous record's digraph and class
    edges_kept = 'edges' in keep

    def same_graph(last, es):
        if last is None:
            return False
        version, detected, _ = last
        if version == es.candidates.version:
            return np.array_equal(detected, es.detected)
        return np.array_equal(last_keys(last), es.keys)

    def last_keys(last):
        _, detected, candidate_keys = last
        return candidate_keys[detected]

    def record_tick(slot, k, pos_, ref_world, x0_, s0_, rho_, limited_, heading_, sensed_):
        t0 = clock()
        es, sensed_slots = sensed_[0], sensed_[1]
        previous = last['graph']
        changed = not same_graph(previous, es)
        if changed:                                   # classify (and store) a digraph only when it changed
            last['class'] = int(classifier.classify_sensed(sensed_slots[pair_forward], sensed_slots[pair_backward],
                                                           lambda: (es.src, es.dst)))
            last['graph'] = (es.candidates.version, es.detected, es.candidates.key)
        t1 = clock()
        rec['time'][slot], rec['leader'][slot], rec['s0'][slot], rec['graph_class'][slot] = \
            k * dt, x0_, s0_, last['class']
        if model.latency == 0:                        # the sensed world is this tick's: reuse its distances
            rec['pair_distance_min'][slot] = min_pair_distance(pos_, es.candidates, es.distance)
        else:
            rec['pair_distance_min'][slot] = min_pair_distance(pos_)
        for name, value in (('positions', pos_), ('references', ref_world), ('tracking_error', rho_),
                            ('limited', limited_), ('headings', heading_)):
            if name in rec:
                rec[name][slot] = value
        if not bulk_values:
            rec['formation_value_reference'][slot] = formation_value(ref_world - x0_, form)
            rec['formation_value_true'][slot] = formation_value(pos_ - x0_, form)
        if edges_kept:
            history = graphs['history']
            if changed:
                if previous is not None and previous[0] == es.candidates.version and not history.snapshot_due:
                    flipped = np.flatnonzero(previous[1] ^ es.detected)
                    now = es.detected[flipped]
                    history.append_change(es.candidates.key[flipped[now]], es.candidates.key[flipped[~now]])
                else:
                    history.append_full(es.keys)
            graphs['index'][slot] = len(history) - 1
        spent['classification'] += t1 - t0
        spent['recording'] += clock() - t1

    t0 = clock()
    spent['setup'] += t0 - t_start
    sensed = sense(0, pos, heading, x0)
    t1 = clock()
    spent['sensing'] += t1 - t0
    record_tick(0, 0, pos, x0 + ref_tilde, x0, s0, np.zeros(m), np.zeros(m, dtype=bool), heading, sensed)
    slot = 1
    rho = tracking_error(pos, x0, ref_tilde)
    if not np.isfinite(s0 + rho.sum()):
        _refuse_non_finite(0.0, pos, x0 + ref_tilde, s0)
    for k in range(1, steps + 1):
        t0 = clock()
        # The graph's order: statuses of t_{k-1} -> the leader's s0(t_k) -> every robot's step.
        s0_new = advance_leader(lead.path, s0, aggregate_error(rho), lead.c0, lead.alpha0, dt)
        x0_new = lead.path.position(s0_new)
        step = agent_step_edges(team, ref_tilde, pos, sensed[1], sensed[2], sensed[3], sensed[4], x0, x0_new, dt,
                                rho=rho)
        if barrier is not None:
            held = _barrier_step(barrier, groups, states, pos, step, sensed[0], dt)
        elif single:
            states[0] = groups[0].plant.step(states[0], step.reference_world, step.reference_velocity, dt)
        else:
            states = [g.plant.step(st, step.reference_world[g.rows], step.reference_velocity[g.rows], dt)
                      for g, st in zip(groups, states)]
        ref_tilde, s0, x0 = step.references, s0_new, x0_new
        pos, heading = positions_and_headings(pos, heading)
        rho = tracking_error(pos, x0, ref_tilde)
        if not np.isfinite(s0 + rho.sum()):       # a NaN or inf anywhere in the state: refuse it, named
            _refuse_non_finite(k * dt, pos, x0 + ref_tilde, s0)
        t1 = clock()
        sensed = sense(k, pos, heading, x0)
        t2 = clock()
        spent['descent'] += t1 - t0
        spent['sensing'] += t2 - t1
        if is_recorded[k]:
            record_tick(slot, k, pos, x0 + ref_tilde, x0, s0, rho, step.limited, heading, sensed)
            if barrier is not None:
                rec['barrier_held'][slot], rec['barrier_infeasible'][slot] = held.changed, held.infeasible
            slot += 1

    t0 = clock()
    if bulk_values:
        for name, world in (('formation_value_reference', rec['references']), ('formation_value_true', rec['positions'])):
            rec[name] = _formation_values(world, rec['leader'], form)
    graph_fields = dict(graph_index=None, graphs=None)
    if edges_kept:
        graph_fields = dict(graph_index=graphs['index'], graphs=graphs['history'])
    result = SimulationResult(
        time=rec['time'], ticks=record_ticks, positions=rec.get('positions'), references=rec.get('references'),
        leader=rec['leader'], s0=rec['s0'], tracking_error=rec.get('tracking_error'),
        formation_value_reference=rec['formation_value_reference'], formation_value_true=rec['formation_value_true'],
        graph_class=rec['graph_class'], limited=rec.get('limited'), pair_distance_min=rec['pair_distance_min'],
        headings=rec.get('headings'), size=m, final_positions=pos.copy(), final_references=x0 + ref_tilde,
        barrier_held=rec.get('barrier_held'), barrier_infeasible=rec.get('barrier_infeasible'), **graph_fields)
    spent['recording'] += clock() - t0
    if profile is not None:
        for key, value in spent.items():
            profile[key] = profile.get(key, 0.0) + value
    return result


def _barrier_step(barrier, groups: list[_PlantGroup], states: list, pos: np.ndarray, step, edges,
                  dt: float) -> BarrierStep:
    """Every plant's step through the collision barrier (``states`` updated in place): each robot's
    nominal motion filtered on the positions it sensed this tick (``edges``, the sensing's
    :class:`~formation_core.sensor_models.EdgeSensing`), one plant group at a time. Returns what the
    filter did (:class:`BarrierStep` fields over all robots)."""
    m = pos.shape[0]
    changed, infeasible, closest = np.zeros(m, bool), np.zeros(m, bool), np.full(m, np.inf)
    for j, (g, st) in enumerate(zip(groups, states)):
        reference, velocity = step.reference_world[g.rows], step.reference_velocity[g.rows]
        src, measured = edges.src, edges.measured
        if len(groups) > 1:                     # this group's observers, renumbered within it
            mine = np.isin(src, g.rows)
            src, measured = np.searchsorted(g.rows, src[mine]), measured[mine]
        if hasattr(g.plant, 'filtered_step'):  # a world plant: each robot's command filtered, then the world steps
            states[j], out = g.plant.filtered_step(st, reference, velocity, dt, barrier, src, measured)
        else:
            out = barrier_filter_edges(barrier, pos[g.rows], nominal_motion(g.plant, st, reference, velocity, dt),
                                       src, measured, plant_resteer(g.plant, st, dt))
            states[j] = motion_step(g.plant, st, out, dt)
        changed[g.rows], infeasible[g.rows], closest[g.rows] = out.changed, out.infeasible, out.closest
    return BarrierStep(np.empty((m, 0)), changed, infeasible, np.zeros(m, bool), closest)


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
