"""Reading recorded bags: serialized messages, decoded messages, counts and the files' time spans.

A bag is a rosbag2 directory (metadata.yaml + one or more MCAP files) or a single ``.mcap`` file.
Its files are read one after the other in the bag's order (:func:`~.metadata.storage_files`: as
metadata.yaml lists them, as rosbag2 splits them or a continued recorder adds them). A whole
file (footer and summary) is read through its index in log-time order; a damaged one (its writer
was killed, or it was cut) record by record in file order, the recorder's receive order, as far
as it is readable (:class:`~.mcap_walk.McapWalk`). Nothing here needs the workspace that
recorded the bag: messages are decoded with a typestore built from the bag's own ``ros2msg``
definitions (rosbags' ``get_types_from_msg``).

:func:`file_gaps` reports the time between consecutive files (a recorder that was down between
them); :func:`bag_complete` tells a bag that was closed properly.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .errors import BagReadError
from .mcap_walk import McapWalk, RawMessage, is_whole_mcap
from .metadata import METADATA_FILE, storage_files


class BagMessage(NamedTuple):
    """One decoded message: ``(topic, msgtype, timestamp_ns, msg)``."""

    topic: str
    msgtype: str          # e.g. 'geometry_msgs/msg/PoseStamped'
    timestamp_ns: int     # receive (log) time [ns; recorder clock]
    msg: Any              # a rosbags dataclass of ``msgtype``


def file_messages(file: pathlib.Path, wanted: Collection[str] | None = None
                  ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """``(schema, channel, message)`` of one MCAP file (on ``wanted`` topics, or all): a whole
    file in log-time order through its index, a damaged one in file order as far as readable."""
    if not is_whole_mcap(file):
        walk = McapWalk(file)
        for channel, message in walk.messages():
            if wanted is None or channel.topic in wanted:
                yield walk.schemas.get(channel.schema_id), channel, message
        return
    try:
        with open(file, 'rb') as f:
            yield from make_reader(f).iter_messages(topics=None if wanted is None else sorted(wanted),
                                                    log_time_order=True)
    except (McapError, ValueError, EOFError) as exc:
        raise BagReadError(f'{str(file)!r} has a footer and summary but cannot be read through them: '
                           f'{type(exc).__name__}: {exc} (`formation repair` reads it record by record)') from None


def _existing_files(bag: pathlib.Path) -> list[pathlib.Path]:
    return [f for f in storage_files(bag) if f.is_file()]


def iter_raw_messages(bag: str | pathlib.Path, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
    """The readable serialized messages of ``bag`` (on ``topics``, or all), file after file.

    Within a whole file in log-time order, within a damaged one in file order. A file listed in
    metadata.yaml but missing on disk is skipped (:func:`~.inspection.inspect_bag` reports it).
    """
    wanted = None if topics is None else set(topics)
    for file in _existing_files(pathlib.Path(bag)):
        for _, channel, msg in file_messages(file, wanted):
            yield RawMessage(channel.topic, msg.log_time, msg.publish_time, msg.data)


def read_bag(bag: str | pathlib.Path, topics: Collection[str] | None = None,
             undecodable: Callable[[str, BagReadError], None] | None = None) -> Iterator[BagMessage]:
    """Yield the messages of ``bag`` (on ``topics``, or all), decoded with the bag's own definitions.

    Order as :func:`iter_raw_messages`. Raises :class:`~.errors.BagReadError` for a topic whose
    definition is not ``ros2msg`` or is missing and for a message its definition cannot decode
    (e.g. garbage a faulty publisher sent: the recorder writes the bytes it receives), unless
    ``undecodable`` is given: then each such message is skipped, its topic and that error handed to
    ``undecodable(topic, error)``.
    Raises :class:`~.errors.NotABagError` for a path that is not a bag.
    """
    wanted = None if topics is None else set(topics)
    typestore = get_typestore(Stores.EMPTY)
    registered: set[str] = set()
    for file in _existing_files(pathlib.Path(bag)):
        for schema, channel, msg in file_messages(file, wanted):
            if schema is None or schema.encoding != 'ros2msg':
                raise BagReadError(f'{str(file)!r}: topic {channel.topic} has no ros2msg schema to decode it with')
            if schema.name not in registered:
                typestore.register(get_types_from_msg(schema.data.decode('utf-8'), schema.name))
                registered.add(schema.name)
            try:
                decoded = typestore.deserialize_cdr(msg.data, schema.name)
            except SerdeError as exc:
                error = BagReadError(f'{str(file)!r}: a message on {channel.topic} at log time {msg.log_time} ns is '
                                     f'not a valid {schema.name} ({exc}): its bytes stay in the bag as recorded')
                if undecodable is None:
                    raise error from None
                undecodable(channel.topic, error)
                continue
            yield BagMessage(channel.topic, schema.name, msg.log_time, decoded)


# --- counts and spans per file ---------------------------------------------------------------------

@dataclass(frozen=True)
class FileSpan:
    """One storage file: messages readable and the log times of its first and last one [ns]."""

    path: pathlib.Path
    message_count: int
    start_ns: int | None            # None: no readable message
    end_ns: int | None
    topic_counts: dict[str, int]


def _file_span(file: pathlib.Path) -> FileSpan:
    if is_whole_mcap(file):
        with open(file, 'rb') as f:
            summary = make_reader(f).get_summary()
        stats = summary.statistics if summary is not None else None
        if stats is not None:
            counts: dict[str, int] = {}
            for channel_id, count in stats.channel_message_counts.items():
                topic = summary.channels[channel_id].topic
                counts[topic] = counts.get(topic, 0) + count
            some = stats.message_count > 0
            return FileSpan(file, stats.message_count, stats.message_start_time if some else None,
                            stats.message_end_time if some else None, counts)
    walk = McapWalk(file)
    counts = {}
    for channel, _ in walk.messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    rep = walk.report
    return FileSpan(file, rep.message_count, rep.first_ns, rep.last_ns, counts)


def file_spans(bag: str | pathlib.Path) -> list[FileSpan]:
    """Every storage file of ``bag`` on disk, in order, with what it holds (counted in the storage)."""
    return [_file_span(f) for f in _existing_files(pathlib.Path(bag))]


class FileGap(NamedTuple):
    """The time between two consecutive files that hold messages (a recorder down in between)."""

    before: str                     # file name of the earlier file
    after: str                      # file name of the later file
    end_ns: int                     # last message of ``before`` [ns; recorder clock]
    start_ns: int                   # first message of ``after`` [ns]

    @property
    def gap_s(self) -> float:
        """``start_ns - end_ns`` [s] (negative if the files overlap in time)."""
        return (self.start_ns - self.end_ns) * 1e-9


def file_gaps(bag: str | pathlib.Path, spans: list[FileSpan] | None = None) -> list[FileGap]:
    """The gaps between consecutive files of ``bag`` that hold messages, in order ([] for one file).

    ``spans`` may be given when already computed (:func:`file_spans`).
    """
    spans = [s for s in (file_spans(bag) if spans is None else spans) if s.message_count]
    return [FileGap(a.path.name, b.path.name, a.end_ns, b.start_ns) for a, b in zip(spans, spans[1:])]


def topic_counts(bag: str | pathlib.Path, spans: list[FileSpan] | None = None) -> dict[str, int]:
    """Messages per topic in the whole bag, counted in the storage (not taken from metadata.yaml).

    ``spans`` may be given when already computed (:func:`file_spans`).
    """
    counts: dict[str, int] = {}
    for span in file_spans(bag) if spans is None else spans:
        for topic, count in span.topic_counts.items():
            counts[topic] = counts.get(topic, 0) + count
    return counts


def bag_complete(bag: str | pathlib.Path) -> bool:
    """Whether the bag was closed properly: a metadata.yaml (for a directory), every file it lists
    on disk, and every MCAP file whole (footer and summary). An incomplete bag is still readable
    by :func:`read_bag` as far as it is whole."""
    bag = pathlib.Path(bag)
    files = storage_files(bag)
    if bag.is_dir() and not (bag / METADATA_FILE).is_file():
        return False
    return all(f.is_file() and is_whole_mcap(f) for f in files)
