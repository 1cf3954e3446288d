"""A recorded run's short summary, read from its bag (bag -> arrays -> numbers)."""

from __future__ import annotations

import json
import pathlib

import numpy as np

from formation_analysis.arrays import AnalysisError, load_run
from formation_analysis.metrics import compute_metrics
from formation_bag import file_gaps, file_spans, read_bag, topic_counts
from formation_core.scenario import Scenario
from formation_ros import names
from formation_ros.codes import CLASS_UNKNOWN, class_label
from formation_ros.conversions import FORMATION_STATUS_FIELDS, formation_status_row

#: Written by the recorder next to metadata.yaml (nodes/recorder.py), read here without rclpy.
COUNTS_FILE = 'recorder_counts.json'


def formation_status_arrays(bag_dir) -> dict[str, np.ndarray]:
    """``/formation/status`` of a bag as arrays over its messages (receive order): ``stamp_ns`` (the
    header stamp, the graph's clock), ``time_ns`` (the recorder's receive time) and the fields."""
    rows = [(t, *formation_status_row(msg)) for _, _, t, msg in read_bag(bag_dir, topics=[names.FORMATION_STATUS])]
    keys = ('time_ns', 'stamp_ns', *FORMATION_STATUS_FIELDS)
    arr = np.array(rows, dtype=float).reshape(-1, len(keys))
    return {k: arr[:, i] for i, k in enumerate(keys)}


def class_switches(segments) -> list[list]:
    """``[[t [s], label], ...]`` (lists, as summary.json reads back) at every change of known class,
    from the analysis's class segments ``[(t_from, t_to, label), ...]`` (unknown stretches are
    left out; the class around them joined)."""
    out: list[list] = []
    for t_from, _, label in segments:
        if label != class_label(CLASS_UNKNOWN) and (not out or out[-1][1] != label):
            out.append([round(float(t_from), 6), label])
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
    """The run summary, on the run's own clock: the analysis's metrics of the bag
    (:func:`formation_analysis.metrics.compute_metrics`, so summary.json and
    ``formation analyze`` agree), with message counts and the bag's files and the gaps between them
    (a recorder restarted during the run).

    Times are header stamps from the leader's start (sim time in lock-step). F of the references and
    of the true positions, s0 and the class at the end are those of the run's last tick; the class
    timeline is the monitor's, at its own stamps.
    """
    counts = topic_counts(bag_dir)
    spans = file_spans(bag_dir)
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
    try:
        scalars = compute_metrics(load_run(bag_dir, scenario=scenario)).scalars
    except AnalysisError as exc:                       # no robot status recorded: nothing to summarise
        summary.update(formation_value_start=None, formation_value_end=None, final_graph_class=None,
                       class_timeline=[], s0_start=None, s0_end=None, not_analysed=str(exc))
        return summary
    summary.update(
        end_time_s=scalars['duration_s'],
        formation_value_start=scalars['formation_value_reference_start'],
        formation_value_end=scalars['formation_value_reference_end'],
        formation_value_true_start=scalars['formation_value_true_start'],
        formation_value_true_end=scalars['formation_value_true_end'],
        final_graph_class=scalars['final_graph_class'],
        class_timeline=class_switches(scalars['class_timeline']),
        s0_start=scalars['s0_start'],
        s0_end=scalars['s0_end'],
        s0_travelled=scalars['s0_travelled'],
    )
    return summary


def format_summary(summary: dict) -> str:
    """A few human lines."""
    lines = [f"scenario {summary['scenario']}: {summary['robots']} robots, {summary['duration_s']:g} s"]
    if summary.get('formation_value_start') is None:
        lines.append('no formation status was recorded')
    else:
        f0, f1 = summary['formation_value_start'], summary['formation_value_end']
        end = f'{f1:.4g}' if f1 is not None else 'unknown'
        ratio = f' (ratio {f1 / f0:.2e})' if f1 is not None and f0 > 0 else ''
        lines.append(f'F(references): {f0:.4g} -> {end} m^4{ratio}, at t = 0 and t = {summary["end_time_s"]:g} s')
        lines.append('graph class over time: ' + ', '.join(f'{c} from {t:g} s' for t, c in summary['class_timeline']))
        lines.append(f"final class: {summary['final_graph_class']}")
        if summary['s0_start'] is not None:
            lines.append(f"s0: {summary['s0_start']:.3f} -> {summary['s0_end']:.3f} "
                         f"(travelled {summary['s0_travelled']:.3f})")
    lines.append(f"messages recorded: {summary['messages_recorded']} on {len(summary['message_counts'])} topics")
    if summary.get('bag_file_gaps_s'):
        lines.append(f"bag: {len(summary['bag_files'])} files (the recorder was restarted); not recorded between "
                     f"them: {', '.join(f'{g:g} s' for g in summary['bag_file_gaps_s'])}")
    return '\n'.join(lines)
