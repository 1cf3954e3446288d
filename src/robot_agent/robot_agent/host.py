"""Many robot agents in one process: one :class:`RobotAgentNode` per robot, one executor.

For swarms larger than one process per robot allows on a machine (see bench/). Parameters
(of the host node ``robot_host``): ``scenario_file`` (the scenario YAML) and ``robot_ids`` (the
robots to host). Each robot node gets the parameters the runner would pass to its own process
(:func:`robot_agent.config.robot_parameters`) and its namespace ``/robot_<id>``.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_core.scenario import load_scenario
from formation_ros import names
from formation_ros.node_main import ConfigError, ParameterReader, spin_nodes

from .config import robot_parameters
from .node import RobotAgentNode


def build_robot_nodes() -> list[Node]:
    host = Node('robot_host')
    p = ParameterReader(host)
    scenario_file = p.get('scenario_file', Parameter.Type.STRING, 'scenario YAML the robots come from')
    ids = p.get('robot_ids', Parameter.Type.INTEGER_ARRAY, 'ids of the robots this process hosts')
    clock_mode = p.get('clock_mode', 'wall', "'wall' or 'lockstep': the robots' clock mode (README)")
    scenario = load_scenario(scenario_file)
    if not ids:
        raise ConfigError('robot_ids must list at least one robot')
    nodes: list[Node] = [host]
    for robot_id in ids:
        values = robot_parameters(scenario, int(robot_id), clock_mode)
        values['use_sim_time'] = bool(host.get_parameter('use_sim_time').value)
        overrides = [Parameter(k, value=v) for k, v in values.items()]
        nodes.append(RobotAgentNode(namespace=names.robot_namespace(robot_id), parameter_overrides=overrides))
    host.get_logger().info(f'hosting {len(ids)} robots {list(ids)} from {scenario_file}')
    return nodes


def main(args=None) -> None:
    sys.exit(spin_nodes(build_robot_nodes, 'robot_host', args))
