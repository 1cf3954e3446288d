"""formation repair BAG [--out NEW_BAG] [--json]: the command line of formation_bag.repair.

Inspects a rosbag2 (MCAP) bag record by record, every file in order: metadata.yaml, footer and
summary, messages readable per topic against metadata.yaml, where reading stopped, bytes and
chunks lost, gaps between files. With --out, writes every readable message (byte for byte, same
topics, types, definitions and QoS) as a new complete bag.
Exit code: 0 written or complete, 1 damaged (no --out), 2 not a bag.
"""

from __future__ import annotations

import argparse
import json
import sys

from formation_bag import BagError, format_report, inspect_bag, repair_bag


def add_repair_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``repair BAG [--out NEW_BAG] [--json]`` to a ``formation`` sub-parser set."""
    p = subparsers.add_parser('repair', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                              help='report what a damaged bag lost; with --out, rewrite its readable part as a valid bag')
    p.add_argument('bag', help='rosbag2 directory or .mcap file')
    p.add_argument('--out', help='repaired bag directory to create (must not exist or be empty)')
    p.add_argument('--json', action='store_true', help='print the report as JSON instead of text')
    p.set_defaults(handler=run_repair)
    return p


def run_repair(args) -> int:
    """``formation repair``: print the report; write the repaired bag if ``args.out``."""
    try:
        report = repair_bag(args.bag, args.out) if args.out else inspect_bag(args.bag)
    except BagError as exc:
        print(f'formation repair: error: {exc}', file=sys.stderr)
        return 2
    print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
    return 0 if args.out or report.complete else 1
