"""Repair the CMake exports of the ros-jazzy PyPI wheels, in place and idempotently.

Why: the wheels were built in a manylinux container, and their exported CMake targets name that
builder's paths (``/opt/python/cp3XX-cp3XX/include/python3.XX`` and
``.../site-packages/numpy/_core/include``). CMake refuses an imported target whose include
directory does not exist, so building any message package (rosidl) against them fails. We
rewrite both paths to this interpreter's include directory and numpy's include directory. Run
after every pip install that adds ROS wheels (tools/setup.sh does).

Usage: python repair_cmake_paths.py VENV_PREFIX
"""

import pathlib
import re
import sys
import sysconfig

import numpy

_BUILDER_NUMPY = re.compile(r'/opt/python/cp3\d+-cp3\d+t?/lib/python3\.\d+/site-packages/numpy/(?:_?core)/include')
_BUILDER_PYTHON = re.compile(r'/opt/python/cp3\d+-cp3\d+t?/include/python3\.\d+t?')


def repair(prefix: pathlib.Path) -> int:
    """Rewrite builder paths under ``prefix/share``; return the number of files changed."""
    py_include = sysconfig.get_paths()['include']
    np_include = numpy.get_include()
    changed = 0
    for path in (prefix / 'share').rglob('*.cmake'):
        text = path.read_text(encoding='utf-8', errors='surrogateescape')
        if '/opt/python/' not in text:
            continue
        new = _BUILDER_NUMPY.sub(np_include, text)
        new = _BUILDER_PYTHON.sub(py_include, new)
        if new != text:
            path.write_text(new, encoding='utf-8', errors='surrogateescape')
            changed += 1
    return changed


if __name__ == '__main__':
    if len(sys.argv) != 2:
        sys.exit('usage: repair_cmake_paths.py VENV_PREFIX')
    count = repair(pathlib.Path(sys.argv[1]))
    print(f'[formation setup] repaired builder paths in {count} CMake files', file=sys.stderr)
