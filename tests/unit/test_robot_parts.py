"""The robot node's pieces without DDS: the base (simulated plant, external base), the wall-time
schedule for each step trigger, the lock-step inbox, the stale/hold rule, the robot that joins them,
a host's batch step, and the node's parameter defaults against the scenario loader's."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter

from formation_core.agent import agent_step
from formation_core.scenario import scenario_from_dict
from formation_ros import conversions as conv
from formation_ros.codes import STATE_HOLDING, STATE_READY, STATE_TRACKING, STATE_WAITING
from formation_ros.config import ConfigError
from formation_ros.lockstep import Ticks
from robot_agent.base import ExternalBase, SimulatedBase
from robot_agent.config import RobotAgentConfig, robot_parameters
from robot_agent.hold import WallInputs
from robot_agent.host import BatchStep, step_row
from robot_agent.parameters import read_config
from robot_agent.robot import Report, Robot, WallTick, team_of
from robot_agent.schedule import MIN_STEP_PERIODS, POSE, REARM, STEP, WATCHDOG_INTERVALS, LockstepInbox, WallSchedule

HZ = 20.0
PERIOD_NS = round(1e9 / HZ)


def _config(robot_id: int = 1, partners=(2,), law: str = 'gradient', **kw) -> RobotAgentConfig:
    k = len(partners)
    values = dict(robot_id=robot_id, initial_position=np.zeros(2), control_rate_hz=HZ, path_rate_c=0.5, alpha=1.0,
                  partner_ids=np.array(partners, dtype=np.int64), partner_weights=np.ones(k),
                  partner_distances=np.full(k, 1.0), leader_weight=0.0, leader_distance=0.0,
                  plant_model='single_integrator', tracking_gain=2.0, max_speed=1.0, stale_timeout=1.0,
                  coordination_law=law, sensing_range=3.0)
    values.update(kw)
    return RobotAgentConfig(**values)


# --- the base ------------------------------------------------------------------------------------

def test_a_simulated_base_steps_its_plant_and_moves_along_its_input_between_ticks():
    cfg = _config(plant_model='single_integrator', tracking_gain=2.0)
    base = SimulatedBase(cfg)
    plant = cfg.plant()
    ref, vel = np.array([1.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])
    base.advance(base.position(), ref, vel, 0.05)                          # lock-step
    np.testing.assert_array_equal(base.state, plant.step(plant.initial_state(np.zeros(3)), ref, vel, 0.05))
    assert base.heading == 0.0                                             # moved along +x
    before = base.position()
    base.move_to(0)
    base.track(before, 0.0, ref, vel, 0.05)                                # wall time: follow from t = 0
    np.testing.assert_allclose(base.pose_at(PERIOD_NS).position, plant.step(base.state, ref, vel, 0.05), atol=1e-15)
    far = base.pose_at(10 * PERIOD_NS).position                            # at most two periods
    np.testing.assert_allclose(far, plant.step(base.state, ref, vel, 0.1), atol=1e-15)
    base.hold()
    np.testing.assert_array_equal(base.pose_at(PERIOD_NS).position, before)


def test_an_external_base_takes_odometry_into_the_world_and_refuses_another_frame():
    cfg = _config(plant_model='external', external_kinematics='holonomic', odom_origin=(1.0, 2.0),
                  odom_yaw=math.pi / 2, stale_timeout=0.5)
    base = ExternalBase(cfg)
    assert base.pose(0) is None                                            # none yet
    q = (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8))           # yaw pi/4 in odom
    base.take_pose(0, 'odom', 'stamp', False, (1.0, 0.0, 0.0), q)
    pose = base.pose(400_000_000)
    np.testing.assert_allclose(pose.position, [1.0, 3.0, 0.0], atol=1e-12)  # origin + R(pi/2) (1, 0)
    assert pose.heading == pytest.approx(3 * math.pi / 4) and pose.stamp == 'stamp'
    assert base.pose(600_000_000) is None                                  # stale
    with pytest.raises(conv.BadMessage, match='odom_frame'):
        base.take_pose(0, 'map', None, True, (0.0, 0.0, 0.0), q)
    with pytest.raises(conv.BadMessage, match='position'):
        base.take_pose(0, 'odom', None, True, (math.nan, 0.0, 0.0), q)


def test_an_external_base_commands_in_its_body_frame_and_holds_with_zero():
    holonomic = ExternalBase(_config(plant_model='external', external_kinematics='holonomic', tracking_gain=2.0))
    # Facing +y, the reference 0.1 m ahead along +x (world): the body's -y.
    holonomic.track(np.zeros(3), math.pi / 2, np.array([0.1, 0.0, 0.0]), np.zeros(3), 0.05)
    vx, vy, vz, wz = holonomic.command
    assert abs(vx) < 1e-12 and vy == pytest.approx(-0.2) and vz == wz == 0.0
    unicycle = ExternalBase(_config(plant_model='external', external_kinematics='unicycle'))
    unicycle.track(np.zeros(3), 0.0, np.array([1.0, 0.5, 0.0]), np.zeros(3), 0.05)
    assert unicycle.command[0] > 0.0 and unicycle.command[3] > 0.0 and unicycle.speed == unicycle.command[0]
    unicycle.hold()
    assert unicycle.command == (0.0, 0.0, 0.0, 0.0) and unicycle.speed == 0.0


# --- the wall-time schedule -------------------------------------------------------------------------

def test_on_its_neighbours_a_robot_steps_per_set_sends_its_pose_half_a_period_after_the_sets_stamp():
    s = WallSchedule(1.0 / HZ, 'neighbours')
    assert s.timer_period_ns == PERIOD_NS // 2
    assert s.on_set(0)                                                     # the first set steps
    dt, deferred = s.begin_tick(0)
    assert dt == pytest.approx(1.0 / HZ) and deferred
    set_stamp = -0.01                                                      # sensed 10 ms before it came
    wait = s.after_tick(deferred, 2_000_000, set_stamp)                    # the step took 2 ms
    assert s.pose_due and s.pose_due_ns == round(set_stamp * 1e9) + PERIOD_NS // 2
    assert wait == s.pose_due_ns - 2_000_000
    assert s.on_timer(s.pose_due_ns) == POSE and not s.pose_due
    assert s.watchdog_wait(s.pose_due_ns) == round(WATCHDOG_INTERVALS / HZ * 1e9) - s.pose_due_ns
    assert not s.on_set(round(0.4 * PERIOD_NS))                            # too soon after the step
    assert s.on_set(round(MIN_STEP_PERIODS * PERIOD_NS))
    assert s.on_timer(round(1.2 * PERIOD_NS)) == REARM                     # a set came: the watchdog sleeps


def test_on_its_neighbours_the_watchdog_steps_a_robot_whose_sets_stopped():
    s = WallSchedule(1.0 / HZ, 'neighbours')
    s.on_set(0)
    s.begin_tick(0)
    s.after_tick(True, 0, math.nan)
    assert s.pose_due_ns == PERIOD_NS // 2                                 # no stamp: half a period from now
    s.on_timer(PERIOD_NS // 2)                                             # the pose
    late = round(WATCHDOG_INTERVALS * PERIOD_NS)
    assert s.on_timer(late - 1) == REARM
    assert s.on_timer(late) == STEP and s.watchdog
    _, deferred = s.begin_tick(late)
    assert not deferred                                                    # a watchdog tick sends its pose at once
    assert s.after_tick(deferred, late, math.nan) == PERIOD_NS // 2
    assert s.on_timer(late + round(0.75 * PERIOD_NS)) == STEP             # then every period


def test_on_its_timer_a_robot_steps_every_period_and_never_on_a_set():
    s = WallSchedule(1.0 / HZ, 'timer')
    assert s.timer_period_ns == PERIOD_NS
    assert not s.on_set(0) and not s.on_set(PERIOD_NS)
    assert [s.on_timer(k * PERIOD_NS) for k in range(3)] == [STEP] * 3
    _, deferred = s.begin_tick(0)
    assert not deferred and s.after_tick(deferred, 0, 0.0) is None and not s.pose_due


def test_a_step_trigger_must_be_known():
    with pytest.raises(ValueError, match='step_trigger'):
        WallSchedule(0.05, 'sometimes')
    with pytest.raises(ConfigError, match='step_trigger'):
        _config(step_trigger='sometimes')


# --- the stale/hold rule ------------------------------------------------------------------------------

def test_wall_inputs_wait_then_ready_then_track_and_hold_when_stale():
    inputs = WallInputs(stale_timeout=0.5)
    assert inputs.state(0, 0.05) == STATE_WAITING
    inputs.take_leader(0, 0.0, np.zeros(3), np.array([0.1, 0.0, 0.0]), running=False)
    assert inputs.state(0, 0.05) == STATE_READY
    inputs.take_leader(0, 0.0, np.zeros(3), np.array([0.1, 0.0, 0.0]), running=True)
    assert inputs.state(0, 0.05) == STATE_HOLDING                         # no neighbour set yet
    inputs.take_neighbours(0, np.array([2]), np.zeros((1, 3)), np.zeros(1))
    assert inputs.state(500_000_000, 0.05) == STATE_TRACKING              # 0.5 s old: still fresh
    assert inputs.state(500_000_001, 0.05) == STATE_HOLDING               # stale
    assert inputs.state(0, 0.0) == STATE_HOLDING                          # no time passed
    np.testing.assert_allclose(inputs.leader_at(2.0), [0.2, 0.0, 0.0])
    inputs.take_neighbours(400_000_000, np.array([2]), np.zeros((1, 3)), np.zeros(1))
    inputs.take_leader(400_000_000, 0.4, np.zeros(3), np.zeros(3), running=True)
    assert inputs.state(800_000_000, 0.05) == STATE_TRACKING


# --- the lock-step inbox -------------------------------------------------------------------------

def test_the_lockstep_inbox_steps_tick_k_on_its_set_and_the_leader_of_the_next_tick():
    ticks = Ticks(HZ)
    inbox = LockstepInbox(HZ)
    with pytest.raises(conv.BadMessage, match='not a tick'):
        inbox.put_leader(Time(sec=0, nanosec=1), np.zeros(3), True)
    inbox.put_neighbours(ticks.stamp(0), np.array([2]), np.ones((1, 3)), np.array([0.0]))
    inbox.put_leader(ticks.stamp(0), np.zeros(3), False)
    assert inbox.ready and not inbox.due
    inbox.put_leader(ticks.stamp(1), np.array([0.1, 0.0, 0.0]), False)
    assert not inbox.due                                                   # the leader has not started
    inbox.put_leader(ticks.stamp(1), np.array([0.1, 0.0, 0.0]), True)
    assert inbox.due
    x0, x0_next, ids, sensed, x0_sensed, stamps = inbox.begin()
    np.testing.assert_array_equal(x0_next, [0.1, 0.0, 0.0])
    np.testing.assert_array_equal(x0_sensed, np.zeros((1, 3)))            # x0 of the sensed pose's tick
    assert inbox.end() == 1 and not inbox.due
    inbox.put_neighbours(ticks.stamp(0), np.array([2]), np.ones((1, 3)), np.array([0.0]))   # a past tick: history
    assert not inbox.due and 0 not in inbox._neighbours


def test_a_restarted_lockstep_inbox_takes_the_writers_history_from_its_tick_on():
    """Restarted at tick 5, the inbox receives the history of ticks 0..6: it steps tick 5 on the set of
    t_5 and the leader of t_6, with x0 of the earlier ticks kept for the sensed poses' instants."""
    ticks = Ticks(HZ)
    inbox = LockstepInbox(HZ, start=5)
    for k in range(7):
        inbox.put_leader(ticks.stamp(k), np.array([0.1 * k, 0.0, 0.0]), True)
        if k < 6:
            inbox.put_neighbours(ticks.stamp(k), np.array([2]), np.ones((1, 3)), np.array([ticks.time(max(k - 2, 0))]))
    assert inbox.due and sorted(inbox._neighbours) == [5]
    x0, x0_next, ids, sensed, x0_sensed, stamps = inbox.begin()
    np.testing.assert_allclose(x0, [0.5, 0.0, 0.0])
    np.testing.assert_allclose(x0_next, [0.6, 0.0, 0.0])
    np.testing.assert_allclose(x0_sensed, [[0.3, 0.0, 0.0]])              # the pose of tick 3 (latency)


# --- the robot ---------------------------------------------------------------------------------------

def test_a_lockstep_robot_steps_as_agent_step_and_reports_the_next_tick():
    ticks = Ticks(HZ)
    robot = Robot(_config(clock_mode='lockstep', initial_position=np.array([0.5, 0.0])), clock=lambda: 0)
    assert robot.announce().state == STATE_WAITING
    robot.take_lockstep_neighbours(ticks.stamp(0), np.array([2]), np.array([[1.2, 0.3, 0.0]]), np.array([0.0]))
    robot.take_lockstep_leader(ticks.stamp(0), np.zeros(3), True)
    assert robot.announce().state == STATE_READY
    np.testing.assert_array_equal(robot.ref_tilde, [0.5, 0.0, 0.0])      # the reference starts on the robot
    robot.take_lockstep_leader(ticks.stamp(1), np.array([0.01, 0.0, 0.0]), True)
    inputs, stamps = robot.lockstep_begin()
    want = agent_step(team_of([robot.config], [None]), np.array([[0.5, 0.0, 0.0]]), np.array([[0.5, 0.0, 0.0]]),
                      np.array([[2]]), np.array([[[1.2, 0.3, 0.0]]]), np.zeros(3), np.array([0.01, 0.0, 0.0]),
                      1.0 / HZ)
    report = robot.lockstep_end(inputs, stamps, robot.step(*inputs))
    np.testing.assert_array_equal(robot.ref_tilde, want.references[0])
    assert report.stamp_ns == ticks.nanoseconds(1) and report.state == STATE_TRACKING
    assert robot.reported[0] == 1 and report.pose is not None
    assert robot.announce() is None                                        # stepped: no more announcing


@pytest.mark.parametrize('trigger', ['neighbours', 'timer'])
def test_a_wall_time_robot_tracks_on_fresh_inputs_and_holds_on_stale_ones(trigger):
    clock = [0]
    robot = Robot(_config(step_trigger=trigger, stale_timeout=0.5), clock=lambda: clock[0])
    first = robot.wall_tick(0)
    assert isinstance(first, Report) and first.state == STATE_WAITING
    robot.take_leader(0, 0.0, np.zeros(3), np.zeros(3), True)
    stepped = robot.take_neighbours(PERIOD_NS, 0.05, np.array([2]), np.array([[1.5, 0.0, 0.0]]), np.array([0.05]))
    assert stepped == (trigger == 'neighbours')
    clock[0] = PERIOD_NS
    tick = robot.wall_begin(PERIOD_NS)
    assert isinstance(tick, WallTick)
    report = robot.wall_end(tick, robot.step(*tick.inputs))
    assert report.state == STATE_TRACKING and report.step.partners_sensed[0] == 1
    assert (report.pose is None) == (trigger == 'neighbours')             # deferred on the set's trigger
    held = robot.wall_tick(PERIOD_NS + 600_000_000)
    assert held.state == STATE_HOLDING


def test_an_external_robot_without_a_fresh_pose_commands_zero():
    robot = Robot(_config(plant_model='external', external_kinematics='holonomic'), clock=lambda: 0)
    warnings = []
    robot._warn = lambda key, text: warnings.append(key)
    report = robot.wall_tick(0)
    assert report.command == (0.0, 0.0, 0.0, 0.0) and not report.status and warnings == ['first pose']


# --- a host's batch step == each robot's own step ----------------------------------------------------

def test_a_batch_step_computes_what_each_robot_computes_alone():
    rng = np.random.default_rng(7)
    m = 6
    configs = [_config(i, [(i - 1) % m, (i + 1) % m], 'social_potential' if i == 4 else 'gradient')
               for i in range(m)]
    x0, x0_next, dt = np.array([0.3, 0.1, 0.0]), np.array([0.305, 0.1, 0.0]), 0.05
    robots, step_inputs, alone, finished = [], [], [], {}
    for i, cfg in enumerate(configs):
        robot = Robot(cfg, clock=lambda: 0)
        robot.ref_tilde = np.append(rng.normal(size=2), 0.0)
        seen = [j for j in range(m) if j != i and rng.random() < 0.7]        # sets of different widths
        ids = np.array(seen, dtype=np.int64)
        sensed = np.column_stack([rng.normal(size=(len(seen), 2)), np.zeros(len(seen))])
        x0_sensed = np.tile(x0, (len(seen), 1)) - 0.01
        position = np.append(rng.normal(size=2), 0.0)
        inputs = (position, x0, x0_next, ids, sensed, x0_sensed, dt)
        robots.append(robot)
        step_inputs.append(inputs)
        alone.append(robot.step(*inputs))
    BatchStep(robots).run([(robot, inputs, lambda step, i=i: finished.__setitem__(i, step))
                           for i, (robot, inputs) in enumerate(zip(robots, step_inputs))])
    for i, own in enumerate(alone):
        got = finished[i]
        for name in ('references', 'tracking_error', 's_rate', 'value', 'gradient_norm', 'partners_sensed', 'limited',
                     'path_advance', 'neighbours_used', 'reference_world', 'reference_velocity'):
            np.testing.assert_allclose(getattr(got, name), getattr(own, name), rtol=0, atol=1e-12, err_msg=name)


@pytest.mark.parametrize('law', ['gradient', 'social_potential'])
def test_one_robot_finds_its_partners_by_id_as_a_batch_does(law):
    """A one-robot step looks its partners up in a dict, a batch by sorting: the same partner for
    padding (-1), an id sensed twice (its first column), a partner not sensed and ids above every
    partner's."""
    configs = [_config(0, [3, 5, 7], law), _config(1, [0, 2])]
    ids = np.array([[5, -1, 9, 5, 3], [2, 0, 0, -1, -1]])
    tilde = np.random.default_rng(3).normal(size=(2, 5, 3))
    refs, positions = np.array([[0.2, 0.1, 0.0], [1.0, 0.0, 0.0]]), np.array([[0.1, 0.0, 0.0], [0.9, 0.2, 0.0]])
    x0, x0_next = np.zeros(3), np.array([0.01, 0.0, 0.0])
    both = agent_step(team_of(configs, [c.potential() if c.coordination_law == 'social_potential' else None
                                        for c in configs]), refs, positions, ids, tilde, x0, x0_next, 0.05)
    for k, cfg in enumerate(configs):
        alone = agent_step(team_of([cfg], [cfg.potential() if cfg.coordination_law == 'social_potential' else None]),
                           refs[k:k + 1], positions[k:k + 1], ids[k:k + 1], tilde[k:k + 1], x0, x0_next, 0.05)
        row = step_row(both, k, ids.shape[1])
        for name in ('references', 'value', 'gradient_norm', 'partners_sensed', 'neighbours_used'):
            np.testing.assert_allclose(getattr(alone, name), getattr(row, name), rtol=0, atol=1e-12, err_msg=name)
    assert both.partners_sensed.tolist() == [2, 2]         # 3 and 5 of [3, 5, 7]; 2 and 0 of [0, 2]
    if law == 'gradient':                                  # the first 5 (column 0) is the one used
        assert both.neighbours_used[0].tolist() == [True, False, False, False, True]


def test_step_row_cuts_a_row_to_its_own_width():
    configs = [_config(0, [1]), _config(1, [0])]
    team = team_of(configs, [None, None])
    ids = np.array([[1, -1, -1], [0, 2, 3]])
    tilde = np.zeros((2, 3, 3))
    tilde[0, 0] = [1.0, 0.0, 0.0]
    tilde[1, 0] = [-1.0, 0.0, 0.0]
    step = agent_step(team, np.zeros((2, 3)), np.zeros((2, 3)), ids, tilde, np.zeros(3), np.zeros(3), 0.05)
    row = step_row(step, 0, 1)
    assert row.neighbours_used.shape == (1, 1) and row.references.shape == (1, 3)
    np.testing.assert_array_equal(row.references, step.references[:1])


# --- one source for the defaults ----------------------------------------------------------------------

class _Parameters:
    """What :func:`read_config` reads from, as a node started with ``given`` would answer (no DDS)."""

    def __init__(self, given: dict) -> None:
        self.given = given

    def get(self, name, default, description, low=None, high=None):
        if name in self.given:
            return self.given[name]
        if isinstance(default, Parameter.Type):
            raise ConfigError(f'parameter {name} is required: {description}')
        return default

    def optional_array(self, name, kind, description):
        return list(self.given.get(name, []))


def _minimal_scenario(model: dict) -> dict:
    """Only what a scenario must say: no alpha, law, heading, stale timeout or optional model limit."""
    return {'name': 'minimal', 'dimension': 2, 'duration': 1.0,
            'robots': [{'id': 1, 'initial_position': [0.4, -0.3], 'sensing_range': 5.0},
                       {'id': 2, 'initial_position': [0.1, 0.8], 'sensing_range': 5.0}],
            'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'all', 'weight': 1.0},
            'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]},
                       's0_initial': 0.0, 'c0': 0.2, 'alpha0': 1.0},
            'reference': {'c': 0.5}, 'robot_model': model,
            'rates': {'control_hz': 20.0, 'leader_hz': 20.0, 'sensor_hz': 20.0, 'monitor_hz': 10.0}}


#: What a scenario requires of a robot, as node parameters; everything else is a default.
REQUIRED = ('robot_id', 'initial_position_m', 'partner_ids', 'partner_weights', 'partner_distances_m',
            'sensing_range_m', 'control_rate_hz', 'path_rate_c_per_s', 'leader_weight', 'leader_distance_m',
            'plant_model')


@pytest.mark.parametrize('model', [
    {'type': 'perfect'},
    {'type': 'single_integrator', 'tracking_gain': 2.0, 'max_speed': 1.0},
    {'type': 'double_integrator', 'tracking_gain': 4.0, 'max_speed': 1.0},
    {'type': 'unicycle', 'tracking_gain': 2.0, 'max_speed': 0.5},
], ids=lambda m: m['type'])
def test_a_robot_node_from_its_required_parameters_is_the_scenarios_robot(model):
    scenario = scenario_from_dict(_minimal_scenario(model))
    from_scenario = robot_parameters(scenario, 1)
    given = {k: from_scenario[k] for k in REQUIRED}
    given.update({node: from_scenario[node] for field, node in (('tracking_gain', 'tracking_gain_per_s'),
                                                                ('max_speed', 'max_speed_mps')) if field in model})
    by_hand = read_config(_Parameters(given))
    want = read_config(_Parameters(from_scenario))
    for f in dataclasses.fields(RobotAgentConfig):
        np.testing.assert_array_equal(getattr(by_hand, f.name), getattr(want, f.name), err_msg=f.name)


def test_the_defaults_a_robot_node_is_started_with():
    cfg = read_config(_Parameters({'robot_id': 1, 'initial_position_m': [0.0, 0.0], 'partner_ids': [2],
                                   'partner_weights': [1.0], 'partner_distances_m': [1.0]}))
    assert cfg.tracking_gain == cfg.control_rate_hz == 20.0 and cfg.damping == 40.0
    assert cfg.step_trigger == 'neighbours' and not cfg.publish_reference and cfg.clock_mode == 'wall'
    with pytest.raises(ConfigError, match='partner_ids'):
        read_config(_Parameters({'robot_id': 1, 'initial_position_m': [0.0, 0.0]}))
