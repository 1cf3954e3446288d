"""Lock-step ticks: the stamps every node of a lock-step run agrees on, and per-tick inboxes.

In a lock-step run (README, "Lock-step and wall time") tick k is the instant
``t_k = k / control_hz``; every message of tick k carries exactly the stamp :func:`tick_stamp`
``(k)`` (integer nanoseconds, so that a ``/clock`` at t_k fires a sim-time timer of the same
period exactly once), and a node acts on tick k only once it holds every input stamped t_k.
The maths uses ``t_k = k * (1 / control_hz)`` as a float, as the batch simulator does.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time

from formation_core.keyed_random import tick_nanoseconds


class Ticks:
    """The tick grid of one run: ``control_hz`` [Hz] -> stamps and back."""

    def __init__(self, control_hz: float) -> None:
        self.hz = float(control_hz)
        self.dt = 1.0 / self.hz                      # [s], the simulator's dt

    def time(self, k: int) -> float:
        """t_k [s] as the batch simulator computes it (``k * dt``)."""
        return k * self.dt

    def nanoseconds(self, k: int) -> int:
        """t_k [ns], the exact stamp of tick k."""
        return tick_nanoseconds(k, self.hz)

    def stamp(self, k: int) -> Time:
        ns = self.nanoseconds(k)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def index(self, stamp) -> int | None:
        """The tick k whose stamp is ``stamp`` (builtin_interfaces/Time), or None if it is none."""
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        k = round(ns * self.hz / 1e9)
        return k if k >= 0 and self.nanoseconds(k) == ns else None

    def index_of_seconds(self, t: float) -> int | None:
        """The tick of a stamp given in seconds (a NeighbourSet's ``stamps``), within 1 us."""
        k = round(t * self.hz)
        return k if k >= 0 and abs(self.nanoseconds(k) * 1e-9 - t) < 1e-6 else None


class TickInbox:
    """Per-tick slots, one per expected sender: complete when every sender of tick k has arrived."""

    def __init__(self, senders: int) -> None:
        self.senders = int(senders)
        self._slots: dict[int, dict[int, object]] = {}

    def put(self, k: int, sender: int, value) -> None:
        self._slots.setdefault(k, {})[sender] = value

    def complete(self, k: int) -> bool:
        return len(self._slots.get(k, ())) == self.senders

    def get(self, k: int) -> dict[int, object]:
        return self._slots.get(k, {})

    def missing(self, k: int) -> list[int]:
        have = self._slots.get(k, {})
        return [s for s in range(self.senders) if s not in have]

    def drop_before(self, k: int) -> None:
        for old in [j for j in self._slots if j < k]:
            del self._slots[old]


class Outages:
    """The nodes the runner reports down (``/formation/outages``): while one is down the dataflow
    waits for it, so a node waiting for a tick's messages keeps waiting, and counts its step
    timeout from the last restart."""

    def __init__(self) -> None:
        self.down: set[str] = set()

    def update(self, nodes) -> bool:
        """The nodes down now; True if one of those down before was restarted."""
        down = {str(n) for n in nodes}
        restarted = bool(self.down - down)
        self.down = down
        return restarted

    def holds(self) -> bool:
        """A node is down: the wait goes on."""
        return bool(self.down)


class StallWatch:
    """A restarted lock-step node whose tick has not moved for ``stall_s`` [s] of wall time makes its
    transient-local readers again (:func:`formation_ros.subscriptions.renew_history_subscriptions`),
    then waits twice as long before the next attempt."""

    def __init__(self, stall_s: float = 3.0) -> None:
        self._stall_s = float(stall_s)
        self._wait = float(stall_s)
        self._tick: int | None = None
        self._since = 0.0

    def due(self, now: float, tick: int) -> bool:
        """At wall time ``now`` [s] the node is at ``tick``: True when its readers should be made again."""
        if tick != self._tick:
            self._tick, self._since, self._wait = tick, now, self._stall_s
            return False
        if now - self._since < self._wait:
            return False
        self._since, self._wait = now, 2.0 * self._wait
        return True
