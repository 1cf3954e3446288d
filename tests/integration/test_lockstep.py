"""Integration: lock-step graph runs compute exactly what the batch simulator computes.

Every scenario runs as a real node graph (one process per robot, own DDS domain) on the
lock-step clock; the bag's per-tick positions, references, s0, sensing digraphs and classes, the
monitor's published statuses and summary.json's values must equal ``simulate()`` of the same
scenario to 1e-9, at any load (graph_helpers.assert_lockstep_run_equals_batch).
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from formation_core.formation import formation_value
from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import names

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, monitor_statuses_by_tick, processes_mentioning

pytestmark = pytest.mark.integration

EQUALITY_DURATION_S = 8.0

SCENARIOS = ['triangle', 'hexagon_global', 'hexagon_weak', 'hexagon_disconnected', 'hexagon_local',
             'triangle_local', 'triangle_unicycle', 'hexagon_mixed', 'triangle_noisy']


def run_lockstep(path, out, duration, **options):
    return run_scenario(path, RunOptions(out_dir=out, duration=duration, quiet=True, **options))


def assert_equals_batch(path, out, duration, summary):
    """The run in ``out`` keeps every promise of lock-step against the batch simulator
    (:func:`graph_helpers.assert_lockstep_run_equals_batch`); returns ``(scenario, graph arrays)``."""
    scenario = load_scenario(path)
    return scenario, assert_lockstep_run_equals_batch(scenario, out, duration, summary)


@pytest.mark.parametrize('name', SCENARIOS)
def test_lockstep_run_equals_batch(name, tmp_path):
    out = tmp_path / 'run'
    summary = run_lockstep(CONFIG / f'{name}.yaml', out, EQUALITY_DURATION_S)
    assert processes_mentioning(str(out)) == []
    assert summary['real_time_factor'] > 0
    assert json.loads((out / 'summary.json').read_text()) == summary
    assert_equals_batch(CONFIG / f'{name}.yaml', out, EQUALITY_DURATION_S, summary)


def three_d_variant(tmp_path) -> pathlib.Path:
    """The triangle in 3-D (a tilted start, the path in z = 0), at a 25 Hz control rate with a 12.5 Hz
    monitor, for a duration the monitor period does not divide (7 s = 175 ticks = 87.5 periods): the
    monitor's last status is half a period before the run's last tick."""
    data = yaml.safe_load((CONFIG / 'triangle.yaml').read_text())
    data['name'] = 'triangle_3d_25hz'
    data['dimension'] = 3
    for robot, z in zip(data['robots'], (0.3, -0.2, 0.1)):
        robot['initial_position'] = [*robot['initial_position'], z]
    data['leader']['path']['origin'] = [0.0, 0.0, 0.0]
    data['rates'] = {'control_hz': 25.0, 'leader_hz': 25.0, 'sensor_hz': 25.0, 'monitor_hz': 12.5}
    path = tmp_path / 'triangle_3d_25hz.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_3d_run_at_25_hz_ends_on_its_last_tick(tmp_path):
    """summary.json's end values are the last tick's, not the monitor's last sample (7.04 s vs 7.0 s)."""
    path = three_d_variant(tmp_path)
    out = tmp_path / 'run'
    summary = run_lockstep(path, out, 7.0)
    scenario, _ = assert_equals_batch(path, out, 7.0, summary)
    assert scenario.dimension == 3 and scenario.rates.control_hz == 25.0
    last_status_tick = monitor_statuses_by_tick(out / 'bag', 25.0)['tick'][-1]
    assert last_status_tick < 175, last_status_tick          # the monitor's last sample is not the end


@pytest.mark.parametrize('executor, hosting', [('events', 'process'), ('single_threaded', 'process'),
                                               ('single_threaded', 'shared')])
def test_a_run_on_either_executor_equals_batch(executor, hosting, tmp_path):
    """``--executor`` reaches every node process (each logs the executor it spins in), and either
    executor runs the graph the batch simulator's way."""
    out = tmp_path / 'run'
    summary = run_lockstep(CONFIG / 'triangle.yaml', out, EQUALITY_DURATION_S, executor=executor, hosting=hosting)
    assert_equals_batch(CONFIG / 'triangle.yaml', out, EQUALITY_DURATION_S, summary)
    logs = sorted((out / 'logs').glob('*.log'))
    robots = ['robot_host'] if hosting == 'shared' else ['robot_1', 'robot_2', 'robot_3']
    assert {p.stem for p in logs} >= {'recorder', 'leader', 'monitor', 'range_sensor_sim', *robots}
    for log in logs:
        if log.stem != 'respawn':
            assert f'in the {executor} executor' in log.read_text(), log.name


@pytest.mark.parametrize('name', ['hexagon_mixed', 'hexagon_local', 'triangle_noisy'])
def test_a_batched_robot_host_equals_batch(name, tmp_path):
    """Every robot in one robot_host, stepped in one batch per tick from /formation/neighbour_sets and
    reported to the sensor, the leader and the monitor in one /formation/robot_states per tick."""
    out = tmp_path / 'run'
    summary = run_lockstep(CONFIG / f'{name}.yaml', out, EQUALITY_DURATION_S, hosting='shared')
    assert processes_mentioning(str(out)) == []
    assert 'stepped in one batch' in (out / 'logs' / 'robot_host.log').read_text()
    scenario, _ = assert_equals_batch(CONFIG / f'{name}.yaml', out, EQUALITY_DURATION_S, summary)
    # One topic per datum: a hosted robot's pose and set are in the batches only, not on topics of
    # its own; its reference, a copy of its status's, is not published by default. All of it recorded.
    counts = summary['recorder_counts']
    ticks = int(round(EQUALITY_DURATION_S * scenario.rates.control_hz))
    for i in scenario.ids:
        for topic in (names.REFERENCE, names.POSE, names.NEIGHBOURS):
            assert names.robot_topic(i, topic) not in counts, (i, topic, counts.get(names.robot_topic(i, topic)))
        c = counts[names.robot_topic(i, names.STATUS)]
        assert c['recorded'] == c['published'] >= ticks, (i, c)
    for batch in (names.NEIGHBOUR_SETS, names.ROBOT_STATES):      # what the host and its readers take
        assert counts[batch]['recorded'] == counts[batch]['published'] >= ticks, (batch, counts[batch])
    assert summary['messages_lost'] == 0


def every_plant_variant(name: str, tmp_path) -> object:
    """``config/<name>.yaml`` with a double integrator, a unicycle and a single integrator in turn
    (the barrier on each plant's motion), written to tmp_path."""
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    data['name'] = f'{name}_every_plant'
    kinds = ['double_integrator', 'unicycle', 'single_integrator']
    for k, robot in enumerate(data['robots']):
        kind = kinds[k % 3]
        robot['robot_model'] = {'type': kind, 'tracking_gain': 5.0 if kind == 'single_integrator' else 2.0,
                                'max_speed': 0.5}
    data['safety']['gain'] = 4.0
    path = tmp_path / f'{name}_every_plant.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('name, hosting', [('hexagon_swap', 'process'), ('hexagon_swap', 'shared'),
                                           ('dense_spread', 'process'), ('swarm_30', 'shared'),
                                           ('hexagon_swap_every_plant', 'process'),
                                           ('dense_spread_every_plant', 'shared')])
def test_the_collision_barrier_runs_in_the_graph_as_in_the_batch(name, hosting, tmp_path):
    """The crossing scenarios (config/README.md) with ``safety``, and the crossings on a team of a
    double integrator, a unicycle and a single integrator: the graph equals the batch simulator
    with the barrier on, the bodies never come closer than D at any tick, and the statuses say when
    the barrier held a robot and found no safe command (as the batch's) and how close its nearest
    sensed neighbour was."""
    base = name.removesuffix('_every_plant')
    path = every_plant_variant(base, tmp_path) if base != name else CONFIG / f'{name}.yaml'
    out = tmp_path / 'run'
    summary = run_lockstep(path, out, EQUALITY_DURATION_S, hosting=hosting)
    scenario, graph = assert_equals_batch(path, out, EQUALITY_DURATION_S, summary)
    radius = scenario.safety.radius
    positions = graph['positions']                                  # (T, m, n), every tick
    d = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
    d[:, np.arange(scenario.size), np.arange(scenario.size)] = np.inf
    assert d.min() >= radius * (1 - 1e-6), d.min()
    batch = simulate(scenario, duration=EQUALITY_DURATION_S)
    held = batch.barrier_held[graph['tick']]                        # the step that led to each tick
    assert held.any() and not held.all()                            # the pair was held while it crossed
    assert np.array_equal(graph['safety_active'][1:], held[1:])
    infeasible = np.cumsum(batch.barrier_infeasible, axis=0)[graph['tick']]
    assert np.array_equal(graph['safety_infeasible_ticks'][1:], infeasible[1:])
    assert np.nanmin(graph['closest_sensed_distance'][1:]) >= radius * (1 - 1e-6)


def perfect_variant(name: str, tmp_path) -> object:
    """``config/<name>.yaml`` with perfect tracking (Theorem 2.1's assumption), written to tmp_path."""
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())
    data['name'] = f'{name}_perfect'
    data['robot_model'] = {'type': 'perfect', 'tracking_gain': 1.0, 'max_speed': 1.0}
    for robot in data['robots']:
        robot.pop('robot_model', None)
    path = tmp_path / f'{name}_perfect.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize('name', ['triangle', 'hexagon_global'])
def test_theorem_2_1_holds_in_graph_runs(name, tmp_path):
    """Perfect tracking: F of the references is non-increasing tick by tick; the scenario's own
    robots (single integrators) bring F below 1e-6 F(0) over the scenario's duration."""
    path = perfect_variant(name, tmp_path)
    scenario = load_scenario(path)
    out = tmp_path / 'perfect'
    summary = run_lockstep(path, out, scenario.duration)
    _, graph = assert_equals_batch(path, out, scenario.duration, summary)
    leader = np.array([scenario.leader.path.position(s) for s in graph['s0']])
    f = formation_value(graph['references'] - leader[:, None, :], scenario.formation)
    assert np.all(np.diff(f) <= 1e-12 * f[0]), np.max(np.diff(f))
    assert f[-1] < 1e-6 * f[0], (f[0], f[-1])

    real = tmp_path / 'real'
    own = load_scenario(CONFIG / f'{name}.yaml')
    summary = run_lockstep(CONFIG / f'{name}.yaml', real, own.duration)
    _, graph = assert_equals_batch(CONFIG / f'{name}.yaml', real, own.duration, summary)
    leader = np.array([own.leader.path.position(s) for s in graph['s0']])
    f = formation_value(graph['references'] - leader[:, None, :], own.formation)
    assert f[-1] < 1e-6 * f[0], (f[0], f[-1])


def test_lockstep_equality_holds_under_load(tmp_path):
    """Two CPU-bound processes load both cores; the run is slower, its numbers are the same."""
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'], start_new_session=True) for _ in range(2)]
    try:
        out = tmp_path / 'loaded'
        summary = run_lockstep(CONFIG / 'hexagon_weak.yaml', out, EQUALITY_DURATION_S)
    finally:
        for hog in hogs:
            os.killpg(hog.pid, signal.SIGKILL)
            hog.wait()
    assert_equals_batch(CONFIG / 'hexagon_weak.yaml', out, EQUALITY_DURATION_S, summary)


def test_killed_robot_fails_the_run_naming_it_and_the_tick(tmp_path):
    """A robot process killed mid-run: the run does not hang; it fails naming the node and the tick."""
    out = tmp_path / 'killed'
    cmd = [sys.executable, '-m', 'formation_coordinator.cli', 'run', str(CONFIG / 'triangle.yaml'), '--out', str(out),
           '--duration', '60', '--real-time-factor', '1.0']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90.0
        victim = None
        while victim is None and time.monotonic() < deadline:
            log = out / 'logs' / 'leader.log'
            robots = [line for line in processes_mentioning(str(out)) if '__ns:=/robot_2' in line]
            if robots and log.is_file() and (out / 'bag').is_dir() and _clock_running(out):
                victim = int(robots[0].split(':', 1)[0])
            time.sleep(0.2)
        assert victim is not None, 'the run never came up'
        time.sleep(2.0)
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, (stdout, stderr)
    assert 'robot_2 exited with code -9' in stderr, stderr
    assert 'last lock-step tick t = ' in stderr, stderr
    assert processes_mentioning(str(out)) == []


def _clock_running(out) -> bool:
    """The run is past its start: the leader logged the start command."""
    return 'start command received' in (out / 'logs' / 'leader.log').read_text(errors='replace')


@pytest.mark.parametrize('signals', [['SIGTERM'], ['SIGINT', 'SIGINT']], ids=['kill', 'ctrl_c_twice'])
def test_a_run_stopped_by_a_signal_leaves_no_process_behind(signals, tmp_path):
    """`kill <run pid>`, or Ctrl-C pressed again while the run stops its graph: every node is stopped."""
    out = tmp_path / 'stopped'
    cmd = [sys.executable, '-m', 'formation_coordinator.cli', 'run', str(CONFIG / 'hexagon_global.yaml'), '--out',
           str(out), '--duration', '60', '--real-time-factor', '1.0']
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and not ((out / 'logs' / 'leader.log').is_file() and _clock_running(out)):
            time.sleep(0.2)
        assert _clock_running(out), 'the run never came up'
        assert len(processes_mentioning(str(out))) >= 10          # 6 robots, 4 shared nodes (the runner itself)
        for k, name in enumerate(signals):
            if k:
                time.sleep(0.3)                                    # the second while the first stops the graph
            proc.send_signal(getattr(signal, name))                # the runner only, as `kill PID` would
        _, stderr = proc.communicate(timeout=90.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert 'interrupted: every process was stopped' in stderr, stderr
    assert processes_mentioning(str(out)) == []
