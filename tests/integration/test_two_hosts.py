"""Integration: the graph across two hosts, and its link cut for 3 s mid-run.

Two Linux network namespaces joined by a veth pair stand for two machines (netns_helpers.py).
Host A runs ``formation run config/hexagon_global.yaml --clock wall --external-robots 0,...,5
--discovery-range SUBNET`` (the recorder, leader, monitor and sensor); host B runs the six robots,
each started as docs/faults.md says (``robot_agent --ros-args -r __ns:=/robot_<id> --params-file
...``, the file written by ``robot_params_file``). Discovery is SUBNET multicast over the veth:
the runner's own option, the ROS 2 default on a lab network, and it needs no address of the other
host (ROS_STATIC_PEERS, for networks that filter multicast, is the same transport with unicast
discovery; docs/faults.md).

Both namespaces share /dev/shm. Fast DDS's shared-memory transport is meant for one host and
would carry data past a cut link if both sides took themselves for one host, so every process of
the test is given ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (on two real machines that is what
happens anyway). The test proves that the veth is the only path: while it is down every robot
holds and the sensor in A senses no pair. (Measured with Fast DDS 2.14 and the default
transports: the test passes too, so Fast DDS did not use shared memory across the namespaces.)

Mid-run (1 s after the leader's start, F still descending) A's end of the veth goes down for 3 s
(nothing passes either way) and comes back. The bag, recorded in A, must show: every robot
HOLDING, still, from ``stale_timeout`` after the cut to the link's return, by the statuses' header
stamps (the robots' clock at publication: a status published in B while the link was down reaches
the recorder only after it is back, when the reliable writers re-send what the reader missed, so
its log time says nothing about when the robot held); every robot tracking again after it; nothing
lost; and F of the references converging again (see THRESHOLD).
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from formation_bag import read_bag
from formation_core.scenario import load_scenario
from formation_coordinator.runner import robot_params_file
from formation_coordinator.runner.processes import ProcessGroup, find_executable
from formation_coordinator.runner.summary import formation_status_arrays
from formation_ros import names
from formation_ros import conversions as conv

from .fault_helpers import HOLDING, TRACKING
from .graph_helpers import CONFIG, ROOT
from .netns_helpers import NetnsUnavailable, may_create_namespaces, two_hosts

pytestmark = pytest.mark.integration

SCENARIO = CONFIG / 'hexagon_global.yaml'
HEX = load_scenario(SCENARIO)
IDS = [int(i) for i in HEX.ids]
DURATION_S = 24.0
#: When the link goes down, after the leader's start [s]: mid-descent (F ~ 1e-3 F(0) then).
CUT_AFTER_S = 1.0
CUT_S = 3.0
#: From the cut, the robots hold once their last inputs are older than stale_timeout; their
#: watchdog steps every half period, on a loaded machine a few ticks late [s].
HOLD_MARGIN_S = 0.3
#: After the link is back the best-effort control inputs flow with the next sample; allow
#: stale_timeout for a robot whose inputs came back late on a loaded machine [s].
TRACK_MARGIN_S = 1.0
#: ... and from then on every robot tracks for this long, through the burst in which the reliable
#: writers re-send what the link dropped (it ends ~1.5-4.5 s after the return here) [s].
TRACK_WINDOW_S = 5.0
#: The paper's gradient descent of F (eqs. 5-7) drives F of the references to 0 under global
#: formation keeping (Figure 2a); the batch simulator reaches 3e-7 F(0) in 2 s, and this wall-time
#: run's floor (sensed poses' latency, no noise in this scenario) is ~1e-14 F(0). The bound is the
#: issue's chaos-run criterion, F_end <= 1e-3 F(0), and also F_end <= 1e-3 of the largest F from the
#: cut on: the cut leaves F at ~1e-3 F(0) (mid-descent; and the robots, held while the leader moved
#: on, come back behind their references, so F rises before it falls again), where the first bound
#: alone would pass with no descent after the cut; the second asks for three orders of magnitude
#: more after it, in the ~18 s left.
THRESHOLD = 1e-3


def _statuses_by_stamp(bag: pathlib.Path, robot_id: int) -> dict[str, np.ndarray]:
    """Robot ``robot_id``'s statuses in the bag, in header stamp order: ``stamp`` (the robot's clock at
    publication) and ``log`` (the recorder's receive time) [s], ``state``, ``position`` x_i [m; world]
    and ``reference`` x~_id [m; leader frame] ``(K, 3)``."""
    rows = []
    for _, _, t, msg in read_bag(bag, topics=[names.robot_topic(robot_id, names.STATUS)]):
        st = conv.status_arrays(msg, validate=False)
        rows.append((st.stamp_ns * 1e-9, t * 1e-9, st.state, *st.position, *st.reference_relative))
    arr = np.array(sorted(rows), dtype=float).reshape(-1, 9)
    return {'stamp': arr[:, 0], 'log': arr[:, 1], 'state': arr[:, 2].astype(int), 'position': arr[:, 3:6],
            'reference': arr[:, 6:9]}


def _sensed_pairs(bag: pathlib.Path, t0: float, t1: float) -> np.ndarray:
    """Edges of every sensing graph logged in ``(t0, t1)`` [s] (the sensor runs on the recorder's host)."""
    return np.array([int(conv.graph_adjacency(msg, IDS, strict=False).sum())
                     for _, _, t, msg in read_bag(bag, topics=[names.SENSING_GRAPH]) if t0 < t * 1e-9 < t1])


def _wait_for_line(path: pathlib.Path, text: str, timeout: float, alive) -> float:
    """Wait until ``path`` holds ``text``; return the time [s; time.time] it was seen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and text in path.read_text(errors='replace'):
            return time.time()
        if not alive():
            break
        time.sleep(0.05)
    raise AssertionError(f'{text!r} not in {path} within {timeout:g} s')


def test_robots_on_a_second_host_hold_while_the_link_is_down(tmp_path, domain_lease):
    try:
        hosts = two_hosts()
    except NetnsUnavailable as exc:
        # two_hosts raises this only without `ip` or without the capabilities: the test needs both
        # (CI and the machines of ENVIRONMENT.md run the tests as root), so it fails, naming which.
        missing = [what for what, ok in (('the ip command', shutil.which('ip') is not None),
                                         ('CAP_SYS_ADMIN and CAP_NET_ADMIN', may_create_namespaces())) if not ok]
        raise AssertionError(f'two network namespaces are needed and cannot be made here: {exc} (missing: '
                             f'{", ".join(missing) or "nothing, yet refused"}); run the tests as root') from None
    domain = domain_lease.domain_id
    out = tmp_path / 'run'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4', PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.pop('ROS_STATIC_PEERS', None)
    # The test holds `domain` (domain_lease, in the machine's lock folder) for its whole length; the
    # runner leases the same id in a folder of its own, so it does not wait for the test's lock.
    runner_env = dict(env, FORMATION_LOCK_DIR=str(tmp_path / 'runner-locks'))
    command = [sys.executable, '-m', 'formation_coordinator.cli', 'run', str(SCENARIO), '--clock', 'wall',
               '--external-robots', ','.join(map(str, IDS)), '--discovery-range', 'SUBNET',
               '--domain-id', str(domain), '--duration', f'{DURATION_S:g}', '--out', str(out)]
    robot_exe = str(find_executable('robot_agent', 'robot_agent'))
    robots = ProcessGroup(tmp_path / 'host-b-logs', env)
    params = tmp_path / 'host-b-params'
    params.mkdir()
    runner = None
    runner_log = tmp_path / 'runner.log'
    try:
        with open(runner_log, 'wb') as log:
            runner = subprocess.Popen(hosts.argv('a', command), stdout=log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, env=runner_env, cwd=ROOT, start_new_session=True)
        for robot_id in IDS:
            path = robot_params_file(HEX, robot_id, params / f'robot_{robot_id}.yaml', 'wall')
            robots.start(f'robot_{robot_id}', hosts.argv('b', [
                robot_exe, '--ros-args', '-r', f'__ns:={names.robot_namespace(robot_id)}', '--params-file', str(path)]))

        started = _wait_for_line(out / 'logs' / 'leader.log', 'start command received', 90.0,
                                 lambda: runner.poll() is None)
        # Each side's processes are where they should be: the shared nodes (and the runner) in A, the robots in B.
        in_a, in_b = set(hosts.pids('a')), set(hosts.pids('b'))
        assert {p.popen.pid for p in robots.processes} <= in_b and runner.pid in in_a and len(in_a) >= 5, (in_a, in_b)
        time.sleep(max(0.0, started + CUT_AFTER_S - time.time()))
        hosts.set_link(False)
        down = time.time()                                 # the link is certainly down from here
        assert hosts.link_state('b') != 'UP', hosts.link_state('b')
        time.sleep(CUT_S)
        up = time.time()                                   # ... and until here
        hosts.set_link(True)
        code = runner.wait(timeout=DURATION_S + 120.0)
        assert code == 0, runner_log.read_text(errors='replace')[-3000:]
        assert all(p.alive() for p in robots.processes), {p.name: p.log_tail() for p in robots.processes}
    finally:
        try:
            robots.stop()
            if runner is not None and runner.poll() is None:
                runner.send_signal(signal.SIGINT)          # the runner stops what it started
                try:
                    runner.wait(timeout=30.0)
                except subprocess.TimeoutExpired:
                    pass
        finally:
            leftover = hosts.close()                       # SIGKILLs whatever still runs in A or B
    assert leftover == [], f'processes still running in the namespaces at the end: {leftover}'
    bag = out / 'bag'
    summary = json.loads((out / 'summary.json').read_text())

    # While the link is down (from stale_timeout after the cut to its return) every robot holds
    # still, by the stamps of its statuses: state HOLDING, its position and its reference unchanged.
    hold = (down + HEX.stale_timeout + HOLD_MARGIN_S, up)
    back = (up + TRACK_MARGIN_S, up + TRACK_MARGIN_S + TRACK_WINDOW_S)
    report = {'hold_window_s': round(hold[1] - hold[0], 3), 'robots': {}}
    for robot_id in IDS:
        st = _statuses_by_stamp(bag, robot_id)
        held = (st['stamp'] > hold[0]) & (st['stamp'] < hold[1])
        after = st['state'][(st['stamp'] > back[0]) & (st['stamp'] < back[1])]
        rest = st['state'][(st['stamp'] > back[1]) & (st['stamp'] < started + DURATION_S)]
        report['robots'][robot_id] = {
            'held': int(held.sum()), 'tracking_after': len(after),
            'tracking_fraction_rest': round(float(np.mean(rest == TRACKING)), 4) if len(rest) else None,
            'arrived_after_up_s': round(float(st['log'][held].max() - up), 3) if held.any() else None}
        # The robot's watchdog publishes a status every period while it holds; all of them reached the bag.
        assert held.sum() >= 0.5 * (hold[1] - hold[0]) * HEX.rates.control_hz, (robot_id, report)
        assert np.all(st['state'][held] == HOLDING), (robot_id, st['state'][held])
        for key in ('position', 'reference'):
            moved = np.ptp(st[key][held], axis=0).max()
            assert moved < 1e-9, f'robot {robot_id}: {key} moved {moved} m while it held'
        assert len(after) and np.all(after == TRACKING), (robot_id, after)
    # ... and the sensor, on the recorder's side of the link, senses no pair: the robots' poses are stale.
    pairs = _sensed_pairs(bag, *hold)
    assert len(pairs) and np.all(pairs == 0), pairs

    # The formation converges after the cut: F of the references ends three orders of magnitude below
    # F(0) and below the largest value it had from the cut on (the robots, held 3 s while the leader
    # moved on, come back behind their references and F rises before it falls again).
    f = formation_status_arrays(bag)
    t, value = f['time_ns'] * 1e-9, f['formation_value_reference']
    disturbed = float(np.nanmax(value[t >= down]))
    f0, f_end = summary['formation_value_start'], summary['formation_value_end']
    report.update(F0=f0, F_cut=float(value[t <= down][-1]), F_max_after_cut=disturbed, F_end=f_end,
                  messages_lost=summary['messages_lost'], messages_recorded=summary['messages_recorded'])
    print(f'\ntwo hosts: {json.dumps(report)}')
    assert f_end <= THRESHOLD * f0 and f_end <= THRESHOLD * disturbed, report
    assert summary['final_graph_class'] == 'global', summary['class_timeline']

    # summary.json: this domain, wall time, one bag file, only the shared nodes started by the runner, every
    # robot's pose and status recorded at about the control rate, nothing lost.
    assert summary['clock'] == 'wall' and summary['domain_id'] == domain, summary
    # (Their exit codes at the stop are the runner's to judge: it warns about any but 0, SIGINT, SIGTERM.)
    assert sorted(summary['exit_codes']) == ['leader', 'monitor', 'range_sensor_sim', 'recorder'], summary
    assert len(summary['bag_files']) == 1 and summary['bag_file_gaps_s'] == [], summary
    for robot_id in IDS:
        for topic in (names.robot_topic(robot_id, names.POSE), names.robot_topic(robot_id, names.STATUS)):
            assert summary['message_counts'].get(topic, 0) >= 0.8 * DURATION_S * HEX.rates.control_hz, (topic, summary)
    # The reliable writers (keep last 1000, STREAM_QOS) re-sent what the cut link dropped.
    assert summary['messages_lost'] == 0, summary['recorder_counts']
