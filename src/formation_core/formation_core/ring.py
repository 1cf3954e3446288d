"""The benchmark ring: m robots on a regular m-gon, each sensing its two ring partners and a few more.

Used by the scale benchmarks (bench/) and the wall-time tests: ring pairs with side 1 m, ranges 3 m
(neighbour sets stay bounded as m grows), a straight-line leader, single integrators. Robots start
on the polygon's vertices around the leader's start, each moved by up to ``jitter_m`` (seeded), so
every ring partner is sensed from the first tick.
"""

from __future__ import annotations

import math

import numpy as np


def ring_start(m: int, jitter_m: float = 0.05, seed: int = 0) -> np.ndarray:
    """``(m, 2)`` start positions [m]: the vertices of a regular m-gon of side 1 m centred on the
    origin, each moved by a seeded uniform draw in ``[-jitter_m, jitter_m]^2`` (none if 0)."""
    radius = 1.0 / (2.0 * math.sin(math.pi / m))            # circumradius of side 1 [m]
    angles = 2.0 * math.pi * np.arange(m) / m
    start = radius * np.column_stack([np.cos(angles), np.sin(angles)])
    if jitter_m:
        start = start + np.random.default_rng(seed).uniform(-jitter_m, jitter_m, (m, 2))
    return start


def ring_scenario_data(m: int, duration_s: float, rate_hz: float = 20.0, *, name: str | None = None,
                       jitter_m: float = 0.05, seed: int = 0, decimals: int | None = None) -> dict:
    """The ring as a scenario file's data (:func:`formation_core.scenario.load_scenario` reads it
    once written as YAML): every rate ``rate_hz``, the stale timeout max(1 s, 5 periods), the
    tracking gain min(2/s, rate_hz) (a stable Euler step), start positions rounded to ``decimals``
    (None: as drawn)."""
    start = ring_start(m, jitter_m, seed)
    if decimals is not None:
        start = np.round(start, decimals)
    return {
        'name': name or f'ring_{m}', 'dimension': 2, 'duration': float(duration_s),
        'stale_timeout': max(1.0, 5.0 / rate_hz),
        'robots': [{'id': k, 'initial_position': [float(x), float(y)], 'sensing_range': 3.0, 'alpha': 1.0}
                   for k, (x, y) in enumerate(start)],
        'formation': {'shape': 'regular_polygon', 'side': 1.0, 'pairs': 'ring', 'weight': 1.0, 'leader_weight': 0.0},
        'leader': {'path': {'type': 'straight_line', 'start': [0.0, 0.0], 'direction': [1.0, 0.0]},
                   's0_initial': 0.0, 'c0': 0.1, 'alpha0': 1.0},
        'reference': {'c': 0.1},
        'robot_model': {'type': 'single_integrator', 'tracking_gain': min(2.0, rate_hz), 'max_speed': 1.0},
        'rates': {'control_hz': rate_hz, 'leader_hz': rate_hz, 'sensor_hz': rate_hz, 'monitor_hz': rate_hz},
    }
