"""Neighbour search (dense vs cell list) and the graph G(t) with its connectivity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env.core.graph import (
    adjacency,
    graph_of,
    is_strongly_connected,
    is_weakly_connected,
    n_weak_components,
    n_weak_components_batch,
    union_adjacency,
    window_weakly_connected,
)
from vicsek_env.core.neighbors import DENSE_MAX_N, choose_cells, neighbor_lists, neighbor_sums


def brute_sets(pos, radii, L):
    n = pos.shape[0]
    out = []
    for i in range(n):
        d = pos - pos[i]
        if L is not None:
            d = d - L * np.round(d / L)
        out.append({j for j in range(n) if np.hypot(*d[j]) <= radii[i]})
    return out


def all_sets(nb, b):
    return [nb.sets(b, i) for i in range(nb.n)]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 150),
    L=st.floats(0.5, 12.0),
    rmax=st.floats(0.0, 3.0),
    periodic=st.booleans(),
    clustered=st.booleans(),
)
def test_dense_and_cells_give_identical_neighbour_sets(seed, n, L, rmax, periodic, clustered):
    """Per-agent radii, L not a multiple of the cell size, L < 3 r_max, the open plane, agents
    piled in one spot: both paths agree with each other and with a brute-force search."""
    rng = np.random.default_rng(seed)
    B = 2
    pos = rng.uniform(0, L, size=(B, n, 2))
    if clustered:
        pos[:, : n // 2] = pos[:, :1]  # half of them in one spot
    radii = rng.uniform(0, rmax, size=(B, n))
    box = L if periodic else None
    dense = neighbor_lists(pos, radii, box, method="dense")
    cells = neighbor_lists(pos, radii, box, method="cells")
    auto = neighbor_lists(pos, radii, box)
    for b in range(B):
        ref = brute_sets(pos[b], radii[b], box)
        assert all_sets(dense, b) == ref
        assert all_sets(cells, b) == ref
        assert all_sets(auto, b) == ref
    np.testing.assert_array_equal(dense.counts, cells.counts)
    # Displacements are the minimal image X_j - X_i, identical on both paths.
    for nb in (dense, cells):
        rows = nb.rows
        b, i = rows // n, rows % n
        d = pos[b, nb.indices] - pos[b, i]
        if box is not None:
            d = d - box * np.round(d / box)
        np.testing.assert_allclose(nb.offsets, d, atol=1e-12)
    s_dense = neighbor_sums(np.zeros((B, n)), pos, radii, box, "dense")
    s_cells = neighbor_sums(np.zeros((B, n)), pos, radii, box, "cells")
    np.testing.assert_array_equal(s_dense[..., 3], s_cells[..., 3])


def test_every_agent_is_its_own_neighbour_even_with_zero_radius():
    pos = np.random.default_rng(0).uniform(0, 5, (1, 30, 2))
    nb = neighbor_lists(pos, np.zeros((1, 30)), 5.0)
    assert all(nb.sets(0, i) == {i} for i in range(30))


def test_auto_choice_of_path():
    r = np.ones((3, 1000))
    r[1] = 2.0  # L = 5 < 3 r: the periodic grid would wrap onto itself
    use = choose_cells(r, 5.0)
    assert use.tolist() == [True, False, True]
    assert not choose_cells(np.ones((1, DENSE_MAX_N)), 100.0)[0]
    assert choose_cells(np.ones((1, 1000)), None)[0]
    with pytest.raises(ValueError, match="method = 'kd'"):
        choose_cells(r, 5.0, method="kd")


def test_directed_graph_weak_and_strong_connectivity():
    # 0 -- 1 at distance 1; agent 0 has radius 1.5 (hears 1), agent 1 radius 0.5 (does not).
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]]])
    radii = np.array([[1.5, 0.5, 0.5]])
    (A,) = graph_of(pos, radii, None)
    assert A[0, 1] == 1 and A[1, 0] == 0 and A.diagonal().sum() == 0
    assert n_weak_components(A) == 2
    pos2 = pos.copy()
    pos2[0, 2] = [2.0, 0.0]
    # 0 and 2 both hear 1, 1 hears nobody: weakly but not strongly connected.
    (A2,) = graph_of(pos2, np.array([[1.5, 0.5, 1.2]]), None)
    assert is_weakly_connected(A2)
    assert not is_strongly_connected(A2)
    (A3,) = graph_of(pos2, np.full((1, 3), 1.5), None)
    assert is_strongly_connected(A3)


def test_periodic_graph_uses_the_minimal_image():
    pos = np.array([[[0.1, 2.0], [4.9, 2.0]]])
    assert n_weak_components_batch(pos, np.full((1, 2), 0.5), 5.0).tolist() == [1]
    assert n_weak_components_batch(pos, np.full((1, 2), 0.5), None).tolist() == [2]


def test_union_over_a_window():
    # Two agents that meet only every third step.
    far = np.array([[[0.0, 0.0], [3.0, 0.0]]])
    near = np.array([[[0.0, 0.0], [0.5, 0.0]]])
    r = np.ones((1, 2))
    seq = [graph_of(near if t % 3 == 0 else far, r, None)[0] for t in range(10)]
    assert not is_weakly_connected(seq[1])
    assert is_weakly_connected(union_adjacency(seq[0:3]))
    assert window_weakly_connected(seq, 2).all()
    assert not window_weakly_connected(seq, 1).all()
    with pytest.raises(ValueError, match="T = 10 is invalid"):
        window_weakly_connected(seq, 10)


def test_adjacency_matches_neighbour_lists():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 4, (2, 50, 2))
    r = rng.uniform(0.2, 1.0, (2, 50))
    nb = neighbor_lists(pos, r, 4.0)
    for b in range(2):
        A = adjacency(nb, b).toarray()
        for i in range(50):
            assert set(np.flatnonzero(A[i])) == nb.sets(b, i) - {i}
