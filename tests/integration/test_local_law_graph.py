"""Integration: the ROS graph running Section 3.3's local law agrees with the batch simulator."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from formation_core.formation import pair_distances
from formation_core.potentials import min_pairwise_distance
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_coordinator.bagio import read_bag
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import names

from .graph_helpers import CONFIG, final_positions, processes_mentioning

pytestmark = pytest.mark.integration

# The graph runs asynchronously on wall time, the batch simulator in lock-step; both settle in
# the same equilibrium (an equilateral triangle, sides 0.996 m, within 2 s of batch time), so the
# final pair distances agree to within this [m].
SHAPE_TOLERANCE_M = 0.02
LABELS = {0: 'global', 1: 'weakly_connected', 2: 'disconnected'}


def test_local_law_graph_agrees_with_the_batch_simulator(tmp_path):
    path = CONFIG / 'triangle_local.yaml'
    scenario = load_scenario(path)
    assert {law.type for law in scenario.robot_laws} == {'social_potential'}
    duration = 15.0
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=duration, quiet=True))
    assert processes_mentioning(str(out)) == []

    # Every robot was started with the local law and its cut-off at its own range.
    for robot in scenario.robots:
        params = yaml.safe_load((out / 'params' / f'robot_{robot.id}.yaml').read_text())
        p = params[f'{names.robot_namespace(robot.id)}/robot_agent']['ros__parameters']
        assert p['coordination_law'] == 'social_potential' and p['sensing_range_m'] == robot.sensing_range

    batch = simulate(scenario, duration=duration)
    graph_final = final_positions(out / 'bag', scenario.ids)[:, :2]
    np.testing.assert_allclose(pair_distances(graph_final, scenario.formation),
                               pair_distances(batch.positions[-1], scenario.formation), atol=SHAPE_TOLERANCE_M)

    # Same final class, read from the bag's monitor status.
    last = None
    for _, _, _, msg in read_bag(out / 'bag', topics=['/formation/status']):
        if msg.graph_class != 255:
            last = msg.graph_class
    assert LABELS[last] == batch.final_class.label == summary['final_graph_class'] == 'global', summary

    # The robots ran the potential (its energy is negative at the pair equilibrium, F's is >= 0)
    # and the graph's closest approach is the batch simulator's.
    energies, poses = [], {i: [] for i in scenario.ids}
    topics = [names.robot_topic(i, names.STATUS) for i in scenario.ids]
    for _, _, _, msg in read_bag(out / 'bag', topics=topics):
        if msg.state == 0:   # STATE_TRACKING
            energies.append(msg.local_formation_value)
            poses[msg.robot_id].append((msg.position.x, msg.position.y))
    assert energies and energies[-1] < 0.0
    count = min(len(v) for v in poses.values())
    track = np.array([poses[i][-count:] for i in scenario.ids]).transpose(1, 0, 2)   # (T, m, 2), roughly aligned
    assert min_pairwise_distance(track[-20:]).min() == pytest.approx(batch.pair_distance_min[-1], abs=SHAPE_TOLERANCE_M)
