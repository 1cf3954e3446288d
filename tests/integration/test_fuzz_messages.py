"""Integration: the message fuzzer (issue 14 item 6) against a converging wall-time run.

The ``fuzzer`` node publishes, on every topic that a node of the graph subscribes to, ten times
the topic's rate of bad messages for 10 s: random bytes, truncated CDR and huge length fields
(rclpy drops them before any callback), NaN and infinite
fields, wrong frames, unknown and negative ids, neighbour sets naming their observer or a robot
twice, arrays of mismatched and huge length, stamps 10^3-10^6 s off. Every node stays up (the
run ends normally: the runner fails a run whose node exits), counts what it dropped, and the
formation still converges as far as without the fuzzer.
"""

from __future__ import annotations

import functools
import json
import re
import struct
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from formation_bag import CdrCodec, iter_raw_messages, message_class
from formation_core.scenario import load_scenario
from formation_coordinator.nodes.fuzzer import FuzzerNode, stamp_parts
from formation_coordinator.runner import RunOptions
from formation_coordinator.runner.processes import ProcessGroup, dds_environment, find_executable
from formation_ros import conversions as conv
from formation_ros import names

from .graph_helpers import CONFIG

pytestmark = pytest.mark.integration

SCENARIO = CONFIG / 'hexagon_global.yaml'
HEX = load_scenario(SCENARIO)
FUZZ_S = 10.0
RATE_FACTOR = 10.0


def _max_count(log, pattern: str) -> int:
    """The largest running drop count a node logged (its warnings are throttled: a lower bound)."""
    counts = [int(m) for m in re.findall(pattern, log.read_text(errors='replace'))]
    return max(counts, default=0)


def _genuine_statuses(bag, robot_id: int) -> list[tuple[conv.StatusArrays, int]]:
    """Robot ``robot_id``'s own statuses in the bag, with their ``dropped_messages``: decodable,
    valid for its topic, stamped within a second of their log time (the fuzzer's are not: that is
    what makes each of them bad)."""
    decode = CdrCodec('formation_msgs/msg/RobotStatus').decode
    out = []
    for raw in iter_raw_messages(bag, topics=[names.robot_topic(robot_id, names.STATUS)]):
        try:
            msg = decode(raw.data)
            status = conv.status_arrays(msg, expected_id=robot_id)
        except ValueError:                               # undecodable, or conv.BadMessage (a ValueError)
            continue
        if abs(status.stamp_ns - raw.log_time_ns) < 1e9:
            out.append((raw.log_time_ns, status, int(msg.dropped_messages)))
    return [(s, d) for _, s, d in sorted(out, key=lambda r: r[0])]


def test_fuzzed_messages_are_dropped_and_the_formation_still_converges(tmp_path, domain_lease, background_run):
    out = tmp_path / 'run'
    run = background_run(SCENARIO, RunOptions(out_dir=out, duration=32.0, clock='wall', quiet=True, markers=True))
    run.wait_started()
    report = tmp_path / 'fuzz.json'
    group = ProcessGroup(tmp_path / 'fuzz_logs', dds_environment(domain_lease.domain_id))
    try:                                          # the run always ends (its duration) and stops its nodes
        fuzzer = group.start('fuzzer', [
            str(find_executable('formation_coordinator', 'fuzzer')), '--ros-args', '-p', f'scenario_file:={SCENARIO}',
            '-p', f'duration_s:={FUZZ_S}', '-p', f'rate_factor:={RATE_FACTOR}', '-p', 'discovery_s:=2.0',
            '-p', f'report_file:={report}'])
        deadline = time.monotonic() + 90.0
        while fuzzer.popen.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        fuzzer_code = fuzzer.popen.returncode
    finally:
        group.stop(sigint_grace=5.0)
        summary = run.join(timeout=120.0)        # raises if a node of the graph exited
    assert fuzzer_code == 0, fuzzer.log_tail(40)
    sent = json.loads(report.read_text())

    # Every input of every node was fuzzed, at about ten times its rate.
    ids = [int(i) for i in HEX.ids]
    inputs = ({names.LEADER_STATE, names.SENSING_GRAPH}
              | {names.robot_topic(i, t) for i in ids for t in (names.POSE, names.NEIGHBOURS, names.STATUS)})
    assert inputs <= set(sent['sent']), sorted(inputs - set(sent['sent']))
    for topic in inputs:
        kinds = sent['sent'][topic]
        assert {'random_bytes', 'truncated', 'nan', 'wrong_frame', 'wrong_stamp'} <= set(kinds), (topic, kinds)
    leader_sent = sum(sent['sent'][names.LEADER_STATE].values())
    assert leader_sent >= 0.5 * RATE_FACTOR * HEX.rates.leader_hz * FUZZ_S, leader_sent

    # Each node counted drops (robots in their statuses and logs, the others in their logs).
    logs = out / 'logs'
    statuses = {robot_id: _genuine_statuses(out / 'bag', robot_id) for robot_id in ids}
    dropped = {robot_id: max(d for _, d in statuses[robot_id]) for robot_id in ids}
    assert all(d > 0 for d in dropped.values()), dropped
    assert _max_count(logs / 'range_sensor_sim.log', r'\((\d+) so far\)') > 0
    assert _max_count(logs / 'leader.log', r'dropped status \((\d+) so far\)') > 0
    assert _max_count(logs / 'monitor.log', r'dropped message \((\d+) so far\)') > 0
    assert _max_count(logs / 'markers.log', r'dropped message \((\d+) so far\)') > 0
    for robot_id in ids:
        assert _max_count(logs / f'robot_{robot_id}.log', r'\((\d+) so far\)') > 0, robot_id

    # The formation converges: the references' F falls as in an unfuzzed run (<= 1e-3 F(0) in 32 s).
    assert summary['formation_value_end'] <= 1e-3 * summary['formation_value_start'], summary
    # The robots' own statuses move smoothly: no step beyond the speed limit, no position 20 m away.
    vmax = max(model.max_speed for model in HEX.robot_models)
    for robot_id in ids:
        stamps = np.array([s.stamp_ns for s, _ in statuses[robot_id]]) * 1e-9
        pos = np.array([s.position for s, _ in statuses[robot_id]])
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.maximum(np.diff(stamps), 1e-3)
        assert np.all(speed <= vmax * 1.01 + 1e-9), (robot_id, float(speed.max()))
    print(f'\nfuzzed {sum(sum(k.values()) for k in sent["sent"].values())} messages on {len(sent["sent"])} topics; '
          f'robots dropped {dropped}; F {summary["formation_value_start"]:.3g} -> '
          f'{summary["formation_value_end"]:.3g} m^4')


# --- the fuzzer never sends a message a receiver should take ---------------------------------------

#: The kinds no decoder may decode (module docstring of formation_coordinator.nodes.fuzzer).
UNDECODABLE = frozenset({'random_bytes', 'truncated', 'huge_length'})
#: The robot whose topics are fuzzed here (the receiver is robot 1, or a shared node).
ROBOT = 1


def _receiver_check(msgtype: str, topic_robot: int, ids):
    """What a node of the graph checks on a message of ``msgtype`` (the same conversions it uses)."""
    if msgtype == 'geometry_msgs/msg/PoseStamped':
        return conv.pose_position
    if msgtype == 'formation_msgs/msg/NeighbourSet':
        return lambda m: conv.neighbour_arrays(m, expected_observer=topic_robot)
    if msgtype == 'formation_msgs/msg/NeighbourSets':
        return conv.neighbour_sets_arrays
    if msgtype == 'formation_msgs/msg/RobotStatus':
        return lambda m: conv.status_arrays(m, expected_id=topic_robot)
    if msgtype == 'formation_msgs/msg/LeaderState':
        return conv.leader_arrays
    assert msgtype == 'formation_msgs/msg/SensingGraph'
    return lambda m: (conv.check_frame(m.header), conv.graph_adjacency(m, ids), conv.graph_positions(m))


def _decoder_refusal(decoder: str, msgtype: str) -> tuple[type[Exception], str]:
    """The exception and the message (a regular expression) with which ``decoder`` refuses bytes
    that are not a ``msgtype``. Any other exception is a crash of the decoder, not a refusal."""
    if decoder == 'rclpy':
        return RuntimeError, r'^failed to deserialize ROS message'         # rclpy's RMWError, a RuntimeError
    return ValueError, rf'^not a serialized {re.escape(msgtype)} \(\d+ bytes\)'  # formation_bag.CdrCodec


_STAMP_AHEAD = r"header\.stamp must be at most 1 s ahead of this node's clock"
_STAMP_OLDER = r'header\.stamp must not be older than the last one taken'
_SENSED_STAMPS = r'stamps must lie within 60 s before and 1 s after header\.stamp'
_SETS_LENGTHS = r'ids, positions and stamps must hold 1, 3 and 1 numbers per entry'


def _expected_rules(msgtype: str, robot: int, huge: int) -> dict[str, str]:
    """For each semantic kind of the fuzzer's pool of ``msgtype``, the rule (a regular expression
    of the BadMessage text, which names the field) the receiver must refuse it by. One kind may
    break one of a few rules: ``unknown_id`` of a neighbour set is an unknown observer, the
    observer among its ids or an id twice; a ``wrong_stamp`` is ahead of the receiver's clock or
    older than what it took last, or for a neighbour set per-id stamps far from its own."""
    common = {'wrong_frame': r"header\.frame_id must be 'world', got ",
              'wrong_stamp': f'({_STAMP_AHEAD}|{_STAMP_OLDER})'}
    per_type = {
        'geometry_msgs/msg/PoseStamped': {
            'nan': r'pose\.(position|orientation) must be finite, got ', 'inf': r'pose\.position must be finite, got '},
        'formation_msgs/msg/NeighbourSet': {
            'nan': r'positions must be finite, got ', 'inf': r'stamps must be finite, got ',
            'unknown_id': rf'(robot_id must be {robot} \(this robot\), got {robot + 1000}'
                          rf'|ids must not name the observer {robot}, got |ids must be distinct, got )',
            'negative_id': rf'robot_id must be {robot} \(this robot\), got {2**32 - 1}$',
            'mismatched_arrays': r'(positions must hold 3 numbers per id|stamps must hold one time per id)',
            'huge_arrays': rf'positions must hold 3 numbers per id \({3 * huge}\), got ',
            'wrong_stamp': _SENSED_STAMPS},
        'formation_msgs/msg/NeighbourSets': {
            'nan': r'positions must be finite, got ', 'inf': r'stamps must be finite, got ',
            'unknown_id': r"(ids must not name their own observer|each observer's ids must be distinct)$",
            'duplicate_ids': r'observer_ids must be distinct, got ',
            'mismatched_arrays': _SETS_LENGTHS, 'huge_arrays': rf'{_SETS_LENGTHS} \(sum\(counts\) = {huge}\)',
            'wrong_stamp': _SENSED_STAMPS},
        'formation_msgs/msg/RobotStatus': {
            'nan': r'(position|reference|reference_relative) must be finite, got ',
            'inf': r'tracking_error must be finite, got ',
            'unknown_id': rf"robot_id {robot + 1000} published on robot {robot}'s status topic$",
            'negative_id': rf"robot_id {2**32 - 1} published on robot {robot}'s status topic$"},
        'formation_msgs/msg/LeaderState': {
            'nan': r's0, s0_rate must be finite, got ', 'inf': r'velocity must be finite, got '},
        'formation_msgs/msg/SensingGraph': {
            'nan': r'sensing_ranges must be finite and >= 0, got ',
            'unknown_id': r'(sensing graph names unknown robots \[\d+\]|edge \d+->\d+ names an unknown robot$)',
            'negative_id': rf'sensing graph names unknown robots \[{2**32 - 1}\]',
            'mismatched_arrays': r'(positions and sensing_ranges must hold 3 and 1 numbers per robot id'
                                 r'|sensing graph names unknown robots \[\] or has unpaired edges)',
            'huge_arrays': r'sensing graph names unknown robots \[\d+, \d+, '},
    }
    return {**common, **per_type[msgtype]}


def _outcome(decode, refusal: tuple[type[Exception], str], check, rules: dict[str, str], kind: str, data: bytes,
             now: float) -> str | None:
    """None if the entry is refused as its kind must be: undecodable kinds by the decoder's own
    refusal, the others by their rule (:func:`_expected_rules`) after decoding; else what went wrong."""
    error, pattern = refusal
    try:
        msg = decode(data)
    except error as exc:
        if not re.search(pattern, str(exc)):
            return f'decoder crashed: {type(exc).__name__}: {exc}'
        return None if kind in UNDECODABLE else f'undecodable, not refused by its rule: {exc}'
    except Exception as exc:                             # noqa: BLE001 - a decoder crash is a failure, not a refusal
        return f'decoder crashed: {type(exc).__name__}: {exc}'
    if kind in UNDECODABLE:
        return 'decoded, though no decoder may decode it'
    if kind not in rules:
        return f'no rule of the receiver for the kind {kind!r}'
    guard = conv.StampGuard()
    guard.last = now - 0.05                              # the receiver took a good message 50 ms ago
    try:
        check(msg)
        guard.admit(msg.header.stamp, now)
    except conv.BadMessage as exc:
        return None if re.match(rules[kind], str(exc)) else f'refused by another rule: {exc}'
    except Exception as exc:                             # noqa: BLE001 - a receiver's check must not crash either
        return f'the receiver check crashed: {type(exc).__name__}: {exc}'
    return 'accepted by the receiver'


@pytest.mark.parametrize('topic, msgtype', [
    (names.robot_topic(ROBOT, names.POSE), 'geometry_msgs/msg/PoseStamped'),
    (names.robot_topic(ROBOT, names.NEIGHBOURS), 'formation_msgs/msg/NeighbourSet'),
    (names.NEIGHBOUR_SETS, 'formation_msgs/msg/NeighbourSets'),
    (names.robot_topic(ROBOT, names.STATUS), 'formation_msgs/msg/RobotStatus'),
    (names.LEADER_STATE, 'formation_msgs/msg/LeaderState'),
    (names.SENSING_GRAPH, 'formation_msgs/msg/SensingGraph'),
])
def test_every_fuzzed_message_breaks_a_rule_its_receiver_checks(in_process, topic, msgtype):
    """Each message of the fuzzer's pools, with its header stamp written as at publication, is
    refused as its kind says: random bytes, truncated CDR and huge length fields by the decoder's
    own refusal (rclpy's RMWError, formation_bag.CdrCodec's ValueError), every other kind by the
    receiver's check of the field it breaks (BadMessage, matched by its text). A decoder or check
    that raises anything else crashed, which is a failure, as is an entry decoded or accepted
    where it must not be: so a run that converges under the fuzzer converges because the receivers
    drop what they must, not because nothing was bad. Decoded as every receiver decodes: by rclpy,
    for a callback."""
    fuzzer = in_process.add(FuzzerNode, scenario_file=str(SCENARIO), seed=3)
    pool = fuzzer._pool(topic, msgtype)
    robot = fuzzer._robot_of(topic) or ROBOT
    check = _receiver_check(msgtype, robot, [int(i) for i in HEX.ids])
    rules = _expected_rules(msgtype, robot, fuzzer.config.huge_length)
    now = time.time()
    fresh = struct.pack('<iI', *stamp_parts(now))
    decoders = {'rclpy': functools.partial(deserialize_message, message_type=message_class(msgtype))}
    kinds = {kind for kind, _, _ in pool.entries}
    assert {'nan', 'wrong_frame', 'wrong_stamp'} | UNDECODABLE <= kinds, kinds
    for decoder, decode in decoders.items():
        refused, wrong = 0, []
        for k, (kind, data, patch) in enumerate(pool.entries):
            if patch and len(data) >= 12:
                data = data[:4] + fresh + data[12:]
            problem = _outcome(decode, _decoder_refusal(decoder, msgtype), check, rules, kind, data, now)
            if problem is None:
                refused += 1
            else:
                wrong.append((k, kind, problem))
        assert wrong == [], (decoder, wrong)
        assert refused == len(pool.entries) > 0, (decoder, refused, len(pool.entries))
