"""Integration: lock-step runs in which nodes are SIGKILLed and restarted (``--respawn``).

A restarted node resumes the tick of its last output: a robot with the plant state its status
carries (position, a double integrator's velocity, a unicycle's heading and forward speed), its
reference and its counts; a robot host each of its robots at one tick; the leader its s0; the sensor
its delay line, with keyed draws. It takes the inputs it missed from the lock-step writers' history
(transient local), so the run still equals the batch simulator tick for tick, lists the outage
with its ticks, records every tick's message exactly once and has nothing ``unrecovered``.
"""

from __future__ import annotations

import random
import time

import pytest

from formation_bag import read_bag
from formation_core.scenario import load_scenario
from formation_coordinator.runner import RunOptions
from formation_ros import conversions as conv
from formation_ros import names

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning
from .ports import PortTaken, live_view_port_taken, on_free_port

pytestmark = pytest.mark.integration

DURATION_S = 8.0
#: The waiting nodes' patience [s] from a restart: more than a robot process takes to come up on a
#: loaded machine (interpreter, DDS start, discovery; 1-3 s measured here).
STEP_TIMEOUT_S = 6.0
#: The back-off before a restart [s]: longer than the step timeout, so a sensor or leader that
#: counted it from the kill would go on without the robot (the outage topic makes them wait).
BACKOFF_S = 8.0


def _statuses_by_tick(bag, robot_id: int, hz: float) -> dict[int, int]:
    """How many statuses of each tick robot ``robot_id`` has in the bag."""
    counts: dict[int, int] = {}
    for m in read_bag(bag, topics=[names.robot_topic(robot_id, names.STATUS)]):
        k = round(conv.status_arrays(m.msg, validate=False).stamp_ns * hz * 1e-9)
        counts[k] = counts.get(k, 0) + 1
    return counts


@pytest.mark.parametrize('name, victims', [('triangle_noisy', [1]), ('hexagon_mixed', [2, 4])])
def test_robots_killed_in_lockstep_come_back_at_their_tick_and_the_run_equals_the_batch(name, victims, tmp_path,
                                                                                       background_run):
    """``victims`` are killed one after the other (hexagon_mixed: a double integrator, then a
    unicycle) while the run is paced at 2 x real time, and each stays down for a back-off longer
    than the step timeout: the others wait for it, and the run is exact nonetheless."""
    path = CONFIG / f'{name}.yaml'
    scenario = load_scenario(path)
    options = RunOptions(out_dir=tmp_path / 'run', duration=DURATION_S, respawn=True, quiet=True,
                         real_time_factor=2.0, step_timeout=STEP_TIMEOUT_S, respawn_backoff=BACKOFF_S)
    run = background_run(path, options)
    run.wait_started()
    for robot_id in victims:
        time.sleep(1.0)                              # the clock runs on between the kills (not a wait for an event)
        run.kill(f'robot_{robot_id}')
        time.sleep(0.5)
    summary = run.join(timeout=300.0)

    outages = summary['outages']
    assert [o['node'] for o in outages] == [f'robot_{i}' for i in victims], outages
    hz = scenario.rates.control_hz
    ticks = round(DURATION_S * hz)
    for outage in outages:
        assert outage['signal'] == 'SIGKILL', outage
        assert outage['restarted_s'] - outage['down_from_s'] >= BACKOFF_S > STEP_TIMEOUT_S, outage
        assert 0 < outage['down_at_tick'] < outage['back_at_tick'] <= ticks, outage
        assert outage['back_at_tick'] == outage['down_at_tick'] + 1, outage      # the next tick, none skipped
    assert summary['restarts'] == {f'robot_{i}': 1 for i in victims}
    assert_lockstep_run_equals_batch(scenario, run.out, DURATION_S, summary)
    _assert_every_tick_once(run.out / 'bag', scenario, ticks, summary)
    resumed = [p for p in (run.out / 'params').glob('robot_*.restart1.yaml')]
    assert len(resumed) == len(victims)
    assert all('resume_plant_state' in p.read_text() and 'resume_dropped_messages' in p.read_text() for p in resumed)
    assert processes_mentioning(str(run.out)) == []
    print(f'\n{name}: outages {[(o["node"], o["down_at_tick"], o["back_at_tick"]) for o in outages]}')


def _assert_every_tick_once(bag, scenario, ticks: int, summary: dict) -> None:
    """Every robot's status of every tick 0..N is in the bag, each of 1..N exactly once, across its
    files; and the summary found nothing unrecovered: no stamped topic repeats or lacks a tick
    (summary.tick_record), no message lost, no outages overlapping, every tick in lock-step."""
    for robot_id in scenario.ids:
        counts = _statuses_by_tick(bag, int(robot_id), scenario.rates.control_hz)
        assert sorted(counts) == list(range(ticks + 1)), robot_id
        twice = {k: c for k, c in counts.items() if k > 0 and c != 1}
        assert not twice, f'robot {robot_id}: statuses recorded more than once by tick {twice}'
    assert summary['unrecovered'] == [], summary['unrecovered']


#: Each node kind killed once, at a random tick, in its own lock-step run of a noisy scenario
#: (triangle_noisy: sensor latency 0.1 s, so a restarted sensor must refill its delay line; noise and
#: detection, so its draws are keyed), a heterogeneous one (hexagon_mixed: double integrators,
#: unicycles, single integrators) and that team hosted in one robot_host. ``robot`` is robot 1, or
#: the robot host.
RUNS = [('triangle_noisy', 'process'), ('hexagon_mixed', 'process'), ('hexagon_mixed', 'shared')]
NODE_KINDS = ['robot', 'range_sensor_sim', 'leader', 'monitor', 'recorder']
CASES = [(name, hosting, kind) for name, hosting in RUNS for kind in NODE_KINDS] + [('triangle_noisy', 'process',
                                                                                      'markers')]


@pytest.mark.parametrize('name, hosting, kind', CASES)
def test_each_node_killed_in_lockstep_resumes_its_tick_and_the_run_equals_the_batch(name, hosting, kind, tmp_path,
                                                                                   background_run):
    path = CONFIG / f'{name}.yaml'
    scenario = load_scenario(path)
    options = RunOptions(out_dir=tmp_path / 'run', duration=DURATION_S, respawn=True, quiet=True, hosting=hosting,
                         real_time_factor=2.0, markers=kind == 'markers')
    node = ('robot_host' if hosting == 'shared' else 'robot_1') if kind == 'robot' else kind
    run = background_run(path, options)
    run.wait_started()
    time.sleep(random.Random().uniform(0.5, 2.5))   # a random tick (not a wait for an event)
    run.kill(node)
    summary = run.join(timeout=300.0)

    outages = summary['outages']
    assert [o['node'] for o in outages] == [node] and outages[0]['signal'] == 'SIGKILL', outages
    # Markers publish on the sim clock, which stops at the last tick: one restarted late is not heard.
    assert outages[0]['down_to_s'] is not None or kind == 'markers', outages
    if kind == 'robot':                              # back at the next tick, none skipped
        assert 0 < outages[0]['down_at_tick'] < outages[0]['back_at_tick'] <= outages[0]['down_at_tick'] + 1, outages
        resumed = (run.out / 'params' / f'{node}.restart1.yaml').read_text()
        assert resumed.count('resume_tick') == (scenario.size if hosting == 'shared' else 1), resumed
    assert_lockstep_run_equals_batch(scenario, run.out, DURATION_S, summary)
    _assert_every_tick_once(run.out / 'bag', scenario, round(DURATION_S * scenario.rates.control_hz), summary)
    if kind == 'recorder':
        assert len(summary['bag_files']) == 2, summary['bag_files']
    assert processes_mentioning(str(run.out)) == []
    print(f'\n{name} {hosting} {kind}: outage {outages[0]}')


def test_a_live_view_killed_in_lockstep_serves_again_and_the_run_equals_the_batch(tmp_path, background_run):
    """The live view is outside the dataflow: killed, it is restarted (back once its port serves) and
    the run is exact."""
    path = CONFIG / 'triangle_noisy.yaml'
    scenario = load_scenario(path)

    def attempt(port: int):
        run = background_run(path, RunOptions(out_dir=tmp_path / f'run-{port}', duration=DURATION_S, respawn=True,
                                              quiet=True, real_time_factor=2.0, live_port=port))
        run.wait_started()
        if live_view_port_taken(run.out / 'logs'):
            run.wait_ended()
            raise PortTaken(f'the live view of {run.out} found port {port} taken')
        return run

    run = on_free_port(attempt)
    time.sleep(1.0)                                  # the clock runs 1 s of wall time first (not a wait for an event)
    run.kill('live_view')
    summary = run.join(timeout=300.0)
    outages = summary['outages']
    assert [o['node'] for o in outages] == ['live_view'] and outages[0]['down_to_s'] is not None, outages
    assert_lockstep_run_equals_batch(scenario, run.out, DURATION_S, summary)
    _assert_every_tick_once(run.out / 'bag', scenario, round(DURATION_S * scenario.rates.control_hz), summary)
    assert processes_mentioning(str(run.out)) == []


def _wait_back(run, node: str, timeout: float = 60.0) -> None:
    """Wait until the runner logs that ``node`` is back after its restart."""
    log = run.out / 'logs' / 'respawn.log'
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.is_file() and f'{node} is back' in log.read_text(errors='replace'):
            return
        time.sleep(0.1)
    raise AssertionError(f'{node} was not back within {timeout:g} s')


def test_lockstep_chaos_run_kills_every_node_kind_in_turn_and_still_equals_the_batch(tmp_path, background_run):
    """Every node kind of the dataflow, and the recorder, SIGKILLed in turn (a random order, seeded)
    in one lock-step run of triangle_noisy paced at real time, each 1 s after the one before is back
    (overlapping outages are docs/faults.md's limitation): every outage is listed, the run equals
    the batch simulator tick for tick, and the bag holds every tick's status once."""
    path = CONFIG / 'triangle_noisy.yaml'
    scenario = load_scenario(path)
    duration = 40.0                                  # outlasts the kills: the clock catches up after each outage
    victims = ['robot_1', 'range_sensor_sim', 'leader', 'monitor', 'recorder', 'robot_3']
    random.Random(30).shuffle(victims)
    options = RunOptions(out_dir=tmp_path / 'run', duration=duration, respawn=True, quiet=True, real_time_factor=1.0)
    run = background_run(path, options)
    run.wait_started()
    for node in victims:
        time.sleep(1.0)                              # the clock runs 1 s between outages (not a wait for an event)
        run.kill(node, timeout=30.0)
        _wait_back(run, node)
    summary = run.join(timeout=400.0)

    outages = summary['outages']
    assert [o['node'] for o in outages] == victims, outages
    assert all(o['signal'] == 'SIGKILL' and o['down_to_s'] is not None for o in outages), outages
    assert_lockstep_run_equals_batch(scenario, run.out, duration, summary)
    _assert_every_tick_once(run.out / 'bag', scenario, round(duration * scenario.rates.control_hz), summary)
    assert processes_mentioning(str(run.out)) == []
    print(f'\nchaos: {[(o["node"], o["down_at_tick"], o["back_at_tick"]) for o in outages]}')
