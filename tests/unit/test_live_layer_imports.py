"""The live layer speaks rclpy's public API only, and rclpy's messages.

The nodes of a run (formation_ros, range_sensor_sim, robot_agent and the leader, monitor, markers
and fuzzer nodes) import neither the bag package nor rosbags, nor rclpy's private modules, and take
no message through a subscription's private handle: they subscribe with callbacks and publish
rclpy's generated messages (or, the fuzzer, bytes through ``Publisher.publish``). The recorder,
the live view and replay handle recorded bytes and schemas: they may use the bag package.

Checked two ways: the source of every file (its imports and private names), and a fresh
interpreter that imports each live node module and then lists what got loaded (the nodes' shared
``nodes/config.py`` imports the bag package only inside the recorder's config).
"""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SRC = ROOT / 'src'
NODES = SRC / 'formation_coordinator' / 'formation_coordinator' / 'nodes'

#: The files of the live layer.
LIVE_FILES = sorted([*(SRC / 'formation_ros' / 'formation_ros').glob('*.py'),
                     *(SRC / 'range_sensor_sim' / 'range_sensor_sim').glob('*.py'),
                     *(SRC / 'robot_agent' / 'robot_agent').glob('*.py'),
                     *(NODES / f'{name}.py' for name in ('leader', 'monitor', 'markers', 'fuzzer'))])

#: Modules no live file imports: the bag package, rosbags, rclpy's private bindings.
FORBIDDEN = ('formation_bag', 'rosbags', 'rclpy._rclpy_pybind11', 'rclpy.impl')

#: formation_ros modules of a former hand-made data path (switches, inputs taken through a private
#: handle, rosbags CDR on the wire, topics published on demand): none may come back.
FORMER_PATH = ('levers', 'polled', 'wire', 'demand')


def _imports(path: pathlib.Path) -> set[str]:
    """Every module ``path`` imports, absolute (``from . import x`` in formation_ros: ``formation_ros.x``)."""
    tree = ast.parse(path.read_text(), str(path))
    package = path.parent.name
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                base = f'{package}.{base}' if base else package
            out.add(base)
            out |= {f'{base}.{alias.name}' for alias in node.names}
    return out


@pytest.mark.parametrize('path', LIVE_FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_a_live_file_imports_no_bag_code_and_no_rclpy_internals(path):
    bad = sorted(m for m in _imports(path) if any(m == f or m.startswith(f + '.') for f in FORBIDDEN))
    assert bad == [], f'{path.relative_to(ROOT)} imports {bad}'
    text = path.read_text()
    for private in ('take_message', '.handle.', '_rclpy_pybind11'):
        assert private not in text, f'{path.relative_to(ROOT)} uses {private!r} (rclpy internals)'


def test_the_former_data_path_is_gone_and_nothing_imports_it():
    importers = sorted(f'{path.relative_to(SRC)}: {module}' for path in SRC.rglob('*.py') for module in _imports(path)
                       if module in {f'formation_ros.{name}' for name in FORMER_PATH})
    assert importers == []
    assert [n for n in FORMER_PATH if (SRC / 'formation_ros' / 'formation_ros' / f'{n}.py').exists()] == []


LIVE_MODULES = ('formation_ros.node_main', 'formation_ros.qos', 'formation_ros.subscriptions',
                'formation_ros.conversions', 'range_sensor_sim.node', 'formation_coordinator.nodes.leader',
                'formation_coordinator.nodes.monitor', 'formation_coordinator.nodes.markers',
                'formation_coordinator.nodes.fuzzer')


def test_the_live_nodes_load_no_bag_code():
    """A fresh interpreter imports the live node modules: neither the bag package nor rosbags is loaded."""
    code = ('import sys\n'
            f'for name in {LIVE_MODULES!r}:\n'
            '    __import__(name)\n'
            "print(sorted({m.split('.')[0] for m in sys.modules if m.split('.')[0] in ('formation_bag', 'rosbags')}))\n")
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == '[]', done.stdout
