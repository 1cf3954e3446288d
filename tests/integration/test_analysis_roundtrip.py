"""Integration: record the paper's scenarios as graph runs, analyse their bags, compare with the batch simulator.

Each of the four scenarios runs once (module fixture, 15 s each); the tests read the class and
the convergence from the analysis of the bags, not from the runner's summary.
"""

from __future__ import annotations

import argparse
import json
import shutil

import numpy as np
import pytest

from formation_core.formation import pair_distances
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_coordinator.analysis.arrays import from_simulation, load_run
from formation_coordinator.cli.analyze import add_analyze_parser, run_analyze
from formation_coordinator.cli.figures import PAPER_SCENARIOS
from formation_coordinator.analysis.figures import FIGURE_NAMES
from formation_coordinator.analysis.metrics import compute_metrics
from formation_coordinator.runner import RunOptions, run_scenario

from .graph_helpers import CONFIG, processes_mentioning

pytestmark = pytest.mark.integration

DURATION_S = 25.0   # long enough for the triangle to pass 1e-3 of F(0) on a loaded 2-core machine
THRESHOLD = 1e-3
# The graph runs on wall time with asynchronous nodes, the batch simulator in lock-step: final
# pair distances agree to within this [m].
SHAPE_TOLERANCE_M = 0.02


@pytest.fixture(scope='module')
def paper_runs(tmp_path_factory):
    """``{name: (run_dir, arrays, metrics)}`` of the four paper scenarios, each run once."""
    root = tmp_path_factory.mktemp('paper')
    runs = {}
    for ps in PAPER_SCENARIOS:
        name = ps.file.removesuffix('.yaml')
        run = root / name
        run_scenario(CONFIG / ps.file, RunOptions(out_dir=run, duration=DURATION_S, quiet=True))
        assert processes_mentioning(str(run)) == []
        arrays = load_run(run)
        runs[name] = (run, arrays, compute_metrics(arrays, threshold=THRESHOLD))
    return runs


@pytest.mark.parametrize('ps', PAPER_SCENARIOS, ids=lambda ps: ps.file.removesuffix('.yaml'))
def test_paper_scenarios_show_their_class_and_convergence(paper_runs, ps):
    _, arrays, metrics = paper_runs[ps.file.removesuffix('.yaml')]
    s = metrics.scalars
    assert arrays.completeness.complete, arrays.completeness
    assert s['duration_s'] > DURATION_S - 1.0, s['duration_s']
    assert s['final_graph_class'] == ps.expected_class, s['class_timeline']
    assert s['graph_classes_seen'] == [ps.expected_class], s['class_timeline']
    assert s['final_graph_class_from_sensing_graph'] == ps.expected_class
    if ps.converges:
        # F at the end: the median over the last 2 s (a node late by a tick or two makes the
        # asynchronous graph's F spike for a moment; the last sample may be such a spike).
        assert s['formation_value_reference_ratio_median'] < THRESHOLD, s
        assert s['formation_value_true_ratio_median'] < THRESHOLD, s
        assert s['certificate']['holds'] and s['certificate']['came_true'], s['certificate']
        assert s['final_formation_error_m'] < SHAPE_TOLERANCE_M
    else:
        # The limited sensing keeps F well above zero (hexagon_weak: about half of F(0)).
        assert not s['converged'] and s['formation_value_reference_ratio_median'] > 0.1, s
        assert not s['certificate']['holds']
    expected_components = 2 if ps.expected_class == 'disconnected' else 1
    assert s['weak_component_count_final'] == expected_components
    # The monitor's recorded F is F of the recorded references (typically; where the bag lost
    # statuses the monitor had, the recomputation holds older ones).
    assert s['recorded_formation_value_reference_agreement']['median_error_over_scale'] < 1e-2


def test_triangle_round_trip_matches_the_batch_simulator(paper_runs):
    run, arrays, metrics = paper_runs['triangle']
    scenario = load_scenario(run / 'scenario.yaml')
    batch = simulate(scenario, duration=float(arrays.time[-1]))
    batch_metrics = compute_metrics(from_simulation(scenario, batch), threshold=THRESHOLD)
    s, b = metrics.scalars, batch_metrics.scalars
    # Both start on the scenario's initial positions (the robots wait for the leader).
    np.testing.assert_allclose(arrays.positions[0], scenario.initial_positions, atol=1e-9)
    assert s['formation_value_reference_start'] == pytest.approx(b['formation_value_reference_start'], rel=1e-9)
    graph_final = np.array(list(s['final_pair_distances_m'].values()))
    np.testing.assert_allclose(graph_final, pair_distances(batch.positions[-1], scenario.formation),
                               atol=SHAPE_TOLERANCE_M)
    for metric in (s, b):
        assert metric['formation_value_reference_ratio_median'] < THRESHOLD
        assert metric['formation_value_true_ratio_median'] < THRESHOLD
    assert b['formation_value_reference_ratio'] < THRESHOLD and b['converged']
    assert s['final_graph_class'] == b['final_graph_class'] == batch.final_class.label == 'global'
    assert s['min_inter_robot_distance_m'] > 0.5


def test_analyze_command_writes_figures_and_reports_a_truncated_bag(paper_runs, tmp_path, capsys):
    run, arrays, metrics = paper_runs['triangle']
    parser = argparse.ArgumentParser()
    add_analyze_parser(parser.add_subparsers(dest='command'))

    assert run_analyze(parser.parse_args(['analyze', str(run)])) == 0
    out = run / 'analysis'
    for name in FIGURE_NAMES:
        assert (out / f'{name}.png').stat().st_size > 10_000 and (out / f'{name}.svg').stat().st_size > 10_000
    report = json.loads((out / 'analysis.json').read_text())
    assert report['metrics']['final_graph_class'] == 'global'
    assert report['metrics']['formation_value_reference_end'] == pytest.approx(
        metrics.scalars['formation_value_reference_end'])
    assert '(trajectories.png)' in (out / 'summary.md').read_text()
    assert 'final class: global' in capsys.readouterr().out

    # The bag as a recorder killed mid-run leaves it: the MCAP cut in half, no footer.
    cut = tmp_path / 'cut_bag'
    shutil.copytree(run / 'bag', cut)
    mcap = next(cut.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    truncated = load_run(cut, scenario=run / 'scenario.yaml')
    comp = truncated.completeness
    assert not comp.complete and not comp.footer_present and comp.metadata_present
    assert sum(comp.missing.values()) > 0.3 * sum(comp.messages_in_metadata.values())
    assert truncated.time[-1] > 1.0 and truncated.time[-1] < arrays.time[-1] - 1.0
    np.testing.assert_allclose(truncated.positions[0], arrays.positions[0])

    assert run_analyze(parser.parse_args(['analyze', str(cut), '--scenario', str(run / 'scenario.yaml'),
                                          '--out', str(tmp_path / 'cut_analysis'), '--threshold', '1e-2'])) == 0
    printed = capsys.readouterr().out
    assert 'warning: incomplete bag' in printed
    cut_report = json.loads((tmp_path / 'cut_analysis' / 'analysis.json').read_text())
    assert cut_report['metrics']['completeness']['complete'] is False
    assert cut_report['metrics']['threshold'] == 1e-2
    assert 'Incomplete bag' in (tmp_path / 'cut_analysis' / 'summary.md').read_text()

    assert run_analyze(parser.parse_args(['analyze', str(cut)])) == 2     # no scenario beside a loose bag
    assert 'pass the scenario file' in capsys.readouterr().err
