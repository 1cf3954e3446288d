"""One sweep case: the batch simulation it stands for, and its row of the table.

:func:`run_case` is what every engine runs on its workers: pure and deterministic (the same spec
and case give the same row in any process on any engine), it calls the same ``formation_core``
functions as the nodes (:func:`formation_core.simulate.simulate`, Section 3.1's certificate).
:func:`failed_row` is the row of a case that raised: its parameters and the error.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formation_core.certificate import global_keeping_certificate
from formation_core.scenario import parse_law, scenario_from_dict
from formation_core.sensing import GraphClass
from formation_core.simulate import simulate
from formation_core.sweep_maths import case_start, converge_time, formation_size, target_positions

from .spec import SweepCase, SweepSpec
from .table import COLUMNS, SCHEMA, format_value

#: Longest error text kept in the table (the whole traceback goes to ``errors.txt``).
MAX_ERROR_CHARS = 500


def _parameters(spec: SweepSpec, case: SweepCase, size: float) -> dict:
    """The case's parameter columns; ``size`` is the formation's size [m]."""
    return {
        'case_id': case.case_id, 'scenario': case.scenario, 'profile': case.profile, 'law': case.law,
        'law_type': dict(spec.laws)[case.law].get('type', ''), 'delta_over_size': case.delta_over_size,
        'delta_m': case.delta_over_size * size, 'spread': case.spread, 'spread_m': case.spread * size,
        'sample': case.sample, 'seed_index': case.seed_index,
    }


def run_case(spec: SweepSpec, case: SweepCase) -> dict[str, str]:
    """Simulate one case; its row of ``results.csv`` (strings, in :data:`COLUMNS`). Deterministic."""
    data = dict(spec.scenarios)[case.scenario]
    base = scenario_from_dict(data, f'{spec.source}: scenarios.{case.scenario}')
    law = parse_law(dict(spec.laws)[case.law], f'laws.{case.law}', spec.source)
    scales = dict(spec.profiles)[case.profile]
    m = base.size
    size = formation_size(base.formation)
    ranges = case.delta_over_size * size * (np.ones(m) if scales is None else np.asarray(scales, dtype=float))
    leader0 = base.initial_leader_position()
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=case.spawn_key))
    base_positions = target_positions(data, base) if spec.start == 'target' else base.initial_positions
    start = case_start(base_positions, leader0, size, case.spread, spec.start, rng)
    robots = tuple(dataclasses.replace(r, initial_position=start[k], sensing_range=float(ranges[k]), law=None)
                   for k, r in enumerate(base.robots))
    scenario = dataclasses.replace(base, robots=robots, law=law)
    if scenario.world is not None and not spec.perfect_tracking:
        raise ValueError(f'scenario {base.name!r} has a physics world: a sweep runs kinematic plants (or '
                         'perfect_tracking: true); run it with ./formation batch or ./formation run')
    result = simulate(scenario, duration=spec.duration, perfect_tracking=spec.perfect_tracking)
    cert = global_keeping_certificate(start - leader0, base.formation, ranges, spec.tracking_bound)
    f = result.formation_value_reference
    row = _parameters(spec, case, size)
    row.update({
        'law_type': law.type,
        'certificate_holds': cert.holds,
        'certificate_margin_m': float(cert.margin.min()) if cert.margin.size else float('inf'),
        'initial_class': GraphClass(int(result.graph_class[0])).label,
        'final_class': result.final_class.label,
        'always_global': bool(np.all(result.graph_class == int(GraphClass.GLOBAL))),
        'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
        'converge_time_s': converge_time(result.time, f, spec.converge_threshold),
        'start_min_distance_m': float(result.pair_distance_min[0]), 'min_distance_m': result.min_distance,
        'safety_radius_m': float('nan') if base.safety is None else base.safety.radius,
        'safety_held_s': float('nan') if result.barrier_held is None else
        float(result.barrier_held[1:].sum() * (result.time[1] - result.time[0])) if len(result.time) > 1 else 0.0,
        'duration_s': float(result.time[-1]), 'error': '',
    })
    return {k: format_value(row[k]) for k in COLUMNS}


def error_text(exc: BaseException) -> str:
    """``'Type: message'`` on one line (whitespace collapsed), at most :data:`MAX_ERROR_CHARS`."""
    text = ' '.join(f'{type(exc).__name__}: {exc}'.split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS - 3] + '...'


def failed_row(spec: SweepSpec, case: SweepCase, exc: BaseException) -> dict[str, str]:
    """The row of a case that raised ``exc``: its parameters, empty results, the error."""
    row = {c.name: '' for c in SCHEMA}
    data = dict(spec.scenarios)[case.scenario]
    size = formation_size(scenario_from_dict(data, f'{spec.source}: scenarios.{case.scenario}').formation)
    row.update({k: format_value(v) for k, v in _parameters(spec, case, size).items()})
    row['error'] = error_text(exc) or type(exc).__name__
    return row
