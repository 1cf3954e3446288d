"""Integration: nodes killed with SIGKILL mid-run and restarted by the runner (``--respawn``, wall time).

Each node kind is killed once in its own short run of hexagon_global, and the graph resumes and
converges (F down to 1e-3 of its start, as in the other fault tests): a robot from its last
reference and position (within what one control step moves them, not from its start), the leader
from its s0, the recorder into the same bag (a new file, the gap between the files reported, and
nothing lost: the transient-local writers deliver what was published while no recorder ran), the
live view serves a Foxglove client again; while the sensor or the leader is down every robot
holds, while a robot is down the others keep tracking and the leader lists it as stale. The chaos
run kills a random node every 5 s up to 55 s, each kind at least once, and the formation still
converges.
"""

from __future__ import annotations

import asyncio
import random
import threading
import time

import numpy as np
import pytest

from formation_bag import CdrCodec, file_spans, iter_raw_messages, read_bag, topic_counts
from formation_bag.reader import file_messages
from formation_core.scenario import load_scenario
from formation_coordinator.runner import RunOptions
from formation_ros import conversions as conv
from formation_ros import names

from .fault_helpers import (HOLDING, TRACKING, WAITING, leader_states, pids_of, robot_statuses, states_between,
                            topic_times, wait_until)
from .graph_helpers import CONFIG, processes_mentioning
from .ports import PortTaken, live_view_port_taken, on_free_port
from .test_live_view import watch

pytestmark = pytest.mark.integration

SCENARIO = CONFIG / 'hexagon_global.yaml'
HEX = load_scenario(SCENARIO)
FLUSH_PERIOD_S = 0.5            # the recorder's default flush_period_s
#: Timer jitter of a loaded 2-core machine on top of the flush period [s].
FLUSH_SLACK_S = 0.25
#: F at the end of every run, relative to F at its start (as the fuzz and chaos tests ask).
CONVERGED = 1e-3
#: A resumed robot's first status after its restart lies within one control step of its last one
#: before the kill, up to this [m] (the resume parameters pass through YAML as decimal text).
RESUME_TOLERANCE_M = 1e-9


#: The back-off of the runs whose outage must outlast the stale timeout (robot, sensor, leader) [s]:
#: no restart starts before kill + LONG_BACKOFF_S, so (kill + stale_timeout + 0.3, kill + LONG_BACKOFF_S)
#: is a window in which the node is certainly down and its data certainly stale.
LONG_BACKOFF_S = 2.0


def _kind_options(kind: str, out, live_port: int | None = None) -> RunOptions:
    # The long outages (robot, sensor, leader) get 6 s more to recover: a killed robot comes back ~c0 x
    # outage behind and pulls its partners (F rises, then falls again over ~6 s; longer on a loaded box).
    # The live view's too: a client must connect to the restarted server and be served while the run goes on.
    long_run = kind in ('robot', 'range_sensor_sim', 'leader', 'live_view')
    long_outage = kind in ('robot', 'range_sensor_sim', 'leader')
    return RunOptions(out_dir=out, duration=18.0 if long_run else 12.0, clock='wall', respawn=True, quiet=True,
                      hosting='shared' if kind == 'robot_host' else 'process', markers=kind == 'markers',
                      live_port=live_port, respawn_backoff=LONG_BACKOFF_S if long_outage else 0.5)


def _start(kind: str, tmp_path, background_run):
    """``(run, live port or None)``: the kind's run, started (the leader got the start command). The
    live view's run is on a candidate port, and on another one if its live view found it taken."""
    if kind != 'live_view':
        run = background_run(SCENARIO, _kind_options(kind, tmp_path / 'run'))
        run.wait_started()
        return run, None

    def attempt(port: int):
        run = background_run(SCENARIO, _kind_options(kind, tmp_path / f'run-{port}', port))
        run.wait_started()
        log = run.out / 'logs' / 'live_view.log'
        wait_until(lambda: live_view_port_taken(run.out / 'logs')
                   or (log.is_file() and 'Foxglove WebSocket on ws://' in log.read_text(errors='replace')),
                   30.0, 'the live view to serve or to find its port taken')
        if live_view_port_taken(run.out / 'logs'):
            run.wait_ended()
            raise PortTaken(f'the live view of {run.out} found port {port} taken')
        return run, port
    return on_free_port(attempt)


def _check_robot_resumed(bag, robot_id: int, kill_epoch: float) -> dict:
    """Robot ``robot_id`` came back where it was: its first status after the restart within what one
    control step can move it of its last one before the kill, and its reference far from its start.

    One step moves the position at most max_speed / control_hz, and the reference x~_id (leader
    frame) at most h |grad f_i| with the step h <= c / control_hz (formation_core.reference.bounded_step;
    |grad f_i| as the statuses before the kill report it). A robot restarted from its initial state
    instead jumps by the way it came since the start."""
    st = robot_statuses(bag, robot_id)
    # A restarted robot says STATE_WAITING (no reference published) until it hears the leader.
    before, after = st['time'] < kill_epoch, (st['time'] > kill_epoch) & (st['state'] != WAITING)
    assert before.any() and after.any(), f'robot {robot_id}: statuses before {before.sum()}, after {after.sum()}'
    last, first = np.flatnonzero(before)[-1], np.flatnonzero(after)[0]
    dt = 1.0 / HEX.rates.control_hz
    step_pos = HEX.robot_models[HEX.index_of(robot_id)].max_speed * dt
    # The step out of either of the last two statuses before the kill (the runner's watcher may not
    # have held the very last one when it wrote the resume parameters); not out of the first one after,
    # whose gradient is as wrong as a wrongly resumed reference.
    step_ref = HEX.c * dt * float(np.max(st['gradient_norm'][[max(last - 1, 0), last]]))
    ref_jump = float(np.linalg.norm(st['reference'][first] - st['reference'][last]))
    pos_jump = float(np.linalg.norm(st['position'][first] - st['position'][last]))
    k = HEX.index_of(robot_id)
    start_ref = np.append(HEX.robots[k].initial_position - HEX.leader.path.position(HEX.leader.s0_initial), 0.0)
    from_start = float(np.linalg.norm(st['reference'][first] - start_ref))
    assert ref_jump <= step_ref + RESUME_TOLERANCE_M, \
        f'robot {robot_id}: reference jumped {ref_jump} m at the restart (one step moves it at most {step_ref} m)'
    assert pos_jump <= step_pos + RESUME_TOLERANCE_M, \
        f'robot {robot_id}: position jumped {pos_jump} m at the restart (one step moves it at most {step_pos} m)'
    assert from_start > 10 * max(ref_jump, 1e-4), f'robot {robot_id}: resumed {from_start} m from its start reference'
    return {'ref_jump': ref_jump, 'step_ref': step_ref, 'pos_jump': pos_jump, 'from_start': from_start}


def _check_live_view_serves_again(run, kill, port: int, timeout: float = 30.0) -> dict:
    """A Foxglove client connected after the killed live view is gone (so to its restarted server)
    gets the graph's channels advertised and messages stamped after the kill on the topics it
    subscribes to (test_live_view.watch: /formation/status and /robot_1/pose)."""
    wait_until(lambda: kill.pid not in pids_of(run.out, 'live_view'), 10.0, 'the killed live view to be gone')
    seen = {'advertised': {}, 'messages': []}
    done = threading.Event()
    client = threading.Thread(target=lambda: asyncio.run(watch(port, done, seen)), daemon=True)
    client.start()
    codecs = {}

    def stamps(topic: str) -> list[float]:
        out = []
        for t, schema_name, _, data in list(seen['messages']):
            if t == topic:
                codec = codecs.setdefault(schema_name, CdrCodec(schema_name))
                out.append(conv.stamp_seconds(codec.decode(data).header.stamp))
        return out

    graph_topics = [names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS,
                    *(t for i in HEX.ids.tolist() for t in (names.robot_topic(i, names.POSE),
                                                            names.robot_topic(i, names.STATUS)))]

    def served() -> bool:         # each channel is advertised once the new server has discovered its topic
        return (all(sum(s > kill.epoch for s in stamps(topic)) >= 5 for topic in ('/formation/status', '/robot_1/pose'))
                and all(t in seen['advertised'] for t in graph_topics))
    try:
        wait_until(served, timeout, f'the restarted live view on port {port} to advertise the graph and serve messages',
                   lambda: f'advertised {sorted(seen["advertised"])}, {len(seen["messages"])} messages')
    finally:
        done.set()
        client.join(timeout=10)
    missing = [t for t in graph_topics if t not in seen['advertised']]
    assert missing == [], f'the restarted live view did not advertise {missing}'
    return {topic: len(stamps(topic)) for topic in ('/formation/status', '/robot_1/pose')}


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
    run, port = _start(kind, tmp_path, background_run)
    out = run.out
    time.sleep(4.0)                                  # the graph runs 4 s before the kill (not a wait for an event)
    node = 'robot_2' if kind == 'robot' else kind
    kill = run.kill(node)
    served = _check_live_view_serves_again(run, kill, port) if kind == 'live_view' else None
    summary = run.join(timeout=120.0)
    bag = out / 'bag'

    # The outage is listed, with the signal, and the node came back.
    outages = summary['outages']
    assert [o['node'] for o in outages] == [node], outages
    outage = outages[0]
    assert outage['signal'] == 'SIGKILL' and outage['exit_code'] == -9, outage
    assert outage['down_from_s'] < outage['restarted_s'] < outage['down_to_s'] < summary['duration_s'], outage
    assert summary['restarts'] == {node: 1}
    print(f'\n{kind}: F {summary["formation_value_start"]:.3g} -> {summary["formation_value_end"]:.3g} m^4')
    assert summary['formation_value_end'] <= CONVERGED * summary['formation_value_start'], summary
    back = kill.epoch + outage['down_to_s'] - outage['down_from_s']          # ~ when it was heard again [s; epoch]
    down = (kill.epoch + HEX.stale_timeout + 0.3, kill.epoch + LONG_BACKOFF_S)   # certainly down and stale

    ids = [int(i) for i in HEX.ids]
    if kind == 'robot':
        print(f'\nrobot 2 resumed: {_check_robot_resumed(bag, 2, kill.epoch)}')
        # While robot 2 is down the others keep tracking, and the leader lists it as stale.
        during = states_between(bag, [i for i in ids if i != 2], *down)
        assert all(len(s) and np.all(s == TRACKING) for s in during.values()), during
        leader = leader_states(bag)
        window = (leader['time'] > down[0]) & (leader['time'] < down[1])
        assert window.any() and all(2 in leader['stale'][j] for j in np.flatnonzero(window)), leader['stale']
    elif kind == 'robot_host':
        resumed = {robot_id: _check_robot_resumed(bag, robot_id, kill.epoch) for robot_id in ids}
        print(f'\nhosted robots resumed: {resumed}')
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
    if kind == 'live_view':
        print(f'\nrestarted live view served {served} messages (/formation/status, /robot_1/pose)')
    assert processes_mentioning(str(out)) == []


def test_chaos_run_kills_a_random_node_every_5_s(tmp_path, background_run):
    """70 s of hexagon_global on wall time with --respawn; every 5 s up to 55 s one node is SIGKILLed
    (each kind at least once, then at random): the run completes and converges in the 15 s after the
    last kill, every outage is listed, the bag reads with every file, no sensing graph is missing
    (what a killed recorder had not written came to the next one from the transient-local writers),
    and each recorder killed while writing live messages lost at most one flush period of them (one
    still working through the writers' history after its own restart is behind by that history, not
    by a flush period). (In a 60 s run the leader killed at 55 s held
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
    # message readable; what each killed recorder lost is checked below.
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
            # Its file ends at most a flush period before the kill, if the last message it wrote came
            # live (received as published). If it came from a writer's history (received long after
            # it was published: the restarted recorder was still working through the history the
            # writers handed it, 4.1 s before the kill in one run), the recorder was behind by that
            # history, and what it had not written came again to the next recorder: no sensing graph
            # is missing (asserted below for the whole run). The largest hole in the sensing graph's
            # stamps around the kill is reported: the sensor itself stalled for 2.0 s after a
            # recorder's restart in one run, none lost.
            lost = k.epoch - span.end_ns * 1e-9
            gap = _largest_gap(graph_sent, k.epoch - 2.0, k.epoch + 3.0)
            last = max((m for _, _, m in file_messages(span.path)), key=lambda m: m.log_time)
            waited = (last.log_time - last.publish_time) * 1e-9        # published -> received by this recorder [s]
            live = waited <= FLUSH_PERIOD_S + FLUSH_SLACK_S
            if live:
                assert lost <= FLUSH_PERIOD_S + FLUSH_SLACK_S, \
                    f'recorder killed at {k.epoch}: lost its last {lost:.3f} s of live messages (largest hole ' \
                    f'of {names.SENSING_GRAPH} around the kill {gap:.2f} s)'
        else:
            # Killed before its first message was flushed: it must have been killed within its first
            # seconds (discovering and matching the topics), not after running unflushed.
            lost = k.epoch - opened_at
            assert lost <= 2.0, f'recorder life {life} ran {lost:.2f} s and left no message in {name}'
        losses.append((name, round(lost, 3), round(gap, 2) if span.message_count else None,
                       ('live' if live else 'history') if span.message_count else None))
    print(f'chaos: {len(killed)} kills survived ({", ".join(killed)}), {sum(summary["restarts"].values())} restarts, '
          f'recorder (file, its last message before the kill [s], the largest hole of the sensing graph '
          f'in the bag around it [s], its last message live or from history) {losses}, sensing graphs lost '
          f'{graph_counts["lost"]}, '
          f'bag files {summary["bag_files"]}, gaps {summary["bag_file_gaps_s"]} s, F {summary["formation_value_start"]:.3g}'
          f' -> {summary["formation_value_end"]:.3g} m^4, outages '
          f'{[(o["node"], o["down_to_s"] and round(o["down_to_s"] - o["down_from_s"], 2)) for o in summary["outages"]]}')
    # Nothing the writers held is lost: every sensing graph is in the bag, by its sequence numbers
    # (its sensor runs through every recorder kill: the seed's order above).
    assert graph_counts['lost'] == 0, graph_counts
    assert processes_mentioning(str(out)) == []
