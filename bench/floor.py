#!/usr/bin/env python3
"""The floor of a robot process's wall-time data path: stand-in nodes that do what a robot process
and range_sensor_sim do on DDS, and nothing else.

    python bench/floor.py --sizes 10,25 --repeats 3

A stand-in robot (one process each, as ``--hosting process``) is an rclpy node with the robot's
entities and its pattern of events: its neighbour set arrives (best effort, keep last 1, the
EventsExecutor), it takes the newest leader state from a polled subscription and publishes a
``RobotStatus``, and half a period after the set's stamp its timer publishes its ``PoseStamped``
(the ``phased_pose`` lever). It computes nothing: no step, no plant, no checks. A stand-in sensor
takes every pose at its 20 Hz tick (``formation_ros.polled.LatestSamples``) and publishes each
robot's ``NeighbourSet`` with the robots within 3 m on the benchmark ring (formation_core.ring,
side 1 m), as range_sensor_sim does; a stand-in leader publishes a ``LeaderState`` each tick. There is no recorder, leader, monitor or
markers work: what is left is the cost of the messages and wakes themselves.

Per run it prints the robots' CPU per tick (their own ``time.process_time`` over the measured
window, divided by their steps), the achieved step rate, and the set's age at the robot's callback
(the robot's clock at the callback minus the set's stamp: transport plus the wake), p50/p99 over
every robot. Compare the CPU with ``bench/scale.py``'s ``CPU ms/tick`` of the real robots in the
same session: the difference is what the robot's own Python (step, plant, checks, status) costs.
Nothing else may run on the machine meanwhile (bench/README.md).
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import statistics
import sys
import tempfile
import time

import numpy as np

from formation_coordinator.runner.processes import ProcessGroup, dds_environment, lease_domain

ROOT = pathlib.Path(__file__).resolve().parents[1]
RATE_HZ = 20.0
RANGE_M = 3.0                   # the ring's sensing range (formation_core.ring)

# argv: role index n rate open_at window_s (open_at: the window's start, s since the epoch, the
# same for every process). Prints one JSON line when its window is over.
STAND_IN = r'''
import json, sys, time
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from formation_msgs.msg import LeaderState, NeighbourSet, RobotStatus
from geometry_msgs.msg import PoseStamped
from formation_core.ring import ring_start
from formation_ros.polled import LatestSample, LatestSamples
from formation_ros.qos import LATEST_QOS, STREAM_QOS

role, index, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rate, t_open, window = (float(a) for a in sys.argv[4:7])
period_ns = round(1e9 / rate)
rclpy.init()
report = {'role': role, 'index': index}
start = [None]              # (wall, cpu) at the window's start
steps, ages = [0], []

def in_window(now_wall):
    if start[0] is None:
        if now_wall >= t_open:
            start[0] = (now_wall, time.process_time())
        return False
    return now_wall < start[0][0] + window

if role == 'robot':
    node = Node(f'robot_{index}', namespace=f'/robot_{index}')
    pose_pub = node.create_publisher(PoseStamped, 'pose', STREAM_QOS)
    status_pub = node.create_publisher(RobotStatus, 'status', STREAM_QOS)
    leader = LatestSample(node, LeaderState, '/formation/leader', LATEST_QOS)
    position = tuple(float(v) for v in ring_start(n, jitter_m=0.0)[index])
    due = [None]

    def on_set(msg):
        now = node.get_clock().now().nanoseconds
        leader.take()
        status = RobotStatus()
        status.header.stamp = node.get_clock().now().to_msg()
        status.header.frame_id = 'world'
        status.robot_id = index
        status.position.x, status.position.y = position
        status_pub.publish(status)
        stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        timer.timer_period_ns = max(1_000_000, stamp_ns + period_ns // 2 - now)
        timer.reset()
        due[0] = True
        if in_window(time.time()):
            steps[0] += 1
            ages.append((now - stamp_ns) * 1e-9)

    def on_timer():
        if due[0]:
            due[0] = False
            pose = PoseStamped()
            pose.header.stamp = node.get_clock().now().to_msg()
            pose.header.frame_id = 'world'
            pose.pose.position.x, pose.pose.position.y = position
            pose.pose.orientation.w = 1.0
            pose_pub.publish(pose)
            timer.timer_period_ns = 10 * period_ns
            timer.reset()

    node.create_subscription(NeighbourSet, 'neighbours', on_set, LATEST_QOS)
    timer = node.create_timer(10 * period_ns * 1e-9, on_timer)
else:
    node = Node('range_sensor_sim' if role == 'sensor' else 'leader')
    if role == 'sensor':
        poses = LatestSamples(node, PoseStamped, [f'/robot_{i}/pose' for i in range(n)], LATEST_QOS)
        pubs = [node.create_publisher(NeighbourSet, f'/robot_{i}/neighbours', STREAM_QOS) for i in range(n)]
        known = np.full((n, 3), np.nan)
        def store(k, msg, received_ns):
            known[k] = (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z)
        def tick():
            poses.take(store)
            stamp = node.get_clock().now().to_msg()
            for i in range(n):
                d = np.linalg.norm(known - known[i], axis=1)
                seen = np.flatnonzero((d <= %(range)r) & (np.arange(n) != i))
                msg = NeighbourSet()
                msg.header.stamp = stamp
                msg.header.frame_id = 'world'
                msg.robot_id = i
                msg.sensing_range = %(range)r
                msg.ids = seen.astype(np.uint32).tolist()
                msg.positions = known[seen].ravel().tolist()
                msg.distances = d[seen].tolist()
                msg.stamps = [0.0] * len(seen)
                pubs[i].publish(msg)
            if in_window(time.time()):
                steps[0] += 1
    else:
        pub = node.create_publisher(LeaderState, '/formation/leader', STREAM_QOS)
        def tick():
            msg = LeaderState()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = 'world'
            msg.running = True
            pub.publish(msg)
    node.create_timer(1.0 / rate, tick)

executor = EventsExecutor()
executor.add_node(node)
while start[0] is None or time.time() < start[0][0] + window:
    executor.spin_once(timeout_sec=0.05)
    in_window(time.time())
wall, cpu = start[0]
report.update(steps=steps[0], cpu_s=time.process_time() - cpu, wall_s=time.time() - wall, ages_s=ages)
print(json.dumps(report), flush=True)
''' % {'range': RANGE_M}


def run(n: int, warmup: float, window: float, log_dir: pathlib.Path) -> dict:
    """One stand-in graph of ``n`` robots, measured from ``warmup`` after its start for ``window``
    [s]; its robots' CPU per tick, rate and set age."""
    lease = lease_domain()
    group = ProcessGroup(log_dir, dds_environment(lease.domain_id))
    open_at = f'{time.time() + warmup:.3f}'
    try:
        procs = [group.start(f'robot_{i}', [sys.executable, '-c', STAND_IN, 'robot', str(i), str(n),
                                             str(RATE_HZ), open_at, str(window)]) for i in range(n)]
        procs += [group.start(role, [sys.executable, '-c', STAND_IN, role, '0', str(n), str(RATE_HZ),
                                     open_at, str(window)]) for role in ('sensor', 'leader')]
        deadline = time.monotonic() + warmup + window + 60.0
        while any(p.popen.poll() is None for p in procs) and time.monotonic() < deadline:
            time.sleep(0.2)
        reports = []
        for p in procs:
            lines = [ln for ln in p.log_path.read_text().splitlines() if ln.startswith('{')]
            if p.popen.returncode != 0 or not lines:
                raise RuntimeError(f'{p.name} failed (exit {p.popen.returncode}):\n{p.log_tail(20)}')
            reports.append(json.loads(lines[-1]))
    finally:
        group.stop(sigint_grace=5.0)
        group.cleanup_shared_memory()
        lease.release()
    robots = [r for r in reports if r['role'] == 'robot']
    sensor = next(r for r in reports if r['role'] == 'sensor')
    ages = np.array([a for r in robots for a in r['ages_s']]) * 1e3
    return {'n': n, 'cpu_ms_per_tick': statistics.median(1e3 * r['cpu_s'] / max(r['steps'], 1) for r in robots),
            'robot_cpu_percent': statistics.median(100 * r['cpu_s'] / r['wall_s'] for r in robots),
            'rate_median_hz': statistics.median(r['steps'] / r['wall_s'] for r in robots),
            'rate_min_hz': min(r['steps'] / r['wall_s'] for r in robots),
            'sensor_hz': sensor['steps'] / sensor['wall_s'],
            'sensor_cpu_percent': 100 * sensor['cpu_s'] / sensor['wall_s'],
            'set_age_p50_ms': float(np.percentile(ages, 50)), 'set_age_p99_ms': float(np.percentile(ages, 99))}


COLUMNS = (('n', 'N', '{:d}'), ('cpu_ms_per_tick', 'CPU ms/tick', '{:.2f}'),
           ('robot_cpu_percent', 'CPU/robot %', '{:.2f}'), ('rate_median_hz', 'rate med Hz', '{:.2f}'),
           ('rate_min_hz', 'rate min Hz', '{:.2f}'), ('sensor_hz', 'sensor Hz', '{:.2f}'),
           ('sensor_cpu_percent', 'sensor CPU %', '{:.1f}'), ('set_age_p50_ms', 'age p50 ms', '{:.1f}'),
           ('set_age_p99_ms', 'age p99 ms', '{:.1f}'))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--sizes', default='10,25', help='robot counts, e.g. 10,25')
    parser.add_argument('--repeats', type=int, default=3, help='runs per size, alternated; figures are medians')
    parser.add_argument('--warmup', type=float, default=25.0,
                        help='from the start of the processes to the window (start-up and discovery) [s]')
    parser.add_argument('--window', type=float, default=30.0, help='measured window [s]')
    parser.add_argument('--output', type=pathlib.Path,
                        default=ROOT / 'bench' / 'results' / f'floor-{datetime.date.today()}.json')
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(',')]
    runs: dict[int, list[dict]] = {n: [] for n in sizes}
    with tempfile.TemporaryDirectory(prefix='formation-floor-') as tmp:
        for k in range(args.repeats):
            for n in sizes:
                row = run(n, args.warmup, args.window, pathlib.Path(tmp) / f'{n}-{k}')
                runs[n].append(row)
                print(' '.join(f'{label} {fmt.format(row[key])}' for key, label, fmt in COLUMNS), flush=True)
    medians = [{key: (n if key == 'n' else statistics.median(r[key] for r in runs[n])) for key, _, _ in COLUMNS}
               for n in sizes]
    print('\nmedians of', args.repeats, 'runs each')
    print('  '.join(f'{label:>12s}' for _, label, _ in COLUMNS))
    for row in medians:
        print('  '.join(f'{fmt.format(row[key]):>12s}' for key, _, fmt in COLUMNS))
    args.output.write_text(json.dumps({'date': str(datetime.date.today()), 'rate_hz': RATE_HZ,
                                       'warmup_s': args.warmup, 'window_s': args.window,
                                       'median': medians, 'runs': runs}, indent=1))
    print(f'wrote {args.output}')


if __name__ == '__main__':
    main()
