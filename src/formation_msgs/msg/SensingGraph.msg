# The sensing digraph of Section 3.2, published by range_sensor_sim on /formation/sensing_graph.
# A directed edge i -> j means robot j is within robot i's range: |x_i - x_j| <= delta_i.

std_msgs/Header header            # stamp: time of the pose snapshot; frame_id: the world frame
uint32[] robot_ids                # the nodes, ascending; indices below refer to this order
float64[] sensing_ranges          # delta_i per node [m]
float64[] positions               # x_i per node, flat [x y z ...], 3 per node [m; world frame]
uint32[] edge_from                # observer i of each edge (robot id)
uint32[] edge_to                  # sensed robot j of each edge (robot id)
