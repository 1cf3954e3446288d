"""Live visualisation: ``/formation/markers`` (visualization_msgs/MarkerArray) for RViz and Foxglove.

In the world frame: robots (spheres coloured by weak component), their references (small grey
spheres), sensing range disks (flat translucent cylinders of radius delta_i), directed sensing
edges i -> j (arrows coloured by weak component), formation pairs (thin lines), the leader
(a cube) and its path (a line strip sampled from the scenario's p0). Parameters: ``scenario_file``
and ``rate_hz`` (default 5 Hz). The Foxglove layout ``config/foxglove_layout.json`` shows it.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from formation_msgs.msg import LeaderState, RobotStatus, SensingGraph
from geometry_msgs.msg import Vector3
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from formation_core.sensing import weak_components
from formation_ros import codes
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.messages import point
from formation_ros.node_main import DropCounter, ParameterReader, main_for
from formation_ros.qos import STREAM_QOS, WATCH_QOS
from formation_ros.subscriptions import status_subscriptions

from .config import MarkersConfig


def component_colour(label: int, alpha: float = 1.0) -> ColorRGBA:
    """The colour of weak component ``label`` (:func:`formation_ros.codes.component_colour`)."""
    r, g, b = codes.rgb(codes.component_colour(label))
    return ColorRGBA(r=r, g=g, b=b, a=alpha)


def read_config(p: ParameterReader) -> MarkersConfig:
    """Declare the markers node's parameters and build its config."""
    return MarkersConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: robots, ranges, path'),
        rate_hz=p.get('rate_hz', 5.0, 'marker publication rate [Hz]', low=0.0),
    )


class MarkersNode(Node):
    """Publishes ``/formation/markers`` (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('markers', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self.scenario = sc = cfg.scenario
        self._ids = sc.ids
        self._graph = None                             # ((ids, positions, ranges), adjacency) of the last valid graph
        self._refs = np.full((sc.size, 3), np.nan)
        self.drops = DropCounter(self)
        self._status_stamps = [conv.StampGuard() for _ in range(sc.size)]
        self._graph_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()
        self._leader: np.ndarray | None = None
        self._s0 = sc.leader.s0_initial
        self._pub = self.create_publisher(MarkerArray, names.MARKERS, STREAM_QOS)
        self.create_subscription(SensingGraph, names.SENSING_GRAPH, self._on_graph, WATCH_QOS)
        self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, WATCH_QOS)
        status_subscriptions(self, self._ids, self._on_status, WATCH_QOS)
        self.create_timer(1.0 / cfg.rate_hz, self._tick)
        self.get_logger().info(f'markers for {sc.size} robots on {names.MARKERS} at {cfg.rate_hz} Hz')

    def _take(self, guard: conv.StampGuard, msg, read):
        """``read(msg)`` of a valid message whose stamp ``guard`` admits, else None (dropped, counted)."""
        try:
            value = read(msg)
            guard.admit(msg.header.stamp, self.get_clock().now().nanoseconds * 1e-9)
            return value
        except conv.BadMessage as exc:
            self.drops('message', exc)
            return None

    def _read_graph(self, msg: SensingGraph):
        """``((ids, positions, ranges), adjacency)`` of a graph of distinct robots of the scenario."""
        conv.check_frame(msg.header)
        ids = np.asarray(msg.robot_ids, dtype=np.int64)
        unknown = np.setdiff1d(ids, self._ids)
        if unknown.size or np.unique(ids).shape[0] != ids.shape[0]:
            raise conv.BadMessage(f'robot_ids must be distinct robots of the scenario, got unknown {unknown.tolist()[:20]} '
                                  f'among {ids.shape[0]} ids')
        return conv.graph_positions(msg), conv.graph_adjacency(msg, ids.tolist())

    def _on_graph(self, msg: SensingGraph) -> None:
        graph = self._take(self._graph_stamp, msg, self._read_graph)
        if graph is not None:
            self._graph = graph

    def _on_leader(self, msg: LeaderState) -> None:
        lead = self._take(self._leader_stamp, msg, conv.leader_arrays)
        if lead is not None:
            self._s0, _, self._leader, _ = lead

    def _on_status(self, k: int, msg: RobotStatus) -> None:
        status = self._take(self._status_stamps[k], msg, lambda m: conv.status_arrays(m, expected_id=self._ids[k]))
        if status is not None:
            self._refs[k] = status.reference

    def _marker(self, ns: str, mid: int, mtype: int, stamp) -> Marker:
        m = Marker()
        conv.set_header(m.header, stamp)
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        m.pose.orientation.w = 1.0
        m.lifetime = Duration(sec=1)
        return m

    def _tick(self) -> None:
        stamp = self.get_clock().now().to_msg()
        out = MarkerArray()
        sc = self.scenario
        path = self._marker('leader_path', 0, Marker.LINE_STRIP, stamp)
        path.scale.x = 0.02
        path.color = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.8)
        span = np.linspace(self._s0 - 2.0, self._s0 + 10.0, 200)
        path.points = [point(p) for p in sc.leader.path.position(span)]
        out.markers.append(path)
        if self._leader is not None:
            lead = self._marker('leader', 0, Marker.CUBE, stamp)
            lead.pose.position = point(self._leader)
            lead.scale = Vector3(x=0.12, y=0.12, z=0.12)
            lead.color = ColorRGBA(r=0.1, g=0.1, b=0.1, a=1.0)
            out.markers.append(lead)
        for k in range(sc.size):
            if np.all(np.isfinite(self._refs[k])):
                ref = self._marker('references', int(self._ids[k]), Marker.SPHERE, stamp)
                ref.pose.position = point(self._refs[k])
                ref.scale = Vector3(x=0.06, y=0.06, z=0.06)
                ref.color = ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.9)
                out.markers.append(ref)
        graph = self._graph
        if graph is not None:
            (ids, pos, ranges), adj = graph
            ids = ids.tolist()
            at = {i: k for k, i in enumerate(ids)}
            _, labels = weak_components(adj)
            for k, robot_id in enumerate(ids):
                if not np.all(np.isfinite(pos[k])):
                    continue
                body = self._marker('robots', robot_id, Marker.SPHERE, stamp)
                body.pose.position = point(pos[k])
                body.scale = Vector3(x=0.15, y=0.15, z=0.15)
                body.color = component_colour(int(labels[k]))
                disk = self._marker('sensing_range', robot_id, Marker.CYLINDER, stamp)
                disk.pose.position = point(pos[k])
                diameter = 2.0 * float(ranges[k])
                disk.scale = Vector3(x=diameter, y=diameter, z=0.005)
                disk.color = component_colour(int(labels[k]), alpha=0.08)
                label = self._marker('labels', robot_id, Marker.TEXT_VIEW_FACING, stamp)
                label.pose.position = point(pos[k] + np.array([0.0, 0.0, 0.2]))
                label.scale.z = 0.15
                label.color = ColorRGBA(r=0.1, g=0.1, b=0.1, a=1.0)
                label.text = str(robot_id)
                out.markers.extend([body, disk, label])
            edges = self._marker('sensing_edges', 0, Marker.LINE_LIST, stamp)
            edges.scale.x = 0.015
            for a, b in zip(*np.nonzero(adj)):
                if np.all(np.isfinite(pos[a])) and np.all(np.isfinite(pos[b])):
                    # A line from i, stopping short of j, reads as a direction i -> j.
                    tip = pos[a] + 0.85 * (pos[b] - pos[a])
                    edges.points += [point(pos[a]), point(tip)]
                    colour = component_colour(int(labels[a]), alpha=0.9)
                    edges.colors += [colour, ColorRGBA(r=colour.r, g=colour.g, b=colour.b, a=0.2)]
            out.markers.append(edges)
            pairs = self._marker('formation_pairs', 0, Marker.LINE_LIST, stamp)
            pairs.scale.x = 0.005
            pairs.color = ColorRGBA(r=0.3, g=0.3, b=0.3, a=0.5)
            for i, j in sc.formation.active_pairs():
                a, b = at.get(int(self._ids[i])), at.get(int(self._ids[j]))
                if a is not None and b is not None and np.all(np.isfinite(pos[[a, b]])):
                    pairs.points += [point(pos[a]), point(pos[b])]
            out.markers.append(pairs)
        self._pub.publish(out)


main = main_for(MarkersNode, 'markers')
