"""Where a scenario file named on the command line is found."""

from __future__ import annotations

import os
import pathlib

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from formation_core.scenario import ScenarioError

#: The scenario of ``formation demo`` (Example 2.1, Figure 1).
DEFAULT_SCENARIO = 'triangle.yaml'


def resolve_scenario(name: str) -> pathlib.Path:
    """A scenario path as given, or a file of the workspace's config/ (or the installed share/)."""
    path = pathlib.Path(name)
    if path.is_file():
        return path.resolve()
    candidates = []
    root = os.environ.get('FORMATION_ROOT')
    if root:
        candidates.append(pathlib.Path(root) / 'config' / path.name)
    try:
        candidates.append(pathlib.Path(get_package_share_directory('formation_coordinator')) / 'config' / path.name)
    except (PackageNotFoundError, ValueError):
        pass                                  # not installed (a source tree without colcon): config/ only
    for cand in candidates:
        if cand.is_file():
            return cand.resolve()
    raise ScenarioError(f'scenario file {name!r} not found (looked in ., config/ and the installed share/)')
