"""The physics world: the robots' bodies in one MuJoCo world (world.py, ROS-free; node.py, the node)."""
