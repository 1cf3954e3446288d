"""The wall-time data path without DDS: the executor choice, the batched neighbour message and the
recorder's loss count (a host's batched step: tests/unit/test_robot_parts.py)."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Time
from formation_msgs.msg import NeighbourSet, NeighbourSets

from formation_coordinator.nodes.recorder import (RESUBSCRIBE_AFTER_S, RESUBSCRIBE_ATTEMPTS, SILENT_INTERVALS, SilenceWatch,
                                                  TopicCounts)
from formation_ros import conversions as conv
from formation_coordinator.runner import RunOptions, check_options, robot_params_file
from formation_core.scenario import load_scenario
from formation_ros import node_main
from formation_ros.config import EXECUTORS, ConfigError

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


@pytest.mark.parametrize('rows', [None, [1, 2, 5], [6]])
def test_neighbour_sets_carry_exactly_the_per_robot_sets(rows):
    """Every observer's set (``rows`` None) or those of the observers ``rows`` (a robot_host's robots)."""
    ids, ranges, adjacency, measured, distances, stamps = _sensing_round(7, seed=3)
    batch = NeighbourSets()
    conv.fill_neighbour_sets(batch, STAMP, ids, ranges, adjacency, measured, distances, stamps, rows)
    split = conv.neighbour_sets_arrays(batch)
    rows = range(len(ids)) if rows is None else rows
    assert list(split) == ids[list(rows)].tolist()
    for k in rows:
        robot_id = ids[k]
        one = NeighbourSet()
        cols = np.flatnonzero(adjacency[k])
        conv.fill_neighbour_set(one, STAMP, robot_id, ranges[k], ids[cols], measured[k, cols], distances[k, cols],
                                stamps[cols])
        expected = conv.neighbour_arrays(one, expected_observer=int(robot_id))
        for got, want in zip(split[int(robot_id)], expected):
            np.testing.assert_array_equal(got, want)
    if 1 in rows:
        assert split[int(ids[1])][0].size == 0            # the empty set is there, empty
    np.testing.assert_array_equal(batch.sensing_ranges, ranges[list(rows)])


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
