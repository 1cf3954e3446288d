"""The leader, monitor, sensor, markers and robot nodes in this process: built with parameter overrides in
their own rclpy Context on a leased domain, fed hand-made messages, spun with a deadline; what they
publish is checked against formation_core computed on the same inputs.

No process is spawned; DDS is used (run under the graph lock like the other integration tests).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np
import pytest
from formation_msgs.msg import FormationStatus, LeaderState, NeighbourSet, RobotStatus, SensingGraph
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from formation_core.agent import aggregate_error
from formation_core.formation import formation_value
from formation_core.paths import advance_leader
from formation_core.scenario import ScenarioError, load_scenario
from formation_core.sensing import (classify, mutually_sensed_pairs, sensing_adjacency, strong_components,
                                    weak_components)
from formation_core.sensor_models import SensingStage, SensorModel
from formation_coordinator.nodes.leader import LeaderNode
from formation_coordinator.nodes.markers import MarkersNode, component_colour
from formation_coordinator.nodes.monitor import MonitorNode
from formation_ros import codes, names
from formation_ros import conversions as conv
from formation_ros.config import ConfigError
from formation_ros.lockstep import Ticks
from formation_ros.messages import point, pose_stamped
from formation_ros.qos import LOCKSTEP_QOS, STREAM_QOS
from range_sensor_sim.node import RangeSensorSimNode
from robot_agent.node import RobotAgentNode

from .graph_helpers import CONFIG

pytestmark = pytest.mark.integration

TRIANGLE = CONFIG / 'triangle.yaml'
DEADLINE_S = 20.0


def collect(probe, msg_type, topic, qos) -> list:
    """Subscribe ``probe`` to ``topic``; the returned list fills with what arrives."""
    got: list = []
    probe.create_subscription(msg_type, topic, got.append, qos)
    return got


def matched(*publishers) -> bool:
    return all(p.get_subscription_count() > 0 for p in publishers)


def node_publishers(node, *topics):
    found = [p for p in node.publishers if p.topic_name in topics]
    assert len(found) == len(topics), ([p.topic_name for p in node.publishers], topics)
    return found


def status_msg(robot_id: int, stamp, position, reference, reference_relative, rho: float,
               state: int = codes.STATE_READY) -> RobotStatus:
    msg = RobotStatus()
    conv.set_header(msg.header, stamp)
    msg.robot_id, msg.state, msg.tracking_error = int(robot_id), int(state), float(rho)
    msg.position, msg.reference, msg.reference_relative = point(position), point(reference), point(reference_relative)
    return msg


# --- leader ------------------------------------------------------------------------------------

def test_leader_lockstep_closes_tick_0_with_clock_and_the_state_of_tick_1(in_process):
    sc = load_scenario(TRIANGLE)
    leader = in_process.add(LeaderNode, scenario_file=str(TRIANGLE), clock_mode='lockstep', duration_s=1.0)
    probe = in_process.probe()
    states = collect(probe, LeaderState, names.LEADER_STATE, LOCKSTEP_QOS)
    clocks = collect(probe, Clock, names.CLOCK, 10)
    pubs = [probe.create_publisher(RobotStatus, names.robot_topic(i, names.STATUS), LOCKSTEP_QOS) for i in sc.ids]
    in_process.spin_until(lambda: matched(*pubs, *node_publishers(leader, names.LEADER_STATE, names.CLOCK)),
                          DEADLINE_S, 'probe and leader matched')
    ticks = Ticks(sc.rates.control_hz)
    in_process.spin_until(lambda: any(ticks.index(m.header.stamp) == 0 for m in states), DEADLINE_S,
                          'the leader announces tick 0')
    tick0 = [m for m in states if ticks.index(m.header.stamp) == 0][-1]
    assert not tick0.running and tick0.s0 == sc.leader.s0_initial and tick0.s0_rate == 0.0
    np.testing.assert_array_equal(conv.from_point(tick0.position)[:2], sc.leader.path.position(sc.leader.s0_initial))

    rho = np.array([0.3, 0.05, 0.2])
    x = sc.initial_positions
    # Robot 1's status first on robot 2's topic (dropped: wrong id), robot 3's missing: tick 0 stays open.
    pubs[1].publish(status_msg(sc.ids[0], ticks.stamp(0), x[0], x[0], x[0], rho[0]))
    pubs[0].publish(status_msg(sc.ids[0], ticks.stamp(0), x[0], x[0], x[0], rho[0]))
    in_process.spin_for(1.0)
    assert clocks == [], 'tick 0 closed without every status'
    pubs[1].publish(status_msg(sc.ids[1], ticks.stamp(0), x[1], x[1], x[1], rho[1]))
    pubs[2].publish(status_msg(sc.ids[2], ticks.stamp(0), x[2], x[2], x[2], rho[2]))
    in_process.spin_until(lambda: clocks and any(ticks.index(m.header.stamp) == 1 for m in states), DEADLINE_S,
                          'the leader publishes /clock = t_0 and its state of tick 1')
    assert [conv.stamp_nanoseconds(c.clock) for c in clocks] == [0]
    tick1 = next(m for m in states if ticks.index(m.header.stamp) == 1)
    lead = sc.leader
    s0 = advance_leader(lead.path, lead.s0_initial, aggregate_error(rho), lead.c0, lead.alpha0, ticks.dt)
    assert tick1.running and tick1.s0 == s0
    assert tick1.rho_a == float(np.sum(rho))
    np.testing.assert_array_equal(conv.from_point(tick1.position)[:2], lead.path.position(s0))
    assert list(tick1.stale_robot_ids) == [] and tick1.robots_reporting == sc.size
    assert leader.drops.count == 1


def test_leader_rejects_a_bad_parameter_naming_it(in_process):
    with pytest.raises(ConfigError, match='step_timeout_s'):
        in_process.add(LeaderNode, scenario_file=str(TRIANGLE), step_timeout_s=-1.0)
    with pytest.raises(ConfigError, match='clock_mode'):
        in_process.add(LeaderNode, scenario_file=str(TRIANGLE), clock_mode='fast')
    with pytest.raises(ScenarioError, match='not found|No such file|cannot read'):
        in_process.add(LeaderNode, scenario_file=str(CONFIG / 'no_such_scenario.yaml'))


# --- monitor -----------------------------------------------------------------------------------

def test_monitor_lockstep_publishes_tick_0_from_its_inputs(in_process):
    sc = load_scenario(TRIANGLE)
    # On sim time, as in a run: no /clock yet, so the monitor's timer holds t = 0 and it awaits tick 0.
    monitor = in_process.add(MonitorNode, scenario_file=str(TRIANGLE), clock_mode='lockstep', use_sim_time=True)
    probe = in_process.probe()
    out = collect(probe, FormationStatus, names.FORMATION_STATUS, LOCKSTEP_QOS)
    status_pubs = [probe.create_publisher(RobotStatus, names.robot_topic(i, names.STATUS), LOCKSTEP_QOS)
                   for i in sc.ids]
    graph_pub = probe.create_publisher(SensingGraph, names.SENSING_GRAPH, LOCKSTEP_QOS)
    leader_pub = probe.create_publisher(LeaderState, names.LEADER_STATE, LOCKSTEP_QOS)
    in_process.spin_until(lambda: matched(*status_pubs, graph_pub, leader_pub,
                                          *node_publishers(monitor, names.FORMATION_STATUS)),
                          DEADLINE_S, 'probe and monitor matched')
    ticks = Ticks(sc.rates.control_hz)
    x0 = np.array([0.5, -0.25, 0.0])
    refs = conv.to3(sc.initial_positions[0])[None] + np.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0], [0.4, 0.9, 0.0]])
    true = refs + np.array([[0.02, 0.0, 0.0], [0.0, -0.03, 0.0], [0.01, 0.01, 0.0]])
    for k, robot_id in enumerate(sc.ids):
        status_pubs[k].publish(status_msg(robot_id, ticks.stamp(0), true[k], refs[k], refs[k] - x0,
                                          float(np.linalg.norm(true[k] - refs[k]))))
    adj = np.array([[False, True, True], [True, False, False], [False, True, False]])   # 1<->2, 1->3, 3->2
    graph = SensingGraph()
    conv.fill_sensing_graph(graph, ticks.stamp(0), sc.ids, sc.sensing_ranges, true, adj)
    graph_pub.publish(graph)
    in_process.spin_for(0.5)
    assert out == [], 'published before the leader state of tick 0 was in'
    leader = LeaderState()
    conv.fill_leader_state(leader, ticks.stamp(0), 0.0, 0.0, 0.0, False, x0, np.zeros(3), sc.size, [])
    leader_pub.publish(leader)
    in_process.spin_until(lambda: out, DEADLINE_S, 'the monitor publishes tick 0')
    msg = out[-1]
    assert ticks.index(msg.header.stamp) == 0 and list(msg.robot_ids) == sc.ids.tolist()
    form = sc.formation
    # Each robot's own x0 (reference - reference_relative), in 3-D as the nodes compute (z = 0).
    x0_used = refs - (refs - x0)
    assert msg.graph_class == int(classify(adj, form)) == codes.CLASS_WEAKLY_CONNECTED
    assert msg.formation_value_reference == float(formation_value(refs - x0, form))
    assert msg.formation_value_true == float(formation_value(true - x0_used, form))
    np.testing.assert_allclose(msg.formation_value_true, formation_value((true - x0)[:, :sc.dimension], form),
                               rtol=1e-12)
    assert msg.weak_component_count == weak_components(adj)[0] == 1
    assert msg.strong_component_count == strong_components(adj)[0]
    assert msg.formation_pairs_sensed == int(np.sum(mutually_sensed_pairs(adj, form))) == 1
    assert msg.formation_pairs == len(form.active_pairs()) and list(msg.stale_robot_ids) == []


def test_monitor_drops_a_graph_naming_an_unknown_robot(in_process):
    sc = load_scenario(TRIANGLE)
    monitor = in_process.add(MonitorNode, scenario_file=str(TRIANGLE), clock_mode='lockstep')
    probe = in_process.probe()
    graph_pub = probe.create_publisher(SensingGraph, names.SENSING_GRAPH, LOCKSTEP_QOS)
    in_process.spin_until(lambda: matched(graph_pub), DEADLINE_S, 'probe and monitor matched')
    graph = SensingGraph()
    ids = np.array([*sc.ids[:2], 99])
    conv.fill_sensing_graph(graph, Ticks(sc.rates.control_hz).stamp(0), ids, sc.sensing_ranges,
                            np.zeros((3, 3)), np.ones((3, 3), dtype=bool))
    graph_pub.publish(graph)
    in_process.spin_until(lambda: monitor.drops.count == 1, DEADLINE_S, 'the monitor drops the graph')
    assert monitor._graphs == {}


# --- sensor ------------------------------------------------------------------------------------

SENSOR_IDS = [4, 7, 9]
SENSOR_RANGES = [1.0, 2.5, 1.5]
SENSOR_POSITIONS = np.array([[0.0, 0.0], [1.2, 0.0], [0.0, 1.4]])   # 7 sees 4 and 9; 9 sees 4; 4 sees no one


def run_sensor_tick0(in_process, **params):
    """Start the sensor (lock-step, 2-D), publish the poses of tick 0; return (neighbour sets by id, graph)."""
    node = in_process.add(RangeSensorSimNode, robot_ids=SENSOR_IDS, sensing_ranges_m=SENSOR_RANGES,
                          rate_hz=20.0, dimension=2, clock_mode='lockstep', **params)
    probe = in_process.probe()
    sets = {i: collect(probe, NeighbourSet, names.robot_topic(i, names.NEIGHBOURS), LOCKSTEP_QOS) for i in SENSOR_IDS}
    graphs = collect(probe, SensingGraph, names.SENSING_GRAPH, LOCKSTEP_QOS)
    pubs = [probe.create_publisher(PoseStamped, names.robot_topic(i, names.POSE), LOCKSTEP_QOS) for i in SENSOR_IDS]
    topics = [names.robot_topic(i, names.NEIGHBOURS) for i in SENSOR_IDS] + [names.SENSING_GRAPH]
    in_process.spin_until(lambda: matched(*pubs, *node_publishers(node, *topics)), DEADLINE_S,
                          'probe and sensor matched')
    stamp = Ticks(20.0).stamp(0)
    for k, pub in enumerate(pubs[:2]):
        pub.publish(pose_stamped(SENSOR_POSITIONS[k], stamp))
    in_process.spin_for(0.5)
    assert graphs == [], 'sensed tick 0 before every pose of it was in'
    pubs[2].publish(pose_stamped(SENSOR_POSITIONS[2], stamp))
    in_process.spin_until(lambda: graphs and all(sets.values()), DEADLINE_S, 'the sensor publishes tick 0')
    return {i: s[-1] for i, s in sets.items()}, graphs[-1]


def test_sensor_lockstep_ideal_threshold(in_process):
    sets, graph = run_sensor_tick0(in_process)
    expected = sensing_adjacency(SENSOR_POSITIONS, np.array(SENSOR_RANGES))      # |x_i - x_j| <= delta_i
    np.testing.assert_array_equal(expected, [[False, False, False], [True, False, True], [True, False, False]])
    np.testing.assert_array_equal(conv.graph_adjacency(graph, SENSOR_IDS), expected)
    for k, robot_id in enumerate(SENSOR_IDS):
        ids, positions, stamps = conv.neighbour_arrays(sets[robot_id], expected_observer=robot_id)
        cols = np.flatnonzero(expected[k])
        assert ids.tolist() == [SENSOR_IDS[j] for j in cols]
        np.testing.assert_array_equal(positions[:, :2], SENSOR_POSITIONS[cols])
        np.testing.assert_array_equal(positions[:, 2], 0.0)
        np.testing.assert_array_equal(stamps, 0.0)
        np.testing.assert_allclose(sets[robot_id].distances,
                                   np.linalg.norm(SENSOR_POSITIONS[cols] - SENSOR_POSITIONS[k], axis=1), rtol=0,
                                   atol=1e-15)
        assert sets[robot_id].sensing_range == SENSOR_RANGES[k]


def test_sensor_lockstep_noise_draws_the_simulators_numbers(in_process):
    sets, graph = run_sensor_tick0(in_process, noise_std_m=0.05, detection_p_far=0.5, seed=11)
    stage = SensingStage(SensorModel(noise_std=0.05, p_far=0.5), np.array(SENSOR_RANGES), 11, ids=np.array(SENSOR_IDS))
    adj, measured, _ = stage.sense(0.0, SENSOR_POSITIONS, np.zeros(3), stamp_ns=0)
    np.testing.assert_array_equal(conv.graph_adjacency(graph, SENSOR_IDS), adj)
    for k, robot_id in enumerate(SENSOR_IDS):
        ids, positions, _ = conv.neighbour_arrays(sets[robot_id])
        cols = np.flatnonzero(adj[k])
        assert ids.tolist() == [SENSOR_IDS[j] for j in cols]
        np.testing.assert_array_equal(positions[:, :2], measured[k, cols])


def test_sensor_rejects_bad_parameters_naming_them(in_process):
    with pytest.raises(ConfigError, match='sensing_ranges_m'):
        in_process.add(RangeSensorSimNode, robot_ids=[1, 2], sensing_ranges_m=[1.0])
    with pytest.raises(ConfigError, match='detection_p_near'):
        in_process.add(RangeSensorSimNode, robot_ids=[1], sensing_ranges_m=[1.0], detection_p_near=1.5)
    with pytest.raises(ConfigError, match='fov_rad'):
        in_process.add(RangeSensorSimNode, robot_ids=[1], sensing_ranges_m=[1.0], fov_rad=0.0)


# --- markers -----------------------------------------------------------------------------------

def test_markers_show_robots_coloured_by_weak_component(in_process):
    sc = load_scenario(TRIANGLE)
    markers = in_process.add(MarkersNode, scenario_file=str(TRIANGLE), rate_hz=20.0)
    probe = in_process.probe()
    out = collect(probe, MarkerArray, names.MARKERS, STREAM_QOS)
    graph_pub = probe.create_publisher(SensingGraph, names.SENSING_GRAPH, STREAM_QOS)
    in_process.spin_until(lambda: matched(graph_pub, *node_publishers(markers, names.MARKERS)), DEADLINE_S,
                          'probe and markers matched')
    positions = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 3.0, 0.0]])
    adj = np.array([[False, True, False], [True, False, False], [False, False, False]])   # {1, 2} and {3}
    graph = SensingGraph()
    conv.fill_sensing_graph(graph, probe.get_clock().now().to_msg(), sc.ids, sc.sensing_ranges, positions, adj)

    def robots_shown():
        graph_pub.publish(graph)
        return out and any(m.ns == 'robots' for m in out[-1].markers)
    in_process.spin_until(robots_shown, DEADLINE_S, 'the markers show the robots')
    by_ns: dict[str, list] = {}
    for m in out[-1].markers:
        by_ns.setdefault(m.ns, []).append(m)
    bodies = {m.id: m for m in by_ns['robots']}
    assert sorted(bodies) == sorted(sc.ids.tolist())
    _, labels = weak_components(adj)
    for k, robot_id in enumerate(sc.ids):
        np.testing.assert_array_equal(conv.from_point(bodies[robot_id].pose.position), positions[k])
        want, got = component_colour(int(labels[k])), bodies[robot_id].color           # float32 on the wire
        np.testing.assert_allclose([got.r, got.g, got.b], [want.r, want.g, want.b], rtol=1e-6)
    assert bodies[sc.ids[0]].color == bodies[sc.ids[1]].color != bodies[sc.ids[2]].color
    disks = {m.id: m for m in by_ns['sensing_range']}
    assert [disks[i].scale.x for i in sc.ids] == [2.0 * r for r in sc.sensing_ranges]
    (edges,) = by_ns['sensing_edges']
    assert len(edges.points) == 2 * int(adj.sum())              # one line per directed edge
    (pairs,) = by_ns['formation_pairs']
    assert len(pairs.points) == 2 * len(sc.formation.active_pairs())


def test_markers_reject_a_rate_out_of_range(in_process):
    with pytest.raises(ConfigError, match='rate_hz'):
        in_process.add(MarkersNode, scenario_file=str(TRIANGLE), rate_hz=-1.0)
    with pytest.raises(ConfigError, match='rate_hz'):
        in_process.add(MarkersNode, scenario_file=str(TRIANGLE), rate_hz=math.inf)


# --- robot ---------------------------------------------------------------------------------------

ROBOT_HZ = 20.0
SET_EVERY = 2                     # the probe's neighbour sets come every other control period
SETS, WARM_SETS = 24, 14          # sets sent; the first ones let the robot learn their interval


@pytest.mark.parametrize('step_trigger, publish_reference', [('neighbours', False), ('timer', True)])
def test_a_wall_time_robot_steps_on_its_step_trigger_and_publishes_its_reference_when_asked(
        in_process, step_trigger, publish_reference):
    """Sets every other period: on its neighbours the robot steps once a set (once it has learnt
    their interval, the watchdog waits 1.5 of them), on its timer every period; ``reference`` carries x_id only with
    ``publish_reference``, equal to the status's."""
    robot = in_process.add(functools.partial(RobotAgentNode, namespace=names.robot_namespace(1)),
                           robot_id=1, initial_position_m=[0.0, 0.0], partner_ids=[2], partner_weights=[1.0],
                           partner_distances_m=[1.0], control_rate_hz=ROBOT_HZ, stale_timeout_s=1.0,
                           clock_mode='wall', step_trigger=step_trigger, publish_reference=publish_reference)
    assert robot.config.step_trigger == step_trigger
    probe = in_process.probe()
    leader_pub = probe.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
    sets_pub = probe.create_publisher(NeighbourSet, names.robot_topic(1, names.NEIGHBOURS), STREAM_QOS)
    statuses: list[tuple[float, RobotStatus]] = []
    probe.create_subscription(RobotStatus, names.robot_topic(1, names.STATUS),
                              lambda m: statuses.append((time.monotonic(), m)), STREAM_QOS)
    references = collect(probe, PoseStamped, names.robot_topic(1, names.REFERENCE), STREAM_QOS)
    in_process.spin_until(lambda: matched(leader_pub, sets_pub) and probe.count_publishers(
        names.robot_topic(1, names.STATUS)), DEADLINE_S, 'the robot and the probe to match')
    sent: list[float] = []

    def tick():
        now = probe.get_clock().now()
        leader = LeaderState()
        conv.fill_leader_state(leader, now.to_msg(), 0.0, 0.0, 0.0, True, np.zeros(2), np.zeros(2), 2, [])
        leader_pub.publish(leader)
        tick.count += 1
        if tick.count % SET_EVERY == 0 and len(sent) < SETS:
            msg = NeighbourSet()
            conv.fill_neighbour_set(msg, now.to_msg(), 1, 3.0, np.array([2]), np.array([[1.2, 0.0, 0.0]]),
                                    np.array([1.2]), np.array([now.nanoseconds * 1e-9]))
            sets_pub.publish(msg)
            sent.append(time.monotonic())
    tick.count = 0
    probe.create_timer(1.0 / ROBOT_HZ, tick)
    in_process.spin_until(lambda: len(sent) == SETS, DEADLINE_S, 'the probe to send its neighbour sets')
    steps = [t for t, m in statuses if m.state == codes.STATE_TRACKING and sent[WARM_SETS] <= t < sent[-1]]
    sets_between = SETS - 1 - WARM_SETS                     # the sets of the window, each stepped on
    if step_trigger == 'neighbours':
        assert sets_between - 1 <= len(steps) <= sets_between + 1, (len(steps), sets_between)
    else:
        assert len(steps) >= 1.6 * sets_between, (len(steps), sets_between)
    if publish_reference:
        assert references
        last = references[-1]
        match = [m for _, m in statuses if m.header.stamp == last.header.stamp]
        assert match and conv.from_point(last.pose.position).tolist() == conv.from_point(match[0].reference).tolist()
    else:
        assert references == [] and statuses


# --- the executor a node process spins in ---------------------------------------------------------

@pytest.mark.parametrize('executor, executor_class', [('events', 'EventsExecutor'),
                                                      ('single_threaded', 'SingleThreadedExecutor')])
def test_the_executor_parameter_picks_the_executor_and_the_node_runs_in_it(in_process, executor, executor_class):
    """``executor`` (formation_ros.node_main.executor_kind): a wall-time sensor spun by the executor
    it names senses a robot's pose and publishes its set and the graph every tick."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from formation_ros.node_main import executor_kind, make_executor

    sensor = RangeSensorSimNode(context=in_process.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {'robot_ids': [1, 2], 'sensing_ranges_m': [3.0, 3.0], 'rate_hz': 20.0,
                                           'dimension': 2, 'clock_mode': 'wall', 'executor': executor}.items()])
    probe = Node('executor_probe', context=in_process.context)
    in_process.nodes += [sensor, probe]                  # destroyed with the graph; spun only here
    kind = executor_kind(sensor)
    spinner = make_executor(kind, context=in_process.context)
    try:
        assert (kind, type(spinner).__name__) == (executor, executor_class)
        pubs = [probe.create_publisher(PoseStamped, names.robot_topic(i, names.POSE), STREAM_QOS) for i in (1, 2)]
        sets = collect(probe, NeighbourSet, names.robot_topic(1, names.NEIGHBOURS), STREAM_QOS)
        graphs = collect(probe, SensingGraph, names.SENSING_GRAPH, STREAM_QOS)
        spinner.add_node(sensor)
        spinner.add_node(probe)
        deadline, next_pose = time.monotonic() + DEADLINE_S, 0.0
        while not (sets and sets[-1].ids.tolist() == [2] and len(graphs) >= 5):
            assert time.monotonic() < deadline, (f'no sensing in the {executor} executor within {DEADLINE_S} s: '
                                                 f'{len(sets)} sets, {len(graphs)} graphs, pose readers '
                                                 f'{[p.get_subscription_count() for p in pubs]}')
            if time.monotonic() >= next_pose:             # poses at the sensor's rate, as robots send them
                next_pose = time.monotonic() + 0.05
                stamp = probe.get_clock().now().to_msg()
                for i, pub in zip((1, 2), pubs):
                    pub.publish(pose_stamped([float(i - 1), 0.0], stamp))
            spinner.spin_once(timeout_sec=0.01)
        assert math.isclose(float(sets[-1].positions[0]), 1.0)      # robot 2, 1 m from robot 1
    finally:
        spinner.shutdown(timeout_sec=1.0)


def test_an_unknown_executor_parameter_is_a_config_error_naming_it(in_process):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from formation_ros.node_main import executor_kind

    node = Node('bad_executor', context=in_process.context, parameter_overrides=[Parameter('executor', value='multi')])
    in_process.nodes.append(node)
    with pytest.raises(ConfigError, match=r"executor must be one of events, single_threaded, got 'multi'"):
        executor_kind(node)


# --- robot_host on wall time ------------------------------------------------------------------------

HOST_SETS, HOST_WARM_SETS = 16, 6
HOST_STEP_S = 0.035               # longer than half a period at 20 Hz: the deferred poses must not wait for it


def test_a_slow_robot_host_still_sends_every_robots_pose_half_a_period_after_each_set(in_process, monkeypatch):
    """A host whose batch step takes 35 ms (more than half a 50 ms period) sends each robot's deferred
    pose (in /formation/robot_states: a hosted robot has no pose topic) once per neighbour set,
    stamped from half a period after the set's stamp to the next set's: poses are due at an instant, not a fixed delay after the (late) step, which a timer re-armed by
    every set would never reach (it then sent none)."""
    from formation_msgs.msg import NeighbourSets, RobotStates
    from robot_agent.host import BatchStep, RobotHostNode

    run = BatchStep.run

    def slow_run(self, ticks):
        time.sleep(HOST_STEP_S)
        run(self, ticks)
    monkeypatch.setattr(BatchStep, 'run', slow_run)
    ids = [1, 2, 3]
    host = in_process.add(RobotHostNode, scenario_file=str(TRIANGLE), robot_ids=ids, clock_mode='wall')
    in_process.nodes += host.robots
    probe = in_process.probe()
    leader_pub = probe.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
    sets_pub = probe.create_publisher(NeighbourSets, names.NEIGHBOUR_SETS, STREAM_QOS)
    poses: dict[int, list[tuple[float, int]]] = {i: [] for i in ids}

    def on_states(msg: RobotStates) -> None:          # the hosted robots' poses (they have no pose topic)
        for i in msg.robot_ids:
            poses[int(i)].append((time.monotonic(), conv.stamp_nanoseconds(msg.header.stamp)))
    probe.create_subscription(RobotStates, names.ROBOT_STATES, on_states, STREAM_QOS)
    in_process.spin_until(lambda: matched(leader_pub, sets_pub) and probe.count_publishers(names.ROBOT_STATES)
                          and not any(probe.count_publishers(names.robot_topic(i, names.POSE)) for i in ids),
                          DEADLINE_S, 'the host and the probe to match')
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0]])
    adjacency = ~np.eye(3, dtype=bool)
    sent: list[tuple[float, int]] = []

    def tick():
        now = probe.get_clock().now()
        leader = LeaderState()
        conv.fill_leader_state(leader, now.to_msg(), 0.0, 0.0, 0.0, True, np.zeros(2), np.zeros(2), 3, [])
        leader_pub.publish(leader)
        if len(sent) < HOST_SETS:
            msg = NeighbourSets()
            conv.fill_neighbour_sets(msg, now.to_msg(), np.array(ids), np.full(3, 5.0), adjacency,
                                     np.broadcast_to(positions[None], (3, 3, 3)), np.ones((3, 3)),
                                     np.full(3, now.nanoseconds * 1e-9))
            sets_pub.publish(msg)
            sent.append((time.monotonic(), now.nanoseconds))
    probe.create_timer(0.05, tick)
    in_process.spin_until(lambda: len(sent) == HOST_SETS, DEADLINE_S, 'the probe to send its neighbour sets')
    half_period_ns = 25_000_000
    for (_, set_ns), (_, next_ns) in zip(sent[HOST_WARM_SETS:-1], sent[HOST_WARM_SETS + 1:]):
        for i in ids:
            between = [(t, s) for t, s in poses[i] if set_ns + half_period_ns - 1_000 <= s < next_ns]   # float seconds
            assert len(between) == 1, (f'robot {i}: {len(between)} poses stamped from half a period after the set '
                                       f'of {set_ns} ns to the next; poses {[s - set_ns for _, s in poses[i]][-8:]} '
                                       'ns from it')
