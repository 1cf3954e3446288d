"""Integration: scenarios run as real node graphs (separate processes, own DDS domain each)."""

from __future__ import annotations

import json
import threading

import pytest
import yaml

from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_bag import read_bag, topic_counts
from formation_coordinator.runner.processes import ProcessGroup, dds_environment, find_executable
from formation_coordinator.runner import RunFailed, RunOptions, run_scenario
from robot_agent.config import robot_parameters

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

pytestmark = pytest.mark.integration

TRIANGLE_DURATION_S = 20.0


@pytest.fixture(scope='module')
def triangle_run(tmp_path_factory):
    """One graph run of the triangle scenario, shared by the tests below: ``(run_dir, summary)``."""
    out = tmp_path_factory.mktemp('triangle') / 'run'
    summary = run_scenario(CONFIG / 'triangle.yaml', RunOptions(out_dir=out, duration=TRIANGLE_DURATION_S, quiet=True))
    return out, summary


def test_triangle_converges_and_matches_batch(triangle_run):
    out, summary = triangle_run
    scenario = load_scenario(CONFIG / 'triangle.yaml')
    duration = TRIANGLE_DURATION_S
    assert processes_mentioning(str(out)) == []
    assert summary['formation_value_end'] < 1e-3 * summary['formation_value_start'], summary
    assert summary['s0_travelled'] > 0.5 * scenario.leader.c0 * duration * 0.5, summary
    assert [label for _, label in summary['class_timeline']] == ['global'], summary
    assert summary['final_graph_class'] == 'global'
    on_disk = json.loads((out / 'summary.json').read_text())
    assert on_disk == json.loads(json.dumps(summary))
    assert (on_disk['robots'], on_disk['duration_s'], on_disk['clock']) == (3, duration, 'lockstep')
    assert on_disk['ticks'] == round(duration * scenario.rates.control_hz) and on_disk['not_lockstep_ticks'] == []

    batch = simulate(scenario, duration=duration)
    assert_lockstep_run_equals_batch(scenario, out, duration, summary, batch=batch)
    assert summary['s0_start'] == batch.s0[0] == scenario.leader.s0_initial


def test_recorded_bag_reads_back_completely(triangle_run):
    from rosbags.rosbag2 import Reader
    out, summary = triangle_run
    bag = out / 'bag'
    metadata = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert metadata['version'] == 9 and metadata['storage_identifier'] == 'mcap'
    expected = {t['topic_metadata']['name']: t['message_count'] for t in metadata['topics_with_message_count']}
    wanted = {'/formation/leader', '/formation/status', '/formation/sensing_graph'} | {
        f'/robot_{i}/{n}' for i in (1, 2, 3) for n in ('pose', 'status', 'neighbours')}
    assert wanted <= set(expected), sorted(expected)
    decoded: dict[str, int] = {}
    for topic, msgtype, _, msg in read_bag(bag):
        decoded[topic] = decoded.get(topic, 0) + 1
        assert type(msg).__name__ == msgtype.replace('/', '__'), (topic, msgtype, type(msg))
    # A robot's reference (a copy of its status's) is not sent by default: at most its topic is in the
    # bag, without a message; every other topic's count is what the bag holds.
    assert {t for t, c in expected.items() if c == 0} <= {f'/robot_{i}/reference' for i in (1, 2, 3)}, expected
    assert decoded == {t: c for t, c in expected.items() if c} == {t: c for t, c in topic_counts(bag).items() if c}
    assert summary['message_counts'] == decoded
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types['/robot_1/pose'] == 'geometry_msgs/msg/PoseStamped'
    assert types['/formation/status'] == 'formation_msgs/msg/FormationStatus'


# The three hexagon scenarios' classes (Figure 2 a-c), read from their bags, are checked in
# test_analysis_roundtrip.py, which runs each of the four paper scenarios once.


def test_robot_started_by_hand_joins_a_running_graph(tmp_path, domain_lease):
    # The triangle, with robot 3 renamed 7 and left for us to start as `ros2 run` would (wall time).
    data = yaml.safe_load((CONFIG / 'triangle.yaml').read_text())
    data['robots'][2]['id'] = 7
    scenario_path = tmp_path / 'triangle7.yaml'
    scenario_path.write_text(yaml.safe_dump(data))
    scenario = load_scenario(scenario_path)
    domain = domain_lease.domain_id          # held for the whole test: the runner and robot 7 share it
    out = tmp_path / 'run'
    result: dict = {}

    def run():
        try:
            result['summary'] = run_scenario(scenario_path, RunOptions(
                out_dir=out, duration=12.0, external_robots=(7,), clock='wall', startup_timeout=60.0, quiet=True),
                lease=domain_lease)
        except Exception as exc:  # reported by the main thread
            result['error'] = exc

    thread = threading.Thread(target=run)
    thread.start()
    args = []
    for key, value in robot_parameters(scenario, 7).items():
        args += ['-p', f'{key}:={json.dumps(value) if not isinstance(value, str) else value}']
    group = ProcessGroup(tmp_path / 'robot7-logs', dds_environment(domain))
    try:
        group.start('robot_7', [str(find_executable('robot_agent', 'robot_agent')), '--ros-args',
                                '-r', '__ns:=/robot_7', *args])
        thread.join(timeout=120.0)
    finally:
        group.stop()
    assert not thread.is_alive()
    assert 'error' not in result, result.get('error')
    summary = result['summary']
    assert summary['message_counts'].get('/robot_7/pose', 0) > 50, summary['message_counts']
    assert summary['message_counts'].get('/robot_7/neighbours', 0) > 50
    assert summary['final_graph_class'] == 'global'
    assert summary['formation_value_end'] < summary['formation_value_start']


def test_bad_parameter_fails_the_run_and_leaves_no_process(tmp_path):
    out = tmp_path / 'run'
    with pytest.raises(RunFailed) as info:
        run_scenario(CONFIG / 'triangle.yaml', RunOptions(
            out_dir=out, duration=5.0, quiet=True, extra_robot_args=('-p', 'max_speed_mps:=-1.0')))
    text = str(info.value)
    assert 'max_speed_mps' in text and 'exited with code 2' in text, text
    assert processes_mentioning(str(out)) == []
