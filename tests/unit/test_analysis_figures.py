"""Unit tests of the analysis figures and report, on synthetic RunArrays (batch simulator runs, no DDS).

The figure tests check what each figure shows: the lines' data against the metrics arrays, the
threshold and crossing lines, labels, panels, legend entries, colours, and that no two titles
overlap once the layout is drawn.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import pathlib

import matplotlib.colors as mcolors
import matplotlib.image as mimage
import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.patches import FancyArrowPatch

from formation_core.formation import regular_polygon_positions
from formation_core.scenario import scenario_from_dict
from formation_core.sensing import weak_components
from formation_core.simulate import classify_all, simulate
from formation_analysis import figures as FIG
from formation_analysis.arrays import from_simulation
from formation_analysis.pipeline import analyze_run, default_analysis_dir
from formation_coordinator.cli.figures import index_markdown
from formation_analysis.metrics import compute_metrics
from formation_analysis.report import (JSON_NAME, MARKDOWN_NAME, markdown_summary, read_report,
                                                   report_dict, write_report)
from formation_ros.codes import CLASS_COLOURS, CLASS_TITLES, class_label, component_colour

MIN_PNG_BYTES = 10_000        # a real plot, not an empty canvas
MIN_SVG_BYTES = 10_000
F_REF_LABEL = r'$F(\tilde{x}_d)$: references (recomputed)'
F_TRUE_LABEL = r'$F(\tilde{x})$: true positions (recomputed)'
F_REC_LABEL = r'$F(\tilde{x}_d)$ as recorded by the monitor'


def scenario(dimension: int = 2, ranges: float = 5.0, offset: float = 0.0, name: str = 'synthetic', robots: int = 6):
    """``robots`` around a polygon of side 1 (scaled 1.15); the second half shifted by ``offset`` in x [m]."""
    half = robots // 2
    start = (regular_polygon_positions(robots, 1.0) * 1.15
             + np.array([[0.1, -0.05]] * half + [[offset, 0.0]] * (robots - half)))
    if dimension == 3:
        start = np.hstack([start, 0.1 * np.arange(robots)[:, None]])
    return scenario_from_dict({
        'name': name, 'dimension': dimension, 'duration': 6.0,
        'robots': [{'id': i, 'initial_position': start[i].tolist(), 'sensing_range': ranges}
                   for i in range(robots)],
        'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all', 'weight': 1.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0] * dimension,
                            'direction': [1.0] + [0.0] * (dimension - 1)}, 'c0': 0.2},
        'reference': {'c': 0.1},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
        'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
    })


def batch_arrays(sc):
    return from_simulation(sc, simulate(sc))


@functools.lru_cache(maxsize=None)
def run(**kwargs):
    """``(arrays, metrics)`` of the batch run of ``scenario(**kwargs)``, simulated once per module."""
    arrays = batch_arrays(scenario(**kwargs))
    return arrays, compute_metrics(arrays)


DISCONNECTED = dict(ranges=2.6, offset=6.0)     # two triangles 6 m apart: 2 weak components throughout
CHANGING = dict(ranges=2.05)                    # weakly connected until 0.4 s, then global
WEAK = dict(ranges=1.3)                         # weakly connected throughout: the longest panel titles


def trajectory_axes(fig):
    """The trajectory figure's top axes and its snapshot panels (one subfigure each)."""
    top_fig, bottom_fig = fig.subfigs
    (top,) = top_fig.axes
    return top, list(bottom_fig.axes)


def overlapping_titles(fig) -> list[tuple[str, str]]:
    """Draw ``fig`` (layout and aspect applied) and return every pair of axes titles whose text boxes
    overlap, and every title that overlaps another axes' frame. Looks into subfigures too."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    axes = fig.findobj(Axes)
    titled = [(a, a.title.get_window_extent(renderer)) for a in axes if a.get_title()]
    assert titled
    bad = [(a.get_title(), b.get_title()) for (a, box_a), (b, box_b) in itertools.combinations(titled, 2)
           if box_a.overlaps(box_b)]
    bad += [(a.get_title(), f'axes frame of {b.get_title()!r}') for a, box in titled for b in axes
            if b is not a and box.overlaps(b.get_window_extent(renderer))]
    return bad


def class_of(adj: np.ndarray, arrays) -> str:
    """The class label of one sensing digraph ``(m, m)``, as the monitor names it."""
    return class_label(classify_all(adj[None], arrays.scenario.formation)[0])


def xy(line) -> np.ndarray:
    return np.column_stack([line.get_xdata(), line.get_ydata()]).astype(float)


def legend_texts(legend) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def has_colour(png: pathlib.Path, colour: str, min_pixels: int = 50) -> bool:
    """Whether the PNG shows at least ``min_pixels`` pixels of ``colour`` (within 2/255 per channel)."""
    img = mimage.imread(png)[..., :3]
    return int(np.sum(np.all(np.abs(img - np.array(mcolors.to_rgb(colour))) <= 2 / 255, axis=-1))) >= min_pixels


#: Each figure's title (as the SVG's text comment) and colours its PNG must show.
SHOWN = {
    'trajectories': ('synthetic: trajectories and formation snapshots', [FIG.robot_colour(r) for r in range(6)]),
    'formation_value': ('synthetic: formation function F of eq. (1)', ['#1f77b4', '#d62728']),
    'leader': ('synthetic: tracking errors (eq. 7-8) and the virtual leader (eq. 9)', ['#1f77b4']),
    'graph_class': ('synthetic: sensing-digraph class over time (monitor); final: global', [CLASS_COLOURS['global']]),
    'pair_errors': ('synthetic: distance error of each formation pair', []),       # lines too thin to count pixels
    'distances': ('synthetic: closest distance between two robots', ['#1f77b4']),
}


def assert_written(paths_by_name: dict, out: pathlib.Path) -> None:
    assert set(paths_by_name) == set(FIG.FIGURE_NAMES) == set(SHOWN)
    for name, paths in paths_by_name.items():
        png, svg = paths
        assert png == out / f'{name}.png' and svg == out / f'{name}.svg'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > MIN_PNG_BYTES, name
        assert b'<svg' in svg.read_bytes()[:2000] and svg.stat().st_size > MIN_SVG_BYTES, name
        title, colours = SHOWN[name]
        assert f'<!-- {title}' in svg.read_text(), (name, title)        # the file holds this figure
        for colour in colours:
            assert has_colour(png, colour), (name, colour)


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
def test_trajectory_figure_shows_paths_snapshots_and_digraphs(tmp_path, kind):
    arrays, metrics = run(**DISCONNECTED) if kind == 'disconnected_2d' else run(dimension=3)
    components = 2 if kind == 'disconnected_2d' else 1
    assert metrics.scalars['final_graph_class'] == ('disconnected' if kind == 'disconnected_2d' else 'global')
    fig = FIG.trajectory_figure(arrays, metrics)
    top, panels = trajectory_axes(fig)
    # Top: every robot's path is its x-y positions (the projection of a 3-D run), in its colour.
    for r in range(arrays.size):
        path = [ln for ln in top.lines if len(ln.get_xdata()) == len(arrays.time)
                and np.array_equal(xy(ln), arrays.positions[:, r, :2])]
        assert len(path) == 1 and path[0].get_color() == FIG.robot_colour(r), r
    # The leader's path p0(s0) over the travelled s0 range, dashed.
    s = np.linspace(np.nanmin(arrays.s0), np.nanmax(arrays.s0), 400)
    (lead,) = [ln for ln in top.lines if ln.get_linestyle() == '--']
    np.testing.assert_allclose(xy(lead), arrays.scenario.leader.path.position(s)[:, :2], rtol=0, atol=1e-12)
    # The virtual leader at each of the 4 snapshot times, marked and labelled with the time.
    times = FIG.default_snapshot_times(arrays.time)
    snaps = [int(np.argmin(np.abs(arrays.time - t))) for t in times]
    marks = np.array([xy(ln)[0] for ln in top.lines if ln.get_marker() == 'P'])
    np.testing.assert_allclose(marks, arrays.leader_position[snaps][:, :2], rtol=0, atol=1e-12)
    assert [t.get_text() for t in top.texts if t.get_text().startswith('t = ')] == [
        f't = {arrays.time[k]:.1f} s' for k in snaps]
    assert legend_texts(top.get_legend()) == [f'robot {i}' for i in arrays.ids] + [
        'leader path $p_0(s_0)$', 'virtual leader $x_0$ at a snapshot', 'formation pair (distance $a_{ij}$)']
    assert (top.get_xlabel(), top.get_ylabel()) == ('x [m] (world)', 'y [m] (world)')
    # Bottom: one panel per snapshot, with one arrow per sensed pair, coloured by its weak component.
    assert len(panels) == 4
    for panel, k in zip(panels, snaps):
        adj = arrays.adjacency[k]
        count, labels = weak_components(adj)
        assert count == components
        assert panel.get_title() == FIG.snapshot_title(arrays.time[k], class_of(adj, arrays), count)
        arrows = [p for p in panel.patches if isinstance(p, FancyArrowPatch)]
        assert len(arrows) == int(adj.sum()) > 0
        expected = sorted(component_colour(labels[i]) for i, j in zip(*np.nonzero(adj)))
        assert sorted(mcolors.to_hex(a.get_edgecolor()) for a in arrows) == expected
        assert panel.get_xlabel() == 'x [m]'
    assert panels[0].get_ylabel() == 'y [m]' and all(p.get_ylabel() == '' for p in panels[1:])
    (key,) = fig.legends
    assert legend_texts(key) == [f'weak component {c + 1}' for c in range(components)] + [
        'formation pair sensed both ways', 'formation pair not sensed both ways']
    png, svg = FIG.save_figure(fig, tmp_path, 'trajectories')
    assert png.stat().st_size > MIN_PNG_BYTES and svg.stat().st_size > MIN_SVG_BYTES


@pytest.mark.parametrize('kind, snapshots', [('disconnected', 1), ('disconnected', 2), ('disconnected', 4),
                                             ('disconnected', 7), ('disconnected', 12), ('weak', 4), ('weak', 7),
                                             ('3d', 5), ('14 robots', 6)])
def test_trajectory_titles_never_overlap(kind, snapshots):
    arrays, metrics = {'disconnected': lambda: run(**DISCONNECTED), 'weak': lambda: run(**WEAK),
                       '3d': lambda: run(dimension=3), '14 robots': lambda: run(robots=14, **DISCONNECTED)}[kind]()
    fig = FIG.trajectory_figure(arrays, metrics, FIG.default_snapshot_times(arrays.time, snapshots))
    assert len(fig.findobj(Axes)) == 1 + snapshots
    assert overlapping_titles(fig) == []


def test_titles_say_when_a_3d_run_is_projected():
    arrays = batch_arrays(scenario(dimension=3))
    metrics = compute_metrics(arrays)
    fig = FIG.trajectory_figure(arrays, metrics)
    titles = [ax.get_title() for ax in fig.findobj(Axes)]
    assert len(titles) == 5 and any('x-y projection' in t for t in titles), titles
    fig2 = FIG.trajectory_figure(batch_arrays(scenario()), None)
    titles2 = [ax.get_title() for ax in fig2.findobj(Axes)]
    assert len(titles2) == 5 and not any('projection' in t for t in titles2), titles2


def test_snapshot_panels_follow_the_chosen_times():
    arrays = batch_arrays(scenario())
    metrics = compute_metrics(arrays)
    np.testing.assert_allclose(FIG.default_snapshot_times(arrays.time), [0.0, 2.0, 4.0, 6.0], atol=1e-9)
    fig = FIG.trajectory_figure(arrays, metrics, snapshot_times=[0.0, 3.0])
    panel_titles = [ax.get_title() for ax in trajectory_axes(fig)[1]]
    assert panel_titles == ['t = 0.0 s\nglobal, 1 component', 't = 3.0 s\nglobal, 1 component']


def test_disconnected_snapshot_names_its_components():
    arrays = batch_arrays(scenario(ranges=2.6, offset=6.0))
    fig = FIG.trajectory_figure(arrays, compute_metrics(arrays), snapshot_times=[6.0])
    assert [ax.get_title() for ax in trajectory_axes(fig)[1]] == ['t = 6.0 s\ndisconnected, 2 components']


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
    f = metrics.formation_value_reference
    assert np.nanmax(f) < 1e-30                                                 # rounding noise at most
    fig = FIG.formation_value_figure(arrays, metrics)
    (ax,) = fig.axes
    assert ax.get_yscale() == 'log'
    if np.any(f > 0):         # noise (here: ~5e-32): drawn where positive, F = 0 left out; crossing at t = 0
        lines = {ln.get_label(): ln for ln in ax.lines}
        np.testing.assert_array_equal(lines[F_REF_LABEL].get_ydata(), np.where(f > 0, f, np.nan))
        (cross,) = [ln for ln in ax.lines if ln.get_label().startswith('below threshold')]
        np.testing.assert_array_equal(cross.get_xdata(), [0.0, 0.0])
        assert not ax.texts
    paths = FIG.save_figure(fig, tmp_path, 'f')
    assert all(p.stat().st_size > 1000 for p in paths)

    # F exactly 0 (or missing) throughout: no line, a log axis with a fixed range and a note saying so.
    zero = np.zeros_like(f)
    flat = dataclasses.replace(metrics, formation_value_reference=zero, formation_value_true=zero,
                               formation_value_reference_recorded=np.full(len(metrics.status_time), np.nan),
                               scalars={**metrics.scalars, 'formation_value_reference_start': 0.0})
    fig = FIG.formation_value_figure(arrays, flat)
    (ax,) = fig.axes
    assert len(ax.lines) == 0 and ax.get_legend() is None
    assert ax.get_yscale() == 'log' and ax.get_ylim() == (1e-12, 1.0)
    assert [t.get_text() for t in ax.texts] == ['F = 0 (or not recorded) throughout']
    paths = FIG.save_figure(fig, tmp_path, 'flat')
    assert all(p.stat().st_size > 1000 for p in paths)


def test_formation_value_figure_shows_F_the_threshold_and_its_crossing(written):
    arrays, metrics, _, _ = written
    fig = FIG.formation_value_figure(arrays, metrics)
    (ax,) = fig.axes
    lines = {ln.get_label(): ln for ln in ax.lines}
    f0 = metrics.scalars['formation_value_reference_start']
    level = metrics.threshold * f0
    ttt = metrics.scalars['time_to_threshold_s']
    threshold_label = f'threshold {metrics.threshold:g} F(0) = {level:.2g} m$^4$'
    assert list(lines) == [F_REF_LABEL, F_TRUE_LABEL, F_REC_LABEL, threshold_label,
                           f'below threshold from t = {ttt:.2f} s']
    assert legend_texts(ax.get_legend()) == list(lines)
    for label, t, f in [(F_REF_LABEL, metrics.time, metrics.formation_value_reference),
                        (F_TRUE_LABEL, metrics.time, metrics.formation_value_true),
                        (F_REC_LABEL, metrics.status_time, metrics.formation_value_reference_recorded)]:
        assert np.all(f > 0), label
        np.testing.assert_array_equal(lines[label].get_xdata(), t, err_msg=label)
        np.testing.assert_array_equal(lines[label].get_ydata(), f, err_msg=label)
    np.testing.assert_allclose(lines[threshold_label].get_ydata(), [level, level], rtol=1e-12)
    # The crossing line stands where F_ref first falls to the threshold line and stays below it.
    f = metrics.formation_value_reference
    first = int(np.flatnonzero(f > level)[-1]) + 1
    assert ttt == pytest.approx(metrics.time[first]) and 0.5 < ttt < 3.0
    np.testing.assert_allclose(lines[f'below threshold from t = {ttt:.2f} s'].get_xdata(), [ttt, ttt], rtol=1e-12)
    assert ax.get_yscale() == 'log' and ax.get_xlim() == (0.0, 6.0)
    assert ax.get_xlabel() == 'time since leader start t [s]'
    assert ax.get_ylabel() == 'formation function F [m$^4$] (log scale)'
    ratio = metrics.scalars['formation_value_reference_ratio']
    assert ax.get_title() == f'synthetic: formation function F of eq. (1); $F_{{end}} / F(0)$ = {ratio:.2e}'


def test_leader_figure_shows_every_tracking_error_rho_a_and_s0(written):
    arrays, metrics, _, _ = written
    fig = FIG.leader_figure(arrays, metrics)
    top, bottom = fig.axes
    tolerated = metrics.scalars['certificate']['tolerated_tracking_error_m']
    assert tolerated > 0
    assert [ln.get_label() for ln in top.lines] == [f'$\\rho_{{{i}}}$' for i in arrays.ids] + [
        r'$\rho_a = \sum_i \rho_i$ (eq. 8), as the leader summed it',
        f'$\\rho$ = {tolerated:.3g} m: Section 3.1 holds for every $\\rho_i \\leq \\rho$ (Cor. 2.1)']
    assert legend_texts(top.get_legend()) == [ln.get_label() for ln in top.lines]
    np.testing.assert_array_equal(top.lines[-1].get_ydata(), [tolerated, tolerated])   # the bound, dashed
    # With rho = the tolerated bound the certificate's smallest margin is 0: it is the largest rho that holds.
    cert = metrics.certificate
    assert float(cert.margin.min()) / 2.0 == pytest.approx(tolerated, abs=1e-12)
    for r in range(arrays.size):
        line = top.lines[r]
        assert line.get_color() == FIG.robot_colour(r)
        np.testing.assert_array_equal(xy(line), np.column_stack([metrics.time, metrics.tracking_error[:, r]]))
    np.testing.assert_array_equal(top.lines[-2].get_ydata(), metrics.rho_a)
    np.testing.assert_allclose(metrics.rho_a, metrics.tracking_error.sum(axis=1), rtol=1e-12)
    assert metrics.rho_a.max() > 0.1                                         # not a flat line at 0
    (s0,) = bottom.lines
    np.testing.assert_array_equal(xy(s0), np.column_stack([metrics.time, metrics.s0]))
    assert np.all(np.diff(metrics.s0) > 0)
    assert legend_texts(bottom.get_legend()) == ['$s_0$ (eq. 9)']
    assert bottom.get_legend().get_title().get_text() == '$c_0$ = 0.2 m/s, $\\alpha_0$ = 1 1/m'
    assert top.get_ylabel() == 'tracking error [m]'
    assert bottom.get_ylabel() == 'leader path parameter $s_0$ [path units]'
    assert bottom.get_xlabel() == 'time since leader start t [s]' and bottom.get_xlim() == (0.0, 6.0)


@pytest.mark.parametrize('kind', ['changing', 'disconnected'])
def test_graph_class_figure_shows_the_class_band_and_component_count(kind):
    arrays, metrics = run(**CHANGING) if kind == 'changing' else run(**DISCONNECTED)
    segments = {'changing': [(0.0, 0.4, 'weakly_connected'), (0.4, 6.0, 'global')],
                'disconnected': [(0.0, 6.0, 'disconnected')]}[kind]
    assert [(pytest.approx(t0), pytest.approx(t1), c) for t0, t1, c in metrics.class_segments] == segments
    fig = FIG.graph_class_figure(arrays, metrics)
    band, count = fig.axes
    assert len(band.collections) == len(segments)                      # one bar per class segment
    for bars, (t0, t1, label) in zip(band.collections, segments):
        (path,), (colour,) = bars.get_paths(), bars.get_facecolors()
        x = path.vertices[:, 0]
        assert (x.min(), x.max()) == (pytest.approx(t0), pytest.approx(t1)), label
        assert mcolors.to_hex(colour) == CLASS_COLOURS[label], label
    assert legend_texts(band.get_legend()) == [CLASS_TITLES[c] for _, _, c in segments]
    assert band.get_legend().get_title().get_text() == 'class (monitor)'
    final = segments[-1][2].replace('_', ' ')
    assert band.get_title() == f'synthetic: sensing-digraph class over time (monitor); final: {final}'
    (step,) = count.lines
    assert step.get_drawstyle() == 'steps-post'
    np.testing.assert_array_equal(xy(step), np.column_stack([metrics.graph_time, metrics.component_count]))
    assert set(metrics.component_count) == {2 if kind == 'disconnected' else 1}
    assert list(count.get_yticks()) == [1, 2] and count.get_ylim() == (0.5, 2.5)
    assert count.get_ylabel() == 'weak components\n(sensing digraph)'
    assert count.get_xlabel() == 'time since leader start t [s]'


def test_pair_error_figure_shows_one_signed_error_line_per_pair(written):
    arrays, metrics, _, _ = written
    fig = FIG.pair_error_figure(arrays, metrics)
    (ax,) = fig.axes
    pairs = [(int(arrays.ids[i]), int(arrays.ids[j])) for i, j in metrics.pairs]
    assert len(pairs) == 15
    *lines, zero = ax.lines
    assert [ln.get_label() for ln in lines] == [f'{i}-{j}' for i, j in pairs]
    for p, line in enumerate(lines):
        np.testing.assert_array_equal(xy(line), np.column_stack([metrics.time, metrics.pair_errors[:, p]]))
    assert metrics.pair_errors.min() < -0.01 and metrics.pair_errors.max() > 0.01    # signed: both sides of 0
    np.testing.assert_array_equal(zero.get_ydata(), [0.0, 0.0])
    assert legend_texts(ax.get_legend()) == [f'{i}-{j}' for i, j in pairs]
    assert ax.get_legend().get_title().get_text() == 'pair (robot ids)'
    err = metrics.scalars['final_formation_error_m']
    assert err == pytest.approx(np.max(np.abs(metrics.pair_errors[-1])))
    assert ax.get_title() == f'synthetic: distance error of each formation pair; final max |error| = {err:.3g} m'
    assert ax.get_xlabel() == 'time since leader start t [s]' and ax.get_ylabel() == r'$|x_i - x_j| - a_{ij}$ [m]'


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
    from formation_analysis.arrays import Completeness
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
    from formation_analysis.arrays import AnalysisError
    with pytest.raises(AnalysisError):
        analyze_run(tmp_path)


def test_the_distance_figure_draws_the_closest_pair_and_the_barriers_radius():
    """hexagon_swap with its barrier: the curve is the closest pair at every sample (its minimum
    the metrics' closest approach), D is drawn, and the metrics hold each robot's time held."""
    from formation_core.scenario import load_scenario

    sc = load_scenario(pathlib.Path(__file__).resolve().parents[2] / 'config' / 'hexagon_swap.yaml')
    arrays = batch_arrays(sc)
    metrics = compute_metrics(arrays)
    fig = FIG.distance_figure(arrays, metrics)
    (ax,) = fig.axes
    curve, radius = ax.lines
    assert np.min(curve.get_ydata()) == pytest.approx(metrics.scalars['min_inter_robot_distance_m'], rel=1e-12)
    assert set(radius.get_ydata()) == {sc.safety.radius}
    assert metrics.scalars['min_inter_robot_distance_m'] >= sc.safety.radius * (1 - 1e-6)
    held = metrics.scalars['safety_held_time_s']
    assert set(held) == {str(i) for i in sc.ids} and max(held.values()) > 0.0
