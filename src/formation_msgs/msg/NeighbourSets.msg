# Every robot's neighbour set of one sensing instant in one message, published by range_sensor_sim on
# /formation/neighbour_sets in addition to the per-robot /robot_<i>/neighbours (same content), so that
# a process hosting many robots (robot_host) subscribes once instead of once per robot. Flat primitive
# arrays: observer k's neighbours are the counts[k] entries after the first sum(counts[:k]) of ids,
# distances and stamps, and of positions (3 numbers per entry). Sets follow observer_ids; an observer
# with no neighbours (or without a fresh pose) has count 0, as on the per-robot topics.

std_msgs/Header header            # stamp: time of the sensing; frame_id: the world frame
uint32[] observer_ids             # observers i, in the sensor's robot order
float64[] sensing_ranges          # delta_i per observer [m]
uint32[] counts                   # neighbours per observer
uint32[] ids                      # sensed robots j, ascending within each observer's set
float64[] positions               # their positions x_j, flat [x y z ...], 3 per entry [m; world frame]
float64[] distances               # |x_i - x_j| per entry [m]
float64[] stamps                  # time of each sensed pose (its PoseStamped stamp), per entry [s since epoch; the graph's clock]
