"""Messages on the wall-time hot paths as rosbags' CDR, not rclpy's generated objects (the
``rosbags_wire`` lever), and the one codec per type of a process.

rclpy converts every message it takes or sends between its generated Python class and C, field by
field, and a generated object costs a Python call per field to build. A robot process handles
four messages a tick (its neighbour set in; its status, its pose and, on demand, its reference
out) and range_sensor_sim one set per robot. With ``rosbags_wire`` (formation_ros.levers, on by
default; wall time only, as every lever):

* a robot takes its neighbour set serialized (``raw=True``) and decodes it with
  :class:`formation_bag.CdrCodec`;
* it keeps one rosbags dataclass each for its status, pose and reference (:class:`Outgoing`),
  fills it anew each tick by field name as it filled rclpy's objects, and publishes its CDR bytes;
* range_sensor_sim builds each robot's set as a dataclass of numpy arrays and publishes its CDR.

The fields and the numbers are the same; the bytes equal rclpy's but for the padding, which
rosbags writes as zeros (formation_bag.msgtypes). The recorder writes what it receives either way.
"""

from __future__ import annotations

import functools

from formation_bag import CdrCodec
from rclpy.serialization import serialize_message

from . import levers


@functools.cache
def codec(msgtype: str) -> CdrCodec | None:
    """The rosbags codec of ``msgtype`` (``pkg/msg/Type``; one per process), or None when its .msg
    definition is not installed (the caller then keeps rclpy's generated class)."""
    try:
        return CdrCodec(msgtype)
    except LookupError:
        return None


def type_name(msg_type) -> str:
    """``pkg/msg/Type`` of a generated message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def wire_codec(msg_type, clock_mode: str) -> CdrCodec | None:
    """The codec a node of ``clock_mode`` sends and takes ``msg_type`` with: with the
    ``rosbags_wire`` lever on wall time, else None (rclpy's generated objects)."""
    if clock_mode == 'lockstep' or not levers.enabled('rosbags_wire'):
        return None
    return codec(type_name(msg_type))


class Outgoing:
    """One message of ``msg_type`` that a node fills anew before each :meth:`send` on ``publisher``.

    ``msg`` is rclpy's generated object, or with a ``codec`` (:func:`wire_codec`) rosbags'
    dataclass of the same fields, at the defaults of ``msg_type()``; :meth:`send` publishes the
    object, or its CDR bytes. A publish converts or copies the message before it returns, so one
    object serves every publish.
    """

    def __init__(self, publisher, msg_type, codec: CdrCodec | None = None) -> None:
        self.publisher = publisher
        self._encode = None if codec is None else codec.encode
        self.msg = msg_type() if codec is None else codec.decode(serialize_message(msg_type()))

    def send(self) -> None:
        self.publisher.publish(self.prepare())

    def prepare(self):
        """What :meth:`send` would publish now (the object, or its CDR bytes), for a later
        :meth:`send_prepared`; the object must not be filled again before that."""
        return self.msg if self._encode is None else self._encode(self.msg)

    def send_prepared(self, payload) -> None:
        self.publisher.publish(payload)
