"""The robot agent node: one robot's coordination (eqs. 4-7) and its plant, over ROS.

Subscribes ``neighbours`` (formation_msgs/NeighbourSet) and ``/formation/leader``
(formation_msgs/LeaderState), for an external base also ``odom`` (nav_msgs/Odometry) or
``mocap_pose`` (geometry_msgs/PoseStamped); publishes ``pose`` (geometry_msgs/PoseStamped [m;
world]), ``status`` (formation_msgs/RobotStatus), with ``publish_reference`` also ``reference``
(PoseStamped [m; world]) and, for an external base, ``cmd_vel`` (geometry_msgs/Twist, body frame).
A robot in a ``robot_host`` has no ``pose`` topic: the host sends its pose in ``/formation/robot_states``.

The node only holds the publishers, subscriptions and timers: each callback validates its message
and hands it to :class:`robot_agent.robot.Robot` (the base, the schedule, the stale/hold rule and
the step, without ROS), whose :class:`~robot_agent.robot.Report` it publishes. docs/design.md,
"The robot agent node", has the design.
"""

from __future__ import annotations

from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.time import Time

from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.messages import fill_pose_stamped
from formation_ros.node_main import DropCounter, LogThrottle, ParameterReader, main_for
from formation_ros.lockstep import StallWatch
from formation_ros.qos import COMMAND_QOS, input_qos, stream_qos
from formation_ros.subscriptions import renew_if_stalled

from .parameters import read_config
from .robot import Report, Robot
from .schedule import STEP

CMD_VEL = 'cmd_vel'        # geometry_msgs/Twist, body frame (REP-103); relative, remappable
# A base's odometry may be published best effort or reliable: a best-effort subscription hears both.
EXTERNAL_POSE_QOS = qos_profile_sensor_data


class RobotAgentNode(Node):
    """One robot. ``hosted``: a :mod:`robot_agent.host` node takes its neighbour set and leader
    state, drives its :attr:`robot` and sends its poses; this node then has no input subscription,
    no timer and no pose publisher."""

    def __init__(self, node_name: str = 'robot_agent', *, hosted: bool = False, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self.drops = DropCounter(self, cfg.resume_dropped_messages)   # invalid inputs, reported in every status
        self._throttle = LogThrottle()
        self.robot = Robot(cfg, clock=lambda: self.get_clock().now().nanoseconds, warn=self._warn)
        self._lockstep = cfg.clock_mode == 'lockstep'
        qos, inputs = stream_qos(cfg.clock_mode), input_qos(cfg.clock_mode)
        self._pose_pub = None if hosted else self.create_publisher(PoseStamped, names.POSE, qos)
        self._status_pub = self.create_publisher(RobotStatus, names.STATUS, qos)
        # The reference (for RViz) only with publish_reference: the status carries it anyway.
        self._ref_pub = self.create_publisher(PoseStamped, names.REFERENCE, qos) if cfg.publish_reference else None
        self._neighbours_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()   # wall time
        self._out = _Outputs()
        if not hosted:
            self.create_subscription(NeighbourSet, names.NEIGHBOURS, self._on_neighbours, inputs)
            self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, inputs)
        self._cmd_pub = None
        if cfg.external:
            # Lock-step (a physics world): every tick's command and odometry, none overwritten.
            self._cmd_pub = self.create_publisher(Twist, CMD_VEL, qos if self._lockstep else COMMAND_QOS)
            pose_qos = inputs if self._lockstep else EXTERNAL_POSE_QOS
            if hosted:
                pass                                 # the host takes the base's poses (robot_agent.host)
            elif cfg.pose_source == 'odometry':
                self.create_subscription(Odometry, cfg.pose_topic, self._on_odometry, pose_qos)
            else:
                self.create_subscription(PoseStamped, cfg.pose_topic, self._on_mocap_pose, pose_qos)
        self._timer = self._hello = None
        if self._lockstep:
            # Until the first step the robot announces its state of t_0 every 0.5 s of wall time (so
            # that every node, whenever it matched, hears it): WAITING, then READY with its inputs of t_0.
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self._hello = self.create_timer(0.5, self._announce, clock=wall)
            if cfg.resume_tick >= 0 and not hosted:   # restarted: inputs silent after a late match are read again
                stall = StallWatch()
                self.create_timer(0.5, lambda: self._check_stall(stall, wall), clock=wall)
        elif not hosted:
            self._timer = self.create_timer(self.robot.schedule.timer_period_ns * 1e-9, self._on_timer)
        self.get_logger().info(f'robot {cfg.robot_id}: {cfg.summary()}, '
                               + ('lock-step ticks' if self._lockstep else
                                  f'wall time (steps on its {cfg.step_trigger}), stale after {cfg.stale_timeout} s')
                               + (', reference published' if cfg.publish_reference else ''))

    def _warn(self, key: str, text: str) -> None:
        if self._throttle.due(key):
            self.get_logger().warn(text)

    # -- inputs: validate, hand over ------------------------------------------------------------
    def _on_neighbours(self, msg: NeighbourSet) -> None:
        try:
            ids, positions, stamps = conv.neighbour_arrays(msg, expected_observer=self.config.robot_id)
            if self._lockstep:
                self.robot.take_lockstep_neighbours(msg.header.stamp, ids, positions, stamps)
            else:
                now_ns = self.get_clock().now().nanoseconds
                stamp = self._neighbours_stamp.admit(msg.header.stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('neighbour set', exc)
            return
        if self._lockstep:
            self._run_lockstep()
        elif self.robot.take_neighbours(now_ns, stamp, ids, positions, stamps):
            self.publish(self.robot.wall_tick(now_ns))

    def _on_leader(self, msg: LeaderState) -> None:
        try:
            _, _, x0, v0 = conv.leader_arrays(msg)
            if self._lockstep:
                self.robot.take_lockstep_leader(msg.header.stamp, x0, msg.running)
            else:
                now_ns = self.get_clock().now().nanoseconds
                stamp = self._leader_stamp.admit(msg.header.stamp, now_ns * 1e-9)
                self.robot.take_leader(now_ns, stamp, x0, v0, msg.running)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        if self._lockstep:
            self._run_lockstep()

    def _on_odometry(self, msg: Odometry) -> None:
        if self.take_external_pose(msg.header, msg.pose.pose, 'odometry') and self._lockstep:
            self._run_lockstep()

    def _on_mocap_pose(self, msg: PoseStamped) -> None:
        if self.take_external_pose(msg.header, msg.pose, 'mocap pose') and self._lockstep:
            self._run_lockstep()

    def take_external_pose(self, header, pose, what: str) -> bool:
        """An external base's pose (an Odometry's or PoseStamped's ``header`` and ``pose``): validated
        into the base (False, counted as dropped, if it breaks a rule); in lock-step the pose of a
        tick, whose report it publishes if the robot was waiting for it."""
        p, q, stamp = pose.position, pose.orientation, header.stamp
        try:
            self.robot.base.take_pose(self.get_clock().now().nanoseconds, header.frame_id, stamp,
                                      not (stamp.sec or stamp.nanosec), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
            report = self.robot.take_lockstep_pose(stamp) if self._lockstep else None
        except conv.BadMessage as exc:
            self.drops(what, exc)
            return False
        if report is not None:
            self.publish(report)
        return True

    # -- ticks ------------------------------------------------------------------------------------
    def _run_lockstep(self) -> None:
        robot = self.robot
        while robot.lockstep_due:
            inputs, stamps = robot.lockstep_begin()
            self.publish(robot.lockstep_end(inputs, stamps, robot.step(*inputs)))

    def _check_stall(self, stall: StallWatch, wall: Clock) -> None:
        renew_if_stalled(self, stall, wall.now().nanoseconds * 1e-9, self.robot.inbox.k)

    def _announce(self) -> None:
        report = self.robot.announce()
        if report is None:
            self._hello.cancel()
        else:
            self.publish(report)

    def _on_timer(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        action, report = self.robot.on_timer(now_ns)
        if action == STEP:
            report = self.robot.wall_tick(now_ns)
        if report is not None:
            self.publish(report)

    # -- outputs ------------------------------------------------------------------------------------
    def publish(self, report: Report) -> None:
        """Send what ``report`` holds: the pose (not hosted), the reference (``publish_reference``) and the status,
        then the base's command; re-arm the timer as it asks. Each topic has one message object,
        filled anew every time (a publish converts the message before it returns)."""
        out = self._out
        stamp = out.stamp
        stamp.sec, stamp.nanosec = divmod(report.stamp_ns, 1_000_000_000)
        if report.pose is not None and self._pose_pub is not None:
            pose = report.pose
            self._pose_pub.publish(fill_pose_stamped(out.pose, pose.position,
                                                     stamp if pose.stamp is None else pose.stamp, yaw=pose.heading))
        if report.status:
            if self._ref_pub is not None:
                self._ref_pub.publish(fill_pose_stamped(out.reference, report.reference, stamp))
            self._status_pub.publish(self.fill_status(out.status, report, stamp))
        if report.command is not None:
            cmd = out.command
            cmd.linear.x, cmd.linear.y, cmd.linear.z, cmd.angular.z = report.command
            self._cmd_pub.publish(cmd)
        if report.timer_ns is not None and self._timer is not None:
            if self._timer.timer_period_ns != report.timer_ns:
                self._timer.timer_period_ns = report.timer_ns
            self._timer.reset()

    def fill_status(self, status: RobotStatus, report: Report, stamp) -> RobotStatus:
        """``status`` (every field set) as the RobotStatus of ``report``, stamped ``stamp``."""
        conv.set_header(status.header, stamp)
        status.robot_id = self.config.robot_id
        status.partners_total = len(self.config.partner_ids)
        status.dropped_messages = self.drops.count
        step = report.step
        if step is not None:
            status.s_rate = float(step.s_rate[0])
            status.gradient_norm = float(step.gradient_norm[0])
            status.local_formation_value = float(step.value[0])
            status.partners_sensed = int(step.partners_sensed[0])
            status.step_limited = bool(step.limited[0])
            status.path_advance = float(step.path_advance[0])
        else:
            status.s_rate = status.gradient_norm = status.local_formation_value = status.path_advance = 0.0
            status.partners_sensed, status.step_limited = 0, False
        if report.s_rate is not None:
            status.s_rate = report.s_rate
        status.state = report.state
        status.tracking_error = float(report.tracking_error)
        status.sensed_pose_age = float(report.sensed_pose_age)
        status.safety_active = bool(report.safety_active)
        status.closest_sensed_distance = float(report.closest_sensed)
        status.safety_infeasible_ticks = int(report.safety_infeasible)
        status.plant_state = [] if report.plant_state is None else [float(v) for v in report.plant_state]
        conv.set_xyz(status.position, report.position)
        conv.set_xyz(status.reference, report.reference)
        conv.set_xyz(status.reference_relative, report.reference_relative)
        return status


class _Outputs:
    """The node's outgoing message objects, one per topic, and the stamp they share."""

    def __init__(self) -> None:
        self.stamp = Time().to_msg()
        self.pose, self.reference, self.status, self.command = PoseStamped(), PoseStamped(), RobotStatus(), Twist()


main = main_for(RobotAgentNode, 'robot_agent')
