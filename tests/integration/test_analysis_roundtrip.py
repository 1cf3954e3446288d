"""Integration: record the paper's scenarios as lock-step graph runs, analyse their bags, compare with the batch simulator.

Each of the four scenarios runs once (module fixture, 25 s each). A lock-step run equals the batch
simulator to 1e-9 (graph_helpers.assert_lockstep_run_equals_batch), so its analysis must equal the
analysis of the batch's arrays to rounding; the tests read the class and the convergence from the
analysis of the bags, and check that summary.json and analysis.json agree.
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
from formation_analysis.arrays import from_simulation, load_run
from formation_coordinator.cli.analyze import add_analyze_parser, run_analyze
from formation_coordinator.cli.figures import PAPER_SCENARIOS
from formation_analysis.figures import FIGURE_NAMES
from formation_analysis.metrics import compute_metrics
from formation_coordinator.runner import RunOptions, run_scenario

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

pytestmark = pytest.mark.integration

DURATION_S = 25.0   # the triangle passes 1e-3 of F(0) after about 20 s
THRESHOLD = 1e-3
EXACT = 1e-9        # lock-step == batch [m, m^4]


@pytest.fixture(scope='module')
def paper_runs(tmp_path_factory):
    """``{name: (run_dir, arrays, metrics, summary)}`` of the four paper scenarios, each run once."""
    root = tmp_path_factory.mktemp('paper')
    runs = {}
    for ps in PAPER_SCENARIOS:
        name = ps.file.removesuffix('.yaml')
        run = root / name
        summary = run_scenario(CONFIG / ps.file, RunOptions(out_dir=run, duration=DURATION_S, quiet=True))
        assert processes_mentioning(str(run)) == []
        arrays = load_run(run)
        runs[name] = (run, arrays, compute_metrics(arrays, threshold=THRESHOLD), summary)
    return runs


@pytest.mark.parametrize('ps', PAPER_SCENARIOS, ids=lambda ps: ps.file.removesuffix('.yaml'))
def test_paper_scenarios_show_their_class_and_convergence(paper_runs, ps):
    run, arrays, metrics, summary = paper_runs[ps.file.removesuffix('.yaml')]
    scenario = load_scenario(run / 'scenario.yaml')
    assert_lockstep_run_equals_batch(scenario, run, DURATION_S, summary)
    s = metrics.scalars
    assert arrays.completeness.complete, arrays.completeness
    assert s['duration_s'] == pytest.approx(DURATION_S, abs=EXACT), s['duration_s']
    assert s['final_graph_class'] == s['final_graph_class_monitor'] == ps.expected_class, s['class_timeline']
    assert s['graph_classes_seen'] == [ps.expected_class], s['class_timeline']
    if ps.converges:
        assert s['formation_value_reference_ratio'] < THRESHOLD, s
        assert s['formation_value_true_ratio'] < THRESHOLD, s
        assert s['certificate']['holds'] and s['certificate']['came_true'], s['certificate']
    else:
        # The limited sensing keeps F well above zero (hexagon_weak: about half of F(0)).
        assert not s['converged'] and s['formation_value_reference_ratio'] > 0.1, s
        assert not s['certificate']['holds']
    expected_components = 2 if ps.expected_class == 'disconnected' else 1
    assert s['weak_component_count_final'] == expected_components
    # The monitor's published F is F of the recorded references at each of its instants, exactly.
    for key in ('recorded_formation_value_reference_agreement', 'recorded_formation_value_true_agreement'):
        agreement = s[key]
        assert agreement['samples'] >= DURATION_S * scenario.rates.monitor_hz, agreement
        assert agreement['max_abs_error'] <= EXACT, (key, agreement)


@pytest.mark.parametrize('ps', PAPER_SCENARIOS, ids=lambda ps: ps.file.removesuffix('.yaml'))
def test_analysis_of_the_bag_equals_the_analysis_of_the_batch(paper_runs, ps):
    """Stage 1 (bag -> arrays) and stage 2 (metrics) give the batch simulator's numbers."""
    run, arrays, metrics, _ = paper_runs[ps.file.removesuffix('.yaml')]
    scenario = load_scenario(run / 'scenario.yaml')
    batch = simulate(scenario, duration=DURATION_S)
    expected = from_simulation(scenario, batch)
    np.testing.assert_array_equal(arrays.time, expected.time)
    for key in ('positions', 'references', 'positions_tilde', 'references_tilde', 's0'):
        np.testing.assert_allclose(getattr(arrays, key), getattr(expected, key), rtol=0, atol=EXACT, err_msg=key)
    s, b = metrics.scalars, compute_metrics(expected, threshold=THRESHOLD).scalars
    for key in ('formation_value_reference_start', 'formation_value_reference_end', 'formation_value_true_end',
                's0_end', 'final_formation_error_m', 'min_inter_robot_distance_m'):
        assert s[key] == pytest.approx(b[key], rel=1e-9, abs=EXACT), (key, s[key], b[key])
    np.testing.assert_allclose(list(s['final_pair_distances_m'].values()),
                               pair_distances(batch.positions[-1], scenario.formation), atol=EXACT)
    assert s['final_graph_class'] == b['final_graph_class'] == batch.final_class.label
    assert s['converged'] == b['converged'] == ps.converges
    if ps.converges:
        assert s['time_to_threshold_s'] == pytest.approx(b['time_to_threshold_s'], abs=EXACT)


def test_analyze_command_writes_figures_and_reports_a_truncated_bag(paper_runs, tmp_path, capsys):
    run, arrays, metrics, summary = paper_runs['triangle']
    parser = argparse.ArgumentParser()
    add_analyze_parser(parser.add_subparsers(dest='command'))

    assert run_analyze(parser.parse_args(['analyze', str(run)])) == 0
    out = run / 'analysis'
    for name in FIGURE_NAMES:
        assert (out / f'{name}.png').stat().st_size > 10_000 and (out / f'{name}.svg').stat().st_size > 10_000
    report = json.loads((out / 'analysis.json').read_text())
    assert report['metrics']['final_graph_class'] == 'global'
    assert report['metrics']['formation_value_reference_end'] == metrics.scalars['formation_value_reference_end']
    # summary.json (the runner) and analysis.json (`formation analyze`) report one run alike.
    on_disk = json.loads((run / 'summary.json').read_text())
    assert on_disk == summary
    m = report['metrics']
    for key, metric in (('formation_value_start', 'formation_value_reference_start'),
                        ('formation_value_end', 'formation_value_reference_end'),
                        ('formation_value_true_end', 'formation_value_true_end'), ('s0_end', 's0_end'),
                        ('final_graph_class', 'final_graph_class'), ('end_time_s', 'duration_s')):
        assert on_disk[key] == m[metric], (key, on_disk[key], m[metric])
    assert on_disk['class_timeline'] == [[a, label] for a, _, label in m['class_timeline'] if label != 'unknown']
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
