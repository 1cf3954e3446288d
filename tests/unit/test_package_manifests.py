"""Every ament_python package's package.xml lists what its code imports, and nothing it does not."""

from __future__ import annotations

import ast
import pathlib
import sys
import xml.etree.ElementTree as ET

import pytest

SRC = pathlib.Path(__file__).resolve().parents[2] / 'src'
#: Python module -> the rosdep key a package.xml names it by.
THIRD_PARTY = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml', 'mcap': 'python3-mcap',
               'rosbags': 'python3-rosbags', 'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
               'pyarrow': 'python3-pyarrow', 'distributed': 'python3-distributed', 'foxglove': 'python3-foxglove-sdk',
               'mujoco': 'python3-mujoco'}
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/setup.py'))


def imported_modules(package: str) -> set[str]:
    """Top-level names of every absolute import in the package's modules."""
    found: set[str] = set()
    for path in (SRC / package / package).rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {package}


def declared(package: str) -> set[str]:
    root = ET.parse(SRC / package / 'package.xml').getroot()
    return {e.text for tag in ('depend', 'exec_depend') for e in root.iter(tag)}


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_lists_exactly_what_the_code_imports(package):
    needed = {THIRD_PARTY.get(name, name) for name in imported_modules(package)}
    assert needed == declared(package), (f'{package}: imported but not declared {sorted(needed - declared(package))}, '
                                         f'declared but not imported {sorted(declared(package) - needed)}')


def test_every_python_package_is_checked():
    assert {'formation_bag', 'formation_core', 'formation_ros', 'formation_coordinator', 'formation_analysis',
            'robot_agent', 'range_sensor_sim', 'physics_world'} <= set(PACKAGES)


def test_the_nodes_package_does_not_bring_the_analysis_libraries():
    """The plotting, table and cluster libraries are formation_analysis' alone: installing the
    coordinator's nodes pulls them in only through it, and the maths and bag packages never."""
    heavy = {'python3-matplotlib', 'python3-pyarrow', 'python3-distributed'}
    assert heavy <= declared('formation_analysis')
    for package in set(PACKAGES) - {'formation_analysis'}:
        assert not heavy & declared(package), (package, sorted(heavy & declared(package)))
    assert 'formation_coordinator' not in declared('formation_analysis')
