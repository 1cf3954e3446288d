# One robot's coordination state, published by its robot_agent on <ns>/status every control tick.

uint8 STATE_TRACKING = 0          # inputs fresh: reference evolves by eqs. (4)-(7), robot tracks it
uint8 STATE_HOLDING = 1           # neighbour or leader data stale: reference and robot hold still
uint8 STATE_WAITING = 2           # no leader state received yet
uint8 STATE_READY = 3             # reference initialised on the robot; waiting for the leader to start

std_msgs/Header header            # stamp: time of this tick; frame_id: the world frame
uint32 robot_id                   # i
uint8 state                       # one of STATE_*
geometry_msgs/Point position      # x_i, the robot's true position [m; world frame]
geometry_msgs/Point reference     # x_id = x0 + x~_id, the virtual vehicle [m; world frame]
geometry_msgs/Point reference_relative  # x~_id, the reference in the leader's frame [m; world axes, origin x0]
float64 tracking_error            # rho_i = |x_i - x_id| [m]
float64 s_rate                    # ds_i/dt = c exp(-alpha_i rho_i), eq. (7) [1/s]
float64 gradient_norm             # |grad f_i|: gradient law |dF/dx~_id| [m^3]; social-potential law |grad| of the robot's potential [m]
float64 local_formation_value     # f_i: gradient law, robot i's terms of F over sensed partners [m^4]; social-potential law, its potential [m^2]
uint32 partners_sensed            # formation partners among the sensed neighbours
uint32 partners_total             # formation partners of robot i
bool step_limited                 # the curvature bound cut this tick's advance below ds_i (formation_core.reference)
float64 path_advance              # path-parameter advance h_i taken this tick [1]
float64 sensed_pose_age           # latency pose -> neighbours -> reference: now - the oldest partner pose stamp used this tick [s]
uint64 dropped_messages           # inputs dropped as invalid since start (NaN, wrong frame, ...)
bool safety_active                # the collision barrier (safety_radius_m > 0) changed this tick's command
float64 closest_sensed_distance   # the closest sensed neighbour at the step [m] (with the barrier; else inf)
# (plant_state sits before an 8-byte field: rclpy pads an empty float64[] to 8 bytes, rosbags does not;
# followed by one, both encodings have the same length.)
float64[] plant_state            # lock-step: the simulated plant's state at this tick (formation_core.plants; what a restarted robot resumes): position [m] (3); double integrator position, velocity [m/s] (6); unicycle x, y [m], heading [rad], forward speed [m/s] (4); empty on wall time
uint64 safety_infeasible_ticks    # steps since start in which the barrier found no safe command (the robot stopped or braked)
