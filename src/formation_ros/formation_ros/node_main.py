"""One way to run a node: init, build, spin, treat Ctrl-C/SIGTERM as normal, shut down.

A configuration error while building the node (a :class:`~formation_ros.config.ConfigError`
from its config dataclass or a parameter outside its declared range, or a ``ScenarioError`` of
its scenario file) is one fatal log line naming the parameter, value and rule, then exit code 2.
Any other exception is a bug: it propagates with its traceback.

Every node class of the graph is written the same way (as in ros2/demos): ``__init__(**kwargs)``
passed to :class:`rclpy.node.Node` (so it takes ``parameter_overrides`` and ``context`` and can
share a process), parameters declared with :class:`ParameterReader` (description, and a range
where numeric), one validated frozen config dataclass built from them, then publishers,
subscriptions and timers, then one info line.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from formation_core.scenario import ScenarioError

from .config import DEFAULT_EXECUTOR, EXECUTOR_PARAMETER, EXECUTORS, ConfigError


def make_executor(kind: str = DEFAULT_EXECUTOR, context=None) -> Executor:
    """An executor of ``kind`` (one of :data:`EXECUTORS`). Both run sim-time timers (on ``/clock``
    jumps) and steady-clock timers, which lock-step uses; spin them with :func:`spin_until_shutdown`.

    Raises:
        ConfigError: ``kind`` is not one of :data:`EXECUTORS`.
    """
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    raise ConfigError(f'{EXECUTOR_PARAMETER} must be one of {", ".join(EXECUTORS)}, got {kind!r}')


def executor_kind(node: Node) -> str:
    """The ``executor`` parameter of ``node`` (declared if it is not yet, default ``events``): the
    executor its process spins in (:data:`~formation_ros.config.EXECUTORS`). A process of several
    nodes (robot_host) reads it from its first node.

    Raises:
        ConfigError: the value is not one of :data:`~formation_ros.config.EXECUTORS`.
    """
    if not node.has_parameter(EXECUTOR_PARAMETER):
        ParameterReader(node).get(EXECUTOR_PARAMETER, DEFAULT_EXECUTOR,
                                  'executor the process spins in: events (rclpy.experimental.EventsExecutor, '
                                  'the default) or single_threaded (rclpy.executors.SingleThreadedExecutor)')
    kind = node.get_parameter(EXECUTOR_PARAMETER).value
    if kind not in EXECUTORS:
        raise ConfigError(f'{EXECUTOR_PARAMETER} must be one of {", ".join(EXECUTORS)}, got {kind!r}')
    return kind


#: Longest wait of one spin_once [s]: only how soon a shutdown is noticed if nothing else happens.
SPIN_ONCE_TIMEOUT_S = 0.5


def spin_until_shutdown(executor: Executor, context=None, batch_s: float = 0.0,
                        progress: Callable[[], int] | None = None, stop: threading.Event | None = None) -> None:
    """Spin ``executor`` until its context shuts down (SIGINT, SIGTERM, ``rclpy.shutdown``) or
    ``stop`` is set.

    ``batch_s`` > 0 with an EventsExecutor and a ``progress()`` count of the callbacks run: sleep
    that long, then run what came meanwhile, ``spin_once(timeout_sec=0)`` after
    ``spin_once(timeout_sec=0)`` while each runs a callback (one call runs one entity's events:
    every message queued for one subscription), instead of waking for each message. For a node
    whose callbacks only store what arrives (the recorder: its log time is the middleware's
    receive time, not its callback's), a wake per ``batch_s`` replaces a wake per message.
    ``stop`` (set by a signal handler, :func:`spin_nodes`) ends the sleep at once, and what came
    before it still runs: every sample the middleware acknowledged reaches its callback, though
    the stop comes within ``batch_s`` of it (a context shut down first could not run them).

    One ``spin_once`` at a time: the pinned rclpy 7.1.6 EventsExecutor's ``spin()`` neither runs
    timers nor returns on SIGINT (measured here), its ``spin_once(timeout_sec)`` does both. An
    exception from a callback that ran while the context was shutting down ends the spin as a
    shutdown; one while it stays up propagates (a bug). The EventsExecutor can raise a moment
    before the context reports the shutdown (``RuntimeError: Unable to convert call argument``
    from an event of an entity being torn down by SIGINT, about one monitor stop in seven), so an
    exception is a shutdown if the context goes down within :data:`SHUTDOWN_GRACE_S`.
    """
    batched = batch_s > 0 and progress is not None and not isinstance(executor, SingleThreadedExecutor)
    while rclpy.ok(context=context):
        try:
            if batched:
                if stop is None:
                    time.sleep(batch_s)
                stopping = stop is not None and stop.wait(batch_s)
                _run_pending(executor, progress, context)
                if stopping:
                    return
            elif stop is not None and stop.is_set():
                return
            else:
                executor.spin_once(timeout_sec=SPIN_ONCE_TIMEOUT_S)
        except (KeyboardInterrupt, ExternalShutdownException):
            return
        except Exception:
            if _shutting_down(context):
                return
            raise


def _run_pending(executor: Executor, progress: Callable[[], int], context) -> None:
    """``spin_once(timeout_sec=0)`` while each call runs a callback (``progress()`` advances)."""
    while True:
        before = progress()
        executor.spin_once(timeout_sec=0.0)
        if progress() == before or not rclpy.ok(context=context):
            return


#: How long an exception in spin_once waits for the context to report a shutdown under way [s].
SHUTDOWN_GRACE_S = 1.0


def _shutting_down(context) -> bool:
    """The context goes down within SHUTDOWN_GRACE_S (steady clock)."""
    deadline = time.monotonic() + SHUTDOWN_GRACE_S
    while rclpy.ok(context=context):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def spin_nodes(build: Callable[[], list[Node]], name: str, args=None, batch_s: float = 0.0,
               stop: threading.Event | None = None) -> int:
    """Build nodes with ``build()`` and spin them in one executor (:func:`make_executor`, of the
    kind the first node's ``executor`` parameter names: :func:`executor_kind`) until shutdown.

    ``batch_s`` > 0: :func:`spin_until_shutdown` in batches, with the nodes' ``callbacks_run``
    counts as its progress. SIGINT and SIGTERM then set a stop event instead of rclpy's handler
    shutting the context down, so that the last batch still runs before the nodes are destroyed:
    a recorder stopped right after a publisher's samples were acknowledged records them all.
    ``stop``: that event, the caller's (its nodes may watch it: the recorder's close watchdog),
    also without batches.
    """
    if stop is None and batch_s > 0:
        stop = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if stop else SignalHandlerOptions.ALL)
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS} if stop else {}
    nodes: list[Node] = []
    try:
        try:
            nodes = build()
            kind = executor_kind(nodes[0]) if nodes else DEFAULT_EXECUTOR
        except (ConfigError, ScenarioError) as exc:
            rclpy.logging.get_logger(name).fatal(f'invalid configuration: {exc}')
            return 2
        executor = make_executor(kind)
        rclpy.logging.get_logger(name).info(f'spinning {len(nodes)} node(s) in the {kind} executor '
                                            f'({type(executor).__name__})')
        for node in nodes:
            executor.add_node(node)
        spin_until_shutdown(executor, batch_s=batch_s, stop=stop,
                            progress=lambda: sum(getattr(node, 'callbacks_run', 0) for node in nodes))
        return 0
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


#: The signals that stop a batched spin (:func:`spin_nodes`), as rclpy's own handler takes them.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def main_for(node_class: type[Node], name: str, batch_s: Callable[[], float] | None = None) -> Callable[[], None]:
    """A console-script ``main`` that runs one ``node_class`` (``batch_s()``, read at the start:
    :func:`spin_until_shutdown`'s batch period)."""
    def main(args=None) -> None:
        sys.exit(spin_nodes(lambda: [node_class()], name, args, batch_s() if batch_s else 0.0))
    return main


#: A warning a node would repeat every tick or every message goes out at most this often [s].
WARN_PERIOD_S = 5.0


class LogThrottle:
    """At most one log line per ``period_s`` [s; steady clock] for each ``key``: ``if
    throttle.due('hold'): logger.warn(...)``.

    rclpy's own ``throttle_duration_sec`` finds its caller on the stack with ``inspect`` (the
    source file, its real path) on every call, before the throttle says no: about 0.7 ms a call
    that logs nothing on this project's 2-core machines, on a tick that costs about as much. So a node
    checks here first, and the message is not even formatted when it is not due.
    """

    def __init__(self, period_s: float = WARN_PERIOD_S) -> None:
        self.period_s = period_s
        self._last: dict[str, float] = {}

    def due(self, key: str) -> bool:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            return False
        self._last[key] = now
        return True


class DropCounter:
    """The bad inputs a node dropped: ``drops(what, exc)`` counts one and logs ``dropped WHAT (N so
    far): REASON`` at most every 5 s (a flood of bad messages must not flood the log, nor cost a
    stack walk each: :class:`LogThrottle`); ``count`` is the total (a robot reports it in its status),
    from ``start`` (a restarted robot continues its last status' count)."""

    def __init__(self, node: Node, start: int = 0) -> None:
        self._logger = node.get_logger()
        self._throttle = LogThrottle()
        self.count = int(start)

    def __call__(self, what: str, exc: Exception) -> None:
        self.count += 1
        if self._throttle.due('drop'):
            self._logger.warn(f'dropped {what} ({self.count} so far): {exc}')


class ParameterReader:
    """Declare a node's parameters with descriptors (and ranges), and read them."""

    def __init__(self, node: Node) -> None:
        self._node = node

    def get(self, name: str, default, description: str, low: float | None = None, high: float | None = None):
        """Declare ``name`` and return its value.

        ``default`` is a value (its type is the parameter's type) or a ``Parameter.Type`` for a
        required parameter or an array that may be empty; a required one left unset raises
        :class:`ConfigError`. ``low``/``high``: the inclusive range of a numeric parameter
        (``FloatingPointRange`` for a float default, ``IntegerRange`` for an int), shown by
        ``ros2 param describe`` and enforced by rclpy; a value outside it, or of the wrong type,
        raises :class:`ConfigError`. Strict rules (``> 0``) are the config dataclass's.
        """
        descriptor = ParameterDescriptor(description=description, read_only=True)
        bounds = 'its range'
        if low is not None or high is not None:
            if isinstance(default, bool) or not isinstance(default, (int, float)):
                raise TypeError(f'parameter {name}: a range needs a numeric default, got {default!r}')
            if isinstance(default, float):
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float('-inf') if low is None else float(low),
                    to_value=float('inf') if high is None else float(high), step=0.0)]
            else:
                descriptor.integer_range = [IntegerRange(
                    from_value=-2**63 if low is None else int(low), to_value=2**63 - 1 if high is None else int(high),
                    step=1)]
            bounds = f'[{"-inf" if low is None else low}, {"inf" if high is None else high}]'
            descriptor.additional_constraints = f'in {bounds}'
        try:
            param = self._node.declare_parameter(name, default, descriptor)
        except InvalidParameterValueException as exc:
            raise ConfigError(f'{name} must be in {bounds} (rclpy: {exc})') from None
        except InvalidParameterTypeException as exc:
            raise ConfigError(f'{name} has the wrong type: {exc}') from None
        value = param.value
        if value is None:
            raise ConfigError(f'parameter {name} is required: {description}')
        if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            return list(value)
        return value

    def optional_array(self, name: str, kind, description: str) -> list:
        """An array parameter of ``Parameter.Type`` ``kind`` that may be left unset: ``[]`` then.

        Raises:
            ConfigError: the parameter is given with another type.
        """
        try:
            return self.get(name, kind, description)
        except ConfigError:
            if not self._node.has_parameter(name):
                raise                                     # not declared: a value of the wrong type
            return []                                     # declared, not given
