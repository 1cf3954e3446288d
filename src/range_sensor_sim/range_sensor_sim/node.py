"""The range-limited sensor simulator (Section 3's thresholding model).

Subscribes to every robot's true pose ``/robot_<id>/pose`` and, every tick, publishes to each
robot ``/robot_<id>/neighbours`` the robots within its range (``|x_i - x_j| <= delta_i``, the
observer's own range, so sensing is asymmetric), an empty set included, and the whole sensing
digraph on ``/formation/sensing_graph``. Distances are computed once per tick for all pairs with
numpy (:meth:`formation_core.sensor_models.SensorModel.sense`). A robot whose pose is older than
``stale_timeout_s`` (or never received) is neither sensed nor given neighbours. Poses that are
not finite or not in the world frame are dropped and counted.

Imperfect sensing (all optional; the defaults are the paper's ideal threshold), by
:class:`formation_core.sensor_models.SensorModel` with a seeded generator (``seed``):
``noise_std_m`` + ``noise_std_per_m`` * range Gaussian noise per axis, a detection probability
falling linearly from ``detection_p_near`` to ``detection_p_far`` at delta_i, a field of view
``fov_rad`` around each robot's heading (the yaw of its pose), and a latency ``latency_s`` (the
world is sensed as it was that long ago). The published sensing graph is what was detected.
"""

from __future__ import annotations

import math

import numpy as np
from formation_msgs.msg import NeighbourSet, SensingGraph
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.sensor_models import DelayLine, SensorModel
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.node_main import ConfigError, ParameterReader, main_for
from formation_ros.qos import STREAM_QOS


class RangeSensorSimNode(Node):
    def __init__(self) -> None:
        super().__init__('range_sensor_sim')
        p = ParameterReader(self)
        T = Parameter.Type
        ids = p.get('robot_ids', T.INTEGER_ARRAY, 'ids of the robots to sense')
        ranges = p.get('sensing_ranges_m', T.DOUBLE_ARRAY, 'delta_i per robot, in robot_ids order [m]')
        rate = p.get('rate_hz', 20.0, 'sensing rate [Hz]')
        self._stale = p.get('stale_timeout_s', 1.0, 'poses older than this are not sensed [s]')
        model = dict(
            noise_std=p.get('noise_std_m', 0.0, 'position noise std per axis at zero range [m]'),
            noise_std_per_m=p.get('noise_std_per_m', 0.0, 'additional noise std per metre of range [m/m]'),
            p_near=p.get('detection_p_near', 1.0, 'detection probability at zero range [1]'),
            p_far=p.get('detection_p_far', 1.0, 'detection probability at the sensing range [1]'),
            fov=p.get('fov_rad', 2.0 * math.pi, 'field of view around the heading [rad]'),
            latency=p.get('latency_s', 0.0, 'the world is sensed as it was this long ago [s]'),
        )
        seed = p.get('seed', 0, 'seed of the sensor noise and detection draws')
        try:
            self._model = SensorModel(**model)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        self._rng = np.random.default_rng(seed)
        if not ids or len(set(ids)) != len(ids) or min(ids) < 0:
            raise ConfigError(f'robot_ids must be distinct ids >= 0, at least one, got {ids}')
        if len(ranges) != len(ids) or not all(math.isfinite(r) and r > 0 for r in ranges):
            raise ConfigError(f'sensing_ranges_m must hold one finite range > 0 per robot id ({len(ids)}), got {ranges}')
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f'rate_hz must be a finite number > 0, got {rate}')
        if not (math.isfinite(self._stale) and self._stale > 0):
            raise ConfigError(f'stale_timeout_s must be a finite number > 0, got {self._stale}')
        order = np.argsort(ids)
        self._ids = np.asarray(ids, dtype=np.int64)[order]
        self._ranges = np.asarray(ranges, dtype=float)[order]
        m = len(self._ids)
        self._positions = np.full((m, 3), np.nan)     # latest pose per robot [m; world]
        self._stamps = np.full(m, -np.inf)            # receive time [s]
        self._headings = np.zeros(m)                  # yaw of each pose [rad; world]
        self._history = DelayLine(self._model.latency)
        self._pose_stamps = np.zeros(m)               # each pose's own header stamp [s]
        self._dropped = 0
        self._pubs = []
        for k, robot_id in enumerate(self._ids):
            self.create_subscription(PoseStamped, names.robot_topic(robot_id, names.POSE),
                                     lambda msg, k=k: self._on_pose(k, msg), STREAM_QOS)
            self._pubs.append(self.create_publisher(NeighbourSet, names.robot_topic(robot_id, names.NEIGHBOURS),
                                                    STREAM_QOS))
        self._graph_pub = self.create_publisher(SensingGraph, names.SENSING_GRAPH, STREAM_QOS)
        self.create_timer(1.0 / rate, self._tick)
        self.get_logger().info(f'sensing {m} robots {self._ids.tolist()} with ranges {self._ranges.tolist()} m '
                               f'at {rate} Hz; ' + ('ideal threshold' if self._model.ideal else f'{self._model}'))

    def _on_pose(self, k: int, msg: PoseStamped) -> None:
        try:
            self._positions[k] = conv.pose_position(msg)
            self._pose_stamps[k] = conv.stamp_seconds(msg.header.stamp)
            self._headings[k] = conv.yaw(msg.pose.orientation)
        except conv.BadMessage as exc:
            self._dropped += 1
            self.get_logger().warn(f'dropped pose of robot {self._ids[k]} ({self._dropped} so far): {exc}',
                                   throttle_duration_sec=5.0)
            return
        self._stamps[k] = self.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        fresh = (t - self._stamps) <= self._stale
        self._history.push(t, (self._positions.copy(), self._pose_stamps.copy(), self._headings.copy(), fresh))
        positions, pose_stamps, headings, fresh = self._history.delayed(t)
        known = np.where(fresh[:, None], positions, np.nan)
        adj, sensed = self._model.sense(known, self._ranges, self._rng, headings)
        adj &= fresh[:, None] & fresh[None, :]
        dist = np.linalg.norm(sensed - positions[:, None, :], axis=2)   # measured ranges [m]
        stamp = now.to_msg()
        for k, pub in enumerate(self._pubs):
            cols = np.flatnonzero(adj[k])
            msg = NeighbourSet()
            msg.header.stamp = stamp
            msg.header.frame_id = names.WORLD_FRAME
            msg.robot_id = int(self._ids[k])
            msg.sensing_range = float(self._ranges[k])
            msg.ids = self._ids[cols].astype(np.uint32).tolist()
            msg.positions = sensed[k, cols].reshape(-1).tolist()
            msg.distances = dist[k, cols].tolist()
            msg.stamps = pose_stamps[cols].tolist()
            pub.publish(msg)
        src, dst = np.nonzero(adj)
        graph = SensingGraph()
        graph.header.stamp = stamp
        graph.header.frame_id = names.WORLD_FRAME
        graph.robot_ids = self._ids.astype(np.uint32).tolist()
        graph.sensing_ranges = self._ranges.tolist()
        graph.positions = known.reshape(-1).tolist()
        graph.edge_from = self._ids[src].astype(np.uint32).tolist()
        graph.edge_to = self._ids[dst].astype(np.uint32).tolist()
        self._graph_pub.publish(graph)


main = main_for(RangeSensorSimNode, 'range_sensor_sim')
