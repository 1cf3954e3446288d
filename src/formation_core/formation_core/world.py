"""A scenario's physics world: what bodies the robots have and how the world is stepped (no engine here).

``world: {engine: mujoco, timestep: 0.002, base: diff_drive, ...}`` in a scenario puts every robot
in one physics world (the ``physics_world`` package runs it with MuJoCo). Each robot is a body, a
differential-drive base (a chassis, two driven wheels with torque and speed limits, a caster) or
a holonomic one (a chassis driven in x, y and yaw with force limits), on a floor with friction.
The robots then steer their bodies as they would a real base: a body-frame Twist in, odometry out
(the robot node's ``external`` plant), and the robot model of the scenario says how they steer:
a diff-drive body is steered by the ``unicycle`` model's look-ahead law, a holonomic one by the
``single_integrator`` model's saturated velocity (:func:`controller_kinematics`).

Every rule is here, so a scenario, a node parameter and a sweep refuse the same values with the
same words (:func:`validate_world`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

from .validation import Checker, FieldError, join_path

ENGINES = ('mujoco',)
BASES = ('diff_drive', 'holonomic')
#: The robot node's external kinematics of each kind of body, and the robot model each kinematics
#: is steered by (formation_core.external_base: the unicycle's look-ahead law, the single
#: integrator's saturated velocity).
EXTERNAL_KINEMATICS = {'diff_drive': 'unicycle', 'holonomic': 'holonomic'}
KINEMATICS_MODEL = {'unicycle': 'unicycle', 'holonomic': 'single_integrator'}
#: The robot model that steers each kind of body.
STEERING_MODEL = {base: KINEMATICS_MODEL[kinematics] for base, kinematics in EXTERNAL_KINEMATICS.items()}

#: Bounds on what is physically meaningful for a mobile robot's body.
MAX_TIMESTEP_S = 0.01
MIN_TIMESTEP_S = 1e-4
MAX_SIZE_M = 2.0
MAX_MASS_KG = 1000.0


@dataclass(frozen=True)
class Chassis:
    """The chassis box: half sizes [m] and mass [kg]."""

    half_length: float = 0.10
    half_width: float = 0.08
    half_height: float = 0.03
    mass: float = 2.0


@dataclass(frozen=True)
class Wheels:
    """A diff-drive base's two driven wheels: ``radius``, ``width`` and ``separation`` (the track,
    centre to centre) [m], ``mass`` [kg] each, ``max_torque`` [N m] and ``max_speed`` [rad/s] of each
    motor, ``gain`` [N m s/rad] of its velocity servo, ``friction`` (sliding) with the floor."""

    radius: float = 0.033
    width: float = 0.02
    separation: float = 0.2
    mass: float = 0.15
    max_torque: float = 0.6
    max_speed: float = 30.0
    gain: float = 0.25
    friction: float = 1.0


@dataclass(frozen=True)
class Holonomic:
    """A holonomic base's drive: ``max_force`` [N] in x and y, ``max_torque`` [N m] in yaw, and the
    gains of its velocity servos [N s/m, N m s/rad]."""

    max_force: float = 20.0
    max_torque: float = 2.0
    gain: float = 40.0
    yaw_gain: float = 2.0


@dataclass(frozen=True)
class WorldSpec:
    """A scenario's ``world`` section (see the module docstring and config/README.md).

    Attributes:
        engine: ``'mujoco'``.
        timestep: the physics step [s]; the control period is a whole number of them.
        base: every robot's body, ``'diff_drive'`` or ``'holonomic'``; ``bases`` {robot id: base}
            overrides it per robot.
        chassis, wheels, holonomic: the bodies' physical parameters.
        floor_friction: the floor's sliding friction.
    """

    engine: str = 'mujoco'
    timestep: float = 0.002
    base: str = 'diff_drive'
    bases: dict[int, str] = field(default_factory=dict)
    chassis: Chassis = Chassis()
    wheels: Wheels = Wheels()
    holonomic: Holonomic = Holonomic()
    floor_friction: float = 1.0

    def base_of(self, robot_id: int) -> str:
        return self.bases.get(int(robot_id), self.base)

    def steps_per_tick(self, control_hz: float) -> int:
        """Physics steps in one control period."""
        return int(round(1.0 / (control_hz * self.timestep)))

    @property
    def body_radius(self) -> float:
        """The radius of the circle that holds a body's footprint [m]."""
        c = self.chassis
        width = max(c.half_width, self.wheels.separation / 2.0 + self.wheels.width / 2.0)
        return math.hypot(c.half_length, width)


def controller_kinematics(base: str) -> str:
    """The robot node's ``external_kinematics`` for a body ``base``."""
    return EXTERNAL_KINEMATICS[base]


_SECTIONS = {'chassis': (Chassis, ('half_length', 'half_width', 'half_height', 'mass')),
             'wheels': (Wheels, ('radius', 'width', 'separation', 'mass', 'max_torque', 'max_speed', 'gain',
                                 'friction')),
             'holonomic': (Holonomic, ('max_force', 'max_torque', 'gain', 'yaw_gain'))}
_UNITS = {'half_length': 'm', 'half_width': 'm', 'half_height': 'm', 'radius': 'm', 'width': 'm', 'separation': 'm',
          'mass': 'kg', 'max_torque': 'N m', 'max_speed': 'rad/s', 'max_force': 'N', 'gain': '', 'yaw_gain': '',
          'friction': ''}
_HIGH = {'m': MAX_SIZE_M, 'kg': MAX_MASS_KG, 'N m': 100.0, 'N': 10_000.0, 'rad/s': 1000.0, '': 1000.0}
#: The smallest a body's part can be and still be simulated at a millisecond step (a milligram
#: wheel or a micro-newton motor makes the contact dynamics stiff beyond what the step resolves).
_LOW = {'m': 0.005, 'kg': 0.01, 'N m': 1e-3, 'N': 1e-3, 'rad/s': 0.1, '': 1e-3}


def validate_world(value: Any, *, control_hz: float, robot_ids, models: dict[int, str], dimension: int,
                   ck: Checker | None = None, path: str = '') -> WorldSpec:
    """The :class:`WorldSpec` of a ``world`` section, if it passes its rules.

    Rules: ``engine`` one of :data:`ENGINES`; ``timestep`` in [1e-4, 0.01] s and a whole fraction of
    the control period (1 / ``control_hz``); ``base`` and each of ``bases`` (keys robot ids of the
    scenario) one of :data:`BASES`; every physical parameter a finite number > 0 within its bound
    (``floor_friction`` and ``wheels.friction`` too); the world is planar (``dimension`` 2); each
    robot's model (``models`` {id: type}) the one that steers its body (:data:`STEERING_MODEL`).

    Raises:
        FieldError (``ck``'s error): the field's path under ``path`` (``world.timestep``,
        ``world.wheels.max_torque``, ``world.bases.3``, ...), the rule and the value.
    """
    ck = Checker() if ck is None else ck
    at = functools.partial(join_path, path)
    raw = ck.mapping(value, path, ('engine',), ('timestep', 'base', 'bases', 'chassis', 'wheels', 'holonomic',
                                               'floor_friction'))
    engine = ck.choice(raw['engine'], at('engine'), ENGINES)
    if dimension != 2:
        raise ck.fail(at('engine'), 'needs a planar scenario (dimension 2): the bodies drive on a floor', engine,
                      show_value=False)
    raw_step = raw.get('timestep', WorldSpec.timestep)
    timestep = ck.bounded(ck.positive(raw_step, at('timestep')), raw_step, at('timestep'), MIN_TIMESTEP_S, MAX_TIMESTEP_S,
                          's')
    per_tick = 1.0 / (control_hz * timestep)
    if abs(per_tick - round(per_tick)) > 1e-6 * per_tick:
        raise ck.fail(at('timestep'), f'must divide the control period 1 / rates.control_hz = {1.0 / control_hz:g} s '
                      'into a whole number of physics steps', raw_step)
    base = ck.choice(raw.get('base', WorldSpec.base), at('base'), BASES)
    known = {int(i) for i in robot_ids}
    bases = {}
    raw_bases = raw.get('bases', {})
    if not isinstance(raw_bases, dict):
        raise ck.fail(at('bases'), 'must be a mapping {robot id: base}', raw_bases)
    for key, kind in raw_bases.items():
        if isinstance(key, bool) or not isinstance(key, int) or key not in known:
            raise ck.fail(at(f'bases.{key}'), f'must be a robot id of the scenario {sorted(known)}', key)
        bases[key] = ck.choice(kind, at(f'bases.{key}'), BASES)
    sections = {}
    for name, (cls, names) in _SECTIONS.items():
        given = ck.mapping(raw.get(name, {}), at(name), (), names)
        values = {}
        for f in names:
            if f in given:
                unit = _UNITS[f]
                values[f] = ck.bounded(ck.positive(given[f], at(f'{name}.{f}')), given[f], at(f'{name}.{f}'),
                                       _LOW[unit], _HIGH[unit], unit)
        sections[name] = cls(**values)
    friction_raw = raw.get('floor_friction', WorldSpec.floor_friction)
    friction = ck.bounded(ck.positive(friction_raw, at('floor_friction')), friction_raw, at('floor_friction'),
                          _LOW[''], 10.0)
    wheels, chassis = sections['wheels'], sections['chassis']
    if wheels.separation / 2.0 <= wheels.width / 2.0:
        raise ck.fail(at('wheels.separation'), f'must be more than wheels.width = {wheels.width:g} m (two wheels side by '
                      'side)', wheels.separation)
    if wheels.radius <= chassis.half_height:
        raise ck.fail(at('wheels.radius'), f'must be more than chassis.half_height = {chassis.half_height:g} m (the '
                      'wheels carry the chassis above the floor)', wheels.radius)
    spec = WorldSpec(engine=engine, timestep=timestep, base=base, bases=bases, floor_friction=friction, **sections)
    for robot_id in sorted(known):
        kind = spec.base_of(robot_id)
        want = STEERING_MODEL[kind]
        if models[robot_id] != want:
            where = f'bases.{robot_id}' if robot_id in bases else 'base'
            raise ck.fail(at(where), f'a {kind} body is steered by the {want} robot model: robot {robot_id} has '
                          f'{models[robot_id]!r} (robot_model.type or robots[k].robot_model.type)', kind)
    return spec


def world_summary(contacts, saturated, robot_ids, period_s: float) -> dict:
    """What the bodies did over a run, from each control period's robot pairs that touched
    (``contacts``: a list of sets of (i, j)) and robots with a motor at its limit (``saturated``: a
    list of sets of ids), ``period_s`` [s] each: ``contact_periods`` (periods with any contact),
    ``contacts`` (pair-periods in all), ``contact_pairs`` {"i-j": periods}, and ``saturated_s``
    {id: seconds a motor of the robot was at its limit}."""
    pairs: dict[str, int] = {}
    for touching in contacts:
        for a, b in sorted(touching):
            key = f'{a}-{b}'
            pairs[key] = pairs.get(key, 0) + 1
    at_limit = {str(int(i)): 0 for i in robot_ids}
    for ids in saturated:
        for i in ids:
            at_limit[str(int(i))] = at_limit.get(str(int(i)), 0) + 1
    return {'contact_periods': sum(1 for touching in contacts if touching), 'contacts': sum(pairs.values()),
            'contact_pairs': dict(sorted(pairs.items())),
            'saturated_s': {k: round(v * period_s, 9) for k, v in at_limit.items()}}


__all__ = ['BASES', 'ENGINES', 'Chassis', 'FieldError', 'Holonomic', 'Wheels', 'WorldSpec', 'controller_kinematics',
           'validate_world', 'world_summary']
