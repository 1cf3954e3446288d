"""``formation analyze RUN_DIR_OR_BAG [--out DIR] [--threshold 1e-3] [--scenario FILE] [--quiet]``.

bag -> arrays -> metrics -> figures + ``analysis.json`` + ``summary.md``
(:func:`formation_analysis.pipeline.analyze_run`). Progress on stderr, stage by
stage (:mod:`formation_coordinator.progress`): a bar on a terminal, plain lines otherwise,
nothing with ``--quiet``. Exit code 0, or 2 for a path or scenario it cannot analyse.
"""

from __future__ import annotations

import argparse
import sys

from formation_analysis.arrays import AnalysisError
from formation_analysis.pipeline import ANALYSIS_STAGES, analyze_run, headline
from formation_bag import BagError
from formation_core.scenario import ScenarioError

from ..progress import progress


def add_analyze_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``analyze`` to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser('analyze', help='turn a recorded run into figures and numbers',
                              description='bag -> arrays -> metrics -> figures (PNG, SVG), analysis.json, summary.md')
    p.add_argument('run', metavar='RUN_DIR_OR_BAG', help='a run folder (with bag/ and scenario.yaml) or a bag')
    p.add_argument('--out', help='output folder (default: RUN_DIR/analysis/)')
    p.add_argument('--threshold', type=float, default=1e-3,
                   help='time-to-threshold level as a fraction of F(0) (default 1e-3)')
    p.add_argument('--scenario', help='scenario file (default: scenario.yaml of the run folder)')
    p.add_argument('--quiet', '-q', action='store_true', help='no progress bar or progress lines')
    p.set_defaults(handler=run_analyze)
    return p


def run_analyze(args: argparse.Namespace) -> int:
    """``formation analyze``; returns the exit code (0, or 2 for a path or scenario it cannot analyse)."""
    try:
        with progress(len(ANALYSIS_STAGES), 'analyze', 'stage', args.quiet) as bar:
            result = analyze_run(args.run, args.out, threshold=args.threshold, scenario=args.scenario, bar=bar)
    except (AnalysisError, BagError, ScenarioError) as exc:
        print(f'formation analyze: error: {exc}', file=sys.stderr)
        return 2
    for line in headline(result):
        print(line)
    print(f'figures, analysis.json and summary.md in {result.out_dir}')
    return 0
