"""``formation``: the project's command line (run by ./formation at the workspace root).

Subcommands:
  run SCENARIO [--out DIR] [--duration S] [--domain-id N] [--hosting process|shared]
      the scenario as a ROS 2 graph of separate processes, recorded to DIR/bag, summary in DIR/summary.json
  demo   ``run`` on the built-in default scenario (config/triangle.yaml)
  batch SCENARIO [--duration S] [--perfect-tracking]
      the ROS-free batch simulator on the scenario; prints the same summary numbers
  check SCENARIO
      validate the scenario and print Section 3.1's pre-run certificate per formation pair
  analyze RUN_DIR_OR_BAG [--out DIR]     metrics, figures and summaries of a recorded run
  figures OUT_DIR                        the paper's Figures 1 and 2 (a-c) as graph runs, analysed
  replay BAG [--rate R] [--topics ...]   republish a bag byte for byte with its timing and QoS
  repair BAG [--out NEW_BAG]             report what a damaged bag lost; rewrite its readable part
  sweep SPEC.yaml --out DIR              ROS-free sweeps over ranges, spreads, formations and laws
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

import numpy as np

from formation_core.scenario import ScenarioError, load_scenario

DEFAULT_SCENARIO = 'triangle.yaml'


def resolve_scenario(name: str) -> pathlib.Path:
    """A scenario path as given, or a file of the workspace's config/ (or the installed share/)."""
    path = pathlib.Path(name)
    if path.is_file():
        return path.resolve()
    candidates = []
    root = os.environ.get('FORMATION_ROOT')
    if root:
        candidates.append(pathlib.Path(root) / 'config' / path.name)
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(pathlib.Path(get_package_share_directory('formation_coordinator')) / 'config' / path.name)
    except (ImportError, LookupError, ValueError):
        pass
    for cand in candidates:
        if cand.is_file():
            return cand.resolve()
    raise ScenarioError(f'scenario file {name!r} not found (looked in ., config/ and the installed share/)')


def _cmd_run(args, scenario_name: str) -> int:
    from .runner import RunFailed, RunOptions, default_out_dir, repo_root, run_scenario
    from .summary import format_summary
    path = resolve_scenario(scenario_name)
    scenario = load_scenario(path)
    out = pathlib.Path(args.out) if args.out else default_out_dir(scenario, repo_root())
    rtf = args.real_time_factor
    if rtf is None:
        rtf = 1.0 if args.command == 'demo' else 0.0
    options = RunOptions(out_dir=out, duration=args.duration, domain_id=args.domain_id, hosting=args.hosting,
                         startup_timeout=args.startup_timeout, markers=args.markers, clock=args.clock,
                         real_time_factor=rtf, step_timeout=args.step_timeout)
    try:
        summary = run_scenario(path, options)
    except RunFailed as exc:
        print(f'[formation run] error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('[formation run] interrupted: every process was stopped', file=sys.stderr)
        return 130
    print(format_summary(summary))
    print(f'run folder: {out}  (bag: {out / "bag"}, summary: {out / "summary.json"})')
    return 0


def _cmd_batch(args) -> int:
    from formation_core.simulate import simulate
    scenario = load_scenario(resolve_scenario(args.scenario))
    result = simulate(scenario, duration=args.duration, perfect_tracking=args.perfect_tracking)
    f = result.formation_value_reference
    changes = [(0.0, result.graph_class[0])] + [
        (float(result.time[k]), result.graph_class[k]) for k in range(1, len(f))
        if result.graph_class[k] != result.graph_class[k - 1]]
    from formation_core.sensing import GraphClass
    out = {
        'scenario': scenario.name, 'robots': scenario.size, 'duration_s': float(result.time[-1]),
        'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
        'final_graph_class': result.final_class.label,
        'class_timeline': [(t, GraphClass(int(c)).label) for t, c in changes],
        's0_start': float(result.s0[0]), 's0_end': float(result.s0[-1]),
        'max_tracking_error_m': float(result.tracking_error.max()),
        'final_positions_m': result.positions[-1].round(6).tolist(),
    }
    print(json.dumps(out, indent=2))
    return 0


def _cmd_check(args) -> int:
    from formation_core.certificate import global_keeping_certificate
    scenario = load_scenario(resolve_scenario(args.scenario))
    x_tilde0 = scenario.initial_positions - scenario.initial_leader_position()
    cert = global_keeping_certificate(x_tilde0, scenario.formation, scenario.sensing_ranges, args.tracking_bound)
    ids = scenario.ids
    print(f'scenario {scenario.name}: valid; {scenario.size} robots, {len(cert.pairs)} formation pairs, '
          f'F(x~(0)) = {cert.initial_value:.4g} m^4')
    print('pair      eps_ij [m]  min(delta_i, delta_j) - 2 rho [m]  margin [m]')
    for (i, j), b, a, mgn in zip(cert.pairs, cert.bound, cert.allowed, cert.margin):
        print(f'{ids[i]:>3}-{ids[j]:<3}  {b:10.4f}  {a:33.4f}  {mgn:+10.4f}')
    verdict = 'HOLDS: global formation keeping is guaranteed' if cert.holds else \
        f'does not hold (worst margin {np.min(cert.margin):+.4f} m): global keeping is not guaranteed'
    print(f'Section 3.1 condition {verdict}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='formation', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)

    def run_options(p):
        p.add_argument('--out', help='run folder (default: runs/<scenario>-<time>)')
        p.add_argument('--duration', type=float, help='run length [s] (default: the scenario\'s)')
        p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: a free one is leased)')
        p.add_argument('--hosting', choices=('process', 'shared'), default='process',
                       help='one process per robot (default) or all robots in one process')
        p.add_argument('--startup-timeout', type=float, default=60.0, help='deadline for the graph to come up [s]')
        p.add_argument('--markers', action='store_true',
                       help='also publish /formation/markers (RViz/Foxglove; see config/foxglove_layout.json)')
        p.add_argument('--clock', choices=('lockstep', 'wall'), default='lockstep',
                       help='lockstep (default): tick by tick on sim time, equal to `batch`; wall: free-running '
                            'nodes on wall time (external bases, robots started by hand)')
        p.add_argument('--real-time-factor', type=float, default=None, metavar='R',
                       help='lock-step pacing: sim time runs at most R x wall time; 0: as fast as possible '
                            '(default: 0 for run, 1 for demo)')
        p.add_argument('--step-timeout', type=float, default=5.0, metavar='S',
                       help='lock-step: wall time a node waits for a tick\'s input before going on without the '
                            'late robot (listed in summary.json under not_lockstep_ticks) [s]')

    p = sub.add_parser('run', help='run a scenario as a ROS 2 node graph and record it')
    p.add_argument('scenario')
    run_options(p)
    p = sub.add_parser('demo', help=f'run the default scenario ({DEFAULT_SCENARIO})')
    run_options(p)
    p = sub.add_parser('batch', help='run a scenario on the ROS-free batch simulator')
    p.add_argument('scenario')
    p.add_argument('--duration', type=float)
    p.add_argument('--perfect-tracking', action='store_true', help='robots sit on their references')
    p = sub.add_parser('check', help="validate a scenario and check Section 3.1's condition")
    p.add_argument('scenario')
    p.add_argument('--tracking-bound', type=float, default=0.0, help='rho, bound on tracking errors [m]')
    for module, name in (('analysis.command', 'analyze'), ('analysis.command', 'figures'), ('replay', 'replay'),
                         ('repair', 'repair'), ('sweep_command', 'sweep')):
        getattr(_module(module), f'add_{name}_parser')(sub)
    return parser


def _module(name: str):
    import importlib
    return importlib.import_module(f'{__package__}.{name}')


_DELEGATED = {'analyze': 'analysis.command', 'figures': 'analysis.command', 'replay': 'replay',
              'repair': 'repair', 'sweep': 'sweep_command'}


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        if args.command == 'run':
            code = _cmd_run(args, args.scenario)
        elif args.command == 'demo':
            code = _cmd_run(args, DEFAULT_SCENARIO)
        elif args.command == 'batch':
            code = _cmd_batch(args)
        elif args.command == 'check':
            code = _cmd_check(args)
        else:
            code = getattr(_module(_DELEGATED[args.command]), f'run_{args.command}')(args)
    except (ScenarioError, ValueError) as exc:
        print(f'formation {args.command}: error: {exc}', file=sys.stderr)
        code = 2
    sys.exit(code)


if __name__ == '__main__':
    main()
