"""What a robot drives, without ROS: a simulated plant, or an external base over odometry and cmd_vel.

:class:`SimulatedBase` is a plant of :mod:`formation_core.plants` (the batch simulator's); on wall
time it moves along the input of its last step until the instant it is read. :class:`ExternalBase`
is a mobile base with the conventions of ROS mobile robots: its pose comes in the odometry frame
(REP-105) and is turned into the world frame by a static offset; its command is a body-frame
velocity (REP-103: ``linear.x`` forward, ``linear.y`` left, ``angular.z`` counter-clockwise).
docs/design.md, "The robot agent node", has the conventions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation_core.agent import motion_heading
from formation_core.external_base import base_command, filtered_base_command, odom_to_world
from formation_core.plants import Unicycle
from formation_core.safety import BarrierStep, barrier_filter, motion_step, nominal_motion, plant_resteer
from formation_ros import conversions as conv

from .config import RobotAgentConfig


class Pose(NamedTuple):
    """Where the robot is: ``position`` (3,) [m; world], ``heading`` [rad; world], ``stamp`` (an
    external pose's own header stamp, or None: the tick's)."""

    position: np.ndarray
    heading: float
    stamp: object = None


class SimulatedBase:
    """The simulated plant of ``config`` (``plant_model`` other than ``external``)."""

    external = False

    def __init__(self, config: RobotAgentConfig) -> None:
        self.plant = config.plant()
        self._unicycle = isinstance(self.plant, Unicycle)
        self._max_elapsed = 2.0 / config.control_rate_hz
        self.heading = config.start_heading            # [rad; world]
        if config.resume_tick >= 0:                     # lock-step restart: the state of that tick, exactly
            self.state = np.array(config.resume_plant_state, dtype=float)
            self.heading = float(self.plant.heading(self.state)) if self._unicycle else float(config.resume_heading)
        elif self._unicycle:
            self.state = self.plant.initial_state(config.start_position, config.start_heading)
        else:
            self.state = self.plant.initial_state(conv.to3(config.start_position))
        self._ns: int | None = None                     # wall time: the instant self.state describes [ns]
        self._input = None                              # wall time: (reference (3,), velocity (3,)) tracked since
        self.barrier = config.barrier                   # the collision barrier, or None
        self._planar = config.initial_position.shape[0] == 2
        self._safe_step: BarrierStep | None = None      # wall time, with the barrier: the filtered motion
        self.barrier_step: BarrierStep | None = None    # what the barrier did in the last step
        self.infeasible_steps = config.resume_safety_infeasible_ticks   # steps the barrier found no safe command in

    def position(self) -> np.ndarray:
        """x_i (3,) [m; world] of the state."""
        return conv.to3(self.plant.position(self.state))

    def pose(self, now_ns: int | None = None) -> Pose:
        """The current pose (the state as it is; ``now_ns`` is unused, as for :class:`ExternalBase`)."""
        return Pose(self.position(), self.heading)

    def filtered_step(self, reference: np.ndarray, velocity: np.ndarray, dt: float, sensed: np.ndarray) -> BarrierStep:
        """With the barrier: the plant's motion over the next ``dt`` [s] (tracking ``reference`` (3,)
        moving at ``velocity`` (3,)), filtered on the sensed positions ``sensed (J, 3)`` [m; world];
        also kept as :attr:`barrier_step`."""
        state, reference, velocity = self.state[None], reference[None], velocity[None]
        position = self.plant.position(state)
        sensed = np.array(sensed, dtype=float).reshape(-1, 3)
        if self._planar:
            sensed[:, 2] = 0.0                          # as in the step: sensor noise off the plane is dropped
        self.barrier_step = barrier_filter(self.barrier, position, nominal_motion(self.plant, state, reference, velocity, dt),
                                           sensed[None, :, :position.shape[1]], np.ones((1, sensed.shape[0]), dtype=bool),
                                           plant_resteer(self.plant, state, dt))
        self.infeasible_steps += int(self.barrier_step.infeasible[0])
        return self.barrier_step

    def advance(self, position: np.ndarray, reference: np.ndarray, velocity: np.ndarray, dt: float,
                sensed: np.ndarray | None = None) -> None:
        """Lock-step: track ``reference`` (3,) with ``velocity`` (3,) as feed-forward for ``dt`` [s];
        ``position`` is x_i before the step (the heading rule of :func:`motion_heading`), ``sensed``
        ``(J, 3)`` the neighbours' positions the barrier keeps clear of."""
        if self.barrier is not None:
            self.state = motion_step(self.plant, self.state[None], self.filtered_step(reference, velocity, dt, sensed),
                                     dt)[0]
        else:
            self.state = self.plant.step(self.state, reference, velocity, dt)
        if self._unicycle:
            self.heading = float(self.plant.heading(self.state))
        else:
            self.heading = motion_heading(position, self.position(), self.heading, dt)

    def at(self, now_ns: int) -> tuple[object, float]:
        """Wall time: (state, heading [rad]) at ``now_ns``, moved from the instant the state describes
        along the input it tracks over the time passed (at most two periods)."""
        if self._ns is None or self._input is None or now_ns <= self._ns:
            return self.state, self.heading
        elapsed = min((now_ns - self._ns) * 1e-9, self._max_elapsed)
        reference, velocity = self._input
        if self._safe_step is not None:
            state = motion_step(self.plant, self.state[None], self._safe_step, elapsed)[0]
        else:
            state = self.plant.step(self.state, reference, velocity, elapsed)
        if self._unicycle:
            return state, float(self.plant.heading(state))
        before, after = self.position(), conv.to3(self.plant.position(state))
        return state, motion_heading(before, after, self.heading, elapsed)

    def pose_at(self, at_ns: int) -> Pose:
        """Wall time: the pose at ``at_ns`` (:meth:`at`), the state left as it is."""
        state, heading = self.at(at_ns)
        return Pose(conv.to3(self.plant.position(state)), heading)

    def move_to(self, now_ns: int) -> None:
        """Wall time: the state becomes the one at ``now_ns``."""
        self.state, self.heading = self.at(now_ns)
        self._ns = now_ns

    def track(self, position, heading, reference: np.ndarray, velocity: np.ndarray, dt: float,
              sensed: np.ndarray | None = None) -> None:
        """Wall time: follow ``reference`` (3,) moving at ``velocity`` (3,) from now on; with the barrier,
        at the velocity it lets through on the sensed positions ``sensed (J, 3)`` over the tick ``dt``."""
        self._input = (reference, velocity)
        if self.barrier is not None:
            self._safe_step = self.filtered_step(reference, velocity, dt, sensed)

    def hold(self) -> None:
        """Stand still: no input until the next step."""
        self._input = None
        self._safe_step = None


class ExternalBase:
    """A base whose pose comes from odometry or motion capture and which takes body-frame velocities."""

    external = True

    def __init__(self, config: RobotAgentConfig) -> None:
        self._config = config
        self._planar = config.initial_position.shape[0] == 2
        origin = conv.to3(config.odom_origin)
        self._origin = origin if not self._planar else np.array([origin[0], origin[1], 0.0])
        self._controller = config.external_controller()
        self.latest: Pose | None = None                 # the last pose taken [m, rad; world]
        self._received_ns: int | None = None            # when it came [ns; the node's clock]
        self.speed = 0.0                                # last commanded forward speed [m/s]
        self.barrier = config.barrier                   # the collision barrier on its commands, or None
        self.barrier_step: BarrierStep | None = None    # what the barrier did in the last command
        self.infeasible_steps = config.resume_safety_infeasible_ticks
        self.command: tuple[float, float, float, float] | None = None   # (linear x, y, z, angular z), to send
        self.state = None                               # no plant state: the base holds its own

    def position(self) -> np.ndarray:
        """The last pose's position (3,) [m; world] (lock-step: the pose of the tick)."""
        return self.latest.position

    @property
    def heading(self) -> float:
        return self.latest.heading

    def take_pose(self, received_ns: int, frame_id: str, stamp, stamp_is_zero: bool, position, quaternion) -> None:
        """A pose in ``odom_frame`` (``position`` (3,) [m], ``quaternion`` (x, y, z, w)), received at
        ``received_ns``; raises :class:`formation_ros.conversions.BadMessage` naming the rule."""
        if frame_id != self._config.odom_frame:
            raise conv.BadMessage(f'header.frame_id must be {self._config.odom_frame!r} (odom_frame), got {frame_id!r}')
        position = conv.check_finite('position', np.asarray(position, dtype=float))
        q = conv.check_finite('orientation', np.asarray(quaternion, dtype=float))
        world, heading = odom_to_world(position, q, self._origin, self._config.odom_yaw, self._planar)
        self.latest = Pose(world, heading, None if stamp_is_zero else stamp)
        self._received_ns = received_ns

    def age(self, now_ns: int) -> float:
        """Seconds since the last pose came (inf: none yet)."""
        return math.inf if self._received_ns is None else (now_ns - self._received_ns) * 1e-9

    def pose(self, now_ns: int) -> Pose | None:
        """The last pose if it is fresh (at most ``stale_timeout_s`` old) at ``now_ns``, else None."""
        return self.latest if self.age(now_ns) <= self._config.stale_timeout else None

    def move_to(self, now_ns: int) -> None:
        """Nothing to do: the base moves by itself."""

    def track(self, position: np.ndarray, heading: float, reference: np.ndarray, velocity: np.ndarray,
              dt: float, sensed: np.ndarray | None = None) -> None:
        """The body-frame command (:attr:`command`) that tracks ``reference`` (3,) moving at ``velocity``
        (3,) [m, m/s; world] from ``position`` (3,) and ``heading`` over ``dt`` [s]."""
        if self.barrier is not None and sensed is not None:
            self.command, self.speed, self.barrier_step = filtered_base_command(
                self._controller, self.barrier, position, heading, self.speed, reference, velocity, dt, sensed,
                self._planar)
            self.infeasible_steps += int(self.barrier_step.infeasible[0])
            return
        self.command, self.speed = base_command(self._controller, position, heading, self.speed, reference, velocity,
                                                dt, self._planar)

    def hold(self) -> None:
        """Stand still: a zero command."""
        self.speed = 0.0
        self.command = (0.0, 0.0, 0.0, 0.0)


def make_base(config: RobotAgentConfig) -> SimulatedBase | ExternalBase:
    """The base ``config`` asks for."""
    return ExternalBase(config) if config.external else SimulatedBase(config)
