"""A robot node's own step (one robot on the gradient law, computed in Python floats) against the
batch's numpy step: the same numbers bit for bit, whatever the layout of what it senses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formation_core.agent import AgentStep, agent_step, make_team, motion_heading

FIELDS = [f.name for f in dataclasses.fields(AgentStep)]


def _case(rng: np.random.Generator, n: int, partners: int, scale: float):
    """One robot's team (and a batch of it twice), its reference, position and padded sensed list."""
    partner_ids = rng.choice(np.arange(1, 40), size=partners, replace=False)
    weights, distances = rng.uniform(0.2, 2.0, partners), rng.uniform(0.5, 3.0, partners)
    leader_weight = 0.0 if rng.random() < 0.3 else float(rng.uniform(0.1, 1.0))
    leader_distance = float(rng.uniform(0.5, 2.0))
    perfect = bool(rng.random() < 0.3)
    alpha, c = float(rng.uniform(0.0, 2.0)), float(rng.uniform(0.05, 0.5))

    def team(r: int):
        return make_team(list(range(r)), c, [alpha] * r, [(partner_ids, weights, distances)] * r,
                         [leader_weight] * r, [leader_distance] * r,
                         ['gradient'] * r, [None] * r, [3.0] * r, [perfect] * r)

    # What it senses: some partners (one of them twice), others, padding; shuffled.
    seen = [j for j in partner_ids.tolist() if rng.random() < 0.7]
    listed = seen + seen[:1] + rng.choice(np.arange(40, 60), size=int(rng.integers(0, 4)), replace=False).tolist()
    rng.shuffle(listed)
    listed += [-1] * int(rng.integers(0, 3))
    ids = np.array([listed], dtype=np.int64).reshape(1, -1)
    tilde = rng.normal(scale=scale, size=(1, ids.shape[1], n))
    ref = rng.normal(scale=scale, size=(1, n))
    pos = ref + rng.normal(scale=0.1, size=(1, n))
    x0 = rng.normal(size=n)
    return team, ref, pos, ids, tilde, x0, x0 + rng.normal(scale=0.01, size=n)


@pytest.mark.parametrize('n', [2, 3])
def test_a_robot_alone_steps_as_in_a_batch_bit_for_bit(n):
    rng = np.random.default_rng(20261222 + n)
    limited = []
    for k in range(300):
        partners = int(rng.choice([0, 1, 2, 3, 9]))           # 9: more than the column sums' 8, bincount
        team, ref, pos, ids, tilde, x0, x0_next = _case(rng, n, partners, scale=float(rng.choice([0.5, 5.0])))
        dt = float(rng.uniform(0.01, 0.2))
        alone = agent_step(team(1), ref, pos, ids, tilde, x0, x0_next, dt)
        batch = agent_step(team(2), np.repeat(ref, 2, 0), np.repeat(pos, 2, 0), np.repeat(ids, 2, 0),
                           np.repeat(tilde, 2, 0), x0, x0_next, dt)
        for name in FIELDS:
            got, want = getattr(alone, name), getattr(batch, name)[:1]
            assert got.dtype == want.dtype and got.shape == want.shape, (k, name)
            np.testing.assert_array_equal(got, want, err_msg=f'case {k}: {name}')
        limited.append(bool(alone.limited[0]))
    assert 0 < sum(limited) < len(limited)                   # both branches of the curvature bound ran


def test_a_robot_that_senses_nothing_holds_its_reference_on_the_leader_terms_alone():
    team = make_team([0], 0.1, [1.0], [(np.array([1, 2]), np.ones(2), np.ones(2))], [0.0], [1.0],
                     ['gradient'], [None], [3.0], [False])
    ref = np.array([[1.0, 2.0, 0.0]])
    step = agent_step(team, ref, ref, np.zeros((1, 0), dtype=np.int64), np.zeros((1, 0, 3)), np.zeros(3),
                      np.zeros(3), 0.05)
    np.testing.assert_array_equal(step.references, ref)        # no partner, no leader weight: no gradient
    assert step.partners_sensed.tolist() == [0] and step.neighbours_used.shape == (1, 0)
    assert step.neighbours_used.dtype == bool


def test_one_robots_heading_is_the_batch_rule():
    """motion_heading of one robot (a scalar heading, in Python floats) against the same robots as
    an array: its direction of motion, or its last heading below the minimum speed."""
    rng = np.random.default_rng(7)
    previous = rng.normal(size=(400, 3))
    current = previous + rng.normal(scale=1e-4, size=(400, 3)) * rng.choice([1.0, 1e3], size=(400, 1))
    heading = rng.uniform(-np.pi, np.pi, 400)
    batch = motion_heading(previous, current, heading, 0.05)
    alone = np.array([motion_heading(previous[k], current[k], float(heading[k]), 0.05) for k in range(400)])
    assert all(isinstance(motion_heading(previous[k], current[k], float(heading[k]), 0.05), float) for k in range(3))
    np.testing.assert_allclose(alone, batch, rtol=0, atol=1e-15)
    kept = batch == heading
    assert 0 < kept.sum() < kept.size                      # some robots moved, some kept their heading

