"""formation_ros."""
