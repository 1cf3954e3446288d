# What robot i senses, published by range_sensor_sim on /robot_<i>/neighbours every tick, an
# empty set included. Robot j is listed iff |x_i - x_j| <= delta_i (asymmetric: delta_i is the
# observer's range). Flat primitive arrays: cheap in rclpy (one array.array, no per-element objects).

std_msgs/Header header            # stamp: time of the pose snapshot; frame_id: the world frame
uint32 robot_id                   # the observer i
float64 sensing_range             # delta_i [m]
uint32[] ids                      # sensed robots j, ascending
float64[] positions               # their positions x_j, flat [x_0 y_0 z_0 x_1 y_1 z_1 ...], 3 per id [m; world frame]
float64[] distances               # |x_i - x_j|, one per id [m]
float64[] stamps                  # time of each sensed pose (its PoseStamped stamp), one per id [s since epoch; the graph's clock]
