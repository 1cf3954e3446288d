"""Parameter sweeps on the batch simulator: when does a formation survive limited sensing?

A sweep spec (YAML, schema in ``config/README.md``) names base scenarios (formation, leader,
rates, robot model), coordination laws, and the axes: the sensing range as a multiple of the
formation's size (uniform, or scaled per robot by a range profile), the initial spread, and
seeds. Every combination is a *case*; each case runs :func:`formation_core.simulate.simulate`
(the same functions as the nodes) and becomes one row of a CSV table:

    case parameters, Section 3.1 condition at the start, classes, F, time to converge, min distance.

Stages, kept apart: :func:`load_sweep_spec` (validate) -> :func:`sweep_cases` (enumerate) ->
:func:`run_case` (one simulation, pure and deterministic) -> :func:`run_sweep` (parallel, resumable
CSV) -> :func:`read_results` / :func:`phase_grid` (arrays for figures; drawing lives in
``formation_coordinator.sweep_command``).

Determinism. Case ids follow the enumeration order (scenario, profile, law, delta, spread, seed;
random sampling: scenario, profile, law, sample, seed). A case's start is drawn from
``np.random.SeedSequence(seed, spawn_key=...)`` keyed by the scenario and seed index (and sample
index), not by the law, delta or spread: every law and range sees the same starts, and a larger
spread scales the same noise. The finished table is sorted by case id, so the same spec and seed
give a byte-identical ``results.csv`` whatever the number of workers or interruptions.

Resuming. Rows are appended (and flushed) as cases finish; a rerun with the same spec reads the
table, skips the cases it holds, and runs the rest. The spec's fingerprint (SHA-256 of its
resolved content, base scenarios included) is stored next to the table; a different spec is
refused rather than mixed in.
"""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import pathlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from .certificate import global_keeping_certificate
from .formation import Formation, regular_polygon_positions
from .scenario import ScenarioError, parse_law, scenario_from_dict
from .sensing import GraphClass
from .simulate import simulate


class SweepSpecError(ValueError):
    """An invalid sweep spec field; the message names the file, the field path, the rule and the value."""


#: Columns of ``results.csv``, in order.
COLUMNS = (
    'case_id', 'scenario', 'profile', 'law', 'law_type', 'delta_over_size', 'delta_m', 'spread', 'spread_m',
    'sample', 'seed_index', 'certificate_holds', 'certificate_margin_m', 'initial_class', 'final_class',
    'always_global', 'formation_value_start', 'formation_value_end', 'converge_time_s', 'start_min_distance_m',
    'min_distance_m', 'duration_s',
)
RESULTS_FILE = 'results.csv'
START_MODES = ('target', 'scenario', 'disc')
FINGERPRINT_FILE = 'sweep_spec.json'
CLASS_LABELS = tuple(c.label for c in GraphClass)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see ``config/README.md``).

    Attributes:
        name: the sweep's name.
        scenarios: ``((name, scenario dict), ...)``: each base scenario as parsed YAML (validated).
        laws: ``((name, law dict), ...)``: each law section (validated by
            :func:`formation_core.scenario.parse_law`).
        profiles: ``((name, (m,) scales or None), ...)``: per-robot range factors; None is uniform.
        sampling: ``'grid'`` or ``'random'``.
        delta_over_size: grid values, or ``(low, high)`` for random sampling [1].
        spread: grid values, or ``(low, high)`` [1]: start noise std / formation size.
        samples: number of random (delta, spread) points (random sampling).
        seeds: seeds (starts) per point.
        seed: root seed of every case's SeedSequence.
        start: ``'target'`` (the formation's target shape around x0(0) + Gaussian noise),
            ``'scenario'`` (the base start + Gaussian noise) or ``'disc'`` (uniform in a disc/ball
            around x0(0) of radius spread * size).
        duration: simulated time per case [s]; None: each scenario's.
        perfect_tracking: robots sit on their references (Theorem 2.1's assumption).
        tracking_bound: rho of the Section 3.1 certificate [m].
        converge_threshold: converged once F stays <= threshold * F(0).
        source: the spec file (for messages).
    """

    name: str
    scenarios: tuple[tuple[str, dict], ...]
    laws: tuple[tuple[str, dict], ...]
    profiles: tuple[tuple[str, tuple[float, ...] | None], ...]
    sampling: str
    delta_over_size: tuple[float, ...]
    spread: tuple[float, ...]
    samples: int
    seeds: int
    seed: int
    start: str
    duration: float | None
    perfect_tracking: bool
    tracking_bound: float
    converge_threshold: float
    source: str = '<dict>'

    def payload(self) -> dict:
        """The spec as plain data (JSON-serialisable), ``source`` excluded."""
        data = dataclasses.asdict(self)
        data.pop('source')
        return data

    def fingerprint(self) -> str:
        """SHA-256 of the resolved spec: two specs with the same fingerprint give the same table."""
        text = json.dumps(self.payload(), sort_keys=True, separators=(',', ':'))
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class SweepCase:
    """One simulation of a sweep.

    Attributes:
        case_id: position in the enumeration (the table's sort key).
        scenario, profile, law: names from the spec.
        delta_over_size: delta / formation size [1] (times the profile's per-robot factors).
        spread: start noise std (or disc radius) / formation size [1].
        sample: index of the random sample (-1 for a grid).
        seed_index: which of the point's seeds.
        spawn_key: the SeedSequence spawn key of the case's start.
    """

    case_id: int
    scenario: str
    profile: str
    law: str
    delta_over_size: float
    spread: float
    sample: int
    seed_index: int
    spawn_key: tuple[int, ...]


# --- the spec -----------------------------------------------------------------------------------

_TOP_REQUIRED = ('name', 'scenarios', 'laws', 'delta_over_size', 'spread')
_TOP_OPTIONAL = ('profiles', 'sampling', 'samples', 'seeds', 'seed', 'start', 'duration', 'perfect_tracking',
                 'tracking_bound', 'converge_threshold')


class _Spec:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, rule: str, value: Any = None, *, show_value: bool = True) -> SweepSpecError:
        got = f', got {value!r}' if show_value else ''
        return SweepSpecError(f'{self.source}: {path}: {rule}{got}')

    def number(self, value: Any, path: str, *, low: float | None = None, strict: bool = False) -> float:
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        if ok and low is not None:
            ok = value > low if strict else value >= low
        if not ok:
            rule = 'must be a finite number' + ('' if low is None else f' {">" if strict else ">="} {low:g}')
            raise self.fail(path, rule, value)
        return float(value)

    def integer(self, value: Any, path: str, low: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(path, f'must be an integer >= {low}', value)
        return int(value)

    def numbers(self, value: Any, path: str, *, low: float, strict: bool, count: int | None = None) -> tuple[float, ...]:
        if not isinstance(value, list) or not value or (count is not None and len(value) != count):
            what = 'a non-empty list of numbers' if count is None else f'a list of {count} numbers'
            raise self.fail(path, f'must be {what}', value)
        return tuple(self.number(v, f'{path}[{k}]', low=low, strict=strict) for k, v in enumerate(value))


def load_sweep_spec(path: str | os.PathLike) -> SweepSpec:
    """Read and validate the sweep spec YAML at ``path``; scenario files are relative to it.

    Raises:
        SweepSpecError: unreadable, not YAML, or a field invalid (file, field path, rule, value).
        ScenarioError: a base scenario is invalid.
    """
    source = os.fspath(path)
    try:
        with open(source, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except OSError as exc:
        raise SweepSpecError(f'{source}: cannot read the sweep spec: {exc.strerror or exc}') from exc
    except yaml.YAMLError as exc:
        raise SweepSpecError(f'{source}: not valid YAML: {exc}') from exc
    return sweep_spec_from_dict(data, source, pathlib.Path(source).resolve().parent)


def sweep_spec_from_dict(data: Any, source: str = '<dict>', base_dir: str | os.PathLike | None = None) -> SweepSpec:
    """Validate a parsed sweep spec. ``scenarios`` entries are file names (relative to ``base_dir``)
    or scenario mappings written inline."""
    ck = _Spec(source)
    if not isinstance(data, dict):
        raise ck.fail('<top level>', 'must be a mapping', data)
    unknown = [k for k in data if k not in _TOP_REQUIRED + _TOP_OPTIONAL]
    if unknown:
        raise ck.fail(str(unknown[0]), f'unknown key (allowed here: {", ".join(_TOP_REQUIRED + _TOP_OPTIONAL)})',
                      show_value=False)
    for key in _TOP_REQUIRED:
        if key not in data:
            raise ck.fail(key, 'required field missing', show_value=False)
    name = data['name']
    if not isinstance(name, str) or not name:
        raise ck.fail('name', 'must be a non-empty string', name)

    base = pathlib.Path(base_dir) if base_dir is not None else pathlib.Path.cwd()
    raw_scenarios = data['scenarios']
    if not isinstance(raw_scenarios, dict) or not raw_scenarios:
        raise ck.fail('scenarios', 'must be a non-empty mapping {name: scenario file or scenario mapping}',
                      raw_scenarios)
    scenarios = []
    for key, value in raw_scenarios.items():
        path = f'scenarios.{key}'
        if isinstance(value, str):
            file = base / value
            try:
                with open(file, encoding='utf-8') as stream:
                    value = yaml.safe_load(stream)
            except OSError as exc:
                raise ck.fail(path, f'cannot read scenario file {str(file)!r}: {exc.strerror or exc}',
                              show_value=False) from exc
            where = str(file)
        elif isinstance(value, dict):
            where = f'{source}: {path}'
        else:
            raise ck.fail(path, 'must be a scenario file name or a scenario mapping', value)
        parsed = scenario_from_dict(value, where)              # validate (raises ScenarioError)
        try:
            formation_size(parsed.formation)
        except ValueError as exc:
            raise ck.fail(path, str(exc), show_value=False) from exc
        scenarios.append((str(key), value))

    raw_laws = data['laws']
    if not isinstance(raw_laws, dict) or not raw_laws:
        raise ck.fail('laws', 'must be a non-empty mapping {name: law section}', raw_laws)
    laws = []
    for key, value in raw_laws.items():
        try:
            parse_law(value, f'laws.{key}', source)
        except ScenarioError as exc:
            raise SweepSpecError(str(exc)) from exc
        laws.append((str(key), value))

    robots = {name_: len(value.get('robots', [])) for name_, value in scenarios}
    raw_profiles = data.get('profiles', {'uniform': 1.0})
    if not isinstance(raw_profiles, dict) or not raw_profiles:
        raise ck.fail('profiles', 'must be a non-empty mapping {name: 1.0 or a list of per-robot factors}',
                      raw_profiles)
    profiles = []
    for key, value in raw_profiles.items():
        path = f'profiles.{key}'
        if isinstance(value, list):
            counts = set(robots.values())
            if len(counts) != 1:
                raise ck.fail(path, f'per-robot factors need every scenario to have the same number of robots, '
                              f'got {robots}', show_value=False)
            scales = ck.numbers(value, path, low=0.0, strict=True, count=counts.pop())
            profiles.append((str(key), scales))
        else:
            if ck.number(value, path, low=0.0, strict=True) != 1.0:
                raise ck.fail(path, 'must be 1.0 (uniform) or a list of per-robot factors', value)
            profiles.append((str(key), None))

    sampling = data.get('sampling', 'grid')
    if sampling not in ('grid', 'random'):
        raise ck.fail('sampling', "must be 'grid' or 'random'", sampling)
    if sampling == 'grid':
        delta = ck.numbers(data['delta_over_size'], 'delta_over_size', low=0.0, strict=True)
        spread = ck.numbers(data['spread'], 'spread', low=0.0, strict=False)
        for axis, values in (('delta_over_size', delta), ('spread', spread)):
            if len(set(values)) != len(values):
                raise ck.fail(axis, 'must not repeat a value', list(values))
        samples = 0
        if 'samples' in data:
            raise ck.fail('samples', "is only for sampling: random", show_value=False)
    else:
        delta = ck.numbers(data['delta_over_size'], 'delta_over_size', low=0.0, strict=True, count=2)
        spread = ck.numbers(data['spread'], 'spread', low=0.0, strict=False, count=2)
        for axis, (lo, hi) in (('delta_over_size', delta), ('spread', spread)):
            if not lo <= hi:
                raise ck.fail(axis, 'must be [low, high] with low <= high for sampling: random', [lo, hi])
        if 'samples' not in data:
            raise ck.fail('samples', 'required field missing for sampling: random', show_value=False)
        samples = ck.integer(data['samples'], 'samples', 1)
    start = data.get('start', 'target')
    if start not in START_MODES:
        raise ck.fail('start', f'must be one of {", ".join(START_MODES)}', start)
    if start == 'target':
        for key, value in scenarios:
            if value['formation'].get('shape') not in ('regular_polygon', 'positions'):
                raise ck.fail('start', f"'target' needs every scenario's formation.shape to be regular_polygon or "
                              f"positions (scenarios.{key} has {value['formation'].get('shape')!r}); use 'scenario' "
                              "or 'disc'", show_value=False)
    duration = data.get('duration')
    if duration is not None:
        duration = ck.number(duration, 'duration', low=0.0, strict=True)
    perfect = data.get('perfect_tracking', True)
    if not isinstance(perfect, bool):
        raise ck.fail('perfect_tracking', 'must be true or false', perfect)
    threshold = ck.number(data.get('converge_threshold', 1e-3), 'converge_threshold', low=0.0, strict=True)
    if not threshold < 1.0:
        raise ck.fail('converge_threshold', 'must be < 1 (a fraction of F(0))', threshold)
    return SweepSpec(
        name=name, scenarios=tuple(scenarios), laws=tuple(laws), profiles=tuple(profiles), sampling=sampling,
        delta_over_size=delta, spread=spread, samples=samples,
        seeds=ck.integer(data.get('seeds', 1), 'seeds', 1), seed=ck.integer(data.get('seed', 0), 'seed', 0),
        start=start, duration=duration, perfect_tracking=perfect,
        tracking_bound=ck.number(data.get('tracking_bound', 0.0), 'tracking_bound', low=0.0),
        converge_threshold=threshold, source=source)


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


# --- cases ----------------------------------------------------------------------------------------

def _sample_points(spec: SweepSpec) -> list[tuple[int, float, float]]:
    """``[(sample, delta_over_size, spread), ...]``: the grid (sample -1) or the random points."""
    if spec.sampling == 'grid':
        return [(-1, d, s) for d in spec.delta_over_size for s in spec.spread]
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(0,)))
    (d_lo, d_hi), (s_lo, s_hi) = spec.delta_over_size, spec.spread
    d = rng.uniform(d_lo, d_hi, size=spec.samples)
    s = rng.uniform(s_lo, s_hi, size=spec.samples)
    return [(k, float(d[k]), float(s[k])) for k in range(spec.samples)]


def sweep_cases(spec: SweepSpec) -> list[SweepCase]:
    """Every case of ``spec`` in case-id order (scenario, profile, law, point, seed)."""
    cases = []
    points = _sample_points(spec)
    for si, (scenario, _) in enumerate(spec.scenarios):
        for profile, _ in spec.profiles:
            for law, _ in spec.laws:
                for sample, delta, spread in points:
                    for k in range(spec.seeds):
                        key = (1, si, k) if sample < 0 else (1, si, sample, k)
                        cases.append(SweepCase(case_id=len(cases), scenario=scenario, profile=profile, law=law,
                                               delta_over_size=delta, spread=spread, sample=sample, seed_index=k,
                                               spawn_key=key))
    return cases


def target_positions(data: dict, scenario) -> np.ndarray:
    """``(m, n)`` the formation's target shape around x0(0) [m; world frame], from the scenario
    data (``formation.shape`` regular_polygon: the polygon's vertices in file order; positions:
    the targets)."""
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
    """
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


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return '' if math.isnan(value) else format(value, '.6g')
    return str(value)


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
    result = simulate(scenario, duration=spec.duration, perfect_tracking=spec.perfect_tracking)
    cert = global_keeping_certificate(start - leader0, base.formation, ranges, spec.tracking_bound)
    f = result.formation_value_reference
    row = {
        'case_id': case.case_id, 'scenario': case.scenario, 'profile': case.profile, 'law': case.law,
        'law_type': law.type, 'delta_over_size': case.delta_over_size, 'delta_m': case.delta_over_size * size,
        'spread': case.spread, 'spread_m': case.spread * size, 'sample': case.sample, 'seed_index': case.seed_index,
        'certificate_holds': cert.holds,
        'certificate_margin_m': float(cert.margin.min()) if cert.margin.size else float('inf'),
        'initial_class': GraphClass(int(result.graph_class[0])).label,
        'final_class': result.final_class.label,
        'always_global': bool(np.all(result.graph_class == int(GraphClass.GLOBAL))),
        'formation_value_start': float(f[0]), 'formation_value_end': float(f[-1]),
        'converge_time_s': converge_time(result.time, f, spec.converge_threshold),
        'start_min_distance_m': float(result.pair_distance_min[0]), 'min_distance_m': result.min_distance,
        'duration_s': float(result.time[-1]),
    }
    return {k: _fmt(row[k]) for k in COLUMNS}


def _run_case_job(spec: SweepSpec, case: SweepCase) -> dict[str, str]:   # picklable worker entry
    return run_case(spec, case)


# --- the table --------------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did.

    Attributes:
        path: the results table. rows: every row, sorted by case id.
        ran: cases simulated in this call. skipped: cases found finished in the table.
        elapsed_s: wall time of this call [s].
    """

    path: pathlib.Path
    rows: list[dict[str, str]]
    ran: int
    skipped: int
    elapsed_s: float


def read_results(path: str | os.PathLike) -> list[dict[str, str]]:
    """The complete rows of a results table (a row cut off by an interruption is left out)."""
    path = pathlib.Path(path)
    if not path.exists():
        return []
    text = path.read_text(encoding='utf-8')
    lines = text.split('\n')
    lines = lines[:-1]              # the text after the last newline: '' or a row cut off mid-write
    if not lines:
        return []
    reader = csv.reader(lines)
    header = next(reader)
    if tuple(header) != COLUMNS:
        raise SweepSpecError(f'{path}: not a sweep results table (columns {header})')
    return [dict(zip(COLUMNS, fields)) for fields in reader if len(fields) == len(COLUMNS) and fields[0].isdigit()]


def _write_table(path: pathlib.Path, rows: Sequence[dict[str, str]]) -> None:
    tmp = path.with_suffix('.csv.tmp')
    with open(tmp, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(COLUMNS)
        for row in sorted(rows, key=lambda r: int(r['case_id'])):
            writer.writerow([row[k] for k in COLUMNS])
    os.replace(tmp, path)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike,
    workers: int | None = None,
    progress: Callable[[int, int, int, float], None] | None = None,
) -> SweepReport:
    """Run every case of ``spec`` not yet in ``out_dir/results.csv``, in parallel; return the report.

    Args:
        out_dir: created if missing; holds ``results.csv`` and ``sweep_spec.json``.
        workers: processes (default: the CPUs this process may use); 1 runs in this process.
        progress: called as ``progress(done, total, skipped, elapsed_s)`` after every finished case
            (and once at the start).

    Raises:
        SweepSpecError: ``out_dir`` holds a table of a different spec.
    """
    t_start = time.monotonic()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = out / RESULTS_FILE
    stamp = out / FINGERPRINT_FILE
    fingerprint = spec.fingerprint()
    if table.exists() and stamp.exists():
        previous = json.loads(stamp.read_text()).get('fingerprint')
        if previous != fingerprint:
            raise SweepSpecError(f'{table} was written by a different sweep spec (fingerprint {previous[:12]}..., '
                                 f'this spec {fingerprint[:12]}...): use another --out or remove it')
    elif table.exists():
        raise SweepSpecError(f'{table} exists without {FINGERPRINT_FILE}: cannot tell which spec wrote it')
    stamp.write_text(json.dumps({'fingerprint': fingerprint, 'spec': spec.payload()}, indent=1, sort_keys=True) + '\n')

    cases = sweep_cases(spec)
    wanted = {c.case_id for c in cases}
    done = {int(r['case_id']): r for r in read_results(table) if int(r['case_id']) in wanted}
    _write_table(table, list(done.values()))        # drop a row cut off by an interruption
    todo = [c for c in cases if c.case_id not in done]
    skipped = len(done)
    total = len(cases)
    if progress:
        progress(skipped, total, skipped, 0.0)
    workers = _default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f'workers must be >= 1, got {workers}')

    with open(table, 'a', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream, lineterminator='\n')

        def finished(row):
            writer.writerow([row[k] for k in COLUMNS])
            stream.flush()
            done[int(row['case_id'])] = row
            if progress:
                progress(len(done), total, skipped, time.monotonic() - t_start)

        if workers == 1 or len(todo) <= 1:
            for case in todo:
                finished(run_case(spec, case))
        elif todo:
            context = multiprocessing.get_context('spawn')   # no fork of a possibly threaded parent
            with concurrent.futures.ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                                        mp_context=context) as pool:
                futures = [pool.submit(_run_case_job, spec, case) for case in todo]
                try:
                    for future in concurrent.futures.as_completed(futures):
                        finished(future.result())
                except BaseException:
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
    rows = sorted(done.values(), key=lambda r: int(r['case_id']))
    _write_table(table, rows)
    return SweepReport(path=table, rows=rows, ran=len(todo), skipped=skipped,
                       elapsed_s=time.monotonic() - t_start)


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:       # not on Linux
        return max(1, os.cpu_count() or 1)


# --- phase diagrams ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PhaseGrid:
    """One law's outcomes over the (delta / size, spread) grid of one scenario and profile.

    Attributes:
        delta_over_size: ``(nx,)`` sorted grid values [1]. spread: ``(ny,)`` sorted grid values [1].
        final_class: ``(ny, nx)`` int, the most frequent final class over the seeds (ties: the
            worse class); -1 where no case ran.
        agreement: ``(ny, nx)`` fraction of seeds in that class.
        certificate_all: ``(ny, nx)`` bool, Section 3.1's condition held for every seed.
        counts: ``(ny, nx)`` cases per cell.
    """

    delta_over_size: np.ndarray
    spread: np.ndarray
    final_class: np.ndarray
    agreement: np.ndarray
    certificate_all: np.ndarray
    counts: np.ndarray


def phase_grid(rows: Sequence[dict[str, str]], scenario: str, profile: str, law: str) -> PhaseGrid:
    """Aggregate grid-sampled rows of one (scenario, profile, law) into a :class:`PhaseGrid`."""
    sel = [r for r in rows if r['scenario'] == scenario and r['profile'] == profile and r['law'] == law]
    xs = np.array(sorted({float(r['delta_over_size']) for r in sel}))
    ys = np.array(sorted({float(r['spread']) for r in sel}))
    shape = (len(ys), len(xs))
    votes = np.zeros(shape + (len(CLASS_LABELS),), dtype=np.int64)
    cert_all = np.ones(shape, dtype=bool)
    for r in sel:
        iy = int(np.searchsorted(ys, float(r['spread'])))
        ix = int(np.searchsorted(xs, float(r['delta_over_size'])))
        votes[iy, ix, CLASS_LABELS.index(r['final_class'])] += 1
        cert_all[iy, ix] &= r['certificate_holds'] == 'true'
    counts = votes.sum(axis=2)
    # argmax over reversed classes: a tie goes to the worse (higher) class.
    worst_first = votes[:, :, ::-1]
    cls = len(CLASS_LABELS) - 1 - np.argmax(worst_first, axis=2)
    agreement = np.divide(votes.max(axis=2), counts, out=np.zeros(shape), where=counts > 0)
    return PhaseGrid(delta_over_size=xs, spread=ys, final_class=np.where(counts > 0, cls, -1),
                     agreement=agreement, certificate_all=cert_all & (counts > 0), counts=counts)


def class_counts(rows: Sequence[dict[str, str]]) -> dict[str, dict[str, int]]:
    """``{law: {final class label: cases}}`` over a table."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        per = out.setdefault(r['law'], {label: 0 for label in CLASS_LABELS})
        per[r['final_class']] += 1
    return out
