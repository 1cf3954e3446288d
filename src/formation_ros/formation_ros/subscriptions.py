"""Subscriptions that several nodes make the same way."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from formation_msgs.msg import RobotStates, RobotStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile

from . import conversions as conv
from . import levers, names
from .polled import LatestSamples


def status_subscriptions(node: Node, robot_ids: Sequence[int], callback: Callable[[int, RobotStatus], None],
                         qos: QoSProfile, hosted_ids: Sequence[int] = ()) -> None:
    """Subscribe ``callback(k, msg)`` to ``/robot_<id>/status`` of every robot ``robot_ids[k]``
    that is not in ``hosted_ids`` (those come in :func:`robot_states_subscription`)."""
    hosted = {int(i) for i in hosted_ids}
    for k, robot_id in enumerate(robot_ids):
        if int(robot_id) not in hosted:
            node.create_subscription(RobotStatus, names.robot_topic(robot_id, names.STATUS),
                                     lambda msg, k=k: callback(k, msg), qos)


class StatusInputs:
    """Every robot's ``status``, validated, for a node that acts on all of them (the leader, the monitor).

    A status of robot ``robot_ids[k]`` that :func:`~formation_ros.conversions.status_arrays`
    accepts for that id goes to ``take(k, stamp, status, received_ns=...)``; one it refuses goes
    to ``on_bad(exc)``. On wall time with the ``polled_status`` lever the node calls :meth:`poll`
    at its tick, which hands over each robot's newest status with the time DDS received it
    (formation_ros.polled); otherwise each status comes in its own callback (``received_ns``
    None), from every robot not in ``hosted_ids`` (those come in
    :func:`robot_states_subscription`). :meth:`destroy` with the node.
    """

    def __init__(self, node: Node, robot_ids: Sequence[int], take: Callable[..., None],
                 on_bad: Callable[[Exception], None], qos: QoSProfile, clock_mode: str,
                 hosted_ids: Sequence[int] = ()) -> None:
        self._ids, self._take, self._on_bad = robot_ids, take, on_bad
        self._polled: LatestSamples | None = None
        if clock_mode != 'lockstep' and levers.enabled('polled_status'):
            self._polled = LatestSamples(node, RobotStatus, [names.robot_topic(i, names.STATUS) for i in robot_ids],
                                         qos)
        else:
            status_subscriptions(node, robot_ids, self._on_message, qos, hosted_ids)

    def _on_message(self, k: int, msg: RobotStatus, received_ns: int | None = None) -> None:
        try:
            status = conv.status_arrays(msg, expected_id=self._ids[k])
        except conv.BadMessage as exc:
            self._on_bad(exc)
            return
        self._take(k, msg.header.stamp, status, received_ns=received_ns)

    def poll(self) -> None:
        """Polled: hand over every robot's newest status since the last poll (callbacks: nothing to do)."""
        if self._polled is not None:
            self._polled.take(self._on_message, lambda _k, exc: self._on_bad(exc))

    def destroy(self) -> None:
        if self._polled is not None:
            self._polled.destroy()


def robot_states_subscription(node: Node, robot_ids: Sequence[int],
                              callback: Callable[[int, object, conv.StatusArrays, float], None],
                              on_bad: Callable[[Exception], None], qos: QoSProfile) -> None:
    """Subscribe to ``/formation/robot_states`` (a lock-step robot_host's batch): for each robot
    ``robot_ids[k]`` in a message, ``callback(k, stamp, status, heading [rad])``; a message that
    is not valid, or an entry naming another robot, goes to ``on_bad(exc)`` (the rest still count)."""
    index = {int(i): k for k, i in enumerate(robot_ids)}

    def on_message(msg: RobotStates) -> None:
        try:
            entries = conv.robot_states_arrays(msg)
        except conv.BadMessage as exc:
            on_bad(exc)
            return
        for status, heading in entries:
            k = index.get(status.robot_id)
            if k is None:
                on_bad(conv.BadMessage(f'robot_ids names robot {status.robot_id}, not one of the run'))
                continue
            callback(k, msg.header.stamp, status, heading)

    node.create_subscription(RobotStates, names.ROBOT_STATES, on_message, qos)
