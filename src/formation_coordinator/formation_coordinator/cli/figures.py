"""``formation figures OUT_DIR [--duration S] [--quiet]``: the paper's Figures 1 and 2 (a-c) as graph runs, analysed.

Runs the paper's four scenarios as graph runs (:func:`formation_coordinator.runner.run_scenario`),
analyses each into ``OUT_DIR/<scenario>/`` (the run folder itself in ``OUT_DIR/<scenario>/run/``)
and writes ``OUT_DIR/index.md`` and ``OUT_DIR/index.json``. Progress scenario by scenario (with
failures) on stderr. Exit code 0 if every scenario ran, 1 if one failed, 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from dataclasses import dataclass

from formation_analysis.arrays import AnalysisError
from formation_analysis.pipeline import AnalysisResult, analyze_run, headline
from formation_analysis.report import report_dict
from formation_bag import BagError
from formation_core.scenario import ScenarioError

from ..progress import progress
from .. import runner
from ..runner import RunFailed, RunOptions
from ..scenario_files import resolve_scenario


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


def add_figures_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``figures`` to ``subparsers``."""
    p = subparsers.add_parser('figures', help="run the paper's four scenarios and write their figures",
                              description="Runs config/triangle.yaml (Figure 1) and hexagon_global / hexagon_weak / "
                                          "hexagon_disconnected.yaml (Figure 2 a, b, c) as graph runs and analyses "
                                          'each into OUT_DIR/<scenario>/, with OUT_DIR/index.md.')
    p.add_argument('out_dir', metavar='OUT_DIR')
    p.add_argument('--duration', type=float, help="run length of each scenario [s] (default: each scenario's)")
    p.add_argument('--quiet', '-q', action='store_true', help='no progress and no per-scenario lines')
    p.set_defaults(handler=run_figures)
    return p


def _scenario_path(file: str, config_dir: pathlib.Path | None) -> pathlib.Path:
    return resolve_scenario(file) if config_dir is None else pathlib.Path(config_dir) / file


def produce_paper_figures(out_dir: str | pathlib.Path, duration: float | None = None,
                          config_dir: str | pathlib.Path | None = None, threshold: float = 1e-3,
                          quiet: bool = False) -> dict:
    """Run and analyse the four paper scenarios into ``out_dir``; returns the index (also ``index.json``).

    A scenario whose graph run fails is listed with its error; the others still run. Progress:
    scenario by scenario (:func:`~formation_coordinator.progress.progress`; off with ``quiet``);
    under a terminal's bar the runner's own lines are left out (they would break the bar).
    """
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
                runner.run_scenario(paths[ps.file], RunOptions(out_dir=folder / 'run', duration=duration,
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
                for line in headline(result):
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
