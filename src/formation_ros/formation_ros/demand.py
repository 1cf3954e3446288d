"""Topics published on demand: only while a node other than the recorder subscribes.

Three streams duplicate another one: a robot's ``reference`` is also in its ``status``, a
hosted robot's own ``neighbours`` set is in ``/formation/neighbour_sets`` (range_sensor_sim sends
every other robot's set always), and with no hosted robot that batch repeats the per-robot sets
(range_sensor_sim sends it always when robots are hosted, and on lock-step). They stay the interface of ``ros2 run`` (a user or a visualiser
subscribes to a reference or a set), but when only the recorder listens, publishing them costs the
publisher and the recorder a message each for nothing the bag does not already hold. With the
``on_demand`` lever (formation_ros.levers) a :class:`DemandWatch` looks at the graph every
``period_s`` and says which of its publishers have a subscriber other than the recorder.
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.node import Node
from rclpy.publisher import Publisher

from . import levers

#: Node names whose subscriptions do not create a demand (the graph's own recorder).
RECORDER_NODES = frozenset({'recorder'})

#: The node name the ROS graph gives a subscription whose node it has not heard of yet (rmw_dds_common:
#: DDS discovery reports the endpoint before the participant's node list arrives).
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'


class DemandWatch:
    """Which of ``publishers`` have a subscriber that is not the recorder, looked up every ``period_s``.

    Without the ``on_demand`` lever every publisher is always wanted. A new subscriber is heard
    within one period of the graph knowing its node: a subscription of a node not known yet is not
    a demand, since it is as often the recorder's (in one 10-robot run a reference went out for a
    second, 19 messages, that only the recorder took). The first look-up is at construction.
    ``always[k]``: publisher k is always wanted and never looked up (default: none).
    """

    def __init__(self, node: Node, publishers: Sequence[Publisher], period_s: float = 1.0,
                 always: Sequence[bool] | None = None) -> None:
        self._node = node
        self._publishers = list(publishers)
        self.wanted = [True] * len(self._publishers)
        self.enabled = levers.enabled('on_demand')
        self._watched = [k for k in range(len(self._publishers)) if always is None or not always[k]]
        if self.enabled and self._watched:
            self._refresh()
            node.create_timer(period_s, self._refresh)

    def _refresh(self) -> None:
        for k in self._watched:
            pub = self._publishers[k]
            self.wanted[k] = any(info.node_name not in RECORDER_NODES and info.node_name != UNKNOWN_NODE
                                 for info in self._node.get_subscriptions_info_by_topic(pub.topic_name))

    def __getitem__(self, k: int) -> bool:
        return self.wanted[k]
