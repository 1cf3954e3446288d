"""The wall-time data path: nothing lost in the bag, counted; event-triggered robots.

A 10-robot wall-time run, one process per robot and all in one ``robot_host``: the recorder's own
count (the publishers' sequence numbers against what it wrote, ``summary.json``) says that every
message of every topic reached the bag. And one robot node in this process, fed by hand: it steps
once per neighbour set, publishes its pose half a period after the set's stamp (its timer wakes
once a set), and once the sets stop its timer steps it until the inputs are stale, then it holds.
A wall-time sensor senses each robot's newest pose, taken by its own callbacks.
"""

from __future__ import annotations

import functools
import json
import time

import numpy as np
import pytest
import yaml
from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration

from formation_bag import topic_counts
from formation_core.ring import ring_scenario_data
from formation_ros import codes, names
from formation_ros import conversions as conv
from formation_ros.messages import pose_stamped
from formation_ros.qos import STREAM_QOS
from range_sensor_sim.node import RangeSensorSimNode
from robot_agent.node import RobotAgentNode

pytestmark = pytest.mark.integration

RATE_HZ = 20.0
DEADLINE_S = 20.0


def ring_scenario(n: int, duration_s: float) -> dict:
    """The ring of :mod:`formation_core.ring` without start jitter, every rate 20 Hz."""
    return ring_scenario_data(n, duration_s, RATE_HZ, name=f'wall_ring_{n}', jitter_m=0.0, decimals=4)


@pytest.mark.parametrize('hosting', ['process', 'shared'])
def test_a_ten_robot_wall_time_run_loses_nothing(hosting, run_graph, tmp_path):
    n = 10
    scenario = tmp_path / 'ring.yaml'
    scenario.write_text(yaml.safe_dump(ring_scenario(n, 8.0), sort_keys=False))
    out, summary = run_graph(scenario, clock='wall', hosting=hosting, startup_timeout=90.0)

    counts = summary['recorder_counts']
    streams = {names.LEADER_STATE, names.SENSING_GRAPH, names.FORMATION_STATUS,
               *(names.robot_topic(i, names.STATUS) for i in range(n))}
    per_robot = {names.robot_topic(i, t) for i in range(n) for t in (names.POSE, names.NEIGHBOURS)}
    batches = {names.NEIGHBOUR_SETS, names.ROBOT_STATES}
    if hosting == 'process':                      # each robot process has its own pose and set
        streams |= per_robot
        absent = batches                          # one topic per datum: no batch without a robot_host
    else:                                         # the host's robots' poses and sets are in its batches only
        streams |= batches
        absent = per_robot
    assert streams <= set(counts), sorted(streams - set(counts))
    assert not absent & set(counts), sorted(absent & set(counts))
    for topic in streams:
        c = counts[topic]
        assert c['published'] is not None and c['published'] > 0, (topic, c)
        assert (c['recorded'], c['lost']) == (c['published'], 0), (topic, c)
    assert summary['messages_lost'] == 0
    assert summary['messages_published'] == sum(c['published'] for c in counts.values())
    # The count is the recorder's, the bag agrees with it.
    in_bag = topic_counts(out / 'bag')
    full = json.loads((out / 'bag' / 'recorder_counts.json').read_text())
    assert {t: c['in_bag'] for t, c in full.items()} == {t: in_bag.get(t, 0) for t in full}
    # Every robot tracked at about the rate for most of the run.
    for i in range(n):
        assert counts[names.robot_topic(i, names.STATUS)]['published'] >= 0.5 * RATE_HZ * 8.0, i
    if hosting == 'shared':
        assert 'stepped in one batch' in (out / 'logs' / 'robot_host.log').read_text()


# --- one robot, by hand ----------------------------------------------------------------------------

ROBOT_ID = 1
STALE_S = 0.6
JITTER_S = 0.3 / RATE_HZ          # how late every other neighbour set is sent
SET_DELAY_S = 0.2 / RATE_HZ       # how long before its sending a neighbour set is stamped


def test_a_wall_time_robot_steps_once_per_neighbour_set_and_holds_when_they_stop(in_process):
    robot = in_process.add(functools.partial(RobotAgentNode, namespace=names.robot_namespace(ROBOT_ID)),
                           robot_id=ROBOT_ID, initial_position_m=[0.0, 0.0], partner_ids=[2], partner_weights=[1.0],
                           partner_distances_m=[1.0], control_rate_hz=RATE_HZ, stale_timeout_s=STALE_S,
                           clock_mode='wall')
    probe = in_process.probe()
    leader_pub = probe.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
    sets_pub = probe.create_publisher(NeighbourSet, names.robot_topic(ROBOT_ID, names.NEIGHBOURS), STREAM_QOS)
    statuses: list[tuple[float, RobotStatus]] = []
    poses: list[PoseStamped] = []
    probe.create_subscription(RobotStatus, names.robot_topic(ROBOT_ID, names.STATUS),
                              lambda m: statuses.append((time.monotonic(), m)), STREAM_QOS)
    probe.create_subscription(PoseStamped, names.robot_topic(ROBOT_ID, names.POSE), poses.append, STREAM_QOS)
    in_process.spin_until(lambda: leader_pub.get_subscription_count() and sets_pub.get_subscription_count()
                          and probe.count_publishers(names.robot_topic(ROBOT_ID, names.STATUS)), DEADLINE_S,
                          'the robot and the probe to match')

    def send_leader():
        msg = LeaderState()
        conv.fill_leader_state(msg, probe.get_clock().now().to_msg(), 0.0, 0.0, 0.0, True, np.zeros(2),
                               np.zeros(2), 2, [])
        leader_pub.publish(msg)

    set_ns: list[int] = []

    def send_set():
        # Stamped SET_DELAY_S ago: the sensed instant, before the sensor's own work and the hop.
        stamp = probe.get_clock().now() - Duration(nanoseconds=round(SET_DELAY_S * 1e9))
        set_ns.append(stamp.nanoseconds)
        msg = NeighbourSet()
        conv.fill_neighbour_set(msg, stamp.to_msg(), ROBOT_ID, 3.0, np.array([2]), np.array([[1.2, 0.0, 0.0]]),
                                np.array([1.2]), np.array([stamp.nanoseconds * 1e-9]))
        sets_pub.publish(msg)

    def tracking():
        return [m for _, m in statuses if m.state == codes.STATE_TRACKING]

    send_leader()
    # The leader runs, no neighbour set yet: the robot holds (not WAITING: it heard the leader).
    in_process.spin_until(lambda: any(m.state == codes.STATE_HOLDING for _, m in statuses), DEADLINE_S,
                          'the robot to hear the leader')
    # A set every period from a timer of the probe (as the sensor does, every other one late): one
    # step per set, no watchdog step in between, each status right after its set.
    sets = 20
    sent: list[float] = []

    def tick():
        if len(sent) < sets:
            if len(sent) % 2:
                time.sleep(JITTER_S)                         # every other set late, as under load
            send_leader()
            sent.append(time.monotonic())
            send_set()
    wakes: list[float] = []                                  # the robot's timer callbacks
    set_ticks: set[int] = set()                              # stamps [ns] of its ticks on a set, not on its timer
    in_timer = [False]
    timer_callback, robot_tick = robot._timer.callback, robot.robot.wall_tick

    def on_timer():
        wakes.append(time.monotonic())
        in_timer[0] = True
        try:
            timer_callback()
        finally:
            in_timer[0] = False

    def tick_traced(now_ns: int):
        if not in_timer[0]:
            set_ticks.add(now_ns)                            # the status of this tick carries this stamp
        return robot_tick(now_ns)
    robot._timer.callback = on_timer
    robot.robot.wall_tick = tick_traced                      # the Robot piece the node hands each tick to
    probe.create_timer(1.0 / RATE_HZ, tick)
    in_process.spin_until(lambda: len(sent) == sets, DEADLINE_S, 'the probe to send its neighbour sets')

    def stamps_of(messages) -> set[int]:
        return {conv.stamp_nanoseconds(m.header.stamp) for m in messages}

    # The robot took the last set (it admitted its stamp) and the probe holds the status of every
    # tick the sets made.
    in_process.spin_until(lambda: robot._neighbours_stamp.last >= set_ns[-1] * 1e-9 - 1e-6
                          and set_ticks <= stamps_of(m for _, m in statuses), DEADLINE_S,
                          'the robot to take every set and the probe to receive their statuses')
    steps_seen = [m for _, m in statuses if m.state == codes.STATE_TRACKING
                  and conv.stamp_nanoseconds(m.header.stamp) in set_ticks]
    assert len(set_ticks) <= sets                            # at most one tick per set
    assert len(steps_seen) >= sets - 2, [m.state for _, m in statuses]
    # No step without a set while the sets come: every step between the first and the last tick on
    # a set was a tick on a set.
    unasked = sorted(t for t in stamps_of(tracking()) if min(set_ticks) <= t <= max(set_ticks) and t not in set_ticks)
    assert unasked == [], unasked
    for m in steps_seen:
        assert 0.0 <= m.sensed_pose_age < STALE_S, m.sensed_pose_age       # the set's own stamp, just sent
        assert m.partners_sensed == 1
    # The pose goes out after the step, half a period after the stamp of the set it stepped on
    # (the robot's timer, reset by the step), before the next set.
    step_ns = [conv.stamp_nanoseconds(m.header.stamp) for m in steps_seen]
    pose_ns = sorted(conv.stamp_nanoseconds(p.header.stamp) for p in poses)
    after_set = []
    for t in step_ns[:-1]:
        after = [p for p in pose_ns if p > t]
        assert after, (t, 'no pose after the step')
        stepped_on = max(s for s in set_ns if s <= t)
        after_set.append((after[0] - stepped_on) * 1e-9)
    assert min(after_set) >= 0.45 / RATE_HZ, after_set       # never with the status
    assert np.median(after_set) < 0.6 / RATE_HZ, after_set   # half a period after the set's stamp
    # Built at the step for that instant and stamped with it (the timer's wake only sends it).
    assert np.median(np.abs(np.array(after_set) - 0.5 / RATE_HZ)) < 1e-6, after_set
    # After the pose the timer sleeps until the watchdog would be due: while the sets come it
    # wakes once a set (the pose), not every half period.
    between = [t for t in wakes if sent[0] < t < sent[-1]]
    assert len(between) <= len(sent) + 1, (len(between), len(sent))
    # No more sets: the watchdog steps the robot on the last one until it is stale, then it holds
    # (stale counts from when the robot received the last set, which is after it was sent).
    last_set = sent[-1]
    in_process.spin_until(lambda: (send_leader() or True) and statuses and statuses[-1][1].state == codes.STATE_HOLDING,
                          DEADLINE_S, 'the robot to hold once the set is stale')
    held_at = next(t for t, m in statuses if m.state == codes.STATE_HOLDING and t > last_set)
    assert held_at - last_set >= STALE_S * 0.9
    watchdog_steps = [t for t, m in statuses if m.state == codes.STATE_TRACKING and last_set < t < held_at
                      and conv.stamp_nanoseconds(m.header.stamp) not in set_ticks]
    assert len(watchdog_steps) >= 3, 'the timer kept stepping the robot while its inputs were fresh'
    assert robot.config.robot_id == ROBOT_ID


def test_a_wall_time_sensor_senses_each_robots_newest_pose_and_forgets_a_stale_one(in_process):
    """range_sensor_sim on wall time: each pose's callback keeps the newest, the tick senses them."""
    sensor = in_process.add(RangeSensorSimNode, robot_ids=[1, 2], sensing_ranges_m=[3.0, 3.0], rate_hz=RATE_HZ,
                            dimension=2, stale_timeout_s=STALE_S, clock_mode='wall')
    probe = in_process.probe()
    pubs = {i: probe.create_publisher(PoseStamped, names.robot_topic(i, names.POSE), STREAM_QOS) for i in (1, 2)}
    sets: list[NeighbourSet] = []
    probe.create_subscription(NeighbourSet, names.robot_topic(1, names.NEIGHBOURS), sets.append, STREAM_QOS)
    in_process.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()) and sets, DEADLINE_S,
                          'the probe and the sensor to match')
    # The sensor's own node subscribes (no companion node, nothing outside the executor).
    assert [i.node_name for i in sensor.get_subscriptions_info_by_topic(names.robot_topic(2, names.POSE))] == \
        ['range_sensor_sim']
    assert sensor.count_publishers(names.NEIGHBOUR_SETS) == 0           # no robot_host: no batch

    def send(x2: float) -> None:
        stamp = probe.get_clock().now().to_msg()
        pubs[1].publish(pose_stamped([0.0, 0.0], stamp))
        pubs[2].publish(pose_stamped([x2, 0.0], stamp))

    def sensed_robot_2() -> list[float]:
        return [float(m.positions[0]) for m in sets if list(m.ids) == [2]]

    for x2 in (0.5, 0.8, 1.0):                             # between two ticks: the newest is sensed
        send(x2)
    stopped = time.monotonic()                             # the last pose was sent; DDS receives it after
    in_process.spin_until(lambda: sensed_robot_2(), DEADLINE_S, 'robot 1 to sense robot 2')
    assert sensed_robot_2()[0] == 1.0, sensed_robot_2()
    # The poses stop: once older than the stale timeout (by the time DDS received them), robot 2
    # is no longer sensed, and the ticks go on.
    in_process.spin_until(lambda: sets[-1].ids.tolist() == [] and len(sensed_robot_2()) > 2, DEADLINE_S,
                          'robot 2 to go stale')
    assert time.monotonic() - stopped >= 0.9 * STALE_S
    ticks = len(sets)
    in_process.spin_until(lambda: len(sets) - ticks >= 5, DEADLINE_S, 'the sensor to go on with its ticks')
    assert all(m.ids.tolist() == [] for m in sets[ticks:])          # robot 2 stays forgotten
