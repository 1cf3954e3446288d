"""Integration: replaying recorded bags into fresh graphs (separate processes, own DDS domain each).

(a) A short triangle run, replayed in full into a fresh recorder, arrives byte for byte and in
order on every topic, with the recorded QoS and the recorded timing (rate 1).

(b) A run whose sensing graph changes class (three robots that start out of each other's range
and come into range: disconnected -> weakly connected -> global) is replayed into a fresh
range_sensor_sim and monitor: the monitor's class timeline is the recorded one. Replayed topics:
the robots' poses (the sensor simulator's only input, hence the only input of the class), their
statuses and the leader state. The monitor publishes a class only once every robot has reported
a non-waiting status and it knows the leader's x0 (see monitor_node), so statuses and leader are
replayed too; they feed F and s0, never the class. Replaying the recorded /formation/sensing_graph
instead would bypass the sensor simulator and test nothing. Time alignment: each timeline is
measured from the first replayed-topic message of its own bag; the class of the replayed graph is
compared only while poses arrive (after the last pose, the robots go stale and are isolated).

Each graph runs on a leased domain with LOCALHOST discovery; every process is stopped.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import pathlib
from collections import defaultdict

import numpy as np
import pytest
import yaml

from formation_bag import iter_raw_messages, read_metadata
from formation_core.scenario import load_scenario
from formation_coordinator.runner.processes import ProcessGroup, dds_environment, find_executable, lease_domain
from formation_coordinator.cli.replay import add_replay_parser, run_replay
from formation_coordinator.runner import RunOptions, run_scenario
from formation_coordinator.runner.replay import qos_from_offered, replay_bag, select_topics
from formation_coordinator.runner.summary import formation_status_arrays
from formation_ros import names
from formation_ros.codes import CLASS_UNKNOWN

from .graph_helpers import CONFIG, processes_mentioning

pytestmark = pytest.mark.integration

CLASS_LABELS = {0: 'global', 1: 'weakly_connected', 2: 'disconnected'}
# Replay timing at rate 1 against the recording, per message after removing the start offset [s].
# Both are recorders' receive times, so the error holds the transport jitter of the recorded run
# and of the replay; the box has 2 cores and other graphs may run beside the test.
TIMING_MEDIAN_S = 0.025
TIMING_P90_S = 0.1
RATE_TOLERANCE = 0.005               # replayed / recorded time scale, fitted over the whole bag
# A class change of the replayed graph against the recorded one: sensor ticks 20 Hz, monitor
# 10 Hz, each graph with its own phase, plus transport [s].
CLASS_CHANGE_TOLERANCE_S = 0.5

# Three robots start ~4.5 m apart, out of range (robot 1 sees 2.6 m, robots 2 and 3 1.3 m); the
# leader terms pull each to the triangle around the leader, so robot 1 senses the others first
# (weakly connected) and then all pairs both ways (global). The batch simulator: disconnected,
# weakly connected from 1.55 s, global from 3.75 s.
CONVERGING = {
    'name': 'converge_into_range', 'dimension': 2, 'duration': 12.0, 'stale_timeout': 1.0,
    'robots': [
        {'id': 1, 'initial_position': [3.0, 0.0], 'sensing_range': 2.6, 'alpha': 1.0},
        {'id': 2, 'initial_position': [-1.6, 2.6], 'sensing_range': 1.3, 'alpha': 1.0},
        {'id': 3, 'initial_position': [-1.6, -2.6], 'sensing_range': 1.3, 'alpha': 1.0}],
    'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all', 'weight': 1.0, 'leader_weight': 1.0},
    'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]},
               's0_initial': 0.0, 'c0': 0.05, 'alpha0': 1.0},
    'reference': {'c': 0.1},
    'robot_model': {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
    'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0},
}


# --- helpers ----------------------------------------------------------------------------------------

def by_topic(bag: pathlib.Path) -> dict[str, list]:
    out: dict[str, list] = defaultdict(list)
    for msg in iter_raw_messages(bag):
        out[msg.topic].append(msg)
    return dict(out)


def metadata_topics(bag: pathlib.Path) -> dict[str, dict]:
    """``{topic: topic_metadata}`` of the bag's metadata.yaml ({} while there is none)."""
    info, _ = read_metadata(bag)
    return {t['topic_metadata']['name']: t['topic_metadata'] for t in (info or {}).get('topics_with_message_count', [])}


def is_replayed_in_b(topic: str) -> bool:
    """The topics replayed in (b): robots' poses and statuses, and the leader state."""
    return (topic.startswith('/robot_') and topic.rsplit('/', 1)[1] in (names.POSE, names.STATUS)) or \
        topic == names.LEADER_STATE


def wait_until(predicate, timeout_s: float, what: str, group: ProcessGroup) -> None:
    import time
    deadline = time.monotonic() + timeout_s
    while not predicate():
        dead = group.failed()
        if dead or time.monotonic() > deadline:
            logs = '\n'.join(f'--- {p.name} ---\n{p.log_tail(30)}' for p in group.processes)
            pytest.fail(f'{"a process exited" if dead else f"timed out after {timeout_s} s"} waiting for {what}\n{logs}')
        time.sleep(0.05)


@contextlib.contextmanager
def fresh_graph(tmp: pathlib.Path, monkeypatch):
    """``(group, domain_id)`` on a leased domain; the test process's own rclpy uses it too."""
    lease = lease_domain()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    group = ProcessGroup(tmp / 'logs', dds_environment(lease.domain_id))
    try:
        yield group, lease.domain_id
    finally:
        group.stop(sigint_grace=10.0)
        lease.release()


def start_recorder(group: ProcessGroup, bag: pathlib.Path):
    return group.start('recorder', [str(find_executable('formation_coordinator', 'recorder')), '--ros-args',
                                    '-p', f'output_dir:={bag}'])


def valid_timeline(bag: pathlib.Path) -> tuple[list[tuple[float, str]], float, float]:
    """``(changes [(t [s], label)], t_ref [s], t_last_pose [s])`` of /formation/status while poses arrived.

    Times are the bag's (recorder receive) times; ``t_ref`` is the first message on a replayed
    topic (pose, status, leader), each change time is relative to it.
    """
    msgs = [m for m in iter_raw_messages(bag) if is_replayed_in_b(m.topic)]
    t_ref = min(m.log_time_ns for m in msgs) * 1e-9
    t_last_pose = max(m.log_time_ns for m in msgs if m.topic.endswith('/pose')) * 1e-9
    st = formation_status_arrays(bag)
    t = st['time_ns'] * 1e-9
    keep = (st['graph_class'] != CLASS_UNKNOWN) & (t <= t_last_pose)
    changes: list[tuple[float, str]] = []
    for ti, c in zip(t[keep], st['graph_class'][keep]):
        label = CLASS_LABELS[int(c)]
        if not changes or changes[-1][1] != label:
            changes.append((ti - t_ref, label))
    return changes, t_ref, t_last_pose


# --- recorded runs (once per module) ------------------------------------------------------------------

@pytest.fixture(scope='module')
def triangle_bag(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp('triangle') / 'run'
    # A wall-time recording: its receive times are the graph's own pace, which the replay reproduces.
    run_scenario(CONFIG / 'triangle.yaml', RunOptions(out_dir=out, duration=6.0, quiet=True, clock='wall'))
    assert processes_mentioning(str(out)) == []
    return out / 'bag'


@pytest.fixture(scope='module')
def converging_run(tmp_path_factory) -> pathlib.Path:
    root = tmp_path_factory.mktemp('converging')
    scenario = root / 'converge_into_range.yaml'
    scenario.write_text(yaml.safe_dump(CONVERGING, sort_keys=False))
    out = root / 'run'
    # Wall time: the replayed poses drive a fresh wall-time sensor and monitor, whose class timeline
    # (stamped on the replay's pace) is compared with the recorded one.
    summary = run_scenario(scenario, RunOptions(out_dir=out, quiet=True, clock='wall'))
    # The robots come into range during the run: the timeline changes class at least once (on a
    # quiet machine: disconnected, weakly connected, global; a loaded one may not reach global).
    labels = [label for _, label in summary['class_timeline']]
    assert labels[0] == 'disconnected' and len(labels) >= 2, summary
    return out


# --- pure helpers (no DDS) ----------------------------------------------------------------------------

def test_select_topics_by_name_shell_pattern_and_regex():
    topics = ['/formation/leader', '/robot_1/pose', '/robot_1/status', '/robot_12/pose']
    assert select_topics(topics, None) == topics
    assert select_topics(topics, ['/robot_*/pose']) == ['/robot_1/pose', '/robot_12/pose']
    assert select_topics(topics, ['/robot_[0-9]+/pose', '/formation/leader']) == [
        '/formation/leader', '/robot_1/pose', '/robot_12/pose']
    with pytest.raises(ValueError, match='/nothing'):
        select_topics(topics, ['/nothing'])


def test_qos_from_recorded_profiles():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    recorded = {'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'transient_local',
                'deadline': infinite, 'lifespan': infinite, 'liveliness': 'automatic',
                'liveliness_lease_duration': infinite, 'avoid_ros_namespace_conventions': False}
    qos = qos_from_offered([recorded])
    assert (qos.history, qos.depth, qos.reliability, qos.durability) == (
        HistoryPolicy.KEEP_LAST, 10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    assert qos.deadline.nanoseconds == 0                       # infinite: rmw's default
    mixed = qos_from_offered([recorded, dict(recorded, reliability='best_effort', durability='volatile')])
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    v8 = qos_from_offered('- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2\n')
    assert (v8.depth, v8.reliability) == (5, ReliabilityPolicy.BEST_EFFORT)


# --- (a) byte for byte, in order, on time -------------------------------------------------------------

def test_replay_is_byte_identical_in_order_and_on_time(triangle_bag, tmp_path, monkeypatch):
    original = by_topic(triangle_bag)
    new_bag = tmp_path / 'replayed'
    with fresh_graph(tmp_path, monkeypatch) as (group, domain):
        recorder = start_recorder(group, new_bag)
        result = replay_bag(triangle_bag, rate=1.0, wait_for=['recorder'], wait_timeout_s=30.0, domain_id=domain,
                            log=lambda _: None)
        codes = group.stop(sigint_grace=10.0)
    assert codes['recorder'] == 0, recorder.log_tail(30)
    counts = {t: len(v) for t, v in original.items()}
    # Every topic of the bag is replayed, those recorded without a message (a robot's `reference`,
    # a copy of its status's, is not sent by default) with 0.
    assert result.published == {**{t: 0 for t in metadata_topics(triangle_bag)}, **counts} and not result.interrupted
    assert result.unacked_topics == []
    replayed = by_topic(new_bag)
    assert {t: len(v) for t, v in replayed.items()} == counts
    for topic, msgs in original.items():
        assert [m.data for m in replayed[topic]] == [m.data for m in msgs], f'{topic}: payloads differ'

    # The recorded QoS and type hashes are what the replay offered.
    before, after = metadata_topics(triangle_bag), metadata_topics(new_bag)
    for topic, meta in before.items():
        assert after[topic]['offered_qos_profiles'] == meta['offered_qos_profiles'], topic
        assert after[topic]['type_description_hash'] == meta['type_description_hash'], topic

    # Timing: every message's time from the start, replayed against recorded.
    t0_old = min(m.log_time_ns for v in original.values() for m in v)
    t0_new = min(m.log_time_ns for v in replayed.values() for m in v)
    pairs = np.array([((a.log_time_ns - t0_old) * 1e-9, (b.log_time_ns - t0_new) * 1e-9)
                      for topic, msgs in original.items() for a, b in zip(msgs, replayed[topic])])
    errors = np.abs(pairs[:, 1] - pairs[:, 0])
    scale = np.polyfit(pairs[:, 0], pairs[:, 1], 1)[0]
    print(f'\nreplayed {result.message_count} messages on {len(counts)} topics, byte-identical and in order; '
          f'timing |error| median {np.median(errors) * 1e3:.1f} ms, p90 {np.percentile(errors, 90) * 1e3:.1f} ms, '
          f'max {errors.max() * 1e3:.1f} ms; time scale {scale:.5f}; replay lateness mean '
          f'{result.lateness_mean_s * 1e3:.2f} ms, max {result.lateness_max_s * 1e3:.1f} ms; waited {result.waited_s:.2f} s')
    assert np.median(errors) < TIMING_MEDIAN_S and np.percentile(errors, 90) < TIMING_P90_S
    assert scale == pytest.approx(1.0, abs=RATE_TOLERANCE)


# --- (b) poses into a fresh sensor simulator and monitor ------------------------------------------------

def test_replayed_poses_reproduce_the_class_timeline(converging_run, tmp_path, monkeypatch, capsys):
    bag = converging_run / 'bag'
    scenario_file = converging_run / 'scenario.yaml'
    scenario = load_scenario(scenario_file)
    new_bag = tmp_path / 'replayed'
    parser = argparse.ArgumentParser()
    add_replay_parser(parser.add_subparsers(dest='command'))
    with fresh_graph(tmp_path, monkeypatch) as (group, domain):
        start_recorder(group, new_bag)
        group.start('range_sensor_sim', [
            str(find_executable('range_sensor_sim', 'range_sensor_sim')), '--ros-args',
            '-p', f'robot_ids:={json.dumps([int(i) for i in scenario.ids])}',
            '-p', f'sensing_ranges_m:={json.dumps([float(r) for r in scenario.sensing_ranges])}',
            '-p', f'rate_hz:={float(scenario.rates.sensor_hz)}',
            '-p', f'stale_timeout_s:={float(scenario.stale_timeout)}'])
        group.start('monitor', [str(find_executable('formation_coordinator', 'monitor')), '--ros-args',
                                '-p', f'scenario_file:={scenario_file}'])
        # The recorder must hear the graph's outputs before the replay starts.
        wait_until(lambda: {names.FORMATION_STATUS, names.SENSING_GRAPH} <= set(metadata_topics(new_bag)), 30.0, 'the recorder to record /formation/status and /formation/sensing_graph', group)
        args = parser.parse_args([
            'replay', str(bag), '--topics', '/robot_*/pose', '/robot_[0-9]+/status', names.LEADER_STATE,
            '--clock', '--domain-id', str(domain), '--wait-for', 'range_sensor_sim', 'monitor', 'recorder',
            '--wait-timeout', '30'])
        code = run_replay(args)
        output = capsys.readouterr().out
        group.stop(sigint_grace=10.0)
    assert code == 0, output
    assert 'replayed' in output and '/clock published' in output, output

    recorded, _, _ = valid_timeline(bag)
    reproduced, t_ref_new, _ = valid_timeline(new_bag)
    print(f'\nrecorded class timeline   {[(round(float(t), 2), c) for t, c in recorded]}'
          f'\nreproduced class timeline {[(round(float(t), 2), c) for t, c in reproduced]}')
    assert [c for _, c in recorded][:2] == ['disconnected', 'weakly_connected'], recorded
    assert [c for _, c in reproduced] == [c for _, c in recorded]
    # The first entry is when each monitor became ready; the changes after it are the sensing's.
    for (t_old, label), (t_new, _) in zip(recorded[1:], reproduced[1:]):
        assert abs(t_new - t_old) < CLASS_CHANGE_TOLERANCE_S, (label, t_old, t_new)

    # Only the chosen topics were replayed, byte for byte; /clock carried the bag time.
    original, replayed = by_topic(bag), by_topic(new_bag)
    chosen = sorted(t for t in original if is_replayed_in_b(t))
    for topic in chosen:
        assert [m.data for m in replayed[topic]] == [m.data for m in original[topic]], topic
    assert '/robot_1/reference' not in replayed
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    t_ref_old = min(m.log_time_ns for t in chosen for m in original[t]) * 1e-9
    lag = []
    for m in replayed['/clock']:
        clock = store.deserialize_cdr(m.data, 'rosgraph_msgs/msg/Clock').clock
        lag.append((m.log_time_ns * 1e-9 - t_ref_new) - (clock.sec + clock.nanosec * 1e-9 - t_ref_old))
    lag = np.abs(lag)
    print(f'/clock: {len(lag)} messages, |bag time - receive time| median {np.median(lag) * 1e3:.1f} ms, '
          f'p90 {np.percentile(lag, 90) * 1e3:.1f} ms, max {lag.max() * 1e3:.1f} ms')
    assert len(lag) > 100 and np.median(lag) < TIMING_MEDIAN_S and np.percentile(lag, 90) < TIMING_P90_S
