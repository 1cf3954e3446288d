"""One way to run a node: init, build, spin, treat Ctrl-C/SIGTERM as normal, shut down.

A configuration error while building the node (a bad parameter) is one fatal log line naming
the parameter, value and rule, then exit code 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor


class ConfigError(ValueError):
    """A node parameter is invalid; the message names parameter, value and rule."""


def spin_nodes(build: Callable[[], list[Node]], name: str, args=None) -> int:
    """Build nodes with ``build()`` and spin them in one single-threaded executor until shutdown."""
    rclpy.init(args=args)
    nodes: list[Node] = []
    try:
        try:
            nodes = build()
        except (ConfigError, ValueError) as exc:
            rclpy.logging.get_logger(name).fatal(f'invalid configuration: {exc}')
            return 2
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        try:
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def main_for(node_class: type[Node], name: str) -> Callable[[], None]:
    """A console-script ``main`` that runs one ``node_class``."""
    def main(args=None) -> None:
        sys.exit(spin_nodes(lambda: [node_class()], name, args))
    return main


class ParameterReader:
    """Declare a node's parameters with descriptors, and read them."""

    def __init__(self, node: Node) -> None:
        self._node = node

    def get(self, name: str, default, description: str):
        """Declare ``name`` and return its value.

        ``default`` is a value (its type is the parameter's type) or a ``Parameter.Type`` for a
        required parameter or an array that may be empty; a required one left unset raises
        :class:`ConfigError`.
        """
        descriptor = ParameterDescriptor(description=description, read_only=True)
        param = self._node.declare_parameter(name, default, descriptor)
        value = param.value
        if value is None:
            raise ConfigError(f'parameter {name} is required: {description}')
        if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            return list(value)
        return value
