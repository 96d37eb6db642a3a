"""The interaction graph G(t): edge (j, i) when |X_i - X_j| <= r_i, and its connectivity.

Directed when radii differ. Weak connectivity is connectivity of the undirected version
G~(t); a sequence is *uniformly jointly* weakly connected when the union over every window
of T steps is connected (`result_2`, `result_4`). Components come from scipy.sparse.csgraph.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from vicsek_env.core.neighbors import Method, Neighbors, neighbor_lists

__all__ = [
    "block_adjacency",
    "component_labels",
    "components_per_copy",
    "n_components",
    "component_sizes",
    "disconnected",
    "adjacency",
    "graph_of",
    "n_weak_components",
    "is_weakly_connected",
    "is_strongly_connected",
    "union_adjacency",
    "window_weakly_connected",
]


def block_adjacency(nb: Neighbors) -> sparse.csr_matrix:
    """G(t) of all B copies as one block-diagonal (B n, B n) adjacency (self-loops kept: they
    change no component)."""
    R = nb.B * nb.n
    return sparse.csr_matrix(
        (np.ones(nb.indices.size, np.int8), nb.global_indices, nb.indptr), shape=(R, R)
    )


def component_labels(A: sparse.spmatrix) -> np.ndarray:
    """Weak component label of every vertex of ``A`` (labels unique across copies)."""
    return csgraph.connected_components(A, directed=True, connection="weak")[1]


def components_per_copy(A: sparse.spmatrix, B: int, n: int) -> np.ndarray:
    """Number of weakly connected components of each copy of a block-diagonal graph: (B,)."""
    s = np.sort(component_labels(A).reshape(B, n), axis=1)
    return 1 + (np.diff(s, axis=1) != 0).sum(axis=1)


def n_components(nb: Neighbors) -> np.ndarray:
    """Number of weakly connected components of G of every copy: (B,) int."""
    return components_per_copy(block_adjacency(nb), nb.B, nb.n)


def component_sizes(nb: Neighbors) -> np.ndarray:
    """Size of agent i's weak component: (B, n) int."""
    lab = component_labels(block_adjacency(nb))
    return np.bincount(lab)[lab].reshape(nb.B, nb.n)


def disconnected(nb: Neighbors) -> np.ndarray:
    """The disconnect target: G(t) is not weakly connected, (B,) bool."""
    return n_components(nb) > 1


def adjacency(nb: Neighbors, b: int = 0) -> sparse.csr_matrix:
    """A[i, j] = 1 when j in N_i (i hears j) for copy b, self-loops dropped: (n, n) CSR."""
    n = nb.n
    lo, hi = nb.indptr[b * n], nb.indptr[(b + 1) * n]
    indptr = nb.indptr[b * n: (b + 1) * n + 1] - lo
    A = sparse.csr_matrix((np.ones(hi - lo, np.int8), nb.indices[lo:hi], indptr), shape=(n, n))
    A.setdiag(0)
    A.eliminate_zeros()
    return A


def graph_of(positions: np.ndarray, radii: np.ndarray, box: float | None,
             method: Method = "auto") -> list[sparse.csr_matrix]:
    """G(t) of every copy: positions (B, n, 2), radii (B, n) -> B adjacency matrices."""
    nb = neighbor_lists(positions, radii, box, method)
    return [adjacency(nb, b) for b in range(nb.B)]


def n_weak_components(A: sparse.spmatrix) -> int:
    return int(csgraph.connected_components(A, directed=True, connection="weak")[0])


def is_weakly_connected(A: sparse.spmatrix) -> bool:
    return n_weak_components(A) == 1


def is_strongly_connected(A: sparse.spmatrix) -> bool:
    return int(csgraph.connected_components(A, directed=True, connection="strong")[0]) == 1


def union_adjacency(graphs: Iterable[sparse.spmatrix]) -> sparse.csr_matrix:
    """Edge set union of a window of graphs on the same vertices."""
    total = None
    for A in graphs:
        total = A.copy() if total is None else total + A
    if total is None:
        raise ValueError("union_adjacency needs at least one graph")
    total.data[:] = 1
    return total.tocsr()


def window_weakly_connected(graphs: list[sparse.spmatrix], T: int) -> np.ndarray:
    """For each start t, whether the union of G(t), ..., G(t + T) is weakly connected.

    graphs: a time series of adjacency matrices; returns (len(graphs) - T,) bool. The
    sequence is uniformly jointly weakly connected (over this horizon) iff all are True.
    """
    if T < 0 or T >= len(graphs):
        raise ValueError(f"T = {T!r} is invalid: must be in [0, {len(graphs) - 1}]")
    return np.array([is_weakly_connected(union_adjacency(graphs[t: t + T + 1]))
                     for t in range(len(graphs) - T)])


def n_weak_components_batch(positions: np.ndarray, radii: np.ndarray, box: float | None,
                            method: Method = "auto") -> np.ndarray:
    """Number of weakly connected components of every copy: (B,) int."""
    return n_components(neighbor_lists(positions, radii, box, method))


__all__ += ["n_weak_components_batch"]
