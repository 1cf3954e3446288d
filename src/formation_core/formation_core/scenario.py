"""Validated scenarios: the frozen configuration every node, the runner and the batch simulator share.

A scenario is loaded from YAML by :func:`load_scenario` (schema in ``config/README.md``); every
field is validated there and an invalid one raises :class:`ScenarioError` naming the field, the
value and the rule, before anything starts. Robots carry integer ids (``/robot_<id>``); the maths
addresses them by index (the order of ``robots`` in the file).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import defaults as D
from .defaults import DEFAULT_LOOK_AHEAD, DEFAULT_MAX_ACCEL, DEFAULT_MAX_TURN_RATE
from .formation import Formation, all_pairs, formation_from_positions, regular_polygon, ring_pairs
from .models import (GRADIENT_LAW, IDEAL_SENSING, LAW_TYPES, MODEL_OPTIONAL, MODEL_TYPES, PERFECT_MODEL,
                     POTENTIAL_FIELDS, SENSING_FIELDS, CoordinationLaw, RobotModel, Sensing, validate_robot_model,
                     validate_sensing, validate_social_potential)
from .paths import Circle, Path, Polyline, Sinusoid, StraightLine
from .safety import SafetyBarrier, safety_problem
from .validation import (MAX_COORDINATE_M, MAX_DURATION_S, MAX_GAIN, MAX_HEADING_RAD, MAX_LENGTH_M, MAX_NAME_LENGTH,
                         MAX_PATH_PARAMETER, MAX_RATE_HZ, MAX_ROBOTS, MAX_SPEED_MPS, MAX_STALE_TIMEOUT_S,
                         MIN_PATH_SPEED, MIN_RATE_HZ, Checker, FieldError, read_yaml, show)
from .world import WorldSpec, validate_world

# Re-exported: the robot's models, laws and sensing (formation_core.models), the bounds
# (formation_core.validation) and the defaults (formation_core.defaults) a scenario is checked with.
__all__ = ['DEFAULT_LOOK_AHEAD', 'DEFAULT_MAX_ACCEL', 'DEFAULT_MAX_TURN_RATE', 'CoordinationLaw', 'GRADIENT_LAW',
           'IDEAL_SENSING', 'LAW_TYPES', 'LeaderSpec', 'MAX_DURATION_S', 'MAX_GAIN', 'MAX_ROBOTS', 'MODEL_TYPES',
           'PERFECT_MODEL', 'Rates', 'RobotModel', 'RobotSpec', 'Scenario', 'ScenarioError', 'Sensing',
           'load_scenario', 'parse_law', 'scenario_from_dict']


class ScenarioError(FieldError):
    """An invalid scenario field; the message names the file, the field, the value and the rule."""


@dataclass(frozen=True, eq=False)
class RobotSpec:
    """One robot.

    Attributes:
        id: robot id >= 0 (namespace ``/robot_<id>``).
        initial_position: ``(n,)`` x_i(0) [m; world frame].
        sensing_range: delta_i > 0 [m].
        alpha: alpha_i > 0 of eq. (7) [1/m].
        law: this robot's coordination law if it overrides the scenario's (``robots[k].law``), else None.
        robot_model: this robot's model if it overrides the scenario's (``robots[k].robot_model``), else None.
        initial_heading: theta_i(0) [rad; world frame, about z] if given (``robots[k].initial_heading``),
            else None (:attr:`Scenario.initial_headings` gives the default).
    """

    id: int
    initial_position: np.ndarray
    sensing_range: float
    alpha: float
    law: CoordinationLaw | None = None
    robot_model: RobotModel | None = None
    initial_heading: float | None = None


@dataclass(frozen=True, eq=False)
class LeaderSpec:
    """The virtual leader: path p0, s0(0), and the gains of eq. (9).

    Attributes:
        path: the path p0 (see :mod:`formation_core.paths`).
        s0_initial: s0(0).
        c0: speed along the path when rho_a = 0 [m/s], > 0.
        alpha0: slow-down gain of eq. (9) [1/m], > 0.
    """

    path: Path
    s0_initial: float
    c0: float
    alpha0: float


@dataclass(frozen=True, eq=False)
class Rates:
    """Rates of the graph's periodic work [Hz]; the batch simulator steps at ``control_hz``."""

    control_hz: float
    leader_hz: float
    sensor_hz: float
    monitor_hz: float


@dataclass(frozen=True, eq=False)
class Scenario:
    """A whole validated scenario.

    Attributes:
        name: short name (used for run folders).
        dimension: n, 2 or 3.
        robots: the robots, in index order.
        formation: the formation over robot indices.
        leader: the virtual leader.
        c: c of eq. (7) [1/s], > 0.
        robot_model: tracking model.
        rates: graph rates.
        duration: run length [s].
        stale_timeout: inputs older than this are stale [s].
        law: the coordination law of every robot without its own (``law``; default gradient).
        sensing: the sensor simulator's imperfections and seed (``sensing``; default ideal).
        safety: the collision barrier (``safety: {radius, gain}``, :mod:`formation_core.safety`);
            None: off.
        world: the physics world the robots' bodies live in (``world``, :mod:`formation_core.world`);
            None: each robot is its own kinematic plant.
    """

    name: str
    dimension: int
    robots: tuple[RobotSpec, ...]
    formation: Formation
    leader: LeaderSpec
    c: float
    robot_model: RobotModel
    rates: Rates
    duration: float
    stale_timeout: float
    law: CoordinationLaw = GRADIENT_LAW
    sensing: Sensing = IDEAL_SENSING
    safety: SafetyBarrier | None = None
    world: WorldSpec | None = None

    @property
    def size(self) -> int:
        """Number of robots m."""
        return len(self.robots)

    @property
    def ids(self) -> np.ndarray:
        """``(m,)`` robot ids in index order."""
        return np.array([r.id for r in self.robots], dtype=np.int64)

    @property
    def initial_positions(self) -> np.ndarray:
        """``(m, n)`` x_i(0) [m; world frame]."""
        return np.array([r.initial_position for r in self.robots], dtype=float)

    @property
    def sensing_ranges(self) -> np.ndarray:
        """``(m,)`` delta_i [m]."""
        return np.array([r.sensing_range for r in self.robots], dtype=float)

    @property
    def alphas(self) -> np.ndarray:
        """``(m,)`` alpha_i [1/m]."""
        return np.array([r.alpha for r in self.robots], dtype=float)

    @property
    def robot_laws(self) -> tuple[CoordinationLaw, ...]:
        """``(m,)`` each robot's coordination law: its own ``robots[k].law``, else the scenario's."""
        return tuple(self.law if r.law is None else r.law for r in self.robots)

    @property
    def robot_models(self) -> tuple[RobotModel, ...]:
        """``(m,)`` each robot's model: its own ``robots[k].robot_model``, else the scenario's."""
        return tuple(self.robot_model if r.robot_model is None else r.robot_model for r in self.robots)

    @property
    def initial_headings(self) -> np.ndarray:
        """``(m,)`` theta_i(0) [rad; world frame, about z]: ``robots[k].initial_heading``, else the
        direction of the leader's path at s0(0) (the xy part of p0'(s0(0))), else 0."""
        tangent = np.asarray(self.leader.path.derivative(self.leader.s0_initial), dtype=float)[:2]
        default = float(np.arctan2(tangent[1], tangent[0])) if np.linalg.norm(tangent) > 0 else 0.0
        return np.array([default if r.initial_heading is None else r.initial_heading for r in self.robots],
                        dtype=float)

    def index_of(self, robot_id: int) -> int:
        """Index of robot ``robot_id``; :class:`ScenarioError` if unknown."""
        for k, r in enumerate(self.robots):
            if r.id == robot_id:
                return k
        raise ScenarioError(f'robot id {robot_id} is not in the scenario (ids: {self.ids.tolist()})')

    def initial_leader_position(self) -> np.ndarray:
        """x0(0) = p0(s0(0)) ``(n,)`` [m; world frame]."""
        return self.leader.path.position(self.leader.s0_initial)


# --------------------------------------------------------------------------------------------
# Loading and validation. Every check raises ScenarioError('<source>: <field path>: <rule>, got
# <value>'); field paths read like ``robots[2].sensing_range`` or ``formation.pairs[1].between``.
# --------------------------------------------------------------------------------------------

_NAME_PATTERN = re.compile(r'[A-Za-z0-9][A-Za-z0-9_.-]*')
_PATH_TYPES = ('straight_line', 'circle', 'sinusoid', 'polyline')
_SHAPES = ('regular_polygon', 'positions', 'pairs')


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate the scenario YAML file at ``path`` (schema: ``config/README.md``).

    Raises:
        ScenarioError: the file cannot be read, is not YAML, or a field is invalid; the message
            names the file, the field path (e.g. ``robots[2].sensing_range``), the value and the rule.
    """
    source = os.fspath(path)
    return scenario_from_dict(read_yaml(source, 'the scenario file', ScenarioError), source)


def scenario_from_dict(data: dict, source: str = '<dict>') -> Scenario:
    """Validate a parsed scenario (as ``yaml.safe_load`` returns it) into a :class:`Scenario`.

    ``data`` is not mutated. Robot ids map to indices by their order in ``robots``; ints are
    accepted where floats are expected. ``source`` prefixes every error message.

    Raises:
        ScenarioError: naming the field path, the offending value and the rule.
    """
    ck = Checker(source, ScenarioError)
    top = ck.mapping(data, '', ('name', 'dimension', 'duration', 'robots', 'formation', 'leader', 'reference',
                                'robot_model', 'rates'), ('stale_timeout', 'law', 'sensing', 'safety', 'world'))
    name = top['name']
    if not isinstance(name, str) or not _NAME_PATTERN.fullmatch(name):
        raise ck.fail('name', 'must be a non-empty string of letters, digits, "_", "." or "-" '
                      '(it names run folders)', name)
    if len(name) > MAX_NAME_LENGTH:
        raise ck.fail('name', f'must be at most {MAX_NAME_LENGTH} characters (it names run folders), got '
                      f'{len(name)}', show_value=False)
    dimension = top['dimension']
    if isinstance(dimension, bool) or dimension not in (2, 3) or not isinstance(dimension, int):
        raise ck.fail('dimension', 'must be the integer 2 or 3', dimension)
    duration = ck.bounded(ck.positive(top['duration'], 'duration'), top['duration'], 'duration', None,
                          MAX_DURATION_S, 's')

    rates = _rates(ck, top['rates'])
    raw_timeout = top.get('stale_timeout', D.DEFAULT_STALE_TIMEOUT)
    stale_timeout = ck.bounded(ck.positive(raw_timeout, 'stale_timeout'), raw_timeout, 'stale_timeout', None,
                               MAX_STALE_TIMEOUT_S, 's')
    slowest_input = max(1.0 / rates.sensor_hz, 1.0 / rates.leader_hz)
    if stale_timeout <= slowest_input:
        raise ck.fail('stale_timeout', f'must be longer than the slowest input period '
                      f'max(1 / rates.sensor_hz, 1 / rates.leader_hz) = {slowest_input:g} s', stale_timeout)

    robots = _robots(ck, top['robots'], dimension, rates)
    index = {r.id: k for k, r in enumerate(robots)}
    formation = _formation(ck, top['formation'], index, dimension)
    leader = _leader(ck, top['leader'], dimension)
    reference = ck.mapping(top['reference'], 'reference', ('c',))
    c = ck.gain(reference['c'], 'reference.c', '1/s')
    robot_model = _robot_model(ck, top['robot_model'], 'robot_model', rates, dimension)
    law = parse_law(top['law'], 'law', source) if 'law' in top else GRADIENT_LAW
    sensing = _sensing(ck, top['sensing'], max(r.sensing_range for r in robots)) if 'sensing' in top else IDEAL_SENSING
    models = tuple(robot_model if r.robot_model is None else r.robot_model for r in robots)
    safety = _safety(ck, top['safety'], rates, robots, models) if 'safety' in top else None
    world = None
    if 'world' in top:
        world = validate_world(top['world'], control_hz=rates.control_hz, robot_ids=[r.id for r in robots],
                               models={r.id: model.type for r, model in zip(robots, models)}, dimension=dimension,
                               ck=ck, path='world')
    return Scenario(name=name, dimension=dimension, robots=robots, formation=formation, leader=leader, c=c,
                    robot_model=robot_model, rates=rates, duration=duration, stale_timeout=stale_timeout, law=law,
                    sensing=sensing, safety=safety, world=world)


def _rates(ck: Checker, value: Any) -> Rates:
    fields = ('control_hz', 'leader_hz', 'sensor_hz', 'monitor_hz')
    raw = ck.mapping(value, 'rates', fields)
    return Rates(**{f: ck.bounded(ck.positive(raw[f], f'rates.{f}'), raw[f], f'rates.{f}', MIN_RATE_HZ, MAX_RATE_HZ,
                                  'Hz') for f in fields})


def _robots(ck: Checker, value: Any, dimension: int, rates: Rates) -> tuple[RobotSpec, ...]:
    if not isinstance(value, list) or not value:
        raise ck.fail('robots', 'must be a non-empty list of robots (at least 1 robot)', value)
    if len(value) > MAX_ROBOTS:
        raise ck.fail('robots', f'must list at most {MAX_ROBOTS} robots, got {len(value)}', show_value=False)
    robots: list[RobotSpec] = []
    first_seen: dict[int, int] = {}
    for k, item in enumerate(value):
        path = f'robots[{k}]'
        raw = ck.mapping(item, path, ('id', 'initial_position', 'sensing_range'),
                         ('alpha', 'law', 'robot_model', 'initial_heading'))
        robot_id = ck.robot_id(raw['id'], f'{path}.id')
        if robot_id in first_seen:
            raise ck.fail(f'{path}.id', f'duplicate robot id {robot_id} (also robots[{first_seen[robot_id]}].id); '
                          'ids must be unique', show_value=False)
        first_seen[robot_id] = k
        robots.append(RobotSpec(
            id=robot_id,
            initial_position=ck.vector(raw['initial_position'], f'{path}.initial_position', dimension),
            sensing_range=ck.length(raw['sensing_range'], f'{path}.sensing_range'),
            alpha=ck.gain(raw.get('alpha', D.DEFAULT_ALPHA), f'{path}.alpha', '1/m'),
            law=parse_law(raw['law'], f'{path}.law', ck.source) if 'law' in raw else None,
            robot_model=(_robot_model(ck, raw['robot_model'], f'{path}.robot_model', rates, dimension)
                         if 'robot_model' in raw else None),
            initial_heading=(ck.bounded(ck.number(raw['initial_heading'], f'{path}.initial_heading'),
                                        raw['initial_heading'], f'{path}.initial_heading', high=MAX_HEADING_RAD,
                                        unit='rad', magnitude=True)
                             if 'initial_heading' in raw else None),
        ))
    return tuple(robots)


def parse_law(value: Any, path: str = 'law', source: str = '<dict>') -> CoordinationLaw:
    """Validate a law section (``{type: gradient}`` or ``{type: social_potential, spacing, ...}``).

    ``path`` names the section in error messages (``law``, ``robots[2].law``); the sweep spec
    uses the same parser for its ``laws``. The rules are
    :func:`formation_core.models.validate_social_potential`'s.

    Raises:
        ScenarioError: naming ``source``, the field path, the rule and the value.
    """
    ck = Checker(source, ScenarioError)
    kind = _section_type(ck, value, path, LAW_TYPES)
    if kind == 'gradient':
        ck.mapping(value, path, ('type',))
        return GRADIENT_LAW
    raw = ck.mapping(value, path, ('type', 'spacing'), POTENTIAL_FIELDS[1:])
    try:
        potential = validate_social_potential(**{k: raw[k] for k in POTENTIAL_FIELDS if k in raw})
    except FieldError as exc:
        raise ck.within(path, exc) from None
    return CoordinationLaw('social_potential', potential)


def _section_type(ck: Checker, value: Any, path: str, types: tuple[str, ...]) -> str:
    """The ``type`` of a section (a law, a robot model, a path) that must be a mapping with one."""
    if not isinstance(value, dict):
        raise ck.fail(path, 'must be a mapping with a type', value)
    if 'type' not in value:
        raise ck.fail(f'{path}.type', 'required field missing', show_value=False)
    return ck.choice(value['type'], f'{path}.type', types)


def _id_pairs(ck: Checker, value: Any, path: str, index: dict[int, int]) -> np.ndarray | str:
    """``'all'``, ``'ring'`` or a ``(P, 2)`` array of robot *indices* from ``[[id, id], ...]``."""
    if isinstance(value, str):
        if value in ('all', 'ring'):
            return value
        raise ck.fail(path, "must be 'all', 'ring' or a list of [id, id] pairs", value)
    if not isinstance(value, list) or not value:
        raise ck.fail(path, "must be 'all', 'ring' or a non-empty list of [id, id] pairs", value)
    pairs = [_one_pair(ck, p, f'{path}[{k}]', index) for k, p in enumerate(value)]
    _check_unique_pairs(ck, pairs, lambda k: f'{path}[{k}]')
    return np.array(pairs, dtype=np.int64)


def _one_pair(ck: Checker, value: Any, path: str, index: dict[int, int]) -> tuple[int, int]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ck.fail(path, 'must be a pair [id, id] of robot ids', value)
    a = ck.robot_id(value[0], f'{path}[0]', index)
    b = ck.robot_id(value[1], f'{path}[1]', index)
    if a == b:
        raise ck.fail(path, 'must join two different robots', value)
    return index[a], index[b]


def _check_unique_pairs(ck: Checker, pairs: list[tuple[int, int]], where) -> None:
    seen: dict[tuple[int, int], int] = {}
    for k, (i, j) in enumerate(pairs):
        key = (min(i, j), max(i, j))
        if key in seen:
            raise ck.fail(where(k), f'repeats the pair of {where(seen[key])} (each unordered pair at most once)',
                          show_value=False)
        seen[key] = k


def _formation(ck: Checker, value: Any, index: dict[int, int], dimension: int) -> Formation:
    if not isinstance(value, dict):
        raise ck.fail('formation', 'must be a mapping', value)
    shape = value.get('shape')
    if shape not in _SHAPES:
        if 'shape' not in value:
            raise ck.fail('formation.shape', 'required field missing', show_value=False)
        raise ck.fail('formation.shape', f'must be one of {", ".join(_SHAPES)}', shape)
    m = len(index)
    if shape == 'pairs':
        return _explicit_pairs(ck, value, index)
    common = ('pairs', 'weight', 'leader_weight')
    if shape == 'regular_polygon':
        raw = ck.mapping(value, 'formation', ('shape', 'side'), common)
        side = ck.length(raw['side'], 'formation.side')
        if m < 2:
            raise ck.fail('formation.shape', f'regular_polygon needs at least 2 robots, the scenario has {m}',
                          show_value=False)
    else:
        raw = ck.mapping(value, 'formation', ('shape', 'targets'), common)
        targets = _targets(ck, raw['targets'], index, dimension)
    pairs = _id_pairs(ck, raw.get('pairs', 'all'), 'formation.pairs', index)
    if isinstance(pairs, str) and pairs == 'ring' and m < 3:
        raise ck.fail('formation.pairs', f"'ring' needs at least 3 robots, the scenario has {m}", show_value=False)
    weight = ck.gain(raw.get('weight', 1.0), 'formation.weight', zero=True)
    leader_weight = ck.gain(raw.get('leader_weight', 0.0), 'formation.leader_weight', zero=True)
    try:
        if shape == 'regular_polygon':
            return regular_polygon(m, side, pairs, weight, leader_weight, dimension)
        if isinstance(pairs, str):
            pairs = all_pairs(m) if pairs == 'all' else ring_pairs(m)
        return formation_from_positions(targets, pairs, weight, leader_weight)
    except ValueError as exc:
        raise ck.fail('formation', str(exc), show_value=False) from exc


def _targets(ck: Checker, value: Any, index: dict[int, int], dimension: int) -> np.ndarray:
    if not isinstance(value, dict):
        raise ck.fail('formation.targets', 'must be a mapping {robot id: position}', value)
    for key in value:
        ck.robot_id(key, f'formation.targets[{key!r}]', index)
    missing = [robot_id for robot_id in index if robot_id not in value]
    if missing:
        raise ck.fail('formation.targets', f'must give a target for every robot, missing ids {missing}',
                      show_value=False)
    targets = np.zeros((len(index), dimension))
    for robot_id, k in index.items():
        targets[k] = ck.vector(value[robot_id], f'formation.targets[{robot_id}]', dimension)
    return targets


def _explicit_pairs(ck: Checker, value: dict, index: dict[int, int]) -> Formation:
    raw = ck.mapping(value, 'formation', ('shape', 'pairs'), ('leader_terms',))
    items = raw['pairs']
    if not isinstance(items, list):
        raise ck.fail('formation.pairs', 'must be a list of {between: [id, id], distance, weight} terms', items)
    pairs, weights, distances = [], [], []
    for k, item in enumerate(items):
        path = f'formation.pairs[{k}]'
        term = ck.mapping(item, path, ('between', 'distance'), ('weight',))
        pairs.append(_one_pair(ck, term['between'], f'{path}.between', index))
        distances.append(ck.length(term['distance'], f'{path}.distance'))
        weights.append(ck.gain(term.get('weight', 1.0), f'{path}.weight', zero=True))
    _check_unique_pairs(ck, pairs, lambda k: f'formation.pairs[{k}].between')
    m = len(index)
    leader_weights, leader_distances = np.zeros(m), np.zeros(m)
    terms = raw.get('leader_terms', [])
    if not isinstance(terms, list):
        raise ck.fail('formation.leader_terms', 'must be a list of {robot: id, distance, weight} terms', terms)
    first_seen: dict[int, int] = {}
    for k, item in enumerate(terms):
        path = f'formation.leader_terms[{k}]'
        term = ck.mapping(item, path, ('robot', 'distance'), ('weight',))
        robot_id = ck.robot_id(term['robot'], f'{path}.robot', index)
        if robot_id in first_seen:
            raise ck.fail(f'{path}.robot', f'repeats robot {robot_id} of formation.leader_terms'
                          f'[{first_seen[robot_id]}] (one leader term per robot)', show_value=False)
        first_seen[robot_id] = k
        leader_distances[index[robot_id]] = ck.bounded(ck.non_negative(term['distance'], f'{path}.distance'),
                                                       term['distance'], f'{path}.distance', None, MAX_LENGTH_M, 'm')
        leader_weights[index[robot_id]] = ck.gain(term.get('weight', 1.0), f'{path}.weight', zero=True)
    try:
        return Formation(pairs=np.array(pairs, dtype=np.int64).reshape(-1, 2), weights=np.array(weights),
                         distances=np.array(distances), leader_weights=leader_weights,
                         leader_distances=leader_distances)
    except ValueError as exc:
        raise ck.fail('formation', str(exc), show_value=False) from exc


def _leader(ck: Checker, value: Any, dimension: int) -> LeaderSpec:
    raw = ck.mapping(value, 'leader', ('path', 'c0'), ('s0_initial', 'alpha0'))
    path = _path(ck, raw['path'], dimension)
    s0 = ck.bounded(ck.number(raw.get('s0_initial', 0.0), 'leader.s0_initial'), raw.get('s0_initial'),
                    'leader.s0_initial', high=MAX_PATH_PARAMETER, magnitude=True)
    start = np.asarray(path.position(s0), dtype=float)
    if not np.max(np.abs(start)) <= MAX_COORDINATE_M:
        raise ck.fail('leader.s0_initial', f'puts the leader at p0(s0_initial) = {show(start.tolist())} m: every '
                      f'|coordinate| must be <= {MAX_COORDINATE_M:g} m (bound on what is physically meaningful)',
                      raw.get('s0_initial'))
    return LeaderSpec(
        path=path,
        s0_initial=s0,
        c0=ck.bounded(ck.positive(raw['c0'], 'leader.c0'), raw['c0'], 'leader.c0', None, MAX_SPEED_MPS, 'm/s'),
        alpha0=ck.gain(raw.get('alpha0', 1.0), 'leader.alpha0', '1/m'),
    )


def _path(ck: Checker, value: Any, dimension: int) -> Path:
    p = 'leader.path'
    kind = _section_type(ck, value, p, _PATH_TYPES)
    try:
        if kind == 'straight_line':
            raw = ck.mapping(value, p, ('type', 'start', 'direction'))
            direction = ck.vector(raw['direction'], f'{p}.direction', dimension, MAX_LENGTH_M)
            if not np.linalg.norm(direction) > 0:
                raise ck.fail(f'{p}.direction', "must be non-zero (|p0'| != 0)", raw['direction'])
            if not np.linalg.norm(direction) >= MIN_PATH_SPEED:
                raise ck.fail(f'{p}.direction', f"must have a norm >= {MIN_PATH_SPEED:g} (|p0'|: the leader's s0 "
                              "runs at c0 / |p0'|; bound on what is physically meaningful)", raw['direction'])
            return StraightLine(start=ck.vector(raw['start'], f'{p}.start', dimension), direction=direction)
        if kind == 'circle':
            raw = ck.mapping(value, p, ('type', 'center', 'radius'))
            return Circle(center=ck.vector(raw['center'], f'{p}.center', dimension),
                          radius=ck.length(raw['radius'], f'{p}.radius'))
        if kind == 'sinusoid':
            raw = ck.mapping(value, p, ('type', 'origin', 'amplitude', 'period'))
            return Sinusoid(origin=ck.vector(raw['origin'], f'{p}.origin', dimension),
                            amplitude=ck.bounded(ck.number(raw['amplitude'], f'{p}.amplitude'), raw['amplitude'],
                                                 f'{p}.amplitude', high=MAX_LENGTH_M, unit='m', magnitude=True),
                            period=ck.length(raw['period'], f'{p}.period'))
        raw = ck.mapping(value, p, ('type', 'waypoints'))
        points = raw['waypoints']
        if not isinstance(points, list) or len(points) < 2:
            raise ck.fail(f'{p}.waypoints', 'must be a list of at least 2 points', points)
        waypoints = np.array([ck.vector(w, f'{p}.waypoints[{k}]', dimension) for k, w in enumerate(points)])
        return Polyline(waypoints=waypoints)
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ck.fail(p, str(exc), show_value=False) from exc


def _robot_model(ck: Checker, value: Any, path: str, rates: Rates, dimension: int) -> RobotModel:
    """A ``robot_model`` section at ``path`` (``robot_model`` or ``robots[k].robot_model``); the rules
    are :func:`formation_core.models.validate_robot_model`'s."""
    kind = _section_type(ck, value, path, MODEL_TYPES)
    if kind == 'perfect':   # the gains are unused; checked only if given
        raw = ck.mapping(value, path, ('type',), ('tracking_gain', 'max_speed'))
    else:
        raw = ck.mapping(value, path, ('type', 'tracking_gain', 'max_speed'), MODEL_OPTIONAL[kind])
    for name in ('tracking_gain', 'damping'):   # null is a wrong value, not "take the default"
        if name in raw and raw[name] is None:
            ck.gain(None, f'{path}.{name}')
    try:
        return validate_robot_model(**raw, control_hz=rates.control_hz, dimension=dimension,
                                    rate_name='rates.control_hz')
    except FieldError as exc:
        raise ck.within(path, exc) from None


def _safety(ck: Checker, value: Any, rates: Rates, robots: tuple[RobotSpec, ...],
            models: tuple[RobotModel, ...]) -> SafetyBarrier:
    """The ``safety`` section: ``radius`` D [m] and ``gain`` gamma [1/s]; the rules are
    :func:`formation_core.safety.safety_problem`'s."""
    raw = ck.mapping(value, 'safety', ('radius', 'gain'))
    problem = safety_problem(raw['radius'], raw['gain'], rates.control_hz,
                             {r.id: (model.type, model.max_speed, model.max_accel) for r, model in zip(robots, models)})
    if problem is not None:
        field, rule, shown = problem
        raise ck.fail(f'safety.{field}' if field else 'safety', rule, shown, show_value=bool(field))
    return SafetyBarrier(float(raw['radius']), float(raw['gain']))


def _sensing(ck: Checker, value: Any, max_range: float) -> Sensing:
    """The ``sensing`` section; ``max_range`` is the largest robot sensing range [m] (noise_std's bound).
    The rules are :func:`formation_core.models.validate_sensing`'s."""
    raw = ck.mapping(value, 'sensing', (), SENSING_FIELDS)
    try:
        return validate_sensing(**raw, max_range=max_range)
    except FieldError as exc:
        raise ck.within('sensing', exc) from None
