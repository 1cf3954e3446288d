"""Stage 4 of the analysis: the machine-readable summary (JSON) and the human one (Markdown).

Both are written beside the figures: ``analysis.json`` holds every number of
:attr:`RunMetrics.scalars` (strict JSON: NaN and infinity become null) plus where the run came
from and which figure files belong to it; ``summary.md`` gives the headline numbers and links to
the figures (relative links, so the folder can be moved).
"""

from __future__ import annotations

import json
import pathlib

from .arrays import RunArrays
from .metrics import RunMetrics

REPORT_FORMAT = 'formation-analysis/1'
JSON_NAME = 'analysis.json'
MARKDOWN_NAME = 'summary.md'


def report_dict(arrays: RunArrays, metrics: RunMetrics,
                figures: dict[str, list[pathlib.Path]] | None = None, base: pathlib.Path | None = None) -> dict:
    """The JSON summary as a dict: ``{'format', 'bag', 'scenario', 'metrics', 'figures'}``.

    Figure paths are relative to ``base`` when given (the report's folder).
    """
    def rel(p: pathlib.Path) -> str:
        p = pathlib.Path(p)
        if base is not None:
            try:
                return str(p.resolve().relative_to(pathlib.Path(base).resolve()))
            except ValueError:
                pass
        return str(p)

    return {
        'format': REPORT_FORMAT,
        'bag': str(arrays.bag_path),
        'scenario': arrays.scenario.name,
        'metrics': metrics.scalars,
        'figures': {name: [rel(p) for p in paths] for name, paths in (figures or {}).items()},
    }


def write_json(report: dict, path: str | pathlib.Path) -> pathlib.Path:
    """Write ``report`` as strict JSON (raises ValueError on NaN/inf, which :func:`compute_metrics` never emits)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, allow_nan=False) + '\n')
    return path


def read_report(path: str | pathlib.Path) -> dict:
    """Read an ``analysis.json`` back; raises ValueError if it is not this format."""
    data = json.loads(pathlib.Path(path).read_text())
    if not isinstance(data, dict) or data.get('format') != REPORT_FORMAT:
        raise ValueError(f'{str(path)!r} is not a {REPORT_FORMAT} report')
    return data


def _fmt(value, spec: str = '.3g', unit: str = '') -> str:
    if value is None:
        return 'n/a'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, (int, float)):
        return f'{value:{spec}}{(" " + unit) if unit else ""}'
    return str(value)


def markdown_summary(report: dict) -> str:
    """The short human summary of a report dict (see :func:`report_dict`)."""
    s = report['metrics']
    cert = s.get('certificate') or {}
    comp = s.get('completeness') or {}
    lines = [f"# Run analysis: {s['scenario']}", '',
             f"Bag: `{report['bag']}`; {s['robots']} robots (ids {s['robot_ids']}), {s['dimension']}-D, "
             f"{_fmt(s.get('duration_s'), '.1f', 's')} from the leader's start (grid step {_fmt(s['grid_step_s'], 'g', 's')}).", '']
    if not comp.get('complete', True):
        lines += ['**Incomplete bag.** ' + ' '.join(comp.get('notes', [])) + ' Messages read / listed in metadata: '
                  + ', '.join(f'{t} {comp["messages_read"].get(t, 0)}/{n}'
                              for t, n in (comp.get('messages_in_metadata') or {}).items()
                              if t in comp.get('missing', {})), '']
    elif comp.get('notes'):
        lines += ['**Note.** ' + ' '.join(comp['notes']), '']
    rows = [
        ('F(x~_d) start -> end [m^4]', f"{_fmt(s['formation_value_reference_start'], '.4g')} -> "
                                       f"{_fmt(s['formation_value_reference_end'], '.3g')} "
                                       f"(ratio {_fmt(s['formation_value_reference_ratio'], '.2e')})"),
        (f"F(x~_d) median over the last {s['end_window_s']:g} s [m^4]",
         f"{_fmt(s['formation_value_reference_end_median'], '.3g')} (ratio {_fmt(s['formation_value_reference_ratio_median'], '.2e')})"),
        ('F(x~) start -> end [m^4]', f"{_fmt(s['formation_value_true_start'], '.4g')} -> "
                                     f"{_fmt(s['formation_value_true_end'], '.3g')} "
                                     f"(ratio {_fmt(s['formation_value_true_ratio'], '.2e')})"),
        (f"time to F(x~_d) <= {s['threshold']:g} F(0) for good", _fmt(s['time_to_threshold_s'], '.2f', 's')
         if s['converged'] else 'not reached'),
        ('final formation error (largest \\|pair distance - a_ij\\| at the end)', _fmt(s['final_formation_error_m'], '.3g', 'm')),
        ('final graph class', _fmt(s['final_graph_class'])),
        ('classes seen', ', '.join(s['graph_classes_seen']) or 'n/a'),
        ('weak components at the end (max)', f"{_fmt(s['weak_component_count_final'])} "
                                             f"({_fmt(s['weak_component_count_max'])})"),
        ('Sec. 3.1 certificate at the start', _cert_text(cert)),
        ('max tracking error rho_i (Cor. 2.1)', _fmt(s['max_tracking_error_all_m'], '.3g', 'm')
         + ' (' + ', '.join(f'{k}: {_fmt(v, ".3g")}' for k, v in s['max_tracking_error_m'].items()) + ')'),
        ('max rho_a', _fmt(s['rho_a_max_m'], '.3g', 'm')),
        ('time robots held still (stale inputs)', ', '.join(f'{k}: {v:g} s' for k, v in s['holding_time_s'].items())),
        ('s0 start -> end', f"{_fmt(s['s0_start'], '.3f')} -> {_fmt(s['s0_end'], '.3f')}"),
        ('min inter-robot distance', f"{_fmt(s['min_inter_robot_distance_m'], '.3f', 'm')} "
                                     f"(robots {s['min_inter_robot_distance_pair']} at "
                                     f"{_fmt(s['min_inter_robot_distance_time_s'], '.2f', 's')})"),
        ('recorded F vs recomputed at the monitor instants (\\|diff\\| / F(0): median, max)',
         _fmt((s['recorded_formation_value_reference_agreement'] or {}).get('median_error_over_scale'), '.2e') + ', '
         + _fmt((s['recorded_formation_value_reference_agreement'] or {}).get('max_error_over_scale'), '.2e')),
    ]
    lines += ['| metric | value |', '|---|---|'] + [f'| {k} | {v} |' for k, v in rows] + ['']
    lines += ['Class timeline: ' + ', '.join(f'{label} {a:g}-{b:g} s' for a, b, label in s['class_timeline']), '']
    figs = report.get('figures') or {}
    if figs:
        lines += ['## Figures', '']
        for name, paths in figs.items():
            png = next((p for p in paths if p.endswith('.png')), paths[0])
            svg = next((p for p in paths if p.endswith('.svg')), None)
            lines.append(f'![{name}]({png})' + (f'  ([SVG]({svg}))' if svg else ''))
            lines.append('')
    return '\n'.join(lines)


def _cert_text(cert: dict) -> str:
    if not cert:
        return 'n/a'
    margin = _fmt(cert.get('min_margin_m'), '+.3f', 'm')
    if cert.get('holds'):
        came = cert.get('came_true')
        return (f"holds (rho = {cert['tracking_bound_m']:g} m, min margin {margin}); predicted global throughout: "
                + ('came true' if came else 'did NOT come true'))
    return f"does not hold (min margin {margin}): no prediction; stayed global: {_fmt(cert.get('stayed_global'))}"


def write_report(arrays: RunArrays, metrics: RunMetrics, out_dir: str | pathlib.Path,
                 figures: dict[str, list[pathlib.Path]] | None = None) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``analysis.json`` and ``summary.md`` into ``out_dir``; returns both paths."""
    out = pathlib.Path(out_dir)
    report = report_dict(arrays, metrics, figures, base=out)
    json_path = write_json(report, out / JSON_NAME)
    md_path = out / MARKDOWN_NAME
    md_path.write_text(markdown_summary(report) + '\n')
    return json_path, md_path
