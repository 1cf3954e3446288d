#!/usr/bin/env python3
"""What one wall-time robot tick costs in its own process, piece by piece, without a graph.

    python bench/tick_costs.py --rounds 5

One process, one DDS participant on a domain of its own, nothing else running (bench/README.md):

* **take**: one sample of ``LeaderState``, ``RobotStatus`` and ``PoseStamped`` published and taken
  from a keep-last-1 reader, as rclpy's generated object (``take_message(..., raw=False)``) and
  serialized then decoded by rosbags (``formation_bag.CdrCodec``, the ``rosbags_decode`` lever
  of formation_ros.polled): the median time of the take (and decode), per type.
* **agent_step**: ``formation_core.agent.agent_step`` for one robot of the benchmark ring
  (N = 25, side 1 m, range 3 m: 2 partners, 6 sensed), as a robot node calls it.
* **robot tick**: a ``RobotAgentNode`` of that ring on wall time, fed a leader state and its
  neighbour set every 50 ms: the thread CPU of the neighbour-set callback (which steps the robot:
  leader poll, checks, plant, step, status), with rclpy's conversion of the set to its generated
  object before it unless the subscription is raw (the ``rosbags_wire`` lever), and of the pose
  timer, per tick. ``FORMATION_WALL_LEVERS`` (formation_ros.levers) sets the levers, as in a run.

Each figure is the median over ``--rounds`` rounds (in each round every piece runs once, so that
a load that comes and goes falls on all of them). Prints a table; ``--output`` writes the JSON.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import statistics
import sys
import time

import numpy as np

from formation_coordinator.runner.processes import lease_domain

RING_N = 25          # the benchmark ring of bench/scale.py (formation_core.ring)
TICK_S = 0.05        # 20 Hz
TAKES = 300          # samples per type and mode, per round
TICKS = 200          # robot ticks per round (after WARM_TICKS)
WARM_TICKS = 20


def _sensed_by_robot_0(start: np.ndarray) -> np.ndarray:
    """Ids of the ring's robots within its 3 m range of robot 0, at their start positions ``(N, 2)``."""
    return np.array([j for j in range(1, RING_N) if np.linalg.norm(start[j] - start[0]) <= 3.0])


def _setup():
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.context import Context
    lease = lease_domain()
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    return lease, context


def take_costs(context) -> dict[str, float]:
    """Median take time [us] per type and mode (``Type typed`` / ``Type rosbags``)."""
    from formation_msgs.msg import LeaderState, RobotStatus
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.serialization import serialize_message

    from formation_ros.qos import LATEST_QOS, STREAM_QOS
    from formation_ros.wire import codec, type_name

    node = Node('tick_costs_take', context=context)
    out = {}
    try:
        for msg_type in (LeaderState, RobotStatus, PoseStamped):
            topic = f'/tick_costs/{msg_type.__name__}'
            pub = node.create_publisher(msg_type, topic, STREAM_QOS)
            sub = node.create_subscription(msg_type, topic, lambda _m: None, LATEST_QOS)
            deadline = time.monotonic() + 10.0
            while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            data = serialize_message(msg_type())
            decode = codec(type_name(msg_type)).decode
            for mode in ('typed', 'rosbags'):
                times = []
                for _ in range(TAKES):
                    pub.publish(data)
                    time.sleep(0.001)                     # delivered on one host
                    t0 = time.perf_counter_ns()
                    with sub.handle:
                        taken = sub.handle.take_message(msg_type, mode == 'rosbags')
                    if taken is not None and mode == 'rosbags':
                        decode(taken[0])
                    times.append(time.perf_counter_ns() - t0)
                    if taken is None:
                        raise RuntimeError(f'{msg_type.__name__}: a sample published 1 ms ago was not there')
                out[f'{msg_type.__name__} {mode}'] = statistics.median(times) / 1e3
            node.destroy_subscription(sub)
            node.destroy_publisher(pub)
    finally:
        node.destroy_node()
    return out


def _ring_robot(context):
    """Robot 0 of the ring as a node, its neighbours' ids and start positions, and a leader publisher."""
    from formation_msgs.msg import LeaderState
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from formation_core.ring import ring_scenario_data
    from formation_core.scenario import scenario_from_dict
    from formation_ros import names
    from formation_ros.qos import STREAM_QOS
    from robot_agent.config import robot_parameters
    from robot_agent.node import RobotAgentNode

    scenario = scenario_from_dict(ring_scenario_data(RING_N, 60.0), 'ring')
    start = np.array([robot.initial_position for robot in scenario.robots], dtype=float)
    ids = _sensed_by_robot_0(start)
    params = [Parameter(k, value=v) for k, v in robot_parameters(scenario, 0, 'wall').items()]
    robot = RobotAgentNode(namespace='/robot_0', context=context, parameter_overrides=params)
    source = Node('tick_costs_leader', context=context)
    leader = source.create_publisher(LeaderState, names.LEADER_STATE, STREAM_QOS)
    return robot, source, leader, ids, start


def agent_step_cost(rounds: int) -> list[float]:
    """Per round, the median of 500 calls of agent_step for robot 0 of the ring [us]."""
    import timeit

    from formation_core.agent import agent_step, make_team
    from formation_core.ring import ring_start

    start = ring_start(RING_N)
    team = make_team([0], 0.1, [1.0], [(np.array([1, RING_N - 1]), np.ones(2), np.ones(2))], [0.0], [0.0],
                     ['gradient'], [None], [3.0], [False])
    ids = _sensed_by_robot_0(start)
    sensed = np.column_stack([start[ids], np.zeros(ids.size)])[None]
    ref = np.array([[start[0][0], start[0][1], 0.0]])
    args = (team, ref, ref + 0.01, ids[None], sensed, np.zeros(3), np.full(3, 0.005), TICK_S)
    return [1e6 * statistics.median(timeit.repeat(lambda: agent_step(*args), number=100, repeat=5)) / 100
            for _ in range(rounds)]


def robot_tick_cost(robot, leader, ids, start) -> tuple[float, float]:
    """(neighbour-set callback, pose timer) thread CPU per tick [us], over TICKS ticks 50 ms apart."""
    import rclpy
    from formation_msgs.msg import LeaderState, NeighbourSet
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_ros import conversions as conv

    # What the executor does when the set arrives: rclpy's conversion of the CDR to its generated
    # object and the callback, or for a raw subscription (the rosbags_wire lever) the callback
    # with the bytes.
    sets_subscription = next(sub for sub in robot.subscriptions if sub.topic_name.endswith('/neighbours'))
    own = np.array([start[0][0], start[0][1], 0.0])
    step_s = pose_s = 0.0
    for k in range(WARM_TICKS + TICKS):
        now_ns = robot.get_clock().now().nanoseconds
        t = now_ns * 1e-9
        stamp = rclpy.time.Time(nanoseconds=now_ns).to_msg()
        state = LeaderState()
        conv.fill_leader_state(state, stamp, 0.1 * t, 0.1, 0.0, True, np.array([0.1 * t, 0.0]), np.array([0.1, 0.0]),
                               RING_N, [])
        leader.publish(state)
        positions = np.column_stack([start[ids], np.zeros(ids.size)])
        sets = NeighbourSet()
        conv.fill_neighbour_set(sets, stamp, 0, 3.0, ids, positions, np.linalg.norm(positions - own, axis=1),
                                np.full(ids.size, t - 0.02))
        serialized = serialize_message(sets)
        time.sleep(TICK_S - 0.005)
        c0 = time.thread_time()
        sets_subscription.callback(serialized if sets_subscription.raw else deserialize_message(serialized, NeighbourSet))
        c1 = time.thread_time()
        robot._on_timer()                          # the pose, half a period later in a run
        c2 = time.thread_time()
        if k >= WARM_TICKS:
            step_s += c1 - c0
            pose_s += c2 - c1
    return 1e6 * step_s / TICKS, 1e6 * pose_s / TICKS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--rounds', type=int, default=5, help='rounds; every figure is the median over them')
    p.add_argument('--output', type=pathlib.Path, default=None, help='write the JSON here')
    args = p.parse_args(argv)
    import rclpy

    lease, context = _setup()
    rounds: list[dict[str, float]] = []
    robot = source = None
    try:
        robot, source, leader, ids, start = _ring_robot(context)
        time.sleep(1.0)                            # the robot's polled leader reader matches
        steps = agent_step_cost(args.rounds)
        for r in range(args.rounds):
            figures = take_costs(context)
            figures['agent_step'] = steps[r]
            figures['robot tick: set callback'], figures['robot tick: pose timer'] = robot_tick_cost(
                robot, leader, ids, start)
            rounds.append(figures)
            print(f'round {r + 1}: ' + ', '.join(f'{k} {v:.1f}' for k, v in figures.items()), flush=True)
    finally:
        for node in (robot, source):
            if node is not None:
                node.destroy_node()
        rclpy.shutdown(context=context)
        lease.release()
    medians = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    print(f'\n{"piece":34s} {"median us":>10s}   (over {args.rounds} rounds)')
    for key, value in medians.items():
        print(f'{key:34s} {value:10.1f}')
    if args.output:
        args.output.write_text(json.dumps({
            'benchmark': 'bench/tick_costs.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
            'machine': {'cpus': os.cpu_count(), 'python': sys.version.split()[0],
                        'load_avg_at_end': list(os.getloadavg())},
            'rounds': rounds, 'median_us': medians}, indent=1))
        print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
