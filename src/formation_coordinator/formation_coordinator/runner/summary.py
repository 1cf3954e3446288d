"""A recorded run's short summary, read from its bag (bag -> arrays -> numbers)."""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from formation_analysis.arrays import AnalysisError, load_run
from formation_analysis.metrics import compute_metrics
from formation_bag import file_gaps, file_spans, iter_raw_messages, read_bag, topic_counts
from formation_core.scenario import Scenario
from formation_core.world import world_summary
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


#: Lock-step topics that are not one message per tick (commands, the runner's own, the markers').
UNTICKED_TOPICS = frozenset({names.START, names.OUTAGES, names.MARKERS, '/rosout', '/parameter_events'})


def tick_record(bag_dir, control_hz: float) -> dict[str, dict[str, list[int]]]:
    """A lock-step bag's ticks per stamped topic (a header, or /clock's time, first): ``repeated``,
    the ticks it holds more than once, and ``missing``, the ticks it lacks between its first and
    its last one on the topic's own grid (every tick, or every second for a monitor at half rate).
    The stamps of t_0 (the announcements before the start) are left out; only topics with a
    repeated or missing tick are listed."""
    ticks: dict[str, list[int]] = {}
    for topic, _, _, data in iter_raw_messages(bag_dir):
        if topic in UNTICKED_TOPICS or len(data) < 12:
            continue
        order = 'little' if data[1] & 1 else 'big'      # the CDR encapsulation: 0x0001 little endian
        sec, nanosec = int.from_bytes(data[4:8], order, signed=True), int.from_bytes(data[8:12], order)
        k = round((sec * 1_000_000_000 + nanosec) * control_hz * 1e-9)
        if k > 0:
            ticks.setdefault(topic, []).append(k)
    record = {}
    for topic, seen in sorted(ticks.items()):
        values, counts = np.unique(np.array(seen), return_counts=True)
        step = int(np.diff(values).min()) if values.size > 1 else 1
        grid = np.arange(values[0], values[-1] + 1, step)
        entry = {'repeated': values[counts > 1].tolist(), 'missing': np.setdiff1d(grid, values).tolist()}
        if entry['repeated'] or entry['missing']:
            record[topic] = entry
    return record


def _dataflow_role(node: str) -> str | None:
    """The node's part of the lock-step dataflow (the robots read the sensor and the leader, which
    read the robots): a writer and its reader down at once may lose a tick (docs/faults.md); two
    robots, or a node outside the dataflow, do not."""
    if node in ('leader', 'range_sensor_sim'):
        return node
    return 'robots' if node.startswith('robot_') else None


def _overlap(a: dict, b: dict) -> bool:
    """Outages ``a`` and ``b`` (from their exit to their return, open if never back) share an instant."""
    def end(o: dict) -> float:
        return math.inf if o['down_to_s'] is None else o['down_to_s']
    return a['down_from_s'] < end(b) and b['down_from_s'] < end(a)


def unrecovered(outages: list[dict], not_lockstep: list[dict], loss: dict | None,
                ticks: dict[str, dict[str, list[int]]]) -> list[dict]:
    """What a lock-step run with restarts did not recover exactly (docs/faults.md), one entry per
    kind, from the run's ``outages``, its ``not_lockstep_ticks``, the recorder's per-topic counts
    (:func:`recorder_loss`) and the bag's :func:`tick_record`; empty when the run is exact."""
    found = []
    down = [o for o in outages if _dataflow_role(o['node']) and o['down_from_s'] is not None]
    overlaps = [[a['node'], b['node']] for i, a in enumerate(down) for b in down[i + 1:]
                if _dataflow_role(a['node']) != _dataflow_role(b['node']) and _overlap(a, b)]
    if overlaps:
        found.append({'event': 'outages overlapped', 'nodes': overlaps,
                      'why': 'a tick that only a killed writer held is lost with it'})
    if not_lockstep:
        found.append({'event': 'ticks not in lock-step', 'ticks': sorted({e['tick'] for e in not_lockstep})})
    lost = {t: c['lost'] for t, c in (loss or {}).items() if c.get('lost')}
    if lost:
        found.append({'event': 'messages lost', 'topics': lost})
    for kind in ('repeated', 'missing'):
        topics = {t: e[kind] for t, e in ticks.items() if e[kind]}
        if topics:
            found.append({'event': f'ticks {kind} in the bag', 'topics': topics})
    return found


def bag_world_summary(bag_dir, scenario: Scenario) -> dict:
    """The physics world's contacts and saturated motors over the run (``/formation/world``, one
    message per control period; :func:`formation_core.world.world_summary`)."""
    contacts, saturated = [], []
    for m in read_bag(bag_dir, topics=[names.WORLD_STATUS]):
        contacts.append({(int(a), int(b)) for a, b in zip(m.msg.contact_first, m.msg.contact_second)})
        saturated.append({int(i) for i in m.msg.saturated_ids})
    return {'periods': len(contacts), **world_summary(contacts, saturated, scenario.ids,
                                                      1.0 / scenario.rates.control_hz)}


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
    if scenario.world is not None:
        summary['world'] = bag_world_summary(bag_dir, scenario)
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
    if summary.get('unrecovered'):
        lines.append('not recovered exactly (docs/faults.md): ' + '; '.join(e['event'] for e in summary['unrecovered']))
    if summary.get('bag_file_gaps_s'):
        lines.append(f"bag: {len(summary['bag_files'])} files (the recorder was restarted); not recorded between "
                     f"them: {', '.join(f'{g:g} s' for g in summary['bag_file_gaps_s'])}")
    return '\n'.join(lines)
