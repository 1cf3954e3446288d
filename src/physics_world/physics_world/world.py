"""The robots' bodies in one MuJoCo world, without ROS: a body-frame Twist in, odometry out.

One model holds every robot of a scenario (:class:`formation_core.world.WorldSpec`):

* **diff_drive**: a chassis box on a free joint, two driven wheels (hinges about the body's y axis,
  each with a velocity servo whose torque and speed are limited: ``wheels.max_torque``,
  ``wheels.max_speed``) and a frictionless caster sphere behind, on a floor with friction. A Twist
  ``(v, omega)`` sets the wheel speeds ``(v -/+ omega b / 2) / r`` (both scaled down together when
  one would exceed its limit, so the turn's curvature is kept).
* **holonomic**: a chassis box driven in world x, y and yaw by velocity servos with force and torque
  limits, held at the diff-drive chassis's height (so the two kinds can touch); the body-frame
  Twist is turned into the world frame at every physics step.

:meth:`World.advance` runs a whole number of physics steps (one control period) and returns what
happened in them: the robot pairs whose bodies touched (any geom of one robot against any of
another) and the robots whose motors were at their limit. :meth:`World.odometry` is REP-105's
odom -> base_link: the pose in the robot's odom frame (its start pose) and the body-frame twist,
from the simulator's state (as Gazebo's diff-drive plugin reports it with a world odometry source).

MuJoCo is deterministic: the same model, commands and step count give the same state, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from formation_core.world import WorldSpec

#: The caster's radius as a fraction of the wheels'.
CASTER_FRACTION = 0.5


@dataclass(frozen=True)
class Body:
    """One robot's body: its id, its base (``'diff_drive'`` or ``'holonomic'``), and its start pose
    (the origin of its odom frame): ``position`` (2,) [m; world], ``heading`` [rad]."""

    robot_id: int
    base: str
    position: tuple[float, float]
    heading: float


@dataclass
class TickReport:
    """What happened in one :meth:`World.advance`: ``contacts`` the robot id pairs ``(i, j)``, i < j,
    whose bodies touched in any of its physics steps; ``saturated`` the robots with a motor at its
    torque (or force) limit in any of them."""

    contacts: set[tuple[int, int]]
    saturated: set[int]


def model_xml(spec: WorldSpec, bodies: list[Body]) -> str:
    """The MJCF text of the world."""
    c, w, h = spec.chassis, spec.wheels, spec.holonomic
    z = w.radius                                  # the chassis centre at the wheels' axle height
    caster = CASTER_FRACTION * w.radius
    parts, actuators = [], []
    for b in bodies:
        n = f'robot_{b.robot_id}'
        x, y = b.position
        yaw = f'{math.degrees(b.heading)!r}'
        box = f'<geom name="{n}_chassis" type="box" size="{c.half_length!r} {c.half_width!r} {c.half_height!r}" ' \
              f'mass="{c.mass!r}" rgba="0.2 0.4 0.8 1"/>'
        if b.base == 'diff_drive':
            wheel = ('<body name="{n}_{side}" pos="0 {y!r} 0"><joint name="{n}_{side}" type="hinge" axis="0 1 0"/>'
                     '<geom name="{n}_{side}" type="cylinder" size="{r!r} {hw!r}" euler="90 0 0" mass="{m!r}" '
                     'friction="{f!r} 0.005 0.0001" rgba="0.1 0.1 0.1 1"/></body>')
            parts.append(
                f'<body name="{n}" pos="{x!r} {y!r} {z!r}" euler="0 0 {yaw}"><freejoint name="{n}"/>{box}'
                + wheel.format(n=n, side='left', y=w.separation / 2.0, r=w.radius, hw=w.width / 2.0, m=w.mass,
                               f=w.friction)
                + wheel.format(n=n, side='right', y=-w.separation / 2.0, r=w.radius, hw=w.width / 2.0, m=w.mass,
                               f=w.friction)
                + f'<geom name="{n}_caster" type="sphere" size="{caster!r}" pos="{-0.8 * c.half_length!r} 0 '
                  f'{caster - z!r}" mass="0.01" priority="1" condim="1" rgba="0.5 0.5 0.5 1"/></body>')
            for side in ('left', 'right'):
                actuators.append(f'<velocity name="{n}_{side}" joint="{n}_{side}" kv="{w.gain!r}" ctrllimited="true" '
                                 f'ctrlrange="{-w.max_speed!r} {w.max_speed!r}" forcelimited="true" '
                                 f'forcerange="{-w.max_torque!r} {w.max_torque!r}"/>')
        else:
            parts.append(
                f'<body name="{n}" pos="{x!r} {y!r} {z!r}">'
                f'<joint name="{n}_x" type="slide" axis="1 0 0"/><joint name="{n}_y" type="slide" axis="0 1 0"/>'
                f'<joint name="{n}_yaw" type="hinge" axis="0 0 1" ref="0"/>'
                f'<body name="{n}_frame" euler="0 0 {yaw}">{box}</body></body>')
            for axis, gain, limit in (('x', h.gain, h.max_force), ('y', h.gain, h.max_force),
                                      ('yaw', h.yaw_gain, h.max_torque)):
                actuators.append(f'<velocity name="{n}_{axis}" joint="{n}_{axis}" kv="{gain!r}" forcelimited="true" '
                                 f'forcerange="{-limit!r} {limit!r}"/>')
    return (f'<mujoco model="formation_world"><option timestep="{spec.timestep!r}" integrator="implicitfast"/>'
            '<worldbody><light pos="0 0 5" dir="0 0 -1"/>'
            f'<geom name="floor" type="plane" size="0 0 0.05" friction="{spec.floor_friction!r} 0.005 0.0001"/>'
            + ''.join(parts) + '</worldbody><actuator>' + ''.join(actuators) + '</actuator></mujoco>')


class World:
    """The MuJoCo world of ``bodies`` (:class:`Body`), stepped ``steps_per_advance`` physics steps at a time."""

    def __init__(self, spec: WorldSpec, bodies: list[Body], steps_per_advance: int) -> None:
        if steps_per_advance < 1:
            raise ValueError(f'steps_per_advance must be >= 1, got {steps_per_advance}')
        self.spec, self.bodies, self.steps = spec, list(bodies), int(steps_per_advance)
        self.model = mujoco.MjModel.from_xml_string(model_xml(spec, self.bodies))
        self.data = mujoco.MjData(self.model)
        self._by_id = {b.robot_id: k for k, b in enumerate(self.bodies)}
        m, d = self.model, self.data
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)     # noqa: E731
        self._body = [name(mujoco.mjtObj.mjOBJ_BODY, f'robot_{b.robot_id}') for b in self.bodies]
        self._twist = np.zeros((len(self.bodies), 3))            # (v_x, v_y, omega) body frame
        self._act: list[list[int]] = []
        self._dof: list[list[int]] = []                          # holonomic: the x, y, yaw dofs
        for b in self.bodies:
            n = f'robot_{b.robot_id}'
            axes = ('left', 'right') if b.base == 'diff_drive' else ('x', 'y', 'yaw')
            self._act.append([name(mujoco.mjtObj.mjOBJ_ACTUATOR, f'{n}_{a}') for a in axes])
            if b.base == 'holonomic':
                self._dof.append([m.jnt_dofadr[name(mujoco.mjtObj.mjOBJ_JOINT, f'{n}_{a}')] for a in axes])
            else:
                self._dof.append([])
        # Which robot each geom belongs to (-1: the floor), for the contacts between robots.
        root = m.body_rootid
        robot_of_body = np.full(m.nbody, -1, dtype=np.int64)
        for b, body in zip(self.bodies, self._body):
            robot_of_body[root == body] = b.robot_id
        self._robot_of_geom = robot_of_body[m.geom_bodyid]
        self._robot_of_actuator = np.zeros(m.nu, dtype=np.int64)
        self._actuator_limit = np.zeros(m.nu)
        for b, acts in zip(self.bodies, self._act):
            self._robot_of_actuator[acts] = b.robot_id
        self._actuator_limit[:] = m.actuator_forcerange[:, 1]
        diff = [k for k, b in enumerate(self.bodies) if b.base == 'diff_drive']
        holo = [k for k, b in enumerate(self.bodies) if b.base == 'holonomic']
        self._diff = np.array(diff, dtype=np.int64)
        self._diff_act = np.array([self._act[k] for k in diff], dtype=np.int64).reshape(-1, 2)
        self._holo = np.array(holo, dtype=np.int64)
        self._holo_act = np.array([self._act[k] for k in holo], dtype=np.int64).reshape(-1, 3)
        self._holo_yaw = np.array([m.jnt_qposadr[m.dof_jntid[self._dof[k][2]]] for k in holo], dtype=np.int64)
        self._holo_heading = np.array([self.bodies[k].heading for k in holo])
        mujoco.mj_forward(m, d)

    @property
    def time(self) -> float:
        """The world's time [s]."""
        return float(self.data.time)

    def command(self, robot_id: int, linear_x: float, linear_y: float, angular_z: float) -> None:
        """Robot ``robot_id``'s body-frame command until the next one (a diff-drive base ignores ``linear_y``)."""
        self._twist[self._by_id[robot_id]] = (linear_x, linear_y, angular_z)

    def _wheel_controls(self) -> None:
        """The diff-drive wheel speeds of the commands (constant over an advance)."""
        w = self.spec.wheels
        v, omega = self._twist[self._diff, 0], self._twist[self._diff, 2]
        left = (v - omega * w.separation / 2.0) / w.radius
        right = (v + omega * w.separation / 2.0) / w.radius
        scale = np.maximum(1.0, np.maximum(np.abs(left), np.abs(right)) / w.max_speed)
        self.data.ctrl[self._diff_act[:, 0]] = left / scale
        self.data.ctrl[self._diff_act[:, 1]] = right / scale

    def _holonomic_controls(self) -> None:
        """The holonomic bases' world-frame velocities of their body-frame commands, at their heading now."""
        yaw = self._holo_heading + self.data.qpos[self._holo_yaw]
        c, s = np.cos(yaw), np.sin(yaw)
        v, vy = self._twist[self._holo, 0], self._twist[self._holo, 1]
        ctrl = self.data.ctrl
        ctrl[self._holo_act[:, 0]], ctrl[self._holo_act[:, 1]] = c * v - s * vy, s * v + c * vy
        ctrl[self._holo_act[:, 2]] = self._twist[self._holo, 2]

    def advance(self) -> TickReport:
        """Run one control period (``steps_per_advance`` physics steps) under the current commands."""
        m, d = self.model, self.data
        touching: list[np.ndarray] = []
        at_limit = np.zeros(m.nu, dtype=bool)
        self._wheel_controls()
        for _ in range(self.steps):
            if self._holo.size:
                self._holonomic_controls()
            mujoco.mj_step(m, d)
            if d.ncon:
                robots = self._robot_of_geom[d.contact.geom[:d.ncon]]
                between = (robots[:, 0] >= 0) & (robots[:, 1] >= 0) & (robots[:, 0] != robots[:, 1])
                if between.any():
                    touching.append(np.sort(robots[between], axis=1))
            at_limit |= np.abs(d.actuator_force) >= self._actuator_limit * (1.0 - 1e-9)
        contacts = set() if not touching else {(int(a), int(b)) for a, b in np.unique(np.concatenate(touching), axis=0)}
        return TickReport(contacts, {int(i) for i in np.unique(self._robot_of_actuator[at_limit])})

    def pose(self, robot_id: int) -> tuple[np.ndarray, float]:
        """Robot ``robot_id``'s body: its position (2,) [m; world] and heading [rad]."""
        k = self._by_id[robot_id]
        b = self.bodies[k]
        if b.base == 'holonomic':
            q = self.data.qpos[[self.model.jnt_qposadr[self.model.dof_jntid[i]] for i in self._dof[k]]]
            return np.array([b.position[0] + q[0], b.position[1] + q[1]]), math.remainder(b.heading + q[2], 2 * math.pi)
        xpos, xquat = self.data.xpos[self._body[k]], self.data.xquat[self._body[k]]
        w, x, y, z = xquat
        return np.array(xpos[:2]), math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

    def heading(self, robot_id: int) -> float:
        return self.pose(robot_id)[1]

    def velocity(self, robot_id: int) -> tuple[np.ndarray, float]:
        """Robot ``robot_id``'s body-frame linear velocity (2,) [m/s] and yaw rate [rad/s]."""
        k = self._by_id[robot_id]
        b = self.bodies[k]
        yaw = self.heading(robot_id)
        if b.base == 'holonomic':
            vx, vy, omega = self.data.qvel[self._dof[k]]
        else:
            vel = np.zeros(6)
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self._body[k], vel, 0)
            omega, (vx, vy) = vel[2], vel[3:5]                   # world-aligned: angular, then linear
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * vx + s * vy, -s * vx + c * vy]), float(omega)

    def odometry(self, robot_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """REP-105 odom -> base_link of robot ``robot_id``: ``(position (3,) [m; odom], quaternion
        (x, y, z, w), body-frame linear velocity (3,) [m/s], yaw rate [rad/s])``; the odom frame is
        the robot's start pose."""
        b = self.bodies[self._by_id[robot_id]]
        position, yaw = self.pose(robot_id)
        c, s = math.cos(b.heading), math.sin(b.heading)
        dx, dy = position[0] - b.position[0], position[1] - b.position[1]
        local_yaw = math.remainder(yaw - b.heading, 2.0 * math.pi)
        linear, omega = self.velocity(robot_id)
        return (np.array([c * dx + s * dy, -s * dx + c * dy, 0.0]),
                np.array([0.0, 0.0, math.sin(local_yaw / 2.0), math.cos(local_yaw / 2.0)]),
                np.array([linear[0], linear[1], 0.0]), omega)
