"""Bag writing, inspection and repair without ROS: synthetic bags in a temp folder.

Each bag is written with :class:`Rosbag2McapWriter` (CDR from rosbags' serializer for std_msgs and
geometry_msgs types, several flushed chunks), then damaged: the MCAP file cut at chosen bytes (in a
chunk, at a chunk's end, in the summary, in the header), metadata.yaml deleted, a chunk corrupted,
or the files copied while the writer is still open (a SIGKILL). The oracle of what must stay
readable is the intact file's own chunk index (mcap's reader): a chunk is readable iff the cut is
at or after its end.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import shutil
import time

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

import formation_bag
from formation_bag import (METADATA_FILE, ROSBAG2_VERSION, BagWriteError, NotABagError, Rosbag2McapWriter,
                           format_report, inspect_bag, iter_raw_messages, normalize_qos, repair_bag)
from formation_coordinator.cli.repair import add_repair_parser, run_repair

STORE = get_typestore(Stores.ROS2_JAZZY)
POSE = 'geometry_msgs/msg/PoseStamped'
STRING = 'std_msgs/msg/String'
FLOAT = 'std_msgs/msg/Float64'
T0_NS = 1_700_000_000_000_000_000


def qos(reliability='reliable', durability='volatile') -> dict:
    zero = {'sec': 0, 'nsec': 0}
    return {'history': 'keep_last', 'depth': 10, 'reliability': reliability, 'durability': durability,
            'deadline': zero, 'lifespan': zero, 'liveliness': 'automatic', 'liveliness_lease_duration': zero,
            'avoid_ros_namespace_conventions': False}


TOPICS = {                                       # name: (type, offered QoS)
    '/robot_1/pose': (POSE, [qos()]),
    '/robot_2/pose': (POSE, [qos()]),
    '/formation/note': (STRING, [qos(durability='transient_local')]),
    '/formation/value': (FLOAT, [qos('best_effort'), qos()]),
}


def cdr(msgtype: str, k: int) -> bytes:
    """A distinct message number ``k`` of ``msgtype``, serialized by rosbags."""
    T = STORE.types
    if msgtype == POSE:
        msg = T[POSE](T['std_msgs/msg/Header'](T['builtin_interfaces/msg/Time'](k, 7 * k), 'world'),
                      T['geometry_msgs/msg/Pose'](T['geometry_msgs/msg/Point'](0.1 * k, -0.2 * k, 0.0),
                                                  T['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0)))
    elif msgtype == STRING:
        msg = T[STRING]('note ' + 'x' * (k % 17) + str(k))
    else:
        msg = T[FLOAT](k / 3.0)
    return bytes(STORE.serialize_cdr(msg, msgtype))


def write_bag(path: pathlib.Path, chunks: int = 6, per_chunk: int = 40, close: bool = True):
    """A bag of ``chunks`` flushed chunks of ``per_chunk`` messages (round robin over TOPICS, 10 ms
    apart, strictly increasing times). Returns ``(writer, [(topic, t_ns, cdr), ...])``."""
    writer = Rosbag2McapWriter(path)
    for name, (msgtype, offered) in TOPICS.items():
        writer.add_topic(name, msgtype, STORE.generate_msgdef(msgtype, ros_version=2)[0], offered,
                         STORE.hash_rihs01(msgtype))
    written = []
    names = list(TOPICS)
    for k in range(chunks * per_chunk):
        topic = names[k % len(names)]
        t = T0_NS + k * 10_000_000
        data = cdr(TOPICS[topic][0], k)
        writer.write(topic, t, data)
        written.append((topic, t, data))
        if (k + 1) % per_chunk == 0:
            writer.flush()
    if close:
        writer.close()
    return writer, written


@pytest.fixture
def intact(tmp_path):
    """``(bag, written, chunk_index)``: a closed bag, what was written, its chunks' (start, end, t0, t1)."""
    bag = tmp_path / 'bag'
    _, written = write_bag(bag)
    with open(bag / 'bag_0.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    chunks = sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, c.message_start_time,
                     c.message_end_time) for c in summary.chunk_indexes)
    return bag, written, chunks


def damaged_copy(bag: pathlib.Path, dest: pathlib.Path, cut: int | None = None, drop_metadata=False) -> pathlib.Path:
    shutil.copytree(bag, dest)
    mcap = dest / 'bag_0.mcap'
    if cut is not None:
        mcap.write_bytes(mcap.read_bytes()[:cut])
    if drop_metadata:
        (dest / METADATA_FILE).unlink()
    return dest


def readable_until(written, chunks, cut: int):
    """The oracle: messages of the chunks that end at or before byte ``cut``."""
    spans = [(t0, t1) for start, end, t0, t1 in chunks if end <= cut]
    return [w for w in written if any(t0 <= w[1] <= t1 for t0, t1 in spans)]


def by_topic(messages) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list] = {}
    for topic, t, data in messages:
        out.setdefault(topic, []).append((t, data))
    return out


def read_with_rosbags(bag: pathlib.Path):
    """Everything rosbags' rosbag2 Reader (what `ros2 bag` would use) reads from ``bag``."""
    with Reader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        return conns, messages, reader.message_count


def assert_repaired(repaired: pathlib.Path, expected, report) -> None:
    """The repaired bag opens completely with exactly ``expected``, byte for byte, topics intact."""
    conns, messages, count = read_with_rosbags(repaired)
    assert count == len(expected) == report.messages_written
    assert by_topic(messages) == by_topic(expected)
    seen = {t for t, _, _ in expected}
    for name in seen:
        msgtype, offered = TOPICS[name]
        conn = conns[name]
        assert conn.msgtype == msgtype
        assert conn.msgdef.data == STORE.generate_msgdef(msgtype, ros_version=2)[0]
        assert conn.digest == STORE.hash_rihs01(msgtype)
        assert [q.reliability.name.lower() for q in conn.ext.offered_qos_profiles] == [q['reliability'] for q in offered]
        assert [q.durability.name.lower() for q in conn.ext.offered_qos_profiles] == [q['durability'] for q in offered]
    assert inspect_bag(repaired).complete
    assert formation_bag.bag_complete(repaired)
    assert sum(1 for _ in formation_bag.read_bag(repaired)) == len(expected)      # what `formation analyze` reads


# --- the writer -------------------------------------------------------------------------------------

def test_writer_round_trip_through_rosbags(intact):
    bag, written, chunks = intact
    assert len(chunks) == 6
    conns, messages, count = read_with_rosbags(bag)
    assert count == len(written) and messages == written          # time order = write order here
    meta = yaml.safe_load((bag / METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert meta['version'] == ROSBAG2_VERSION and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == len(written)
    assert meta['starting_time']['nanoseconds_since_epoch'] == written[0][1]
    assert meta['duration']['nanoseconds'] == written[-1][1] - written[0][1]
    entries = {e['topic_metadata']['name']: e for e in meta['topics_with_message_count']}
    assert entries['/formation/value']['topic_metadata']['offered_qos_profiles'] == TOPICS['/formation/value'][1]
    assert entries['/robot_1/pose']['message_count'] == 60
    report = inspect_bag(bag)
    assert report.complete and report.metadata_final and report.messages_readable == len(written)
    assert 'complete (nothing to repair)' in format_report(report)


def test_writer_rejects_duplicate_and_unknown_topics(tmp_path):
    with Rosbag2McapWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/a', FLOAT, STORE.generate_msgdef(FLOAT, ros_version=2)[0])
        with pytest.raises(BagWriteError, match="'/a' is already registered"):
            writer.add_topic('/a', FLOAT, '')
        with pytest.raises(BagWriteError, match="'/b' is not registered"):
            writer.write('/b', 0, b'')
    with pytest.raises(BagWriteError, match='closed'):
        writer.write('/a', 0, b'')
    with pytest.raises(BagWriteError, match='compression'):
        Rosbag2McapWriter(tmp_path / 'other', compression='gzip')
    with pytest.raises(BagWriteError, match='must not exist or be an empty directory'):
        Rosbag2McapWriter(tmp_path / 'bag')                      # a bag is there: only append continues it


def test_a_slow_metadata_rewrite_waits_until_it_is_5_percent_of_the_time(tmp_path, monkeypatch):
    """A bag of thousands of topics: the chunk goes to the file at every flush, metadata.yaml less often."""
    writer, written = write_bag(tmp_path / 'bag', chunks=1, close=False)
    start = time.monotonic() + 1000.0                             # past whatever write_bag's flushes set
    clock = [start]                                               # time.monotonic() [s], driven by the test
    monkeypatch.setattr(formation_bag.writer.time, 'monotonic', lambda: clock[0])
    rewrites = []

    def slow_rewrite():                                           # each rewrite takes 0.1 s
        rewrites.append(clock[0])
        clock[0] += 0.1

    monkeypatch.setattr(writer, 'write_metadata', slow_rewrite)
    topic = written[0][0]
    for k in range(40):                                           # a flush every 0.5 s for 20 s
        writer.write(topic, T0_NS + 10**9 + k, written[0][2])
        writer.flush()
        clock[0] += 0.4
    assert rewrites[0] == start
    gaps = [b - a for a, b in zip(rewrites, rewrites[1:])]
    wait = 0.1 / formation_bag.writer.METADATA_TIME_SHARE             # 2 s after a rewrite of 0.1 s
    assert len(rewrites) >= 6 and all(wait <= gap <= wait + 0.5 for gap in gaps), rewrites   # the first flush after
    assert inspect_bag(damaged_copy(tmp_path / 'bag', tmp_path / 'killed')).messages_readable == len(written) + 40
    writer.close()


def test_flush_makes_data_readable_before_close(tmp_path):
    """A SIGKILL after a flush: the copy on disk holds every flushed message, none of the rest."""
    writer, written = write_bag(tmp_path / 'bag', chunks=3, close=False)
    for k in range(10):                                         # written, never flushed
        writer.write('/robot_1/pose', T0_NS + 10**9 + k, cdr(POSE, 1000 + k))
    killed = damaged_copy(tmp_path / 'bag', tmp_path / 'killed')
    writer.close()
    report = inspect_bag(killed)
    assert not report.complete
    assert report.metadata_present and report.metadata_final     # metadata.yaml of the last flush
    assert report.messages_readable == len(written) == report.messages_in_metadata
    (f,) = report.files
    assert not f.has_footer and f.stop_reason.startswith('the file ends after a complete record')
    assert f.bytes_unread == 0 and f.lost_chunks == []
    text = format_report(report)
    assert 'DAMAGED' in text and 'held in memory' in text
    # What replay reads: the damaged file record by record, the intact one through its index.
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_raw_messages(killed)] == written
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_raw_messages(tmp_path / 'bag', topics=['/robot_2/pose'])] \
        == [w for w in written if w[0] == '/robot_2/pose']
    report = repair_bag(killed, tmp_path / 'fixed')
    assert_repaired(tmp_path / 'fixed', written, report)


# --- truncation and loss ------------------------------------------------------------------------------

@pytest.mark.parametrize('where', ['mid_chunk_2', 'end_of_chunk_3', 'mid_last_chunk', 'in_summary',
                                   'in_header', 'in_magic'])
def test_truncated_bag_is_reported_and_repaired(intact, tmp_path, where):
    bag, written, chunks = intact
    size = (bag / 'bag_0.mcap').stat().st_size
    cut = {
        'mid_chunk_2': (chunks[1][0] + chunks[1][1]) // 2,
        'end_of_chunk_3': chunks[2][1],
        'mid_last_chunk': chunks[-1][0] + 30,
        'in_summary': size - 100,
        'in_header': 20,
        'in_magic': 5,
    }[where]
    damaged = damaged_copy(bag, tmp_path / 'cut', cut=cut)
    expected = readable_until(written, chunks, cut)
    report = inspect_bag(damaged)
    assert not report.complete
    assert report.messages_readable == len(expected)
    per_topic = {t: len(v) for t, v in by_topic(expected).items()}
    for name, topic in report.topics.items():
        assert topic.readable == per_topic.get(name, 0)
        assert topic.metadata_count == 60                        # metadata.yaml of the closed bag
        assert topic.missing == 60 - per_topic.get(name, 0)
    (f,) = report.files
    assert not f.has_footer and f.stop_reason and f.size_bytes == cut
    assert f.read_until_byte <= cut
    if where == 'mid_chunk_2':
        (lost,) = f.lost_chunks
        assert (lost.offset, lost.message_start_ns, lost.message_end_ns) == (chunks[1][0], chunks[1][2], chunks[1][3])
        assert f.read_until_byte < chunks[1][0] + 1 and f.bytes_unread == cut - chunks[1][0]
        assert f'chunk at byte {chunks[1][0]} lost' in format_report(report)
    if where == 'in_summary':
        assert f.data_end_reached and report.messages_readable == len(written)
    text = format_report(report)
    assert 'DAMAGED' in text and f'reading stopped at byte {f.read_until_byte}' in text

    # The analysis reader reads the same messages from the damaged bag as it is.
    if where not in ('in_magic',):
        assert sum(1 for _ in formation_bag.read_bag(damaged)) == len(expected)

    report = repair_bag(damaged, tmp_path / 'fixed')
    if expected:
        assert_repaired(tmp_path / 'fixed', expected, report)
    else:
        assert report.messages_written == 0
        assert read_with_rosbags(tmp_path / 'fixed')[2] == 0
    # Repairing is idempotent: the repaired bag is complete and repairs to the same content.
    again = repair_bag(tmp_path / 'fixed', tmp_path / 'again')
    assert again.messages_written == len(expected)
    assert list(iter_raw_messages(tmp_path / 'again')) == list(iter_raw_messages(tmp_path / 'fixed'))


def test_missing_metadata_is_rebuilt_from_the_mcap_file(intact, tmp_path):
    bag, written, _ = intact
    damaged = damaged_copy(bag, tmp_path / 'nometa', drop_metadata=True)
    # rosbags' Reader refuses a bag folder without metadata.yaml (rosbags/rosbag2/reader.py).
    with pytest.raises(FileNotFoundError, match=rf"Expected metadata file '{re.escape(str(damaged))}' does not exist"):
        read_with_rosbags(damaged)
    report = inspect_bag(damaged)
    assert not report.complete and not report.metadata_present and report.metadata_error is None
    assert report.messages_readable == len(written) and report.messages_in_metadata is None
    assert all(t.metadata_count is None for t in report.topics.values())
    assert 'metadata.yaml: missing' in format_report(report)
    report = repair_bag(damaged, tmp_path / 'fixed')
    assert_repaired(tmp_path / 'fixed', written, report)


def test_truncated_and_without_metadata(intact, tmp_path):
    bag, written, chunks = intact
    cut = (chunks[3][0] + chunks[3][1]) // 2
    damaged = damaged_copy(bag, tmp_path / 'both', cut=cut, drop_metadata=True)
    expected = readable_until(written, chunks, cut)
    report = repair_bag(damaged, tmp_path / 'fixed')
    assert len(expected) == 3 * 40 == report.messages_readable
    assert_repaired(tmp_path / 'fixed', expected, report)


def test_corrupt_chunk_in_the_middle_is_skipped(intact, tmp_path):
    bag, written, chunks = intact
    damaged = damaged_copy(bag, tmp_path / 'corrupt')
    mcap = damaged / 'bag_0.mcap'
    data = bytearray(mcap.read_bytes())
    start, end, t0, t1 = chunks[2]
    for i in range(end - 40, end - 8):                          # inside chunk 3's compressed data
        data[i] ^= 0xFF
    mcap.write_bytes(bytes(data))
    report = inspect_bag(damaged)
    (f,) = report.files
    (lost,) = f.lost_chunks
    assert lost.offset == start and (lost.message_start_ns, lost.message_end_ns) == (t0, t1)
    assert 'unreadable' in lost.reason
    expected = [w for w in written if not t0 <= w[1] <= t1]
    assert report.messages_readable == len(expected) == len(written) - 40
    report = repair_bag(damaged, tmp_path / 'fixed')
    assert_repaired(tmp_path / 'fixed', expected, report)


# --- inputs and the command line ---------------------------------------------------------------------

def test_not_a_bag_and_bad_output(tmp_path, intact):
    bag, _, _ = intact
    (tmp_path / 'empty').mkdir()
    with pytest.raises(NotABagError, match='no MCAP file'):
        inspect_bag(tmp_path / 'empty')
    with pytest.raises(NotABagError, match='does not exist'):
        repair_bag(tmp_path / 'nothing', tmp_path / 'out')
    assert not (tmp_path / 'out').exists()
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(BagWriteError, match='must not exist or be an empty directory'):
        repair_bag(bag, tmp_path / 'full')
    assert sorted(p.name for p in (tmp_path / 'full').iterdir()) == ['x']
    (tmp_path / 'notes.txt').write_text('not a bag')
    with pytest.raises(NotABagError, match='notes.txt.*not a bag'):
        formation_bag.read_bag(tmp_path / 'notes.txt').__next__()


def test_normalize_qos_accepts_version_8_text():
    v8 = '- history: 1\n  depth: 10\n  reliability: 2\n  durability: 1\n  liveliness: 1\n'
    assert normalize_qos(v8) == [{'history': 'keep_last', 'depth': 10, 'reliability': 'best_effort',
                                  'durability': 'transient_local', 'liveliness': 'automatic'}]
    assert normalize_qos('') == [] and normalize_qos(None) == []
    with pytest.raises(ValueError, match='list of QoS dicts'):
        normalize_qos('just text')


def test_command_line(intact, tmp_path, capsys):
    bag, written, chunks = intact
    damaged = damaged_copy(bag, tmp_path / 'cut', cut=(chunks[4][0] + chunks[4][1]) // 2)
    parser = argparse.ArgumentParser()
    add_repair_parser(parser.add_subparsers(dest='command'))
    assert run_repair(parser.parse_args(['repair', str(bag)])) == 0
    assert 'complete (nothing to repair)' in capsys.readouterr().out
    assert run_repair(parser.parse_args(['repair', str(damaged)])) == 1
    out = capsys.readouterr().out
    assert 'DAMAGED' in out and 'formation repair BAG --out NEW_BAG' in out
    assert run_repair(parser.parse_args(['repair', str(damaged), '--out', str(tmp_path / 'fixed'), '--json'])) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['messages_written'] == data['messages_readable'] == 4 * 40 and not data['complete']
    assert data['files'][0]['lost_chunks'][0]['offset'] == chunks[4][0]
    assert run_repair(parser.parse_args(['repair', str(tmp_path / 'nothing')])) == 2
    assert 'does not exist' in capsys.readouterr().err
