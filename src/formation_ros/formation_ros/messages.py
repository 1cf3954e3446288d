"""New geometry_msgs objects from numpy vectors (the ROS side of :mod:`formation_ros.conversions`),
and the generated class of a message type named on the graph."""

from __future__ import annotations

import importlib
import math

from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3

from .conversions import set_header, set_xyz
from .names import WORLD_FRAME


def point(vector) -> Point:
    """A Point at a 2- or 3-vector [m] (z = 0 for 2-D)."""
    p = Point()
    set_xyz(p, vector)
    return p


def vector3(vector) -> Vector3:
    v = Vector3()
    set_xyz(v, vector)
    return v


def quaternion_from_yaw(theta: float) -> Quaternion:
    """The rotation by ``theta`` [rad] about z."""
    q = Quaternion()
    set_yaw(q, theta)
    return q


def set_yaw(q: Quaternion, theta: float) -> None:
    """Set ``q`` to the rotation by ``theta`` [rad] about z."""
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)


def pose_stamped(vector, stamp, frame_id: str = WORLD_FRAME, yaw: float = 0.0) -> PoseStamped:
    """A PoseStamped at ``vector`` [m] rotated by ``yaw`` [rad] about z (identity orientation by default)."""
    return fill_pose_stamped(PoseStamped(), vector, stamp, frame_id, yaw)


def fill_pose_stamped(msg: PoseStamped, vector, stamp, frame_id: str = WORLD_FRAME, yaw: float = 0.0) -> PoseStamped:
    """Set every field of ``msg`` as :func:`pose_stamped` would, and return it (a node that publishes
    often reuses one object: a publish converts the message before it returns)."""
    set_header(msg.header, stamp, frame_id)
    set_xyz(msg.pose.position, vector)
    set_yaw(msg.pose.orientation, yaw)
    return msg


def message_class(msgtype: str):
    """The generated rclpy class of ``pkg/msg/Type`` (as the graph names types).

    Raises:
        LookupError: the type's package is not installed or has no such message.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        raise LookupError(f'message type {msgtype!r} is not of the form pkg/msg/Type')
    package, subfolder, name = parts
    try:
        return getattr(importlib.import_module(f'{package}.{subfolder}'), name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f'message type {msgtype!r} is not installed: {exc}') from None
