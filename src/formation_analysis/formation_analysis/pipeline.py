"""The analysis of one run: bag -> arrays -> metrics -> figures + ``analysis.json`` + ``summary.md``.

:func:`analyze_run` chains the stages (:mod:`.arrays`, :mod:`.metrics`, :mod:`.figures`,
:mod:`.report`) into one output folder (default ``RUN_DIR/analysis/``; for a bag outside a run
folder, ``<bag>_analysis/`` beside it); :func:`headline` is its few human lines. The command
lines are ``formation_coordinator.cli.analyze`` and ``.figures``.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Any, Protocol

from formation_core.scenario import Scenario

from .arrays import RunArrays, load_run
from .metrics import RunMetrics, compute_metrics, ideal_sensor_comparison
from .report import write_report


class StageCounter(Protocol):
    """What :func:`analyze_run` reports its stages to: ``formation_coordinator.progress.Progress``
    or anything with its ``update``."""

    def update(self, n: int = 1, **postfix: Any) -> None: ...


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """What :func:`analyze_run` produced."""

    arrays: RunArrays
    metrics: RunMetrics
    out_dir: pathlib.Path
    figures: dict[str, list[pathlib.Path]]
    json_path: pathlib.Path
    markdown_path: pathlib.Path


def default_analysis_dir(path: str | pathlib.Path) -> pathlib.Path:
    """``RUN_DIR/analysis`` for a run folder or its ``bag/``; ``<bag>_analysis`` beside any other bag."""
    path = pathlib.Path(path)
    if path.is_dir() and (path / 'bag').is_dir():
        return path / 'analysis'
    bag_dir = path if path.is_dir() else path.parent
    if (bag_dir.parent / 'scenario.yaml').is_file():
        return bag_dir.parent / 'analysis'
    return bag_dir.parent / f'{bag_dir.name}_analysis'


#: The stages of :func:`analyze_run`, as its progress shows them.
ANALYSIS_STAGES = ('read bag', 'metrics', 'ideal sensor', 'figures', 'report')


def analyze_run(path: str | pathlib.Path, out_dir: str | pathlib.Path | None = None, threshold: float = 1e-3,
                scenario: str | pathlib.Path | Scenario | None = None, snapshot_times=None,
                bar: StageCounter | None = None) -> AnalysisResult:
    """Analyse one run folder or bag: figures, ``analysis.json`` and ``summary.md`` into ``out_dir``.

    ``bar``: a progress (:class:`StageCounter`) of ``len(ANALYSIS_STAGES)`` units,
    advanced after each stage (its ``stage`` postfix names the one running).
    """
    def stage(k: int) -> None:
        if bar is not None:
            bar.update(1 if k else 0, stage=ANALYSIS_STAGES[k] if k < len(ANALYSIS_STAGES) else 'done')

    stage(0)
    arrays = load_run(path, scenario)
    stage(1)
    metrics = compute_metrics(arrays, threshold=threshold)
    stage(2)
    comparison = ideal_sensor_comparison(arrays, metrics)
    if comparison is not None:
        metrics.scalars['ideal_sensor_comparison'] = comparison
    stage(3)
    out = default_analysis_dir(path) if out_dir is None else pathlib.Path(out_dir)
    # Deliberately lazy: matplotlib takes 0.4 s to import, and every `formation` command (batch,
    # check, sweep...) imports this module to build its argument parser.
    from .figures import write_figures
    figures = write_figures(arrays, metrics, out, snapshot_times)
    stage(4)
    json_path, md_path = write_report(arrays, metrics, out, figures)
    stage(5)
    return AnalysisResult(arrays, metrics, out, figures, json_path, md_path)


def headline(result: AnalysisResult) -> list[str]:
    """The few lines ``formation analyze`` prints: F, time to threshold, classes, error, certificate, warnings."""
    s = result.metrics.scalars
    f0, f1, ratio = (s['formation_value_reference_start'], s['formation_value_reference_end'],
                     s['formation_value_reference_ratio'])
    ttt = s['time_to_threshold_s']
    cert = s['certificate'] or {}
    lines = [
        f"{s['scenario']}: {s['robots']} robots, {s['duration_s']:.1f} s from the leader's start",
        f"F(references): {f0:.4g} -> {f1:.4g} m^4 (ratio {ratio:.2e})" if f0 is not None and ratio is not None
        else 'F(references): n/a',
        f"time to F <= {s['threshold']:g} F(0) for good: " + (f'{ttt:.2f} s' if ttt is not None else 'not reached'),
        f"final class: {s['final_graph_class']}; classes seen: {', '.join(s['graph_classes_seen'])}",
        f"final formation error: {s['final_formation_error_m']:.3g} m" if s['final_formation_error_m'] is not None
        else 'final formation error: n/a',
        'Section 3.1 certificate: ' + ('n/a' if not cert else
                                       (f"holds; prediction came true: {cert['came_true']}" if cert['holds']
                                        else 'does not hold (no prediction)')),
    ]
    ideal = s.get('ideal_sensor_comparison')
    if ideal:
        lines.append(f"vs the ideal sensor (batch simulator): class {ideal['ideal_final_graph_class']}, "
                     f"F ratio {ideal['ideal_formation_value_reference_ratio']:.2e}; final pair distances differ "
                     f"by up to {ideal['max_final_pair_distance_difference_m']:.3g} m")
    comp = result.arrays.completeness
    if not comp.complete:
        lines.append('warning: incomplete bag: ' + '; '.join(comp.notes))
    elif comp.notes:
        lines.append('warning: ' + '; '.join(comp.notes))
    return lines
