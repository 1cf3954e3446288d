"""The message fuzzer: bad messages on every topic the graph's nodes subscribe to (docs/faults.md).

For ``duration_s`` it publishes, on each topic that a node of the graph subscribes to (found on
the graph; the recorder, the live view and the runner do not count), ``rate_factor`` times that
topic's normal rate of messages that each break one rule a receiver must check:

* ``random_bytes``: random bytes as raw CDR; ``truncated``: a valid message cut short;
  ``huge_length``: a sequence (or string) length field far beyond the payload. rclpy cannot decode
  these and drops them before any callback; the recorder records them as they are.
* ``nan``, ``inf``: a field the receivers use is NaN or infinite.
* ``wrong_frame``: ``header.frame_id`` other than ``world``.
* ``unknown_id``, ``negative_id``: the robot id of a status or neighbour set (the observer), or a
  robot of a sensing graph, that is not the topic's robot or not a robot of the scenario; a
  negative id is -1 written into the uint32 field (4294967295).
* ``self_in_ids``, ``duplicate_ids``: a neighbour set that names its observer, or one robot twice.
* ``mismatched_arrays``: arrays whose lengths disagree (3 numbers per id, one stamp per id, edge
  lists); ``huge_arrays``: ``huge_length`` ids against a few positions.
* ``wrong_stamp``: a header stamp ~10^3-10^6 s from now (future or past), or per-id stamps as far off.

Apart from the broken rule every message is poison: positions tens of metres away, tracking
errors of 100 m, s0 of 1000, so that a receiver that accepted one would visibly go wrong. A
``NeighbourSets`` (the robot host's batched input) carries the neighbour-set kinds for one observer
of the scenario, plus counts that do not add up and an observer named twice; an observer it does
not host is another host's, so it has no unknown-id kinds. Topics of a type without a builder below
(``RobotStates``, a lock-step stream) get the three undecodable kinds only. Each message is
serialized once, up front (a pool per topic), and published as bytes (``Publisher.publish``
takes serialized CDR); header stamps are written into the bytes at publication (the header
stamp is the first field of every message here: bytes 4-11 after the CDR encapsulation).

Parameters: ``scenario_file`` (robots, rates), ``rate_factor`` (default 10), ``duration_s``
(default 10), ``seed``, ``discovery_s`` (how long to look for the topics first), ``huge_length``
(default 20000), ``report_file`` (JSON: messages sent per topic and kind). The node exits (code
0) after the duration with one log line per topic.
"""

from __future__ import annotations

import json
import math
import struct
import sys
import time

import numpy as np
from formation_msgs.msg import LeaderState, NeighbourSet, NeighbourSets, RobotStatus, SensingGraph
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from formation_ros import names
from formation_ros.messages import message_class
from formation_ros.node_main import ParameterReader, spin_nodes
from formation_ros.qos import STREAM_QOS

from .config import FuzzerConfig

#: Nodes whose subscriptions are not inputs of the graph's maths (they take every topic as it is).
OBSERVERS = ('recorder', 'live_view', 'formation_runner', 'fuzzer')
NEGATIVE_ID = 2**32 - 1          # -1 as a uint32
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'   # rmw's name of a reader whose node is not discovered yet
DISCOVERY_PERIOD_S = 0.5         # topics are looked for again this often while fuzzing
BURST_HZ = 50.0                  # the publishing timer's rate; each tick sends a burst per topic


def read_config(p: ParameterReader) -> FuzzerConfig:
    """Declare the fuzzer's parameters and build its config."""
    return FuzzerConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: robot ids and rates'),
        rate_factor=p.get('rate_factor', 10.0, "publish this many times each topic's normal rate [1]", low=0.0),
        duration_s=p.get('duration_s', 10.0, 'fuzz for this long, then exit [s]', low=0.0),
        seed=p.get('seed', 0, 'seed of the random messages', low=0),
        discovery_s=p.get('discovery_s', 2.0, 'look for the subscribed topics this long before fuzzing [s]', low=0.0),
        huge_length=p.get('huge_length', 20000, 'length of the huge arrays and of the huge length fields', low=1),
        report_file=p.get('report_file', '', 'write the counts (JSON) here at the end; empty: log only'),
    )


def stamp_parts(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a builtin_interfaces/Time at ``t`` [s]."""
    sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return int(sec), int(nanosec)


class _Pool:
    """The bad messages of one topic: ``(kind, CDR bytes, patch the header stamp)`` in a shuffled cycle."""

    def __init__(self, entries: list[tuple[str, bytes, bool]], rng: np.random.Generator) -> None:
        self.entries = [entries[i] for i in rng.permutation(len(entries))]
        self._next = 0

    def take(self) -> tuple[str, bytes, bool]:
        entry = self.entries[self._next]
        self._next = (self._next + 1) % len(self.entries)
        return entry


class FuzzerNode(Node):
    """The message fuzzer (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fuzzer', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self.scenario = cfg.scenario
        self._rng = np.random.default_rng(cfg.seed)
        self._wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._topics: dict[str, dict] = {}          # topic -> {pub, pool, rate, due, sent: {kind: n}}
        self._started: float | None = None
        self._last_discovery = -float('inf')
        self._begun = self._now_steady()
        self.done = False
        self.create_timer(1.0 / BURST_HZ, self._tick, clock=self._steady)
        self.get_logger().info(f'fuzzing the inputs of {self.scenario.size} robots at {cfg.rate_factor:g} x their '
                               f'rates for {cfg.duration_s:g} s (after {cfg.discovery_s:g} s of discovery)')

    def _now_steady(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    # -- topics ---------------------------------------------------------------------------------
    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if (topic in self._topics or topic in ('/rosout', '/parameter_events') or not types
                    or types[0] == 'std_msgs/msg/Empty'):
                continue                                 # an Empty (the start command) has nothing to be wrong
            infos = self.get_subscriptions_info_by_topic(topic)
            if any(i.node_name == UNKNOWN_NODE for i in infos):
                continue                                 # a reader's node is not discovered yet: decide later
            readers = [i for i in infos if i.node_name not in OBSERVERS]
            if not readers:
                continue
            try:
                pool = self._pool(topic, types[0])
                msg_class = message_class(types[0])
            except (LookupError, ValueError) as exc:
                self.get_logger().warn(f'not fuzzing {topic} ({types[0]}): {exc}')
                self._topics[topic] = None
                continue
            self._topics[topic] = {
                'pub': self.create_publisher(msg_class, topic, STREAM_QOS), 'pool': pool,
                'rate': self._rate(topic) * self.config.rate_factor, 'due': 0.0, 'sent': {},
                'readers': sorted({i.node_name for i in readers})}

    def _rate(self, topic: str) -> float:
        rates = self.scenario.rates
        if topic == names.LEADER_STATE:
            return rates.leader_hz
        if topic in (names.SENSING_GRAPH, names.NEIGHBOUR_SETS) or topic.endswith('/' + names.NEIGHBOURS):
            return rates.sensor_hz
        return rates.control_hz

    def _robot_of(self, topic: str) -> int | None:
        parts = topic.strip('/').split('/')
        if len(parts) == 2 and parts[0].startswith('robot_') and parts[0][6:].isdigit():
            return int(parts[0][6:])
        return None

    # -- the messages ------------------------------------------------------------------------------
    def _far(self, n: int = 3) -> np.ndarray:
        """Poison positions [m]: 20-60 m from the origin in random directions."""
        v = self._rng.normal(size=n)
        return v / np.linalg.norm(v) * self._rng.uniform(20.0, 60.0)

    def _bad_time(self) -> float:
        sign = self._rng.choice([-1.0, 1.0])
        return time.time() + sign * 10.0 ** self._rng.uniform(3.0, 6.0)

    def _pool(self, topic: str, msgtype: str) -> _Pool:
        builders = {'geometry_msgs/msg/PoseStamped': self._poses, 'formation_msgs/msg/NeighbourSet': self._neighbours,
                    'formation_msgs/msg/NeighbourSets': self._neighbour_sets,
                    'formation_msgs/msg/RobotStatus': self._statuses, 'formation_msgs/msg/LeaderState': self._leaders,
                    'formation_msgs/msg/SensingGraph': self._graphs}
        entries: list[tuple[str, bytes, bool]] = []
        build = builders.get(msgtype)
        semantic = build(self._robot_of(topic)) if build is not None else []
        for kind, msg in semantic:               # every builder set the frame (_header): 'world' or a wrong one
            entries.append((kind, serialize_message(msg), kind != 'wrong_stamp'))
        base = serialize_message(semantic[0][1]) if semantic else serialize_message(message_class(msgtype)())
        for _ in range(8):
            entries.append(('random_bytes', self._rng.bytes(int(self._rng.integers(1, 400))), False))
            entries.append(('truncated', base[:int(self._rng.integers(4, max(5, len(base) - 1)))], False))
        # A length field of huge_length in the first sequence or string of the message: the header's
        # frame_id length sits right after the stamp (bytes 12-15).
        if len(base) >= 16:
            huge = bytearray(base)
            struct.pack_into('<I', huge, 12, self.config.huge_length * 1000)
            entries += [('huge_length', bytes(huge), True)] * 4
        return _Pool(entries, self._rng)

    def _header(self, msg, kind: str):
        if kind == 'wrong_frame':
            msg.header.frame_id = str(self._rng.choice(['map', 'odom', '', 'World', '/world']))
        else:
            msg.header.frame_id = names.WORLD_FRAME
        if kind == 'wrong_stamp':
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_parts(self._bad_time())
        return msg

    def _poses(self, _robot) -> list[tuple[str, PoseStamped]]:
        out = []
        for kind in ('nan', 'inf', 'nan_orientation', 'wrong_frame', 'wrong_stamp') * 4:
            msg = self._header(PoseStamped(), kind)
            p = self._far()
            if kind == 'nan':
                p[self._rng.integers(3)] = math.nan
            if kind == 'inf':
                p[self._rng.integers(3)] = self._rng.choice([math.inf, -math.inf])
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
            msg.pose.orientation.w = math.nan if kind == 'nan_orientation' else 1.0
            out.append(('nan' if kind == 'nan_orientation' else kind, msg))
        return out

    def _neighbours(self, robot) -> list[tuple[str, NeighbourSet]]:
        ids = [int(i) for i in self.scenario.ids if int(i) != robot] or [robot + 1]
        huge = self.config.huge_length
        out = []
        kinds = ('nan', 'inf', 'wrong_frame', 'unknown_id', 'negative_id', 'self_in_ids', 'duplicate_ids',
                 'mismatched_arrays', 'mismatched_stamps', 'wrong_stamp', 'wrong_pose_stamps')
        for kind in kinds * 2 + ('huge_arrays',):
            msg = self._header(NeighbourSet(), kind)
            msg.robot_id = {'unknown_id': robot + 1000, 'negative_id': NEGATIVE_ID}.get(kind, robot)
            msg.sensing_range = 5.0
            k = ids
            if kind == 'self_in_ids':
                k = sorted(ids + [robot])
            elif kind == 'duplicate_ids':
                k = sorted(ids + [ids[0]])
            elif kind == 'huge_arrays':
                k = list(range(huge))
            pos = np.concatenate([self._far() for _ in range(min(len(k), 64))])
            pos = np.resize(pos, 3 * len(k))
            stamps = np.full(len(k), time.time())
            if kind == 'nan':
                pos[self._rng.integers(len(pos))] = math.nan
            if kind == 'inf':
                stamps[self._rng.integers(len(stamps))] = math.inf
            if kind in ('mismatched_arrays', 'huge_arrays'):
                pos = pos[: 3 * min(len(k), 2) - 1]
            if kind == 'mismatched_stamps':
                stamps = stamps[:-1]
            if kind == 'wrong_pose_stamps':
                stamps[:] = self._bad_time()
            msg.ids = [int(i) % 2**32 for i in k]
            msg.positions = pos.tolist()
            msg.distances = [1.0] * len(k) if kind != 'huge_arrays' else [1.0]
            msg.stamps = stamps.tolist()
            out.append(('wrong_stamp' if kind == 'wrong_pose_stamps' else
                        'unknown_id' if kind in ('self_in_ids', 'duplicate_ids') else
                        'mismatched_arrays' if kind == 'mismatched_stamps' else kind, msg))
        return out

    def _neighbour_sets(self, _robot) -> list[tuple[str, NeighbourSets]]:
        """Bad NeighbourSets (every robot's set in one message, robot_host's input): each bad set of
        :meth:`_neighbours` of the scenario's first robot alone in one message, then counts that do
        not add up to the entries and an observer named twice. An observer the host does not host is
        another host's, not a bad message, so the unknown and negative observer ids are left out."""
        robot = int(self.scenario.ids[0])
        out = []
        for kind, one in self._neighbours(robot):
            if one.robot_id == robot:
                out.append((kind, NeighbourSets(
                    header=one.header, observer_ids=[robot], sensing_ranges=[one.sensing_range],
                    counts=[len(one.ids)], ids=one.ids, positions=one.positions, distances=one.distances,
                    stamps=one.stamps)))
        others = [int(i) for i in self.scenario.ids if int(i) != robot] or [robot + 1]
        n = len(others)
        # (kind, how often the observer's set is listed, its counts): one count too many for the
        # entries, or the observer named twice.
        for kind, copies, counts in (('mismatched_arrays', 1, [n + 1]), ('duplicate_ids', 2, [n, n])) * 2:
            out.append((kind, NeighbourSets(
                header=self._header(NeighbourSets(), kind).header, observer_ids=[robot] * copies,
                sensing_ranges=[5.0] * copies, counts=counts, ids=others * copies,
                positions=np.concatenate([self._far() for _ in range(n * copies)]).tolist(),
                distances=[1.0] * (n * copies), stamps=[time.time()] * (n * copies))))
        return out

    def _statuses(self, robot) -> list[tuple[str, RobotStatus]]:
        out = []
        for kind in ('nan', 'inf', 'wrong_frame', 'unknown_id', 'negative_id', 'wrong_stamp') * 4:
            msg = self._header(RobotStatus(), kind)
            msg.robot_id = {'unknown_id': (robot or 0) + 1000, 'negative_id': NEGATIVE_ID}.get(kind, robot or 0)
            msg.state = RobotStatus.STATE_TRACKING
            pos, ref = self._far(), self._far()
            rel = ref.copy()
            rho = 100.0
            if kind == 'nan':
                rel[self._rng.integers(3)] = math.nan
            if kind == 'inf':
                rho = math.inf
            for field, v in (('position', pos), ('reference', ref), ('reference_relative', rel)):
                point = getattr(msg, field)
                point.x, point.y, point.z = (float(x) for x in v)
            msg.tracking_error = rho
            msg.partners_total = 5
            out.append((kind, msg))
        return out

    def _leaders(self, _robot) -> list[tuple[str, LeaderState]]:
        out = []
        for kind in ('nan', 'inf', 'wrong_frame', 'wrong_stamp') * 4:
            msg = self._header(LeaderState(), kind)
            msg.s0, msg.s0_rate, msg.rho_a, msg.running = 1000.0, 5.0, 0.0, True
            p, v = self._far(), self._far() * 0.1
            if kind == 'nan':
                msg.s0 = math.nan
            if kind == 'inf':
                v[self._rng.integers(3)] = math.inf
            msg.position.x, msg.position.y, msg.position.z = (float(x) for x in p)
            msg.velocity.x, msg.velocity.y, msg.velocity.z = (float(x) for x in v)
            msg.robots_reporting = self.scenario.size
            out.append((kind, msg))
        return out

    def _graphs(self, _robot) -> list[tuple[str, SensingGraph]]:
        ids = [int(i) for i in self.scenario.ids]
        huge = self.config.huge_length
        out = []
        for kind in ('nan', 'wrong_frame', 'unknown_id', 'negative_id', 'unknown_edge', 'mismatched_arrays',
                     'mismatched_edges', 'wrong_stamp') * 2 + ('huge_arrays',):
            msg = self._header(SensingGraph(), kind)
            k = list(ids)
            if kind == 'unknown_id':
                k = k + [max(ids) + 1000]
            if kind == 'negative_id':
                k = k + [NEGATIVE_ID]
            if kind == 'huge_arrays':
                k = list(range(max(ids) + 1, max(ids) + 1 + huge))
            msg.robot_ids = k
            ranges = np.full(len(k), 5.0)
            if kind == 'nan':
                ranges[self._rng.integers(len(k))] = self._rng.choice([math.nan, math.inf])
            msg.sensing_ranges = ranges.tolist()
            msg.positions = np.resize(np.concatenate([self._far() for _ in range(min(len(k), 64))]),
                                      3 * len(k) - (1 if kind == 'mismatched_arrays' else 0)).tolist()
            # Poison edges: each robot senses only the first one (disconnected from the rest).
            msg.edge_from = [k[0]] * (len(ids) - 1)
            msg.edge_to = k[1:len(ids)] if kind != 'mismatched_edges' else k[1:len(ids) - 1]
            if kind == 'unknown_edge':
                msg.edge_to = [max(ids) + 2000] * (len(ids) - 1)
            out.append(('mismatched_arrays' if kind == 'mismatched_edges' else
                        'unknown_id' if kind == 'unknown_edge' else kind, msg))
        return out

    # -- publishing ------------------------------------------------------------------------------
    def _tick(self) -> None:
        now = self._now_steady()
        cfg = self.config
        if self._started is None:
            self._discover()
            if now - self._begun < cfg.discovery_s:
                return
            live = {t: e for t, e in self._topics.items() if e is not None}
            if not live:
                return                                   # nothing to fuzz yet: keep looking
            self._started = now
            for topic, entry in sorted(live.items()):
                self.get_logger().info(f'fuzzing {topic} at {entry["rate"]:g} msg/s (read by {entry["readers"]})')
        if now - self._started >= cfg.duration_s:
            self._finish()
            return
        if now - self._last_discovery >= DISCOVERY_PERIOD_S:
            self._last_discovery = now
            self._discover()                             # readers that appear later get fuzzed too
        stamp = bytearray(8)
        struct.pack_into('<iI', stamp, 0, *stamp_parts(self._wall.now().nanoseconds * 1e-9))
        for entry in self._topics.values():
            if entry is None:
                continue
            entry['due'] += entry['rate'] / BURST_HZ
            while entry['due'] >= 1.0:
                entry['due'] -= 1.0
                kind, data, fresh = entry['pool'].take()
                if fresh and len(data) >= 12:
                    data = data[:4] + bytes(stamp) + data[12:]
                try:
                    entry['pub'].publish(data)
                except RuntimeError:                     # the middleware refused the bytes (rclpy's RCLError): not sent
                    kind = 'refused_by_middleware'
                entry['sent'][kind] = entry['sent'].get(kind, 0) + 1

    def report(self) -> dict:
        """Messages sent: ``{topic: {kind: count}}``."""
        return {t: dict(sorted(e['sent'].items())) for t, e in sorted(self._topics.items()) if e is not None}

    def _finish(self) -> None:
        if self.done:
            return
        self.done = True
        report = self.report()
        total = sum(sum(k.values()) for k in report.values())
        for topic, kinds in report.items():
            self.get_logger().info(f'sent {sum(kinds.values())} bad messages on {topic}: {kinds}')
        self.get_logger().info(f'fuzzing done: {total} bad messages on {len(report)} topics in '
                               f'{self._now_steady() - self._started:.1f} s')
        if self.config.report_file:
            with open(self.config.report_file, 'w') as f:
                json.dump({'sent': report, 'total': total}, f, indent=2)
        self.context.try_shutdown()                      # spin ends: exit code 0


def main(args=None) -> None:
    sys.exit(spin_nodes(lambda: [FuzzerNode()], 'fuzzer', args))
