"""The recorder as a process: a clean stop gives a complete rosbag2 bag that rosbags reads back
in full; a SIGKILL loses at most about one flush period; a recorder restarted with append:=true
after a SIGKILL continues the same bag in a second file.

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
import threading
import time

import pytest
from mcap.exceptions import EndOfFile
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader, ReaderError

import formation_bag
from formation_coordinator.runner.processes import ProcessGroup, dds_environment, lease_domain

from .fault_helpers import wait_until

pytestmark = pytest.mark.integration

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
from rclpy.qos import QoSProfile, ReliabilityPolicy

duration_s, rate_hz, ack_timeout_s = (float(a) for a in sys.argv[1:4])
if sys.argv[4] == 'stream':
    # The graph's wall-time publishers: reliable, transient local, keep last 1000.
    from formation_ros.qos import STREAM_QOS as QOS
else:
    # Reliable, volatile, keep last 10: the restart test bounds the burst a restarted recorder
    # receives from the writer's unacknowledged samples by this depth.
    QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
rclpy.init()
node = Node('recorder_test_publisher')
leader = node.create_publisher(LeaderState, '/formation/leader', QOS)
pose = node.create_publisher(PoseStamped, '/robot_1/pose', QOS)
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
    """:func:`wait_until` ``predicate``, failing with the log tails of ``procs``."""
    return wait_until(predicate, timeout_s, what,
                      lambda: '\n'.join(f'--- {p.name} ---\n{p.log_tail(30)}' for p in procs))


def read_metadata(bag: pathlib.Path) -> dict | None:
    return formation_bag.read_metadata(bag)[0]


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


def start_recorder(group: ProcessGroup, bag: pathlib.Path, name: str = 'recorder', append: bool = False):
    return group.start(name, [str(RECORDER), '--ros-args', '-p', f'output_dir:={bag}',
                              '-p', f'flush_period_s:={FLUSH_PERIOD_S}', '-p', f'append:={str(append).lower()}'])


def start_publisher(group: ProcessGroup, duration_s: float, ack_timeout_s: float, qos: str = 'volatile'):
    """The publisher process; ``qos`` 'volatile' (reliable, keep last 10) or 'stream' (STREAM_QOS)."""
    return group.start('publisher', [sys.executable, '-c', PUBLISHER, str(duration_s), str(RATE_HZ),
                                     str(ack_timeout_s), qos])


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

    loss = json.loads((bag / 'recorder_counts.json').read_text())
    recorded = {t: c['in_bag'] for t, c in loss.items()}
    assert recorded == sent
    # The recorder's own count: every sequence number of the publisher, nothing lost.
    assert {t: (c['published'], c['recorded'], c['gaps'], c['lost']) for t, c in loss.items()} == {
        t: (n, n, 0, 0) for t, n in sent.items()}
    assert formation_bag.bag_complete(bag)
    assert formation_bag.topic_counts(bag) == sent
    messages = list(formation_bag.read_bag(bag))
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

    assert not formation_bag.bag_complete(bag)
    meta = read_metadata(bag)
    assert meta is not None and meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    mcap_file = bag / meta['relative_file_paths'][0]
    assert mcap_file.is_file()
    flushed = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}

    # mcap's own stream reader on the raw file: it stops where the footer is missing.
    raw = 0
    with open(mcap_file, 'rb') as f:
        with pytest.raises(EndOfFile):                # no footer: the stream ends inside the data section
            for record in StreamReader(f).records:
                raw += isinstance(record, Message)

    recovered = formation_bag.topic_counts(bag)
    messages = list(formation_bag.read_bag(bag))
    assert len(messages) == raw == sum(recovered.values())
    for topic in (LEADER_TOPIC, POSE_TOPIC):
        assert recovered[topic] >= flushed.get(topic, 0) > 0          # all that metadata.yaml promised
        assert recovered[topic] <= sent_before_kill[topic]
    leader_s0 = [m.msg.s0 for m in messages if m.topic == LEADER_TOPIC]
    assert leader_s0 == [float(k) for k in range(recovered[LEADER_TOPIC])]
    # The loss count of the last flush (rewritten with it): what the bag held then, none lost.
    loss = json.loads((bag / 'recorder_counts.json').read_text())
    for topic in (LEADER_TOPIC, POSE_TOPIC):
        c = loss[topic]
        assert 0 < c['recorded'] == c['published'] <= recovered[topic] and c['lost'] == 0, c
    lost_s = (kill_ns - max(m.timestamp_ns for m in messages)) * 1e-9
    assert lost_s < FLUSH_PERIOD_S + 0.5, f'last recovered message {lost_s:.3f} s before the kill'
    # rosbags needs the footer: why formation_bag walks the file.
    with pytest.raises(ReaderError, match='File end magic is invalid'):
        with Reader(bag) as reader:
            list(reader.messages())
    print(f'\nSIGKILL: sent before kill {sent_before_kill}, metadata.yaml {flushed}, recovered {recovered}, '
          f'last recovered message {lost_s:.3f} s before the kill')


def test_restarted_with_append_the_recorder_continues_the_bag(graph):
    """SIGKILL mid-run, then a new recorder with append:=true on the same output_dir: one bag of two
    files, the first rewritten whole, counts cumulative, the gap between the files reported."""
    group, bag = graph
    first = start_recorder(group, bag)
    publisher = start_publisher(group, duration_s=6.0, ack_timeout_s=0.0)
    wait_for(lambda: metadata_count(bag) >= 40, 30.0, 'metadata.yaml to count 40 messages', [first, publisher])
    os.killpg(first.popen.pid, signal.SIGKILL)
    first.popen.wait(timeout=10.0)
    flushed = metadata_count(bag)
    second = start_recorder(group, bag, name='recorder_2', append=True)

    def second_file_written():
        meta = read_metadata(bag)
        return meta and len(meta['files']) == 2 and meta['files'][1]['message_count'] > 0
    wait_for(second_file_written, 30.0, 'the restarted recorder to write its file', [second, publisher])
    wait_for(lambda: publisher.popen.poll() is not None, 60.0, 'the publisher to finish', [second, publisher])
    codes = group.stop(stages=[[second]], sigint_grace=10.0)
    assert codes['recorder_2'] == 0, second.log_tail(30)
    assert 'continuing the bag' in second.log_path.read_text()
    sent = publisher_report(publisher)['sent']

    meta = read_metadata(bag)
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap']
    assert formation_bag.bag_complete(bag)                     # bag_0 rewritten whole, bag_1 closed
    counts = formation_bag.topic_counts(bag)
    loss = json.loads((bag / 'recorder_counts.json').read_text())
    assert {t: c['in_bag'] for t, c in loss.items()} == counts
    assert {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']} == counts
    assert [f['message_count'] for f in meta['files']] == [
        sum(formation_bag.topic_counts(bag / f['path']).values()) for f in meta['files']]
    assert meta['files'][0]['message_count'] >= flushed
    with Reader(bag) as reader:                                # one bag for rosbag2 readers
        assert reader.message_count == sum(counts.values()) == sum(1 for _ in reader.messages())

    # Each file holds a contiguous run k = 0, 1, 2, ... of each topic (s0 = k, x = k); the run between
    # them is what the recorder missed, and the gap between the files says how long that was.
    missed = {}
    for topic, value in ((LEADER_TOPIC, lambda m: m.s0), (POSE_TOPIC, lambda m: m.pose.position.x)):
        runs = [[int(value(m.msg)) for m in formation_bag.read_bag(bag / name, topics=[topic])]
                for name in meta['relative_file_paths']]
        for run in runs:
            assert run == list(range(run[0], run[0] + len(run))), (topic, run)
        assert runs[0][0] == 0 and runs[1][-1] == sent[topic] - 1, topic
        missed[topic] = runs[1][0] - runs[0][-1] - 1
        assert sent[topic] - counts[topic] == missed[topic] > 0, topic
        # The second recorder continued the first's count: the outage is lost, by sequence number.
        assert (loss[topic]['published'], loss[topic]['recorded'], loss[topic]['lost']) == (
            sent[topic], counts[topic], missed[topic]), (topic, loss[topic])
    # The gap is in receive time: the last message before the kill to the first after the restart.
    # The first messages after it are published since the new subscription matched and can arrive
    # in one burst up to the publisher's KEEP_LAST depth (10) late; before the kill they were on time.
    (gap,) = formation_bag.file_gaps(bag)
    stamps = [[m.timestamp_ns for m in formation_bag.read_bag(bag / name)] for name in meta['relative_file_paths']]
    assert (gap.before, gap.after, gap.end_ns, gap.start_ns) == ('bag_0.mcap', 'bag_1.mcap', max(stamps[0]),
                                                                 min(stamps[1]))
    published_gap_s = (missed[LEADER_TOPIC] + 1) / RATE_HZ
    assert published_gap_s - 0.05 <= gap.gap_s <= published_gap_s + 10 / RATE_HZ + 0.25, (gap.gap_s, published_gap_s)
    print(f'\nrestart: sent {sent}, recorded {counts} in 2 files; missed {missed} (published over '
          f'{published_gap_s:.3f} s), gap {gap.gap_s:.3f} s between the files')


def test_a_restarted_recorder_takes_the_outage_from_transient_local_writers(graph):
    """With the graph's publisher profile (STREAM_QOS, transient local, keep last 1000) a recorder
    killed and restarted with append:=true loses nothing: the writers deliver their history to the
    new subscription, the restarted recorder drops what the bag already holds (by source timestamp)
    and records the rest, so the bag holds every message exactly once, across two files."""
    group, bag = graph
    first = start_recorder(group, bag)
    publisher = start_publisher(group, duration_s=6.0, ack_timeout_s=10.0, qos='stream')
    wait_for(lambda: metadata_count(bag) >= 40, 30.0, 'metadata.yaml to count 40 messages', [first, publisher])
    time.sleep(0.3)                                   # unflushed messages at the kill: recovered too
    os.killpg(first.popen.pid, signal.SIGKILL)
    first.popen.wait(timeout=10.0)
    time.sleep(1.0)                                   # an outage: messages published while no recorder runs
    second = start_recorder(group, bag, name='recorder_2', append=True)
    wait_for(lambda: publisher.popen.poll() is not None, 60.0, 'the publisher to finish', [second, publisher])
    assert publisher.popen.returncode == 0, publisher.log_tail(30)
    codes = group.stop(stages=[[second]], sigint_grace=10.0)
    assert codes['recorder_2'] == 0, second.log_tail(30)
    sent = publisher_report(publisher)['sent']

    meta = read_metadata(bag)
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap']
    loss = json.loads((bag / 'recorder_counts.json').read_text())
    for topic, value in ((LEADER_TOPIC, lambda m: m.s0), (POSE_TOPIC, lambda m: m.pose.position.x)):
        runs = [[int(value(m.msg)) for m in formation_bag.read_bag(bag / name, topics=[topic])]
                for name in meta['relative_file_paths']]
        assert runs[0] and runs[1], (topic, runs)
        assert runs[0] + runs[1] == list(range(sent[topic])), (topic, runs)   # each message once, in order
        assert loss[topic]['already_recorded'] > 0, (topic, loss[topic])      # history it dropped
        assert (loss[topic]['published'], loss[topic]['in_bag'], loss[topic]['lost']) == (
            sent[topic], sent[topic], 0), (topic, loss[topic])
    print(f'\nrestart with transient-local writers: sent {sent}, files {[f["message_count"] for f in meta["files"]]}, '
          f'dropped as already recorded {[c["already_recorded"] for c in loss.values()]}')


def test_refuses_a_non_empty_output_dir(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'other.txt').write_text('not ours')
    lease = lease_domain(first=40, last=59)
    try:
        results = [subprocess.run([str(RECORDER), '--ros-args', '-p', f'output_dir:={bag}', '-p', f'append:={a}'],
                                  env=dds_environment(lease.domain_id), capture_output=True, text=True, timeout=60)
                   for a in ('false', 'true')]
    finally:
        lease.release()
    for result, why in zip(results, ('must not exist or be an empty directory', 'holds no rosbag2 bag to continue')):
        assert result.returncode == 2, result.stdout + result.stderr
        assert 'output_dir' in result.stderr + result.stdout and why in result.stderr + result.stdout
    assert sorted(p.name for p in bag.iterdir()) == ['other.txt']


def test_the_log_time_is_when_dds_received_the_sample_not_when_the_recorder_ran(in_process, tmp_path):
    """As rosbag2 Jazzy: a recorder whose executor is busy does not delay the bag's log times."""
    from formation_msgs.msg import LeaderState

    from formation_coordinator.nodes.recorder import RecorderNode
    from formation_ros.qos import STREAM_QOS
    bag = tmp_path / 'bag'
    recorder = in_process.add(RecorderNode, output_dir=str(bag), topic_regex=LEADER_TOPIC, discovery_period_s=0.1)
    pub = in_process.probe('sender').create_publisher(LeaderState, LEADER_TOPIC, STREAM_QOS)
    in_process.spin_until(lambda: pub.get_subscription_count() == 1, 20.0, 'the recorder to subscribe')
    sent_ns = time.time_ns()
    pub.publish(LeaderState())
    busy_s = 1.0
    time.sleep(busy_s)                                   # the executor does not run: DDS still receives
    ran_ns = time.time_ns()
    in_process.spin_until(lambda: recorder.counts[LEADER_TOPIC].recorded == 1, 20.0, 'the recorder to write it')
    recorder.destroy_node()
    (message,) = list(formation_bag.iter_raw_messages(bag))
    assert sent_ns <= message.log_time_ns < sent_ns + 0.5 * busy_s * 1e9 < ran_ns, (message.log_time_ns - sent_ns)
    assert sent_ns <= message.publish_time_ns <= message.log_time_ns


def test_a_silent_subscription_is_made_again_and_gets_the_writers_history(in_process, tmp_path, monkeypatch):
    """A transient-local subscription that matched its publisher and receives nothing (a Fast DDS
    reader matched late that never gets its samples, eProsima/Fast-DDS#3822: seen as a restarted
    recorder that recorded none of a topic for 25 s) is made again after RESUBSCRIBE_AFTER_S. The
    new reader gets the writer's history, so nothing is lost, and nothing is written twice."""
    from formation_msgs.msg import LeaderState

    from formation_coordinator.nodes import recorder as recorder_module
    from formation_coordinator.nodes.recorder import RecorderNode
    from formation_ros.qos import STREAM_QOS
    monkeypatch.setattr(recorder_module, 'RESUBSCRIBE_AFTER_S', 1.0)
    bag = tmp_path / 'bag'
    pub = in_process.probe('sender').create_publisher(LeaderState, LEADER_TOPIC, STREAM_QOS)
    for k in range(5):
        pub.publish(LeaderState(s0=float(k)))            # before the recorder: the writer's history
    deaf = [True]
    subscribe = RecorderNode.create_subscription

    def create_subscription(node, msg_type, topic, callback, *args, **kwargs):
        if topic == LEADER_TOPIC and deaf:
            deaf.clear()
            callback = lambda *_: None                   # noqa: E731 - matched, and never gets a sample
        return subscribe(node, msg_type, topic, callback, *args, **kwargs)
    monkeypatch.setattr(RecorderNode, 'create_subscription', create_subscription)
    recorder = in_process.add(RecorderNode, output_dir=str(bag), topic_regex=LEADER_TOPIC, discovery_period_s=0.1)
    in_process.spin_until(lambda: LEADER_TOPIC in recorder.counts and recorder.counts[LEADER_TOPIC].recorded == 5,
                          20.0, 'the recorder to subscribe again and write the history')
    for k in range(5, 8):
        pub.publish(LeaderState(s0=float(k)))
    in_process.spin_until(lambda: recorder.counts[LEADER_TOPIC].recorded == 8, 20.0, 'the recorder to write them')
    # The publisher stops, matched: its topic is silent again and subscribed again after 1 s, and the
    # history the new reader gets is in the bag already, so it is dropped, not written twice.
    in_process.spin_until(lambda: recorder.counts[LEADER_TOPIC].already_recorded >= 8, 20.0,
                          'the silent stream to be subscribed again')
    counts = recorder.loss_counts()[LEADER_TOPIC]
    recorder.destroy_node()
    assert counts['resubscribed'] >= 2 and (counts['recorded'], counts['lost']) == (8, 0), counts
    assert [m.msg.s0 for m in formation_bag.read_bag(bag)] == [float(k) for k in range(8)]


def test_a_stopped_recorder_that_hangs_closes_its_bag_from_the_watchdog(in_process, tmp_path):
    """A recorder whose process does not get to destroy_node after the stop (Fast DDS hanging on the
    way out) closes the bag from its watchdog: complete, with what it received; a later message is
    not written to the closed bag, and destroying the node after that is harmless."""
    from formation_msgs.msg import LeaderState

    from formation_coordinator.nodes.recorder import RecorderNode
    from formation_ros.qos import STREAM_QOS
    bag = tmp_path / 'bag'
    recorder = in_process.add(RecorderNode, output_dir=str(bag), topic_regex=LEADER_TOPIC, discovery_period_s=0.1)
    stop = threading.Event()
    recorder.close_when_stalled(stop, deadline_s=0.3)
    pub = in_process.probe('sender').create_publisher(LeaderState, LEADER_TOPIC, STREAM_QOS)
    in_process.spin_until(lambda: pub.get_subscription_count() == 1, 20.0, 'the recorder to subscribe')
    for _ in range(3):
        pub.publish(LeaderState())
    in_process.spin_until(lambda: recorder.counts[LEADER_TOPIC].recorded == 3, 20.0, 'the recorder to write them')
    stopped = time.monotonic()
    stop.set()                                           # the stop: the node itself never closes the bag
    # The executor goes on spinning the node (it does not close the bag itself); the watchdog
    # closes it, not before its deadline (a close seen later only means this thread looked later).
    in_process.spin_until(lambda: formation_bag.bag_complete(bag), 10.0, 'the watchdog to close the bag')
    closed_after = time.monotonic() - stopped
    assert closed_after >= 0.3, f'the bag was closed {closed_after:.3f} s after the stop, before the deadline'
    assert len(list(formation_bag.iter_raw_messages(bag))) == 3
    pub.publish(LeaderState())                           # after the close: dropped, not written
    in_process.spin_for(0.3)
    assert recorder.counts[LEADER_TOPIC].recorded == 3
    recorder.destroy_node()                              # the node's own close is then a no-op
    assert formation_bag.bag_complete(bag) and len(list(formation_bag.iter_raw_messages(bag))) == 3


class _BatchGate:
    """``formation_ros.node_main.time`` in a test: the batched spin's sleep of ``batch_s`` waits
    until :meth:`release` (one batch per release) and counts the batches, so a test decides when
    a batch runs instead of timing the callbacks; every other use of ``time`` is the real one."""

    def __init__(self, batch_s: float) -> None:
        self._batch_s = batch_s
        self._gate = threading.Semaphore(0)
        self.batch = 0                               # batches begun: a callback runs in batch self.batch

    def sleep(self, seconds: float) -> None:
        if seconds != self._batch_s:
            time.sleep(seconds)
            return
        self._gate.acquire()
        self.batch += 1

    def release(self, batches: int = 1) -> None:
        for _ in range(batches):
            self._gate.release()

    def __getattr__(self, name: str):
        return getattr(time, name)


def test_a_batched_spin_runs_what_came_meanwhile_in_one_go(in_process, monkeypatch):
    """formation_ros.node_main.spin_until_shutdown(batch_s=...): how the recorder
    spins. Ten messages on each of two topics, acknowledged by the subscriber while the spin
    sleeps out its batch period, run no callback until the batch, and then all of them in that one
    batch, each topic in order (one wake per batch, not one per message); the loop ends when the
    context shuts down. The batch's sleep is gated by the test (:class:`_BatchGate`), so nothing
    here depends on how fast the machine is."""
    import rclpy
    from formation_msgs.msg import LeaderState
    from rclpy.duration import Duration
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from formation_ros import node_main
    from formation_ros.node_main import spin_until_shutdown
    from formation_ros.qos import STREAM_QOS
    batch_s = 0.25
    gate = _BatchGate(batch_s)
    monkeypatch.setattr(node_main, 'time', gate)
    got: dict[str, list[tuple[int, float]]] = {'a': [], 'b': []}     # (batch, s0) per callback
    node = Node('batched', context=in_process.context)
    topics = {'a': LEADER_TOPIC, 'b': LEADER_TOPIC + '_b'}
    for key, topic in topics.items():
        node.create_subscription(LeaderState, topic, lambda m, key=key: got[key].append((gate.batch, m.s0)),
                                 STREAM_QOS)
    probe = in_process.probe('sender')
    pubs = [probe.create_publisher(LeaderState, topic, STREAM_QOS) for topic in topics.values()]
    executor = EventsExecutor(context=in_process.context)
    executor.add_node(node)
    spinner = threading.Thread(target=spin_until_shutdown, daemon=True, args=(
        executor, in_process.context, batch_s, lambda: len(got['a']) + len(got['b'])))
    spinner.start()
    try:
        wait_for(lambda: all(p.get_subscription_count() == 1 for p in pubs), 20.0, 'the subscriptions to match')
        for k in range(10):
            msg = LeaderState()
            msg.s0 = float(k)
            for pub in pubs:
                pub.publish(msg)
        for pub in pubs:
            assert pub.wait_for_all_acked(Duration(seconds=20.0)), 'the subscriber did not acknowledge'
        assert got == {'a': [], 'b': []}, 'a callback ran before its batch'
        gate.release()                                             # batch 1
        wait_for(lambda: len(got['a']) == len(got['b']) == 10, 20.0, 'every message to be taken in batch 1')
        assert gate.batch == 1
    finally:
        rclpy.shutdown(context=in_process.context)
        gate.release(2)                                            # the sleeping spin wakes, sees the shutdown
        spinner.join(timeout=10.0)
        node.destroy_node()
    assert not spinner.is_alive(), 'the batched spin did not end with the context'
    for key in topics:
        assert got[key] == [(1, float(k)) for k in range(10)], (key, got[key])   # all in batch 1, in order


def test_a_stop_within_a_batch_still_runs_what_was_acknowledged(in_process):
    """A batched spin stopped (``stop``, set by spin_nodes' SIGINT/SIGTERM handler) a moment after
    a publisher's samples were acknowledged runs them all before it returns, though its batch
    period is not over: the replay test stops the recorder right after its last acknowledged
    pose, and a recorder that returned at the stop lost that pose (CI, 2c6f729)."""
    import rclpy
    from formation_msgs.msg import LeaderState
    from rclpy.duration import Duration
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from formation_ros.node_main import spin_until_shutdown
    from formation_ros.qos import STREAM_QOS
    got: list[float] = []
    node = Node('batched_stop', context=in_process.context)
    node.create_subscription(LeaderState, LEADER_TOPIC, lambda m: got.append(m.s0), STREAM_QOS)
    pub = in_process.probe('sender').create_publisher(LeaderState, LEADER_TOPIC, STREAM_QOS)
    executor = EventsExecutor(context=in_process.context)
    executor.add_node(node)
    stop = threading.Event()
    batch_s = 600.0                                         # longer than the test: only the stop ends it
    spinner = threading.Thread(target=spin_until_shutdown, daemon=True, args=(
        executor, in_process.context, batch_s, lambda: len(got), stop))
    spinner.start()
    try:
        wait_for(lambda: pub.get_subscription_count() == 1, 20.0, 'the subscription to match')
        for k in range(10):
            msg = LeaderState()
            msg.s0 = float(k)
            pub.publish(msg)
        assert pub.wait_for_all_acked(Duration(seconds=10.0)), 'the subscriber did not acknowledge'
        assert got == [], 'the batch ran before its period was over'
        stop.set()
        spinner.join(timeout=30.0)                          # far below the batch period
        returned = not spinner.is_alive()
    finally:
        stop.set()
        rclpy.shutdown(context=in_process.context)
        spinner.join(timeout=5.0)
        node.destroy_node()
    assert returned, f'the stop waited for the batch period ({batch_s:g} s)'
    assert got == [float(k) for k in range(10)]
