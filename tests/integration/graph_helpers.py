"""Helpers for integration tests that spawn node graphs."""

from __future__ import annotations

import os
import pathlib

import numpy as np

from formation_coordinator.bagio import read_bag
from formation_ros import names

ROOT = pathlib.Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'


def processes_mentioning(marker: str) -> list[str]:
    """Command lines of live processes whose arguments contain ``marker`` (e.g. a run folder)."""
    found = []
    for cmdline in pathlib.Path('/proc').glob('[0-9]*/cmdline'):
        try:
            text = cmdline.read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if marker in text and int(cmdline.parent.name) != os.getpid():
            found.append(f'{cmdline.parent.name}: {text.strip()}')
    return found


def final_positions(bag_dir: pathlib.Path, robot_ids) -> np.ndarray:
    """``(m, 3)`` the last recorded true pose of each robot [m; world]."""
    topics = {names.robot_topic(i, names.POSE): k for k, i in enumerate(robot_ids)}
    out = np.full((len(robot_ids), 3), np.nan)
    for topic, _, _, msg in read_bag(bag_dir, topics=list(topics)):
        p = msg.pose.position
        out[topics[topic]] = (p.x, p.y, p.z)
    return out
