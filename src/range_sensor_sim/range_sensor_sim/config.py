"""range_sensor_sim's parameters for a scenario (no rclpy: the runner and the tests use it too)."""

from __future__ import annotations


def sensor_parameters(scenario, clock_mode: str = 'wall', step_timeout: float = 5.0) -> dict:
    """The node's ROS parameters for a validated scenario: robots in the scenario's order (the
    order of the seeded draws), ranges, the ``sensing`` section (the ideal sensor by default).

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
    }
