"""Integration: nodes killed with SIGKILL mid-run and restarted by the runner (``--respawn``, wall time).

Each node kind is killed once in its own short run of hexagon_global, and the graph resumes: a
robot from its last reference and position (within one tick's motion, not from its start), the
leader from its s0, the recorder into the same bag (a new file, the gap between the files reported,
and nothing lost: the transient-local writers deliver what was published while no recorder ran); while the sensor or the leader is down every robot holds,
while a robot is down the others keep tracking and the leader lists it as stale. The chaos run
kills a random node every 5 s up to 55 s, each kind at least once, and the formation still converges.
"""

from __future__ import annotations

import random
import socket
import time

import numpy as np
import pytest

from formation_bag import file_spans, iter_raw_messages, read_bag, topic_counts
from formation_core.scenario import load_scenario
from formation_coordinator.runner import RunOptions
from formation_ros import conversions as conv
from formation_ros import names

from .fault_helpers import (HOLDING, TRACKING, WAITING, leader_states, robot_statuses, states_between,
                            topic_times)
from .graph_helpers import CONFIG, processes_mentioning

pytestmark = pytest.mark.integration

SCENARIO = CONFIG / 'hexagon_global.yaml'
HEX = load_scenario(SCENARIO)
FLUSH_PERIOD_S = 0.5            # the recorder's default flush_period_s
#: Timer jitter of a loaded 2-core machine on top of the flush period [s].
FLUSH_SLACK_S = 0.25


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


#: The back-off of the runs whose outage must outlast the stale timeout (robot, sensor, leader) [s]:
#: no restart starts before kill + LONG_BACKOFF_S, so (kill + stale_timeout + 0.3, kill + LONG_BACKOFF_S)
#: is a window in which the node is certainly down and its data certainly stale.
LONG_BACKOFF_S = 2.0


def _kind_options(kind: str, out) -> RunOptions:
    # The long outages (robot, sensor, leader) get 6 s more to recover: a killed robot comes back ~c0 x
    # outage behind and pulls its partners (F rises, then falls again over ~6 s; longer on a loaded box).
    long_outage = kind in ('robot', 'range_sensor_sim', 'leader')
    return RunOptions(out_dir=out, duration=18.0 if long_outage else 12.0, clock='wall', respawn=True, quiet=True,
                      hosting='shared' if kind == 'robot_host' else 'process', markers=kind == 'markers',
                      live_port=free_port() if kind == 'live_view' else None,
                      respawn_backoff=LONG_BACKOFF_S if long_outage else 0.5)


def _max_step(values: np.ndarray, times: np.ndarray, before: float) -> float:
    """The largest change between consecutive rows of ``values`` logged before ``before`` [m]."""
    v = values[times < before]
    return float(np.max(np.linalg.norm(np.diff(v, axis=0), axis=1)))


def _check_robot_resumed(bag, robot_id: int, kill_epoch: float) -> dict:
    """Robot ``robot_id`` came back where it was: its reference (leader frame) and its position within
    one tick's motion of its last ones before the kill, and its reference far from its start."""
    st = robot_statuses(bag, robot_id)
    # A restarted robot says STATE_WAITING (no reference published) until it hears the leader.
    before, after = st['time'] < kill_epoch, (st['time'] > kill_epoch) & (st['state'] != WAITING)
    assert before.any() and after.any(), f'robot {robot_id}: statuses before {before.sum()}, after {after.sum()}'
    tick_ref = _max_step(st['reference'], st['time'], kill_epoch)          # its largest reference step [m]
    tick_pos = HEX.robot_models[HEX.index_of(robot_id)].max_speed / HEX.rates.control_hz
    ref_jump = float(np.linalg.norm(st['reference'][after][0] - st['reference'][before][-1]))
    pos_jump = float(np.linalg.norm(st['position'][after][0] - st['position'][before][-1]))
    k = HEX.index_of(robot_id)
    start_ref = np.append(HEX.robots[k].initial_position - HEX.leader.path.position(HEX.leader.s0_initial), 0.0)
    from_start = float(np.linalg.norm(st['reference'][after][0] - start_ref))
    assert ref_jump <= tick_ref + 1e-9, f'robot {robot_id}: reference jumped {ref_jump} m at the restart (one tick: {tick_ref} m)'
    assert pos_jump <= tick_pos + 1e-9, f'robot {robot_id}: position jumped {pos_jump} m at the restart (one tick: {tick_pos} m)'
    assert from_start > 10 * max(ref_jump, 1e-4), f'robot {robot_id}: resumed {from_start} m from its start reference'
    return {'ref_jump': ref_jump, 'tick_ref': tick_ref, 'pos_jump': pos_jump, 'from_start': from_start}


def _largest_gap(times: np.ndarray, start: float, end: float) -> float:
    """The longest time in [start, end] without a message, ``times`` sorted [s]."""
    inside = times[(times > start) & (times < end)]
    return float(np.max(np.diff(np.concatenate([[start], inside, [end]]))))


def _recorder_file(log_dir, life: int) -> tuple[str, float] | None:
    """The file recorder life ``life`` (0: the first, n: restart n) opened and when [s; epoch], from its
    log; None if it was killed before it opened one."""
    log = log_dir / ('recorder.log' if life == 0 else f'recorder.restart{life}.log')
    for line in log.read_text(errors='replace').splitlines():
        if 'recording topics matching' in line:
            return line.split(' into ')[1].split(' ')[0].rsplit('/', 1)[1], float(line.split('[')[2].split(']')[0])
    return None


KINDS = ['robot', 'robot_host', 'range_sensor_sim', 'leader', 'monitor', 'markers', 'recorder', 'live_view']


@pytest.mark.parametrize('kind', KINDS)
def test_node_killed_once_and_the_graph_resumes(kind, tmp_path, background_run):
    out = tmp_path / 'run'
    run = background_run(SCENARIO, _kind_options(kind, out))
    run.wait_started()
    time.sleep(4.0)
    node = 'robot_2' if kind == 'robot' else kind
    kill = run.kill(node)
    summary = run.join(timeout=120.0)
    bag = out / 'bag'

    # The outage is listed, with the signal, and the node came back.
    outages = summary['outages']
    assert [o['node'] for o in outages] == [node], outages
    outage = outages[0]
    assert outage['signal'] == 'SIGKILL' and outage['exit_code'] == -9, outage
    assert outage['down_from_s'] < outage['restarted_s'] < outage['down_to_s'] < summary['duration_s'], outage
    assert summary['restarts'] == {node: 1}
    assert summary['formation_value_end'] < 0.1 * summary['formation_value_start'], summary
    back = kill.epoch + outage['down_to_s'] - outage['down_from_s']          # ~ when it was heard again [s; epoch]
    down = (kill.epoch + HEX.stale_timeout + 0.3, kill.epoch + LONG_BACKOFF_S)   # certainly down and stale

    ids = [int(i) for i in HEX.ids]
    if kind == 'robot':
        _check_robot_resumed(bag, 2, kill.epoch)
        # While robot 2 is down the others keep tracking, and the leader lists it as stale.
        during = states_between(bag, [i for i in ids if i != 2], *down)
        assert all(len(s) and np.all(s == TRACKING) for s in during.values()), during
        leader = leader_states(bag)
        window = (leader['time'] > down[0]) & (leader['time'] < down[1])
        assert window.any() and all(2 in leader['stale'][j] for j in np.flatnonzero(window)), leader['stale']
    elif kind == 'robot_host':
        for robot_id in ids:
            _check_robot_resumed(bag, robot_id, kill.epoch)
    elif kind in ('range_sensor_sim', 'leader'):
        # Its output is stale after stale_timeout: every robot holds until it is back.
        during = states_between(bag, ids, *down)
        assert all(len(s) and np.all(s == HOLDING) for s in during.values()), during
        after = states_between(bag, ids, back + 1.0, back + 3.0)
        assert all(np.any(s == TRACKING) for s in after.values()), after
    if kind == 'leader':
        leader = leader_states(bag)
        before, after = leader['time'] < kill.epoch, leader['time'] > kill.epoch
        s_before, s_after = leader['s0'][before][-1], leader['s0'][after][0]
        tick_s0 = float(np.max(np.diff(leader['s0'][before])))
        # It resumes where the robots extrapolated it to before they held: at most stale_timeout of its rate on.
        reach = leader['rate'][before][-1] * HEX.stale_timeout
        assert s_before > HEX.leader.s0_initial + 0.2, s_before
        assert s_before - 1e-9 <= s_after <= s_before + reach + 2 * tick_s0, (s_before, s_after, reach, tick_s0)
    if kind in ('monitor', 'markers'):
        topic = names.FORMATION_STATUS if kind == 'monitor' else names.MARKERS
        times = topic_times(bag, topic)
        assert np.sum(times > back) >= 5, f'{topic}: {np.sum(times > back)} messages after the restart'
    if kind == 'recorder':
        spans = file_spans(bag)
        assert [s.path.name for s in spans] == summary['bag_files'] and len(spans) == 2, summary['bag_files']
        lost = kill.epoch - spans[0].end_ns * 1e-9
        assert lost <= FLUSH_PERIOD_S + FLUSH_SLACK_S, f'the killed recorder lost its last {lost:.3f} s'
        # The gap between the files' log times is reported; what was published in it is not lost: the
        # transient-local writers deliver it to the restarted recorder (formation_ros.qos), which drops
        # only what the first file holds. Every status of every robot is in the bag: its stamps have
        # no hole as long as the outage (>= the 0.5 s back-off; the jitter of a loaded machine stays
        # below that), and no topic lost a message by its sequence numbers.
        assert summary['bag_file_gaps_s'][0] > 0, summary
        assert summary['messages_lost'] == 0, summary['recorder_counts']
        hole_limit = min(0.5, outage['down_to_s'] - outage['down_from_s'])
        for robot_id in ids:
            stamps = np.sort([conv.status_arrays(m.msg, validate=False).stamp_ns * 1e-9
                              for m in read_bag(bag, topics=[names.robot_topic(robot_id, names.STATUS)])])
            assert np.max(np.diff(stamps)) < hole_limit, (robot_id, float(np.max(np.diff(stamps))), hole_limit)
            assert np.min(np.diff(stamps)) > 0, f'robot {robot_id}: a status recorded twice'
        counts = topic_counts(bag)
        read = sum(1 for _ in read_bag(bag))
        assert read == sum(counts.values()) == summary['messages_recorded']
    assert processes_mentioning(str(out)) == []


def test_chaos_run_kills_a_random_node_every_5_s(tmp_path, background_run):
    """70 s of hexagon_global on wall time with --respawn; every 5 s up to 55 s one node is SIGKILLed
    (each kind at least once, then at random): the run completes and converges in the 15 s after the
    last kill, every outage is listed, the bag reads with every file, and each recorder kill lost at
    most one flush period, or nothing the writers still held (a restarted recorder still working
    through their history when it is killed again). (In a 60 s run the leader killed at 55 s held
    every robot for most of the last 5 s, so F at the end depended on how fast the box restarted it:
    1.2 x the bound in one CI run.)"""
    rng = random.Random(14)
    kinds = ['robot', 'range_sensor_sim', 'leader', 'monitor', 'markers', 'recorder']
    order = rng.sample(kinds, len(kinds)) + [rng.choice(kinds) for _ in range(5)]
    out = tmp_path / 'run'
    options = RunOptions(out_dir=out, duration=70.0, clock='wall', respawn=True, markers=True, quiet=True,
                         max_restarts=5)
    run = background_run(SCENARIO, options)
    start = run.wait_started()
    for n, kind in enumerate(order, start=1):
        time.sleep(max(0.0, start + 5.0 * n - time.time()))
        run.kill(f'robot_{rng.choice(HEX.ids.tolist())}' if kind == 'robot' else kind)
    summary = run.join(timeout=180.0)
    bag = out / 'bag'

    killed = [k.node for k in run.kills]
    assert sorted(o['node'] for o in summary['outages']) == sorted(killed), (summary['outages'], killed)
    # Every node came back, except perhaps one killed in the last seconds (a restart takes 2-5 s here).
    late = summary['duration_s'] - 8.0
    assert all(o['signal'] == 'SIGKILL' and o['restarted_s'] is not None
               and (o['down_to_s'] is not None or o['down_from_s'] > late) for o in summary['outages']), summary['outages']
    assert sum(summary['restarts'].values()) == len(killed)
    assert summary['formation_value_end'] <= 1e-3 * summary['formation_value_start'], summary
    assert summary['final_graph_class'] == 'global'

    # The bag opens with every file (one per recorder life that got as far as opening one), every
    # message readable; each killed recorder lost at most its flush period.
    spans = {s.path.name: s for s in file_spans(bag)}
    assert sorted(spans) == sorted(summary['bag_files']) and len(spans) <= 1 + len(run.kills)
    assert sum(1 for _ in read_bag(bag)) == sum(topic_counts(bag).values()) == summary['messages_recorded']
    losses = []
    assert all(k.node != 'range_sensor_sim' or not 25.0 < k.epoch - start < 50.0 for k in run.kills)  # the seed's order
    graph_sent = np.array(sorted(m.publish_time_ns for m in iter_raw_messages(bag, [names.SENSING_GRAPH]))) * 1e-9
    graph_counts = summary['recorder_counts'][names.SENSING_GRAPH]
    for life, k in enumerate(k for k in run.kills if k.node == 'recorder'):
        opened = _recorder_file(out / 'logs', life)
        if opened is None:
            losses.append(('killed while starting', 0.0))        # it had subscribed to nothing yet
            continue
        name, opened_at = opened
        span = spans[name]
        if span.message_count:
            # Its file ends at most a flush period before the kill; or later, if it was still working
            # through the writers' history after its own restart (4.1 s before the kill in one run),
            # and then what it had not written came again from the transient-local writers to the next
            # recorder: no sensing graph is missing by its sequence numbers (its sensor runs through
            # every recorder kill). The largest hole in its stamps around the kill is reported: the
            # sensor itself stalled for 2.0 s after a recorder's restart in one run, none lost.
            lost = k.epoch - span.end_ns * 1e-9
            gap = _largest_gap(graph_sent, k.epoch - 2.0, k.epoch + 3.0)
            assert lost <= FLUSH_PERIOD_S + FLUSH_SLACK_S or graph_counts['lost'] == 0, \
                f'recorder killed at {k.epoch}: lost its last {lost:.3f} s, and {graph_counts["lost"]} of ' \
                f'{names.SENSING_GRAPH} are missing (largest hole around the kill {gap:.2f} s)'
        else:
            # Killed before its first message was flushed: it must have been killed within its first
            # seconds (discovering and matching the topics), not after running unflushed.
            lost = k.epoch - opened_at
            assert lost <= 2.0, f'recorder life {life} ran {lost:.2f} s and left no message in {name}'
        losses.append((name, round(lost, 3), round(gap, 2) if span.message_count else None))
    print(f'chaos: {len(killed)} kills survived ({", ".join(killed)}), {sum(summary["restarts"].values())} restarts, '
          f'recorder (file, its last message before the kill [s], the largest hole of the sensing graph '
          f'in the bag around it [s]) {losses}, sensing graphs lost {graph_counts["lost"]}, '
          f'bag files {summary["bag_files"]}, gaps {summary["bag_file_gaps_s"]} s, F {summary["formation_value_start"]:.3g}'
          f' -> {summary["formation_value_end"]:.3g} m^4, outages '
          f'{[(o["node"], o["down_to_s"] and round(o["down_to_s"] - o["down_from_s"], 2)) for o in summary["outages"]]}')
    assert processes_mentioning(str(out)) == []
