"""Switches for the wall-time data path's optimisations, so that a benchmark can measure each one.

Every lever is on unless the environment variable ``FORMATION_WALL_LEVERS`` says otherwise; a run
started by the runner passes its environment on to every node, so ``bench/scale.py --levers``
sets it per configuration (bench/README.md, "Levers"). The value is a comma-separated list:
``all`` (the default), ``none``, lever names (only those on), or ``no-name`` (or ``-name``) items
(all but those).

* ``events_executor``: nodes spin in ``rclpy.experimental.EventsExecutor`` instead of the
  ``SingleThreadedExecutor`` (formation_ros.node_main).
* ``latest_qos``: wall-time control inputs subscribe best effort, keep last 1 (``LATEST_QOS``) and
  publishers keep 1000 samples for the recorder (``STREAM_QOS``); off: reliable, keep last 10 on
  both sides (formation_ros.qos).
* ``event_triggered``: a wall-time robot steps when its neighbour set arrives and publishes its
  pose half a sensor period later; its timer is a watchdog. Off: it steps on its own timer
  (robot_agent.node).
* ``lean_nodes``: the robots hosted by ``robot_host`` have no parameter services, no /rosout
  and no type description service (robot_agent.host).
* ``batched_host``: ``robot_host`` subscribes once to ``/formation/neighbour_sets`` and once to
  the leader state and steps its robots in one batch (robot_agent.host), in lock-step too.
* ``polled_leader``: a wall-time robot process takes the newest leader state when it steps,
  from a subscription no executor serves, instead of waking for each state (formation_ros.polled,
  robot_agent.node). Hosted robots share one leader subscription anyway.
* ``polled_status``: on wall time the leader and the monitor take every robot's newest status at
  their own tick, from subscriptions no executor serves, instead of waking for each of the N
  statuses a tick (formation_ros.polled).
* ``phased_pose``: an event-triggered robot process sends its pose half a period after the stamp
  of the neighbour set it stepped on (the sensor's tick), not half a period after its step, so
  that a late step does not make the pose miss the sensor's next tick (robot_agent.node).
* ``polled_pose``: on wall time range_sensor_sim takes every robot's newest pose at its tick (and,
  while a round of poses is incomplete, every fifth of its wait), instead of waking for each of
  the N poses a tick (formation_ros.polled, range_sensor_sim.node).
* ``drained_recorder``: the recorder process sleeps 20 ms, then runs every callback that came
  meanwhile, instead of waking for each message (formation_ros.node_main, the recorder); its log
  times are the middleware's receive times either way.
* ``rosbags_decode``: polled inputs (``polled_leader``, ``polled_status``, ``polled_pose``) are
  taken serialized and decoded by rosbags (formation_bag.CdrCodec) instead of as rclpy's
  generated objects (formation_ros.polled).
* ``rosbags_wire``: a robot takes its neighbour set serialized and decodes it with rosbags, and
  publishes its status, pose and reference, and range_sensor_sim each robot's set, as rosbags'
  CDR of one dataclass filled anew each time instead of rclpy's generated objects
  (formation_ros.wire).
* ``on_demand``: a robot's ``reference`` and a hosted robot's own ``neighbours`` set (duplicates
  of the status and of ``/formation/neighbour_sets``), and on wall time with no hosted robot
  ``/formation/neighbour_sets`` (a duplicate of the per-robot sets), are published only while a
  node other than the recorder subscribes (formation_ros.demand); a robot process's set always
  goes out.

None of them changes what a lock-step run computes: lock-step streams keep ``LOCKSTEP_QOS``, and
its robots, sensor and leader act on ticks whatever the executor. ``batched_host`` steps a
lock-step host's robots in one batch, whose rows equal each robot's own step to rounding (the
sums run over padded rows), and ``on_demand`` leaves out only topics no node acts on.
"""

from __future__ import annotations

import os

ENVIRONMENT_VARIABLE = 'FORMATION_WALL_LEVERS'
LEVERS = ('events_executor', 'latest_qos', 'event_triggered', 'lean_nodes', 'batched_host', 'on_demand',
          'polled_leader', 'polled_status', 'polled_pose', 'phased_pose', 'drained_recorder', 'rosbags_decode',
          'rosbags_wire')


def parse(text: str | None) -> frozenset[str]:
    """The levers that are on for a ``FORMATION_WALL_LEVERS`` value (None or empty: all).

    Raises:
        ValueError: an item is not a lever name (the message names it and the known levers).
    """
    items = [item.strip() for item in (text or 'all').split(',') if item.strip()]
    on: set[str] = set()
    off: set[str] = set()
    for item in items:
        negated = item.startswith(('-', 'no-'))
        name = item.removeprefix('-') if item.startswith('-') else item.removeprefix('no-')
        if name in ('all', 'none') and not negated:
            on |= set(LEVERS) if name == 'all' else set()
            continue
        if name not in LEVERS:
            raise ValueError(f'{ENVIRONMENT_VARIABLE}: unknown lever {name!r} in {text!r}; levers are '
                             f'{", ".join(LEVERS)} (or all, none, no-name)')
        (off if negated else on).add(name)
    if off and not on:
        on = set(LEVERS)
    return frozenset(on - off)


_ENABLED: frozenset[str] | None = None


def _known(name: str) -> str:
    if name not in LEVERS:
        raise ValueError(f'unknown lever {name!r}; levers are {", ".join(LEVERS)}')
    return name


def enabled_in(environment, name: str) -> bool:
    """Whether lever ``name`` is on in the processes started with ``environment`` (read now)."""
    return _known(name) in parse(environment.get(ENVIRONMENT_VARIABLE))


def enabled(name: str) -> bool:
    """Whether lever ``name`` is on in this process (read from the environment once)."""
    global _ENABLED
    _known(name)
    if _ENABLED is None:
        _ENABLED = parse(os.environ.get(ENVIRONMENT_VARIABLE))
    return name in _ENABLED
