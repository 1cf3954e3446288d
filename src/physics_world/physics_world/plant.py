"""A scenario's physics world as the batch simulator's plant: every robot a body, steered as the
robot node steers an external base (no ROS).

Per tick, as in the lock-step graph: each robot reads its odometry (:func:`formation_core.external_base.odom_to_world`),
computes the body-frame command that tracks its new reference (:func:`formation_core.external_base.base_command`,
the robot node's), the world takes every command and advances one control period. So
``formation_core.simulate.simulate(scenario, world_plant=WorldPlant(scenario))`` equals a lock-step run
of the node graph with the ``physics_world`` node.
"""

from __future__ import annotations

import numpy as np

from formation_core.external_base import base_command, filtered_base_command, odom_to_world
from formation_core.safety import BarrierStep, SafetyBarrier
from formation_core.scenario import Scenario

from .world import Body, TickReport, World


def bodies_of(scenario: Scenario) -> list[Body]:
    """Each robot's body at its start pose."""
    spec = scenario.world
    return [Body(int(r.id), spec.base_of(int(r.id)), (float(r.initial_position[0]), float(r.initial_position[1])),
                 float(scenario.initial_headings[k])) for k, r in enumerate(scenario.robots)]


def world_of(scenario: Scenario) -> World:
    """The scenario's world, stepped one control period per advance."""
    spec = scenario.world
    if spec is None:
        raise ValueError(f'scenario {scenario.name!r} has no world section')
    return World(spec, bodies_of(scenario), spec.steps_per_tick(scenario.rates.control_hz))


class WorldPlant:
    """The plant of every robot of ``scenario`` at once (formation_core.simulate's plant interface:
    ``initial_state``, ``position``, ``heading``, ``step``). Its state is each robot's last
    commanded forward speed (the look-ahead law's memory); the bodies are in :attr:`world`.
    :attr:`reports` holds each tick's :class:`~physics_world.world.TickReport`."""

    has_heading = True

    def __init__(self, scenario: Scenario) -> None:
        self.world = world_of(scenario)
        self._ids = [int(i) for i in scenario.ids]
        self._controllers = [model.plant() for model in scenario.robot_models]
        self._origins = [np.array([b.position[0], b.position[1], 0.0]) for b in self.world.bodies]
        self._yaws = [b.heading for b in self.world.bodies]
        self.reports: list[TickReport] = []

    def initial_state(self, position: np.ndarray, heading=None) -> np.ndarray:
        starts = np.array([b.position for b in self.world.bodies])
        if not np.array_equal(np.asarray(position, dtype=float)[:, :2], starts):
            raise ValueError('a world plant starts its bodies where the scenario puts them (no initial_positions)')
        return np.zeros(len(self._ids))

    def _measured(self) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's position (m, 3) [m; world] and heading (m,) as its odometry gives them."""
        positions, headings = np.empty((len(self._ids), 3)), np.empty(len(self._ids))
        odom, quaternion, _, _ = self.world.odometries()
        for k in range(len(self._ids)):
            positions[k], headings[k] = odom_to_world(odom[k], quaternion[k], self._origins[k], self._yaws[k], True)
        return positions, headings

    def position(self, state) -> np.ndarray:
        return self._measured()[0][:, :2]

    def heading(self, state) -> np.ndarray:
        return self._measured()[1]

    def step(self, state, reference, reference_velocity, dt):
        return self._step(state, reference, reference_velocity, dt, None)

    def filtered_step(self, state, reference, reference_velocity, dt, barrier: SafetyBarrier, src: np.ndarray,
                      measured: np.ndarray) -> tuple[np.ndarray, BarrierStep]:
        """The step with each robot's command through the collision barrier, on what it sensed this
        tick (``src (E,)`` the observers, ``measured (E, 2)`` [m; world]), as its node filters it
        (:func:`formation_core.external_base.filtered_base_command`); also what the filter did."""
        m = len(self._ids)
        out = BarrierStep(np.empty((m, 0)), np.zeros(m, bool), np.zeros(m, bool), np.zeros(m, bool), np.full(m, np.inf))
        sensed = [np.column_stack([measured[src == k], np.zeros(int(np.sum(src == k)))]) for k in range(m)]
        return self._step(state, reference, reference_velocity, dt, (barrier, sensed, out)), out

    def _step(self, state, reference, reference_velocity, dt, filtering):
        positions, headings = self._measured()
        speeds = np.array(state, dtype=float)
        for k, robot_id in enumerate(self._ids):
            ref = np.append(np.asarray(reference[k], dtype=float)[:2], 0.0)
            vel = np.append(np.asarray(reference_velocity[k], dtype=float)[:2], 0.0)
            if filtering is None:
                (vx, vy, _, wz), speeds[k] = base_command(self._controllers[k], positions[k], float(headings[k]),
                                                          float(speeds[k]), ref, vel, dt, True)
            else:
                barrier, sensed, out = filtering
                (vx, vy, _, wz), speeds[k], held = filtered_base_command(
                    self._controllers[k], barrier, positions[k], float(headings[k]), float(speeds[k]), ref, vel, dt,
                    sensed[k], True)
                out.changed[k], out.infeasible[k], out.closest[k] = held.changed[0], held.infeasible[0], held.closest[0]
            self.world.command(robot_id, vx, vy, wz)
        self.reports.append(self.world.advance())
        return speeds
