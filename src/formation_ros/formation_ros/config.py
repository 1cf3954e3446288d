"""What a node's validated configuration raises, and the checks every config dataclass makes.

No rclpy here: the config dataclasses (``formation_coordinator.nodes.config``,
``robot_agent.config``, ``range_sensor_sim.config``) are built and tested without ROS. A node
builds its one config from its declared parameters; :func:`formation_ros.node_main.spin_nodes`
reports a :class:`ConfigError` (or a ``ScenarioError`` of its scenario file) as one fatal line and
exit code 2. Any other exception is a bug and surfaces as one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .names import CLOCK_MODES


class ConfigError(ValueError):
    """A node parameter is invalid; the message names parameter, value and rule."""


def finite(name: str, value: float, rule: str = '') -> float:
    """``value`` as a float if it is finite (and ``rule`` is a comparison it must pass), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f'{name} must be a finite number{rule and " " + rule}, got {value!r}')
    return float(value)


def positive(name: str, value: float) -> float:
    """A finite number > 0."""
    v = finite(name, value, '> 0')
    if not v > 0:
        raise ConfigError(f'{name} must be a finite number > 0, got {value!r}')
    return v


def non_negative(name: str, value: float) -> float:
    """A finite number >= 0."""
    v = finite(name, value, '>= 0')
    if not v >= 0:
        raise ConfigError(f'{name} must be a finite number >= 0, got {value!r}')
    return v


def one_of(name: str, value, choices: Sequence) -> object:
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise ConfigError(f'{name} must be one of {tuple(choices)}, got {value!r}')
    return value


def clock_mode(value: str, name: str = 'clock_mode') -> str:
    """``'lockstep'`` or ``'wall'`` (README, "Lock-step and wall time")."""
    return one_of(name, value, CLOCK_MODES)


def hosted_robot_ids(value: Sequence[int], ids: Sequence[int], name: str = 'hosted_robot_ids') -> tuple[int, ...]:
    """Robots a lock-step ``robot_host`` steps (their poses and statuses also come batched on
    ``/formation/robot_states``): distinct ids of the run's ``ids``."""
    hosted = tuple(int(i) for i in value)
    unknown = sorted(set(hosted) - {int(i) for i in ids})
    if unknown or len(set(hosted)) != len(hosted):
        raise ConfigError(f'{name} must be distinct ids of the run\'s robots {list(ids)}, got {list(hosted)}')
    return hosted


def hosted_parameter(hosted: Sequence[int]) -> dict:
    """The ``hosted_robot_ids`` parameter of a node's overrides, when there are any (an empty
    integer array is not a ROS parameter value: left unset, the node reads ``[]``)."""
    return {'hosted_robot_ids': [int(i) for i in hosted]} if hosted else {}


def core_error(exc: ValueError, parameters: dict[str, str]) -> ConfigError:
    """A core object's ValueError (``'<field> must ...'``) as a ConfigError naming the node's parameter.

    ``parameters`` maps the core's field names to the node's parameter names; the rule is the core's.
    """
    text = str(exc)
    for field in sorted(parameters, key=len, reverse=True):
        if text.startswith(field):
            return ConfigError(parameters[field] + text[len(field):])
    return ConfigError(text)


#: The executors a node process can spin in: the ``executor`` parameter of every node
#: (formation_ros.node_main). ``events``: ``rclpy.experimental.EventsExecutor`` (callbacks
#: dispatched from middleware events, no wait set rebuilt per wake: about a quarter of the
#: SingleThreadedExecutor's CPU per message, ENVIRONMENT.md); ``single_threaded``: rclpy's
#: ``SingleThreadedExecutor``, the stable one (the EventsExecutor is experimental in Jazzy), for a
#: platform or an rclpy release where the former misbehaves.
EXECUTORS = ('events', 'single_threaded')
EXECUTOR_PARAMETER = 'executor'
DEFAULT_EXECUTOR = 'events'
