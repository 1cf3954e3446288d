"""Running a scenario as a ROS 2 node graph.

:mod:`.options` (what a run is asked for, checked before anything starts), :mod:`.runner` (the
run: processes, readiness, stop, summary), :mod:`.processes` (starting and stopping processes,
DDS domain leases, shared-memory clean-up), :mod:`.watcher` (the runner's own node),
:mod:`.summary` (a recorded run's short summary), :mod:`.replay` (republishing a bag).

The names below are importable from here. Those of :mod:`.runner` and :mod:`.replay` load rclpy,
whose import loads rcl, and rcl checks at load time that the RMW implementation exists (a wrong
``RMW_IMPLEMENTATION`` ends the process with code 102). So they are loaded on first use
(``__getattr__``): ``formation check``, ``batch``, ``analyze``, ``repair`` and ``sweep`` never
load ROS, and ``run``/``replay`` report bad options before they do.
"""

from __future__ import annotations

import importlib

from .options import (CLOCKS, LOCALHOST_PARTICIPANTS, SHARED_PARTICIPANTS, RunFailed, RunOptions, check_options,
                      default_out_dir, not_lockstep_ticks, repo_root)

#: name -> the module (of this package) that defines it, loaded when the name is first used.
_ROS_NAMES = {'run_scenario': 'runner', 'robot_params_file': 'runner', 'write_params_file': 'runner',
              'ReplayError': 'replay', 'ReplayResult': 'replay', 'BagReplayer': 'replay', 'replay_bag': 'replay',
              'format_result': 'replay'}

__all__ = ['CLOCKS', 'LOCALHOST_PARTICIPANTS', 'SHARED_PARTICIPANTS', 'RunFailed', 'RunOptions', 'check_options',
           'default_out_dir', 'not_lockstep_ticks', 'repo_root', *_ROS_NAMES]


def __getattr__(name: str):
    if name in _ROS_NAMES:
        value = getattr(importlib.import_module(f'.{_ROS_NAMES[name]}', __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
