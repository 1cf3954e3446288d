"""Unit tests of formation_core.sensing: the range digraph of Sec. 3 and its classification."""

import numpy as np
import pytest

from formation_core.formation import Formation, regular_polygon, regular_polygon_positions
from formation_core.sensing import (
    GraphClass,
    classify,
    distance_matrix,
    mutually_sensed_pairs,
    sensing_adjacency,
    strong_components,
    weak_components,
)


def pair_formation(m: int, pairs) -> Formation:
    """A formation on m robots with unit weights and distances over ``pairs``."""
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return Formation(pairs=p, weights=np.ones(len(p)), distances=np.ones(len(p)),
                     leader_weights=np.zeros(m), leader_distances=np.zeros(m))


def digraph(m: int, edges) -> np.ndarray:
    adj = np.zeros((m, m), dtype=bool)
    for i, j in edges:
        adj[i, j] = True
    return adj


# --- classification on hand-built digraphs ---------------------------------------------------

def test_complete_graph_is_global():
    m = 6
    adj = ~np.eye(m, dtype=bool)
    form = regular_polygon(m, 1.0, 'all')
    assert classify(adj, form) is GraphClass.GLOBAL
    assert weak_components(adj)[0] == 1
    assert strong_components(adj)[0] == 1
    assert np.all(mutually_sensed_pairs(adj, form))


def test_directed_chain_with_formation_pair_is_weakly_connected():
    adj = digraph(3, [(0, 1), (1, 2)])
    form = pair_formation(3, [(0, 1)])
    count, labels = weak_components(adj)
    assert count == 1
    np.testing.assert_array_equal(labels, [0, 0, 0])
    count_strong, labels_strong = strong_components(adj)
    assert count_strong == 3
    assert len(set(labels_strong.tolist())) == 3
    np.testing.assert_array_equal(mutually_sensed_pairs(adj, form), [False])
    assert classify(adj, form) is GraphClass.WEAKLY_CONNECTED


def test_mutual_chain_pairs_are_global_even_if_not_complete():
    # Every formation pair sensed both ways: global, although 0 and 2 do not sense each other.
    adj = digraph(3, [(0, 1), (1, 0), (1, 2), (2, 1)])
    assert classify(adj, pair_formation(3, [(0, 1), (1, 2)])) is GraphClass.GLOBAL
    assert classify(adj, pair_formation(3, [(0, 1), (1, 2), (0, 2)])) is GraphClass.WEAKLY_CONNECTED


def test_two_components_are_disconnected():
    adj = digraph(4, [(0, 1), (1, 0), (2, 3), (3, 2)])
    count, labels = weak_components(adj)
    assert count == 2
    assert labels[0] == labels[1] and labels[2] == labels[3] and labels[0] != labels[2]
    # Disconnected wins even when every formation pair is sensed within the components.
    assert classify(adj, pair_formation(4, [(0, 1), (2, 3)])) is GraphClass.DISCONNECTED
    assert classify(adj, regular_polygon(4, 1.0, 'all')) is GraphClass.DISCONNECTED
    # An isolated robot disconnects the digraph too.
    assert classify(digraph(3, [(0, 1), (1, 0)]), pair_formation(3, [(0, 1)])) is GraphClass.DISCONNECTED


def test_zero_weight_pairs_do_not_count():
    form = Formation(pairs=np.array([[0, 1], [1, 2]]), weights=np.array([1.0, 0.0]), distances=np.ones(2),
                     leader_weights=np.zeros(3), leader_distances=np.zeros(3))
    adj = digraph(3, [(0, 1), (1, 0), (1, 2)])
    np.testing.assert_array_equal(form.active_pairs(), [[0, 1]])
    assert classify(adj, form) is GraphClass.GLOBAL


def test_graph_class_values_and_labels():
    assert [int(c) for c in GraphClass] == [0, 1, 2]
    assert [c.label for c in GraphClass] == ['global', 'weakly_connected', 'disconnected']


# --- the range test --------------------------------------------------------------------------

def test_asymmetric_ranges_give_one_directed_edge():
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    adj = sensing_adjacency(x, np.array([2.0, 0.5]))
    np.testing.assert_array_equal(adj, [[False, True], [False, False]])
    form = pair_formation(2, [(0, 1)])
    assert classify(adj, form) is GraphClass.WEAKLY_CONNECTED


def test_range_boundary_is_inclusive():
    x = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert distance_matrix(x)[0, 1] == 5.0
    at = sensing_adjacency(x, np.array([5.0, 5.0]))
    np.testing.assert_array_equal(at, [[False, True], [True, False]])
    inside = np.nextafter(5.0, 0.0)
    below = sensing_adjacency(x, np.array([inside, inside]))
    np.testing.assert_array_equal(below, np.zeros((2, 2), dtype=bool))
    mixed = sensing_adjacency(x, np.array([5.0, inside]))
    np.testing.assert_array_equal(mixed, [[False, True], [False, False]])
    # The same in 3-D.
    x3 = np.array([[1.0, 1.0, 1.0], [1.0, 4.0, 5.0]])
    np.testing.assert_array_equal(sensing_adjacency(x3, np.array([5.0, inside])), [[False, True], [False, False]])


def test_no_self_edges_even_with_zero_range():
    x = np.zeros((3, 2))  # all at one point
    adj = sensing_adjacency(x, np.zeros(3))
    np.testing.assert_array_equal(adj, ~np.eye(3, dtype=bool))
    assert not np.any(np.diag(sensing_adjacency(np.random.default_rng(0).normal(size=(5, 2)), np.full(5, 10.0))))


def test_adjacency_matches_loop_oracle_and_batches():
    rng = np.random.default_rng(301)
    x = rng.uniform(-3.0, 3.0, size=(8, 7, 2))
    ranges = rng.uniform(0.5, 4.0, size=7)
    adj = sensing_adjacency(x, ranges)
    assert adj.shape == (8, 7, 7)
    for t in range(8):
        expected = np.array([[i != j and np.linalg.norm(x[t, i] - x[t, j]) <= ranges[i] for j in range(7)]
                             for i in range(7)])
        np.testing.assert_array_equal(adj[t], expected)
        np.testing.assert_array_equal(sensing_adjacency(x[t], ranges), expected)
    dist = distance_matrix(x)
    np.testing.assert_allclose(dist, np.swapaxes(dist, -1, -2), rtol=0, atol=0)
    form = regular_polygon(7, 1.0, 'ring')
    assert mutually_sensed_pairs(adj, form).shape == (8, 7)


def test_hexagon_classes_from_positions():
    # Figure 2's three outcomes from hexagon positions and ranges.
    form = regular_polygon(6, 1.0, 'all')
    x = regular_polygon_positions(6, 1.0)
    # The diameter is 2 (up to rounding of the vertices).
    assert classify(sensing_adjacency(x, np.full(6, 2.0 + 1e-12)), form) is GraphClass.GLOBAL
    # Ranges 1.9: opposite vertices lost, neighbours kept -> one weak component.
    assert classify(sensing_adjacency(x, np.full(6, 1.9)), form) is GraphClass.WEAKLY_CONNECTED
    # Two triangles far apart.
    far = np.concatenate([x[:3], x[3:] + np.array([10.0, 0.0])])
    assert classify(sensing_adjacency(far, np.full(6, 2.0)), form) is GraphClass.DISCONNECTED


@pytest.mark.parametrize('seed', range(5))
def test_classify_on_random_digraphs_matches_definitions(seed):
    rng = np.random.default_rng(310 + seed)
    m = 6
    form = regular_polygon(m, 1.0, 'ring')
    for _ in range(50):
        adj = rng.random((m, m)) < rng.uniform(0.1, 0.9)
        np.fill_diagonal(adj, False)
        # Weak connectivity oracle: flood fill on the symmetrised graph.
        sym = adj | adj.T
        seen, frontier = {0}, [0]
        while frontier:
            k = frontier.pop()
            for j in np.flatnonzero(sym[k]):
                if j not in seen:
                    seen.add(int(j))
                    frontier.append(int(j))
        if len(seen) < m:
            expected = GraphClass.DISCONNECTED
        elif all(adj[i, j] and adj[j, i] for i, j in form.pairs):
            expected = GraphClass.GLOBAL
        else:
            expected = GraphClass.WEAKLY_CONNECTED
        assert classify(adj, form) is expected
