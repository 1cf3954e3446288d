"""Message <-> numpy conversion, and validation of every incoming message (no ROS imports).

Every function here reads or fills fields by name, so it works alike on rclpy messages and on
the dataclasses rosbags decodes from a bag (primitive arrays arrive as ``array.array`` or numpy
arrays; ``np.asarray`` reads both without a copy). Building new message objects (``Point``,
``PoseStamped``) is :mod:`formation_ros.messages`.

Nodes work in 3-D: a 2-D scenario has z = 0 throughout (F, its gradient and the paths keep
z = 0 exactly), so the numbers equal the batch simulator's in R^2. Incoming messages that are
not finite, not in the world frame, or inconsistent raise :class:`BadMessage` with the field and
the rule; nodes drop and count them, and they never reach the maths.
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .names import WORLD_FRAME


def float64s(values) -> array.array:
    """A float64[] field's value from an array-like: an ``array.array('d')``, which the generated
    rclpy setter takes as it is (a list is checked element by element in Python: for the hundreds
    of entries of a batch, 0.7 x the time of a list; for a few, a list is cheaper)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).reshape(-1).tobytes())


def uint32s(values) -> array.array:
    """A uint32[] field's value from an array-like of non-negative integers (as :func:`float64s`)."""
    return array.array('I', np.ascontiguousarray(values, dtype=np.uint32).reshape(-1).tobytes())


class BadMessage(ValueError):
    """An invalid incoming message; the text names the field and the rule."""


# --- fields -------------------------------------------------------------------------------------

def to3(vector) -> np.ndarray:
    """A 2- or 3-vector as a 3-vector (z = 0 for 2-D)."""
    v = np.asarray(vector, dtype=float).reshape(-1)
    return v if v.shape[0] == 3 else np.concatenate([v, np.zeros(3 - v.shape[0])])


def xyz(vector) -> tuple[float, float, float]:
    """``(x, y, z)`` floats of a 2- or 3-vector (z = 0 for 2-D)."""
    v = np.asarray(vector, dtype=float).reshape(-1).tolist()
    return v[0], v[1], (v[2] if len(v) == 3 else 0.0)


def from_point(p) -> np.ndarray:
    """``(3,)`` of a geometry_msgs/Point or Vector3."""
    return np.array([p.x, p.y, p.z], dtype=float)


def set_xyz(target, vector) -> None:
    """Set ``target.x, .y, .z`` (a Point or Vector3) from a 2- or 3-vector."""
    target.x, target.y, target.z = xyz(vector)


def yaw(q) -> float:
    """Yaw [rad] of a geometry_msgs/Quaternion (rotation about z)."""
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time as seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def stamp_nanoseconds(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_header(header, stamp, frame_id: str = WORLD_FRAME) -> None:
    """Fill a std_msgs/Header."""
    header.stamp = stamp
    header.frame_id = frame_id


def check_frame(header, field: str = 'header.frame_id') -> None:
    if header.frame_id != WORLD_FRAME:
        raise BadMessage(f'{field} must be {WORLD_FRAME!r}, got {header.frame_id!r}')


def check_finite(name: str, value: np.ndarray) -> np.ndarray:
    if not np.isfinite(value).all():
        raise BadMessage(f'{name} must be finite, got {np.asarray(value).tolist()}')
    return value


def finite_point(name: str, p) -> np.ndarray:
    """``(3,)`` of a geometry_msgs/Point or Vector3 whose coordinates are finite, else :class:`BadMessage`."""
    x, y, z = p.x, p.y, p.z
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise BadMessage(f'{name} must be finite, got {[x, y, z]}')
    return np.array([x, y, z], dtype=float)


def pose_position(msg) -> np.ndarray:
    """Validated position ``(3,)`` [m; world] of a PoseStamped (its orientation finite too)."""
    check_frame(msg.header)
    q = msg.pose.orientation
    if not (math.isfinite(q.x) and math.isfinite(q.y) and math.isfinite(q.z) and math.isfinite(q.w)):
        raise BadMessage(f'pose.orientation must be finite, got {[q.x, q.y, q.z, q.w]}')
    return finite_point('pose.position', msg.pose.position)


# --- stamps (wall time) -------------------------------------------------------------------------

#: Wall time: a stamp more than this ahead of the receiver's clock is bad: the sender's clock is not
#: synchronised with the receiver's (chrony keeps hosts within milliseconds), or the message is corrupt [s].
STAMP_MAX_AHEAD_S = 1.0
#: Wall time: a sensed pose's stamp more than this before its neighbour set's stamp is bad: the
#: sensor sends only poses it holds as fresh (within its stale timeout) [s].
SENSED_MAX_AGE_S = 60.0


class StampGuard:
    """The wall-time stamp rules of one input stream (one topic, or one robot on a shared topic).

    :meth:`admit` a message once every other check passed: its stamp may lie at most
    :data:`STAMP_MAX_AHEAD_S` ahead of the receiver's clock, and not before the stamp of the last
    message admitted (a reordered, replayed or forged old message: the newest value wins). A
    lock-step node matches exact tick stamps instead and needs no guard.
    """

    def __init__(self) -> None:
        self.last = -np.inf                # the last admitted stamp [s]

    def admit(self, stamp, now_s: float, field: str = 'header.stamp') -> float:
        """The stamp [s] of an admitted message, or :class:`BadMessage` naming the rule."""
        t = stamp_seconds(stamp)
        if t > now_s + STAMP_MAX_AHEAD_S:
            raise BadMessage(f"{field} must be at most {STAMP_MAX_AHEAD_S:g} s ahead of this node's clock, "
                             f'got {t - now_s:.3f} s ahead')
        if t < self.last:
            raise BadMessage(f'{field} must not be older than the last one taken ({self.last:.9f} s), got {t:.9f} s')
        self.last = t
        return t


def check_sensed_stamps(stamps: np.ndarray, set_stamp_s: float) -> np.ndarray:
    """``stamps`` (K,) of sensed poses [s], or :class:`BadMessage`: each within :data:`SENSED_MAX_AGE_S`
    before the neighbour set's stamp ``set_stamp_s`` and at most :data:`STAMP_MAX_AHEAD_S` after it."""
    if stamps.size and (stamps.max() > set_stamp_s + STAMP_MAX_AHEAD_S
                        or stamps.min() < set_stamp_s - SENSED_MAX_AGE_S):
        worst = float((stamps - set_stamp_s)[np.argmax(np.abs(stamps - set_stamp_s))])
        raise BadMessage(f'stamps must lie within {SENSED_MAX_AGE_S:g} s before and {STAMP_MAX_AHEAD_S:g} s after '
                         f'header.stamp, got {worst:+.3f} s')
    return stamps


#: Up to this many ids, distinctness is checked with a Python set (faster than np.unique when small).
SMALL_SET = 64


def check_distinct_ids(ids: np.ndarray, observer: int) -> None:
    """A neighbour set's ``ids`` name distinct robots other than its ``observer``, else :class:`BadMessage`."""
    if ids.shape[0] <= SMALL_SET:
        listed = ids.tolist()
        named, distinct = observer in listed, len(set(listed)) == len(listed)
    else:
        named, distinct = bool((ids == observer).any()), np.unique(ids).shape[0] == ids.shape[0]
    if named:
        raise BadMessage(f'ids must not name the observer {observer}, got {ids.tolist()[:20]}')
    if not distinct:
        raise BadMessage(f'ids must be distinct, got {ids.tolist()[:20]}')


# --- formation_msgs/NeighbourSet ----------------------------------------------------------------

def neighbour_arrays(msg, expected_observer: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated ``(ids (K,), positions (K, 3) [m; world], stamps (K,) [s])`` of a formation_msgs/NeighbourSet."""
    check_frame(msg.header)
    if expected_observer is not None and msg.robot_id != expected_observer:
        raise BadMessage(f'robot_id must be {expected_observer} (this robot), got {msg.robot_id}')
    ids = np.asarray(msg.ids, dtype=np.int64)
    positions = np.asarray(msg.positions, dtype=float)
    if positions.shape[0] != 3 * ids.shape[0]:
        raise BadMessage(f'positions must hold 3 numbers per id ({3 * ids.shape[0]}), got {positions.shape[0]}')
    stamps = np.asarray(msg.stamps, dtype=float)
    if stamps.shape[0] != ids.shape[0]:
        raise BadMessage(f'stamps must hold one time per id ({ids.shape[0]}), got {stamps.shape[0]}')
    check_distinct_ids(ids, int(msg.robot_id))
    positions = check_finite('positions', positions.reshape(-1, 3))
    check_sensed_stamps(check_finite('stamps', stamps), stamp_seconds(msg.header.stamp))
    return ids, positions, stamps


def fill_neighbour_set(msg, stamp, robot_id: int, sensing_range: float, ids: np.ndarray, positions: np.ndarray,
                       distances: np.ndarray, stamps: np.ndarray) -> None:
    """Fill a NeighbourSet: ``ids (K,)``, ``positions (K, 3)`` [m; world], ``distances (K,)`` [m], ``stamps (K,)`` [s]."""
    set_header(msg.header, stamp)
    msg.robot_id = int(robot_id)
    msg.sensing_range = float(sensing_range)
    msg.ids = np.asarray(ids).astype(np.uint32).tolist()       # a few entries: lists are cheaper than arrays
    msg.positions = np.asarray(positions, dtype=float).reshape(-1).tolist()
    msg.distances = np.asarray(distances, dtype=float).tolist()
    msg.stamps = np.asarray(stamps, dtype=float).tolist()


# --- formation_msgs/NeighbourSets (every robot's set in one message) ----------------------------

def fill_neighbour_sets(msg, stamp, observer_ids: np.ndarray, ranges: np.ndarray, adjacency: np.ndarray,
                        measured: np.ndarray, distances: np.ndarray, stamps: np.ndarray,
                        rows: np.ndarray | None = None) -> None:
    """Fill a NeighbourSets from one sensing round: ``observer_ids (m,)``, ``ranges (m,)`` [m],
    ``adjacency (m, m)`` bool (row i: what robot i senses), ``measured (m, m, 3)`` [m; world],
    ``distances (m, m)`` [m] and ``stamps (m,)`` [s] (each sensed robot's pose stamp): the same
    sets as :func:`fill_neighbour_set` per observer, in one message; the observers ``rows`` (indices,
    ascending; None: every robot) only."""
    ids = np.asarray(observer_ids)
    rows = np.arange(ids.shape[0]) if rows is None else np.asarray(rows)
    adjacency = np.asarray(adjacency)[rows]
    src, dst = np.nonzero(adjacency)                  # row-major: by observer, then ascending id
    set_header(msg.header, stamp)
    msg.observer_ids = uint32s(ids[rows])
    msg.sensing_ranges = float64s(np.asarray(ranges)[rows])
    msg.counts = uint32s(np.count_nonzero(adjacency, axis=1))
    msg.ids = uint32s(ids[dst])
    msg.positions = float64s(np.asarray(measured, dtype=float)[rows[src], dst])
    msg.distances = float64s(np.asarray(distances, dtype=float)[rows[src], dst])
    msg.stamps = float64s(np.asarray(stamps, dtype=float)[dst])


def neighbour_sets_arrays(msg) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Validated ``{observer id: (ids (K,), positions (K, 3) [m; world], stamps (K,) [s])}`` of a
    formation_msgs/NeighbourSets: what :func:`neighbour_arrays` gives for each observer's own set."""
    check_frame(msg.header)
    observers = np.asarray(msg.observer_ids, dtype=np.int64)
    counts = np.asarray(msg.counts, dtype=np.int64)
    if counts.shape[0] != observers.shape[0]:
        raise BadMessage(f'counts must hold one number per observer ({observers.shape[0]}), got {counts.shape[0]}')
    ids = np.asarray(msg.ids, dtype=np.int64)
    total = int(counts.sum())
    positions = np.asarray(msg.positions, dtype=float)
    stamps = np.asarray(msg.stamps, dtype=float)
    if ids.shape[0] != total or positions.shape[0] != 3 * total or stamps.shape[0] != total:
        raise BadMessage(f'ids, positions and stamps must hold 1, 3 and 1 numbers per entry (sum(counts) = {total}), '
                         f'got {ids.shape[0]}, {positions.shape[0]} and {stamps.shape[0]}')
    positions = check_finite('positions', positions).reshape(-1, 3)
    check_sensed_stamps(check_finite('stamps', stamps), stamp_seconds(msg.header.stamp))
    if np.unique(observers).shape[0] != observers.shape[0]:
        raise BadMessage(f'observer_ids must be distinct, got {observers.tolist()[:20]}')
    owner = np.repeat(observers, counts)
    if np.any(ids == owner):
        raise BadMessage('ids must not name their own observer')
    if np.unique(owner * 2**32 + ids).shape[0] != ids.shape[0]:
        raise BadMessage("each observer's ids must be distinct")
    ends = np.cumsum(counts)
    return {int(i): (ids[e - c:e], positions[e - c:e], stamps[e - c:e])
            for i, c, e in zip(observers.tolist(), counts.tolist(), ends.tolist())}


# --- formation_msgs/SensingGraph ----------------------------------------------------------------

def graph_adjacency(msg, ids: Sequence[int], strict: bool = True) -> np.ndarray:
    """``(m, m)`` bool adjacency of a formation_msgs/SensingGraph in the order of ``ids``: ``A[i, j]``, i senses j.

    ``strict``: a robot or edge naming an id not in ``ids``, or unpaired edge lists, raise
    :class:`BadMessage` (a node's input); otherwise such edges are left out (a bag read as it is).
    """
    index = {int(i): k for k, i in enumerate(ids)}
    src, dst = np.asarray(msg.edge_from, dtype=np.int64), np.asarray(msg.edge_to, dtype=np.int64)
    if strict:
        unknown = sorted(set(np.asarray(msg.robot_ids, dtype=np.int64).tolist()) - set(index))
        if unknown or len(src) != len(dst):
            raise BadMessage(f'sensing graph names unknown robots {unknown} or has unpaired edges '
                             f'({len(src)} edge_from, {len(dst)} edge_to)')
    adj = np.zeros((len(index), len(index)), dtype=bool)
    for i, j in zip(src.tolist(), dst.tolist()):
        if i in index and j in index:
            adj[index[i], index[j]] = True
        elif strict:
            raise BadMessage(f'edge {i}->{j} names an unknown robot')
    return adj


def graph_positions(msg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(robot_ids (K,), positions (K, 3) [m; world], sensing_ranges (K,) [m])`` of a SensingGraph.

    A row of ``positions`` is NaN for a robot the sensor had no fresh pose of.
    """
    ids = np.asarray(msg.robot_ids, dtype=np.int64)
    positions = np.asarray(msg.positions, dtype=float)
    ranges = np.asarray(msg.sensing_ranges, dtype=float)
    if positions.shape[0] != 3 * ids.shape[0] or ranges.shape[0] != ids.shape[0]:
        raise BadMessage(f'positions and sensing_ranges must hold 3 and 1 numbers per robot id ({ids.shape[0]}), '
                         f'got {positions.shape[0]} and {ranges.shape[0]}')
    if np.any(~(ranges >= 0.0)) or np.any(np.isinf(ranges)):
        raise BadMessage(f'sensing_ranges must be finite and >= 0, got {ranges.tolist()[:20]}')
    return ids, positions.reshape(-1, 3), ranges


def fill_sensing_graph(msg, stamp, ids: np.ndarray, ranges: np.ndarray, positions: np.ndarray,
                       adjacency: np.ndarray) -> None:
    """Fill a SensingGraph from ``ids (m,)``, ``ranges (m,)`` [m], ``positions (m, 3)`` [m; world], ``adjacency (m, m)``."""
    ids = np.asarray(ids)
    src, dst = np.nonzero(adjacency)
    set_header(msg.header, stamp)
    msg.robot_ids = uint32s(ids)
    msg.sensing_ranges = float64s(ranges)
    msg.positions = float64s(positions)
    msg.edge_from = uint32s(ids[src])
    msg.edge_to = uint32s(ids[dst])


# --- formation_msgs/RobotStatus -----------------------------------------------------------------

class StatusArrays(NamedTuple):
    """One formation_msgs/RobotStatus as numbers."""

    robot_id: int
    state: int                      # a RobotStatus.STATE_* (formation_ros.codes)
    stamp_ns: int                   # header stamp [ns]
    position: np.ndarray            # (3,) x_i [m; world]
    reference: np.ndarray           # (3,) x_id [m; world]
    reference_relative: np.ndarray  # (3,) x~_id = x_id - x0 [m; leader frame]
    tracking_error: float           # rho_i [m]

    @property
    def leader_position(self) -> np.ndarray:
        """``(3,)`` the x0 the robot used at that tick [m; world]."""
        return self.reference - self.reference_relative

    @property
    def position_relative(self) -> np.ndarray:
        """``(3,)`` x~_i = x_i - x0 with the robot's own x0 [m; leader frame]."""
        return self.position - self.leader_position


def status_arrays(msg, expected_id: int | None = None, validate: bool = True) -> StatusArrays:
    """A RobotStatus as :class:`StatusArrays`.

    ``validate`` (a node's input): the frame is ``world``, the id is ``expected_id`` (if given)
    and every number is finite, else :class:`BadMessage`; off for a bag read as it is.
    """
    if validate:
        if expected_id is not None and int(msg.robot_id) != int(expected_id):
            raise BadMessage(f"robot_id {msg.robot_id} published on robot {expected_id}'s status topic")
        check_frame(msg.header)
    point = finite_point if validate else (lambda _name, p: from_point(p))
    out = StatusArrays(int(msg.robot_id), int(msg.state), stamp_nanoseconds(msg.header.stamp),
                       point('position', msg.position), point('reference', msg.reference),
                       point('reference_relative', msg.reference_relative), float(msg.tracking_error))
    if validate and not math.isfinite(out.tracking_error):
        raise BadMessage(f'tracking_error must be finite, got {[out.tracking_error]}')
    return out


# --- formation_msgs/RobotStates -----------------------------------------------------------------

def fill_robot_states(msg, stamp, ids: Sequence[int], states: Sequence[int], positions: np.ndarray,
                      headings: np.ndarray, references: np.ndarray, references_relative: np.ndarray,
                      tracking_errors: np.ndarray) -> None:
    """Fill a RobotStates from ``r`` robots' ids and states, ``(r, 3)`` positions, references and
    references x~_id [m], ``(r,)`` headings [rad] and rho_i [m], all of the tick ``stamp``."""
    set_header(msg.header, stamp)
    msg.robot_ids = uint32s(ids)
    msg.states = [int(s) for s in states]
    msg.positions = float64s(positions)
    msg.headings = float64s(headings)
    msg.references = float64s(references)
    msg.references_relative = float64s(references_relative)
    msg.tracking_errors = float64s(tracking_errors)


def robot_states_arrays(msg) -> list[tuple[StatusArrays, float]]:
    """Validated ``[(status, heading [rad])]`` of a formation_msgs/RobotStates, one per robot in
    its order: what :func:`status_arrays` and :func:`yaw` give for each robot's status and pose."""
    check_frame(msg.header)
    ids = np.asarray(msg.robot_ids, dtype=np.int64)
    r = ids.shape[0]
    lengths = {'states': len(msg.states), 'headings': len(msg.headings), 'tracking_errors': len(msg.tracking_errors),
               'positions': len(msg.positions) / 3, 'references': len(msg.references) / 3,
               'references_relative': len(msg.references_relative) / 3}
    wrong = {name: n for name, n in lengths.items() if n != r}
    if wrong:
        raise BadMessage(f'states, headings and tracking_errors must hold 1 and positions, references and '
                         f'references_relative 3 numbers per robot ({r}), got {wrong}')
    if np.unique(ids).shape[0] != r:
        raise BadMessage(f'robot_ids must be distinct, got {ids.tolist()[:20]}')
    vectors = {name: check_finite(name, np.asarray(getattr(msg, name), dtype=float)).reshape(-1, 3)
               for name in ('positions', 'references', 'references_relative')}
    headings = check_finite('headings', np.asarray(msg.headings, dtype=float))
    errors = check_finite('tracking_errors', np.asarray(msg.tracking_errors, dtype=float))
    stamp_ns = stamp_nanoseconds(msg.header.stamp)
    states = np.asarray(msg.states, dtype=np.int64)
    return [(StatusArrays(int(ids[k]), int(states[k]), stamp_ns, vectors['positions'][k], vectors['references'][k],
                          vectors['references_relative'][k], float(errors[k])), float(headings[k]))
            for k in range(r)]


# --- formation_msgs/LeaderState -----------------------------------------------------------------

def leader_arrays(msg) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Validated ``(s0, s0_rate, x0 (3,), v0 (3,))`` of a formation_msgs/LeaderState."""
    check_frame(msg.header)
    s0, rate = msg.s0, msg.s0_rate
    if not (math.isfinite(s0) and math.isfinite(rate)):
        raise BadMessage(f's0, s0_rate must be finite, got {[s0, rate]}')
    return float(s0), float(rate), finite_point('position', msg.position), finite_point('velocity', msg.velocity)


def fill_leader_state(msg, stamp, s0: float, s0_rate: float, rho_a: float, running: bool, position: np.ndarray,
                      velocity: np.ndarray, robots_reporting: int, stale_ids: Sequence[int]) -> None:
    """Fill a LeaderState: s0 [1], ds0/dt [1/s], rho_a [m], x0 and v0 ``(2,)``/``(3,)`` [m, m/s; world]."""
    set_header(msg.header, stamp)
    msg.s0 = float(s0)
    msg.s0_rate = float(s0_rate)
    msg.rho_a = float(rho_a)
    msg.running = bool(running)
    set_xyz(msg.position, position)
    set_xyz(msg.velocity, velocity)
    msg.robots_reporting = int(robots_reporting)
    msg.stale_robot_ids = [int(i) for i in stale_ids]


# --- formation_msgs/FormationStatus -------------------------------------------------------------

#: The numeric fields of a FormationStatus that summaries and the analysis read.
FORMATION_STATUS_FIELDS = ('graph_class', 'formation_value_reference', 'formation_value_true', 's0',
                           'weak_component_count', 'formation_pairs_sensed')


def formation_status_row(msg) -> tuple[int, ...]:
    """``(stamp_ns, *FORMATION_STATUS_FIELDS)`` of a FormationStatus (class 255: unknown)."""
    return (stamp_nanoseconds(msg.header.stamp), int(msg.graph_class), float(msg.formation_value_reference),
            float(msg.formation_value_true), float(msg.s0), int(msg.weak_component_count),
            int(msg.formation_pairs_sensed))
