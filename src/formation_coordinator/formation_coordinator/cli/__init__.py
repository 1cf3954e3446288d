"""``formation``: the project's command line (run by ./formation at the workspace root).

Subcommands:
  run SCENARIO [--out DIR] [--duration S] [--domain-id N] [--hosting process|shared] [--clock lockstep|wall]
      [--markers] [--live [PORT]] [--respawn] [--external-robots IDS] [--discovery-range LOCALHOST|SUBNET]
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
import sys

from . import analyze, batch, check, figures, repair, replay, run, sweep
from .inputs import BAD_INPUT, OneLineParser, check_arguments, error_line

#: Every subcommand's ``add_<name>_parser``, in the order of ``--help``; each sets ``handler``.
SUBCOMMANDS = (run.add_run_parser, run.add_demo_parser, batch.add_batch_parser, check.add_check_parser,
               analyze.add_analyze_parser, figures.add_figures_parser, replay.add_replay_parser,
               repair.add_repair_parser, sweep.add_sweep_parser)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog='formation', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> None:
    """Parse, check (:func:`.inputs.check_arguments`) and run a subcommand; exit with its code.

    Bad input (:data:`.inputs.BAD_INPUT`: an invalid scenario, option, path or bag) prints one
    line ``formation <command>: error: ...`` and exits with status 2, never a traceback.
    """
    args = build_parser().parse_args(argv)
    try:
        check_arguments(args)
        code = args.handler(args)
    except BAD_INPUT as exc:
        print(f'formation {args.command}: error: {error_line(exc)}', file=sys.stderr)
        code = 2
    sys.exit(code)
