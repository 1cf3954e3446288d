"""A base that moves by itself (a real robot, a physics body): its odometry in the world, and the
body-frame command that tracks the reference. Pure: the robot node's external base and the batch
simulator's physics plant call the same functions, so a lock-step run equals the batch.

REP-105: the base reports its pose in its ``odom`` frame, whose origin ``odom_origin`` [m; world]
and yaw ``odom_yaw`` [rad] are where it started; REP-103: the command is a Twist in the base's
frame (x forward, y left, yaw rate about z).
"""

from __future__ import annotations

import math

import numpy as np

from .plants import SingleIntegrator, Unicycle
from .safety import BarrierStep, SafetyBarrier, barrier_filter, motion_step, nominal_motion, plant_resteer


def odom_to_world(position, quaternion, odom_origin, odom_yaw: float, planar: bool) -> tuple[np.ndarray, float]:
    """The world position (3,) [m] and heading [rad] of an odometry pose: ``position`` (3,) [m] and
    ``quaternion`` (x, y, z, w) in the odom frame at ``odom_origin`` (3,) rotated by ``odom_yaw``."""
    q = quaternion
    yaw = math.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
    c, s = math.cos(odom_yaw), math.sin(odom_yaw)
    world = np.asarray(odom_origin, dtype=float) + np.array([c * position[0] - s * position[1],
                                                             s * position[0] + c * position[1],
                                                             0.0 if planar else position[2]])
    return world, math.remainder(odom_yaw + yaw, 2.0 * math.pi)


def base_command(controller, position: np.ndarray, heading: float, speed: float, reference: np.ndarray,
                 velocity: np.ndarray, dt: float, planar: bool) -> tuple[tuple[float, float, float, float], float]:
    """``((linear x, y, z, angular z), speed)``: the body-frame command that tracks ``reference``
    (3,) moving at ``velocity`` (3,) [m, m/s; world] from ``position`` (3,) and ``heading`` [rad]
    over ``dt`` [s], and the forward speed to remember for the next step.

    ``controller`` a :class:`~formation_core.plants.Unicycle`: one step of the look-ahead plant from
    the measured pose and the last commanded ``speed``; its speed and yaw change over dt are the
    command, with every limit. A :class:`~formation_core.plants.SingleIntegrator`: its saturated
    world velocity, turned into the body frame (a holonomic base)."""
    if isinstance(controller, Unicycle):
        return _unicycle_command(controller.step(np.array([position[0], position[1], heading, speed]), reference,
                                                 velocity, dt), heading, dt)
    if not isinstance(controller, SingleIntegrator):
        raise TypeError(f'an external base is steered by a Unicycle or a SingleIntegrator, got {controller!r}')
    u = controller.command(position[None, :], reference[None, :], velocity[None, :])[0]    # world [m/s]
    return _body_velocity(u, heading, planar), 0.0


def _unicycle_command(new: np.ndarray, heading: float, dt: float) -> tuple[tuple[float, float, float, float], float]:
    """A unicycle's command from its state ``new`` (x, y, heading, speed) after the step of ``dt``
    from ``heading``: the new forward speed and the yaw change over dt; and that speed."""
    return (float(new[3]), 0.0, 0.0, float((new[2] - heading) / dt)), float(new[3])


def _body_velocity(u: np.ndarray, heading: float, planar: bool) -> tuple[float, float, float, float]:
    """A holonomic base's command: the world velocity ``u`` [m/s] in the body frame (rotated by -heading)."""
    c, s = math.cos(heading), math.sin(heading)
    return float(c * u[0] + s * u[1]), float(-s * u[0] + c * u[1]), 0.0 if planar else float(u[2]), 0.0


def filtered_base_command(controller, barrier: SafetyBarrier, position: np.ndarray, heading: float, speed: float,
                          reference: np.ndarray, velocity: np.ndarray, dt: float, sensed: np.ndarray,
                          planar: bool) -> tuple[tuple[float, float, float, float], float, BarrierStep]:
    """:func:`base_command` through the collision barrier: the controller's motion from the measured
    state (a unicycle's ``(x, y, heading, speed)``, a single integrator's position) filtered on the
    positions the robot senses, ``sensed (J, 3)`` [m; world] (:func:`formation_core.safety.barrier_filter`,
    as a simulated plant's), and the command that moves the base so. Returns ``(command, speed,
    what the filter did)``; with no constraint active the command is :func:`base_command`'s."""
    n = 2 if planar else 3
    sensed = np.array(sensed, dtype=float).reshape(-1, 3)[:, :n]
    if isinstance(controller, Unicycle):
        state = np.array([[position[0], position[1], heading, speed]])
    else:
        state = np.asarray(position, dtype=float)[None, :n]
    motion = nominal_motion(controller, state, np.asarray(reference, dtype=float)[None, :n],
                            np.asarray(velocity, dtype=float)[None, :n], dt)
    step = barrier_filter(barrier, state[:, :n], motion, sensed[None], np.ones((1, sensed.shape[0]), dtype=bool),
                          plant_resteer(controller, state, dt))
    if isinstance(controller, Unicycle):
        return (*_unicycle_command(motion_step(controller, state, step, dt)[0], heading, dt), step)
    return _body_velocity(step.commands[0], heading, planar), 0.0, step      # the world velocity [m/s]
