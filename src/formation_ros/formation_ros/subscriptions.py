"""Subscriptions that several nodes make the same way."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from formation_msgs.msg import RobotStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile

from . import names


def status_subscriptions(node: Node, robot_ids: Sequence[int], callback: Callable[[int, RobotStatus], None],
                         qos: QoSProfile) -> None:
    """Subscribe ``callback(k, msg)`` to ``/robot_<id>/status`` of every robot ``robot_ids[k]``."""
    for k, robot_id in enumerate(robot_ids):
        node.create_subscription(RobotStatus, names.robot_topic(robot_id, names.STATUS),
                                 lambda msg, k=k: callback(k, msg), qos)
