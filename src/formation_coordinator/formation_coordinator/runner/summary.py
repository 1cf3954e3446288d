"""A recorded run's short summary, read from its bag (bag -> arrays -> numbers)."""

from __future__ import annotations

import json
import pathlib

import numpy as np

from formation_bag import file_gaps, file_spans, read_bag, topic_counts
from formation_core.scenario import Scenario
from formation_ros import names
from formation_ros.codes import CLASS_UNKNOWN, class_label
from formation_ros.conversions import FORMATION_STATUS_FIELDS, formation_status_row

#: Written by the recorder next to metadata.yaml (nodes/recorder.py), read here without rclpy.
COUNTS_FILE = 'recorder_counts.json'


def formation_status_arrays(bag_dir) -> dict[str, np.ndarray]:
    """``/formation/status`` of a bag as arrays over its messages (receive time order)."""
    rows = [(t, *formation_status_row(msg)[1:]) for _, _, t, msg in read_bag(bag_dir, topics=[names.FORMATION_STATUS])]
    keys = ('time_ns', *FORMATION_STATUS_FIELDS)
    arr = np.array(rows, dtype=float).reshape(-1, len(keys))
    return {k: arr[:, i] for i, k in enumerate(keys)}


def class_timeline(times: np.ndarray, classes: np.ndarray) -> list[tuple[float, str]]:
    """``[(t [s from first], label), ...]`` at every change of class."""
    out: list[tuple[float, str]] = []
    for t, c in zip(times, classes):
        label = class_label(c)
        if not out or out[-1][1] != label:
            out.append((round(float(t - times[0]), 3), label))
    return out


def recorder_loss(bag_dir) -> dict:
    """The recorder's own loss count (``recorder_counts.json``, nodes/recorder.py): per topic
    ``published`` (the publishers' sequence numbers), ``recorded`` and ``lost``, and the totals;
    ``{'recorder_counts': None}`` without the file (a recorder that never flushed)."""
    try:
        counts = json.loads((pathlib.Path(bag_dir) / COUNTS_FILE).read_text())
    except (OSError, ValueError):
        return {'recorder_counts': None}
    per_topic = {t: {k: c.get(k) for k in ('published', 'recorded', 'lost')} for t, c in sorted(counts.items())}
    return {'messages_published': sum(c['published'] or 0 for c in per_topic.values()),
            'messages_lost': sum(c['lost'] or 0 for c in per_topic.values()),
            'recorder_counts': per_topic}


def summarize_run(bag_dir, scenario: Scenario, duration: float) -> dict:
    """The run summary: F at start and end (of the references), classes, s0, message counts, and
    the bag's files with the gaps between them (a recorder restarted during the run)."""
    counts = topic_counts(bag_dir)
    spans = file_spans(bag_dir)
    st = formation_status_arrays(bag_dir)
    valid = st['graph_class'] != CLASS_UNKNOWN
    summary = {
        'scenario': scenario.name,
        'robots': scenario.size,
        'duration_s': duration,
        'messages_recorded': int(sum(counts.values())),
        'message_counts': dict(sorted(counts.items())),
        'bag_files': [span.path.name for span in spans],
        'bag_file_gaps_s': [round(gap.gap_s, 3) for gap in file_gaps(bag_dir, spans)],
    }
    summary.update(recorder_loss(bag_dir))
    if not np.any(valid):
        summary.update(formation_value_start=None, formation_value_end=None, final_graph_class=None,
                       class_timeline=[], s0_start=None, s0_end=None)
        return summary
    idx = np.flatnonzero(valid)
    first, last = idx[0], idx[-1]
    t = st['time_ns'] * 1e-9
    summary.update(
        formation_value_start=float(st['formation_value_reference'][first]),
        formation_value_end=float(st['formation_value_reference'][last]),
        formation_value_true_end=float(st['formation_value_true'][last]),
        final_graph_class=class_label(st['graph_class'][last]),
        class_timeline=class_timeline(t[valid], st['graph_class'][valid]),
        s0_start=float(st['s0'][first]),
        s0_end=float(st['s0'][last]),
        s0_travelled=float(st['s0'][last] - st['s0'][first]),
    )
    return summary


def format_summary(summary: dict) -> str:
    """A few human lines."""
    lines = [f"scenario {summary['scenario']}: {summary['robots']} robots, {summary['duration_s']:g} s"]
    if summary.get('formation_value_start') is None:
        lines.append('no formation status was recorded')
    else:
        f0, f1 = summary['formation_value_start'], summary['formation_value_end']
        ratio = f1 / f0 if f0 > 0 else float('nan')
        lines.append(f'F(references): {f0:.4g} -> {f1:.4g} m^4 (ratio {ratio:.2e})')
        lines.append('graph class over time: ' + ', '.join(f'{c} from {t:g} s' for t, c in summary['class_timeline']))
        lines.append(f"final class: {summary['final_graph_class']}")
        lines.append(f"s0: {summary['s0_start']:.3f} -> {summary['s0_end']:.3f} (travelled {summary['s0_travelled']:.3f})")
    lines.append(f"messages recorded: {summary['messages_recorded']} on {len(summary['message_counts'])} topics")
    if summary.get('bag_file_gaps_s'):
        lines.append(f"bag: {len(summary['bag_files'])} files (the recorder was restarted); not recorded between "
                     f"them: {', '.join(f'{g:g} s' for g in summary['bag_file_gaps_s'])}")
    return '\n'.join(lines)
