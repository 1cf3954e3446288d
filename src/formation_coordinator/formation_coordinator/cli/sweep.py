"""``formation sweep SPEC.yaml --out DIR [--scheduler tcp://HOST:PORT | --workers N]``.

Runs (or resumes) a sweep on the ROS-free batch simulator (:func:`formation_analysis.sweep.run_sweep`), on Dask by
default (a LocalCluster of N worker processes, or the cluster behind a running ``dask
scheduler``; ``docs/sweeps.md``). The first line names the engine; progress (cases done, rate,
ETA, failures) goes to stderr (:mod:`formation_coordinator.progress`); then a summary, and the
phase diagram drawn from the table:

    DIR/results.csv, DIR/results.parquet   one row per case (columns, types and units: sweep/table.py)
    DIR/sweep_spec.json                    the resolved spec and its fingerprint (resuming checks it)
    DIR/errors.txt                         tracebacks of the cases that failed (if any)
    DIR/phase_diagram.png, .svg            final class over (delta / size, spread), a panel per law

Exit code: 0, 1 if a case failed or the engine could not run, 2 for bad input, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import sys

from formation_analysis.sweep.engines import ENGINES, SweepEngineError, make_engine
from formation_analysis.sweep.phase import class_counts, plot_phase_diagram
from formation_analysis.sweep.run import run_sweep as execute_sweep
from formation_analysis.sweep.spec import load_sweep_spec
from formation_analysis.sweep.table import ERRORS_FILE, RESULTS_FILE

from ..progress import progress
from ..scenario_files import resolve_scenario


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        'sweep', help='sweep range, spread, formation and law on the batch simulator; table + phase diagram',
        description='Run a sweep spec (config/README.md, "Sweep specs") on the ROS-free batch simulator, on a '
                    'Dask cluster (a local one by default; docs/sweeps.md); write DIR/results.csv, '
                    'DIR/results.parquet and DIR/phase_diagram.png/.svg. Rerunning with the same DIR skips the '
                    'cases already in the table.')
    p.add_argument('spec', help='sweep spec YAML (a path, or a file of config/)')
    p.add_argument('--out', required=True, help='output folder (created; reused to resume)')
    where = p.add_mutually_exclusive_group()
    where.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                       help='run on the Dask cluster of this scheduler (dask scheduler / dask worker)')
    where.add_argument('--workers', type=int, default=None,
                       help='worker processes of the local cluster (default: every CPU)')
    p.add_argument('--engine', choices=ENGINES, default='dask',
                   help='dask (default), pool (a plain process pool: less start-up cost, one machine, a dead '
                        'worker stops the sweep) or inline (this process, one case at a time)')
    p.add_argument('--quiet', '-q', action='store_true', help='no progress bar or progress lines')
    p.add_argument('--no-figure', action='store_true', help='write the table only')
    p.set_defaults(handler=run_sweep)
    return p


def run_sweep(args: argparse.Namespace) -> int:
    """The ``sweep`` subcommand: run (or resume) the sweep, print a summary, draw the figure."""
    spec = load_sweep_spec(resolve_scenario(args.spec))
    out = pathlib.Path(args.out)
    engine = make_engine(args.engine, args.workers, args.scheduler, quiet=args.quiet)
    with contextlib.ExitStack() as stack:
        bars = []

        def on_start(description: str, total: int, skipped: int) -> None:
            print(description, flush=True)
            bars.append(stack.enter_context(progress(total, 'sweep', 'case', args.quiet, initial=skipped)))

        def on_case(row: dict, failed: int) -> None:
            bars[0].update(1, failed=failed)

        try:
            report = execute_sweep(spec, out, engine, quiet=args.quiet, on_start=on_start, on_case=on_case)
        except KeyboardInterrupt:
            stack.close()
            print(f'\n[formation sweep] interrupted: finished cases are in {out / RESULTS_FILE}; rerun to resume',
                  file=sys.stderr)
            return 130
        except SweepEngineError as exc:
            stack.close()
            print(f'formation sweep: error: {exc}', file=sys.stderr)
            return 1
    rate = report.ran / report.elapsed_s if report.elapsed_s > 0 else float('nan')
    print(f'sweep {spec.name}: {len(report.rows)} cases ({report.ran} run now, {report.skipped} already in the '
          f'table) in {report.elapsed_s:.1f} s' + (f' ({rate:.3g} cases/s)' if report.ran else ''))
    for law, counts in class_counts(report.rows).items():
        print(f'  {law:>12}: ' + ', '.join(f'{k} {v}' for k, v in counts.items()))
    held = [r for r in report.rows if r['certificate_holds'] == 'true']
    print(f'  Sec. 3.1 condition held in {len(held)} cases')
    if report.failed:
        print(f'  {report.failed} cases FAILED (error column; tracebacks in {out / ERRORS_FILE}); a rerun retries them')
    print(f'table: {report.path} and {report.parquet_path}')
    if not args.no_figure:
        for path in plot_phase_diagram(spec, report.rows, out / 'phase_diagram'):
            print(f'figure: {path}')
    return 1 if report.failed else 0
