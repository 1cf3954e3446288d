"""``formation sweep SPEC.yaml --out DIR [--workers N]``: a parameter sweep on the batch simulator.

Runs :func:`formation_core.sweep.run_sweep` (parallel, resumable, deterministic; ROS-free) with a
progress bar on stderr, then draws the phase diagram from the table it wrote:

    DIR/results.csv          one row per case (columns: formation_core.sweep.COLUMNS)
    DIR/sweep_spec.json      the resolved spec and its fingerprint (resuming checks it)
    DIR/phase_diagram.png    final class over (delta / formation size, initial spread), one panel
    DIR/phase_diagram.svg    per law side by side (one row per scenario and range profile), with
                             Section 3.1's guarantee region hatched

Wired into ``formation_coordinator.cli`` with :func:`add_sweep_parser` and :func:`run_sweep`.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from typing import TextIO

import numpy as np

# Class colours, in GraphClass order (global, weakly_connected, disconnected).
CLASS_COLOURS = ('#2e7d32', '#f9a825', '#c62828')
CLASS_NAMES = ('global', 'weakly connected', 'disconnected')


def add_sweep_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        'sweep', help='sweep range, spread, formation and law on the batch simulator; table + phase diagram',
        description='Run a sweep spec (config/README.md, "Sweep specs") on the ROS-free batch simulator, in '
                    'parallel; write DIR/results.csv and DIR/phase_diagram.png/.svg. Rerunning with the same '
                    'DIR skips the cases already in the table.')
    p.add_argument('spec', help='sweep spec YAML (a path, or a file of config/)')
    p.add_argument('--out', required=True, help='output folder (created; reused to resume)')
    p.add_argument('--workers', type=int, default=None, help='worker processes (default: every CPU)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    p.add_argument('--no-figure', action='store_true', help='write the table only')
    p.set_defaults(handler=run_sweep)
    return p


class ProgressBar:
    """``\\r[####....] 37/120 cases, 12 s elapsed, ETA 20 s`` on a terminal; a plain line every
    ``period`` seconds (and at the end) otherwise."""

    def __init__(self, stream: TextIO = sys.stderr, width: int = 30, period: float = 10.0) -> None:
        self.stream, self.width, self.period = stream, width, period
        self.tty = bool(getattr(stream, 'isatty', lambda: False)())
        self._last = -np.inf

    def line(self, done: int, total: int, skipped: int, elapsed: float) -> str:
        filled = int(round(self.width * done / total)) if total else self.width
        ran = done - skipped
        eta = (total - done) * elapsed / ran if ran > 0 else float('nan')
        eta_text = '?' if np.isnan(eta) else f'{eta:.0f} s'
        extra = f' ({skipped} from an earlier run)' if skipped else ''
        return (f'[{"#" * filled}{"." * (self.width - filled)}] {done}/{total} cases{extra}, '
                f'{elapsed:.0f} s elapsed, ETA {eta_text}')

    def __call__(self, done: int, total: int, skipped: int, elapsed: float) -> None:
        now = time.monotonic()
        final = done >= total
        if self.tty:
            self.stream.write('\r' + self.line(done, total, skipped, elapsed) + ('\n' if final else ''))
        elif final or now - self._last >= self.period:
            self.stream.write(self.line(done, total, skipped, elapsed) + '\n')
        else:
            return
        self._last = now
        self.stream.flush()


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted grid values (midpoints; the outer cells mirror their neighbours)."""
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5]) if v[0] == 0 else np.array([0.5 * v[0], 1.5 * v[0]])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def plot_phase_diagram(spec, rows, out_base: pathlib.Path) -> list[pathlib.Path]:
    """Draw the phase diagram of a sweep's rows; write ``out_base`` .png and .svg; return the paths.

    Grid sampling: each cell is coloured by the final class most seeds reached (a dot marks a
    cell where the seeds disagree); hatching marks cells where Section 3.1's condition held at
    the start for every seed (the gradient law's guarantee; drawn on every panel as the same
    starts are used). Random sampling: one marker per case, circled where the condition held.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch, Rectangle

    from formation_core.sweep import CLASS_LABELS, phase_grid

    panels = [(s, p) for s, _ in spec.scenarios for p, _ in spec.profiles]
    laws = [name for name, _ in spec.laws]
    fig, axes = plt.subplots(len(panels), len(laws), figsize=(4.6 * len(laws), 3.9 * len(panels)),
                             squeeze=False, sharex=True, sharey=True)
    cmap = ListedColormap(CLASS_COLOURS)
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    for row, (scenario, profile) in enumerate(panels):
        for col, law in enumerate(laws):
            ax = axes[row, col]
            law_type = next((r['law_type'] for r in rows if r['law'] == law), '')
            ax.set_title(f'{scenario}, {profile} ranges: {law} ({law_type})', fontsize=9)
            if spec.sampling == 'grid':
                g = phase_grid(rows, scenario, profile, law)
                if g.counts.size == 0:
                    continue
                xe, ye = _edges(g.delta_over_size), _edges(g.spread)
                ax.pcolormesh(xe, ye, np.ma.masked_less(g.final_class, 0), cmap=cmap, norm=norm,
                              edgecolors='white', linewidth=0.5)
                for iy in range(len(g.spread)):
                    for ix in range(len(g.delta_over_size)):
                        if g.certificate_all[iy, ix]:
                            ax.add_patch(Rectangle((xe[ix], ye[iy]), xe[ix + 1] - xe[ix], ye[iy + 1] - ye[iy],
                                                   fill=False, hatch='///', edgecolor='black', linewidth=0.0))
                        if 0 < g.agreement[iy, ix] < 1:
                            ax.plot(g.delta_over_size[ix], g.spread[iy], '.', color='black', markersize=3)
                ax.set_xlim(xe[0], xe[-1])
                ax.set_ylim(ye[0], ye[-1])
            else:
                sel = [r for r in rows if r['scenario'] == scenario and r['profile'] == profile and r['law'] == law]
                x = np.array([float(r['delta_over_size']) for r in sel])
                y = np.array([float(r['spread']) for r in sel])
                c = np.array([CLASS_LABELS.index(r['final_class']) for r in sel])
                cert = np.array([r['certificate_holds'] == 'true' for r in sel], dtype=bool)
                ax.scatter(x, y, c=[CLASS_COLOURS[k] for k in c], s=14)
                ax.scatter(x[cert], y[cert], facecolors='none', edgecolors='black', s=40, linewidths=0.8)
            if row == len(panels) - 1:
                ax.set_xlabel('sensing range delta / formation size')
            if col == 0:
                ax.set_ylabel('initial spread (start noise std / size)')
    handles = [Patch(facecolor=c, label=n) for c, n in zip(CLASS_COLOURS, CLASS_NAMES)]
    if spec.sampling == 'grid':
        handles.append(Patch(facecolor='white', edgecolor='black', hatch='///',
                             label='Sec. 3.1 condition held (every seed)'))
    else:
        handles.append(Patch(facecolor='white', edgecolor='black', label='circled: Sec. 3.1 condition held'))
    fig.legend(handles=handles, loc='lower center', ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f'{spec.name}: final sensing class ({spec.seeds} seed{"s" if spec.seeds > 1 else ""} per '
                 f'{"cell" if spec.sampling == "grid" else "sample"})', fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    paths = [out_base.with_suffix('.png'), out_base.with_suffix('.svg')]
    fig.savefig(paths[0], dpi=130)
    fig.savefig(paths[1], metadata={'Date': None})
    plt.close(fig)
    return paths


def run_sweep(args) -> int:
    """The ``sweep`` subcommand: run (or resume) the sweep, print a summary, draw the figure."""
    from formation_core.sweep import class_counts, load_sweep_spec
    from formation_core.sweep import run_sweep as run

    from .cli import resolve_scenario
    spec_path = resolve_scenario(args.spec)
    spec = load_sweep_spec(spec_path)
    out = pathlib.Path(args.out)
    progress = None if args.no_progress else ProgressBar()
    try:
        report = run(spec, out, workers=args.workers, progress=progress)
    except KeyboardInterrupt:
        print(f'\n[formation sweep] interrupted: finished cases are in {out / "results.csv"}; rerun to resume',
              file=sys.stderr)
        return 130
    print(f'sweep {spec.name}: {len(report.rows)} cases ({report.ran} run now, {report.skipped} already in the '
          f'table) in {report.elapsed_s:.1f} s')
    for law, counts in class_counts(report.rows).items():
        print(f'  {law:>12}: ' + ', '.join(f'{k} {v}' for k, v in counts.items()))
    held = [r for r in report.rows if r['certificate_holds'] == 'true']
    print(f'  Sec. 3.1 condition held in {len(held)} cases')
    print(f'table: {report.path}')
    if not args.no_figure:
        for path in plot_phase_diagram(spec, report.rows, out / 'phase_diagram'):
            print(f'figure: {path}')
    return 0
