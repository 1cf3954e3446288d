"""Topic names and frames, defined once.

Per-robot topics are relative: a node started under ``-r __ns:=/robot_<id>`` resolves ``pose`` to
``/robot_<id>/pose``. The few shared topics are absolute.
"""

WORLD_FRAME = 'world'

#: How a node steps (README, "Lock-step and wall time"): tick by tick on the run's clock, or free-running.
CLOCK_MODES = ('lockstep', 'wall')
CLOCK = '/clock'                 # rosgraph_msgs/Clock, the lock-step run's clock (published by the leader)

# Relative, per robot (under /robot_<id>).
POSE = 'pose'                    # geometry_msgs/PoseStamped, true pose [m; world]
REFERENCE = 'reference'          # geometry_msgs/PoseStamped, reference x_id [m; world]
STATUS = 'status'                # formation_msgs/RobotStatus
NEIGHBOURS = 'neighbours'        # formation_msgs/NeighbourSet, delivered by range_sensor_sim

# Shared.
LEADER_STATE = '/formation/leader'          # formation_msgs/LeaderState
SENSING_GRAPH = '/formation/sensing_graph'  # formation_msgs/SensingGraph
NEIGHBOUR_SETS = '/formation/neighbour_sets'  # formation_msgs/NeighbourSets: every robot's neighbours, for robot_host
ROBOT_STATES = '/formation/robot_states'  # formation_msgs/RobotStates: a lock-step robot_host's poses and statuses
FORMATION_STATUS = '/formation/status'      # formation_msgs/FormationStatus
START = '/formation/start'                  # std_msgs/Empty: the leader may start (see nodes/leader.py)
OUTAGES = '/formation/outages'              # formation_msgs/Outages: robots down until restarted (lock-step --respawn)
MARKERS = '/formation/markers'              # visualization_msgs/MarkerArray, for RViz and Foxglove
WORLD_STATUS = '/formation/world'            # formation_msgs/WorldStatus: the physics world's contacts, per period


def robot_topics(robot_id: int, hosted: bool = False) -> list[str]:
    """Every topic robot ``robot_id`` always has, absolute (its ``reference``, a copy of its
    status's, only when the robot is asked for it). A robot a robot_host steps (``hosted``) has only
    its status: its pose is in ``ROBOT_STATES``, its neighbour set in ``NEIGHBOUR_SETS``."""
    return [robot_topic(robot_id, t) for t in ((STATUS,) if hosted else (POSE, STATUS, NEIGHBOURS))]


def robot_namespace(robot_id: int) -> str:
    """``/robot_<id>``, the namespace of robot ``robot_id``."""
    return f'/robot_{int(robot_id)}'


def robot_topic(robot_id: int, name: str) -> str:
    """Absolute name of a per-robot topic, for nodes that talk to every robot."""
    return f'{robot_namespace(robot_id)}/{name}'
