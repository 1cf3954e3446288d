"""The recorder: every topic of the graph into a rosbag2 bag (metadata.yaml version 9 + MCAP).

What ``ros2 bag record -s mcap`` would write on a full Jazzy install (there is no rosbag2_py
here): the topics are discovered periodically, subscribed with ``raw=True`` and their CDR bytes
written as they are, with the middleware's receive timestamp as log time and the publisher's
source timestamp as publish time [ns], as rosbag2 Jazzy's recorder writes its recv and send
timestamps: the instant DDS received a sample, not when this node's executor got to it, so that a
busy recorder does not delay the bag's times. Under ``use_sim_time``, or when the middleware gives
no receive timestamp (0), the log time is the node clock's now, as in rosbag2. A topic
whose publishers are all transient local (the graph's wall-time streams, formation_ros.qos) is
subscribed transient local, so a writer that the recorder discovers late (a restarted robot)
still delivers what it published before the match, up to its history depth. With ``clock_mode``
``lockstep`` a message whose stamp (the first field of a stamped type, :func:`stamped`) its topic
holds already is a tick that a restarted writer sent again: dropped (``repeated``), so the bag holds
each tick's message once; the announcements of t_0 (stamp 0) before the start are all kept.
Each type's ``ros2msg`` schema is :func:`formation_bag.message_definition` (its ``.msg`` text
from the ament index followed by its dependencies in rosbag2's format), so the bag is
self-describing (rosbags, Foxglove). The ``offered_qos_profiles`` are the publishers' QoS at
subscription time.

The bag itself is written by :class:`formation_bag.Rosbag2McapWriter` (no ROS in it).

Its callbacks run in batches: the process sleeps :data:`DRAIN_PERIOD_S` and then runs every callback that came meanwhile, instead of waking
for each message (:func:`formation_ros.node_main.spin_until_shutdown`; ``callbacks_run`` counts
them). The log times are the middleware's, so batching does not change them. A SIGINT or SIGTERM
ends the sleep at once and the batch still runs before the bag closes, so every sample DDS
acknowledged before the stop is in the bag.

Crash safety: every ``flush_period_s`` the MCAP writer flushes its open chunk to the file, so a
SIGKILL loses at most one flush period (the file then lacks its summary and footer;
:mod:`formation_bag` still reads it, and ``./formation repair`` rebuilds it), and ``metadata.yaml``
is rewritten atomically, as often as that takes at most 5 % of the time (a bag of thousands of
topics: less often than every flush). On SIGINT/SIGTERM the
node's ``destroy_node`` closes the MCAP file (summary, footer), writes the final
``metadata.yaml`` and ``recorder_counts.json`` and logs one line per topic; if the process has
not done so :data:`STOP_CLOSE_DEADLINE_S` after the signal (Fast DDS can hang a process on its way
out), a watchdog thread closes the bag, so that a kill after it loses nothing received.

Loss, counted (``recorder_counts.json``, also rewritten every flush; the runner copies it into
``summary.json``): per topic ``published``, the messages its publisher wrote while the recorder
was subscribed, from the writers' own sequence numbers (the DDS publication sequence number of
every sample, 1, 2, 3, ... per publisher; a publisher that restarts begins a new run of them);
``recorded``, the messages this recorder wrote to the bag; ``gaps``, sequence numbers missing
between the first and the last one received; ``message_lost``, the samples the middleware
reported lost (``message_lost`` events); ``lost`` = the larger of the two; and ``in_bag``, the
messages of the topic in the whole bag (several files after a restart). A recorder restarted with
``append`` continues the counts of the last flush of the one before, so what was published while
none ran counts as lost. A sample published after
the last one the recorder received is not seen by either count; the runner stops every publisher
before the recorder. A topic with several publishers at once (their sequence numbers interleave)
has ``published`` and ``gaps`` null.

Restart: with ``append:=true`` a recorder started on the ``output_dir`` of a previous recorder
that was killed continues the same bag: the earlier file is rewritten with its readable part if
it was cut off, the new messages go to a new MCAP file (``<bag>_<n>.mcap``), metadata.yaml lists
every file, and the counts (metadata.yaml, ``in_bag`` of recorder_counts.json) are the whole bag's. The time
between the files is when no recorder ran (:func:`formation_bag.file_gaps`). The
transient-local writers deliver their history again to the restarted recorder: a sample whose
source timestamp is not later than the publish time (the source timestamp) of the topic's last
message in the bag is dropped as already recorded (counted in ``already_recorded``), and the
others, including what was published while no recorder ran, are recorded: a restart loses nothing
that the writers still hold (1000 samples). A topic with publishers on several hosts needs their
clocks synchronised (chrony) for this. Without
``append`` a non-empty ``output_dir`` is refused (exit code 2).

Silent subscriptions: a Fast DDS reader that matches a reliable, transient-local writer late
(a restarted recorder) does not always get that writer's samples (eProsima/Fast-DDS#3822, open).
In the chaos run of tests/integration/test_respawn.py, 4 of 26 runs had a restarted recorder
that recorded nothing of some topics for the rest of its life (8-25 s) while their publishers ran,
and its counts could not show it (no sequence number came). So a transient-local subscription
that has a matched publisher and receives nothing (none since it was made, or, for a stream, none
for :data:`RESUBSCRIBE_AFTER_S` or :data:`SILENT_INTERVALS` of its own interval, whichever is
longer) is destroyed and made again, after a wait that doubles with each attempt
(:class:`SilenceWatch`). The new reader gets the writers' history; what the bag holds already is
dropped by its source timestamp, as after a restart. ``resubscribed`` in recorder_counts.json
counts it per topic. A topic with publishers on several hosts then also needs their clocks
synchronised.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

import rclpy.logging
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from formation_bag import BagError, BagTopic, Rosbag2McapWriter, message_class, message_definition, write_atomically
from formation_ros.config import ConfigError
from formation_ros.node_main import ParameterReader, spin_nodes
from formation_ros.qos import RECORDER_QOS, STREAM_DEPTH

from .config import RecorderConfig

#: A stopped recorder that has not closed its bag after this long closes it from a watchdog thread
#: [s] (:meth:`RecorderNode.close_when_stalled`): less than the runner's SIGINT grace (5 s).
STOP_CLOSE_DEADLINE_S = 3.0

COUNTS_FILE = 'recorder_counts.json'


# --- QoS as rosbag2 stores it --------------------------------------------------------------------

def _time_dict(duration) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 10**9)
    return {'sec': sec, 'nsec': nsec}


def qos_dict(qos: QoSProfile) -> dict:
    """One entry of ``offered_qos_profiles`` in the rosbag2 version-9 form (lower-case names)."""
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _time_dict(qos.deadline),
        'lifespan': _time_dict(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _time_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def subscription_qos(offered: list[QoSProfile], history: bool = True) -> QoSProfile:
    """RECORDER_QOS, made compatible with every publisher as rosbag2 does: best effort if any
    publisher is, transient local only if all publishers are (and ``history`` is asked for: the
    writers' kept samples are delivered when the subscription matches them)."""
    reliability = RECORDER_QOS.reliability
    durability = RECORDER_QOS.durability
    if any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if history and offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=RECORDER_QOS.history, depth=RECORDER_QOS.depth,
                      reliability=reliability, durability=durability)


# --- loss accounting ------------------------------------------------------------------------------

@dataclass
class TopicCounts:
    """What one topic's publishers wrote and this recorder received (see the module docstring)."""

    several_publishers: bool = False
    recorded: int = 0               # samples received and written by this recorder
    published_before: int = 0       # samples of the earlier runs of sequence numbers (restarted publishers)
    first: int | None = None        # first and last sequence number of the current run
    last: int | None = None
    message_lost: int = 0           # total_count_change of the message_lost events
    no_sequence: int = 0            # samples without a publication sequence number (an RMW without them)
    already_recorded: int = 0       # history samples a restarted recorder dropped (in the bag already)
    repeated: int = 0               # lock-step: samples of a tick the topic holds already, dropped (a restarted writer's)
    resubscribed: int = 0           # times the subscription was made again, silent (RecorderNode._resubscribe_silent)

    def received(self, seq: int | None, repeated: bool = False) -> None:
        """A sample with publication sequence number ``seq`` came: written, or dropped as ``repeated``."""
        if repeated:
            self.repeated += 1
        else:
            self.recorded += 1
        if seq is None or seq <= 0:
            self.no_sequence += 1
        elif self.last is None or seq <= self.last:       # the first sample, or a new publisher
            if self.last is not None:
                self.published_before += self.last - self.first + 1
            self.first = self.last = seq
        else:
            self.last = seq

    @property
    def published(self) -> int | None:
        if self.several_publishers or self.no_sequence:
            return None
        return self.published_before + (0 if self.last is None else self.last - self.first + 1)

    def as_dict(self, in_bag: int) -> dict:
        published = self.published
        gaps = None if published is None else published - self.recorded - self.repeated
        return {'published': published, 'recorded': self.recorded, 'gaps': gaps, 'message_lost': self.message_lost,
                'lost': max(gaps or 0, self.message_lost), 'in_bag': in_bag, 'already_recorded': self.already_recorded,
                'repeated': self.repeated, 'resubscribed': self.resubscribed,
                'sequence': {'first': self.first, 'last': self.last, 'published_before': self.published_before,
                             'without': self.no_sequence, 'several_publishers': self.several_publishers}}

    @classmethod
    def continued(cls, previous: dict | None, several_publishers: bool, in_bag: int | None = None) -> TopicCounts:
        """The counts of a topic that an earlier recorder of the same bag counted (``append``; its
        last flushed :meth:`as_dict`): a publisher that kept running continues its sequence, so
        what it published while no recorder ran shows as a gap, i.e. lost. ``in_bag``: the topic's
        messages in the bag as continued; the ones it holds beyond the last flushed count (a chunk
        the killed writer wrote after it) are taken as the next sequence numbers."""
        counts = cls(several_publishers=several_publishers)
        seq = (previous or {}).get('sequence')
        if seq is None:
            return counts
        counts.recorded = int(previous.get('recorded', 0))
        counts.message_lost = int(previous.get('message_lost', 0))
        counts.repeated = int(previous.get('repeated', 0))
        counts.first, counts.last = seq.get('first'), seq.get('last')
        extra = max(0, int(in_bag or 0) - counts.recorded)
        if counts.last is not None and extra:
            counts.recorded += extra
            counts.last += extra
        counts.published_before = int(seq.get('published_before', 0))
        counts.no_sequence = int(seq.get('without', 0))
        counts.several_publishers = several_publishers or bool(seq.get('several_publishers'))
        return counts


# --- lock-step: each tick once --------------------------------------------------------------------

#: Where a stamped message's stamp lies in its CDR bytes: after the 4-byte encapsulation header, the
#: seconds and nanoseconds of its first field (std_msgs/Header's stamp, or rosgraph_msgs/Clock's clock).
STAMP_BYTES = slice(4, 12)
#: t_0: the nodes announce their state of t_0 until the run starts (WAITING, then READY), all kept.
START_STAMP = bytes(8)


class RecentStamps:
    """The stamps a lock-step topic recorded last, at most ``depth``: a tick sent again is a recent
    one of a restarted writer (its last tick, a round a robot host steps again), never older than a
    writer's history of :data:`~formation_ros.qos.STREAM_DEPTH` samples, so a long run does not keep
    every stamp it recorded."""

    def __init__(self, depth: int = STREAM_DEPTH) -> None:
        self._order: deque[bytes] = deque()
        self._seen: set[bytes] = set()
        self._depth = depth

    def repeated(self, stamp: bytes) -> bool:
        """``stamp`` is among the recent ones; if not, it is one now."""
        if stamp in self._seen:
            return True
        self._seen.add(stamp)
        self._order.append(stamp)
        if len(self._order) > self._depth:
            self._seen.discard(self._order.popleft())
        return False


def stamped(msg_class) -> bool:
    """The message type starts with a stamp (a std_msgs/Header or a builtin_interfaces/Time): in a
    lock-step run each of its stamps is one tick's message."""
    fields = list(msg_class.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ('std_msgs/Header', 'builtin_interfaces/Time')


# --- silent subscriptions -------------------------------------------------------------------------

#: A transient-local subscription matched to a publisher that has received nothing for this long
#: [s] is made again (:meth:`RecorderNode._resubscribe_silent`); each further attempt waits twice
#: as long. More than Fast DDS's heartbeat period (3 s), after which a reliable writer announces
#: again what it holds, so that a slow match is not taken for a failed one.
RESUBSCRIBE_AFTER_S = 4.0
#: A stream is silent after this many of its own last intervals, if that is longer.
SILENT_INTERVALS = 10
#: Attempts in a row (4 + 8 + 16 + 32 + 64 s): a topic that is matched but never published on
#: (a publisher created and never used) stops being tried.
RESUBSCRIBE_ATTEMPTS = 5


@dataclass
class SilenceWatch:
    """How long a subscription has been matched and silent, and when to make it again.

    Silent is: matched to a publisher and no message since the subscription was made, or, once
    two messages came (a stream; a one-shot message such as ``/formation/start`` is not one), no
    message for :data:`RESUBSCRIBE_AFTER_S` or :data:`SILENT_INTERVALS` of the last interval,
    whichever is longer.
    A subscription with no matched publisher is idle, not silent (its publisher is down).
    """

    since: float                     # start of the silence [s; monotonic]
    attempts: int = 0                # subscriptions made again in this silence
    messages: int = 0
    last: float | None = None        # the last message [s; monotonic]
    interval: float = 0.0            # between the last two messages [s]

    def heard(self, now: float) -> bool:
        """A message came at ``now``; True if it ends a silence that was tried."""
        tried = self.attempts > 0
        if self.last is not None:
            self.interval = now - self.last
        self.since = self.last = now
        self.messages += 1
        if self.messages >= 2:
            self.attempts = 0
        return tried

    def due(self, now: float, matched: bool) -> bool:
        """Whether to subscribe again at ``now``; ``matched``: the subscription has a publisher."""
        if not matched:
            self.since = now
            return False
        if self.messages == 1 or self.attempts >= RESUBSCRIBE_ATTEMPTS:
            return False
        wait = max(RESUBSCRIBE_AFTER_S * 2 ** self.attempts, SILENT_INTERVALS * self.interval)
        return now - self.since >= wait

    def renewed(self, now: float) -> None:
        """The subscription was made again at ``now``."""
        self.since = now
        self.attempts += 1


@dataclass
class _Recording:
    """One recorded topic: its bag entry, counts, subscription and silence watch."""

    entry: BagTopic
    counts: TopicCounts
    msg_class: type
    qos: QoSProfile
    recorded_until: int | None       # append: the publish time of the topic's last message in the bag [ns]
    silence: SilenceWatch | None     # None: not watched (a volatile subscription gets no history)
    stamps: RecentStamps | None = None   # lock-step, a stamped type: the stamps recorded last (their CDR bytes)
    subscription: Subscription | None = None


# --- the node ------------------------------------------------------------------------------------

class RecorderNode(Node):
    """Records the matching topics of the graph into ``output_dir`` (see the module docstring).

    ``kwargs`` go to :class:`rclpy.node.Node` (``parameter_overrides``, ``context``, ...).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        p = ParameterReader(self)
        self.config = cfg = RecorderConfig(
            output_dir=p.get('output_dir', Parameter.Type.STRING,
                             'rosbag2 directory to create; must not exist or be empty unless append is true'),
            topic_regex=p.get('topic_regex', '.*',
                              'topics recorded (Python re.fullmatch on the absolute name); /rosout and '
                              '/parameter_events only if the regex names them'),
            discovery_period_s=p.get('discovery_period_s', 0.5, 'period of topic discovery [s]', low=0.0),
            flush_period_s=p.get('flush_period_s', 0.5,
                                 'period of flushing the bag to disk, (0, 1] [s]: a SIGKILL loses at most this',
                                 low=0.0, high=1.0),
            append=p.get('append', False,
                         'continue the bag a previous (killed) recorder left in output_dir: a new MCAP file, '
                         'the earlier ones repaired and listed, counts cumulative'),
            clock_mode=p.get('clock_mode', RecorderConfig.clock_mode,
                             "'lockstep': a message whose header stamp its topic holds already (a tick a restarted "
                             "writer sends again) is dropped, so the bag holds each tick's once"),
        )
        try:
            self.bag = Rosbag2McapWriter(cfg.output_dir, library='formation_coordinator recorder', append=cfg.append)
        except BagError as exc:
            raise ConfigError(f'output_dir: {exc}') from None
        self._recordings: dict[str, _Recording] = {}   # per topic this process subscribes to (the bag may hold more)
        self.counts: dict[str, TopicCounts] = {}  # per subscribed topic
        self._previous_counts = self._read_previous_counts() if cfg.append else {}
        self._ignored: set[str] = set()          # topics warned about once and skipped
        self._bag_lock = threading.Lock()             # the bag is written here and, once, by the stop watchdog
        self._bag_closed = False
        self.callbacks_run = 0                   # of messages, loss events and timers (a batched spin's progress)
        # rosbag2: the node clock is the log time under simulated time, the middleware's otherwise.
        self._node_clock_log_time = bool(self.get_parameter('use_sim_time').value)
        for report in self.bag.continued:
            self.get_logger().info(
                f'continuing the bag: {report.path} holds {report.message_count} messages'
                + ('' if report.whole else f' (damaged: {report.stop_reason}; rewritten with its readable part)'))
        self._discover()
        self.create_timer(cfg.discovery_period_s, self._discover)
        self.create_timer(cfg.flush_period_s, self._flush)
        self.get_logger().info(
            f'recording topics matching {cfg.topic_regex!r} into {self.bag.path / self.bag.files[-1].path} '
            f'(mcap, discovery every {cfg.discovery_period_s} s, flush every {cfg.flush_period_s} s'
            + (f', file {len(self.bag.files)} of the bag, {self.bag.message_count} messages before it)'
               if self.bag.continued else ')'))

    def _discover(self) -> None:
        self.callbacks_run += 1
        if self._bag_closed:
            return                                     # the stop watchdog closed the bag
        self._resubscribe_silent(time.monotonic())
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recordings or topic in self._ignored or not self.config.wants(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue                          # QoS is taken from the publishers: wait for one
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warn(f'{topic} has several types {types}: recording {msgtype}')
            offered = [info.qos_profile for info in publishers if info.topic_type == msgtype]
            type_hash = next((h for info in publishers if (h := str(info.topic_type_hash)) != 'INVALID'), '')
            try:
                msg_class = message_class(msgtype)
                entry = self.bag.add_topic(topic, msgtype, message_definition(msgtype),
                                           [qos_dict(q) for q in offered], type_hash)
            except (LookupError, BagError) as exc:
                self._ignored.add(topic)
                self.get_logger().warn(f'not recording {topic}: {exc}')
                continue
            counts = self.counts[topic] = TopicCounts.continued(self._previous_counts.get(topic), len(offered) > 1,
                                                                entry.count)
            qos = subscription_qos(offered)
            # Only a transient-local subscription is made again when silent: its new reader gets what
            # the writers hold, while a volatile one would lose what came between the two.
            watch = SilenceWatch(time.monotonic()) if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else None
            recording = _Recording(entry, counts, msg_class, qos, entry.last_publish_ns if self.config.append else None,
                                   watch, RecentStamps() if self.config.clock_mode == 'lockstep' and stamped(msg_class) else None)
            self._recordings[topic] = recording
            self._subscribe(recording)
            self.get_logger().info(f'recording {topic} ({msgtype}, {len(offered)} publisher(s))')

    def _subscribe(self, rec: _Recording) -> None:
        """Subscribe to ``rec``'s topic (again, after :meth:`_resubscribe_silent`)."""
        def on_lost(event) -> None:
            self.callbacks_run += 1
            rec.counts.message_lost += event.total_count_change

        def on_message(*args) -> None:
            self.callbacks_run += 1
            if rec.silence is not None:
                now, silent_since, attempts = time.monotonic(), rec.silence.since, rec.silence.attempts
                if rec.silence.heard(now):
                    self.get_logger().info(f'{rec.entry.name}: a message again, {now - silent_since:.1f} s after '
                                           f'subscribing again ({attempts} time(s))')
            # (data, info) from the SingleThreadedExecutor, one (data, info) tuple from the
            # EventsExecutor of rclpy 7.1.6 (it passes the taken tuple as one argument).
            data, info = args[0] if len(args) == 1 else args
            sent = info.get('source_timestamp') or None
            if rec.recorded_until is not None and sent is not None and sent <= rec.recorded_until:
                rec.counts.already_recorded += 1          # history the killed recorder wrote
                return
            self._on_message(rec, data, info, sent)
        rec.subscription = self.create_subscription(
            rec.msg_class, rec.entry.name, on_message, rec.qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost))
        # rclpy picks "with message info" from the callback's signature; *args reads as message only.
        rec.subscription._callback_type = Subscription.CallbackType.WithMessageInfo

    def _resubscribe_silent(self, now: float) -> None:
        """Subscribe again to each topic whose subscription has matched a publisher and received
        nothing for a while (:class:`SilenceWatch`): a Fast DDS reader that matched a writer
        late does not always get its samples (a restarted recorder, eProsima/Fast-DDS#3822);
        a new reader is matched anew and, transient local, gets the writer's history."""
        for rec in self._recordings.values():
            if rec.silence is None or now - rec.silence.since < RESUBSCRIBE_AFTER_S:
                continue                               # (the cheap test first: N robots' topics, every period)
            if not rec.silence.due(now, rec.subscription.get_publisher_count() > 0):
                continue
            silent_s = now - rec.silence.since
            self.destroy_subscription(rec.subscription)
            rec.silence.renewed(now)
            rec.counts.resubscribed += 1
            # A history the bag holds already is dropped by its source timestamp, as after a restart.
            if rec.entry.last_publish_ns is not None:
                rec.recorded_until = rec.entry.last_publish_ns
            self._subscribe(rec)
            # Debug level: a publisher that never publishes is matched and silent by design.
            self.get_logger().debug(f'{rec.entry.name}: no message {silent_s:.1f} s after matching its publisher(s): '
                                    f'subscribing again (attempt {rec.silence.attempts} of {RESUBSCRIBE_ATTEMPTS})')

    def _on_message(self, rec: _Recording, data: bytes, info: dict, sent: int | None) -> None:
        seq = info.get('publication_sequence_number')
        if rec.stamps is not None and (stamp := bytes(data[STAMP_BYTES])) != START_STAMP \
                and rec.stamps.repeated(stamp):
            rec.counts.received(seq, repeated=True)
            return
        received = 0 if self._node_clock_log_time else info.get('received_timestamp', 0)
        if received <= 0:
            received = self.get_clock().now().nanoseconds
        with self._bag_lock:
            if self._bag_closed:
                return                                 # after the stop watchdog closed the bag
            self.bag.write(rec.entry, received, data, publish_time_ns=sent or received)
            rec.counts.received(seq)

    def loss_counts(self) -> dict[str, dict]:
        """``{topic: {published, recorded, gaps, message_lost, lost, in_bag}}`` of every subscribed topic."""
        topics = self.bag.topics
        return {name: c.as_dict(topics[name].count if name in topics else 0) for name, c in sorted(self.counts.items())}

    def _read_previous_counts(self) -> dict:
        try:
            previous = json.loads((self.bag.path / COUNTS_FILE).read_text())
        except (OSError, ValueError):
            return {}
        return previous if isinstance(previous, dict) else {}

    def _write_counts(self) -> None:
        write_atomically(self.bag.path / COUNTS_FILE, json.dumps(self.loss_counts(), indent=2) + '\n')

    def _flush(self) -> None:
        self.callbacks_run += 1
        with self._bag_lock:
            if not self._bag_closed:
                self.bag.flush()
                self._write_counts()

    def close_bag(self) -> None:
        """Close the bag (MCAP footer, final metadata.yaml, counts file) once, from any thread."""
        with self._bag_lock:
            if self._bag_closed:
                return
            self._bag_closed = True
            # After SIGINT the context is already shut down and the node logger's /rosout
            # publisher is gone (each line would add a 'Failed to publish' error): log locally.
            log = (self.get_logger() if self.context.ok()
                   else rclpy.logging.get_logger(f'{self.get_logger().name}.bag'))
            try:
                self.bag.close()
                self._write_counts()
                for topic, c in self.loss_counts().items():
                    log.info(f'recorded {c["recorded"]} messages on {topic} (published {c["published"]}, '
                             f'lost {c["lost"]}, {c["in_bag"]} in the bag)')
                log.info(f'bag {self.bag.path} closed: {self.bag.message_count} messages, '
                         f'{len(self.bag.topics)} topics, {len(self.bag.files)} file(s)')
            except Exception as exc:  # noqa: BLE001 - report, and still destroy the node
                log.error(f'closing the bag {self.bag.path} failed: {exc}')

    def close_when_stalled(self, stop: threading.Event, deadline_s: float = STOP_CLOSE_DEADLINE_S) -> None:
        """Once ``stop`` is set (SIGINT, SIGTERM: formation_ros.node_main.spin_nodes), close the bag
        from a watchdog thread if this node has not closed it within ``deadline_s``.

        The node's own stop runs the last batch of callbacks and then closes the bag in
        :meth:`destroy_node`. Fast DDS can hang a process on its way out (ENVIRONMENT.md; one CI run
        of the replay test: the recorder never logged its close, was killed, and the last flush
        period of the bag was gone). The watchdog writes what was received by then, so that a
        recorder killed afterwards has lost nothing it had.
        """
        def watch() -> None:
            stop.wait()
            time.sleep(deadline_s)
            if not self._bag_closed:
                rclpy.logging.get_logger(f'{self.get_logger().name}.bag').warn(
                    f'still running {deadline_s:g} s after the stop: closing the bag from the watchdog')
                self.close_bag()
        threading.Thread(target=watch, name='recorder-close-watchdog', daemon=True).start()

    def destroy_node(self) -> None:
        """Close the bag (:meth:`close_bag`), then destroy the node."""
        self.close_bag()
        super().destroy_node()


#: Wall time between two batches of the recorder's callbacks [s] (with the EventsExecutor; the
#: single_threaded executor wakes per message).
DRAIN_PERIOD_S = 0.02


def main(args=None) -> None:
    stop = threading.Event()

    def build() -> list[RecorderNode]:
        node = RecorderNode()
        node.close_when_stalled(stop)
        return [node]
    sys.exit(spin_nodes(build, 'recorder', args, DRAIN_PERIOD_S, stop=stop))
