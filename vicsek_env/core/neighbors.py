"""Neighbour search: N_i(t) = {j : |X_i - X_j| <= r_i}, i included, minimal image when periodic.

One interface, two paths: a dense O(n^2) loop for small n and an O(n) cell list (cell side
>= r_max) for large n, chosen automatically per copy (``method="auto"``). Both share the same
distance test, so they give identical neighbour sets. The cell list handles per-agent radii,
L not a multiple of the cell size (the cell side is L / floor(L / r_max)), the open plane
(a grid over the copy's bounding box) and L < 3 r_max (then the periodic grid would wrap
onto itself, so the dense path is used).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from vicsek_env.core import _kernels as K
from vicsek_env.core._trig import cos_sin
from vicsek_env.core.validation import check_array

__all__ = ["Neighbors", "neighbor_sums", "neighbor_lists", "choose_cells", "check_arrays",
           "check_method", "DENSE_MAX_N"]

Method = Literal["auto", "dense", "cells"]

#: Below this n the dense loop beats building a grid.
DENSE_MAX_N = 64


def _max_cells_per_axis(n: int) -> int:
    # Caps the grid at about 4 n cells, so memory stays O(n) when radii are tiny.
    return max(1, int(2 * np.sqrt(n)))


def choose_cells(radii: np.ndarray, box: float | None, method: Method = "auto") -> np.ndarray:
    """Per copy, whether the cell list is used: (B,) bool. radii: (B, n)."""
    B, n = radii.shape
    check_method(method)
    if method == "dense":
        return np.zeros(B, bool)
    if box is not None:
        # A periodic grid of fewer than 3 cells per axis would visit a cell twice.
        ok = K.periodic_grid_size(np.ascontiguousarray(radii, float), float(box),
                                  _max_cells_per_axis(n)) >= 3
    else:
        ok = np.ones(B, bool)
    if method == "cells":
        return ok
    return ok & (n > DENSE_MAX_N)


def check_method(method: Any) -> Method:
    """``method`` if it is one of the neighbour searches, else ValueError naming it."""
    if not isinstance(method, str) or method not in ("auto", "dense", "cells"):
        raise ValueError(f"method = {method!r} is invalid: must be 'auto', 'dense' or 'cells'")
    return method


def check_arrays(positions: Any, radii: Any, box: float | None, headings: Any = None,
                 n: int | None = None, prefix: str = "") -> None:
    """Raise ValueError naming the argument (``prefix`` + its name) unless positions
    (B, n, 2), radii (B, n) and, when given, headings (B, n) match in shape (n agents when
    ``n`` is given) and hold what the kernels assume: finite entries, radii >= 0, headings
    in [-pi, pi), positions in [0, box) when periodic. A kernel given shorter arrays would
    read out of bounds, and one given positions outside the box would sum the wrong
    neighbours. The usual case, float64 arrays, is one compiled pass
    (``_kernels.state_in_range``); ``VicsekState.validate`` is this check."""
    p, r, h = positions, radii, headings
    with_h = h is not None
    if (type(p) is np.ndarray and type(r) is np.ndarray and p.dtype == np.float64
            and r.dtype == np.float64 and r.ndim == 2 and p.shape == (*r.shape, 2)
            and (n is None or r.shape[1] == n)
            and (not with_h or (type(h) is np.ndarray and h.dtype == np.float64
                                and h.shape == r.shape))
            and K.state_in_range(p, h if with_h else r, r, float(box or 0.0),
                                 box is not None, with_h)):
        return
    if with_h:  # the headings say n first, when given
        shape = np.shape(h)
        if len(shape) != 2:
            raise ValueError(f"{prefix}headings has shape {shape}: expected (B, n)")
        if n is not None and shape[1] != n:
            raise ValueError(f"{prefix}headings has shape {shape}: n = {shape[1]} agents, "
                             f"expected {n}")
        n = shape[1]
    r = check_array(f"{prefix}radii", r, (None, None) if n is None else (None, n))
    B, m = r.shape
    p = check_array(f"{prefix}positions", p, (B, m, 2))
    if np.any(r < 0):
        raise ValueError(f"{prefix}radii is invalid: radii must be >= 0")
    if with_h:
        h = check_array(f"{prefix}headings", h, (B, m))
        if np.any(h < -np.pi) or np.any(h >= np.pi):
            raise ValueError(f"{prefix}headings is invalid: every heading must lie in "
                             "[-pi, pi)")
    if box is not None and (np.any(p < 0) or np.any(p >= box)):
        raise ValueError(f"{prefix}positions is invalid: must lie in [0, L) = [0, {box}) "
                         "(periodic)")


def _split(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(positions[..., 0], dtype=float),
            np.ascontiguousarray(positions[..., 1], dtype=float))


_EMPTY1 = np.zeros(1, np.int64)
_EMPTYOFF = np.zeros((1, 2))


def neighbor_sums(
    headings: np.ndarray,
    positions: np.ndarray,
    radii: np.ndarray,
    box: float | None,
    method: Method = "auto",
) -> np.ndarray:
    """Unweighted sums over N_i: (B, n, 4) = (sum cos theta_j, sum sin theta_j, sum theta_j, |N_i|).

    headings: (B, n); positions: (B, n, 2); radii: (B, n); box: L or None (open plane).
    """
    check_arrays(positions, radii, box, headings)
    B, n = np.shape(headings)
    X, Y = _split(positions)
    TH = np.ascontiguousarray(headings, dtype=float)
    R = np.ascontiguousarray(radii, dtype=float)
    acc = np.empty((B, n, 4))
    C, S = cos_sin(TH)
    K.visit_all(X, Y, TH, C, S, R, float(box or 0.0), box is not None,
                choose_cells(R, box, method), _max_cells_per_axis(n), K.MODE_SUM, acc,
                _EMPTY1, _EMPTY1, _EMPTY1, _EMPTYOFF)
    return acc


@dataclass(frozen=True)
class Neighbors:
    """Neighbour lists of B copies in CSR form over the B*n rows (row = b*n + i).

    indptr: (B*n + 1,) int64; indices: (nnz,) int64, local agent index j of each neighbour;
    offsets: (nnz, 2), the displacement X_j - X_i (minimal image when periodic).
    Row order within a row is unspecified (it depends on the path).
    """

    B: int
    n: int
    indptr: np.ndarray
    indices: np.ndarray
    offsets: np.ndarray

    @property
    def counts(self) -> np.ndarray:
        """|N_i|: (B, n)."""
        return np.diff(self.indptr).reshape(self.B, self.n)

    @property
    def rows(self) -> np.ndarray:
        """Row (b*n + i) of every entry: (nnz,)."""
        return np.repeat(np.arange(self.B * self.n), np.diff(self.indptr))

    @property
    def global_indices(self) -> np.ndarray:
        """Flat index b*n + j of every neighbour: (nnz,)."""
        return (self.rows // self.n) * self.n + self.indices

    def sets(self, b: int, i: int) -> set[int]:
        r = b * self.n + i
        return set(self.indices[self.indptr[r]: self.indptr[r + 1]].tolist())

    def dense_mask(self, b: int) -> np.ndarray:
        """neighbours[i, j] = j in N_i for copy b: (n, n) bool."""
        m = np.zeros((self.n, self.n), bool)
        lo, hi = self.indptr[b * self.n], self.indptr[(b + 1) * self.n]
        rows = np.repeat(np.arange(self.n), np.diff(self.indptr[b * self.n: (b + 1) * self.n + 1]))
        m[rows, self.indices[lo:hi]] = True
        return m


class Workspace:
    """Room for the one-pass lists, kept from one call to the next: the last number of pairs
    (the next call's guess) and the scratch of the cell-list copies (their records before
    the sort by row). The engine keeps one in its Plan. The kernels hold the GIL and the
    scratch is only used within one call, so sharing one is safe (the guess just worsens)."""

    __slots__ = ("nnz", "s_row", "s_idx", "s_off", "dense_most", "d_idx", "d_off")

    def __init__(self) -> None:
        self.nnz = -1
        self.s_row = self.s_idx = _EMPTY1
        self.s_off = _EMPTYOFF
        # The threaded dense pass: records of the fullest copy last time, per-copy regions.
        self.dense_most = -1
        self.d_idx = _EMPTY1
        self.d_off = _EMPTYOFF

    def _regions(self, size: int) -> None:
        if size > self.d_idx.shape[0]:
            self.d_idx = np.empty(size, np.int64)
            self.d_off = np.empty((size, 2))

    def _scratch(self, size: int) -> None:
        if size > self.s_idx.shape[0]:
            self.s_row = np.empty(size, np.int64)
            self.s_idx = np.empty(size, np.int64)
            self.s_off = np.empty((size, 2))


def _guess_pairs(P: np.ndarray, R: np.ndarray, box: float | None) -> int:
    """Expected number of directed pairs of B copies (uniform density), a first guess."""
    B, n = R.shape
    if box is not None:
        area = float(box) ** 2
    else:
        area = float(np.ptp(P[..., 0])) * float(np.ptp(P[..., 1]))
    frac = min(1.0, np.pi * float(np.mean(R * R)) / max(area, 1e-300))
    return int(1.25 * B * n * (1.0 + (n - 1) * frac))


def sums_and_lists(
    P: np.ndarray, TH: np.ndarray, R: np.ndarray, box: float | None, system_one: bool,
    use_cells: np.ndarray, max_cells_per_axis: int, ws: Workspace | None = None,
    threads: bool = False,
) -> tuple[np.ndarray, Neighbors]:
    """thetã (B, n) and the neighbour lists from one call (``K.neighbourhood_all``: dense
    copies record the pairs as they sum, cell-list copies in a second pass over the same
    blocks, in the order of the sums).

    P: (B, n, 2), TH, R: (B, n), contiguous float64. ``ws`` sizes the buffers from the last
    call; when they overflow they grow and the pass is redone (the sums are the same).
    ``threads``: a batch of dense copies runs on every core (``K.neighbourhood_dense_par``,
    bitwise the same result).
    """
    B, n = R.shape
    ws = Workspace() if ws is None else ws
    need = ws.nnz if ws.nnz >= 0 else _guess_pairs(P, R, box)
    cap = need + need // 8 + n + 1
    cells = bool(use_cells.any())
    if not cells and threads:
        return _dense_lists_par(P, TH, R, box, system_one, ws, need, cap)
    if cells:
        ws._scratch(cap // B + n + 1)
    L, periodic = float(box or 0.0), box is not None
    while True:
        tilde, indptr, idx, off, nnz, most = K.neighbourhood_all(
            P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, cap, ws.s_row,
            ws.s_idx, ws.s_off)
        if nnz < cap and most < ws.s_idx.shape[0]:
            break
        cap = max(cap, nnz + nnz // 8 + n + 1)
        ws._scratch(most + most // 8 + n + 1)
    ws.nnz = nnz
    return tilde, Neighbors(B, n, indptr, idx[:nnz], off[:nnz])


def _dense_lists_par(P, TH, R, box, system_one, ws, need, cap):
    B, n = R.shape
    per = ws.dense_most if ws.dense_most >= 0 else need // B
    dcap = per + per // 8 + n + 1
    L, periodic = float(box or 0.0), box is not None
    while True:
        ws._regions(B * dcap)
        tilde, indptr, idx, off, nnz, most = K.neighbourhood_dense_par(
            P, TH, R, L, periodic, system_one, cap, dcap, ws.d_idx, ws.d_off)
        if nnz < cap and most < dcap:
            break
        cap = max(cap, nnz + nnz // 8 + n + 1)
        dcap = max(dcap, most + most // 8 + n + 1)
    ws.nnz = nnz
    ws.dense_most = most
    return tilde, Neighbors(B, n, indptr, idx[:nnz], off[:nnz])


def neighbor_lists(
    positions: np.ndarray,
    radii: np.ndarray,
    box: float | None,
    method: Method = "auto",
) -> Neighbors:
    """All neighbour lists of B copies. positions: (B, n, 2); radii: (B, n).

    Two passes (count, then fill the exact-size CSR); ``dynamics.neighbourhood(...,
    lists=True)`` records the same sets and offsets with the sums (on the cell list also in
    the same order). Recording alone is not cheaper here at large n (its records go through
    a scratch and a sort).
    """
    check_arrays(positions, radii, box)
    B, n = np.shape(radii)
    X, Y = _split(positions)
    R = np.ascontiguousarray(radii, dtype=float)
    use_cells = choose_cells(R, box, method)
    L = float(box or 0.0)
    counts = np.zeros(B * n, np.int64)
    dummy = np.zeros((1, 1, 4))
    K.visit_all(X, Y, X, X, X, R, L, box is not None, use_cells, _max_cells_per_axis(n),
                K.MODE_COUNT, dummy, counts, _EMPTY1, _EMPTY1, _EMPTYOFF)
    indptr = np.zeros(B * n + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    # One slack entry: the dense fill writes rejected candidates one past a row's end.
    idx = np.empty(indptr[-1] + 1, np.int64)
    off = np.empty((indptr[-1] + 1, 2))
    K.visit_all(X, Y, X, X, X, R, L, box is not None, use_cells, _max_cells_per_axis(n),
                K.MODE_FILL, dummy, counts, indptr, idx, off)
    return Neighbors(B, n, indptr, idx[:-1], off[:-1])
