"""Where a sweep's cases run: a Dask cluster (the default), a plain process pool, or this process.

Every engine takes the case function (``fn(spec, case) -> row``, importable on its workers;
default :func:`~formation_analysis.sweep.case.run_case`), the spec and the cases to run, and
yields :class:`Outcome` s *as the cases finish*, in whatever order that is; the caller writes
them as they come and sorts by case id at the end, so the table does not depend on the engine.

* :class:`DaskEngine`: ``dask.distributed``. Without a scheduler address it starts a
  ``LocalCluster`` of N worker processes with one thread each (N = the CPUs this process may use);
  with ``tcp://HOST:PORT`` it connects to a running ``dask scheduler`` and uses whatever workers
  joined it (``docs/sweeps.md``). The spec goes to the cluster once, as the result of a task
  (not ``scatter``), so a worker lost with it is recomputed. A worker that dies mid-case (killed,
  out of memory) is restarted by its nanny and the scheduler reschedules its cases; a case that
  kills ``distributed.scheduler.allowed-failures`` workers in a row (default 3) comes back as a
  failure (``KilledWorker``), and the sweep goes on.
* :class:`PoolEngine`: ``concurrent.futures.ProcessPoolExecutor`` (spawned processes). Less
  start-up and per-case cost than Dask (``bench/sweep_engines.py``), one machine only, and a
  worker that dies breaks the pool: the sweep stops with :class:`SweepEngineError` (rerun to
  resume).
* :class:`InlineEngine`: one case after another in this process (debugging, profiling, tests).

An exception raised by the case function is an outcome (recorded in the table with its error),
not an engine failure.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
import os
import re
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from .spec import SweepCase, SweepSpec

CaseFunction = Callable[[SweepSpec, SweepCase], dict]
ENGINES = ('dask', 'pool', 'inline')
_ADDRESS = re.compile(r'^((tcp|tls)://)?[A-Za-z0-9_.\-\[\]:]+:\d+$')


class SweepEngineError(RuntimeError):
    """The engine cannot run cases (no scheduler at the address, no workers, a broken pool)."""


@dataclass(frozen=True)
class Outcome:
    """One finished case: ``row`` if it ran, else ``error`` (the exception) and its ``traceback`` text."""

    case: SweepCase
    row: dict | None = None
    error: BaseException | None = None
    traceback: str = ''


def default_workers() -> int:
    """The CPUs this process may use (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:       # not on Linux
        return max(1, os.cpu_count() or 1)


def _check_workers(workers: int | None) -> int:
    workers = default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be an integer >= 1, got {workers!r}')
    return workers


def function_name(fn: Callable) -> str:
    """A readable name of a case function (``functools.partial`` unwrapped)."""
    while hasattr(fn, 'func'):
        fn = fn.func
    return getattr(fn, '__name__', type(fn).__name__)


def _format_traceback(exc: BaseException) -> str:
    return ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__))


class InlineEngine:
    """Run the cases one after another in this process."""

    def __init__(self) -> None:
        self.description = 'inline (this process, one case at a time)'

    def __enter__(self) -> InlineEngine:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def run(self, fn: CaseFunction, spec: SweepSpec, cases: Sequence[SweepCase]) -> Iterator[Outcome]:
        for case in cases:
            try:
                row = fn(spec, case)
            except Exception as exc:         # recorded in the table, the sweep goes on
                yield Outcome(case, error=exc, traceback=_format_traceback(exc))
            else:
                yield Outcome(case, row=row)


class PoolEngine:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = _check_workers(workers)
        self.description = f'process pool, {self.workers} worker{"s" if self.workers != 1 else ""}'
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def __enter__(self) -> PoolEngine:
        context = multiprocessing.get_context('spawn')   # no fork of a possibly threaded parent
        self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def run(self, fn: CaseFunction, spec: SweepSpec, cases: Sequence[SweepCase]) -> Iterator[Outcome]:
        if self._pool is None:
            raise SweepEngineError('PoolEngine.run outside its with block')
        futures = {self._pool.submit(fn, spec, case): case for case in cases}
        for future in concurrent.futures.as_completed(futures):
            case = futures.pop(future)
            exc = future.exception()
            if isinstance(exc, concurrent.futures.process.BrokenProcessPool):
                raise SweepEngineError(f'a worker process of the pool died while running case {case.case_id} '
                                       '(the pool cannot reschedule it): finished cases are in the table, rerun to '
                                       'resume; the Dask engine restarts lost workers instead') from exc
            if exc is not None:
                yield Outcome(case, error=exc, traceback=_format_traceback(exc))
            else:
                yield Outcome(case, row=future.result())


def local_cluster(workers: int, quiet: bool = False):
    """A ``distributed.LocalCluster`` of ``workers`` processes with one thread each, no dashboard
    (its HTTP endpoints on a free port, so several clusters can run at once); Dask's log lines at
    WARNING (ERROR with ``quiet``)."""
    from distributed import LocalCluster      # lazy: see DaskEngine.__enter__
    return LocalCluster(n_workers=_check_workers(workers), threads_per_worker=1, processes=True,
                        dashboard_address=None, scheduler_kwargs={'dashboard_address': ':0'},
                        silence_logs=logging.ERROR if quiet else logging.WARNING)


def _spec_value(spec: SweepSpec) -> SweepSpec:   # a task whose result is the spec (recomputable)
    return spec


class DaskEngine:
    """A ``dask.distributed`` client: a ``LocalCluster`` of ``workers`` processes (one thread each),
    the scheduler at ``scheduler`` (``tcp://HOST:PORT``), or a ``client`` given by the caller.

    Args:
        workers: LocalCluster size (default: the CPUs this process may use); not with ``scheduler``.
        scheduler: address of a running ``dask scheduler``.
        client: an existing ``distributed.Client`` (not closed on exit).
        quiet: Dask's own log lines at ERROR only (default WARNING: restarted workers are reported).
        connect_timeout: how long to try to reach ``scheduler`` [s].
        worker_timeout: how long to wait for a first worker at ``scheduler`` [s].
        batch: cases sent to the scheduler at a time (the next batch goes when half is back).
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, client=None,
                 quiet: bool = False, connect_timeout: float = 10.0, worker_timeout: float = 60.0,
                 batch: int = 2000) -> None:
        if scheduler is not None and workers is not None:
            raise ValueError('workers is the size of a LocalCluster: give either a scheduler address or workers')
        if scheduler is not None and not _ADDRESS.match(scheduler):
            raise ValueError(f'scheduler must be an address like tcp://HOST:PORT, got {scheduler!r}')
        self.workers = None if scheduler is not None or client is not None else _check_workers(workers)
        self.scheduler, self.quiet = scheduler, quiet
        self.connect_timeout, self.worker_timeout = connect_timeout, worker_timeout
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 2:
            raise ValueError(f'batch must be an integer >= 2, got {batch!r}')
        self.batch = batch
        self._given = client
        self.client = client
        self._cluster = None
        self.description = 'Dask (not started)'

    def __enter__(self) -> DaskEngine:
        # Deliberately lazy (here and in run): distributed takes ~0.4 s to import, and the pool and
        # inline engines, and the pool's worker processes, do not need it.
        from distributed import Client
        if self._given is not None:
            self.client = self._given
            self.description = f'Dask client {self.client.scheduler.address}, {self._worker_text()}'
        elif self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=f'{self.connect_timeout}s')
            except OSError as exc:
                raise SweepEngineError(f'cannot reach the Dask scheduler at {self.scheduler}: {exc}') from exc
            try:
                self.client.wait_for_workers(1, timeout=self.worker_timeout)
            except TimeoutError as exc:
                self.client.close()
                raise SweepEngineError(f'no worker joined the Dask scheduler at {self.scheduler} within '
                                       f'{self.worker_timeout:g} s (start one: dask worker {self.scheduler})') from exc
            self.description = f'Dask scheduler {self.scheduler}, {self._worker_text()}'
        else:
            self._cluster = local_cluster(self.workers, self.quiet)
            self.client = Client(self._cluster)
            self.description = f'Dask LocalCluster, {self.workers} worker{"s" if self.workers != 1 else ""}'
        return self

    def _worker_text(self) -> str:
        threads = self.client.nthreads()
        n, t = len(threads), sum(threads.values())
        return f'{n} worker{"s" if n != 1 else ""} ({t} thread{"s" if t != 1 else ""})'

    def __exit__(self, *exc) -> None:
        if self.client is not None and self._given is None:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
        self.client = self._cluster = None

    def run(self, fn: CaseFunction, spec: SweepSpec, cases: Sequence[SweepCase]) -> Iterator[Outcome]:
        from distributed import as_completed
        if self.client is None:
            raise SweepEngineError('DaskEngine.run outside its with block')
        if not cases:
            return
        tag = f'{spec.fingerprint()[:12]}'
        spec_future = self.client.submit(_spec_value, spec, key=f'sweep-spec-{tag}', pure=False)
        # Deterministic keys: the dashboard shows the case ids; the same case of the same spec and
        # function is the same task (which it is: cases are deterministic).
        name = function_name(fn)
        pending = iter(cases)
        live: dict[str, tuple] = {}          # key -> (future, case) submitted and not yet back

        def submit(count: int) -> list:
            batch = [c for _, c in zip(range(count), pending)]
            if not batch:
                return []
            futures = self.client.map(fn, [spec_future] * len(batch), batch, pure=False,
                                      key=[f'{name}-{tag}-case-{c.case_id}' for c in batch])
            live.update({f.key: (f, c) for f, c in zip(futures, batch)})
            return futures

        # Cases go to the scheduler in batches, the next one while the last is still running: a
        # sweep of 10^5 cases neither sends one huge graph nor waits for it before the first row.
        stream = as_completed(submit(self.batch))
        try:
            for future in stream:
                _, case = live.pop(future.key)
                if len(live) < self.batch // 2:
                    stream.update(submit(self.batch))
                # result(), not the status: a finished case whose data went down with its worker
                # before it was fetched is 'lost' now; result() waits for the recomputation.
                try:
                    row = future.result()
                except Exception as exc:           # the case's own error, KilledWorker, cancelled
                    yield Outcome(case, error=exc, traceback=_format_traceback(exc))
                else:
                    yield Outcome(case, row=row)
                future.release()
        finally:
            if live:                # interrupted: the cluster should not go on with them
                self.client.cancel([f for f, _ in live.values()])
            spec_future.release()


def make_engine(kind: str = 'dask', workers: int | None = None, scheduler: str | None = None,
                quiet: bool = False):
    """An engine by name (:data:`ENGINES`); ``scheduler`` only for ``'dask'``."""
    if kind not in ENGINES:
        raise ValueError(f'engine must be one of {", ".join(ENGINES)}, got {kind!r}')
    if scheduler is not None and kind != 'dask':
        raise ValueError(f'a scheduler address is for the dask engine, not {kind!r}')
    if kind == 'dask':
        return DaskEngine(workers=workers, scheduler=scheduler, quiet=quiet)
    if kind == 'pool':
        return PoolEngine(workers)
    if workers not in (None, 1):
        raise ValueError(f'the inline engine runs one case at a time: workers must be 1, got {workers!r}')
    return InlineEngine()
