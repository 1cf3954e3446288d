"""Case functions for tests/unit/test_sweep_engines.py: run_case, except for one case that fails,
returns no row, or stalls until it is killed. The engines' worker processes import this module,
so it imports only what a worker needs."""

from __future__ import annotations

import os
import pathlib
import time

from formation_analysis.sweep import run_case


def fail_case(target: int, spec, case):
    """run_case, except that case ``target`` raises."""
    if case.case_id == target:
        raise ValueError(f'deliberate failure of case {target}')
    return run_case(spec, case)


def no_row(target: int, spec, case):
    """run_case, except that case ``target`` returns None (a broken case function)."""
    return None if case.case_id == target else run_case(spec, case)


def stall_once(marker_dir: str, target: int, spec, case):
    """run_case; the first attempt at case ``target`` writes its pid to a marker and waits to be killed."""
    if case.case_id == target:
        marker = pathlib.Path(marker_dir) / f'case-{target}.pid'
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass                                  # the attempt after the kill runs the case
        else:
            os.write(fd, f'{os.getpid()}\n'.encode())
            os.close(fd)
            time.sleep(60.0)
            raise RuntimeError('the test did not kill this worker')
    return run_case(spec, case)
