"""Helpers for integration tests that spawn node graphs."""

from __future__ import annotations

import os
import pathlib

import numpy as np

from formation_bag import read_bag
from formation_core.simulate import classify_all
from formation_ros import codes, names
from formation_ros import conversions as conv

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


def lockstep_arrays(bag_dir: pathlib.Path, scenario) -> dict[str, np.ndarray]:
    """Per-tick arrays of a lock-step run's bag, in the batch simulator's layout.

    Every message of tick k carries the stamp t_k; a tick-0 message may have been announced
    several times before the start (identical copies): the last one of each stamp is kept.
    Returns ``time (T,)``, ``positions``/``references`` ``(T, m, n)`` [m; world], ``s0 (T,)``,
    ``graph_class (T,)`` and ``adjacency (T, m, m)``, T the ticks present in every stream.
    """
    ids = [int(i) for i in scenario.ids]
    index = {i: k for k, i in enumerate(ids)}
    hz = scenario.rates.control_hz
    m, n = scenario.size, scenario.dimension
    status_topics = {names.robot_topic(i, names.STATUS): index[i] for i in ids}
    states: dict[int, dict[int, tuple]] = {}
    s0: dict[int, float] = {}
    graphs: dict[int, np.ndarray] = {}

    def tick(stamp) -> int:
        return round((stamp.sec + stamp.nanosec * 1e-9) * hz)

    topics = [*status_topics, names.LEADER_STATE, names.SENSING_GRAPH]
    for topic, _, _, msg in read_bag(bag_dir, topics=topics):
        k = tick(msg.header.stamp)
        if topic in status_topics:
            st = conv.status_arrays(msg, validate=False)
            if st.state == codes.STATE_WAITING:                   # no reference yet
                continue
            states.setdefault(k, {})[status_topics[topic]] = (st.position, st.reference)
        elif topic == names.LEADER_STATE:
            s0[k] = float(msg.s0)
        else:
            graphs[k] = conv.graph_adjacency(msg, ids)
    ticks = sorted(k for k in states if len(states[k]) == m and k in s0 and k in graphs)
    pos = np.array([[states[k][j][0] for j in range(m)] for k in ticks]).reshape(-1, m, 3)[:, :, :n]
    ref = np.array([[states[k][j][1] for j in range(m)] for k in ticks]).reshape(-1, m, 3)[:, :, :n]
    adjacency = np.array([graphs[k] for k in ticks]).reshape(-1, m, m)
    return {
        'tick': np.array(ticks, dtype=np.int64),
        'positions': pos,
        'references': ref,
        's0': np.array([s0[k] for k in ticks]),
        'adjacency': adjacency,
        'graph_class': classify_all(adjacency, scenario.formation),
    }
