"""Many robot agents in one process: one :class:`RobotAgentNode` per robot, one executor.

For swarms larger than one process per robot allows on a machine (see bench/). Parameters
(of the host node ``robot_host``): ``scenario_file`` (the scenario YAML), ``robot_ids`` (the
robots to host) and ``clock_mode``. Each robot node gets the parameters the runner would pass to
its own process (:func:`robot_agent.config.robot_parameters`) and its namespace ``/robot_<id>``.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_ros import names
from formation_ros.node_main import ParameterReader, spin_nodes

from .config import HostConfig, robot_parameters
from .node import RobotAgentNode


def read_config(p: ParameterReader) -> HostConfig:
    """Declare the host's parameters and build its config."""
    return HostConfig(
        scenario_file=p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML the robots come from'),
        robot_ids=p.get('robot_ids', Parameter.Type.INTEGER_ARRAY, 'ids of the robots this process hosts'),
        clock_mode=p.get('clock_mode', 'wall', "'wall' or 'lockstep': the robots' clock mode (README)"),
    )


class RobotHostNode(Node):
    """The host of several robots; ``kwargs`` go to :class:`rclpy.node.Node`, and its context to the robots."""

    def __init__(self, **kwargs) -> None:
        super().__init__('robot_host', **kwargs)
        self.config = cfg = read_config(ParameterReader(self))
        use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.robots = []
        for robot_id in cfg.robot_ids:
            values = robot_parameters(cfg.scenario, robot_id, cfg.clock_mode)
            values['use_sim_time'] = use_sim_time
            self.robots.append(RobotAgentNode(namespace=names.robot_namespace(robot_id), context=self.context,
                                              parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]))
        self.get_logger().info(f'hosting {len(cfg.robot_ids)} robots {list(cfg.robot_ids)} from {cfg.scenario_file}')


def build_robot_nodes() -> list[Node]:
    host = RobotHostNode()
    return [host, *host.robots]


def main(args=None) -> None:
    sys.exit(spin_nodes(build_robot_nodes, 'robot_host', args))
