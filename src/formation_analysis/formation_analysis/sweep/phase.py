"""Phase diagrams of a sweep: outcomes aggregated over the (delta / size, spread) grid, and the figure.

:func:`phase_grid` and :func:`class_counts` are numpy on the table's rows (failed cases left
out); :func:`plot_phase_diagram` draws them with matplotlib (imported when drawing: it is heavy).
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formation_core.sensing import GraphClass
from formation_ros import codes

CLASS_LABELS = tuple(c.label for c in GraphClass)
# Class colours and legend texts, in GraphClass order (global, weakly_connected, disconnected).
CLASS_COLOURS = tuple(codes.CLASS_COLOURS[label] for label in CLASS_LABELS)
CLASS_NAMES = tuple(codes.CLASS_TITLES[label] for label in CLASS_LABELS)


def _ran(rows: Sequence[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if not r.get('error')]


@dataclass(frozen=True, eq=False)
class PhaseGrid:
    """One law's outcomes over the (delta / size, spread) grid of one scenario and profile.

    Attributes:
        delta_over_size: ``(nx,)`` sorted grid values [1]. spread: ``(ny,)`` sorted grid values [1].
        final_class: ``(ny, nx)`` int, the most frequent final class over the seeds (ties: the
            worse class); -1 where no case ran.
        agreement: ``(ny, nx)`` fraction of seeds in that class.
        certificate_all: ``(ny, nx)`` bool, Section 3.1's condition held for every seed.
        counts: ``(ny, nx)`` cases per cell.
    """

    delta_over_size: np.ndarray
    spread: np.ndarray
    final_class: np.ndarray
    agreement: np.ndarray
    certificate_all: np.ndarray
    counts: np.ndarray


def phase_grid(rows: Sequence[dict[str, str]], scenario: str, profile: str, law: str) -> PhaseGrid:
    """Aggregate grid-sampled rows of one (scenario, profile, law) into a :class:`PhaseGrid`
    (failed cases left out)."""
    sel = [r for r in _ran(rows) if r['scenario'] == scenario and r['profile'] == profile and r['law'] == law]
    xs = np.array(sorted({float(r['delta_over_size']) for r in sel}))
    ys = np.array(sorted({float(r['spread']) for r in sel}))
    shape = (len(ys), len(xs))
    votes = np.zeros(shape + (len(CLASS_LABELS),), dtype=np.int64)
    cert_all = np.ones(shape, dtype=bool)
    for r in sel:
        iy = int(np.searchsorted(ys, float(r['spread'])))
        ix = int(np.searchsorted(xs, float(r['delta_over_size'])))
        votes[iy, ix, CLASS_LABELS.index(r['final_class'])] += 1
        cert_all[iy, ix] &= r['certificate_holds'] == 'true'
    counts = votes.sum(axis=2)
    # argmax over reversed classes: a tie goes to the worse (higher) class.
    worst_first = votes[:, :, ::-1]
    cls = len(CLASS_LABELS) - 1 - np.argmax(worst_first, axis=2)
    agreement = np.divide(votes.max(axis=2), counts, out=np.zeros(shape), where=counts > 0)
    return PhaseGrid(delta_over_size=xs, spread=ys, final_class=np.where(counts > 0, cls, -1),
                     agreement=agreement, certificate_all=cert_all & (counts > 0), counts=counts)


def class_counts(rows: Sequence[dict[str, str]]) -> dict[str, dict[str, int]]:
    """``{law: {final class label: cases}}`` over a table (failed cases left out)."""
    out: dict[str, dict[str, int]] = {}
    for r in _ran(rows):
        per = out.setdefault(r['law'], {label: 0 for label in CLASS_LABELS})
        per[r['final_class']] += 1
    return out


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
    import matplotlib                          # lazy: the table needs no plotting library
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch, Rectangle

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
                sel = [r for r in _ran(rows) if r['scenario'] == scenario and r['profile'] == profile and r['law'] == law]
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
