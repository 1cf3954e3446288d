"""The wall-time data path without DDS: the executor choice, the batched neighbour message, the
recorder's loss count, and a host's batched step against each robot's own step."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from formation_msgs.msg import NeighbourSet, NeighbourSets

from formation_coordinator.nodes.recorder import (RESUBSCRIBE_AFTER_S, RESUBSCRIBE_ATTEMPTS, SILENT_INTERVALS, SilenceWatch,
                                                  TopicCounts)
from formation_core.agent import agent_step
from formation_ros import conversions as conv
from formation_coordinator.runner import RunOptions, check_options, robot_params_file
from formation_core.scenario import load_scenario
from formation_ros import node_main
from formation_ros.config import EXECUTORS, ConfigError
from robot_agent.config import RobotAgentConfig
from robot_agent.host import BatchStep, step_row
from robot_agent.node import RobotAgentNode, team_of

STAMP = Time(sec=12, nanosec=500_000_000)
TRIANGLE = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'triangle.yaml'


# --- the executor ----------------------------------------------------------------------------

def test_an_unknown_executor_is_refused_naming_the_choices(tmp_path):
    with pytest.raises(ConfigError, match=r"executor must be one of events, single_threaded, got 'multi'"):
        node_main.make_executor('multi')
    with pytest.raises(ValueError, match='executor must be one of'):
        check_options(load_scenario(TRIANGLE), RunOptions(out_dir=tmp_path, executor='multi'))


@pytest.mark.parametrize('executor', EXECUTORS)
def test_a_robot_process_is_given_the_runs_executor(tmp_path, executor):
    path = robot_params_file(load_scenario(TRIANGLE), 1, tmp_path / 'robot_1.yaml', 'wall', executor)
    params = yaml.safe_load(path.read_text())['/robot_1/robot_agent']['ros__parameters']
    assert params['executor'] == executor


# --- warnings a node would repeat every tick ---------------------------------------------------

class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_log_throttle_lets_one_line_per_period_through_per_key(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(node_main.time, 'monotonic', clock)
    throttle = node_main.LogThrottle(5.0)
    assert throttle.due('hold') and not throttle.due('hold')
    assert throttle.due('drop')                            # each key on its own
    clock.t += 4.9
    assert not throttle.due('hold')
    clock.t += 0.2
    assert throttle.due('hold') and not throttle.due('hold')


def test_a_drop_counter_counts_every_drop_and_logs_one_per_period(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(node_main.time, 'monotonic', clock)
    lines = []

    class _Logger:
        def warn(self, text, **kwargs):
            assert not kwargs                              # no rclpy throttle: its stack walk is the cost
            lines.append(text)

    drops = node_main.DropCounter(type('Node', (), {'get_logger': lambda self: _Logger()})())
    for k in range(50):
        drops('neighbour set', ValueError(f'bad {k}'))
    clock.t += node_main.WARN_PERIOD_S
    drops('leader state', ValueError('late'))
    assert drops.count == 51
    assert lines == ['dropped neighbour set (1 so far): bad 0', 'dropped leader state (51 so far): late']


# --- formation_msgs/NeighbourSets --------------------------------------------------------------

def _sensing_round(m: int, seed: int):
    rng = np.random.default_rng(seed)
    ids = np.arange(10, 10 + m)
    adjacency = rng.random((m, m)) < 0.4
    np.fill_diagonal(adjacency, False)
    adjacency[1] = False                                  # an observer that senses nothing
    measured = rng.normal(size=(m, m, 3))
    distances = rng.random((m, m)) * 3.0
    stamps = 12.0 + 0.5 * rng.random(m)                  # pose stamps up to the sets' stamp (12.5 s)
    ranges = 1.0 + rng.random(m)
    return ids, ranges, adjacency, measured, distances, stamps


def test_neighbour_sets_carry_exactly_the_per_robot_sets():
    ids, ranges, adjacency, measured, distances, stamps = _sensing_round(7, seed=3)
    batch = NeighbourSets()
    conv.fill_neighbour_sets(batch, STAMP, ids, ranges, adjacency, measured, distances, stamps)
    split = conv.neighbour_sets_arrays(batch)
    assert list(split) == ids.tolist()
    for k, robot_id in enumerate(ids):
        one = NeighbourSet()
        cols = np.flatnonzero(adjacency[k])
        conv.fill_neighbour_set(one, STAMP, robot_id, ranges[k], ids[cols], measured[k, cols], distances[k, cols],
                                stamps[cols])
        expected = conv.neighbour_arrays(one, expected_observer=int(robot_id))
        for got, want in zip(split[int(robot_id)], expected):
            np.testing.assert_array_equal(got, want)
    assert split[int(ids[1])][0].size == 0                # the empty set is there, empty
    np.testing.assert_array_equal(batch.sensing_ranges, ranges)


@pytest.mark.parametrize('field, value, rule', [
    ('counts', [1], 'counts must hold one number per observer'),
    ('ids', [1, 2, 3, 4, 5, 6, 7, 8, 9], 'ids, positions and stamps must hold'),
    ('stamps', [0.0], 'ids, positions and stamps must hold'),
])
def test_inconsistent_neighbour_sets_are_refused_naming_the_rule(field, value, rule):
    ids, ranges, adjacency, measured, distances, stamps = _sensing_round(5, seed=1)
    msg = NeighbourSets()
    conv.fill_neighbour_sets(msg, STAMP, ids, ranges, adjacency, measured, distances, stamps)
    setattr(msg, field, value)
    with pytest.raises(conv.BadMessage, match=rule):
        conv.neighbour_sets_arrays(msg)


def test_neighbour_sets_with_a_nan_or_another_frame_are_refused():
    ids, ranges, adjacency, measured, distances, stamps = _sensing_round(5, seed=2)
    measured[:] = np.nan
    msg = NeighbourSets()
    conv.fill_neighbour_sets(msg, STAMP, ids, ranges, adjacency, measured, distances, stamps)
    with pytest.raises(conv.BadMessage, match='positions must be finite'):
        conv.neighbour_sets_arrays(msg)
    msg.header.frame_id = 'map'
    with pytest.raises(conv.BadMessage, match="frame_id must be 'world'"):
        conv.neighbour_sets_arrays(msg)


# --- the recorder's loss count ---------------------------------------------------------------------

def _count(sequence, several=False) -> TopicCounts:
    counts = TopicCounts(several_publishers=several)
    for seq in sequence:
        counts.received(seq)
    return counts


def test_every_sample_in_order_is_no_loss():
    c = _count(range(5, 105)).as_dict(in_bag=100)
    assert (c['published'], c['recorded'], c['gaps'], c['lost']) == (100, 100, 0, 0)


def test_missing_sequence_numbers_are_lost_and_message_lost_events_count_too():
    counts = _count([1, 2, 3, 6, 7, 10])
    c = counts.as_dict(in_bag=6)
    assert (c['published'], c['recorded'], c['gaps'], c['lost']) == (10, 6, 4, 4)
    counts.message_lost = 7                                # the middleware knew of more
    assert counts.as_dict(in_bag=6)['lost'] == 7


def test_a_restarted_publisher_starts_a_new_run_of_sequence_numbers():
    c = _count([*range(1, 51), *range(1, 31)]).as_dict(in_bag=80)
    assert (c['published'], c['recorded'], c['lost']) == (80, 80, 0)
    c = _count([*range(1, 51), *range(3, 31)]).as_dict(in_bag=78)    # the new one's first 2 unseen: not counted
    assert (c['published'], c['lost']) == (78, 0)


def test_several_publishers_or_no_sequence_numbers_give_no_published_count():
    assert _count([1, 1, 2, 2], several=True).as_dict(in_bag=4)['published'] is None
    c = _count([None, None]).as_dict(in_bag=2)
    assert c['published'] is None and c['recorded'] == 2 and c['lost'] == 0


def test_an_appended_recorder_continues_the_count_and_the_outage_is_lost():
    first = _count(range(1, 101)).as_dict(in_bag=100)        # the recorder killed at its last flush
    second = TopicCounts.continued(first, several_publishers=False)
    for seq in range(131, 201):                               # 30 published while no recorder ran
        second.received(seq)
    c = second.as_dict(in_bag=170)
    assert (c['published'], c['recorded'], c['lost']) == (200, 170, 30)
    assert TopicCounts.continued(None, False).as_dict(0)['published'] == 0


def test_a_silent_matched_subscription_is_made_again_after_a_doubling_wait():
    watch, t, made = SilenceWatch(since=0.0), 0.0, []
    while t < 1000.0:
        if watch.due(t, matched=True):
            made.append(t)
            watch.renewed(t)
        t += 0.5
    waits = np.diff([0.0, *made])
    assert len(made) == RESUBSCRIBE_ATTEMPTS                      # then it gives up (a topic never published on)
    assert waits.tolist() == [RESUBSCRIBE_AFTER_S * 2 ** k for k in range(RESUBSCRIBE_ATTEMPTS)]


def test_a_subscription_without_a_matched_publisher_is_idle_not_silent():
    watch = SilenceWatch(since=0.0)
    assert not watch.due(100.0, matched=False)                    # its publisher is down: the clock restarts
    assert not watch.due(100.0 + RESUBSCRIBE_AFTER_S - 0.5, matched=True)
    assert watch.due(100.0 + RESUBSCRIBE_AFTER_S, matched=True)


def test_a_stream_is_silent_after_its_own_intervals_and_a_one_shot_message_never():
    one_shot = SilenceWatch(since=0.0)
    assert not one_shot.heard(1.0)                                # no attempt was needed
    assert not one_shot.due(1000.0, matched=True)                 # /formation/start: one message, then nothing
    slow = SilenceWatch(since=0.0)
    slow.heard(1.0)
    slow.heard(3.0)                                               # a 0.5 Hz stream
    assert not slow.due(3.0 + SILENT_INTERVALS * 2.0 - 0.5, matched=True)
    assert slow.due(3.0 + SILENT_INTERVALS * 2.0, matched=True)
    slow.renewed(23.0)
    assert slow.heard(24.0) and slow.attempts == 0                # it receives again: a new silence starts afresh


# --- a host's batch step == each robot's own step ----------------------------------------------------

class _Robot:
    """What BatchStep uses of a robot node, with the node's own step code (no DDS)."""

    step_rows = RobotAgentNode.step_rows
    _step = RobotAgentNode._step

    def __init__(self, config: RobotAgentConfig, ref_tilde: np.ndarray) -> None:
        self.config = config
        self.potential = config.potential() if config.coordination_law == 'social_potential' else None
        self._team = team_of([config], [self.potential])
        self._ref_tilde = ref_tilde
        self._planar = True
        self.finished = None

    def finish(self, step) -> None:
        self.finished = step


def _config(robot_id: int, partners, law: str = 'gradient') -> RobotAgentConfig:
    k = len(partners)
    return RobotAgentConfig(
        robot_id=robot_id, initial_position=np.zeros(2), control_rate_hz=20.0, path_rate_c=0.5, alpha=1.0,
        partner_ids=np.array(partners), partner_weights=np.ones(k), partner_distances=np.full(k, 1.0),
        leader_weight=0.0, leader_distance=0.0, plant_model='single_integrator', tracking_gain=2.0, max_speed=1.0,
        stale_timeout=1.0, coordination_law=law, sensing_range=3.0)


def test_a_batch_step_computes_what_each_robot_computes_alone():
    rng = np.random.default_rng(7)
    m = 6
    configs = [_config(i, [(i - 1) % m, (i + 1) % m], 'social_potential' if i == 4 else 'gradient')
               for i in range(m)]
    x0, x0_next, dt = np.array([0.3, 0.1, 0.0]), np.array([0.305, 0.1, 0.0]), 0.05
    robots, step_inputs, alone = [], [], []
    for i, cfg in enumerate(configs):
        robot = _Robot(cfg, np.append(rng.normal(size=2), 0.0))
        seen = [j for j in range(m) if j != i and rng.random() < 0.7]        # sets of different widths
        ids = np.array(seen, dtype=np.int64)
        sensed = np.column_stack([rng.normal(size=(len(seen), 2)), np.zeros(len(seen))])
        x0_sensed = np.tile(x0, (len(seen), 1)) - 0.01
        position = np.append(rng.normal(size=2), 0.0)
        inputs = (position, x0, x0_next, ids, sensed, x0_sensed, dt)
        robots.append(robot)
        step_inputs.append(inputs)
        alone.append(robot._step(*inputs))
    BatchStep(robots).run([(robot, inputs, robot.finish) for robot, inputs in zip(robots, step_inputs)])
    for robot, own in zip(robots, alone):
        got = robot.finished
        for name in ('references', 'tracking_error', 's_rate', 'value', 'gradient_norm', 'partners_sensed', 'limited',
                     'path_advance', 'neighbours_used', 'reference_world', 'reference_velocity'):
            np.testing.assert_allclose(getattr(got, name), getattr(own, name), rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize('law', ['gradient', 'social_potential'])
def test_one_robot_finds_its_partners_by_id_as_a_batch_does(law):
    """A one-robot step looks its partners up in a dict, a batch by sorting: the same partner for
    padding (-1), an id sensed twice (its first column), a partner not sensed and ids above every
    partner's."""
    configs = [_config(0, [3, 5, 7], law), _config(1, [0, 2])]
    ids = np.array([[5, -1, 9, 5, 3], [2, 0, 0, -1, -1]])
    tilde = np.random.default_rng(3).normal(size=(2, 5, 3))
    refs, positions = np.array([[0.2, 0.1, 0.0], [1.0, 0.0, 0.0]]), np.array([[0.1, 0.0, 0.0], [0.9, 0.2, 0.0]])
    x0, x0_next = np.zeros(3), np.array([0.01, 0.0, 0.0])
    both = agent_step(team_of(configs, [c.potential() if c.coordination_law == 'social_potential' else None
                                        for c in configs]), refs, positions, ids, tilde, x0, x0_next, 0.05)
    for k, cfg in enumerate(configs):
        alone = agent_step(team_of([cfg], [cfg.potential() if cfg.coordination_law == 'social_potential' else None]),
                           refs[k:k + 1], positions[k:k + 1], ids[k:k + 1], tilde[k:k + 1], x0, x0_next, 0.05)
        row = step_row(both, k, ids.shape[1])
        for name in ('references', 'value', 'gradient_norm', 'partners_sensed', 'neighbours_used'):
            np.testing.assert_allclose(getattr(alone, name), getattr(row, name), rtol=0, atol=1e-12, err_msg=name)
    assert both.partners_sensed.tolist() == [2, 2]         # 3 and 5 of [3, 5, 7]; 2 and 0 of [0, 2]
    if law == 'gradient':                                  # the first 5 (column 0) is the one used
        assert both.neighbours_used[0].tolist() == [True, False, False, False, True]


def test_step_row_cuts_a_row_to_its_own_width():
    configs = [_config(0, [1]), _config(1, [0])]
    team = team_of(configs, [None, None])
    ids = np.array([[1, -1, -1], [0, 2, 3]])
    tilde = np.zeros((2, 3, 3))
    tilde[0, 0] = [1.0, 0.0, 0.0]
    tilde[1, 0] = [-1.0, 0.0, 0.0]
    step = agent_step(team, np.zeros((2, 3)), np.zeros((2, 3)), ids, tilde, np.zeros(3), np.zeros(3), 0.05)
    row = step_row(step, 0, 1)
    assert row.neighbours_used.shape == (1, 1) and row.references.shape == (1, 3)
    np.testing.assert_array_equal(row.references, step.references[:1])
