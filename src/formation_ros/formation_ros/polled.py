"""Inputs read when the node needs them, not when they arrive (wall time, the ``polled_leader``,
``polled_status`` and ``polled_pose`` levers).

A robot on wall time steps when its neighbour set arrives and uses the newest leader state at that
instant; the leader and the monitor use every robot's newest status at their own tick, and
range_sensor_sim every robot's newest pose. A callback
per message only caches it. Each callback costs a wake of the executor and its thread hand-offs
(about 0.2 ms of CPU per event on the 2-core benchmark machine, with nothing in the callback:
bench/README.md), as much as the robot's own step. :class:`LatestSample` keeps the subscription
out of every executor, so DDS only stores the newest sample (keep last 1), and
:meth:`LatestSample.take` hands it over when the node needs it (:class:`LatestSamples`: one per
topic of several).

The subscriptions live on a companion node ``<node>_polled`` in the same namespace and context
(rclpy nodes of one context share one DDS participant, so it adds no participant): an executor
serves every subscription of the nodes it spins, and this one is never added to one. It has no
parameter services, no /rosout and no type description service, and takes the topic names as its
owner resolves them (the owner's remaps apply).

With the ``rosbags_decode`` lever (on by default) a sample is taken serialized and decoded by
:class:`formation_bag.CdrCodec`: a rosbags dataclass with the generated class's fields, which
:mod:`formation_ros.conversions` reads alike; the take and the decoding cost 0.47-0.66 x rclpy's
take of its generated objects (bench/tick_costs.py). A sample that does not decode (the fuzzer's random
bytes, a truncated message) is then refused with :class:`~formation_ros.conversions.BadMessage`,
and the node counts it; rclpy's own take drops such a sample silently.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile

from . import levers
from .conversions import BadMessage
from .wire import codec, type_name

#: Suffix of the companion node's name.
POLLED_SUFFIX = '_polled'


def companion_node(node: Node) -> Node:
    """The node ``<node>_polled`` next to ``node`` that holds its polled subscriptions (no executor spins it)."""
    # It ignores the command line's arguments, so that a node-name remap there does not give two
    # nodes one name.
    return Node(node.get_name() + POLLED_SUFFIX, namespace=node.get_namespace(), context=node.context,
                use_global_arguments=False, start_parameter_services=False, enable_rosout=False,
                parameter_overrides=[Parameter('start_type_description_service', value=False)])


def received_time(received_ns: int | None, now_ns: int) -> int:
    """When a sample came [ns; the node's clock]: the time DDS received it, at most ``now_ns`` (the
    receiver's clock at the take: a sample that came after the clock was read counts as received
    then), or ``now_ns`` for one from a callback (None)."""
    return now_ns if received_ns is None else min(received_ns, now_ns)


class LatestSample:
    """The newest sample of ``topic`` when asked: ``take()`` -> ``(msg, received_ns)`` or None.

    The subscription lives on ``companion`` (:func:`companion_node`; None: one of its own, which
    :meth:`destroy` destroys).
    """

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile, companion: Node | None = None) -> None:
        self._msg_type = msg_type
        resolved = node.resolve_topic_name(topic)      # the owner resolves the name: its remaps apply
        self._owns_node = companion is None
        self.node = companion_node(node) if companion is None else companion
        self._subscription = self.node.create_subscription(msg_type, resolved, lambda msg: None, qos)
        # Keep last 1: the reader holds at most the newest sample, so one take finds it.
        self._single = qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 1
        self._codec = codec(type_name(msg_type)) if levers.enabled('rosbags_decode') else None

    def take(self):
        """The newest sample since the last take, with the time DDS received it [ns; system clock],
        as ``(msg, received_ns)``; None when none came.

        Raises:
            BadMessage: the newest sample does not decode as the topic's type (the next take
                goes on with the samples after it).
        """
        latest = None
        serialized = self._codec is not None
        with self._subscription.handle:
            while (taken := self._subscription.handle.take_message(self._msg_type, serialized)) is not None:
                latest = taken
                if self._single:
                    break
        if latest is None:
            return None
        msg, info = latest
        if serialized:
            try:
                msg = self._codec.decode(msg)
            except ValueError as exc:
                raise BadMessage(str(exc)) from None
        return msg, int(info['received_timestamp'])

    def destroy(self) -> None:
        if self._owns_node:
            self.node.destroy_node()
        else:
            self.node.destroy_subscription(self._subscription)


class LatestSamples:
    """The newest sample of each of several topics of one type, on one companion node:
    ``take(callback, on_bad)`` calls ``callback(k, msg, received_ns)`` for each topic ``k`` that
    has one, and ``on_bad(k, exc)`` (a :class:`BadMessage`) for one that does not decode."""

    def __init__(self, node: Node, msg_type, topics: list[str], qos: QoSProfile) -> None:
        self.node = companion_node(node)
        self._samples = [LatestSample(node, msg_type, topic, qos, self.node) for topic in topics]

    def take(self, callback, on_bad, only=None) -> None:
        """Take every topic's newest sample, or only those of the topics ``only`` (indices)."""
        for k in range(len(self._samples)) if only is None else only:
            sample = self._samples[k]
            try:
                taken = sample.take()
            except BadMessage as exc:
                on_bad(k, exc)
                continue
            if taken is not None:
                callback(k, *taken)

    def destroy(self) -> None:
        self.node.destroy_node()
