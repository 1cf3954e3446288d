"""The maths of one sweep case: the formation's size, its target shape, a perturbed start, and
when F converged.

A parameter sweep (``formation_analysis.sweep``: spec, engines, tables) scales the sensing
range and the initial spread by the formation's size and draws each case's start around the
target shape; these are the pure functions it needs (numpy only, deterministic, inputs not
mutated, the random generator an argument).
"""

from __future__ import annotations

import numpy as np

from .formation import Formation, regular_polygon_positions

#: How a case's start is drawn (see :func:`case_start`).
START_MODES = ('target', 'scenario', 'disc')


def formation_size(formation: Formation) -> float:
    """The formation's size [m]: its largest desired pair distance ``max a_ij`` over pairs with
    ``w_ij > 0`` (the diameter of a polygon with every pair), else twice the largest ``a_i0``.

    Raises:
        ValueError: the formation has no shaping term with a positive distance.
    """
    active = formation.weights > 0
    if np.any(active):
        return float(formation.distances[active].max())
    lead = formation.leader_distances[formation.leader_weights > 0]
    if lead.size and lead.max() > 0:
        return float(2.0 * lead.max())
    raise ValueError('the formation has no pair or leader term with a positive distance: it has no size')


def target_positions(data: dict, scenario) -> np.ndarray:
    """``(m, n)`` the formation's target shape around x0(0) [m; world frame], from the scenario
    data (``formation.shape`` regular_polygon: the polygon's vertices in file order; positions:
    the targets) and the validated :class:`~formation_core.scenario.Scenario` built from it."""
    form = data['formation']
    leader0 = scenario.initial_leader_position()
    if form['shape'] == 'regular_polygon':
        shape = regular_polygon_positions(scenario.size, float(form['side']), scenario.dimension)
    else:
        shape = np.array([form['targets'][int(i)] for i in scenario.ids], dtype=float)
    return leader0 + shape


def case_start(base_positions: np.ndarray, leader0: np.ndarray, size: float, spread: float, start: str,
               rng: np.random.Generator) -> np.ndarray:
    """``(m, n)`` a case's x_i(0) [m; world frame].

    ``'target'`` and ``'scenario'``: ``base_positions`` (the target shape or the scenario's start)
    plus Gaussian noise of std ``spread * size`` per coordinate; ``'disc'``: uniform in the disc
    (ball in 3-D) of radius ``spread * size`` around x0(0).

    Raises:
        ValueError: ``start`` is not one of :data:`START_MODES`.
    """
    if start not in START_MODES:
        raise ValueError(f'start must be one of {", ".join(START_MODES)}, got {start!r}')
    m, n = base_positions.shape
    if start in ('target', 'scenario'):
        return base_positions + spread * size * rng.standard_normal((m, n))
    direction = rng.standard_normal((m, n))
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-300)
    radius = rng.uniform(size=(m, 1)) ** (1.0 / n)
    return leader0 + spread * size * radius * direction


def converge_time(time_s: np.ndarray, value: np.ndarray, threshold: float) -> float:
    """Earliest time after which ``value <= threshold * value[0]`` for good [s]; NaN if not by the end."""
    limit = threshold * value[0]
    above = np.flatnonzero(value > limit)
    if above.size == 0:
        return float(time_s[0])
    last = above[-1]
    return float('nan') if last == len(value) - 1 else float(time_s[last + 1])
