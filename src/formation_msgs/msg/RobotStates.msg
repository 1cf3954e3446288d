# Every hosted robot's pose and state of one instant in one message, published by robot_host on
# /formation/robot_states in addition to each robot's /robot_<i>/pose and /robot_<i>/status, so that
# range_sensor_sim, the leader and the monitor subscribe once per host instead of once per robot.
# Lock-step: once per tick, the poses and statuses of that tick (the same values). Wall time: with the
# robots' poses, each robot's state at its pose's instant (x_id = x0 + x~_id with x0 of that instant).
# Flat primitive arrays: one entry per robot in robot_ids order, 3 numbers per vector.

std_msgs/Header header            # stamp: the instant of every robot's pose and state (lock-step: the tick's); frame_id: the world frame
uint32[] robot_ids                # robots i, distinct
uint8[] states                    # RobotStatus.STATE_* per robot
float64[] positions               # x_i, flat [x y z ...] [m; world frame]
float64[] headings                # yaw of each robot's pose [rad; world frame, about z]
float64[] references              # x_id, flat [m; world frame]
float64[] references_relative     # x~_id = x_id - x0, flat [m; leader frame]
float64[] tracking_errors         # rho_i = |x_i - x_id| [m]
