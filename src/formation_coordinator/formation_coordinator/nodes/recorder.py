"""The recorder: every topic of the graph into a rosbag2 bag (metadata.yaml version 9 + MCAP).

What ``ros2 bag record -s mcap`` would write on a full Jazzy install (there is no rosbag2_py
here): the topics are discovered periodically, subscribed with ``raw=True`` and their CDR bytes
written as they are, with the receive time from the node clock as log and publish time [ns].
Each type's ``ros2msg`` schema is :func:`formation_bag.message_definition` (its ``.msg`` text
from the ament index followed by its dependencies in rosbag2's format), so the bag is
self-describing (rosbags, Foxglove). The ``offered_qos_profiles`` are the publishers' QoS at
subscription time.

The bag itself is written by :class:`formation_bag.Rosbag2McapWriter` (no ROS in it).

Crash safety: every ``flush_period_s`` the MCAP writer flushes its open chunk to the file and
``metadata.yaml`` is rewritten atomically, so a SIGKILL loses at most one flush period (the file
then lacks its summary and footer; :mod:`formation_bag` still reads it). On SIGINT/SIGTERM the
node's ``destroy_node`` closes the MCAP file (summary, footer), writes the final
``metadata.yaml`` and ``recorder_counts.json`` ({topic: messages in the whole bag}) and logs one
line per topic.

Restart: with ``append:=true`` a recorder started on the ``output_dir`` of a previous recorder
that was killed continues the same bag: the earlier file is rewritten with its readable part if
it was cut off, the new messages go to a new MCAP file (``<bag>_<n>.mcap``), metadata.yaml lists
every file, and the counts (metadata.yaml, recorder_counts.json) are the whole bag's. The time
between the files is what the recorder missed (:func:`formation_bag.file_gaps`). Without
``append`` a non-empty ``output_dir`` is refused (exit code 2).
"""

from __future__ import annotations

import json

import rclpy.logging
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from formation_bag import BagError, BagTopic, Rosbag2McapWriter, message_class, message_definition, write_atomically
from formation_ros.config import ConfigError
from formation_ros.node_main import ParameterReader, main_for
from formation_ros.qos import RECORDER_QOS

from .config import RecorderConfig

COUNTS_FILE = 'recorder_counts.json'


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
    """RECORDER_QOS, made compatible with every publisher as rosbag2 does: best effort if any
    publisher is, transient local only if all publishers are."""
    reliability = RECORDER_QOS.reliability
    durability = RECORDER_QOS.durability
    if any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if offered and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=RECORDER_QOS.history, depth=RECORDER_QOS.depth,
                      reliability=reliability, durability=durability)


# --- the node ------------------------------------------------------------------------------------

class RecorderNode(Node):
    """Records the matching topics of the graph into ``output_dir`` (see the module docstring).

    ``kwargs`` go to :class:`rclpy.node.Node` (``parameter_overrides``, ``context``, ...).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        p = ParameterReader(self)
        self.config = cfg = RecorderConfig(
            output_dir=p.get('output_dir', Parameter.Type.STRING,
                             'rosbag2 directory to create; must not exist or be empty unless append is true'),
            topic_regex=p.get('topic_regex', '.*',
                              'topics recorded (Python re.fullmatch on the absolute name); /rosout and '
                              '/parameter_events only if the regex names them'),
            discovery_period_s=p.get('discovery_period_s', 0.5, 'period of topic discovery [s]', low=0.0),
            flush_period_s=p.get('flush_period_s', 0.5,
                                 'period of flushing the bag to disk, (0, 1] [s]: a SIGKILL loses at most this',
                                 low=0.0, high=1.0),
            append=p.get('append', False,
                         'continue the bag a previous (killed) recorder left in output_dir: a new MCAP file, '
                         'the earlier ones repaired and listed, counts cumulative'),
        )
        try:
            self.bag = Rosbag2McapWriter(cfg.output_dir, library='formation_coordinator recorder', append=cfg.append)
        except BagError as exc:
            raise ConfigError(f'output_dir: {exc}') from None
        self._subscribed: set[str] = set()       # topics this process subscribes to (the bag may hold more)
        self._ignored: set[str] = set()          # topics warned about once and skipped
        self._destroyed = False
        for report in self.bag.continued:
            self.get_logger().info(
                f'continuing the bag: {report.path} holds {report.message_count} messages'
                + ('' if report.whole else f' (damaged: {report.stop_reason}; rewritten with its readable part)'))
        self._discover()
        self.create_timer(cfg.discovery_period_s, self._discover)
        self.create_timer(cfg.flush_period_s, self.bag.flush)
        self.get_logger().info(
            f'recording topics matching {cfg.topic_regex!r} into {self.bag.path / self.bag.files[-1].path} '
            f'(mcap, discovery every {cfg.discovery_period_s} s, flush every {cfg.flush_period_s} s'
            + (f', file {len(self.bag.files)} of the bag, {self.bag.message_count} messages before it)'
               if self.bag.continued else ')'))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscribed or topic in self._ignored or not self.config.wants(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue                          # QoS is taken from the publishers: wait for one
            msgtype = types[0]
            if len(types) > 1:
                self.get_logger().warn(f'{topic} has several types {types}: recording {msgtype}')
            offered = [info.qos_profile for info in publishers if info.topic_type == msgtype]
            type_hash = next((h for info in publishers if (h := str(info.topic_type_hash)) != 'INVALID'), '')
            try:
                msg_class = message_class(msgtype)
                entry = self.bag.add_topic(topic, msgtype, message_definition(msgtype),
                                           [qos_dict(q) for q in offered], type_hash)
            except (LookupError, BagError) as exc:
                self._ignored.add(topic)
                self.get_logger().warn(f'not recording {topic}: {exc}')
                continue
            self._subscribed.add(topic)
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
                counts = {t.name: t.count for t in self.bag.topics.values()}      # the whole bag's
                write_atomically(self.bag.path / COUNTS_FILE, json.dumps(counts, indent=2) + '\n')
                for topic, count in counts.items():
                    log.info(f'recorded {count} messages on {topic}')
                log.info(f'bag {self.bag.path} closed: {self.bag.message_count} messages, '
                         f'{len(counts)} topics, {len(self.bag.files)} file(s)')
            except Exception as exc:  # noqa: BLE001 - report, and still destroy the node
                log.error(f'closing the bag {self.bag.path} failed: {exc}')
        super().destroy_node()


main = main_for(RecorderNode, 'recorder')
