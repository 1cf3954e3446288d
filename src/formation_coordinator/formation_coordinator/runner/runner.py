"""The scenario runner: a scenario as a real ROS 2 graph of separate processes on one DDS domain.

:func:`run_scenario` validates the scenario and the options, leases a domain (or uses the one the
caller holds), starts the recorder, leader, monitor and sensor simulator first, then the robots
(one process each, or one ``robot_host``), waits with deadlines until the graph is up, starts the
leader, runs for the duration on the ``lockstep`` or ``wall`` clock, stops every process in stages
(also on failure or Ctrl-C) and writes ``summary.json``. The sequence, the clocks and the reasons
are in docs/design.md, "The scenario runner", and docs/architecture.md.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import time

import yaml

from formation_core.scenario import Scenario, load_scenario
from formation_ros import names

from range_sensor_sim.config import sensor_parameters
from robot_agent.config import robot_parameters

from ..nodes.config import leader_parameters, markers_parameters, monitor_parameters
from .options import RunFailed, RunOptions, check_options, not_lockstep_ticks
from .processes import DomainLease, ProcessGroup, dds_environment, find_executable, lease_domain
from .summary import summarize_run
from .watcher import GraphWatcher


def write_params_file(path: pathlib.Path, node: str, params: dict) -> pathlib.Path:
    """Write a ``--params-file`` giving node ``node`` (a full name, or ``/**``) ``params``."""
    path.write_text(yaml.safe_dump({node: {'ros__parameters': params}}, sort_keys=False))
    return path


def robot_params_file(scenario: Scenario, robot_id: int, path: pathlib.Path, clock: str = 'wall') -> pathlib.Path:
    """Write robot ``robot_id``'s ``--params-file`` (node ``/robot_<id>/robot_agent``)."""
    params = robot_parameters(scenario, robot_id, clock)
    params['use_sim_time'] = clock == 'lockstep'
    return write_params_file(path, f'{names.robot_namespace(robot_id)}/robot_agent', params)


def _log(options: RunOptions, text: str) -> None:
    if not options.quiet:
        print(f'[formation run] {text}', flush=True)


def run_scenario(scenario_path: pathlib.Path, options: RunOptions, lease: DomainLease | None = None) -> dict:
    """Run a scenario as a node graph; return the summary (also written to ``out_dir/summary.json``).

    ``lease``: a domain the caller holds (and releases; e.g. a test that starts nodes of its own
    on it); by default the run leases ``options.domain_id`` or a free one and releases it at the end.

    Raises:
        ScenarioError: the scenario is invalid (nothing was started).
        RunFailed: the graph did not come up in time or a process exited early.
    """
    scenario = load_scenario(scenario_path)
    duration = check_options(scenario, options)
    lockstep = options.clock == 'lockstep'
    out = pathlib.Path(options.out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f'run folder {out} exists and is not empty')
    params_dir = out / 'params'
    params_dir.mkdir(parents=True, exist_ok=True)
    scenario_copy = out / 'scenario.yaml'
    shutil.copyfile(scenario_path, scenario_copy)
    ticks = int(round(duration * scenario.rates.control_hz))

    if lease is not None and options.domain_id is not None and options.domain_id != lease.domain_id:
        raise ValueError(f'domain_id {options.domain_id} is not the held lease\'s domain {lease.domain_id}')
    own_lease = lease is None
    if own_lease:
        lease = lease_domain(options.domain_id)
    env = dds_environment(lease.domain_id, options.discovery_range)
    pace = ('as fast as possible' if options.real_time_factor == 0 else f'at {options.real_time_factor:g} x real time')
    _log(options, f'scenario {scenario.name}: {scenario.size} robots, {duration:g} s, domain {lease.domain_id}, '
                  f'robots hosted {"one per process" if options.hosting == "process" else "in one process"}, '
                  + (f'lock-step ({ticks} ticks, {pace})' if lockstep else 'wall time'))
    group = ProcessGroup(out / 'logs', env)
    watcher = None
    timing = {}
    try:
        sc = str(scenario_copy)
        ids = [int(i) for i in scenario.ids]
        common = {'use_sim_time': lockstep}
        clock = {'clock_mode': options.clock}

        def start_node(name, package, executable, params):
            path = write_params_file(params_dir / f'{name}.yaml', '/**', {**common, **params})
            group.start(name, [str(find_executable(package, executable)), '--ros-args', '--params-file', str(path)])

        # Shared nodes first: they hold low DDS participant ids and so hear every robot.
        # The recorder logs receive times on wall time (its discovery and flush timers are wall timers).
        start_node('recorder', 'formation_coordinator', 'recorder', {'output_dir': str(out / 'bag'),
                                                                      'use_sim_time': False})
        start_node('leader', 'formation_coordinator', 'leader', leader_parameters(
            sc, options.clock, duration, options.step_timeout, options.real_time_factor, start_on_command=True))
        start_node('monitor', 'formation_coordinator', 'monitor', monitor_parameters(sc, options.clock))
        start_node('range_sensor_sim', 'range_sensor_sim', 'range_sensor_sim',
                   sensor_parameters(scenario, options.clock, options.step_timeout))
        if options.markers:
            start_node('markers', 'formation_coordinator', 'markers', markers_parameters(sc))
        if options.live_port is not None:
            start_node('live_view', 'formation_coordinator', 'live_view', {'port': int(options.live_port)})
            _log(options, f'live view: open ws://<this host>:{options.live_port} in Foxglove ("Open connection")')
        local_ids = [i for i in ids if i not in options.external_robots]
        if options.external_robots:
            _log(options, f'waiting for robots {list(options.external_robots)} to be started outside the runner')
        if options.hosting == 'process':
            exe = str(find_executable('robot_agent', 'robot_agent'))
            for robot_id in local_ids:
                params = robot_params_file(scenario, robot_id, params_dir / f'robot_{robot_id}.yaml', options.clock)
                group.start(f'robot_{robot_id}', [
                    exe, '--ros-args', '-r', f'__ns:={names.robot_namespace(robot_id)}',
                    '--params-file', str(params), *options.extra_robot_args])
        elif local_ids:
            path = write_params_file(params_dir / 'robot_host.yaml', '/**', {
                **common, **clock, 'scenario_file': sc, 'robot_ids': local_ids})
            group.start('robot_host', [str(find_executable('robot_agent', 'robot_host')), '--ros-args',
                                       '--params-file', str(path), *options.extra_robot_args])

        watcher = GraphWatcher(lease.domain_id, options.discovery_range, ids)
        deadline = time.monotonic() + options.startup_timeout

        def wait_for(condition, what):
            while not condition():
                _raise_if_failed(group, watcher)
                if time.monotonic() > deadline:
                    missing = watcher.not_tracking()
                    raise RunFailed(f'graph did not come up within {options.startup_timeout:g} s: {what()}'
                                    + _tails(group, ['recorder'] + [f'robot_{i}' for i in missing]))
                watcher.spin(0.1)

        # 1. every robot reports (lock-step: READY, it holds its inputs of t_0), the monitor knows the
        # class and the recorder hears every topic; 2. start; 3. every robot tracks.
        reporting = watcher.ready if lockstep else watcher.reporting
        # Lock-step: tick 0 is announced until the start; start once the bag holds it on every topic.
        graph_topics = [names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS,
                        *(t for i in ids for t in names.robot_topics(i))]

        def not_in_bag():
            counts = _recorded_counts(out / 'bag')
            return [t for t in graph_topics if counts.get(t, 0) == 0] if lockstep else []

        wait_for(lambda: (len(reporting()) == len(ids) and watcher.monitor_ready()
                          and not watcher.unrecorded_topics() and not not_in_bag()),
                 lambda: f'robots {"ready" if lockstep else "reporting"} {reporting()} of {ids}, monitor ready '
                         f'{watcher.monitor_ready()}, topics not yet recorded {watcher.unrecorded_topics()}, '
                         f'topics without a message in the bag {not_in_bag()}')
        watcher.send_start()
        wall_start, epoch_start = time.monotonic(), time.time()
        wait_for(watcher.all_tracking, lambda: f'robots {watcher.not_tracking()} never reported tracking')
        _log(options, f'graph up: all {len(ids)} robots tracking; running for {duration:g} s')
        next_report = time.monotonic() + 5.0
        if lockstep:
            final_ns = round(ticks * 1e9 / scenario.rates.control_hz)
            while (watcher.clock_ns or 0) < final_ns:
                _raise_if_failed(group, watcher)
                watcher.spin(0.1)
                if time.monotonic() >= next_report:
                    next_report += 5.0
                    _log(options, _lockstep_progress(watcher, wall_start, duration, scenario.size))
            wall = time.monotonic() - wall_start
            timing = {'wall_time_s': wall, 'real_time_factor': duration / wall,
                      'robot_ticks_per_s': scenario.size * ticks / wall,
                      'ticks_wall_window': [epoch_start, epoch_start + wall]}   # [s since epoch]
            _log(options, f'last tick reached in {wall:.1f} s of wall time: real-time factor '
                          f'{timing["real_time_factor"]:.2f}, {timing["robot_ticks_per_s"]:.0f} robot-ticks/s')
            drained = _wait_for_recorder(out / 'bag', ids, ticks + 1, group, timeout=60.0)
            if not drained:
                _log(options, 'warning: the recorder had not written every tick 60 s after the last one')
        else:
            end = time.monotonic() + duration
            while time.monotonic() < end:
                _raise_if_failed(group, watcher)
                watcher.spin(0.1)
                if time.monotonic() >= next_report:
                    next_report += 5.0
                    _log(options, watcher.progress_line())
    finally:
        if watcher is not None:
            watcher.close()
        # Monitor and leader first, so that the bag's last formation status is the run's state (not
        # robots going stale while they exit); then the sensor and robots; the recorder last.
        codes = group.stop(stages=[[p for p in group.processes if p.name in ('monitor', 'leader', 'markers', 'live_view')],
                                   [p for p in group.processes if p.name == 'range_sensor_sim'],
                                   [p for p in group.processes if p.name.startswith('robot_')]])
        if own_lease:
            lease.release()
    bad = {name: code for name, code in codes.items() if code not in (0, -2, -15)}
    summary = summarize_run(out / 'bag', scenario, duration)
    summary['domain_id'] = lease.domain_id
    summary['hosting'] = options.hosting
    summary['clock'] = options.clock
    summary['exit_codes'] = codes
    if lockstep:
        summary.update(timing)
        summary['ticks'] = ticks
        summary['not_lockstep_ticks'] = not_lockstep_ticks(out / 'logs')
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if bad:
        _log(options, f'warning: processes ended abnormally at stop (killed after the grace period): {bad}')
    return summary


def _lockstep_progress(watcher: GraphWatcher, wall_start: float, duration: float, robots: int) -> str:
    t = (watcher.clock_ns or 0) * 1e-9
    wall = max(time.monotonic() - wall_start, 1e-9)
    return f't = {t:.2f} / {duration:g} s, real-time factor {t / wall:.2f}; ' + watcher.progress_line()


def _wait_for_recorder(bag: pathlib.Path, ids: list[int], expected: int, group: ProcessGroup,
                       timeout: float) -> bool:
    """Wait until the recorder's metadata.yaml counts ``expected`` statuses of every robot."""
    topics = [names.robot_topic(i, names.STATUS) for i in ids]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        counts = _recorded_counts(bag)
        if all(counts.get(t, 0) >= expected for t in topics):
            time.sleep(1.0)                              # one more flush period for the other topics
            return True
        if not any(p.alive() for p in group.processes if p.name == 'recorder'):
            return False
        time.sleep(0.25)
    return False


def _recorded_counts(bag: pathlib.Path) -> dict[str, int]:
    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
        topics = meta['rosbag2_bagfile_information']['topics_with_message_count']
        return {t['topic_metadata']['name']: int(t['message_count']) for t in topics}
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return {}


def _raise_if_failed(group: ProcessGroup, watcher: GraphWatcher | None = None) -> None:
    dead = group.failed()
    if dead:
        proc = dead[0]
        when = ''
        if watcher is not None and watcher.clock_ns is not None:
            when = f' (last lock-step tick t = {watcher.clock_ns * 1e-9:.3f} s)'
        raise RunFailed(f'{proc.name} exited with code {proc.popen.returncode} before the run ended{when}'
                        + _tails(group, [p.name for p in dead]))


def _tails(group: ProcessGroup, wanted: list[str]) -> str:
    parts = []
    for proc in group.processes:
        if proc.name in wanted:
            parts.append(f'\n--- {proc.name} ({proc.log_path}) ---\n{proc.log_tail()}')
    return ''.join(parts)
