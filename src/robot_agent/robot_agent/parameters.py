"""The robot agent's ROS parameters: declared with a description and a range, read into its config.

Defaults come from :mod:`formation_core.defaults` (the scenario loader's, so a robot started by
hand with only its required parameters is the robot a scenario makes); the gain and the damping
default to its rules for the plant, the rate and the gain given.
"""

from __future__ import annotations

from rclpy.parameter import Parameter

from formation_core import defaults as D
from formation_ros.node_main import ParameterReader

from .config import RobotAgentConfig

T = Parameter.Type


def read_config(p: ParameterReader) -> RobotAgentConfig:
    """Declare every parameter of the robot agent node and build its validated config."""
    rate = p.get('control_rate_hz', D.DEFAULT_CONTROL_HZ, 'control tick rate [Hz]', low=0.0)
    plant = p.get('plant_model', D.DEFAULT_MODEL_TYPE,
                  "simulated robot 'single_integrator', 'double_integrator', 'unicycle' or 'perfect', "
                  "or 'external': drive a base over cmd_vel, its pose from odom or mocap_pose")
    gain = p.get('tracking_gain_per_s', D.default_tracking_gain(plant, rate),
                 'tracking gain k [1/s] (default: control_rate_hz for a single integrator or perfect tracking, '
                 f"else {D.DEFAULT_TRACKING_GAIN}, as a scenario's); the double integrator's natural frequency "
                 '(k_p = k^2)', low=0.0)
    spacing = p.get('potential_spacing_m', 1.0, 'social potential: pair equilibrium distance d [m]', low=0.0)
    return RobotAgentConfig(
        robot_id=p.get('robot_id', T.INTEGER, 'robot id i >= 0 (namespace /robot_<i>)'),
        initial_position=p.get('initial_position_m', T.DOUBLE_ARRAY, 'x_i(0), 2 or 3 numbers [m; world frame]'),
        control_rate_hz=rate,
        path_rate_c=p.get('path_rate_c_per_s', D.DEFAULT_PATH_RATE_C,
                          'c of eq. (7): ds_i/dt = c exp(-alpha_i rho_i) [1/s]', low=0.0),
        alpha=p.get('alpha_per_m', D.DEFAULT_ALPHA, 'alpha_i of eq. (7) [1/m]', low=0.0),
        partner_ids=p.get('partner_ids', T.INTEGER_ARRAY, 'ids j of the formation pairs (i, j)'),
        partner_weights=p.get('partner_weights', T.DOUBLE_ARRAY, 'w_ij per partner (= 2 tau_ij of eq. 1) [1]'),
        partner_distances=p.get('partner_distances_m', T.DOUBLE_ARRAY, 'a_ij per partner [m]'),
        leader_weight=p.get('leader_weight', 0.0, 'w_i0 of the robot-to-leader term [1]', low=0.0),
        leader_distance=p.get('leader_distance_m', 0.0, 'a_i0, desired distance to the leader [m]', low=0.0),
        plant_model=plant,
        tracking_gain=gain,
        max_speed=p.get('max_speed_mps', D.DEFAULT_MAX_SPEED, 'speed limit of the plant [m/s]', low=0.0),
        damping=p.get('damping_per_s', D.critical_damping(gain),
                      'double integrator: velocity gain k_d [1/s] (default 2 k: critical)', low=0.0),
        max_accel=p.get('max_accel_mps2', D.DEFAULT_MAX_ACCEL,
                        'double integrator: acceleration limit; unicycle: forward speed rate limit [m/s^2]', low=0.0),
        look_ahead=p.get('look_ahead_m', D.DEFAULT_LOOK_AHEAD, 'unicycle: look-ahead distance L of the tracked point [m]',
                         low=0.0),
        max_turn_rate=p.get('max_turn_rate_radps', D.DEFAULT_MAX_TURN_RATE, 'unicycle: yaw rate limit [rad/s]', low=0.0),
        initial_heading=p.get('initial_heading_rad', D.DEFAULT_HEADING,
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
        odom_yaw=p.get('odom_yaw_rad', 0.0, 'external: yaw of odom_frame in the world frame [rad]'),
        stale_timeout=p.get('stale_timeout_s', D.DEFAULT_STALE_TIMEOUT,
                            'inputs older than this are stale: hold still [s]', low=0.0),
        coordination_law=p.get('coordination_law', D.DEFAULT_LAW_TYPE,
                               "'gradient' (descend the sensed terms of F, Sec. 2) or 'social_potential' "
                               '(cut-off social potential over every sensed neighbour, Sec. 3.3)'),
        sensing_range=p.get('sensing_range_m', 0.0,
                            "delta_i, this robot's sensing range: the social potential's cut-off [m] "
                            "(> 0 for 'social_potential'; unused by 'gradient')", low=0.0),
        potential_spacing=spacing,
        potential_repulsion_width=p.get('potential_repulsion_width_m', D.default_repulsion_width(spacing),
                                        'social potential: width l of the Gaussian repulsion, >= d / 4 '
                                        '(default d / 2) [m]', low=0.0),
        potential_gain=p.get('potential_gain', RobotAgentConfig.potential_gain,
                             'social potential: energy gain k > 0 [1]', low=0.0),
        potential_taper=p.get('potential_taper', RobotAgentConfig.potential_taper,
                              'social potential: the cut-off tapers over [(1 - w) delta_i, delta_i], w in (0, 1) [1]',
                              low=0.0, high=1.0),
        potential_leader_gain=p.get('potential_leader_gain', RobotAgentConfig.potential_leader_gain,
                                    'social potential: tether k0/2 |x~_id|^2 to the virtual leader, k0 >= 0 [1]',
                                    low=0.0),
        clock_mode=p.get('clock_mode', 'wall',
                         "'wall': step on the latest inputs (step_trigger); 'lockstep': step tick k once the "
                         'neighbour set of t_k and the leader state of t_(k+1) are in (README)'),
        step_trigger=p.get('step_trigger', RobotAgentConfig.step_trigger,
                           "wall time: 'neighbours' (step when the neighbour set arrives, the pose half a period "
                           "after its stamp; the timer a watchdog) or 'timer' (step every period on the latest "
                           'inputs, the pose with the status)'),
        safety_radius=p.get('safety_radius_m', RobotAgentConfig.safety_radius,
                            'collision barrier: the closest the robot may come to a sensed neighbour, D [m]; '
                            '0: off (formation_core.safety; every simulated plant)', low=0.0),
        safety_gain=p.get('safety_gain_per_s', RobotAgentConfig.safety_gain,
                          'collision barrier: gamma [1/s], how fast a pair may close in on D, 0 < gamma <= '
                          'control_rate_hz (and <= max_accel_mps2 / max_speed_mps for a double integrator or a '
                          'unicycle)', low=0.0),
        publish_reference=p.get('publish_reference', RobotAgentConfig.publish_reference,
                                'also publish the reference x_id on reference (geometry_msgs/PoseStamped [m; '
                                'world], e.g. for RViz); the status carries it anyway'),
        resume_position=p.optional_array(
            'resume_position_m', T.DOUBLE_ARRAY, 'a restarted robot (wall time, simulated plant): its position, '
            '2 or 3 numbers as initial_position_m [m; world frame]; unset: initial_position_m (docs/faults.md)'),
        resume_reference=p.optional_array(
            'resume_reference_m', T.DOUBLE_ARRAY, "a restarted robot (wall time): its reference x~_id in the "
            "leader's frame [m; world axes, origin x0]; unset: the reference starts on the robot"),
        resume_heading=p.get('resume_heading_rad', 0.0,
                             'a restarted robot with resume_position_m or resume_tick: its heading [rad; world frame, '
                             'about z]'),
        resume_tick=p.get('resume_tick', -1, "a restarted robot (clock_mode 'lockstep'): the tick k of its last status, "
                          'which it resumes exactly; -1: not restarted', low=-1),
        resume_plant_state=p.optional_array(
            'resume_plant_state', T.DOUBLE_ARRAY, 'a restarted robot with resume_tick: its plant\'s state at that '
            'tick (RobotStatus.plant_state)'),
        resume_dropped_messages=p.get('resume_dropped_messages', 0, 'a restarted robot: the dropped_messages of its '
                                      'last status, which its count continues', low=0),
        resume_safety_infeasible_ticks=p.get('resume_safety_infeasible_ticks', 0, 'a restarted robot: the '
                                             'safety_infeasible_ticks of its last status, which its count continues',
                                             low=0),
    )
