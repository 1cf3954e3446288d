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
        for b, acts in zip(self.bodies, self._act):
            self._robot_of_actuator[acts] = b.robot_id
        self._actuator_limit = m.actuator_forcerange[:, 1].copy()     # each motor's torque (or force) limit
        diff = [k for k, b in enumerate(self.bodies) if b.base == 'diff_drive']
        holo = [k for k, b in enumerate(self.bodies) if b.base == 'holonomic']
        self._diff = np.array(diff, dtype=np.int64)
        self._diff_act = np.array([self._act[k] for k in diff], dtype=np.int64).reshape(-1, 2)
        self._holo = np.array(holo, dtype=np.int64)
        self._holo_act = np.array([self._act[k] for k in holo], dtype=np.int64).reshape(-1, 3)
        self._holo_heading = np.array([self.bodies[k].heading for k in holo])
        self._holo_start = np.array([self.bodies[k].position for k in holo], dtype=float).reshape(-1, 2)
        self._holo_dofs = np.array([self._dof[k] for k in holo], dtype=np.int64).reshape(-1, 3)
        self._holo_qpos = m.jnt_qposadr[m.dof_jntid[self._holo_dofs]].reshape(-1, 3)
        free = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f'robot_{self.bodies[k].robot_id}') for k in diff]
        self._free_qpos = np.array([m.jnt_qposadr[j] for j in free], dtype=np.int64)
        self._free_dof = np.array([m.jnt_dofadr[j] for j in free], dtype=np.int64)
        self._start = np.array([b.position for b in self.bodies], dtype=float).reshape(-1, 2)
        self._start_heading = np.array([b.heading for b in self.bodies], dtype=float)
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
        yaw = self._holo_heading + self.data.qpos[self._holo_qpos[:, 2]]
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

    def states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every body at once, in :attr:`bodies` order: ``(position (m, 2) [m; world], heading (m,)
        [rad], body-frame linear velocity (m, 2) [m/s], yaw rate (m,) [rad/s])``."""
        q, v = self.data.qpos, self.data.qvel
        m = len(self.bodies)
        position, heading = np.empty((m, 2)), np.empty(m)
        world_velocity, omega = np.empty((m, 2)), np.empty(m)
        if self._diff.size:                     # a free joint: x y z, then the quaternion w x y z
            qa, da = self._free_qpos, self._free_dof
            position[self._diff] = q[qa[:, None] + np.arange(2)]
            w, x, y, z = (q[qa + 3 + i] for i in range(4))
            heading[self._diff] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            world_velocity[self._diff] = v[da[:, None] + np.arange(2)]
            omega[self._diff] = v[da + 5]       # the angular velocity (body frame) about z
        if self._holo.size:                     # slide x, slide y, hinge yaw from the start pose
            qa, da = self._holo_qpos, self._holo_dofs
            position[self._holo] = self._holo_start + q[qa[:, :2]]
            heading[self._holo] = np.remainder(self._holo_heading + q[qa[:, 2]] + np.pi, 2.0 * np.pi) - np.pi
            world_velocity[self._holo] = v[da[:, :2]]
            omega[self._holo] = v[da[:, 2]]
        c, s = np.cos(heading), np.sin(heading)
        linear = np.column_stack([c * world_velocity[:, 0] + s * world_velocity[:, 1],
                                  -s * world_velocity[:, 0] + c * world_velocity[:, 1]])
        return position, heading, linear, omega

    def pose(self, robot_id: int) -> tuple[np.ndarray, float]:
        """Robot ``robot_id``'s body: its position (2,) [m; world] and heading [rad]."""
        position, heading, _, _ = self.states()
        k = self._by_id[robot_id]
        return position[k], float(heading[k])

    def heading(self, robot_id: int) -> float:
        return self.pose(robot_id)[1]

    def velocity(self, robot_id: int) -> tuple[np.ndarray, float]:
        """Robot ``robot_id``'s body-frame linear velocity (2,) [m/s] and yaw rate [rad/s]."""
        _, _, linear, omega = self.states()
        k = self._by_id[robot_id]
        return linear[k], float(omega[k])

    def odometries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """REP-105 odom -> base_link of every body (:attr:`bodies` order): ``(position (m, 3) [m; odom],
        quaternion (m, 4) (x, y, z, w), body-frame linear velocity (m, 3) [m/s], yaw rate (m,)
        [rad/s])``; each odom frame is its robot's start pose."""
        position, heading, linear, omega = self.states()
        c, s = np.cos(self._start_heading), np.sin(self._start_heading)
        d = position - self._start
        local_yaw = np.remainder(heading - self._start_heading + np.pi, 2.0 * np.pi) - np.pi
        m = len(self.bodies)
        odom = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], np.zeros(m)])
        quaternion = np.column_stack([np.zeros(m), np.zeros(m), np.sin(local_yaw / 2.0), np.cos(local_yaw / 2.0)])
        return odom, quaternion, np.column_stack([linear, np.zeros(m)]), omega

    def odometry(self, robot_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """:meth:`odometries` of robot ``robot_id``."""
        k = self._by_id[robot_id]
        odom, quaternion, linear, omega = self.odometries()
        return odom[k], quaternion[k], linear[k], float(omega[k])
