"""Inspecting and repairing damaged rosbag2 (MCAP) bags, without ROS.

A bag is damaged when its recorder was killed (SIGKILL, power loss: the MCAP file ends after the
last flushed chunk, without its data-end record, summary and footer; metadata.yaml is the one of
the last flush), when a copy or a full disk truncated the MCAP file at an arbitrary byte, or when
metadata.yaml is missing. rosbag2 readers (``ros2 bag``, rosbags' ``Reader``) then refuse the bag.

:func:`inspect_bag` walks each MCAP file record by record from its start (the summary cannot be
trusted, or is missing) and reports what is readable: whether metadata.yaml exists and parses,
whether the file has its footer and summary, the messages readable per topic next to the counts of
metadata.yaml, the byte offset where reading stopped and why, and the bytes and chunks lost (a
chunk cut short tells from its header the time span of the messages lost with it). A corrupt chunk
in the middle (bad CRC or compression) is skipped and reading goes on.

:func:`repair_bag` writes the readable part as a new, complete bag with
:class:`.bagwriter.Rosbag2McapWriter`: the same topics, types, message definitions, serialization
formats, offered QoS and type hashes; every readable message byte for byte with its log and
publish times, in file order (the recorder's receive order).

:func:`open_raw` gives the topics and the serialized messages of any bag, complete or not (the
replay tool uses it).

What can never be reported: the messages a killed recorder still held in memory (at most one
flush period) never reached the file, and metadata.yaml of the last flush does not count them.
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
import struct
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk

from .bagwriter import METADATA_FILE, Rosbag2McapWriter

MCAP_MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEADER = struct.Struct('<BQ')           # opcode, content length [B]
_CHUNK_TIMES = struct.Struct('<QQQ')            # message_start_time, message_end_time, uncompressed_size


class BagRepairError(Exception):
    """A path that is not a bag, or an output that cannot be written; the message says which and why."""


# --- QoS in rosbag2's version-9 form ----------------------------------------------------------------

# rmw enum values (metadata version <= 8 stores integers) -> version-9 names.
_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown', 4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown', 4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def normalize_qos(profiles) -> list[dict]:
    """``offered_qos_profiles`` as rosbag2 version 9 writes it: a list of dicts, lower-case policy names.

    Accepts the version-9 list, the version <= 8 YAML string (integer policies), or ''/None (no
    profiles). Raises ``ValueError`` on text that is not such a list.
    """
    if profiles in (None, '', []):
        return []
    if isinstance(profiles, str):
        try:
            profiles = yaml.safe_load(profiles)
        except yaml.YAMLError as exc:
            raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
        if profiles is None:
            return []
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise ValueError(f'offered_qos_profiles must be a list of QoS dicts, got {profiles!r}')
    out = []
    for profile in profiles:
        q = dict(profile)
        for key, names in _POLICY_NAMES.items():
            value = q.get(key)
            if isinstance(value, int) and not isinstance(value, bool):
                q[key] = names.get(value, 'unknown')
            elif isinstance(value, str):
                q[key] = value.lower()
        out.append(q)
    return out


# --- the bag's parts --------------------------------------------------------------------------------

@dataclass
class RawTopic:
    """A topic as stored in the bag: what a writer needs to reproduce it."""

    name: str
    msgtype: str                    # 'pkg/msg/Type'
    msgdef: str                     # the schema text (ros2msg: .msg with dependencies)
    msgdef_encoding: str            # 'ros2msg' (or 'ros2idl')
    serialization_format: str       # 'cdr'
    qos: list[dict]                 # offered_qos_profiles, version-9 dicts
    type_hash: str                  # 'RIHS01_...' or ''


class RawMessage(NamedTuple):
    """One serialized message: ``(topic, log_time_ns, publish_time_ns, data)``."""

    topic: str
    log_time_ns: int                # receive time [ns; recorder clock]
    publish_time_ns: int
    data: bytes                     # the CDR bytes as recorded


def read_metadata(bag: pathlib.Path) -> tuple[dict | None, str | None]:
    """``(rosbag2_bagfile_information, None)``, or ``(None, why not)`` if metadata.yaml is absent or broken."""
    path = bag / METADATA_FILE
    if not path.is_file():
        return None, 'metadata.yaml is missing'
    try:
        info = yaml.safe_load(path.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        if not isinstance(info, dict):
            raise TypeError('not a mapping')
        return info, None
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        return None, f'metadata.yaml is unreadable: {type(exc).__name__}: {exc}'


def _metadata_topics(info: dict | None) -> dict[str, dict]:
    """``{name: {'type', 'count', 'qos', 'type_hash'}}`` of metadata.yaml (empty if none)."""
    out: dict[str, dict] = {}
    for entry in (info or {}).get('topics_with_message_count') or []:
        try:
            tm = entry['topic_metadata']
            qos = normalize_qos(tm.get('offered_qos_profiles'))
        except (KeyError, TypeError, ValueError):
            continue
        out[tm['name']] = {'type': tm.get('type', ''), 'count': int(entry.get('message_count', 0)), 'qos': qos,
                           'type_hash': tm.get('type_description_hash', '') or ''}
    return out


def storage_files(bag: pathlib.Path, info: dict | None) -> list[pathlib.Path]:
    """The MCAP files of a bag directory (metadata.yaml's order, else by name) or the file itself."""
    if not bag.exists():
        raise BagRepairError(f'bag {str(bag)!r} does not exist')
    if bag.is_file():
        if bag.suffix != '.mcap':
            raise BagRepairError(f'{str(bag)!r} is not an MCAP file or a rosbag2 directory')
        return [bag]
    listed = [bag / p for p in (info or {}).get('relative_file_paths') or []]
    if listed and (info or {}).get('storage_identifier', 'mcap') != 'mcap':
        raise BagRepairError(f'bag {str(bag)!r} uses storage {info.get("storage_identifier")!r}: only MCAP is supported')
    found = sorted(bag.glob('*.mcap'))
    files = [p for p in listed if p.suffix == '.mcap'] or found
    files += [p for p in found if p not in files]
    if not files:
        raise BagRepairError(f'{str(bag)!r} holds no MCAP file' +
                             ('' if info else ' and no metadata.yaml: it is not a rosbag2 bag'))
    return files


# --- walking one MCAP file --------------------------------------------------------------------------

@dataclass
class LostChunk:
    """A chunk that could not be read; its message times come from its header when that survived."""

    offset: int                     # byte offset of the chunk record in the file
    reason: str
    message_start_ns: int | None = None
    message_end_ns: int | None = None


@dataclass
class FileReport:
    """What one MCAP file holds and where reading it stopped."""

    path: str
    size_bytes: int
    has_footer: bool = False        # the file ends with its footer record and magic
    has_summary: bool = False       # ... and the footer points to a summary section (index)
    data_end_reached: bool = False  # the data section's end record was read
    read_until_byte: int = 0        # end of the last complete record read
    stop_reason: str | None = None  # why reading stopped early (None: the file is whole)
    chunks_read: int = 0
    lost_chunks: list[LostChunk] = field(default_factory=list)
    orphan_messages: int = 0        # messages on channels whose definition was lost

    @property
    def bytes_unread(self) -> int:
        """Bytes after the last complete record (a cut-off record, or nothing at all)."""
        return self.size_bytes - self.read_until_byte


class _McapWalk:
    """Walks an MCAP file's top-level records from its start, filling a :class:`FileReport`."""

    def __init__(self, path: pathlib.Path) -> None:
        self.path = path
        self.report = FileReport(str(path), path.stat().st_size)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}

    def _chunk_lost(self, offset: int, reason: str, content: bytes) -> None:
        lost = LostChunk(offset, reason)
        if len(content) >= _CHUNK_TIMES.size:
            lost.message_start_ns, lost.message_end_ns, _ = _CHUNK_TIMES.unpack_from(content)
        self.report.lost_chunks.append(lost)

    def _inner(self, records) -> Iterator[tuple[Channel, Message]]:
        for record in records:
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    self.report.orphan_messages += 1
                else:
                    yield channel, record

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Every readable message with its channel, in file order (the report is final once exhausted)."""
        rep = self.report
        with open(self.path, 'rb') as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                rep.stop_reason = 'not an MCAP file (its first 8 bytes are not the MCAP magic)'
                return
            pos = rep.read_until_byte = len(MCAP_MAGIC)
            while True:
                head = f.read(_RECORD_HEADER.size)
                if not head:
                    rep.stop_reason = (f'the file ends after a complete record at byte {pos}, without the '
                                       'data-end record, summary and footer (writer killed or file cut there)')
                    return
                if len(head) < _RECORD_HEADER.size:
                    rep.stop_reason = f'the file ends inside a record header at byte {pos}'
                    return
                opcode, length = _RECORD_HEADER.unpack(head)
                content = f.read(min(length, rep.size_bytes))
                name = Opcode(opcode).name.lower() if opcode in Opcode._value2member_map_ else f'opcode {opcode:#x}'
                if len(content) < length:
                    rep.stop_reason = (f'the {name} record at byte {pos} is cut short: '
                                       f'{len(content)} of its {length} bytes are in the file')
                    if opcode == Opcode.CHUNK:
                        self._chunk_lost(pos, 'cut short by the end of the file', content)
                    return
                stream = ReadDataStream(io.BytesIO(content))
                if opcode == Opcode.CHUNK:
                    try:
                        inner = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    except Exception as exc:  # noqa: BLE001 - CRC, compression or framing: this chunk is lost
                        self._chunk_lost(pos, f'unreadable: {type(exc).__name__}: {exc}', content)
                    else:
                        rep.chunks_read += 1
                        yield from self._inner(inner)
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                    try:
                        record = (Schema.read(stream) if opcode == Opcode.SCHEMA else
                                  Channel.read(stream) if opcode == Opcode.CHANNEL else Message.read(stream, length))
                    except Exception as exc:  # noqa: BLE001 - a malformed record ends the readable data
                        rep.stop_reason = f'the {name} record at byte {pos} is malformed: {exc}'
                        return
                    if not rep.data_end_reached or not isinstance(record, Message):
                        yield from self._inner([record])
                elif opcode == Opcode.DATA_END:
                    DataEnd.read(stream)
                    rep.data_end_reached = True
                elif opcode == Opcode.FOOTER:
                    footer = Footer.read(stream)
                    pos += _RECORD_HEADER.size + length
                    rep.read_until_byte = pos
                    tail = f.read(len(MCAP_MAGIC) + 1)
                    if tail[:len(MCAP_MAGIC)] != MCAP_MAGIC:
                        rep.stop_reason = f'the footer at byte {pos - length - _RECORD_HEADER.size} is not followed by the MCAP magic'
                        return
                    rep.read_until_byte = pos + len(MCAP_MAGIC)
                    rep.has_footer = True
                    rep.has_summary = footer.summary_start != 0
                    if len(tail) > len(MCAP_MAGIC):
                        rep.stop_reason = f'{rep.size_bytes - rep.read_until_byte} bytes follow the closing magic'
                    return
                pos += _RECORD_HEADER.size + length
                rep.read_until_byte = pos


def _raw_topic(walk: _McapWalk, channel: Channel, meta_topics: dict[str, dict]) -> RawTopic:
    schema = walk.schemas.get(channel.schema_id)
    meta = meta_topics.get(channel.topic, {})
    try:
        qos = normalize_qos(channel.metadata.get('offered_qos_profiles'))
    except ValueError:
        qos = []
    return RawTopic(
        name=channel.topic,
        msgtype=schema.name if schema else meta.get('type', ''),
        msgdef=schema.data.decode('utf-8') if schema else '',
        msgdef_encoding=schema.encoding if schema else '',
        serialization_format=channel.message_encoding,
        qos=qos or meta.get('qos', []),
        type_hash=channel.metadata.get('topic_type_hash', '') or meta.get('type_hash', ''))


# --- the report ------------------------------------------------------------------------------------

@dataclass
class TopicReport:
    """One topic: messages readable in the storage next to the count metadata.yaml gives."""

    name: str
    msgtype: str
    readable: int = 0
    metadata_count: int | None = None   # None: not in metadata.yaml (or no metadata.yaml)
    first_ns: int | None = None         # log time of the first and last readable message [ns]
    last_ns: int | None = None
    has_definition: bool = True         # False: listed in metadata.yaml but its schema/channel was lost

    @property
    def missing(self) -> int | None:
        """Messages metadata.yaml counts that are not readable (negative: more readable than it counts)."""
        return None if self.metadata_count is None else self.metadata_count - self.readable


@dataclass
class BagReport:
    """What :func:`inspect_bag` found (and, after :func:`repair_bag`, what was written)."""

    bag: str
    metadata_present: bool
    metadata_error: str | None
    metadata_final: bool                # metadata.yaml counts match the storage: it was written at close
    files: list[FileReport]
    topics: dict[str, TopicReport]
    repaired_to: str | None = None
    messages_written: int | None = None

    @property
    def messages_readable(self) -> int:
        return sum(t.readable for t in self.topics.values())

    @property
    def messages_in_metadata(self) -> int | None:
        if not self.metadata_present:
            return None
        return sum(t.metadata_count or 0 for t in self.topics.values())

    @property
    def last_readable_ns(self) -> int | None:
        ends = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(ends) if ends else None

    @property
    def complete(self) -> bool:
        """Whether a rosbag2 reader opens the bag and reads all of it: nothing to repair."""
        return (self.metadata_present and self.metadata_error is None
                and all(f.has_footer and f.has_summary and f.stop_reason is None and not f.lost_chunks
                        and not f.orphan_messages for f in self.files)
                and all(t.missing in (0, None) and t.has_definition for t in self.topics.values()))

    def to_dict(self) -> dict:
        """Plain data for JSON (with the derived numbers)."""
        out = asdict(self)
        out.update(complete=self.complete, messages_readable=self.messages_readable,
                   messages_in_metadata=self.messages_in_metadata, last_readable_ns=self.last_readable_ns)
        for f, fd in zip(self.files, out['files']):
            fd['bytes_unread'] = f.bytes_unread
        for name, td in out['topics'].items():
            td['missing'] = self.topics[name].missing
        return out


def _iter_bag(bag: pathlib.Path) -> Iterator[tuple[str, RawTopic | RawMessage | None, BagReport]]:
    """Walk every storage file of ``bag`` in order: ``('topic', RawTopic, report)`` when a topic is
    first seen, ``('message', RawMessage, report)`` per readable message (file order), and last
    ``('end', None, report)`` with the finished report."""
    if bag.is_dir():
        info, error = read_metadata(bag)
        if not (bag / METADATA_FILE).exists():
            error = None                          # missing is reported by metadata_present
    else:
        info, error = None, None
    files = storage_files(bag, info)
    meta_topics = _metadata_topics(info)
    report = BagReport(str(bag), info is not None, error, False, [], {})
    for name, meta in meta_topics.items():
        report.topics[name] = TopicReport(name, meta['type'], metadata_count=meta['count'])
    topics: dict[str, RawTopic] = {}

    def first_seen(walk: _McapWalk, channel: Channel) -> RawTopic:
        topic = topics[channel.topic] = _raw_topic(walk, channel, meta_topics)
        report.topics.setdefault(channel.topic, TopicReport(channel.topic, topic.msgtype))
        return topic

    for file in files:
        if not file.is_file():
            report.files.append(FileReport(str(file), 0, stop_reason='listed in metadata.yaml but missing'))
            continue
        walk = _McapWalk(file)
        report.files.append(walk.report)
        for channel, msg in walk.messages():
            if channel.topic not in topics:
                yield 'topic', first_seen(walk, channel), report
            tr = report.topics[channel.topic]
            tr.readable += 1
            tr.first_ns = msg.log_time if tr.first_ns is None else min(tr.first_ns, msg.log_time)
            tr.last_ns = msg.log_time if tr.last_ns is None else max(tr.last_ns, msg.log_time)
            yield 'message', RawMessage(channel.topic, msg.log_time, msg.publish_time, msg.data), report
        for channel in walk.channels.values():      # channels without a readable message are topics too
            if channel.topic not in topics:
                yield 'topic', first_seen(walk, channel), report
    for name, tr in report.topics.items():
        tr.has_definition = name in topics and bool(topics[name].msgdef_encoding)
    report.metadata_final = report.metadata_present and all(t.missing == 0 for t in report.topics.values())
    yield 'end', None, report


def inspect_bag(bag: str | pathlib.Path) -> BagReport:
    """Walk the bag at ``bag`` (a rosbag2 directory or an .mcap file) and report what is readable.

    Raises :class:`BagRepairError` if it is not a bag at all.
    """
    for kind, _, report in _iter_bag(pathlib.Path(bag)):
        if kind == 'end':
            return report
    raise AssertionError('unreachable: _iter_bag always ends with its report')


def repair_bag(bag: str | pathlib.Path, out: str | pathlib.Path) -> BagReport:
    """Write the readable part of ``bag`` as a new complete bag at ``out`` (absent or empty directory).

    Topics keep their type, definition, serialization format, offered QoS and type hash; messages
    keep their bytes, log and publish times and file order. Topics whose definition was lost
    (listed only in metadata.yaml) cannot be written and are reported. Returns the inspection of
    ``bag`` with ``repaired_to`` and ``messages_written`` set.
    """
    bag, out = pathlib.Path(bag), pathlib.Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise BagRepairError(f'output {str(out)!r} must not exist or be an empty directory')
    if out.resolve() == bag.resolve():
        raise BagRepairError(f'output {str(out)!r} is the input bag: write the repaired bag elsewhere')
    storage_files(bag, read_metadata(bag)[0] if bag.is_dir() else None)      # not a bag: fail before writing
    written = 0
    with Rosbag2McapWriter(out, library='formation_coordinator repair') as writer:
        for kind, item, report in _iter_bag(bag):
            if kind == 'topic':
                if not item.msgdef_encoding:
                    continue                      # no schema: reported as a lost definition
                writer.add_topic(item.name, item.msgtype, item.msgdef, item.qos, item.type_hash,
                                 serialization_format=item.serialization_format,
                                 msgdef_encoding=item.msgdef_encoding)
            elif kind == 'message' and item.topic in writer.topics:
                writer.write(item.topic, item.log_time_ns, item.data, publish_time_ns=item.publish_time_ns)
                written += 1
    report.repaired_to = str(out)
    report.messages_written = written
    return report


# --- reading serialized messages (for replay) -----------------------------------------------------

def open_raw(bag: str | pathlib.Path) -> tuple[dict[str, RawTopic], BagReport]:
    """The topics of ``bag`` (in order of appearance) and its inspection, in one pass over the storage."""
    topics: dict[str, RawTopic] = {}
    for kind, item, report in _iter_bag(pathlib.Path(bag)):
        if kind == 'topic':
            topics[item.name] = item
    return topics, report


def iter_raw_messages(bag: str | pathlib.Path, topics=None) -> Iterator[RawMessage]:
    """The readable serialized messages of ``bag`` (on ``topics``, or all).

    A whole MCAP file (footer and summary) is read through its index in log-time order; a damaged
    one record by record in file order (the recorder's receive order).
    """
    bag = pathlib.Path(bag)
    wanted = None if topics is None else set(topics)
    info, _ = read_metadata(bag) if bag.is_dir() else (None, None)
    for file in storage_files(bag, info):
        if not file.is_file():
            continue                              # listed in metadata.yaml but missing: inspect_bag reports it
        if _whole_mcap(file):
            from mcap.reader import make_reader
            with open(file, 'rb') as f:
                for _, channel, msg in make_reader(f).iter_messages(
                        topics=None if wanted is None else sorted(wanted), log_time_order=True):
                    yield RawMessage(channel.topic, msg.log_time, msg.publish_time, msg.data)
        else:
            for channel, msg in _McapWalk(file).messages():
                if wanted is None or channel.topic in wanted:
                    yield RawMessage(channel.topic, msg.log_time, msg.publish_time, msg.data)


def _whole_mcap(file: pathlib.Path) -> bool:
    """The file ends with the MCAP magic after a footer that points to a summary."""
    try:
        with open(file, 'rb') as f:
            size = f.seek(0, 2)
            tail_len = _RECORD_HEADER.size + 20 + len(MCAP_MAGIC)
            if size < len(MCAP_MAGIC) + tail_len:
                return False
            f.seek(size - tail_len)
            tail = f.read()
    except OSError:
        return False
    opcode, length = _RECORD_HEADER.unpack_from(tail)
    if tail[-len(MCAP_MAGIC):] != MCAP_MAGIC or opcode != Opcode.FOOTER or length != 20:
        return False
    summary_start, = struct.unpack_from('<Q', tail, _RECORD_HEADER.size)
    return summary_start != 0


# --- the human report -------------------------------------------------------------------------------

def _seconds(ns: int | None, t0: int | None) -> str:
    return '-' if ns is None or t0 is None else f'{(ns - t0) * 1e-9:.3f} s'


def format_report(report: BagReport) -> str:
    """A few lines a person reads: is the bag whole, and if not, what was lost where."""
    lines = [f'bag {report.bag}: ' + ('complete (nothing to repair)' if report.complete else 'DAMAGED')]
    if report.metadata_error:
        lines.append(f'  metadata.yaml: {report.metadata_error}')
    elif not report.metadata_present:
        lines.append('  metadata.yaml: missing (rosbag2 readers cannot open the bag without it)')
    else:
        lines.append('  metadata.yaml: present, ' + (
            'its counts match the storage' if report.metadata_final else
            'its counts differ from the storage (written at an earlier flush, or the storage lost data)'))
    firsts = [t.first_ns for t in report.topics.values() if t.first_ns is not None]
    t0 = min(firsts) if firsts else None
    for f in report.files:
        state = ('footer and summary present' if f.has_footer and f.has_summary else
                 'footer present but no summary' if f.has_footer else 'NO footer/summary')
        lines.append(f'  {pathlib.Path(f.path).name}: {f.size_bytes} bytes, {state}; {f.chunks_read} chunks read')
        if f.stop_reason:
            lines.append(f'    reading stopped at byte {f.read_until_byte}: {f.stop_reason}; '
                         f'{f.bytes_unread} bytes unread')
        for lost in f.lost_chunks:
            span = ('' if lost.message_start_ns is None else
                    f', messages from {_seconds(lost.message_start_ns, t0)} to {_seconds(lost.message_end_ns, t0)}')
            lines.append(f'    chunk at byte {lost.offset} lost ({lost.reason}{span})')
        if f.orphan_messages:
            lines.append(f'    {f.orphan_messages} messages on channels whose definition was lost')
    lines.append(f'  {"topic":<32} {"type":<36} {"readable":>8} {"metadata":>8} {"missing":>7}  last message')
    for t in sorted(report.topics.values(), key=lambda t: t.name):
        meta = '-' if t.metadata_count is None else str(t.metadata_count)
        missing = '-' if t.missing is None else str(t.missing)
        note = '' if t.has_definition else '  (definition lost: cannot be written)'
        lines.append(f'  {t.name:<32} {t.msgtype:<36} {t.readable:>8} {meta:>8} {missing:>7}  '
                     f'{_seconds(t.last_ns, t0)}{note}')
    total_meta = report.messages_in_metadata
    lines.append(f'  readable: {report.messages_readable} messages, up to {_seconds(report.last_readable_ns, t0)}'
                 + ('' if total_meta is None else f'; metadata.yaml counts {total_meta}'))
    if not report.complete:
        lost = sum(max(0, t.missing or 0) for t in report.topics.values())
        if lost:
            lines.append(f'  lost: {lost} messages that metadata.yaml counts are not readable')
        if report.files and all(f.data_end_reached and not f.lost_chunks and not f.orphan_messages
                                for f in report.files):
            lines.append('  every message is readable: only the index (summary, footer) or metadata.yaml is missing')
        elif any(f.stop_reason and not f.data_end_reached for f in report.files):
            lines.append('  note: if the recorder was killed, the messages it still held in memory (at most one flush '
                         'period) never reached the file, and no count includes them.')
    if report.repaired_to:
        written = sum(t.has_definition for t in report.topics.values())
        lines.append(f'repaired bag {report.repaired_to}: {report.messages_written} messages on {written} '
                     f'topic{"" if written == 1 else "s"} (complete: metadata.yaml v9, MCAP with summary)')
    elif not report.complete:
        lines.append('  `formation analyze` reads this bag as it is, as far as it is whole; '
                     '`formation repair BAG --out NEW_BAG` writes the readable part as a valid bag.')
    return '\n'.join(lines)


# --- the command line -------------------------------------------------------------------------------

def add_repair_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``repair BAG [--out NEW_BAG] [--json]`` to a ``formation`` sub-parser set."""
    p = subparsers.add_parser(
        'repair', help='report what a damaged bag lost; with --out, rewrite its readable part as a valid bag',
        description='Inspect a rosbag2 (MCAP) bag record by record: metadata.yaml, footer and summary, messages '
                    'readable per topic against metadata.yaml, where reading stopped, bytes and chunks lost. '
                    'With --out, write every readable message (byte for byte, same topics, types, definitions '
                    'and QoS) as a new complete bag. Exit code: 0 written or complete, 1 damaged (no --out), '
                    '2 not a bag.')
    p.add_argument('bag', help='rosbag2 directory or .mcap file')
    p.add_argument('--out', help='repaired bag directory to create (must not exist or be empty)')
    p.add_argument('--json', action='store_true', help='print the report as JSON instead of text')
    return p


def run_repair(args) -> int:
    """``formation repair``: print the report; write the repaired bag if ``args.out``."""
    try:
        report = repair_bag(args.bag, args.out) if args.out else inspect_bag(args.bag)
    except BagRepairError as exc:
        print(f'formation repair: error: {exc}', file=sys.stderr)
        return 2
    print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
    return 0 if args.out or report.complete else 1
