"""The one home of every default of a robot's plant, coordination law and sensing.

A scenario (:mod:`formation_core.scenario`), a robot node started by hand (``robot_agent``), the
sensor simulator (``range_sensor_sim``) and the core's own dataclasses
(:class:`~formation_core.models.RobotModel`, :class:`~formation_core.potentials.SocialPotential`,
:class:`~formation_core.sensor_models.SensorModel`) take their defaults from here, so a robot
gets the same values however it is configured. Defaults that depend on another value are
functions (:func:`critical_damping`, :func:`default_tracking_gain`,
:func:`default_repulsion_width`). The rules every value must satisfy are in
:mod:`formation_core.models`.

Pure constants; no imports.
"""

from __future__ import annotations

import math

# --- plants (robot_model; the robot node's plant parameters) ----------------------------------
#: The plant of a robot configured without one [``robot_model.type``].
DEFAULT_MODEL_TYPE = 'single_integrator'
#: Tracking gain k [1/s] of a robot configured outside a scenario (a scenario requires it, except
#: for ``perfect``: :func:`default_tracking_gain`).
DEFAULT_TRACKING_GAIN = 2.0
#: Speed limit [m/s].
DEFAULT_MAX_SPEED = 1.0
#: Acceleration limit [m/s^2] (double integrator; the unicycle's forward speed rate).
DEFAULT_MAX_ACCEL = 2.0
#: The unicycle's look-ahead distance L [m].
DEFAULT_LOOK_AHEAD = 0.2
#: The unicycle's yaw rate limit [rad/s].
DEFAULT_MAX_TURN_RATE = 3.0


def critical_damping(tracking_gain: float) -> float:
    """The double integrator's default velocity gain k_d = 2 k [1/s] (critical damping) for a
    tracking gain k [1/s]."""
    return 2.0 * float(tracking_gain)


def default_tracking_gain(model_type: str, control_hz: float) -> float:
    """The tracking gain k [1/s] of a model given without one: ``perfect`` ignores it and gets
    ``control_hz`` (k dt = 1, the largest stable Euler gain); every other model
    :data:`DEFAULT_TRACKING_GAIN`."""
    return float(control_hz) if model_type == 'perfect' else DEFAULT_TRACKING_GAIN


# --- coordination laws (law; the robot node's law parameters) ---------------------------------
#: The coordination law of a robot configured without one [``law.type``].
DEFAULT_LAW_TYPE = 'gradient'
#: alpha_i of eq. (7) [1/m].
DEFAULT_ALPHA = 1.0
#: The social potential's pair equilibrium distance d [m] of a robot configured outside a
#: scenario (a scenario's ``social_potential`` law requires ``spacing``).
DEFAULT_POTENTIAL_SPACING = 1.0
#: The social potential's repulsion width l as a fraction of the spacing d [1].
DEFAULT_REPULSION_WIDTH_FRACTION = 0.5
#: The social potential's energy gain k [1].
DEFAULT_POTENTIAL_GAIN = 1.0
#: The fraction w of the sensing range the cut-off tapers over [1].
DEFAULT_POTENTIAL_TAPER = 0.2
#: The gain k0 of the tether to the virtual leader [1].
DEFAULT_POTENTIAL_LEADER_GAIN = 0.0


def default_repulsion_width(spacing: float) -> float:
    """The social potential's default repulsion width l = d / 2 [m] for a spacing d [m]."""
    return DEFAULT_REPULSION_WIDTH_FRACTION * float(spacing)


# --- sensing (sensing; the sensor simulator's parameters) -------------------------------------
#: Position noise std per axis at zero range [m].
DEFAULT_NOISE_STD = 0.0
#: Additional noise std per metre of range [m/m].
DEFAULT_NOISE_STD_PER_M = 0.0
#: Detection probability at zero range and at the sensing range [1].
DEFAULT_P_NEAR = 1.0
DEFAULT_P_FAR = 1.0
#: Field of view [rad]: all around.
DEFAULT_FOV = 2.0 * math.pi
#: Delay of the sensed world [s].
DEFAULT_LATENCY = 0.0
#: Seed of the noise and detection draws.
DEFAULT_SEED = 0

# --- timing ------------------------------------------------------------------------------------
#: Inputs older than this are stale [s].
DEFAULT_STALE_TIMEOUT = 1.0
