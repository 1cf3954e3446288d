"""The layout's promises (docs/architecture.md): what may be imported without ROS, and no cycles.

Each check runs in a fresh interpreter, so modules imported by other tests do not hide a missing
or an unwanted import.
"""

from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

#: Modules that must load without rclpy (configs, codecs, codes, the CLI's parsers; the analysis package: below).
ROS_FREE = ('formation_ros.config', 'formation_ros.conversions', 'formation_ros.codes', 'formation_ros.names',
            'formation_coordinator.nodes.config', 'robot_agent.config', 'range_sensor_sim.config',
            'formation_coordinator.runner', 'formation_coordinator.runner.options',
            'formation_coordinator.runner.summary', 'formation_coordinator.cli', 'formation_bag')

#: Every subcommand module, each imported first (an import cycle through cli/__init__ would fail).
CLI_MODULES = ('run', 'batch', 'check', 'analyze', 'figures', 'replay', 'repair', 'sweep')


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('module', ROS_FREE)
def test_module_loads_without_rclpy(module):
    result = _run(f'import sys, {module}; bad = [m for m in sys.modules if m.split(".")[0] == "rclpy"]; '
                  f'print(bad); sys.exit(1 if bad else 0)')
    assert result.returncode == 0, f'{module} imports rclpy: {result.stdout}{result.stderr}'


def test_the_analysis_package_never_imports_ros_or_the_coordinator():
    """formation_analysis (analysis and sweeps) is ROS-free and below formation_coordinator: no module
    of it names rclpy or formation_coordinator in an import (lazy ones included), and importing every
    module of it loads neither."""
    root = pathlib.Path(__file__).resolve().parents[2] / 'src' / 'formation_analysis' / 'formation_analysis'
    modules = sorted('.'.join(('formation_analysis',) + p.relative_to(root).with_suffix('').parts).removesuffix(
        '.__init__') for p in root.rglob('*.py'))
    assert 'formation_analysis.sweep.spec' in modules and 'formation_analysis.arrays' in modules
    for path in root.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ''] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            bad = [n for n in names if n.split('.')[0] in ('rclpy', 'formation_coordinator')]
            assert not bad, f'{path.relative_to(root)}:{node.lineno} imports {bad}'
    result = _run(f'import importlib, sys; [importlib.import_module(m) for m in {modules!r}]; '
                  'bad = [m for m in sys.modules if m.split(".")[0] in ("rclpy", "formation_coordinator")]; '
                  'print(bad); sys.exit(1 if bad else 0)')
    assert result.returncode == 0, f'formation_analysis loads {result.stdout}{result.stderr}'


@pytest.mark.parametrize('name', CLI_MODULES)
def test_each_subcommand_module_imports_on_its_own(name):
    result = _run(f'import formation_coordinator.cli.{name} as m; '
                  f'assert callable(m.add_{name}_parser) and callable(m.run_{name})')
    assert result.returncode == 0, result.stderr


def test_the_cli_lists_every_subcommand():
    result = subprocess.run([sys.executable, '-m', 'formation_coordinator.cli', '--help'], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    for name in ('run', 'demo', 'batch', 'check', 'analyze', 'figures', 'replay', 'repair', 'sweep'):
        assert name in result.stdout.split('{', 1)[1].split('}', 1)[0].split(','), (name, result.stdout[:300])
