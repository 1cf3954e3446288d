"""Many robot agents in one process: one :class:`RobotAgentNode` per robot, one executor.

For swarms larger than one process per robot allows on a machine (see bench/). Parameters
(of the host node ``robot_host``): ``scenario_file`` (the scenario YAML), ``robot_ids`` (the
robots to host), ``clock_mode`` and ``step_trigger`` (as a robot's). Each robot node gets the
parameters the runner would pass to its own process (:func:`robot_agent.config.robot_parameters`)
and its namespace ``/robot_<id>``; it holds that robot's publishers, the host its inputs.

The hosted robot nodes have no parameter services, no ``/rosout`` publisher and no type
description service (each would add DDS endpoints per robot: 100 robots, 1,400 of them); their
parameters are the host's ``scenario_file`` and ``robot_ids`` (``ros2 param get /robot_host
robot_ids``), and their log lines go to the host's log.

The host subscribes once to ``/formation/neighbour_sets`` (its robots' sets in one message) and
once to the leader state, hands each robot (:class:`robot_agent.robot.Robot`) its inputs, and
steps every robot that is due in one :func:`formation_core.agent.agent_step` (a batch row computes
what the robot computes alone, to rounding; rows that do not share the tick's dt and leader state
step alone). The host sends its robots' poses in ``/formation/robot_states``
(formation_msgs/RobotStates, with each robot's state, reference and rho_i), which range_sensor_sim,
the leader and the monitor take instead of two topics per robot (their ``hosted_robot_ids``); each
robot publishes its own ``status`` (and ``reference`` with ``publish_reference``), no ``pose``.

Wall time: a set triggers the step (``step_trigger: neighbours``), and one timer sends the robots'
deferred poses at the instant they are due and runs the watchdog; with ``step_trigger: timer`` the
timer steps them all every period. Each ``robot_states`` holds the poses sent at one instant and
each robot's state at that instant. Lock-step: the robots at tick k step together once each holds
its set of t_k and the leader state of t_(k+1), and ``robot_states`` holds their poses and statuses
of t_(k+1).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable

import numpy as np
from formation_msgs.msg import LeaderState, NeighbourSets, RobotStates
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time

from formation_core.agent import AgentStep, agent_step
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.node_main import DropCounter, ParameterReader, spin_nodes
from formation_ros.lockstep import StallWatch, Ticks
from formation_ros.subscriptions import renew_if_stalled
from formation_ros.qos import input_qos, stream_qos

from .config import HostConfig, RobotAgentConfig, robot_parameters
from .node import EXTERNAL_POSE_QOS, RobotAgentNode
from .robot import Report, Robot, WallTick, team_of
from .schedule import STEP

#: Node options of a hosted robot: what a robot in a host does not need.
LEAN_NODE_OPTIONS = {'start_parameter_services': False, 'enable_rosout': False}
LEAN_NODE_PARAMETERS = {'start_type_description_service': False}


def read_config(p: ParameterReader) -> HostConfig:
    """Declare the host's parameters and build its config."""
    return HostConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML the robots come from'),
        robot_ids=p.get('robot_ids', Parameter.Type.INTEGER_ARRAY, 'ids of the robots this process hosts'),
        clock_mode=p.get('clock_mode', 'wall', "'wall' or 'lockstep': the robots' clock mode (README)"),
        step_trigger=p.get('step_trigger', RobotAgentConfig.step_trigger,
                           "wall time: 'neighbours' or 'timer', what steps the robots (robot_agent's step_trigger)"),
    )


class BatchStep:
    """One :func:`formation_core.agent.agent_step` for many hosted robots' ticks.

    Rows are the robots' own (:meth:`Robot.step_rows`), padded to the widest neighbour set with id
    -1 (padding contributes exact zeros). Robots whose tick has another dt or leader state than
    the others' step alone.
    """

    def __init__(self, robots: list[Robot]) -> None:
        self._robots = list(robots)
        self._shared_c = len({r.config.path_rate_c for r in robots}) == 1
        self._teams: dict[tuple[int, ...], object] = {}

    def _team(self, robots: list[Robot]):
        key = tuple(r.config.robot_id for r in robots)
        team = self._teams.get(key)
        if team is None:
            if len(self._teams) >= 16:
                self._teams.clear()
            team = self._teams[key] = team_of([r.config for r in robots], [r.potential for r in robots])
        return team

    def run(self, ticks: list[tuple[Robot, tuple, Callable[[AgentStep], None]]]) -> None:
        """Step every ``(robot, inputs, finish)``: ``inputs`` are the arguments of
        :meth:`Robot.step`, ``finish`` takes the robot's one-row :class:`AgentStep`."""
        groups: dict[tuple, list[tuple[Robot, tuple, Callable]]] = {}
        for item in ticks:
            _, x0, x0_next, _, _, _, dt = item[1]
            groups.setdefault((dt, x0.tobytes(), x0_next.tobytes()), []).append(item)
        for group in groups.values():
            if len(group) == 1 or not self._shared_c:
                for robot, inputs, finish in group:
                    finish(robot.step(*inputs))
                continue
            self._run_group(group)

    def _run_group(self, group: list[tuple[Robot, tuple, Callable]]) -> None:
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
        self._lockstep = cfg.clock_mode == 'lockstep'
        self.robots: list[RobotAgentNode] = []
        for robot_id in cfg.robot_ids:
            values = robot_parameters(cfg.scenario, robot_id, cfg.clock_mode)
            values.update(LEAN_NODE_PARAMETERS, use_sim_time=use_sim_time, step_trigger=cfg.step_trigger)
            self.robots.append(RobotAgentNode(
                namespace=names.robot_namespace(robot_id), context=self.context, hosted=True,
                parameter_overrides=[Parameter(k, value=v) for k, v in values.items()], **LEAN_NODE_OPTIONS))
        self.drops = DropCounter(self)
        self._sets_stamp, self._leader_stamp = conv.StampGuard(), conv.StampGuard()
        self._by_id = {node.config.robot_id: node for node in self.robots}
        self._batch = BatchStep([node.robot for node in self.robots])
        qos = input_qos(cfg.clock_mode)
        self._states_pub = self.create_publisher(RobotStates, names.ROBOT_STATES, stream_qos(cfg.clock_mode))
        if self._lockstep:
            self._ticks = Ticks(self.robots[0].config.control_rate_hz if self.robots else 1.0)
            self.create_subscription(NeighbourSets, names.NEIGHBOUR_SETS, self._on_sets_lockstep, qos)
            self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader_lockstep, qos)
            # Robots with an external base (bodies in a physics world): their odometry of each tick.
            self._external = [node for node in self.robots if node.config.external]
            self._reported: dict[int, list[RobotAgentNode]] = {}     # tick -> external robots reported at it
            for node in self._external:
                self.create_subscription(Odometry, f'{names.robot_namespace(node.config.robot_id)}/'
                                         f'{node.config.pose_topic}', functools.partial(self._on_odometry, node), qos)
            wall = Clock(clock_type=ClockType.STEADY_TIME)
            self._hello = self.create_timer(0.5, self._announce_states, clock=wall)
            if any(node.config.resume_tick >= 0 for node in self.robots):   # restarted: see RobotAgentNode
                stall = StallWatch()
                self.create_timer(0.5, lambda: self._check_stall(stall, wall), clock=wall)
        else:
            period = min(1.0 / node.config.control_rate_hz for node in self.robots) if self.robots else 1.0
            self.create_subscription(NeighbourSets, names.NEIGHBOUR_SETS, self._on_sets, qos)
            self.create_subscription(LeaderState, names.LEADER_STATE, self._on_leader, qos)
            for node in self.robots:
                if node.config.external:                 # a real base's or a body's odometry, newest wins
                    self.create_subscription(
                        Odometry, f'{names.robot_namespace(node.config.robot_id)}/{node.config.pose_topic}',
                        lambda msg, node=node: node.take_external_pose(msg.header, msg.pose.pose, 'odometry'),
                        EXTERNAL_POSE_QOS)
            self._timer = self.create_timer(period / 2 if cfg.step_trigger == 'neighbours' else period, self._on_timer)
            self._timer_period_ns = self._timer.timer_period_ns      # the watchdog's (and the timer trigger's) period
            self._poses_out: list[tuple[int, Report]] = []            # (robot id, report) of the poses sent
        self.get_logger().info(
            f'hosting {len(cfg.robot_ids)} robots {list(cfg.robot_ids)} from {cfg.scenario_file}, inputs from '
            '/formation/neighbour_sets and one leader subscription, stepped in one batch, robot nodes without '
            'parameter services and /rosout')

    # -- lock-step ----------------------------------------------------------------------------
    def _on_sets_lockstep(self, msg: NeighbourSets) -> None:
        try:
            sets = conv.neighbour_sets_arrays(msg)
        except conv.BadMessage as exc:
            self.drops('neighbour sets', exc)
            return
        for robot_id, (ids, positions, stamps) in sets.items():
            node = self._by_id.get(robot_id)
            if node is not None:
                try:
                    node.robot.take_lockstep_neighbours(msg.header.stamp, ids, positions, stamps)
                except conv.BadMessage as exc:
                    node.drops('neighbour set', exc)
        self._step_lockstep()

    def _on_leader_lockstep(self, msg: LeaderState) -> None:
        try:
            _, _, x0, _ = conv.leader_arrays(msg)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        for node in self.robots:
            try:
                node.robot.take_lockstep_leader(msg.header.stamp, x0, msg.running)
            except conv.BadMessage as exc:
                node.drops('leader state', exc)
        self._step_lockstep()

    def _on_odometry(self, node: RobotAgentNode, msg: Odometry) -> None:
        """An external robot's odometry of a tick: its report of that tick goes out (it was waiting
        for its pose), and once every external robot reported the tick, one robot_states of them.
        No robot is due on it: its neighbour set of the tick comes only after its pose of the tick."""
        before = node.robot.reported
        if not node.take_external_pose(msg.header, msg.pose.pose, 'odometry'):
            return
        if node.robot.reported is not before and node.robot.reported is not None:
            k = node.robot.reported[0]
            done = self._reported.setdefault(k, [])
            done.append(node)
            if len(done) == len(self._external):
                self._publish_states(self._reported.pop(k))

    def _step_lockstep(self) -> None:
        """Step every robot whose tick is due, in one batch per round (a robot may be a tick behind),
        and send the round's poses and states in one ``/formation/robot_states``."""
        while due := [node for node in self.robots if node.robot.lockstep_due]:
            items = []
            for node in due:
                inputs, stamps = node.robot.lockstep_begin()
                items.append((node.robot, inputs, functools.partial(self._finish_lockstep, node, inputs, stamps)))
            self._batch.run(items)
            # An external robot's report of the next tick waits for its odometry (_on_odometry).
            self._publish_states([node for node in due if not node.config.external])

    @staticmethod
    def _finish_lockstep(node: RobotAgentNode, inputs: tuple, stamps: np.ndarray, step: AgentStep) -> None:
        node.publish(node.robot.lockstep_end(inputs, stamps, step))

    def _check_stall(self, stall: StallWatch, wall: Clock) -> None:
        tick = min(node.robot.inbox.k for node in self.robots)
        renew_if_stalled(self, stall, wall.now().nanoseconds * 1e-9, tick)

    def _announce_states(self) -> None:
        """Until the run starts: the robots' states of t_0 (each robot node announces its own too)."""
        waiting = [node for node in self.robots if node.robot.reported is not None and node.robot.reported[0] == 0]
        if waiting:
            self._publish_states(waiting)
        elif all(node.robot.reported is not None for node in self.robots):
            self._hello.cancel()

    def _publish_states(self, nodes: list[RobotAgentNode]) -> None:
        if not nodes:
            return
        by_tick: dict[int, list[tuple]] = {}
        for node in nodes:
            reported = node.robot.reported
            by_tick.setdefault(reported[0], []).append((node.config.robot_id, *reported[1:]))
        for k, rows in by_tick.items():
            ids, states, positions, headings, references, relative, errors = zip(*rows)
            msg = RobotStates()
            conv.fill_robot_states(msg, self._ticks.stamp(k), ids, states, np.array(positions), np.array(headings),
                                   np.array(references), np.array(relative), np.array(errors))
            self._states_pub.publish(msg)

    # -- wall time ----------------------------------------------------------------------------
    def _on_sets(self, msg: NeighbourSets) -> None:
        now_ns = self.get_clock().now().nanoseconds
        try:
            sets = conv.neighbour_sets_arrays(msg)
            stamp = self._sets_stamp.admit(msg.header.stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('neighbour sets', exc)
            return
        self._send_due_poses(now_ns)                 # a pose the timer has not sent yet goes before the step
        due = []
        for robot_id, (ids, positions, stamps) in sets.items():
            node = self._by_id.get(robot_id)
            if node is not None and node.robot.take_neighbours(now_ns, stamp, ids, positions, stamps):
                due.append(node)
        if due:
            self._step(due, now_ns)
            self._arm_pose_timer(due)
        self._publish_wall_states()

    def _arm_pose_timer(self, stepped: list[RobotAgentNode]) -> None:
        """After a step on a neighbour set: the deferred poses go out at the instant they are due (half a
        period after the set's stamp, :meth:`WallSchedule.after_tick`), counted from now, not from the
        set's arrival, so that however long the step took the timer fires before the next set comes (a
        timer re-armed for a fixed delay after each set would never fire once a step takes longer than
        that delay). Poses already due go out now."""
        due_ns = [node.robot.schedule.pose_due_ns for node in stepped if node.robot.schedule.pose_due]
        if not due_ns:
            return
        now_ns = self.get_clock().now().nanoseconds
        delay_ns = min(due_ns) - now_ns
        if delay_ns <= 0:
            self._send_due_poses(now_ns)
            delay_ns = self._timer_period_ns
        self._timer.timer_period_ns = delay_ns
        self._timer.reset()

    def _send_due_poses(self, now_ns: int) -> None:
        for node in self.robots:
            report = node.robot.take_due_pose(now_ns)
            if report is not None:
                self._send(node, report)

    def _send(self, node: RobotAgentNode, report: Report) -> None:
        """Publish ``report`` on the robot's topics; its pose goes in the next /formation/robot_states."""
        node.publish(report)
        if report.pose is not None:
            self._poses_out.append((node.config.robot_id, report))

    def _publish_wall_states(self) -> None:
        """The poses of the reports sent since the last call in /formation/robot_states, one message per
        instant: each robot's state at its pose's instant (:meth:`Robot.due_pose`)."""
        by_instant: dict[int, list[tuple[int, Report]]] = {}
        for robot_id, report in self._poses_out:
            stamp = report.pose.stamp                  # an external base's pose has its own
            by_instant.setdefault(report.stamp_ns if stamp is None else conv.stamp_nanoseconds(stamp),
                                  []).append((robot_id, report))
        self._poses_out.clear()
        for stamp_ns, rows in by_instant.items():
            msg = RobotStates()
            conv.fill_robot_states(msg, Time(nanoseconds=stamp_ns).to_msg(), [i for i, _ in rows],
                                   [r.state for _, r in rows], np.array([r.pose.position for _, r in rows]),
                                   np.array([r.pose.heading for _, r in rows]),
                                   np.array([r.reference for _, r in rows]),
                                   np.array([r.reference_relative for _, r in rows]),
                                   np.array([r.tracking_error for _, r in rows]))
            self._states_pub.publish(msg)

    def _on_leader(self, msg: LeaderState) -> None:
        now_ns = self.get_clock().now().nanoseconds
        try:
            _, _, x0, v0 = conv.leader_arrays(msg)
            stamp = self._leader_stamp.admit(msg.header.stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('leader state', exc)
            return
        for node in self.robots:
            node.robot.take_leader(now_ns, stamp, x0, v0, msg.running)

    def _on_timer(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if self._timer.timer_period_ns != self._timer_period_ns:    # it fired for the deferred poses
            self._timer.timer_period_ns = self._timer_period_ns
            self._timer.reset()
        stepping = []
        for node in self.robots:
            action, report = node.robot.on_timer(now_ns)
            if action == STEP:
                stepping.append(node)
            elif report is not None and report.pose is not None:
                self._send(node, report)
        if stepping:
            self._step(stepping, now_ns)
        self._publish_wall_states()

    def _step(self, nodes: list[RobotAgentNode], now_ns: int) -> None:
        ticks = []
        for node in nodes:
            tick = node.robot.wall_begin(now_ns)
            if isinstance(tick, WallTick):
                ticks.append((node.robot, tick.inputs, functools.partial(self._finish_wall, node, tick)))
            else:
                self._send(node, tick)
        if ticks:
            self._batch.run(ticks)

    def _finish_wall(self, node: RobotAgentNode, tick: WallTick, step: AgentStep) -> None:
        self._send(node, node.robot.wall_end(tick, step))


def build_robot_nodes() -> list[Node]:
    host = RobotHostNode()
    return [host, *host.robots]


def main(args=None) -> None:
    sys.exit(spin_nodes(build_robot_nodes, 'robot_host', args))
