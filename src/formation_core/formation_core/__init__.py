"""formation_core."""
