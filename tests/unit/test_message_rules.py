"""The rules every incoming message must pass before it reaches the maths (formation_ros.conversions):
stamps on wall time (StampGuard, sensed-pose stamps), distinct neighbour ids without the observer,
finite orientations and sensing ranges. Each bad message raises BadMessage naming the field and the rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from formation_msgs.msg import NeighbourSet, NeighbourSets, RobotStates, RobotStatus, SensingGraph
from geometry_msgs.msg import PoseStamped

from formation_ros import conversions as conv

NOW = 1_800_000_000.0                      # the receiver's clock [s]


def _time(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=int(round((t - sec) * 1e9)))


def test_the_guard_admits_newer_stamps_and_refuses_older_or_future_ones():
    guard = conv.StampGuard()
    assert guard.admit(_time(NOW - 0.5), NOW) == pytest.approx(NOW - 0.5)
    assert guard.admit(_time(NOW - 0.5), NOW) == pytest.approx(NOW - 0.5)     # the same stamp again: a resend
    assert guard.admit(_time(NOW + 0.9), NOW) == pytest.approx(NOW + 0.9)     # within the clock tolerance
    with pytest.raises(conv.BadMessage, match=r'header.stamp must not be older than the last one taken'):
        guard.admit(_time(NOW), NOW)
    with pytest.raises(conv.BadMessage, match=r'header.stamp must be at most 1 s ahead .* got 1000.000 s ahead'):
        guard.admit(_time(NOW + 1000.0), NOW)
    assert guard.last == pytest.approx(NOW + 0.9)                             # refused stamps change nothing
    assert guard.admit(_time(NOW + 1.0), NOW + 0.5) == pytest.approx(NOW + 1.0)


def _set(ids, stamps, header_t=NOW, observer=1) -> NeighbourSet:
    msg = NeighbourSet()
    k = len(ids)
    conv.fill_neighbour_set(msg, _time(header_t), observer, 2.0, np.asarray(ids), np.zeros((k, 3)), np.ones(k),
                            np.asarray(stamps, dtype=float))
    return msg


def test_a_neighbour_set_names_distinct_robots_other_than_its_observer():
    ids, _, stamps = conv.neighbour_arrays(_set([2, 3], [NOW - 0.1, NOW - 0.05]), expected_observer=1)
    assert ids.tolist() == [2, 3] and stamps.tolist() == [NOW - 0.1, NOW - 0.05]
    with pytest.raises(conv.BadMessage, match='ids must not name the observer 1'):
        conv.neighbour_arrays(_set([1, 2], [NOW, NOW]), expected_observer=1)
    with pytest.raises(conv.BadMessage, match='ids must be distinct'):
        conv.neighbour_arrays(_set([2, 2], [NOW, NOW]), expected_observer=1)


@pytest.mark.parametrize('offset, ok', [(-59.0, True), (0.0, True), (0.99, True), (-61.0, False), (1.5, False),
                                        (-1e6, False), (1e3, False)])
def test_sensed_pose_stamps_lie_near_their_sets_stamp(offset, ok):
    msg = _set([2, 3], [NOW, NOW + offset])
    if ok:
        conv.neighbour_arrays(msg, expected_observer=1)
    else:
        with pytest.raises(conv.BadMessage, match=r'stamps must lie within 60 s before and 1 s after header.stamp'):
            conv.neighbour_arrays(msg, expected_observer=1)


def _sets(adjacency, stamps=None) -> NeighbourSets:
    m = adjacency.shape[0]
    msg = NeighbourSets()
    conv.fill_neighbour_sets(msg, _time(NOW), np.arange(1, m + 1), np.full(m, 2.0), adjacency, np.zeros((m, m, 3)),
                             np.ones((m, m)), np.full(m, NOW) if stamps is None else stamps)
    return msg


def test_batched_sets_refuse_duplicate_observers_own_ids_repeated_ids_and_far_stamps():
    adjacency = np.array([[0, 1, 1], [1, 0, 0], [0, 1, 0]], dtype=bool)
    assert sorted(conv.neighbour_sets_arrays(_sets(adjacency))) == [1, 2, 3]
    msg = _sets(adjacency)
    msg.observer_ids = [1, 1, 3]
    with pytest.raises(conv.BadMessage, match='observer_ids must be distinct'):
        conv.neighbour_sets_arrays(msg)
    msg = _sets(adjacency)
    msg.ids = [1, 3, 1, 2]                                  # observer 1 names itself
    with pytest.raises(conv.BadMessage, match='ids must not name their own observer'):
        conv.neighbour_sets_arrays(msg)
    msg = _sets(adjacency)
    msg.ids = [2, 2, 1, 2]                                  # observer 1 names robot 2 twice
    with pytest.raises(conv.BadMessage, match="each observer's ids must be distinct"):
        conv.neighbour_sets_arrays(msg)
    with pytest.raises(conv.BadMessage, match='stamps must lie within'):
        conv.neighbour_sets_arrays(_sets(adjacency, stamps=np.array([NOW, NOW - 1e5, NOW])))


def test_a_pose_with_a_nan_orientation_is_refused():
    msg = PoseStamped()
    msg.header.frame_id = 'world'
    msg.pose.orientation.w = 1.0
    np.testing.assert_array_equal(conv.pose_position(msg), np.zeros(3))
    msg.pose.orientation.w = math.nan
    with pytest.raises(conv.BadMessage, match='pose.orientation must be finite'):
        conv.pose_position(msg)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -1.0])
def test_a_sensing_graph_with_a_range_that_is_not_finite_or_negative_is_refused(bad):
    msg = SensingGraph()
    conv.fill_sensing_graph(msg, _time(NOW), np.array([1, 2]), np.array([2.0, bad]), np.zeros((2, 3)),
                            np.zeros((2, 2), dtype=bool))
    with pytest.raises(conv.BadMessage, match='sensing_ranges must be finite and >= 0'):
        conv.graph_positions(msg)


def _states(ids=(3, 5), **changes) -> RobotStates:
    r = len(ids)
    msg = RobotStates()
    conv.fill_robot_states(msg, _time(NOW), ids, [RobotStatus.STATE_TRACKING] * r, np.arange(3.0 * r).reshape(r, 3),
                           np.linspace(0.0, 1.0, r), np.ones((r, 3)), np.full((r, 3), 0.5), np.full(r, 0.25))
    for name, value in changes.items():
        setattr(msg, name, value)
    return msg


def test_robot_states_give_each_robot_what_its_status_and_pose_say():
    entries = conv.robot_states_arrays(_states())
    assert [(s.robot_id, s.state, s.tracking_error, h) for s, h in entries] == [
        (3, RobotStatus.STATE_TRACKING, 0.25, 0.0), (5, RobotStatus.STATE_TRACKING, 0.25, 1.0)]
    np.testing.assert_array_equal(entries[1][0].position, [3.0, 4.0, 5.0])
    np.testing.assert_array_equal(entries[1][0].position_relative, [3.0 - 0.5, 4.0 - 0.5, 5.0 - 0.5])
    assert entries[0][0].stamp_ns == conv.stamp_nanoseconds(_time(NOW))


@pytest.mark.parametrize('changes, rule', [
    ({'robot_ids': [3, 3]}, r'robot_ids must be distinct'),
    ({'headings': [0.0]}, r"per robot \(2\), got \{'headings': 1\}"),
    ({'positions': [0.0] * 5}, r"positions"),
    ({'tracking_errors': [0.25, math.nan]}, r'tracking_errors'),
    ({'references_relative': [math.inf] + [0.0] * 5}, r'references_relative'),
])
def test_robot_states_with_mismatched_repeated_or_not_finite_fields_are_refused(changes, rule):
    with pytest.raises(conv.BadMessage, match=rule):
        conv.robot_states_arrays(_states(**changes))
    msg = _states()
    msg.header.frame_id = 'map'
    with pytest.raises(conv.BadMessage, match='frame'):
        conv.robot_states_arrays(msg)
