"""Shared fixtures of the integration tests: a held DDS domain, in-process nodes, graph runs on it.

``domain_lease``: an exclusive ROS_DOMAIN_ID held for the whole test (never released and
re-leased, so no other test's graph can take it in between). ``in_process``: nodes built in this
process with parameter overrides, in their own rclpy Context on that domain, spun with a
deadline; the environment it needs (LOCALHOST discovery) is set for that test only and restored
after it (monkeypatch), so no test leaks environment into the next. ``run_graph``: :func:`formation_coordinator.runner.run_scenario` on that domain.
``background_run``: such a run in a thread (the fault tests kill its nodes meanwhile), always
waited for at teardown, so a test that fails early leaves no graph running.
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from formation_coordinator.runner import RunOptions, run_scenario
from formation_coordinator.runner.processes import lease_domain

from .fault_helpers import BackgroundRun


@pytest.fixture
def background_run(domain_lease):
    """``background_run(scenario_path, options) -> BackgroundRun``, started on the test's domain. At
    teardown every run is waited for (it ends after its duration and stops its nodes): a test that
    fails before :meth:`BackgroundRun.join` must not leave its graph running into the next test,
    nor orphaned when pytest exits."""
    runs: list[BackgroundRun] = []

    def start(scenario_path, options: RunOptions) -> BackgroundRun:
        run = BackgroundRun(scenario_path, options, domain_lease).start()
        runs.append(run)
        return run
    yield start
    for run in runs:
        run.wait_ended()


@pytest.fixture
def domain_lease():
    """A domain id leased for this test and released after it."""
    lease = lease_domain()
    try:
        yield lease
    finally:
        lease.release()


#: The environment of an in-process graph, as of every process of a run (rcl reads it at init).
IN_PROCESS_ENVIRONMENT = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


class InProcessGraph:
    """Nodes of one test in one rclpy Context on a leased domain, one executor, a deadline on every wait.

    The caller sets :data:`IN_PROCESS_ENVIRONMENT` before and restores it after (the ``in_process``
    fixture does, with monkeypatch): this class does not touch ``os.environ``.
    """

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list[Node] = []

    def add(self, node_class: Callable[..., Node], **parameters) -> Node:
        """``node_class(parameter_overrides=..., context=...)``, spun by this graph's executor."""
        node = node_class(context=self.context,
                          parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, name: str = 'probe') -> Node:
        """A plain node for the test's own publishers and subscriptions."""
        node = Node(name, context=self.context)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``condition()``; fail naming ``what`` after ``timeout`` seconds (steady clock)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'not within {timeout:g} s: {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` (to show that something does not happen)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def in_process(domain_lease, monkeypatch):
    """An :class:`InProcessGraph` on the test's leased domain; every node destroyed after the test,
    then its environment (:data:`IN_PROCESS_ENVIRONMENT`) restored."""
    for name, value in IN_PROCESS_ENVIRONMENT.items():
        monkeypatch.setenv(name, value)
    graph = InProcessGraph(domain_lease.domain_id)
    try:
        yield graph
    finally:
        graph.close()


@pytest.fixture
def run_graph(domain_lease, tmp_path) -> Callable[..., tuple[pathlib.Path, dict]]:
    """``run_graph(scenario_path, name='run', **options) -> (run folder, summary)`` on the test's held domain."""
    def run(scenario_path, name: str = 'run', **options) -> tuple[pathlib.Path, dict]:
        out = tmp_path / name
        options.setdefault('quiet', True)
        return out, run_scenario(scenario_path, RunOptions(out_dir=out, **options), lease=domain_lease)
    return run

