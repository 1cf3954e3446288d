"""QoS profiles, defined once and used by publishers, subscribers and the recorder.

Which stream uses which, and why (docs/qos.md has the table):

* ``STREAM_QOS`` (reliable, transient local, keep last 1000): every wall-time **publisher** of
  the graph's streams (pose, reference, status, neighbours, neighbour sets, leader state, sensing
  graph, formation status). Reliable so that a reliable reader (the recorder) gets every sample:
  the writer keeps what that reader has not acknowledged, up to 1000 samples (50 s at 20 Hz), and
  re-sends it. Transient local so that a reader that matches the writer late gets the writer's
  last 1000 samples too: a restarted robot publishes before the recorder has discovered it (up to
  seconds on a loaded machine), and without it those samples would never reach the bag. Only the
  recorder asks for that history (it subscribes transient local when every publisher offers it);
  every other reader is volatile and gets nothing old. A best-effort reader of the same writer
  takes only what arrives.
* ``LATEST_QOS`` (best effort, keep last 1): the wall-time **control inputs**, where a node
  only wants the newest value (a robot's neighbours and leader state, the sensor's poses, the
  leader's and monitor's statuses). A lost or late sample is superseded by the next one within
  a period, instead of being repaired after a heartbeat (Fast DDS: 3 s) and delivered in order
  behind it, which stalls a reliable reader for seconds under load. Matches a reliable writer.
* ``BATCH_LATEST_QOS`` (best effort, keep last 64): the wall-time input ``/formation/robot_states``,
  which carries many robots' poses, a robot_host's instants one message each: the newest value
  of each robot may be in any of the last few messages, so a reader keeps more than one.
* ``LOCKSTEP_QOS`` (reliable, keep last 1000): every stream of a lock-step run, publishers and
  subscribers, where a node acts on the message with the stamp it expects, never "the
  latest", so nothing may be overwritten before it is taken (1000 ticks of slack).
* ``RECORDER_QOS`` (reliable, keep last 1000): the recorder's subscriptions, so that a burst is
  written, not overwritten, while the recorder is busy; with a reliable writer nothing is lost.
* ``WATCH_QOS`` (reliable, volatile, keep last 1000): readers that want every sample from now on
  but no history (the runner's watcher, markers).
* ``COMMAND_QOS`` (reliable, volatile, keep last 10, the ROS default): ``cmd_vel`` to a base, so
  that a base driver never receives a command that was meant for an earlier instant.
* ``LATCHED_QOS``: one-shot commands (the start signal), kept for late joiners.

:func:`stream_qos`, :func:`input_qos` and :func:`batch_input_qos` pick the publisher and the control-input profile of a
clock mode, so a node never spells a profile out.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Publisher depth of the reliable streams: samples a slow reliable reader may be behind [samples].
STREAM_DEPTH = 1000

def _keep_last(depth: int, reliability: ReliabilityPolicy,
               durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


STREAM_QOS = _keep_last(STREAM_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)

WATCH_QOS = _keep_last(STREAM_DEPTH, ReliabilityPolicy.RELIABLE)

COMMAND_QOS = _keep_last(10, ReliabilityPolicy.RELIABLE)

LATEST_QOS = _keep_last(1, ReliabilityPolicy.BEST_EFFORT)

BATCH_LATEST_QOS = _keep_last(64, ReliabilityPolicy.BEST_EFFORT)

#: Both sides of every lock-step stream. Transient local: a node restarted at tick k (a robot
#: killed and brought back, ``--respawn``) gets the ticks it missed from the writers' history,
#: and takes those from tick k on; at the start the barrier re-announces tick 0 anyway.
LOCKSTEP_QOS = _keep_last(STREAM_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)

#: The recorder's base profile (volatile: made transient local per topic only when every writer is,
#: ``formation_coordinator.nodes.recorder.subscription_qos``).
RECORDER_QOS = _keep_last(STREAM_DEPTH, ReliabilityPolicy.RELIABLE)

LATCHED_QOS = _keep_last(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)


def stream_qos(clock_mode: str) -> QoSProfile:
    """The profile of the graph's stream publishers in ``clock_mode`` (``'lockstep'`` or ``'wall'``)."""
    if clock_mode == 'lockstep':
        return LOCKSTEP_QOS
    return STREAM_QOS


def input_qos(clock_mode: str) -> QoSProfile:
    """The profile of a control input's subscription in ``clock_mode``: every tick's message in
    lock-step, the latest one on wall time."""
    if clock_mode == 'lockstep':
        return LOCKSTEP_QOS
    return LATEST_QOS


def batch_input_qos(clock_mode: str) -> QoSProfile:
    """The profile of a subscription to a batch of many robots' inputs (``/formation/robot_states``):
    every tick's message in lock-step, the last few on wall time."""
    if clock_mode == 'lockstep':
        return LOCKSTEP_QOS
    return BATCH_LATEST_QOS
