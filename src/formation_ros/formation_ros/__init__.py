"""formation_ros: the ROS glue every node of the graph shares.

:mod:`.names` (topic names, frames, clock modes), :mod:`.qos` (QoS profiles), :mod:`.conversions`
(message <-> numpy for rclpy and rosbags messages alike, with validation of incoming messages; no
ROS imports), :mod:`.messages` (new geometry_msgs objects), :mod:`.codes` (class and state codes,
labels, colours), :mod:`.lockstep` (the tick grid), :mod:`.config` (``ConfigError`` and the checks
of the config dataclasses; no rclpy), :mod:`.node_main` (a node's ``main()`` and parameter
declaration), :mod:`.subscriptions` (subscriptions several nodes share).
"""
