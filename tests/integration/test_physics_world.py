"""Integration: the robots' bodies in the MuJoCo physics world (physics_world node), driven over
cmd_vel and read over odom by the robots' external plant.

Lock-step: the run equals the batch simulator with the same world as its plant (1e-9 in every
tick's positions, references, F and class), its contacts and saturated motors are the batch's, and
two runs record the same bag. Wall time: the world runs at real time and the team converges.
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import yaml

from formation_bag import iter_raw_messages, read_bag
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_core.world import world_summary
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import names
from physics_world.plant import WorldPlant

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

pytestmark = pytest.mark.integration

DURATION_S = 6.0


def _short(name: str, tmp_path: pathlib.Path, duration: float) -> pathlib.Path:
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    data['duration'] = duration
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize('name, hosting', [('hexagon_mujoco', 'process'), ('hexagon_mujoco_mixed', 'process'),
                                           ('hexagon_mujoco_mixed', 'shared'), ('hexagon_swap_mujoco', 'process')])
def test_lockstep_with_the_world_equals_the_batch_with_the_world(name, hosting, tmp_path):
    path = _short(name, tmp_path, DURATION_S)
    scenario = load_scenario(path)
    summary = run_scenario(path, RunOptions(out_dir=tmp_path / 'run', quiet=True, hosting=hosting))
    plant = WorldPlant(scenario)
    batch = simulate(scenario, duration=DURATION_S, world_plant=plant)
    graph = assert_lockstep_run_equals_batch(scenario, tmp_path / 'run', DURATION_S, summary, batch=batch)
    if scenario.safety is not None:                  # the barrier held the same robots at the same ticks
        np.testing.assert_array_equal(graph['safety_active'][1:], batch.barrier_held[1:])
        assert batch.barrier_held.any()
    expected = world_summary([r.contacts for r in plant.reports], [r.saturated for r in plant.reports], scenario.ids,
                             1.0 / scenario.rates.control_hz)
    assert summary['world'] == {'periods': round(DURATION_S * scenario.rates.control_hz), **expected}
    odom = [m for m in read_bag(tmp_path / 'run' / 'bag', topics=[names.robot_topic(0, 'odom')])]
    assert odom and all(m.msg.header.frame_id == 'odom' and m.msg.child_frame_id == 'base_link' for m in odom)
    assert processes_mentioning(str(tmp_path / 'run')) == []
    print(f'\n{name} {hosting}: F {summary["formation_value_start"]:.4g} -> {summary["formation_value_end"]:.4g}, '
          f'world {summary["world"]}')


#: Topics whose messages carry wall time (the runner's start command) and are left out of the comparison.
WALL_TOPICS = {names.START}


def _messages(bag) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for topic, _, _, data in iter_raw_messages(bag):
        if topic not in WALL_TOPICS:
            out.setdefault(topic, []).append(bytes(data))
    return out


def _stamped_sorted(messages: dict[str, list[bytes]]) -> dict[str, list[bytes]]:
    """Each topic's messages of the ticks after t_0 in stamp order (a recorder may receive a tick's
    topics interleaved differently). The announcements of t_0 are left out: each node repeats its
    state of t_0 until the run starts (a robot WAITING until its inputs of t_0 are in, then
    READY), as often as discovery took."""
    return {topic: sorted((d for d in datas if d[4:12] != bytes(8)), key=lambda d: d[4:12])
            for topic, datas in messages.items()}


def test_two_lockstep_runs_with_the_world_record_the_same_bag(tmp_path):
    path = _short('hexagon_mujoco', tmp_path, 4.0)
    bags = []
    for k in range(2):
        run_scenario(path, RunOptions(out_dir=tmp_path / f'run{k}', quiet=True))
        bags.append(_stamped_sorted(_messages(tmp_path / f'run{k}' / 'bag')))
    assert bags[0].keys() == bags[1].keys()
    different = [t for t in bags[0] if bags[0][t] != bags[1][t]]
    assert not different, f'topics that differ between the two runs: {different}'
    assert len(bags[0][names.WORLD_STATUS]) == round(4.0 * 20.0)


def test_wall_time_world_runs_at_real_time_and_the_team_converges(tmp_path):
    path = _short('hexagon_mujoco', tmp_path, 30.0)
    summary = run_scenario(path, RunOptions(out_dir=tmp_path / 'run', clock='wall', quiet=True))
    stamps = np.array([m.msg.header.stamp.sec + 1e-9 * m.msg.header.stamp.nanosec
                       for m in read_bag(tmp_path / 'run' / 'bag', topics=[names.WORLD_STATUS])])
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert rate == pytest.approx(20.0, rel=0.05), rate
    assert summary['formation_value_true_end'] <= 0.1 * summary['formation_value_true_start'], summary
    print(f'\nwall: world at {rate:.2f} Hz, F(true) {summary["formation_value_true_start"]:.4g} -> '
          f'{summary["formation_value_true_end"]:.4g}')
