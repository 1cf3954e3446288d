"""The formation monitor: publishes ``/formation/status`` at the scenario's ``monitor_hz``.

F of the references (x~_id as each robot reports it: Theorem 2.1's quantity), F of the true
positions (relative to the x0 each robot used at that instant), and the class and components of the sensing digraph
(:func:`formation_core.sensing.classify`). Until every robot has reported and the sensor
simulator has seen every robot once, the class is ``CLASS_UNKNOWN``; afterwards a robot whose
pose goes stale is unsensed, hence isolated in the digraph. Messages with unknown robot ids or non-finite values are dropped
and counted.

Lock-step (``clock_mode:=lockstep``): each status describes one tick. The monitor's instants are
the ticks k_j = round(j control_hz / monitor_hz), j = 0, 1, ... (each tick once); it publishes
the state of tick k_j, stamped t_k, as soon as it holds every robot's status, the sensing graph
and the leader state of that tick (never a mix of ticks), every instant in order: a busy monitor
is late, never missing a sample (a timer on the sim clock would fire once for several skipped
periods). A restarted monitor (``resume_after_tick``) publishes the instants after its last one,
from the inputs' history (every lock-step stream is transient local).
"""

from __future__ import annotations

import numpy as np
from formation_msgs.msg import FormationStatus, LeaderState, SensingGraph
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.formation import formation_value
from formation_core.sensing import classify, mutually_sensed_pairs, strong_components, weak_components
from formation_ros import codes
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.lockstep import StallWatch, TickInbox, Ticks
from formation_ros.node_main import DropCounter, ParameterReader, main_for
from formation_ros.qos import input_qos, stream_qos
from formation_ros.subscriptions import StatusInputs, renew_if_stalled, robot_states_subscription

from .config import MonitorConfig


def read_config(p: ParameterReader) -> MonitorConfig:
    """Declare the monitor's parameters and build its config."""
    return MonitorConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: robots and formation'),
        clock_mode=p.get('clock_mode', 'wall', "'wall' (latest inputs) or 'lockstep' (one tick at a time)"),
        hosted_ids=p.optional_array('hosted_robot_ids', Parameter.Type.INTEGER_ARRAY,
                                    "robots a robot_host steps, whose statuses come on "
                                    "/formation/robot_states instead of their own status topics"),
        resume_after_tick=p.get('resume_after_tick', -1, "lockstep: a restarted monitor's last published tick; "
                                'it publishes the instants after it (the runner sets it, docs/faults.md)', low=-1),
    )


class MonitorNode(Node):
    """The formation monitor (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('monitor', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self._clock_mode = cfg.clock_mode
        self.scenario = sc = cfg.scenario
        self._ids = sc.ids
        m = sc.size
        self._ref_tilde = np.full((m, 3), np.nan)
        self._position = np.full((m, 3), np.nan)     # x~_i, true positions in the leader frame [m]
        self._seen = np.full(m, -np.inf)
        self._adjacency: np.ndarray | None = None
        self._x0: np.ndarray | None = None
        self._s0 = float('nan')
        self.drops = DropCounter(self)
        self._status_stamps = [conv.StampGuard() for _ in range(m)]   # wall time: per robot
        self._graph_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()
        self._lockstep = self._clock_mode == 'lockstep'
        if self._lockstep:
            self._ticks = Ticks(sc.rates.control_hz)
            self._inbox = TickInbox(m)                 # tick -> robot -> (x~_id, x~_i)
            self._graphs: dict[int, np.ndarray] = {}   # tick -> adjacency
            self._leaders: dict[int, tuple] = {}       # tick -> (s0, x0)
            self._instant = 0                          # j of the next monitor instant to publish
            while self._instant_tick(self._instant) <= cfg.resume_after_tick:   # restarted: after its last
                self._instant += 1
            self._tick0: FormationStatus | None = None # re-announced until the clock runs (late joiners)
            self._wall = Clock(clock_type=ClockType.STEADY_TIME)
            self._hello = self.create_timer(0.5, self._announce, clock=self._wall)
            if cfg.resume_after_tick >= 0:            # restarted: inputs silent after a late match are read again
                self._stall = StallWatch()
                self.create_timer(0.5, self._check_stall, clock=self._wall)
        qos = input_qos(self._clock_mode)
        self._pub = self.create_publisher(FormationStatus, names.FORMATION_STATUS, stream_qos(self._clock_mode))
        # A robot_host's robots report in its batch (robot_agent.host), the others on their own topics.
        hosted = cfg.hosted_ids
        # Every robot's status is cached as it comes (wall time: the newest); the tick uses them.
        StatusInputs(self, self._ids, self._take_status, self._drop, qos, hosted)
        if hosted:
            robot_states_subscription(self, self._ids, self._take_status, self._drop, self._clock_mode)
        self.create_subscription(SensingGraph, names.SENSING_GRAPH, self._on_graph, qos)
        self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, qos)
        if not self._lockstep:
            self.create_timer(1.0 / sc.rates.monitor_hz, self._tick)
        self.get_logger().info(f'monitoring {m} robots, {len(sc.formation.active_pairs())} formation pairs, '
                               f'{sc.rates.monitor_hz} Hz, ' + ('lock-step ticks' if self._lockstep else 'wall time'))

    def _drop(self, exc: Exception) -> None:
        self.drops('message', exc)

    def _admit(self, guard: conv.StampGuard, stamp) -> float | None:
        """Wall time: the receive time [s; the node's clock: now] of a message stamped ``stamp`` that
        ``guard`` admits, else None (dropped)."""
        now_ns = self.get_clock().now().nanoseconds
        try:
            guard.admit(stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self._drop(exc)
            return None
        return now_ns * 1e-9

    def _take_status(self, k: int, stamp, status: conv.StatusArrays, _heading: float = 0.0) -> None:
        # x~_id as reported, and the true position in the leader frame with the robot's own x0 of that instant.
        ref, pos = status.reference_relative, status.position_relative
        if status.state == codes.STATE_WAITING:
            return
        if self._lockstep:
            self._by_tick(stamp, lambda tick: self._inbox.put(tick, k, (ref, pos)))
            return
        now = self._admit(self._status_stamps[k], stamp)
        if now is None:
            return
        self._ref_tilde[k], self._position[k] = ref, pos
        self._seen[k] = now

    def _on_graph(self, msg: SensingGraph) -> None:
        try:
            conv.check_frame(msg.header)
            adj = conv.graph_adjacency(msg, self._ids)
            _, positions, _ = conv.graph_positions(msg)
        except conv.BadMessage as exc:
            self._drop(exc)
            return
        if self._lockstep:
            self._by_tick(msg.header.stamp, lambda tick: self._graphs.__setitem__(tick, adj))
            return
        if self._admit(self._graph_stamp, msg.header.stamp) is None:
            return
        # Until the sensor has seen every robot once, missing robots are start-up, not isolation.
        if self._adjacency is not None or np.all(np.isfinite(positions)):
            self._adjacency = adj

    def _on_leader(self, msg: LeaderState) -> None:
        try:
            s0, _, x0, _ = conv.leader_arrays(msg)
        except conv.BadMessage as exc:
            self._drop(exc)
            return
        if self._lockstep:
            self._by_tick(msg.header.stamp, lambda tick: self._leaders.__setitem__(tick, (s0, x0)))
            return
        if self._admit(self._leader_stamp, msg.header.stamp) is None:
            return
        self._s0, self._x0 = s0, x0

    def _by_tick(self, stamp, put) -> None:
        """Lock-step: ``put(tick)`` an input whose stamp is a tick (others are not of this run) from the
        awaited instant's on (an earlier one, e.g. tick 0 announced again, is already published),
        then publish what is complete."""
        tick = self._ticks.index(stamp)
        if tick is not None and tick >= self._instant_tick(self._instant):
            put(tick)
            self._publish_pending()

    def _announce(self) -> None:
        if self.get_clock().now().nanoseconds > 0:
            self._hello.cancel()
        elif self._tick0 is not None:
            self._pub.publish(self._tick0)

    def _check_stall(self) -> None:
        renew_if_stalled(self, self._stall, self._wall.now().nanoseconds * 1e-9, self._instant, 'instant')

    def _instant_tick(self, j: int) -> int:
        """Lock-step: the tick of monitor instant j (the tick nearest to j / monitor_hz)."""
        return round(j * self._ticks.hz / self.scenario.rates.monitor_hz)

    def _publish_pending(self) -> None:
        """Lock-step: publish every awaited instant, in order, whose tick has all its inputs in."""
        while True:
            k = self._instant_tick(self._instant)
            if not (self._inbox.complete(k) and k in self._graphs and k in self._leaders):
                return
            for j, (ref, pos) in self._inbox.get(k).items():
                self._ref_tilde[j], self._position[j] = ref, pos
            self._adjacency = self._graphs[k]
            self._s0, self._x0 = self._leaders[k]
            self._seen[:] = self._ticks.time(k)
            while self._instant_tick(self._instant) <= k:  # a monitor faster than the ticks: each tick once
                self._instant += 1
            after = self._instant_tick(self._instant)
            self._inbox.drop_before(after)
            for store in (self._graphs, self._leaders):
                for old in [j for j in store if j < after]:
                    del store[old]
            msg = self._evaluate(self._ticks.stamp(k), self._ticks.time(k))
            if k == 0:
                self._tick0 = msg

    def _tick(self) -> None:
        """Wall time: the latest inputs, at the monitor's rate."""
        now = self.get_clock().now()
        self._evaluate(now.to_msg(), now.nanoseconds * 1e-9)

    def _evaluate(self, stamp, t: float) -> FormationStatus:
        form = self.scenario.formation
        msg = FormationStatus()
        conv.set_header(msg.header, stamp)
        msg.robot_ids = self._ids.astype(np.uint32).tolist()
        msg.formation_pairs = int(len(form.active_pairs()))
        msg.s0 = self._s0
        stale = (t - self._seen) > self.scenario.stale_timeout
        msg.stale_robot_ids = self._ids[stale].astype(np.uint32).tolist()
        ready = self._adjacency is not None and self._x0 is not None and bool(np.all(np.isfinite(self._ref_tilde)))
        if not ready:
            msg.graph_class = codes.CLASS_UNKNOWN
            msg.formation_value_reference = float('nan')
            msg.formation_value_true = float('nan')
        else:
            adj = self._adjacency
            msg.graph_class = int(classify(adj, form))
            msg.formation_value_reference = float(formation_value(self._ref_tilde, form))
            msg.formation_value_true = float(formation_value(self._position, form))
            msg.weak_component_count, weak = weak_components(adj)
            msg.strong_component_count, strong = strong_components(adj)
            msg.weak_component = weak.astype(np.uint32).tolist()
            msg.strong_component = strong.astype(np.uint32).tolist()
            msg.formation_pairs_sensed = int(np.sum(mutually_sensed_pairs(adj, form)))
        self._pub.publish(msg)
        return msg


main = main_for(MonitorNode, 'monitor')
