"""Lint as a test: pyflakes finds no unused imports, undefined names or similar in src/, tests/, bench/."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_pyflakes_clean():
    targets = [str(ROOT / d) for d in ('src', 'tests', 'bench', 'tools') if (ROOT / d).exists()]
    result = subprocess.run([sys.executable, '-m', 'pyflakes', *targets], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
