"""Multi-file bags without ROS: split bags, a bag continued after its writer was killed, and their
reading, inspection, gaps and repair; message definitions from an ament prefix.

Every bag is written in a temp folder with :class:`formation_bag.Rosbag2McapWriter` (CDR from
rosbags' serializer, the topics of test_repair). The oracle of what a rosbag2 reader sees is
rosbags' own ``Reader`` (what ``ros2 bag`` would use); the oracle of what survives a cut is the
intact file's chunk index.
"""

from __future__ import annotations

import pathlib
import shutil

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.typesys import get_types_from_msg
from test_repair import FLOAT, POSE, STORE, T0_NS, TOPICS, by_topic, cdr, read_with_rosbags

import formation_bag
from formation_bag import (METADATA_FILE, BagWriteError, Rosbag2McapWriter, bag_complete, check_output, file_gaps,
                           inspect_bag, iter_raw_messages, message_definition, read_bag, repair_bag, split_index,
                           storage_files, topic_counts)

STEP_NS = 10_000_000                     # 10 ms between messages
GAP_NS = 2_345_000_000                   # a writer down for 2.345 s between two files


def add_topics(writer: Rosbag2McapWriter, names=tuple(TOPICS)) -> None:
    for name in names:
        msgtype, offered = TOPICS[name]
        writer.add_topic(name, msgtype, STORE.generate_msgdef(msgtype, ros_version=2)[0], offered,
                         STORE.hash_rihs01(msgtype))


def write_messages(writer: Rosbag2McapWriter, start_ns: int, n: int, k0: int, per_chunk: int = 25,
                   names=tuple(TOPICS)) -> list[tuple[str, int, bytes]]:
    """``n`` messages round robin over ``names`` from ``start_ns``, flushed every ``per_chunk``."""
    out = []
    for k in range(n):
        topic = names[k % len(names)]
        t = start_ns + k * STEP_NS
        data = cdr(TOPICS[topic][0], k0 + k)
        writer.write(topic, t, data)
        out.append((topic, t, data))
        if (k + 1) % per_chunk == 0:
            writer.flush()
    return out


def chunk_index(file: pathlib.Path) -> list[tuple[int, int, int, int]]:
    """``(start, end, t0, t1)`` of each chunk of a whole MCAP file."""
    with open(file, 'rb') as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, c.message_start_time,
                   c.message_end_time) for c in summary.chunk_indexes)


def metadata(bag: pathlib.Path) -> dict:
    return yaml.safe_load((bag / METADATA_FILE).read_text())['rosbag2_bagfile_information']


@pytest.fixture
def split_bag(tmp_path):
    """``(bag, files)``: a closed 3-file bag; ``files`` is what each file holds, ``[(topic, t, cdr), ...]``.

    File 1 holds the poses only (the other topics are registered there lazily only in file 2),
    and each file starts GAP_NS after the previous one ended.
    """
    bag = tmp_path / 'bag'
    files = []
    with Rosbag2McapWriter(bag) as writer:
        add_topics(writer)
        files.append(write_messages(writer, T0_NS, 100, 0))
        writer.split()
        poses = ('/robot_1/pose', '/robot_2/pose')
        files.append(write_messages(writer, files[-1][-1][1] + GAP_NS, 60, 100, names=poses))
        writer.split()
        files.append(write_messages(writer, files[-1][-1][1] + GAP_NS, 80, 160))
    return bag, files


# --- split bags --------------------------------------------------------------------------------------

def test_split_bag_metadata_lists_every_file_and_rosbags_reads_it(split_bag):
    bag, files = split_bag
    everything = [m for f in files for m in f]
    meta = metadata(bag)
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    assert [f['path'] for f in meta['files']] == meta['relative_file_paths']
    assert [f['message_count'] for f in meta['files']] == [100, 60, 80]
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in meta['files']] == [f[0][1] for f in files]
    assert [f['duration']['nanoseconds'] for f in meta['files']] == [f[-1][1] - f[0][1] for f in files]
    assert meta['message_count'] == len(everything)
    assert meta['duration']['nanoseconds'] == everything[-1][1] - everything[0][1]
    with open(bag / 'bag_1.mcap', 'rb') as f:                 # only the topics written there have a channel
        assert sorted(c.topic for c in make_reader(f).get_summary().channels.values()) == [
            '/robot_1/pose', '/robot_2/pose']
    conns, messages, count = read_with_rosbags(bag)
    assert count == len(everything) and messages == everything
    assert {t: c.msgcount for t, c in conns.items()} == {t: len(v) for t, v in by_topic(everything).items()}


def test_split_bag_is_read_file_after_file_with_its_gaps(split_bag):
    bag, files = split_bag
    everything = [m for f in files for m in f]
    assert bag_complete(bag)
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_raw_messages(bag)] == everything
    decoded = list(read_bag(bag, topics=['/robot_2/pose']))
    expected = [m for m in everything if m[0] == '/robot_2/pose']
    assert [(m.timestamp_ns, m.msgtype) for m in decoded] == [(t, POSE) for _, t, _ in expected]
    assert [m.msg.header.stamp.sec for m in decoded] == [STORE.deserialize_cdr(d, POSE).header.stamp.sec
                                                         for _, _, d in expected]
    assert topic_counts(bag) == {t: len(v) for t, v in by_topic(everything).items()}
    gaps = file_gaps(bag)
    assert [(g.before, g.after) for g in gaps] == [('bag_0.mcap', 'bag_1.mcap'), ('bag_1.mcap', 'bag_2.mcap')]
    assert [g.gap_s for g in gaps] == [pytest.approx(GAP_NS * 1e-9, abs=1e-12)] * 2
    report = inspect_bag(bag)
    assert report.complete and report.metadata_final and len(report.files) == 3
    assert [(g.end_ns, g.start_ns) for g in report.gaps] == [(g.end_ns, g.start_ns) for g in gaps]
    assert 'gap between bag_0.mcap and bag_1.mcap: 2.345 s' in formation_bag.format_report(report)


def test_storage_files_follow_metadata_then_split_index(tmp_path, split_bag):
    bag, _ = split_bag
    assert [f.name for f in storage_files(bag)] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    (bag / METADATA_FILE).unlink()
    for k in (10, 3):                                        # unlisted files: by split index, not by name
        shutil.copy(bag / 'bag_2.mcap', bag / f'bag_{k}.mcap')
    assert [f.name for f in storage_files(bag)] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap', 'bag_3.mcap',
                                                    'bag_10.mcap']
    assert split_index('x/bag_10.mcap') == 10 and split_index('recording.mcap') is None


# --- a damaged first file followed by a whole one ----------------------------------------------------

def test_truncated_first_file_then_a_second_file(split_bag, tmp_path):
    bag, files = split_bag
    damaged = tmp_path / 'damaged'
    shutil.copytree(bag, damaged)
    (damaged / 'bag_2.mcap').unlink()                          # keep two files: a damaged one, a whole one
    chunks = chunk_index(damaged / 'bag_0.mcap')
    assert len(chunks) == 4
    cut = (chunks[2][0] + chunks[2][1]) // 2                   # inside the third chunk
    first = damaged / 'bag_0.mcap'
    first.write_bytes(first.read_bytes()[:cut])
    survived = [m for m in files[0] if any(t0 <= m[1] <= t1 for s, e, t0, t1 in chunks if e <= cut)]
    assert len(survived) == 50
    expected = survived + files[1]

    assert not bag_complete(damaged)
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_raw_messages(damaged)] == expected
    assert sum(1 for _ in read_bag(damaged)) == len(expected)
    assert topic_counts(damaged) == {t: len(v) for t, v in by_topic(expected).items()}
    (gap,) = file_gaps(damaged)                                # from the last readable message of file 0
    assert (gap.end_ns, gap.start_ns) == (survived[-1][1], files[1][0][1])

    report = inspect_bag(damaged)
    assert not report.complete and [pathlib.Path(f.path).name for f in report.files[:2]] == ['bag_0.mcap',
                                                                                             'bag_1.mcap']
    f0, f1, f2 = report.files                                   # bag_2.mcap is still listed in metadata.yaml
    assert not f0.whole and f0.lost_chunks[0].offset == chunks[2][0] and f0.message_count == 50
    assert f1.whole and f1.message_count == 60
    assert f2.stop_reason == 'listed in metadata.yaml but missing' and f2.message_count == 0
    assert report.messages_readable == len(expected)
    assert report.topics['/robot_1/pose'].missing == len([m for m in files[0] + files[1] + files[2]
                                                          if m[0] == '/robot_1/pose']) - len(
        [m for m in expected if m[0] == '/robot_1/pose'])

    fixed = tmp_path / 'fixed'
    report = repair_bag(damaged, fixed)
    assert report.messages_written == len(expected)
    assert sorted(p.name for p in fixed.glob('*.mcap')) == ['fixed_0.mcap', 'fixed_1.mcap']   # still split there
    conns, messages, count = read_with_rosbags(fixed)
    assert count == len(expected) and messages == expected
    assert bag_complete(fixed) and inspect_bag(fixed).complete
    assert [g.gap_s for g in file_gaps(fixed)] == [gap.gap_s]


def test_repair_of_a_multi_file_bag_skips_unreadable_files(split_bag, tmp_path):
    bag, files = split_bag
    damaged = tmp_path / 'damaged'
    shutil.copytree(bag, damaged)
    (damaged / 'bag_1.mcap').write_bytes(b'\x89MC')              # nothing of the middle file survived
    expected = files[0] + files[2]
    report = repair_bag(damaged, tmp_path / 'fixed')
    assert report.messages_written == len(expected)
    assert 'inside the MCAP magic' in report.files[1].stop_reason and not report.files[1].not_mcap
    assert sorted(p.name for p in (tmp_path / 'fixed').glob('*.mcap')) == ['fixed_0.mcap', 'fixed_1.mcap']
    assert read_with_rosbags(tmp_path / 'fixed')[1] == expected
    (gap,) = file_gaps(tmp_path / 'fixed')
    assert gap.start_ns - gap.end_ns == files[2][0][1] - files[0][-1][1]


# --- continuing a bag whose writer was killed ----------------------------------------------------------

def killed_bag(tmp_path: pathlib.Path) -> tuple[pathlib.Path, list, list]:
    """A bag as a SIGKILL leaves it: ``(bag, flushed, unflushed)`` (the unflushed part never reached the disk)."""
    writer = Rosbag2McapWriter(tmp_path / 'live' / 'bag')
    add_topics(writer)
    flushed = write_messages(writer, T0_NS, 100, 0)              # 4 flushed chunks
    unflushed = write_messages(writer, T0_NS + 100 * STEP_NS, 10, 100, per_chunk=1000)
    bag = tmp_path / 'bag'
    shutil.copytree(tmp_path / 'live' / 'bag', bag)              # the disk at the kill
    writer.close()
    return bag, flushed, unflushed


def test_append_continues_a_killed_bag_in_a_new_file(tmp_path):
    bag, flushed, _ = killed_bag(tmp_path)
    assert not bag_complete(bag)
    with pytest.raises(BagWriteError, match='must not exist or be an empty directory'):
        Rosbag2McapWriter(bag)
    writer = Rosbag2McapWriter(bag, append=True)
    (before,) = writer.continued
    assert not before.whole and before.message_count == len(flushed)
    assert bag_complete(bag / 'bag_0.mcap')                      # rewritten whole, in place
    assert [f.path for f in writer.files] == ['bag_0.mcap', 'bag_1.mcap']
    assert {t.name: t.count for t in writer.topics.values()} == {t: len(v) for t, v in by_topic(flushed).items()}
    # A topic of the earlier file continues (same type); another type on it is refused; a new topic is new.
    msgtype, offered = TOPICS['/robot_1/pose']
    writer.add_topic('/robot_1/pose', msgtype, STORE.generate_msgdef(msgtype, ros_version=2)[0], [], '')
    with pytest.raises(BagWriteError, match="'/robot_2/pose' has type geometry_msgs/msg/PoseStamped"):
        writer.add_topic('/robot_2/pose', FLOAT, STORE.generate_msgdef(FLOAT, ros_version=2)[0])
    writer.add_topic('/extra', FLOAT, STORE.generate_msgdef(FLOAT, ros_version=2)[0], TOPICS['/formation/value'][1])
    topics_now = dict(TOPICS, **{'/extra': TOPICS['/formation/value']})
    start = flushed[-1][1] + GAP_NS
    later = []
    for k, topic in enumerate(['/robot_1/pose', '/robot_2/pose', '/extra', '/formation/note'] * 15):
        t = start + k * STEP_NS
        data = cdr(topics_now[topic][0], 1000 + k)
        writer.write(topic, t, data)                             # topics of bag_0 not re-added: registered here
        later.append((topic, t, data))
    writer.close()

    everything = flushed + later
    meta = metadata(bag)
    assert meta['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap']
    assert [f['message_count'] for f in meta['files']] == [len(flushed), len(later)]
    assert meta['message_count'] == len(everything)
    entries = {e['topic_metadata']['name']: e for e in meta['topics_with_message_count']}
    assert {n: e['message_count'] for n, e in entries.items()} == {t: len(v) for t, v in by_topic(everything).items()}
    # The first registration's QoS stays the topic's (the re-added pose offered none).
    assert entries['/robot_1/pose']['topic_metadata']['offered_qos_profiles'] == offered
    assert bag_complete(bag) and inspect_bag(bag).complete
    conns, messages, count = read_with_rosbags(bag)
    assert count == len(everything) and by_topic(messages) == by_topic(everything)
    assert conns['/robot_1/pose'].digest == STORE.hash_rihs01(POSE)
    (gap,) = file_gaps(bag)
    assert gap.gap_s == pytest.approx(GAP_NS * 1e-9, abs=1e-12)
    with open(bag / 'bag_1.mcap', 'rb') as f:                   # sequence numbers continue over the files
        seqs = [m.sequence for _, c, m in make_reader(f).iter_messages() if c.topic == '/robot_1/pose']
    assert seqs[0] == len([m for m in flushed if m[0] == '/robot_1/pose'])


def test_append_twice_after_two_kills_and_repair(tmp_path):
    """Killed, continued, killed again while writing the second file: three files, each readable."""
    bag, flushed, _ = killed_bag(tmp_path)
    second = Rosbag2McapWriter(bag, append=True)
    later = write_messages(second, flushed[-1][1] + GAP_NS, 50, 500)
    killed_again = tmp_path / 'again' / 'bag'
    shutil.copytree(bag, killed_again)                           # the second writer killed after its flushes
    second.close()
    with Rosbag2McapWriter(killed_again, append=True) as third:
        assert [r.whole for r in third.continued] == [True, False]  # bag_0 was rewritten by the second writer
        last = write_messages(third, later[-1][1] + GAP_NS, 30, 900)
    everything = flushed + later + last
    assert [f.name for f in storage_files(killed_again)] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    assert read_with_rosbags(killed_again)[1] == everything
    assert [round(g.gap_s, 6) for g in file_gaps(killed_again)] == [GAP_NS * 1e-9] * 2
    report = repair_bag(killed_again, tmp_path / 'fixed')          # a whole bag repairs to itself
    assert report.complete and report.messages_written == len(everything)
    assert read_with_rosbags(tmp_path / 'fixed')[1] == everything


def test_append_to_a_file_killed_before_its_first_flush(tmp_path):
    """The writer died within its first flush period: the file holds nothing (or part of the magic)."""
    bag = tmp_path / 'bag'
    with Rosbag2McapWriter(bag) as first:
        add_topics(first, ['/robot_1/pose'])
    (bag / 'bag_0.mcap').write_bytes(b'')
    with Rosbag2McapWriter(bag, append=True) as writer:
        add_topics(writer, ['/robot_1/pose'])
        written = write_messages(writer, T0_NS, 5, 0, names=('/robot_1/pose',))
    assert read_with_rosbags(bag)[1] == written
    assert [f['message_count'] for f in metadata(bag)['files']] == [0, 5]


def test_append_refuses_what_it_cannot_continue(tmp_path):
    assert check_output(tmp_path / 'absent', append=True) is False
    (tmp_path / 'empty').mkdir()
    assert check_output(tmp_path / 'empty', append=False) is False
    (tmp_path / 'other').mkdir()
    (tmp_path / 'other' / 'notes.txt').write_text('x')
    with pytest.raises(BagWriteError, match='holds no rosbag2 bag to continue'):
        Rosbag2McapWriter(tmp_path / 'other', append=True)
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagWriteError, match='exists and is not a directory'):
        check_output(tmp_path / 'file', append=True)
    foreign = tmp_path / 'foreign'
    foreign.mkdir()
    (foreign / 'foreign_0.mcap').write_bytes(b'SQLite format 3\x00' + bytes(100))
    with pytest.raises(BagWriteError, match='foreign_0.mcap is not an MCAP file'):
        Rosbag2McapWriter(foreign, append=True)
    assert sorted(p.name for p in foreign.iterdir()) == ['foreign_0.mcap']
    # A bag whose writer is still running (it holds the file's lock) is not taken over.
    live = Rosbag2McapWriter(tmp_path / 'live')
    try:
        add_topics(live, ['/robot_1/pose'])
        live.flush()
        with pytest.raises(BagWriteError, match='being written by another process'):
            Rosbag2McapWriter(tmp_path / 'live', append=True)
    finally:
        live.close()
    assert [f.name for f in storage_files(tmp_path / 'live')] == ['live_0.mcap']


# --- message definitions from an ament prefix ------------------------------------------------------------

def test_message_definition_from_an_ament_prefix(tmp_path):
    share = tmp_path / 'prefix' / 'share'
    (share / 'pkg_a' / 'msg').mkdir(parents=True)
    (share / 'pkg_b' / 'msg').mkdir(parents=True)
    (share / 'pkg_a' / 'msg' / 'Outer.msg').write_text(
        '# comment\nHeader header\nInner[] items\npkg_b/Leaf[<=3] leaves\nstring<=5 name\nint32[3] fixed\n'
        'Inner again\n')
    (share / 'pkg_a' / 'msg' / 'Inner.msg').write_text('pkg_b/Leaf leaf\nfloat64 x\n')
    (share / 'pkg_b' / 'msg' / 'Leaf.msg').write_text('uint8 A=1\nuint8 value\n')
    std = share / 'std_msgs' / 'msg'
    std.mkdir(parents=True)
    (std / 'Header.msg').write_text('string frame_id\n')
    sep = '\n' + '=' * 80 + '\n'
    text = message_definition('pkg_a/msg/Outer', prefixes=[str(tmp_path / 'prefix')])
    assert text == ((share / 'pkg_a' / 'msg' / 'Outer.msg').read_text()
                    + f'{sep}MSG: std_msgs/Header\nstring frame_id\n'
                    + f'{sep}MSG: pkg_a/Inner\npkg_b/Leaf leaf\nfloat64 x\n'
                    + f'{sep}MSG: pkg_b/Leaf\nuint8 A=1\nuint8 value\n')
    with pytest.raises(LookupError, match='pkg_a/msg/Missing.msg not found'):
        message_definition('pkg_a/msg/Missing', prefixes=[str(tmp_path / 'prefix')])
    with pytest.raises(LookupError, match="cannot interpret message type 'a/b/c/d'"):
        message_definition('a/b/c/d', prefixes=[])


def test_message_definition_of_an_installed_type_decodes_like_the_typestore():
    """The recorder's schema of PoseStamped (from the venv's share/) defines the same fields as Jazzy's."""
    text = message_definition('geometry_msgs/msg/PoseStamped')
    types = get_types_from_msg(text, 'geometry_msgs/msg/PoseStamped')
    for name, (_, fields) in types.items():
        assert [f[0] for f in fields] == [f[0] for f in STORE.fielddefs[name][1]], name
    assert set(types) == {'geometry_msgs/msg/PoseStamped', 'std_msgs/msg/Header', 'builtin_interfaces/msg/Time',
                          'geometry_msgs/msg/Pose', 'geometry_msgs/msg/Point', 'geometry_msgs/msg/Quaternion'}


def test_cdr_codec_reads_what_rclpy_serializes_and_refuses_what_is_not_a_message():
    """CdrCodec.decode (what reads recorded bytes without a workspace): the fields of
    rclpy's CDR, by name, an empty set's trailing padding and bytes after the last field ignored as
    rclpy ignores them; bytes that are no such message are a ValueError naming the type."""
    import numpy as np
    from formation_msgs.msg import NeighbourSet, RobotStatus
    from rclpy.serialization import deserialize_message, serialize_message

    status = RobotStatus()
    status.header.frame_id, status.header.stamp.sec, status.header.stamp.nanosec = 'world', 12, 345
    status.robot_id, status.state, status.tracking_error = 7, 2, 0.25
    status.position.x, status.reference_relative.z, status.step_limited = 1.5, -2.0, True
    decoded = formation_bag.CdrCodec('formation_msgs/msg/RobotStatus').decode(serialize_message(status))
    assert (decoded.header.frame_id, decoded.header.stamp.sec, decoded.header.stamp.nanosec) == ('world', 12, 345)
    assert (decoded.robot_id, decoded.state, decoded.tracking_error) == (7, 2, 0.25)
    assert (decoded.position.x, decoded.reference_relative.z, decoded.step_limited) == (1.5, -2.0, True)

    sets = NeighbourSet()
    sets.header.frame_id, sets.robot_id, sets.ids, sets.positions = 'world', 3, [1, 4], [0.5] * 6
    sets.distances, sets.stamps = [1.0, 2.0], [10.0, 10.5]
    decode = formation_bag.CdrCodec('formation_msgs/msg/NeighbourSet').decode
    data = serialize_message(sets)
    for tail in (b'', b'\x07' * 9):
        decoded = decode(data + tail)
        assert decoded.ids.tolist() == [1, 4] and np.array_equal(decoded.positions, [0.5] * 6), tail
        assert deserialize_message(data + tail, NeighbourSet).ids.tolist() == [1, 4]    # rclpy alike
    empty = NeighbourSet()
    empty.header.frame_id = 'world'
    empty_data = serialize_message(empty)
    assert decode(empty_data).ids.size == 0 and decode(empty_data).stamps.size == 0
    at = data.index(b''.join(v.to_bytes(4, 'little') for v in (2, 1, 4)))    # ids: length 2, then 1 and 4
    huge = bytearray(data)
    huge[at:at + 4] = (10 ** 6).to_bytes(4, 'little')
    for bad in (data[:30], bytes(huge), b'\x00\x01\x00\x00' + bytes(range(200, 240)), b'\x01\x07' + data[2:], b'\x00'):
        with pytest.raises(ValueError, match=r'not a serialized formation_msgs/msg/NeighbourSet \(\d+ bytes\)'):
            decode(bad)


def test_cdr_codec_encodes_what_rclpy_reads_back_field_for_field():
    """CdrCodec.encode (the inverse of decode): rclpy deserializes every field as
    set, numpy arrays and empty ones included (a status's bytes as long as rclpy's own)."""
    import numpy as np
    from formation_msgs.msg import NeighbourSet, RobotStatus
    from rclpy.serialization import deserialize_message, serialize_message

    codec = formation_bag.CdrCodec('formation_msgs/msg/RobotStatus')
    status = codec.decode(serialize_message(RobotStatus()))
    status.header.stamp.sec, status.header.stamp.nanosec, status.header.frame_id = 5, 7, 'world'
    status.robot_id, status.state, status.tracking_error, status.step_limited = 3, 2, 0.125, True
    status.position.x, status.reference.y, status.dropped_messages = -1.5, 2.25, 2 ** 40
    data = codec.encode(status)
    back = deserialize_message(data, RobotStatus)
    assert isinstance(data, bytes) and len(data) == len(serialize_message(back))
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (5, 7, 'world')
    assert (back.robot_id, back.state, back.tracking_error, back.step_limited) == (3, 2, 0.125, True)
    assert (back.position.x, back.reference.y, back.dropped_messages) == (-1.5, 2.25, 2 ** 40)

    sets = formation_bag.CdrCodec('formation_msgs/msg/NeighbourSet')
    header = sets.type('std_msgs/msg/Header')(stamp=sets.type('builtin_interfaces/msg/Time')(sec=9, nanosec=1),
                                               frame_id='world')
    for k in (0, 1, 4):
        msg = sets.type()(header=header, robot_id=2, sensing_range=3.0, ids=np.arange(1, k + 1, dtype=np.uint32),
                          positions=np.arange(3.0 * k), distances=np.full(k, 0.5), stamps=np.full(k, 8.75))
        back = deserialize_message(sets.encode(msg), NeighbourSet)
        assert (back.header.stamp.sec, back.robot_id, back.sensing_range) == (9, 2, 3.0)
        assert list(back.ids) == list(range(1, k + 1)) and list(back.positions) == [float(v) for v in range(3 * k)]
        assert list(back.distances) == [0.5] * k and list(back.stamps) == [8.75] * k


# --- what the analysis and the run summary make of a continued bag ----------------------------------------

def test_analysis_and_summary_of_a_bag_continued_after_a_kill(tmp_path):
    """The synthetic 3 s triangle run of test_analysis_metrics, its recorder killed at 1.2 s and
    restarted at 1.5 s: analysed as one run, complete, with the gap reported."""
    from test_analysis_metrics import START_NS, STEP_NS as TICK_NS, _messages, _typestore, triangle_dict

    from formation_analysis.arrays import load_run
    from formation_coordinator.runner.summary import format_summary, summarize_run
    from formation_core.scenario import scenario_from_dict

    ts = _typestore()
    messages = _messages(ts)
    before = [m for m in messages if m[2] < START_NS + 12 * TICK_NS]
    after = [m for m in messages if m[2] >= START_NS + 15 * TICK_NS]

    def record(writer, part):
        for topic, msgtype, ns, msg in part:
            if topic not in writer.topics:                       # the continued writer knows bag_0's topics
                writer.add_topic(topic, msgtype, ts.generate_msgdef(msgtype)[0])
            writer.write(topic, ns + 1_000_000, ts.serialize_cdr(msg, msgtype))

    live = Rosbag2McapWriter(tmp_path / 'live' / 'bag')
    record(live, before)
    live.flush()
    bag = tmp_path / 'run' / 'bag'
    shutil.copytree(tmp_path / 'live' / 'bag', bag)              # killed after that flush
    live.close()
    with Rosbag2McapWriter(bag, append=True) as writer:
        record(writer, after)
    gap_s = (after[0][2] - before[-1][2]) * 1e-9

    scenario = scenario_from_dict(triangle_dict())
    comp = load_run(bag, scenario=scenario).completeness
    assert comp.complete and comp.bag_files == ('bag_0.mcap', 'bag_1.mcap')
    assert comp.file_gaps_s == (pytest.approx(gap_s, abs=1e-9),)
    assert comp.messages_read == {t: len(v) for t, v in by_topic(m[:3] for m in before + after).items()}
    assert any('2 files' in note and 'bag_0.mcap -> bag_1.mcap' in note for note in comp.notes), comp.notes
    assert comp.to_dict()['file_gaps_s'] == [pytest.approx(gap_s, abs=1e-9)]

    summary = summarize_run(bag, scenario, 3.0)
    assert summary['bag_files'] == ['bag_0.mcap', 'bag_1.mcap']
    assert summary['bag_file_gaps_s'] == [round(gap_s, 3)]
    assert summary['messages_recorded'] == len(before) + len(after)
    assert summary['final_graph_class'] == 'disconnected'          # the last status comes from bag_1
    assert 'the recorder was restarted' in format_summary(summary)


def test_log_times_out_of_order_across_topics_are_read_back_in_log_time_order(tmp_path):
    """The recorder logs DDS receive times (rosbag2 Jazzy), so a sample taken later may have been
    received earlier than one on another topic: the bag reads in log-time order all the same,
    within a chunk and across chunks, and metadata.yaml spans the earliest to the latest."""
    bag = tmp_path / 'bag'
    names = tuple(TOPICS)[:2]
    order = [(names[0], 30), (names[1], 10), (names[0], 40), (names[1], 20), (names[1], 35), (names[0], 5)]
    written = []
    with Rosbag2McapWriter(bag) as writer:
        add_topics(writer, names)
        for k, (topic, t_ms) in enumerate(order):
            data = cdr(TOPICS[topic][0], k)
            writer.write(topic, t_ms * 1_000_000, data)
            written.append((topic, t_ms * 1_000_000, data))
            if k == 2:
                writer.flush()                               # two chunks whose times overlap
    assert [(m.topic, m.log_time_ns, m.data) for m in iter_raw_messages(bag)] == sorted(written, key=lambda m: m[1])
    meta = metadata(bag)
    assert meta['starting_time']['nanoseconds_since_epoch'] == 5_000_000
    assert meta['duration']['nanoseconds'] == 35_000_000


def test_an_undecodable_or_invalid_message_is_named_or_skipped_and_counted(tmp_path):
    """Bytes a faulty publisher sent are recorded as received. read_bag names the topic and the rule;
    given ``undecodable`` it skips them. The analysis and summary.json skip those and the decodable
    messages that break a rule the nodes check (here a sensing range of inf, another robot's id on a
    status topic, a status older than the last one taken), note them, and keep the bag as it is."""
    import dataclasses

    import numpy as np
    from test_analysis_metrics import _messages, _typestore, triangle_dict

    from formation_bag import BagReadError, read_bag
    from formation_analysis.arrays import load_run
    from formation_coordinator.runner.summary import summarize_run
    from formation_core.scenario import scenario_from_dict

    ts = _typestore()
    messages = _messages(ts)
    bag = tmp_path / 'bag'
    bad_graph, bad_status = [], []
    with Rosbag2McapWriter(bag) as writer:
        for k, (topic, msgtype, ns, msg) in enumerate(messages):
            if topic not in writer.topics:
                writer.add_topic(topic, msgtype, ts.generate_msgdef(msgtype)[0])
            writer.write(topic, ns, ts.serialize_cdr(msg, msgtype))
            if k == len(messages) // 2:
                writer.write('/formation/sensing_graph', ns, b'\x07garbage')
            if topic == '/formation/sensing_graph' and not bad_graph:
                ranges = np.array(msg.sensing_ranges, dtype=float)
                ranges[0] = np.inf
                bad_graph.append(dataclasses.replace(msg, sensing_ranges=ranges))
                writer.write(topic, ns, ts.serialize_cdr(bad_graph[0], msgtype))
            if topic == '/robot_2/status' and not bad_status:
                bad_status.append(dataclasses.replace(msg, robot_id=3, state=0))
                writer.write(topic, ns, ts.serialize_cdr(bad_status[0], msgtype))
        # A replayed old status: its stamp is older than the last one taken on its topic.
        first = next(m for m in messages if m[0] == '/robot_1/status' and m[3].state == 0)
        writer.write(first[0], messages[-1][2], ts.serialize_cdr(first[3], first[1]))
    with pytest.raises(BagReadError, match=r'/formation/sensing_graph .* is not a valid formation_msgs/msg/SensingGraph'):
        list(read_bag(bag))
    skipped = []
    assert len(list(read_bag(bag, undecodable=lambda topic, exc: skipped.append(topic)))) == len(messages) + 3
    assert skipped == ['/formation/sensing_graph']

    scenario = scenario_from_dict(triangle_dict())
    notes = load_run(bag, scenario=scenario).completeness.notes
    assert any("4 recorded messages" in n and "'/formation/sensing_graph': 2" in n and "'/robot_1/status': 1" in n
               and "'/robot_2/status': 1" in n for n in notes), notes
    summary = summarize_run(bag, scenario, 3.0)
    assert summary['messages_recorded'] == len(messages) + 4
    assert summary['formation_value_start'] is not None and summary['final_graph_class'] is not None
