"""Live visualisation: ``/formation/markers`` (visualization_msgs/MarkerArray) for RViz and Foxglove.

In the world frame: robots (spheres coloured by weak component), their references (small grey
spheres), sensing range disks (flat translucent cylinders of radius delta_i), directed sensing
edges i -> j (arrows coloured by weak component), formation pairs (thin lines), the leader
(a cube) and its path (a line strip sampled from the scenario's p0). Parameters: ``scenario_file``
and ``rate_hz`` (default 5 Hz). The Foxglove layout ``config/foxglove_layout.json`` shows it.
"""

from __future__ import annotations

import colorsys
import math

import numpy as np
from builtin_interfaces.msg import Duration
from formation_msgs.msg import LeaderState, RobotStatus, SensingGraph
from geometry_msgs.msg import Vector3
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from formation_core.scenario import load_scenario
from formation_core.sensing import weak_components
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.node_main import ConfigError, ParameterReader, main_for
from formation_ros.qos import STREAM_QOS

MARKERS = '/formation/markers'


def component_colour(label: int, alpha: float = 1.0) -> ColorRGBA:
    """A distinct colour per component label (golden-ratio hues)."""
    r, g, b = colorsys.hsv_to_rgb((0.6 + 0.618034 * label) % 1.0, 0.75, 0.9)
    return ColorRGBA(r=r, g=g, b=b, a=alpha)


class MarkersNode(Node):
    def __init__(self) -> None:
        super().__init__('markers')
        p = ParameterReader(self)
        scenario_file = p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: robots, ranges, path')
        rate = p.get('rate_hz', 5.0, 'marker publication rate [Hz]')
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f'rate_hz must be a finite number > 0, got {rate}')
        self.scenario = sc = load_scenario(scenario_file)
        self._ids = sc.ids
        self._index = {int(i): k for k, i in enumerate(self._ids)}
        self._graph: SensingGraph | None = None
        self._refs = np.full((sc.size, 3), np.nan)
        self._leader: np.ndarray | None = None
        self._s0 = sc.leader.s0_initial
        self._pub = self.create_publisher(MarkerArray, MARKERS, STREAM_QOS)
        self.create_subscription(SensingGraph, names.SENSING_GRAPH, self._on_graph, STREAM_QOS)
        self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, STREAM_QOS)
        for k, robot_id in enumerate(self._ids):
            self.create_subscription(RobotStatus, names.robot_topic(robot_id, names.STATUS),
                                     lambda msg, k=k: self._on_status(k, msg), STREAM_QOS)
        self.create_timer(1.0 / rate, self._tick)
        self.get_logger().info(f'markers for {sc.size} robots on {MARKERS} at {rate} Hz')

    def _on_graph(self, msg: SensingGraph) -> None:
        self._graph = msg

    def _on_leader(self, msg: LeaderState) -> None:
        try:
            self._s0, _, self._leader, _ = conv.leader_arrays(msg)
        except conv.BadMessage:
            pass

    def _on_status(self, k: int, msg: RobotStatus) -> None:
        ref = conv.from_point(msg.reference)
        if np.all(np.isfinite(ref)) and msg.robot_id == self._ids[k]:
            self._refs[k] = ref

    def _marker(self, ns: str, mid: int, mtype: int, stamp) -> Marker:
        m = Marker()
        m.header.frame_id = names.WORLD_FRAME
        m.header.stamp = stamp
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
        path.points = [conv.point(p) for p in sc.leader.path.position(span)]
        out.markers.append(path)
        if self._leader is not None:
            lead = self._marker('leader', 0, Marker.CUBE, stamp)
            lead.pose.position = conv.point(self._leader)
            lead.scale = Vector3(x=0.12, y=0.12, z=0.12)
            lead.color = ColorRGBA(r=0.1, g=0.1, b=0.1, a=1.0)
            out.markers.append(lead)
        for k in range(sc.size):
            if np.all(np.isfinite(self._refs[k])):
                ref = self._marker('references', int(self._ids[k]), Marker.SPHERE, stamp)
                ref.pose.position = conv.point(self._refs[k])
                ref.scale = Vector3(x=0.06, y=0.06, z=0.06)
                ref.color = ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.9)
                out.markers.append(ref)
        g = self._graph
        if g is not None and len(g.positions) == 3 * len(g.robot_ids):
            pos = np.asarray(g.positions, dtype=float).reshape(-1, 3)
            ids = [int(i) for i in g.robot_ids]
            at = {i: k for k, i in enumerate(ids)}
            adj = np.zeros((len(ids), len(ids)), dtype=bool)
            for i, j in zip(g.edge_from, g.edge_to):
                if int(i) in at and int(j) in at:
                    adj[at[int(i)], at[int(j)]] = True
            _, labels = weak_components(adj)
            for k, robot_id in enumerate(ids):
                if not np.all(np.isfinite(pos[k])):
                    continue
                body = self._marker('robots', robot_id, Marker.SPHERE, stamp)
                body.pose.position = conv.point(pos[k])
                body.scale = Vector3(x=0.15, y=0.15, z=0.15)
                body.color = component_colour(int(labels[k]))
                disk = self._marker('sensing_range', robot_id, Marker.CYLINDER, stamp)
                disk.pose.position = conv.point(pos[k])
                diameter = 2.0 * float(g.sensing_ranges[k])
                disk.scale = Vector3(x=diameter, y=diameter, z=0.005)
                disk.color = component_colour(int(labels[k]), alpha=0.08)
                label = self._marker('labels', robot_id, Marker.TEXT_VIEW_FACING, stamp)
                label.pose.position = conv.point(pos[k] + np.array([0.0, 0.0, 0.2]))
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
                    edges.points += [conv.point(pos[a]), conv.point(tip)]
                    colour = component_colour(int(labels[a]), alpha=0.9)
                    edges.colors += [colour, ColorRGBA(r=colour.r, g=colour.g, b=colour.b, a=0.2)]
            out.markers.append(edges)
            pairs = self._marker('formation_pairs', 0, Marker.LINE_LIST, stamp)
            pairs.scale.x = 0.005
            pairs.color = ColorRGBA(r=0.3, g=0.3, b=0.3, a=0.5)
            for i, j in sc.formation.active_pairs():
                a, b = at.get(int(self._ids[i])), at.get(int(self._ids[j]))
                if a is not None and b is not None and np.all(np.isfinite(pos[[a, b]])):
                    pairs.points += [conv.point(pos[a]), conv.point(pos[b])]
            out.markers.append(pairs)
        self._pub.publish(out)


main = main_for(MarkersNode, 'markers')
