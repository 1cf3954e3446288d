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
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_core.scenario import ScenarioError, parse_law, scenario_from_dict
from formation_core.sweep_maths import START_MODES, formation_size
from formation_core.validation import Checker, FieldError, read_yaml


class SweepSpecError(FieldError):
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


def load_sweep_spec(path: str | os.PathLike) -> SweepSpec:
    """Read and validate the sweep spec YAML at ``path``; scenario files are relative to it.

    Raises:
        SweepSpecError: unreadable, not YAML, or a field invalid (file, field path, rule, value).
        ScenarioError: a base scenario is invalid.
    """
    source = os.fspath(path)
    data = read_yaml(source, 'the sweep spec', SweepSpecError)
    return sweep_spec_from_dict(data, source, pathlib.Path(source).resolve().parent)


def sweep_spec_from_dict(data: Any, source: str = '<dict>', base_dir: str | os.PathLike | None = None) -> SweepSpec:
    """Validate a parsed sweep spec. ``scenarios`` entries are file names (relative to ``base_dir``)
    or scenario mappings written inline. The checks are :class:`formation_core.validation.Checker`'s,
    the scenario file's own checker."""
    ck = Checker(source, SweepSpecError)
    ck.mapping(data, '', _TOP_REQUIRED, _TOP_OPTIONAL)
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
                value = read_yaml(file, 'the scenario file', ScenarioError)
            except ScenarioError as exc:
                if isinstance(exc.__cause__, OSError):   # named as the spec's field; any other: the file's error
                    raise ck.fail(path, f'cannot read scenario file {str(file)!r}: '
                                  f'{exc.__cause__.strerror or exc.__cause__}', show_value=False) from exc
                raise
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
            profiles.append((str(key), ck.numbers(value, path, ck.positive, count=counts.pop())))
        else:
            if ck.positive(value, path) != 1.0:
                raise ck.fail(path, 'must be 1.0 (uniform) or a list of per-robot factors', value)
            profiles.append((str(key), None))

    sampling = data.get('sampling', 'grid')
    if sampling not in ('grid', 'random'):
        raise ck.fail('sampling', "must be 'grid' or 'random'", sampling)
    if sampling == 'grid':
        delta = ck.numbers(data['delta_over_size'], 'delta_over_size', ck.positive)
        spread = ck.numbers(data['spread'], 'spread', ck.non_negative)
        for axis, values in (('delta_over_size', delta), ('spread', spread)):
            if len(set(values)) != len(values):
                raise ck.fail(axis, 'must not repeat a value', list(values))
        samples = 0
        if 'samples' in data:
            raise ck.fail('samples', "is only for sampling: random", show_value=False)
    else:
        delta = ck.numbers(data['delta_over_size'], 'delta_over_size', ck.positive, count=2)
        spread = ck.numbers(data['spread'], 'spread', ck.non_negative, count=2)
        for axis, (lo, hi) in (('delta_over_size', delta), ('spread', spread)):
            if not lo <= hi:
                raise ck.fail(axis, 'must be [low, high] with low <= high for sampling: random', [lo, hi])
        if 'samples' not in data:
            raise ck.fail('samples', 'required field missing for sampling: random', show_value=False)
        samples = ck.integer(data['samples'], 'samples', 1)
    start = ck.choice(data.get('start', 'target'), 'start', START_MODES)
    if start == 'target':
        for key, value in scenarios:
            if value['formation'].get('shape') not in ('regular_polygon', 'positions'):
                raise ck.fail('start', f"'target' needs every scenario's formation.shape to be regular_polygon or "
                              f"positions (scenarios.{key} has {value['formation'].get('shape')!r}); use 'scenario' "
                              "or 'disc'", show_value=False)
    duration = data.get('duration')
    if duration is not None:
        duration = ck.positive(duration, 'duration')
    perfect = data.get('perfect_tracking', True)
    if not isinstance(perfect, bool):
        raise ck.fail('perfect_tracking', 'must be true or false', perfect)
    threshold = ck.positive(data.get('converge_threshold', 1e-3), 'converge_threshold')
    if not threshold < 1.0:
        raise ck.fail('converge_threshold', 'must be < 1 (a fraction of F(0))', threshold)
    return SweepSpec(
        name=name, scenarios=tuple(scenarios), laws=tuple(laws), profiles=tuple(profiles), sampling=sampling,
        delta_over_size=delta, spread=spread, samples=samples,
        seeds=ck.integer(data.get('seeds', 1), 'seeds', 1), seed=ck.integer(data.get('seed', 0), 'seed', 0),
        start=start, duration=duration, perfect_tracking=perfect,
        tracking_bound=ck.non_negative(data.get('tracking_bound', 0.0), 'tracking_bound'),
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
