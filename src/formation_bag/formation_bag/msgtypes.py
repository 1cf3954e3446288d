"""Message types by name: their ``ros2msg`` definition from the ament index, and their Python class.

:func:`message_definition` is the one builder of a type's schema text as rosbag2 writes it into
an MCAP file (the recorder uses it; so can a live viewer that announces schemas). It reads
``<prefix>/share/<pkg>/msg/<Type>.msg`` files under ``AMENT_PREFIX_PATH`` and imports nothing
from ROS. :func:`message_class` resolves ``pkg/msg/Type`` to the installed generated class by
importing ``pkg.msg`` (only that needs the message package installed; never rclpy).
:class:`CdrCodec` decodes and encodes a type's serialized CDR with rosbags, from that same definition.
"""

from __future__ import annotations

import importlib
import os
import pathlib
import re
import struct

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

_DEPENDENCY_SEPARATOR = '\n' + '=' * 80 + '\n'
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})


def split_type(msgtype: str, context_package: str | None = None) -> tuple[str, str, str]:
    """``(package, subfolder, name)`` of ``pkg/msg/Type``, ``pkg/Type`` or (in ``context_package``) ``Type``.

    Raises ``LookupError`` naming the type if it is none of these.
    """
    parts = msgtype.split('/')
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], 'msg', parts[1]
    if len(parts) == 1 and parts[0] and context_package:
        if parts[0] == 'Header':                      # rosidl's legacy alias
            return 'std_msgs', 'msg', 'Header'
        return context_package, 'msg', parts[0]
    raise LookupError(f'cannot interpret message type {msgtype!r} (expected pkg/msg/Type)')


def ament_prefixes() -> list[str]:
    """The prefixes of ``AMENT_PREFIX_PATH``, in order."""
    return [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def _msg_text(package: str, subfolder: str, name: str, prefixes: list[str]) -> str:
    for prefix in prefixes:
        path = pathlib.Path(prefix) / 'share' / package / subfolder / f'{name}.msg'
        if path.is_file():
            return path.read_text(encoding='utf-8')
    raise LookupError(f'{package}/{subfolder}/{name}.msg not found under AMENT_PREFIX_PATH '
                      f'({len(prefixes)} prefixes searched)')


def _field_types(text: str, package: str) -> list[tuple[str, str, str]]:
    """The non-primitive field types of a .msg text, in order of appearance."""
    found = []
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        token = re.sub(r'\[.*$', '', line.split()[0])        # drop [], [N], [<=N]
        token = re.sub(r'<=\d+$', '', token)                  # drop string<=N bounds
        if token in _PRIMITIVES:
            continue
        found.append(split_type(token, package))
    return found


def message_definition(msgtype: str, prefixes: list[str] | None = None) -> str:
    """The ``ros2msg`` schema of ``msgtype`` (``pkg/msg/Type``) as rosbag2 writes it.

    The type's .msg text, then each dependency (recursively, each once, depth first) as
    ``\\n====...(80)\\nMSG: pkg/Type\\n<text>``. The .msg files come from
    ``<prefix>/share/<pkg>/msg/<Type>.msg`` for each of ``prefixes`` (default: AMENT_PREFIX_PATH).
    Raises ``LookupError`` if a definition is missing.
    """
    if prefixes is None:
        prefixes = ament_prefixes()
    root = split_type(msgtype)
    parts = [_msg_text(*root, prefixes)]
    seen = {root}
    pending = _field_types(parts[0], root[0])
    while pending:
        dep = pending.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = _msg_text(*dep, prefixes)
        parts.append(f'{_DEPENDENCY_SEPARATOR}MSG: {dep[0]}/{dep[2]}\n{text}')
        pending = _field_types(text, dep[0]) + pending
    return ''.join(parts)


def message_class(msgtype: str):
    """The installed Python class of ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises ``LookupError`` naming the type if its package is not installed.
    """
    package, subfolder, name = split_type(msgtype)
    try:
        return getattr(importlib.import_module(f'{package}.{subfolder}'), name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f'message type {msgtype!r} is not installed: {exc}') from None


class CdrCodec:
    """rosbags' CDR of ``msgtype`` (``pkg/msg/Type``): serialized bytes <-> rosbags' dataclasses.

    The dataclasses have the fields of the generated classes by name (primitive arrays as numpy
    arrays), so what reads or fills fields by name (formation_ros.conversions) works on them
    alike: recorded bytes are read with it without a ROS workspace. The definitions come from
    :func:`message_definition` (``LookupError`` if a .msg file is missing).

    The bytes equal rclpy's but for padding: rosbags writes zeros where Fast CDR leaves the
    alignment bytes as they were. Bytes after the last field are ignored, as rclpy's deserializer
    ignores them: Fast CDR aligns even an empty ``float64[]``, so a ``NeighbourSet`` that senses
    nobody ends in padding that rosbags' own ``deserialize_cdr`` would refuse.
    """

    def __init__(self, msgtype: str, prefixes: list[str] | None = None) -> None:
        self.msgtype = msgtype
        self._store = get_typestore(Stores.EMPTY)
        self._store.register(get_types_from_msg(message_definition(msgtype, prefixes), msgtype))
        self._msgdef = self._store.get_msgdef(msgtype)   # rosbags generates the code now, not at the first message

    def decode(self, data: bytes):
        """The message, or ``ValueError`` naming the type and the size when ``data`` is not one
        (random bytes, a truncated message, a length beyond the payload)."""
        try:
            if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
                raise SerdeError('invalid or unsupported CDR encapsulation')
            msgdef = self._msgdef
            decode = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
            return decode(memoryview(data)[4:], 0, msgdef.cls, self._store)[0]
        except (SerdeError, ValueError, IndexError, KeyError, TypeError, OverflowError, struct.error) as exc:
            raise ValueError(f'not a serialized {self.msgtype} ({len(data)} bytes): {type(exc).__name__}: {exc}') \
                from None

    def encode(self, msg) -> bytes:
        """The little-endian CDR of ``msg`` (a dataclass of :meth:`type`, or any object with its fields)."""
        return bytes(self._store.serialize_cdr(msg, self.msgtype))

    def type(self, msgtype: str | None = None):
        """The dataclass of ``msgtype`` (``pkg/msg/Type``; None: this codec's type) or of a type it uses."""
        return self._store.types[msgtype or self.msgtype]
