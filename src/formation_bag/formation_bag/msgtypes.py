"""Message types by name: their ``ros2msg`` definition from the ament index, and their Python class.

:func:`message_definition` is the one builder of a type's schema text as rosbag2 writes it into
an MCAP file (the recorder uses it; so can a live viewer that announces schemas). It reads
``<prefix>/share/<pkg>/msg/<Type>.msg`` files under ``AMENT_PREFIX_PATH`` and imports nothing
from ROS. :func:`message_class` resolves ``pkg/msg/Type`` to the installed generated class by
importing ``pkg.msg`` (only that needs the message package installed; never rclpy).
:class:`CdrDecoder` decodes a type's serialized CDR with rosbags, from that same definition.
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


class CdrDecoder:
    """Serialized CDR of ``msgtype`` (``pkg/msg/Type``) -> rosbags' dataclass of the message.

    The dataclass has the fields of the generated class by name (primitive arrays as numpy
    arrays), so what reads fields by name (formation_ros.conversions) reads it alike. A
    serialized take and this decoding cost about half of rclpy's take of its generated objects
    (bench/tick_costs.py; bench/README.md, stop 21): a node that takes many samples a tick takes
    them serialized (formation_ros.polled) and decodes them here. The definition comes from
    :func:`message_definition` (``LookupError`` if a .msg file is missing).

    rosbags refuses a payload with 4 or more bytes after the last field: rclpy leaves 4 bytes of
    alignment after an empty ``float64[]`` that ends a message (a ``NeighbourSet`` that senses
    nobody). The types taken this way (``PoseStamped``, ``RobotStatus``, ``LeaderState``) do not
    end in one.
    """

    def __init__(self, msgtype: str, prefixes: list[str] | None = None) -> None:
        self.msgtype = msgtype
        self._store = get_typestore(Stores.EMPTY)
        self._store.register(get_types_from_msg(message_definition(msgtype, prefixes), msgtype))
        self._store.get_msgdef(msgtype)               # rosbags generates the decoder now, not at the first message

    def __call__(self, data: bytes):
        """The message, or ``ValueError`` naming the type and the size when ``data`` is not one
        (random bytes, a truncated message, a length beyond the payload)."""
        try:
            return self._store.deserialize_cdr(data, self.msgtype)
        except (SerdeError, ValueError, IndexError, KeyError, TypeError, OverflowError, struct.error) as exc:
            raise ValueError(f'not a serialized {self.msgtype} ({len(data)} bytes): {type(exc).__name__}: {exc}') \
                from None
