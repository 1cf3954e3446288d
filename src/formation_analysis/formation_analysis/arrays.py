"""Stage 1 of the analysis: a recorded bag -> numpy arrays (:class:`RunArrays`).

Messages are decoded with :func:`formation_bag.read_bag` (types from the bag's own embedded
definitions, so no workspace is needed), every file of the bag in order (a bag continued by a
restarted recorder has several; :attr:`Completeness.file_gaps_s` says how long each pause was). Nothing is computed here beyond unit-free
rearranging and resampling; the maths is in :mod:`.metrics`.

Time. ``t = 0`` is the leader's start: the header stamp of the first ``/formation/leader``
message with ``running = true`` (before it the robots wait on their initial positions) or, if
that one has already moved s0 (a lock-step run: it is the leader's state of tick 1, after the
robots' first step), of the last message before it (tick 0); or the
first robot status that is tracking if that comes earlier (the leader's first running states
were lost from the recording: a robot only moves once it has one). Every
message is placed at its **header stamp** (the instant it describes: a robot's control tick,
the sensor's pose snapshot, the monitor's evaluation), all on the graph's one clock.

Two kinds of series:

* **Robot and leader states on a common uniform grid** ``time = 0, dt, 2 dt, ...`` up to the last
  robot status or the leader's last running state, whichever is first (once the leader stops,
  the robots hold still and are being shut down), ``dt = 1 / rates.control_hz`` unless given. The value at ``t_k``
  is the latest message stamped at or before ``t_k`` (zero-order hold, what a node subscribing
  to every topic would hold then); before a robot's first status it is NaN, except that a first
  status in ``STATE_READY`` (robot on its initial position, waiting for the leader) is also held
  backwards, so the grid's first sample is the start state. Statuses in ``STATE_WAITING`` carry
  no reference and are skipped, as the monitor skips them. Positions, references and rho_i come
  from ``/robot_<id>/status`` (one tick's position, reference and tracking error together; the
  position equals that tick's ``pose``).
* **Event series as recorded**, each on its own timeline: the sensing digraph per
  ``/formation/sensing_graph`` message, and the monitor's class and F per ``/formation/status``
  message. Each begins with its last message before ``t = 0`` (slightly negative time), if any.

Frames: ``positions``, ``references``, ``leader_position`` are world-frame [m];
``references_tilde`` and ``positions_tilde`` are in the leader's moving frame ``x~ = x - x0``
[m], with each robot's own x0 of that tick (``reference - reference_relative``), as the monitor
computes them. 2-D scenarios keep the first two components (the nodes publish z = 0).

A truncated bag (a recorder killed with SIGKILL leaves an MCAP without summary and footer) is
read as far as it is whole (formation_bag walks it record by record); :class:`Completeness` says
what was read against what ``metadata.yaml`` claims.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formation_bag import (bag_complete, file_gaps, file_spans, is_whole_mcap, looks_like_bag, metadata_topics,
                           read_bag, read_metadata, storage_files, topic_counts)
from formation_core.scenario import Scenario, load_scenario
from formation_core.sensing import weak_components
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.codes import STATE_HOLDING, STATE_READY, STATE_TRACKING, STATE_WAITING

STATE_NONE = 255             # on the grid: no status held (before the robot's first status)


class AnalysisError(ValueError):
    """A run that cannot be analysed; the message names the path and the reason."""


@dataclass(frozen=True)
class Completeness:
    """What of the bag was readable.

    Attributes:
        closed_properly: :func:`formation_bag.bag_complete`: metadata.yaml present and every MCAP
            file ends with its footer and summary (the recorder was stopped cleanly).
        metadata_present: the bag directory has a ``metadata.yaml``.
        footer_present: every MCAP file ends with its summary/footer.
        messages_read: messages readable per topic (:func:`formation_bag.topic_counts`).
        messages_in_metadata: per topic as ``metadata.yaml`` states (None: no readable metadata).
            A killed recorder's metadata is from its last flush.
        missing: per topic, ``messages_in_metadata - messages_read`` where positive.
        recorded_span_s: first to last decoded message of the analysed topics, by receive time [s].
        max_status_gap_s: per robot id, the longest time between two consecutive recorded
            statuses from the start on [s] (longer than the stale timeout: the graph's traffic
            stalled, or the recorder lost messages).
        run_duration_s: the run's duration from the run folder's ``summary.json`` (None: unknown);
            robot statuses ending well before it are noted.
        leader_started: a running ``/formation/leader`` message was found (else t = 0 is the first
            robot status and the run never started moving).
        notes: human-readable remarks (what was lost, fall-backs taken).
        bag_files: the bag's storage files on disk, in order (more than one: a split bag, or a
            recorder restarted during the run).
        file_gaps_s: between consecutive files, the time from the last message of one to the
            first of the next [s] (:func:`formation_bag.file_gaps`): what a restarted recorder missed.
    """

    closed_properly: bool
    metadata_present: bool
    footer_present: bool
    messages_read: dict[str, int]
    messages_in_metadata: dict[str, int] | None
    missing: dict[str, int]
    recorded_span_s: float
    leader_started: bool
    notes: tuple[str, ...] = ()
    max_status_gap_s: dict[str, float] = field(default_factory=dict)
    run_duration_s: float | None = None
    bag_files: tuple[str, ...] = ()
    file_gaps_s: tuple[float, ...] = ()

    @classmethod
    def in_memory(cls) -> Completeness:
        """For arrays built in memory (tests, the batch simulator): nothing read, nothing lost."""
        return cls(closed_properly=True, metadata_present=False, footer_present=True, messages_read={},
                   messages_in_metadata=None, missing={}, recorded_span_s=0.0, leader_started=True,
                   notes=('built in memory, not read from a bag',))

    @property
    def complete(self) -> bool:
        """Closed properly and nothing the metadata lists is missing."""
        return self.closed_properly and not self.missing

    def to_dict(self) -> dict[str, Any]:
        return {
            'complete': self.complete, 'closed_properly': self.closed_properly,
            'metadata_present': self.metadata_present, 'footer_present': self.footer_present,
            'messages_read': dict(sorted(self.messages_read.items())),
            'messages_in_metadata': None if self.messages_in_metadata is None
            else dict(sorted(self.messages_in_metadata.items())),
            'missing': dict(sorted(self.missing.items())), 'recorded_span_s': self.recorded_span_s,
            'leader_started': self.leader_started, 'max_status_gap_s': dict(self.max_status_gap_s),
            'run_duration_s': self.run_duration_s,
            'bag_files': list(self.bag_files), 'file_gaps_s': list(self.file_gaps_s),
            'notes': list(self.notes),
        }


@dataclass(frozen=True, eq=False)
class RunArrays:
    """One recorded run as arrays (see the module docstring for timelines and frames).

    m robots in the scenario's order (``ids``), n = scenario dimension; T grid samples, G sensing
    graph messages, S formation status messages.

    Attributes:
        scenario: the validated scenario of the run.
        bag_path: the bag that was read.
        start_stamp_ns: header stamp of t = 0 [ns; graph clock].
        dt: grid step [s].
        time: ``(T,)`` grid [s from start].
        positions: ``(T, m, n)`` x_i [m; world]. references: ``(T, m, n)`` x_id [m; world].
        positions_tilde: ``(T, m, n)`` x~_i = x_i - x0 [m; leader frame].
        references_tilde: ``(T, m, n)`` x~_id [m; leader frame] (RobotStatus.reference_relative).
        tracking_error: ``(T, m)`` rho_i = |x_i - x_id| as recorded [m].
        robot_state: ``(T, m)`` RobotStatus.state held (255: none yet).
        safety_active: ``(T, m)`` bool, the collision barrier changed robot i's command in the step
            that led to the status held (RobotStatus.safety_active; False without a barrier).
        safety_infeasible: ``(T, m)`` int, the ticks the barrier had found no safe command for robot
            i by then (RobotStatus.safety_infeasible_ticks; None given: 0, as without a barrier).
        leader_position: ``(T, n)`` x0 [m; world]. s0: ``(T,)`` leader path parameter.
        rho_a: ``(T,)`` rho_a of eq. (8) as the leader summed it [m]. leader_running: ``(T,)`` bool.
        graph_time: ``(G,)`` [s]. adjacency: ``(G, m, m)`` bool, ``A[i, j]``: i senses j.
        graph_complete: ``(G,)`` bool, the sensor had had a pose of every robot by then (before
            that, a missing robot is start-up, not isolation; after, it is unsensed, as the
            monitor treats it).
        status_time: ``(S,)`` [s]. graph_class: ``(S,)`` int, GraphClass value or 255 (unknown).
        formation_value_reference_recorded, formation_value_true_recorded: ``(S,)`` the monitor's
            F(x~_d), F(x~) [m^4] (NaN while unknown).
        weak_component_count_recorded: ``(S,)`` int.
        status_references_tilde, status_positions_tilde: ``(S, m, n)`` the robots' x~_id and x~_i
            held at each status's evaluation instant [m; leader frame], for recomputing the
            monitor's F exactly.
        completeness: what of the bag was read.
    """

    scenario: Scenario
    bag_path: pathlib.Path
    start_stamp_ns: int
    dt: float
    time: np.ndarray
    positions: np.ndarray
    references: np.ndarray
    positions_tilde: np.ndarray
    references_tilde: np.ndarray
    tracking_error: np.ndarray
    robot_state: np.ndarray
    safety_active: np.ndarray
    leader_position: np.ndarray
    s0: np.ndarray
    rho_a: np.ndarray
    leader_running: np.ndarray
    graph_time: np.ndarray
    adjacency: np.ndarray
    graph_complete: np.ndarray
    status_time: np.ndarray
    graph_class: np.ndarray
    formation_value_reference_recorded: np.ndarray
    formation_value_true_recorded: np.ndarray
    weak_component_count_recorded: np.ndarray
    status_references_tilde: np.ndarray
    status_positions_tilde: np.ndarray
    safety_infeasible: np.ndarray | None = None
    completeness: Completeness = field(default_factory=lambda: Completeness.in_memory())

    def __post_init__(self) -> None:
        m, n = self.scenario.size, self.scenario.dimension
        t_len, g_len, s_len = len(self.time), len(self.graph_time), len(self.status_time)
        shapes = {
            'positions': (t_len, m, n), 'references': (t_len, m, n), 'positions_tilde': (t_len, m, n),
            'references_tilde': (t_len, m, n), 'tracking_error': (t_len, m), 'robot_state': (t_len, m),
            'safety_active': (t_len, m), 'safety_infeasible': (t_len, m),
            'leader_position': (t_len, n), 's0': (t_len,), 'rho_a': (t_len,), 'leader_running': (t_len,),
            'adjacency': (g_len, m, m), 'graph_complete': (g_len,), 'graph_class': (s_len,),
            'formation_value_reference_recorded': (s_len,), 'formation_value_true_recorded': (s_len,),
            'weak_component_count_recorded': (s_len,), 'status_references_tilde': (s_len, m, n),
            'status_positions_tilde': (s_len, m, n),
        }
        if self.safety_infeasible is None:
            object.__setattr__(self, 'safety_infeasible', np.zeros((t_len, m), dtype=np.int64))
        for name, shape in shapes.items():
            value = np.array(getattr(self, name))      # a copy: callers' arrays stay writeable
            if value.shape != shape:
                raise ValueError(f'RunArrays.{name} must have shape {shape}, got {value.shape}')
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        for name in ('time', 'graph_time', 'status_time'):
            value = np.array(getattr(self, name), dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def ids(self) -> np.ndarray:
        """``(m,)`` robot ids in index order."""
        return self.scenario.ids

    @property
    def size(self) -> int:
        return self.scenario.size

    @property
    def dimension(self) -> int:
        return self.scenario.dimension


# --- resampling helpers (pure) ---------------------------------------------------------------

#: A sample is at a query time within this [s]. Stamps are whole nanoseconds, and the grid's
#: t_k = k * dt in floats may fall an ulp below the stamp of tick k, (k * dt_ns) * 1e-9.
STAMP_RESOLUTION_S = 0.5e-9


def hold_indices(sample_times: np.ndarray, query_times: np.ndarray) -> np.ndarray:
    """Index of the latest sample at or before each query time (-1: none), to within
    :data:`STAMP_RESOLUTION_S`. ``sample_times`` sorted [s]."""
    return np.searchsorted(np.asarray(sample_times, dtype=float),
                           np.asarray(query_times, dtype=float) + STAMP_RESOLUTION_S, side='right') - 1


def hold(sample_times: np.ndarray, values: np.ndarray, query_times: np.ndarray,
         fill: float = np.nan) -> np.ndarray:
    """Zero-order hold of ``values`` ``(K, ...)`` at ``query_times`` ``(Q,)`` -> ``(Q, ...)``; ``fill`` before the first sample."""
    values = np.asarray(values)
    idx = hold_indices(sample_times, query_times)
    out = np.empty((len(idx),) + values.shape[1:], dtype=np.result_type(values.dtype, np.asarray(fill).dtype))
    ok = idx >= 0
    if len(values):
        out[ok] = values[idx[ok]]
    out[~ok] = fill
    return out


def from_simulation(scenario: Scenario, result) -> RunArrays:
    """The batch simulator's output (:class:`formation_core.simulate.SimulationResult`) as RunArrays.

    Every series is on the simulator's tick grid; its F and class stand in for the monitor's
    recorded ones, so the same metrics and figures apply to a batch run and to a graph run.
    """
    t = np.asarray(result.time, dtype=float)
    x0 = np.asarray(result.leader, dtype=float)
    pos, ref = np.asarray(result.positions, dtype=float), np.asarray(result.references, dtype=float)
    rho = np.asarray(result.tracking_error, dtype=float)
    t_len, m = len(t), scenario.size
    state = np.zeros((t_len, m), dtype=np.int64)          # STATE_TRACKING throughout
    held = result.barrier_held if getattr(result, 'barrier_held', None) is not None else np.zeros((t_len, m), bool)
    infeasible = (np.cumsum(result.barrier_infeasible, axis=0) if getattr(result, 'barrier_infeasible', None) is not None
                  else np.zeros((t_len, m), dtype=np.int64))
    return RunArrays(
        scenario=scenario, bag_path=pathlib.Path('<batch simulator>'), start_stamp_ns=0,
        dt=float(t[1] - t[0]) if t_len > 1 else 1.0 / scenario.rates.control_hz, time=t,
        positions=pos, references=ref, positions_tilde=pos - x0[:, None, :], references_tilde=ref - x0[:, None, :],
        tracking_error=rho, robot_state=state, safety_active=held, safety_infeasible=infeasible, leader_position=x0,
        s0=np.asarray(result.s0, dtype=float),
        rho_a=rho.sum(axis=1), leader_running=np.ones(t_len, dtype=bool), graph_time=t,
        adjacency=np.asarray(result.adjacency, dtype=bool), graph_complete=np.ones(t_len, dtype=bool),
        status_time=t, graph_class=np.asarray(result.graph_class, dtype=np.int64),
        formation_value_reference_recorded=np.asarray(result.formation_value_reference, dtype=float),
        formation_value_true_recorded=np.asarray(result.formation_value_true, dtype=float),
        weak_component_count_recorded=np.array([_weak_count(a) for a in result.adjacency], dtype=np.int64),
        status_references_tilde=ref - x0[:, None, :], status_positions_tilde=pos - x0[:, None, :],
        completeness=Completeness.in_memory())


def _weak_count(adjacency: np.ndarray) -> int:
    return weak_components(adjacency)[0]


# --- reading ---------------------------------------------------------------------------------

def resolve_run(path: str | pathlib.Path, scenario: str | pathlib.Path | Scenario | None = None
                ) -> tuple[pathlib.Path, Scenario]:
    """``(bag path, scenario)`` of a run folder (``bag/`` + ``scenario.yaml``) or of a bag.

    A bag directory or ``.mcap`` file needs ``scenario`` unless a ``scenario.yaml`` lies beside
    it (the run folder holding it). Raises :class:`AnalysisError` naming what is missing.
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise AnalysisError(f'{str(path)!r} does not exist')
    if path.is_dir() and (path / 'bag').is_dir():
        bag, candidates = path / 'bag', [path / 'scenario.yaml']
    elif looks_like_bag(path):
        bag = path
        base = path.parent if path.is_dir() else path.parent.parent
        candidates = [path / 'scenario.yaml', base / 'scenario.yaml'] if path.is_dir() else [base / 'scenario.yaml']
    else:
        raise AnalysisError(f'{str(path)!r} is neither a run folder (with bag/) nor a rosbag2 bag')
    if isinstance(scenario, Scenario):
        return bag, scenario
    if scenario is not None:
        return bag, load_scenario(scenario)
    for cand in candidates:
        if cand.is_file():
            return bag, load_scenario(cand)
    raise AnalysisError(f'no scenario for bag {str(bag)!r}: none of {[str(c) for c in candidates]} exists; '
                        'pass the scenario file (--scenario FILE)')


def _metadata_counts(bag: pathlib.Path) -> dict[str, int] | None:
    """Messages per topic as metadata.yaml states them; None without a readable metadata.yaml."""
    info, _ = read_metadata(bag) if bag.is_dir() else (None, None)
    return None if info is None else {name: t.count for name, t in metadata_topics(info).items()}


def _run_duration(bag: pathlib.Path) -> float | None:
    """``duration_s`` of the runner's ``summary.json`` beside the bag, if there is one."""
    summary = (bag if bag.is_dir() else bag.parent).parent / 'summary.json'
    try:
        value = json.loads(summary.read_text()).get('duration_s')
        return float(value) if value is not None else None
    except (OSError, ValueError, TypeError, AttributeError):
        return None


def _collect(bag: pathlib.Path, scenario: Scenario) -> tuple[dict[str, list], list[int], dict[str, int]]:
    """Decode the topics the analysis uses, by the rules the nodes check. A message its type cannot
    decode, or that breaks a rule (not in the world frame, another robot's id, a non-finite value,
    a sensing graph with a bad range, a stamp ahead of its receive time or older than the last
    one taken on its topic: :class:`formation_ros.conversions.StampGuard`, with the recorder's
    receive time as the clock; a faulty or hostile publisher's, recorded as received), is skipped
    and counted per topic (its bytes stay in the bag)."""
    ids = [int(i) for i in scenario.ids]
    status_topics = {names.robot_topic(i, names.STATUS): k for k, i in enumerate(ids)}
    rows: dict[str, list] = {'leader': [], 'graph': [], 'status': [], **{f'robot{k}': [] for k in range(len(ids))}}
    log_times: list[int] = []
    wanted = [*status_topics, names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS]
    skipped: dict[str, int] = {}

    def skip(topic: str, _error) -> None:
        skipped[topic] = skipped.get(topic, 0) + 1

    guards = {topic: conv.StampGuard() for topic in wanted}
    for topic, _, log_ns, msg in read_bag(bag, topics=wanted, undecodable=skip):
        log_times.append(log_ns)
        try:
            taken = _row(topic, msg, ids, status_topics)
            if taken is not None:
                guards[topic].admit(msg.header.stamp, log_ns * 1e-9)
                rows[taken[0]].append(taken[1])
        except conv.BadMessage as exc:
            skip(topic, exc)
    return rows, log_times, skipped


def _row(topic: str, msg, ids: list[int], status_topics: dict[str, int]) -> tuple[str, tuple] | None:
    """``(rows key, row)`` of one decoded message, None for one the analysis leaves out (a robot
    waiting for its first reference); :class:`formation_ros.conversions.BadMessage` for one that
    breaks a rule."""
    if topic in status_topics:
        if msg.state == STATE_WAITING:                # no reference yet
            return None
        k = status_topics[topic]
        st = conv.status_arrays(msg, expected_id=ids[k])
        return f'robot{k}', (st.stamp_ns, st.state, *st.position, *st.reference, *st.reference_relative,
                             st.tracking_error, float(bool(getattr(msg, 'safety_active', False))),
                             float(getattr(msg, 'safety_infeasible_ticks', 0)))
    stamp = conv.stamp_nanoseconds(msg.header.stamp)
    if topic == names.LEADER_STATE:
        s0, _, x0, _ = conv.leader_arrays(msg)
        return 'leader', (stamp, s0, float(msg.rho_a), *x0, bool(msg.running))
    conv.check_frame(msg.header)
    if topic == names.SENSING_GRAPH:
        adj = conv.graph_adjacency(msg, ids, strict=False)
        graph_ids, pos, _ = conv.graph_positions(msg)
        complete = set(graph_ids.tolist()) >= set(ids) and bool(np.all(np.isfinite(pos)))
        return 'graph', (stamp, adj, complete)
    _, cls, f_ref, f_true, _, weak, _ = conv.formation_status_row(msg)
    return 'status', (stamp, cls, f_ref, f_true, weak)


def _sorted(rows: list) -> list:
    """Rows by stamp (stable): a bag read without its footer comes in receive order."""
    return sorted(rows, key=lambda r: r[0])


def load_run(path: str | pathlib.Path, scenario: str | pathlib.Path | Scenario | None = None,
             dt: float | None = None) -> RunArrays:
    """Read a run folder or bag into :class:`RunArrays` (see the module docstring).

    Args:
        path: a run folder (``bag/`` and ``scenario.yaml``), a rosbag2 directory or an ``.mcap`` file.
        scenario: the scenario (file or object); default: ``scenario.yaml`` of the run folder.
        dt: grid step [s]; default ``1 / rates.control_hz``.

    Raises:
        AnalysisError: not a run or bag, no scenario, or no robot status to analyse.
        BagError: the bag cannot be read at all.
    """
    bag, sc = resolve_run(path, scenario)
    dt = 1.0 / sc.rates.control_hz if dt is None else float(dt)
    if not dt > 0:
        raise AnalysisError(f'dt must be > 0, got {dt}')
    rows, log_times, skipped = _collect(bag, sc)
    closed = bag_complete(bag)
    spans = file_spans(bag)
    counts = topic_counts(bag, spans)
    gaps = file_gaps(bag, spans)
    footer = all(is_whole_mcap(s.path) for s in spans)
    gone = [f.name for f in storage_files(bag) if not f.is_file()]
    m, n, ids = sc.size, sc.dimension, [int(i) for i in sc.ids]
    notes: list[str] = []

    robots = [_sorted(rows[f'robot{k}']) for k in range(m)]
    empty = [ids[k] for k in range(m) if not robots[k]]
    if len(empty) == m:
        raise AnalysisError(f'bag {str(bag)!r} holds no robot status of robots {ids}: nothing to analyse')
    if empty:
        notes.append(f'robots {empty} have no recorded status: their series are NaN')
    leader = _sorted(rows['leader'])
    running = [r for r in leader if r[6]]
    moving = [next((x[0] for x in r if x[1] in (STATE_TRACKING, STATE_HOLDING)), None) for r in robots]
    moving = [t for t in moving if t is not None]
    if running and (not moving or running[0][0] <= min(moving)):
        start_ns = running[0][0]
        waiting = [r for r in leader if not r[6] and r[0] < start_ns]
        if waiting and running[0][1] != waiting[-1][1]:
            # The first running state has already moved s0 (lock-step: it is the state of tick 1,
            # from the robots' first step): the run starts at the last state before it.
            start_ns = waiting[-1][0]
    elif moving:
        # A robot tracks only once it has a running leader state, so the leader's start was lost
        # from the recording (a recorder falling behind): start at the first robot that moved.
        start_ns = min(moving)
        notes.append('the leader\'s start was not recorded: t = 0 is the first tracking robot status'
                     if running else 'no running leader state recorded: t = 0 is the first tracking robot status')
    else:
        start_ns = min(r[0][0] for r in robots if r)
        notes.append('the leader never reported running: t = 0 is the first robot status')

    def rel(stamps_ns) -> np.ndarray:
        return (np.asarray(stamps_ns, dtype=np.int64) - start_ns) * 1e-9

    end = max(rel([r[-1][0]])[0] for r in robots if r)
    if running:
        # The run ends with the leader: once it stops, the robots hold still (stale leader) and
        # are being shut down; those samples are not the run.
        end = min(end, float(rel([running[-1][0]])[0]))
    steps = int(np.floor(max(end, 0.0) / dt + 1e-9))
    time = np.arange(steps + 1) * dt

    def robot_hold(k: int, query: np.ndarray):
        """(state, pos, ref, ref_tilde, pos_tilde, rho, safety_active, safety_infeasible) of robot k held
        at ``query`` [s]."""
        r = robots[k]
        q = len(query)
        if not r:
            nan3 = np.full((q, 3), np.nan)
            return (np.full(q, STATE_NONE), nan3, nan3, nan3, nan3, np.full(q, np.nan), np.zeros(q, dtype=bool),
                    np.zeros(q, dtype=np.int64))
        arr = np.array([x[1:] for x in r], dtype=float)
        t = rel([x[0] for x in r])
        idx = hold_indices(t, query)
        if int(arr[0, 0]) == STATE_READY:           # waiting on its start: valid backwards too
            idx = np.where(idx < 0, 0, idx)
        ok = idx >= 0
        vals = np.full((q, arr.shape[1]), np.nan)
        vals[ok] = arr[idx[ok]]
        state = np.where(ok, np.nan_to_num(vals[:, 0], nan=STATE_NONE), STATE_NONE).astype(np.int64)
        pos, ref, ref_t = vals[:, 1:4], vals[:, 4:7], vals[:, 7:10]
        x0 = ref - ref_t
        return (state, pos, ref, ref_t, pos - x0, vals[:, 10], np.nan_to_num(vals[:, 11]) > 0.5,
                np.nan_to_num(vals[:, 12]).astype(np.int64))

    def robots_at(query: np.ndarray):
        parts = [robot_hold(k, query) for k in range(m)]
        return [np.stack([p[j] for p in parts], axis=1) for j in range(8)]

    state, pos, ref, ref_t, pos_t, rho, safety_active, safety_infeasible = robots_at(time)

    if leader:
        la = np.array([x[1:6] + (float(x[6]),) for x in leader], dtype=float)
        lt = rel([x[0] for x in leader])
        held = hold(lt, la, time)
        s0, rho_a, x0 = held[:, 0], held[:, 1], held[:, 2:5]
        lead_run = np.nan_to_num(held[:, 5], nan=0.0) > 0.5
    else:
        notes.append('no /formation/leader message: s0, rho_a and the leader path are NaN')
        s0 = rho_a = np.full(len(time), np.nan)
        x0 = np.full((len(time), 3), np.nan)
        lead_run = np.zeros(len(time), dtype=bool)

    def from_last_before_start(rows_sorted: list) -> list:
        t = rel([r[0] for r in rows_sorted]) if rows_sorted else np.zeros(0)
        first = max(int(np.searchsorted(t, 0.0, side='right')) - 1, 0)
        return rows_sorted[first:]

    graph = from_last_before_start(_sorted(rows['graph']))
    status = from_last_before_start(_sorted(rows['status']))
    if not graph:
        notes.append('no /formation/sensing_graph message: no sensing digraph')
    if not status:
        notes.append('no /formation/status message: no recorded class or F')
    graph_time = rel([g[0] for g in graph])
    adjacency = np.array([g[1] for g in graph], dtype=bool).reshape(-1, m, m)
    # As the monitor: once the sensor has had a pose of every robot, a robot missing later is
    # unsensed (stale), i.e. isolated; before that it is start-up.
    graph_complete = np.logical_or.accumulate(np.array([g[2] for g in graph], dtype=bool)) if graph \
        else np.zeros(0, dtype=bool)
    status_time = rel([s[0] for s in status])
    st = np.array([s[1:] for s in status], dtype=float).reshape(-1, 4)
    _, _, _, s_ref_t, s_pos_t, _, _, _ = robots_at(status_time)

    meta = _metadata_counts(bag)
    missing = {} if meta is None else {t: c - counts.get(t, 0) for t, c in meta.items() if c > counts.get(t, 0)}
    if not footer:
        notes.append('an MCAP file has no summary/footer (recorder killed?): read up to its last complete record')
    if gone:
        notes.append(f'metadata.yaml lists files that are missing: {gone}')
    if gaps:
        notes.append(f'the bag has {len(spans)} files (a recorder restarted during the run?); not recorded between '
                     'them: ' + ', '.join(f'{g.gap_s:.2f} s ({g.before} -> {g.after})' for g in gaps))
    if skipped:
        notes.append(f'{sum(skipped.values())} recorded messages that cannot be decoded or break a rule the nodes '
                     f'check were skipped (kept in the bag): {dict(sorted(skipped.items()))}')
    if bag.is_dir() and meta is None:
        notes.append('no readable metadata.yaml: cannot tell how many messages were lost')
    if missing:
        notes.append(f'{sum(missing.values())} messages listed in metadata.yaml were not readable '
                     f'(on {len(missing)} topics)')
    span = (max(log_times) - min(log_times)) * 1e-9 if log_times else 0.0
    status_gaps = {}
    for k in range(m):
        stamps = rel([r[0] for r in robots[k]])
        stamps = np.concatenate([[0.0], stamps[stamps > 0]]) if stamps.size else stamps
        status_gaps[str(ids[k])] = float(np.max(np.diff(stamps))) if stamps.size > 1 else 0.0
    stalled = {i: round(g, 2) for i, g in status_gaps.items() if g > sc.stale_timeout}
    run_duration = _run_duration(bag)
    if run_duration is not None and end < run_duration - max(sc.stale_timeout, 0.1 * run_duration):
        notes.append(f'robot statuses end {end:.2f} s after the start of a {run_duration:g} s run: '
                     'the rest was not recorded')
    if stalled:
        notes.append(f'robot statuses stopped for longer than the stale timeout ({sc.stale_timeout:g} s): '
                     f'longest gaps {stalled} s (the graph stalled or the recorder lost messages)')
    completeness = Completeness(
        closed_properly=closed, metadata_present=bag.is_dir() and (bag / 'metadata.yaml').is_file(),
        footer_present=footer, messages_read=counts, messages_in_metadata=meta, missing=missing,
        recorded_span_s=float(span), leader_started=bool(running), notes=tuple(notes),
        max_status_gap_s=status_gaps, run_duration_s=run_duration, bag_files=tuple(s.path.name for s in spans),
        file_gaps_s=tuple(round(g.gap_s, 6) for g in gaps))

    return RunArrays(
        scenario=sc, bag_path=bag, start_stamp_ns=int(start_ns), dt=dt, time=time,
        positions=pos[..., :n], references=ref[..., :n], positions_tilde=pos_t[..., :n],
        references_tilde=ref_t[..., :n], tracking_error=rho, robot_state=state, safety_active=safety_active,
        safety_infeasible=safety_infeasible,
        leader_position=x0[:, :n], s0=s0, rho_a=rho_a, leader_running=lead_run,
        graph_time=graph_time, adjacency=adjacency, graph_complete=graph_complete,
        status_time=status_time, graph_class=st[:, 0].astype(np.int64),
        formation_value_reference_recorded=st[:, 1], formation_value_true_recorded=st[:, 2],
        weak_component_count_recorded=st[:, 3].astype(np.int64),
        status_references_tilde=s_ref_t[..., :n], status_positions_tilde=s_pos_t[..., :n],
        completeness=completeness)
