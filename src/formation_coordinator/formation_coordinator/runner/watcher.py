"""The runner's own view of the graph: which robots track, the latest formation status, when each
node was last heard, and (for restarts) each robot's last state and the leader's last s0."""

from __future__ import annotations

import math
import os
import time

import rclpy
from formation_msgs.msg import FormationStatus, LeaderState, Outages, RobotStates, RobotStatus, SensingGraph
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.time import Time

from formation_ros import codes, names
from formation_ros import conversions as conv
from formation_ros.qos import LATCHED_QOS, LOCKSTEP_QOS, WATCH_QOS


class GraphWatcher:
    """A small rclpy node in the runner process, on the run's domain.

    ``status_history`` (a lock-step run with respawn): the statuses are read as the lock-step
    nodes read them (``LOCKSTEP_QOS``, transient local), so a restarted robot's first statuses,
    published before the watcher matched its new writer, are heard too.

    ``keep_state`` (a run with respawn): also keep each robot's last valid status and the heading
    of its last pose (:meth:`robot_resume`), and the leader's last s0 (:meth:`leader_resume`), so
    that a restarted node resumes where it was. Statuses that fail validation (another robot's id,
    not finite, wrong frame) are ignored, and the resume sources pass the nodes' wall-time stamp
    rules (:class:`formation_ros.conversions.StampGuard`). :meth:`heard_since` tells when a node's output was last
    received (a restarted node is back once its output is heard again).
    """

    def __init__(self, domain_id: int, discovery_range: str, robot_ids: list[int], keep_state: bool = False,
                 markers: bool = False, status_history: bool = False, hosted_ids: tuple[int, ...] = ()) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self._node = Node('formation_runner', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._state: dict[int, int] = {i: -1 for i in robot_ids}
        self.latest_status: FormationStatus | None = None
        self._heard: dict[str, float] = {}             # topic -> last receive time [s; time.monotonic]
        # robot -> its last few tracking or holding statuses: [(status, RobotStatus.plant_state, its counts)]
        self._recent: dict[int, list[tuple[conv.StatusArrays, list[float], dict]]] = {}
        self._hosted = frozenset(int(i) for i in hosted_ids)   # the robots of the robot_host node
        # node -> [stamp [ns] of its last output, of its first output of a tick after the one it exited at
        # (None until one came), of its last output when it exited (None: it has not)]
        self._outputs: dict[str, list] = {}
        self._status_stamps = {i: conv.StampGuard() for i in robot_ids}   # of the resume sources
        self._leader_stamp = conv.StampGuard()
        self._heading: dict[int, list[tuple[int, float]]] = {}   # robot -> its last poses' (stamp [ns], yaw [rad; world])
        self._leader: tuple[float, float, float] | None = None   # last running state: s0, ds0/dt, received
        self._leader_recent: list[tuple[int, float]] = []        # the last running states' (stamp [ns], s0)
        self._taken = 0                                # messages handled (spin drains the queues)
        self._status_subscriptions = []
        for robot_id in robot_ids:
            self._status_subscriptions.append(self._subscribe(
                RobotStatus, names.robot_topic(robot_id, names.STATUS), lambda msg, i=robot_id: self._on_status(i, msg),
                LOCKSTEP_QOS if status_history else WATCH_QOS))
            if keep_state and robot_id not in self._hosted:
                self._subscribe(PoseStamped, names.robot_topic(robot_id, names.POSE),
                                lambda msg, i=robot_id: self._on_pose(i, msg.header, conv.yaw(msg.pose.orientation)),
                                WATCH_QOS)
        if keep_state and self._hosted:               # a robot_host's robots' poses come in its batch
            self._subscribe(RobotStates, names.ROBOT_STATES, self._on_robot_states, WATCH_QOS)
        history = LOCKSTEP_QOS if status_history else WATCH_QOS
        self._subscribe(FormationStatus, names.FORMATION_STATUS, self._on_formation_status, history)
        self._subscribe(LeaderState, names.LEADER_STATE, self._on_leader, history)
        self.leader_start_ns: int | None = None       # header stamp of the leader's first running state
        if keep_state:
            self._subscribe(SensingGraph, names.SENSING_GRAPH, self._on_graph, history)
        if keep_state and markers:
            from visualization_msgs.msg import MarkerArray
            self._subscribe(MarkerArray, names.MARKERS, lambda _msg: self._hear(names.MARKERS), WATCH_QOS)

        self.clock_ns: int | None = None              # the lock-step run's last /clock [ns]
        self._subscribe(Clock, names.CLOCK, self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._start_pub = self._node.create_publisher(Empty, names.START, LATCHED_QOS)
        self._outages_pub = None                       # made at the first outage (a run without one has no such topic)
        self._robot_ids = list(robot_ids)

    def _subscribe(self, msg_type, topic: str, callback, qos):
        def counted(msg) -> None:
            self._taken += 1
            callback(msg)
        return self._node.create_subscription(msg_type, topic, counted, qos)

    def stop_robot_subscriptions(self) -> None:
        """Stop hearing every robot's status (once the graph is up, /clock and /formation/status say
        enough in a lock-step run: N status callbacks per tick in the runner are N fewer for the graph)."""
        for sub in self._status_subscriptions:
            self._node.destroy_subscription(sub)
        self._status_subscriptions = []

    def _hear(self, topic: str) -> None:
        self._heard[topic] = time.monotonic()

    @staticmethod
    def _admit(guard: conv.StampGuard, msg) -> bool:
        """A resume source's stamp passes the nodes' wall-time stamp rules (a forged or replayed old
        status or leader state must not become a restarted node's state)."""
        try:
            guard.admit(msg.header.stamp, time.time())
            return True
        except conv.BadMessage:
            return False

    def _on_status(self, robot_id: int, msg: RobotStatus) -> None:
        try:
            status = conv.status_arrays(msg, expected_id=robot_id)
        except conv.BadMessage:
            return                                     # not this robot's (a fuzzer, a stray publisher)
        self._output(f'robot_{robot_id}', status.stamp_ns)
        self._state[robot_id] = status.state
        self._hear(names.robot_topic(robot_id, names.STATUS))
        if status.state in (codes.STATE_TRACKING, codes.STATE_HOLDING) and self._admit(self._status_stamps[robot_id], msg):
            recent = self._recent.setdefault(robot_id, [])
            recent.append((status, [float(v) for v in msg.plant_state],
                           {'resume_dropped_messages': int(msg.dropped_messages),
                            'resume_safety_infeasible_ticks': int(msg.safety_infeasible_ticks)}))
            del recent[:-RECENT_STATUSES]

    def _on_pose(self, robot_id: int, header, heading: float) -> None:
        if header.frame_id == names.WORLD_FRAME and math.isfinite(heading):
            recent = self._heading.setdefault(robot_id, [])
            recent.append((conv.stamp_nanoseconds(header.stamp), heading))
            del recent[:-RECENT_STATUSES]

    def _on_robot_states(self, msg: RobotStates) -> None:
        for robot_id, heading in zip(msg.robot_ids, msg.headings):
            if int(robot_id) in self._hosted:
                self._on_pose(int(robot_id), msg.header, float(heading))

    def _on_leader(self, msg: LeaderState) -> None:
        try:
            s0, rate, _, _ = conv.leader_arrays(msg)
        except conv.BadMessage:
            return
        self._hear(names.LEADER_STATE)
        if msg.running and self.leader_start_ns is None:
            self.leader_start_ns = conv.stamp_nanoseconds(msg.header.stamp)
        if msg.running and self._admit(self._leader_stamp, msg):
            self._leader = (s0, rate, time.monotonic())
            self._leader_recent.append((conv.stamp_nanoseconds(msg.header.stamp), float(s0)))
            del self._leader_recent[:-RECENT_STATUSES]
            self._output('leader', conv.stamp_nanoseconds(msg.header.stamp))

    def _on_graph(self, msg: SensingGraph) -> None:
        self._hear(names.SENSING_GRAPH)
        if msg.header.frame_id == names.WORLD_FRAME:
            self._output('range_sensor_sim', conv.stamp_nanoseconds(msg.header.stamp))

    def _on_formation_status(self, msg: FormationStatus) -> None:
        if msg.header.frame_id != names.WORLD_FRAME:
            return
        self.latest_status = msg
        self._output('monitor', conv.stamp_nanoseconds(msg.header.stamp))
        self._hear(names.FORMATION_STATUS)

    def heard_since(self, topic: str, since: float) -> bool:
        """A message on ``topic`` (one the watcher subscribes to) came after ``since`` [s; time.monotonic]."""
        return self._heard.get(topic, -math.inf) > since

    def robot_resume(self, robot_id: int, dimension: int, control_hz: float | None = None,
                     at_tick: int | None = None) -> dict | None:
        """The resume parameters of robot ``robot_id`` (``dimension`` coordinates) from its last tracking
        or holding status and the heading of its pose of that instant (else of its last pose), or None
        before it ever tracked (a restart then starts it afresh). Lock-step (``control_hz`` given): the
        tick of that status (or of its status of ``at_tick``, :meth:`resume_tick`, when it has it), its
        plant state and its counts, which the robot resumes exactly; wall time: its position and counts."""
        recent = self._recent.get(robot_id)
        if not recent:
            return None
        status, plant_state, counts = recent[-1]
        if control_hz is not None and at_tick is not None:
            status, plant_state, counts = next((r for r in recent if _tick(r[0].stamp_ns, control_hz) == at_tick),
                                               recent[-1])
        headings = self._heading.get(robot_id, [])
        heading = next((h for ns, h in headings if ns == status.stamp_ns), headings[-1][1] if headings else 0.0)
        values = {'resume_reference_m': [float(v) for v in status.reference_relative[:dimension]],
                  'resume_heading_rad': float(heading)}
        if control_hz is None:
            return {'resume_position_m': [float(v) for v in status.position[:dimension]], **values, **counts}
        return {'resume_tick': _tick(status.stamp_ns, control_hz), 'resume_plant_state': plant_state, **values,
                **counts}

    def resume_tick(self, robot_ids, control_hz: float) -> int | None:
        """Lock-step: the tick restarted robots ``robot_ids`` (a robot process's one, a robot_host's)
        resume together, or None before they tracked. It is the tick before the earliest of their
        last statuses, when each of them has its status of it: they step their last tick once more,
        so its poses and statuses reach every reader (a process killed while it sent them may have
        delivered them to some readers only), and a host killed between two robots' statuses of a
        round steps that round once more. Else the earliest of their last statuses' ticks."""
        return common_resume_tick([[_tick(r[0].stamp_ns, control_hz) for r in self._recent[i]]
                                   for i in robot_ids if self._recent.get(i)])

    def _output(self, node: str, stamp_ns: int) -> None:
        """A tick's output of ``node`` (a robot's status, the leader's state, the sensor's graph, the
        monitor's status), for the outage ticks (a restarted node first sends its last tick again)."""
        entry = self._outputs.setdefault(node, [stamp_ns, 0, None])
        entry[0] = max(entry[0], stamp_ns)
        if entry[1] is None and stamp_ns > entry[2]:
            entry[1] = stamp_ns

    def _last_tick(self, node: str, control_hz: float) -> int | None:
        """The tick of ``node``'s last output (None: none yet)."""
        entry = self._outputs.get(node)
        return None if entry is None or entry[0] is None else _tick(entry[0], control_hz)

    def _members(self, node: str) -> list[str]:
        """The output records that make ``node``'s: the robot_host's are its robots'."""
        return [f'robot_{i}' for i in self._hosted] if node == 'robot_host' else [node]

    def node_down(self, node: str, control_hz: float) -> int | None:
        """``node`` exited and is being restarted: the tick of its last output (the earliest of a
        robot_host's robots'; None: none, or a node outside the dataflow: the run's clock); its next
        output is noted (:meth:`node_back_tick`)."""
        entries = [self._outputs.get(m) for m in self._members(node)]
        if any(e is None for e in entries):
            return None if self.clock_ns is None else _tick(self.clock_ns, control_hz)
        for entry in entries:
            entry[1], entry[2] = None, entry[0]
        return min(_tick(e[0], control_hz) for e in entries)

    def node_back_tick(self, node: str, control_hz: float) -> int | None:
        """The tick of ``node``'s first output of a tick after its last one before its exit (the
        earliest of a robot_host's robots'; None: none heard)."""
        entries = [self._outputs.get(m) for m in self._members(node)]
        if any(e is None or e[1] is None for e in entries):
            return None
        return min(_tick(e[1], control_hz) for e in entries)

    def leader_resume(self, stale_timeout: float, control_hz: float | None = None) -> dict | None:
        """The leader's resume parameters, or None before it ran. Wall time: the s0 the robots
        extrapolated it to before they stopped (its last running state's s0 advanced at its last
        rate ds0/dt for the time since, at most ``stale_timeout`` [s]: each robot moves on the
        extrapolated leader until its leader data is stale, then holds), so that x0 goes on from
        where the robots hold. Lock-step (``control_hz``): the tick and s0 of the state before that
        one, exactly, when it had one after t_0 (it closes that tick once more, so its last state
        reaches every reader), else of that state."""
        if self._leader is None:
            return None
        s0, rate, received = self._leader
        if control_hz is not None:
            stamp_ns, s0 = self._leader_recent[-2] if len(self._leader_recent) > 1 else self._leader_recent[-1]
            return {'resume_tick': _tick(stamp_ns, control_hz), 'resume_s0': s0}
        return {'resume_s0': float(s0 + rate * min(time.monotonic() - received, stale_timeout))}

    def sensor_resume(self, control_hz: float) -> dict | None:
        """Lock-step: the tick of the sensor's last sensing graph after t_0 (it senses that tick once
        more, so its graph reaches every reader), tick 1 after t_0's, or None before one."""
        last = self._last_tick('range_sensor_sim', control_hz)
        return None if last is None else {'resume_tick': max(last, 1)}

    def monitor_resume(self, control_hz: float) -> dict | None:
        """Lock-step: the tick before the monitor's last formation status after t_0 (it resumes after
        it: it publishes that status once more), t_0's, or None before one."""
        last = self._last_tick('monitor', control_hz)
        return None if last is None else {'resume_after_tick': max(last - 1, 0)}

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def in_state(self, state: int) -> list[int]:
        """Robots whose last status had ``state`` (a RobotStatus.STATE_*)."""
        return [i for i, s in self._state.items() if s == state]

    def ready(self) -> list[int]:
        """Robots that report ``STATE_READY`` (lock-step: they hold their inputs of t_0)."""
        return self.in_state(codes.STATE_READY)

    def unsubscribed_topics(self, node_name: str, topics: list[str]) -> list[str]:
        """Of ``topics``, those that node ``node_name`` has not subscribed to yet."""
        return [t for t in topics if not any(
            info.node_name == node_name for info in self._node.get_subscriptions_info_by_topic(t))]

    def send_start(self) -> None:
        """Let the leader start (it also waits for every robot's first status)."""
        self._start_pub.publish(Empty())

    def send_outages(self, nodes) -> None:
        """The nodes down until restarted (``/formation/outages``, transient local)."""
        if self._outages_pub is None:
            # Every update in the writer's history (a restarted recorder records each); the nodes' readers
            # keep the last one (LATCHED_QOS).
            self._outages_pub = self._node.create_publisher(Outages, names.OUTAGES, LOCKSTEP_QOS)
        msg = Outages()
        conv.set_header(msg.header, Time(nanoseconds=time.time_ns()).to_msg())
        msg.nodes = sorted(str(n) for n in nodes)
        self._outages_pub.publish(msg)

    def monitor_ready(self) -> bool:
        """The monitor has published a formation status with a known class."""
        return self.latest_status is not None and self.latest_status.graph_class != codes.CLASS_UNKNOWN

    def reporting(self) -> list[int]:
        """Robots heard from (any state)."""
        return [i for i, s in self._state.items() if s >= 0]

    def graph_topics(self) -> list[str]:
        """Every topic the run's graph always has (a robot's optional reference, a copy of its
        status's, is not one): the shared nodes', each robot's and, with hosted robots, the batches."""
        topics = [names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS]
        if self._hosted:
            topics += [names.NEIGHBOUR_SETS, names.ROBOT_STATES]
        for robot_id in self._robot_ids:
            topics += names.robot_topics(robot_id, hosted=robot_id in self._hosted)
        return topics

    def unrecorded_topics(self, recorder_name: str = 'recorder') -> list[str]:
        """Graph topics (:meth:`graph_topics`) the recorder has not subscribed to yet."""
        return self.unsubscribed_topics(recorder_name, self.graph_topics())

    def spin(self, timeout: float, drain: int = 1000) -> None:
        """Handle what arrives within ``timeout`` [s], then everything already queued (up to ``drain``
        messages): one message per wake would leave the watcher behind its queues (WATCH_QOS keeps
        10), and a restarted robot would resume from a status several ticks old."""
        self._executor.spin_once(timeout_sec=timeout)
        for _ in range(drain):
            taken = self._taken
            self._executor.spin_once(timeout_sec=0.0)
            if self._taken == taken:
                break

    def not_tracking(self) -> list[int]:
        return [i for i, s in self._state.items() if s != codes.STATE_TRACKING]

    def all_tracking(self) -> bool:
        return not self.not_tracking()

    def progress_line(self, origin_ns: int | None = None) -> str:
        """The latest formation status in one line, on the graph's clock: its header stamp from
        ``origin_ns`` (lock-step: 0, sim time; default: the leader's first running state)."""
        st = self.latest_status
        if st is None:
            return 'no formation status yet'
        cls = codes.class_label(st.graph_class)
        origin = self.leader_start_ns if origin_ns is None else origin_ns
        at = '' if origin is None else f'at t = {(conv.stamp_nanoseconds(st.header.stamp) - origin) * 1e-9:.2f} s: '
        return (f'{at}s0={st.s0:.2f}  F(ref)={st.formation_value_reference:.3g} m^4  F(true)={st.formation_value_true:.3g} m^4  '
                f'class={cls}  pairs sensed {st.formation_pairs_sensed}/{st.formation_pairs}')

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)


#: Statuses kept per robot for a restart (a robot_host resumes its robots at a common tick).
RECENT_STATUSES = 4


def common_resume_tick(ticks: list[list[int]]) -> int | None:
    """The tick robots resume together (:meth:`GraphWatcher.resume_tick`) from the ticks of each
    one's last statuses (oldest first): the tick before the earliest last one when every robot has
    its status of it, else the earliest last one; None for no robot."""
    if not ticks:
        return None
    earliest = min(t[-1] for t in ticks)
    return earliest - 1 if all(earliest - 1 in t for t in ticks) else earliest


def _tick(stamp_ns: int, control_hz: float) -> int:
    """The lock-step tick of a stamp [ns]."""
    return round(stamp_ns * control_hz * 1e-9)
