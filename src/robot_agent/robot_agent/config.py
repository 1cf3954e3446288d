"""The robot agent's validated configuration, built once from its ROS parameters.

``plant_model`` selects what the node drives: a simulated plant of :mod:`formation_core.plants`
(``single_integrator``, ``double_integrator``, ``unicycle``, ``perfect``; the batch simulator's
models, :class:`formation_core.scenario.RobotModel`) or ``external``: a real or separately
simulated base, whose pose comes in on ``odom`` (nav_msgs/Odometry) or ``mocap_pose``
(geometry_msgs/PoseStamped) and which is commanded by geometry_msgs/Twist on ``cmd_vel``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from formation_core.plants import SingleIntegrator, Unicycle, unstable_step
from formation_core import defaults as D
from formation_core.potentials import SocialPotential
from formation_core.safety import SafetyBarrier, safety_problem
from formation_core.world import KINEMATICS_MODEL, controller_kinematics
from formation_core.scenario import (DEFAULT_LOOK_AHEAD, DEFAULT_MAX_ACCEL, DEFAULT_MAX_TURN_RATE, LAW_TYPES,
                                     MODEL_TYPES, RobotModel, Scenario, load_scenario)
from formation_ros.config import ConfigError, clock_mode, core_error, positive

EXTERNAL = 'external'
PLANT_MODELS = MODEL_TYPES + (EXTERNAL,)
COORDINATION_LAWS = LAW_TYPES
POSE_SOURCES = ('odometry', 'pose_stamped')
EXTERNAL_KINEMATICS = tuple(KINEMATICS_MODEL)      # ('unicycle', 'holonomic'): formation_core.world's
STEP_TRIGGERS = ('neighbours', 'timer')
#: SocialPotential field -> the node's parameter.
POTENTIAL_PARAMETERS = {'spacing': 'potential_spacing_m', 'repulsion_width': 'potential_repulsion_width_m',
                        'gain': 'potential_gain', 'taper': 'potential_taper', 'leader_gain': 'potential_leader_gain'}

# The defaults of every parameter a scenario may leave out are formation_core.defaults', the
# scenario loader's, so that a robot started by hand with only its required parameters is the
# same robot as in a scenario (tests/unit/test_robot_parts.py checks it).
_POTENTIAL_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SocialPotential)}


@dataclass(frozen=True)
class RobotAgentConfig:
    """Robot i's parameters (see the node's parameter descriptors for units)."""

    robot_id: int
    initial_position: np.ndarray
    control_rate_hz: float
    path_rate_c: float
    alpha: float
    partner_ids: np.ndarray
    partner_weights: np.ndarray
    partner_distances: np.ndarray
    leader_weight: float
    leader_distance: float
    plant_model: str
    tracking_gain: float
    max_speed: float
    stale_timeout: float
    coordination_law: str = D.DEFAULT_LAW_TYPE
    sensing_range: float = 0.0
    potential_spacing: float = 1.0
    potential_repulsion_width: float | None = None      # None: defaults.default_repulsion_width(spacing)
    potential_gain: float = _POTENTIAL_DEFAULTS['gain']
    potential_taper: float = _POTENTIAL_DEFAULTS['taper']
    potential_leader_gain: float = _POTENTIAL_DEFAULTS['leader_gain']
    damping: float | None = None                          # None: defaults.critical_damping(tracking_gain)
    max_accel: float = DEFAULT_MAX_ACCEL
    look_ahead: float = DEFAULT_LOOK_AHEAD
    max_turn_rate: float = DEFAULT_MAX_TURN_RATE
    initial_heading: float = D.DEFAULT_HEADING
    pose_source: str = 'odometry'
    external_kinematics: str = 'unicycle'
    odom_frame: str = 'odom'
    odom_origin: tuple[float, ...] = (0.0, 0.0)
    odom_yaw: float = 0.0
    clock_mode: str = 'wall'
    resume_position: tuple[float, ...] = ()    # a restarted robot: where it was [m; world] (empty: initial_position)
    resume_reference: tuple[float, ...] = ()   # a restarted robot: its reference x~_id [m; leader frame] (empty: none)
    resume_heading: float = 0.0                # a restarted robot (simulated plant): its heading [rad; world]
    resume_tick: int = -1                      # lock-step: a restarted robot's tick k (its last status'; -1: none)
    resume_plant_state: tuple[float, ...] = () # lock-step: its plant's state at tick k (RobotStatus.plant_state)
    resume_dropped_messages: int = 0           # a restarted robot: its status' count of dropped inputs, continued
    resume_safety_infeasible_ticks: int = 0    # a restarted robot: its status' count of infeasible barrier steps
    step_trigger: str = 'neighbours'           # wall time: what steps the robot, its neighbour set or its timer
    publish_reference: bool = False            # also publish x_id on ``reference`` (PoseStamped, for RViz)
    safety_radius: float = 0.0                 # the collision barrier's D [m]; 0: off (formation_core.safety)
    safety_gain: float = 0.0                   # its gamma [1/s]

    def __post_init__(self) -> None:
        if self.damping is None:
            object.__setattr__(self, 'damping', D.critical_damping(self.tracking_gain))
        if self.potential_repulsion_width is None:
            object.__setattr__(self, 'potential_repulsion_width', D.default_repulsion_width(self.potential_spacing))
        if self.robot_id < 0:
            raise ConfigError(f'robot_id must be >= 0, got {self.robot_id}')
        pos = np.asarray(self.initial_position, dtype=float)
        if pos.shape not in ((2,), (3,)) or not np.all(np.isfinite(pos)):
            raise ConfigError(f'initial_position_m must be 2 or 3 finite numbers, got {pos.tolist()}')
        positive('control_rate_hz', self.control_rate_hz)
        positive('path_rate_c_per_s', self.path_rate_c)
        positive('alpha_per_m', self.alpha)
        positive('stale_timeout_s', self.stale_timeout)
        n = len(self.partner_ids)
        for name, arr in (('partner_weights', self.partner_weights), ('partner_distances_m', self.partner_distances)):
            if len(arr) != n:
                raise ConfigError(f'{name} must have one entry per partner_ids entry ({n}), got {len(arr)}')
        if np.any(np.asarray(self.partner_weights) < 0) or not np.all(np.isfinite(self.partner_weights)):
            raise ConfigError(f'partner_weights must be finite and >= 0, got {list(self.partner_weights)}')
        if np.any(np.asarray(self.partner_distances) <= 0) or not np.all(np.isfinite(self.partner_distances)):
            raise ConfigError(f'partner_distances_m must be finite and > 0, got {list(self.partner_distances)}')
        if len(set(int(i) for i in self.partner_ids)) != n or self.robot_id in set(int(i) for i in self.partner_ids):
            raise ConfigError(f'partner_ids must be distinct and exclude robot_id, got {list(self.partner_ids)}')
        if not (math.isfinite(self.leader_weight) and self.leader_weight >= 0):
            raise ConfigError(f'leader_weight must be finite and >= 0, got {self.leader_weight}')
        if not (math.isfinite(self.leader_distance) and self.leader_distance >= 0):
            raise ConfigError(f'leader_distance_m must be finite and >= 0, got {self.leader_distance}')
        self._check_plant(pos.shape[0])
        self._check_law()
        clock_mode(self.clock_mode)
        if self.step_trigger not in STEP_TRIGGERS:
            raise ConfigError(f'step_trigger must be one of {STEP_TRIGGERS}, got {self.step_trigger!r}')
        self._check_resume(pos.shape[0])
        self._check_safety()
        object.__setattr__(self, 'initial_position', pos)
        object.__setattr__(self, 'odom_origin', tuple(float(v) for v in self.odom_origin))
        object.__setattr__(self, 'partner_ids', np.asarray(self.partner_ids, dtype=np.int64))
        object.__setattr__(self, 'partner_weights', np.asarray(self.partner_weights, dtype=float))
        object.__setattr__(self, 'partner_distances', np.asarray(self.partner_distances, dtype=float))

    def _check_plant(self, dimension: int) -> None:
        if self.plant_model not in PLANT_MODELS:
            raise ConfigError(f'plant_model must be one of {PLANT_MODELS}, got {self.plant_model!r}')
        positive('tracking_gain_per_s', self.tracking_gain)
        positive('max_speed_mps', self.max_speed)
        positive('damping_per_s', self.damping)
        positive('max_accel_mps2', self.max_accel)
        positive('look_ahead_m', self.look_ahead)
        positive('max_turn_rate_radps', self.max_turn_rate)
        if not math.isfinite(self.initial_heading):
            raise ConfigError(f'initial_heading_rad must be finite, got {self.initial_heading}')
        unstable = unstable_step(self.plant_model, self.tracking_gain, self.damping, 1.0 / self.control_rate_hz)
        if unstable is not None and self.plant_model == 'double_integrator':
            raise ConfigError(f'(tracking_gain_per_s / control_rate_hz)^2 + 2 damping_per_s / control_rate_hz '
                              f'must be < 4 (stable plant step), got {unstable:g}')
        if unstable is not None:
            raise ConfigError(f'tracking_gain_per_s / control_rate_hz must be <= 1 (stable plant step), '
                              f'got {self.tracking_gain} / {self.control_rate_hz}')
        if self.plant_model == 'unicycle' and dimension != 2:
            raise ConfigError(f'a unicycle is planar: initial_position_m must have 2 numbers, got {dimension}')
        if self.plant_model == EXTERNAL:
            self._check_external(dimension)

    def _check_external(self, dimension: int) -> None:
        if self.external_kinematics == 'unicycle' and dimension != 2:
            raise ConfigError(f"external_kinematics 'unicycle' is planar: initial_position_m must have 2 numbers, "
                              f'got {dimension}')
        if self.pose_source not in POSE_SOURCES:
            raise ConfigError(f'pose_source must be one of {POSE_SOURCES}, got {self.pose_source!r}')
        if self.external_kinematics not in EXTERNAL_KINEMATICS:
            raise ConfigError(f'external_kinematics must be one of {EXTERNAL_KINEMATICS}, '
                              f'got {self.external_kinematics!r}')
        if not self.odom_frame or self.odom_frame.startswith('/'):
            raise ConfigError(f'odom_frame must be a non-empty frame id without a leading slash, got {self.odom_frame!r}')
        origin = np.asarray(self.odom_origin, dtype=float)
        if origin.shape not in ((2,), (3,)) or not np.all(np.isfinite(origin)):
            raise ConfigError(f'odom_origin_m must be 2 or 3 finite numbers [m; world frame], got {list(self.odom_origin)}')
        if not math.isfinite(self.odom_yaw):
            raise ConfigError(f'odom_yaw_rad must be finite, got {self.odom_yaw}')

    def _check_resume(self, dimension: int) -> None:
        """The resume state of a restarted robot (docs/faults.md): as many finite numbers as
        initial_position_m, a position only with its reference, wall time only. An external base
        uses only the reference (its pose comes from its odometry)."""
        for name, value in (('resume_position_m', self.resume_position), ('resume_reference_m', self.resume_reference)):
            arr = np.asarray(value, dtype=float)
            if arr.size and (arr.shape != (dimension,) or not np.all(np.isfinite(arr))):
                raise ConfigError(f'{name} must be empty or {dimension} finite numbers (as initial_position_m), '
                                  f'got {list(value)}')
            object.__setattr__(self, name.removesuffix('_m'), tuple(float(v) for v in arr))
        if self.resume_position and not self.resume_reference:
            raise ConfigError('resume_position_m needs resume_reference_m (a restarted robot resumes both), '
                              f'got a position {list(self.resume_position)} and no reference')
        if not math.isfinite(self.resume_heading):
            raise ConfigError(f'resume_heading_rad must be finite, got {self.resume_heading}')
        for name, value in (('resume_dropped_messages', self.resume_dropped_messages),
                            ('resume_safety_infeasible_ticks', self.resume_safety_infeasible_ticks)):
            if value < 0:
                raise ConfigError(f'{name} must be >= 0 (a count), got {value}')
        if self.clock_mode == 'lockstep':
            self._check_lockstep_resume(dimension)
        elif self.resume_tick >= 0 or self.resume_plant_state:
            raise ConfigError("resume_tick and resume_plant_state need clock_mode 'lockstep' (on wall time a "
                              'restarted robot resumes resume_position_m)')

    def _check_lockstep_resume(self, dimension: int) -> None:
        """Lock-step: a restarted robot resumes tick ``resume_tick`` exactly: its plant's full state
        (``resume_plant_state``, as many numbers as the plant's state) and its reference; never a
        bare position."""
        if self.resume_position:
            raise ConfigError("resume_position_m is for clock_mode 'wall': in lock-step a restarted robot "
                              'resumes resume_plant_state at resume_tick')
        if self.resume_tick < -1:
            raise ConfigError(f'resume_tick must be >= 0, or -1 (not resuming), got {self.resume_tick}')
        if (self.resume_tick >= 0) != self.resuming or (self.resume_tick >= 0) != bool(self.resume_plant_state):
            raise ConfigError('resume_tick, resume_plant_state and resume_reference_m go together (a restarted '
                              f'lock-step robot resumes all three), got tick {self.resume_tick}, '
                              f'{len(self.resume_plant_state)} state numbers and '
                              f'{len(self.resume_reference)} reference numbers')
        if self.resume_tick < 0:
            return
        if self.external:
            raise ConfigError('resume_tick needs a simulated plant (an external base is not resumed in lock-step)')
        size = self.plant().initial_state(np.zeros(2) if self.plant_model == 'unicycle' else np.zeros(3)).size
        state = np.asarray(self.resume_plant_state, dtype=float)
        if state.shape != (size,) or not np.all(np.isfinite(state)):
            raise ConfigError(f'resume_plant_state must be {size} finite numbers (the {self.plant_model} plant\'s '
                              f'state, RobotStatus.plant_state), got {list(self.resume_plant_state)}')
        object.__setattr__(self, 'resume_plant_state', tuple(float(v) for v in state))

    def _check_safety(self) -> None:
        if self.safety_radius == 0.0:
            return
        # An external base is filtered as the model its command comes from (external_controller).
        kind = KINEMATICS_MODEL[self.external_kinematics] if self.external else self.plant_model
        problem = safety_problem(self.safety_radius, self.safety_gain, self.control_rate_hz,
                                 {self.robot_id: (kind, self.max_speed, self.max_accel)})
        if problem is not None:
            name, rule, value = problem
            field = {'radius': 'safety_radius_m', 'gain': 'safety_gain_per_s'}.get(name, 'safety_radius_m')
            raise ConfigError(f'{field} {rule}' + (f', got {value}' if name else f' (plant_model {self.plant_model})'))

    @property
    def barrier(self) -> SafetyBarrier | None:
        """The collision barrier (``safety_radius_m`` > 0), else None."""
        return SafetyBarrier(self.safety_radius, self.safety_gain) if self.safety_radius > 0 else None

    @property
    def resuming(self) -> bool:
        """The robot was restarted: it starts from its resume state, not from the scenario's."""
        return bool(self.resume_reference)

    @property
    def start_position(self) -> np.ndarray:
        """Where the simulated plant starts: ``resume_position_m`` if given, else ``initial_position_m`` [m; world]."""
        return np.array(self.resume_position) if self.resume_position else self.initial_position

    @property
    def start_heading(self) -> float:
        """The heading the simulated plant starts with [rad; world]."""
        return float(self.resume_heading) if self.resume_position else float(self.initial_heading)

    @property
    def pose_topic(self) -> str:
        """The relative topic an external base's pose comes on."""
        return 'odom' if self.pose_source == 'odometry' else 'mocap_pose'

    @property
    def external(self) -> bool:
        """The node drives a base over cmd_vel / odom instead of simulating a plant."""
        return self.plant_model == EXTERNAL

    def _check_law(self) -> None:
        if self.coordination_law not in COORDINATION_LAWS:
            raise ConfigError(f'coordination_law must be one of {COORDINATION_LAWS}, got {self.coordination_law!r}')
        if not (math.isfinite(self.sensing_range) and self.sensing_range >= 0):
            raise ConfigError(f'sensing_range_m must be finite and >= 0, got {self.sensing_range}')
        if self.coordination_law != 'social_potential':
            return
        if not self.sensing_range > 0:
            raise ConfigError(f"sensing_range_m must be > 0 for coordination_law 'social_potential' (the "
                              f'potential is cut off there), got {self.sensing_range}')
        self.potential()

    def potential(self) -> SocialPotential:
        """The social potential of :mod:`formation_core.potentials` (``social_potential`` law); its
        rules are the core's, reported with the node's parameter names."""
        values = {field: getattr(self, name.removesuffix('_m')) for field, name in POTENTIAL_PARAMETERS.items()}
        try:
            return SocialPotential(**values)
        except ValueError as exc:
            raise core_error(exc, POTENTIAL_PARAMETERS) from None

    def summary(self) -> str:
        """One line: start, partners, law and plant with their parameters."""
        law = self.coordination_law
        if law == 'social_potential':
            law += (f' (spacing {self.potential_spacing} m, repulsion width {self.potential_repulsion_width} m, '
                    f'gain {self.potential_gain}, cut off at {self.sensing_range} m with taper {self.potential_taper}, '
                    f'leader gain {self.potential_leader_gain})')
        kind = self.external_kinematics if self.external else self.plant_model
        limits = f'k={self.tracking_gain}/s, vmax={self.max_speed} m/s'
        if kind == 'double_integrator':
            limits += f', k_d={self.damping}/s, amax={self.max_accel} m/s^2'
        elif kind == 'unicycle':
            limits += (f', look-ahead {self.look_ahead} m, amax={self.max_accel} m/s^2, '
                       f'max turn rate {self.max_turn_rate} rad/s')
        plant = (f'{self.plant_model} ({limits}, heading {self.initial_heading} rad)' if not self.external else
                 f'external {kind} base ({limits}): pose from {self.pose_topic} in frame {self.odom_frame!r} at '
                 f'{list(self.odom_origin)} m, {self.odom_yaw} rad in the world, commands on cmd_vel')
        resumed = f' (resumed: reference {list(self.resume_reference)} m in the leader frame)' if self.resuming else ''
        return (f'start {self.start_position.tolist()} m{resumed}, {len(self.partner_ids)} partners '
                f'{self.partner_ids.tolist()}, law {law}, c={self.path_rate_c}/s alpha={self.alpha}/m, plant {plant}, '
                f'{self.control_rate_hz} Hz')

    def robot_model(self) -> RobotModel:
        """The simulated plant's :class:`formation_core.scenario.RobotModel` (not for ``external``)."""
        return RobotModel(type=self.plant_model, tracking_gain=self.tracking_gain, max_speed=self.max_speed,
                          damping=self.damping, max_accel=self.max_accel, look_ahead=self.look_ahead,
                          max_turn_rate=self.max_turn_rate)

    def plant(self):
        """The simulated plant of :mod:`formation_core.plants` (the batch simulator's)."""
        return self.robot_model().plant()

    def external_controller(self):
        """For ``external``: the plant whose command the base gets.

        ``unicycle`` kinematics: :class:`formation_core.plants.Unicycle` (the look-ahead
        feedback linearisation, with its speed, acceleration and turn-rate limits);
        ``holonomic``: :class:`formation_core.plants.SingleIntegrator` (a saturated world velocity).
        """
        if self.external_kinematics == 'unicycle':
            return Unicycle(look_ahead=self.look_ahead, gain=self.tracking_gain, max_speed=self.max_speed,
                            max_accel=self.max_accel, max_turn_rate=self.max_turn_rate)
        return SingleIntegrator(gain=self.tracking_gain, max_speed=self.max_speed)


def robot_parameters(scenario, robot_id: int, clock_mode: str = 'wall') -> dict:
    """The robot agent's ROS parameters for robot ``robot_id`` of a validated scenario.

    The plant is the robot's own model (``robots[k].robot_model``, else the scenario's) with every
    limit; to drive a real base instead, override ``plant_model:=external`` (and the external
    parameters of the node).
    """
    k = scenario.index_of(robot_id)
    partners, weights, distances = scenario.formation.partners(k)
    robot = scenario.robots[k]
    model = scenario.robot_models[k]
    params = {
        'robot_id': int(robot_id),
        'initial_position_m': [float(v) for v in robot.initial_position],
        'control_rate_hz': float(scenario.rates.control_hz),
        'path_rate_c_per_s': float(scenario.c),
        'alpha_per_m': float(robot.alpha),
        'partner_ids': [int(scenario.robots[j].id) for j in partners],
        'partner_weights': [float(w) for w in weights],
        'partner_distances_m': [float(a) for a in distances],
        'leader_weight': float(scenario.formation.leader_weights[k]),
        'leader_distance_m': float(scenario.formation.leader_distances[k]),
        'plant_model': model.type,
        'tracking_gain_per_s': float(model.tracking_gain),
        'max_speed_mps': float(model.max_speed),
        'damping_per_s': float(model.damping),
        'max_accel_mps2': float(model.max_accel),
        'look_ahead_m': float(model.look_ahead),
        'max_turn_rate_radps': float(model.max_turn_rate),
        'initial_heading_rad': float(scenario.initial_headings[k]),
        'stale_timeout_s': float(scenario.stale_timeout),
        'clock_mode': clock_mode,
    }
    if scenario.safety is not None:
        params['safety_radius_m'] = float(scenario.safety.radius)
        params['safety_gain_per_s'] = float(scenario.safety.gain)
    if scenario.world is not None:                 # a body in the physics world: driven as a real base
        params.update({
            'plant_model': EXTERNAL,
            'external_kinematics': controller_kinematics(scenario.world.base_of(int(robot_id))),
            'pose_source': 'odometry',
            'odom_frame': 'odom',
            'odom_origin_m': [float(v) for v in robot.initial_position],
            'odom_yaw_rad': float(scenario.initial_headings[k]),
        })
    law = scenario.robot_laws[k]
    params['coordination_law'] = law.type
    params['sensing_range_m'] = float(robot.sensing_range)
    if law.potential is not None:
        pot = law.potential
        params.update({
            'potential_spacing_m': float(pot.spacing),
            'potential_repulsion_width_m': float(pot.repulsion_width),
            'potential_gain': float(pot.gain),
            'potential_taper': float(pot.taper),
            'potential_leader_gain': float(pot.leader_gain),
        })
    return params


@dataclass(frozen=True)
class HostConfig:
    """The parameters of ``robot_host`` (many robot nodes in one process, :mod:`robot_agent.host`)."""

    scenario_file: str
    robot_ids: tuple[int, ...]
    clock_mode: str = 'wall'
    step_trigger: str = 'neighbours'
    scenario: Scenario = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        clock_mode(self.clock_mode)
        if self.step_trigger not in STEP_TRIGGERS:
            raise ConfigError(f'step_trigger must be one of {STEP_TRIGGERS}, got {self.step_trigger!r}')
        if not self.scenario_file:
            raise ConfigError('scenario_file must be the path of a scenario YAML, got an empty string')
        object.__setattr__(self, 'scenario', load_scenario(self.scenario_file))
        ids = tuple(int(i) for i in self.robot_ids)
        if not ids:
            raise ConfigError('robot_ids must list at least one robot')
        unknown = sorted(set(ids) - {int(i) for i in self.scenario.ids})
        if unknown or len(set(ids)) != len(ids):
            raise ConfigError(f'robot_ids must be distinct robots of the scenario {self.scenario.ids.tolist()}, '
                              f'got {list(ids)}')
        object.__setattr__(self, 'robot_ids', ids)


@dataclass(frozen=True)
class StandinConfig:
    """The parameters of ``standin_plant`` (:mod:`robot_agent.standin_plant`)."""

    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)   # x [m], y [m], yaw [rad] in the odom frame
    kinematics: str = 'unicycle'                                 # 'unicycle' or 'holonomic'
    rate_hz: float = 50.0                                        # integration and odometry rate [Hz]
    max_speed_mps: float = 1.0
    max_turn_rate_radps: float = 3.0
    command_timeout_s: float = 0.5                               # stop when the last cmd_vel is older [s]
    odom_frame: str = 'odom'
    base_frame: str = 'base_link'

    def __post_init__(self) -> None:
        start = tuple(float(v) for v in self.initial_pose)
        if len(start) != 3 or not all(math.isfinite(v) for v in start):
            raise ConfigError(f'initial_pose must be 3 finite numbers [x, y, yaw], got {list(self.initial_pose)}')
        object.__setattr__(self, 'initial_pose', start)
        if self.kinematics not in EXTERNAL_KINEMATICS:
            raise ConfigError(f'kinematics must be one of {EXTERNAL_KINEMATICS}, got {self.kinematics!r}')
        for name in ('rate_hz', 'max_speed_mps', 'max_turn_rate_radps', 'command_timeout_s'):
            positive(name, getattr(self, name))
