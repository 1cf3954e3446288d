"""The virtual leader: x0 = p0(s0) with s0 driven by eq. (9) from the robots' tracking errors.

Subscribes to every robot's ``status`` (rho_i) and publishes ``/formation/leader`` at the
scenario's ``leader_hz``: s0, ds0/dt = c0 / |p0'(s0)| exp(-alpha0 rho_a), rho_a = sum rho_i
(eq. 8), x0 and its velocity.

Start and stale policy. The leader does not move, and says ``running = false``, until every
robot has reported once and, with ``start_on_command:=true``, until a ``std_msgs/Empty`` arrives
on ``/formation/start`` (the runner sends it once the recorder hears every topic; by hand:
``ros2 topic pub --once /formation/start std_msgs/msg/Empty``). Robots hold until it runs, so a
run starts from the scenario's initial state however long the processes take to come up. A robot whose
status is older than ``stale_timeout`` keeps contributing its last reported rho_i to rho_a, so
the leader neither runs away from a lost robot nor stops dead, and is listed in
``stale_robot_ids`` (and warned about, throttled). Statuses from an unknown robot id, for
another robot's namespace, or with non-finite values are dropped and counted.
"""

from __future__ import annotations

import numpy as np
from formation_msgs.msg import LeaderState, RobotStatus
from std_msgs.msg import Empty
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.paths import advance_leader, leader_rate, leader_velocity
from formation_core.scenario import load_scenario
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.node_main import ParameterReader, main_for
from formation_ros.qos import LATCHED_QOS, STREAM_QOS


class LeaderNode(Node):
    def __init__(self) -> None:
        super().__init__('leader')
        p = ParameterReader(self)
        scenario_file = p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: path, c0, alpha0, robots')
        self._started = not p.get('start_on_command', False,
                                   'wait for std_msgs/Empty on /formation/start before moving')
        self.scenario = sc = load_scenario(scenario_file)
        self._lead = sc.leader
        self._ids = sc.ids
        self._rho = np.full(sc.size, np.nan)          # last rho_i per robot [m]
        self._seen = np.full(sc.size, -np.inf)        # receive time [s]
        self._dropped = 0
        self._s0 = float(sc.leader.s0_initial)
        self._last_ns: int | None = None
        self._period = 1.0 / sc.rates.leader_hz
        self._pub = self.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
        for k, robot_id in enumerate(self._ids):
            self.create_subscription(RobotStatus, names.robot_topic(robot_id, names.STATUS),
                                     lambda msg, k=k: self._on_status(k, msg), STREAM_QOS)
        self.create_subscription(Empty, names.START, self._on_start, LATCHED_QOS)
        self.create_timer(self._period, self._tick)
        self.get_logger().info(
            f'leader on {type(sc.leader.path).__name__} from s0={self._s0}, c0={sc.leader.c0} m/s, '
            f'alpha0={sc.leader.alpha0}/m, {sc.size} robots, {sc.rates.leader_hz} Hz, stale after {sc.stale_timeout} s')

    def _on_start(self, _msg: Empty) -> None:
        if not self._started:
            self.get_logger().info('start command received')
        self._started = True

    def _on_status(self, k: int, msg: RobotStatus) -> None:
        try:
            if msg.robot_id != self._ids[k]:
                raise conv.BadMessage(f'robot_id {msg.robot_id} published on robot {self._ids[k]}\'s status topic')
            conv.check_frame(msg.header)
            conv.check_finite('tracking_error', np.array([msg.tracking_error]))
        except conv.BadMessage as exc:
            self._dropped += 1
            self.get_logger().warn(f'dropped status ({self._dropped} so far): {exc}', throttle_duration_sec=5.0)
            return
        self._rho[k] = msg.tracking_error
        self._seen[k] = self.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        dt = 0.0 if self._last_ns is None else (now.nanoseconds - self._last_ns) * 1e-9
        self._last_ns = now.nanoseconds
        all_reported = bool(np.all(np.isfinite(self._rho))) and self._started
        stale = (t - self._seen) > self.scenario.stale_timeout
        rho_a = float(np.nansum(self._rho))
        lead = self._lead
        rate = leader_rate(lead.path, self._s0, rho_a, lead.c0, lead.alpha0) if all_reported else 0.0
        if all_reported and dt > 0.0:
            self._s0 = advance_leader(lead.path, self._s0, rho_a, lead.c0, lead.alpha0, min(dt, 2.0 * self._period))
            rate = leader_rate(lead.path, self._s0, rho_a, lead.c0, lead.alpha0)
        if np.any(stale & np.isfinite(self._rho)):
            self.get_logger().warn(f'stale robots {self._ids[stale].tolist()}: using their last rho_i',
                                   throttle_duration_sec=5.0)
        msg = LeaderState()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = names.WORLD_FRAME
        msg.s0 = self._s0
        msg.s0_rate = rate
        msg.rho_a = rho_a
        msg.running = all_reported
        msg.position = conv.point(lead.path.position(self._s0))
        msg.velocity = conv.vector3(leader_velocity(lead.path, self._s0, rate))
        msg.robots_reporting = int(np.sum(~stale))
        msg.stale_robot_ids = self._ids[stale].astype(np.uint32).tolist()
        self._pub.publish(msg)


main = main_for(LeaderNode, 'leader')
