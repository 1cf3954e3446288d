"""range_sensor_sim's validated configuration and its parameters for a scenario (no rclpy: the
runner and the tests use it too)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_core.sensor_models import SensorModel
from formation_ros.config import ConfigError, clock_mode, core_error, hosted_parameter, hosted_robot_ids, positive

#: SensorModel field -> the node's parameter.
MODEL_PARAMETERS = {'noise_std': 'noise_std_m', 'noise_std_per_m': 'noise_std_per_m', 'p_near': 'detection_p_near',
                    'p_far': 'detection_p_far', 'fov': 'fov_rad', 'latency': 'latency_s'}


def sensor_model(**parameters: float) -> SensorModel:
    """The :class:`~formation_core.sensor_models.SensorModel` of the node's parameters (``noise_std_m``,
    ...: :data:`MODEL_PARAMETERS`); its rules are the core's, reported with the parameter names."""
    try:
        return SensorModel(**{field: parameters[name] for field, name in MODEL_PARAMETERS.items() if name in parameters})
    except ValueError as exc:
        raise core_error(exc, MODEL_PARAMETERS) from None


@dataclass(frozen=True)
class SensorConfig:
    """The sensor simulator's parameters (see :mod:`range_sensor_sim.node`)."""

    robot_ids: tuple[int, ...]           # the robots sensed (the scenario's order); their ids key the draws
    sensing_ranges: tuple[float, ...]    # delta_i per robot, in robot_ids order [m]
    rate_hz: float = 20.0                # wall: sensing rate; lockstep: the tick rate (control_hz) [Hz]
    stale_timeout_s: float = 1.0         # wall: poses older than this are not sensed [s]
    dimension: int = 3                   # the world is sensed in R^n (2 or 3)
    model: SensorModel = SensorModel()   # noise, detection, field of view, latency (:func:`sensor_model`)
    seed: int = 0                        # of the noise and detection draws
    clock_mode: str = 'wall'
    step_timeout_s: float = 5.0          # lockstep: wall time to wait for a tick's poses [s]
    hosted_ids: tuple[int, ...] = ()     # robots whose poses come on /formation/robot_states
    resume_tick: int = 0                 # lockstep: a restarted sensor's first tick to sense (after its last graph's)

    def __post_init__(self) -> None:
        ids, ranges = tuple(int(i) for i in self.robot_ids), tuple(float(r) for r in self.sensing_ranges)
        if not ids or len(set(ids)) != len(ids) or min(ids) < 0:
            raise ConfigError(f'robot_ids must be distinct ids >= 0, at least one, got {list(ids)}')
        if len(ranges) != len(ids) or not all(math.isfinite(r) and r > 0 for r in ranges):
            raise ConfigError(f'sensing_ranges_m must hold one finite range > 0 per robot id ({len(ids)}), '
                              f'got {list(ranges)}')
        object.__setattr__(self, 'hosted_ids', hosted_robot_ids(self.hosted_ids, ids))
        object.__setattr__(self, 'robot_ids', ids)
        object.__setattr__(self, 'sensing_ranges', ranges)
        positive('rate_hz', self.rate_hz)
        positive('stale_timeout_s', self.stale_timeout_s)
        positive('step_timeout_s', self.step_timeout_s)
        clock_mode(self.clock_mode)
        if self.dimension not in (2, 3):
            raise ConfigError(f'dimension must be 2 or 3, got {self.dimension}')
        if self.resume_tick < 0 or (self.resume_tick and self.clock_mode != 'lockstep'):
            raise ConfigError(f"resume_tick must be >= 0 and needs clock_mode 'lockstep', got {self.resume_tick}")

    @property
    def ids(self) -> np.ndarray:
        """``(m,)`` int64 robot ids."""
        return np.asarray(self.robot_ids, dtype=np.int64)

    @property
    def ranges(self) -> np.ndarray:
        """``(m,)`` delta_i [m]."""
        return np.asarray(self.sensing_ranges, dtype=float)


def sensor_parameters(scenario, clock_mode: str = 'wall', step_timeout: float = 5.0,
                      hosted_ids: tuple[int, ...] = ()) -> dict:
    """The node's ROS parameters for a validated scenario: robots in the scenario's order (the
    order), ranges, the ``sensing`` section (the ideal sensor by default),
    and the robots a ``robot_host`` steps (``hosted_ids``: their poses come in its batch, and their
    sets go in ``/formation/neighbour_sets``).

    In lock-step the sensor acts once per control tick, so ``rate_hz`` is ``control_hz``.
    """
    model, seed = scenario.sensing.model, scenario.sensing.seed
    rate = scenario.rates.control_hz if clock_mode == 'lockstep' else scenario.rates.sensor_hz
    return {
        'robot_ids': [int(i) for i in scenario.ids],
        'sensing_ranges_m': [float(r) for r in scenario.sensing_ranges],
        'rate_hz': float(rate),
        'stale_timeout_s': float(scenario.stale_timeout),
        'dimension': int(scenario.dimension),
        'noise_std_m': float(model.noise_std),
        'noise_std_per_m': float(model.noise_std_per_m),
        'detection_p_near': float(model.p_near),
        'detection_p_far': float(model.p_far),
        'fov_rad': float(model.fov),
        'latency_s': float(model.latency),
        'seed': int(seed),
        'clock_mode': clock_mode,
        'step_timeout_s': float(step_timeout),
        **hosted_parameter(hosted_ids),
    }
