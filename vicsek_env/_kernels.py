"""Numba kernels of the neighbour search: one dense double loop and one cell list.

Both visit, for every copy b and agent i, the agents j with |X_i - X_j| <= r_i (minimal image
in the periodic box, i included) and do one of three things with each pair, by ``mode``:
0 accumulate (sum cos, sum sin, sum theta, count) into ``acc``; 1 count pairs into ``counts``;
2 write j and the displacement X_j - X_i into the CSR arrays. Sharing one loop per path keeps
the fused alignment sums and the explicit neighbour lists on the same distance test, so the
neighbour sets are identical by construction. Arrays are (B, n), float64, C-contiguous.
Serial on purpose: numba's threading layers stall on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MODE_SUM, MODE_COUNT, MODE_FILL = 0, 1, 2


@njit(cache=True, inline="always")
def _min_image(d, L):
    return d - L * np.floor(d / L + 0.5)


@njit(cache=True)
def _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, indptr, idx, off):
    n = X.shape[1]
    for i in range(n):
        xi = X[b, i]
        yi = Y[b, i]
        r2 = R[b, i] * R[b, i]
        k = indptr[b * n + i] if mode == MODE_FILL else 0
        sc = 0.0
        ss = 0.0
        st = 0.0
        cnt = 0
        for j in range(n):
            dx = X[b, j] - xi
            dy = Y[b, j] - yi
            if periodic:
                dx = _min_image(dx, L)
                dy = _min_image(dy, L)
            if dx * dx + dy * dy <= r2:
                if mode == MODE_SUM:
                    sc += C[b, j]
                    ss += S[b, j]
                    st += TH[b, j]
                elif mode == MODE_FILL:
                    idx[k] = j
                    off[k, 0] = dx
                    off[k, 1] = dy
                    k += 1
                cnt += 1
        if mode == MODE_SUM:
            acc[b, i, 0] = sc
            acc[b, i, 1] = ss
            acc[b, i, 2] = st
            acc[b, i, 3] = cnt
        elif mode == MODE_COUNT:
            counts[b * n + i] = cnt


@njit(cache=True)
def _grid(b, X, Y, R, L, periodic, max_cells_per_axis):
    """Cell size h >= r_max (a hair above, so rounding cannot lose a pair) and the grid shape."""
    n = X.shape[1]
    rmax = 0.0
    for i in range(R.shape[1]):
        if R[b, i] > rmax:
            rmax = R[b, i]
    rcell = rmax * (1.0 + 1e-9) + 1e-300
    if periodic:
        m = int(np.floor(L / rcell)) if L / rcell < 1e9 else 1_000_000_000
        if m > max_cells_per_axis:
            m = max_cells_per_axis
        if m < 1:
            m = 1
        return 0.0, 0.0, L / m, m, m
    x0 = X[b, 0]
    x1 = X[b, 0]
    y0 = Y[b, 0]
    y1 = Y[b, 0]
    for i in range(n):
        x0 = min(x0, X[b, i])
        x1 = max(x1, X[b, i])
        y0 = min(y0, Y[b, i])
        y1 = max(y1, Y[b, i])
    ext = max(x1 - x0, y1 - y0)
    h = max(rcell, ext / max_cells_per_axis)
    mx = int((x1 - x0) / h) + 1
    my = int((y1 - y0) / h) + 1
    return x0, y0, h, mx, my


@njit(cache=True)
def _visit_cells(
    b, X, Y, TH, C, S, R, L, periodic, max_cells_per_axis, mode, acc, counts, indptr, idx, off
):
    n = X.shape[1]
    x0, y0, h, mx, my = _grid(b, X, Y, R, L, periodic, max_cells_per_axis)
    ncell = mx * my
    cell = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cx = int((X[b, i] - x0) / h)
        cy = int((Y[b, i] - y0) / h)
        cx = min(max(cx, 0), mx - 1)
        cy = min(max(cy, 0), my - 1)
        c = cx * my + cy
        cell[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fillp = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell[i]
        order[fillp[c]] = i
        fillp[c] += 1
    # Sorted copies: the inner loop then streams through contiguous memory.
    xs = np.empty(n)
    ys = np.empty(n)
    for p in range(n):
        xs[p] = X[b, order[p]]
        ys[p] = Y[b, order[p]]
    if mode == MODE_SUM:
        cs = np.empty(n)
        ss_ = np.empty(n)
        ts = np.empty(n)
        for p in range(n):
            cs[p] = C[b, order[p]]
            ss_[p] = S[b, order[p]]
            ts[p] = TH[b, order[p]]
    else:
        cs = ss_ = ts = xs
    for cx in range(mx):
        for cy in range(my):
            c0 = cx * my + cy
            for p in range(start[c0], start[c0 + 1]):
                i = order[p]
                xi = xs[p]
                yi = ys[p]
                r2 = R[b, i] * R[b, i]
                k = indptr[b * n + i] if mode == MODE_FILL else 0
                sc = 0.0
                sn = 0.0
                st = 0.0
                cnt = 0
                for ddx in range(-1, 2):
                    ncx = cx + ddx
                    if periodic:
                        ncx = ncx % mx
                    elif ncx < 0 or ncx >= mx:
                        continue
                    for ddy in range(-1, 2):
                        ncy = cy + ddy
                        if periodic:
                            ncy = ncy % my
                        elif ncy < 0 or ncy >= my:
                            continue
                        c1 = ncx * my + ncy
                        for q in range(start[c1], start[c1 + 1]):
                            dx = xs[q] - xi
                            dy = ys[q] - yi
                            if periodic:
                                dx = _min_image(dx, L)
                                dy = _min_image(dy, L)
                            if dx * dx + dy * dy <= r2:
                                if mode == MODE_SUM:
                                    sc += cs[q]
                                    sn += ss_[q]
                                    st += ts[q]
                                elif mode == MODE_FILL:
                                    idx[k] = order[q]
                                    off[k, 0] = dx
                                    off[k, 1] = dy
                                    k += 1
                                cnt += 1
                if mode == MODE_SUM:
                    acc[b, i, 0] = sc
                    acc[b, i, 1] = sn
                    acc[b, i, 2] = st
                    acc[b, i, 3] = cnt
                elif mode == MODE_COUNT:
                    counts[b * n + i] = cnt


@njit(cache=True)
def visit_all(X, Y, TH, C, S, R, L, periodic, use_cells, max_cells_per_axis, mode, acc, counts,
              indptr, idx, off):
    """Run one mode over every copy b; ``use_cells[b]`` picks the path per copy."""
    for b in range(X.shape[0]):
        if use_cells[b]:
            _visit_cells(b, X, Y, TH, C, S, R, L, periodic, max_cells_per_axis, mode, acc,
                         counts, indptr, idx, off)
        else:
            _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, indptr, idx, off)


@njit(cache=True)
def periodic_grid_size(R, L, max_cells_per_axis):
    """Cells per axis of the periodic grid of each copy: (B,) int."""
    out = np.empty(R.shape[0], np.int64)
    dummy = np.zeros((R.shape[0], 1))
    for b in range(R.shape[0]):
        _, _, _, m, _ = _grid(b, dummy, dummy, R, L, True, max_cells_per_axis)
        out[b] = m
    return out
