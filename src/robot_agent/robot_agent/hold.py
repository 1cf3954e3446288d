"""The wall-time inputs of a robot and its stale/hold rule, without ROS.

Each subscription's callback keeps the newest validated sample with the time it came
(:meth:`WallInputs.take_leader`, :meth:`WallInputs.take_neighbours`); at a tick,
:meth:`WallInputs.state` says what the robot does with them:

* ``WAITING``: no leader state yet;
* ``READY``: the leader waits for every robot (``running`` false);
* ``HOLDING``: the leader state or the neighbour set is older than ``stale_timeout_s`` (or the
  tick has no time step): the robot holds still and says so;
* ``TRACKING``: it steps on them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from formation_ros.codes import STATE_HOLDING, STATE_READY, STATE_TRACKING, STATE_WAITING


class Leader(NamedTuple):
    received_ns: int          # when it came [ns; the node's clock]
    stamp: float              # its header stamp [s]
    x0: np.ndarray            # (3,) [m; world]
    v0: np.ndarray            # (3,) [m/s; world]
    running: bool


class Neighbours(NamedTuple):
    received_ns: int          # when it came [ns; the node's clock]
    ids: np.ndarray           # (J,)
    positions: np.ndarray     # (J, 3) measured [m; world]
    stamps: np.ndarray        # (J,) the measured poses' stamps [s]


class WallInputs:
    """The newest leader state and neighbour set of one robot, stale after ``stale_timeout`` [s]."""

    def __init__(self, stale_timeout: float) -> None:
        self.stale_timeout = stale_timeout
        self.leader: Leader | None = None
        self.neighbours: Neighbours | None = None

    def take_leader(self, received_ns: int, stamp_s: float, x0: np.ndarray, v0: np.ndarray, running: bool) -> None:
        self.leader = Leader(received_ns, stamp_s, x0, v0, bool(running))

    def take_neighbours(self, received_ns: int, ids: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> None:
        self.neighbours = Neighbours(received_ns, ids, positions, stamps)

    def leader_at(self, t) -> np.ndarray:
        """x0 at time(s) ``t`` [s], ``(3,)`` or ``(K, 3)``, extrapolated from the leader state [m; world]."""
        leader = self.leader
        return leader.x0 + leader.v0 * (np.asarray(t, dtype=float) - leader.stamp)[..., None]

    def ages(self, now_ns: int) -> tuple[float, float]:
        """(leader age, neighbour set age) [s] at ``now_ns`` (inf: none yet)."""
        leader = np.inf if self.leader is None else (now_ns - self.leader.received_ns) * 1e-9
        neighbours = np.inf if self.neighbours is None else (now_ns - self.neighbours.received_ns) * 1e-9
        return leader, neighbours

    def state(self, now_ns: int, dt: float) -> int:
        """The robot's state for a tick at ``now_ns`` with time step ``dt`` [s] (module docstring)."""
        if self.leader is None:
            return STATE_WAITING
        if not self.leader.running:
            return STATE_READY
        leader_age, neighbour_age = self.ages(now_ns)
        if leader_age > self.stale_timeout or neighbour_age > self.stale_timeout or dt <= 0.0:
            return STATE_HOLDING
        return STATE_TRACKING
