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


def polled_statuses(node: Node, robot_ids: Sequence[int], qos: QoSProfile, clock_mode: str) -> LatestSamples | None:
    """On wall time with the ``polled_status`` lever, every robot's ``status`` as newest samples
    that the node takes at its own tick (formation_ros.polled); otherwise None (subscribe with
    :func:`status_subscriptions`)."""
    if clock_mode == 'lockstep' or not levers.enabled('polled_status'):
        return None
    return LatestSamples(node, RobotStatus, [names.robot_topic(i, names.STATUS) for i in robot_ids], qos)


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
