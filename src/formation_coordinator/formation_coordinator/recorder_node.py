"""The recorder: every topic of the graph into a rosbag2 bag (metadata.yaml version 9 + MCAP).

What ``ros2 bag record -s mcap`` would write on a full Jazzy install (there is no rosbag2_py
here): the topics are discovered periodically, subscribed with ``raw=True`` and their CDR bytes
written as they are, with the receive time from the node clock as log and publish time [ns].
Each type's ``ros2msg`` schema is its ``.msg`` text from the ament index followed by its
dependencies in rosbag2's format, so the bag is self-describing (rosbags, Foxglove). The
``offered_qos_profiles`` are the publishers' QoS at subscription time.

The bag itself is written by :class:`.bagwriter.Rosbag2McapWriter` (no ROS in it).

Crash safety: every ``flush_period_s`` the MCAP writer flushes its open chunk to the file and
``metadata.yaml`` is rewritten atomically, so a SIGKILL loses at most one flush period (the file
then lacks its summary and footer; :mod:`.bagio` still reads it). On SIGINT/SIGTERM the node's
``destroy_node`` closes the MCAP file (summary, footer), writes the final ``metadata.yaml`` and
``recorder_counts.json`` ({topic: messages}) and logs one line per topic.
"""

from __future__ import annotations

import importlib
import json
import os
import pathlib
import re
from dataclasses import dataclass

import rclpy.logging
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from formation_ros.node_main import ConfigError, ParameterReader, main_for
from formation_ros.qos import STREAM_QOS

from .bagwriter import BagTopic, Rosbag2McapWriter, write_atomically

COUNTS_FILE = 'recorder_counts.json'
# Recorded only if topic_regex names them (see RecorderConfig.wants).
ROS_INTERNAL_TOPICS = ('/rosout', '/parameter_events')
_DEPENDENCY_SEPARATOR = '\n' + '=' * 80 + '\n'
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})


# --- configuration -------------------------------------------------------------------------------

@dataclass(frozen=True)
class RecorderConfig:
    """Validated recorder parameters."""

    output_dir: str              # the rosbag2 directory to create (absent or empty)
    topic_regex: str = '.*'      # topics recorded: re.fullmatch on the absolute name
    discovery_period_s: float = 0.5
    flush_period_s: float = 0.5  # data lost on SIGKILL is at most this much [s]

    def __post_init__(self) -> None:
        if not self.output_dir:
            raise ConfigError('output_dir must be a directory path, got an empty string')
        out = pathlib.Path(self.output_dir)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ConfigError(f'output_dir must not exist or be an empty directory, got {self.output_dir!r}')
        try:
            re.compile(self.topic_regex)
        except re.error as exc:
            raise ConfigError(f'topic_regex must be a Python regular expression, got {self.topic_regex!r}: {exc}')
        if not self.discovery_period_s > 0.0:
            raise ConfigError(f'discovery_period_s must be > 0, got {self.discovery_period_s}')
        if not 0.0 < self.flush_period_s <= 1.0:
            raise ConfigError(f'flush_period_s must be > 0 and <= 1.0, got {self.flush_period_s}')

    def wants(self, topic: str) -> bool:
        """Whether ``topic`` is recorded: it fully matches ``topic_regex``; /rosout and
        /parameter_events only if the regex names them literally (so '.*' skips them)."""
        if not re.fullmatch(self.topic_regex, topic):
            return False
        return topic not in ROS_INTERNAL_TOPICS or topic.lstrip('/') in self.topic_regex


# --- message definitions from the ament index ---------------------------------------------------

def _split_type(msgtype: str, context_package: str | None = None) -> tuple[str, str, str]:
    """``(package, subfolder, name)`` of ``pkg/msg/Type``, ``pkg/Type`` or (in ``context_package``) ``Type``."""
    parts = msgtype.split('/')
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 1 and context_package:
        if parts[0] == 'Header':                      # rosidl's legacy alias
            return 'std_msgs', 'msg', 'Header'
        return context_package, 'msg', parts[0]
    raise LookupError(f'cannot interpret message type {msgtype!r}')


def _msg_text(package: str, subfolder: str, name: str, prefixes: list[str]) -> str:
    for prefix in prefixes:
        path = pathlib.Path(prefix) / 'share' / package / subfolder / f'{name}.msg'
        if path.is_file():
            return path.read_text(encoding='utf-8')
    raise LookupError(f'{package}/{subfolder}/{name}.msg not found under AMENT_PREFIX_PATH')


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
        found.append(_split_type(token, package))
    return found


def message_definition(msgtype: str, prefixes: list[str] | None = None) -> str:
    """The ``ros2msg`` schema of ``msgtype`` (``pkg/msg/Type``) as rosbag2 writes it.

    The type's .msg text, then each dependency (recursively, each once) as
    ``\\n====...(80)\\nMSG: pkg/Type\\n<text>``. The .msg files come from
    ``<prefix>/share/<pkg>/msg/<Type>.msg`` for each prefix of ``AMENT_PREFIX_PATH``.
    Raises ``LookupError`` if a definition is missing.
    """
    if prefixes is None:
        prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    root = _split_type(msgtype)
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
        pending = _field_types(text, dep[0]) + pending          # depth first, as rosbag2
    return ''.join(parts)


def message_class(msgtype: str):
    """The Python class of ``pkg/msg/Type``; raises ``LookupError`` if it is not importable."""
    package, subfolder, name = _split_type(msgtype)
    try:
        return getattr(importlib.import_module(f'{package}.{subfolder}'), name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f'message type {msgtype!r} is not importable: {exc}') from None


# --- QoS as rosbag2 stores it --------------------------------------------------------------------

def _time_dict(duration) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 10**9)
    return {'sec': sec, 'nsec': nsec}


def qos_dict(qos: QoSProfile) -> dict:
    """One entry of ``offered_qos_profiles`` in the rosbag2 version-9 form (lower-case names)."""
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _time_dict(qos.deadline),
        'lifespan': _time_dict(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _time_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def subscription_qos(offered: list[QoSProfile]) -> QoSProfile:
    """STREAM_QOS, made compatible with every publisher as rosbag2 does: best effort if any
    publisher is, transient local only if all publishers are."""
    reliability = STREAM_QOS.reliability
    durability = STREAM_QOS.durability
    if any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=STREAM_QOS.history, depth=STREAM_QOS.depth,
                      reliability=reliability, durability=durability)


# --- the node ------------------------------------------------------------------------------------

class RecorderNode(Node):
    """Records the matching topics of the graph into ``output_dir`` (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('recorder')
        p = ParameterReader(self)
        self.config = cfg = RecorderConfig(
            output_dir=p.get('output_dir', Parameter.Type.STRING,
                             'rosbag2 directory to create; must not exist or be empty'),
            topic_regex=p.get('topic_regex', '.*',
                              'topics recorded (Python re.fullmatch on the absolute name); /rosout and '
                              '/parameter_events only if the regex names them'),
            discovery_period_s=p.get('discovery_period_s', 0.5, 'period of topic discovery [s]'),
            flush_period_s=p.get('flush_period_s', 0.5,
                                 'period of flushing the bag to disk, (0, 1] [s]: a SIGKILL loses at most this'),
        )
        self.bag = Rosbag2McapWriter(cfg.output_dir)
        self._ignored: set[str] = set()          # topics warned about once and skipped
        self._destroyed = False
        self._discover()
        self.create_timer(cfg.discovery_period_s, self._discover)
        self.create_timer(cfg.flush_period_s, self.bag.flush)
        self.get_logger().info(
            f'recording topics matching {cfg.topic_regex!r} into {cfg.output_dir} '
            f'(mcap, discovery every {cfg.discovery_period_s} s, flush every {cfg.flush_period_s} s)')

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.bag.topics or topic in self._ignored or not self.config.wants(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue                          # QoS is taken from the publishers: wait for one
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warn(f'{topic} has several types {types}: recording {msgtype}')
            try:
                msg_class = message_class(msgtype)
                msgdef = message_definition(msgtype)
            except LookupError as exc:
                self._ignored.add(topic)
                self.get_logger().warn(f'not recording {topic}: {exc}')
                continue
            offered = [info.qos_profile for info in publishers if info.topic_type == msgtype]
            type_hash = next((h for info in publishers if (h := str(info.topic_type_hash)) != 'INVALID'), '')
            entry = self.bag.add_topic(topic, msgtype, msgdef, [qos_dict(q) for q in offered], type_hash)
            self.create_subscription(msg_class, topic, lambda data, entry=entry: self._on_message(entry, data),
                                     subscription_qos(offered), raw=True)
            self.get_logger().info(f'recording {topic} ({msgtype}, {len(offered)} publisher(s))')

    def _on_message(self, topic: BagTopic, data: bytes) -> None:
        self.bag.write(topic, self.get_clock().now().nanoseconds, data)

    def destroy_node(self) -> None:
        """Close the bag (MCAP footer, final metadata.yaml, counts file) once, then destroy the node."""
        if not self._destroyed:
            self._destroyed = True
            # After SIGINT the context is already shut down and the node logger's /rosout
            # publisher is gone (each line would add a 'Failed to publish' error): log locally.
            log = (self.get_logger() if self.context.ok()
                   else rclpy.logging.get_logger(f'{self.get_logger().name}.bag'))
            try:
                self.bag.close()
                counts = {t.name: t.count for t in self.bag.topics.values()}
                write_atomically(self.bag.path / COUNTS_FILE, json.dumps(counts, indent=2) + '\n')
                for topic, count in counts.items():
                    log.info(f'recorded {count} messages on {topic}')
                log.info(f'bag {self.bag.path} closed: {self.bag.message_count} messages, '
                                       f'{len(counts)} topics')
            except Exception as exc:  # noqa: BLE001 - report, and still destroy the node
                log.error(f'closing the bag {self.bag.path} failed: {exc}')
        super().destroy_node()


main = main_for(RecorderNode, 'recorder')
