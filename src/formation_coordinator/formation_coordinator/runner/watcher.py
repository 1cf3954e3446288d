"""The runner's own view of the graph: which robots track, and the latest formation status."""

from __future__ import annotations

import os

import rclpy
from formation_msgs.msg import FormationStatus, RobotStatus
from rosgraph_msgs.msg import Clock
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Empty
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from formation_ros import codes, names
from formation_ros.qos import LATCHED_QOS, STREAM_QOS


class GraphWatcher:
    """A small rclpy node in the runner process, on the run's domain."""

    def __init__(self, domain_id: int, discovery_range: str, robot_ids: list[int]) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self._node = Node('formation_runner', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._state: dict[int, int] = {i: -1 for i in robot_ids}
        self.latest_status: FormationStatus | None = None
        for robot_id in robot_ids:
            self._node.create_subscription(RobotStatus, names.robot_topic(robot_id, names.STATUS),
                                           lambda msg, i=robot_id: self._state.__setitem__(i, msg.state), STREAM_QOS)
        self._node.create_subscription(FormationStatus, names.FORMATION_STATUS,
                                       lambda msg: setattr(self, 'latest_status', msg), STREAM_QOS)

        self.clock_ns: int | None = None              # the lock-step run's last /clock [ns]
        self._node.create_subscription(Clock, names.CLOCK, self._on_clock,
                                       QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._start_pub = self._node.create_publisher(Empty, names.START, LATCHED_QOS)
        self._robot_ids = list(robot_ids)

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

    def in_state(self, state: int) -> list[int]:
        """Robots whose last status had ``state`` (a RobotStatus.STATE_*)."""
        return [i for i, s in self._state.items() if s == state]

    def ready(self) -> list[int]:
        """Robots that report ``STATE_READY`` (lock-step: they hold their inputs of t_0)."""
        return self.in_state(codes.STATE_READY)

    def unsubscribed_topics(self, node_name: str, topics: list[str]) -> list[str]:
        """Of ``topics``, those that node ``node_name`` has not subscribed to yet."""
        return [t for t in topics if not any(
            info.node_name == node_name for info in self._node.get_subscriptions_info_by_topic(t))]

    def send_start(self) -> None:
        """Let the leader start (it also waits for every robot's first status)."""
        self._start_pub.publish(Empty())

    def monitor_ready(self) -> bool:
        """The monitor has published a formation status with a known class."""
        return self.latest_status is not None and self.latest_status.graph_class != codes.CLASS_UNKNOWN

    def reporting(self) -> list[int]:
        """Robots heard from (any state)."""
        return [i for i, s in self._state.items() if s >= 0]

    def unrecorded_topics(self, recorder_name: str = 'recorder') -> list[str]:
        """Graph topics the recorder has not subscribed to yet."""
        topics = [names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS]
        for robot_id in self._robot_ids:
            topics += names.robot_topics(robot_id)
        return self.unsubscribed_topics(recorder_name, topics)

    def spin(self, timeout: float) -> None:
        self._executor.spin_once(timeout_sec=timeout)

    def not_tracking(self) -> list[int]:
        return [i for i, s in self._state.items() if s != codes.STATE_TRACKING]

    def all_tracking(self) -> bool:
        return not self.not_tracking()

    def progress_line(self) -> str:
        st = self.latest_status
        if st is None:
            return 'no formation status yet'
        cls = codes.class_label(st.graph_class)
        return (f's0={st.s0:.2f}  F(ref)={st.formation_value_reference:.3g} m^4  F(true)={st.formation_value_true:.3g} m^4  '
                f'class={cls}  pairs sensed {st.formation_pairs_sensed}/{st.formation_pairs}')

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)
