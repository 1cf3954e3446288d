"""A robot's plant, coordination law and sensing: the validated objects and their rules.

Each rule is one function here, used by the scenario loader (:mod:`formation_core.scenario`)
and by the nodes' configs alike:

* :func:`validate_robot_model` -> :class:`RobotModel` (the plant and its limits; the stability of
  its discrete step);
* :func:`validate_social_potential` -> :class:`~formation_core.potentials.SocialPotential` and
  :func:`validate_law` -> :class:`CoordinationLaw`;
* :func:`validate_sensing` -> :class:`Sensing` (the sensor model and its seed).

Each takes plain values (ints are accepted where floats are expected), with the defaults of
:mod:`formation_core.defaults`, and raises :class:`~formation_core.validation.FieldError` whose
``path`` is the field's name (``tracking_gain``), ``rule`` the rule and ``value`` the value: the
scenario loader reports it under the section's path (``robots[2].robot_model.tracking_gain``), a
node under its parameter's name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from . import defaults as D
from .plants import DoubleIntegrator, PerfectTracking, SingleIntegrator, Unicycle, unstable_step
from .potentials import MIN_WIDTH_FRACTION, SocialPotential
from .sensor_models import SensorModel
from .validation import (MAX_ACCEL_MPS2, MAX_LATENCY_S, MAX_LENGTH_M, MAX_NOISE_PER_M, MAX_SEED, MAX_SPEED_MPS,
                         MAX_TAPER, MAX_TURN_RATE_RADPS, MIN_TAPER, Checker)

#: The coordination laws a robot can run (``law.type``).
LAW_TYPES = ('gradient', 'social_potential')

#: The simulated robot models (``robot_model.type``), see :class:`RobotModel`.
MODEL_TYPES = ('single_integrator', 'double_integrator', 'unicycle', 'perfect')

#: The optional fields of each model type in a scenario (``perfect``: ``tracking_gain`` and
#: ``max_speed`` only, both optional and unused).
MODEL_OPTIONAL = {
    'single_integrator': (),
    'double_integrator': ('damping', 'max_accel'),
    'unicycle': ('max_accel', 'look_ahead', 'max_turn_rate'),
}

#: The parameters of the social potential (``law`` of type ``social_potential``).
POTENTIAL_FIELDS = ('spacing', 'repulsion_width', 'gain', 'taper', 'leader_gain')

#: The fields of a ``sensing`` section.
SENSING_FIELDS = ('noise_std', 'noise_std_per_m', 'p_near', 'p_far', 'fov', 'latency', 'seed')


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

    type: str = D.DEFAULT_LAW_TYPE
    potential: SocialPotential | None = None

    def __post_init__(self) -> None:
        if self.type not in LAW_TYPES:
            raise ValueError(f'type must be one of {", ".join(LAW_TYPES)}, got {self.type!r}')
        if (self.type == 'social_potential') != (self.potential is not None):
            raise ValueError(f'potential must be given exactly for the social_potential law (type {self.type!r})')


GRADIENT_LAW = CoordinationLaw()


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

    type: str = D.DEFAULT_MODEL_TYPE
    tracking_gain: float = D.DEFAULT_TRACKING_GAIN
    max_speed: float = D.DEFAULT_MAX_SPEED
    damping: float | None = None
    max_accel: float = D.DEFAULT_MAX_ACCEL
    look_ahead: float = D.DEFAULT_LOOK_AHEAD
    max_turn_rate: float = D.DEFAULT_MAX_TURN_RATE

    def __post_init__(self) -> None:
        if self.type not in MODEL_TYPES:
            raise ValueError(f'type must be one of {", ".join(MODEL_TYPES)}, got {self.type!r}')
        if self.damping is None:
            object.__setattr__(self, 'damping', D.critical_damping(self.tracking_gain))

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
        seed: seed of the noise and detection draws, >= 0 (each draw keyed by seed, stamp,
            observer and target: :mod:`formation_core.keyed_random`).
    """

    model: SensorModel = SensorModel()
    seed: int = D.DEFAULT_SEED


IDEAL_SENSING = Sensing()

_VALUE = Checker()     # checks one value: its errors have no source and the field's name as path


def validate_robot_model(type: Any, tracking_gain: Any = None, max_speed: Any = D.DEFAULT_MAX_SPEED,
                         damping: Any = None, max_accel: Any = D.DEFAULT_MAX_ACCEL,
                         look_ahead: Any = D.DEFAULT_LOOK_AHEAD, max_turn_rate: Any = D.DEFAULT_MAX_TURN_RATE, *,
                         control_hz: float, dimension: int, rate_name: str = 'control_hz') -> RobotModel:
    """The :class:`RobotModel` of these values, if they pass every rule of a plant.

    Rules, in the order checked: ``type`` is one of :data:`MODEL_TYPES`, a unicycle needs
    ``dimension`` 2; ``tracking_gain`` a gain (> 0, <= ``MAX_GAIN``); ``max_speed``,
    ``max_accel``, ``max_turn_rate`` limits (> 0, <= their ``MAX_*``); ``damping`` a gain;
    ``look_ahead`` a length; and the plant's discrete step of ``dt = 1 / control_hz`` is stable
    (:func:`formation_core.plants.unstable_step`): ``(k dt)^2 + 2 k_d dt < 4`` for the double
    integrator, ``k dt <= 1`` for every other model.

    Args:
        type, tracking_gain, max_speed, damping, max_accel, look_ahead, max_turn_rate: the fields
            of :class:`RobotModel` [1/s, m/s, 1/s, m/s^2, m, rad/s]; ``tracking_gain`` None:
            :func:`formation_core.defaults.default_tracking_gain`; ``damping`` None: 2 k.
        control_hz: the control rate [Hz]; ``rate_name``: its name in the messages.
        dimension: n, 2 or 3.

    Raises:
        FieldError: ``path`` the field (``'type'``, ``'tracking_gain'``, ...), the rule, the value.
    """
    ck = _VALUE
    ck.choice(type, 'type', MODEL_TYPES)
    if type == 'unicycle' and dimension != 2:
        raise ck.fail('type', f'a unicycle is planar: it needs dimension 2, the scenario has dimension {dimension}',
                      show_value=False)
    gain = ck.gain(D.default_tracking_gain(type, control_hz) if tracking_gain is None else tracking_gain,
                   'tracking_gain', '1/s')
    speed = ck.limit(max_speed, 'max_speed', MAX_SPEED_MPS, 'm/s')
    kd = ck.gain(D.critical_damping(gain) if damping is None else damping, 'damping', '1/s')
    accel = ck.limit(max_accel, 'max_accel', MAX_ACCEL_MPS2, 'm/s^2')
    ahead = ck.length(look_ahead, 'look_ahead')
    turn = ck.limit(max_turn_rate, 'max_turn_rate', MAX_TURN_RATE_RADPS, 'rad/s')
    dt = 1.0 / control_hz
    unstable = unstable_step(type, gain, kd, dt)
    if unstable is not None and type == 'double_integrator':
        raise ck.fail('tracking_gain' if damping is None else 'damping',
                      f'(tracking_gain * dt)^2 + 2 * damping * dt must be < 4 for a stable plant step (dt = 1 / '
                      f'{rate_name} = {dt:g} s), got ({gain:g} * {dt:g})^2 + 2 * {kd:g} * {dt:g} = {unstable:g}',
                      show_value=False)
    if unstable is not None:
        raise ck.fail('tracking_gain', f'tracking_gain * (1 / {rate_name}) must be <= 1 for a stable Euler plant '
                      f'step, got {gain:g} * {dt:g} = {unstable:g}', show_value=False)
    return RobotModel(type=type, tracking_gain=gain, max_speed=speed, damping=kd, max_accel=accel,
                      look_ahead=ahead, max_turn_rate=turn)


def validate_social_potential(spacing: Any = D.DEFAULT_POTENTIAL_SPACING, repulsion_width: Any = None,
                              gain: Any = D.DEFAULT_POTENTIAL_GAIN, taper: Any = D.DEFAULT_POTENTIAL_TAPER,
                              leader_gain: Any = D.DEFAULT_POTENTIAL_LEADER_GAIN) -> SocialPotential:
    """The :class:`~formation_core.potentials.SocialPotential` of these values, if they pass its rules.

    Rules: ``spacing`` d a length; ``repulsion_width`` l (None: d / 2) > 0, <= ``MAX_LENGTH_M``
    and >= d / 4; ``gain`` a gain; ``taper`` in (0, 1) and in [``MIN_TAPER``, ``MAX_TAPER``];
    ``leader_gain`` a gain >= 0.

    Raises:
        FieldError: ``path`` the field (``'spacing'``, ...), the rule, the value.
    """
    ck = _VALUE
    d = ck.length(spacing, 'spacing')
    width = D.default_repulsion_width(d) if repulsion_width is None else repulsion_width
    width = ck.bounded(ck.positive(width, 'repulsion_width'), width, 'repulsion_width', None, MAX_LENGTH_M, 'm')
    if width < MIN_WIDTH_FRACTION * d:
        raise ck.fail('repulsion_width', f'must be >= spacing / 4 = {MIN_WIDTH_FRACTION * d:g} m (a narrower core is '
                      'stiffer than the step can follow)', repulsion_width)
    k = ck.gain(gain, 'gain')
    w = ck.number(taper, 'taper')
    if not 0.0 < w < 1.0:
        raise ck.fail('taper', 'must be a number in (0, 1) (fraction of the range the cut-off tapers over)', taper)
    ck.bounded(w, taper, 'taper', MIN_TAPER, MAX_TAPER)
    k0 = ck.gain(leader_gain, 'leader_gain', zero=True)
    return SocialPotential(spacing=d, repulsion_width=width, gain=k, taper=w, leader_gain=k0)


def validate_law(type: Any = D.DEFAULT_LAW_TYPE, **potential: Any) -> CoordinationLaw:
    """The :class:`CoordinationLaw` of ``type`` (one of :data:`LAW_TYPES`) and, for
    ``social_potential``, the potential's fields (:func:`validate_social_potential`; the
    ``gradient`` law takes none).

    Raises:
        FieldError: ``path`` the field (``'type'``, ``'spacing'``, ...), the rule, the value.
    """
    _VALUE.choice(type, 'type', LAW_TYPES)
    if type == 'gradient':
        if potential:
            raise _VALUE.fail(sorted(potential)[0], "is only for the 'social_potential' law", show_value=False)
        return GRADIENT_LAW
    return CoordinationLaw('social_potential', validate_social_potential(**potential))


def validate_sensing(noise_std: Any = D.DEFAULT_NOISE_STD, noise_std_per_m: Any = D.DEFAULT_NOISE_STD_PER_M,
                     p_near: Any = D.DEFAULT_P_NEAR, p_far: Any = D.DEFAULT_P_FAR, fov: Any = D.DEFAULT_FOV,
                     latency: Any = D.DEFAULT_LATENCY, seed: Any = D.DEFAULT_SEED, *,
                     max_range: float = math.inf, range_name: str = 'the largest robots[k].sensing_range') -> Sensing:
    """The :class:`Sensing` (sensor model and seed) of these values, if they pass its rules.

    Rules: ``noise_std`` >= 0 and <= ``max_range`` (a noise std beyond what the sensor reaches
    measures nothing; ``range_name`` names it in the message); ``noise_std_per_m`` in
    [0, ``MAX_NOISE_PER_M``]; ``latency`` in [0, ``MAX_LATENCY_S``]; ``p_near``, ``p_far``
    probabilities; ``fov`` in (0, 2 pi] [rad]; ``seed`` an integer in [0, 2^63 - 1].

    Raises:
        FieldError: ``path`` the field (``'noise_std'``, ...), the rule, the value.
    """
    ck = _VALUE
    std = ck.non_negative(noise_std, 'noise_std')
    std_per_m = ck.non_negative(noise_std_per_m, 'noise_std_per_m')
    delay = ck.non_negative(latency, 'latency')
    if std > max_range:
        raise ck.fail('noise_std', f'must be <= {range_name} = {max_range:g} m (a noise std beyond what the sensor '
                      'can reach measures nothing; bound on what is physically meaningful)', noise_std)
    ck.bounded(std_per_m, noise_std_per_m, 'noise_std_per_m', None, MAX_NOISE_PER_M, 'm/m')
    ck.bounded(delay, latency, 'latency', None, MAX_LATENCY_S, 's')
    near, far = ck.probability(p_near, 'p_near'), ck.probability(p_far, 'p_far')
    view = ck.number(fov, 'fov')
    if not 0.0 < view <= 2.0 * math.pi + 1e-12:
        raise ck.fail('fov', 'must be an angle in (0, 2 pi] rad (2 pi: all around)', fov)
    draws = ck.integer(seed, 'seed', 0)
    if draws > MAX_SEED:
        raise ck.fail('seed', f'must be <= 2^63 - 1 = {MAX_SEED} (an int64 node parameter)', seed)
    return Sensing(model=SensorModel(noise_std=std, noise_std_per_m=std_per_m, p_near=near, p_far=far,
                                     fov=min(view, 2.0 * math.pi), latency=delay), seed=draws)
