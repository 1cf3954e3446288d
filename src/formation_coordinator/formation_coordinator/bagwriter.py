"""Writing rosbag2 bags (metadata.yaml version 9 + one MCAP file) without ROS.

What ``ros2 bag record -s mcap`` writes on a full Jazzy install (there is no rosbag2_py here),
built on the ``mcap`` library: the ``ros2`` profile, one zstd-compressed chunked MCAP file named
``<bag>_0.mcap``, one schema per message type (its ``ros2msg`` definition, so the bag is
self-describing for rosbags and Foxglove), one channel per topic whose metadata holds the
``offered_qos_profiles`` (YAML text) and ``topic_type_hash`` as rosbag2's MCAP plugin stores them,
and the ``rosbag2_bagfile_information`` of metadata.yaml (version 9: QoS as a list of dicts with
lower-case policy names).

Crash safety: :meth:`Rosbag2McapWriter.flush` writes the open chunk to the file and rewrites
metadata.yaml atomically (write a temporary file, then rename), so after a SIGKILL everything up
to the last flush is readable (the MCAP file then lacks its summary and footer;
:mod:`.bagio` and :mod:`.repair` read it anyway). :meth:`~Rosbag2McapWriter.close` adds the
summary, footer and the final metadata.yaml.

Used by the recorder node (live CDR from raw subscriptions) and by :mod:`.repair` (the readable
part of a damaged bag). No rclpy import here.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version

import yaml
from mcap.writer import CompressionType, Writer

ROSBAG2_VERSION = 9
METADATA_FILE = 'metadata.yaml'
DEFAULT_CHUNK_SIZE = 1024 * 1024          # mcap's default: an unflushed chunk holds up to ~1 MiB
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}


@dataclass
class BagTopic:
    """One topic of a bag being written; :attr:`count` is the messages written so far."""

    name: str
    msgtype: str                    # 'pkg/msg/Type'
    channel_id: int
    qos: list[dict]                 # offered_qos_profiles, rosbag2 version-9 dicts
    type_hash: str                  # 'RIHS01_...' or ''
    serialization_format: str = 'cdr'
    count: int = 0


def dump_yaml(data) -> str:
    """YAML as rosbag2 writes it (block style, keys in insertion order)."""
    return yaml.safe_dump(data, default_flow_style=False, sort_keys=False)


def write_atomically(path: pathlib.Path, text: str) -> None:
    """Replace ``path`` by ``text`` so that a reader (or a crash) sees the old or the new file, never half."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text, encoding='utf-8')
    os.replace(tmp, path)


def _library_name(who: str) -> str:
    try:
        return f'{who}, mcap {version("mcap")}'
    except PackageNotFoundError:
        return who


class Rosbag2McapWriter:
    """A rosbag2 bag (version 9, one MCAP file) written incrementally with the ``mcap`` library.

    Args:
        path: the bag directory (created if absent; the MCAP file must not exist yet).
        compression: chunk compression, ``'zstd'`` (rosbag2's default for MCAP), ``'lz4'`` or ``'none'``.
        chunk_size: a chunk is written out once it holds this many bytes [B] (or at :meth:`flush`).
        library: the MCAP header's library string.

    :meth:`flush` makes everything written so far readable after a crash; :meth:`close` adds the
    MCAP summary and footer and the final metadata. A context manager closes on exit.
    """

    def __init__(self, path: str | os.PathLike, *, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE, library: str = 'formation_coordinator recorder') -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f'compression must be one of {sorted(_COMPRESSION)}, got {compression!r}')
        if not chunk_size > 0:
            raise ValueError(f'chunk_size must be > 0 bytes, got {chunk_size}')
        self.path = pathlib.Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.file_name = f'{self.path.name}_0.mcap'
        self._stream = open(self.path / self.file_name, 'xb')
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile='ros2', library=_library_name(library))
        self._schemas: dict[tuple[str, str, str], int] = {}
        self.topics: dict[str, BagTopic] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._dirty = True
        self.closed = False
        self.write_metadata()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def add_topic(self, name: str, msgtype: str, msgdef: str, qos: Iterable[dict] = (), type_hash: str = '', *,
                  serialization_format: str = 'cdr', msgdef_encoding: str = 'ros2msg') -> BagTopic:
        """Register topic ``name`` of ``msgtype`` (its schema ``msgdef`` once per type and text).

        ``qos`` is the ``offered_qos_profiles`` list (rosbag2 version-9 dicts), ``type_hash`` the
        type's RIHS01 hash (or ''). Returns the topic's entry (also in :attr:`topics`).
        """
        if self.closed:
            raise ValueError(f'bag {self.path} is closed: cannot add topic {name!r}')
        if name in self.topics:
            raise ValueError(f'topic {name!r} is already registered')
        qos = [dict(q) for q in qos]
        key = (msgtype, msgdef_encoding, msgdef)
        schema_id = self._schemas.get(key)
        if schema_id is None:
            schema_id = self._writer.register_schema(msgtype, msgdef_encoding, msgdef.encode('utf-8'))
            self._schemas[key] = schema_id
        channel_id = self._writer.register_channel(
            name, serialization_format, schema_id,
            {'offered_qos_profiles': dump_yaml(qos).strip() if qos else '', 'topic_type_hash': type_hash})
        entry = BagTopic(name, msgtype, channel_id, qos, type_hash, serialization_format)
        self.topics[name] = entry
        self._dirty = True
        return entry

    def write(self, topic: str | BagTopic, timestamp_ns: int, data: bytes, *,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of ``topic`` with log time ``timestamp_ns`` [ns].

        ``publish_time_ns`` defaults to the log time (rosbag2 writes the receive time as both).
        """
        entry = topic if isinstance(topic, BagTopic) else self.topics.get(topic)
        if entry is None:
            raise ValueError(f'topic {topic!r} is not registered (add_topic first)')
        self._writer.add_message(entry.channel_id, timestamp_ns, data,
                                 timestamp_ns if publish_time_ns is None else publish_time_ns, sequence=entry.count)
        entry.count += 1
        if self._start_ns is None or timestamp_ns < self._start_ns:
            self._start_ns = timestamp_ns
        self._end_ns = max(self._end_ns, timestamp_ns)
        self._dirty = True

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` of everything written so far (rosbag2 version 9)."""
        count = self.message_count
        start = self._start_ns if self._start_ns is not None else 0
        duration = {'nanoseconds': max(0, self._end_ns - start) if count else 0}
        starting_time = {'nanoseconds_since_epoch': start}
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': duration,
            'starting_time': starting_time,
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.msgtype, 'serialization_format': t.serialization_format,
                                    'offered_qos_profiles': t.qos, 'type_description_hash': t.type_hash},
                 'message_count': t.count}
                for t in self.topics.values()],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name, 'starting_time': dict(starting_time),
                       'duration': dict(duration), 'message_count': count}],
            'custom_data': {},
            'ros_distro': 'jazzy',
        }

    def write_metadata(self) -> None:
        """Rewrite metadata.yaml (atomically) from what was written so far."""
        write_atomically(self.path / METADATA_FILE, dump_yaml({'rosbag2_bagfile_information': self.metadata()}))

    def flush(self) -> None:
        """Write the open chunk to the file and rewrite metadata.yaml (if anything changed)."""
        if self.closed or not self._dirty:
            return
        self._writer.flush()
        self.write_metadata()
        self._dirty = False

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write the final metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(self.metadata()).strip()})
            self._writer.finish()
        finally:
            self._stream.close()
            self.write_metadata()

    def __enter__(self) -> Rosbag2McapWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
