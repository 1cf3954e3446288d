"""The one walker of MCAP files that may be damaged, and the test for a whole one.

A file is damaged when its writer was killed (it ends after the last flushed chunk, without its
data-end record, summary and footer), when a copy or a full disk cut it at an arbitrary byte, or
when a chunk in the middle is corrupt. :class:`McapWalk` reads such a file record by record from
its start (the summary cannot be trusted, or is missing) and fills a :class:`FileReport`: where
reading stopped and why, chunks lost (a chunk cut short tells from its header the time span of
the messages lost with it; a corrupt one is skipped and reading goes on), and what was read.

:func:`is_whole_mcap` tells a file that ends with a footer pointing to a summary (its index can
be trusted) from one that must be walked. :func:`raw_topic` reads a topic's type, definition,
QoS and type hash from its channel and schema records, as rosbag2's MCAP plugin stores them.
"""

from __future__ import annotations

import io
import pathlib
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk

from .metadata import TopicMetadata, normalize_qos

MCAP_MAGIC = b'\x89MCAP0\r\n'
_RECORD_HEADER = struct.Struct('<BQ')           # opcode, content length [B]
_CHUNK_TIMES = struct.Struct('<QQQ')            # message_start_time, message_end_time, uncompressed_size
_FOOTER_LENGTH = 20                             # summary_start, summary_offset_start (u64), summary_crc (u32)


def is_whole_mcap(file: str | pathlib.Path) -> bool:
    """The file ends with the MCAP magic after a footer that points to a summary (its index)."""
    try:
        with open(file, 'rb') as f:
            size = f.seek(0, 2)
            tail_len = _RECORD_HEADER.size + _FOOTER_LENGTH + len(MCAP_MAGIC)
            if size < len(MCAP_MAGIC) + tail_len:
                return False
            f.seek(0)
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return False
            f.seek(size - tail_len)
            tail = f.read()
    except OSError:
        return False
    opcode, length = _RECORD_HEADER.unpack_from(tail)
    if tail[-len(MCAP_MAGIC):] != MCAP_MAGIC or opcode != Opcode.FOOTER or length != _FOOTER_LENGTH:
        return False
    summary_start, = struct.unpack_from('<Q', tail, _RECORD_HEADER.size)
    return summary_start != 0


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
    not_mcap: bool = False          # its first bytes are not (a beginning of) the MCAP magic
    message_count: int = 0          # messages read (with a known channel)
    first_ns: int | None = None     # log time of the first and last message read [ns]
    last_ns: int | None = None

    @property
    def bytes_unread(self) -> int:
        """Bytes after the last complete record (a cut-off record, or nothing at all)."""
        return self.size_bytes - self.read_until_byte

    @property
    def whole(self) -> bool:
        """Read to its footer with nothing lost on the way."""
        return (self.has_footer and self.has_summary and self.stop_reason is None and not self.lost_chunks
                and not self.orphan_messages)


class McapWalk:
    """Walks an MCAP file's top-level records from its start, filling :attr:`report`.

    :attr:`schemas` and :attr:`channels` hold every definition read so far (by id).
    """

    def __init__(self, path: str | pathlib.Path) -> None:
        self.path = pathlib.Path(path)
        self.report = FileReport(str(self.path), self.path.stat().st_size)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}

    def _chunk_lost(self, offset: int, reason: str, content: bytes) -> None:
        lost = LostChunk(offset, reason)
        if len(content) >= _CHUNK_TIMES.size:
            lost.message_start_ns, lost.message_end_ns, _ = _CHUNK_TIMES.unpack_from(content)
        self.report.lost_chunks.append(lost)

    def _inner(self, records) -> Iterator[tuple[Channel, Message]]:
        rep = self.report
        for record in records:
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    rep.orphan_messages += 1
                    continue
                rep.message_count += 1
                rep.first_ns = record.log_time if rep.first_ns is None else min(rep.first_ns, record.log_time)
                rep.last_ns = record.log_time if rep.last_ns is None else max(rep.last_ns, record.log_time)
                yield channel, record

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Every readable message with its channel, in file order (the report is final once exhausted)."""
        rep = self.report
        with open(self.path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
            if head != MCAP_MAGIC:
                rep.not_mcap = not MCAP_MAGIC.startswith(head)
                rep.stop_reason = ('not an MCAP file (its first 8 bytes are not the MCAP magic)' if rep.not_mcap else
                                   f'the file ends inside the MCAP magic after {len(head)} bytes: nothing was '
                                   'written to it')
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
                        rep.stop_reason = (f'the footer at byte {pos - length - _RECORD_HEADER.size} is not followed '
                                           'by the MCAP magic')
                        return
                    rep.read_until_byte = pos + len(MCAP_MAGIC)
                    rep.has_footer = True
                    rep.has_summary = footer.summary_start != 0
                    if len(tail) > len(MCAP_MAGIC):
                        rep.stop_reason = f'{rep.size_bytes - rep.read_until_byte} bytes follow the closing magic'
                    return
                pos += _RECORD_HEADER.size + length
                rep.read_until_byte = pos

    def run(self) -> FileReport:
        """Walk the whole file (discarding the messages) and return the final report."""
        for _ in self.messages():
            pass
        return self.report


# --- topics and messages as stored ------------------------------------------------------------------

@dataclass
class RawTopic:
    """A topic as stored in the bag: what a writer needs to reproduce it."""

    name: str
    msgtype: str                    # 'pkg/msg/Type'
    msgdef: str                     # the schema text (ros2msg: .msg with dependencies)
    msgdef_encoding: str            # 'ros2msg' (or 'ros2idl'); '' when the schema was lost
    serialization_format: str       # 'cdr'
    qos: list[dict]                 # offered_qos_profiles, version-9 dicts
    type_hash: str                  # 'RIHS01_...' or ''


class RawMessage(NamedTuple):
    """One serialized message: ``(topic, log_time_ns, publish_time_ns, data)``."""

    topic: str
    log_time_ns: int                # receive time [ns; recorder clock]
    publish_time_ns: int
    data: bytes                     # the CDR bytes as recorded


def raw_topic(channel: Channel, schema: Schema | None, listed: TopicMetadata | None = None) -> RawTopic:
    """The topic of an MCAP ``channel`` (rosbag2's channel metadata: offered QoS as YAML text and
    the type hash), completed from metadata.yaml's entry ``listed`` where the file lacks a part."""
    try:
        qos = normalize_qos(channel.metadata.get('offered_qos_profiles'))
    except ValueError:
        qos = []
    return RawTopic(
        name=channel.topic,
        msgtype=schema.name if schema else (listed.msgtype if listed else ''),
        msgdef=schema.data.decode('utf-8') if schema else '',
        msgdef_encoding=schema.encoding if schema else '',
        serialization_format=channel.message_encoding,
        qos=qos or (listed.qos if listed else []),
        type_hash=channel.metadata.get('topic_type_hash', '') or (listed.type_hash if listed else ''))
