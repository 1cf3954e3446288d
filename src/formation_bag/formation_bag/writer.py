"""Writing rosbag2 bags (metadata.yaml version 9 + MCAP files) without ROS.

What ``ros2 bag record -s mcap`` writes on a full Jazzy install (there is no rosbag2_py here),
built on the ``mcap`` library: the ``ros2`` profile, zstd-compressed chunked MCAP files named
``<bag>_<n>.mcap``, one schema per message type (its ``ros2msg`` definition, so the bag is
self-describing for rosbags and Foxglove), one channel per topic whose metadata holds the
``offered_qos_profiles`` (YAML text) and ``topic_type_hash`` as rosbag2's MCAP plugin stores them,
and the ``rosbag2_bagfile_information`` of metadata.yaml (version 9: QoS as a list of dicts with
lower-case policy names; ``relative_file_paths`` and ``files`` list every file in order).

Several files. :meth:`Rosbag2McapWriter.split` closes the open file and continues the bag in the
next one, as rosbag2's splits do. ``append=True`` continues a bag that a previous writer left in
the directory (a recorder killed and restarted): the earlier files are kept, a damaged one (no
footer: its writer was killed) is rewritten in place with its readable part (every readable
message byte for byte, in file order; what the cut destroyed was never readable), the counts
come from the storage (the metadata.yaml of a killed writer is that of its last flush), and the
new messages go to a new file ``<bag>_<n+1>.mcap``; the topic counts continue. A topic keeps the
type, definition, QoS and type hash of its first registration in the bag, so every file's
channel agrees with metadata.yaml (rosbag2 readers match them).

Crash safety: :meth:`Rosbag2McapWriter.flush` writes the open chunk to the file and rewrites
metadata.yaml atomically, so after a SIGKILL everything up to the last flush is readable (the
open file then lacks its summary and footer; the reader and :func:`~formation_bag.repair.repair_bag`
read it anyway). :meth:`~Rosbag2McapWriter.close` adds the summary, footer and the final
metadata.yaml. The open file is locked (``flock``) while written, so a second writer cannot
continue a bag that is still being recorded.
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import time
from collections.abc import Iterable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

from mcap.writer import CompressionType, Writer

from .errors import BagWriteError
from .mcap_walk import FileReport, McapWalk, is_whole_mcap, raw_topic
from .metadata import (METADATA_FILE, ROSBAG2_VERSION, dump_yaml, looks_like_bag, metadata_topics, read_metadata,
                       split_index, storage_files, write_atomically)

DEFAULT_CHUNK_SIZE = 1024 * 1024          # mcap's default: an unflushed chunk holds up to ~1 MiB
METADATA_TIME_SHARE = 0.05                # flush(): metadata.yaml rewrites take at most this share of the time,
METADATA_QUICK_S = 0.01                   # unless each takes less than this [s]
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}


@dataclass
class BagTopic:
    """One topic of a bag being written; :attr:`count` is its messages in the whole bag so far."""

    name: str
    msgtype: str                    # 'pkg/msg/Type'
    msgdef: str                     # schema text; '' if unknown (a continued topic whose schema was lost)
    msgdef_encoding: str            # 'ros2msg', or '' with msgdef
    qos: list[dict]                 # offered_qos_profiles, rosbag2 version-9 dicts
    type_hash: str                  # 'RIHS01_...' or ''
    serialization_format: str = 'cdr'
    count: int = 0
    channel_id: int | None = None   # its channel in the open file (None: not registered there yet)
    last_publish_ns: int | None = None  # the latest publish time of its messages in the bag so far [ns]

    def logged(self, publish_time_ns: int) -> None:
        self.count += 1
        if self.last_publish_ns is None or publish_time_ns > self.last_publish_ns:
            self.last_publish_ns = publish_time_ns


@dataclass
class BagFile:
    """One storage file of the bag: its name (relative to the bag) and what it holds."""

    path: str
    message_count: int = 0
    start_ns: int | None = None     # log time of its first and last message [ns]
    end_ns: int | None = None

    def add(self, timestamp_ns: int) -> None:
        self.message_count += 1
        self.start_ns = timestamp_ns if self.start_ns is None else min(self.start_ns, timestamp_ns)
        self.end_ns = timestamp_ns if self.end_ns is None else max(self.end_ns, timestamp_ns)

    def info(self) -> dict:
        """Its entry of metadata.yaml's ``files``."""
        start = self.start_ns or 0
        return {'path': self.path, 'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': (self.end_ns - start) if self.message_count else 0},
                'message_count': self.message_count}


def _library_name(who: str) -> str:
    try:
        return f'{who}, mcap {version("mcap")}'
    except PackageNotFoundError:
        return who


def check_output(path: str | os.PathLike, append: bool = False) -> bool:
    """Whether a writer at ``path`` continues a bag there (True) or starts a new one (False).

    A new bag needs ``path`` absent or an empty directory; with ``append`` it may also hold a
    rosbag2 bag (metadata.yaml or ``.mcap`` files) to continue. Raises :class:`BagWriteError`
    naming the path otherwise.
    """
    path = pathlib.Path(path)
    if not path.exists():
        return False
    if not path.is_dir():
        raise BagWriteError(f'bag output {str(path)!r} exists and is not a directory')
    if not any(path.iterdir()):
        return False
    if not append:
        raise BagWriteError(f'bag output {str(path)!r} must not exist or be an empty directory '
                            '(append continues a bag in it)')
    if not looks_like_bag(path):
        raise BagWriteError(f'bag output {str(path)!r} is not empty and holds no rosbag2 bag to continue '
                            '(no metadata.yaml, no .mcap file)')
    return True


def _lock(stream, path: pathlib.Path) -> None:
    """Take the exclusive lock of an open bag file; raises if another writer holds it."""
    try:
        fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise BagWriteError(f'bag file {str(path)!r} is being written by another process: '
                            'stop that recorder before continuing the bag') from None


class _OpenFile:
    """One MCAP file being written: its mcap writer, schemas and the channels of the bag's topics."""

    def __init__(self, path: pathlib.Path, compression: CompressionType, chunk_size: int, library: str) -> None:
        self.path = path
        try:
            self.stream = open(path, 'xb')
        except OSError as exc:
            raise BagWriteError(f'cannot create bag file {str(path)!r}: {exc.strerror or exc}') from None
        _lock(self.stream, path)
        self.writer = Writer(self.stream, chunk_size=chunk_size, compression=compression)
        self.writer.start(profile='ros2', library=library)
        self.schemas: dict[tuple[str, str, str], int] = {}

    def register(self, topic: BagTopic) -> int:
        key = (topic.msgtype, topic.msgdef_encoding, topic.msgdef)
        schema_id = self.schemas.get(key)
        if schema_id is None:
            schema_id = self.writer.register_schema(topic.msgtype, topic.msgdef_encoding, topic.msgdef.encode('utf-8'))
            self.schemas[key] = schema_id
        return self.writer.register_channel(
            topic.name, topic.serialization_format, schema_id,
            {'offered_qos_profiles': dump_yaml(topic.qos).strip() if topic.qos else '',
             'topic_type_hash': topic.type_hash})

    def close(self, bag_metadata: dict | None) -> None:
        try:
            if bag_metadata is not None:
                self.writer.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(bag_metadata).strip()})
            self.writer.finish()
        finally:
            self.stream.close()


class Rosbag2McapWriter:
    """A rosbag2 bag (version 9, MCAP files) written incrementally with the ``mcap`` library.

    Args:
        path: the bag directory (created if absent; it must be empty unless ``append``).
        compression: chunk compression, ``'zstd'`` (rosbag2's default for MCAP), ``'lz4'`` or ``'none'``.
        chunk_size: a chunk is written out once it holds this many bytes [B] (or at :meth:`flush`).
        library: the MCAP header's library string.
        append: continue the bag already in ``path`` (see the module docstring); an absent or
            empty ``path`` starts a new bag either way.

    :meth:`flush` makes everything written so far readable after a crash; :meth:`close` adds the
    MCAP summary and footer and the final metadata. A context manager closes on exit.
    Every error is a :class:`~formation_bag.errors.BagWriteError` naming the bag.

    Attributes:
        topics: every topic of the bag by name, with its message count so far.
        files: every storage file of the bag, in order; the last one is open.
        continued: when ``append`` continued a bag, the report of each earlier file as found
            (before a damaged one was rewritten); empty otherwise.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, library: str = 'formation_bag', append: bool = False) -> None:
        if compression not in _COMPRESSION:
            raise BagWriteError(f'compression must be one of {sorted(_COMPRESSION)}, got {compression!r}')
        if not chunk_size > 0:
            raise BagWriteError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        self.path = pathlib.Path(path)
        self._compression = _COMPRESSION[compression]
        self._chunk_size = chunk_size
        self._library = _library_name(library)
        self.topics: dict[str, BagTopic] = {}
        self.files: list[BagFile] = []
        self.continued: list[FileReport] = []
        self.closed = False
        self._next_metadata = 0.0                 # time.monotonic() before which flush() leaves metadata.yaml
        continuing = check_output(self.path, append)
        self.path.mkdir(parents=True, exist_ok=True)
        if continuing:
            self._continue_bag()
        self._file = self._open_next()
        self._dirty = True
        self.write_metadata()

    # --- files ----------------------------------------------------------------------------------------

    def _open_next(self) -> _OpenFile:
        indices = [split_index(f.path) for f in self.files]
        index = max((i for i in indices if i is not None), default=len(self.files) - 1) + 1
        name = f'{self.path.name}_{index}.mcap'
        while (self.path / name).exists():
            index += 1
            name = f'{self.path.name}_{index}.mcap'
        opened = _OpenFile(self.path / name, self._compression, self._chunk_size, self._library)
        self.files.append(BagFile(name))
        for topic in self.topics.values():
            topic.channel_id = None                 # registered in the new file at its first message
        return opened

    def _continue_bag(self) -> None:
        """Take over the bag in :attr:`path`: its topics and counts, every file, damaged ones rewritten."""
        info, _ = read_metadata(self.path)
        listed = metadata_topics(info)
        for file in storage_files(self.path, info):
            if file.is_file():                      # a file listed in metadata.yaml but gone is not part of it
                self.files.append(self._take_file(file, listed))

    def _take_file(self, file: pathlib.Path, listed) -> BagFile:
        """An earlier file of the bag: its topics and counts; rewritten first if it is damaged."""
        with open(file, 'rb') as probe:
            _lock(probe, file)                      # released at once: only a test that no one writes it
        whole = is_whole_mcap(file)
        walk = McapWalk(file)
        logged: list[tuple[BagTopic, int]] = []
        for channel, msg in walk.messages():
            logged.append((self._prior_topic(walk, channel, listed), msg.publish_time))
        report = walk.report
        if report.not_mcap:
            raise BagWriteError(f'cannot continue bag {str(self.path)!r}: {file.name} is not an MCAP file')
        for channel in walk.channels.values():      # topics without a readable message are topics too
            self._prior_topic(walk, channel, listed)
        self.continued.append(report)
        if not (whole and report.whole):
            return self._rewrite_readable(file)
        for topic, publish_time in logged:
            topic.logged(publish_time)
        return BagFile(file.name, report.message_count, report.first_ns, report.last_ns)

    def _prior_topic(self, walk: McapWalk, channel, listed) -> BagTopic:
        entry = self.topics.get(channel.topic)
        if entry is None:
            raw = raw_topic(channel, walk.schemas.get(channel.schema_id), listed.get(channel.topic))
            entry = self.topics[channel.topic] = BagTopic(
                raw.name, raw.msgtype, raw.msgdef, raw.msgdef_encoding, raw.qos, raw.type_hash,
                raw.serialization_format)
        return entry

    def _rewrite_readable(self, file: pathlib.Path) -> BagFile:
        """Replace a damaged ``file`` by a whole MCAP file of its readable messages (file order, bytes as
        read) and count them; messages of a topic whose definition is lost everywhere cannot be written."""
        tmp = file.with_name(file.name + '.rewrite')
        tmp.unlink(missing_ok=True)
        out = _OpenFile(tmp, self._compression, self._chunk_size, self._library)
        entry = BagFile(file.name)
        channels: dict[str, int] = {}
        try:
            for channel, msg in McapWalk(file).messages():
                topic = self.topics[channel.topic]
                if not topic.msgdef_encoding:
                    continue
                if channel.topic not in channels:
                    channels[channel.topic] = out.register(topic)
                out.writer.add_message(channels[channel.topic], msg.log_time, msg.data, msg.publish_time,
                                       sequence=msg.sequence)
                topic.logged(msg.publish_time)
                entry.add(msg.log_time)
        finally:
            out.close(None)
        os.replace(tmp, file)
        return entry

    def split(self) -> None:
        """Close the open file (summary, footer) and continue the bag in the next ``<bag>_<n>.mcap``."""
        if self.closed:
            raise BagWriteError(f'bag {str(self.path)!r} is closed: cannot split it')
        self._file.close(self.metadata())
        self._file = self._open_next()
        self._dirty = True
        self.write_metadata()

    # --- topics and messages --------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def add_topic(self, name: str, msgtype: str, msgdef: str, qos: Iterable[dict] = (), type_hash: str = '', *,
                  serialization_format: str = 'cdr', msgdef_encoding: str = 'ros2msg') -> BagTopic:
        """Register topic ``name`` of ``msgtype`` in the open file (its schema ``msgdef`` once per type and text).

        ``qos`` is the ``offered_qos_profiles`` list (rosbag2 version-9 dicts), ``type_hash`` the
        type's RIHS01 hash (or ''). A topic the bag already holds (from an earlier file) keeps
        its count, QoS and type hash; its type must be the same. Returns the topic's entry (also
        in :attr:`topics`).
        """
        if self.closed:
            raise BagWriteError(f'bag {str(self.path)!r} is closed: cannot add topic {name!r}')
        entry = self.topics.get(name)
        if entry is not None and entry.channel_id is not None:
            raise BagWriteError(f'bag {str(self.path)!r}: topic {name!r} is already registered')
        if entry is None:
            entry = self.topics[name] = BagTopic(name, msgtype, msgdef, msgdef_encoding, [dict(q) for q in qos],
                                                 type_hash, serialization_format)
        elif entry.msgtype != msgtype:
            raise BagWriteError(f'bag {str(self.path)!r}: topic {name!r} has type {entry.msgtype} in the earlier '
                                f'files, not {msgtype}')
        else:
            if not entry.msgdef_encoding:           # its schema was lost with a damaged file
                entry.msgdef, entry.msgdef_encoding = msgdef, msgdef_encoding
            entry.qos = entry.qos or [dict(q) for q in qos]
            entry.type_hash = entry.type_hash or type_hash
        entry.channel_id = self._file.register(entry)
        self._dirty = True
        return entry

    def write(self, topic: str | BagTopic, timestamp_ns: int, data: bytes, *,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of ``topic`` with log time ``timestamp_ns`` [ns].

        ``publish_time_ns`` defaults to the log time (rosbag2 writes the receive time as both).
        A topic of the bag not yet registered in the open file (after a split) is registered here.
        """
        entry = topic if isinstance(topic, BagTopic) else self.topics.get(topic)
        if entry is None or self.topics.get(entry.name) is not entry:
            raise BagWriteError(f'bag {str(self.path)!r}: topic {topic!r} is not registered (add_topic first)')
        if self.closed:
            raise BagWriteError(f'bag {str(self.path)!r} is closed: cannot write to {entry.name!r}')
        if entry.channel_id is None:
            if not entry.msgdef_encoding:
                raise BagWriteError(f'bag {str(self.path)!r}: topic {entry.name!r} has no message definition '
                                    '(add_topic with its definition first)')
            entry.channel_id = self._file.register(entry)
        publish_time_ns = timestamp_ns if publish_time_ns is None else publish_time_ns
        self._file.writer.add_message(entry.channel_id, timestamp_ns, data, publish_time_ns, sequence=entry.count)
        entry.logged(publish_time_ns)
        self.files[-1].add(timestamp_ns)
        self._dirty = True

    # --- metadata, flushing, closing --------------------------------------------------------------------

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` of everything written so far (rosbag2 version 9)."""
        count = self.message_count
        starts = [f.start_ns for f in self.files if f.message_count]
        start = min(starts) if starts else 0
        end = max((f.end_ns for f in self.files if f.message_count), default=start)
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start if count else 0},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.msgtype, 'serialization_format': t.serialization_format,
                                    'offered_qos_profiles': t.qos, 'type_description_hash': t.type_hash},
                 'message_count': t.count}
                for t in self.topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self.files],
            'files': [f.info() for f in self.files],
            'custom_data': {},
            'ros_distro': 'jazzy',
        }

    def write_metadata(self) -> None:
        """Rewrite metadata.yaml (atomically) from what was written so far."""
        write_atomically(self.path / METADATA_FILE, dump_yaml({'rosbag2_bagfile_information': self.metadata()}))

    def flush(self) -> None:
        """Write the open chunk to the file and rewrite metadata.yaml (if anything changed).

        A rewrite that took t > ``METADATA_QUICK_S`` seconds waits t / ``METADATA_TIME_SHARE``
        for the next, so that rewriting takes at most that share of the time (a bag of 2,000
        topics has a 1.4 MB metadata.yaml); the chunk still goes to the file every time, and
        :meth:`close` always writes the final metadata.
        """
        if self.closed or not self._dirty:
            return
        self._file.writer.flush()
        now = time.monotonic()
        if now < self._next_metadata:
            return
        self.write_metadata()
        cost = time.monotonic() - now
        self._next_metadata = now + cost / METADATA_TIME_SHARE if cost > METADATA_QUICK_S else now
        self._dirty = False

    def close(self) -> None:
        """Finish the open MCAP file (summary, footer) and write the final metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self._file.close(self.metadata())
        finally:
            self.write_metadata()

    def __enter__(self) -> Rosbag2McapWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

