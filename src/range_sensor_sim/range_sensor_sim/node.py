"""The range-limited sensor simulator (Section 3's thresholding model).

Subscribes to every robot's true pose ``/robot_<id>/pose`` and, every tick, publishes to each
robot ``/robot_<id>/neighbours`` the robots within its range (``|x_i - x_j| <= delta_i``, the
observer's own range, so sensing is asymmetric), an empty set included, and the whole sensing
digraph on ``/formation/sensing_graph``. The robots a ``robot_host`` steps (``hosted_robot_ids``)
send their poses in its one ``/formation/robot_states`` and get their sets in one
``/formation/neighbour_sets`` (formation_msgs/NeighbourSets) instead: one topic per datum.
Distances are computed once per tick for all pairs with numpy
(:meth:`formation_core.sensor_models.SensorModel.sense`). A robot whose pose is older than
``stale_timeout_s`` (or never received) is neither sensed nor given neighbours. Poses that are
not finite or not in the world frame are dropped and counted.

Imperfect sensing (all optional; the defaults are the paper's ideal threshold), by
:class:`formation_core.sensor_models.SensorModel` with draws keyed by (``seed``, the round's
stamp, observer id, target id), :class:`formation_core.keyed_random.KeyedDraws`:
``noise_std_m`` + ``noise_std_per_m`` * range Gaussian noise per axis, a detection probability
falling linearly from ``detection_p_near`` to ``detection_p_far`` at delta_i, a field of view
``fov_rad`` around each robot's heading (the yaw of its pose), and a latency ``latency_s`` (the
world is sensed as it was that long ago). The published sensing graph is what was detected. The world is sensed in the scenario's
``dimension`` (2 or 3), so a lock-step sensor draws the batch simulator's numbers, and a
restarted one the numbers it would have drawn.

Clocks (``clock_mode``): ``wall`` senses the latest poses on a timer at ``rate_hz`` (its tick drives
the robots, which step when their set arrives; a tick waits up to a quarter period for the poses of
robots that have not sent one since the last sensing); poses are taken best effort, the latest
only (formation_ros.qos, ``LATEST_QOS``), each cached by its callback;
``lockstep`` senses tick k once it holds every robot's pose stamped t_k (robots in
``robot_ids`` order, the scenario's; a robot_host's come in its one ``/formation/robot_states``
per tick), and publishes every neighbour set and the graph stamped t_k. On both clocks every
robot's set goes out every tick, an empty one too. A robot whose pose of
t_k has not come within ``step_timeout_s`` of wall time is left out of tick k (unsensed, its row of
``positions`` NaN in the graph) and the tick is logged as not lock-step. Until the run starts,
tick 0's output is re-sent (not re-drawn) whenever a robot
re-announces its pose of t_0, so that late-matched robots get it.
"""

from __future__ import annotations

import math

import numpy as np
from formation_msgs.msg import NeighbourSet, NeighbourSets, SensingGraph
from formation_msgs.msg import Outages as OutagesMsg
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.sensor_models import SensingStage
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.lockstep import Outages, StallWatch, TickInbox, Ticks
from formation_ros.node_main import DropCounter, ParameterReader, main_for
from formation_ros.qos import LATCHED_QOS, input_qos, stream_qos
from formation_ros.subscriptions import renew_if_stalled, robot_states_subscription

from .config import SensorConfig, sensor_model

#: Wall time: how long a tick waits for the rest of a round of poses [control periods] (at most).
ROUND_WAIT_PERIODS = 0.25


def read_config(p: ParameterReader) -> SensorConfig:
    """Declare the sensor simulator's parameters and build its config."""
    T = Parameter.Type
    return SensorConfig(
        robot_ids=p.get('robot_ids', T.INTEGER_ARRAY, 'ids of the robots to sense (the scenario\'s order)'),
        sensing_ranges=p.get('sensing_ranges_m', T.DOUBLE_ARRAY, 'delta_i per robot, in robot_ids order [m]'),
        rate_hz=p.get('rate_hz', 20.0, 'sensing rate (lockstep: the tick rate, control_hz) [Hz]', low=0.0),
        stale_timeout_s=p.get('stale_timeout_s', 1.0, 'poses older than this are not sensed [s]', low=0.0),
        model=sensor_model(
            noise_std_m=p.get('noise_std_m', 0.0, 'position noise std per axis at zero range [m]', low=0.0),
            noise_std_per_m=p.get('noise_std_per_m', 0.0, 'additional noise std per metre of range [m/m]', low=0.0),
            detection_p_near=p.get('detection_p_near', 1.0, 'detection probability at zero range [1]',
                                   low=0.0, high=1.0),
            detection_p_far=p.get('detection_p_far', 1.0, 'detection probability at the sensing range [1]',
                                  low=0.0, high=1.0),
            fov_rad=p.get('fov_rad', 2.0 * math.pi, 'field of view around the heading, (0, 2 pi] [rad]',
                          low=0.0, high=2.0 * math.pi),
            latency_s=p.get('latency_s', 0.0, 'the world is sensed as it was this long ago [s]', low=0.0)),
        seed=p.get('seed', 0, 'seed of the sensor noise and detection draws (each keyed by seed, stamp, observer '
                   'and target: formation_core.keyed_random)', low=0),
        dimension=p.get('dimension', 3, 'n: the world is sensed in R^n (2 or 3; noise is drawn per axis)',
                        low=2, high=3),
        clock_mode=p.get('clock_mode', 'wall', "'wall' (timer, latest poses) or 'lockstep' (tick by tick)"),
        step_timeout_s=p.get('step_timeout_s', 5.0,
                             "lockstep: wall time to wait for a tick's poses before leaving robots out [s]", low=0.0),
        hosted_ids=p.optional_array('hosted_robot_ids', T.INTEGER_ARRAY,
                                    'robots a robot_host steps (their poses come on /formation/robot_states)'),
        resume_tick=p.get('resume_tick', 0, "lockstep: a restarted sensor's first tick to sense (the one after its "
                          'last sensing graph; the runner sets it, docs/faults.md)', low=0),
    )


class RangeSensorSimNode(Node):
    """The sensor simulator (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('range_sensor_sim', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self._model = cfg.model
        self._stale = cfg.stale_timeout_s
        self._dimension = cfg.dimension
        self._clock_mode = cfg.clock_mode
        self._step_timeout = cfg.step_timeout_s
        rate, seed = cfg.rate_hz, cfg.seed
        # Robots in the given order (the scenario's); their ids key the draws.
        self._ids = cfg.ids
        self._ranges = cfg.ranges
        m = len(self._ids)
        self._positions = np.full((m, 3), np.nan)     # latest pose per robot [m; world]
        self._stamps = np.full(m, -np.inf)            # receive time [s]
        self._headings = np.zeros(m)                  # yaw of each pose [rad; world]
        self._stage = SensingStage(self._model, self._ranges, seed, ids=self._ids)
        self._pose_stamps = np.zeros(m)               # each pose's own header stamp [s]
        self.drops = DropCounter(self)
        self._pose_guards = [conv.StampGuard() for _ in range(m)]   # wall time: per robot
        self._pubs = []                                # (robot index, its set's publisher) of robots not hosted
        qos, pose_qos = stream_qos(self._clock_mode), input_qos(self._clock_mode)
        # Lock-step: a robot_host's robots' poses come in its batch (robot_agent.host), the others' on their own topics.
        hosted = set(cfg.hosted_ids)
        for k, robot_id in enumerate(self._ids):
            if int(robot_id) not in hosted:
                self.create_subscription(PoseStamped, names.robot_topic(robot_id, names.POSE),
                                         lambda msg, k=k: self._on_pose(k, msg), pose_qos)
                self._pubs.append((k, self.create_publisher(NeighbourSet, names.robot_topic(robot_id, names.NEIGHBOURS),
                                                            qos)))
        self._graph_pub = self.create_publisher(SensingGraph, names.SENSING_GRAPH, qos)
        if hosted:
            robot_states_subscription(
                self, self._ids,
                lambda k, stamp, status, heading: self._take_pose(k, stamp, status.position, heading),
                lambda exc: self.drops('robot states', exc), self._clock_mode)
        # The hosted robots' sets in one message, for robot_host (one subscription per process).
        self._hosted_rows = np.flatnonzero(np.isin(self._ids, list(hosted)))
        self._sets_pub = self.create_publisher(NeighbourSets, names.NEIGHBOUR_SETS, qos) if hosted else None
        if self._clock_mode == 'lockstep':
            self._ticks = Ticks(rate)
            self._k = cfg.resume_tick                  # the next tick to sense
            self._inbox = TickInbox(m)
            # Restarted: the worlds of the ticks its latency reaches back to, from the poses' history.
            self._past = TickInbox(m)
            self._past_from = (max(0, cfg.resume_tick - math.ceil(cfg.model.latency * rate) - 1)
                               if cfg.resume_tick > 0 else None)
            self._waiting_since = None                 # wall time [s] the wait for tick k began
            self._tick0: list | None = None            # tick 0's messages, re-sent until the run starts
            self._last_resend = 0.0
            self._late_ticks = 0
            self._wall = Clock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(0.25, self._check_timeout, clock=self._wall)
            self._outages = Outages()
            self.create_subscription(OutagesMsg, names.OUTAGES, self._on_outages, LATCHED_QOS)
            self._stall = StallWatch() if cfg.resume_tick > 0 else None
        else:
            # Event-triggered robots publish their pose half a period after their step: a tick whose
            # round of poses is not complete waits for it, at most this long.
            self._round_wait = ROUND_WAIT_PERIODS / rate
            self._sensed_at = -math.inf               # receive-clock time [s] of the last sensing
            self._waiting = False
            self.create_timer(1.0 / rate, self._tick)
            self._wait_timer = self.create_timer(self._round_wait, self._on_wait, autostart=False)
        self.get_logger().info(f'sensing {m} robots {self._ids.tolist()} with ranges {self._ranges.tolist()} m '
                               f'at {rate} Hz ({self._clock_mode}'
                               + (f', {len(hosted)} hosted robots\' sets batched' if hosted else '') + '); '
                               + ('ideal threshold' if self._model.ideal else f'{self._model}'))

    def _drop(self, k: int, exc: Exception) -> None:
        self.drops(f'pose of robot {self._ids[k]}', exc)

    def _on_pose(self, k: int, msg: PoseStamped) -> None:
        """Robot ``ids[k]``'s pose (wall time: the newest is kept, received now)."""
        try:
            position = conv.pose_position(msg)
            heading = conv.yaw(msg.pose.orientation)
        except conv.BadMessage as exc:
            self._drop(k, exc)
            return
        self._take_pose(k, msg.header.stamp, position, heading)

    def _take_pose(self, k: int, stamp, position: np.ndarray, heading: float) -> None:
        """Robot ``ids[k]``'s validated pose stamped ``stamp``, from its topic or a robot_host's batch."""
        if self._clock_mode == 'lockstep':
            self._on_pose_lockstep(k, stamp, position, heading)
            return
        now_ns = self.get_clock().now().nanoseconds
        try:
            self._pose_stamps[k] = self._pose_guards[k].admit(stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self._drop(k, exc)
            return
        self._positions[k] = position
        self._headings[k] = heading
        self._stamps[k] = now_ns * 1e-9
        if self._waiting and self._round_complete(self._stamps[k]):
            self._sense_latest()

    # -- lock-step ------------------------------------------------------------------------------
    def _on_pose_lockstep(self, k: int, stamp, position: np.ndarray, heading: float) -> None:
        tick = self._ticks.index(stamp)
        if tick is None:
            self._drop(k, conv.BadMessage(f'header.stamp {conv.stamp_seconds(stamp):.9f} s is not a tick of '
                                          f'{self._ticks.hz} Hz'))
            return
        if tick < self._k:
            if self._past_from is not None and tick >= self._past_from:
                self._past.put(tick, k, (position, heading))
            if tick == 0 and self._tick0 is not None and self._k == 1:
                self._resend_tick0()                   # a robot still announces t_0: it may have missed it
            return
        if self._waiting_since is None:
            self._waiting_since = self._wall.now().nanoseconds * 1e-9
        self._inbox.put(tick, k, (position, heading))
        while self._inbox.complete(self._k):
            self._sense_tick(self._k)

    def _resend_tick0(self) -> None:
        now = self._wall.now().nanoseconds * 1e-9
        if now - self._last_resend >= 0.25:
            self._last_resend = now
            for pub, msg in self._tick0:
                pub.publish(msg)

    def _on_outages(self, msg: OutagesMsg) -> None:
        """Nodes down (the runner restarts them): wait for them; after a restart the wait counts from now."""
        if self._outages.update(msg.nodes) and self._waiting_since is not None:
            self._waiting_since = self._wall.now().nanoseconds * 1e-9

    def _check_timeout(self) -> None:
        """Leave out the robots whose pose of tick k is ``step_timeout_s`` late (not lock-step); while
        the runner reports a node down it waits (the timeout counts from the restart)."""
        now = self._wall.now().nanoseconds * 1e-9
        if self._stall is not None:
            renew_if_stalled(self, self._stall, now, self._k)
        if self._waiting_since is None or self._k == 0:
            return                                     # tick 0 waits for the start, however long
        if self._outages.holds():
            self._waiting_since = now
            return
        waited = now - self._waiting_since
        if waited > self._step_timeout:
            missing = [int(self._ids[j]) for j in self._inbox.missing(self._k)]
            self._late_ticks += 1
            self.get_logger().error(f'tick {self._k} (t = {self._ticks.time(self._k):.3f} s) not lock-step: no pose '
                                    f'of robots {missing} within {self._step_timeout} s; sensing without them '
                                    f'({self._late_ticks} such ticks so far)')
            self._sense_tick(self._k)

    def _world(self, inbox: TickInbox, tick: int) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's pose of ``tick`` in ``inbox``: ``(positions (m, 3) [m; world], NaN: none;
        headings (m,) [rad])``."""
        m = len(self._ids)
        positions, headings = np.full((m, 3), np.nan), np.zeros(m)
        for j, (pos, head) in inbox.get(tick).items():
            positions[j], headings[j] = pos, head
        return positions, headings

    def _remember_past(self, tick: int) -> None:
        """A restarted sensor, before its first tick: the worlds its latency reaches back to, as the
        sensor before it sensed them (the draws are keyed, so only the delay line holds state)."""
        n = self._dimension
        for j in range(self._past_from, tick):
            if self._past.complete(j):
                positions, headings = self._world(self._past, j)
                t_j = self._ticks.time(j)
                self._stage.remember(t_j, positions[:, :n], headings,
                                     (np.full(len(self._ids), t_j), np.isfinite(positions[:, 0]), positions.copy()))
        self._past_from = None
        self._past = TickInbox(len(self._ids))

    def _sense_tick(self, tick: int) -> None:
        if self._past_from is not None:
            self._remember_past(tick)
        m = len(self._ids)
        positions, headings = self._world(self._inbox, tick)
        t = self._ticks.time(tick)
        stamps = np.full(m, t)
        msgs = self._publish(self._ticks.stamp(tick), t, positions, headings, stamps, np.isfinite(positions[:, 0]))
        if tick == 0:
            self._tick0 = msgs
        self._inbox.drop_before(tick + 1)
        self._k = tick + 1
        self._waiting_since = self._wall.now().nanoseconds * 1e-9 if self._inbox.get(self._k) else None

    def _round_missing(self, t: float) -> np.ndarray:
        """Wall time: the robots (indices) with a fresh pose that have sent none since the last sensing."""
        return np.flatnonzero(((t - self._stamps) <= self._stale) & (self._stamps <= self._sensed_at))

    def _round_complete(self, t: float) -> bool:
        """Wall time: every robot with a fresh pose has sent one since the last sensing."""
        return self._round_missing(t).size == 0

    def _tick(self) -> None:
        """Wall time: sense now, or once the round of poses is complete (at most ``_round_wait`` later)."""
        t = self.get_clock().now().nanoseconds * 1e-9
        if not self._round_complete(t):
            self._waiting = True
            self._wait_timer.reset()
            return
        self._sense_latest(t)

    def _on_wait(self) -> None:
        """A waiting tick's wait is over: sense without the poses that did not come."""
        self._sense_latest()

    def _sense_latest(self, round_s: float | None = None) -> None:
        """Wall time: sense the latest fresh poses and publish, stamped now; the round of poses
        closes at ``round_s`` [s; the node's clock] (None: now)."""
        self._waiting = False
        self._wait_timer.cancel()
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        self._sensed_at = t if round_s is None else round_s
        fresh = (t - self._stamps) <= self._stale
        self._publish(now.to_msg(), t, np.where(fresh[:, None], self._positions, np.nan), self._headings,
                      self._pose_stamps, fresh)

    def _publish(self, stamp, t: float, positions: np.ndarray, headings: np.ndarray, pose_stamps: np.ndarray,
                 fresh: np.ndarray) -> list:
        """Sense the world of ``t`` (delayed by the latency) and publish every neighbour set, the
        batch and the graph; returns the ``(publisher, message)`` pairs sent."""
        n = self._dimension
        adj, sensed, (pose_stamps, fresh, known) = self._stage.sense(
            t, positions[:, :n], headings, (pose_stamps.copy(), fresh.copy(), positions.copy()),
            stamp_ns=int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        adj &= fresh[:, None] & fresh[None, :]
        dist = np.linalg.norm(sensed - known[:, None, :n], axis=2)   # measured ranges [m]
        if n < 3:
            sensed = np.concatenate([sensed, np.zeros(sensed.shape[:2] + (3 - n,))], axis=2)
        sent = []
        if self._sets_pub is not None:                 # the hosted robots' sets, for the robot_host
            sets = NeighbourSets()
            conv.fill_neighbour_sets(sets, stamp, self._ids, self._ranges, adj, sensed, dist, pose_stamps,
                                     self._hosted_rows)
            self._sets_pub.publish(sets)
            sent.append((self._sets_pub, sets))
        # Every set is built before the first goes out: a robot woken by its set then cannot hold up
        # the building of the sets after it, only their publishing.
        sets_of_robots = []
        for k, pub in self._pubs:
            cols = np.flatnonzero(adj[k])
            msg = NeighbourSet()
            conv.fill_neighbour_set(msg, stamp, self._ids[k], self._ranges[k], self._ids[cols], sensed[k, cols],
                                    dist[k, cols], pose_stamps[cols])
            sets_of_robots.append((pub, msg))
        for pub, msg in sets_of_robots:
            pub.publish(msg)
        sent += sets_of_robots
        graph = SensingGraph()
        conv.fill_sensing_graph(graph, stamp, self._ids, self._ranges, known, adj)
        self._graph_pub.publish(graph)
        sent.append((self._graph_pub, graph))
        return sent


main = main_for(RangeSensorSimNode, 'range_sensor_sim')
