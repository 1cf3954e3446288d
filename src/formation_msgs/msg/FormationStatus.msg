# The formation's state, published by the monitor on /formation/status.

uint8 CLASS_GLOBAL = 0            # every formation pair sensed both ways: the exact gradient of F is used (Sec. 3.1)
uint8 CLASS_WEAKLY_CONNECTED = 1  # not global, but the sensing digraph is weakly connected (Sec. 3.2)
uint8 CLASS_DISCONNECTED = 2      # the sensing digraph has more than one weakly connected component
uint8 CLASS_UNKNOWN = 255         # not every robot has reported yet

std_msgs/Header header            # stamp: time of evaluation; frame_id: the world frame
uint8 graph_class                 # one of CLASS_*
float64 formation_value_reference # F(x~_d), eq. (1) on the references: Theorem 2.1's quantity [m^4]
float64 formation_value_true      # F(x~), eq. (1) on the true positions [m^4]
float64 s0                        # leader path parameter at evaluation [path parameter units]
uint32[] robot_ids                # robots, ascending; the arrays below follow this order
uint32[] weak_component           # weakly connected component label per robot (0-based)
uint32 weak_component_count
uint32[] strong_component         # strongly connected component label per robot (0-based)
uint32 strong_component_count
uint32 formation_pairs            # pairs (i, j) with tau_ij > 0
uint32 formation_pairs_sensed     # of those, pairs sensed in both directions
uint32[] stale_robot_ids          # robots whose data was stale at evaluation
