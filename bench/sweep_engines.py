"""Sweep engines benchmark: cases per second against workers, and what each engine costs per case.

Two measurements, each for the Dask engine (a LocalCluster of N worker processes, one thread
each) and the plain process pool (N spawned processes), N in ``--workers`` (default 1, 2), with
the inline engine (this process, one case at a time) as the baseline:

1. **Real cases**: ``config/sweep_hexagon.yaml``, its grid thinned to every k-th value of each
   axis (``--thin k``, default 2: 6 x 4 of the 11 x 7 points, both laws, 3 seeds: 144 cases), through :func:`formation_coordinator.sweep.run_sweep` into a temporary folder, the whole
   command's work: start the engine, run, write every row as it comes back, CSV + Parquet at
   the end. Reported: engine start [s], time to the first row [s] (the workers' imports),
   wall time [s], cases/s over the whole call and over the run after the first row ("steady").
   Every table is compared with the inline one (they must be byte-identical).
2. **Per-case overhead**: ``--noop`` cases (default 2000) of a case function that does nothing
   (returns a ready row) through ``engine.run``, after a warm-up batch: the time per case is what
   the engine itself costs (submit, schedule, serialise, send back), without any simulation.

Prints a table, writes ``bench/results/sweep_engines-<date>.json`` with every figure, the load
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
import sys
import tempfile
import time

import dask
import distributed

from formation_coordinator.sweep import COLUMNS, InlineEngine, load_sweep_spec, make_engine, run_sweep, sweep_cases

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
    out = work / f'{engine_name}-{workers}'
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

    work = pathlib.Path(tempfile.mkdtemp(prefix='sweep_engines-'))
    results, overheads = [], []
    try:
        base = real_cases(spec, 'inline', None, work)
        results.append(base)
        reference = pathlib.Path(base['table']).read_bytes()
        for engine in engines:
            for n in workers:
                r = real_cases(spec, engine, n, work)
                r['table_identical_to_inline'] = pathlib.Path(r['table']).read_bytes() == reference
                results.append(r)
        if args.noop:
            overheads.append(overhead(spec, 'inline', None, args.noop))
            for engine in engines:
                for n in workers:
                    overheads.append(overhead(spec, engine, n, args.noop))
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print('\nreal cases (run_sweep: engine start, cases, CSV + Parquet)')
    print(f'{"engine":<42} {"start s":>8} {"1st row s":>9} {"wall s":>8} {"cases/s":>8} {"steady/s":>9} '
          f'{"identical":>9}  load before -> after')
    for r in results:
        same = r.get('table_identical_to_inline', True)
        print(f'{r["description"]:<42} {r["engine_start_s"]:>8.2f} {r["first_row_s"]:>9.2f} {r["wall_s"]:>8.2f} '
              f'{r["cases_per_s"]:>8.2f} {r["steady_cases_per_s"]:>9.2f} {str(same):>9}  '
              f'{r["loadavg_before"][0]:.2f} -> {r["loadavg_after"][0]:.2f}')
    if overheads:
        print(f'\nper-case overhead ({args.noop} no-op cases through engine.run)')
        print(f'{"engine":<10} {"workers":>7} {"start+warm s":>12} {"run s":>7} {"ms/case":>8}  load before -> after')
        for o in overheads:
            print(f'{o["engine"]:<10} {str(o["workers"] or "-"):>7} {o["engine_start_and_warmup_s"]:>12.2f} '
                  f'{o["run_s"]:>7.2f} '
                  f'{o["per_case_ms"]:>8.3f}  {o["loadavg_before"][0]:.2f} -> {o["loadavg_after"][0]:.2f}')

    output = pathlib.Path(args.output) if args.output else (
        BENCH_DIR / 'results' / f'sweep_engines-{datetime.date.today().isoformat()}.json')
    output.parent.mkdir(parents=True, exist_ok=True)
    for r in results:
        r.pop('table')
    output.write_text(json.dumps({
        'benchmark': 'sweep_engines', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'machine': {'cpus': os.cpu_count(), 'platform': platform.platform(), 'python': sys.version.split()[0]},
        'versions': {'dask': dask.__version__, 'distributed': distributed.__version__},
        'options': vars(args), 'spec': spec.name, 'cases_in_spec': len(sweep_cases(full)), 'cases_run': n_cases,
        'simulated_s_per_case': spec.duration, 'real_cases': results, 'overhead': overheads,
    }, indent=1) + '\n')
    print(f'\nwrote {output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
