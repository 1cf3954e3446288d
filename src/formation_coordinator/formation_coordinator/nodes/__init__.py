"""The graph's shared nodes: :mod:`.leader`, :mod:`.monitor`, :mod:`.recorder`, :mod:`.markers`.

Each is one node class written the same way (:mod:`formation_ros.node_main`), its validated
configuration in :mod:`.config` (no rclpy), and a console script of the same name
(``ros2 run formation_coordinator leader``).
"""
