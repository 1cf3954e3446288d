# The physics world's last control period (physics_world node, /formation/world): one message per
# period, stamped with the instant it ends (lock-step: the tick its odometry is of).

std_msgs/Header header            # the period's end; frame_id: the world frame
uint32[] contact_first            # each pair of robots whose bodies touched in the period: the smaller id
uint32[] contact_second           # ... and the larger one
uint32[] saturated_ids            # robots with a motor at its torque (or force) limit in the period
