"""The validated configuration of the leader, monitor, markers and recorder nodes (no rclpy).

Each node declares its parameters (:class:`formation_ros.node_main.ParameterReader`) and builds
one of these frozen dataclasses from them; a bad value raises
:class:`~formation_ros.config.ConfigError` naming the parameter, the value and the rule (a bad
scenario file: ``ScenarioError``). The runner and the tests build the same parameters with the
``*_parameters`` functions below.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from formation_core.scenario import Scenario, load_scenario
from formation_ros.config import (ConfigError, clock_mode, finite, hosted_parameter, hosted_robot_ids, non_negative,
                                  positive)


@dataclass(frozen=True)
class ScenarioNodeConfig:
    """A node that reads the scenario file (``scenario_file``); ``scenario`` is the validated scenario."""

    scenario_file: str
    scenario: Scenario = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.scenario_file:
            raise ConfigError('scenario_file must be the path of a scenario YAML, got an empty string')
        object.__setattr__(self, 'scenario', load_scenario(self.scenario_file))


@dataclass(frozen=True)
class LeaderConfig(ScenarioNodeConfig):
    """The leader's parameters (see :mod:`.leader`)."""

    start_on_command: bool = False    # wait for std_msgs/Empty on /formation/start before moving
    clock_mode: str = 'wall'          # 'wall': a timer at leader_hz; 'lockstep': the run's clock
    step_timeout_s: float = 5.0       # lockstep: wall time to wait for a tick's statuses [s]
    real_time_factor: float = 0.0     # lockstep: sim time at most R x wall time; 0: as fast as possible
    duration_s: float = 0.0           # lockstep: the clock stops after this [s]; 0: the scenario's duration
    resume_s0: float = math.nan       # a restarted leader: start from this s0 (NaN: the scenario's s0_initial)
    resume_tick: int = -1             # lockstep: a restarted leader's tick j, its last state's (with resume_s0 = s0(t_j))
    hosted_ids: tuple[int, ...] = ()  # robots whose statuses come on /formation/robot_states

    def __post_init__(self) -> None:
        super().__post_init__()
        clock_mode(self.clock_mode)
        object.__setattr__(self, 'hosted_ids', hosted_robot_ids(self.hosted_ids, self.scenario.ids.tolist()))
        positive('step_timeout_s', self.step_timeout_s)
        non_negative('real_time_factor', self.real_time_factor)
        non_negative('duration_s', self.duration_s)
        if not math.isnan(self.resume_s0):
            finite('resume_s0', self.resume_s0)
        if self.clock_mode == 'lockstep' and (self.resume_tick >= 1) != (not math.isnan(self.resume_s0)):
            raise ConfigError('a restarted lock-step leader resumes resume_tick >= 1 and resume_s0, its last '
                              f'state\'s, together; got resume_tick {self.resume_tick}, resume_s0 {self.resume_s0}')
        if self.clock_mode == 'wall' and self.resume_tick != -1:
            raise ConfigError("resume_tick needs clock_mode 'lockstep' (on wall time resume_s0 alone)")

    @property
    def start_s0(self) -> float:
        """s0 at the start: ``resume_s0`` if set (a restarted leader), else the scenario's ``s0_initial``."""
        return self.scenario.leader.s0_initial if math.isnan(self.resume_s0) else float(self.resume_s0)

    @property
    def run_duration(self) -> float:
        """The lock-step run's length [s]: ``duration_s``, or the scenario's if 0."""
        return self.duration_s or self.scenario.duration


@dataclass(frozen=True)
class MonitorConfig(ScenarioNodeConfig):
    """The monitor's parameters (see :mod:`.monitor`)."""

    clock_mode: str = 'wall'          # 'wall': latest inputs; 'lockstep': one whole tick at a time
    hosted_ids: tuple[int, ...] = ()  # robots whose statuses come on /formation/robot_states
    resume_after_tick: int = -1       # lockstep: a restarted monitor's last published tick (-1: none)

    def __post_init__(self) -> None:
        super().__post_init__()
        clock_mode(self.clock_mode)
        object.__setattr__(self, 'hosted_ids', hosted_robot_ids(self.hosted_ids, self.scenario.ids.tolist()))
        if self.resume_after_tick < -1 or (self.resume_after_tick >= 0 and self.clock_mode != 'lockstep'):
            raise ConfigError("resume_after_tick must be >= 0 (or -1: not restarted) and needs clock_mode 'lockstep', "
                              f'got {self.resume_after_tick}')


@dataclass(frozen=True)
class MarkersConfig(ScenarioNodeConfig):
    """The markers node's parameters (see :mod:`.markers`)."""

    rate_hz: float = 5.0              # marker publication rate [Hz]

    def __post_init__(self) -> None:
        super().__post_init__()
        positive('rate_hz', self.rate_hz)


@dataclass(frozen=True)
class LiveViewConfig:
    """The live_view node's parameters (see :mod:`.live_view`)."""

    address: str = '0.0.0.0'          # interface of the Foxglove WebSocket server (0.0.0.0: every interface)
    port: int = 8765                  # its TCP port (0: any free port)
    discovery_period_s: float = 0.5   # topic discovery and subscription updates [s]

    def __post_init__(self) -> None:
        if not self.address:
            raise ConfigError('address must be an interface address or host name, got an empty string')
        if not 0 <= self.port <= 65535:
            raise ConfigError(f'port must be in 0..65535, got {self.port}')
        positive('discovery_period_s', self.discovery_period_s)


@dataclass(frozen=True)
class FuzzerConfig(ScenarioNodeConfig):
    """The message fuzzer's parameters (see :mod:`.fuzzer`)."""

    rate_factor: float = 10.0         # bad messages at this many times each topic's normal rate [1]
    duration_s: float = 10.0          # fuzz this long, then exit [s]
    seed: int = 0                     # seed of the random messages
    discovery_s: float = 2.0          # look for the subscribed topics this long first [s]
    huge_length: int = 20000          # length of the huge arrays and length fields
    report_file: str = ''             # JSON counts at the end ('' : log only)

    def __post_init__(self) -> None:
        super().__post_init__()
        positive('rate_factor', self.rate_factor)
        positive('duration_s', self.duration_s)
        non_negative('discovery_s', self.discovery_s)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f'seed must be an integer >= 0, got {self.seed!r}')
        if isinstance(self.huge_length, bool) or not isinstance(self.huge_length, int) or not 1 <= self.huge_length <= 10**6:
            raise ConfigError(f'huge_length must be an integer in [1, 1000000], got {self.huge_length!r}')


#: Recorded only if topic_regex names them (see RecorderConfig.wants).
ROS_INTERNAL_TOPICS = ('/rosout', '/parameter_events')


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters (see :mod:`.recorder`)."""

    output_dir: str              # the rosbag2 directory to create (absent or empty), or to continue (append)
    topic_regex: str = '.*'      # topics recorded: re.fullmatch on the absolute name
    discovery_period_s: float = 0.5
    flush_period_s: float = 0.5  # data lost on SIGKILL is at most this much [s]
    append: bool = False         # continue the bag already in output_dir in a new file
    clock_mode: str = 'wall'     # 'lockstep': a stamped message whose stamp its topic holds already is dropped

    def __post_init__(self) -> None:
        if not self.output_dir:
            raise ConfigError('output_dir must be a directory path, got an empty string')
        if self.clock_mode not in ('wall', 'lockstep'):
            raise ConfigError(f"clock_mode must be 'wall' or 'lockstep', got {self.clock_mode!r}")
        from formation_bag import BagError, check_output   # the recorder's own: the live nodes load no bag code
        try:
            check_output(self.output_dir, self.append)
        except BagError as exc:
            raise ConfigError(f'output_dir: {exc}') from None
        try:
            re.compile(self.topic_regex)
        except re.error as exc:
            raise ConfigError(f'topic_regex must be a Python regular expression, got {self.topic_regex!r}: {exc}')
        positive('discovery_period_s', self.discovery_period_s)
        if not 0.0 < positive('flush_period_s', self.flush_period_s) <= 1.0:
            raise ConfigError(f'flush_period_s must be > 0 and <= 1.0, got {self.flush_period_s}')

    def wants(self, topic: str) -> bool:
        """Whether ``topic`` is recorded: it fully matches ``topic_regex``; /rosout and
        /parameter_events only if the regex names them literally (so '.*' skips them)."""
        if not re.fullmatch(self.topic_regex, topic):
            return False
        return topic not in ROS_INTERNAL_TOPICS or topic.lstrip('/') in self.topic_regex


# --- the parameters the runner passes -----------------------------------------------------------

def leader_parameters(scenario_file: str, clock: str = 'wall', duration: float = 0.0, step_timeout: float = 5.0,
                      real_time_factor: float = 0.0, start_on_command: bool = False,
                      hosted: tuple[int, ...] = ()) -> dict:
    """The leader's ROS parameters (the fields of :class:`LeaderConfig`)."""
    return {'scenario_file': str(scenario_file), 'start_on_command': bool(start_on_command), 'clock_mode': clock,
            'duration_s': float(duration), 'step_timeout_s': float(step_timeout),
            'real_time_factor': float(real_time_factor), **hosted_parameter(hosted)}


def monitor_parameters(scenario_file: str, clock: str = 'wall', hosted: tuple[int, ...] = ()) -> dict:
    """The monitor's ROS parameters (the fields of :class:`MonitorConfig`)."""
    return {'scenario_file': str(scenario_file), 'clock_mode': clock, **hosted_parameter(hosted)}


def markers_parameters(scenario_file: str, rate_hz: float = 5.0) -> dict:
    """The markers node's ROS parameters (the fields of :class:`MarkersConfig`)."""
    return {'scenario_file': str(scenario_file), 'rate_hz': float(rate_hz)}
