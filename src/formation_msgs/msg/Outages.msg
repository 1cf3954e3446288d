# The nodes whose process the runner saw exit and has not restarted yet (a lock-step run with
# --respawn), on /formation/outages (latched, one message per change). While one is down the
# dataflow waits for it: the sensor and the leader do not go on without a tick's messages, and
# count their step timeout from the last restart.

std_msgs/Header header            # stamp: wall time of the change [s since epoch]; frame_id: the world frame
string[] nodes                    # the nodes down (robot_<id>, range_sensor_sim, leader, monitor, recorder, ...), sorted
