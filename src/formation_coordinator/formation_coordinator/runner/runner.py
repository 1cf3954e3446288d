"""The scenario runner: a scenario as a real ROS 2 graph of separate processes on one DDS domain.

:func:`run_scenario` validates the scenario and the options, leases a domain (or uses the one the
caller holds), starts the recorder, leader, monitor and sensor simulator first, then the robots
(one process each, or one ``robot_host``), waits with deadlines until the graph is up, starts the
leader, runs for the duration on the ``lockstep`` or ``wall`` clock, stops every process in stages
(also on failure or Ctrl-C) and writes ``summary.json``. The sequence, the clocks and the reasons
are in docs/design.md, "The scenario runner", and docs/architecture.md. With ``respawn`` (wall
time) a node that exits is restarted where it was instead of ending the run (:class:`Supervisor`;
docs/faults.md).
"""

from __future__ import annotations

import json
import pathlib
import shutil
import signal
import socket
import time
from collections.abc import Callable

import yaml

from formation_bag import metadata_topics, read_metadata
from formation_core.scenario import Scenario, load_scenario
from formation_ros import names
from formation_ros.config import DEFAULT_EXECUTOR, EXECUTOR_PARAMETER

from range_sensor_sim.config import sensor_parameters
from robot_agent.config import robot_parameters

from ..nodes.config import leader_parameters, markers_parameters, monitor_parameters
from ..progress import Progress, progress_mode
from .options import MAX_BACKOFF, RunFailed, RunOptions, check_options, not_lockstep_ticks
from .processes import (DomainLease, ManagedProcess, ProcessGroup, dds_environment, find_executable, lease_domain,
                        signals_deferred, terminate_as_interrupt)
from .summary import summarize_run, tick_record, unrecovered
from .watcher import GraphWatcher


def write_params_file(path: pathlib.Path, node: str, params: dict) -> pathlib.Path:
    """Write a ``--params-file`` giving node ``node`` (a full name, or ``/**``) ``params``."""
    path.write_text(yaml.safe_dump({node: {'ros__parameters': params}}, sort_keys=False))
    return path


def robot_params_file(scenario: Scenario, robot_id: int, path: pathlib.Path, clock: str = 'wall',
                      executor: str = DEFAULT_EXECUTOR) -> pathlib.Path:
    """Write robot ``robot_id``'s ``--params-file`` (node ``/robot_<id>/robot_agent``; ``executor``:
    the process's executor, formation_ros.node_main)."""
    params = robot_parameters(scenario, robot_id, clock)
    params['use_sim_time'] = clock == 'lockstep'
    params[EXECUTOR_PARAMETER] = executor
    return write_params_file(path, f'{names.robot_namespace(robot_id)}/robot_agent', params)


def _log(options: RunOptions, text: str) -> None:
    if not options.quiet:
        print(f'[formation run] {text}', flush=True)


#: What a restarted process is called in the group (and its log ``<name>.restart<n>.log``).
RESTART_SUFFIX = '.restart'


def node_name(process_name: str) -> str:
    """The node a process of the group runs (``robot_3.restart2`` -> ``robot_3``)."""
    return process_name.split(RESTART_SUFFIX)[0]


class Supervisor:
    """Watches the run's processes: without ``respawn`` the first exit ends the run (RunFailed, with
    the log); with it, each exited node is restarted after a back-off (``respawn_backoff``, doubled
    per restart of the same node, at most MAX_BACKOFF), at most ``max_restarts`` times, and each
    outage is recorded: node, exit code or signal, down from (exit seen), restarted, down to (its
    output heard again). Times are time.monotonic() until :meth:`outage_report` converts them to run
    time (seconds since the start command).

    ``launches[name](n)`` is the argv of the n-th start of node ``name`` (0: the first; n > 0 adds
    the resume parameters); ``back[name](since)`` tells whether the restarted node is up again.
    """

    def __init__(self, group: ProcessGroup, options: RunOptions, launches: dict[str, Callable[[int], list[str]]],
                 back: dict[str, Callable[[float], bool]], log_path: pathlib.Path, log: Callable[[str], None]) -> None:
        self._group = group
        self._options = options
        self._launches = launches
        self._back = back
        self._log_path = log_path
        self._log = log
        self.restarts: dict[str, int] = {}
        self.outages: list[dict] = []
        self._pending: dict[str, tuple[float, dict]] = {}   # node -> (restart at [s; monotonic], outage)
        self._awaiting: list[dict] = []                     # restarted, not yet heard again
        self.clock: Callable[[], float | None] = lambda: None  # the lock-step run's time, for messages
        self.down_changed: Callable[[set[str]], None] = lambda nodes: None   # the nodes down, not restarted yet
        # Lock-step: ``ticks('down', node)`` at its restart, the tick its state described when it
        # exited (the one it resumes); ``ticks('back', node)`` at the report, the first tick it
        # published after its restart (None: not known).
        self.ticks: Callable[[str, str], int | None] = lambda which, node: None

    @property
    def awaiting(self) -> bool:
        """A restarted node has not been heard again yet."""
        return bool(self._awaiting)

    def _note(self, text: str) -> None:
        self._log(text)
        with open(self._log_path, 'a') as f:
            f.write(f'{time.strftime("%H:%M:%S")} {text}\n')

    def poll(self) -> None:
        """Handle exits, due restarts and nodes that are back; raise RunFailed when the run must end."""
        now = time.monotonic()
        for proc in self._group.failed():
            self._exited(proc, now)
        for name, (due, outage) in list(self._pending.items()):
            if now >= due:
                del self._pending[name]
                n = self.restarts.get(name, 0) + 1
                self.restarts[name] = n
                outage['down_tick'] = self.ticks('down', name)
                self._group.start(f'{name}{RESTART_SUFFIX}{n}', self._launches[name](n))
                outage['restarted'] = time.monotonic()
                self.down_changed(set(self._pending))
                self._awaiting.append(outage)
                self._note(f'{name} restarted (restart {n} of at most {self._options.max_restarts}; log '
                           f'{name}{RESTART_SUFFIX}{n}.log)')
        for outage in list(self._awaiting):
            if self._back[outage['node']](outage['restarted']):
                outage['back'] = time.monotonic()
                self._awaiting.remove(outage)
                self._note(f"{outage['node']} is back: down {outage['back'] - outage['down']:.2f} s")

    def _exited(self, proc: ManagedProcess, now: float) -> None:
        name, code = node_name(proc.name), proc.popen.returncode
        if not self._options.respawn or name not in self._launches:
            when = ''
            t = self.clock()
            if t is not None:
                when = f' (last lock-step tick t = {t:.3f} s)'
            raise RunFailed(f'{proc.name} exited with code {code} before the run ended{when}'
                            + _tails(self._group, [proc.name]))
        done = self.restarts.get(name, 0)
        if done >= self._options.max_restarts:
            raise RunFailed(f'{name} exited with code {code} after {done} restarts (max_restarts '
                            f'{self._options.max_restarts})' + _tails(self._group, [proc.name]))
        self._group.processes.remove(proc)               # its exit is this outage's, not the stop's
        self._group.cleanup_shared_memory()              # a killed participant's files would disturb its successor
        outage = {'node': name, 'exit_code': code, 'signal': _signal_name(code), 'down': now,
                  'restarted': None, 'back': None, 'log': proc.log_path.name, 'down_tick': None}
        self.outages.append(outage)
        delay = min(self._options.respawn_backoff * 2.0 ** done, MAX_BACKOFF)
        self._pending[name] = (now + delay, outage)
        self.down_changed(set(self._pending))
        how = f'signal {outage["signal"]}' if outage['signal'] else f'code {code}'
        self._note(f'{name} exited ({how}); restarting it in {delay:g} s')

    def outage_report(self, origin: float | None, lockstep: bool = False) -> list[dict]:
        """Every outage with times in run time [s since the start command] (None: not restarted or not
        back before the end); in lock-step also ``down_at_tick``, the tick the node's state described
        when it exited (a robot's last status), and ``back_at_tick``, the first tick after it that the
        node published after its restart."""
        def run_time(t):
            return None if t is None or origin is None else round(t - origin, 3)
        report = []
        for o in self.outages:
            entry = {'node': o['node'], 'exit_code': o['exit_code'], 'signal': o['signal'],
                     'down_from_s': run_time(o['down']), 'restarted_s': run_time(o['restarted']),
                     'down_to_s': run_time(o['back']), 'log': o['log']}
            if lockstep:
                entry.update(down_at_tick=o['down_tick'], back_at_tick=self.ticks('back', o['node']))
            report.append(entry)
        return report


def _signal_name(code: int | None) -> str | None:
    if code is None or code >= 0:
        return None
    try:
        return signal.Signals(-code).name
    except ValueError:
        return str(-code)


def _bag_files(bag: pathlib.Path) -> int:
    """Files the bag's metadata.yaml lists (0 without a readable one)."""
    info, _ = read_metadata(bag)
    return len((info or {}).get('relative_file_paths') or ())


def _port_open(port: int) -> bool:
    try:
        with socket.create_connection(('127.0.0.1', port), timeout=0.2):
            return True
    except OSError:
        return False


def run_scenario(scenario_path: pathlib.Path, options: RunOptions, lease: DomainLease | None = None) -> dict:
    """Run a scenario as a node graph; return the summary (also written to ``out_dir/summary.json``).

    ``lease``: a domain the caller holds (and releases; e.g. a test that starts nodes of its own
    on it); by default the run leases ``options.domain_id`` or a free one and releases it at the end.

    SIGTERM, like Ctrl-C, stops the graph before the run ends with KeyboardInterrupt.

    Raises:
        ScenarioError: the scenario is invalid (nothing was started).
        RunFailed: the graph did not come up in time or a process exited early.
    """
    with terminate_as_interrupt():
        return _run_scenario(scenario_path, options, lease)


def _run_scenario(scenario_path: pathlib.Path, options: RunOptions, lease: DomainLease | None) -> dict:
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
    launches: dict[str, Callable[[int], list[str]]] = {}      # node -> argv of its n-th start
    back: dict[str, Callable[[float], bool]] = {}              # node -> "up again since t"
    supervisor = Supervisor(group, options, launches, back, out / 'logs' / 'respawn.log', lambda t: _log(options, t))
    start_mono = None
    try:
        sc = str(scenario_copy)
        ids = [int(i) for i in scenario.ids]
        common = {'use_sim_time': lockstep, EXECUTOR_PARAMETER: options.executor}
        hz = scenario.rates.control_hz
        clock = {'clock_mode': options.clock}

        def launch(name: str, argv: Callable[[int], list[str]]) -> None:
            launches[name] = argv
            group.start(name, argv(0))

        def restart_file(name: str, n: int) -> pathlib.Path:
            return params_dir / f'{name}{RESTART_SUFFIX}{n}.yaml'

        def start_node(name, package, executable, params, resume: Callable[[], dict | None] = lambda: None):
            exe = str(find_executable(package, executable))

            def argv(n: int) -> list[str]:
                if n:
                    watcher.spin(0.05)                # what the node published before its exit, all of it
                values = {**common, **params, **((resume() or {}) if n else {})}
                path = write_params_file(restart_file(name, n) if n else params_dir / f'{name}.yaml', '/**', values)
                return [exe, '--ros-args', '--params-file', str(path)]
            launch(name, argv)

        def heard(topic: str) -> Callable[[float], bool]:
            return lambda since: watcher.heard_since(topic, since)

        # Shared nodes first: they hold low DDS participant ids and so hear every robot.
        # The recorder logs receive times on wall time (its discovery and flush timers are wall timers);
        # restarted, it continues the same bag in a new file (append), and is back once metadata.yaml lists it.
        bag_files_before: list[int] = [0]

        def recorder_resume() -> dict:
            bag_files_before[0] = _bag_files(out / 'bag')
            return {'append': True}
        start_node('recorder', 'formation_coordinator', 'recorder', {'output_dir': str(out / 'bag'),
                                                                      'use_sim_time': False,
                                                                      'clock_mode': options.clock}, recorder_resume)
        back['recorder'] = lambda since: _bag_files(out / 'bag') > bag_files_before[0]
        local_ids = [i for i in ids if i not in options.external_robots]
        # A robot_host steps its robots from /formation/neighbour_sets (which the sensor then
        # publishes instead of their own sets) and sends their poses in /formation/robot_states
        # (robot_agent.host).
        hosted = tuple(local_ids) if options.hosting == 'shared' else ()
        start_node('leader', 'formation_coordinator', 'leader', leader_parameters(
            sc, options.clock, duration, options.step_timeout, options.real_time_factor, start_on_command=True,
            hosted=hosted), lambda: watcher.leader_resume(scenario.stale_timeout, hz if lockstep else None))
        back['leader'] = heard(names.LEADER_STATE)
        start_node('monitor', 'formation_coordinator', 'monitor', monitor_parameters(sc, options.clock, hosted),
                   lambda: watcher.monitor_resume(hz) if lockstep else None)
        back['monitor'] = heard(names.FORMATION_STATUS)
        start_node('range_sensor_sim', 'range_sensor_sim', 'range_sensor_sim',
                   sensor_parameters(scenario, options.clock, options.step_timeout, hosted),
                   lambda: watcher.sensor_resume(hz) if lockstep else None)
        back['range_sensor_sim'] = heard(names.SENSING_GRAPH)
        if scenario.world is not None:                # the robots' bodies: cmd_vel in, odom out
            start_node('physics_world', 'physics_world', 'physics_world',
                       {'scenario_file': sc, 'clock_mode': options.clock, 'duration_s': float(duration)})
        if options.markers:
            start_node('markers', 'formation_coordinator', 'markers', markers_parameters(sc))
            back['markers'] = heard(names.MARKERS)
        if options.live_port is not None:
            start_node('live_view', 'formation_coordinator', 'live_view', {'port': int(options.live_port)})
            back['live_view'] = lambda since: _port_open(int(options.live_port))
            _log(options, f'live view: open ws://<this host>:{options.live_port} in Foxglove ("Open connection")')
        if options.external_robots:
            _log(options, f'waiting for robots {list(options.external_robots)} to be started outside the runner')

        def robot_resume_file(name: str, n: int, robot_ids: list[int]) -> list[str]:
            """``--params-file`` of the resume parameters of ``robot_ids`` (restart ``n`` of ``name``)."""
            if not n:
                return []
            watcher.spin(0.05)                        # what the robot published before its exit, all of it
            entries = {}
            at_tick = watcher.resume_tick(robot_ids, hz) if lockstep else None
            for robot_id in robot_ids:
                values = watcher.robot_resume(robot_id, scenario.dimension, hz if lockstep else None, at_tick)
                if values is not None:
                    entries[f'{names.robot_namespace(robot_id)}/robot_agent'] = {'ros__parameters': values}
            if not entries:
                return []
            path = restart_file(name, n)
            path.write_text(yaml.safe_dump(entries, sort_keys=False))
            return ['--params-file', str(path)]

        def robots_heard(robot_ids: list[int]) -> Callable[[float], bool]:
            return lambda since: all(watcher.heard_since(names.robot_topic(i, names.STATUS), since) for i in robot_ids)

        if options.hosting == 'process':
            exe = str(find_executable('robot_agent', 'robot_agent'))
            for robot_id in local_ids:
                params = robot_params_file(scenario, robot_id, params_dir / f'robot_{robot_id}.yaml', options.clock,
                                           options.executor)
                name = f'robot_{robot_id}'
                launch(name, lambda n, robot_id=robot_id, name=name, params=params: [
                    exe, '--ros-args', '-r', f'__ns:={names.robot_namespace(robot_id)}', '--params-file', str(params),
                    *robot_resume_file(name, n, [robot_id]), *options.extra_robot_args])
                back[name] = robots_heard([robot_id])
        elif local_ids:
            path = write_params_file(params_dir / 'robot_host.yaml', '/**', {
                **common, **clock, 'scenario_file': sc, 'robot_ids': local_ids})
            exe = str(find_executable('robot_agent', 'robot_host'))
            # A host's robots are nodes /robot_<id>/robot_agent of one process: a params file naming each
            # of them gives it its resume parameters (the host's own overrides do not name them).
            launch('robot_host', lambda n: [exe, '--ros-args', '--params-file', str(path),
                                            *robot_resume_file('robot_host', n, local_ids), *options.extra_robot_args])
            back['robot_host'] = robots_heard(local_ids)

        watcher = GraphWatcher(lease.domain_id, options.discovery_range, ids, keep_state=options.respawn,
                               markers=options.markers, status_history=lockstep and options.respawn, hosted_ids=hosted)
        supervisor.clock = lambda: None if watcher.clock_ns is None else watcher.clock_ns * 1e-9
        if lockstep:                                  # the dataflow waits for a node that is down
            def node_ticks(which: str, node: str) -> int | None:
                if which == 'down':
                    return watcher.node_down(node, hz)
                return watcher.node_back_tick(node, hz)
            supervisor.ticks = node_ticks
            supervisor.down_changed = watcher.send_outages
        deadline = time.monotonic() + options.startup_timeout

        def wait_for(condition, what):
            while not condition():
                supervisor.poll()
                if time.monotonic() > deadline:
                    missing = watcher.not_tracking()
                    raise RunFailed(f'graph did not come up within {options.startup_timeout:g} s: {what()}'
                                    + _tails(group, ['recorder'] + [f'robot_{i}' for i in missing]))
                watcher.spin(0.1)

        # 1. every robot reports (lock-step: READY, it holds its inputs of t_0), the monitor knows the
        # class and the recorder hears every topic; 2. start; 3. every robot tracks.
        reporting = watcher.ready if lockstep else watcher.reporting
        # Lock-step: tick 0 is announced until the start; start once the bag holds it on every topic
        # of the run (a robot's optional reference, a copy of its status's, is not waited for).
        graph_topics = watcher.graph_topics()

        missing_in_bag: list = [-1.0, graph_topics]    # (when read [s; monotonic], topics): read once a second

        def not_in_bag():
            if not lockstep:
                return []
            if time.monotonic() - missing_in_bag[0] >= 1.0:     # a big bag's metadata.yaml takes a while to read
                counts = _recorded_counts(out / 'bag')
                missing_in_bag[:] = [time.monotonic(), [t for t in graph_topics if counts.get(t, 0) == 0]]
            return missing_in_bag[1]

        wait_for(lambda: (len(reporting()) == len(ids) and watcher.monitor_ready()
                          and not watcher.unrecorded_topics() and not not_in_bag()),
                 lambda: f'robots {"ready" if lockstep else "reporting"} {reporting()} of {ids}, monitor ready '
                         f'{watcher.monitor_ready()}, topics not yet recorded {watcher.unrecorded_topics()}, '
                         f'topics without a message in the bag {not_in_bag()}')
        watcher.send_start()
        wall_start, epoch_start = time.monotonic(), time.time()
        start_mono = wall_start
        wait_for(watcher.all_tracking, lambda: f'robots {watcher.not_tracking()} never reported tracking')
        if not options.respawn:                        # respawn: restarts resume from the statuses
            watcher.stop_robot_subscriptions()
        _log(options, f'graph up: all {len(ids)} robots tracking; running for {duration:g} s')
        next_report = time.monotonic() + 5.0
        # On a terminal a bar (run time / duration, real-time factor, F); elsewhere a line every 5 s.
        bar_mode = progress_mode(options.quiet) == 'bar'
        bar = Progress(ticks if lockstep else round(duration), 'run', 'tick' if lockstep else 's',
                       'bar' if bar_mode else 'off')
        if lockstep:
            final_ns = round(ticks * 1e9 / scenario.rates.control_hz)
            while (watcher.clock_ns or 0) < final_ns:
                supervisor.poll()
                watcher.spin(0.1)
                if bar_mode:
                    tick = round((watcher.clock_ns or 0) * scenario.rates.control_hz * 1e-9)
                    bar.update(max(0, min(tick, ticks) - bar.n), **_bar_postfix(watcher, wall_start))
                elif time.monotonic() >= next_report:
                    next_report += 5.0
                    _log(options, _lockstep_progress(watcher, wall_start, duration, scenario.size))
            bar.close()
            wall = time.monotonic() - wall_start
            heard_by = time.monotonic() + 10.0         # a node restarted in the last ticks: hear it back
            while supervisor.awaiting and time.monotonic() < heard_by:
                watcher.spin(0.1)
                supervisor.poll()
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
                supervisor.poll()
                watcher.spin(0.1)
                if bar_mode:
                    done = min(int(time.monotonic() - wall_start), round(duration))
                    bar.update(max(0, done - bar.n), **_bar_postfix(watcher, None))
                elif time.monotonic() >= next_report:
                    next_report += 5.0
                    _log(options, watcher.progress_line())
            bar.close()
    finally:
        with signals_deferred():                       # a second Ctrl-C or kill waits: nothing is left running
            if watcher is not None:
                watcher.close()
            # Monitor and leader first, so that the bag's last formation status is the run's state (not
            # robots going stale while they exit); then the sensor and robots; the recorder last.
            codes = group.stop(stages=[[p for p in group.processes
                                        if node_name(p.name) in ('monitor', 'leader', 'markers', 'live_view')],
                                       [p for p in group.processes if node_name(p.name) == 'range_sensor_sim'],
                                       [p for p in group.processes if p.name.startswith('robot_')]])
            if own_lease:
                lease.release()
    bad = {name: code for name, code in codes.items() if code not in (0, -2, -15)}
    summary = summarize_run(out / 'bag', scenario, duration)
    summary['domain_id'] = lease.domain_id
    summary['hosting'] = options.hosting
    summary['clock'] = options.clock
    summary['exit_codes'] = codes
    if options.respawn:
        summary['outages'] = supervisor.outage_report(start_mono, lockstep)
        summary['restarts'] = dict(sorted(supervisor.restarts.items()))
    if lockstep:
        summary.update(timing)
        summary['ticks'] = ticks
        summary['not_lockstep_ticks'] = not_lockstep_ticks(out / 'logs')
        if options.respawn:
            summary['unrecovered'] = unrecovered(summary['outages'], summary['not_lockstep_ticks'],
                                                 summary.get('recorder_counts'),
                                                 tick_record(out / 'bag', scenario.rates.control_hz))
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if bad:
        _log(options, f'warning: processes ended abnormally at stop (killed after the grace period): {bad}')
    return summary


def _bar_postfix(watcher: GraphWatcher, wall_start: float | None) -> dict:
    """What the run's bar shows after the count: the real-time factor (lock-step) and F of the references."""
    out = {}
    if wall_start is not None:
        out['RTF'] = f'{(watcher.clock_ns or 0) * 1e-9 / max(time.monotonic() - wall_start, 1e-9):.2f}'
    if watcher.latest_status is not None:
        out['F'] = f'{watcher.latest_status.formation_value_reference:.3g}'
    return out


def _lockstep_progress(watcher: GraphWatcher, wall_start: float, duration: float, robots: int) -> str:
    t = (watcher.clock_ns or 0) * 1e-9
    wall = max(time.monotonic() - wall_start, 1e-9)
    return f't = {t:.2f} / {duration:g} s, real-time factor {t / wall:.2f}; status ' + watcher.progress_line(0)


def _wait_for_recorder(bag: pathlib.Path, ids: list[int], expected: int, group: ProcessGroup,
                       timeout: float) -> bool:
    """Wait until the recorder's metadata.yaml counts ``expected`` statuses of every robot, leader
    states and sensing graphs (one per tick each; a restarted recorder gets what it missed from
    the writers' history, after it made a silent subscription again)."""
    topics = [names.robot_topic(i, names.STATUS) for i in ids] + [names.LEADER_STATE, names.SENSING_GRAPH]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        counts = _recorded_counts(bag)
        if all(counts.get(t, 0) >= expected for t in topics):
            # Tick 0 is announced more than once, so the counts can be reached before the last tick
            # is written: wait until the bag stops growing (two flush periods without a change).
            steady = 0
            while steady < 2 and time.monotonic() < deadline:
                time.sleep(0.5)
                now = _recorded_counts(bag)
                steady = steady + 1 if now == counts else 0
                counts = now
            return True
        if not any(p.alive() for p in group.processes if node_name(p.name) == 'recorder'):   # a restarted one too
            return False
        time.sleep(0.25)
    return False


def _recorded_counts(bag: pathlib.Path) -> dict[str, int]:
    """Messages per topic as the bag's metadata.yaml counts them (empty without a readable one)."""
    return {name: t.count for name, t in metadata_topics(read_metadata(bag)[0]).items()}


def _tails(group: ProcessGroup, wanted: list[str]) -> str:
    parts = []
    for proc in group.processes:
        if proc.name in wanted:
            parts.append(f'\n--- {proc.name} ({proc.log_path}) ---\n{proc.log_tail()}')
    return ''.join(parts)
