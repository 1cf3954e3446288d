"""Many robot agents in one process: one :class:`RobotAgentNode` per robot, one executor.

For swarms larger than one process per robot allows on a machine (see bench/). Parameters
(of the host node ``robot_host``): ``scenario_file`` (the scenario YAML), ``robot_ids`` (the
robots to host) and ``clock_mode``. Each robot node gets the parameters the runner would pass to
its own process (:func:`robot_agent.config.robot_parameters`) and its namespace ``/robot_<id>``.

The hosted robot nodes have no parameter services, no ``/rosout`` publisher and no type
description service (each would add DDS endpoints per robot: 100 robots, 1,400 of them); their
parameters are the host's ``scenario_file`` and ``robot_ids`` (``ros2 param get /robot_host
robot_ids``), and their log lines go to the host's log. The ``lean_nodes`` lever
(formation_ros.levers) turns this off for a benchmark.

With the ``batched_host`` lever (on by default) the host subscribes once to
``/formation/neighbour_sets`` (every robot's set in one message) and once to the leader state,
hands each robot its inputs, and steps every robot that is due in one
:func:`formation_core.agent.agent_step` (a batch row computes what the robot computes alone, to
rounding; rows that do not share the tick's dt and leader state step alone). Wall time: a set
triggers the step, and one timer does the robots' deferred poses and the watchdog (robot_agent.node,
"wall time"). Lock-step: the robots at tick k step together once each holds its set of t_k and
the leader state of t_(k+1), and the host publishes their poses and statuses of t_(k+1) once more
in one ``/formation/robot_states`` (formation_msgs/RobotStates), which range_sensor_sim, the
leader and the monitor take instead of two topics per robot (their ``hosted_robot_ids``). The
robots still publish their own ``pose``, ``reference`` (on demand) and ``status``. Without the
lever every robot node subscribes to its own topics, as a robot process does.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable

import numpy as np
from formation_msgs.msg import LeaderState, NeighbourSets, RobotStates
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.agent import AgentStep, agent_step
from formation_ros import conversions as conv
from formation_ros import levers, names
from formation_ros.node_main import DropCounter, ParameterReader, spin_nodes
from formation_ros.lockstep import Ticks
from formation_ros.qos import input_qos, stream_qos

from .config import HostConfig, robot_parameters
from .node import RobotAgentNode, team_of

#: Node options of a hosted robot with the ``lean_nodes`` lever: what a robot in a host does not need.
LEAN_NODE_OPTIONS = {'start_parameter_services': False, 'enable_rosout': False}
LEAN_NODE_PARAMETERS = {'start_type_description_service': False}


def read_config(p: ParameterReader) -> HostConfig:
    """Declare the host's parameters and build its config."""
    return HostConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML the robots come from'),
        robot_ids=p.get('robot_ids', Parameter.Type.INTEGER_ARRAY, 'ids of the robots this process hosts'),
        clock_mode=p.get('clock_mode', 'wall', "'wall' or 'lockstep': the robots' clock mode (README)"),
    )


class BatchStep:
    """One :func:`formation_core.agent.agent_step` for many hosted robots' ticks.

    Rows are the robots' own (:meth:`RobotAgentNode.step_rows`), padded to the widest neighbour
    set with id -1 (padding contributes exact zeros). Robots whose tick has another dt or leader
    state than the others' step alone.
    """

    def __init__(self, robots: list[RobotAgentNode]) -> None:
        self._robots = list(robots)
        self._shared_c = len({r.config.path_rate_c for r in robots}) == 1
        self._teams: dict[tuple[int, ...], object] = {}

    def _team(self, robots: list[RobotAgentNode]):
        key = tuple(r.config.robot_id for r in robots)
        team = self._teams.get(key)
        if team is None:
            if len(self._teams) >= 16:
                self._teams.clear()
            team = self._teams[key] = team_of([r.config for r in robots], [r.potential for r in robots])
        return team

    def run(self, ticks: list[tuple[RobotAgentNode, tuple, Callable[[AgentStep], None]]]) -> None:
        """Step every ``(robot, inputs, finish)``: ``inputs`` are the arguments of the robot's
        ``_step``, ``finish`` takes the robot's one-row :class:`AgentStep`."""
        groups: dict[tuple, list[tuple[RobotAgentNode, tuple, Callable]]] = {}
        for item in ticks:
            _, x0, x0_next, _, _, _, dt = item[1]
            groups.setdefault((dt, x0.tobytes(), x0_next.tobytes()), []).append(item)
        for group in groups.values():
            if len(group) == 1 or not self._shared_c:
                for robot, inputs, finish in group:
                    finish(robot._step(*inputs))
                continue
            self._run_group(group)

    def _run_group(self, group: list[tuple[RobotAgentNode, tuple, Callable]]) -> None:
        rows = []
        for robot, inputs, _ in group:
            position, _, _, ids, sensed, x0_sensed, _ = inputs
            rows.append(robot.step_rows(position, ids, sensed, x0_sensed))
        r = len(rows)
        width = max(row[2].shape[1] for row in rows)
        refs = np.concatenate([row[0] for row in rows])
        positions = np.concatenate([row[1] for row in rows])
        ids = np.full((r, width), -1, dtype=np.int64)
        tilde = np.zeros((r, width, 3))
        for k, row in enumerate(rows):
            j = row[2].shape[1]
            ids[k, :j] = row[2][0]
            tilde[k, :j] = row[3][0]
        _, x0, x0_next, _, _, _, dt = group[0][1]
        step = agent_step(self._team([robot for robot, _, _ in group]), refs, positions, ids, tilde, x0, x0_next, dt)
        for k, (_, _, finish) in enumerate(group):
            finish(step_row(step, k, rows[k][2].shape[1]))


def step_row(step: AgentStep, k: int, width: int) -> AgentStep:
    """Row ``k`` of a batch's :class:`AgentStep` as a one-robot step (``neighbours_used`` cut to its ``width``)."""
    fields = {}
    for f in dataclasses.fields(step):
        value = getattr(step, f.name)
        if f.name == 'neighbours_used':
            value = None if value is None else value[k:k + 1, :width]
        else:
            value = value[k:k + 1]
        fields[f.name] = value
    return AgentStep(**fields)


class RobotHostNode(Node):
    """The host of several robots; ``kwargs`` go to :class:`rclpy.node.Node`, and its context to the robots."""

    def __init__(self, **kwargs) -> None:
        super().__init__('robot_host', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        lean = levers.enabled('lean_nodes')
        self._batched = levers.enabled('batched_host')
        self._lockstep = cfg.clock_mode == 'lockstep'
        self.robots: list[RobotAgentNode] = []
        for robot_id in cfg.robot_ids:
            values = robot_parameters(cfg.scenario, robot_id, cfg.clock_mode)
            values['use_sim_time'] = use_sim_time
            if lean:
                values.update(LEAN_NODE_PARAMETERS)
            self.robots.append(RobotAgentNode(
                namespace=names.robot_namespace(robot_id), context=self.context, shared_inputs=self._batched,
                parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
                **(LEAN_NODE_OPTIONS if lean else {})))
        self.drops = DropCounter(self)
        self._sets_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()
        if self._batched:
            self._by_id = {robot.config.robot_id: robot for robot in self.robots}
            self._batch = BatchStep(self.robots)
            qos = input_qos(cfg.clock_mode)
            if self._lockstep:
                self._ticks = Ticks(self.robots[0].config.control_rate_hz if self.robots else 1.0)
                self._states_pub = self.create_publisher(RobotStates, names.ROBOT_STATES, stream_qos(cfg.clock_mode))
                self.create_subscription(NeighbourSets, names.NEIGHBOUR_SETS, self._on_sets_lockstep, qos)
                self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader_lockstep, qos)
                self._hello = self.create_timer(0.5, self._announce_states,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
            else:
                self._event_triggered = levers.enabled('event_triggered')
                period = min(1.0 / robot.config.control_rate_hz for robot in self.robots) if self.robots else 1.0
                self.create_subscription(NeighbourSets, names.NEIGHBOUR_SETS, self._on_sets, qos)
                self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, qos)
                self._timer = self.create_timer(period / 2 if self._event_triggered else period, self._on_timer)
        self.get_logger().info(
            f'hosting {len(cfg.robot_ids)} robots {list(cfg.robot_ids)} from {cfg.scenario_file}'
            + (', inputs from /formation/neighbour_sets and one leader subscription, stepped in one batch'
               if self._batched else '') + (', robot nodes without parameter services and /rosout' if lean else ''))

    # -- lock-step ----------------------------------------------------------------------------
    def _on_sets_lockstep(self, msg: NeighbourSets) -> None:
        try:
            sets = conv.neighbour_sets_arrays(msg)
        except conv.BadMessage as exc:
            self.drops('neighbour sets', exc)
            return
        for robot_id, (ids, positions, stamps) in sets.items():
            robot = self._by_id.get(robot_id)
            if robot is not None:
                robot.take_lockstep_neighbours(msg.header.stamp, ids, positions, stamps)
        self._step_lockstep()

    def _on_leader_lockstep(self, msg: LeaderState) -> None:
        try:
            _, _, x0, _ = conv.leader_arrays(msg)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        for robot in self.robots:
            robot.take_lockstep_leader(msg.header.stamp, x0, msg.running)
        self._step_lockstep()

    def _step_lockstep(self) -> None:
        """Step every robot whose tick is due, in one batch per round (a robot may be a tick behind),
        and publish the round's poses and statuses once more in one ``/formation/robot_states``."""
        while due := [robot for robot in self.robots if robot.lockstep_due]:
            items = []
            for robot in due:
                inputs, stamps = robot.lockstep_begin()
                items.append((robot, inputs, functools.partial(robot.lockstep_end, inputs, stamps)))
            self._batch.run(items)
            self._publish_states(due)

    def _announce_states(self) -> None:
        """Until the run starts: the robots' states of t_0 (each robot re-announces its own too)."""
        waiting = [robot for robot in self.robots if robot.reported is not None and robot.reported[0] == 0]
        if waiting:
            self._publish_states(waiting)
        elif all(robot.reported is not None for robot in self.robots):
            self._hello.cancel()

    def _publish_states(self, robots: list[RobotAgentNode]) -> None:
        by_tick: dict[int, list[tuple]] = {}
        for robot in robots:
            by_tick.setdefault(robot.reported[0], []).append((robot.config.robot_id, *robot.reported[1:]))
        for k, rows in by_tick.items():
            ids, states, positions, headings, references, relative, errors = zip(*rows)
            msg = RobotStates()
            conv.fill_robot_states(msg, self._ticks.stamp(k), ids, states, np.array(positions), np.array(headings),
                                   np.array(references), np.array(relative), np.array(errors))
            self._states_pub.publish(msg)

    # -- wall time ----------------------------------------------------------------------------
    def _on_sets(self, msg: NeighbourSets) -> None:
        now = self.get_clock().now()
        try:
            sets = conv.neighbour_sets_arrays(msg)
            self._sets_stamp.admit(msg.header.stamp, now.nanoseconds * 1e-9)
        except conv.BadMessage as exc:
            self.drops('neighbour sets', exc)
            return
        due = []
        for robot_id, (ids, positions, stamps) in sets.items():
            robot = self._by_id.get(robot_id)
            if robot is not None and robot.take_neighbours(now.nanoseconds, ids, positions, stamps):
                due.append(robot)
        if due:
            self._step(due, now)
            self._timer.reset()                    # the deferred poses half a period from now

    def _on_leader(self, msg: LeaderState) -> None:
        now_ns = self.get_clock().now().nanoseconds
        try:
            _, _, x0, v0 = conv.leader_arrays(msg)
            stamp = self._leader_stamp.admit(msg.header.stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        for robot in self.robots:
            robot.take_leader(now_ns, stamp, x0, v0, msg.running)

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        if not self._event_triggered:
            self._step(self.robots, now)
            return
        watchdog = []
        for robot in self.robots:
            if robot.pose_due:
                robot.publish_due_pose(now)
            elif robot.watchdog_due(now.nanoseconds):
                watchdog.append(robot)
        if watchdog:
            self._step(watchdog, now)

    def _step(self, robots: list[RobotAgentNode], now) -> None:
        ticks = [(robot, tick.step_inputs, functools.partial(robot.wall_end, tick))
                 for robot in robots if (tick := robot.wall_begin(now)) is not None]
        if ticks:
            self._batch.run(ticks)


def build_robot_nodes() -> list[Node]:
    host = RobotHostNode()
    return [host, *host.robots]


def main(args=None) -> None:
    sys.exit(spin_nodes(build_robot_nodes, 'robot_host', args))
