"""formation_ros: the ROS glue every node of the graph shares.

:mod:`.names` (topic names, frames), :mod:`.qos` (QoS profiles), :mod:`.conversions`
(message <-> numpy, with validation of incoming messages), :mod:`.node_main` (a node's
``main()``: init, spin, shut down, fatal parameter errors).
"""
