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


def test_respawn_needs_wall_time_and_sane_bounds(tmp_path):
    assert check_options(HEX, RunOptions(out_dir=tmp_path, clock='wall', respawn=True)) == HEX.duration
    with pytest.raises(ValueError, match='respawn needs --clock wall'):
        check_options(HEX, RunOptions(out_dir=tmp_path, respawn=True))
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
    (dict(resume_reference=[1.0, 1.0], clock_mode='lockstep'), 'wall'),
    (dict(resume_reference=[1.0, 1.0], resume_heading=math.inf), 'resume_heading_rad'),
])
def test_robot_resume_state_is_checked(bad, field):
    with pytest.raises(ConfigError, match=field):
        RobotAgentConfig(**ROBOT, **bad)


def test_leader_resume_s0():
    sc = str(CONFIG / 'hexagon_global.yaml')
    assert LeaderConfig(sc).start_s0 == HEX.leader.s0_initial
    assert LeaderConfig(sc, resume_s0=2.5).start_s0 == 2.5
    with pytest.raises(ConfigError, match='resume_s0'):
        LeaderConfig(sc, resume_s0=math.inf)
    with pytest.raises(ConfigError, match='resume_s0'):
        LeaderConfig(sc, clock_mode='lockstep', resume_s0=1.0)
