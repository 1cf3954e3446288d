"""formation_coordinator."""
