"""The engines of ``formation sweep``: Dask (a LocalCluster of worker processes), the process pool,
this process; worker deaths, failing cases, resuming, the Parquet table.

Every sweep here is small: 16 cases of a 4 s hexagon run (about 0.05 s each). The case functions
given to the engines (to make a case fail or stall) are in sweep_case_functions.py beside this
file: the worker processes import that small module (they inherit this process's sys.path).
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time

import pyarrow.parquet as pq
import pytest
import yaml

from formation_coordinator.cli import sweep as sweep_command
from formation_analysis.sweep import (
    COLUMNS,
    DaskEngine,
    PoolEngine,
    SweepEngineError,
    class_counts,
    make_engine,
    phase_grid,
    read_results,
    run_sweep,
    sweep_spec_from_dict,
)
from formation_analysis.sweep.engines import local_cluster
from formation_analysis.sweep.table import PARQUET_METADATA_KEY, units

from sweep_case_functions import fail_case, no_row, stall_once

HEXAGON = {
    'name': 'hexagon', 'dimension': 2, 'duration': 4.0,
    'robots': [{'id': i, 'initial_position': [0.0, 0.0], 'sensing_range': 2.6} for i in range(6)],
    'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all'},
    'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.1},
    'reference': {'c': 0.1},
    'robot_model': {'type': 'perfect'},
    'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
}
SPEC = {'name': 'engines', 'scenarios': {'hexagon': HEXAGON},
        'laws': {'gradient': {'type': 'gradient'},
                 'local': {'type': 'social_potential', 'spacing': 1.0, 'repulsion_width': 0.5}},
        'delta_over_size': [0.7, 1.6], 'spread': [0.02, 1.0], 'seeds': 2, 'seed': 11, 'duration': 4.0}
CASES = 2 * 2 * 2 * 2
FAILING_CASE = 5
STALLED_CASE = 6


def spec():
    return sweep_spec_from_dict(copy.deepcopy(SPEC), 'engines.yaml')


class Killer(threading.Thread):
    """SIGKILLs the process whose pid appears in ``marker`` (once), within ``timeout`` seconds."""

    def __init__(self, marker: pathlib.Path, timeout: float = 60.0) -> None:
        super().__init__(daemon=True)
        self.marker, self.deadline = marker, time.monotonic() + timeout
        self.killed: int | None = None

    def run(self) -> None:
        while time.monotonic() < self.deadline:
            text = self.marker.read_text() if self.marker.exists() else ''
            if text.endswith('\n'):
                self.killed = int(text)
                os.kill(self.killed, signal.SIGKILL)
                return
            time.sleep(0.01)


# --- fixtures --------------------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The table of the sweep run in this process, one case after another."""
    out = tmp_path_factory.mktemp('inline')
    report = run_sweep(spec(), out, 'inline')
    assert report.ran == CASES and report.failed == 0
    return out


@pytest.fixture(scope='module')
def dask_client():
    """A LocalCluster of 2 worker processes with one thread each, as ``--workers 2`` starts."""
    from distributed import Client
    cluster = local_cluster(2)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture
def dask_processes(tmp_path):
    """A ``dask scheduler`` and a ``dask worker`` process (2 worker processes, 1 thread each), started
    as docs/sweeps.md starts them on other machines; yields the scheduler's address."""
    exe = shutil.which('dask') or str(pathlib.Path(sys.executable).with_name('dask'))
    scheduler_file = tmp_path / 'scheduler.json'
    log = open(tmp_path / 'dask.log', 'w')
    procs = []
    try:
        procs.append(subprocess.Popen([exe, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                                       '--dashboard-address', ':0', '--scheduler-file', str(scheduler_file)],
                                      stdout=log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60.0
        address = None
        while address is None and time.monotonic() < deadline:
            try:
                address = json.loads(scheduler_file.read_text())['address']
            except (OSError, ValueError, KeyError):
                time.sleep(0.05)
        assert address, f'no scheduler address in 60 s: {(tmp_path / "dask.log").read_text()}'
        procs.append(subprocess.Popen([exe, 'worker', address, '--nworkers', '2', '--nthreads', '1',
                                       '--no-dashboard'], stdout=log, stderr=subprocess.STDOUT))
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()


def table_bytes(out: pathlib.Path) -> bytes:
    return (out / 'results.csv').read_bytes()


# --- same table whichever engine ran it -----------------------------------------------------------------------

def test_dask_with_two_workers_gives_the_table_of_this_process(reference, dask_client, tmp_path):
    started = []
    engine = DaskEngine(client=dask_client)
    report = run_sweep(spec(), tmp_path, engine, on_start=lambda *a: started.append(a))
    assert started[0][0].startswith('Dask client tcp://') and '2 workers (2 threads)' in started[0][0]
    assert started[0][1:] == (CASES, 0)
    assert report.ran == CASES and report.failed == 0
    assert table_bytes(tmp_path) == table_bytes(reference)
    assert (tmp_path / 'results.parquet').read_bytes() == (reference / 'results.parquet').read_bytes()


def test_cli_with_workers_1_gives_the_same_table_and_names_the_engine_first(reference, tmp_path, capsys):
    (tmp_path / 'spec.yaml').write_text(yaml.safe_dump(SPEC))
    parser = argparse.ArgumentParser()
    sweep_command.add_sweep_parser(parser.add_subparsers(dest='command'))
    args = parser.parse_args(['sweep', str(tmp_path / 'spec.yaml'), '--out', str(tmp_path / 'out'),
                              '--workers', '1', '--no-figure'])
    assert sweep_command.run_sweep(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == 'Dask LocalCluster, 1 worker'
    assert out[1].startswith(f'sweep engines: {CASES} cases ({CASES} run now, 0 already in the table)')
    assert table_bytes(tmp_path / 'out') == table_bytes(reference)


def test_cli_on_a_dask_scheduler_gives_the_same_table(reference, dask_processes, tmp_path, capsys):
    (tmp_path / 'spec.yaml').write_text(yaml.safe_dump(SPEC))
    parser = argparse.ArgumentParser()
    sweep_command.add_sweep_parser(parser.add_subparsers(dest='command'))
    args = parser.parse_args(['sweep', str(tmp_path / 'spec.yaml'), '--out', str(tmp_path / 'out'),
                              '--scheduler', dask_processes, '--no-figure', '--quiet'])
    assert sweep_command.run_sweep(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f'Dask scheduler {dask_processes}, ') and 'worker' in first, first
    assert table_bytes(tmp_path / 'out') == table_bytes(reference)


def test_the_process_pool_gives_the_same_table(reference, tmp_path):
    report = run_sweep(spec(), tmp_path, 'pool', workers=2)
    assert report.engine == 'process pool, 2 workers'
    assert table_bytes(tmp_path) == table_bytes(reference)


# --- a worker killed mid-case ---------------------------------------------------------------------------------

def test_killing_a_dask_worker_mid_case_loses_no_case(reference, dask_client, tmp_path):
    marker_dir = tmp_path / 'markers'
    marker_dir.mkdir()
    killer = Killer(marker_dir / f'case-{STALLED_CASE}.pid')
    killer.start()
    pids_before = set(dask_client.run(os.getpid).values())
    fn = functools.partial(stall_once, str(marker_dir), STALLED_CASE)
    # Small batches: cases are still being sent while the worker dies.
    report = run_sweep(spec(), tmp_path / 'out', DaskEngine(client=dask_client, batch=3), case_function=fn)
    killer.join(1.0)
    assert killer.killed in pids_before, 'the stalled case did not run in a worker process of the cluster'
    assert report.ran == CASES and report.failed == 0
    assert table_bytes(tmp_path / 'out') == table_bytes(reference)
    dask_client.wait_for_workers(2, timeout=60)          # the nanny restarted the killed worker
    assert killer.killed not in set(dask_client.run(os.getpid).values())


def test_a_dead_pool_worker_stops_the_sweep_and_a_rerun_completes_it(reference, tmp_path):
    marker_dir = tmp_path / 'markers'
    marker_dir.mkdir()
    killer = Killer(marker_dir / f'case-{STALLED_CASE}.pid')
    killer.start()
    fn = functools.partial(stall_once, str(marker_dir), STALLED_CASE)
    with pytest.raises(SweepEngineError, match='a worker process of the pool died'):
        run_sweep(spec(), tmp_path / 'out', 'pool', workers=2, case_function=fn)
    assert killer.killed is not None
    kept = read_results(tmp_path / 'out' / 'results.csv')
    assert len(kept) < CASES and all(not r['error'] for r in kept)
    again = run_sweep(spec(), tmp_path / 'out', 'inline')
    assert again.skipped == len(kept) and again.ran == CASES - len(kept)
    assert table_bytes(tmp_path / 'out') == table_bytes(reference)


# --- a failing case -------------------------------------------------------------------------------------------

def test_a_failing_case_is_recorded_with_its_error_and_the_rest_go_on(reference, dask_client, tmp_path):
    fn = functools.partial(fail_case, FAILING_CASE)
    report = run_sweep(spec(), tmp_path, DaskEngine(client=dask_client, batch=2), case_function=fn)
    assert report.ran == CASES and report.failed == 1 and len(report.rows) == CASES
    good = {int(r['case_id']): r for r in read_results(reference / 'results.csv')}
    for row in report.rows:
        k = int(row['case_id'])
        if k != FAILING_CASE:
            assert row == good[k]
            continue
        assert row['error'] == f'ValueError: deliberate failure of case {FAILING_CASE}'
        for name in COLUMNS:                  # the case's parameters are there, its results are not
            if name in ('case_id', 'scenario', 'profile', 'law', 'law_type', 'delta_over_size', 'delta_m',
                        'spread', 'spread_m', 'sample', 'seed_index'):
                assert row[name] == good[k][name], name
            elif name != 'error':
                assert row[name] == '', name
    errors = (tmp_path / 'errors.txt').read_text()
    assert f'case {FAILING_CASE}: ValueError' in errors and 'in fail_case' in errors     # with the traceback
    table = pq.read_table(tmp_path / 'results.parquet').to_pylist()
    assert table[FAILING_CASE]['final_class'] == '' and table[FAILING_CASE]['formation_value_end'] is None
    assert sum(sum(c.values()) for c in class_counts(report.rows).values()) == CASES - 1
    assert phase_grid(report.rows, 'hexagon', 'uniform', 'gradient').counts.sum() + \
        phase_grid(report.rows, 'hexagon', 'uniform', 'local').counts.sum() == CASES - 1
    # The same failure in this process gives the same row: the error text is the engine's as little as the results.
    inline = run_sweep(spec(), tmp_path / 'inline', 'inline', case_function=fn)
    assert table_bytes(tmp_path / 'inline') == table_bytes(tmp_path)
    assert inline.failed == 1
    # A rerun runs the failed case again, and only it.
    again = run_sweep(spec(), tmp_path, DaskEngine(client=dask_client))
    assert again.ran == 1 and again.skipped == CASES - 1 and again.failed == 0
    assert table_bytes(tmp_path) == table_bytes(reference)
    assert not (tmp_path / 'errors.txt').exists()


def test_a_case_function_that_returns_no_row_is_a_recorded_failure(tmp_path):
    report = run_sweep(spec(), tmp_path, 'inline', case_function=functools.partial(no_row, FAILING_CASE))
    assert report.failed == 1
    (bad,) = [r for r in report.rows if r['error']]
    assert int(bad['case_id']) == FAILING_CASE
    assert bad['error'] == 'SweepTableError: the case function returned NoneType, not a row (dict of str)'


# --- resuming -------------------------------------------------------------------------------------------------

def test_resuming_on_dask_skips_the_finished_cases(reference, dask_client, tmp_path):
    lines = table_bytes(reference).decode().splitlines(keepends=True)
    kept = [lines[0]] + [ln for k, ln in enumerate(lines[1:]) if k % 3 != 0]
    kept.append(lines[1][:30])                      # a row cut off mid-write
    (tmp_path / 'results.csv').write_text(''.join(kept))
    (tmp_path / 'sweep_spec.json').write_bytes((reference / 'sweep_spec.json').read_bytes())
    ran = []
    report = run_sweep(spec(), tmp_path, DaskEngine(client=dask_client), on_case=lambda row, _: ran.append(row))
    missing = sorted(k for k in range(CASES) if k % 3 == 0)
    assert report.skipped == CASES - len(missing) and report.ran == len(missing)
    assert sorted(int(r['case_id']) for r in ran) == missing
    assert table_bytes(tmp_path) == table_bytes(reference)
    done = run_sweep(spec(), tmp_path, DaskEngine(client=dask_client))
    assert done.ran == 0 and done.engine == f'no engine started: all {CASES} cases are in the table'


# --- the Parquet table ----------------------------------------------------------------------------------------

def test_parquet_has_the_column_types_and_units(reference):
    path = reference / 'results.parquet'
    schema = pq.read_schema(path)
    assert schema.names == list(COLUMNS)
    types = {f.name: str(f.type) for f in schema}
    assert types['case_id'] == 'int64' and types['delta_m'] == 'double' and types['certificate_holds'] == 'bool'
    assert types['final_class'] == 'string'
    u = units(path)
    assert (u['delta_m'], u['spread_m'], u['converge_time_s'], u['formation_value_end'], u['delta_over_size'],
            u['min_distance_m'], u['final_class']) == ('m', 'm', 's', 'm^4', '1', 'm', '')
    meta = json.loads(schema.metadata[PARQUET_METADATA_KEY.encode()])
    assert meta['sweep'] == 'engines' and meta['fingerprint'] == spec().fingerprint()
    assert meta['columns']['duration_s'] == {'type': 'float64', 'unit': 's', 'description': 'simulated time'}
    rows = pq.read_table(path).to_pylist()
    csv_rows = read_results(reference / 'results.csv')
    assert [r['case_id'] for r in rows] == list(range(CASES))
    for typed, text in zip(rows, csv_rows):
        assert typed['certificate_holds'] == (text['certificate_holds'] == 'true')
        assert format(typed['formation_value_end'], '.6g') == text['formation_value_end']
        if text['converge_time_s'] == '':
            assert math.isnan(typed['converge_time_s'])       # ran, never converged: NaN, not null
        else:
            assert typed['converge_time_s'] == float(text['converge_time_s'])


# --- engine options -------------------------------------------------------------------------------------------

def test_an_unreachable_scheduler_is_an_engine_error():
    engine = DaskEngine(scheduler='tcp://127.0.0.1:9', connect_timeout=1.0)
    with pytest.raises(SweepEngineError, match='cannot reach the Dask scheduler at tcp://127.0.0.1:9'):
        with engine:
            pass


@pytest.mark.parametrize('call, message', [
    (lambda: make_engine('spark'), "engine must be one of dask, pool, inline, got 'spark'"),
    (lambda: make_engine('dask', workers=0), 'workers must be an integer >= 1, got 0'),
    (lambda: PoolEngine(workers=True), 'workers must be an integer >= 1, got True'),
    (lambda: DaskEngine(workers=2, scheduler='tcp://h:1'), 'give either a scheduler address or workers'),
    (lambda: DaskEngine(scheduler='h'), "scheduler must be an address like tcp://HOST:PORT, got 'h'"),
    (lambda: DaskEngine(batch=1), 'batch must be an integer >= 2, got 1'),
])
def test_bad_engine_options_are_named(call, message):
    with pytest.raises(ValueError) as info:
        call()
    assert message in str(info.value)
