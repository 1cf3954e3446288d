"""The robot agent: one robot's coordination (eqs. 4-7) and its simulated plant.

Inputs (cached by the callbacks, used by the control timer):
  ``neighbours`` (formation_msgs/NeighbourSet) what this robot senses, from range_sensor_sim;
  ``/formation/leader`` (formation_msgs/LeaderState) x0, its velocity, s0.
Outputs, every control tick:
  ``pose`` (geometry_msgs/PoseStamped) the true pose [m; world]; ``reference`` (PoseStamped) the
  reference x_id [m; world]; ``status`` (formation_msgs/RobotStatus).

Each tick: rho_i = |x_i - x_id|; the reference advances by the robot's coordination law
(parameter ``coordination_law``), with the path advance of eq. (7), in the leader frame
(x~ = x - x0):

* ``gradient`` (default, the paper's Sec. 2): :func:`formation_core.reference.advance_references`
  against the sensed positions of the formation partners;
* ``social_potential`` (Sec. 3.3): :func:`formation_core.potentials.advance_social` against
  **every** sensed neighbour, the potential cut off at ``sensing_range_m`` (parameters
  ``potential_*``). The status then reports the local potential energy f_i [m^2] in
  ``local_formation_value`` and |grad f_i| [m] in ``gradient_norm``.

The topics are the same for both laws, so the rest of the graph does not change. The plant
tracks the reference with its velocity over the tick as feed-forward (the batch simulator's
scheme). If the leader state or
the neighbour set is older than ``stale_timeout_s``, the robot holds still (reference and plant)
and says so in its status and, throttled, in its log. Invalid messages are dropped and counted.
"""

from __future__ import annotations

import numpy as np
from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.potentials import advance_social, social_terms_for_robot
from formation_core.reference import advance_references, path_rate, terms_for_robot
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.node_main import ParameterReader, main_for
from formation_ros.qos import STREAM_QOS

from .config import RobotAgentConfig


class RobotAgentNode(Node):
    """One robot; many may share a process (see :mod:`robot_agent.host`)."""

    def __init__(self, node_name: str = 'robot_agent', namespace: str | None = None,
                 parameter_overrides: list[Parameter] | None = None) -> None:
        super().__init__(node_name, namespace=namespace, parameter_overrides=parameter_overrides)
        p = ParameterReader(self)
        T = Parameter.Type
        self.config = self._read_config(p, T)
        cfg = self.config
        self._plant = cfg.plant()
        self._state = self._plant.initial_state(conv.to3(cfg.initial_position))
        self._ref_tilde: np.ndarray | None = None     # x~_id (3,) [m; leader frame], set on first leader state
        self._leader = None                            # (receive_ns, stamp_s, x0, v0, running)
        self._neighbours = None                        # (receive_ns, ids, positions, stamps_s)
        self._last_tick_ns: int | None = None
        self._dropped = 0
        self._period = 1.0 / cfg.control_rate_hz
        self._potential = cfg.potential() if cfg.coordination_law == 'social_potential' else None

        self._pose_pub = self.create_publisher(PoseStamped, names.POSE, STREAM_QOS)
        self._ref_pub = self.create_publisher(PoseStamped, names.REFERENCE, STREAM_QOS)
        self._status_pub = self.create_publisher(RobotStatus, names.STATUS, STREAM_QOS)
        self.create_subscription(NeighbourSet, names.NEIGHBOURS, self._on_neighbours, STREAM_QOS)
        self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, STREAM_QOS)
        self.create_timer(self._period, self._tick)
        law = cfg.coordination_law
        if self._potential is not None:
            pot = self._potential
            law += (f' (spacing {pot.spacing} m, repulsion width {pot.repulsion_width} m, gain {pot.gain}, '
                    f'cut off at {cfg.sensing_range} m with taper {pot.taper}, leader gain {pot.leader_gain})')
        self.get_logger().info(
            f'robot {cfg.robot_id}: start {cfg.initial_position.tolist()} m, {len(cfg.partner_ids)} partners '
            f'{cfg.partner_ids.tolist()}, law {law}, c={cfg.path_rate_c}/s alpha={cfg.alpha}/m, plant {cfg.plant_model} '
            f'(k={cfg.tracking_gain}/s, vmax={cfg.max_speed} m/s), {cfg.control_rate_hz} Hz, '
            f'stale after {cfg.stale_timeout} s')

    @staticmethod
    def _read_config(p: ParameterReader, T) -> RobotAgentConfig:
        return RobotAgentConfig(
            robot_id=p.get('robot_id', T.INTEGER, 'robot id i >= 0 (namespace /robot_<i>)'),
            initial_position=p.get('initial_position_m', T.DOUBLE_ARRAY, 'x_i(0), 2 or 3 numbers [m; world frame]'),
            control_rate_hz=p.get('control_rate_hz', 20.0, 'control tick rate [Hz]'),
            path_rate_c=p.get('path_rate_c_per_s', 0.5, 'c of eq. (7): ds_i/dt = c exp(-alpha_i rho_i) [1/s]'),
            alpha=p.get('alpha_per_m', 1.0, 'alpha_i of eq. (7) [1/m]'),
            partner_ids=p.get('partner_ids', T.INTEGER_ARRAY, 'ids j of the formation pairs (i, j)'),
            partner_weights=p.get('partner_weights', T.DOUBLE_ARRAY, 'w_ij per partner (= 2 tau_ij of eq. 1) [1]'),
            partner_distances=p.get('partner_distances_m', T.DOUBLE_ARRAY, 'a_ij per partner [m]'),
            leader_weight=p.get('leader_weight', 0.0, 'w_i0 of the robot-to-leader term [1]'),
            leader_distance=p.get('leader_distance_m', 0.0, 'a_i0, desired distance to the leader [m]'),
            plant_model=p.get('plant_model', 'single_integrator', "simulated robot: 'single_integrator' or 'perfect'"),
            tracking_gain=p.get('tracking_gain_per_s', 2.0, 'tracking gain k of the plant [1/s]'),
            max_speed=p.get('max_speed_mps', 1.0, 'speed limit of the plant [m/s]'),
            stale_timeout=p.get('stale_timeout_s', 1.0, 'inputs older than this are stale: hold still [s]'),
            coordination_law=p.get('coordination_law', 'gradient',
                                   "'gradient' (descend the sensed terms of F, Sec. 2) or 'social_potential' "
                                   '(cut-off social potential over every sensed neighbour, Sec. 3.3)'),
            sensing_range=p.get('sensing_range_m', 0.0,
                                "delta_i, this robot's sensing range: the social potential's cut-off [m] "
                                "(> 0 for 'social_potential'; unused by 'gradient')"),
            potential_spacing=p.get('potential_spacing_m', 1.0, 'social potential: pair equilibrium distance d [m]'),
            potential_repulsion_width=p.get('potential_repulsion_width_m', 0.5,
                                            'social potential: width l of the Gaussian repulsion, >= d / 4 [m]'),
            potential_gain=p.get('potential_gain', 1.0, 'social potential: energy gain k > 0 [1]'),
            potential_taper=p.get('potential_taper', 0.2,
                                  'social potential: the cut-off tapers over [(1 - w) delta_i, delta_i], w in (0, 1) [1]'),
            potential_leader_gain=p.get('potential_leader_gain', 0.0,
                                        'social potential: tether k0/2 |x~_id|^2 to the virtual leader, k0 >= 0 [1]'),
        )

    # -- inputs: validate, cache ------------------------------------------------------------
    def _drop(self, what: str, exc: Exception) -> None:
        self._dropped += 1
        self.get_logger().warn(f'dropped {what} ({self._dropped} dropped so far): {exc}',
                               throttle_duration_sec=5.0)

    def _on_neighbours(self, msg: NeighbourSet) -> None:
        try:
            ids, pos, stamps = conv.neighbour_arrays(msg, expected_observer=self.config.robot_id)
        except conv.BadMessage as exc:
            self._drop('neighbour set', exc)
            return
        self._neighbours = (self.get_clock().now().nanoseconds, ids, pos, stamps)

    def _on_leader(self, msg: LeaderState) -> None:
        try:
            _, _, x0, v0 = conv.leader_arrays(msg)
        except conv.BadMessage as exc:
            self._drop('leader state', exc)
            return
        self._leader = (self.get_clock().now().nanoseconds, conv.stamp_seconds(msg.header.stamp), x0, v0, msg.running)

    def _leader_at(self, t: float) -> np.ndarray:
        """x0 at time ``t`` [s], extrapolated from the latest leader state [m; world]."""
        _, stamp, x0, v0, _ = self._leader
        return x0 + v0 * (t - stamp)

    # -- the control tick -------------------------------------------------------------------
    def _tick(self) -> None:
        now = self.get_clock().now()
        now_ns = now.nanoseconds
        dt = self._period if self._last_tick_ns is None else min(2.0 * self._period, (now_ns - self._last_tick_ns) * 1e-9)
        self._last_tick_ns = now_ns
        cfg = self.config
        position = self._plant.position(self._state)
        status = RobotStatus()
        status.robot_id = cfg.robot_id
        status.partners_total = len(cfg.partner_ids)
        status.dropped_messages = self._dropped

        if self._leader is None:
            status.state = RobotStatus.STATE_WAITING
            self._publish(now, position, position, np.zeros(3), status)
            return
        t = now_ns * 1e-9
        leader_age = (now_ns - self._leader[0]) * 1e-9
        neigh_age = np.inf if self._neighbours is None else (now_ns - self._neighbours[0]) * 1e-9
        x0 = self._leader_at(t)
        if self._ref_tilde is None:
            self._ref_tilde = position - x0               # the reference starts on the robot
        ref_world = x0 + self._ref_tilde
        rho = float(np.linalg.norm(position - ref_world))
        status.tracking_error = rho
        if not self._leader[4]:
            status.state = RobotStatus.STATE_READY        # the leader waits for every robot
            self._publish(now, position, ref_world, self._ref_tilde, status)
            return
        if leader_age > cfg.stale_timeout or neigh_age > cfg.stale_timeout or dt <= 0.0:
            status.state = RobotStatus.STATE_HOLDING
            self.get_logger().warn(
                f'holding still: leader data {leader_age:.2f} s old, neighbour data {neigh_age:.2f} s old '
                f'(stale after {cfg.stale_timeout} s)', throttle_duration_sec=5.0)
            self._publish(now, position, ref_world, self._ref_tilde, status)
            return

        # Neighbours in the leader frame, each with x0 at the time its pose was taken.
        _, ids, sensed, stamps = self._neighbours
        where = {int(j): k for k, j in enumerate(ids)}
        rows = np.array([where.get(int(j), -1) for j in cfg.partner_ids], dtype=np.int64)
        mask = rows >= 0
        rows = rows[mask]
        rate = float(path_rate(cfg.path_rate_c, cfg.alpha, rho))
        if self._potential is None:
            partner_tilde = sensed[rows] - np.array([self._leader_at(ts) for ts in stamps[rows]]).reshape(-1, 3)
            terms = terms_for_robot(cfg.partner_weights[mask], cfg.partner_distances[mask], partner_tilde,
                                    cfg.leader_weight, cfg.leader_distance)
            step = advance_references(self._ref_tilde[None, :], terms, np.array([rate * dt]))
            used = rows
        else:
            sensed_tilde = sensed - np.array([self._leader_at(ts) for ts in stamps]).reshape(-1, 3)
            terms = social_terms_for_robot(sensed_tilde, cfg.sensing_range, self._potential)
            step = advance_social(self._ref_tilde[None, :], terms, np.array([rate * dt]))
            used = np.arange(len(ids))
        new_tilde = step.references[0]
        new_world = self._leader_at(t + dt) + new_tilde

        status.state = RobotStatus.STATE_TRACKING
        status.s_rate = rate
        status.gradient_norm = float(np.linalg.norm(step.gradient[0]))
        status.local_formation_value = float(step.value[0])
        status.partners_sensed = int(mask.sum())
        status.step_limited = bool(step.limited[0])
        status.path_advance = float(step.advanced[0])
        status.sensed_pose_age = float(t - stamps[used].min()) if used.size else 0.0
        # Everything published describes the instant `now` (the tick's start), then the state advances.
        self._publish(now, position, ref_world, self._ref_tilde, status)
        self._state = self._plant.step(self._state, ref_world, (new_world - ref_world) / dt, dt)
        self._ref_tilde = new_tilde

    def _publish(self, now, position, reference, reference_tilde, status: RobotStatus) -> None:
        stamp = now.to_msg()
        status.header.stamp = stamp
        status.header.frame_id = names.WORLD_FRAME
        status.position = conv.point(position)
        status.reference = conv.point(reference)
        status.reference_relative = conv.point(reference_tilde)
        self._pose_pub.publish(conv.pose_stamped(position, stamp))
        self._ref_pub.publish(conv.pose_stamped(reference, stamp))
        self._status_pub.publish(status)


main = main_for(RobotAgentNode, 'robot_agent')
