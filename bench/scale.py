"""Scale benchmark: how many robots keep the control rate on wall time, one process per robot or all in one.

For each hosting mode, executor (``--executor``: the nodes' ``executor`` parameter,
formation_ros.node_main) and robot count N, runs a regular N-gon formation (ring pairs,
side 1 m, sensing range 3 m, straight-line leader, every rate equal to ``--rate``) as a real node
graph with :func:`formation_coordinator.runner.run_scenario` on wall time, and reports:

- achieved control rate per robot [Hz]: ``STATE_TRACKING`` statuses per second per robot over the
  steady window (header stamps from the bag), median and minimum over the robots; and, as a
  cross-check that does not depend on the recorder, the robots' own tick rate from
  ``path_advance / s_rate`` (= dt of the tick, eq. 7) in those statuses;
- latency pose -> neighbours -> reference [ms]: p50 and p99 of ``RobotStatus.sensed_pose_age`` over
  every ``STATE_TRACKING`` status in the steady window;
- transport [ms]: one DDS hop of a pose or a neighbour set (a robot_host's robots': of its
  ``robot_states`` and of the sensor's ``neighbour_sets``), the bag's log time minus the message's
  header stamp, p50 and p99. The log time is the instant DDS received the sample in the recorder's
  process (rosbag2 Jazzy's recv timestamp, not the recorder's callback time); it includes the
  publisher's time from the stamp to the publish (the sensor stamps a tick's sets when it holds
  its snapshot of the poses, before computing them);
- recorded / published: from the recorder's own loss count (``recorder_counts.json``: the
  publishers' sequence numbers against what it wrote), summed over the topics, and the messages lost;
- CPU [% of one core]: utime + stime of the robot processes over the steady window, divided by N,
  and of each shared node (recorder, leader, monitor, range_sensor_sim); the box's total busy %
  as well (this machine is shared: the rest is other people's load);
- memory [MB]: PSS (``/proc/<pid>/smaps_rollup``) of the robot processes divided by N, and of the
  shared nodes;
- the targets: median and minimum rate >= 0.95 x requested, recorded / published = 1,
  and, one process per robot, transport p99 < 20 ms and latency p99 < one control period.

Writes the JSON and a PNG (rate, latency p50/p99, CPU per robot-tick and recorded fraction
against N, one line per hosting and configuration) to ``bench/results/``; ``--compare`` adds the
CPU per robot-tick of an earlier JSON at the same N.

The steady window starts ``--warmup`` seconds after the last robot's first tracking status and
ends 0.5 s before ``--duration`` from it (the runner runs that long once every robot tracks). The
processes are found as the children of this process (the runner starts them with Popen) and told
apart by their executable; they are sampled from a background thread while ``run_scenario``
runs. Medians over ``--repeats``. Prints figures, asserts nothing about timing.

Run (see bench/README.md)::

    eval "$(./formation shell-env)" && flock /tmp/formation-graph.lock python bench/scale.py --hosting both
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import pathlib
import platform
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from formation_coordinator.runner.options import LOCALHOST_PARTICIPANTS, SHARED_PARTICIPANTS
from formation_core.ring import ring_scenario_data

BENCH_DIR = pathlib.Path(__file__).resolve().parent
PROCESS_SIZES = (5, 10, 15, 20, 25)
SHARED_SIZES = (5, 10, 20, 40, 60, 100)
MAX_PROCESS_ROBOTS = LOCALHOST_PARTICIPANTS - SHARED_PARTICIPANTS    # what the runner allows (runner/options.py)
SHARED_NODES = ('recorder', 'leader', 'monitor', 'range_sensor_sim', 'physics_world')
ROBOT_EXECUTABLES = ('robot_agent', 'robot_host')
RATE_FRACTION = 0.95                   # keeps the rate: median and minimum achieved >= this x requested
LATENCY_PERIODS = 1.0                  # target (process hosting): p99 pose -> reference < this many control periods
TRANSPORT_TARGET_MS = 20.0             # target (process hosting): p99 transport of poses and neighbour sets [ms]
CLOCK_TICK_S = 1.0 / os.sysconf('SC_CLK_TCK')
STATE_TRACKING = 0                     # formation_msgs/RobotStatus.STATE_TRACKING (bags are read without rclpy)


# --- stage 1: the scenario ---------------------------------------------------------------------

def ring_scenario(n: int, rate_hz: float, duration_s: float, seed: int = 0) -> dict:
    """The ring of :mod:`formation_core.ring` (side 1 m, ranges 3 m, 5 cm seeded start jitter) at
    ``rate_hz``, start positions to 0.1 mm."""
    return ring_scenario_data(n, duration_s, rate_hz, name=f'scale_ring_{n}', seed=seed, decimals=4)


# --- stage 2: run with a /proc sampler ---------------------------------------------------------

@dataclass
class ProcSample:
    """One sample of one process: wall time [s], CPU time so far [s], PSS [kB] (None if unread)."""

    t: float
    cpu_s: float
    pss_kb: int | None


@dataclass
class ProcTrace:
    """The samples of one process of the run."""

    pid: int
    role: str                  # robot_agent, robot_host, recorder, leader, monitor, range_sensor_sim
    samples: list[ProcSample] = field(default_factory=list)


def _read_stat(pid: int) -> tuple[int, float] | None:
    """(ppid, utime + stime [s]) of ``pid``, or None if it is gone."""
    try:
        text = pathlib.Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    fields = text[text.rindex(')') + 2:].split()       # after "pid (comm) "
    return int(fields[1]), (int(fields[11]) + int(fields[12])) * CLOCK_TICK_S


def _read_pss_kb(pid: int) -> int | None:
    try:
        for line in pathlib.Path(f'/proc/{pid}/smaps_rollup').read_text().splitlines():
            if line.startswith('Pss:'):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def _role(pid: int) -> str | None:
    """Which node of the run ``pid`` is, from its command line (executable name), or None."""
    try:
        argv = pathlib.Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return None
    for arg in argv[:2]:                                 # the script, or the interpreter then the script
        name = os.path.basename(arg.decode(errors='replace'))
        if name in ROBOT_EXECUTABLES or name in SHARED_NODES:
            return name
    return None


def _box_busy_s() -> tuple[float, float, float]:
    """(busy, total, steal) CPU time of the whole machine so far [s, summed over cores]; steal is
    the time the hypervisor ran something else on this VM's cores, and counts as busy."""
    fields = [int(v) for v in pathlib.Path('/proc/stat').read_text().split('\n', 1)[0].split()[1:]]
    idle = fields[3] + fields[4]                          # idle + iowait
    total = sum(fields[:8])                               # without guest (already in user)
    return (total - idle) * CLOCK_TICK_S, total * CLOCK_TICK_S, fields[7] * CLOCK_TICK_S


class ProcSampler(threading.Thread):
    """Samples the CPU time (every ``period_s``) and PSS (every ``pss_period_s``) of this process's
    children that are nodes of the run, and the machine's busy time, until :meth:`stop`."""

    def __init__(self, period_s: float = 0.5, pss_period_s: float = 2.0) -> None:
        super().__init__(daemon=True, name='proc-sampler')
        self.period_s = period_s
        self.pss_period_s = pss_period_s
        self.traces: dict[int, ProcTrace] = {}
        self.box: list[tuple[float, float, float, float]] = []   # (wall t, busy s, total s, steal s)
        self.me = ProcTrace(os.getpid(), 'runner')           # this process: the runner's watcher + this sampler
        self._stop_event = threading.Event()
        self._me = os.getpid()
        self._not_ours: set[int] = set()

    def _children(self) -> list[int]:
        pids = []
        for entry in os.scandir('/proc'):
            if not entry.name.isdigit():
                continue
            pid = int(entry.name)
            if pid in self.traces:
                pids.append(pid)
            elif pid not in self._not_ours:
                stat = _read_stat(pid)
                if stat is not None and stat[0] == self._me:
                    pids.append(pid)
                else:
                    self._not_ours.add(pid)
        return pids

    def _sample(self, with_pss: bool) -> None:
        now = time.time()
        self.box.append((now, *_box_busy_s()))
        own = _read_stat(self._me)
        if own is not None:
            self.me.samples.append(ProcSample(now, own[1], None))
        for pid in self._children():
            trace = self.traces.get(pid)
            if trace is None:
                role = _role(pid)
                if role is None:
                    continue                                 # not (yet) exec'ed, or not a node
                trace = self.traces[pid] = ProcTrace(pid, role)
            stat = _read_stat(pid)
            if stat is None:
                continue
            trace.samples.append(ProcSample(now, stat[1], _read_pss_kb(pid) if with_pss else None))

    def run(self) -> None:
        next_pss = 0.0
        while not self._stop_event.is_set():
            with_pss = time.monotonic() >= next_pss
            if with_pss:
                next_pss = time.monotonic() + self.pss_period_s
            self._sample(with_pss)
            self._stop_event.wait(self.period_s)

    def stop(self) -> None:
        self._stop_event.set()
        self.join()


def machine_speed_us(calls: int = 400, batches: int = 5) -> float:
    """A calibration figure of the machine's speed right now: the median time [us] of
    :func:`formation_core.agent.agent_step` (numpy's batch path) for two copies of one robot (2
    partners, 2 sensed, 3-D) in this process, over ``batches`` of ``calls``. The box's speed
    changes by the hour (bench/README.md), so rows measured at different times compare only with
    this figure beside them. It times numpy's batch path; a robot node's own step runs in Python
    floats instead (``formation_core.agent._one_gradient_robot``)."""
    from formation_core.agent import agent_step, make_team
    partners = (np.array([1, 2]), np.array([1.0, 1.0]), np.array([1.0, 1.0]))
    team = make_team([0, 3], 0.5, [1.0, 1.0], [partners, partners], [0.0, 0.0], [0.0, 0.0], ['gradient'] * 2,
                     [None, None], [3.0, 3.0], [False, False])
    sensed = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]] * 2)
    args = (np.zeros((2, 3)), np.zeros((2, 3)), np.array([[1, 2], [1, 2]]), sensed, np.zeros(3),
            np.array([0.025, 0.0, 0.0]), 0.05)
    times = []
    for _ in range(batches):
        start = time.perf_counter()
        for _ in range(calls):
            agent_step(team, *args)
        times.append((time.perf_counter() - start) / calls * 1e6)
    return float(np.median(times))


def startup_timeout_s(n: int) -> float:
    """Deadline for the graph to come up [s]: generous for many processes on a loaded box."""
    return 30.0 + 1.5 * n


def run_once(hosting: str, n: int, rate_hz: float, duration_s: float, work_dir: pathlib.Path,
             warmup_s: float, executor: str = 'events') -> dict:
    """Run one configuration (``executor``: of every node process); return its metrics
    (stage 3 and 4) or ``{'error': ...}``."""
    from formation_coordinator.runner import RunFailed, RunOptions, run_scenario
    run_dir = work_dir / f'{hosting}-{n}-{_slug(executor)}-{datetime.datetime.now().strftime("%H%M%S")}'
    run_dir.mkdir(parents=True)
    scenario_path = run_dir.parent / f'{run_dir.name}.yaml'
    scenario_path.write_text(yaml.safe_dump(ring_scenario(n, rate_hz, duration_s), sort_keys=False))
    options = RunOptions(out_dir=run_dir / 'run', duration=duration_s, hosting=hosting, quiet=True,
                         startup_timeout=startup_timeout_s(n), clock='wall', executor=executor)
    speed_us = machine_speed_us()
    sampler = ProcSampler()
    sampler.start()
    started = time.monotonic()
    load_before = os.getloadavg()[0]
    try:
        summary = run_scenario(scenario_path, options)
    except (RunFailed, ValueError) as exc:
        sampler.stop()
        return {'error': str(exc).splitlines()[0][:300], 'wall_s': round(time.monotonic() - started, 1)}
    sampler.stop()
    wall_s = time.monotonic() - started
    try:
        ticks, hops = bag_arrays(options.out_dir / 'bag', n)
        metrics = run_metrics(ticks, sampler, duration_s, warmup_s)
        metrics.update(transport_metrics(hops, ticks, duration_s, warmup_s))
        metrics.update(loss_metrics(options.out_dir / 'bag' / 'recorder_counts.json'))
        metrics['load_avg_1min'] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        metrics['machine_speed_us'] = speed_us
        metrics['messages_recorded'] = summary.get('messages_recorded')
        metrics['exit_codes_abnormal'] = {k: v for k, v in summary.get('exit_codes', {}).items()
                                          if v not in (0, -2, -15)}
    except Exception as exc:                                       # a bag we cannot measure
        metrics = {'error': f'{type(exc).__name__}: {exc}'[:300]}
    metrics['wall_s'] = round(wall_s, 1)
    return metrics


# --- stage 3: bag -> arrays --------------------------------------------------------------------

def bag_arrays(bag_dir: pathlib.Path, n: int) -> tuple[dict[int, dict[str, np.ndarray]], dict[str, np.ndarray]]:
    """Statuses per robot id and the transport hops of poses and neighbour sets.

    Statuses: ``stamp`` [s], ``state``, ``age`` (sensed_pose_age) [s], ``lag`` [s] (recorder
    receive time minus stamp) and ``dt`` [s]: the robot's own interval since its previous tick,
    ``path_advance / s_rate`` (eq. 7: h_i = s_rate dt unless the curvature bound cut it; NaN
    then, and for statuses other than TRACKING; the node caps dt at 2 periods).
    Hops: ``{'pose': (stamp [s], hop [s]) (K, 2), 'neighbours': ...}``: receive time minus stamp.
    """
    from formation_bag import read_bag
    from formation_ros import names
    topics = {names.robot_topic(i, names.STATUS): i for i in range(n)}
    kinds = {**{names.robot_topic(i, names.POSE): 'pose' for i in range(n)},
             **{names.robot_topic(i, names.NEIGHBOURS): 'neighbours' for i in range(n)},
             names.NEIGHBOUR_SETS: 'neighbours', names.ROBOT_STATES: 'pose'}   # a robot_host's batches
    rows: dict[int, list[tuple[float, int, float, float, float]]] = {i: [] for i in range(n)}
    hops: dict[str, list[tuple[float, float]]] = {'pose': [], 'neighbours': []}
    for topic, _, received_ns, msg in read_bag(bag_dir, topics=[*topics, *kinds]):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if topic in kinds:
            hops[kinds[topic]].append((stamp, received_ns * 1e-9 - stamp))
            continue
        usable = msg.state == STATE_TRACKING and not msg.step_limited and msg.s_rate > 0.0
        dt = msg.path_advance / msg.s_rate if usable else math.nan
        rows[topics[topic]].append((stamp, msg.state, msg.sensed_pose_age, received_ns * 1e-9 - stamp, dt))
    out = {}
    for i, r in rows.items():
        arr = np.array(sorted(r), dtype=float).reshape(-1, 5)
        out[i] = {'stamp': arr[:, 0], 'state': arr[:, 1].astype(int), 'age': arr[:, 2], 'lag': arr[:, 3],
                  'dt': arr[:, 4]}
    return out, {k: np.array(v, dtype=float).reshape(-1, 2) for k, v in hops.items()}


def transport_metrics(hops: dict[str, np.ndarray], ticks: dict[int, dict[str, np.ndarray]], duration_s: float,
                      warmup_s: float) -> dict:
    """p50/p99 [ms] of the pose and neighbour-set hops in the steady window, each and together."""
    t0, t1 = steady_window(ticks, duration_s, warmup_s)
    out = {}
    inside = {k: v[(v[:, 0] >= t0) & (v[:, 0] <= t1), 1] for k, v in hops.items()}
    inside['all'] = np.concatenate(list(inside.values()))
    for kind, values in inside.items():
        for q in (50, 99):
            out[f'transport_{kind}_p{q}_ms'] = 1e3 * float(np.percentile(values, q)) if values.size else None
    return out


def loss_metrics(counts_file: pathlib.Path) -> dict:
    """The recorder's loss count (recorder_counts.json): published, recorded and lost over every
    topic, recorded / published, and the topics that lost messages."""
    try:
        counts = json.loads(counts_file.read_text())
    except (OSError, ValueError):
        return {'recorded_over_published': None}
    known = {t: c for t, c in counts.items() if isinstance(c, dict) and c.get('published') is not None}
    published = sum(c['published'] for c in known.values())
    recorded = sum(c['recorded'] for c in known.values())
    return {'published': published, 'recorded': recorded, 'lost': sum(c['lost'] for c in counts.values()),
            'recorded_over_published': recorded / published if published else None,
            'topics_counted': len(known), 'topics_with_loss': sorted(t for t, c in counts.items() if c['lost'])}


# --- stage 4: arrays -> metrics ----------------------------------------------------------------

def steady_window(ticks: dict[int, dict[str, np.ndarray]], duration_s: float, warmup_s: float) -> tuple[float, float]:
    """[t0, t1] wall time [s] of the steady part of a run.

    The runner waits until every robot tracks, then runs for ``duration_s`` and stops the robots.
    So t0 is ``warmup_s`` after the last robot's first tracking status in the bag and t1 is 0.5 s
    before ``duration_s`` from that first tracking instant: the window does not shrink when the
    recorder loses the end of the run, and a robot whose statuses it lost counts with rate 0.
    """
    firsts = [a['stamp'][a['state'] == STATE_TRACKING][0] for a in ticks.values()
              if np.any(a['state'] == STATE_TRACKING)]
    if not firsts:
        raise ValueError('no robot reported tracking in the bag')
    t_up = max(firsts)
    t0, t1 = t_up + warmup_s, t_up + duration_s - 0.5
    if t1 - t0 < 1.0:
        raise ValueError(f'steady window too short: {t1 - t0:.2f} s (raise --duration or lower --warmup)')
    return t0, t1


def _cpu_in_window(trace: ProcTrace, t0: float, t1: float) -> tuple[float, float] | None:
    """(CPU seconds, wall seconds) between the samples nearest inside [t0, t1]."""
    inside = [s for s in trace.samples if t0 <= s.t <= t1]
    if len(inside) < 2:
        return None
    return inside[-1].cpu_s - inside[0].cpu_s, inside[-1].t - inside[0].t


def _pss_in_window(trace: ProcTrace, t0: float, t1: float) -> float | None:
    """Median PSS [MB] of the samples inside [t0, t1]."""
    values = [s.pss_kb for s in trace.samples if t0 <= s.t <= t1 and s.pss_kb is not None]
    return float(np.median(values)) / 1024.0 if values else None


def run_metrics(ticks: dict[int, dict[str, np.ndarray]], sampler: ProcSampler, duration_s: float,
                warmup_s: float) -> dict:
    """The figures of one run, from its statuses and process samples."""
    n = len(ticks)
    t0, t1 = steady_window(ticks, duration_s, warmup_s)
    rates, ages, lags, self_rates = [], [], [], []
    states = np.zeros(4, dtype=int)                     # TRACKING, HOLDING, WAITING, READY in the window
    for arrays in ticks.values():
        inside = arrays['state'][(arrays['stamp'] >= t0) & (arrays['stamp'] <= t1)]
        states += np.bincount(inside, minlength=4)[:4]
        sel = (arrays['state'] == STATE_TRACKING) & (arrays['stamp'] >= t0) & (arrays['stamp'] <= t1)
        rates.append(sel.sum() / (t1 - t0))
        ages.append(arrays['age'][sel])
        dts = arrays['dt'][sel]
        dts = dts[np.isfinite(dts)]
        self_rates.append(1.0 / float(np.mean(dts)) if dts.size else math.nan)
        lags.append(arrays['lag'][(arrays['stamp'] >= t0) & (arrays['stamp'] <= t1)])
    all_ages = np.concatenate(ages)
    all_lags = np.concatenate(lags)
    robot_cpu_s = robot_wall_s = 0.0
    robot_pss = []
    shared_cpu, shared_pss = {}, {}
    for trace in sampler.traces.values():
        cpu = _cpu_in_window(trace, t0, t1)
        pss = _pss_in_window(trace, t0, t1)
        if trace.role in ROBOT_EXECUTABLES:
            if cpu is not None:
                robot_cpu_s += cpu[0]
                robot_wall_s = max(robot_wall_s, cpu[1])
            if pss is not None:
                robot_pss.append(pss)
        else:
            shared_cpu[trace.role] = None if cpu is None else round(100.0 * cpu[0] / cpu[1], 1)
            shared_pss[trace.role] = None if pss is None else round(pss, 1)
    box = [b for b in sampler.box if t0 <= b[0] <= t1]
    span = box[-1][0] - box[0][0] if len(box) >= 2 else 0.0
    box_busy = 100.0 * (box[-1][1] - box[0][1]) / span if span > 0 else None
    steal = 100.0 * (box[-1][3] - box[0][3]) / span if span > 0 else None
    robot_cpu_pct = 100.0 * robot_cpu_s / robot_wall_s if robot_wall_s > 0 else None
    runner = _cpu_in_window(sampler.me, t0, t1)
    runner_pct = 100.0 * runner[0] / runner[1] if runner else None
    ours = [v for v in (robot_cpu_pct, runner_pct, *shared_cpu.values()) if v is not None]
    tracking_ticks = int(all_ages.size)
    return {
        'window_s': round(t1 - t0, 2),
        'rate_median_hz': float(np.median(rates)),
        'rate_min_hz': float(np.min(rates)),
        # The robots' own tick rate, from dt in the recorded statuses: unaffected by recorder losses
        # (floored at rate / 2 by the node's dt cap); recorded_fraction = bag rate / own rate.
        'rate_self_median_hz': _median([r for r in self_rates if math.isfinite(r)]),
        'recorded_fraction': _median([a / b for a, b in zip(rates, self_rates) if math.isfinite(b) and b > 0]),
        'latency_p50_ms': 1e3 * float(np.percentile(all_ages, 50)) if all_ages.size else None,
        'latency_p99_ms': 1e3 * float(np.percentile(all_ages, 99)) if all_ages.size else None,
        'tracking_statuses': tracking_ticks,
        'holding_statuses': int(states[1]),
        'recorder_lag_p99_ms': 1e3 * float(np.percentile(all_lags, 99)) if all_lags.size else None,
        'robot_processes': sum(1 for t in sampler.traces.values() if t.role in ROBOT_EXECUTABLES),
        'cpu_per_robot_pct': None if robot_cpu_pct is None else robot_cpu_pct / n,
        'cpu_robots_total_pct': robot_cpu_pct,
        'cpu_ms_per_robot_tick': _per_tick_ms(robot_cpu_s, robot_wall_s, self_rates, tracking_ticks, t1 - t0),
        'cpu_shared_pct': shared_cpu,
        'cpu_shared_total_pct': sum(v for v in shared_cpu.values() if v is not None),
        'cpu_runner_pct': runner_pct,
        'box_busy_pct': box_busy,
        'cpu_other_load_pct': None if box_busy is None else box_busy - sum(ours),
        'cpu_steal_pct': steal,
        'pss_per_robot_mb': sum(robot_pss) / n if robot_pss else None,
        'pss_shared_mb': shared_pss,
        'pss_shared_total_mb': sum(v for v in shared_pss.values() if v is not None),
    }


def _per_tick_ms(cpu_s: float, wall_s: float, self_rates: list[float], recorded_ticks: int,
                 window_s: float) -> float | None:
    """Robot-process CPU per robot tick [ms]: CPU rate over the robots' own tick rates (or, without
    them, over the recorded ticks)."""
    if wall_s <= 0:
        return None
    own = [r for r in self_rates if math.isfinite(r)]
    if len(own) == len(self_rates) and own:
        return 1e3 * (cpu_s / wall_s) / sum(own)
    return 1e3 * (cpu_s / wall_s) * window_s / recorded_ticks if recorded_ticks else None


def targets(metrics: dict, rate_hz: float, hosting: str) -> dict[str, bool]:
    """The benchmark's targets, each: the rate (median and minimum >= 95 % of the requested one), nothing
    lost (recorded / published = 1), and one process per robot also transport p99 < 20 ms and
    pose -> reference p99 < one control period."""
    if 'error' in metrics:
        return {'rate': False, 'recorded': False}
    out = {'rate': (metrics.get('rate_median_hz') or 0) >= RATE_FRACTION * rate_hz
           and (metrics.get('rate_min_hz') or 0) >= RATE_FRACTION * rate_hz,
           'recorded': metrics.get('recorded_over_published') == 1.0 and metrics.get('lost') == 0}
    if hosting == 'process':
        out['transport'] = (metrics.get('transport_all_p99_ms') or math.inf) < TRANSPORT_TARGET_MS
        out['latency'] = (metrics.get('latency_p99_ms') or math.inf) < LATENCY_PERIODS * 1e3 / rate_hz
    return out


def keeps_rate(metrics: dict, rate_hz: float, hosting: str = 'shared') -> bool:
    """Every target of :func:`targets` holds."""
    return all(targets(metrics, rate_hz, hosting).values())


def median_metrics(repeats: list[dict]) -> dict:
    """Per numeric figure, the median over the repeats that measured (errors are kept apart)."""
    good = [r for r in repeats if 'error' not in r]
    out: dict = {'repeats': len(repeats), 'failed': len(repeats) - len(good)}
    if not good:
        out['error'] = repeats[-1].get('error', 'no repeat measured')
        return out
    for key, value in good[0].items():
        if key == 'exit_codes_abnormal':
            out[key] = {k: v for r in good for k, v in r[key].items()}
        elif key == 'topics_with_loss':
            out[key] = sorted({t for r in good for t in r.get(key, [])})
        elif key == 'load_avg_1min':
            out[key] = [v for r in good for v in r.get(key, [])]
        elif isinstance(value, dict):
            out[key] = {k: _median([r[key].get(k) for r in good]) for k in value}
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = _median([r.get(key) for r in good])
    return out


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


# --- stage 5: table and JSON --------------------------------------------------------------------

COLUMNS = (
    # header, key, format
    ('hosting', 'hosting', '{}'), ('executor', 'executor', '{}'), ('N', 'n', '{}'),
    ('rate med Hz', 'rate_median_hz', '{:.2f}'), ('rate min Hz', 'rate_min_hz', '{:.2f}'),
    ('lat p50 ms', 'latency_p50_ms', '{:.1f}'), ('lat p99 ms', 'latency_p99_ms', '{:.1f}'),
    ('trans p99 ms', 'transport_all_p99_ms', '{:.1f}'),
    ('own Hz', 'rate_self_median_hz', '{:.1f}'), ('rec/pub', 'recorded_over_published', '{:.4f}'),
    ('lost', 'lost', '{:.0f}'),
    ('CPU/robot %', 'cpu_per_robot_pct', '{:.2f}'), ('CPU ms/tick', 'cpu_ms_per_robot_tick', '{:.2f}'),
    ('shared CPU %', 'cpu_shared_total_pct', '{:.0f}'),
    ('PSS/robot MB', 'pss_per_robot_mb', '{:.1f}'),
    ('other load %', 'cpu_other_load_pct', '{:.0f}'), ('steal %', 'cpu_steal_pct', '{:.1f}'),
    ('speed us', 'machine_speed_us', '{:.0f}'), ('load', 'load', '{}'), ('keeps', 'keeps', '{}'),
)


def table_rows(results: list[dict]) -> list[list[str]]:
    rows = []
    for res in results:
        loads = res['median'].get('load_avg_1min') or []
        m = dict(res['median'], hosting=res['hosting'], executor=res['executor'], n=res['n'],
                 keeps='yes' if res['keeps_rate'] else 'NO',
                 load=f'{min(loads):.1f}-{max(loads):.1f}' if loads else None)
        row = []
        for _, key, fmt in COLUMNS:
            value = m.get(key)
            row.append('-' if value is None else fmt.format(value))
        if 'error' in m:
            row[-1] = 'FAIL'
        rows.append(row)
    return rows


def print_table(results: list[dict], rate_hz: float) -> None:
    head = [c[0] for c in COLUMNS]
    rows = table_rows(results)
    widths = [max(len(head[k]), *(len(r[k]) for r in rows)) for k in range(len(head))] if rows else [len(h) for h in head]
    print('  '.join(h.rjust(w) for h, w in zip(head, widths)))
    for row in rows:
        print('  '.join(v.rjust(w) for v, w in zip(row, widths)))
    for res in results:
        if 'error' in res['median']:
            print(f"{res['hosting']} {res['executor']} N={res['n']}: {res['median']['error']}")
    print(f'keeps = median and min rate >= {RATE_FRACTION:.2f} x {rate_hz:g} Hz, rec/pub = 1 and nothing lost; per '
          f'process also transport p99 < {TRANSPORT_TARGET_MS:g} ms and latency p99 < '
          f'{LATENCY_PERIODS * 1e3 / rate_hz:.0f} ms. CPU in % of one core (the box has {os.cpu_count() * 100} %); '
          "own Hz = the robots' own tick rate (path_advance / s_rate); rec/pub = recorded / published from the "
          'recorder\'s count (publisher sequence numbers); trans = bag log time (DDS receive in the recorder) - '
          'stamp of poses and neighbour sets; CPU ms/tick = robot-process CPU per own tick; '
          'shared = recorder, leader, monitor, range_sensor_sim; '
          "other load = box busy minus this run's processes and the runner, steal (the hypervisor's) included; "
          "steal = CPU time the hypervisor gave to others, in % as the rest; speed = the machine's speed before "
          "the run, agent_step of 2 robots (numpy) in us (machine_speed_us: lower is faster); load = 1-min load average at "
          'start and end of each run (the machine is shared).')
    for hosting, executor in sorted({(r['hosting'], r['executor']) for r in results}):
        held = [r['n'] for r in results if (r['hosting'], r['executor']) == (hosting, executor) and r['keeps_rate']]
        print(f'largest N that meets the targets, {hosting}, executor {executor}: {max(held) if held else "none"}')


def compare_rows(results: list[dict], before: dict) -> list[dict]:
    """CPU per robot-tick [ms] against an earlier scale JSON at the same hosting and N."""
    old = {(r['hosting'], r['n']): r['median'].get('cpu_ms_per_robot_tick') for r in before.get('results', [])}
    out = []
    for res in results:
        was = old.get((res['hosting'], res['n']))
        now = res['median'].get('cpu_ms_per_robot_tick')
        if was and now:
            out.append({'hosting': res['hosting'], 'executor': res['executor'], 'n': res['n'], 'before_ms': was,
                        'after_ms': now, 'ratio': now / was})
    return out


def write_json(results: list[dict], args: argparse.Namespace, path: pathlib.Path,
               comparison: list[dict] | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        'benchmark': 'bench/scale.py',
        'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(), 'kernel': platform.release(),
                    'load_avg_at_end': list(os.getloadavg())},
        'options': {k: (str(v) if isinstance(v, pathlib.Path) else v) for k, v in vars(args).items() if k != 'output'},
        'criterion': (f'median and min rate >= {RATE_FRACTION} x requested, recorded / published = 1 and nothing '
                      f'lost; process hosting also transport p99 < {TRANSPORT_TARGET_MS} ms and latency p99 < '
                      f'{LATENCY_PERIODS} period'),
        'largest_n_keeping_rate': {
            f'{h} {lv}': max([r['n'] for r in results if (r['hosting'], r['executor']) == (h, lv) and r['keeps_rate']],
                             default=None)
            for h, lv in sorted({(r['hosting'], r['executor']) for r in results})},
        'cpu_per_tick_vs_before': comparison,
        'results': results,
    }
    path.write_text(json.dumps(doc, indent=2, default=_json_default) + '\n')


PLOTS = (
    # (title, [(key, line style)], y label, log scale)
    ('achieved rate (median; dotted: min)', [('rate_median_hz', '-'), ('rate_min_hz', ':')], 'Hz', False),
    ('pose -> reference latency (p50; dashed: p99)', [('latency_p50_ms', '-'), ('latency_p99_ms', '--')], 'ms', True),
    ('CPU per robot tick (robot processes)', [('cpu_ms_per_robot_tick', '-')], 'ms', True),
    ('recorded / published', [('recorded_over_published', '-')], '1', False),
)


def write_plots(results: list[dict], path: pathlib.Path, rate_hz: float) -> pathlib.Path:
    """One PNG next to the JSON: rate, latency p50/p99, CPU per robot-tick and recorded fraction against N,
    one line per hosting and executor."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), constrained_layout=True)
    lines = sorted({(r['hosting'], r['executor']) for r in results})
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for ax, (title, series, unit, log) in zip(axes.flat, PLOTS):
        for c, (hosting, executor) in enumerate(lines):
            rows = sorted((r for r in results if (r['hosting'], r['executor']) == (hosting, executor)
                           and 'error' not in r['median']), key=lambda r: r['n'])
            for k, (key, style) in enumerate(series):
                # On a log axis a value <= 0 is no data (no tracking status in the window), not a point.
                pts = [(r['n'], r['median'][key]) for r in rows
                       if r['median'].get(key) is not None and (not log or r['median'][key] > 0)]
                if pts:
                    ax.plot(*zip(*pts), style, marker='o' if hosting == 'process' else 's', ms=4,
                            color=colours[c % len(colours)], label=f'{hosting}, {executor}' if k == 0 else None)
        if 'rate' in title:
            ax.axhline(RATE_FRACTION * rate_hz, color='grey', lw=0.8, ls='--')
        if 'latency' in title:
            ax.axhline(LATENCY_PERIODS * 1e3 / rate_hz, color='grey', lw=0.8, ls='--')
        ax.set_title(title)
        ax.set_xlabel('robots N')
        ax.set_ylabel(unit)
        if log:
            ax.set_yscale('log')
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    png = path.with_suffix('.png')
    fig.suptitle(f'bench/scale.py, wall time, {rate_hz:g} Hz ({path.stem})')
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')


# --- driver -------------------------------------------------------------------------------------

def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'sizes must be integers separated by commas, got {text!r}') from None
    if not sizes or min(sizes) < 3:
        raise argparse.ArgumentTypeError(f'sizes must be >= 3 (a ring), got {text!r}')
    return sizes


def _slug(executor: str) -> str:
    return ''.join(ch if ch.isalnum() else '_' for ch in executor)[:40]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--hosting', choices=('process', 'shared', 'both'), default='both')
    p.add_argument('--clock', choices=('wall',), default='wall',
                   help='the run clock; lock-step scaling is bench/lockstep_scale.py')
    p.add_argument('--executor', nargs='+', choices=('events', 'single_threaded'), default=['events'],
                   help='executors of the node processes to run, one line each (default: events)')
    p.add_argument('--compare', type=pathlib.Path, default=None,
                   help='an earlier scale JSON: CPU per robot-tick before/after at the same hosting and N')
    p.add_argument('--sizes', type=_sizes, default=None,
                   help=f'robot counts, e.g. 5,10,20 (default: {",".join(map(str, PROCESS_SIZES))} per process, '
                        f'{",".join(map(str, SHARED_SIZES))} shared)')
    p.add_argument('--shared-sizes', type=_sizes, default=None, help='robot counts for --hosting shared '
                   'when --hosting both (default: --sizes if given, else the shared default)')
    p.add_argument('--rate', type=float, default=20.0, help='control (and leader, sensor, monitor) rate [Hz]')
    p.add_argument('--duration', type=float, default=20.0, help='run length after every robot tracks [s]')
    p.add_argument('--warmup', type=float, default=2.0, help='skipped after the last robot starts tracking [s]')
    p.add_argument('--repeats', type=int, default=1, help='runs per configuration; figures are medians')
    p.add_argument('--no-extend', dest='extend', action='store_false',
                   help='shared hosting: do not go on past the largest size when it still keeps the rate')
    p.add_argument('--max-shared', type=int, default=200, help='largest size the shared extension tries')
    p.add_argument('--output', type=pathlib.Path, default=None,
                   help='JSON file (default bench/results/scale-<date>.json)')
    p.add_argument('--keep-runs', action='store_true', help='keep the run folders (printed) instead of deleting them')
    args = p.parse_args(argv)
    if not (args.rate > 0 and math.isfinite(args.rate)):
        p.error(f'--rate must be a finite number > 0, got {args.rate}')
    if not args.duration > 2.0 * args.warmup + 1.0:
        p.error(f'--duration must exceed 2 x --warmup + 1 s, got {args.duration}')
    if args.repeats < 1:
        p.error(f'--repeats must be >= 1, got {args.repeats}')
    return args


def plan(args: argparse.Namespace) -> list[tuple[str, list[int]]]:
    """[(hosting, sizes)] to run."""
    out = []
    if args.hosting in ('process', 'both'):
        sizes = args.sizes or list(PROCESS_SIZES)
        too_many = [n for n in sizes if n > MAX_PROCESS_ROBOTS]
        if too_many:
            sys.exit(f'scale.py: one process per robot allows at most {MAX_PROCESS_ROBOTS} robots '
                     f'({LOCALHOST_PARTICIPANTS}-participant LOCALHOST discovery), got {too_many}')
        out.append(('process', sizes))
    if args.hosting in ('shared', 'both'):
        out.append(('shared', args.shared_sizes or (args.sizes if args.hosting == 'shared' else None)
                    or list(SHARED_SIZES)))
    return out


class Sweep:
    """Runs configurations, keeps every run's figures, and reports as it goes."""

    def __init__(self, args: argparse.Namespace, work_dir: pathlib.Path) -> None:
        self.args = args
        self.work_dir = work_dir
        self.runs: dict[tuple[str, str, int], list[dict]] = {}
        self.t_start = time.monotonic()

    def run(self, hosting: str, executor: str, n: int) -> None:
        a = self.args
        m = run_once(hosting, n, a.rate, a.duration, self.work_dir, a.warmup, executor)
        if 'exited with code' in m.get('error', ''):
            # A node crashed (e.g. install/ rebuilt under it by a concurrent colcon build): once more.
            print(f'{hosting} {executor} N={n}: {m["error"]}; retrying once', flush=True)
            self._clear()
            m = dict(run_once(hosting, n, a.rate, a.duration, self.work_dir, a.warmup, executor),
                     retried_after=m['error'])
        self._clear()
        runs = self.runs.setdefault((hosting, executor, n), [])
        runs.append(m)
        line = ('error: ' + m['error']) if 'error' in m else (
            f"rate {m['rate_median_hz']:.2f} Hz (min {m['rate_min_hz']:.2f}, own {_fmt(m['rate_self_median_hz'])}), "
            f"rec/pub {_fmt(m.get('recorded_over_published'), '{:.4f}')} (lost {m.get('lost')}), latency p50/p99 "
            f"{_fmt(m['latency_p50_ms'])}/{_fmt(m['latency_p99_ms'])} ms, transport p99 "
            f"{_fmt(m.get('transport_all_p99_ms'))} ms, CPU {_fmt(m.get('cpu_ms_per_robot_tick'), '{:.2f}')} ms/tick, "
            f"other load {_fmt(m['cpu_other_load_pct'], '{:.0f}')} % (steal {_fmt(m.get('cpu_steal_pct'))} %), speed {_fmt(m.get('machine_speed_us'), '{:.0f}')} us, "
            f"load {m.get('load_avg_1min')}")
        print(f'[{time.monotonic() - self.t_start:6.0f} s] {hosting} {executor} N={n} run {len(runs)}: {line} '
              f'({m["wall_s"]} s)', flush=True)

    def result(self, hosting: str, executor: str, n: int) -> dict:
        runs = self.runs[(hosting, executor, n)]
        med = median_metrics(runs)
        return {'hosting': hosting, 'executor': executor, 'n': n, 'rate_hz': self.args.rate, 'median': med,
                'targets': targets(med, self.args.rate, hosting),
                'keeps_rate': keeps_rate(med, self.args.rate, hosting), 'runs': runs}

    def results(self) -> list[dict]:
        return [self.result(h, lv, n) for h, lv, n in self.runs]

    def _clear(self) -> None:
        if not self.args.keep_runs:
            _clear(self.work_dir)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # SIGTERM and SIGINT (also when started in the background, where SIGINT is ignored) end the
    # sweep cleanly: the runner stops the graph of the current run, the JSON gets what was measured.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    if 'AMENT_PREFIX_PATH' not in os.environ:
        sys.exit('scale.py: no ROS environment; run eval "$(./formation shell-env)" first')
    output = args.output or BENCH_DIR / 'results' / f'scale-{datetime.date.today().isoformat()}.json'
    work_dir = pathlib.Path(tempfile.mkdtemp(prefix='formation-scale-'))
    sweep = Sweep(args, work_dir)
    configs = plan(args)
    try:
        # Repeats interleaved (whole sweeps), so a burst of other load spreads over sizes.
        for _ in range(args.repeats):
            for hosting, sizes in configs:
                for n in sizes:
                    for executor in args.executor:
                        sweep.run(hosting, executor, n)
        # Shared hosting: go on while the largest size still keeps the rate.
        shared = dict(configs).get('shared')
        if shared and args.extend:
            for executor in args.executor:
                n = max(shared)
                while sweep.result('shared', executor, n)['keeps_rate'] and n < args.max_shared:
                    n = min(args.max_shared, int(math.ceil(n * 1.5 / 10.0)) * 10)
                    for _ in range(args.repeats):
                        sweep.run('shared', executor, n)
    except KeyboardInterrupt:
        print('interrupted: writing what was measured', file=sys.stderr)
    finally:
        if args.keep_runs:
            print(f'run folders kept in {work_dir}')
        else:
            shutil.rmtree(work_dir, ignore_errors=True)
    results = sweep.results()
    print()
    print_table(results, args.rate)
    comparison = compare_rows(results, json.loads(args.compare.read_text())) if args.compare else None
    for row in comparison or []:
        print(f"CPU per robot-tick {row['hosting']} {row['executor']} N={row['n']}: {row['before_ms']:.2f} -> "
              f"{row['after_ms']:.2f} ms ({row['ratio']:.2f} x, {args.compare.name})")
    write_json(results, args, output, comparison)
    png = write_plots(results, output, args.rate) if results else None
    print(f'wrote {output} and {png} ({time.monotonic() - sweep.t_start:.0f} s in all)')
    return 0


def _fmt(value, fmt: str = '{:.1f}') -> str:
    return '-' if value is None or (isinstance(value, float) and not math.isfinite(value)) else fmt.format(value)


def _clear(work_dir: pathlib.Path) -> None:
    for child in work_dir.iterdir():
        if child.is_dir():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)


if __name__ == '__main__':
    sys.exit(main())
