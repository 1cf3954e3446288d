"""What a lock-step run with restarts did not recover exactly: the bag's ticks per topic (repeated,
missing) and the summary's ``unrecovered`` list (no ROS: bags written with rosbags' serializer)."""

from __future__ import annotations

from rosbags.typesys import Stores, get_typestore

from formation_bag import Rosbag2McapWriter
from formation_coordinator.runner.summary import format_summary, tick_record, unrecovered

STORE = get_typestore(Stores.ROS2_JAZZY)
POSE, CLOCK, EMPTY = 'geometry_msgs/msg/PoseStamped', 'rosgraph_msgs/msg/Clock', 'std_msgs/msg/Empty'
HZ = 20.0


def _time(k: int):
    sec, nanosec = divmod(k * 50_000_000, 1_000_000_000)
    return STORE.types['builtin_interfaces/msg/Time'](sec, nanosec)


def _pose(k: int) -> bytes:
    T = STORE.types
    msg = T[POSE](T['std_msgs/msg/Header'](_time(k), 'world'),
                  T['geometry_msgs/msg/Pose'](T['geometry_msgs/msg/Point'](0.1 * k, 0.0, 0.0),
                                              T['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0)))
    return bytes(STORE.serialize_cdr(msg, POSE))


def _bag(path, poses: list[int], clock: list[int], monitor: list[int]):
    with Rosbag2McapWriter(path) as writer:
        for topic, msgtype in (('/robot_1/pose', POSE), ('/clock', CLOCK), ('/formation/status', POSE),
                               ('/formation/start', EMPTY)):
            writer.add_topic(topic, msgtype, STORE.generate_msgdef(msgtype, ros_version=2)[0])
        t = 1
        for k in poses:
            writer.write('/robot_1/pose', t, _pose(k))
            t += 1
        for k in clock:
            writer.write('/clock', t, bytes(STORE.serialize_cdr(STORE.types[CLOCK](_time(k)), CLOCK)))
            t += 1
        for k in monitor:
            writer.write('/formation/status', t, _pose(k))
            t += 1
        writer.write('/formation/start', t, bytes(STORE.serialize_cdr(STORE.types[EMPTY](), EMPTY)))
    return path


def test_an_exact_bag_has_no_repeated_or_missing_tick(tmp_path):
    # t_0 announced three times before the start, then every tick once; a monitor at half rate.
    bag = _bag(tmp_path / 'bag', [0, 0, 0, *range(1, 41)], list(range(41)), list(range(0, 41, 2)))
    assert tick_record(bag, HZ) == {}


def test_a_tick_twice_and_ticks_lacking_are_named_per_topic(tmp_path):
    bag = _bag(tmp_path / 'bag', [0, *range(1, 13), 12, *range(13, 20), *range(23, 30)],
               [*range(0, 7), *range(8, 30)], [*range(0, 10, 2), *range(14, 30, 2)])
    assert tick_record(bag, HZ) == {
        '/robot_1/pose': {'repeated': [12], 'missing': [20, 21, 22]},
        '/clock': {'repeated': [], 'missing': [7]},
        '/formation/status': {'repeated': [], 'missing': [10, 12]},
    }


def _outage(node, down, back):
    return {'node': node, 'down_from_s': down, 'down_to_s': back}


def test_unrecovered_names_each_kind_and_is_empty_for_an_exact_run():
    # Apart, or down at once but neither reads the other (two robots; the recorder).
    apart = [_outage('robot_1', 1.0, 3.0), _outage('robot_2', 2.0, 3.5), _outage('leader', 4.0, 6.0),
             _outage('recorder', 4.5, 5.0)]
    assert unrecovered(apart, [], {'/clock': {'lost': 0}}, {}) == []

    overlapping = [_outage('robot_1', 1.0, 3.0), _outage('range_sensor_sim', 2.5, 4.0), _outage('monitor', 2.0, 9.0),
                   _outage('leader', 8.0, None)]
    events = unrecovered(overlapping, [{'node': 'leader', 'tick': 61}, {'node': 'range_sensor_sim', 'tick': 61}],
                         {'/clock': {'lost': 3}, '/formation/leader': {'lost': 0}},
                         {'/robot_1/pose': {'repeated': [12], 'missing': []},
                          '/clock': {'repeated': [], 'missing': [7]}})
    assert events == [
        {'event': 'outages overlapped', 'nodes': [['robot_1', 'range_sensor_sim']],
         'why': 'a tick that only a killed writer held is lost with it'},
        {'event': 'ticks not in lock-step', 'ticks': [61]},
        {'event': 'messages lost', 'topics': {'/clock': 3}},
        {'event': 'ticks repeated in the bag', 'topics': {'/robot_1/pose': [12]}},
        {'event': 'ticks missing in the bag', 'topics': {'/clock': [7]}},
    ]
    text = format_summary({'scenario': 's', 'robots': 3, 'duration_s': 8.0, 'messages_recorded': 1,
                           'message_counts': {'/clock': 1}, 'unrecovered': events})
    assert 'not recovered exactly (docs/faults.md): outages overlapped; ticks not in lock-step' in text


def test_the_lockstep_recorder_drops_a_recent_tick_sent_again_and_keeps_a_bounded_window():
    from formation_coordinator.nodes.recorder import RecentStamps

    stamps = RecentStamps(depth=3)
    ticks = [k.to_bytes(8, 'little') for k in range(1, 6)]
    assert [stamps.repeated(t) for t in ticks[:3]] == [False] * 3
    assert stamps.repeated(ticks[2]) and stamps.repeated(ticks[0])       # a restarted writer's recent ticks
    assert not stamps.repeated(ticks[3])                                  # tick 4 pushes tick 1 out of the window
    assert not stamps.repeated(ticks[0])                                  # ... so tick 1 counts as new again
    assert stamps.repeated(ticks[3]) and stamps.repeated(ticks[0])
