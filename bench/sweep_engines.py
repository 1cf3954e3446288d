"""Sweep engines benchmark: cases per second against workers, and what each engine costs per case.

Two measurements, each for the Dask engine (a LocalCluster of N worker processes, one thread
each) and the plain process pool (N spawned processes), N in ``--workers`` (default 1, 2), with
the inline engine (this process, one case at a time) as the baseline:

1. **Real cases**: ``config/sweep_hexagon.yaml``, its grid thinned to every k-th value of each
   axis (``--thin k``, default 2: 6 x 4 of the 11 x 7 points, both laws, 3 seeds: 144 cases), through :func:`formation_analysis.sweep.run_sweep` into a temporary folder, the whole
   command's work: start the engine, run, write every row as it comes back, CSV + Parquet at
   the end. Reported: engine start [s], time to the first row [s] (the workers' imports),
   wall time [s], cases/s over the whole call and over the run after the first row ("steady").
   Every table is compared with the inline one (they must be byte-identical).
2. **Per-case overhead**: ``--noop`` cases (default 2000) of a case function that does nothing
   (returns a ready row) through ``engine.run``, after a warm-up batch: the time per case is what
   the engine itself costs (submit, schedule, serialise, send back), without any simulation.

3. **A small sweep**: the grid thinned by 6 (24 cases) at ``--small-duration`` (5 s) simulated
   per case: the whole call's wall time, where the engine's start-up dominates.

Every measurement is repeated ``--repeats`` times (default 2), the engines interleaved, so a burst
of other load spreads over them; the tables show medians. Prints the tables, writes ``bench/results/sweep_engines-<date>.json`` with every figure, the load
average before and after each measurement, and the versions. Asserts nothing about timing.
Run it alone (the machine has 2 cores; see bench/README.md)::

    eval "$(./formation shell-env)" && flock /tmp/formation-graph.lock python bench/sweep_engines.py
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import pathlib
import platform
import shutil
import statistics
import sys
import tempfile
import time

import dask
import distributed

from formation_analysis.sweep import COLUMNS, InlineEngine, load_sweep_spec, make_engine, run_sweep, sweep_cases

BENCH_DIR = pathlib.Path(__file__).resolve().parent
ROOT = BENCH_DIR.parent

_NOOP_ROW = {k: '' for k in COLUMNS}


def noop_case(spec, case) -> dict:
    """A case function that does no work: the engine's own cost per case."""
    return dict(_NOOP_ROW, case_id=str(case.case_id))


def thinned(spec, k: int):
    """The spec with every ``k``-th value of each grid axis (a spread-out subset of the grid)."""
    if spec.sampling != 'grid':
        raise ValueError(f'--thin needs a grid spec, {spec.source} samples at random')
    return dataclasses.replace(spec, delta_over_size=spec.delta_over_size[::k], spread=spec.spread[::k])


def loadavg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def real_cases(spec, engine_name: str, workers: int | None, work: pathlib.Path) -> dict:
    """One run_sweep call of ``spec`` into a fresh folder; its figures."""
    out = pathlib.Path(tempfile.mkdtemp(prefix=f'{engine_name}-{workers}-', dir=work))
    marks: dict[str, float] = {}

    def on_start(description, total, skipped):
        marks['start'] = time.monotonic()
        marks['description'] = description

    def on_case(row, failed):
        marks.setdefault('first', time.monotonic())

    before = loadavg()
    t0 = time.monotonic()
    engine = make_engine(engine_name, workers if engine_name != 'inline' else None, quiet=True)
    report = run_sweep(spec, out, engine, on_start=on_start, on_case=on_case)
    wall = time.monotonic() - t0
    run_s = wall - report.engine_start_s
    first = marks['first'] - marks['start']
    steady = (report.ran - 1) / (wall - (marks['first'] - t0)) if report.ran > 1 else float('nan')
    return {
        'engine': engine_name, 'workers': workers, 'description': marks['description'], 'cases': report.ran,
        'failed': report.failed, 'engine_start_s': round(report.engine_start_s, 3), 'first_row_s': round(first, 3),
        'wall_s': round(wall, 3), 'run_s': round(run_s, 3), 'cases_per_s': round(report.ran / wall, 3),
        'steady_cases_per_s': round(steady, 3), 'loadavg_before': before, 'loadavg_after': loadavg(),
        'table': str(out / 'results.csv'),
    }


def overhead(spec, engine_name: str, workers: int | None, n: int) -> dict:
    """``n`` no-op cases straight through ``engine.run``: seconds per case."""
    cases = [dataclasses.replace(c, case_id=k) for k, c in zip(range(n), _cycle(sweep_cases(spec), n))]
    before = loadavg()
    engine = InlineEngine() if engine_name == 'inline' else make_engine(engine_name, workers, quiet=True)
    t0 = time.monotonic()
    with engine:
        # Warm-up: the pool spawns its processes at the first submit; every worker imports the
        # sweep modules at its first case. Neither is per-case cost.
        warm = [dataclasses.replace(c, case_id=n + k) for k, c in enumerate(cases[:8 * (workers or 1)])]
        for _ in engine.run(noop_case, spec, warm):
            pass
        started = time.monotonic()
        got = sum(1 for outcome in engine.run(noop_case, spec, cases) if outcome.error is None)
        done = time.monotonic()
    return {
        'engine': engine_name, 'workers': workers, 'cases': n, 'ok': got,
        'engine_start_and_warmup_s': round(started - t0, 3),
        'run_s': round(done - started, 3), 'per_case_ms': round(1e3 * (done - started) / n, 4),
        'loadavg_before': before, 'loadavg_after': loadavg(),
    }


def _cycle(items, n):
    while True:
        for item in items:
            if n <= 0:
                return
            n -= 1
            yield item


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--spec', default=str(ROOT / 'config' / 'sweep_hexagon.yaml'))
    parser.add_argument('--thin', type=int, default=2, help='every k-th value of each grid axis (1: the whole grid)')
    parser.add_argument('--workers', default='1,2', help='worker counts, comma-separated')
    parser.add_argument('--engines', default='dask,pool', help='engines besides the inline baseline')
    parser.add_argument('--noop', type=int, default=2000, help='no-op cases for the per-case overhead (0: skip)')
    parser.add_argument('--repeats', type=int, default=2, help='whole rounds, engines interleaved; medians shown')
    parser.add_argument('--small-duration', type=float, default=5.0,
                        help='simulated seconds per case of the small sweep (the grid thinned by 6: 24 cases)')
    parser.add_argument('--output', help='JSON file (default bench/results/sweep_engines-<date>.json)')
    args = parser.parse_args(argv)
    workers = [int(w) for w in args.workers.split(',')]
    engines = [e for e in args.engines.split(',') if e]
    if args.thin < 1:
        parser.error(f'--thin must be >= 1, got {args.thin}')
    full = load_sweep_spec(args.spec)
    spec = thinned(full, args.thin)
    n_cases = len(sweep_cases(spec))
    print(f'{spec.name}: {n_cases} of {len(sweep_cases(full))} cases (grid thinned by {args.thin}), '
          f'{spec.duration:g} s simulated each; {os.cpu_count()} CPUs, load {loadavg()}', flush=True)

    small = dataclasses.replace(thinned(full, 6), duration=args.small_duration)
    print(f'small sweep: {len(sweep_cases(small))} cases of {small.duration:g} s; {args.repeats} repeat(s), '
          'engines interleaved', flush=True)
    configs = [('inline', None)] + [(e, n) for e in engines for n in workers]
    work = pathlib.Path(tempfile.mkdtemp(prefix='sweep_engines-'))
    results, smalls, overheads = [], [], []
    try:
        for rep in range(args.repeats):
            reference = None
            for engine, n in configs:
                r = real_cases(spec, engine, n, work)
                table = pathlib.Path(r.pop('table')).read_bytes()
                reference = table if reference is None else reference
                r.update(repeat=rep, table_identical_to_inline=table == reference)
                results.append(r)
                r = real_cases(small, engine, n, work)
                r.pop('table')
                r.update(repeat=rep)
                smalls.append(r)
            if args.noop:
                for engine, n in configs:
                    overheads.append(dict(overhead(spec, engine, n, args.noop), repeat=rep))
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def med(rows, engine, n, key):
        values = [r[key] for r in rows if r['engine'] == engine and r['workers'] == n]
        return statistics.median(values) if values else float('nan')

    def loads(rows, engine, n):
        values = [x for r in rows if r['engine'] == engine and r['workers'] == n
                  for x in (r['loadavg_before'][0], r['loadavg_after'][0])]
        return f'{min(values):.1f}-{max(values):.1f}'

    name = {(r['engine'], r['workers']): r['description'] for r in results}
    print(f'\nreal cases: {n_cases} cases, run_sweep (engine start, cases, CSV + Parquet); medians of {args.repeats}')
    print(f'{"engine":<42} {"start s":>8} {"1st row s":>9} {"wall s":>8} {"cases/s":>8} {"steady/s":>9} '
          f'{"identical":>9}  load')
    for engine, n in configs:
        same = all(r['table_identical_to_inline'] for r in results if r['engine'] == engine and r['workers'] == n)
        print(f'{name[engine, n]:<42} {med(results, engine, n, "engine_start_s"):>8.2f} '
              f'{med(results, engine, n, "first_row_s"):>9.2f} {med(results, engine, n, "wall_s"):>8.2f} '
              f'{med(results, engine, n, "cases_per_s"):>8.2f} {med(results, engine, n, "steady_cases_per_s"):>9.2f} '
              f'{str(same):>9}  {loads(results, engine, n)}')
    print(f'\nsmall sweep: {len(sweep_cases(small))} cases of {small.duration:g} s, whole call; medians')
    print(f'{"engine":<42} {"wall s":>8}  load')
    for engine, n in configs:
        print(f'{name[engine, n]:<42} {med(smalls, engine, n, "wall_s"):>8.2f}  {loads(smalls, engine, n)}')
    if overheads:
        print(f'\nper-case overhead ({args.noop} no-op cases through engine.run, after a warm-up); medians')
        print(f'{"engine":<10} {"workers":>7} {"start+warm s":>12} {"run s":>7} {"ms/case":>8}  load')
        for engine, n in configs:
            print(f'{engine:<10} {str(n or "-"):>7} {med(overheads, engine, n, "engine_start_and_warmup_s"):>12.2f} '
                  f'{med(overheads, engine, n, "run_s"):>7.2f} {med(overheads, engine, n, "per_case_ms"):>8.3f}  '
                  f'{loads(overheads, engine, n)}')

    output = pathlib.Path(args.output) if args.output else (
        BENCH_DIR / 'results' / f'sweep_engines-{datetime.date.today().isoformat()}.json')
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps({
        'benchmark': 'sweep_engines', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'machine': {'cpus': os.cpu_count(), 'platform': platform.platform(), 'python': sys.version.split()[0]},
        'versions': {'dask': dask.__version__, 'distributed': distributed.__version__},
        'options': vars(args), 'spec': spec.name, 'cases_in_spec': len(sweep_cases(full)), 'cases_run': n_cases,
        'simulated_s_per_case': spec.duration, 'real_cases': results,
        'small_sweep': {'cases': len(sweep_cases(small)), 'simulated_s_per_case': small.duration, 'runs': smalls},
        'overhead': overheads,
    }, indent=1) + '\n')
    print(f'\nwrote {output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
