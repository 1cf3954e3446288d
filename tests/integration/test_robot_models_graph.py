"""Integration: robot models, an external base (cmd_vel / odom) and an imperfect sensor in node graphs.

Each model's lock-step graph run equals the batch simulator tick by tick; a robot driven through
the external-plant mode by a stand-in base joins a wall-time graph; with noise and dropout the
lock-step graph draws the batch's numbers.
"""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest
import yaml

from formation_core.scenario import load_scenario
from formation_core.simulate import simulate
from formation_bag import read_bag
from formation_coordinator.runner.processes import ProcessGroup, dds_environment, find_executable, lease_domain
from formation_coordinator.runner import RunOptions, run_scenario
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.codes import CLASS_UNKNOWN, class_label
from formation_ros.lockstep import Ticks
from formation_ros.messages import pose_stamped, quaternion_from_yaw
from robot_agent.config import robot_parameters

from .graph_helpers import CONFIG, assert_lockstep_run_equals_batch, processes_mentioning

pytestmark = pytest.mark.integration

DURATION_S = 20.0
# Lock-step runs equal the batch simulator, which brings F below 1e-6 F(0) in 20 s on these models
# (triangle_unicycle.yaml: 4.7e-10 m^4 from 0.694).
F_RATIO_LOCKSTEP = 1e-6
# On wall time (the external base) a sensed pose is one sensor tick plus transport old (50-100 ms),
# and the bodies, trailing their references by the look-ahead around the sinusoid's bends, move in
# the leader frame meanwhile; observed F(end) / F(0) = 1.7e-4 to 4.5e-4 (pair distances within
# 0.7 %). 2e-3 (about 1.5 %) leaves a factor 4 for a loaded machine and is still 500 times below F(0).
F_RATIO_WALL = 2e-3


def _ros_args(params: dict) -> list[str]:
    args = []
    for key, value in params.items():
        args += ['-p', f'{key}:={value if isinstance(value, str) else json.dumps(value)}']
    return args


def test_double_integrator_triangle_graph_converges_and_matches_batch(tmp_path):
    # Example 2.1 with double-integrator robots (critically damped; acceleration limited).
    data = yaml.safe_load((CONFIG / 'triangle.yaml').read_text())
    data['name'] = 'triangle_double_integrator'
    data['robot_model'] = {'type': 'double_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0, 'max_accel': 2.0}
    path = tmp_path / 'triangle_double_integrator.yaml'
    path.write_text(yaml.safe_dump(data))
    scenario = load_scenario(path)
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=DURATION_S, quiet=True))
    assert processes_mentioning(str(out)) == []
    batch = simulate(scenario, duration=DURATION_S)
    assert_lockstep_run_equals_batch(scenario, out, DURATION_S, summary, batch=batch)
    assert summary['formation_value_end'] < F_RATIO_LOCKSTEP * summary['formation_value_start'], summary
    assert summary['final_graph_class'] == 'global'
    assert batch.tracking_error.max() < 0.5                       # bounded (Corollary 2.1)


def test_unicycle_triangle_graph_converges_and_matches_batch(tmp_path):
    path = CONFIG / 'triangle_unicycle.yaml'
    scenario = load_scenario(path)
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=DURATION_S, quiet=True))
    assert processes_mentioning(str(out)) == []
    assert_lockstep_run_equals_batch(scenario, out, DURATION_S, summary)
    assert summary['formation_value_end'] < F_RATIO_LOCKSTEP * summary['formation_value_start'], summary
    assert summary['final_graph_class'] == 'global'

    # Every robot ran the unicycle plant with the scenario's limits.
    for robot in scenario.robots:
        params = yaml.safe_load((out / 'params' / f'robot_{robot.id}.yaml').read_text())
        p = params[f'{names.robot_namespace(robot.id)}/robot_agent']['ros__parameters']
        assert p['plant_model'] == 'unicycle' and p['look_ahead_m'] == 0.2 and p['max_turn_rate_radps'] == 2.0

    # Tracking error: the look-ahead, as in the batch simulator (0.2 m); the pose's orientation is
    # the unicycle's heading (it turns along the sinusoid, so it is not the identity throughout).
    rho, yaws = {i: [] for i in scenario.ids}, []
    for topic, _, _, msg in read_bag(out / 'bag', topics=[names.robot_topic(i, names.STATUS) for i in scenario.ids]
                                     + [names.robot_topic(1, names.POSE)]):
        if topic.endswith(names.STATUS) and msg.state == 0:
            rho[msg.robot_id].append(msg.tracking_error)
        elif topic.endswith(names.POSE):
            yaws.append(conv.yaw(msg.pose.orientation))
    for i in scenario.ids:
        assert rho[i] and abs(rho[i][-1] - 0.2) < 0.03, (i, rho[i][-5:])
        assert max(rho[i]) < 0.7
    assert np.ptp(yaws) > 0.5 and yaws[0] == pytest.approx(scenario.initial_headings[0], abs=1e-6)


def test_external_base_driven_over_cmd_vel_joins_the_graph(tmp_path, domain_lease):
    """Robot 3 is an external unicycle base: robot_agent (plant_model external) + standin_plant, on wall time."""
    path = CONFIG / 'triangle_unicycle.yaml'
    scenario = load_scenario(path)
    robot_id = 3
    k = scenario.index_of(robot_id)
    domain = domain_lease.domain_id          # held for the whole test: the runner and the base share it
    out = tmp_path / 'run'
    result: dict = {}

    def run():
        try:
            result['summary'] = run_scenario(path, RunOptions(
                out_dir=out, duration=DURATION_S, external_robots=(robot_id,), clock='wall',
                startup_timeout=60.0, quiet=True), lease=domain_lease)
        except Exception as exc:  # reported by the main thread
            result['error'] = exc

    # The base's odometry starts at zero in its own frame; odom sits at the robot's start in the
    # world (REP-105: a localisation system would publish world -> odom).
    odom_frame = f'robot_{robot_id}/odom'
    start, heading = scenario.robots[k].initial_position, float(scenario.initial_headings[k])
    model = scenario.robot_models[k]
    agent = robot_parameters(scenario, robot_id)
    agent.update(plant_model='external', external_kinematics='unicycle', pose_source='odometry',
                 odom_frame=odom_frame, odom_origin_m=[float(v) for v in start], odom_yaw_rad=heading)
    base = {'initial_pose': [0.0, 0.0, 0.0], 'kinematics': 'unicycle', 'rate_hz': 50.0,
            'max_speed_mps': float(model.max_speed), 'max_turn_rate_radps': float(model.max_turn_rate),
            'odom_frame': odom_frame}
    ns = names.robot_namespace(robot_id)
    remap = ['-r', 'odom:=wheel_odom']          # both ends remapped: /robot_3/wheel_odom
    thread = threading.Thread(target=run)
    thread.start()
    group = ProcessGroup(tmp_path / 'robot3-logs', dds_environment(domain))
    try:
        group.start('standin_plant', [str(find_executable('robot_agent', 'standin_plant')), '--ros-args',
                                      '-r', f'__ns:={ns}', *remap, *_ros_args(base)])
        group.start(f'robot_{robot_id}', [str(find_executable('robot_agent', 'robot_agent')), '--ros-args',
                                          '-r', f'__ns:={ns}', *remap, *_ros_args(agent)])
        thread.join(timeout=150.0)
        alive = {p.name: p.alive() for p in group.processes}
    finally:
        group.stop()
    assert not thread.is_alive()
    assert 'error' not in result, result.get('error')
    assert alive == {'standin_plant': True, f'robot_{robot_id}': True}, alive
    summary = result['summary']
    counts = summary['message_counts']
    cmd_topic, odom_topic = f'{ns}/cmd_vel', f'{ns}/wheel_odom'
    assert counts.get(cmd_topic, 0) > 100 and counts.get(odom_topic, 0) > 100, counts
    assert counts.get(names.robot_topic(robot_id, names.POSE), 0) > 100
    assert summary['formation_value_end'] < F_RATIO_WALL * summary['formation_value_start'], summary
    assert summary['final_graph_class'] == 'global'

    speeds, turns, frames = [], [], set()
    for topic, _, _, msg in read_bag(out / 'bag', topics=[cmd_topic, odom_topic]):
        if topic == cmd_topic:
            speeds.append(msg.linear.x)
            turns.append(msg.angular.z)
        else:
            frames.add((msg.header.frame_id, msg.child_frame_id))
    speeds, turns = np.array(speeds), np.array(turns)
    assert np.all(np.isfinite(speeds)) and np.all(np.isfinite(turns))
    assert np.abs(speeds).max() > 0.05 and np.abs(turns).max() > 0.05          # it was driven
    assert np.abs(speeds).max() <= model.max_speed + 1e-9 and np.abs(turns).max() <= model.max_turn_rate + 1e-9
    assert frames == {(odom_frame, 'base_link')}
    # The base tracks like the simulated unicycles: its body trails its reference by the look-ahead.
    rho = [msg.tracking_error for _, _, _, msg in read_bag(out / 'bag', topics=[names.robot_topic(robot_id,
                                                                                                  names.STATUS)])
           if msg.state == 0]
    assert rho and abs(rho[-1] - model.look_ahead) < 0.05, rho[-5:]


def test_noisy_sensor_graph_runs_with_finite_metrics(tmp_path):
    path = CONFIG / 'triangle_noisy.yaml'
    scenario = load_scenario(path)
    out = tmp_path / 'run'
    summary = run_scenario(path, RunOptions(out_dir=out, duration=15.0, quiet=True))
    assert processes_mentioning(str(out)) == []
    # Lock-step: the sensor draws the batch simulator's numbers, so the run equals the batch's.
    batch = simulate(scenario, duration=15.0)
    assert_lockstep_run_equals_batch(scenario, out, 15.0, summary, batch=batch)
    ticks = Ticks(scenario.rates.control_hz)
    known = [msg for _, _, _, msg in read_bag(out / 'bag', topics=[names.FORMATION_STATUS])
             if msg.graph_class != CLASS_UNKNOWN]
    # The batch simulator's noise floor on this file is 3e-3 to 1.1e-2 m^4 (0.5-1.6 % of F(0)).
    assert summary['formation_value_end'] < 0.1 * summary['formation_value_start'], summary
    assert summary['s0_travelled'] > 0.5
    log = (out / 'logs' / 'range_sensor_sim.log').read_text()
    assert 'noise_std=0.02' in log and 'p_far=0.6' in log and 'latency=0.1' in log, log[-2000:]

    # Dropout: the recorded sensing graph misses edges of the (5 m, complete) ideal digraph, and its
    # measured distances are noisy but finite.
    edges, distances = [], []
    for topic, _, _, msg in read_bag(out / 'bag', topics=[names.SENSING_GRAPH] + [
            names.robot_topic(i, names.NEIGHBOURS) for i in scenario.ids]):
        if topic == names.SENSING_GRAPH:
            if len(msg.robot_ids) == scenario.size and np.all(np.isfinite(msg.positions)):
                edges.append(len(msg.edge_from))
        else:
            distances.extend(msg.distances)
    edges = np.array(edges)
    assert edges.size > 100 and edges.max() == 6 and edges.mean() < 5.9, (edges.size, edges.mean())
    assert np.all(np.isfinite(distances)) and len(distances) > 100
    # Every recorded class is the batch run's at its tick.
    assert [msg.graph_class for msg in known] == [batch.graph_class[ticks.index(msg.header.stamp)] for msg in known]
    assert 'global' in {class_label(msg.graph_class) for msg in known}

    # The analysis says how far the outcome moved from the ideal sensor on the same scenario.
    from formation_analysis.pipeline import analyze_run
    result = analyze_run(out, out_dir=tmp_path / 'analysis')
    ideal = result.metrics.scalars['ideal_sensor_comparison']
    assert ideal['ideal_final_graph_class'] == 'global'
    assert ideal['ideal_formation_value_reference_ratio'] < 1e-6          # the ideal sensor converges
    assert math.isfinite(ideal['max_final_pair_distance_difference_m'])
    assert ideal['max_final_pair_distance_difference_m'] < 0.2            # noise moves it, by centimetres


def test_external_holonomic_base_from_mocap_commands_body_frame_and_stops_when_stale(tmp_path, monkeypatch):
    """In process: a holonomic base facing +y, its pose from motion capture in the world frame.

    No partner is sensed and there is no leader term, so the reference moves with the leader
    (+x, 0.2 m/s) while the base stays put: the world command v_ref + k (x_ref - x) points along
    +x, which is the body's -y (REP-103: x forward, y left). Without a fresh pose it stops.
    """
    import time

    import rclpy
    from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
    from geometry_msgs.msg import PoseStamped, Twist
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from formation_ros.qos import COMMAND_QOS, STREAM_QOS
    from robot_agent.node import RobotAgentNode

    # A context of its own, destroyed at the end: a participant left alive in this process would
    # announce its topics to the next test's graph on the same (re-leased) domain.
    lease = lease_domain()
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        stale = 0.5
        agent = RobotAgentNode(namespace='/robot_1', context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {
                'robot_id': 1, 'initial_position_m': [1.0, 2.0], 'partner_ids': [2], 'partner_weights': [1.0],
                'partner_distances_m': [1.0], 'plant_model': 'external', 'external_kinematics': 'holonomic',
                'pose_source': 'pose_stamped', 'odom_frame': 'world', 'odom_origin_m': [0.0, 0.0],
                'tracking_gain_per_s': 2.0, 'max_speed_mps': 1.0, 'stale_timeout_s': stale}.items()])
        nodes.append(agent)
        io = Node('test_io', context=context)
        nodes.append(io)
        leader_pub = io.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
        neigh_pub = io.create_publisher(NeighbourSet, '/robot_1/neighbours', STREAM_QOS)
        mocap_pub = io.create_publisher(PoseStamped, '/robot_1/mocap_pose', STREAM_QOS)
        commands: list[tuple[float, Twist]] = []
        statuses: list[RobotStatus] = []
        io.create_subscription(Twist, '/robot_1/cmd_vel', lambda m: commands.append((time.monotonic(), m)), COMMAND_QOS)
        io.create_subscription(RobotStatus, '/robot_1/status', statuses.append, STREAM_QOS)
        executor.add_node(agent)
        executor.add_node(io)
        t0 = time.monotonic()

        def publish_inputs(pose_frame='world'):
            now = io.get_clock().now()
            leader = LeaderState()
            leader.header.stamp, leader.header.frame_id = now.to_msg(), 'world'
            leader.position.x = 0.2 * (time.monotonic() - t0)
            leader.velocity.x, leader.running = 0.2, True
            leader_pub.publish(leader)
            neigh = NeighbourSet()
            neigh.header.stamp, neigh.header.frame_id, neigh.robot_id = now.to_msg(), 'world', 1
            neigh_pub.publish(neigh)
            pose = pose_stamped([1.0, 2.0], now.to_msg(), frame_id=pose_frame)
            pose.pose.orientation = quaternion_from_yaw(math.pi / 2)
            mocap_pub.publish(pose)

        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and sum(s.state == RobotStatus.STATE_TRACKING for s in statuses) < 40:
            publish_inputs()
            executor.spin_once(timeout_sec=0.02)
        tracking = [s for s in statuses if s.state == RobotStatus.STATE_TRACKING]
        assert len(tracking) >= 40, [s.state for s in statuses[-5:]]
        moving = [m for _, m in commands if abs(m.linear.x) + abs(m.linear.y) > 0]
        assert len(moving) > 20
        for m in moving[-10:]:
            assert abs(m.linear.x) < 1e-9 and m.linear.y < -0.19 and m.angular.z == 0.0, m
        assert tracking[-1].position.y == pytest.approx(2.0) and tracking[-1].tracking_error > 0.1

        # A pose in another frame is dropped and counted; then no pose at all: zero commands, holding.
        for _ in range(5):
            publish_inputs(pose_frame='odom')
            executor.spin_once(timeout_sec=0.02)
        stop = time.monotonic()
        while time.monotonic() < stop + stale + 1.5:
            executor.spin_once(timeout_sec=0.05)
        assert statuses[-1].dropped_messages >= 5
        assert statuses[-1].state == RobotStatus.STATE_HOLDING
        late = [m for t, m in commands if t > stop + stale + 0.3]
        assert late and all(m.linear.x == m.linear.y == m.angular.z == 0.0 for m in late)
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        context.destroy()
        lease.release()
