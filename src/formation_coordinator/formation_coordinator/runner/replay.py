"""Replaying a recorded bag into a live graph: what ``ros2 bag play`` does, without rosbag2_py.

:class:`BagReplayer` creates one publisher per replayed topic, with the message type of the
installed message packages and the QoS the bag recorded (``offered_qos_profiles``), waits until
the subscribers it is told about have matched (with a deadline), then republishes each recorded
message's CDR bytes as they are (``Publisher.publish(bytes)``: byte for byte, no deserialisation),
in recorded order, at the recorded instants scaled by ``1 / rate`` on a ``time.monotonic``
schedule, or as fast as possible (``rate`` 0 or None). With ``publish_clock`` it also publishes
``/clock`` (rosgraph_msgs/Clock, best effort, depth 1 as rosbag2's player) with the bag time at
``clock_rate_hz``, so nodes started with ``use_sim_time:=true`` follow the bag's clock.

The bag is read with :mod:`formation_bag` (no ROS there): it may have several files (a split
bag, or one continued by a restarted recorder), replayed one after the other with the recorded
gap between them, and it may be damaged (a recorder killed with SIGKILL): its readable part is
replayed. The message times are the recorder's receive times.

Topics are chosen by name or pattern: a pattern selects a topic if it equals the name, or matches
it as a shell pattern (``fnmatch``: ``/robot_*/pose``), or as a Python regular expression
(``re.fullmatch``: ``/robot_[0-9]+/pose``).

Waiting (``wait_for``): None waits up to the deadline for every replayed topic to have a matched
subscriber and then starts anyway (with a warning naming the topics without one); an int ``n``
requires ``n`` matched subscribers on every replayed topic; a list names topics (each needs a
matched subscriber) and nodes (``monitor``, ``/ns/node``: the node is in the graph, subscribes to
at least one replayed topic, and every subscriber of those topics has matched). Explicit
conditions are strict: missing the deadline raises :class:`ReplayError`. A condition must hold
for ``settle_s`` without interruption, because DDS discovers the two ends of a connection (and a
node's several subscriptions) one by one.
"""

from __future__ import annotations

import fnmatch
import math
import os
import pathlib
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from formation_bag import iter_raw_messages, message_class, normalize_qos, open_raw
from formation_ros.names import CLOCK as CLOCK_TOPIC

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
DEFAULT_DEPTH = 10                   # KEEP_LAST depth when the bag does not give one (rclcpp's default)
_INFINITE_SEC = 2**31 - 1            # rmw's "infinite" duration as rosbag2 stores it (sec field)


class ReplayError(RuntimeError):
    """Replay cannot start or proceed; the message says why (a topic, a pattern, a deadline)."""


# --- QoS and types ----------------------------------------------------------------------------------

def _policy(enum, value, default):
    """An rclpy policy from a version-9 name (or rmw integer); default for unknown/unset values."""
    if isinstance(value, str):
        member = enum.__members__.get(value.upper())
    elif isinstance(value, int) and not isinstance(value, bool):
        member = next((m for m in enum if m.value == value), None)
    else:
        member = None
    if member is None or member.name in ('UNKNOWN', 'SYSTEM_DEFAULT', 'BEST_AVAILABLE'):
        return default
    return member


def _duration(value) -> Duration | None:
    """A ``{sec, nsec}`` of the metadata as a Duration; None for 0 or infinite (rmw's default)."""
    if not isinstance(value, dict):
        return None
    sec, nsec = int(value.get('sec', 0)), int(value.get('nsec', 0))
    if (sec == 0 and nsec == 0) or sec >= _INFINITE_SEC:
        return None
    return Duration(seconds=sec, nanoseconds=nsec)


def qos_from_offered(offered: Sequence[dict] | str) -> QoSProfile:
    """The replay publisher's QoS for a topic recorded with these ``offered_qos_profiles``.

    One profile (or several equal ones) is used as it is; with several different ones, the
    publisher is reliable only if all were, and transient local only if all were (so that every
    subscriber that was compatible with the recorded publishers is compatible with the replay).
    Unknown policies take rclpy's defaults; a missing KEEP_LAST depth is 10. ``offered`` may also
    be metadata version 8's YAML text.
    """
    profiles = normalize_qos(offered if isinstance(offered, str) else list(offered))
    first = profiles[0] if profiles else {}
    history = _policy(HistoryPolicy, first.get('history'), HistoryPolicy.KEEP_LAST)
    depth = max((int(p.get('depth', 0) or 0) for p in profiles), default=0) or DEFAULT_DEPTH
    reliabilities = {_policy(ReliabilityPolicy, p.get('reliability'), ReliabilityPolicy.RELIABLE) for p in profiles}
    durabilities = {_policy(DurabilityPolicy, p.get('durability'), DurabilityPolicy.VOLATILE) for p in profiles}
    reliability = (ReliabilityPolicy.BEST_EFFORT if ReliabilityPolicy.BEST_EFFORT in reliabilities
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if durabilities == {DurabilityPolicy.TRANSIENT_LOCAL}
                  else DurabilityPolicy.VOLATILE)
    kwargs = {}
    for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        value = _duration(first.get(key))
        if value is not None:
            kwargs[key] = value
    liveliness = _policy(LivelinessPolicy, first.get('liveliness'), LivelinessPolicy.AUTOMATIC)
    return QoSProfile(history=history, depth=depth, reliability=reliability, durability=durability,
                      liveliness=liveliness,
                      avoid_ros_namespace_conventions=bool(first.get('avoid_ros_namespace_conventions', False)),
                      **kwargs)


def select_topics(available: Sequence[str], patterns: Sequence[str] | None) -> list[str]:
    """The topics of ``available`` (in its order) that any pattern selects; all if ``patterns`` is None.

    Raises ``ValueError`` naming a pattern that selects nothing.
    """
    if patterns is None:
        return list(available)
    chosen: set[str] = set()
    for pattern in patterns:
        try:
            regex = re.compile(pattern)
        except re.error:
            regex = None
        hits = {t for t in available if t == pattern or fnmatch.fnmatchcase(t, pattern)
                or (regex is not None and regex.fullmatch(t))}
        if not hits:
            raise ValueError(f'topic pattern {pattern!r} matches none of the bag\'s topics {sorted(available)}')
        chosen |= hits
    return [t for t in available if t in chosen]


# --- the replayer -----------------------------------------------------------------------------------

@dataclass
class ReplayResult:
    """What a replay did; times in seconds."""

    bag: str
    rate: float | None                           # None: as fast as possible
    topics: list[str]
    published: dict[str, int] = field(default_factory=dict)
    clock_published: int = 0
    waited_s: float = 0.0                        # waiting for subscribers
    wall_s: float = 0.0                          # first to last message, wall clock
    bag_span_s: float = 0.0                      # first to last replayed message, bag time
    lateness_mean_s: float = 0.0                 # publish instant minus scheduled instant
    lateness_max_s: float = 0.0
    unacked_topics: list[str] = field(default_factory=list)   # reliable topics not acknowledged at the end
    interrupted: bool = False

    @property
    def message_count(self) -> int:
        return sum(self.published.values())


def _log_stderr(text: str) -> None:
    print(f'[formation replay] {text}', file=sys.stderr, flush=True)


class BagReplayer:
    """Publishers for a bag's topics on one DDS domain, and their replay (see the module docstring).

    Args:
        bag: rosbag2 directory or .mcap file (complete or damaged).
        topics: names or patterns of the topics to replay (None: every topic).
        rate: time scale factor (2.0 is twice as fast); 0 or None: as fast as possible.
        publish_clock: also publish ``/clock`` with the bag time.
        clock_rate_hz: how often ``/clock`` is published while replaying at a rate [Hz] (as fast as
            possible, it is published before every message, with that message's time).
        domain_id: ROS_DOMAIN_ID (None: the environment's). The discovery range and the rest of
            the DDS set-up come from the caller's environment.
        node_name: the replaying node's name.
        log: where progress lines go.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, bag: str | os.PathLike, *, topics: Sequence[str] | None = None, rate: float | None = 1.0,
                 publish_clock: bool = False, clock_rate_hz: float = 40.0, domain_id: int | None = None,
                 node_name: str = 'replay', log: Callable[[str], None] = _log_stderr) -> None:
        if rate is not None and not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f'rate must be a finite factor >= 0 (0: as fast as possible), got {rate}')
        if publish_clock and not (math.isfinite(clock_rate_hz) and clock_rate_hz > 0.0):
            raise ValueError(f'clock_rate_hz must be > 0, got {clock_rate_hz}')
        self.bag = pathlib.Path(bag)
        self.rate = rate if rate else None
        self.clock_period = 1.0 / clock_rate_hz if publish_clock else None
        self._log = log
        raw_topics, self.report = open_raw(self.bag)
        selected = select_topics(list(raw_topics), topics)
        if publish_clock and CLOCK_TOPIC in selected:
            raise ReplayError(f'the bag records {CLOCK_TOPIC} itself: replay it as a topic, or leave out '
                              f'{CLOCK_TOPIC} (--topics) to publish the bag time instead')
        classes = {}
        for name in selected:
            try:
                classes[name] = message_class(raw_topics[name].msgtype)
            except LookupError as exc:
                if topics is not None:
                    raise ReplayError(f'cannot replay {name}: {exc}') from None
                log(f'skipping {name}: {exc}')
        if not classes:
            raise ReplayError(f'nothing to replay from {self.bag}: no topic selected or none has an installed type')
        self.topics = {name: raw_topics[name] for name in selected if name in classes}
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        try:
            self.node = Node(node_name, context=self._context)
            self.qos = {name: qos_from_offered(t.qos) for name, t in self.topics.items()}
            self._pubs = {name: self.node.create_publisher(classes[name], name, self.qos[name])
                          for name in self.topics}
            self._clock_pub = None
            if publish_clock:
                self._clock_class = Clock
                self._clock_pub = self.node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        except BaseException:
            self.close()
            raise
        counts = {t.name: t.readable for t in self.report.topics.values()}
        log(f'{self.bag}: replaying {sum(counts.get(n, 0) for n in self.topics)} messages on {len(self.topics)} '
            f'topics ' + ('as fast as possible' if self.rate is None else f'at rate {self.rate:g}')
            + ('' if not publish_clock else ', /clock with every message' if self.rate is None
               else f', /clock at {clock_rate_hz:g} Hz')
            + ('' if self.report.complete else ' (damaged bag: its readable part)'))

    # --- waiting ------------------------------------------------------------------------------------

    def matched(self) -> dict[str, int]:
        """Matched subscriptions per replayed topic."""
        return {name: pub.get_subscription_count() for name, pub in self._pubs.items()}

    def _node_ready(self, spec: str) -> tuple[bool, str]:
        full = spec if spec.startswith('/') else f'/{spec}'
        namespace, _, name = full.rpartition('/')
        namespace = namespace or '/'
        present = any(n == name and ns == namespace for n, ns in self.node.get_node_names_and_namespaces())
        if not present:
            return False, f'node {full} is not in the graph'
        mine = []
        for topic, pub in self._pubs.items():
            subs = self.node.get_subscriptions_info_by_topic(topic)
            if any(s.node_name == name and s.node_namespace == namespace for s in subs):
                mine.append(topic)
                if pub.get_subscription_count() < len(subs):
                    return False, f'{topic}: {pub.get_subscription_count()} of {len(subs)} subscribers matched'
        if not mine:
            return False, f'node {full} subscribes to none of the replayed topics yet'
        return True, ''

    def _condition(self, wait_for) -> Callable[[], tuple[bool, str]]:
        if wait_for is None or isinstance(wait_for, int):
            need = 1 if wait_for is None else int(wait_for)

            def enough():
                short = [t for t, n in self.matched().items() if n < need]
                return not short, f'topics with fewer than {need} matched subscribers: {short}'
            return enough
        specs = [wait_for] if isinstance(wait_for, str) else list(wait_for)

        def all_ready():
            for spec in specs:
                if spec in self._pubs:
                    if self._pubs[spec].get_subscription_count() < 1:
                        return False, f'{spec} has no matched subscriber'
                else:
                    ok, why = self._node_ready(spec)
                    if not ok:
                        return False, why
            return True, ''
        return all_ready

    def wait_for_subscribers(self, wait_for: int | str | Sequence[str] | None = None, timeout_s: float = 10.0,
                             settle_s: float = 0.5) -> float:
        """Wait until ``wait_for`` holds for ``settle_s`` (see the module docstring); returns the wait [s].

        Raises :class:`ReplayError` when an explicit condition misses the ``timeout_s`` deadline;
        the default (None) then only warns.
        """
        if isinstance(wait_for, int) and wait_for <= 0:
            return 0.0
        condition = self._condition(wait_for)
        start = time.monotonic()
        deadline = start + timeout_s
        held_since = None
        while True:
            now = time.monotonic()
            ok, why = condition()
            if ok:
                held_since = now if held_since is None else held_since
                if now - held_since >= settle_s:
                    return now - start
            else:
                held_since = None
            if now > deadline:
                if wait_for is None:
                    self._log(f'warning: starting without every subscriber after {timeout_s:g} s: {why}')
                    return now - start
                raise ReplayError(f'subscribers did not match within {timeout_s:g} s: {why}')
            time.sleep(0.02)                     # polling the graph cache (rmw updates it in the background)

    # --- playing ------------------------------------------------------------------------------------

    def _publish_clock(self, bag_ns: int, result: ReplayResult) -> None:
        msg = self._clock_class()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 10**9)
        self._clock_pub.publish(msg)
        result.clock_published += 1

    def play(self, ack_timeout_s: float = 5.0) -> ReplayResult:
        """Publish every readable message of the replayed topics on schedule; returns what was done.

        Afterwards waits up to ``ack_timeout_s`` for the reliable subscribers to acknowledge the
        last messages. Ctrl-C stops the replay (``interrupted`` is set).
        """
        result = ReplayResult(str(self.bag), self.rate, list(self.topics), {name: 0 for name in self.topics})
        messages = iter_raw_messages(self.bag, topics=list(self.topics))
        lateness_sum = 0.0
        t_ref = wall0 = None
        last_ns = None
        next_clock = None
        try:
            for msg in messages:
                if t_ref is None:
                    t_ref, wall0 = msg.log_time_ns, time.monotonic()
                    next_clock = wall0
                if self.rate is None:
                    due = time.monotonic()
                    if self._clock_pub is not None:
                        self._publish_clock(msg.log_time_ns, result)
                else:
                    due = wall0 + (msg.log_time_ns - t_ref) * 1e-9 / self.rate
                    while True:
                        now = time.monotonic()
                        if self._clock_pub is not None and next_clock <= now:
                            self._publish_clock(t_ref + int((now - wall0) * self.rate * 1e9), result)
                            next_clock += self.clock_period
                            continue
                        if now >= due:
                            break
                        wake = due if self._clock_pub is None else min(due, next_clock)
                        time.sleep(max(0.0, wake - now))          # the schedule, not a wait for an event
                self._pubs[msg.topic].publish(bytes(msg.data))
                late = time.monotonic() - due
                lateness_sum += late
                result.lateness_max_s = max(result.lateness_max_s, late)
                result.published[msg.topic] += 1
                last_ns = msg.log_time_ns
        except KeyboardInterrupt:
            result.interrupted = True
        if wall0 is not None:
            result.wall_s = time.monotonic() - wall0
            result.bag_span_s = (last_ns - t_ref) * 1e-9
            result.lateness_mean_s = lateness_sum / max(1, result.message_count)
        if self._clock_pub is not None and last_ns is not None:
            self._publish_clock(last_ns, result)
        deadline = time.monotonic() + ack_timeout_s
        for name, pub in self._pubs.items():
            if self.qos[name].reliability == ReliabilityPolicy.RELIABLE and result.published[name]:
                left = max(0.0, deadline - time.monotonic())
                if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    result.unacked_topics.append(name)
        return result

    def close(self) -> None:
        """Destroy the node and shut its context down; idempotent."""
        node = getattr(self, 'node', None)
        if node is not None:
            node.destroy_node()
            self.node = None
        rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> BagReplayer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def replay_bag(bag: str | os.PathLike, rate: float | None = 1.0, topics: Sequence[str] | None = None,
               publish_clock: bool = False, wait_for: int | str | Sequence[str] | None = None,
               wait_timeout_s: float = 10.0, domain_id: int | None = None, clock_rate_hz: float = 40.0,
               log: Callable[[str], None] = _log_stderr) -> ReplayResult:
    """Replay ``bag`` once (see :class:`BagReplayer` and :meth:`BagReplayer.wait_for_subscribers`)."""
    with BagReplayer(bag, topics=topics, rate=rate, publish_clock=publish_clock, clock_rate_hz=clock_rate_hz,
                     domain_id=domain_id, log=log) as replayer:
        waited = replayer.wait_for_subscribers(wait_for, wait_timeout_s)
        result = replayer.play()
        result.waited_s = waited
        return result


def format_result(result: ReplayResult) -> str:
    """A few human lines."""
    pace = 'as fast as possible' if result.rate is None else f'rate {result.rate:g}'
    lines = [f'replayed {result.message_count} messages on {len(result.topics)} topics from {result.bag} ({pace}'
             + (', interrupted' if result.interrupted else '') + ')',
             f'bag span {result.bag_span_s:.3f} s in {result.wall_s:.3f} s wall; lateness mean '
             f'{result.lateness_mean_s * 1e3:.2f} ms, max {result.lateness_max_s * 1e3:.2f} ms; '
             f'waited {result.waited_s:.2f} s for subscribers']
    if result.clock_published:
        lines.append(f'/clock published {result.clock_published} times')
    if result.unacked_topics:
        lines.append(f'not acknowledged by every reliable subscriber at the end: {result.unacked_topics}')
    for topic, count in result.published.items():
        lines.append(f'  {topic}: {count}')
    return '\n'.join(lines)
