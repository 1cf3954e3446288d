"""The robot agent's validated configuration, built once from its ROS parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_core.plants import PerfectTracking, SingleIntegrator
from formation_core.potentials import MIN_WIDTH_FRACTION, SocialPotential
from formation_core.scenario import LAW_TYPES
from formation_ros.node_main import ConfigError

PLANT_MODELS = ('single_integrator', 'perfect')
COORDINATION_LAWS = LAW_TYPES


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f'{name} must be a finite number > 0, got {value!r}')
    return float(value)


@dataclass(frozen=True)
class RobotAgentConfig:
    """Robot i's parameters (see the node's parameter descriptors for units)."""

    robot_id: int
    initial_position: np.ndarray
    control_rate_hz: float
    path_rate_c: float
    alpha: float
    partner_ids: np.ndarray
    partner_weights: np.ndarray
    partner_distances: np.ndarray
    leader_weight: float
    leader_distance: float
    plant_model: str
    tracking_gain: float
    max_speed: float
    stale_timeout: float
    coordination_law: str = 'gradient'
    sensing_range: float = 0.0
    potential_spacing: float = 1.0
    potential_repulsion_width: float = 0.5
    potential_gain: float = 1.0
    potential_taper: float = 0.2
    potential_leader_gain: float = 0.0

    def __post_init__(self) -> None:
        if self.robot_id < 0:
            raise ConfigError(f'robot_id must be >= 0, got {self.robot_id}')
        pos = np.asarray(self.initial_position, dtype=float)
        if pos.shape not in ((2,), (3,)) or not np.all(np.isfinite(pos)):
            raise ConfigError(f'initial_position_m must be 2 or 3 finite numbers, got {pos.tolist()}')
        _positive('control_rate_hz', self.control_rate_hz)
        _positive('path_rate_c_per_s', self.path_rate_c)
        _positive('alpha_per_m', self.alpha)
        _positive('stale_timeout_s', self.stale_timeout)
        n = len(self.partner_ids)
        for name, arr in (('partner_weights', self.partner_weights), ('partner_distances_m', self.partner_distances)):
            if len(arr) != n:
                raise ConfigError(f'{name} must have one entry per partner_ids entry ({n}), got {len(arr)}')
        if np.any(np.asarray(self.partner_weights) < 0) or not np.all(np.isfinite(self.partner_weights)):
            raise ConfigError(f'partner_weights must be finite and >= 0, got {list(self.partner_weights)}')
        if np.any(np.asarray(self.partner_distances) <= 0) or not np.all(np.isfinite(self.partner_distances)):
            raise ConfigError(f'partner_distances_m must be finite and > 0, got {list(self.partner_distances)}')
        if len(set(int(i) for i in self.partner_ids)) != n or self.robot_id in set(int(i) for i in self.partner_ids):
            raise ConfigError(f'partner_ids must be distinct and exclude robot_id, got {list(self.partner_ids)}')
        if not (math.isfinite(self.leader_weight) and self.leader_weight >= 0):
            raise ConfigError(f'leader_weight must be finite and >= 0, got {self.leader_weight}')
        if not (math.isfinite(self.leader_distance) and self.leader_distance >= 0):
            raise ConfigError(f'leader_distance_m must be finite and >= 0, got {self.leader_distance}')
        if self.plant_model not in PLANT_MODELS:
            raise ConfigError(f'plant_model must be one of {PLANT_MODELS}, got {self.plant_model!r}')
        _positive('tracking_gain_per_s', self.tracking_gain)
        _positive('max_speed_mps', self.max_speed)
        if self.tracking_gain / self.control_rate_hz > 1.0:
            raise ConfigError(f'tracking_gain_per_s / control_rate_hz must be <= 1 (stable plant step), '
                              f'got {self.tracking_gain} / {self.control_rate_hz}')
        self._check_law()
        object.__setattr__(self, 'initial_position', pos)
        object.__setattr__(self, 'partner_ids', np.asarray(self.partner_ids, dtype=np.int64))
        object.__setattr__(self, 'partner_weights', np.asarray(self.partner_weights, dtype=float))
        object.__setattr__(self, 'partner_distances', np.asarray(self.partner_distances, dtype=float))

    def _check_law(self) -> None:
        if self.coordination_law not in COORDINATION_LAWS:
            raise ConfigError(f'coordination_law must be one of {COORDINATION_LAWS}, got {self.coordination_law!r}')
        if not (math.isfinite(self.sensing_range) and self.sensing_range >= 0):
            raise ConfigError(f'sensing_range_m must be finite and >= 0, got {self.sensing_range}')
        if self.coordination_law != 'social_potential':
            return
        if not self.sensing_range > 0:
            raise ConfigError(f"sensing_range_m must be > 0 for coordination_law 'social_potential' (the "
                              f'potential is cut off there), got {self.sensing_range}')
        _positive('potential_spacing_m', self.potential_spacing)
        _positive('potential_repulsion_width_m', self.potential_repulsion_width)
        if self.potential_repulsion_width < MIN_WIDTH_FRACTION * self.potential_spacing:
            raise ConfigError(f'potential_repulsion_width_m must be >= potential_spacing_m / 4 = '
                              f'{MIN_WIDTH_FRACTION * self.potential_spacing:g}, got {self.potential_repulsion_width}')
        _positive('potential_gain', self.potential_gain)
        if not (math.isfinite(self.potential_taper) and 0.0 < self.potential_taper < 1.0):
            raise ConfigError(f'potential_taper must be in (0, 1), got {self.potential_taper}')
        if not (math.isfinite(self.potential_leader_gain) and self.potential_leader_gain >= 0):
            raise ConfigError(f'potential_leader_gain must be finite and >= 0, got {self.potential_leader_gain}')

    def potential(self) -> SocialPotential:
        """The social potential of :mod:`formation_core.potentials` (``social_potential`` law)."""
        return SocialPotential(spacing=self.potential_spacing, repulsion_width=self.potential_repulsion_width,
                               gain=self.potential_gain, taper=self.potential_taper,
                               leader_gain=self.potential_leader_gain)

    def plant(self):
        """The tracking plant of :mod:`formation_core.plants`."""
        if self.plant_model == 'perfect':
            return PerfectTracking()
        return SingleIntegrator(gain=self.tracking_gain, max_speed=self.max_speed)


def robot_parameters(scenario, robot_id: int) -> dict:
    """The robot agent's ROS parameters for robot ``robot_id`` of a validated scenario."""
    k = scenario.index_of(robot_id)
    partners, weights, distances = scenario.formation.partners(k)
    robot = scenario.robots[k]
    params = {
        'robot_id': int(robot_id),
        'initial_position_m': [float(v) for v in robot.initial_position],
        'control_rate_hz': float(scenario.rates.control_hz),
        'path_rate_c_per_s': float(scenario.c),
        'alpha_per_m': float(robot.alpha),
        'partner_ids': [int(scenario.robots[j].id) for j in partners],
        'partner_weights': [float(w) for w in weights],
        'partner_distances_m': [float(a) for a in distances],
        'leader_weight': float(scenario.formation.leader_weights[k]),
        'leader_distance_m': float(scenario.formation.leader_distances[k]),
        'plant_model': scenario.robot_model.type,
        'tracking_gain_per_s': float(scenario.robot_model.tracking_gain),
        'max_speed_mps': float(scenario.robot_model.max_speed),
        'stale_timeout_s': float(scenario.stale_timeout),
    }
    law = scenario.robot_laws[k]
    params['coordination_law'] = law.type
    params['sensing_range_m'] = float(robot.sensing_range)
    if law.potential is not None:
        pot = law.potential
        params.update({
            'potential_spacing_m': float(pot.spacing),
            'potential_repulsion_width_m': float(pot.repulsion_width),
            'potential_gain': float(pot.gain),
            'potential_taper': float(pot.taper),
            'potential_leader_gain': float(pot.leader_gain),
        })
    return params
