"""When a robot steps, without ROS: the wall-time schedule and the lock-step inbox.

:class:`WallSchedule` (``clock_mode: wall``) decides, for the ``step_trigger`` parameter, what
steps the robot: ``neighbours`` (the default) steps it when its neighbour set arrives, as a real
sensor driver would, so the pose -> reference latency is transport plus compute, and sends its
pose half a period after the set's stamp, just before the sensor's next tick; its timer is a
watchdog that steps it every period once no set came for ``WATCHDOG_INTERVALS`` sensor intervals
(then the stale rule holds it). ``timer`` steps it every period on its own timer with the latest
inputs and sends the pose with the status.

:class:`LockstepInbox` (``clock_mode: lockstep``): tick k steps once the neighbour set of t_k and
the running leader state of t_(k+1) are in (README, "Lock-step and wall time").
"""

from __future__ import annotations

import math

import numpy as np

from formation_ros import conversions as conv
from formation_ros.lockstep import Ticks

from .config import STEP_TRIGGERS

#: A neighbour set steps the robot if its last step is at least this many control periods old.
MIN_STEP_PERIODS = 0.5
#: The watchdog steps the robot when no neighbour set came for this many sensor intervals.
WATCHDOG_INTERVALS = 1.5
#: Timer actions of :meth:`WallSchedule.on_timer`.
STEP, POSE, REARM = 'step', 'pose', 'rearm'


class WallSchedule:
    """The wall-time schedule of one robot with control period ``period_s`` [s] and ``trigger``.

    Times are integer nanoseconds of the node's clock. The node's timer starts with period
    :attr:`timer_period_ns`; after a tick, :meth:`after_tick` says when it should fire next.
    """

    def __init__(self, period_s: float, trigger: str) -> None:
        if trigger not in STEP_TRIGGERS:
            raise ValueError(f'step_trigger must be one of {STEP_TRIGGERS}, got {trigger!r}')
        self.period = period_s
        self.on_neighbours = trigger == 'neighbours'
        self.timer_period_ns = round((period_s / 2 if self.on_neighbours else period_s) * 1e9)
        self.half_period_ns = round(period_s / 2 * 1e9)
        self.set_interval = period_s            # interval between neighbour sets [s], smoothed
        self.last_set_ns: int | None = None
        self.last_tick_ns: int | None = None
        self.watchdog = True                    # no neighbour set lately: the timer steps the robot
        self.pose_due = False                   # the pose of the last step is still to go out
        self.pose_due_ns: int | None = None     # the instant it is due

    def on_set(self, now_ns: int) -> bool:
        """A neighbour set came at ``now_ns``: True if it steps the robot now."""
        if not self.on_neighbours:
            return False
        if self.last_set_ns is not None:
            gap = min((now_ns - self.last_set_ns) * 1e-9, 10.0 * self.period)
            self.set_interval += 0.1 * (gap - self.set_interval)
        self.last_set_ns = now_ns
        self.watchdog = False
        return self.last_tick_ns is None or (now_ns - self.last_tick_ns) * 1e-9 >= MIN_STEP_PERIODS * self.period

    def begin_tick(self, now_ns: int) -> tuple[float, bool]:
        """A tick at ``now_ns``: ``(dt [s] since the last one, at most two periods; whether its pose
        is deferred)``."""
        last = self.last_tick_ns
        dt = self.period if last is None else min(2.0 * self.period, (now_ns - last) * 1e-9)
        self.last_tick_ns = now_ns
        return dt, self.on_neighbours and not self.watchdog

    def watchdog_due(self, now_ns: int) -> bool:
        """Whether the timer should step the robot (no neighbour set has for a while)."""
        if self.last_tick_ns is None:
            return True
        elapsed = (now_ns - self.last_tick_ns) * 1e-9
        if self.watchdog:
            return elapsed >= 0.75 * self.period
        if elapsed >= WATCHDOG_INTERVALS * max(self.period, self.set_interval):
            self.watchdog = True
            return True
        return False

    def on_timer(self, now_ns: int) -> str | None:
        """What the timer does at ``now_ns``: :data:`STEP`, :data:`POSE` (send the due pose, then
        :meth:`watchdog_wait`), :data:`REARM` (sleep until :meth:`watchdog_wait`) or None."""
        if not self.on_neighbours:
            return STEP
        if self.take_pose_due():
            return POSE
        if self.watchdog_due(now_ns):
            return STEP
        return None if self.watchdog else REARM

    def take_pose_due(self) -> bool:
        """Whether the pose of the last step is still to go out; it is then taken (sent by the caller)."""
        due, self.pose_due = self.pose_due, False
        return due

    def after_tick(self, deferred: bool, now_ns: int, set_stamp_s: float) -> int | None:
        """After a tick at ``now_ns``: the timer's next period [ns], or None to leave it.

        A deferred pose is due half a period after the stamp ``set_stamp_s`` [s] of the neighbour
        set the robot stepped on (the sensor's tick; never later than half a period from now, for a
        sensor clock behind this one), so a late step does not make it miss the sensor's next tick.
        :attr:`pose_due_ns` is that instant, the one the pose describes, even when the step ended
        after it (the timer then fires in 1 ms): every robot stepped on one set has the same.
        """
        self.pose_due = deferred
        self.pose_due_ns = None
        if not self.on_neighbours:
            return None
        if deferred:
            due_ns = now_ns + self.half_period_ns
            if math.isfinite(set_stamp_s):
                due_ns = min(round(set_stamp_s * 1e9) + self.half_period_ns, due_ns)
            self.pose_due_ns = due_ns
            return max(due_ns - now_ns, 1_000_000)
        return self.half_period_ns

    def watchdog_wait(self, now_ns: int) -> int | None:
        """The pose out: sleep [ns] until the watchdog would be due (a neighbour set comes about half a
        period later and resets it, so the robot wakes twice a tick, not three times)."""
        if self.last_tick_ns is None:
            return None
        due_ns = self.last_tick_ns + round(WATCHDOG_INTERVALS * max(self.period, self.set_interval) * 1e9)
        return max(due_ns - now_ns, 1_000_000)


class LockstepInbox:
    """Lock-step inputs by tick: neighbour sets, leader states and the leader positions x0 (3,) [m; world].

    ``start``: the tick the robot's state describes first (a restarted robot's; 0 for a fresh one).
    Inputs of earlier ticks (the writers' history, which a restarted robot receives) are not
    stepped on: a neighbour set is dropped, a leader state keeps only its x0 (the sensed poses of
    tick k may be of earlier ticks, with a latency).
    """

    def __init__(self, control_hz: float, start: int = 0) -> None:
        self.ticks = Ticks(control_hz)
        self.k = int(start)                             # the tick the robot's state describes
        self.x0: dict[int, np.ndarray] = {}             # tick -> x0 [m; world]
        self._neighbours: dict[int, tuple] = {}
        self._leader: dict[int, bool] = {}              # tick -> running

    def tick(self, stamp) -> int:
        """The tick of an input's ``stamp``, or :class:`BadMessage` if it is no tick."""
        k = self.ticks.index(stamp)
        if k is None:
            raise conv.BadMessage(f'header.stamp {conv.stamp_seconds(stamp):.9f} s is not a tick of {self.ticks.hz} Hz')
        return k

    def put_neighbours(self, stamp, ids: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> None:
        """A validated neighbour set stamped ``stamp``; :class:`BadMessage` if that is no tick (one
        of a tick before k is history, dropped)."""
        k = self.tick(stamp)
        if k >= self.k:
            self._neighbours[k] = (ids, positions, stamps)

    def put_leader(self, stamp, x0: np.ndarray, running: bool) -> int:
        """A validated leader state stamped ``stamp``: its tick (or :class:`BadMessage`)."""
        k = self.tick(stamp)
        if k >= self.k:
            self._leader[k] = running
        if k >= self.k - 1001:
            self.x0[k] = x0
        return k

    @property
    def due(self) -> bool:
        """The inputs of tick k are in (the neighbour set of t_k, the running leader of t_(k+1))."""
        return self.k in self._neighbours and self._leader.get(self.k + 1, False)

    @property
    def ready(self) -> bool:
        """The inputs of t_0 are in."""
        return 0 in self._neighbours and 0 in self.x0

    def begin(self) -> tuple:
        """Tick k (:attr:`due`): ``(x0 of t_k, x0 of t_(k+1), ids (J,), sensed (J, 3) [m; world],
        x0 at each sensed pose's tick (J, 3), the sensed poses' stamps (J,) [s])``."""
        k = self.k
        ids, sensed, stamps = self._neighbours.pop(k)
        x0_sensed = np.array([self.x0[self._tick_of(s)] for s in stamps]).reshape(-1, 3)
        return self.x0[k], self.x0[k + 1], ids, sensed, x0_sensed, stamps

    def end(self) -> int:
        """Tick k is done: the state now describes t_(k+1), which is returned."""
        k = self.k
        self.k = k + 1
        self._leader.pop(k, None)
        self.x0.pop(k - 1001, None)                    # one leader state a tick: the last 1000 stay
        return self.k

    def _tick_of(self, stamp_s: float) -> int:
        """The tick of a sensed pose's stamp; the oldest known tick for one before it (never, in a
        lock-step run: the sensor stamps every measurement with a past tick's pose stamp)."""
        k = self.ticks.index_of_seconds(stamp_s)
        return k if k in self.x0 else min(self.x0)
