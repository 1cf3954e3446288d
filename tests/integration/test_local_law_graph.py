"""Integration: the ROS graph running Section 3.3's local law agrees with the batch simulator."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from formation_core.formation import pair_distances
from formation_core.potentials import min_pairwise_distance
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_bag import read_bag
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import names

from .graph_helpers import CONFIG, final_positions, processes_mentioning

pytestmark = pytest.mark.integration

# The graph runs asynchronously on wall time, the batch simulator in lock-step; both settle in
# the same equilibrium (an equilateral triangle, sides 0.996 m, within 2 s of batch time, about
# 4 s of graph time). The graph's pair distances then jitter by a few cm around it (tick timing,
# sensing latency, the moving leader; more on a loaded machine), so its final pair distances are
# averaged over the last FINAL_WINDOW_S and agree with the batch simulator's to within
# SHAPE_TOLERANCE_M; no sample of that window is off by more than JITTER_TOLERANCE_M.
SHAPE_TOLERANCE_M = 0.02
JITTER_TOLERANCE_M = 0.08
FINAL_WINDOW_S = 5.0
TRACK_STEP_S = 0.05
MIN_APPROACH_M = 0.9
LABELS = {0: 'global', 1: 'weakly_connected', 2: 'disconnected'}


def graph_tracks(bag_dir, robot_ids, step_s: float) -> np.ndarray:
    """``(T, m, 2)`` every robot's recorded pose, interpolated onto a common grid of header stamps [m; world]."""
    topics = {names.robot_topic(i, names.POSE): k for k, i in enumerate(robot_ids)}
    samples: list[list[tuple[float, float, float]]] = [[] for _ in robot_ids]
    for topic, _, _, msg in read_bag(bag_dir, topics=list(topics)):
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        samples[topics[topic]].append((stamp, msg.pose.position.x, msg.pose.position.y))
    tracks = [np.array(sorted(s)) for s in samples]
    grid = np.arange(max(t[0, 0] for t in tracks), min(t[-1, 0] for t in tracks), step_s)
    return np.stack([np.stack([np.interp(grid, t[:, 0], t[:, 1]), np.interp(grid, t[:, 0], t[:, 2])], axis=1)
                     for t in tracks], axis=1)


def test_local_law_graph_agrees_with_the_batch_simulator(tmp_path):
    path = CONFIG / 'triangle_local.yaml'
    scenario = load_scenario(path)
    assert {law.type for law in scenario.robot_laws} == {'social_potential'}
    duration = 20.0
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=duration, quiet=True))
    assert processes_mentioning(str(out)) == []
    # A graph starved of CPU holds still on stale inputs; say so if the comparison fails.
    holds = sum((out / 'logs' / f'robot_{i}.log').read_text().count('holding still') for i in scenario.ids)
    context = f'({holds} "holding still" warnings in the robot logs)'

    # Every robot was started with the local law and its cut-off at its own range.
    for robot in scenario.robots:
        params = yaml.safe_load((out / 'params' / f'robot_{robot.id}.yaml').read_text())
        p = params[f'{names.robot_namespace(robot.id)}/robot_agent']['ros__parameters']
        assert p['coordination_law'] == 'social_potential' and p['sensing_range_m'] == robot.sensing_range

    batch = simulate(scenario, duration=duration)
    batch_final = pair_distances(batch.positions[-1], scenario.formation)
    tracks = graph_tracks(out / 'bag', scenario.ids, TRACK_STEP_S)
    window = pair_distances(tracks[-int(FINAL_WINDOW_S / TRACK_STEP_S):], scenario.formation)
    np.testing.assert_allclose(window.mean(axis=0), batch_final, atol=SHAPE_TOLERANCE_M, err_msg=context)
    assert np.abs(window - batch_final).max() < JITTER_TOLERANCE_M, context
    last_pose = final_positions(out / 'bag', scenario.ids)[:, :2]
    np.testing.assert_allclose(pair_distances(last_pose, scenario.formation), batch_final, atol=JITTER_TOLERANCE_M)

    # Same final class, read from the bag's monitor status.
    last = None
    for _, _, _, msg in read_bag(out / 'bag', topics=['/formation/status']):
        if msg.graph_class != 255:
            last = msg.graph_class
    assert LABELS[last] == batch.final_class.label == summary['final_graph_class'] == 'global', summary

    # The robots ran the potential: its energy is negative at the pair equilibrium (F's is >= 0).
    energies = [msg.local_formation_value
                for _, _, _, msg in read_bag(out / 'bag', topics=[names.robot_topic(i, names.STATUS)
                                                                   for i in scenario.ids])
                if msg.state == 0]   # STATE_TRACKING
    assert energies and energies[-1] < 0.0

    # Collision-free: the closest approach stays near the 1 m spacing in both (the transient's
    # exact minimum depends on the graph's timing: batch 0.984 m, graph 0.95-0.99 m seen).
    closest = min_pairwise_distance(tracks).min()
    assert batch.min_distance > MIN_APPROACH_M and closest > MIN_APPROACH_M, (closest, batch.min_distance, context)
