"""The scenario runner: a scenario as a real ROS 2 graph of separate processes on one DDS domain.

``run_scenario`` loads and validates the scenario, leases a free domain id, starts the recorder,
leader, monitor and sensor simulator (first, so that they hold low DDS participant ids and hear
every robot: LOCALHOST discovery reaches only the first 32 participants of a host), then one
robot_agent process per robot (or one ``robot_host`` process for all), with the executables and
``--ros-args`` that ``ros2 run`` would use. It waits, with a deadline, until every robot reports
and the recorder has subscribed to every topic, then tells the leader to start
(``/formation/start``) and waits until every robot reports ``STATE_TRACKING``; runs for the duration, stops everything
(monitor and leader, then the sensor, then the robots, the recorder last; SIGINT, then escalation) also on failure or
Ctrl-C, and summarises the recorded bag.

Time: the graph runs on wall time. Every node takes time from its own clock, so the same nodes
run on ``use_sim_time`` with a ``/clock`` (e.g. replaying a bag); the runner does not publish a
``/clock`` because its processes are independent and free-running: a simulated clock only helps
when something steps the whole graph in lock-step, and nothing does here.
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import shutil
import time
from dataclasses import dataclass

import yaml

from formation_core.scenario import Scenario, load_scenario
from formation_ros import names

from .processes import ProcessGroup, dds_environment, find_executable, lease_domain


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
    quiet: bool = False


class RunFailed(RuntimeError):
    """The graph did not come up, or a node crashed; the message says which and shows its log."""


def default_out_dir(scenario: Scenario, root: pathlib.Path) -> pathlib.Path:
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    return root / 'runs' / f'{scenario.name}-{stamp}'


def robot_params_file(scenario: Scenario, robot_id: int, path: pathlib.Path) -> pathlib.Path:
    """Write robot ``robot_id``'s ``--params-file`` (node ``/robot_<id>/robot_agent``)."""
    from robot_agent.config import robot_parameters
    params = {f'{names.robot_namespace(robot_id)}/robot_agent': {'ros__parameters': robot_parameters(scenario, robot_id)}}
    path.write_text(yaml.safe_dump(params, sort_keys=False))
    return path


def sensor_arguments(scenario: Scenario) -> list[str]:
    """``-p`` items of range_sensor_sim for the scenario's ``sensing`` section (the ideal sensor by default)."""
    model, seed = scenario.sensing.model, scenario.sensing.seed
    values = {'noise_std_m': model.noise_std, 'noise_std_per_m': model.noise_std_per_m,
              'detection_p_near': model.p_near, 'detection_p_far': model.p_far, 'fov_rad': model.fov,
              'latency_s': model.latency}
    args = []
    for name, value in values.items():
        args += ['-p', f'{name}:={float(value)!r}']
    return args + ['-p', f'seed:={int(seed)}']


def _log(options: RunOptions, text: str) -> None:
    if not options.quiet:
        print(f'[formation run] {text}', flush=True)


def run_scenario(scenario_path: pathlib.Path, options: RunOptions) -> dict:
    """Run a scenario as a node graph; return the summary (also written to ``out_dir/summary.json``).

    Raises:
        ScenarioError: the scenario is invalid (nothing was started).
        RunFailed: the graph did not come up in time or a process exited early.
    """
    scenario = load_scenario(scenario_path)
    if options.hosting not in ('process', 'shared'):
        raise ValueError(f"hosting must be 'process' or 'shared', got {options.hosting!r}")
    duration = scenario.duration if options.duration is None else float(options.duration)
    if not duration > 0:
        raise ValueError(f'duration must be > 0, got {duration}')
    max_robots = 32 - 5
    if options.hosting == 'process' and options.discovery_range == 'LOCALHOST' and scenario.size > max_robots:
        raise ValueError(f'{scenario.size} robot processes exceed LOCALHOST discovery (32 participants per host, '
                         f'{max_robots} robots with the runner and 4 shared nodes): use --hosting shared')
    unknown = sorted(set(options.external_robots) - set(int(i) for i in scenario.ids))
    if unknown:
        raise ValueError(f'external_robots {unknown} are not robots of the scenario {scenario.ids.tolist()}')
    out = pathlib.Path(options.out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f'run folder {out} exists and is not empty')
    (out / 'params').mkdir(parents=True, exist_ok=True)
    scenario_copy = out / 'scenario.yaml'
    shutil.copyfile(scenario_path, scenario_copy)

    lease = lease_domain(options.domain_id)
    env = dds_environment(lease.domain_id, options.discovery_range)
    _log(options, f'scenario {scenario.name}: {scenario.size} robots, {duration:g} s, domain {lease.domain_id}, '
                  f'robots hosted {"one per process" if options.hosting == "process" else "in one process"}')
    group = ProcessGroup(out / 'logs', env)
    watcher = None
    try:
        sc = str(scenario_copy)
        ids = [int(i) for i in scenario.ids]
        # Shared nodes first: they hold low DDS participant ids and so hear every robot.
        group.start('recorder', [str(find_executable('formation_coordinator', 'recorder')), '--ros-args',
                                 '-p', f'output_dir:={out / "bag"}'])
        group.start('leader', [str(find_executable('formation_coordinator', 'leader')), '--ros-args',
                               '-p', f'scenario_file:={sc}', '-p', 'start_on_command:=true'])
        group.start('monitor', [str(find_executable('formation_coordinator', 'monitor')), '--ros-args',
                                '-p', f'scenario_file:={sc}'])
        group.start('range_sensor_sim', [
            str(find_executable('range_sensor_sim', 'range_sensor_sim')), '--ros-args',
            '-p', f'robot_ids:={json.dumps(ids)}',
            '-p', f'sensing_ranges_m:={json.dumps([float(r) for r in scenario.sensing_ranges])}',
            '-p', f'rate_hz:={float(scenario.rates.sensor_hz)}',
            '-p', f'stale_timeout_s:={float(scenario.stale_timeout)}',
            *sensor_arguments(scenario)])
        if options.markers:
            group.start('markers', [str(find_executable('formation_coordinator', 'markers')), '--ros-args',
                                    '-p', f'scenario_file:={sc}'])
        local_ids = [i for i in ids if i not in options.external_robots]
        if options.external_robots:
            _log(options, f'waiting for robots {list(options.external_robots)} to be started outside the runner')
        if options.hosting == 'process':
            exe = str(find_executable('robot_agent', 'robot_agent'))
            for robot_id in local_ids:
                params = robot_params_file(scenario, robot_id, out / 'params' / f'robot_{robot_id}.yaml')
                group.start(f'robot_{robot_id}', [
                    exe, '--ros-args', '-r', f'__ns:={names.robot_namespace(robot_id)}',
                    '--params-file', str(params), *options.extra_robot_args])
        elif local_ids:
            group.start('robot_host', [
                str(find_executable('robot_agent', 'robot_host')), '--ros-args', '-p', f'scenario_file:={sc}',
                '-p', f'robot_ids:={json.dumps(local_ids)}', *options.extra_robot_args])

        from .watcher import GraphWatcher
        watcher = GraphWatcher(lease.domain_id, options.discovery_range, ids)
        deadline = time.monotonic() + options.startup_timeout

        def wait_for(condition, what):
            while not condition():
                _raise_if_failed(group)
                if time.monotonic() > deadline:
                    missing = watcher.not_tracking()
                    raise RunFailed(f'graph did not come up within {options.startup_timeout:g} s: {what()}'
                                    + _tails(group, ['recorder'] + [f'robot_{i}' for i in missing]))
                watcher.spin(0.1)

        # 1. every robot reports, the monitor knows the class and the recorder hears every topic;
        # 2. start; 3. every robot tracks.
        wait_for(lambda: (len(watcher.reporting()) == len(ids) and watcher.monitor_ready()
                          and not watcher.unrecorded_topics()),
                 lambda: f'robots reporting {watcher.reporting()} of {ids}, monitor ready {watcher.monitor_ready()}, '
                         f'topics not yet recorded {watcher.unrecorded_topics()}')
        watcher.send_start()
        wait_for(watcher.all_tracking, lambda: f'robots {watcher.not_tracking()} never reported tracking')
        _log(options, f'graph up: all {len(ids)} robots tracking; running for {duration:g} s')
        end = time.monotonic() + duration
        next_report = time.monotonic() + 5.0
        while time.monotonic() < end:
            _raise_if_failed(group)
            watcher.spin(0.1)
            if time.monotonic() >= next_report:
                next_report += 5.0
                _log(options, watcher.progress_line())
    finally:
        if watcher is not None:
            watcher.close()
        # Monitor and leader first, so that the bag's last formation status is the run's state (not
        # robots going stale while they exit); then the sensor and robots; the recorder last.
        codes = group.stop(stages=[[p for p in group.processes if p.name in ('monitor', 'leader', 'markers')],
                                   [p for p in group.processes if p.name == 'range_sensor_sim'],
                                   [p for p in group.processes if p.name.startswith('robot_')]])
        lease.release()
    bad = {name: code for name, code in codes.items() if code not in (0, -2, -15)}
    from .summary import summarize_run
    summary = summarize_run(out / 'bag', scenario, duration)
    summary['domain_id'] = lease.domain_id
    summary['hosting'] = options.hosting
    summary['exit_codes'] = codes
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if bad:
        _log(options, f'warning: processes ended abnormally at stop (killed after the grace period): {bad}')
    return summary


def _raise_if_failed(group: ProcessGroup) -> None:
    dead = group.failed()
    if dead:
        proc = dead[0]
        raise RunFailed(f'{proc.name} exited with code {proc.popen.returncode} before the run ended'
                        + _tails(group, [p.name for p in dead]))


def _tails(group: ProcessGroup, wanted: list[str]) -> str:
    parts = []
    for proc in group.processes:
        if proc.name in wanted:
            parts.append(f'\n--- {proc.name} ({proc.log_path}) ---\n{proc.log_tail()}')
    return ''.join(parts)


def repo_root() -> pathlib.Path:
    """The workspace root (``FORMATION_ROOT`` set by ./formation, else the current directory)."""
    return pathlib.Path(os.environ.get('FORMATION_ROOT', os.getcwd()))
