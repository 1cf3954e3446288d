"""Validated scenarios: the frozen configuration every node, the runner and the batch simulator share.

A scenario is loaded from YAML by :func:`load_scenario` (schema in ``config/README.md``); every
field is validated there and an invalid one raises :class:`ScenarioError` naming the field, the
value and the rule, before anything starts. Robots carry integer ids (``/robot_<id>``); the maths
addresses them by index (the order of ``robots`` in the file).
"""

from __future__ import annotations

import math
import os
import re
import reprlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from .formation import Formation, all_pairs, formation_from_positions, regular_polygon, ring_pairs
from .paths import Circle, Path, Polyline, Sinusoid, StraightLine
from .plants import DoubleIntegrator, PerfectTracking, SingleIntegrator, Unicycle, unstable_step
from .potentials import MIN_WIDTH_FRACTION, SocialPotential
from .sensor_models import SensorModel


class ScenarioError(ValueError):
    """An invalid scenario field; the message names the field, the value and the rule."""


#: The coordination laws a robot can run (``law.type``).
LAW_TYPES = ('gradient', 'social_potential')

#: The simulated robot models (``robot_model.type``), see :class:`RobotModel`.
MODEL_TYPES = ('single_integrator', 'double_integrator', 'unicycle', 'perfect')

#: Defaults of the optional robot model limits (documented in config/README.md).
DEFAULT_MAX_ACCEL = 2.0        # [m/s^2]
DEFAULT_LOOK_AHEAD = 0.2       # [m]
DEFAULT_MAX_TURN_RATE = 3.0    # [rad/s]

# Bounds on what is physically meaningful (config/README.md, "Bounds"). Beyond them a scenario
# is refused with a ScenarioError naming the field: a position of 1e308 m loads as a finite
# number and overflows to NaN within a tick, a rate of 1 MHz or a noise std far beyond the
# sensing range makes two simulated seconds take minutes. Inside them every quantity of a run
# stays many orders of magnitude below float64's range (F of eq. 1 grows as w |x|^4).
MAX_COORDINATE_M = 1e6          # |each coordinate| of a position, target or path point [m]
MAX_LENGTH_M = 1e6              # ranges, distances, sides, radii, amplitudes, periods, spacings [m]
MIN_LENGTH_M = 1e-3             # the smallest sensing range, pair distance, side, radius, period, ... [m]
MAX_PATH_PARAMETER = 1e6        # |leader.s0_initial| [path parameter]
MIN_PATH_SPEED = 1e-3           # |p0'| of a straight line (|direction|) [m per unit of s]
MAX_SPEED_MPS = 1e3             # leader.c0, max_speed [m/s]
MAX_ACCEL_MPS2 = 1e4            # max_accel [m/s^2]
MAX_TURN_RATE_RADPS = 1e3       # max_turn_rate [rad/s]
MAX_HEADING_RAD = 4.0 * math.pi  # |initial_heading| [rad]: two turns either way
MAX_GAIN = 1e6                  # weights, c, alpha, alpha0, potential gains [their units]
MIN_TAPER, MAX_TAPER = 0.01, 0.99   # the social potential's cut-off taper [1]
MIN_RATE_HZ, MAX_RATE_HZ = 0.01, 1000.0  # every rate [Hz]
MAX_DURATION_S = 86400.0        # duration [s]: one day
MAX_STALE_TIMEOUT_S = 3600.0    # stale_timeout [s]
MAX_LATENCY_S = 10.0            # sensing.latency [s]
MAX_NOISE_PER_M = 1.0           # sensing.noise_std_per_m [m/m]; noise_std is bounded by the largest range
MAX_ROBOTS = 100_000            # robots in one scenario (the batch engine runs 10^4; graphs are bounded by the runner)
MAX_ROBOT_ID = 2**32 - 1        # robot ids travel as uint32 in formation_msgs
MAX_SEED = 2**63 - 1            # sensing.seed is an int64 node parameter
MAX_NAME_LENGTH = 100           # name [characters]: it names run folders


@dataclass(frozen=True)
class CoordinationLaw:
    """How a robot moves its reference.

    Attributes:
        type: ``'gradient'`` (the paper's direct approach: descend robot i's sensed terms of F,
            :mod:`formation_core.reference`) or ``'social_potential'`` (Section 3.3's inverse
            approach: a cut-off social potential over every sensed neighbour,
            :mod:`formation_core.potentials`).
        potential: the potential's parameters (``social_potential`` only, else None).
    """

    type: str = 'gradient'
    potential: SocialPotential | None = None

    def __post_init__(self) -> None:
        if self.type not in LAW_TYPES:
            raise ValueError(f'type must be one of {", ".join(LAW_TYPES)}, got {self.type!r}')
        if (self.type == 'social_potential') != (self.potential is not None):
            raise ValueError(f'potential must be given exactly for the social_potential law (type {self.type!r})')


GRADIENT_LAW = CoordinationLaw()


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
class RobotModel:
    """How a (simulated) robot tracks its reference: the plant of :mod:`formation_core.plants`.

    Attributes:
        type: one of :data:`MODEL_TYPES`: ``'single_integrator'``, ``'double_integrator'``,
            ``'unicycle'`` (differential drive tracked through a look-ahead point, planar) or
            ``'perfect'`` (robot placed on its reference, Theorem 2.1).
        tracking_gain: k [1/s]: the single integrator's and the unicycle look-ahead point's gain;
            the double integrator's natural frequency (position gain k_p = k^2 [1/s^2]).
        max_speed: speed limit [m/s].
        damping: the double integrator's velocity gain k_d [1/s]; None: 2 k (critical damping).
        max_accel: acceleration limit [m/s^2] (double integrator; the unicycle's forward speed rate).
        look_ahead: the unicycle's look-ahead distance L [m] (its rho settles near L, Corollary 2.1).
        max_turn_rate: the unicycle's yaw rate limit [rad/s].
    """

    type: str
    tracking_gain: float
    max_speed: float
    damping: float | None = None
    max_accel: float = DEFAULT_MAX_ACCEL
    look_ahead: float = DEFAULT_LOOK_AHEAD
    max_turn_rate: float = DEFAULT_MAX_TURN_RATE

    def __post_init__(self) -> None:
        if self.type not in MODEL_TYPES:
            raise ValueError(f'type must be one of {", ".join(MODEL_TYPES)}, got {self.type!r}')
        if self.damping is None:
            object.__setattr__(self, 'damping', 2.0 * float(self.tracking_gain))

    @property
    def key(self) -> tuple:
        """The fields that define the plant: robots with equal keys step together (vectorised)."""
        if self.type == 'perfect':
            return ('perfect',)
        return (self.type, self.tracking_gain, self.max_speed, self.damping, self.max_accel, self.look_ahead,
                self.max_turn_rate)

    def plant(self):
        """The plant object of :mod:`formation_core.plants` for this model."""
        if self.type == 'perfect':
            return PerfectTracking()
        if self.type == 'double_integrator':
            return DoubleIntegrator(gain=self.tracking_gain**2, damping=self.damping, max_speed=self.max_speed,
                                    max_accel=self.max_accel)
        if self.type == 'unicycle':
            return Unicycle(look_ahead=self.look_ahead, gain=self.tracking_gain, max_speed=self.max_speed,
                            max_accel=self.max_accel, max_turn_rate=self.max_turn_rate)
        return SingleIntegrator(gain=self.tracking_gain, max_speed=self.max_speed)


PERFECT_MODEL = RobotModel('perfect', 1.0, 1.0)


@dataclass(frozen=True, eq=False)
class Sensing:
    """The sensor simulator's imperfections and its seed (``sensing``; default: the ideal threshold).

    Attributes:
        model: the :class:`formation_core.sensor_models.SensorModel` (noise, detection, field of
            view, latency).
        seed: seed of ``np.random.default_rng`` for the noise and detection draws, >= 0.
    """

    model: SensorModel = SensorModel()
    seed: int = 0


IDEAL_SENSING = Sensing()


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


class _UniqueKeyLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):   # libyaml when present: 8x faster
    """``yaml.SafeLoader`` that rejects a mapping key given twice (plain YAML keeps the last one)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # unhashable key: construct_mapping reports it
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    'while constructing a mapping', node.start_mark, f'found duplicate key {key!r}',
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_SHOW = reprlib.Repr()
_SHOW.maxlevel, _SHOW.maxlist, _SHOW.maxtuple, _SHOW.maxdict = 3, 8, 8, 8
_SHOW.maxstring, _SHOW.maxother, _SHOW.maxlong = 80, 80, 40


def _show(value: Any) -> str:
    """``repr(value)``, shortened: a message stays one readable line whatever a file holds
    (a 10,000-deep nested list would make ``repr`` itself fail)."""
    try:
        return _SHOW.repr(value)
    except (RecursionError, ValueError):   # ValueError: an int too long to convert to str
        return f'<{type(value).__name__}>'


class _Checker:
    """Validation helpers that name ``source`` and the field path in every error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, rule: str, value: Any = None, *, show_value: bool = True) -> ScenarioError:
        got = f', got {_show(value)}' if show_value else ''
        return ScenarioError(f'{self.source}: {path}: {rule}{got}')

    def bounded(self, v: float, raw: Any, path: str, low: float | None = None, high: float | None = None,
                unit: str = '', *, magnitude: bool = False) -> float:
        """``v`` if ``low <= v <= high`` (``|v| <= high`` with ``magnitude``), else a ScenarioError
        naming the bound (see "Bounds" in config/README.md)."""
        u = f' {unit}' if unit else ''
        if magnitude and high is not None and abs(v) > high:
            raise self.fail(path, f'|value| must be <= {high:g}{u} (bound on what is physically meaningful)', raw)
        if not magnitude and high is not None and v > high:
            raise self.fail(path, f'must be <= {high:g}{u} (bound on what is physically meaningful)', raw)
        if low is not None and v < low:
            raise self.fail(path, f'must be >= {low:g}{u} (bound on what is physically meaningful)', raw)
        return v

    def length(self, value: Any, path: str) -> float:
        """A length > 0 in [MIN_LENGTH_M, MAX_LENGTH_M] [m]."""
        return self.bounded(self.positive(value, path), value, path, MIN_LENGTH_M, MAX_LENGTH_M, 'm')

    def gain(self, value: Any, path: str, unit: str = '', *, zero: bool = False) -> float:
        """A gain or weight, > 0 (>= 0 with ``zero``) and <= MAX_GAIN."""
        v = self.non_negative(value, path) if zero else self.positive(value, path)
        return self.bounded(v, value, path, None, MAX_GAIN, unit)

    def mapping(self, value: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
        """``value`` as a dict with every ``required`` key and no key outside required + optional."""
        if not isinstance(value, dict):
            raise self.fail(path or '<top level>', 'must be a mapping', value)
        unknown = [k for k in value if k not in required and k not in optional]
        if unknown:
            allowed = ', '.join(required + optional)
            if len(unknown) == 1:
                raise self.fail(_join(path, str(unknown[0])), f'unknown key (allowed here: {allowed})',
                                show_value=False)
            raise self.fail(path or '<top level>', f'unknown keys {", ".join(map(repr, unknown))} '
                            f'(allowed here: {allowed})', show_value=False)
        for key in required:
            if key not in value:
                raise self.fail(_join(path, key), 'required field missing', show_value=False)
        return value

    def number(self, value: Any, path: str) -> float:
        """A finite real number (int or float, not bool) as float."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(path, 'must be a finite number', value)
        return float(value)

    def positive(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise self.fail(path, 'must be a finite number > 0', value)
        return float(value)

    def non_negative(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise self.fail(path, 'must be a finite number >= 0', value)
        return float(value)

    def vector(self, value: Any, path: str, dimension: int, limit: float = MAX_COORDINATE_M) -> np.ndarray:
        """A read-only ``(dimension,)`` float vector of finite numbers, each ``|x| <= limit`` [m]."""
        if not isinstance(value, (list, tuple)) or len(value) != dimension:
            raise self.fail(path, f'must be a list of {dimension} numbers (dimension is {dimension})', value)
        v = np.array([self.bounded(self.number(x, f'{path}[{k}]'), x, f'{path}[{k}]', high=limit, unit='m',
                                   magnitude=True) for k, x in enumerate(value)], dtype=float)
        v.setflags(write=False)
        return v

    def robot_id(self, value: Any, path: str, known: dict[int, int] | None = None) -> int:
        """A robot id (int >= 0, not bool); with ``known`` (id -> index) it must be one of them."""
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise self.fail(path, 'must be an integer robot id >= 0', value)
        if value > MAX_ROBOT_ID:
            raise self.fail(path, f'must be <= {MAX_ROBOT_ID} (robot ids travel as uint32 in formation_msgs)', value)
        if known is not None and value not in known:
            raise self.fail(path, f'names unknown robot id {value} (ids: {sorted(known)})', show_value=False)
        return int(value)


def _join(path: str, key: str) -> str:
    return f'{path}.{key}' if path else key


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate the scenario YAML file at ``path`` (schema: ``config/README.md``).

    Raises:
        ScenarioError: the file cannot be read, is not YAML, or a field is invalid; the message
            names the file, the field path (e.g. ``robots[2].sensing_range``), the value and the rule.
    """
    source = os.fspath(path)
    try:
        with open(source, encoding='utf-8') as stream:
            data = yaml.load(stream, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except OSError as exc:
        raise ScenarioError(f'{source}: cannot read the scenario file: {exc.strerror or exc}') from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f'{source}: not a text file (not UTF-8 at byte {exc.start})') from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{source}: not valid YAML: {" ".join(str(exc).split())}') from exc
    except RecursionError as exc:
        raise ScenarioError(f'{source}: not a scenario: YAML nested too deeply to parse') from exc
    return scenario_from_dict(data, source)


def scenario_from_dict(data: dict, source: str = '<dict>') -> Scenario:
    """Validate a parsed scenario (as ``yaml.safe_load`` returns it) into a :class:`Scenario`.

    ``data`` is not mutated. Robot ids map to indices by their order in ``robots``; ints are
    accepted where floats are expected. ``source`` prefixes every error message.

    Raises:
        ScenarioError: naming the field path, the offending value and the rule.
    """
    ck = _Checker(source)
    top = ck.mapping(data, '', ('name', 'dimension', 'duration', 'robots', 'formation', 'leader', 'reference',
                                'robot_model', 'rates'), ('stale_timeout', 'law', 'sensing'))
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
    stale_timeout = ck.bounded(ck.positive(top.get('stale_timeout', 1.0), 'stale_timeout'), top.get('stale_timeout'),
                               'stale_timeout', None, MAX_STALE_TIMEOUT_S, 's')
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
    return Scenario(name=name, dimension=dimension, robots=robots, formation=formation, leader=leader, c=c,
                    robot_model=robot_model, rates=rates, duration=duration, stale_timeout=stale_timeout, law=law,
                    sensing=sensing)


def _rates(ck: _Checker, value: Any) -> Rates:
    fields = ('control_hz', 'leader_hz', 'sensor_hz', 'monitor_hz')
    raw = ck.mapping(value, 'rates', fields)
    return Rates(**{f: ck.bounded(ck.positive(raw[f], f'rates.{f}'), raw[f], f'rates.{f}', MIN_RATE_HZ, MAX_RATE_HZ,
                                  'Hz') for f in fields})


def _robots(ck: _Checker, value: Any, dimension: int, rates: Rates) -> tuple[RobotSpec, ...]:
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
            alpha=ck.gain(raw.get('alpha', 1.0), f'{path}.alpha', '1/m'),
            law=parse_law(raw['law'], f'{path}.law', ck.source) if 'law' in raw else None,
            robot_model=(_robot_model(ck, raw['robot_model'], f'{path}.robot_model', rates, dimension)
                         if 'robot_model' in raw else None),
            initial_heading=(ck.bounded(ck.number(raw['initial_heading'], f'{path}.initial_heading'),
                                        raw['initial_heading'], f'{path}.initial_heading', high=MAX_HEADING_RAD,
                                        unit='rad', magnitude=True)
                             if 'initial_heading' in raw else None),
        ))
    return tuple(robots)


_POTENTIAL_FIELDS = ('spacing', 'repulsion_width', 'gain', 'taper', 'leader_gain')


def parse_law(value: Any, path: str = 'law', source: str = '<dict>') -> CoordinationLaw:
    """Validate a law section (``{type: gradient}`` or ``{type: social_potential, spacing, ...}``).

    ``path`` names the section in error messages (``law``, ``robots[2].law``); the sweep spec
    uses the same parser for its ``laws``.

    Raises:
        ScenarioError: naming ``source``, the field path, the rule and the value.
    """
    ck = _Checker(source)
    if not isinstance(value, dict):
        raise ck.fail(path, 'must be a mapping with a type', value)
    kind = value.get('type')
    if kind not in LAW_TYPES:
        if 'type' not in value:
            raise ck.fail(f'{path}.type', 'required field missing', show_value=False)
        raise ck.fail(f'{path}.type', f'must be one of {", ".join(LAW_TYPES)}', kind)
    if kind == 'gradient':
        ck.mapping(value, path, ('type',))
        return GRADIENT_LAW
    raw = ck.mapping(value, path, ('type', 'spacing'), _POTENTIAL_FIELDS[1:])
    spacing = ck.length(raw['spacing'], f'{path}.spacing')
    width = ck.bounded(ck.positive(raw.get('repulsion_width', 0.5 * spacing), f'{path}.repulsion_width'),
                       raw.get('repulsion_width'), f'{path}.repulsion_width', None, MAX_LENGTH_M, 'm')
    if width < MIN_WIDTH_FRACTION * spacing:
        raise ck.fail(f'{path}.repulsion_width', f'must be >= spacing / 4 = {MIN_WIDTH_FRACTION * spacing:g} m '
                      '(a narrower core is stiffer than the step can follow)', raw['repulsion_width'])
    gain = ck.gain(raw.get('gain', 1.0), f'{path}.gain')
    taper = ck.number(raw.get('taper', 0.2), f'{path}.taper')
    if not 0.0 < taper < 1.0:
        raise ck.fail(f'{path}.taper', 'must be a number in (0, 1) (fraction of the range the cut-off tapers over)',
                      raw['taper'])
    ck.bounded(taper, raw.get('taper'), f'{path}.taper', MIN_TAPER, MAX_TAPER)
    leader_gain = ck.gain(raw.get('leader_gain', 0.0), f'{path}.leader_gain', zero=True)
    return CoordinationLaw('social_potential', SocialPotential(spacing=spacing, repulsion_width=width, gain=gain,
                                                               taper=taper, leader_gain=leader_gain))


def _id_pairs(ck: _Checker, value: Any, path: str, index: dict[int, int]) -> np.ndarray | str:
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


def _one_pair(ck: _Checker, value: Any, path: str, index: dict[int, int]) -> tuple[int, int]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ck.fail(path, 'must be a pair [id, id] of robot ids', value)
    a = ck.robot_id(value[0], f'{path}[0]', index)
    b = ck.robot_id(value[1], f'{path}[1]', index)
    if a == b:
        raise ck.fail(path, 'must join two different robots', value)
    return index[a], index[b]


def _check_unique_pairs(ck: _Checker, pairs: list[tuple[int, int]], where) -> None:
    seen: dict[tuple[int, int], int] = {}
    for k, (i, j) in enumerate(pairs):
        key = (min(i, j), max(i, j))
        if key in seen:
            raise ck.fail(where(k), f'repeats the pair of {where(seen[key])} (each unordered pair at most once)',
                          show_value=False)
        seen[key] = k


def _formation(ck: _Checker, value: Any, index: dict[int, int], dimension: int) -> Formation:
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


def _targets(ck: _Checker, value: Any, index: dict[int, int], dimension: int) -> np.ndarray:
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


def _explicit_pairs(ck: _Checker, value: dict, index: dict[int, int]) -> Formation:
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


def _leader(ck: _Checker, value: Any, dimension: int) -> LeaderSpec:
    raw = ck.mapping(value, 'leader', ('path', 'c0'), ('s0_initial', 'alpha0'))
    path = _path(ck, raw['path'], dimension)
    s0 = ck.bounded(ck.number(raw.get('s0_initial', 0.0), 'leader.s0_initial'), raw.get('s0_initial'),
                    'leader.s0_initial', high=MAX_PATH_PARAMETER, magnitude=True)
    start = np.asarray(path.position(s0), dtype=float)
    if not np.max(np.abs(start)) <= MAX_COORDINATE_M:
        raise ck.fail('leader.s0_initial', f'puts the leader at p0(s0_initial) = {_show(start.tolist())} m: every '
                      f'|coordinate| must be <= {MAX_COORDINATE_M:g} m (bound on what is physically meaningful)',
                      raw.get('s0_initial'))
    return LeaderSpec(
        path=path,
        s0_initial=s0,
        c0=ck.bounded(ck.positive(raw['c0'], 'leader.c0'), raw['c0'], 'leader.c0', None, MAX_SPEED_MPS, 'm/s'),
        alpha0=ck.gain(raw.get('alpha0', 1.0), 'leader.alpha0', '1/m'),
    )


def _path(ck: _Checker, value: Any, dimension: int) -> Path:
    if not isinstance(value, dict):
        raise ck.fail('leader.path', 'must be a mapping with a type', value)
    kind = value.get('type')
    if kind not in _PATH_TYPES:
        if 'type' not in value:
            raise ck.fail('leader.path.type', 'required field missing', show_value=False)
        raise ck.fail('leader.path.type', f'must be one of {", ".join(_PATH_TYPES)}', kind)
    p = 'leader.path'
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


_MODEL_OPTIONAL = {
    'single_integrator': (),
    'double_integrator': ('damping', 'max_accel'),
    'unicycle': ('max_accel', 'look_ahead', 'max_turn_rate'),
}


def _robot_model(ck: _Checker, value: Any, path: str, rates: Rates, dimension: int) -> RobotModel:
    """A ``robot_model`` section at ``path`` (``robot_model`` or ``robots[k].robot_model``)."""
    if not isinstance(value, dict):
        raise ck.fail(path, 'must be a mapping with a type', value)
    kind = value.get('type')
    if kind not in MODEL_TYPES:
        if 'type' not in value:
            raise ck.fail(f'{path}.type', 'required field missing', show_value=False)
        raise ck.fail(f'{path}.type', f'must be one of {", ".join(MODEL_TYPES)}', kind)
    if kind == 'perfect':   # the gains are unused; checked only if given
        raw = ck.mapping(value, path, ('type',), ('tracking_gain', 'max_speed'))
    else:
        raw = ck.mapping(value, path, ('type', 'tracking_gain', 'max_speed'), _MODEL_OPTIONAL[kind])
    if kind == 'unicycle' and dimension != 2:
        raise ck.fail(f'{path}.type', f'a unicycle is planar: it needs dimension 2, the scenario has dimension '
                      f'{dimension}', show_value=False)
    gain = ck.gain(raw.get('tracking_gain', rates.control_hz), f'{path}.tracking_gain', '1/s')
    max_speed = ck.bounded(ck.positive(raw.get('max_speed', 1.0), f'{path}.max_speed'), raw.get('max_speed'),
                           f'{path}.max_speed', None, MAX_SPEED_MPS, 'm/s')
    damping = ck.gain(raw.get('damping', 2.0 * gain), f'{path}.damping', '1/s')
    max_accel = ck.bounded(ck.positive(raw.get('max_accel', DEFAULT_MAX_ACCEL), f'{path}.max_accel'),
                           raw.get('max_accel'), f'{path}.max_accel', None, MAX_ACCEL_MPS2, 'm/s^2')
    look_ahead = ck.length(raw.get('look_ahead', DEFAULT_LOOK_AHEAD), f'{path}.look_ahead')
    max_turn_rate = ck.bounded(ck.positive(raw.get('max_turn_rate', DEFAULT_MAX_TURN_RATE), f'{path}.max_turn_rate'),
                               raw.get('max_turn_rate'), f'{path}.max_turn_rate', None, MAX_TURN_RATE_RADPS, 'rad/s')
    dt = 1.0 / rates.control_hz
    unstable = unstable_step(kind, gain, damping, dt)
    if unstable is not None and kind == 'double_integrator':
        field = 'damping' if 'damping' in raw else 'tracking_gain'
        raise ck.fail(f'{path}.{field}', f'(tracking_gain * dt)^2 + 2 * damping * dt must be < 4 for a stable '
                      f'plant step (dt = 1 / rates.control_hz = {dt:g} s), got ({gain:g} * {dt:g})^2 + 2 * '
                      f'{damping:g} * {dt:g} = {unstable:g}', show_value=False)
    if unstable is not None:
        raise ck.fail(f'{path}.tracking_gain', f'tracking_gain * (1 / rates.control_hz) must be <= 1 for a '
                      f'stable Euler plant step, got {gain:g} * {dt:g} = {unstable:g}', show_value=False)
    return RobotModel(type=kind, tracking_gain=gain, max_speed=max_speed, damping=damping, max_accel=max_accel,
                      look_ahead=look_ahead, max_turn_rate=max_turn_rate)


_SENSING_FIELDS = ('noise_std', 'noise_std_per_m', 'p_near', 'p_far', 'fov', 'latency', 'seed')


def _sensing(ck: _Checker, value: Any, max_range: float) -> Sensing:
    """The ``sensing`` section; ``max_range`` is the largest robot sensing range [m] (noise_std's bound)."""
    raw = ck.mapping(value, 'sensing', (), _SENSING_FIELDS)
    model = {}
    for name in ('noise_std', 'noise_std_per_m', 'latency'):
        if name in raw:
            model[name] = ck.non_negative(raw[name], f'sensing.{name}')
    if 'noise_std' in model and model['noise_std'] > max_range:
        raise ck.fail('sensing.noise_std', f'must be <= the largest robots[k].sensing_range = {max_range:g} m (a '
                      'noise std beyond what the sensor can reach measures nothing; bound on what is physically '
                      'meaningful)', raw['noise_std'])
    if 'noise_std_per_m' in model:
        ck.bounded(model['noise_std_per_m'], raw['noise_std_per_m'], 'sensing.noise_std_per_m', None,
                   MAX_NOISE_PER_M, 'm/m')
    if 'latency' in model:
        ck.bounded(model['latency'], raw['latency'], 'sensing.latency', None, MAX_LATENCY_S, 's')
    for name in ('p_near', 'p_far'):
        if name in raw:
            v = ck.number(raw[name], f'sensing.{name}')
            if not 0.0 <= v <= 1.0:
                raise ck.fail(f'sensing.{name}', 'must be a probability in [0, 1]', raw[name])
            model[name] = v
    if 'fov' in raw:
        v = ck.number(raw['fov'], 'sensing.fov')
        if not 0.0 < v <= 2.0 * math.pi + 1e-12:
            raise ck.fail('sensing.fov', 'must be an angle in (0, 2 pi] rad (2 pi: all around)', raw['fov'])
        model['fov'] = min(v, 2.0 * math.pi)
    seed = raw.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ck.fail('sensing.seed', 'must be an integer >= 0', seed)
    if seed > MAX_SEED:
        raise ck.fail('sensing.seed', f'must be <= 2^63 - 1 = {MAX_SEED} (an int64 node parameter)', seed)
    return Sensing(model=SensorModel(**model), seed=int(seed))
