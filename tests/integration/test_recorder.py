"""The recorder as a process: a clean stop gives a complete rosbag2 bag that rosbags reads back
in full; a SIGKILL loses at most about one flush period.

Each test runs the installed ``recorder`` executable and a small publisher process (LeaderState
on /formation/leader, PoseStamped on /robot_1/pose at 20 Hz) on its own leased domain id (40-59)
with LOCALHOST discovery; waits use deadlines on observable events (subscription matched,
metadata.yaml counts); every process is stopped and its /dev/shm files removed.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import yaml
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader

from formation_coordinator import bagio
from formation_coordinator.processes import ProcessGroup, dds_environment, lease_domain

ROOT = pathlib.Path(__file__).resolve().parents[2]
RECORDER = ROOT / 'install' / 'formation_coordinator' / 'lib' / 'formation_coordinator' / 'recorder'
LEADER_TOPIC = '/formation/leader'
POSE_TOPIC = '/robot_1/pose'
RATE_HZ = 20.0
FLUSH_PERIOD_S = 0.5

# Publishes LeaderState (s0 = k) and PoseStamped (x = k) for k = 0..n-1 at rate_hz once both
# topics have a subscriber, then prints {'sent': {topic: n}, 'stamps_ns': {topic: [...]}}.
PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from formation_msgs.msg import LeaderState
from geometry_msgs.msg import PoseStamped
from formation_ros.qos import STREAM_QOS

duration_s, rate_hz, ack_timeout_s = (float(a) for a in sys.argv[1:4])
rclpy.init()
node = Node('recorder_test_publisher')
leader = node.create_publisher(LeaderState, '/formation/leader', STREAM_QOS)
pose = node.create_publisher(PoseStamped, '/robot_1/pose', STREAM_QOS)
deadline = time.monotonic() + 30.0
while min(leader.get_subscription_count(), pose.get_subscription_count()) == 0:
    if time.monotonic() > deadline:
        print(json.dumps({'error': 'no subscriber matched within 30 s'}), flush=True)
        sys.exit(3)
    rclpy.spin_once(node, timeout_sec=0.05)
stamps = {'/formation/leader': [], '/robot_1/pose': []}
n = int(round(duration_s * rate_hz))
t0 = time.monotonic()
for k in range(n):
    now = node.get_clock().now()
    msg = LeaderState()
    msg.header.stamp = now.to_msg()
    msg.header.frame_id = 'world'
    msg.s0 = float(k)
    leader.publish(msg)
    stamps['/formation/leader'].append(now.nanoseconds)
    p = PoseStamped()
    p.header.stamp = now.to_msg()
    p.header.frame_id = 'world'
    p.pose.position.x = float(k)
    p.pose.orientation.w = 1.0
    pose.publish(p)
    stamps['/robot_1/pose'].append(now.nanoseconds)
    time.sleep(max(0.0, t0 + (k + 1) / rate_hz - time.monotonic()))   # pacing, not a wait
if ack_timeout_s > 0:
    for pub in (leader, pose):
        pub.wait_for_all_acked(Duration(seconds=ack_timeout_s))
print(json.dumps({'sent': {t: len(s) for t, s in stamps.items()}, 'stamps_ns': stamps}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def wait_for(predicate, timeout_s: float, what: str, procs=()):
    """Poll ``predicate`` until it returns a truthy value or ``timeout_s`` passes (then fail)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            logs = '\n'.join(f'--- {p.name} ---\n{p.log_tail(30)}' for p in procs)
            pytest.fail(f'timed out after {timeout_s} s waiting for {what}\n{logs}')
        time.sleep(0.05)


def read_metadata(bag: pathlib.Path) -> dict | None:
    try:
        return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, TypeError, KeyError):
        return None


def metadata_count(bag: pathlib.Path) -> int:
    meta = read_metadata(bag)
    return meta['message_count'] if meta else 0


def publisher_report(proc) -> dict:
    lines = [ln for ln in proc.log_path.read_text().splitlines() if ln.startswith('{')]
    assert lines, f'publisher printed no report:\n{proc.log_tail(30)}'
    report = json.loads(lines[-1])
    assert 'error' not in report, report['error']
    return report


@pytest.fixture
def graph(tmp_path):
    """``(group, bag_dir)``: a process group on a leased domain id, always stopped and cleaned."""
    if not os.access(RECORDER, os.X_OK):
        pytest.fail(f'{RECORDER} is missing: run ./formation setup')
    lease = lease_domain(first=40, last=59)
    group = ProcessGroup(tmp_path / 'logs', dds_environment(lease.domain_id))
    try:
        yield group, tmp_path / 'bag'
    finally:
        group.stop(sigint_grace=10.0)
        lease.release()


def start_recorder(group: ProcessGroup, bag: pathlib.Path):
    return group.start('recorder', [str(RECORDER), '--ros-args', '-p', f'output_dir:={bag}',
                                    '-p', f'flush_period_s:={FLUSH_PERIOD_S}'])


def start_publisher(group: ProcessGroup, duration_s: float, ack_timeout_s: float):
    return group.start('publisher', [sys.executable, '-c', PUBLISHER, str(duration_s), str(RATE_HZ),
                                     str(ack_timeout_s)])


def test_clean_stop_gives_a_complete_bag(graph):
    group, bag = graph
    recorder = start_recorder(group, bag)
    publisher = start_publisher(group, duration_s=2.0, ack_timeout_s=5.0)
    wait_for(lambda: publisher.popen.poll() is not None, 60.0, 'the publisher to finish', [recorder, publisher])
    assert publisher.popen.returncode == 0, publisher.log_tail(30)
    sent = publisher_report(publisher)['sent']
    total = sum(sent.values())
    assert sent == {LEADER_TOPIC: 40, POSE_TOPIC: 40}
    wait_for(lambda: metadata_count(bag) >= total, 10.0, f'metadata.yaml to count {total} messages',
             [recorder, publisher])

    codes = group.stop(stages=[[recorder]], sigint_grace=10.0)
    assert codes['recorder'] == 0, recorder.log_tail(30)

    recorded = json.loads((bag / 'recorder_counts.json').read_text())
    assert recorded == sent
    assert bagio.bag_complete(bag)
    assert bagio.topic_counts(bag) == sent
    messages = list(bagio.read_bag(bag))
    assert len(messages) == total
    types = {m.topic: m.msgtype for m in messages}
    assert types == {LEADER_TOPIC: 'formation_msgs/msg/LeaderState', POSE_TOPIC: 'geometry_msgs/msg/PoseStamped'}
    assert [m.msg.s0 for m in messages if m.topic == LEADER_TOPIC] == [float(k) for k in range(40)]
    assert [m.msg.pose.position.x for m in messages if m.topic == POSE_TOPIC] == [float(k) for k in range(40)]
    assert all(m.msg.header.frame_id == 'world' for m in messages)
    stamps = [m.timestamp_ns for m in messages]
    assert stamps == sorted(stamps)

    meta = read_metadata(bag)
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == total
    assert meta['ros_distro'] == 'jazzy'
    assert meta['relative_file_paths'] == [f['path'] for f in meta['files']]
    assert {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']} == sent
    for entry in meta['topics_with_message_count']:
        qos = entry['topic_metadata']['offered_qos_profiles']
        assert [q['reliability'] for q in qos] == ['reliable'], qos
        assert entry['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    assert meta['duration']['nanoseconds'] == stamps[-1] - stamps[0]
    assert meta['starting_time']['nanoseconds_since_epoch'] == stamps[0]

    with Reader(bag) as reader:                       # rosbags' own rosbag2 reader, as ros2 bag would
        assert reader.message_count == total
        assert {c.topic: c.msgcount for c in reader.connections} == sent
        assert sum(1 for _ in reader.messages()) == total
    print(f'\nclean stop: sent {sent}, recorded {recorded}')


def test_sigkill_loses_at_most_about_one_flush_period(graph):
    group, bag = graph
    recorder = start_recorder(group, bag)
    publisher = start_publisher(group, duration_s=4.0, ack_timeout_s=0.0)
    # ~2.5 s into the recording: 50 messages (1.25 s of both topics) flushed and ~1.25 s more.
    wait_for(lambda: metadata_count(bag) >= 50, 30.0, 'metadata.yaml to count 50 messages', [recorder, publisher])
    time.sleep(1.25)                                  # let unflushed data accumulate: part of the test
    os.killpg(recorder.popen.pid, signal.SIGKILL)
    kill_ns = time.time_ns()
    recorder.popen.wait(timeout=10.0)
    wait_for(lambda: publisher.popen.poll() is not None, 30.0, 'the publisher to finish', [publisher])
    report = publisher_report(publisher)
    sent_before_kill = {t: sum(1 for s in stamps if s < kill_ns) for t, stamps in report['stamps_ns'].items()}

    assert not (bag / 'recorder_counts.json').exists()
    assert not bagio.bag_complete(bag)
    meta = read_metadata(bag)
    assert meta is not None and meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    mcap_file = bag / meta['relative_file_paths'][0]
    assert mcap_file.is_file()
    flushed = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}

    # mcap's own stream reader on the raw file: it stops where the footer is missing.
    raw = 0
    with open(mcap_file, 'rb') as f:
        with pytest.raises(Exception):                # EndOfFile (or a record cut short)
            for record in StreamReader(f).records:
                raw += isinstance(record, Message)

    recovered = bagio.topic_counts(bag)
    messages = list(bagio.read_bag(bag))
    assert len(messages) == raw == sum(recovered.values())
    for topic in (LEADER_TOPIC, POSE_TOPIC):
        assert recovered[topic] >= flushed.get(topic, 0) > 0          # all that metadata.yaml promised
        assert recovered[topic] <= sent_before_kill[topic]
    leader_s0 = [m.msg.s0 for m in messages if m.topic == LEADER_TOPIC]
    assert leader_s0 == [float(k) for k in range(recovered[LEADER_TOPIC])]
    lost_s = (kill_ns - max(m.timestamp_ns for m in messages)) * 1e-9
    assert lost_s < FLUSH_PERIOD_S + 0.5, f'last recovered message {lost_s:.3f} s before the kill'
    with pytest.raises(Exception):                    # rosbags needs the footer: why bagio falls back
        with Reader(bag) as reader:
            list(reader.messages())
    print(f'\nSIGKILL: sent before kill {sent_before_kill}, metadata.yaml {flushed}, recovered {recovered}, '
          f'last recovered message {lost_s:.3f} s before the kill')


def test_refuses_a_non_empty_output_dir(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'other.txt').write_text('not ours')
    lease = lease_domain(first=40, last=59)
    try:
        result = subprocess.run([str(RECORDER), '--ros-args', '-p', f'output_dir:={bag}'],
                                env=dds_environment(lease.domain_id), capture_output=True, text=True, timeout=60)
    finally:
        lease.release()
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'output_dir' in result.stderr + result.stdout
    assert sorted(p.name for p in bag.iterdir()) == ['other.txt']
