"""Helpers of the fault tests: a run in a thread, its processes found and killed, the bag read back;
and :func:`wait_until`, the integration tests' wait for a condition with a deadline.

A graph run (``run_scenario``) goes on in a thread while the test kills its processes with
SIGKILL, as a crash would. A process is found by the params file on its command line
(``<run>/params/<node>.yaml``, or ``<node>.restart<n>.yaml`` for a restarted shared node).
"""

from __future__ import annotations

import os
import pathlib
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from formation_bag import read_bag
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import codes, names
from formation_ros import conversions as conv

T = TypeVar('T')
#: How often :func:`wait_until` asks its predicate [s].
POLL_S = 0.02


def wait_until(predicate: Callable[[], T], timeout: float, what: str,
               detail: Callable[[], str] | None = None) -> T:
    """Ask ``predicate()`` every :data:`POLL_S` until it returns a truthy value, and return that
    value; after ``timeout`` seconds (steady clock) fail with AssertionError naming ``what`` (and
    ``detail()``, e.g. logs). Instead of a fixed sleep before an assertion: as short as the event
    allows, and a clear failure when it never comes."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'not within {timeout:g} s: {what}' + (f'\n{detail()}' if detail else ''))
        time.sleep(POLL_S)


def pids_of(run_dir: pathlib.Path, node: str) -> list[int]:
    """Live processes of the run ``run_dir`` that run ``node`` (its first or a restart's params file)."""
    marks = (f'{run_dir}/params/{node}.yaml', f'{run_dir}/params/{node}.restart')
    found = []
    for cmdline in pathlib.Path('/proc').glob('[0-9]*/cmdline'):
        try:
            text = cmdline.read_bytes().replace(b'\0', b' ').decode(errors='replace')
            state = (cmdline.parent / 'stat').read_text().split(') ', 1)[1][0]
        except (OSError, IndexError):
            continue
        if state != 'Z' and any(m in text for m in marks) and int(cmdline.parent.name) != os.getpid():
            found.append(int(cmdline.parent.name))
    return found


@dataclass
class Kill:
    node: str
    pid: int
    epoch: float                    # time.time() just before the signal [s]


@dataclass
class BackgroundRun:
    """``run_scenario`` in a thread; :meth:`kill` SIGKILLs one of its nodes."""

    scenario: pathlib.Path
    options: RunOptions
    lease: object
    result: dict = field(default_factory=dict)
    kills: list[Kill] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        try:
            self.result['summary'] = run_scenario(self.scenario, self.options, lease=self.lease)
        except Exception as exc:  # noqa: BLE001 - handed to the test's thread
            self.result['error'] = exc

    @property
    def out(self) -> pathlib.Path:
        return pathlib.Path(self.options.out_dir)

    def start(self) -> BackgroundRun:
        self._thread.start()
        return self

    def alive(self) -> bool:
        return self._thread.is_alive()

    def wait_started(self, timeout: float = 90.0) -> float:
        """Wait until the leader got the start command; return that time [s; time.time]."""
        log = self.out / 'logs' / 'leader.log'
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.alive():
            if log.is_file() and 'start command received' in log.read_text(errors='replace'):
                return time.time()
            time.sleep(0.1)
        raise AssertionError(f'the run did not start within {timeout:g} s: {self.result.get("error")}')

    def kill(self, node: str, timeout: float = 10.0) -> Kill:
        """SIGKILL the live process of ``node`` (waiting up to ``timeout`` for one, e.g. mid-restart)."""
        deadline = time.monotonic() + timeout
        while True:
            pids = pids_of(self.out, node)
            if pids:
                break
            if time.monotonic() > deadline:
                raise AssertionError(f'no live process of {node} in {self.out}')
            time.sleep(0.1)
        assert len(pids) == 1, (node, pids)
        kill = Kill(node, pids[0], time.time())
        os.kill(pids[0], signal.SIGKILL)
        self.kills.append(kill)
        return kill

    def wait_ended(self) -> None:
        """Wait for the run to end by itself: its duration, start-up and stop, with a margin."""
        limit = (self.options.duration or 0.0) + self.options.startup_timeout + 180.0
        self._thread.join(limit)

    def join(self, timeout: float) -> dict:
        self._thread.join(timeout)
        assert not self._thread.is_alive(), f'the run did not end within {timeout:g} s'
        assert 'error' not in self.result, self.result.get('error')
        return self.result['summary']


def robot_statuses(bag: pathlib.Path, robot_id: int) -> dict[str, np.ndarray]:
    """Robot ``robot_id``'s statuses in the bag: ``time`` (log) [s], ``state``, ``reference``
    (x~_id) and ``position`` ``(K, 3)`` [m], ``gradient_norm`` |grad f_i| [m^3]."""
    rows = []
    for _, _, t, msg in read_bag(bag, topics=[names.robot_topic(robot_id, names.STATUS)]):
        st = conv.status_arrays(msg, validate=False)
        rows.append((t * 1e-9, st.state, *st.reference_relative, *st.position, msg.gradient_norm))
    arr = np.array(rows, dtype=float).reshape(-1, 9)
    return {'time': arr[:, 0], 'state': arr[:, 1].astype(int), 'reference': arr[:, 2:5], 'position': arr[:, 5:8],
            'gradient_norm': arr[:, 8]}


def leader_states(bag: pathlib.Path) -> dict[str, np.ndarray]:
    """``/formation/leader`` in the bag: ``time`` (log) [s], ``s0``, ``rate`` (ds0/dt), ``running`` and
    ``stale`` (id lists)."""
    times, s0, rate, running, stale = [], [], [], [], []
    for _, _, t, msg in read_bag(bag, topics=[names.LEADER_STATE]):
        times.append(t * 1e-9)
        s0.append(msg.s0)
        rate.append(msg.s0_rate)
        running.append(bool(msg.running))
        stale.append([int(i) for i in msg.stale_robot_ids])
    return {'time': np.array(times), 's0': np.array(s0), 'rate': np.array(rate), 'running': np.array(running),
            'stale': stale}


def topic_times(bag: pathlib.Path, topic: str) -> np.ndarray:
    """Log times [s] of every message on ``topic``."""
    return np.array([t * 1e-9 for _, _, t, _ in read_bag(bag, topics=[topic])])


def states_between(bag: pathlib.Path, robot_ids, t0: float, t1: float) -> dict[int, np.ndarray]:
    """Each robot's status states logged in ``(t0, t1)`` [s]."""
    out = {}
    for robot_id in robot_ids:
        st = robot_statuses(bag, robot_id)
        out[int(robot_id)] = st['state'][(st['time'] > t0) & (st['time'] < t1)]
    return out


HOLDING = codes.STATE_HOLDING
TRACKING = codes.STATE_TRACKING
WAITING = codes.STATE_WAITING
