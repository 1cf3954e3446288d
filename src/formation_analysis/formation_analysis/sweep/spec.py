"""Sweep specs: validation (:func:`load_sweep_spec`) and the cases they enumerate (:func:`sweep_cases`).

A sweep spec (YAML, schema in ``config/README.md``) names base scenarios (formation, leader,
rates, robot model), coordination laws, and the axes: the sensing range as a multiple of the
formation's size (uniform, or scaled per robot by a range profile), the initial spread, and
seeds. Every combination is a *case*.

Determinism. Case ids follow the enumeration order (scenario, profile, law, delta, spread, seed;
random sampling: scenario, profile, law, sample, seed). A case's start is drawn from
``np.random.SeedSequence(seed, spawn_key=...)`` keyed by the scenario and seed index (and sample
index), not by the law, delta or spread: every law and range sees the same starts, and a larger
spread scales the same noise. The spec's fingerprint (SHA-256 of its resolved content, base
scenarios included) names the table it writes: a different spec is refused rather than mixed in.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from formation_core.scenario import ScenarioError, parse_law, scenario_from_dict
from formation_core.sweep_maths import START_MODES, formation_size


class SweepSpecError(ValueError):
    """An invalid sweep spec field; the message names the file, the field path, the rule and the value."""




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

    def sections(self, value: Any, path: str, what: str) -> dict:
        """``value`` if it is a non-empty mapping ``{name: what}``, else a SweepSpecError naming ``path``."""
        if not isinstance(value, dict) or not value:
            raise self.fail(path, f'must be a non-empty mapping {{name: {what}}}', value)
        return value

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
    scenarios = []
    for key, value in ck.sections(data['scenarios'], 'scenarios', 'scenario file or scenario mapping').items():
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

    laws = []
    for key, value in ck.sections(data['laws'], 'laws', 'law section').items():
        try:
            parse_law(value, f'laws.{key}', source)
        except ScenarioError as exc:
            raise SweepSpecError(str(exc)) from exc
        laws.append((str(key), value))

    robots = {name_: len(value.get('robots', [])) for name_, value in scenarios}
    profiles = []
    raw_profiles = data.get('profiles', {'uniform': 1.0})
    for key, value in ck.sections(raw_profiles, 'profiles', '1.0 or a list of per-robot factors').items():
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
