"""Message <-> numpy conversion, and validation of every incoming message.

Nodes work in 3-D: a 2-D scenario has z = 0 throughout (F, its gradient and the paths keep
z = 0 exactly), so the numbers equal the batch simulator's in R^2. Incoming messages that are
not finite, not in the world frame, or inconsistent raise :class:`BadMessage` with the field and
the rule; nodes drop and count them, and they never reach the maths.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3

from .names import WORLD_FRAME


class BadMessage(ValueError):
    """An invalid incoming message; the text names the field and the rule."""


def to3(vector) -> np.ndarray:
    """A 2- or 3-vector as a 3-vector (z = 0 for 2-D)."""
    v = np.asarray(vector, dtype=float).reshape(-1)
    return v if v.shape[0] == 3 else np.concatenate([v, np.zeros(3 - v.shape[0])])


def point(vector) -> Point:
    v = to3(vector)
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def vector3(vector) -> Vector3:
    v = to3(vector)
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def pose_stamped(vector, stamp, frame_id: str = WORLD_FRAME) -> PoseStamped:
    """A PoseStamped at ``vector`` [m] with identity orientation."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.position = point(vector)
    msg.pose.orientation.w = 1.0
    return msg


def from_point(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z], dtype=float)


def yaw(q) -> float:
    """Yaw [rad] of a geometry_msgs/Quaternion (rotation about z)."""
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def quaternion_from_yaw(theta: float) -> Quaternion:
    """The rotation by ``theta`` [rad] about z."""
    return Quaternion(x=0.0, y=0.0, z=float(np.sin(0.5 * theta)), w=float(np.cos(0.5 * theta)))


def check_frame(header, field: str = 'header.frame_id') -> None:
    if header.frame_id != WORLD_FRAME:
        raise BadMessage(f'{field} must be {WORLD_FRAME!r}, got {header.frame_id!r}')


def check_finite(name: str, value: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(value)):
        raise BadMessage(f'{name} must be finite, got {np.asarray(value).tolist()}')
    return value


def pose_position(msg: PoseStamped) -> np.ndarray:
    """Validated position ``(3,)`` [m; world] of a PoseStamped."""
    check_frame(msg.header)
    return check_finite('pose.position', from_point(msg.pose.position))


def neighbour_arrays(msg, expected_observer: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated ``(ids (K,), positions (K, 3) [m; world], stamps (K,) [s])`` of a formation_msgs/NeighbourSet."""
    check_frame(msg.header)
    if expected_observer is not None and msg.robot_id != expected_observer:
        raise BadMessage(f'robot_id must be {expected_observer} (this robot), got {msg.robot_id}')
    ids = np.asarray(msg.ids, dtype=np.int64)
    positions = np.asarray(msg.positions, dtype=float)
    if positions.shape[0] != 3 * ids.shape[0]:
        raise BadMessage(f'positions must hold 3 numbers per id ({3 * ids.shape[0]}), got {positions.shape[0]}')
    stamps = np.asarray(msg.stamps, dtype=float)
    if stamps.shape[0] != ids.shape[0]:
        raise BadMessage(f'stamps must hold one time per id ({ids.shape[0]}), got {stamps.shape[0]}')
    return ids, check_finite('positions', positions.reshape(-1, 3)), check_finite('stamps', stamps)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time as seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def leader_arrays(msg) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Validated ``(s0, s0_rate, x0 (3,), v0 (3,))`` of a formation_msgs/LeaderState."""
    check_frame(msg.header)
    s0, rate = check_finite('s0, s0_rate', np.array([msg.s0, msg.s0_rate]))
    return (float(s0), float(rate), check_finite('position', from_point(msg.position)),
            check_finite('velocity', from_point(msg.velocity)))
