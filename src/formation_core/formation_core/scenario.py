"""Validated scenarios: the frozen configuration every node, the runner and the batch simulator share.

A scenario is loaded from YAML by :func:`load_scenario` (schema in ``config/README.md``); every
field is validated there and an invalid one raises :class:`ScenarioError` naming the field, the
value and the rule, before anything starts. Robots carry integer ids (``/robot_<id>``); the maths
addresses them by index (the order of ``robots`` in the file).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .formation import Formation
from .paths import Path
from .plants import PerfectTracking, SingleIntegrator


class ScenarioError(ValueError):
    """An invalid scenario field; the message names the field, the value and the rule."""


@dataclass(frozen=True)
class RobotSpec:
    """One robot.

    Attributes:
        id: robot id >= 0 (namespace ``/robot_<id>``).
        initial_position: ``(n,)`` x_i(0) [m; world frame].
        sensing_range: delta_i > 0 [m].
        alpha: alpha_i > 0 of eq. (7) [1/m].
    """

    id: int
    initial_position: np.ndarray
    sensing_range: float
    alpha: float


@dataclass(frozen=True)
class LeaderSpec:
    """The virtual leader: path p0, s0(0), and the gains of eq. (9).

    Attributes:
        path: the path p0 (see :mod:`formation_core.paths`).
        s0_initial: s0(0).
        c0: speed along the path when rho_a = 0 [m/s], > 0.
        alpha0: slow-down gain of eq. (9) [1/m], > 0.
    """

    path: Path
    s0_initial: float
    c0: float
    alpha0: float


@dataclass(frozen=True)
class RobotModel:
    """How the (simulated) robots track their references.

    Attributes:
        type: ``'single_integrator'`` or ``'perfect'`` (robot placed on its reference).
        tracking_gain: k [1/s] (single integrator).
        max_speed: speed limit [m/s] (single integrator).
    """

    type: str
    tracking_gain: float
    max_speed: float

    def plant(self):
        """The plant object of :mod:`formation_core.plants` for this model."""
        if self.type == 'perfect':
            return PerfectTracking()
        return SingleIntegrator(gain=self.tracking_gain, max_speed=self.max_speed)


@dataclass(frozen=True)
class Rates:
    """Rates of the graph's periodic work [Hz]; the batch simulator steps at ``control_hz``."""

    control_hz: float
    leader_hz: float
    sensor_hz: float
    monitor_hz: float


@dataclass(frozen=True)
class Scenario:
    """A whole validated scenario.

    Attributes:
        name: short name (used for run folders).
        dimension: n, 2 or 3.
        robots: the robots, in index order.
        formation: the formation over robot indices.
        leader: the virtual leader.
        c: c of eq. (7) [1/s], > 0.
        robot_model: tracking model.
        rates: graph rates.
        duration: run length [s].
        stale_timeout: inputs older than this are stale [s].
    """

    name: str
    dimension: int
    robots: tuple[RobotSpec, ...]
    formation: Formation
    leader: LeaderSpec
    c: float
    robot_model: RobotModel
    rates: Rates
    duration: float
    stale_timeout: float

    @property
    def size(self) -> int:
        """Number of robots m."""
        return len(self.robots)

    @property
    def ids(self) -> np.ndarray:
        """``(m,)`` robot ids in index order."""
        return np.array([r.id for r in self.robots], dtype=np.int64)

    @property
    def initial_positions(self) -> np.ndarray:
        """``(m, n)`` x_i(0) [m; world frame]."""
        return np.array([r.initial_position for r in self.robots], dtype=float)

    @property
    def sensing_ranges(self) -> np.ndarray:
        """``(m,)`` delta_i [m]."""
        return np.array([r.sensing_range for r in self.robots], dtype=float)

    @property
    def alphas(self) -> np.ndarray:
        """``(m,)`` alpha_i [1/m]."""
        return np.array([r.alpha for r in self.robots], dtype=float)

    def index_of(self, robot_id: int) -> int:
        """Index of robot ``robot_id``; :class:`ScenarioError` if unknown."""
        for k, r in enumerate(self.robots):
            if r.id == robot_id:
                return k
        raise ScenarioError(f'robot id {robot_id} is not in the scenario (ids: {self.ids.tolist()})')

    def initial_leader_position(self) -> np.ndarray:
        """x0(0) = p0(s0(0)) ``(n,)`` [m; world frame]."""
        return self.leader.path.position(self.leader.s0_initial)
