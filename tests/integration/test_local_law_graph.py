"""Integration: the ROS graph running Section 3.3's local law equals the batch simulator, tick by tick."""

from __future__ import annotations

import pytest
import yaml

from formation_core.potentials import min_pairwise_distance
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_bag import read_bag
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import codes, names

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

pytestmark = pytest.mark.integration

DURATION_S = 12.0          # the triangle settles within about 2 s; the rest is the moving leader
MIN_APPROACH_M = 0.9       # the batch's closest approach is 0.984 m


def test_local_law_graph_equals_the_batch_simulator(tmp_path):
    path = CONFIG / 'triangle_local.yaml'
    scenario = load_scenario(path)
    assert {law.type for law in scenario.robot_laws} == {'social_potential'}
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=DURATION_S, quiet=True))
    assert processes_mentioning(str(out)) == []

    # Every robot was started with the local law and its cut-off at its own range.
    for robot in scenario.robots:
        params = yaml.safe_load((out / 'params' / f'robot_{robot.id}.yaml').read_text())
        p = params[f'{names.robot_namespace(robot.id)}/robot_agent']['ros__parameters']
        assert p['coordination_law'] == 'social_potential' and p['sensing_range_m'] == robot.sensing_range

    batch = simulate(scenario, duration=DURATION_S)
    graph = assert_lockstep_run_equals_batch(scenario, out, DURATION_S, summary, batch=batch)
    assert summary['final_graph_class'] == 'global'

    # The robots ran the potential: its energy is negative at the pair equilibrium (F's is >= 0).
    energies = [msg.local_formation_value
                for _, _, _, msg in read_bag(out / 'bag', topics=[names.robot_topic(i, names.STATUS)
                                                                   for i in scenario.ids])
                if msg.state == codes.STATE_TRACKING]
    assert energies and energies[-1] < 0.0

    # Collision-free, and the closest approach is the batch's.
    closest = min_pairwise_distance(graph['positions']).min()
    assert closest == pytest.approx(batch.min_distance, abs=1e-9)
    assert closest > MIN_APPROACH_M, closest
