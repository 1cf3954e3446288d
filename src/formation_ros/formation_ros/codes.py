"""The numeric codes of formation_msgs, their labels and their colours, defined once (no ROS imports).

``FormationStatus.graph_class`` is a :class:`formation_core.sensing.GraphClass` value or
:data:`CLASS_UNKNOWN`; ``RobotStatus.state`` is one of the ``STATE_*`` codes. The values equal the
constants of the ``.msg`` files (``tests/unit/test_node_configs.py`` checks it), so code that
reads a bag without the workspace's message types (analysis, summaries) names them the same way.
The palettes are the ones every figure, phase diagram and marker uses.
"""

from __future__ import annotations

from formation_core.sensing import GraphClass

# formation_msgs/FormationStatus.CLASS_*
CLASS_GLOBAL = int(GraphClass.GLOBAL)
CLASS_WEAKLY_CONNECTED = int(GraphClass.WEAKLY_CONNECTED)
CLASS_DISCONNECTED = int(GraphClass.DISCONNECTED)
CLASS_UNKNOWN = 255              # not every robot has reported yet

# formation_msgs/RobotStatus.STATE_*
STATE_TRACKING = 0               # inputs fresh: the reference evolves by eqs. (4)-(7), the robot tracks it
STATE_HOLDING = 1                # neighbour or leader data stale: reference and robot hold still
STATE_WAITING = 2                # no leader state received yet (no reference)
STATE_READY = 3                  # reference initialised; waiting for the leader to start

UNKNOWN_LABEL = 'unknown'
#: Class code -> label: GraphClass labels, and 'unknown' for CLASS_UNKNOWN.
CLASS_LABELS = {int(c): c.label for c in GraphClass} | {CLASS_UNKNOWN: UNKNOWN_LABEL}

#: Class label -> legend text (figures, phase diagrams).
CLASS_TITLES = {'global': 'global (Sec. 3.1)', 'weakly_connected': 'weakly connected (Sec. 3.2)',
                'disconnected': 'disconnected (Sec. 3.2)', UNKNOWN_LABEL: 'unknown (start-up)'}

#: Class label -> colour (figures, phase diagrams).
CLASS_COLOURS = {'global': '#2ca02c', 'weakly_connected': '#ff7f0e', 'disconnected': '#d62728',
                 UNKNOWN_LABEL: '#b0b0b0'}

#: Colours of weakly connected components, by component label (figures, markers).
COMPONENT_COLOURS = ('#1f77b4', '#d62728', '#2ca02c', '#9467bd', '#8c564b', '#e377c2', '#17becf', '#bcbd22')


def class_label(code: int) -> str:
    """``'global'``, ``'weakly_connected'``, ``'disconnected'``, ``'unknown'`` (255), or
    ``'invalid(N)'`` for a code no node publishes (a bag is read as it is)."""
    return CLASS_LABELS.get(int(code), f'invalid({int(code)})')


def component_colour(label: int) -> str:
    """The colour of weak component ``label`` (0, 1, ...), cycling through :data:`COMPONENT_COLOURS`."""
    return COMPONENT_COLOURS[int(label) % len(COMPONENT_COLOURS)]


def rgb(colour: str) -> tuple[float, float, float]:
    """``'#rrggbb'`` as ``(r, g, b)`` in [0, 1]."""
    return tuple(int(colour[k:k + 2], 16) / 255.0 for k in (1, 3, 5))
