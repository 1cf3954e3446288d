#!/usr/bin/env python3
"""What a wake costs on this machine: the same small piece of work, timed after sleeps of different lengths.

    python bench/wake_cost.py --rounds 3

A robot process sleeps between its two wakes of a tick (its neighbour set, then its pose half a
period later) and a shared node between its ticks. This times, in one process with nothing else of
the graph running, the thread CPU time (``time.thread_time``) of one call of each piece, right
after a ``time.sleep`` of 0 (back to back), 0.5, 2, 20 and 45 ms:

- ``agent_step``: one robot's :func:`formation_core.agent.agent_step` (2 partners among 4 sensed
  robots, 3-D), as a robot process steps;
- ``publish``: an rclpy publish of a ``geometry_msgs/PoseStamped`` on a reliable topic with no
  subscriber (the middleware's write path, without a reader to wake);
- ``serialize``: ``rclpy.serialization.serialize_message`` of a ``formation_msgs/RobotStatus``.

The sleeps are alternated call by call within a round, so that a change of the machine's speed
during the run falls on every length alike; figures are medians over the rounds of each round's
mean. On a machine whose cores stay warm the columns are about equal. Prints a table and writes a
JSON to ``bench/results/``. Asserts nothing about timing.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import statistics
import time

import numpy as np

from formation_coordinator.runner.processes import lease_domain

BENCH_DIR = pathlib.Path(__file__).resolve().parent
SLEEPS_MS = (0.0, 0.5, 2.0, 20.0, 45.0)


def pieces(node) -> dict:
    """name -> a callable doing one piece of work (see the module docstring)."""
    from formation_msgs.msg import RobotStatus
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rclpy.serialization import serialize_message

    from formation_core.agent import agent_step, make_team

    team = make_team([0], 0.5, [1.0], [(np.array([1, 24]), np.array([1.0, 1.0]), np.array([1.0, 1.0]))],
                     [0.0], [0.0], ['gradient'], [None], [3.0], [False])
    step_args = (np.zeros((1, 3)), np.zeros((1, 3)), np.array([[1, 2, 23, 24]]),
                 np.random.default_rng(0).normal(size=(1, 4, 3)), np.zeros(3), np.array([0.025, 0.0, 0.0]), 0.05)
    publisher = node.create_publisher(PoseStamped, 'wake_cost', QoSProfile(depth=10,
                                                                         reliability=ReliabilityPolicy.RELIABLE))
    pose = PoseStamped()
    status = RobotStatus()
    return {'agent_step': lambda: agent_step(team, *step_args), 'publish': lambda: publisher.publish(pose),
            'serialize': lambda: serialize_message(status)}


def one_round(work: dict, calls: int) -> dict[str, dict[float, float]]:
    """Mean CPU [us] per call of each piece after each sleep, the sleeps alternated call by call."""
    total = {name: dict.fromkeys(SLEEPS_MS, 0.0) for name in work}
    for _ in range(calls):
        for name, piece in work.items():
            for sleep_ms in SLEEPS_MS:
                if sleep_ms:
                    time.sleep(sleep_ms * 1e-3)
                else:
                    piece()                              # back to back: the call before warms it
                start = time.thread_time()
                piece()
                total[name][sleep_ms] += time.thread_time() - start
    return {name: {s: 1e6 * v / calls for s, v in by_sleep.items()} for name, by_sleep in total.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rounds', type=int, default=3, help='rounds (figures: medians over them)')
    p.add_argument('--calls', type=int, default=60, help='calls per piece and sleep in a round')
    p.add_argument('--output', type=pathlib.Path, default=None, help='JSON path (default bench/results/)')
    args = p.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    lease = lease_domain()
    context = Context()
    rclpy.init(context=context, domain_id=lease.domain_id, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node('wake_cost', context=context)
    try:
        work = pieces(node)
        one_round(work, 5)                               # imports and first calls out of the way
        rounds = [one_round(work, args.calls) for _ in range(args.rounds)]
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        lease.release()
    medians = {name: {s: statistics.median(r[name][s] for r in rounds) for s in SLEEPS_MS} for name in rounds[0]}
    print(f'{"piece":>12} ' + ' '.join(f'{f"after {s:g} ms":>14}' for s in SLEEPS_MS) + '   (CPU us per call, medians)')
    for name, by_sleep in medians.items():
        print(f'{name:>12} ' + ' '.join(f'{by_sleep[s]:14.1f}' for s in SLEEPS_MS)
              + f'   {by_sleep[SLEEPS_MS[-1]] / by_sleep[0.0]:.1f} x after {SLEEPS_MS[-1]:g} ms')
    out = args.output or BENCH_DIR / 'results' / f'wake-cost-{datetime.date.today()}.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        'benchmark': 'bench/wake_cost.py', 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(), 'load_avg': os.getloadavg()},
        'options': vars(args) | {'output': str(out)}, 'sleeps_ms': list(SLEEPS_MS),
        'us_per_call': {name: {str(s): v for s, v in by.items()} for name, by in medians.items()},
        'rounds': [{name: {str(s): v for s, v in by.items()} for name, by in r.items()} for r in rounds]}, indent=1))
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
