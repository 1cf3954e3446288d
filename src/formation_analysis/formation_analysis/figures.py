"""Stage 3 of the analysis: figures (matplotlib, Agg, no pyplot state), each as PNG and SVG.

* :func:`trajectory_figure`: the paths in the plane with the leader's path, formation snapshots
  (robots as markers, formation pairs as thin lines) and, below, the sensing digraph at the same
  instants (arrows i -> j: i senses j, coloured by weak component), as the paper's Figures 1-2
  (two subfigures: ``fig.subfigs[0]`` holds the top axes, ``fig.subfigs[1]`` the panels);
* :func:`formation_value_figure`: F(t) of references and true positions on a log scale;
* :func:`leader_figure`: rho_a(t) (with each rho_i) and s0(t);
* :func:`graph_class_figure`: the class band over time and the weak component count;
* :func:`pair_error_figure`: |x_i - x_j| - a_ij over time for every formation pair.

3-D runs are drawn as their x-y projection, and their titles say so. The functions only read
:class:`~.arrays.RunArrays` and :class:`~.metrics.RunMetrics`; :func:`write_figures` saves all.
"""

from __future__ import annotations

import pathlib

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch
from matplotlib.textpath import text_to_path

from formation_core.sensing import weak_components

from .arrays import RunArrays, hold_indices
from formation_core.simulate import classify_all
from formation_ros.codes import CLASS_COLOURS, CLASS_TITLES, COMPONENT_COLOURS, class_label, component_colour

from .metrics import RunMetrics
FIGURE_NAMES = ('trajectories', 'formation_value', 'leader', 'graph_class', 'pair_errors', 'distances')
#: Only for a run in a physics world (its bag holds /formation/world).
WORLD_FIGURE = 'world'


def robot_colour(k: int) -> str:
    """The colour of robot index k, the same in every figure."""
    palette = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f',
               '#bcbd22', '#17becf')
    return palette[k % len(palette)]


def _projection_note(arrays: RunArrays) -> str:
    return ' (x-y projection of a 3-D run)' if arrays.dimension == 3 else ''


def default_snapshot_times(time: np.ndarray, count: int = 4) -> np.ndarray:
    """``count`` instants evenly spread over the run: start, 1/3, 2/3 and end by default [s]."""
    t = np.asarray(time, dtype=float)
    if not len(t):
        return np.zeros(0)
    return np.linspace(max(t[0], 0.0), t[-1], count)


def _grid_index(arrays: RunArrays, t: float) -> int:
    """The grid sample held at ``t`` (the first one before the grid starts)."""
    return int(np.clip(hold_indices(arrays.time, [t])[0], 0, len(arrays.time) - 1))


def _graph_index(arrays: RunArrays, t: float) -> int | None:
    """The sensing-graph message held at ``t`` (the first complete one if ``t`` precedes them all)."""
    if not len(arrays.graph_time):
        return None
    k = int(hold_indices(arrays.graph_time, [t])[0])
    complete = np.flatnonzero(arrays.graph_complete)
    if k < 0 or not arrays.graph_complete[k]:
        later = complete[complete >= max(k, 0)]
        k = int(later[0]) if later.size else max(k, 0)
    return k


def _finite_rows(x: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(x), axis=-1)


def _draw_snapshot(ax, arrays: RunArrays, k: int, *, alpha: float = 1.0, label_ids: bool = False,
                   sensed: np.ndarray | None = None) -> None:
    """Robots (markers) and formation pairs (thin lines) at grid sample k.

    ``sensed`` ``(m, m)`` bool: draw pairs not sensed both ways dotted (default: all solid).
    """
    x = arrays.positions[k][:, :2]
    pairs = arrays.scenario.formation.active_pairs()
    line_alpha = (0.8 if len(pairs) <= 6 else 0.4) * alpha
    for i, j in pairs:
        if np.all(np.isfinite(x[[i, j]])):
            mutual = sensed is None or (sensed[i, j] and sensed[j, i])
            ax.plot(x[[i, j], 0], x[[i, j], 1], color='0.35' if mutual else '0.55', lw=0.7 if mutual else 0.9,
                    ls='-' if mutual else ':', alpha=line_alpha if mutual else 0.9, zorder=2)
    for r in range(arrays.size):
        if np.all(np.isfinite(x[r])):
            ax.plot(*x[r], 'o', ms=7, color=robot_colour(r), mec='k', mew=0.6, alpha=alpha, zorder=4)
            if label_ids:
                ax.annotate(str(int(arrays.ids[r])), x[r], xytext=(5, 5), textcoords='offset points',
                            fontsize=8, fontweight='bold', zorder=5)


def _time_label_positions(anchors: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Stack labels vertically where their anchors ``(K, 2)`` [m] would make them overlap.

    Returns the number of label rows each label is lifted by, ``(K,)``.
    """
    lift = np.zeros(len(anchors), dtype=int)
    for k in range(len(anchors)):
        while any(abs(anchors[k, 0] - anchors[j, 0]) < 0.09 * span[0] and lift[j] == lift[k] for j in range(k)):
            lift[k] += 1
    return lift


PANEL_TITLE_SIZE = 9.0     # [pt] the snapshot panels' titles
PANEL_MIN_WIDTH = 3.1      # [in] figure width per snapshot panel, at least
PANEL_TITLE_GAP = 0.4      # [in] at least this much wider per panel than its widest title line
LEGEND_MAX_ROBOTS = 12     # more robots: one legend entry for all of them, not one each


def _text_width_in(text: str, size: float) -> float:
    """Width of the widest line of ``text`` set at ``size`` pt in the default font [in] (no renderer needed)."""
    prop = FontProperties(size=size)
    widths = [text_to_path.get_text_width_height_descent(line, prop, ismath=False)[0] for line in text.split('\n')]
    return max(widths) / 72.0


def snapshot_title(time_s: float, label: str | None, count: int = 0) -> str:
    """A snapshot panel's title: the time on the first line, class and component count on the second."""
    if label is None:
        return f't = {time_s:.1f} s\nno sensing graph recorded'
    return f't = {time_s:.1f} s\n{label.replace("_", " ")}, {count} component{"s" if count != 1 else ""}'


def trajectory_figure(arrays: RunArrays, metrics: RunMetrics | None = None,
                      snapshot_times: np.ndarray | None = None) -> Figure:
    """Figure (a): trajectories, the leader's path, formation snapshots and sensing digraphs.

    Top: every robot's path, the leader's path p0(s0) over the travelled range, and the formation
    at each snapshot time (later = more opaque; the virtual leader x0 marked and labelled with
    the time). Bottom: one panel per snapshot with the sensing digraph: arrows i -> j (i senses j)
    coloured by weak component, formation pairs solid when sensed both ways, dotted otherwise.

    Layout: the two rows are separate subfigures (``fig.subfigs``), so the top legend takes no
    width from the panels; a panel's title is two short lines (:func:`snapshot_title`), and each
    panel gets at least the widest title line plus :data:`PANEL_TITLE_GAP` of figure width, so
    neighbouring titles never overlap, however many snapshots or robots.
    """
    times = default_snapshot_times(arrays.time) if snapshot_times is None else np.asarray(snapshot_times, float)
    n_snap = max(len(times), 1)
    sc = arrays.scenario
    snaps = [_grid_index(arrays, t) for t in times]

    # The panels' contents first: their titles set the figure's width.
    panels = []
    for t, k in zip(times, snaps):
        g = _graph_index(arrays, t)
        adj = arrays.adjacency[g] if g is not None else None
        if adj is not None:
            count, labels = weak_components(adj)
            title = snapshot_title(arrays.time[k], class_label(classify_all(adj[None], sc.formation)[0]), count)
        else:
            count, labels, title = 0, None, snapshot_title(arrays.time[k], None)
        panels.append((k, adj, count, labels, title))
    widest = max((_text_width_in(p[4], PANEL_TITLE_SIZE) for p in panels), default=0.0)
    width = max(12.0, 0.9 + n_snap * max(PANEL_MIN_WIDTH, widest + PANEL_TITLE_GAP))
    fig = Figure(figsize=(width, 9.5), layout='constrained')
    top_fig, bottom_fig = fig.subfigures(2, 1, height_ratios=(1.5, 1.0))
    ax = top_fig.add_subplot()

    s_ok = arrays.s0[np.isfinite(arrays.s0)]
    if s_ok.size:
        s = np.linspace(s_ok.min(), s_ok.max(), 400)
        p = np.asarray(sc.leader.path.position(s))[:, :2]
        ax.plot(p[:, 0], p[:, 1], '--', color='k', lw=1.2, zorder=1)
    for r in range(arrays.size):
        x = arrays.positions[:, r, :2]
        ok = _finite_rows(x)
        ax.plot(x[ok, 0], x[ok, 1], '-', color=robot_colour(r), lw=1.3, zorder=3)
    for n, k in enumerate(snaps):
        _draw_snapshot(ax, arrays, k, alpha=0.4 + 0.6 * (n + 1) / n_snap, label_ids=(n == 0))
    # The virtual leader at each snapshot, labelled with the time (stacked where they would overlap).
    x0s = np.array([arrays.leader_position[k][:2] for k in snaps]).reshape(-1, 2)
    finite = _finite_rows(x0s)
    all_pts = arrays.positions[..., :2].reshape(-1, 2)
    all_pts = all_pts[_finite_rows(all_pts)]
    span = np.ptp(all_pts, axis=0) if all_pts.size else np.ones(2)
    lift = _time_label_positions(np.where(finite[:, None], x0s, 0.0), np.maximum(span, 1e-9))
    for n, k in enumerate(snaps):
        if finite[n]:
            ax.plot(*x0s[n], 'P', color='k', ms=8, zorder=5)
            ax.annotate(f't = {arrays.time[k]:.1f} s', x0s[n], xytext=(0, -14 - 15 * lift[n]),
                        textcoords='offset points', ha='center', va='top', fontsize=8.5,
                        bbox=dict(boxstyle='round,pad=0.2', fc='white', ec='0.6', alpha=0.85), zorder=6)
    if arrays.size <= LEGEND_MAX_ROBOTS:
        handles = [Line2D([], [], color=robot_colour(r), marker='o', mec='k', lw=1.3, label=f'robot {int(i)}')
                   for r, i in enumerate(arrays.ids)]
    else:       # one entry per robot would be taller than the figure (and the palette repeats anyway)
        handles = [Line2D([], [], color=robot_colour(0), marker='o', mec='k', lw=1.3,
                          label=f'{arrays.size} robots (ids at the first snapshot)')]
    handles += [Line2D([], [], ls='--', color='k', label='leader path $p_0(s_0)$'),
                Line2D([], [], ls='', marker='P', color='k', ms=8, label='virtual leader $x_0$ at a snapshot'),
                Line2D([], [], color='0.35', lw=0.7, label='formation pair (distance $a_{ij}$)')]
    ax.legend(handles=handles, loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x [m] (world)')
    ax.set_ylabel('y [m] (world)')
    ax.grid(True, alpha=0.3)
    cls = metrics.scalars.get('final_graph_class') if metrics is not None else None
    ax.set_title(f'{sc.name}: trajectories and formation snapshots (later = darker){_projection_note(arrays)}'
                 + (f'; final class: {cls.replace("_", " ")}' if cls else ''))

    most = 1
    subs = bottom_fig.subplots(1, n_snap, squeeze=False)[0]
    for n, (sub, (k, adj, count, labels, title)) in enumerate(zip(subs, panels)):
        x = arrays.positions[k][:, :2]
        _draw_snapshot(sub, arrays, k, label_ids=True, sensed=adj)
        if adj is not None:
            most = max(most, count)
            for i, j in zip(*np.nonzero(adj)):
                if np.all(np.isfinite(x[[i, j]])):
                    sub.add_patch(FancyArrowPatch(
                        x[i], x[j], arrowstyle='-|>', mutation_scale=9, lw=0.9, shrinkA=6, shrinkB=6,
                        connectionstyle='arc3,rad=0.12', color=component_colour(labels[i]),
                        alpha=0.8, zorder=3))
        sub.set_title(title, fontsize=PANEL_TITLE_SIZE)
        pts = x[_finite_rows(x)]
        if pts.size:
            half = 0.6 * max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 1.0)
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            sub.set_xlim(c[0] - half, c[0] + half)
            sub.set_ylim(c[1] - half, c[1] + half)
        sub.set_aspect('equal', adjustable='box')
        sub.set_xlabel('x [m]')
        if n == 0:
            sub.set_ylabel('y [m]')
        sub.grid(True, alpha=0.3)
        sub.tick_params(labelsize=8)
    keys = [Line2D([], [], color=COMPONENT_COLOURS[c], lw=1.2, marker='>', ms=5, label=f'weak component {c + 1}')
            for c in range(min(most, len(COMPONENT_COLOURS)))]
    keys += [Line2D([], [], color='0.35', lw=0.7, label='formation pair sensed both ways'),
             Line2D([], [], color='0.55', lw=0.9, ls=':', label='formation pair not sensed both ways')]
    fig.legend(handles=keys, loc='outside lower center', ncol=min(len(keys), 5), fontsize=8, frameon=False,
               title='sensing digraph: arrow i -> j means robot i senses robot j; arrows coloured by weak component',
               title_fontsize=8)
    return fig


def _positive(values: np.ndarray) -> np.ndarray:
    v = np.array(values, dtype=float)
    v[~(v > 0)] = np.nan
    return v


def formation_value_figure(arrays: RunArrays, metrics: RunMetrics) -> Figure:
    """Figure (b): F(t) of the references and of the true positions, log scale."""
    fig = Figure(figsize=(9.0, 5.0), layout='constrained')
    ax = fig.add_subplot()
    t = metrics.time
    f_ref, f_true = _positive(metrics.formation_value_reference), _positive(metrics.formation_value_true)
    rec = _positive(metrics.formation_value_reference_recorded)
    plotted = False
    if np.any(np.isfinite(f_ref)):
        ax.plot(t, f_ref, color='#1f77b4', lw=1.8, label=r'$F(\tilde{x}_d)$: references (recomputed)')
        plotted = True
    if np.any(np.isfinite(f_true)):
        ax.plot(t, f_true, color='#d62728', lw=1.1, ls='--', label=r'$F(\tilde{x})$: true positions (recomputed)')
        plotted = True
    if np.any(np.isfinite(rec)):
        ax.plot(metrics.status_time, rec, '.', color='k', ms=2.5, label=r'$F(\tilde{x}_d)$ as recorded by the monitor')
        plotted = True
    sc = metrics.scalars
    f0 = sc.get('formation_value_reference_start')
    if f0:
        level = metrics.threshold * f0
        ax.axhline(level, color='0.4', ls=':', lw=1.0, label=f'threshold {metrics.threshold:g} F(0) = {level:.2g} m$^4$')
        ttt = sc.get('time_to_threshold_s')
        if ttt is not None:
            ax.axvline(ttt, color='#2ca02c', ls='-.', lw=1.0, label=f'below threshold from t = {ttt:.2f} s')
    if plotted:
        ax.set_yscale('log')
    else:
        ax.set_yscale('log')
        ax.set_ylim(1e-12, 1.0)
        ax.text(0.5, 0.5, 'F = 0 (or not recorded) throughout', transform=ax.transAxes, ha='center', va='center')
    if len(t):
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel('time since leader start t [s]')
    ax.set_ylabel('formation function F [m$^4$] (log scale)')
    ratio = sc.get('formation_value_reference_ratio')
    ax.set_title(f'{arrays.scenario.name}: formation function F of eq. (1)'
                 + (f'; $F_{{end}} / F(0)$ = {ratio:.2e}' if ratio is not None else '') + _projection_note(arrays))
    ax.grid(True, which='both', alpha=0.3)
    if ax.get_legend_handles_labels()[0]:         # nothing to list when F is 0 or missing throughout
        ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return fig


def leader_figure(arrays: RunArrays, metrics: RunMetrics) -> Figure:
    """Figure (c): rho_a(t) of eq. (8) with each rho_i, and s0(t) of eq. (9)."""
    fig = Figure(figsize=(9.0, 6.0), layout='constrained')
    top, bottom = fig.subplots(2, 1, sharex=True)
    t = metrics.time
    for r, i in enumerate(arrays.ids):
        top.plot(t, metrics.tracking_error[:, r], color=robot_colour(r), lw=0.8, alpha=0.8, label=f'$\\rho_{{{int(i)}}}$')
    top.plot(t, metrics.rho_a, color='k', lw=1.6, label=r'$\rho_a = \sum_i \rho_i$ (eq. 8), as the leader summed it')
    cert = metrics.scalars.get('certificate') or {}
    tolerated = cert.get('tolerated_tracking_error_m')
    if tolerated is not None and tolerated > 0:
        top.axhline(tolerated, color='#d62728', lw=1.0, ls='--',
                    label=f'$\\rho$ = {tolerated:.3g} m: Section 3.1 holds for every $\\rho_i \\leq \\rho$ (Cor. 2.1)')
    top.set_ylabel('tracking error [m]')
    top.set_title(f'{arrays.scenario.name}: tracking errors (eq. 7-8) and the virtual leader (eq. 9){_projection_note(arrays)}')
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    bottom.plot(t, metrics.s0, color='#1f77b4', lw=1.6, label='$s_0$ (eq. 9)')
    c0 = arrays.scenario.leader.c0
    bottom.set_ylabel('leader path parameter $s_0$ [path units]')
    bottom.set_xlabel('time since leader start t [s]')
    bottom.grid(True, alpha=0.3)
    bottom.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, title=f'$c_0$ = {c0:g} m/s, $\\alpha_0$ = {arrays.scenario.leader.alpha0:g} 1/m',
                  title_fontsize=8)
    if len(t):
        bottom.set_xlim(t[0], t[-1])
    return fig


def graph_class_figure(arrays: RunArrays, metrics: RunMetrics) -> Figure:
    """Figure (d): the recorded class as a colour band, and the weak component count."""
    fig = Figure(figsize=(9.0, 4.2), layout='constrained')
    band, count = fig.subplots(2, 1, sharex=True, height_ratios=(1.0, 1.6))
    seen = []
    for t0, t1, label in metrics.class_segments:
        band.broken_barh([(t0, max(t1 - t0, 1e-9))], (0, 1), facecolors=CLASS_COLOURS.get(label, 'k'))
        if label not in seen:
            seen.append(label)
    band.set_yticks([])
    band.set_ylim(0, 1)
    band.legend(handles=[Patch(color=CLASS_COLOURS.get(s, 'k'), label=CLASS_TITLES.get(s, s)) for s in seen],
                loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, title='class (monitor)',
                title_fontsize=8)
    final = metrics.scalars.get('final_graph_class')
    band.set_title(f'{arrays.scenario.name}: sensing-digraph class over time (monitor)'
                   + (f'; final: {final.replace("_", " ")}' if final else '') + _projection_note(arrays))
    ok = arrays.graph_complete
    if np.any(ok):
        count.step(metrics.graph_time[ok], metrics.component_count[ok], where='post', color='k', lw=1.4)
    count.set_ylabel('weak components\n(sensing digraph)')
    count.set_xlabel('time since leader start t [s]')
    top = int(max(2, metrics.component_count[ok].max() if np.any(ok) else 1))
    count.set_ylim(0.5, top + 0.5)
    count.set_yticks(range(1, top + 1))
    count.grid(True, alpha=0.3)
    if len(metrics.time):
        count.set_xlim(metrics.time[0], metrics.time[-1])
    return fig


def pair_error_figure(arrays: RunArrays, metrics: RunMetrics) -> Figure:
    """Per-pair distance errors |x_i - x_j| - a_ij over time (true positions)."""
    fig = Figure(figsize=(9.0, 4.8), layout='constrained')
    ax = fig.add_subplot()
    ids = arrays.ids
    many = len(metrics.pairs) > 20
    palette = matplotlib.colormaps['tab20'].colors if len(metrics.pairs) > 10 else matplotlib.colormaps['tab10'].colors
    for p, (i, j) in enumerate(metrics.pairs):
        ax.plot(metrics.time, metrics.pair_errors[:, p], lw=0.9, color=palette[p % len(palette)],
                label=None if many else f'{int(ids[i])}-{int(ids[j])}')
    ax.axhline(0.0, color='k', lw=0.8)
    ax.set_xlabel('time since leader start t [s]')
    ax.set_ylabel(r'$|x_i - x_j| - a_{ij}$ [m]')
    err = metrics.scalars.get('final_formation_error_m')
    ax.set_title(f'{arrays.scenario.name}: distance error of each formation pair'
                 + (f'; final max |error| = {err:.3g} m' if err is not None else '') + _projection_note(arrays))
    ax.grid(True, alpha=0.3)
    if not many and len(metrics.pairs):
        ax.legend(fontsize=8, ncol=2 if len(metrics.pairs) > 8 else 1, title='pair (robot ids)', title_fontsize=8,
                  loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    elif many:
        ax.text(0.99, 0.97, f'{len(metrics.pairs)} pairs', transform=ax.transAxes, ha='right', va='top', fontsize=8)
    if len(metrics.time):
        ax.set_xlim(metrics.time[0], metrics.time[-1])
    return fig


def closest_distances(positions: np.ndarray) -> np.ndarray:
    """``(T,)`` the smallest |x_i - x_j| over the robot pairs at each sample [m] (NaN: a robot unknown)."""
    x = np.asarray(positions, dtype=float)
    m = x.shape[1]
    if m < 2:
        return np.full(x.shape[0], np.nan)
    i, j = np.triu_indices(m, 1)
    return np.min(np.linalg.norm(x[:, i] - x[:, j], axis=-1), axis=1)


def distance_figure(arrays: RunArrays, metrics: RunMetrics) -> Figure:
    """The closest two robots' distance over time (true positions), with the collision barrier's D."""
    fig = Figure(figsize=(9.0, 4.2), layout='constrained')
    ax = fig.add_subplot()
    d = closest_distances(arrays.positions)
    ax.plot(arrays.time, d, lw=1.2, color='#1f77b4', label='closest pair |x_i - x_j|')
    safety = arrays.scenario.safety
    if safety is not None:
        ax.axhline(safety.radius, color='#d62728', lw=1.2, ls='--', label=f'barrier radius D = {safety.radius:g} m')
    s = metrics.scalars
    closest = s.get('min_inter_robot_distance_m')
    title = f'{arrays.scenario.name}: closest distance between two robots'
    if closest is not None:
        pair = s.get('min_inter_robot_distance_pair')
        title += f'; min {closest:.3g} m (robots {pair[0]}-{pair[1]} at {s["min_inter_robot_distance_time_s"]:.2f} s)'
    ax.set_title(title + _projection_note(arrays))
    ax.set_xlabel('time since leader start t [s]')
    ax.set_ylabel('closest distance [m]')
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='upper right')
    if len(arrays.time):
        ax.set_xlim(arrays.time[0], arrays.time[-1])
    return fig


def world_series(arrays: RunArrays) -> dict[str, np.ndarray] | None:
    """The physics world's periods of the run's bag (``/formation/world``): ``time`` [s from the
    start], ``contacts`` (robot pairs touching) and ``saturated`` (robots with a motor at its limit)
    per period; None for a run without a world."""
    if arrays.scenario.world is None:
        return None
    from formation_bag import read_bag
    from formation_ros.names import WORLD_STATUS
    rows = [((m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec - arrays.start_stamp_ns) * 1e-9,
             len(m.msg.contact_first), len(m.msg.saturated_ids))
            for m in read_bag(arrays.bag_path, topics=[WORLD_STATUS])]
    arr = np.array(rows, dtype=float).reshape(-1, 3)
    return {'time': arr[:, 0], 'contacts': arr[:, 1], 'saturated': arr[:, 2]}


def world_figure(arrays: RunArrays, series: dict[str, np.ndarray]) -> Figure:
    """The bodies in the physics world: robot pairs touching and robots with a motor at its torque
    (or force) limit, per control period."""
    fig = Figure(figsize=(9.0, 4.8), layout='constrained')
    top, bottom = fig.subplots(2, 1, sharex=True)
    t = series['time']
    dt = 1.0 / arrays.scenario.rates.control_hz
    top.step(t, series['contacts'], where='post', color='#d62728', lw=1.2)
    top.set_ylabel('robot pairs touching')
    top.set_title(f'{arrays.scenario.name}: bodies in the physics world; {int(np.count_nonzero(series["contacts"]))} '
                  f'periods with a contact, motors at their limit {float(series["saturated"].sum() * dt):.3g} '
                  'robot-seconds')
    bottom.step(t, series['saturated'], where='post', color='#1f77b4', lw=1.2)
    bottom.set_ylabel('robots at a motor limit')
    bottom.set_xlabel('time since leader start t [s]')
    for ax, values in ((top, series['contacts']), (bottom, series['saturated'])):
        ax.grid(True, alpha=0.3)
        ax.set_ylim(-0.1, max(1.0, float(values.max(initial=0.0))) + 0.5)
    if len(t):
        bottom.set_xlim(min(t[0], 0.0), t[-1])
    return fig


def save_figure(fig: Figure, out_dir: str | pathlib.Path, stem: str, dpi: int = 130) -> list[pathlib.Path]:
    """Write ``stem.png`` and ``stem.svg`` into ``out_dir``; returns the paths."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f'{stem}.png', out / f'{stem}.svg']
    fig.savefig(paths[0], dpi=dpi, bbox_inches='tight')
    fig.savefig(paths[1], bbox_inches='tight')
    return paths


def write_figures(arrays: RunArrays, metrics: RunMetrics, out_dir: str | pathlib.Path,
                  snapshot_times: np.ndarray | None = None) -> dict[str, list[pathlib.Path]]:
    """All figures of a run into ``out_dir``: ``{name: [png, svg]}`` for the names of :data:`FIGURE_NAMES`
    (and :data:`WORLD_FIGURE` for a run in a physics world)."""
    makers = {
        'trajectories': lambda: trajectory_figure(arrays, metrics, snapshot_times),
        'formation_value': lambda: formation_value_figure(arrays, metrics),
        'leader': lambda: leader_figure(arrays, metrics),
        'graph_class': lambda: graph_class_figure(arrays, metrics),
        'pair_errors': lambda: pair_error_figure(arrays, metrics),
        'distances': lambda: distance_figure(arrays, metrics),
    }
    series = world_series(arrays)
    if series is not None and len(series['time']):
        makers[WORLD_FIGURE] = lambda: world_figure(arrays, series)
    return {name: save_figure(make(), out_dir, name) for name, make in makers.items()}
