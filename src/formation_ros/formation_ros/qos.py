"""QoS profiles, defined once and used by publishers, subscribers and the recorder.

Which stream uses which (README, "QoS"):

* ``STREAM_QOS`` (reliable, keep last 10): wall-time streams between live nodes: pose,
  reference, status, neighbours, leader state, sensing graph, formation status.
* ``LOCKSTEP_QOS`` (reliable, keep last 1000): the same streams in a lock-step run, where every
  tick's message matters: a node acts on the message with the stamp it expects, never "the
  latest", so nothing may be overwritten before it is taken, by the next node or by the
  recorder (1000 ticks is 50 s at 20 Hz of slack for a slow reader).
* ``RECORDER_QOS`` (reliable, keep last 1000): the recorder's subscriptions, deep enough that a
  burst is written, not overwritten, while the recorder is busy.
* ``LATCHED_QOS``: one-shot commands (the start signal), kept for late joiners.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

LOCKSTEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

RECORDER_QOS = LOCKSTEP_QOS

LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def stream_qos(clock_mode: str) -> QoSProfile:
    """The profile of the graph's streams in ``clock_mode`` (``'lockstep'`` or ``'wall'``)."""
    return LOCKSTEP_QOS if clock_mode == 'lockstep' else STREAM_QOS
