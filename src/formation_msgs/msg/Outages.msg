# The robots whose process the runner saw exit and has not restarted yet (a lock-step run with
# --respawn), on /formation/outages (latched, one message per change). The sensor and the leader
# wait for these robots' messages instead of going on without them, and count their step timeout
# from the restart.

std_msgs/Header header            # stamp: wall time of the change [s since epoch]; frame_id: the world frame
uint32[] robot_ids                # the robots down, ascending
