"""``formation replay BAG [--rate R] [--topics T ...] [--clock [HZ]] [--wait-for ...]``: the command line of
:mod:`formation_coordinator.runner.replay`."""

from __future__ import annotations

import argparse
import os
import sys

from formation_bag import BagError

from .. import runner


def add_replay_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``replay BAG [--rate R] [--topics T ...] [--clock [HZ]] [--domain-id N] [--wait-for X ...]``."""
    p = subparsers.add_parser(
        'replay', help='republish a recorded bag byte for byte with its timing and QoS',
        description='Republish the recorded topics of a rosbag2 (MCAP) bag, complete or damaged, with their '
                    'recorded QoS and relative timing, byte for byte, after waiting for subscribers to match.')
    p.add_argument('bag', help='rosbag2 directory or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='time scale factor; 0: as fast as possible (default 1)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC',
                   help='topics to replay: names, shell patterns (/robot_*/pose) or regular expressions')
    p.add_argument('--clock', nargs='?', type=float, const=40.0, default=None, metavar='HZ',
                   help='also publish /clock from the bag time, at HZ (default 40 Hz)')
    p.add_argument('--domain-id', type=int,
                   help='ROS_DOMAIN_ID (default: the environment\'s; ROS_AUTOMATIC_DISCOVERY_RANGE defaults to '
                        'LOCALHOST, as for every process of this project)')
    p.add_argument('--wait-for', nargs='+', metavar='TOPIC_OR_NODE',
                   help='before starting, wait for a subscriber on these topics and for these nodes\' '
                        'subscriptions to match; or a number N: N subscribers on every topic; 0: do not wait '
                        '(default: up to --wait-timeout for a subscriber on every topic, then start anyway)')
    p.add_argument('--wait-timeout', type=float, default=10.0, help='deadline for --wait-for [s] (default 10)')
    p.set_defaults(handler=run_replay)
    return p


def run_replay(args) -> int:
    """``formation replay``: 0 replayed, 1 a deadline or the replay failed, 2 bad arguments or bag."""
    wait_for = args.wait_for
    if wait_for and len(wait_for) == 1 and wait_for[0].isdigit():
        wait_for = int(wait_for[0])
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        result = runner.replay_bag(args.bag, rate=args.rate, topics=args.topics, publish_clock=args.clock is not None,
                            clock_rate_hz=args.clock or 40.0, wait_for=wait_for, wait_timeout_s=args.wait_timeout,
                            domain_id=args.domain_id)
    except (ValueError, BagError) as exc:
        print(f'formation replay: error: {exc}', file=sys.stderr)
        return 2
    except runner.ReplayError as exc:
        print(f'formation replay: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:                    # while waiting for subscribers (play() handles its own)
        print('formation replay: interrupted before the replay started', file=sys.stderr)
        return 130
    print(runner.format_result(result))
    return 130 if result.interrupted else 0
