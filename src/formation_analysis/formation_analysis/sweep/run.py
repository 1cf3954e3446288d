"""Running a sweep: every case of a spec not yet in the table, on an engine, written as it comes back.

``run_sweep(spec, DIR)`` writes into DIR:

    results.csv       one row per case (:data:`~.table.COLUMNS`), appended and flushed as cases come
                      back, rewritten sorted by case id at the end (also after an interruption)
    results.parquet   the same table, typed, with units (:mod:`.table`)
    sweep_spec.json   the resolved spec and its fingerprint
    errors.txt        the traceback of every case that failed in this call (none: no file)

Resuming: a rerun with the same spec and DIR keeps the rows of the cases that ran, runs the others
(also the ones that failed before) and writes the same table as one uninterrupted run. A table of
another spec (another fingerprint) is refused.
"""

from __future__ import annotations

import json
import os
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass

from .case import failed_row, run_case
from .engines import CaseFunction, make_engine
from .spec import SweepSpec, SweepSpecError, sweep_cases
from .table import (
    COLUMNS,
    ERRORS_FILE,
    FINGERPRINT_FILE,
    PARQUET_FILE,
    RESULTS_FILE,
    RowAppender,
    SweepTableError,
    read_results,
    sorted_rows,
    write_csv,
    write_parquet,
)


@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did.

    Attributes:
        path: ``results.csv``. parquet_path: ``results.parquet``.
        rows: every row of the table, sorted by case id.
        engine: the engine's description (``'Dask LocalCluster, 2 workers'``), or why none started.
        ran: cases run in this call. skipped: cases found finished in the table.
        failed: cases of this call that failed (their rows hold the error).
        elapsed_s: wall time of this call [s]. engine_start_s: of it, starting the engine [s].
    """

    path: pathlib.Path
    parquet_path: pathlib.Path
    rows: list[dict[str, str]]
    engine: str
    ran: int
    skipped: int
    failed: int
    elapsed_s: float
    engine_start_s: float


def _claim(out: pathlib.Path, spec: SweepSpec) -> None:
    """Create ``out``; refuse a table of another spec; write the spec's fingerprint."""
    out.mkdir(parents=True, exist_ok=True)
    table, stamp = out / RESULTS_FILE, out / FINGERPRINT_FILE
    fingerprint = spec.fingerprint()
    if table.exists() and stamp.exists():
        try:
            previous = json.loads(stamp.read_text()).get('fingerprint')
        except (ValueError, AttributeError) as exc:
            raise SweepSpecError(f'{stamp}: not a sweep fingerprint file: {exc}') from exc
        if previous != fingerprint:
            raise SweepSpecError(f'{table} was written by a different sweep spec (fingerprint {str(previous)[:12]}..., '
                                 f'this spec {fingerprint[:12]}...): use another --out or remove it')
    elif table.exists():
        raise SweepSpecError(f'{table} exists without {FINGERPRINT_FILE}: cannot tell which spec wrote it')
    stamp.write_text(json.dumps({'fingerprint': fingerprint, 'spec': spec.payload()}, indent=1, sort_keys=True) + '\n')


def _not_a_row(row) -> SweepTableError | None:
    """Why ``row`` (what a case function returned) is not a row of the table; None if it is one."""
    if not isinstance(row, dict):
        return SweepTableError(f'the case function returned {type(row).__name__}, not a row (dict of str)')
    missing = [k for k in COLUMNS if not isinstance(row.get(k), str)]
    if missing:
        return SweepTableError(f'the case function returned a row without string values for {missing}')
    return None


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike,
    engine='dask',
    workers: int | None = None,
    scheduler: str | None = None,
    *,
    quiet: bool = False,
    case_function: CaseFunction = run_case,
    on_start: Callable[[str, int, int], None] | None = None,
    on_case: Callable[[dict, int], None] | None = None,
) -> SweepReport:
    """Run every case of ``spec`` not yet in ``out_dir/results.csv``; return the report.

    Args:
        engine: ``'dask'`` (default), ``'pool'``, ``'inline'`` (:func:`~.engines.make_engine` with
            ``workers``, ``scheduler`` and ``quiet``), or an engine object (not yet entered).
        case_function: ``fn(spec, case) -> row``, importable on the workers (default :func:`run_case`).
        on_start: called as ``on_start(engine description, total cases, skipped)`` once the engine
            runs (or, with nothing to run, with the reason no engine started).
        on_case: called as ``on_case(row, failed so far)`` after every case that came back.

    Raises:
        SweepSpecError: ``out_dir`` holds a table of a different spec.
        SweepEngineError: the engine could not run the cases (finished ones stay in the table).
    """
    t_start = time.monotonic()
    out = pathlib.Path(out_dir)
    if isinstance(engine, str):
        engine = make_engine(engine, workers, scheduler, quiet)
    elif workers is not None or scheduler is not None:
        raise ValueError('workers and scheduler are for an engine given by name; this engine object has its own')
    _claim(out, spec)
    table = out / RESULTS_FILE
    cases = sweep_cases(spec)
    wanted = {c.case_id for c in cases}
    # Keep the cases that ran; a failed case runs again (its error may have been the machine's).
    done = {int(r['case_id']): r for r in read_results(table) if int(r['case_id']) in wanted and not r['error']}
    skipped, total = len(done), len(cases)
    write_csv(table, list(done.values()))       # drops a row cut off by an interruption, and failures
    todo = [c for c in cases if c.case_id not in done]
    failed = 0
    description = f'no engine started: all {total} cases are in the table'
    engine_start = 0.0
    try:
        with open(out / ERRORS_FILE, 'w', encoding='utf-8') as errors:
            if not todo:
                if on_start:
                    on_start(description, total, skipped)
            else:
                t_engine = time.monotonic()
                with engine:
                    engine_start = time.monotonic() - t_engine
                    description = engine.description
                    if on_start:
                        on_start(description, total, skipped)
                    with RowAppender(table) as appender:
                        for outcome in engine.run(case_function, spec, todo):
                            error = outcome.error if outcome.error is not None else _not_a_row(outcome.row)
                            if error is None:
                                row = {k: outcome.row[k] for k in COLUMNS}
                            else:
                                row = failed_row(spec, outcome.case, error)
                                failed += 1
                                errors.write(f'case {outcome.case.case_id}: {row["error"]}\n{outcome.traceback}\n')
                                errors.flush()
                            appender.append(row)
                            done[outcome.case.case_id] = row
                            if on_case:
                                on_case(row, failed)
    finally:
        if failed == 0 and (out / ERRORS_FILE).exists():
            (out / ERRORS_FILE).unlink()
        rows = sorted_rows(done.values())
        write_csv(table, rows)
        write_parquet(out / PARQUET_FILE, rows, spec.name, spec.fingerprint())
    return SweepReport(path=table, parquet_path=out / PARQUET_FILE, rows=rows, engine=description,
                       ran=len(todo), skipped=skipped, failed=failed, elapsed_s=time.monotonic() - t_start,
                       engine_start_s=engine_start)
