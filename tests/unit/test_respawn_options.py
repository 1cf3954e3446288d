"""Respawn's options and the resume parameters: every bad value is refused naming the field (no ROS)."""

from __future__ import annotations

import math
import pathlib

import pytest

from formation_coordinator.nodes.config import LeaderConfig
from formation_coordinator.runner.options import RunOptions, check_options
from formation_core.scenario import load_scenario
from formation_ros.config import ConfigError
from robot_agent.config import RobotAgentConfig

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config'
HEX = load_scenario(CONFIG / 'hexagon_global.yaml')
ROBOT = dict(robot_id=0, initial_position=[0.0, 0.0], control_rate_hz=20.0, path_rate_c=0.1, alpha=1.0,
             partner_ids=[1], partner_weights=[1.0], partner_distances=[1.0], leader_weight=0.0,
             leader_distance=0.0, plant_model='unicycle', tracking_gain=2.0, max_speed=1.0, stale_timeout=1.0)


def test_respawn_runs_on_either_clock_and_hosting_with_sane_bounds(tmp_path):
    for clock in ('wall', 'lockstep'):
        for hosting in ('process', 'shared'):
            assert check_options(HEX, RunOptions(out_dir=tmp_path, clock=clock, hosting=hosting,
                                                 respawn=True)) == HEX.duration
    for bad, field in ((dict(respawn_backoff=-1.0), 'respawn_backoff'), (dict(respawn_backoff=math.nan), 'respawn_backoff'),
                       (dict(max_restarts=0), 'max_restarts'), (dict(max_restarts=1.5), 'max_restarts')):
        with pytest.raises(ValueError, match=field):
            check_options(HEX, RunOptions(out_dir=tmp_path, clock='wall', respawn=True, **bad))


def test_robot_resume_state_overrides_the_start():
    cfg = RobotAgentConfig(**ROBOT, resume_position=[1.0, 2.0], resume_reference=[0.5, 0.5], resume_heading=1.0)
    assert cfg.resuming and cfg.start_position.tolist() == [1.0, 2.0] and cfg.start_heading == 1.0
    fresh = RobotAgentConfig(**ROBOT)
    assert not fresh.resuming and fresh.start_position.tolist() == [0.0, 0.0]


@pytest.mark.parametrize('bad, field', [
    (dict(resume_position=[1.0], resume_reference=[0.0, 0.0]), 'resume_position_m'),
    (dict(resume_position=[1.0, 2.0]), 'resume_reference_m'),
    (dict(resume_reference=[math.nan, 1.0]), 'resume_reference_m'),
    (dict(resume_reference=[1.0, 1.0], clock_mode='lockstep'), 'resume_tick, resume_plant_state and resume_reference_m go together'),
    (dict(resume_position=[1.0, 2.0], resume_reference=[1.0, 1.0], clock_mode='lockstep'), "resume_position_m is for clock_mode 'wall'"),
    (dict(resume_tick=3, resume_plant_state=[0.0, 0.0, 0.0, 0.0], resume_reference=[1.0, 1.0]), "need clock_mode 'lockstep'"),
    (dict(resume_tick=3, resume_plant_state=[0.0, 0.0, 0.0], resume_reference=[1.0, 1.0], clock_mode='lockstep'),
     'resume_plant_state must be 4 finite numbers'),
    (dict(resume_tick=3, resume_plant_state=[0.0, 0.0, math.nan, 0.0], resume_reference=[1.0, 1.0], clock_mode='lockstep'),
     'resume_plant_state must be 4 finite numbers'),
    (dict(resume_tick=-2, clock_mode='lockstep'), 'resume_tick must be >= 0'),
    (dict(resume_reference=[1.0, 1.0], resume_heading=math.inf), 'resume_heading_rad'),
    (dict(resume_dropped_messages=-1), 'resume_dropped_messages must be >= 0'),
    (dict(resume_safety_infeasible_ticks=-3), 'resume_safety_infeasible_ticks must be >= 0'),
])
def test_robot_resume_state_is_checked(bad, field):
    with pytest.raises(ConfigError, match=field):
        RobotAgentConfig(**ROBOT, **bad)


def test_a_lockstep_robot_resumes_its_tick_and_full_plant_state():
    """A unicycle restarted at tick 40 starts with the state of that tick (position, heading and
    forward speed), its reference, and an inbox that waits for the inputs of tick 40."""
    from robot_agent.robot import Robot

    cfg = RobotAgentConfig(**ROBOT, clock_mode='lockstep', resume_tick=40, resume_plant_state=[1.0, 2.0, 0.5, 0.3],
                           resume_reference=[0.5, 0.25], resume_safety_infeasible_ticks=3)
    robot = Robot(cfg, clock=lambda: 0)
    assert robot.inbox.k == 40 and robot.announce() is None
    assert robot.base.state.tolist() == [1.0, 2.0, 0.5, 0.3] and robot.base.heading == 0.5
    assert robot.ref_tilde.tolist() == [0.5, 0.25, 0.0]
    report = robot.lockstep_report(0)
    assert report.plant_state.tolist() == [1.0, 2.0, 0.5, 0.3] and report.stamp_ns == 2_000_000_000
    assert report.safety_infeasible == 3                                     # the count goes on, not from 0


@pytest.mark.parametrize('ticks, resume', [
    ([[38, 39, 40]], 39),                 # a robot steps its last tick once more
    ([[1]], 1),                           # its first tracking status: nothing before it to step from
    ([[38, 39, 40], [39, 40, 41]], 39),   # a host killed between two robots' statuses of round 41
    ([[40], [39, 40, 41]], 40),           # one robot lacks the status before the earliest: that tick
    ([], None),                           # none tracked yet: started afresh
])
def test_restarted_robots_resume_together_the_tick_before_their_earliest_last_status(ticks, resume):
    from formation_coordinator.runner.watcher import common_resume_tick

    assert common_resume_tick(ticks) == resume


def test_leader_resume_s0():
    sc = str(CONFIG / 'hexagon_global.yaml')
    assert LeaderConfig(sc).start_s0 == HEX.leader.s0_initial
    assert LeaderConfig(sc, resume_s0=2.5).start_s0 == 2.5
    with pytest.raises(ConfigError, match='resume_s0'):
        LeaderConfig(sc, resume_s0=math.inf)
    with pytest.raises(ConfigError, match='resume_s0'):
        LeaderConfig(sc, clock_mode='lockstep', resume_s0=1.0)


def test_outages_hold_a_wait_while_a_node_is_down_and_say_when_one_came_back():
    from formation_ros.lockstep import Outages

    outages = Outages()
    assert not outages.update([]) and not outages.holds()
    assert not outages.update(['robot_2']) and outages.holds()
    assert not outages.update(['leader', 'robot_2'])
    assert outages.update(['leader']) and outages.holds()                        # robot_2 restarted
    assert outages.update([]) and not outages.holds()
