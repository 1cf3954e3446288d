"""Integration: lock-step runs in which robot processes are SIGKILLed and restarted (``--respawn``).

A restarted robot resumes the tick of its last status with the plant state that status carries
(position, a double integrator's velocity, a unicycle's heading and forward speed) and its
reference, and takes the inputs it missed from the lock-step writers' history (transient local),
so the run still equals the batch simulator tick for tick, lists the outage with its ticks, and
records every tick's status of the killed robot exactly once.
"""

from __future__ import annotations

import time

import pytest

from formation_bag import read_bag
from formation_core.scenario import load_scenario
from formation_coordinator.runner import RunOptions
from formation_ros import conversions as conv
from formation_ros import names

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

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
    for robot_id in victims:
        counts = _statuses_by_tick(run.out / 'bag', robot_id, hz)
        assert sorted(counts) == list(range(ticks + 1)), robot_id
        twice = {k: c for k, c in counts.items() if k > 0 and c != 1}
        assert not twice, f'robot {robot_id}: statuses recorded more than once by tick {twice}'
    resumed = [p for p in (run.out / 'params').glob('robot_*.restart1.yaml')]
    assert len(resumed) == len(victims) and all('resume_plant_state' in p.read_text() for p in resumed)
    assert processes_mentioning(str(run.out)) == []
    print(f'\n{name}: outages {[(o["node"], o["down_at_tick"], o["back_at_tick"]) for o in outages]}')
