"""One robot without ROS: its base, its schedule and inputs, and its step (eqs. 4-7).

:class:`Robot` is what a robot node (:mod:`robot_agent.node`) and a host of many robots
(:mod:`robot_agent.host`) drive: they hand it validated inputs and the clock, it steps through
:func:`formation_core.agent.agent_step` and says what to publish (:class:`Report`). Wall time:
:meth:`Robot.wall_begin` / :meth:`Robot.wall_end` around the step, :meth:`Robot.on_timer`,
:meth:`Robot.due_pose`. Lock-step: :meth:`Robot.take_lockstep_neighbours`,
:meth:`Robot.take_lockstep_leader`, :attr:`Robot.lockstep_due`, :meth:`Robot.lockstep_begin` /
:meth:`Robot.lockstep_end`, :meth:`Robot.announce`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from formation_core.agent import AgentStep, Team, agent_step, make_team, tracking_error
from formation_core.reference import path_rate
from formation_ros import conversions as conv
from formation_ros.codes import STATE_HOLDING, STATE_READY, STATE_TRACKING, STATE_WAITING

from .base import Pose, make_base
from .config import RobotAgentConfig
from .hold import WallInputs
from .schedule import POSE, REARM, STEP, LockstepInbox, WallSchedule


def team_of(configs: list[RobotAgentConfig], potentials: list) -> Team:
    """The coordination parameters of robots with these configs (and social potentials, None for
    the gradient law), one row each, for :func:`formation_core.agent.agent_step`. The robots share c."""
    return make_team([c.robot_id for c in configs], configs[0].path_rate_c, [c.alpha for c in configs],
                     [(c.partner_ids, c.partner_weights, c.partner_distances) for c in configs],
                     [c.leader_weight for c in configs], [c.leader_distance for c in configs],
                     [c.coordination_law for c in configs], list(potentials),
                     [max(c.sensing_range, 1e-9) for c in configs], [c.plant_model == 'perfect' for c in configs])


@dataclass
class Report:
    """What the robot publishes for one instant (``stamp_ns`` [ns]): its status, its pose (``pose``,
    None: not now), its reference, and for an external base the command (``command``: (linear x,
    y, z, angular z) [m/s, rad/s; body], None: none). ``timer_ns``: the robot's own timer's next
    period [ns] (wall time; None: leave it)."""

    stamp_ns: int
    state: int
    position: np.ndarray                 # (3,) x_i [m; world]
    reference: np.ndarray                # (3,) x_id [m; world]
    reference_relative: np.ndarray       # (3,) x~_id [m; leader frame]
    tracking_error: float = 0.0          # rho_i [m]
    step: AgentStep | None = None        # the step that led here (its status fields)
    s_rate: float | None = None          # ds_i/dt [1/s] when not the step's
    sensed_pose_age: float = 0.0         # [s]
    pose: Pose | None = None
    command: tuple | None = None
    status: bool = True                  # False: only the command goes out
    timer_ns: int | None = None
    safety_active: bool = False          # the collision barrier changed the step's command
    closest_sensed: float = math.inf     # the closest sensed neighbour at the step [m]
    safety_infeasible: int = 0           # steps since start in which the barrier found no safe command
    plant_state: np.ndarray | None = None  # the simulated plant's state at ``stamp_ns`` (None: an external base)


@dataclass
class WallTick:
    """A wall-time tick that steps: what :meth:`Robot.wall_begin` found, for :meth:`Robot.wall_end`."""

    now_ns: int
    position: np.ndarray                 # (3,) x_i(t) [m; world]
    heading: float                       # [rad; world]
    pose_stamp: object                   # the external pose's stamp, or None
    ref_world: np.ndarray                # (3,) x_id(t) [m; world]
    tracking_error: float                # [m]
    deferred: bool                       # the pose goes out later, not with the status
    inputs: tuple                        # the arguments of Robot.step


class Robot:
    """Robot ``config.robot_id``. ``clock()`` is the node's time [ns]; ``warn(key, text)`` a
    throttled warning (the key names its kind)."""

    def __init__(self, config: RobotAgentConfig, clock: Callable[[], int],
                 warn: Callable[[str, str], None] = lambda key, text: None) -> None:
        self.config = cfg = config
        self._clock, self._warn = clock, warn
        self._planar = cfg.initial_position.shape[0] == 2
        self.base = make_base(cfg)
        self.potential = cfg.potential() if cfg.coordination_law == 'social_potential' else None
        self.team = team_of([cfg], [self.potential])
        self.lockstep = cfg.clock_mode == 'lockstep'
        # x~_id (3,) [m; leader frame]: a restarted robot's own (docs/faults.md), else set on the first leader state.
        self.ref_tilde: np.ndarray | None = conv.to3(cfg.resume_reference) if cfg.resuming else None
        if self.lockstep:
            self.inbox = LockstepInbox(cfg.control_rate_hz, max(cfg.resume_tick, 0))
            self._last_step: tuple | None = None      # (the step, its sensed pose age [s], its BarrierStep)
            self.reported: tuple | None = None     # the last tick reported (lockstep_report)
            # An external base: the tick of the pose it holds (its odometry's stamp; None: none yet).
            self._pose_tick: int | None = None
        else:
            self.schedule = WallSchedule(1.0 / cfg.control_rate_hz, cfg.step_trigger)
            self.inputs = WallInputs(cfg.stale_timeout)
            self._set_stamp = math.nan             # the stamp of the last neighbour set [s]
            self._wall_state = STATE_WAITING       # the state of the last tick

    # -- the step both clocks share -----------------------------------------------------------
    def step_rows(self, position: np.ndarray, ids: np.ndarray, sensed: np.ndarray,
                  x0_sensed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This robot's row of :func:`formation_core.agent.agent_step`: ``(x~_id (1, 3), x_i (1, 3),
        ids (1, J), sensed x~_j (1, J, 3))`` [m; leader frame, world for x_i]; a host stacks them."""
        sensed = np.array(sensed, dtype=float).reshape(-1, 3)
        if self._planar:
            sensed[:, 2] = 0.0                            # a planar robot: sensor noise off the plane is dropped
        sensed_tilde = sensed - np.asarray(x0_sensed, dtype=float).reshape(-1, 3)
        return self.ref_tilde[None, :], position[None, :], np.asarray(ids)[None, :], sensed_tilde[None]

    def step(self, position: np.ndarray, x0: np.ndarray, x0_next: np.ndarray, ids: np.ndarray,
             sensed: np.ndarray, x0_sensed: np.ndarray, dt: float) -> AgentStep:
        """One tick of :func:`formation_core.agent.agent_step` for this robot (3-D, z = 0 when planar).

        ``sensed`` ``(J, 3)`` [m; world] are the neighbours' measured positions and ``x0_sensed``
        ``(J, 3)`` the leader's position at the instant each was measured.
        """
        return agent_step(self.team, *self.step_rows(position, ids, sensed, x0_sensed), x0, x0_next, dt)

    # -- wall time ----------------------------------------------------------------------------
    def take_neighbours(self, now_ns: int, stamp_s: float, ids: np.ndarray, positions: np.ndarray,
                        stamps: np.ndarray) -> bool:
        """A validated neighbour set stamped ``stamp_s`` [s], received at ``now_ns``: True if it steps
        the robot now (``step_trigger: neighbours``)."""
        self.inputs.take_neighbours(now_ns, ids, positions, stamps)
        self._set_stamp = stamp_s
        return self.schedule.on_set(now_ns)

    def take_leader(self, now_ns: int, stamp_s: float, x0: np.ndarray, v0: np.ndarray, running: bool) -> None:
        """A validated leader state stamped ``stamp_s`` [s], received at ``now_ns``."""
        self.inputs.take_leader(now_ns, stamp_s, x0, v0, running)

    def on_timer(self, now_ns: int) -> tuple[str | None, Report | None]:
        """The robot's timer at ``now_ns``: ``(action, report)``: :data:`~robot_agent.schedule.STEP`
        (the caller steps the robot), a due pose to send (``report.pose``, ``report.status`` False) or
        the timer's next period (``report.timer_ns``)."""
        action = self.schedule.on_timer(now_ns)
        if action == STEP:
            return STEP, None
        if action not in (POSE, REARM):
            return None, None
        report = self.due_pose(now_ns) if action == POSE else None
        wait = self.schedule.watchdog_wait(now_ns)
        if report is None:
            report = Report(now_ns, STATE_TRACKING, np.zeros(3), np.zeros(3), np.zeros(3), status=False)
        report.timer_ns = wait
        return action, report

    def take_due_pose(self, now_ns: int) -> Report | None:
        """The deferred pose of the last step if it has not gone out yet (:meth:`due_pose`), else None;
        a host sends it when its timer is late, before the robot steps again."""
        return self.due_pose(now_ns) if self.schedule.take_pose_due() else None

    def due_pose(self, now_ns: int) -> Report | None:
        """The deferred pose: a simulated plant at the instant it was due (or ``now_ns`` if that is
        earlier), moved along its input; an external base's latest fresh pose with its own stamp.
        The report (``status`` False) describes the robot at that instant: the state of its last
        tick, and once it has a reference, x_id = x0 + x~_id with x0 of that instant, and rho_i."""
        if self.base.external:
            pose = self.base.pose(now_ns)
            if pose is None:
                return None
            at_ns = now_ns
        else:
            due = self.schedule.pose_due_ns
            at_ns = now_ns if due is None else min(due, now_ns)
            pose = self.base.pose_at(at_ns)
        report = Report(at_ns, self._wall_state, pose.position, pose.position, np.zeros(3), pose=pose, status=False)
        if self.ref_tilde is not None and self.inputs.leader is not None:
            report.reference = self.inputs.leader_at(at_ns * 1e-9) + self.ref_tilde
            report.reference_relative = self.ref_tilde
            report.tracking_error = math.hypot(*(pose.position - report.reference).tolist())
        return report

    def wall_tick(self, now_ns: int) -> Report | list:
        """A whole wall-time tick at ``now_ns`` (:meth:`wall_begin`, the step, :meth:`wall_end`)."""
        tick = self.wall_begin(now_ns)
        return tick if isinstance(tick, Report) else self.wall_end(tick, self.step(*tick.inputs))

    def wall_begin(self, now_ns: int) -> WallTick | Report:
        """The wall-time tick at ``now_ns`` up to the step: the plant moved to ``now_ns``, the state
        decided (:class:`robot_agent.hold.WallInputs`). A robot that does not step (waiting, ready,
        holding, an external base without a fresh pose) gets its :class:`Report`; one that steps a
        :class:`WallTick` for :meth:`wall_end` with the step's inputs."""
        dt, deferred = self.schedule.begin_tick(now_ns)
        self.base.move_to(now_ns)
        pose = self.base.pose(now_ns)
        if pose is None:                                   # an external base without a fresh pose
            return self._no_pose(now_ns)
        inputs = self.inputs
        state = inputs.state(now_ns, dt)
        if state == STATE_WAITING:
            self.base.hold()
            return self._finish(Report(now_ns, state, pose.position, pose.position, np.zeros(3),
                                       pose=None if deferred else pose, command=self._command()), deferred)
        t = now_ns * 1e-9
        x0 = inputs.leader_at(t)
        if self.ref_tilde is None:
            self.ref_tilde = pose.position - x0               # the reference starts on the robot
        ref_world = x0 + self.ref_tilde
        rho = math.hypot(*(pose.position - ref_world).tolist())
        if state != STATE_TRACKING:                        # ready (the leader waits for every robot) or holding
            if state == STATE_HOLDING:
                leader_age, neighbour_age = inputs.ages(now_ns)
                self._warn('stale inputs', f'holding still: leader data {leader_age:.2f} s old, neighbour data '
                           f'{neighbour_age:.2f} s old (stale after {self.config.stale_timeout} s)')
            self.base.hold()
            return self._finish(Report(now_ns, state, pose.position, ref_world, self.ref_tilde, rho,
                                       pose=None if deferred else pose, command=self._command()), deferred)
        # Neighbours in the leader frame, each with x0 at the time its pose was taken.
        neighbours = inputs.neighbours
        return WallTick(now_ns, pose.position, pose.heading, pose.stamp, ref_world, rho, deferred,
                        (pose.position, x0, inputs.leader_at(t + dt), neighbours.ids, neighbours.positions,
                         inputs.leader_at(neighbours.stamps), dt))

    def wall_end(self, tick: WallTick, step: AgentStep) -> Report:
        """Finish the tick with its ``step``: the report (everything describes the tick's instant),
        then the base tracks the new reference (an external base's command goes with the report)."""
        used = step.neighbours_used[0]
        stamps = self.inputs.neighbours.stamps
        report = Report(tick.now_ns, STATE_TRACKING, tick.position, tick.ref_world, self.ref_tilde, tick.tracking_error,
                        step, sensed_pose_age=float(tick.now_ns * 1e-9 - stamps[used].min()) if used.any() else 0.0,
                        pose=None if tick.deferred else Pose(tick.position, tick.heading, tick.pose_stamp))
        self.base.track(tick.position, tick.heading, step.reference_world[0], step.reference_velocity[0],
                        tick.inputs[-1], tick.inputs[4])
        _barrier_fields(report, self.base)
        report.command = self._command()
        self.ref_tilde = step.references[0]
        return self._finish(report, tick.deferred)

    def _finish(self, report: Report, deferred: bool) -> Report:
        self._wall_state = report.state
        report.timer_ns = self.schedule.after_tick(deferred, self._clock(), self._set_stamp)
        return report

    def _command(self) -> tuple | None:
        return self.base.command if self.base.external else None

    def _no_pose(self, now_ns: int) -> Report:
        """An external base without a fresh pose: a zero command, and (once it had a pose, a reference
        and a leader) a holding status at its last pose, without a pose message."""
        base = self.base
        if base.latest is None:
            self._warn('first pose', f'waiting for the first pose on {self.config.pose_topic}')
        else:
            self._warn('stale pose', f'holding still: the pose on {self.config.pose_topic} is '
                       f'{base.age(now_ns):.2f} s old (stale after {self.config.stale_timeout} s)')
        base.hold()
        if base.latest is None or self.ref_tilde is None or self.inputs.leader is None:
            return Report(now_ns, STATE_HOLDING, np.zeros(3), np.zeros(3), np.zeros(3), command=base.command,
                          status=False)
        position = base.latest.position
        ref_world = self.inputs.leader_at(now_ns * 1e-9) + self.ref_tilde
        return Report(now_ns, STATE_HOLDING, position, ref_world, self.ref_tilde,
                      float(np.linalg.norm(position - ref_world)), command=base.command)

    # -- lock-step ----------------------------------------------------------------------------
    def take_lockstep_neighbours(self, stamp, ids: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> None:
        """A validated neighbour set stamped ``stamp`` (a tick's); BadMessage if it is no tick >= k."""
        self.inbox.put_neighbours(stamp, ids, positions, stamps)

    def take_lockstep_leader(self, stamp, x0: np.ndarray, running: bool) -> None:
        """A validated leader state stamped ``stamp``; the reference starts on the robot at t_0."""
        self.inbox.put_leader(stamp, x0, running)
        self._start_reference()

    def _start_reference(self) -> None:
        """x~_id(t_0) = x_i(t_0) - x0(t_0), once both are known."""
        if self.ref_tilde is None and 0 in self.inbox.x0 and self._has_pose(0):
            self.ref_tilde = self.base.position() - self.inbox.x0[0]

    def _has_pose(self, k: int) -> bool:
        """The base's position of tick k is known (a simulated plant's always is)."""
        return not self.base.external or self._pose_tick == k

    def take_lockstep_pose(self, stamp) -> Report | None:
        """An external base took its odometry stamped ``stamp`` (:meth:`ExternalBase.take_pose`): the
        pose of a tick. The robot's report of that tick, if it was waiting for it (after its step to
        it, or at t_0); BadMessage if the stamp is no tick."""
        k = self._pose_tick = self.inbox.tick(stamp)
        self._start_reference()
        if k == self.inbox.k and k > 0 and (self.reported is None or self.reported[0] < k):
            return self.lockstep_report(STATE_TRACKING)
        return None

    @property
    def lockstep_due(self) -> bool:
        """The inputs of tick k are in (the neighbour set of t_k, the running leader of t_(k+1); an
        external base's pose of t_k)."""
        return self.inbox.due and self._has_pose(self.inbox.k)

    def lockstep_begin(self) -> tuple[tuple, np.ndarray]:
        """Tick k (:attr:`lockstep_due`): ``(the arguments of step, the sensed poses' stamps [s])``."""
        x0, x0_next, ids, sensed, x0_sensed, stamps = self.inbox.begin()
        return (self.base.position(), x0, x0_next, ids, sensed, x0_sensed, self.inbox.ticks.dt), stamps

    def lockstep_end(self, inputs: tuple, stamps: np.ndarray, step: AgentStep) -> Report:
        """Finish tick k with its ``step``: the plant moves; the report of t_(k+1). An external
        base gets its command instead, and the report of t_(k+1) waits for its pose of t_(k+1)
        (:meth:`take_lockstep_pose`)."""
        position, dt = inputs[0], inputs[-1]
        t_k = self.inbox.ticks.time(self.inbox.k)
        if self.base.external:
            self.base.track(position, self.base.heading, step.reference_world[0], step.reference_velocity[0], dt,
                            inputs[4])
        else:
            self.base.advance(position, step.reference_world[0], step.reference_velocity[0], dt, inputs[4])
        self.ref_tilde = step.references[0]
        self._last_step = (step, float(t_k - stamps[step.neighbours_used[0]].min())
                           if step.neighbours_used.any() else 0.0, self.base.barrier_step)
        self.inbox.end()
        if self.base.external:
            return Report(self.inbox.ticks.nanoseconds(self.inbox.k), STATE_TRACKING, position, position,
                          np.zeros(3), command=self.base.command, status=False)
        return self.lockstep_report(STATE_TRACKING)

    def announce(self) -> Report | None:
        """Before the first step: the state of t_0 (READY once its inputs are in, else WAITING); None
        after it, and for a robot restarted at tick k > 0 (its report of t_k went out before)."""
        if self.inbox.k > 0:
            return None
        if not self._has_pose(0):                    # an external base before its odometry of t_0: nothing yet
            return Report(0, STATE_WAITING, np.zeros(3), np.zeros(3), np.zeros(3), status=False)
        return self.lockstep_report(STATE_READY if self.inbox.ready else STATE_WAITING)

    def lockstep_report(self, state: int) -> Report:
        """The report of tick k; the step fields describe the step that led here. :attr:`reported`
        then holds ``(tick, state, position (3,), heading, x_id (3,), x~_id (3,), rho_i)`` for a host."""
        cfg, k = self.config, self.inbox.k
        step, age, barrier = self._last_step if self._last_step is not None else (None, 0.0, None)
        position = self.base.position()
        x0 = self.inbox.x0.get(k)
        report = Report(self.inbox.ticks.nanoseconds(k), state, position, position, np.zeros(3), step=step,
                        sensed_pose_age=age, pose=Pose(position, self.base.heading), plant_state=self.base.state)
        _barrier_fields(report, self.base, barrier)
        if x0 is not None and self.ref_tilde is not None:
            report.reference, report.reference_relative = x0 + self.ref_tilde, self.ref_tilde
            rho = tracking_error(position[None], x0, self.ref_tilde[None])
            report.tracking_error = float(rho[0])
            report.s_rate = float(path_rate(cfg.path_rate_c, cfg.alpha, rho)[0])
        self.reported = (k, state, position, self.base.heading, report.reference, report.reference_relative,
                         report.tracking_error)
        return report


def _barrier_fields(report: Report, base, barrier=None) -> None:
    """The status fields of the collision barrier: of ``barrier`` (a one-robot BarrierStep; None:
    the base's last), and the base's count of infeasible steps."""
    barrier = base.barrier_step if barrier is None else barrier
    if barrier is not None:
        report.safety_active, report.closest_sensed = bool(barrier.changed[0]), float(barrier.closest[0])
    report.safety_infeasible = base.infeasible_steps
