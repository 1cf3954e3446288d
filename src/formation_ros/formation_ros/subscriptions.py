"""Subscriptions that several nodes make the same way."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from formation_msgs.msg import RobotStates, RobotStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

from . import conversions as conv
from . import names
from .lockstep import StallWatch
from .qos import batch_input_qos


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

    Each status of robot ``robot_ids[k]`` (every robot not in ``hosted_ids``: those come in
    :func:`robot_states_subscription`) comes in its own callback; one that
    :func:`~formation_ros.conversions.status_arrays` accepts for that id goes to ``take(k, stamp,
    status)``, which keeps it (wall time: the newest; lock-step: the tick's), and one it refuses to
    ``on_bad(exc)``.
    """

    def __init__(self, node: Node, robot_ids: Sequence[int], take: Callable[..., None],
                 on_bad: Callable[[Exception], None], qos: QoSProfile, hosted_ids: Sequence[int] = ()) -> None:
        self._ids, self._take, self._on_bad = robot_ids, take, on_bad
        status_subscriptions(node, robot_ids, self._on_message, qos, hosted_ids)

    def _on_message(self, k: int, msg: RobotStatus) -> None:
        try:
            status = conv.status_arrays(msg, expected_id=self._ids[k])
        except conv.BadMessage as exc:
            self._on_bad(exc)
            return
        self._take(k, msg.header.stamp, status)


def robot_states_subscription(node: Node, robot_ids: Sequence[int],
                              callback: Callable[[int, object, conv.StatusArrays, float], None],
                              on_bad: Callable[[Exception], None], clock_mode: str) -> None:
    """Subscribe to ``/formation/robot_states`` (a robot_host's batch; QoS :func:`batch_input_qos`
    of ``clock_mode``): for each robot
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

    node.create_subscription(RobotStates, names.ROBOT_STATES, on_message, batch_input_qos(clock_mode))


def renew_history_subscriptions(node: Node) -> int:
    """Destroy and make again every transient-local subscription of ``node`` (same type, topic,
    callback and QoS), so that each new reader gets its writers' history anew; returns how many.

    A Fast DDS reader that matches a reliable transient-local writer late does not always get that
    writer's samples (eProsima/Fast-DDS#3822, the recorder's silent subscriptions): a restarted
    lock-step node whose inputs stay silent makes its readers again (:class:`formation_ros.lockstep.StallWatch`).
    The nodes take an input of a tick once (a repeated one is the same value), so history that
    arrives twice changes nothing."""
    renewed = 0
    for sub in list(node.subscriptions):
        if sub.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL:
            continue
        msg_type, topic, callback, qos = sub.msg_type, sub.topic, sub.callback, sub.qos_profile
        node.destroy_subscription(sub)
        node.create_subscription(msg_type, topic, callback, qos)
        renewed += 1
    return renewed


def renew_if_stalled(node: Node, stall: StallWatch, now: float, progress: int, what: str = 'tick') -> None:
    """A restarted lock-step node at ``progress`` (its tick, or another ``what``) at wall time ``now``
    [s]: once ``stall`` finds it has not moved for long enough, its transient-local readers are made
    again (:func:`renew_history_subscriptions`) and the log says so."""
    if stall.due(now, progress):
        node.get_logger().warning(f'restarted, still at {what} {progress}: subscribing again to '
                                  f'{renew_history_subscriptions(node)} inputs (their history anew)')
