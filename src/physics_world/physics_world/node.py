"""The physics world node: every robot's body in one MuJoCo world (:mod:`physics_world.world`).

Subscribes ``/robot_<id>/cmd_vel`` (geometry_msgs/Twist, the base's frame: REP-103) and publishes
``/robot_<id>/odom`` (nav_msgs/Odometry, REP-105: ``odom`` -> ``base_link``, the odom frame at the
robot's start pose), the interface of a real base or of Gazebo's diff-drive plugin, so the robots
run with their ``external`` plant unchanged; and ``/formation/world`` (formation_msgs/WorldStatus):
each control period's robot-robot contacts and saturated motors.

Parameters: ``scenario_file`` (a scenario with a ``world`` section) and ``clock_mode``.

* **Lock-step** (``clock_mode:=lockstep``): the world publishes the odometry of t_0 (again every
  0.5 s of wall time until the first step, so that a robot that matched late hears it), then for
  each tick k waits for one command from every robot (each robot sends one per tick, in order:
  reliable, keep last 1000), advances exactly one control period (``world.timestep`` steps) and
  publishes the odometry of t_(k+1), stamped with that tick, up to the run's last tick
  (``duration_s``). Two runs give the same bag.
* **Wall time**: a timer advances the world one control period every period, under each robot's
  latest command (a command older than ``command_timeout_s``, 0.5 s, is a stop: a base's
  watchdog), and stamps the odometry with the node's clock.

A command that is not finite is dropped and counted (the log says which field).
"""

from __future__ import annotations

import math
import time
from collections import deque

from formation_msgs.msg import WorldStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.scenario import ScenarioError, load_scenario
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.config import ConfigError
from formation_ros.lockstep import Ticks
from formation_ros.node_main import DropCounter, ParameterReader, main_for
from formation_ros.qos import input_qos, stream_qos

from .plant import world_of

ODOM = 'odom'              # nav_msgs/Odometry, relative to the robot's namespace
CMD_VEL = 'cmd_vel'        # geometry_msgs/Twist
ODOM_FRAME, BASE_FRAME = 'odom', 'base_link'
COMMAND_TIMEOUT_S = 0.5


class PhysicsWorldNode(Node):
    """The physics world (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('physics_world', **kwargs)
        p = ParameterReader(self)
        scenario_file = p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML with a world section')
        self._clock_mode = p.get('clock_mode', 'wall', "'wall' (real time) or 'lockstep' (one period per tick)")
        duration = p.get('duration_s', 0.0, "lockstep: the run's length [s]; the world stops at its last tick "
                         '(0: never)', low=0.0)
        if self._clock_mode not in ('wall', 'lockstep'):
            raise ConfigError(f"clock_mode must be 'wall' or 'lockstep', got {self._clock_mode!r}")
        try:
            self.scenario = sc = load_scenario(scenario_file)
        except ScenarioError as exc:
            raise ConfigError(f'scenario_file: {exc}') from None
        if sc.world is None:
            raise ConfigError(f'scenario_file: {scenario_file} has no world section (config/README.md, "world")')
        self.world = world_of(sc)
        self._ids = [int(i) for i in sc.ids]
        self.drops = DropCounter(self)
        qos, inputs = stream_qos(self._clock_mode), input_qos(self._clock_mode)
        self._odom_pubs = {i: self.create_publisher(Odometry, names.robot_topic(i, ODOM), qos) for i in self._ids}
        self._status_pub = self.create_publisher(WorldStatus, names.WORLD_STATUS, qos)
        self._odom = Odometry()
        self._odom.header.frame_id, self._odom.child_frame_id = ODOM_FRAME, BASE_FRAME
        self._lockstep = self._clock_mode == 'lockstep'
        self._commands: dict[int, deque] = {i: deque() for i in self._ids}      # lock-step: each tick's, in order
        self._awaited = set(self._ids)                                          # lock-step: robots with none queued
        self._latest: dict[int, tuple[float, tuple]] = {}                       # wall time: (received [s], twist)
        for i in self._ids:
            self.create_subscription(Twist, names.robot_topic(i, CMD_VEL), lambda msg, i=i: self._on_command(i, msg),
                                     inputs)
        hz = sc.rates.control_hz
        if self._lockstep:
            self._ticks = Ticks(hz)
            self._k = 0
            self._last_tick = round(duration * hz) if duration > 0 else math.inf
            self._publish_odometry(self._ticks.stamp(0))
            self._hello = self.create_timer(0.5, self._announce, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_timer(1.0 / hz, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        spec = sc.world
        self.get_logger().info(
            f'{len(self._ids)} bodies ({", ".join(f"{i}: {spec.base_of(i)}" for i in self._ids)}) in a MuJoCo world, '
            f'{spec.steps_per_tick(hz)} steps of {spec.timestep:g} s per control period, '
            + ('lock-step ticks' if self._lockstep else 'real time'))

    def _on_command(self, robot_id: int, msg: Twist) -> None:
        twist = (msg.linear.x, msg.linear.y, msg.angular.z)
        for name, value in zip(('linear.x', 'linear.y', 'angular.z'), twist):
            if not math.isfinite(value):
                self.drops(f'cmd_vel of robot {robot_id}', conv.BadMessage(f'{name} must be finite, got {value}'))
                return
        if not self._lockstep:
            self._latest[robot_id] = (time.monotonic(), twist)
            return
        queue = self._commands[robot_id]
        queue.append(twist)
        self._awaited.discard(robot_id)
        while not self._awaited and self._k < self._last_tick:
            for i in self._ids:
                queue = self._commands[i]
                self.world.command(i, *queue.popleft())
                if not queue:
                    self._awaited.add(i)
            self._k += 1
            self._advance(self._ticks.stamp(self._k))

    def _announce(self) -> None:
        if self._k > 0:
            self._hello.cancel()
        else:
            self._publish_odometry(self._ticks.stamp(0))

    def _on_timer(self) -> None:
        now = time.monotonic()
        for i in self._ids:
            received, twist = self._latest.get(i, (-math.inf, (0.0, 0.0, 0.0)))
            self.world.command(i, *(twist if now - received <= COMMAND_TIMEOUT_S else (0.0, 0.0, 0.0)))
        self._advance(self.get_clock().now().to_msg())

    def _advance(self, stamp) -> None:
        report = self.world.advance()
        self._publish_odometry(stamp)
        status = WorldStatus()
        conv.set_header(status.header, stamp)
        pairs = sorted(report.contacts)
        status.contact_first = [a for a, _ in pairs]
        status.contact_second = [b for _, b in pairs]
        status.saturated_ids = sorted(report.saturated)
        self._status_pub.publish(status)

    def _publish_odometry(self, stamp) -> None:
        msg = self._odom
        msg.header.stamp = stamp
        pose, twist = msg.pose.pose, msg.twist.twist
        positions, quaternions, linears, omegas = (a.tolist() for a in self.world.odometries())
        for k, body in enumerate(self.world.bodies):
            pose.position.x, pose.position.y, pose.position.z = positions[k]
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = quaternions[k]
            twist.linear.x, twist.linear.y, twist.linear.z = linears[k]
            twist.angular.z = omegas[k]
            self._odom_pubs[body.robot_id].publish(msg)


main = main_for(PhysicsWorldNode, 'physics_world')
