# State of the virtual leader x0 = p0(s0) (paper eqs. 3, 8 and 9), published by the leader node
# at a fixed rate on /formation/leader. Robots take x0 and its velocity from here to move their
# references in the leader's frame (x_id = x0 + x~_id).

std_msgs/Header header            # stamp: time this state holds at; frame_id: the world frame
float64 s0                        # path parameter s0 of p0(s0) [path parameter units]
float64 s0_rate                   # ds0/dt = c0 / |p0'(s0)| * exp(-alpha0 rho_a), eq. (9) [units/s]
float64 rho_a                     # rho_a = sum_i rho_i over reporting robots, eq. (8) [m]
geometry_msgs/Point position      # x0 = p0(s0) [m; world frame]
geometry_msgs/Vector3 velocity    # dx0/dt = p0'(s0) * ds0/dt [m/s; world frame]
bool running                      # false until every robot has reported once: robots hold until then
uint32 robots_reporting           # robots whose status was fresh when rho_a was summed
uint32[] stale_robot_ids          # robots whose status is older than the stale timeout
