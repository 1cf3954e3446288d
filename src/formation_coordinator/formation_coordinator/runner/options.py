"""How a scenario run is asked for, checked before anything starts (no rclpy: the CLI checks
options on machines where no DDS may start)."""

from __future__ import annotations

import datetime
import os
import pathlib
import re
from dataclasses import dataclass

from formation_core.scenario import Scenario
from formation_ros.config import DEFAULT_EXECUTOR, EXECUTORS

CLOCKS = ('lockstep', 'wall')
#: ROS_AUTOMATIC_DISCOVERY_RANGE of every process of a run: LOCALHOST (the default) keeps a run on
#: this machine; SUBNET reaches robots on other machines (docs/faults.md).
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET')
#: LOCALHOST discovery reaches the first 32 participants of a host (ENVIRONMENT.md): the runner's
#: watcher and the shared nodes (recorder, leader, monitor, sensor, markers) take these.
LOCALHOST_PARTICIPANTS = 32
SHARED_PARTICIPANTS = 6


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Attributes:
        out_dir: run folder (created; must not hold a previous run).
        duration: run length override [s]; None: the scenario's.
        domain_id: ROS_DOMAIN_ID to use; None: lease a free one.
        hosting: ``'process'`` (one process per robot, the default) or ``'shared'`` (all robots in one).
        startup_timeout: deadline for every robot to report tracking [s].
        discovery_range: ROS_AUTOMATIC_DISCOVERY_RANGE of every process.
        extra_robot_args: extra ``--ros-args`` items for every robot process (tests use it).
        external_robots: ids of robots the runner does not start but waits for (started by hand,
            e.g. with ``ros2 run robot_agent robot_agent``, or on another machine).
        markers: also start the ``markers`` node (``/formation/markers`` for RViz/Foxglove).
        live_port: also start the ``live_view`` node: a Foxglove WebSocket server on this TCP port.
        clock: ``'lockstep'`` (default: equal to the batch simulator) or ``'wall'`` (free-running).
        real_time_factor: lock-step pacing, sim time / wall time at most this; 0: as fast as possible.
        step_timeout: lock-step: wall time [s] a node waits for a tick's input before it goes on
            without the late robot (the tick is then listed as not lock-step).
        respawn: restart nodes the runner started that exit before the end (docs/faults.md). On
            wall time every node: a robot resumes from its last reported state, the leader from its
            last s0, the recorder continues the bag. In lock-step (``hosting`` ``'process'``) every
            node resumes the tick it had reached exactly (a robot its plant state, the leader its
            s0, the sensor and the monitor the next tick they sense or report), so the run still
            equals the batch simulator. Every outage is listed in summary.json.
        respawn_backoff: wait before the first restart of a node [s]; doubled for each further
            restart of the same node, at most :data:`MAX_BACKOFF`.
        max_restarts: restarts allowed per node; one more exit ends the run with its log.
        executor: the executor every node process spins in (the nodes' ``executor`` parameter):
            ``'events'`` (rclpy's EventsExecutor, the default) or ``'single_threaded'``
            (rclpy's SingleThreadedExecutor: the stable fallback, at more CPU per message).
    """

    out_dir: pathlib.Path
    duration: float | None = None
    domain_id: int | None = None
    hosting: str = 'process'
    startup_timeout: float = 60.0
    discovery_range: str = 'LOCALHOST'
    extra_robot_args: tuple[str, ...] = ()
    external_robots: tuple[int, ...] = ()
    markers: bool = False
    live_port: int | None = None
    quiet: bool = False
    clock: str = 'lockstep'
    real_time_factor: float = 0.0
    step_timeout: float = 5.0
    respawn: bool = False
    respawn_backoff: float = 0.5
    max_restarts: int = 5
    executor: str = DEFAULT_EXECUTOR


#: The longest wait before a restart [s] (the back-off doubles per restart of the same node).
MAX_BACKOFF = 8.0


class RunFailed(RuntimeError):
    """The graph did not come up, or a node crashed; the message says which and shows its log."""


def default_out_dir(scenario: Scenario, root: pathlib.Path) -> pathlib.Path:
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    return root / 'runs' / f'{scenario.name}-{stamp}'


def check_options(scenario: Scenario, options: RunOptions) -> float:
    """Validate ``options`` against ``scenario`` (nothing started yet); return the duration [s]."""
    if options.hosting not in ('process', 'shared'):
        raise ValueError(f"hosting must be 'process' or 'shared', got {options.hosting!r}")
    if options.executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {options.executor!r}")
    if options.clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}, got {options.clock!r}")
    if options.discovery_range not in DISCOVERY_RANGES:
        raise ValueError(f'discovery_range must be one of {DISCOVERY_RANGES}, got {options.discovery_range!r}')
    duration = scenario.duration if options.duration is None else float(options.duration)
    if not duration > 0:
        raise ValueError(f'duration must be > 0, got {duration}')
    if not (options.real_time_factor >= 0 and options.real_time_factor < float('inf')):
        raise ValueError(f'real_time_factor must be a finite number >= 0 (0: as fast as possible), '
                         f'got {options.real_time_factor}')
    if options.live_port is not None and not 0 < options.live_port <= 65535:
        raise ValueError(f'live_port must be a TCP port in 1..65535, got {options.live_port}')
    if not options.step_timeout > 0:
        raise ValueError(f'step_timeout must be > 0 [s], got {options.step_timeout}')
    if not (0.0 <= options.respawn_backoff <= MAX_BACKOFF):
        raise ValueError(f'respawn_backoff must be in [0, {MAX_BACKOFF:g}] [s], got {options.respawn_backoff}')
    if isinstance(options.max_restarts, bool) or not isinstance(options.max_restarts, int) or options.max_restarts < 1:
        raise ValueError(f'max_restarts must be an integer >= 1, got {options.max_restarts!r}')
    max_robots = LOCALHOST_PARTICIPANTS - SHARED_PARTICIPANTS - (scenario.world is not None)   # the world: one more
    if options.hosting == 'process' and options.discovery_range == 'LOCALHOST' and scenario.size > max_robots:
        raise ValueError(f'{scenario.size} robot processes exceed LOCALHOST discovery ({LOCALHOST_PARTICIPANTS} '
                         f'participants per host, {max_robots} robots besides the runner and the shared nodes): '
                         f'use --hosting shared')
    unknown = sorted(set(options.external_robots) - set(int(i) for i in scenario.ids))
    if unknown:
        raise ValueError(f'external_robots {unknown} are not robots of the scenario {scenario.ids.tolist()}')
    if scenario.world is not None:
        if options.respawn:
            raise ValueError('a run with a physics world (the scenario\'s world section) does not restart nodes: '
                             'a restarted world would put the bodies back at their start; drop --respawn')
    if options.clock == 'lockstep':
        if options.external_robots:
            raise ValueError('external robots run on wall time: use --clock wall')
        rates = scenario.rates
        for name in ('leader_hz', 'sensor_hz'):
            if getattr(rates, name) != rates.control_hz:
                raise ValueError(f'rates.{name} must equal rates.control_hz ({rates.control_hz:g} Hz) in a lock-step '
                                 f'run (the sensor and the leader act once per control tick), got '
                                 f'{getattr(rates, name):g}: change the scenario or use --clock wall')
    return duration


_NOT_LOCKSTEP = re.compile(r'tick (\d+) \(t = ([0-9.]+) s\) not lock-step: no (pose|status) of robots \[([0-9, ]*)\]')


def not_lockstep_ticks(log_dir: pathlib.Path) -> list[dict]:
    """Every tick a node went on without a late robot (from the leader's and the sensor's logs)."""
    found = []
    for node in ('leader', 'range_sensor_sim'):
        path = pathlib.Path(log_dir) / f'{node}.log'
        if not path.is_file():
            continue
        for match in _NOT_LOCKSTEP.finditer(path.read_text(errors='replace')):
            found.append({'node': node, 'tick': int(match.group(1)), 'time_s': float(match.group(2)),
                          'missing': match.group(3),
                          'robots': [int(v) for v in match.group(4).replace(',', ' ').split()]})
    return sorted(found, key=lambda e: (e['tick'], e['node']))


def repo_root() -> pathlib.Path:
    """The workspace root (``FORMATION_ROOT`` set by ./formation, else the current directory)."""
    return pathlib.Path(os.environ.get('FORMATION_ROOT', os.getcwd()))
