"""Make formation_core importable from the source tree when it is not installed.

CI installs the packages with colcon; a bare ``pytest tests/unit`` in a fresh checkout does not.
"""

import importlib.util
import pathlib
import sys

if importlib.util.find_spec('formation_core') is None:
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / 'src' / 'formation_core'))
