"""The ``sweep`` subcommand moved to :mod:`formation_coordinator.sweep.command`.

``cli.py`` still loads it as ``sweep_command`` (``_module('sweep_command')``, ``_DELEGATED``); once
cli.py names ``sweep.command`` instead, this module goes.
"""

from .sweep.command import add_sweep_parser, run_sweep

__all__ = ['add_sweep_parser', 'run_sweep']
