"""Inspecting and repairing damaged rosbag2 (MCAP) bags.

A bag is damaged when its recorder was killed (SIGKILL, power loss: the open MCAP file ends after
the last flushed chunk, without its data-end record, summary and footer; metadata.yaml is the one
of the last flush), when a copy or a full disk truncated an MCAP file at an arbitrary byte, or
when metadata.yaml is missing. rosbag2 readers (``ros2 bag``, rosbags' ``Reader``) then refuse it.

:func:`inspect_bag` walks every MCAP file of the bag, in order, record by record from its start
(:class:`~.mcap_walk.McapWalk`) and reports what is readable: whether metadata.yaml exists and
parses, whether each file has its footer and summary, the messages readable per topic next to
the counts of metadata.yaml, where reading stopped in each file and why, the bytes and chunks
lost, and the time gaps between consecutive files.

:func:`repair_bag` writes the readable part as a new, complete bag with
:class:`~.writer.Rosbag2McapWriter`: the same topics, types, message definitions, serialization
formats, offered QoS and type hashes; every readable message byte for byte with its log and
publish times, in file order (the recorder's receive order); one output file per input file that
holds messages (a multi-file bag stays split where it was, so its gaps stay visible).

:func:`open_raw` gives the topics of any bag, complete or not, and its inspection (the replay
tool uses it).

What can never be reported: the messages a killed recorder still held in memory (at most one
flush period) never reached the file, and metadata.yaml of the last flush does not count them.
"""

from __future__ import annotations

import pathlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass

from mcap.records import Channel

from .errors import BagWriteError
from .mcap_walk import FileReport, McapWalk, RawMessage, RawTopic, raw_topic
from .metadata import METADATA_FILE, metadata_topics, read_metadata, storage_files
from .reader import FileGap
from .writer import Rosbag2McapWriter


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
    def gaps(self) -> list[FileGap]:
        """The time between consecutive files that hold readable messages."""
        held = [f for f in self.files if f.message_count]
        return [FileGap(pathlib.Path(a.path).name, pathlib.Path(b.path).name, a.last_ns, b.first_ns)
                for a, b in zip(held, held[1:])]

    @property
    def complete(self) -> bool:
        """Whether a rosbag2 reader opens the bag and reads all of it: nothing to repair."""
        return (self.metadata_present and self.metadata_error is None
                and all(f.whole for f in self.files)
                and all(t.missing in (0, None) and t.has_definition for t in self.topics.values()))

    def to_dict(self) -> dict:
        """Plain data for JSON (with the derived numbers)."""
        out = asdict(self)
        out.update(complete=self.complete, messages_readable=self.messages_readable,
                   messages_in_metadata=self.messages_in_metadata, last_readable_ns=self.last_readable_ns,
                   gaps=[dict(g._asdict(), gap_s=g.gap_s) for g in self.gaps])
        for f, fd in zip(self.files, out['files']):
            fd['bytes_unread'] = f.bytes_unread
        for name, td in out['topics'].items():
            td['missing'] = self.topics[name].missing
        return out


def _iter_bag(bag: pathlib.Path) -> Iterator[tuple[str, FileReport | RawTopic | RawMessage | None, BagReport]]:
    """Walk every storage file of ``bag`` in order: ``('file', FileReport, report)`` as a file is
    begun, ``('topic', RawTopic, report)`` when a topic is first seen, ``('message', RawMessage,
    report)`` per readable message (file order), and last ``('end', None, report)``."""
    if bag.is_dir():
        info, error = read_metadata(bag)
        if not (bag / METADATA_FILE).exists():
            error = None                          # missing is reported by metadata_present
    else:
        info, error = None, None
    files = storage_files(bag, info)
    listed = metadata_topics(info)
    report = BagReport(str(bag), info is not None, error, False, [], {})
    for name, meta in listed.items():
        report.topics[name] = TopicReport(name, meta.msgtype, metadata_count=meta.count)
    topics: dict[str, RawTopic] = {}

    def first_seen(walk: McapWalk, channel: Channel) -> RawTopic:
        topic = topics[channel.topic] = raw_topic(channel, walk.schemas.get(channel.schema_id),
                                                  listed.get(channel.topic))
        report.topics.setdefault(channel.topic, TopicReport(channel.topic, topic.msgtype))
        return topic

    for file in files:
        if not file.is_file():
            report.files.append(FileReport(str(file), 0, stop_reason='listed in metadata.yaml but missing'))
            continue
        walk = McapWalk(file)
        report.files.append(walk.report)
        yield 'file', walk.report, report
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

    Raises :class:`~.errors.NotABagError` if it is not a bag at all.
    """
    for kind, _, report in _iter_bag(pathlib.Path(bag)):
        if kind == 'end':
            return report
    raise AssertionError('unreachable: _iter_bag always ends with its report')


def open_raw(bag: str | pathlib.Path) -> tuple[dict[str, RawTopic], BagReport]:
    """The topics of ``bag`` (in order of appearance) and its inspection, in one pass over the storage."""
    topics: dict[str, RawTopic] = {}
    for kind, item, report in _iter_bag(pathlib.Path(bag)):
        if kind == 'topic':
            topics[item.name] = item
    return topics, report


def repair_bag(bag: str | pathlib.Path, out: str | pathlib.Path) -> BagReport:
    """Write the readable part of ``bag`` as a new complete bag at ``out`` (absent or empty directory).

    Topics keep their type, definition, serialization format, offered QoS and type hash; messages
    keep their bytes, log and publish times and file order; each input file that holds readable
    messages becomes one output file. Topics whose definition was lost (listed only in
    metadata.yaml) cannot be written and are reported. Returns the inspection of ``bag`` with
    ``repaired_to`` and ``messages_written`` set.
    """
    bag, out = pathlib.Path(bag), pathlib.Path(out)
    if out.exists() and out.resolve() == bag.resolve():
        raise BagWriteError(f'output {str(out)!r} is the input bag: write the repaired bag elsewhere')
    storage_files(bag)                                       # not a bag: fail before writing anything
    written = 0
    source = None                                            # the input file of the open output file
    current = None
    with Rosbag2McapWriter(out, library='formation_bag repair') as writer:
        for kind, item, report in _iter_bag(bag):
            if kind == 'file':
                current = item.path
            elif kind == 'topic':
                if item.msgdef_encoding:                     # no schema: reported as a lost definition
                    writer.add_topic(item.name, item.msgtype, item.msgdef, item.qos, item.type_hash,
                                     serialization_format=item.serialization_format,
                                     msgdef_encoding=item.msgdef_encoding)
            elif kind == 'message' and item.topic in writer.topics:
                if source is not None and source != current:
                    writer.split()
                source = current
                writer.write(item.topic, item.log_time_ns, item.data, publish_time_ns=item.publish_time_ns)
                written += 1
    report.repaired_to = str(out)
    report.messages_written = written
    return report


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
        lines.append(f'  {pathlib.Path(f.path).name}: {f.size_bytes} bytes, {state}; {f.chunks_read} chunks read, '
                     f'{f.message_count} messages from {_seconds(f.first_ns, t0)} to {_seconds(f.last_ns, t0)}')
        if f.stop_reason:
            lines.append(f'    reading stopped at byte {f.read_until_byte}: {f.stop_reason}; '
                         f'{f.bytes_unread} bytes unread')
        for lost in f.lost_chunks:
            span = ('' if lost.message_start_ns is None else
                    f', messages from {_seconds(lost.message_start_ns, t0)} to {_seconds(lost.message_end_ns, t0)}')
            lines.append(f'    chunk at byte {lost.offset} lost ({lost.reason}{span})')
        if f.orphan_messages:
            lines.append(f'    {f.orphan_messages} messages on channels whose definition was lost')
    for gap in report.gaps:
        lines.append(f'  gap between {gap.before} and {gap.after}: {gap.gap_s:.3f} s without a recorded message')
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
