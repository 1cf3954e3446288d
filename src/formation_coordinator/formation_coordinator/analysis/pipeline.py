"""Stage 5: the ``formation analyze`` and ``formation figures`` subcommands.

``formation analyze RUN_DIR_OR_BAG [--out DIR] [--threshold 1e-3] [--scenario FILE] [--quiet]``
    bag -> arrays -> metrics -> figures + ``analysis.json`` + ``summary.md`` in DIR (default
    ``RUN_DIR/analysis/``; for a bag outside a run folder, ``<bag>_analysis/`` beside it).
``formation figures OUT_DIR [--duration S] [--quiet]``
    runs the paper's four scenarios as graph runs (``runner.run_scenario``), analyses each into
    ``OUT_DIR/<scenario>/`` (the run folder itself in ``OUT_DIR/<scenario>/run/``) and writes
    ``OUT_DIR/index.md`` and ``OUT_DIR/index.json``.

Progress (:mod:`formation_coordinator.progress`, on stderr): ``analyze`` stage by stage (reading
the bag, metrics, the ideal-sensor comparison, figures, report), ``figures`` scenario by scenario
(with failures). A bar on a terminal, plain lines every 10 s otherwise, nothing with ``--quiet``.

cli.py wires them with :func:`add_analyze_parser` / :func:`run_analyze` and
:func:`add_figures_parser` / :func:`run_figures`; both return an exit code (0 ok, 1 a run
failed, 2 bad input).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import dataclass

from formation_core.scenario import Scenario, ScenarioError

from formation_bag import BagError

from ..progress import Progress, progress
from .arrays import AnalysisError, RunArrays, load_run
from .figures import write_figures
from .metrics import RunMetrics, compute_metrics, ideal_sensor_comparison
from .report import markdown_summary, report_dict, write_report


@dataclass(frozen=True)
class PaperScenario:
    """One of the paper's scenarios: the config file, the figure it reproduces, what it must show."""

    file: str
    figure: str
    expected_class: str
    converges: bool


PAPER_SCENARIOS = (
    PaperScenario('triangle.yaml', 'Figure 1 (Example 2.1)', 'global', True),
    PaperScenario('hexagon_global.yaml', 'Figure 2 (a)', 'global', True),
    PaperScenario('hexagon_weak.yaml', 'Figure 2 (b)', 'weakly_connected', False),
    PaperScenario('hexagon_disconnected.yaml', 'Figure 2 (c)', 'disconnected', False),
)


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
                bar: Progress | None = None) -> AnalysisResult:
    """Analyse one run folder or bag: figures, ``analysis.json`` and ``summary.md`` into ``out_dir``.

    ``bar``: a :class:`~formation_coordinator.progress.Progress` of ``len(ANALYSIS_STAGES)`` units,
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
    figures = write_figures(arrays, metrics, out, snapshot_times)
    stage(4)
    json_path, md_path = write_report(arrays, metrics, out, figures)
    stage(5)
    return AnalysisResult(arrays, metrics, out, figures, json_path, md_path)


def _headline(result: AnalysisResult) -> list[str]:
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


# --- formation analyze ------------------------------------------------------------------------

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
    return p


def run_analyze(args: argparse.Namespace) -> int:
    """``formation analyze``; returns the exit code (0, or 2 for a path or scenario it cannot analyse)."""
    try:
        with progress(len(ANALYSIS_STAGES), 'analyze', 'stage', args.quiet) as bar:
            result = analyze_run(args.run, args.out, threshold=args.threshold, scenario=args.scenario, bar=bar)
    except (AnalysisError, BagError, ScenarioError) as exc:
        print(f'formation analyze: error: {exc}', file=sys.stderr)
        return 2
    for line in _headline(result):
        print(line)
    print(f'figures, analysis.json and summary.md in {result.out_dir}')
    return 0


# --- formation figures ------------------------------------------------------------------------

def add_figures_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``figures`` to ``subparsers``."""
    p = subparsers.add_parser('figures', help="run the paper's four scenarios and write their figures",
                              description="Runs config/triangle.yaml (Figure 1) and hexagon_global / hexagon_weak / "
                                          "hexagon_disconnected.yaml (Figure 2 a, b, c) as graph runs and analyses "
                                          'each into OUT_DIR/<scenario>/, with OUT_DIR/index.md.')
    p.add_argument('out_dir', metavar='OUT_DIR')
    p.add_argument('--duration', type=float, help="run length of each scenario [s] (default: each scenario's)")
    p.add_argument('--quiet', '-q', action='store_true', help='no progress and no per-scenario lines')
    return p


def _scenario_path(file: str, config_dir: pathlib.Path | None) -> pathlib.Path:
    if config_dir is not None:
        return pathlib.Path(config_dir) / file
    from ..cli import resolve_scenario        # looks in ., $FORMATION_ROOT/config and the installed share/
    return resolve_scenario(file)


def produce_paper_figures(out_dir: str | pathlib.Path, duration: float | None = None,
                          config_dir: str | pathlib.Path | None = None, threshold: float = 1e-3,
                          quiet: bool = False) -> dict:
    """Run and analyse the four paper scenarios into ``out_dir``; returns the index (also ``index.json``).

    A scenario whose graph run fails is listed with its error; the others still run. Progress:
    scenario by scenario (:func:`~formation_coordinator.progress.progress`; off with ``quiet``);
    under a terminal's bar the runner's own lines are left out (they would break the bar).
    """
    from ..runner import RunFailed, RunOptions, run_scenario
    out = pathlib.Path(out_dir)
    paths = {ps.file: _scenario_path(ps.file, None if config_dir is None else pathlib.Path(config_dir))
             for ps in PAPER_SCENARIOS}
    for ps in PAPER_SCENARIOS:
        run_dir = out / pathlib.Path(ps.file).stem / 'run'
        if run_dir.exists() and any(run_dir.iterdir()):
            raise AnalysisError(f'{run_dir} already holds a run: choose an empty OUT_DIR')
    entries = []
    failed = 0
    with progress(len(PAPER_SCENARIOS), 'figures', 'scenario', quiet) as bar:
        for ps in PAPER_SCENARIOS:
            name = pathlib.Path(ps.file).stem
            folder = out / name
            entry = {'scenario': name, 'file': ps.file, 'figure': ps.figure, 'expected_class': ps.expected_class,
                     'expected_to_converge': ps.converges, 'folder': name}
            bar.update(0, scenario=name)
            if not quiet:
                bar.write(f'[formation figures] {name} ({ps.figure}) ...')
            try:
                run_scenario(paths[ps.file], RunOptions(out_dir=folder / 'run', duration=duration,
                                                        quiet=quiet or bar.mode == 'bar'))
                result = analyze_run(folder / 'run', folder, threshold=threshold)
            except (RunFailed, AnalysisError, BagError) as exc:
                entry['error'] = str(exc)
                entries.append(entry)
                failed += 1
                if not quiet:
                    bar.write(f'[formation figures] {name}: failed: {exc}', file=sys.stderr)
                bar.update(1, failed=failed)
                continue
            entry.update(paper_index_entry(ps, result, out))
            entries.append(entry)
            if not quiet:
                for line in _headline(result):
                    bar.write(f'  {line}')
            bar.update(1, failed=failed)
    index = {'threshold': threshold, 'duration_s': duration, 'scenarios': entries}
    write_index(out, index)
    return index


def write_index(out_dir: str | pathlib.Path, index: dict) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``index.json`` and ``index.md`` of :func:`produce_paper_figures` into ``out_dir``."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'index.json').write_text(json.dumps(index, indent=2, allow_nan=False) + '\n')
    (out / 'index.md').write_text(index_markdown(index) + '\n')
    return out / 'index.json', out / 'index.md'


def paper_index_entry(ps: PaperScenario, result: AnalysisResult, out: pathlib.Path) -> dict:
    """The numbers of one analysed paper scenario for ``index.json`` (paths relative to ``out``)."""
    s = result.metrics.scalars
    return dict(
        final_graph_class=s['final_graph_class'],
        class_as_expected=s['final_graph_class'] == ps.expected_class and s['graph_classes_seen'] == [ps.expected_class],
        converged=s['converged'],
        formation_value_reference_start=s['formation_value_reference_start'],
        formation_value_reference_end=s['formation_value_reference_end'],
        formation_value_reference_ratio=s['formation_value_reference_ratio'],
        time_to_threshold_s=s['time_to_threshold_s'],
        final_formation_error_m=s['final_formation_error_m'],
        min_inter_robot_distance_m=s['min_inter_robot_distance_m'],
        max_tracking_error_m=s['max_tracking_error_all_m'],
        certificate_holds=(s['certificate'] or {}).get('holds'),
        certificate_came_true=(s['certificate'] or {}).get('came_true'),
        duration_s=s['duration_s'],
        figures=report_dict(result.arrays, result.metrics, result.figures, base=out)['figures'],
        summary=str(result.markdown_path.resolve().relative_to(pathlib.Path(out).resolve())),
    )


def index_markdown(index: dict) -> str:
    """``index.md``: one table row and the trajectory figure per scenario."""
    def f(v, spec):
        return 'n/a' if v is None else format(v, spec)

    duration = 'each scenario\'s duration' if index.get('duration_s') is None else f"{index['duration_s']:g} s each"
    lines = ["# The paper's figures, reproduced as graph runs", '',
             f"`formation figures` ran each scenario as a ROS 2 node graph ({duration}; run folder and bag in "
             f"`<scenario>/run/`) and analysed its bag (`formation analyze`); time to threshold: first time "
             f"F(x~_d) <= {index['threshold']:g} F(0) for the rest of the run.", '',
             '| scenario | paper | final class (expected) | F(x~_d) start -> end [m^4] | ratio | time to threshold '
             '| final pair error [m] | Sec. 3.1 certificate | summary |',
             '|---|---|---|---|---|---|---|---|---|']
    for e in index['scenarios']:
        if 'error' in e:
            lines.append(f"| {e['scenario']} | {e['figure']} | run failed: {e['error'].splitlines()[0]} |||||||")
            continue
        mark = '' if e['class_as_expected'] else ' **(unexpected)**'
        cert = 'n/a' if e['certificate_holds'] is None else (
            ('holds, came true' if e['certificate_came_true'] else 'holds, FAILED') if e['certificate_holds']
            else 'does not hold')
        ttt = f"{e['time_to_threshold_s']:.2f} s" if e['time_to_threshold_s'] is not None else 'not reached'
        lines.append(f"| {e['scenario']} | {e['figure']} | {e['final_graph_class']} ({e['expected_class']}){mark} | "
                     f"{f(e['formation_value_reference_start'], '.4g')} -> {f(e['formation_value_reference_end'], '.3g')} | "
                     f"{f(e['formation_value_reference_ratio'], '.2e')} | {ttt} | {f(e['final_formation_error_m'], '.3g')} | "
                     f"{cert} | [{e['summary']}]({e['summary']}) |")
    lines.append('')
    for e in index['scenarios']:
        if 'error' in e:
            continue
        lines += [f"## {e['scenario']}: {e['figure']}", '']
        for name in ('trajectories', 'formation_value', 'graph_class'):
            png = next((p for p in e['figures'].get(name, []) if p.endswith('.png')), None)
            if png:
                lines += [f'![{e["scenario"]} {name}]({png})', '']
    return '\n'.join(lines)


def run_figures(args: argparse.Namespace) -> int:
    """``formation figures``; returns 0 if every scenario ran, 1 if one failed, 2 for bad input."""
    if args.duration is not None and not args.duration > 0:
        print(f'formation figures: error: --duration must be > 0, got {args.duration}', file=sys.stderr)
        return 2
    try:
        index = produce_paper_figures(args.out_dir, duration=args.duration, quiet=args.quiet)
    except (AnalysisError, ScenarioError) as exc:
        print(f'formation figures: error: {exc}', file=sys.stderr)
        return 2
    out = pathlib.Path(args.out_dir)
    print(f'index: {out / "index.md"}')
    failed = [e['scenario'] for e in index['scenarios'] if 'error' in e]
    unexpected = [e['scenario'] for e in index['scenarios'] if 'error' not in e and not e['class_as_expected']]
    if unexpected:
        print(f'warning: class not as in the paper for {unexpected}', file=sys.stderr)
    return 1 if failed else 0


__all__ = ['ANALYSIS_STAGES', 'PAPER_SCENARIOS', 'AnalysisResult', 'PaperScenario', 'add_analyze_parser', 'add_figures_parser',
           'analyze_run', 'default_analysis_dir', 'index_markdown', 'markdown_summary', 'paper_index_entry',
           'produce_paper_figures', 'run_analyze', 'run_figures', 'write_index']
