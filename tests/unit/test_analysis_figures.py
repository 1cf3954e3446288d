"""Unit tests of the analysis figures and report, on synthetic RunArrays (batch simulator runs, no DDS)."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from formation_core.formation import regular_polygon_positions
from formation_core.scenario import scenario_from_dict
from formation_core.simulate import simulate
from formation_coordinator.analysis import figures as FIG
from formation_coordinator.analysis.arrays import from_simulation
from formation_coordinator.analysis.pipeline import analyze_run, default_analysis_dir
from formation_coordinator.cli.figures import index_markdown
from formation_coordinator.analysis.metrics import compute_metrics
from formation_coordinator.analysis.report import (JSON_NAME, MARKDOWN_NAME, markdown_summary, read_report,
                                                   report_dict, write_report)

MIN_PNG_BYTES = 10_000        # a real plot, not an empty canvas
MIN_SVG_BYTES = 10_000


def scenario(dimension: int = 2, ranges: float = 5.0, offset: float = 0.0, name: str = 'synthetic'):
    start = regular_polygon_positions(6, 1.0) * 1.15 + np.array([[0.1, -0.05]] * 3 + [[offset, 0.0]] * 3)
    if dimension == 3:
        start = np.hstack([start, 0.1 * np.arange(6)[:, None]])
    return scenario_from_dict({
        'name': name, 'dimension': dimension, 'duration': 6.0,
        'robots': [{'id': i, 'initial_position': start[i].tolist(), 'sensing_range': ranges} for i in range(6)],
        'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all', 'weight': 1.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0] * dimension,
                            'direction': [1.0] + [0.0] * (dimension - 1)}, 'c0': 0.2},
        'reference': {'c': 0.1},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
    })


def batch_arrays(sc):
    return from_simulation(sc, simulate(sc))


def assert_written(paths_by_name: dict, out: pathlib.Path) -> None:
    assert set(paths_by_name) == set(FIG.FIGURE_NAMES)
    for name, paths in paths_by_name.items():
        png, svg = paths
        assert png == out / f'{name}.png' and svg == out / f'{name}.svg'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > MIN_PNG_BYTES, name
        assert b'<svg' in svg.read_bytes()[:2000] and svg.stat().st_size > MIN_SVG_BYTES, name


@pytest.fixture(scope='module')
def written(tmp_path_factory):
    """One synthetic run's figures and report, written once for the tests of this module."""
    out = tmp_path_factory.mktemp('analysis')
    arrays = batch_arrays(scenario())
    metrics = compute_metrics(arrays)
    figs = FIG.write_figures(arrays, metrics, out)
    return arrays, metrics, figs, out


def test_every_figure_is_written_as_png_and_svg(written):
    arrays, metrics, figs, out = written
    assert metrics.scalars['final_graph_class'] == 'global'
    assert_written(figs, out)


@pytest.mark.parametrize('kind', ['disconnected_2d', 'global_3d'])
def test_trajectory_figure_of_other_runs_is_written(tmp_path, kind):
    sc = scenario(ranges=2.6, offset=6.0) if kind == 'disconnected_2d' else scenario(dimension=3)
    arrays = batch_arrays(sc)
    metrics = compute_metrics(arrays)
    assert metrics.scalars['final_graph_class'] == ('disconnected' if kind == 'disconnected_2d' else 'global')
    png, svg = FIG.save_figure(FIG.trajectory_figure(arrays, metrics), tmp_path, 'trajectories')
    assert png.stat().st_size > MIN_PNG_BYTES and svg.stat().st_size > MIN_SVG_BYTES


def test_titles_say_when_a_3d_run_is_projected():
    arrays = batch_arrays(scenario(dimension=3))
    metrics = compute_metrics(arrays)
    fig = FIG.trajectory_figure(arrays, metrics)
    titles = [ax.get_title() for ax in fig.axes]
    assert any('x-y projection' in t for t in titles), titles
    fig2 = FIG.trajectory_figure(batch_arrays(scenario()), None)
    assert not any('projection' in ax.get_title() for ax in fig2.axes)


def test_snapshot_panels_follow_the_chosen_times():
    arrays = batch_arrays(scenario())
    metrics = compute_metrics(arrays)
    np.testing.assert_allclose(FIG.default_snapshot_times(arrays.time), [0.0, 2.0, 4.0, 6.0], atol=1e-9)
    fig = FIG.trajectory_figure(arrays, metrics, snapshot_times=[0.0, 3.0])
    panel_titles = [ax.get_title() for ax in fig.axes[1:]]
    assert panel_titles == ['t = 0.0 s: global, 1 component', 't = 3.0 s: global, 1 component']


def test_disconnected_snapshot_names_its_components():
    arrays = batch_arrays(scenario(ranges=2.6, offset=6.0))
    fig = FIG.trajectory_figure(arrays, compute_metrics(arrays), snapshot_times=[6.0])
    assert fig.axes[1].get_title() == 't = 6.0 s: disconnected, 2 components'


def test_zero_F_draws_without_log_scale_warnings(tmp_path):
    # An exact hexagon from the start: F is rounding noise or 0; pytest turns any warning into an error.
    sc = scenario_from_dict({
        'name': 'exact', 'dimension': 2, 'duration': 1.0,
        'robots': [{'id': i, 'initial_position': p.tolist(), 'sensing_range': 5.0}
                   for i, p in enumerate(regular_polygon_positions(6, 1.0))],
        'formation': {'shape': 'regular_polygon', 'side': 1.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]}, 'c0': 0.1},
        'reference': {'c': 0.1}, 'robot_model': {'type': 'perfect'},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0}})
    arrays = batch_arrays(sc)
    metrics = compute_metrics(arrays)
    assert metrics.scalars['time_to_threshold_s'] == 0.0
    paths = FIG.save_figure(FIG.formation_value_figure(arrays, metrics), tmp_path, 'f')
    assert all(p.stat().st_size > 1000 for p in paths)


def test_report_json_round_trips_and_markdown_links_the_figures(written):
    arrays, metrics, figs, tmp_path = written
    json_path, md_path = write_report(arrays, metrics, tmp_path, figs)
    assert json_path == tmp_path / JSON_NAME and md_path == tmp_path / MARKDOWN_NAME
    back = read_report(json_path)
    assert back == json.loads(json.dumps(report_dict(arrays, metrics, figs, base=tmp_path)))
    assert back['metrics'] == metrics.scalars                 # every value is plain JSON already
    assert back['figures']['trajectories'] == ['trajectories.png', 'trajectories.svg']
    s = back['metrics']
    for key in ('formation_value_reference_start', 'formation_value_reference_end', 'time_to_threshold_s',
                'final_formation_error_m', 'final_graph_class', 'certificate', 'min_inter_robot_distance_m',
                'max_tracking_error_m', 'class_timeline', 's0_end', 'completeness'):
        assert key in s, key
    assert s['final_graph_class'] == 'global' and s['converged'] is True
    md = md_path.read_text()
    assert md == markdown_summary(back) + '\n'
    for name in FIG.FIGURE_NAMES:
        assert f'({name}.png)' in md and f'({name}.svg)' in md
    assert f"{s['formation_value_reference_start']:.4g}" in md
    (tmp_path / 'other.json').write_text('{"format": "x"}')
    with pytest.raises(ValueError, match='not a formation-analysis'):
        read_report(tmp_path / 'other.json')


def test_report_of_an_incomplete_run_says_so(tmp_path):
    from formation_coordinator.analysis.arrays import Completeness
    arrays = batch_arrays(scenario())
    lost = Completeness(closed_properly=False, metadata_present=True, footer_present=False,
                        messages_read={'/formation/status': 10}, messages_in_metadata={'/formation/status': 12},
                        missing={'/formation/status': 2}, recorded_span_s=1.0, leader_started=True,
                        notes=('the MCAP file has no summary/footer',))
    object.__setattr__(arrays, 'completeness', lost)
    metrics = compute_metrics(arrays)
    _, md = write_report(arrays, metrics, tmp_path)
    text = md.read_text()
    assert 'Incomplete bag' in text and '/formation/status 10/12' in text


def test_index_markdown_lists_every_scenario():
    entry = {'scenario': 'triangle', 'figure': 'Figure 1', 'final_graph_class': 'global', 'expected_class': 'global',
             'class_as_expected': True, 'formation_value_reference_start': 0.69, 'formation_value_reference_end': 1e-5,
             'formation_value_reference_ratio': 1.4e-5, 'time_to_threshold_s': 3.1, 'final_formation_error_m': 0.002,
             'certificate_holds': True, 'certificate_came_true': True, 'summary': 'triangle/summary.md',
             'figures': {'trajectories': ['triangle/trajectories.png', 'triangle/trajectories.svg']}}
    failed = {'scenario': 'hexagon_weak', 'figure': 'Figure 2 (b)', 'error': 'graph did not come up\nlog'}
    text = index_markdown({'threshold': 1e-3, 'duration_s': None, 'scenarios': [entry, failed]})
    assert '| triangle | Figure 1 | global (global) |' in text
    assert '![triangle trajectories](triangle/trajectories.png)' in text
    assert 'run failed: graph did not come up' in text


def test_default_analysis_dir(tmp_path):
    run = tmp_path / 'run'
    (run / 'bag').mkdir(parents=True)
    (run / 'scenario.yaml').write_text('x')
    assert default_analysis_dir(run) == run / 'analysis'
    assert default_analysis_dir(run / 'bag') == run / 'analysis'
    loose = tmp_path / 'loose_bag'
    loose.mkdir()
    assert default_analysis_dir(loose) == tmp_path / 'loose_bag_analysis'


def test_analyze_run_rejects_a_folder_that_is_not_a_run(tmp_path):
    from formation_coordinator.analysis.arrays import AnalysisError
    with pytest.raises(AnalysisError):
        analyze_run(tmp_path)
