"""``formation run SCENARIO`` and ``formation demo``: a scenario as a ROS 2 node graph, recorded to a bag."""

from __future__ import annotations

import argparse
import pathlib
import sys

from formation_core.scenario import load_scenario
from formation_ros.config import DEFAULT_EXECUTOR, EXECUTORS

from .. import runner
from ..runner import RunFailed, RunOptions, check_options, default_out_dir, repo_root
from ..runner.options import DISCOVERY_RANGES
from ..runner.summary import format_summary
from ..scenario_files import DEFAULT_SCENARIO, resolve_scenario
from .inputs import BadArgument



def robot_id_list(text: str) -> tuple[int, ...]:
    """``--external-robots``: robot ids separated by commas (``0,1,2``), each once, as a tuple."""
    items = [item.strip() for item in text.split(',')]
    try:
        ids = tuple(int(item) for item in items)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be robot ids separated by commas (e.g. 0,1,2), got {text!r}') from None
    if any(i < 0 for i in ids):
        raise argparse.ArgumentTypeError(f'robot ids must be integers >= 0, got {text!r}')
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f'names robots {repeated} more than once, got {text!r}')
    return ids


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument('--out', help='run folder (default: runs/<scenario>-<time>)')
    p.add_argument('--duration', type=float, help='run length [s] (default: the scenario\'s)')
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: a free one is leased)')
    p.add_argument('--hosting', choices=('process', 'shared'), default='process',
                   help='one process per robot (default) or all robots in one process')
    p.add_argument('--startup-timeout', type=float, default=60.0, help='deadline for the graph to come up [s]')
    p.add_argument('--markers', action='store_true',
                   help='also publish /formation/markers (RViz/Foxglove; see config/foxglove_layout.json)')
    p.add_argument('--live', nargs='?', type=int, const=8765, default=None, metavar='PORT',
                   help='serve the run live to Foxglove (WebSocket, default port 8765): "Open connection", '
                        'ws://HOST:PORT; layout config/foxglove_layout.json')
    p.add_argument('--clock', choices=('lockstep', 'wall'), default='lockstep',
                   help='lockstep (default): tick by tick on sim time, equal to `batch`; wall: free-running '
                        'nodes on wall time (external bases, robots started by hand)')
    p.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                   help='executor of every node process: events (rclpy EventsExecutor, default) or '
                        'single_threaded (rclpy SingleThreadedExecutor: stable, more CPU per message)')
    p.add_argument('--real-time-factor', type=float, default=None, metavar='R',
                   help='lock-step pacing: sim time runs at most R x wall time; 0: as fast as possible '
                        '(default: 0 for run, 1 for demo)')
    p.add_argument('--step-timeout', type=float, default=5.0, metavar='S',
                   help='lock-step: wall time a node waits for a tick\'s input before going on without the '
                        'late robot (listed in summary.json under not_lockstep_ticks) [s]')
    p.add_argument('--respawn', action='store_true',
                   help='wall time: restart any node that exits before the end, where it was (robots from their '
                        'last state, the leader from its s0, the recorder into the same bag); summary.json lists '
                        'every outage (docs/faults.md)')
    p.add_argument('--respawn-backoff', type=float, default=0.5, metavar='S',
                   help='wait before restarting a node [s], doubled per further restart of it (default 0.5)')
    p.add_argument('--max-restarts', type=int, default=5, metavar='N',
                   help='restarts allowed per node; one more exit ends the run (default 5)')
    p.add_argument('--external-robots', type=robot_id_list, default=(), metavar='IDS',
                   help='wall time: robots (ids separated by commas, e.g. 0,1,2) the runner does not start but '
                        'waits for, started by hand or on another machine (docs/faults.md)')
    p.add_argument('--discovery-range', choices=DISCOVERY_RANGES, default='LOCALHOST',
                   help='ROS_AUTOMATIC_DISCOVERY_RANGE of every process: LOCALHOST (default, this machine only) or '
                        'SUBNET (multicast discovery on the local network: robots on other machines; with '
                        'ROS_STATIC_PEERS set in the environment where multicast is filtered)')
    p.add_argument('--quiet', action='store_true',
                   help='no progress bar or progress lines; the summary is still printed at the end')


def add_run_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``run SCENARIO [options]``."""
    p = subparsers.add_parser('run', help='run a scenario as a ROS 2 node graph and record it')
    p.add_argument('scenario')
    _run_options(p)
    p.set_defaults(handler=run_run)
    return p


def add_demo_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``demo [options]``: ``run`` on :data:`~formation_coordinator.scenario_files.DEFAULT_SCENARIO`."""
    p = subparsers.add_parser('demo', help=f'run the default scenario ({DEFAULT_SCENARIO})')
    _run_options(p)
    p.set_defaults(handler=run_run, scenario=DEFAULT_SCENARIO)
    return p


def run_run(args: argparse.Namespace) -> int:
    """``formation run`` and ``demo``: 0 done, 1 the graph failed, 130 interrupted."""
    path = resolve_scenario(args.scenario)
    scenario = load_scenario(path)
    out = pathlib.Path(args.out) if args.out else default_out_dir(scenario, repo_root())
    rtf = args.real_time_factor
    if rtf is None:
        rtf = 1.0 if args.command == 'demo' else 0.0
    unknown = sorted(set(args.external_robots) - {int(i) for i in scenario.ids})
    if unknown:
        raise BadArgument(f'--external-robots {unknown} are not robots of the scenario '
                          f'(its ids: {[int(i) for i in scenario.ids]})')
    options = RunOptions(out_dir=out, duration=args.duration, domain_id=args.domain_id, hosting=args.hosting,
                         startup_timeout=args.startup_timeout, markers=args.markers, clock=args.clock,
                         real_time_factor=rtf, step_timeout=args.step_timeout, live_port=args.live,
                         respawn=args.respawn, respawn_backoff=args.respawn_backoff, max_restarts=args.max_restarts,
                         external_robots=args.external_robots, discovery_range=args.discovery_range,
                         quiet=args.quiet, executor=args.executor)
    check_options(scenario, options)                         # bad options: one line, status 2, before rclpy loads
    try:
        summary = runner.run_scenario(path, options)        # loads rclpy (see formation_coordinator.runner)
    except RunFailed as exc:
        print(f'[formation run] error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('[formation run] interrupted: every process was stopped', file=sys.stderr)
        return 130
    print(format_summary(summary))
    print(f'run folder: {out}  (bag: {out / "bag"}, summary: {out / "summary.json"})')
    return 0

