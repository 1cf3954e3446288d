"""``python -m formation_coordinator.cli`` (what ./formation runs)."""

from . import main

main()
