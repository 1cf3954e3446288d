"""Parameter sweeps on the batch simulator: when does a formation survive limited sensing?

Stages, one module each:

* :mod:`.spec`: :func:`load_sweep_spec` validates a sweep spec; :func:`sweep_cases` enumerates its cases;
* :mod:`.case`: :func:`run_case`, one batch simulation and its table row (pure, deterministic);
* :mod:`.engines`: where cases run (Dask, a process pool, this process);
* :mod:`.table`: the columns with types and units, ``results.csv`` and ``results.parquet``;
* :mod:`.run`: :func:`run_sweep`, resumable, written as results come back;
* :mod:`.phase`: phase grids and the phase-diagram figure.

The ``formation sweep`` subcommand is :mod:`formation_coordinator.cli.sweep`.

The maths a case needs (formation size, perturbed starts, convergence time) is in
:mod:`formation_core.sweep_maths`; nothing here imports rclpy.
"""

from .case import failed_row, run_case
from .engines import DaskEngine, InlineEngine, Outcome, PoolEngine, SweepEngineError, make_engine
from .phase import CLASS_LABELS, PhaseGrid, class_counts, phase_grid
from .run import SweepReport, run_sweep
from .spec import SweepCase, SweepSpec, SweepSpecError, load_sweep_spec, sweep_cases, sweep_spec_from_dict
from .table import COLUMNS, SCHEMA, SweepTableError, arrow_table, read_results

__all__ = ['CLASS_LABELS', 'COLUMNS', 'SCHEMA', 'DaskEngine', 'InlineEngine', 'Outcome', 'PhaseGrid', 'PoolEngine',
           'SweepCase', 'SweepEngineError', 'SweepReport', 'SweepSpec', 'SweepSpecError', 'SweepTableError',
           'arrow_table', 'class_counts', 'failed_row', 'load_sweep_spec', 'make_engine', 'phase_grid',
           'read_results', 'run_case', 'run_sweep', 'sweep_cases', 'sweep_spec_from_dict']
