"""An input read when the node needs it, not when it arrives (wall time, the ``polled_leader`` lever).

A robot on wall time steps when its neighbour set arrives and uses the newest leader state at that
instant; a callback per leader state only caches it. Each callback costs a wake of the executor
and its thread hand-offs (about 0.2 ms of CPU per event on the 2-core benchmark machine, with
nothing in the callback: bench/README.md), as much as the robot's own step. :class:`LatestSample`
keeps the subscription out of every executor, so DDS only stores the newest sample (keep last 1),
and :meth:`LatestSample.take` hands it over when the robot steps.

The subscription lives on a companion node ``<node>_polled`` in the same namespace and context
(rclpy nodes of one context share one DDS participant, so it adds no participant): an executor
serves every subscription of the nodes it spins, and this one is never added to one. It has no
parameter services, no /rosout and no type description service, and takes the topic name as its
owner resolves it (the owner's remaps apply).
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

#: Suffix of the companion node's name.
POLLED_SUFFIX = '_polled'


class LatestSample:
    """The newest sample of ``topic`` when asked: ``take()`` -> ``(msg, received_ns)`` or None."""

    def __init__(self, node: Node, msg_type, topic: str, qos: QoSProfile) -> None:
        self._msg_type = msg_type
        # The owner resolves the name (its remaps apply); the companion ignores the command line's
        # arguments, so that a node-name remap there does not give two nodes one name.
        resolved = node.resolve_topic_name(topic)
        self.node = Node(node.get_name() + POLLED_SUFFIX, namespace=node.get_namespace(), context=node.context,
                         use_global_arguments=False, start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=[Parameter('start_type_description_service', value=False)])
        self._subscription = self.node.create_subscription(msg_type, resolved, lambda msg: None, qos)

    def take(self):
        """The newest sample since the last take, with the time DDS received it [ns; system clock],
        as ``(msg, received_ns)``; None when none came."""
        latest = None
        with self._subscription.handle:
            while (taken := self._subscription.handle.take_message(self._msg_type, False)) is not None:
                latest = taken
        if latest is None:
            return None
        msg, info = latest
        return msg, int(info['received_timestamp'])

    def destroy(self) -> None:
        self.node.destroy_node()
