"""The robot agent: one robot's coordination (eqs. 4-7, :func:`formation_core.agent.agent_step`) and its plant.

Subscribes ``neighbours`` (formation_msgs/NeighbourSet) and ``/formation/leader``
(formation_msgs/LeaderState), for an external base also ``odom`` (nav_msgs/Odometry) or
``mocap_pose`` (geometry_msgs/PoseStamped); publishes every control tick ``pose`` and
``reference`` (geometry_msgs/PoseStamped [m; world]), ``status`` (formation_msgs/RobotStatus) and,
for an external base, ``cmd_vel`` (geometry_msgs/Twist, body frame). Plants: the batch simulator's
(``plant_model``) or ``external``. Laws: ``gradient`` (Sec. 2) or ``social_potential`` (Sec. 3.3).
Clocks: ``wall`` (latest inputs, stale inputs: hold; the robot steps when its neighbour set
arrives, its timer a watchdog, and publishes its pose half a period later, just before the
sensor's next tick) or ``lockstep`` (tick k once the neighbour set of t_k and the leader state of
t_(k+1) are in). The design, the external-base conventions (REP-103, REP-105) and the stale policy
are in docs/design.md, "The robot agent node"; the wall-time data path in docs/qos.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from rclpy.qos import qos_profile_sensor_data

from formation_core.agent import AgentStep, Team, agent_step, make_team, motion_heading, tracking_error
from formation_core.plants import Unicycle
from formation_core.reference import path_rate
from formation_ros import conversions as conv
from formation_ros import levers, names
from formation_ros.lockstep import Ticks
from formation_ros.config import ConfigError
from formation_ros.demand import DemandWatch
from formation_ros.messages import fill_pose_stamped
from formation_ros.node_main import DropCounter, LogThrottle, ParameterReader, main_for
from formation_ros.polled import LatestSample, received_time
from formation_ros.qos import COMMAND_QOS, input_qos, stream_qos
from formation_ros.wire import Outgoing, wire_codec

from .config import RobotAgentConfig

# External base topics, relative (remappable): the common names of ROS mobile bases.
CMD_VEL = 'cmd_vel'        # geometry_msgs/Twist, body frame (REP-103)
ODOM = 'odom'              # nav_msgs/Odometry, header.frame_id = odom_frame (REP-105)
MOCAP_POSE = 'mocap_pose'  # geometry_msgs/PoseStamped, header.frame_id = odom_frame
# A base's odometry may be published best effort or reliable: a best-effort subscription hears both.
EXTERNAL_POSE_QOS = qos_profile_sensor_data
#: Wall time, event-triggered: a neighbour set steps the robot if its last step is this many control
#: periods old (an earlier one is kept for the next step); the watchdog steps it when no set came for
#: WATCHDOG_INTERVALS sensor intervals, then every period until a set comes.
MIN_STEP_PERIODS = 0.5
WATCHDOG_INTERVALS = 1.5


def team_of(configs: list[RobotAgentConfig], potentials: list) -> Team:
    """The coordination parameters of robots with these configs (and social potentials, None for
    the gradient law), one row each, for :func:`formation_core.agent.agent_step`; one robot's node
    and a host stepping many (:mod:`robot_agent.host`) build it alike. The robots share c."""
    return make_team([c.robot_id for c in configs], configs[0].path_rate_c, [c.alpha for c in configs],
                     [(c.partner_ids, c.partner_weights, c.partner_distances) for c in configs],
                     [c.leader_weight for c in configs], [c.leader_distance for c in configs],
                     [c.coordination_law for c in configs], list(potentials),
                     [max(c.sensing_range, 1e-9) for c in configs], [c.plant_model == 'perfect' for c in configs])


@dataclass
class WallTick:
    """A wall-time tick that steps: what :meth:`RobotAgentNode.wall_begin` found, for :meth:`~RobotAgentNode.wall_end`."""

    now: object                    # rclpy Time of the tick
    stamp: object                  # the same as a builtin_interfaces/Time
    t: float                       # the tick's time [s]
    status: RobotStatus            # filled up to the step fields
    position: np.ndarray           # (3,) x_i(t) [m; world]
    heading: float                 # [rad; world]
    pose_stamp: object             # the external pose's stamp, or None
    ref_world: np.ndarray          # (3,) x_id(t) [m; world]
    stamps: np.ndarray             # (J,) stamps of the sensed poses [s]
    defer_pose: bool               # the pose goes out later (event-triggered), not with the status
    step_inputs: tuple             # the arguments of RobotAgentNode._step


class RobotAgentNode(Node):
    """One robot; many may share a process (see :mod:`robot_agent.host`).

    ``shared_inputs``: the node makes no neighbour or leader subscription; its host feeds it and
    steps it. Wall time (no timer of its own either): :meth:`take_neighbours`, :meth:`take_leader`,
    :meth:`wall_begin`, :meth:`wall_end`, :meth:`publish_due_pose`. Lock-step:
    :meth:`take_lockstep_neighbours`, :meth:`take_lockstep_leader`, :attr:`lockstep_due`,
    :meth:`lockstep_begin`, :meth:`lockstep_end`.
    """

    def __init__(self, node_name: str = 'robot_agent', *, shared_inputs: bool = False, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = ParameterReader(self)
        T = Parameter.Type
        self.config = self._read_config(p, T)
        cfg = self.config
        self._planar = cfg.initial_position.shape[0] == 2
        self._heading = cfg.start_heading              # [rad; world] (a restarted robot: where it was)
        if cfg.external:
            self._plant = None
            self._controller = cfg.external_controller()
            self._external_pose = None                 # (receive_ns, stamp msg, position (3,) [m; world], yaw [rad])
            self._speed = 0.0                          # last commanded forward speed [m/s]
            origin = conv.to3(cfg.odom_origin)
            self._odom_origin = origin if not self._planar else np.array([origin[0], origin[1], 0.0])
        else:
            self._plant = cfg.plant()
            if isinstance(self._plant, Unicycle):
                self._state = self._plant.initial_state(cfg.start_position, cfg.start_heading)
            else:
                self._state = self._plant.initial_state(conv.to3(cfg.start_position))
        # x~_id (3,) [m; leader frame]: a restarted robot's own (docs/faults.md), else set on the first leader state.
        self._ref_tilde: np.ndarray | None = conv.to3(cfg.resume_reference) if cfg.resuming else None
        self._leader = None                            # (receive_ns, stamp_s, x0, v0, running)
        self._neighbours = None                        # (receive_ns, ids, positions, stamps_s)
        self._last_tick_ns: int | None = None
        self.drops = DropCounter(self)                 # invalid inputs, reported in every status
        self._warn = LogThrottle()                     # warnings a held tick would repeat
        self._neighbours_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()   # wall time
        self._period = 1.0 / cfg.control_rate_hz
        self._potential = cfg.potential() if cfg.coordination_law == 'social_potential' else None
        self._team = team_of([cfg], [self._potential])
        self._lockstep = cfg.clock_mode == 'lockstep'
        if self._lockstep and cfg.external:
            raise ConfigError("clock_mode 'lockstep' needs a simulated plant: an external base runs on wall time "
                              "(clock_mode:=wall)")
        qos, inputs = stream_qos(cfg.clock_mode), input_qos(cfg.clock_mode)
        self._shared_inputs = shared_inputs

        # One message each, filled anew for each publish; with the rosbags_wire lever (wall time)
        # rosbags' dataclasses, sent as their CDR (formation_ros.wire).
        pose_codec, set_codec = wire_codec(PoseStamped, cfg.clock_mode), wire_codec(NeighbourSet, cfg.clock_mode)
        self._ref_pub = self.create_publisher(PoseStamped, names.REFERENCE, qos)
        self._pose_out = Outgoing(self.create_publisher(PoseStamped, names.POSE, qos), PoseStamped, pose_codec)
        self._ref_out = Outgoing(self._ref_pub, PoseStamped, pose_codec)
        self._status_out = Outgoing(self.create_publisher(RobotStatus, names.STATUS, qos), RobotStatus,
                                    wire_codec(RobotStatus, cfg.clock_mode))
        # Wall time, one robot per process (the polled_leader lever): the newest leader state is
        # taken when the robot steps instead of waking the executor for each (formation_ros.polled).
        self._leader_input = None
        if not shared_inputs:
            if set_codec is None:
                self.create_subscription(NeighbourSet, names.NEIGHBOURS, self._on_neighbours, inputs)
            else:
                self._set_codec = set_codec
                self.create_subscription(NeighbourSet, names.NEIGHBOURS, self._on_serialized_neighbours, inputs,
                                         raw=True)
            if not self._lockstep and levers.enabled('polled_leader'):
                self._leader_input = LatestSample(self, LeaderState, names.LEADER_STATE, inputs)
            else:
                self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, inputs)
        if cfg.external:
            self._cmd_pub = self.create_publisher(Twist, CMD_VEL, COMMAND_QOS)
            if cfg.pose_source == 'odometry':
                self._pose_topic = self.create_subscription(Odometry, ODOM, self._on_odometry,
                                                            EXTERNAL_POSE_QOS).topic_name
            else:
                self._pose_topic = self.create_subscription(PoseStamped, MOCAP_POSE, self._on_mocap_pose,
                                                            EXTERNAL_POSE_QOS).topic_name
        if self._lockstep:
            self._init_lockstep()
        else:
            self._init_wall(own_timer=not shared_inputs)
        law = cfg.coordination_law
        if self._potential is not None:
            pot = self._potential
            law += (f' (spacing {pot.spacing} m, repulsion width {pot.repulsion_width} m, gain {pot.gain}, '
                    f'cut off at {cfg.sensing_range} m with taper {pot.taper}, leader gain {pot.leader_gain})')
        self.get_logger().info(
            f'robot {cfg.robot_id}: start {cfg.start_position.tolist()} m'
            + (f' (resumed: reference {list(cfg.resume_reference)} m in the leader frame)' if cfg.resuming else '')
            + f', {len(cfg.partner_ids)} partners '
            f'{cfg.partner_ids.tolist()}, law {law}, c={cfg.path_rate_c}/s alpha={cfg.alpha}/m, '
            f'plant {self._plant_summary()}, {cfg.control_rate_hz} Hz, '
            + ('lock-step ticks' if self._lockstep else f'wall time, stale after {cfg.stale_timeout} s'))

    def _plant_summary(self) -> str:
        cfg = self.config
        limits = f'k={cfg.tracking_gain}/s, vmax={cfg.max_speed} m/s'
        kind = cfg.external_kinematics if cfg.external else cfg.plant_model
        if kind == 'double_integrator':
            limits += f', k_d={cfg.damping}/s, amax={cfg.max_accel} m/s^2'
        elif kind == 'unicycle':
            limits += (f', look-ahead {cfg.look_ahead} m, amax={cfg.max_accel} m/s^2, '
                       f'max turn rate {cfg.max_turn_rate} rad/s')
        if not cfg.external:
            return f'{cfg.plant_model} ({limits}, heading {cfg.initial_heading} rad)'
        return (f'external {cfg.external_kinematics} base ({limits}): pose from {self._pose_topic} in frame '
                f'{cfg.odom_frame!r} at {list(cfg.odom_origin)} m, {cfg.odom_yaw} rad in the world, commands on '
                f'{self._cmd_pub.topic_name}')

    def _read_config(self, p: ParameterReader, T) -> RobotAgentConfig:
        return RobotAgentConfig(
            robot_id=p.get('robot_id', T.INTEGER, 'robot id i >= 0 (namespace /robot_<i>)'),
            initial_position=p.get('initial_position_m', T.DOUBLE_ARRAY, 'x_i(0), 2 or 3 numbers [m; world frame]'),
            control_rate_hz=p.get('control_rate_hz', 20.0, 'control tick rate [Hz]', low=0.0),
            path_rate_c=p.get('path_rate_c_per_s', 0.5, 'c of eq. (7): ds_i/dt = c exp(-alpha_i rho_i) [1/s]', low=0.0),
            alpha=p.get('alpha_per_m', 1.0, 'alpha_i of eq. (7) [1/m]', low=0.0),
            partner_ids=p.get('partner_ids', T.INTEGER_ARRAY, 'ids j of the formation pairs (i, j)'),
            partner_weights=p.get('partner_weights', T.DOUBLE_ARRAY, 'w_ij per partner (= 2 tau_ij of eq. 1) [1]'),
            partner_distances=p.get('partner_distances_m', T.DOUBLE_ARRAY, 'a_ij per partner [m]'),
            leader_weight=p.get('leader_weight', 0.0, 'w_i0 of the robot-to-leader term [1]', low=0.0),
            leader_distance=p.get('leader_distance_m', 0.0, 'a_i0, desired distance to the leader [m]', low=0.0),
            plant_model=p.get('plant_model', 'single_integrator',
                              "simulated robot 'single_integrator', 'double_integrator', 'unicycle' or 'perfect', "
                              "or 'external': drive a base over cmd_vel, its pose from odom or mocap_pose"),
            tracking_gain=p.get('tracking_gain_per_s', 2.0,
                                'tracking gain k [1/s]; the double integrator\'s natural frequency (k_p = k^2)', low=0.0),
            max_speed=p.get('max_speed_mps', 1.0, 'speed limit of the plant [m/s]', low=0.0),
            damping=p.get('damping_per_s', 4.0, 'double integrator: velocity gain k_d (2 k: critical) [1/s]', low=0.0),
            max_accel=p.get('max_accel_mps2', 2.0,
                            'double integrator: acceleration limit; unicycle: forward speed rate limit [m/s^2]', low=0.0),
            look_ahead=p.get('look_ahead_m', 0.2, 'unicycle: look-ahead distance L of the tracked point [m]', low=0.0),
            max_turn_rate=p.get('max_turn_rate_radps', 3.0, 'unicycle: yaw rate limit [rad/s]', low=0.0),
            initial_heading=p.get('initial_heading_rad', 0.0,
                                  'heading at the start [rad; world frame, about z] (simulated plants)'),
            pose_source=p.get('pose_source', 'odometry',
                              "external: 'odometry' (nav_msgs/Odometry on odom) or 'pose_stamped' "
                              '(geometry_msgs/PoseStamped on mocap_pose)'),
            external_kinematics=p.get('external_kinematics', 'unicycle',
                                      "external: 'unicycle' (differential drive: linear.x, angular.z) or "
                                      "'holonomic' (linear.x, linear.y)"),
            odom_frame=p.get('odom_frame', 'odom', 'external: frame id the incoming pose must have (REP-105)'),
            odom_origin=p.get('odom_origin_m', [0.0, 0.0],
                              "external: position of odom_frame's origin [m; world frame], 2 or 3 numbers"),
            odom_yaw=p.get('odom_yaw_rad', 0.0, "external: yaw of odom_frame in the world frame [rad]"),
            stale_timeout=p.get('stale_timeout_s', 1.0, 'inputs older than this are stale: hold still [s]', low=0.0),
            coordination_law=p.get('coordination_law', 'gradient',
                                   "'gradient' (descend the sensed terms of F, Sec. 2) or 'social_potential' "
                                   '(cut-off social potential over every sensed neighbour, Sec. 3.3)'),
            sensing_range=p.get('sensing_range_m', 0.0,
                                "delta_i, this robot's sensing range: the social potential's cut-off [m] "
                                "(> 0 for 'social_potential'; unused by 'gradient')", low=0.0),
            potential_spacing=p.get('potential_spacing_m', 1.0, 'social potential: pair equilibrium distance d [m]', low=0.0),
            potential_repulsion_width=p.get('potential_repulsion_width_m', 0.5,
                                            'social potential: width l of the Gaussian repulsion, >= d / 4 [m]', low=0.0),
            potential_gain=p.get('potential_gain', 1.0, 'social potential: energy gain k > 0 [1]', low=0.0),
            potential_taper=p.get('potential_taper', 0.2,
                                  'social potential: the cut-off tapers over [(1 - w) delta_i, delta_i], w in (0, 1) [1]', low=0.0, high=1.0),
            potential_leader_gain=p.get('potential_leader_gain', 0.0,
                                        'social potential: tether k0/2 |x~_id|^2 to the virtual leader, k0 >= 0 [1]', low=0.0),
            clock_mode=p.get('clock_mode', 'wall',
                             "'wall': step on a wall-time timer with the latest inputs; 'lockstep': step tick k "
                             'once the neighbour set of t_k and the leader state of t_(k+1) are in (README)'),
            resume_position=p.optional_array(
                'resume_position_m', T.DOUBLE_ARRAY, 'a restarted robot (wall time, simulated plant): its position, '
                '2 or 3 numbers as initial_position_m [m; world frame]; unset: initial_position_m (docs/faults.md)'),
            resume_reference=p.optional_array(
                'resume_reference_m', T.DOUBLE_ARRAY, "a restarted robot (wall time): its reference x~_id in the "
                "leader's frame [m; world axes, origin x0]; unset: the reference starts on the robot"),
            resume_heading=p.get('resume_heading_rad', 0.0,
                                 'a restarted robot with resume_position_m: its heading [rad; world frame, about z]'),
        )

    # -- inputs: validate, cache ------------------------------------------------------------
    def _on_neighbours(self, msg: NeighbourSet) -> None:
        try:
            ids, pos, stamps = conv.neighbour_arrays(msg, expected_observer=self.config.robot_id)
        except conv.BadMessage as exc:
            self.drops('neighbour set', exc)
            return
        if self._lockstep:
            self.take_lockstep_neighbours(msg.header.stamp, ids, pos, stamps)
            return
        now = self.get_clock().now()
        try:
            self._neighbours_stamp.admit(msg.header.stamp, now.nanoseconds * 1e-9)
        except conv.BadMessage as exc:
            self.drops('neighbour set', exc)
            return
        if self.take_neighbours(now.nanoseconds, ids, pos, stamps):
            self._tick(now)

    def _on_serialized_neighbours(self, data: bytes) -> None:
        """A neighbour set as CDR bytes (the rosbags_wire lever), decoded by rosbags."""
        try:
            msg = self._set_codec.decode(data)
        except ValueError as exc:
            self.drops('neighbour set', conv.BadMessage(str(exc)))
            return
        self._on_neighbours(msg)

    def _on_leader(self, msg: LeaderState, received_ns: int | None = None, now_ns: int | None = None) -> None:
        """A leader state, received at ``received_ns`` [ns; the node's clock] (None: now), taken at
        ``now_ns`` (None: the clock read now)."""
        try:
            _, _, x0, v0 = conv.leader_arrays(msg)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        if self._lockstep:
            self.take_lockstep_leader(msg.header.stamp, x0, msg.running)
            return
        now_ns = self.get_clock().now().nanoseconds if now_ns is None else now_ns
        try:
            stamp = self._leader_stamp.admit(msg.header.stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        self.take_leader(received_time(received_ns, now_ns), stamp, x0, v0, msg.running)

    def _poll_leader(self, now_ns: int) -> None:
        """Take the newest leader state from a polled subscription, if one came since the last tick
        (the tick at ``now_ns`` [ns; the node's clock])."""
        if self._leader_input is None:
            return
        try:
            sample = self._leader_input.take()
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        if sample is not None:
            self._on_leader(*sample, now_ns)

    def destroy_node(self) -> None:
        if self._leader_input is not None:
            self._leader_input.destroy()
        super().destroy_node()

    def _odom_to_world(self, position: np.ndarray, yaw: float) -> tuple[np.ndarray, float]:
        """A pose in ``odom_frame`` ``((3,) [m], yaw [rad])`` in the world frame (the static offset)."""
        c, s = math.cos(self.config.odom_yaw), math.sin(self.config.odom_yaw)
        world = self._odom_origin + np.array([c * position[0] - s * position[1], s * position[0] + c * position[1],
                                              0.0 if self._planar else position[2]])
        heading = math.remainder(self.config.odom_yaw + yaw, 2.0 * math.pi)
        return world, heading

    def _on_external_pose(self, header, pose, what: str) -> None:
        try:
            if header.frame_id != self.config.odom_frame:
                raise conv.BadMessage(f'header.frame_id must be {self.config.odom_frame!r} (odom_frame), '
                                      f'got {header.frame_id!r}')
            position = conv.check_finite('position', conv.from_point(pose.position))
            q = pose.orientation
            conv.check_finite('orientation', np.array([q.x, q.y, q.z, q.w]))
        except conv.BadMessage as exc:
            self.drops(what, exc)
            return
        world, heading = self._odom_to_world(position, conv.yaw(q))
        stamp = header.stamp if (header.stamp.sec or header.stamp.nanosec) else None
        self._external_pose = (self.get_clock().now().nanoseconds, stamp, world, heading)

    def _on_odometry(self, msg: Odometry) -> None:
        self._on_external_pose(msg.header, msg.pose.pose, 'odometry')

    def _on_mocap_pose(self, msg: PoseStamped) -> None:
        self._on_external_pose(msg.header, msg.pose, 'mocap pose')

    def _leader_at(self, t) -> np.ndarray:
        """x0 at time(s) ``t`` [s], ``(3,)`` or ``(K, 3)``, extrapolated from the latest leader state [m; world]."""
        _, stamp, x0, v0, _ = self._leader
        return x0 + v0 * (np.asarray(t, dtype=float) - stamp)[..., None]

    # -- the control tick -------------------------------------------------------------------
    def _current_pose(self, now_ns: int):
        """``(position (3,) [m; world], heading [rad], pose stamp or None)``, or None (external, no fresh pose)."""
        if not self.config.external:
            return conv.to3(self._plant.position(self._state)), self._heading, None
        if self._external_pose is None:
            if self._warn.due('first pose'):
                self.get_logger().warn(f'waiting for the first pose on {self._pose_topic}')
            return None
        received, stamp, position, heading = self._external_pose
        age = (now_ns - received) * 1e-9
        if age > self.config.stale_timeout:
            if self._warn.due('stale pose'):
                self.get_logger().warn(f'holding still: the pose on {self._pose_topic} is {age:.2f} s old (stale '
                                       f'after {self.config.stale_timeout} s)')
            return None
        return position, heading, stamp

    def _tick(self, now=None) -> None:
        """One wall-time tick at ``now`` (an rclpy Time; None: the clock's) on the latest inputs: a
        step, or hold when they are stale."""
        tick = self.wall_begin(self.get_clock().now() if now is None else now)
        if tick is not None:
            self.wall_end(tick, self._step(*tick.step_inputs))

    def wall_begin(self, now) -> WallTick | None:
        """The wall-time tick at ``now`` up to the step: the plant moved to ``now``, the state decided.

        A robot that does not step this tick (waiting for the leader, ready, holding on stale
        inputs, an external base without a fresh pose) publishes its status here and gets None;
        otherwise the tick is returned for :meth:`wall_end` with the step's inputs.
        """
        now_ns, stamp = now.nanoseconds, now.to_msg()
        self._poll_leader(now_ns)
        dt = self._period if self._last_tick_ns is None else min(2.0 * self._period, (now_ns - self._last_tick_ns) * 1e-9)
        self._last_tick_ns = now_ns
        self._move_plant_to(now_ns)
        defer_pose = self._event_triggered and not self._watchdog
        cfg = self.config
        status = self._new_status()
        pose = self._current_pose(now_ns)
        if pose is None:                                  # an external base without a fresh pose
            self._hold_base()
            if self._external_pose is not None and self._ref_tilde is not None and self._leader is not None:
                status.state = RobotStatus.STATE_HOLDING
                _, _, position, _ = self._external_pose
                ref_world = self._leader_at(now_ns * 1e-9) + self._ref_tilde
                status.tracking_error = float(np.linalg.norm(position - ref_world))
                self._publish(stamp, position, ref_world, self._ref_tilde, status, publish_pose=False)
            return None
        position, heading, pose_stamp = pose

        if self._leader is None:
            status.state = RobotStatus.STATE_WAITING
            self._hold_base()
            self._publish(stamp, position, position, np.zeros(3), status, heading, pose_stamp, not defer_pose)
            self._pose_after(defer_pose)
            return None
        t = now_ns * 1e-9
        leader_age = (now_ns - self._leader[0]) * 1e-9
        neigh_age = np.inf if self._neighbours is None else (now_ns - self._neighbours[0]) * 1e-9
        x0 = self._leader_at(t)
        if self._ref_tilde is None:
            self._ref_tilde = position - x0               # the reference starts on the robot
        ref_world = x0 + self._ref_tilde
        rho = math.hypot(*(position - ref_world).tolist())
        status.tracking_error = rho
        if not self._leader[4]:
            status.state = RobotStatus.STATE_READY        # the leader waits for every robot
            self._hold_base()
            self._publish(stamp, position, ref_world, self._ref_tilde, status, heading, pose_stamp, not defer_pose)
            self._pose_after(defer_pose)
            return None
        if leader_age > cfg.stale_timeout or neigh_age > cfg.stale_timeout or dt <= 0.0:
            status.state = RobotStatus.STATE_HOLDING
            if self._warn.due('stale inputs'):
                self.get_logger().warn(
                    f'holding still: leader data {leader_age:.2f} s old, neighbour data {neigh_age:.2f} s old '
                    f'(stale after {cfg.stale_timeout} s)')
            self._hold_base()
            self._publish(stamp, position, ref_world, self._ref_tilde, status, heading, pose_stamp, not defer_pose)
            self._pose_after(defer_pose)
            return None

        # Neighbours in the leader frame, each with x0 at the time its pose was taken.
        _, ids, sensed, stamps = self._neighbours
        return WallTick(now, stamp, t, status, position, heading, pose_stamp, ref_world, stamps, defer_pose,
                        (position, x0, self._leader_at(t + dt), ids, sensed, self._leader_at(stamps), dt))

    def wall_end(self, tick: WallTick, step: AgentStep) -> None:
        """Publish the tick's status and reference (everything describes the tick's instant), then
        command the base or let the plant track the new reference."""
        status = tick.status
        self._fill_step_status(status, step)
        used = step.neighbours_used[0]
        status.sensed_pose_age = float(tick.t - tick.stamps[used].min()) if used.any() else 0.0
        self._publish(tick.stamp, tick.position, tick.ref_world, self._ref_tilde, status, tick.heading,
                      tick.pose_stamp, not tick.defer_pose)
        if self.config.external:
            dt = tick.step_inputs[-1]
            self._cmd_pub.publish(self._command(tick.position, tick.heading, step.reference_world[0],
                                                step.reference_velocity[0], dt))
        else:
            self._plant_input = (step.reference_world[0], step.reference_velocity[0])
        self._ref_tilde = step.references[0]
        self._pose_after(tick.defer_pose)

    # -- wall time: event-triggered steps, the watchdog, the pose ------------------------------
    def _init_wall(self, own_timer: bool) -> None:
        """Wall time. With the ``event_triggered`` lever (formation_ros.levers, on by default) the
        sensor's tick drives the loop, as a real sensor driver would: the robot steps when its
        neighbour set arrives (:meth:`take_neighbours`), so the pose -> reference latency is
        transport plus compute, not up to two unsynchronised periods; it publishes its pose half a
        period after the step (:meth:`publish_due_pose`; with the ``phased_pose`` lever half a
        period after the set's stamp, so that a late step does not delay it), just before the
        sensor's next tick, so the sensor senses a pose at most about half a period old. Its timer is a watchdog: after the
        pose it sleeps until ``WATCHDOG_INTERVALS`` sensor intervals after the step (the next set
        resets it first), and when no set came by then it steps the robot every period on the
        latest inputs, which holds it once they are stale. Without the lever the timer steps it
        every period and the pose goes out with the status.

        A simulated plant moves along the input of its last step until the instant it is read
        (:meth:`_move_plant_to`: a tick, or the pose), with the time that really passed (at most
        two periods), so the pose and the status describe the instant of their stamp.
        """
        self._event_triggered = levers.enabled('event_triggered')
        self._phased_pose = levers.enabled('phased_pose')
        self._reference_demand = DemandWatch(self, [self._ref_pub])   # the status carries it too
        self._plant_ns: int | None = None             # the instant self._state describes [ns]
        self._plant_input = None                       # (reference (3,), velocity (3,)) [m, m/s; world] tracked since
        self._set_interval = self._period              # interval between neighbour sets [s], smoothed
        self._last_set_ns: int | None = None
        self._pose_due = False                         # event-triggered: the pose of the last step is still to go out
        self._prepared_pose = None                     # that pose, built for the instant it is due (_prepare_pose)
        self._watchdog = True                          # no neighbour set lately: the timer steps the robot
        self._timer = None
        if own_timer:
            self._timer = self.create_timer(self._period / 2 if self._event_triggered else self._period,
                                            self._on_timer)
            self._half_period_ns = self._timer.timer_period_ns

    def take_neighbours(self, now_ns: int, ids: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> bool:
        """Wall time: cache a validated neighbour set received at ``now_ns``; True if it should step
        the robot now (event-triggered, and the last step is at least ``MIN_STEP_PERIODS`` old)."""
        self._neighbours = (now_ns, ids, positions, stamps)
        if not self._event_triggered:
            return False
        if self._last_set_ns is not None:
            gap = min((now_ns - self._last_set_ns) * 1e-9, 10.0 * self._period)
            self._set_interval += 0.1 * (gap - self._set_interval)
        self._last_set_ns = now_ns
        self._watchdog = False
        return self._last_tick_ns is None or (now_ns - self._last_tick_ns) * 1e-9 >= MIN_STEP_PERIODS * self._period

    @property
    def potential(self):
        """The social potential of the ``social_potential`` law, None for the gradient law."""
        return self._potential

    @property
    def pose_due(self) -> bool:
        """Event-triggered: the pose of the last tick is still to go out (:meth:`publish_due_pose`)."""
        return self._pose_due

    def take_leader(self, now_ns: int, stamp_s: float, x0: np.ndarray, v0: np.ndarray, running: bool) -> None:
        """Wall time: cache a validated leader state received at ``now_ns``."""
        self._leader = (now_ns, stamp_s, x0, v0, running)

    def watchdog_due(self, now_ns: int) -> bool:
        """Event-triggered: whether the timer should step the robot (no neighbour set has for a while)."""
        if self._last_tick_ns is None:
            return True
        elapsed = (now_ns - self._last_tick_ns) * 1e-9
        if self._watchdog:
            return elapsed >= 0.75 * self._period
        if elapsed >= WATCHDOG_INTERVALS * max(self._period, self._set_interval):
            self._watchdog = True
            return True
        return False

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        if not self._event_triggered:
            self._tick(now)
        elif self._pose_due:
            self.publish_due_pose(now)
            self._arm_watchdog(now.nanoseconds)
        elif self.watchdog_due(now.nanoseconds):
            self._tick(now)
        elif not self._watchdog:
            self._arm_watchdog(now.nanoseconds)

    def _pose_after(self, deferred: bool) -> None:
        """After a tick: an event-triggered tick's pose goes out half a period later (with the
        ``phased_pose`` lever half a period after its neighbour set's stamp, the sensor's tick);
        a watchdog tick's timer fires every half period (the timer, reset)."""
        self._pose_due = deferred
        self._prepared_pose = None
        if not self._event_triggered or self._timer is None:
            return
        if deferred:
            now_ns = self.get_clock().now().nanoseconds
            delay_ns = self._half_period_ns
            if self._phased_pose and math.isfinite(self._neighbours_stamp.last):
                # Never later than half a period after the step (a sensor clock behind this one).
                due_ns = round(self._neighbours_stamp.last * 1e9) + self._half_period_ns
                delay_ns = min(max(due_ns - now_ns, 1_000_000), self._half_period_ns)
            self._arm(delay_ns)
            self._prepare_pose(now_ns + delay_ns)
        elif self._timer.timer_period_ns != self._half_period_ns:
            self._arm(self._half_period_ns)

    def _prepare_pose(self, due_ns: int) -> None:
        """A simulated plant's pose at ``due_ns``, the instant the timer is armed for, built now
        and stamped with that instant: the plant follows its input until then whatever happens, so
        the timer's wake only sends it (a wake costs several times the warm cost of the same work:
        bench/wake_cost.py). An external base's pose is read when the timer fires."""
        if self.config.external:
            return
        self._fill_plant_pose(due_ns, Time(nanoseconds=due_ns).to_msg())
        self._prepared_pose = self._pose_out.prepare()

    def _fill_plant_pose(self, at_ns: int, stamp) -> None:
        """The pose message: the simulated plant at ``at_ns`` (:meth:`_plant_at`), stamped ``stamp``."""
        state, heading = self._plant_at(at_ns)
        fill_pose_stamped(self._pose_out.msg, conv.to3(self._plant.position(state)), stamp, yaw=heading)

    def _arm_watchdog(self, now_ns: int) -> None:
        """Event-triggered, the pose out: the timer sleeps until the watchdog would be due
        (:meth:`watchdog_due`), not every half period. A neighbour set comes about half a period
        later and resets it, so an event-triggered robot wakes twice a tick, not three times."""
        if self._timer is None or self._last_tick_ns is None:
            return
        due_ns = self._last_tick_ns + round(WATCHDOG_INTERVALS * max(self._period, self._set_interval) * 1e9)
        self._arm(max(due_ns - now_ns, 1_000_000))

    def _arm(self, period_ns: int) -> None:
        """The timer's next call ``period_ns`` from now, and every ``period_ns`` after it."""
        if self._timer.timer_period_ns != period_ns:
            self._timer.timer_period_ns = period_ns
        self._timer.reset()

    def publish_due_pose(self, now) -> None:
        """The pose at ``now`` (the simulated plant moved along its input; an external base's latest
        fresh pose with its own stamp), if a tick left one due; a robot process's simulated plant
        sends the pose :meth:`_prepare_pose` built for the instant its timer was armed for."""
        if not self._pose_due:
            return
        self._pose_due = False
        if self._prepared_pose is not None:
            self._pose_out.send_prepared(self._prepared_pose)
            self._prepared_pose = None
            return
        if self.config.external:
            if self._external_pose is None or (now.nanoseconds - self._external_pose[0]) * 1e-9 > self.config.stale_timeout:
                return
            _, stamp, position, heading = self._external_pose
            fill_pose_stamped(self._pose_out.msg, position, now.to_msg() if stamp is None else stamp, yaw=heading)
        else:
            self._fill_plant_pose(now.nanoseconds, now.to_msg())
        self._pose_out.send()

    def _plant_at(self, now_ns: int) -> tuple[object, float]:
        """(state, heading [rad]) of the simulated plant at ``now_ns``: moved from the instant it
        describes along the input it tracks, over the time passed (at most two periods)."""
        if self._plant_ns is None or self._plant_input is None or now_ns <= self._plant_ns:
            return self._state, self._heading
        elapsed = min((now_ns - self._plant_ns) * 1e-9, 2.0 * self._period)
        reference, velocity = self._plant_input
        state = self._plant.step(self._state, reference, velocity, elapsed)
        if isinstance(self._plant, Unicycle):
            return state, float(self._plant.heading(state))
        before, after = conv.to3(self._plant.position(self._state)), conv.to3(self._plant.position(state))
        return state, motion_heading(before, after, self._heading, elapsed)

    def _move_plant_to(self, now_ns: int) -> None:
        """Wall time, simulated plant: its state becomes the one at ``now_ns`` (:meth:`_plant_at`)."""
        if self._plant is not None:
            self._state, self._heading = self._plant_at(now_ns)
            self._plant_ns = now_ns

    # -- the step both clocks share -----------------------------------------------------------
    def _step(self, position: np.ndarray, x0: np.ndarray, x0_next: np.ndarray, ids: np.ndarray,
              sensed: np.ndarray, x0_sensed: np.ndarray, dt: float) -> AgentStep:
        """One tick of :func:`formation_core.agent.agent_step` for this robot (3-D, z = 0 when planar).

        ``sensed`` ``(J, 3)`` [m; world] are the neighbours' measured positions and ``x0_sensed``
        ``(J, 3)`` the leader's position at the instant each was measured.
        """
        return agent_step(self._team, *self.step_rows(position, ids, sensed, x0_sensed), x0, x0_next, dt)

    def step_rows(self, position: np.ndarray, ids: np.ndarray, sensed: np.ndarray,
                  x0_sensed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This robot's row of :func:`formation_core.agent.agent_step`: ``(x~_id (1, 3), x_i (1, 3),
        ids (1, J), sensed x~_j (1, J, 3))`` [m; leader frame, world for x_i]; a host stacks them."""
        sensed = np.array(sensed, dtype=float).reshape(-1, 3)
        if self._planar:
            sensed[:, 2] = 0.0                            # a planar robot: sensor noise off the plane is dropped
        sensed_tilde = sensed - np.asarray(x0_sensed, dtype=float).reshape(-1, 3)
        return self._ref_tilde[None, :], position[None, :], np.asarray(ids)[None, :], sensed_tilde[None]

    def _fill_step_status(self, status: RobotStatus, step: AgentStep) -> None:
        status.state = RobotStatus.STATE_TRACKING
        status.s_rate = float(step.s_rate[0])
        status.gradient_norm = float(step.gradient_norm[0])
        status.local_formation_value = float(step.value[0])
        status.partners_sensed = int(step.partners_sensed[0])
        status.step_limited = bool(step.limited[0])
        status.path_advance = float(step.path_advance[0])

    def _advance_plant(self, position: np.ndarray, step: AgentStep, dt: float) -> None:
        """The simulated plant tracks the step's reference with its feed-forward; the heading rule."""
        self._state = self._plant.step(self._state, step.reference_world[0], step.reference_velocity[0], dt)
        new_position = conv.to3(self._plant.position(self._state))
        if isinstance(self._plant, Unicycle):
            self._heading = float(self._plant.heading(self._state))
        else:
            self._heading = motion_heading(position, new_position, self._heading, dt)

    # -- lock-step ----------------------------------------------------------------------------
    def _init_lockstep(self) -> None:
        """Tick k steps once the neighbour set of t_k and the leader state of t_(k+1) are in.

        Until the first step the robot announces its state of t_0 every 0.5 s of wall time (so
        that every node, whenever it matched, hears it) as ``STATE_WAITING``, then ``STATE_READY``
        once it holds the neighbour set and the leader state of t_0.
        """
        self._ticks = Ticks(self.config.control_rate_hz)
        self._k = 0                                    # the tick the state describes
        self._x0_history: dict[int, np.ndarray] = {}   # tick -> x0 [m; world]
        self._inbox_neighbours: dict[int, tuple] = {}
        self._inbox_leader: dict[int, tuple] = {}
        self._last_step = None
        self._ref_tilde = None
        self._reference_demand = DemandWatch(self, [self._ref_pub])   # the status carries it too
        self.reported: tuple | None = None             # the last tick published (_publish_lockstep)
        self._hello = self.create_timer(0.5, self._announce, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _lockstep_input(self, inbox: dict, stamp, value, what: str) -> None:
        k = self._ticks.index(stamp)
        if k is None or k < self._k:
            self.drops(what, conv.BadMessage(f'header.stamp {conv.stamp_seconds(stamp):.9f} s is not a tick '
                                             f'>= {self._k} of {self._ticks.hz} Hz'))
            return
        inbox[k] = value
        if inbox is self._inbox_leader:
            self._x0_history[k] = value[0]
            if self._ref_tilde is None and k == 0:
                self._ref_tilde = self._position() - value[0]     # the reference starts on the robot
        while not self._shared_inputs and self.lockstep_due:
            inputs, stamps = self.lockstep_begin()
            self.lockstep_end(inputs, stamps, self._step(*inputs))

    def take_lockstep_neighbours(self, stamp, ids: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> None:
        """Lock-step: a validated neighbour set stamped ``stamp`` (a tick's), from the robot's own
        subscription or its host."""
        self._lockstep_input(self._inbox_neighbours, stamp, (ids, positions, stamps), 'neighbour set')

    def take_lockstep_leader(self, stamp, x0: np.ndarray, running: bool) -> None:
        """Lock-step: a validated leader state stamped ``stamp``, from the robot's own subscription or its host."""
        self._lockstep_input(self._inbox_leader, stamp, (x0, running), 'leader state')

    @property
    def lockstep_due(self) -> bool:
        """Lock-step: the inputs of tick k are in (the neighbour set of t_k, the running leader of t_(k+1))."""
        return self._k in self._inbox_neighbours and self._inbox_leader.get(self._k + 1, (None, False))[1]

    def _position(self) -> np.ndarray:
        return conv.to3(self._plant.position(self._state))

    def _announce(self) -> None:
        if self._k > 0:
            self._hello.cancel()
            return
        ready = 0 in self._inbox_neighbours and 0 in self._x0_history
        self._publish_lockstep(RobotStatus.STATE_READY if ready else RobotStatus.STATE_WAITING)

    def lockstep_begin(self) -> tuple[tuple, np.ndarray]:
        """Lock-step tick k (:attr:`lockstep_due`): ``(the arguments of _step, the sensed poses' stamps [s])``."""
        k = self._k
        ids, sensed, stamps = self._inbox_neighbours.pop(k)
        x0_sensed = np.array([self._x0_history[self._tick_of(s)] for s in stamps]).reshape(-1, 3)
        inputs = (self._position(), self._x0_history[k], self._x0_history[k + 1], ids, sensed, x0_sensed,
                  self._ticks.dt)
        return inputs, stamps

    def lockstep_end(self, inputs: tuple, stamps: np.ndarray, step: AgentStep) -> None:
        """Finish lock-step tick k with its ``step``: the plant moves, the robot publishes the state of t_(k+1)."""
        k, position, dt = self._k, inputs[0], inputs[-1]
        self._advance_plant(position, step, dt)
        self._ref_tilde = step.references[0]
        self._last_step = (step, float(self._ticks.time(k) - stamps[step.neighbours_used[0]].min())
                           if step.neighbours_used.any() else 0.0)
        self._k = k + 1
        self._inbox_leader.pop(k, None)
        self._x0_history.pop(k - 1001, None)           # one leader state a tick: the last 1000 stay
        self._publish_lockstep(RobotStatus.STATE_TRACKING)

    def _tick_of(self, stamp_s: float) -> int:
        """The tick of a sensed pose's stamp; the oldest known tick for one before it (never, in a
        lock-step run: the sensor stamps every measurement with a past tick's pose stamp)."""
        k = self._ticks.index_of_seconds(stamp_s)
        return k if k in self._x0_history else min(self._x0_history)

    def _publish_lockstep(self, state: int) -> None:
        """Pose, reference and status of tick ``self._k``; the step fields describe the step that led here.

        ``reported`` then holds what they said, ``(tick, state, position (3,), heading, x_id (3,), x~_id
        (3,), rho_i)``, for a host's batch (robot_agent.host)."""
        cfg, k = self.config, self._k
        status = self._new_status()
        if self._last_step is not None:
            step, age = self._last_step
            self._fill_step_status(status, step)
            status.sensed_pose_age = age
        position = self._position()
        x0 = self._x0_history.get(k)
        if x0 is None or self._ref_tilde is None:
            ref_tilde, ref_world = np.zeros(3), position
        else:
            ref_tilde, ref_world = self._ref_tilde, x0 + self._ref_tilde
            rho = tracking_error(position[None], x0, ref_tilde[None])
            status.tracking_error = float(rho[0])
            status.s_rate = float(path_rate(cfg.path_rate_c, cfg.alpha, rho)[0])
        status.state = state
        self._publish(self._ticks.stamp(k), position, ref_world, ref_tilde, status, self._heading)
        self.reported = (k, state, position, self._heading, ref_world, ref_tilde, status.tracking_error)

    # -- external base ----------------------------------------------------------------------
    def _command(self, position: np.ndarray, heading: float, reference: np.ndarray, velocity: np.ndarray,
                 dt: float) -> Twist:
        """The base's body-frame command that tracks ``reference`` (3,) moving at ``velocity`` (3,) [m, m/s; world]."""
        cmd = Twist()
        ctrl = self._controller
        if isinstance(ctrl, Unicycle):
            # One step of the look-ahead plant from the measured pose and the last commanded speed:
            # its speed and yaw change over dt are the command (with every limit of the plant).
            state = np.array([position[0], position[1], heading, self._speed])
            new = ctrl.step(state, reference, velocity, dt)
            self._speed = float(new[3])
            cmd.linear.x = self._speed
            cmd.angular.z = float((new[2] - heading) / dt)
            return cmd
        u = ctrl.command(position[None, :], reference[None, :], velocity[None, :])[0]    # world [m/s]
        c, s = math.cos(heading), math.sin(heading)
        cmd.linear.x = float(c * u[0] + s * u[1])       # world -> body: rotate by -heading
        cmd.linear.y = float(-s * u[0] + c * u[1])
        cmd.linear.z = 0.0 if self._planar else float(u[2])
        return cmd

    def _hold_base(self) -> None:
        """Stand still: an external base gets a zero cmd_vel, a simulated plant stays where it is."""
        if self.config.external:
            self._speed = 0.0
            self._cmd_pub.publish(Twist())
        else:
            self._plant_input = None

    def _new_status(self) -> RobotStatus:
        """The status message (:class:`Outgoing`: one object, or rosbags' dataclass of its fields),
        every field but the header and the vectors set anew: this robot's, the rest at zero."""
        status = self._status_out.msg
        status.robot_id = self.config.robot_id
        status.partners_total = len(self.config.partner_ids)
        status.dropped_messages = self.drops.count
        status.state = status.partners_sensed = 0
        status.tracking_error = status.s_rate = status.gradient_norm = status.local_formation_value = 0.0
        status.path_advance = status.sensed_pose_age = 0.0
        status.step_limited = False
        return status

    def _publish(self, stamp, position, reference, reference_tilde, status: RobotStatus, heading: float = 0.0,
                 pose_stamp=None, publish_pose: bool = True) -> None:
        """Send the status (:meth:`_new_status`, stamped ``stamp``, a builtin_interfaces/Time) with its
        vectors [m], the pose (stamped ``pose_stamp``, else ``stamp``) and, on demand, the reference."""
        conv.set_header(status.header, stamp)
        conv.set_xyz(status.position, position)
        conv.set_xyz(status.reference, reference)
        conv.set_xyz(status.reference_relative, reference_tilde)
        if publish_pose:
            fill_pose_stamped(self._pose_out.msg, position, stamp if pose_stamp is None else pose_stamp, yaw=heading)
            self._pose_out.send()
        if self._reference_demand[0]:
            fill_pose_stamped(self._ref_out.msg, reference, stamp)
            self._ref_out.send()
        self._status_out.send()


main = main_for(RobotAgentNode, 'robot_agent')
