"""Reading recorded bags (no rclpy): messages decoded with the bag's own type definitions.

A rosbag2 directory (metadata.yaml + MCAP or sqlite3 storage) or a single ``.mcap`` file is
read with rosbags' :class:`~rosbags.highlevel.AnyReader`, whose typestore is built only from the
definitions embedded in the bag (``get_types_from_msg`` on each connection's ``msgdef``), so a
bag is readable without the workspace that recorded it. An MCAP file without its footer (the
recorder was killed) is read record by record with ``mcap``'s stream reader instead, up to the
last complete chunk; :func:`bag_complete` tells the two apart.
"""

from __future__ import annotations

import pathlib
from collections.abc import Collection, Iterator
from typing import Any, NamedTuple

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """A path that is not a readable bag; the message names the path and the reason."""


class BagMessage(NamedTuple):
    """One decoded message: ``(topic, msgtype, timestamp_ns, msg)``."""

    topic: str
    msgtype: str          # e.g. 'geometry_msgs/msg/PoseStamped'
    timestamp_ns: int     # receive (log) time [ns; recorder clock]
    msg: Any              # a rosbags dataclass of ``msgtype``


def _storage_files(path: pathlib.Path) -> list[pathlib.Path]:
    """The storage files of a bag directory or file; raises :class:`BagError` if it is not a bag."""
    if not path.exists():
        raise BagError(f'bag {str(path)!r} does not exist')
    if path.is_file():
        if path.suffix not in ('.mcap', '.db3'):
            raise BagError(f'{str(path)!r} is not a bag: expected a rosbag2 directory, .mcap or .db3 file')
        return [path]
    files = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    if not (path / 'metadata.yaml').is_file() and not files:
        raise BagError(f'{str(path)!r} is not a rosbag2 bag: no metadata.yaml and no .mcap/.db3 file')
    if not files:
        raise BagError(f'bag {str(path)!r} has a metadata.yaml but no storage file')
    return files


def _mcap_has_footer(file: pathlib.Path) -> bool:
    with open(file, 'rb') as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagError(f'{str(file)!r} is not an MCAP file (bad magic)')
        size = f.seek(0, 2)
        if size < 2 * len(MCAP_MAGIC):
            return False
        f.seek(-len(MCAP_MAGIC), 2)
        return f.read() == MCAP_MAGIC


def bag_complete(path: str | pathlib.Path) -> bool:
    """Whether the bag was closed properly (a metadata.yaml, when a directory, and every MCAP
    file ends with its footer). An incomplete bag is still readable by :func:`read_bag`."""
    path = pathlib.Path(path)
    files = _storage_files(path)
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        return False
    return all(_mcap_has_footer(f) for f in files if f.suffix == '.mcap')


def read_bag(path: str | pathlib.Path, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
    """Yield the messages of the bag at ``path`` (on ``topics``, or all), decoded.

    A complete bag yields in time order; a bag whose MCAP lacks its footer yields in file order
    (the recorder's receive order) every message of the chunks that reached the file.
    """
    path = pathlib.Path(path)
    wanted = None if topics is None else set(topics)
    if bag_complete(path):
        yield from _read_complete(path, wanted)
    else:
        for file in _storage_files(path):
            if file.suffix != '.mcap':
                raise BagError(f'{str(path)!r} is incomplete and not MCAP: cannot recover {file.name}')
            yield from _read_unfinished_mcap(file, wanted)


def topic_counts(path: str | pathlib.Path) -> dict[str, int]:
    """Messages per topic, counted in the storage (not taken from metadata.yaml)."""
    path = pathlib.Path(path)
    if bag_complete(path):
        counts: dict[str, int] = {}
        with _any_reader(path) as reader:
            for conn in reader.connections:
                counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
        return counts
    counts = {}
    for file in _storage_files(path):
        for topic, _, _, _ in _raw_unfinished_mcap(file, None):
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def _any_reader(path: pathlib.Path) -> AnyReader:
    try:
        return AnyReader([path])
    except (AnyReaderError, ReaderError, FileNotFoundError) as exc:
        raise BagError(f'cannot open bag {str(path)!r}: {exc}') from exc


def _read_complete(path: pathlib.Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    try:
        with _any_reader(path) as reader:
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not connections:                 # AnyReader reads everything for an empty list
                return
            for conn, timestamp, raw in reader.messages(connections=connections):
                yield BagMessage(conn.topic, conn.msgtype, timestamp, reader.deserialize(raw, conn.msgtype))
    except (AnyReaderError, ReaderError) as exc:
        raise BagError(f'cannot read bag {str(path)!r}: {exc}') from exc


def _raw_unfinished_mcap(file: pathlib.Path,
                         wanted: set[str] | None) -> Iterator[tuple[str, Schema | None, int, bytes]]:
    """``(topic, schema, log_time_ns, cdr)`` of every complete record of an MCAP file, in file order."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(file, 'rb') as f:
        records = StreamReader(f).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - the record cut short by the kill ends the data
                return
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise BagError(f'{str(file)!r}: message on unknown channel {record.channel_id}')
                if wanted is None or channel.topic in wanted:
                    yield channel.topic, schemas.get(channel.schema_id), record.log_time, record.data


def _read_unfinished_mcap(file: pathlib.Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    typestore: Typestore = get_typestore(Stores.EMPTY)
    registered: set[str] = set()
    for topic, schema, timestamp, raw in _raw_unfinished_mcap(file, wanted):
        if schema is None or schema.encoding != 'ros2msg':
            raise BagError(f'{str(file)!r}: topic {topic} has no ros2msg schema to decode it with')
        if schema.name not in registered:
            typestore.register(get_types_from_msg(schema.data.decode('utf-8'), schema.name))
            registered.add(schema.name)
        yield BagMessage(topic, schema.name, timestamp, typestore.deserialize_cdr(raw, schema.name))
