"""The virtual leader: x0 = p0(s0) with s0 driven by eq. (9) from the robots' tracking errors.

Subscribes to every robot's ``status`` (rho_i) and publishes ``/formation/leader`` at the
scenario's ``leader_hz``: s0, ds0/dt = c0 / |p0'(s0)| exp(-alpha0 rho_a), rho_a = sum rho_i
(eq. 8), x0 and its velocity.

Start and stale policy. The leader does not move, and says ``running = false``, until every
robot has reported once and, with ``start_on_command:=true``, until a ``std_msgs/Empty`` arrives
on ``/formation/start`` (the runner sends it once the recorder hears every topic; by hand:
``ros2 topic pub --once /formation/start std_msgs/msg/Empty``). Robots hold until it runs, so a
run starts from the scenario's initial state however long the processes take to come up. A robot whose
status is older than ``stale_timeout`` keeps contributing its last reported rho_i to rho_a, so
the leader neither runs away from a lost robot nor stops dead, and is listed in
``stale_robot_ids`` (and warned about, throttled). Statuses from an unknown robot id, for
another robot's namespace, or with non-finite values are dropped and counted.

Restart (wall time): ``resume_s0`` starts a restarted leader at the s0 it had reached (the runner
passes its last published state's, docs/faults.md); it runs again once every robot has reported
(and the latched start command, which it receives again, has come). Lock-step: ``resume_tick`` j
and ``resume_s0`` = s0(t_j), its last state's: it awaits the statuses of t_j (from the robots'
writers' history) and goes on as if it had not stopped.

Lock-step (``clock_mode:=lockstep``): the leader is the run's clock. Until the start it announces
its state of t_0 (``running = false``) every 0.5 s of wall time. Once started and holding every
robot's status stamped t_k, it publishes ``/clock`` = t_k and then its state of t_(k+1):
s0(t_(k+1)) from rho_a(t_k) (eq. 8 over the statuses of t_k, :func:`formation_core.agent.aggregate_error`),
the batch simulator's arithmetic. With ``real_time_factor`` R > 0 the clock never runs ahead of
R x wall time; 0 runs as fast as the graph allows. A robot whose status of t_k has not come
within ``step_timeout_s`` of wall time is listed in that state's ``stale_robot_ids`` and its last
rho_i is used (the tick is not lock-step, and the log says so). After ``duration_s`` the clock
stops at the last tick.
"""

from __future__ import annotations

import math

import numpy as np
from formation_msgs.msg import LeaderState
from formation_msgs.msg import Outages as OutagesMsg
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Empty
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.agent import aggregate_error
from formation_core.paths import advance_leader, leader_rate, leader_velocity
from formation_ros import conversions as conv
from formation_ros import names
from formation_ros.lockstep import Outages, StallWatch, TickInbox, Ticks
from formation_ros.node_main import DropCounter, LogThrottle, ParameterReader, main_for
from formation_ros.qos import LATCHED_QOS, input_qos, stream_qos
from formation_ros.subscriptions import StatusInputs, renew_if_stalled, robot_states_subscription

from .config import LeaderConfig


def read_config(p: ParameterReader) -> LeaderConfig:
    """Declare the leader's parameters and build its config."""
    return LeaderConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML: path, c0, alpha0, robots'),
        start_on_command=p.get('start_on_command', False, 'wait for std_msgs/Empty on /formation/start before moving'),
        clock_mode=p.get('clock_mode', 'wall', "'wall' (timer at leader_hz) or 'lockstep' (the run's clock)"),
        step_timeout_s=p.get('step_timeout_s', 5.0, "lockstep: wall time to wait for a tick's statuses [s]",
                             low=0.0),
        real_time_factor=p.get('real_time_factor', 0.0,
                               'lockstep: pace the clock to R x wall time; 0: as fast as possible [1]', low=0.0),
        duration_s=p.get('duration_s', 0.0, "lockstep: stop the clock after this run time [s]; 0: the scenario's",
                         low=0.0),
        resume_s0=p.get('resume_s0', math.nan,
                        "a restarted leader starts from this s0 (its last state's; the runner's respawn "
                        "sets it, docs/faults.md); NaN: the scenario's s0_initial"),
        resume_tick=p.get('resume_tick', -1, "lockstep: a restarted leader's tick j (its last state's, whose s0 is "
                          'resume_s0): it awaits the statuses of t_j; -1: not restarted', low=-1),
        hosted_ids=p.optional_array('hosted_robot_ids', Parameter.Type.INTEGER_ARRAY,
                                    "robots a robot_host steps, whose statuses come on "
                                    "/formation/robot_states instead of their own status topics"),
    )


class LeaderNode(Node):
    """The virtual leader (see the module docstring); ``kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('leader', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        self.scenario = sc = cfg.scenario
        self._started = not cfg.start_on_command
        self._clock_mode = cfg.clock_mode
        self._step_timeout = cfg.step_timeout_s
        self._rtf = cfg.real_time_factor
        self._lead = sc.leader
        self._ids = sc.ids
        self._rho = np.full(sc.size, np.nan)          # last rho_i per robot [m]
        self._seen = np.full(sc.size, -np.inf)        # receive time [s]
        self.drops = DropCounter(self)
        self._warn = LogThrottle()                     # the stale-robot warning, every tick it holds
        self._status_stamps = [conv.StampGuard() for _ in range(sc.size)]   # wall time: per robot
        self._s0 = cfg.start_s0                        # s0_initial, or where a restarted leader was
        self._last_ns: int | None = None
        self._period = 1.0 / sc.rates.leader_hz
        qos = stream_qos(self._clock_mode)
        self._pub = self.create_publisher(LeaderState, names.LEADER_STATE, qos)
        # A robot_host's robots report in its batch (robot_agent.host), the others on their own topics.
        hosted = cfg.hosted_ids
        # Every robot's status is cached as it comes (wall time: the newest); the tick uses them.
        StatusInputs(self, self._ids, self._take_status, lambda exc: self.drops('status', exc),
                     input_qos(self._clock_mode), hosted)
        if hosted:
            robot_states_subscription(self, self._ids, self._take_status, lambda exc: self.drops('robot states', exc),
                                      self._clock_mode)
        self.create_subscription(Empty, names.START, self._on_start, LATCHED_QOS)
        if self._clock_mode == 'lockstep':
            self._init_lockstep(cfg.run_duration)
        else:
            self.create_timer(self._period, self._tick)
        self.get_logger().info(
            f'leader on {type(sc.leader.path).__name__} from s0={self._s0}'
            + (' (resumed)' if not math.isnan(cfg.resume_s0) else '') + f', c0={sc.leader.c0} m/s, '
            f'alpha0={sc.leader.alpha0}/m, {sc.size} robots, {sc.rates.leader_hz} Hz, stale after {sc.stale_timeout} s, '
            + (f'lock-step ({cfg.run_duration:g} s)' if self._clock_mode == 'lockstep' else 'wall time'))

    def _on_start(self, _msg: Empty) -> None:
        if not self._started:
            self.get_logger().info('start command received')
        self._started = True
        if self._clock_mode == 'lockstep':
            self._advance_lockstep()

    def _take_status(self, k: int, stamp, status: conv.StatusArrays, _heading: float = 0.0) -> None:
        if self._clock_mode == 'lockstep':
            tick = self._ticks.index(stamp)
            if tick is None:
                self.drops(f'status of robot {status.robot_id}', conv.BadMessage('its stamp is not a tick'))
            elif tick >= self._k:
                self._inbox.put(tick, k, status.tracking_error)
                self._advance_lockstep()
            return
        now_ns = self.get_clock().now().nanoseconds
        try:
            self._status_stamps[k].admit(stamp, now_ns * 1e-9)
        except conv.BadMessage as exc:
            self.drops('status', exc)
            return
        self._rho[k] = status.tracking_error
        self._seen[k] = now_ns * 1e-9

    # -- lock-step: the run's clock -------------------------------------------------------------
    def _init_lockstep(self, duration: float) -> None:
        self._ticks = Ticks(self.scenario.rates.control_hz)
        self._final = int(round(duration * self._ticks.hz))
        resumed = self.config.resume_tick >= 1         # restarted: s0(t_j) is its last state's, published
        self._k = max(self.config.resume_tick, 0)      # the tick whose statuses are awaited
        self._inbox = TickInbox(self.scenario.size)
        self._rho = np.zeros(self.scenario.size)       # last rho_i per robot [m] (rho(t_0) = 0)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since: float | None = None       # wall time [s] the wait for tick k began
        self._wall_start: float | None = None          # wall time [s] of t_0, for the pacing
        self._late_ticks = 0
        self._pace_timer = None
        # Every tick's /clock in the writer's history too, so a restarted recorder records what it missed.
        self._clock_pub = self.create_publisher(ClockMsg, names.CLOCK, stream_qos('lockstep'))
        if resumed:                                    # the statuses of t_j come from their writers' history
            self._waiting_since = self._wall_now()
            self._wall_start = self._wall_now() - (self._ticks.time(self._k) / self._rtf if self._rtf > 0 else 0.0)
        else:
            self._publish_state(0, running=False)
        self._hello = self.create_timer(0.5, self._announce, clock=self._wall)
        self.create_timer(0.25, self._check_timeout, clock=self._wall)
        self._outages = Outages()
        self.create_subscription(OutagesMsg, names.OUTAGES, self._on_outages, LATCHED_QOS)
        self._stall = StallWatch() if resumed else None

    def _on_outages(self, msg: OutagesMsg) -> None:
        """Nodes down (the runner restarts them): wait for them; after a restart the wait counts from now."""
        if self._outages.update(msg.nodes) and self._waiting_since is not None:
            self._waiting_since = self._wall_now()

    def _announce(self) -> None:
        if self._k > 0:
            self._hello.cancel()
        else:
            self._publish_state(0, running=False)

    def _publish_state(self, tick: int, running: bool, stale: list[int] = ()) -> None:
        lead = self._lead
        rate = leader_rate(lead.path, self._s0, float(np.sum(self._rho)), lead.c0, lead.alpha0) if running else 0.0
        msg = LeaderState()
        rho_a = float(np.sum(self._rho))
        conv.fill_leader_state(msg, self._ticks.stamp(tick), self._s0, rate, rho_a, running,
                               lead.path.position(self._s0), leader_velocity(lead.path, self._s0, rate),
                               self.scenario.size - len(stale), stale)
        self._pub.publish(msg)

    def _wall_now(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    def _advance_lockstep(self, late: bool = False) -> None:
        """Close every tick whose statuses are in: /clock = t_k, then the state of t_(k+1)."""
        while self._started and self._k <= self._final and (self._inbox.complete(self._k) or late):
            if self._rtf > 0 and self._k > 0 and self._wall_start is not None:
                early = self._wall_start + self._ticks.time(self._k) / self._rtf - self._wall_now()
                if early > 0:
                    self._pace_later(early)
                    return
            k = self._k
            missing = self._inbox.missing(k)
            for j, rho in self._inbox.get(k).items():
                self._rho[j] = rho
            stale = self._ids[missing].tolist() if missing else []
            if stale:
                self._late_ticks += 1
                self.get_logger().error(f'tick {k} (t = {self._ticks.time(k):.3f} s) not lock-step: no status of robots '
                                        f'{stale} within {self._step_timeout} s; using their last rho_i '
                                        f'({self._late_ticks} such ticks so far)')
            self._clock_pub.publish(ClockMsg(clock=self._ticks.stamp(k)))
            if k == 0:
                self._wall_start = self._wall_now()
            if k == self._final:
                self.get_logger().info(f'lock-step run finished: tick {k}, t = {self._ticks.time(k):.3f} s, '
                                       f'{self._late_ticks} ticks not lock-step')
                self._k = k + 1
                return
            lead = self._lead
            self._s0 = advance_leader(lead.path, self._s0, aggregate_error(self._rho), lead.c0, lead.alpha0,
                                      self._ticks.dt)
            self._publish_state(k + 1, running=True, stale=stale)
            self._inbox.drop_before(k + 1)
            self._k = k + 1
            self._waiting_since = self._wall_now()
            late = False

    def _pace_later(self, delay: float) -> None:
        if self._pace_timer is not None:
            return

        def fire():
            self._pace_timer.cancel()
            self.destroy_timer(self._pace_timer)
            self._pace_timer = None
            self._advance_lockstep()
        self._pace_timer = self.create_timer(delay, fire, clock=self._wall)

    def _check_timeout(self) -> None:
        if self._stall is not None and self._k <= self._final:
            renew_if_stalled(self, self._stall, self._wall_now(), self._k)
        if self._k == 0 or self._k > self._final or self._waiting_since is None or self._pace_timer is not None:
            return
        if self._outages.holds():
            self._waiting_since = self._wall_now()          # a node is down: wait for its restart
            return
        if self._wall_now() - self._waiting_since > self._step_timeout:
            self._advance_lockstep(late=True)

    def _tick(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        dt = 0.0 if self._last_ns is None else (now.nanoseconds - self._last_ns) * 1e-9
        self._last_ns = now.nanoseconds
        all_reported = bool(np.all(np.isfinite(self._rho))) and self._started
        stale = (t - self._seen) > self.scenario.stale_timeout
        rho_a = float(np.nansum(self._rho))
        lead = self._lead
        rate = leader_rate(lead.path, self._s0, rho_a, lead.c0, lead.alpha0) if all_reported else 0.0
        if all_reported and dt > 0.0:
            self._s0 = advance_leader(lead.path, self._s0, rho_a, lead.c0, lead.alpha0, min(dt, 2.0 * self._period))
            rate = leader_rate(lead.path, self._s0, rho_a, lead.c0, lead.alpha0)
        if np.any(stale & np.isfinite(self._rho)) and self._warn.due('stale'):
            self.get_logger().warn(f'stale robots {self._ids[stale].tolist()}: using their last rho_i')
        msg = LeaderState()
        conv.fill_leader_state(msg, now.to_msg(), self._s0, rate, rho_a, all_reported, lead.path.position(self._s0),
                               leader_velocity(lead.path, self._s0, rate), int(np.sum(~stale)), self._ids[stale])
        self._pub.publish(msg)


main = main_for(LeaderNode, 'leader')
