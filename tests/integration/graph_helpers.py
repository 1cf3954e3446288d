"""Helpers for integration tests that spawn node graphs."""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pytest

from formation_bag import read_bag
from formation_core.simulate import classify_all
from formation_ros import codes, names
from formation_ros import conversions as conv

ROOT = pathlib.Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'


def processes_mentioning(marker: str) -> list[str]:
    """Command lines of live processes whose arguments contain ``marker`` (e.g. a run folder)."""
    found = []
    for cmdline in pathlib.Path('/proc').glob('[0-9]*/cmdline'):
        try:
            text = cmdline.read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in text and int(cmdline.parent.name) != os.getpid():
            found.append(f'{cmdline.parent.name}: {text.strip()}')
    return found


def final_positions(bag_dir: pathlib.Path, robot_ids) -> np.ndarray:
    """``(m, 3)`` the last recorded true pose of each robot [m; world]."""
    topics = {names.robot_topic(i, names.POSE): k for k, i in enumerate(robot_ids)}
    out = np.full((len(robot_ids), 3), np.nan)
    for topic, _, _, msg in read_bag(bag_dir, topics=list(topics)):
        p = msg.pose.position
        out[topics[topic]] = (p.x, p.y, p.z)
    return out


def lockstep_arrays(bag_dir: pathlib.Path, scenario) -> dict[str, np.ndarray]:
    """Per-tick arrays of a lock-step run's bag, in the batch simulator's layout.

    Every message of tick k carries the stamp t_k; a tick-0 message may have been announced
    several times before the start (identical copies): the last one of each stamp is kept.
    Returns ``time (T,)``, ``positions``/``references`` ``(T, m, n)`` [m; world], ``s0 (T,)``,
    ``graph_class (T,)``, ``adjacency (T, m, m)`` and the statuses' ``safety_active`` and
    ``closest_sensed_distance`` ``(T, m)`` and ``safety_infeasible_ticks`` ``(T, m)``, T the ticks
    present in every stream.
    """
    ids = [int(i) for i in scenario.ids]
    index = {i: k for k, i in enumerate(ids)}
    hz = scenario.rates.control_hz
    m, n = scenario.size, scenario.dimension
    status_topics = {names.robot_topic(i, names.STATUS): index[i] for i in ids}
    states: dict[int, dict[int, tuple]] = {}
    s0: dict[int, float] = {}
    graphs: dict[int, np.ndarray] = {}

    def tick(stamp) -> int:
        return round((stamp.sec + stamp.nanosec * 1e-9) * hz)

    topics = [*status_topics, names.LEADER_STATE, names.SENSING_GRAPH]
    for topic, _, _, msg in read_bag(bag_dir, topics=topics):
        k = tick(msg.header.stamp)
        if topic in status_topics:
            st = conv.status_arrays(msg, validate=False)
            if st.state == codes.STATE_WAITING:                   # no reference yet
                continue
            states.setdefault(k, {})[status_topics[topic]] = (st.position, st.reference, bool(msg.safety_active),
                                                              float(msg.closest_sensed_distance),
                                                              int(msg.safety_infeasible_ticks))
        elif topic == names.LEADER_STATE:
            s0[k] = float(msg.s0)
        else:
            graphs[k] = conv.graph_adjacency(msg, ids)
    ticks = sorted(k for k in states if len(states[k]) == m and k in s0 and k in graphs)
    pos = np.array([[states[k][j][0] for j in range(m)] for k in ticks]).reshape(-1, m, 3)[:, :, :n]
    ref = np.array([[states[k][j][1] for j in range(m)] for k in ticks]).reshape(-1, m, 3)[:, :, :n]
    adjacency = np.array([graphs[k] for k in ticks]).reshape(-1, m, m)
    return {
        'tick': np.array(ticks, dtype=np.int64),
        'positions': pos,
        'references': ref,
        's0': np.array([s0[k] for k in ticks]),
        'adjacency': adjacency,
        'graph_class': classify_all(adjacency, scenario.formation),
        'safety_active': np.array([[states[k][j][2] for j in range(m)] for k in ticks], dtype=bool).reshape(-1, m),
        'closest_sensed_distance': np.array([[states[k][j][3] for j in range(m)] for k in ticks]).reshape(-1, m),
        'safety_infeasible_ticks': np.array([[states[k][j][4] for j in range(m)] for k in ticks],
                                            dtype=np.int64).reshape(-1, m),
    }


def monitor_statuses_by_tick(bag_dir: pathlib.Path, control_hz: float) -> dict[str, np.ndarray]:
    """``/formation/status`` of a lock-step run, one row per tick the monitor published, by header stamp.

    Returns ``tick (S,)`` and the fields of :data:`formation_ros.conversions.FORMATION_STATUS_FIELDS`
    ``(S,)``; a stamp published twice (tick 0 is re-announced until the clock runs) must carry the
    same values each time.
    """
    rows: dict[int, tuple] = {}
    for _, _, _, msg in read_bag(bag_dir, topics=[names.FORMATION_STATUS]):
        stamp_ns, *fields = conv.formation_status_row(msg)
        tick = stamp_ns * control_hz * 1e-9
        assert abs(tick - round(tick)) < 1e-6, f'a monitor status stamped off the ticks: {stamp_ns} ns'
        if round(tick) in rows:
            np.testing.assert_array_equal(rows[round(tick)], fields, err_msg=f'tick {round(tick)} published twice')
        rows[round(tick)] = tuple(fields)
    ticks = sorted(rows)
    table = np.array([rows[k] for k in ticks], dtype=float).reshape(-1, len(conv.FORMATION_STATUS_FIELDS))
    return {'tick': np.array(ticks, dtype=np.int64),
            **{name: table[:, j] for j, name in enumerate(conv.FORMATION_STATUS_FIELDS)}}


def class_switches(times: np.ndarray, classes: np.ndarray) -> list[tuple[float, str]]:
    """``[(t, label), ...]`` at the first sample and every change of class over samples ``(S,)``."""
    out: list[tuple[float, str]] = []
    for t, c in zip(times, classes):
        if not out or out[-1][1] != codes.class_label(c):
            out.append((float(t), codes.class_label(c)))
    return out


def assert_lockstep_run_equals_batch(scenario, run_dir: pathlib.Path, duration: float, summary: dict,
                                     batch=None, tolerance: float = 1e-9) -> dict[str, np.ndarray]:
    """Everything a lock-step run promises, against ``simulate(scenario, duration)`` (or ``batch``):

    * the run is exact: ``not_lockstep_ticks == []``, every tick 0..N in the bag;
    * per tick: positions, references, s0, sensing digraph and its class equal the batch's;
    * the monitor's ``/formation/status`` as published: at every tick it published, class, F of the
      references and of the true positions and s0 equal the batch's at that tick;
    * summary.json: the end values (F of references and of true positions, s0, class) are the batch's
      at the last tick, the start values its tick 0; the class timeline is the batch's sampled at the
      monitor's instants (exactly), so each switch is within one monitor period of the batch's;
    * summary.json agrees with the analysis of the same bag (``formation analyze``'s metrics).

    Returns the per-tick arrays of :func:`lockstep_arrays`.
    """
    from formation_core.simulate import simulate
    from formation_analysis.arrays import load_run
    from formation_analysis.metrics import compute_metrics

    assert summary['clock'] == 'lockstep', summary['clock']
    assert summary['not_lockstep_ticks'] == [], summary['not_lockstep_ticks']
    if batch is None:
        plant = None
        if scenario.world is not None:              # the bodies in the same physics world
            from physics_world.plant import WorldPlant
            plant = WorldPlant(scenario)
        batch = simulate(scenario, duration=duration, world_plant=plant)
    hz = scenario.rates.control_hz
    ticks = int(round(duration * hz))
    graph = lockstep_arrays(run_dir / 'bag', scenario)
    np.testing.assert_array_equal(graph['tick'], np.arange(ticks + 1))
    for key in ('positions', 'references', 's0'):
        np.testing.assert_allclose(graph[key], getattr(batch, key), rtol=0, atol=tolerance, err_msg=key)
    np.testing.assert_array_equal(graph['adjacency'], batch.adjacency)
    np.testing.assert_array_equal(graph['graph_class'], batch.graph_class)

    status = monitor_statuses_by_tick(run_dir / 'bag', hz)
    k = status['tick']
    period_ticks = hz / scenario.rates.monitor_hz
    assert len(k) >= int(duration * scenario.rates.monitor_hz), (len(k), duration)   # it kept its rate
    assert k[-1] <= ticks and np.all(np.diff(k) > 0)
    np.testing.assert_array_equal(status['graph_class'], batch.graph_class[k], err_msg='monitor class')
    for field, batch_values in (('formation_value_reference', batch.formation_value_reference),
                                ('formation_value_true', batch.formation_value_true), ('s0', batch.s0)):
        np.testing.assert_allclose(status[field], batch_values[k], rtol=1e-9, atol=tolerance,
                                   err_msg=f'monitor {field}')

    end = {'formation_value_start': batch.formation_value_reference[0],
           'formation_value_true_start': batch.formation_value_true[0],
           'formation_value_end': batch.formation_value_reference[-1],
           'formation_value_true_end': batch.formation_value_true[-1],
           's0_start': batch.s0[0], 's0_end': batch.s0[-1]}
    for key, value in end.items():
        assert abs(summary[key] - value) <= tolerance + 1e-9 * abs(value), (key, summary[key], value)
    assert summary['end_time_s'] == pytest.approx(ticks / hz, abs=1e-9)
    assert summary['final_graph_class'] == batch.final_class.label
    sampled = class_switches(k / hz, status['graph_class'])
    assert [label for _, label in summary['class_timeline']] == [label for _, label in sampled], summary
    np.testing.assert_allclose([t for t, _ in summary['class_timeline']], [t for t, _ in sampled], atol=1e-6)
    full = class_switches(batch.time, batch.graph_class)
    if [label for _, label in full] == [label for _, label in sampled]:
        gaps = np.abs(np.subtract([t for t, _ in full], [t for t, _ in sampled]))
        assert np.all(gaps <= period_ticks / hz + 1e-9), (full, sampled)

    scalars = compute_metrics(load_run(run_dir)).scalars
    for key, metric in (('formation_value_start', 'formation_value_reference_start'),
                        ('formation_value_end', 'formation_value_reference_end'),
                        ('formation_value_true_end', 'formation_value_true_end'),
                        ('s0_end', 's0_end'), ('final_graph_class', 'final_graph_class'),
                        ('end_time_s', 'duration_s')):
        assert summary[key] == scalars[metric], (key, summary[key], scalars[metric])
    return graph
