"""The batch simulator at swarm scale (issue 13): the sparse engine computes the same run.

* the spatial neighbour search (cell grid, Verlet list) and the all-pairs search give the same
  trajectories, digraphs and classes on random scenarios up to 200 robots, for both laws and
  every plant, with ideal and imperfect sensors;
* the batch run equals a lock-step loop of per-robot steps as the nodes do them: the sensor
  node's dense ``SensingStage.sense`` and one :func:`agent_step` per robot (r = 1, its own
  neighbour list, 3-D with z = 0 as the node pads a planar world);
* the classification from edge lists equals the dense one on random digraphs;
* the neighbour search finds exactly the pairs within range while robots move;
* ``record_every`` / ``record`` keep what is asked, and the edge lists give the dense adjacency.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formation_core.agent import agent_step, make_team, motion_heading, tracking_error
from formation_core.formation import Formation, regular_polygon, ring_pairs
from formation_core.paths import StraightLine, advance_leader
from formation_core.potentials import SocialPotential
from formation_core.scenario import CoordinationLaw, LeaderSpec, Rates, RobotModel, RobotSpec, Scenario, Sensing
from formation_core.sensing import (
    EdgeClassifier,
    GraphClass,
    NeighbourSearch,
    candidate_distances,
    classify,
    classify_edges,
    edges_from_adjacency,
    grid_pairs,
    min_pair_distance,
    sensing_adjacency,
    strong_components,
    strong_components_edges,
    union_components,
    weak_components,
    weak_components_edges,
)
from formation_core.keyed_random import tick_nanoseconds
from formation_core.sensor_models import SensingStage, SensorModel
from formation_core.simulate import RECORDABLE, simulate

MODELS = {
    'single_integrator': RobotModel('single_integrator', 2.0, 1.0),
    'double_integrator': RobotModel('double_integrator', 2.0, 1.0, max_accel=2.0),
    'unicycle': RobotModel('unicycle', 1.0, 0.5, max_accel=1.0, look_ahead=0.2, max_turn_rate=2.0),
    'perfect': RobotModel('perfect', 1.0, 1.0),
}
SOCIAL = CoordinationLaw('social_potential', SocialPotential(1.0, gain=1.0, taper=0.2, leader_gain=0.05))
GRADIENT = CoordinationLaw()


def random_scenario(m: int, seed: int, *, law: str = 'gradient', model: str = 'single_integrator',
                    sensing: SensorModel | None = None, duration: float = 3.0) -> Scenario:
    """m robots scattered around a ring shape, random ranges, a ring plus random chords as pairs.

    ``law``: 'gradient', 'social' or 'mixed'; ``model``: a key of MODELS or 'mixed'. Ids are
    distinct random integers (not the indices), so id lookups are exercised.
    """
    rng = np.random.default_rng(seed)
    spacing = 1.0
    radius = spacing * m / (2.0 * np.pi)
    angle = 2.0 * np.pi * np.arange(m) / m
    target = radius * np.column_stack([np.cos(angle), np.sin(angle)])
    start = target + rng.normal(scale=0.4, size=(m, 2))
    pairs = [tuple(p) for p in ring_pairs(m)]
    for _ in range(m // 3):
        i, j = sorted(rng.choice(m, 2, replace=False))
        if abs(i - j) <= 3 and (i, j) not in pairs:
            pairs.append((int(i), int(j)))
    pairs = np.array(sorted(set(pairs)), dtype=np.int64)
    weights = rng.uniform(0.5, 1.5, len(pairs))
    weights[rng.random(len(pairs)) < 0.1] = 0.0                  # a few pairs that do not count
    leader_weights = np.where(rng.random(m) < 0.2, 0.3, 0.0)
    form = Formation(pairs=pairs, weights=weights,
                     distances=np.linalg.norm(target[pairs[:, 0]] - target[pairs[:, 1]], axis=1),
                     leader_weights=leader_weights, leader_distances=np.linalg.norm(target, axis=1))
    ids = rng.choice(10 * m, size=m, replace=False) + 1
    ranges = rng.uniform(1.5, 3.2, m)
    laws = {'gradient': [None] * m, 'social': [None] * m,
            'mixed': [SOCIAL if k % 3 == 0 else GRADIENT for k in range(m)]}[law]
    names = sorted(MODELS)
    models = [None] * m if model != 'mixed' else [MODELS[names[k % len(names)]] for k in range(m)]
    headings = rng.uniform(-np.pi, np.pi, m)
    robots = tuple(RobotSpec(id=int(ids[k]), initial_position=start[k], sensing_range=float(ranges[k]),
                             alpha=float(rng.uniform(0.5, 1.5)), law=laws[k], robot_model=models[k],
                             initial_heading=float(headings[k])) for k in range(m))
    return Scenario(
        name='random', dimension=2, robots=robots, formation=form,
        leader=LeaderSpec(path=StraightLine(start=np.zeros(2), direction=np.array([1.0, 0.3])), s0_initial=0.0,
                          c0=0.2, alpha0=1.0),
        c=0.5, robot_model=MODELS['single_integrator' if model == 'mixed' else model],
        rates=Rates(control_hz=20.0, leader_hz=20.0, sensor_hz=20.0, monitor_hz=5.0), duration=duration,
        stale_timeout=1.0, law=SOCIAL if law == 'social' else GRADIENT,
        sensing=Sensing(SensorModel() if sensing is None else sensing, seed=seed))


NOISY = SensorModel(noise_std=0.02, noise_std_per_m=0.01, p_near=0.95, p_far=0.6, fov=4.5, latency=0.1)


def assert_same_run(a, b, atol: float = 1e-12) -> None:
    for name in ('positions', 'references', 'tracking_error', 'headings', 'leader', 's0',
                 'formation_value_reference', 'formation_value_true', 'pair_distance_min'):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=atol, err_msg=name)
    np.testing.assert_array_equal(a.graph_class, b.graph_class)
    np.testing.assert_array_equal(a.limited, b.limited)
    assert len(a.time) == len(b.time)
    for k in range(len(a.time)):
        for x, y in zip(a.edges(k), b.edges(k)):
            np.testing.assert_array_equal(x, y)


# ------------------------------------------------------------------- sparse == dense (the search)

G, W, D = GraphClass.GLOBAL, GraphClass.WEAKLY_CONNECTED, GraphClass.DISCONNECTED


@pytest.mark.parametrize('law, model, m, seed, classes', [
    ('gradient', 'single_integrator', 200, 1, {W, D}),
    ('gradient', 'double_integrator', 120, 2, {G, W}),
    ('gradient', 'unicycle', 97, 3, {G, W}),
    ('gradient', 'perfect', 150, 4, {W}),
    ('social', 'single_integrator', 130, 5, {W, D}),
    ('social', 'unicycle', 60, 6, {W}),
    ('mixed', 'mixed', 200, 7, {W, D}),
    ('mixed', 'perfect', 40, 8, {W, D}),
])
def test_spatial_and_dense_search_give_the_same_run(law, model, m, seed, classes):
    sc = random_scenario(m, seed, law=law, model=model)
    dense = simulate(sc, neighbour_search='dense')
    spatial = simulate(sc, neighbour_search='spatial')
    assert_same_run(dense, spatial)
    # The scenario is not trivial: robots move, the digraph changes, and the class changes during
    # the run in six of the eight runs (two classes occur; all three across the runs). Runs 4 and 6
    # stay weakly connected throughout: their class is compared, but never changes.
    assert np.ptp(dense.formation_value_reference) > 0
    assert len(dense.graphs) > 1
    assert {GraphClass(int(c)) for c in dense.graph_class} == classes
    # Both kinds of step occur as well: cut by the curvature bound (``limited``) and not.
    assert dense.limited.any() and not dense.limited.all()


@pytest.mark.parametrize('law, model', [('gradient', 'mixed'), ('social', 'single_integrator'),
                                        ('mixed', 'unicycle')])
def test_spatial_and_dense_search_draw_the_same_imperfect_sensing(law, model):
    sc = random_scenario(110, 20, law=law, model=model, sensing=NOISY)
    dense = simulate(sc, neighbour_search='dense')
    spatial = simulate(sc, neighbour_search='spatial')
    assert_same_run(dense, spatial)
    ideal = simulate(sc, ideal_sensor=True)
    assert np.any(ideal.positions[-1] != dense.positions[-1])      # the noise did something


def test_full_sensing_uses_all_pairs_and_rejects_a_spatial_search():
    sc = random_scenario(120, 9)
    full = simulate(sc, full_sensing=True, duration=1.0)
    assert np.all(full.edge_counts == 120 * 119)
    with pytest.raises(ValueError, match='spatial'):
        simulate(sc, full_sensing=True, neighbour_search='spatial', duration=1.0)
    with pytest.raises(ValueError, match='neighbour_search'):
        simulate(sc, neighbour_search='kdtree', duration=1.0)


# ------------------------------------------------------- the batch run == the nodes' per-robot steps

def per_robot_lockstep(sc: Scenario, steps: int, pad_3d: bool = True):
    """The graph's lock-step round, robot by robot as the nodes compute it (the test oracle).

    The sensor node: ``SensingStage.sense`` (dense) on every robot's pose; each robot node: its own
    neighbour list (ids, measured positions, 3-D with z = 0 when ``pad_3d``), ``agent_step`` with
    r = 1, its plant; the leader: eq. (9) from the sum of the statuses.
    """
    m, n = sc.size, sc.dimension
    dt = 1.0 / sc.rates.control_hz
    ids = sc.ids
    form = sc.formation
    laws, models = sc.robot_laws, sc.robot_models
    teams = []
    for k in range(m):
        j, w, a = form.partners(k)
        law = laws[k]
        teams.append(make_team([ids[k]], sc.c, [sc.robots[k].alpha], [(ids[j], w, a)], [form.leader_weights[k]],
                               [form.leader_distances[k]], [law.type], [law.potential], [sc.robots[k].sensing_range],
                               [models[k].type == 'perfect']))
    plants = [model.plant() for model in models]
    headings = sc.initial_headings.copy()
    states = [plants[k].initial_state(sc.initial_positions[k:k + 1], headings[k:k + 1])
              if models[k].type == 'unicycle' else plants[k].initial_state(sc.initial_positions[k:k + 1])
              for k in range(m)]
    stage = SensingStage(sc.sensing.model, sc.sensing_ranges, sc.sensing.seed, ids=sc.ids)
    lead = sc.leader
    s0 = float(lead.s0_initial)
    x0 = lead.path.position(s0)
    pos = np.concatenate([plants[k].position(states[k]) for k in range(m)])
    ref = pos - x0
    adj, measured, x0_d = stage.sense(0.0, pos, headings, x0, stamp_ns=0)
    out = [pos]
    width = 3 if pad_3d else n

    def pad(v):
        v = np.asarray(v, dtype=float)
        return np.concatenate([v, np.zeros(v.shape[:-1] + (width - n,))], axis=-1)

    for k in range(1, steps + 1):
        rho = np.array([tracking_error(pos[i:i + 1], x0, ref[i:i + 1])[0] for i in range(m)])
        s0_new = advance_leader(lead.path, s0, float(np.sum(rho)), lead.c0, lead.alpha0, dt)
        x0_new = lead.path.position(s0_new)
        new_ref = np.empty_like(ref)
        previous = pos
        for i in range(m):
            cols = np.flatnonzero(adj[i])
            step = agent_step(teams[i], pad(ref[i:i + 1]), pad(pos[i:i + 1]), ids[cols][None, :],
                              pad(measured[i, cols] - x0_d)[None], pad(x0), pad(x0_new), dt)
            new_ref[i] = step.references[0, :n]
            states[i] = plants[i].step(states[i], step.reference_world[:, :n], step.reference_velocity[:, :n], dt)
        ref, s0, x0 = new_ref, s0_new, x0_new
        pos = np.concatenate([plants[i].position(states[i]) for i in range(m)])
        for i in range(m):
            if models[i].type == 'unicycle':
                headings[i] = plants[i].heading(states[i])[0]
            else:
                headings[i] = motion_heading(previous[i], pos[i], headings[i], dt)
        adj, measured, x0_d = stage.sense(k * dt, pos, headings, x0, stamp_ns=tick_nanoseconds(k, sc.rates.control_hz))
        out.append(pos)
    return np.array(out)


@pytest.mark.parametrize('law, model, sensing', [
    ('gradient', 'mixed', None),
    ('social', 'single_integrator', None),
    ('mixed', 'mixed', NOISY),
    ('gradient', 'unicycle', NOISY),
])
def test_batch_run_equals_the_per_robot_steps_of_the_nodes(law, model, sensing):
    sc = random_scenario(24, 30, law=law, model=model, sensing=sensing, duration=2.0)
    steps = 40
    oracle = per_robot_lockstep(sc, steps)
    for search in ('dense', 'spatial'):
        batch = simulate(sc, duration=steps / sc.rates.control_hz, neighbour_search=search)
        np.testing.assert_allclose(batch.positions, oracle, rtol=0, atol=1e-12, err_msg=search)


# ------------------------------------------------------------------------- classification from edges

def random_formation(m: int, rng: np.random.Generator) -> Formation:
    kind = rng.integers(4)
    if kind == 0 and m >= 3:
        return regular_polygon(m, 1.0, 'ring')
    if kind == 1 and m >= 2:
        return regular_polygon(m, 1.0, 'all')
    count = int(rng.integers(0, m * (m - 1) // 2 + 1))
    i, j = np.triu_indices(m, k=1)
    pick = rng.choice(len(i), size=count, replace=False)
    w = rng.uniform(0.0, 1.0, count) * (rng.random(count) < 0.8)      # some zero weights
    return Formation(pairs=np.stack([i[pick], j[pick]], axis=1).reshape(-1, 2), weights=w, distances=np.ones(count),
                     leader_weights=np.zeros(m), leader_distances=np.zeros(m))


@pytest.mark.parametrize('seed', range(4))
def test_classification_from_edge_lists_equals_the_dense_one(seed):
    rng = np.random.default_rng(500 + seed)
    seen = set()
    for _ in range(150):
        m = int(rng.integers(1, 25))
        form = random_formation(m, rng)
        adj = rng.random((m, m)) < rng.uniform(0.0, 0.5) ** 2
        np.fill_diagonal(adj, False)
        src, dst = edges_from_adjacency(adj)
        expected = classify(adj, form)
        seen.add(expected)
        assert classify_edges(src, dst, form) is expected
        shuffled = rng.permutation(src.size)
        assert EdgeClassifier(form).classify(src[shuffled], dst[shuffled]) is expected
        for dense_fn, edge_fn in ((weak_components, weak_components_edges),
                                  (strong_components, strong_components_edges)):
            count, labels = dense_fn(adj)
            count_e, labels_e = edge_fn(src[shuffled], dst[shuffled], m)
            assert count == count_e
            np.testing.assert_array_equal(labels[:, None] == labels[None, :], labels_e[:, None] == labels_e[None, :])
        pair_graph = np.zeros((m, m), dtype=bool)
        pair_graph[form.pairs[:, 0], form.pairs[:, 1]] = True
        assert union_components(form.pairs[:, 0], form.pairs[:, 1], m) == weak_components(pair_graph)[0]
    assert seen == set(GraphClass)


def test_union_components_counts_a_long_path_and_isolated_nodes():
    a = np.arange(9999)
    assert union_components(a, a + 1, 10000) == 1
    assert union_components(a[::-1], a[::-1] + 1, 10000) == 1
    assert union_components(a[:100], a[:100] + 1, 10000) == 10000 - 100
    assert union_components(np.zeros(0, int), np.zeros(0, int), 5) == 5


# --------------------------------------------------------------------------------- neighbour search

@pytest.mark.parametrize('n', [2, 3])
def test_grid_pairs_are_exactly_the_pairs_within_range(n):
    rng = np.random.default_rng(40 + n)
    for _ in range(30):
        m = int(rng.integers(2, 150))
        x = rng.uniform(-10.0, 10.0, (m, n)) * rng.uniform(0.05, 3.0)
        x[rng.integers(m)] = x[0]                                   # coincident robots
        radius = float(rng.uniform(0.2, 6.0))
        adj = sensing_adjacency(x, np.full(m, radius))
        src, dst = edges_from_adjacency(adj)
        np.testing.assert_array_equal(grid_pairs(x, radius), src * m + dst)
        iu = np.triu_indices(m, k=1)
        assert min_pair_distance(x) == np.linalg.norm(x[iu[0]] - x[iu[1]], axis=1).min()
    far = np.array([[0.0, 0.0, 0.0], [1e9, 1e9, 1e9], [1e9, 1e9, 1e9 + 1.0]])    # a grid that overflows int64
    np.testing.assert_array_equal(grid_pairs(far, 2.0), [1 * 3 + 2, 2 * 3 + 1])


def test_verlet_list_stays_exact_while_robots_move_and_drift():
    rng = np.random.default_rng(60)
    m = 300
    x = rng.uniform(0.0, 40.0, (m, 2))
    ranges = rng.uniform(1.0, 3.0, m)
    search = NeighbourSearch(ranges, 'spatial')
    dense = NeighbourSearch(ranges, 'dense')
    for k in range(120):
        x = x + rng.normal(scale=0.05, size=x.shape) + np.array([0.3, 0.0])   # jitter plus a common drift
        cand = search.candidates(x)
        dist = candidate_distances(x, cand)
        got = cand.key[dist <= cand.src_range]
        d_all = candidate_distances(x, dense.candidates(x))
        full = dense.candidates(x)
        np.testing.assert_array_equal(got, full.key[d_all <= full.src_range])
        assert np.all(np.diff(cand.key) > 0)
        # every pair not listed is farther than complete_within
        outside = np.setdiff1d(full.key, cand.key)
        assert np.all(d_all[np.searchsorted(full.key, outside)] > cand.complete_within)
    assert search.rebuilds < 60                # the list is reused: fewer than one rebuild per two ticks
    # The common drift alone never forces a rebuild: only the first build happens.
    drifting = NeighbourSearch(ranges, 'spatial')
    y = x.copy()
    for _ in range(120):
        y = y + np.array([0.3, 0.0])
        drifting.candidates(y)
    assert drifting.rebuilds == 1
    # robots not known (NaN) are never candidates
    x[5] = np.nan
    cand = search.candidates(x)
    assert not np.any((cand.src == 5) | (cand.dst == 5))


def test_dense_sense_is_sense_edges_made_dense_with_the_same_draws():
    rng = np.random.default_rng(70)
    m = 150
    x = rng.uniform(0.0, 15.0, (m, 2))
    x[3] = np.nan                                                   # a robot the node does not know
    headings = rng.uniform(-np.pi, np.pi, m)
    ranges = rng.uniform(1.0, 3.0, m)
    for search in ('dense', 'spatial'):
        node = SensingStage(NOISY, ranges, 5, 'dense')
        sim = SensingStage(NOISY, ranges, 5, search)
        for k in range(5):
            adj, measured, tag = node.sense(0.05 * k, x + 0.01 * k, headings, k)
            edges, _, tag_e = sim.sense_edges(0.05 * k, x + 0.01 * k, headings, k)
            assert tag == tag_e
            np.testing.assert_array_equal(edges_from_adjacency(adj), (edges.src, edges.dst))
            np.testing.assert_array_equal(measured[edges.src, edges.dst], edges.measured)
            assert not adj[3].any() and not adj[:, 3].any()


# ------------------------------------------------------------------------------------ the result

def test_record_every_and_record_keep_what_is_asked():
    sc = random_scenario(100, 11, model='unicycle', duration=2.0)
    full = simulate(sc)
    assert full.positions.shape == (41, 100, 2)
    sparse = simulate(sc, record_every=7, record=('positions', 'edges'))
    np.testing.assert_array_equal(sparse.ticks, [0, 7, 14, 21, 28, 35, 40])
    np.testing.assert_allclose(sparse.time, sparse.ticks * 0.05, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sparse.positions, full.positions[sparse.ticks])
    for name in ('formation_value_reference', 'formation_value_true', 'graph_class', 's0', 'pair_distance_min'):
        np.testing.assert_allclose(getattr(sparse, name), getattr(full, name)[sparse.ticks], rtol=1e-12,
                                   err_msg=name)
    for k, tick in enumerate(sparse.ticks):
        np.testing.assert_array_equal(sparse.edges(k)[0], full.edges(int(tick))[0])
    assert sparse.references is None and sparse.tracking_error is None and sparse.headings is None
    with pytest.raises(ValueError, match='tracking_error'):
        sparse.tracking_error_bound
    bare = simulate(sc, record=())
    np.testing.assert_array_equal(bare.final_positions, full.positions[-1])
    np.testing.assert_array_equal(bare.final_references, full.references[-1])
    np.testing.assert_allclose(bare.formation_value_reference, full.formation_value_reference, rtol=1e-12)
    with pytest.raises(ValueError, match='edges'):
        bare.adjacency
    for bad, field in ((dict(record_every=0), 'record_every'), (dict(record_every=1.5), 'record_every'),
                       (dict(record=('positions', 'speed')), 'record')):
        with pytest.raises(ValueError, match=field):
            simulate(sc, **bad)
    assert set(RECORDABLE) >= {'positions', 'edges'}


def test_edge_history_rebuilds_every_digraph_from_snapshots_and_changes():
    from formation_core.simulate import EdgeHistory
    rng = np.random.default_rng(80)
    truth, history = [], EdgeHistory(50)
    keys = np.sort(rng.choice(2500, 300, replace=False))
    for g in range(200):
        if g % 37 == 0 or history.snapshot_due:
            history.append_full(keys)
        else:
            removed = rng.choice(keys, 5, replace=False)
            pool = np.setdiff1d(np.arange(2500), keys)
            added = rng.choice(pool, 7, replace=False)
            history.append_change(added, removed)
            keys = np.union1d(np.setdiff1d(keys, removed), added)
        truth.append(keys)
    assert len(history) == 200
    for g in rng.permutation(200)[:40]:
        np.testing.assert_array_equal(history[g], truth[g])
    for a, b in zip(history, truth):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(history.counts, [t.size for t in truth])


def test_adjacency_property_is_the_dense_form_of_the_edge_lists():
    sc = random_scenario(30, 12, sensing=dataclasses.replace(NOISY, latency=0.0), duration=2.0)
    result = simulate(sc)
    adj = result.adjacency
    assert adj.shape == (41, 30, 30) and adj.dtype == bool
    for k in range(41):
        src, dst = result.edges(k)
        np.testing.assert_array_equal(edges_from_adjacency(adj[k]), (src, dst))
        assert int(result.graph_class[k]) == int(classify(adj[k], sc.formation))
    np.testing.assert_array_equal(result.edge_counts, adj.sum(axis=(1, 2)))
    assert len(result.graphs) <= 41                      # one stored graph per change
    np.testing.assert_array_equal(result.graphs.counts[result.graph_index], result.edge_counts)
    # no detection beyond the range
    assert not np.any(adj & ~sensing_adjacency(result.positions, sc.sensing_ranges))
