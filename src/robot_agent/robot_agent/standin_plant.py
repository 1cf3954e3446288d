"""A stand-in mobile robot: integrates ``cmd_vel`` and publishes ``odom``, like a TurtleBot or a Gazebo model.

Subscribes ``cmd_vel`` (geometry_msgs/Twist, body frame ``base_link``: ``linear.x`` forward
speed, ``linear.y`` lateral speed for a holonomic base, ``angular.z`` yaw rate) and publishes
``odom`` (nav_msgs/Odometry, ``frame_id`` = ``odom_frame``, ``child_frame_id`` = ``base_frame``,
REP-105) at ``rate_hz``. Drive ``kinematics``: ``'unicycle'`` (differential drive: lateral speed
ignored) or ``'holonomic'``. Speeds are limited to ``max_speed_mps`` and ``max_turn_rate_radps``;
a command older than ``command_timeout_s`` stops the robot (as real bases do).
"""

from __future__ import annotations

import math

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from formation_ros.messages import quaternion_from_yaw
from formation_ros.node_main import ParameterReader, main_for
from formation_ros.qos import COMMAND_QOS, STREAM_QOS

from .config import StandinConfig


def read_config(p: ParameterReader) -> StandinConfig:
    """Declare the stand-in's parameters and build its config."""
    return StandinConfig(
        initial_pose=p.get('initial_pose', [0.0, 0.0, 0.0], 'x [m], y [m], yaw [rad] in the odom frame'),
        kinematics=p.get('kinematics', 'unicycle', "'unicycle' or 'holonomic'"),
        rate_hz=p.get('rate_hz', 50.0, 'integration and odometry rate [Hz]', low=0.0),
        max_speed_mps=p.get('max_speed_mps', 1.0, 'speed limit [m/s]', low=0.0),
        max_turn_rate_radps=p.get('max_turn_rate_radps', 3.0, 'yaw rate limit [rad/s]', low=0.0),
        command_timeout_s=p.get('command_timeout_s', 0.5, 'stop when the last cmd_vel is older [s]', low=0.0),
        odom_frame=p.get('odom_frame', 'odom', 'frame of the odometry (REP-105)'),
        base_frame=p.get('base_frame', 'base_link', 'child frame of the odometry (REP-105)'),
    )


class StandinPlantNode(Node):
    """A simulated base (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('standin_plant', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        start, rate = cfg.initial_pose, cfg.rate_hz
        self._kinematics, self._vmax, self._wmax = cfg.kinematics, cfg.max_speed_mps, cfg.max_turn_rate_radps
        self._timeout, self._odom_frame, self._base_frame = cfg.command_timeout_s, cfg.odom_frame, cfg.base_frame
        self._x, self._y, self._yaw = (float(v) for v in start)
        self._cmd = Twist()
        self._cmd_time = None
        self._last = None
        self._pub = self.create_publisher(Odometry, 'odom', STREAM_QOS)
        self.create_subscription(Twist, 'cmd_vel', self._on_cmd, COMMAND_QOS)
        self.create_timer(1.0 / rate, self._tick)
        self.get_logger().info(f'{self._kinematics} stand-in at {list(start)} in {self._odom_frame}, {rate} Hz')

    def _on_cmd(self, msg: Twist) -> None:
        values = (msg.linear.x, msg.linear.y, msg.angular.z)
        if all(math.isfinite(v) for v in values):
            self._cmd, self._cmd_time = msg, self.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        dt = 0.0 if self._last is None else t - self._last
        self._last = t
        fresh = self._cmd_time is not None and t - self._cmd_time <= self._timeout
        vx = self._cmd.linear.x if fresh else 0.0
        vy = self._cmd.linear.y if fresh and self._kinematics == 'holonomic' else 0.0
        w = max(-self._wmax, min(self._wmax, self._cmd.angular.z)) if fresh else 0.0
        speed = math.hypot(vx, vy)
        if speed > self._vmax:
            vx, vy = vx * self._vmax / speed, vy * self._vmax / speed
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        self._x += dt * (c * vx - s * vy)
        self._y += dt * (s * vx + c * vy)
        self._yaw += dt * w
        odom = Odometry()
        odom.header.stamp = now.to_msg()
        odom.header.frame_id = self._odom_frame
        odom.child_frame_id = self._base_frame
        odom.pose.pose.position.x, odom.pose.pose.position.y = self._x, self._y
        odom.pose.pose.orientation = quaternion_from_yaw(self._yaw)
        odom.twist.twist.linear.x, odom.twist.twist.linear.y, odom.twist.twist.angular.z = vx, vy, w
        self._pub.publish(odom)


main = main_for(StandinPlantNode, 'standin_plant')
