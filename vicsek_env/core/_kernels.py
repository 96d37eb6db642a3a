"""Numba kernels of the neighbour search and of the fused step: a dense loop and a cell list.

Both visit, for every copy b and agent i, the agents j with |X_i - X_j| <= r_i (minimal image
in the periodic box, i included) and do one thing with each pair, by ``mode``:
MODE_SUM accumulates (sum cos, sum sin, sum theta, count); MODE_SUM_I / MODE_SUM_II only the
half a step of System I / II needs; MODE_COUNT counts pairs; MODE_FILL writes j and the
displacement X_j - X_i into CSR arrays. ``neighbourhood_all`` gives thetã and the lists in one
call (the dense path records the pairs as it sums; the cell list records them in a second pass
over the same blocks in the same order). Every summing and listing loop uses the same distance
test, and the two paths compute the displacement with the same operations (difference, then
one shift of L), so their neighbour sets agree. On the cell list each sum and each list row
runs over the agent's 3 x 3 block in segment order, so the sums, the two-pass lists and the
recorded lists hold the neighbours in the same order.
Arrays are (B, n) float64. Copies are independent, so the batched entry points run them on
every core (``prange`` over copies, in the ``*_par`` twins of the serial loops; the caller
picks by the amount of work): each copy's arithmetic is the serial one, written to its own
rows, so the results are bitwise the same for any number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from vicsek_env.core import kernel_cache
from vicsek_env.core._trig import atan2_finite, sin_cos, sin_cos_small
from vicsek_env.core.metrics import order_of
from vicsek_env.core.threading_layer import preload_tbb

preload_tbb()  # before any parallel call picks numba's threading layer

MODE_SUM, MODE_COUNT, MODE_FILL = 0, 1, 2
MODE_RECORD = 5  # the cell list's pairs as (row, agent, offset) records (``_scan_sorted``)
# The step needs only half the sums: (sum cos, sum sin) for System I, (sum theta, count) for II.
MODE_SUM_I, MODE_SUM_II = 3, 4
PI = np.pi
TWO_PI = 2.0 * np.pi
_BELOW_PI = np.nextafter(np.pi, 0.0)  # System II's mean must stay in [-pi, pi) under rounding


def _target_has_avx512() -> bool:
    """Whether numba compiles for a target with AVX-512: 8-lane float64 vectors and 32
    vector registers. The features are the ones numba's JIT codegen uses: ``CPU_FEATURES``
    if set, else ``numba.core.codegen.get_host_cpu_features`` (the host's, with
    ``NUMBA_ENABLE_AVX=0`` applied)."""
    from numba.core import codegen, config

    features = config.CPU_FEATURES
    if features is None:
        features = codegen.get_host_cpu_features()
    return "+avx512f" in features.split(",")


# The block sums' lane pass takes two candidates per pass over the lanes, in whole 8-lane
# vectors, on targets with AVX-512 (``_lane_pass``); elsewhere one, in 4-lane vectors. The
# sums are bitwise the same either way; only the speed differs (docs/speed.md).
LANE_PAIRS = _target_has_avx512()
# The fewest lanes: LLVM sends a lane loop of fewer trips to its scalar copy.
_MIN_LANES = 8


@njit(cache=True)
def state_in_range(P, TH, R, L, periodic, with_headings):
    """Whether a state's arrays (P (B, n, 2), TH (B, n) (read only ``with_headings``), R
    (B, n), float64, shapes already checked) hold what every kernel assumes: finite
    headings in [-pi, pi), finite radii >= 0, finite positions, in [0, L) when periodic.
    One pass per array and copy, no temporaries: the check before a kernel runs on a
    caller's arrays (``neighbors.check_arrays``). Each loop counts its misses instead of
    leaving at the first: a loop without a branch runs in SIMD lanes (about twice as fast
    at n = 1e4, and the state is valid as a rule). Written so that NaN fails every test."""
    B, n = R.shape
    for b in range(B):
        bad = 0
        for i in range(n):
            r = R[b, i]
            bad += not ((r >= 0.0) & (r < np.inf))
        if periodic:
            for i in range(n):
                x = P[b, i, 0]
                y = P[b, i, 1]
                bad += not ((x >= 0.0) & (x < L) & (y >= 0.0) & (y < L))
        else:
            for i in range(n):
                bad += not ((np.abs(P[b, i, 0]) < np.inf) & (np.abs(P[b, i, 1]) < np.inf))
        if with_headings:
            for i in range(n):
                t = TH[b, i]
                bad += not ((t >= -PI) & (t < PI))
        if bad:
            return False
    return True


@njit(cache=True)
def all_finite(a):
    """Whether every entry of ``a`` (B, n) is finite: a call of its own, as inside a
    parallel kernel ``np.isfinite(a).all()`` would be two parallel regions (the test, then
    the reduction). A count of the misses, without a branch or a temporary, runs in SIMD
    lanes (about 4x ``np.isfinite(a).all()`` at n = 1e4)."""
    bad = 0
    for b in range(a.shape[0]):
        for i in range(a.shape[1]):
            bad += not (np.abs(a[b, i]) < np.inf)
    return bad == 0


@njit(cache=True, inline="always")
def held(arrays):
    """Nothing: a last use of each array of the tuple ``arrays``, unconditional, at the exit
    of an ``inline`` helper. numba releases an array variable after its last use. When, in
    a helper with two or more array arguments, that use sits inside a branch, the reference
    count pruner (numba's LLVM pass) keeps the increment and decrement numba puts around
    the inlined body: two atomic operations per array per call, about 25 ns a call (27
    against 0.3 in ``tests/core/test_refcounts.py``), which in the per-agent loop was a
    quarter of the engine's observation pass. Called on the helper's array arguments just
    before its one return, it moves every release to the exit, where the pruner removes
    each pair."""


@njit(cache=True, inline="always")
def _min_image(d, L, half):
    # Positions lie in [0, L), so |d| < L and one shift of L is the minimal image. Written as
    # a select (no branch) so the dense loop pipelines; the shift is subtracted after the
    # difference, exactly as in the cell list, so both paths round identically.
    return d - L * ((d > half) * 1.0 - (d < -half) * 1.0)


@njit(cache=True, inline="always")
def _displacement(dx, dy, periodic, L, half):
    if periodic:
        return _min_image(dx, L, half), _min_image(dy, L, half)
    return dx, dy


@njit(cache=True, inline="always")
def _wrap_angle(x):
    # One shift covers |x| < 3 pi (thetã in [-pi, pi] plus an increment below 2 pi); the
    # general modulo is the fallback. The result is in [-pi, pi).
    if x >= PI:
        x -= TWO_PI
    elif x < -PI:
        x += TWO_PI
    if x >= PI or x < -PI:
        x = (x + PI) % TWO_PI - PI
    return -PI if x >= PI else x


@njit(cache=True, inline="always")
def _wrap_pos(x, L):
    if x >= L:
        x -= L
    elif x < 0.0:
        x += L
    if x >= L or x < 0.0:
        x = x % L
    return 0.0 if x >= L else x


# ---- dense path ------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _min_image_sel(d, L, half):
    """``_min_image`` as two selects: bitwise the same value (d - L * 1.0 is d - L,
    d - L * -1.0 is d + L, d - L * 0.0 is d), a form LLVM vectorises (in a loop with no
    carried value; in the summing loop the arithmetic form pipelines better)."""
    d = d - L if d > half else d
    return d + L if d < -half else d


@njit(cache=True, inline="always")
def _dense_lanes(xs, ys, ua, ub, r2, L, half, periodic, a0, a1, lo, hi):
    """a0[i] = sum over j of w_ij ua[j], a1[i] = sum of w_ij ub[j] for lo <= i < hi
    (w_ij = 1 iff |X_j - X_i| <= r_i, else 0), j in index order from +0.0. The agents j are
    the outer loop and the agents i the SIMD lanes of the inner one, which carries no value,
    so a row's sums do not depend on which other rows are computed with it."""
    n = xs.shape[0]
    for i in range(lo, hi):
        a0[i] = 0.0
        a1[i] = 0.0
    for j in range(n):
        xj = xs[j]
        yj = ys[j]
        uj = ua[j]
        vj = ub[j]
        if periodic:
            for i in range(lo, hi):
                dx = _min_image_sel(xj - xs[i], L, half)
                dy = _min_image_sel(yj - ys[i], L, half)
                hit = dx * dx + dy * dy <= r2[i]
                a0[i] += uj if hit else 0.0
                a1[i] += vj if hit else 0.0
        else:
            for i in range(lo, hi):
                dx = xj - xs[i]
                dy = yj - ys[i]
                hit = dx * dx + dy * dy <= r2[i]
                a0[i] += uj if hit else 0.0
                a1[i] += vj if hit else 0.0


@njit(cache=True)
def _dense_sums(b, xs, ys, cs, ss, ts, R, L, periodic, mode, acc, lo, hi):
    """The summing modes of ``_visit_dense`` without records, for the rows lo <= i < hi of
    copy b: the same 0/1-weighted sums over every j in index order, with the agents i as
    SIMD lanes (``_dense_lanes``), so bitwise ``_visit_dense``'s and the engine's (which
    sums over the neighbours only: a zero product leaves a round-to-nearest sum started at
    +0.0 unchanged, as it is never -0.0, and cos, sin and the headings are finite), and the
    same for any split of the rows."""
    n = xs.shape[0]
    half = 0.5 * L
    r2 = np.empty(n)
    for i in range(lo, hi):
        r2[i] = R[b, i] * R[b, i]
    a0 = np.empty(n)
    a1 = np.empty(n)
    for col in (0, 2):  # (sum cos, sum sin), then (sum theta, count)
        if col == 0 and mode != MODE_SUM_II:
            _dense_lanes(xs, ys, cs, ss, r2, L, half, periodic, a0, a1, lo, hi)
        elif col == 2 and mode != MODE_SUM_I:
            _dense_lanes(xs, ys, ts, np.ones(n), r2, L, half, periodic, a0, a1, lo, hi)
        else:  # a half the mode does not ask for
            a0[:] = 0.0
            a1[:] = 0.0
        for i in range(lo, hi):
            acc[b, i, col] = a0[i]
            acc[b, i, col + 1] = a1[i]


@njit(cache=True)
def _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, indptr, idx, off,
                 rec, kr):
    """One copy on the dense path. With ``rec`` (summing modes) the accepted pairs of the
    sums are also written to idx/off from slot ``kr`` on, rows in order, so the records are
    CSR already (counts[b*n + i] set); returns the slot after the last record (``kr`` when
    not recording). Writes are clamped to the last slot: overflow iff the result >= len(idx).
    """
    n = X.shape[1]
    last = idx.shape[0] - 1
    half = 0.5 * L
    xs = X[b].copy()
    ys = Y[b].copy()
    summing = mode == MODE_SUM or mode == MODE_SUM_I or mode == MODE_SUM_II
    if summing:
        cs = C[b].copy()
        ss = S[b].copy()
        ts = TH[b].copy()
        if not rec:
            _dense_sums(b, xs, ys, cs, ss, ts, R, L, periodic, mode, acc, 0, n)
            return kr
    else:
        cs = ss = ts = xs
    for i in range(n):
        xi = xs[i]
        yi = ys[i]
        r2 = R[b, i] * R[b, i]
        if summing:
            sc = 0.0
            sn = 0.0
            st = 0.0
            cnt = 0.0
            k0 = kr
            for j in range(n):
                dx, dy = _displacement(xs[j] - xi, ys[j] - yi, periodic, L, half)
                # Branch-free: a random accept/reject branch mispredicts a third of the time.
                hit = dx * dx + dy * dy <= r2
                w = hit * 1.0
                if mode != MODE_SUM_II:
                    sc += w * cs[j]
                    sn += w * ss[j]
                if mode != MODE_SUM_I:
                    st += w * ts[j]
                    cnt += w
                if rec:
                    # Branch-free as the MODE_FILL loop: a rejected j is overwritten next.
                    kw = min(kr, last)
                    idx[kw] = j
                    off[kw, 0] = dx
                    off[kw, 1] = dy
                    kr += hit
            if rec:
                counts[b * n + i] = kr - k0
            acc[b, i, 0] = sc
            acc[b, i, 1] = sn
            acc[b, i, 2] = st
            acc[b, i, 3] = cnt
        elif mode == MODE_COUNT:
            cnt_i = 0
            for j in range(n):
                dx, dy = _displacement(xs[j] - xi, ys[j] - yi, periodic, L, half)
                cnt_i += dx * dx + dy * dy <= r2
            counts[b * n + i] = cnt_i
        else:
            # Branch-free fill: write every candidate at k and advance k only for a neighbour.
            # A rejected candidate lands on the next row's first slot, which that row (visited
            # next: the dense path goes through rows in order) overwrites; ``idx`` and ``off``
            # have one slack entry at the end for the very last row.
            k = indptr[b * n + i]
            for j in range(n):
                dx, dy = _displacement(xs[j] - xi, ys[j] - yi, periodic, L, half)
                idx[k] = j
                off[k, 0] = dx
                off[k, 1] = dy
                k += dx * dx + dy * dy <= r2
    return kr


# ---- cell list -------------------------------------------------------------------------------


@njit(cache=True)
def _grid(xs, ys, rs, L, periodic, max_cells_per_axis):
    """Cell side h >= r_max (a hair above, so rounding cannot lose a pair) and grid shape.

    Periodic: m = floor(L / r_max) cells per axis of side L / m (capped). Open plane: a grid
    over the bounding box. Returns (x0, y0, h, mx, my).
    """
    rmax = 0.0
    for i in range(rs.shape[0]):
        if rs[i] > rmax:
            rmax = rs[i]
    rcell = rmax * (1.0 + 1e-9) + 1e-300
    if periodic:
        q = L / rcell
        m = max_cells_per_axis if q > max_cells_per_axis else int(np.floor(q))
        m = max(m, 1)
        return 0.0, 0.0, L / m, m, m
    x0 = xs[0]
    x1 = xs[0]
    y0 = ys[0]
    y1 = ys[0]
    for i in range(xs.shape[0]):
        x0 = min(x0, xs[i])
        x1 = max(x1, xs[i])
        y0 = min(y0, ys[i])
        y1 = max(y1, ys[i])
    h = max(rcell, max(x1 - x0, y1 - y0) / max_cells_per_axis)
    return x0, y0, h, int((x1 - x0) / h) + 1, int((y1 - y0) / h) + 1


@njit(cache=True)
def _cell_order(xs, ys, x0, y0, h, mx, my):
    """Counting sort by cell: (order (n,), start (mx*my + 1,)); order[k] = k-th agent."""
    n = xs.shape[0]
    order = np.empty(n, np.int64)
    return order, _cell_order_into(xs, ys, x0, y0, h, mx, my, np.empty(n, np.int64), order)


@njit(cache=True)
def _cell_order_into(xs, ys, x0, y0, h, mx, my, cell, order):
    """``_cell_order`` into the caller's cell (n,) (scratch) and order (n,); returns start."""
    n = xs.shape[0]
    ncell = mx * my
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        cx = min(max(int((xs[i] - x0) / h), 0), mx - 1)
        cy = min(max(int((ys[i] - y0) / h), 0), my - 1)
        c = cx * my + cy
        cell[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fillp = start[:-1].copy()
    for i in range(n):
        c = cell[i]
        order[fillp[c]] = i
        fillp[c] += 1
    return start


@njit(cache=True, inline="always")
def _neighbour_cell(c, dc, m, periodic, L):
    """Cell c + dc along one axis and the shift to subtract from that coordinate difference.

    Periodic: a wrapped cell carries a shift of -+L (m >= 3 per axis, so no cell is visited
    twice). Open plane: there is no cell beyond the grid (returned as -1).
    """
    nc = c + dc
    if nc < 0:
        if periodic:
            return nc + m, L
        return -1, 0.0
    if nc >= m:
        if periodic:
            return nc - m, -L
        return -1, 0.0
    return nc, 0.0


@njit(cache=True, inline="always")
def _add_column(start, base, cy, my, sx, periodic, L, seg_lo, seg_hi, seg_sx, seg_sy, nseg):
    """Append cells (column at ``base``, rows cy-1 .. cy+1) as segments of the sorted order;
    one segment when the rows are contiguous (no wrap, no edge). Returns the new count."""
    if cy >= 1 and cy + 1 < my:
        seg_lo[nseg] = start[base + cy - 1]
        seg_hi[nseg] = start[base + cy + 2]
        seg_sx[nseg] = sx
        seg_sy[nseg] = 0.0
        nseg += 1
    else:
        for ddy in range(-1, 2):
            ncy, sy = _neighbour_cell(cy, ddy, my, periodic, L)
            if ncy < 0:
                continue
            seg_lo[nseg] = start[base + ncy]
            seg_hi[nseg] = start[base + ncy + 1]
            seg_sx[nseg] = sx
            seg_sy[nseg] = sy
            nseg += 1
    held((start, seg_lo, seg_hi, seg_sx, seg_sy))  # one exit, released there (``held``)
    return nseg


@njit(cache=True, inline="always")
def _block_segments(start, cx, cy, mx, my, periodic, L, seg_lo, seg_hi, seg_sx, seg_sy):
    """Cell (cx, cy)'s whole 3 x 3 stencil as at most 9 contiguous segments of the sorted
    order with their periodic shifts. Returns the segment count."""
    nseg = 0
    for ddx in range(-1, 2):
        ncx, sx = _neighbour_cell(cx, ddx, mx, periodic, L)
        if ncx >= 0:
            nseg = _add_column(start, ncx * my, cy, my, sx, periodic, L, seg_lo, seg_hi,
                               seg_sx, seg_sy, nseg)
    return nseg


@njit(cache=True, inline="always")
def _segment_buffers():
    """Scratch of ``_block_segments``: (lo, hi, x shift, y shift) of at most 9 segments."""
    return np.empty(9, np.int64), np.empty(9, np.int64), np.empty(9), np.empty(9)


@njit(cache=True, inline="always")
def _permute_into(order, X, Y, R, C, S, T, xs, ys, rs, cs, ss, ts):
    """xs[p] = X[order[p]], and so on for the six (n,) per-agent arrays."""
    for p in range(order.shape[0]):
        o = order[p]
        xs[p] = X[o]
        ys[p] = Y[o]
        rs[p] = R[o]
        cs[p] = C[o]
        ss[p] = S[o]
        ts[p] = T[o]


@njit(cache=True, inline="always")
def _sorted_rows(n):
    """Six new (n,) arrays for the per-agent x, y, r, cos, sin, theta in cell order."""
    return np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)


@njit(cache=True)
def _gather_sorted(order, X, Y, R, C, S, T):
    """The per-agent arrays X, Y, R, C, S, T (each (n,)) in cell order: six new (n,) arrays."""
    xs, ys, rs, cs, ss, ts = _sorted_rows(order.shape[0])
    _permute_into(order, X, Y, R, C, S, T, xs, ys, rs, cs, ss, ts)
    return xs, ys, rs, cs, ss, ts


@njit(cache=True, inline="always")
def _lane_pass(xv, yv, uv, vv, sx, sy, m, bx, by, br2, a0, a1, pairs):
    """One segment's candidates (xv, yv, uv, vv, views from 0: their loads need no
    negative-index wraparound) added into the m lanes' sums a0, a1, in order: a lane hears
    a candidate at squared distance <= br2[k], the displacement taken as the difference,
    then the segment's periodic shift (sx, sy). Called with the literal 0.0 for an
    unwrapped segment, where LLVM folds the shift away (d - 0.0 is d, -0.0 included):
    10 operations per vector of lanes instead of 12, bitwise the same sums.

    With ``pairs``, two candidates per pass over the lanes: a lane's sum is a chain through
    memory (its store, then the next candidate's load of it), and a pair of candidates
    loads and stores it once, as (a0[k] + s_t) + s_t+1, the same additions in the same
    order as two passes. With AVX-512 and the lanes a multiple of 8 (``_lanes_for``) that
    is 1.3x to 1.6x faster; with AVX2's 16 registers, 0.9x to 1.05x (``LANE_PAIRS``)."""
    T = xv.shape[0]
    t = 0
    # Both loops as while loops: a range with step 2, or an if for the odd candidate,
    # compiled to block sums 2 to 4x slower at rho = 4 (LLVM 22, measured).
    while pairs and t + 2 <= T:
        xq = xv[t]
        yq = yv[t]
        uq = uv[t]
        vq = vv[t]
        xr = xv[t + 1]
        yr = yv[t + 1]
        ur = uv[t + 1]
        vr = vv[t + 1]
        for k in range(m):
            bxk = bx[k]
            byk = by[k]
            rk = br2[k]
            dx = (xq - bxk) - sx
            dy = (yq - byk) - sy
            hq = dx * dx + dy * dy <= rk
            dx = (xr - bxk) - sx
            dy = (yr - byk) - sy
            hr = dx * dx + dy * dy <= rk
            a0[k] = (a0[k] + (uq if hq else 0.0)) + (ur if hr else 0.0)
            a1[k] = (a1[k] + (vq if hq else 0.0)) + (vr if hr else 0.0)
        t += 2
    while t < T:  # the odd candidate; without pairs, every candidate
        xq = xv[t]
        yq = yv[t]
        uq = uv[t]
        vq = vv[t]
        for k in range(m):
            dx = (xq - bx[k]) - sx
            dy = (yq - by[k]) - sy
            hit = dx * dx + dy * dy <= br2[k]
            a0[k] += uq if hit else 0.0
            a1[k] += vq if hit else 0.0
        t += 1


@njit(cache=True, inline="always")
def _lane_sums(xs, ys, ua, ub, start, cx, cy, mx, my, periodic, L, m, bx, by, br2, a0, a1,
               seg_lo, seg_hi, seg_sx, seg_sy, pairs):
    """The sums a0[k] = sum of ua[q], a1[k] = sum of ub[q] over the agents q of cell
    (cx, cy)'s 3 x 3 block that lane k hears (squared distance <= br2[k]), in segment order,
    from +0.0. Candidates are the outer loop, the m lanes the inner one: it carries no value
    and runs in SIMD lanes, and a lane's arithmetic is the scalar one. A miss adds +0.0 (a
    select, one AND in SIMD), which leaves the sum as the 0/1 weight's product did: a sum
    started at +0.0 is never -0.0."""
    for k in range(m):
        a0[k] = 0.0
        a1[k] = 0.0
    nseg = _block_segments(start, cx, cy, mx, my, periodic, L, seg_lo, seg_hi, seg_sx, seg_sy)
    for g in range(nseg):
        lo = seg_lo[g]
        hi = seg_hi[g]
        sx = seg_sx[g]
        sy = seg_sy[g]
        xv, yv, uv, vv = xs[lo:hi], ys[lo:hi], ua[lo:hi], ub[lo:hi]
        if sx == 0.0 and sy == 0.0:  # all but the border's segments
            _lane_pass(xv, yv, uv, vv, 0.0, 0.0, m, bx, by, br2, a0, a1, pairs)
        else:
            _lane_pass(xv, yv, uv, vv, sx, sy, m, bx, by, br2, a0, a1, pairs)


@njit(cache=True)
def _sums_block(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out):
    """Neighbour sums over agents in cell order (xs, ... sorted, (n,)): out[p] = (sum cos,
    sum sin, sum theta, count) over the agents q with |X_q - X_p| <= r_p, p included; only
    the half ``mode`` asks for (the other two columns are 0).

    Each sum runs over p's 3 x 3 block in segment order (``_block_segments``) from +0.0, the
    order the lists hold, so it depends only on the cell order. A cell's agents are the SIMD
    lanes of the inner loop, padded (``_lanes_for``) with lanes at NaN that hear no one (a
    NaN distance fails the test) to at least 8: LLVM runs a lane loop of fewer than 8 trips
    in its scalar copy, which at rho = 4 held about 40% of the agents. The
    displacement is the dense path's (difference, then one shift of L), so both paths have
    the same neighbour sets. (``_sums_columns`` per range of cell columns: each cell's sums
    are its own, so the ranges may run on different threads.)
    """
    _sums_columns(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out,
                  _ones_for(mode, xs.shape[0]), 0, mx)


@njit(cache=True)
def _ones_for(mode, n):
    """The count column's summand (n,) of ones for the modes that sum System II's half. (Not
    inlined: inside a parallel kernel ``np.ones`` would be a parallel region of its own.)"""
    return np.ones(n if mode != MODE_SUM_I else 0)


@njit(cache=True, inline="always")
def _lanes_for(m, pairs):
    """The lanes of a cell of m >= 1 agents in the block sums, the rest padded with lanes
    that hear no one: m rounded up to a multiple of 8 with ``pairs`` (a remainder of 4
    lanes would run in a 4-lane loop as slow as the 8-lane vectors before it), else to a
    multiple of 4 and at least ``_MIN_LANES``."""
    if pairs:
        return (m + 7) // 8 * 8
    return max((m + 3) // 4 * 4, _MIN_LANES)


@njit(cache=True, inline="always")
def _max_occupancy(start, c0, c1):
    """The most agents in one of cells c0 <= c < c1 (at least 1), from the cell starts."""
    occ = 1
    for c in range(c0, c1):
        occ = max(occ, start[c + 1] - start[c])
    return occ


@njit(cache=True)
def _sums_columns(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, ones, cx0,
                  cx1):
    """``_sums_block`` for the cells of columns cx0 <= cx < cx1 (rows start[cx0 my] to
    start[cx1 my] of out), with scratch of its own; ``ones`` (n,) of ones (``_ones_for``),
    read only in System II's modes. A function of its own, not inlined: called from a
    ``prange`` body it keeps the serial code's optimisation (inlined there, the run lost
    about 12% on one thread). The lane pass as ``LANE_PAIRS`` says (a constant here, so
    LLVM drops the other loop)."""
    _sums_columns_as(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, ones,
                     cx0, cx1, LANE_PAIRS)


@njit(cache=True, inline="always")
def _sums_columns_as(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, ones,
                     cx0, cx1, pairs):
    """``_sums_columns`` with the lane pass chosen by ``pairs``: the same bits either way
    (called with both by the tests, on any host). ``out`` is (n, 4), or (n, 2) for the modes
    of one half (``MODE_SUM_I``, ``MODE_SUM_II``: its two sums in columns 0 and 1; the
    fused run passes the transpose of two rows, so that thetã reads them as rows)."""
    room = _lanes_for(_max_occupancy(start, cx0 * my, cx1 * my), pairs)
    bx = np.empty(room)
    by = np.empty(room)
    br2 = np.empty(room)
    a0 = np.empty(room)
    a1 = np.empty(room)
    seg_lo, seg_hi, seg_sx, seg_sy = _segment_buffers()
    sum_i = mode != MODE_SUM_II
    sum_ii = mode != MODE_SUM_I
    c2 = out.shape[1] - 2  # System II's two columns
    if c2:  # of four, two may stay unwritten (two of two are all written below)
        for p in range(start[cx0 * my], start[cx1 * my]):
            for k in range(4):
                out[p, k] = 0.0
    for cx in range(cx0, cx1):
        for cy in range(my):
            c0 = cx * my + cy
            p0 = start[c0]
            m = start[c0 + 1] - p0
            if m == 0:
                continue
            mp = _lanes_for(m, pairs)
            for k in range(m):
                bx[k] = xs[p0 + k]
                by[k] = ys[p0 + k]
                br2[k] = rs[p0 + k] * rs[p0 + k]
            for k in range(m, mp):
                bx[k] = np.nan
                by[k] = np.nan
                br2[k] = -1.0
            if sum_i:
                _lane_sums(xs, ys, cs, ss, start, cx, cy, mx, my, periodic, L, mp, bx, by, br2,
                           a0, a1, seg_lo, seg_hi, seg_sx, seg_sy, pairs)
                for k in range(m):
                    out[p0 + k, 0] = a0[k]
                    out[p0 + k, 1] = a1[k]
            if sum_ii:
                _lane_sums(xs, ys, ts, ones, start, cx, cy, mx, my, periodic, L, mp, bx, by,
                           br2, a0, a1, seg_lo, seg_hi, seg_sx, seg_sy, pairs)
                for k in range(m):
                    out[p0 + k, c2] = a0[k]
                    out[p0 + k, c2 + 1] = a1[k]


@njit(cache=True)
def _scan_sorted(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out,
                 row0, orig, counts, indptr, idx, off):
    """The cell-list loop over agents stored in cell order (xs, ys, ... sorted, (n,)).

    Sums go to out[p] (p = sorted position; see ``_sums_block``). The listing modes run per
    agent p over its 3 x 3 block in segment order (the order of the sums), p included:
    MODE_COUNT and MODE_FILL write counts and CSR rows to row0 + orig[p]; MODE_RECORD
    writes every accepted directed pair as (row orig[p], agent orig[q], X_q - X_p) into
    counts / idx / off in turn, clamped to the last slot, and returns their number
    (overflow iff >= len(idx)).
    """
    if mode == MODE_SUM_I or mode == MODE_SUM_II or mode == MODE_SUM:
        _sums_block(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out)
        return 0
    seg_lo, seg_hi, seg_sx, seg_sy = _segment_buffers()
    kr = 0
    last = idx.shape[0] - 1
    for cx in range(mx):
        for cy in range(my):
            c0 = cx * my + cy
            if start[c0] == start[c0 + 1]:
                continue
            # The candidate cells as at most 9 contiguous segments of the sorted order with
            # their periodic shifts; computed once per cell, shared by its agents.
            nseg = _block_segments(start, cx, cy, mx, my, periodic, L, seg_lo, seg_hi, seg_sx,
                                   seg_sy)
            for p in range(start[c0], start[c0 + 1]):
                xi = xs[p]
                yi = ys[p]
                r2 = rs[p] * rs[p]
                op = orig[p]
                k = indptr[row0 + op] if mode == MODE_FILL else 0
                cnt = 0
                for g in range(nseg):
                    sx = seg_sx[g]
                    sy = seg_sy[g]
                    for q in range(seg_lo[g], seg_hi[g]):
                        dx = (xs[q] - xi) - sx
                        dy = (ys[q] - yi) - sy
                        hit = dx * dx + dy * dy <= r2
                        if mode == MODE_RECORD:
                            # Branch-free: a rejected pair is overwritten by the next one.
                            kw = min(kr, last)
                            counts[kw] = op
                            idx[kw] = orig[q]
                            off[kw, 0] = dx
                            off[kw, 1] = dy
                            kr += hit
                        elif hit:
                            if mode == MODE_FILL:
                                idx[k] = orig[q]
                                off[k, 0] = dx
                                off[k, 1] = dy
                                k += 1
                            cnt += 1
                if mode == MODE_COUNT:
                    counts[row0 + op] = cnt
    return kr


@njit(cache=True)
def _visit_cells(b, X, Y, TH, C, S, R, L, periodic, max_cells_per_axis, mode, acc, counts,
                 indptr, idx, off, rec, s_row, s_idx, s_off):
    """One copy on the cell list. With ``rec`` (summing modes) the pairs are also recorded in
    the scratch s_* (``_scan_sorted``'s MODE_RECORD); returns their number (0 when not
    recording)."""
    n = X.shape[1]
    x0, y0, h, mx, my = _grid(X[b], Y[b], R[b], L, periodic, max_cells_per_axis)
    order, start = _cell_order(X[b], Y[b], x0, y0, h, mx, my)
    # Sorted copies: the inner loop then streams through contiguous memory.
    xs, ys, rs, cs, ss, ts = _gather_sorted(order, X[b], Y[b], R[b], C[b], S[b], TH[b])
    out = np.empty((n, 4))
    kr = 0
    _scan_sorted(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, b * n, order,
                 counts, indptr, idx, off)
    kr = 0
    if rec:
        kr = _scan_sorted(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, MODE_RECORD, out,
                          0, order, s_row, indptr, s_idx, s_off)
    if mode != MODE_COUNT and mode != MODE_FILL:
        for p in range(n):
            for k in range(4):
                acc[b, order[p], k] = out[p, k]
    return kr


@njit(cache=True)
def visit_all(X, Y, TH, C, S, R, L, periodic, use_cells, max_cells_per_axis, mode, acc, counts,
              indptr, idx, off):
    """Run one mode over every copy b; ``use_cells[b]`` picks the path per copy."""
    for b in range(X.shape[0]):
        if use_cells[b]:
            _visit_cells(b, X, Y, TH, C, S, R, L, periodic, max_cells_per_axis, mode, acc,
                         counts, indptr, idx, off, False, counts, idx, off)
        else:
            _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, indptr, idx, off,
                         False, 0)


@njit(cache=True)
def periodic_grid_size(R, L, max_cells_per_axis):
    """Cells per axis of the periodic grid of each copy: (B,) int."""
    out = np.empty(R.shape[0], np.int64)
    for b in range(R.shape[0]):
        out[b] = _grid(R[b], R[b], R[b], L, True, max_cells_per_axis)[3]
    return out


# ---- the step --------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _aligned_from_sums(sums, system_one):
    """thetã from the neighbour sums (sum cos, sum sin, sum theta, count): System I atan2
    (pi mapped to -pi), System II the mean kept below pi. Sums of finite headings are
    finite, so ``atan2_finite`` (no call: SIMD lanes in a loop)."""
    if system_one:
        a = atan2_finite(sums[1], sums[0])
        return -PI if a >= PI else a  # _wrap_angle of a value in [-pi, pi]
    # A mean of headings in [-pi, pi) can round just outside that interval at either end.
    return min(max(sums[2] / sums[3], -PI), _BELOW_PI)


@njit(cache=True, inline="always")
def _move(a, inc, x, y, v, L, periodic):
    """New heading wrap(thetã + increment) and the move with it: (theta, cos, sin, x, y)."""
    th = _wrap_angle(a + inc)
    s, c = sin_cos_small(th)  # th in [-pi, pi)
    x = x + v * c
    y = y + v * s
    if periodic:
        x = _wrap_pos(x, L)
        y = _wrap_pos(y, L)
    return th, c, s, x, y


@njit(cache=True, inline="always")
def _shift_once(x, lo, hi, period):
    """x moved by one period towards [lo, hi), as the first shift of ``_wrap_angle`` and
    ``_wrap_pos``, in selects: (value, whether it is in [lo, hi), i.e. final)."""
    w = x - period if x >= hi else x
    w = w + period if x < lo else w
    return w, (w >= lo) & (w < hi)


@njit(cache=True, inline="always")
def _move_lanes(a, inc, x, y, v, L, periodic):
    """``_move`` where one shift wraps the heading and the position (always, but for an
    increment beyond 2 pi or a step beyond L): bitwise ``_move`` where ok, no call and no
    branch (SIMD lanes). Returns (theta, cos, sin, x, y, ok)."""
    th, ok = _shift_once(a + inc, -PI, PI, TWO_PI)
    s, c = sin_cos_small(th)
    x = x + v * c
    y = y + v * s
    if periodic:
        x, okx = _shift_once(x, 0.0, L, L)
        y, oky = _shift_once(y, 0.0, L, L)
        ok = ok & okx & oky
    return th, c, s, x, y, ok


@njit(cache=True, inline="always")
def _move_row(tilde, inc, px, py, v, L, periodic, th_out, c_out, s_out, x_out, y_out, bad):
    """``_move`` of every agent of one copy ((n,) contiguous rows, as a strided one keeps the
    loop scalar; the outputs may be the inputs px, py): a loop of ``_move_lanes``, which
    keeps x, y where a lane is not ok, then ``_move`` itself for those (flagged in ``bad``
    (n,) bool). Bitwise ``_move`` per agent."""
    nbad = 0
    for p in range(tilde.shape[0]):
        x0 = px[p]
        y0 = py[p]
        th, c, s, x, y, ok = _move_lanes(tilde[p], inc[p], x0, y0, v, L, periodic)
        th_out[p] = th
        c_out[p] = c
        s_out[p] = s
        x_out[p] = x if ok else x0
        y_out[p] = y if ok else y0
        bad[p] = not ok
        nbad += not ok
    if nbad:
        for p in range(tilde.shape[0]):
            if bad[p]:
                th, c, s, x, y = _move(tilde[p], inc[p], x_out[p], y_out[p], v, L, periodic)
                th_out[p] = th
                c_out[p] = c
                s_out[p] = s
                x_out[p] = x
                y_out[p] = y
    held((tilde, inc, px, py, th_out, c_out, s_out, x_out, y_out, bad))  # (``held``)


@njit(cache=True, inline="always")
def _aligned_row(sums, system_one, out, buf):
    """thetã (n,) of one copy's sums (n, 4), bitwise ``_aligned_from_sums``: the two columns
    it needs copied into ``buf`` (>= 2 n,) first, as a loop over rows of four stays scalar."""
    n = sums.shape[0]
    u = buf[:n]
    w = buf[n: 2 * n]
    k = 1 if system_one else 2
    for p in range(n):
        u[p] = sums[p, k]
        w[p] = sums[p, k - 1] if system_one else sums[p, 3]
    _aligned_cols(u, w, system_one, out)


@njit(cache=True, inline="always")
def _aligned_cols(u, w, system_one, out):
    """thetã (n,) from the two sums ``_aligned_from_sums`` reads, as columns: u the sum of
    sines (System I) or of headings (II), w the sum of cosines or the count. Loops with no
    call: SIMD lanes."""
    if system_one:
        for p in range(u.shape[0]):
            a = atan2_finite(u[p], w[p])
            out[p] = -PI if a >= PI else a
    else:
        for p in range(u.shape[0]):
            out[p] = min(max(u[p] / w[p], -PI), _BELOW_PI)
    held((u, w, out))  # released after both loops (``held``)


@njit(cache=True, inline="always")
def _cos_sin_rows(TH):
    """cos and sin of headings (B, n), as the step computes them."""
    C = np.empty_like(TH)
    S = np.empty_like(TH)
    for b in range(TH.shape[0]):
        for i in range(TH.shape[1]):
            S[b, i], C[b, i] = sin_cos(TH[b, i])
    return C, S


@njit(cache=True)
def align_all(X, Y, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis):
    """thetã of B copies (B, n): the first half of ``step_all``, the same sums in the same
    order, so the thetã an observer sees is bitwise the one the step applies."""
    B, n = TH.shape
    tilde = np.empty_like(TH)
    acc = np.empty((B, n, 4))
    e1 = np.zeros(1, np.int64)  # placeholders for the CSR arguments the sums do not use
    e2 = np.zeros((1, 2))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    C, S = _cos_sin_rows(TH)
    visit_all(X, Y, TH, C, S, R, L, periodic, use_cells, max_cells_per_axis, mode, acc, e1, e1,
              e1, e2)
    buf = np.empty(2 * n)
    for b in range(B):
        _aligned_row(acc[b], system_one, tilde[b], buf)
    return tilde


@njit(cache=True)
def _rows_to_csr(s_row, s_idx, s_off, nrec, row0, n, k0, counts, idx, off):
    """Counting sort of one cell-list copy's records s_*[:nrec] by row (agent 0..n-1) into
    idx/off from slot k0 on; sets counts[row0 + i]."""
    pos = np.zeros(n + 1, np.int64)
    for t in range(nrec):
        pos[s_row[t] + 1] += 1
    for i in range(n):
        counts[row0 + i] = pos[i + 1]
        pos[i + 1] += pos[i]
    for t in range(nrec):
        k = k0 + pos[s_row[t]]
        pos[s_row[t]] += 1
        idx[k] = s_idx[t]
        off[k, 0] = s_off[t, 0]
        off[k, 1] = s_off[t, 1]


@njit(cache=True)
def neighbourhood_all(P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, cap,
                      s_row, s_idx, s_off):
    """thetã (B, n) of B copies, positions P (B, n, 2), and with cap > 0 their neighbour
    lists (dense copies: recorded in the summing traversal; cell-list copies: in a second
    pass over the same blocks, in the order of the sums). The sums are ``align_all``'s,
    bitwise.

    Returns (thetã, indptr (B*n + 1,), idx (cap,), off (cap, 2), nnz, most records of one
    cell-list copy). The lists are idx[:nnz], off[:nnz]; they are complete iff nnz < cap and
    the most records < len(s_idx) (the scratch of the cell-list copies): else call again
    with more room.
    """
    B, n = TH.shape
    X = np.empty((B, n))
    Y = np.empty((B, n))
    C = np.empty((B, n))
    S = np.empty((B, n))
    for b in range(B):
        _unpack_rows(b, P, TH, X[b], Y[b], C[b], S[b], 0, n)
    rec = cap > 0
    room = max(cap, 1)
    idx = np.empty(room, np.int64)
    off = np.empty((room, 2))
    counts = np.zeros(B * n, np.int64)
    acc = np.empty((B, n, 4))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    k = 0
    most = 0
    for b in range(B):
        if use_cells[b]:
            nrec = _visit_cells(b, X, Y, TH, C, S, R, L, periodic, max_cells_per_axis, mode,
                                acc, counts, counts, idx, off, rec, s_row, s_idx, s_off)
            most = max(most, nrec)
            if rec and nrec < s_idx.shape[0] and k + nrec < room:
                _rows_to_csr(s_row, s_idx, s_off, nrec, b * n, n, k, counts, idx, off)
            k += nrec
        else:
            k = _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, counts, idx,
                             off, rec, k)
    tilde = np.empty((B, n))
    buf = np.empty(2 * n)
    for b in range(B):
        _aligned_row(acc[b], system_one, tilde[b], buf)
    indptr = np.zeros(B * n + 1, np.int64)
    if rec:
        for r in range(B * n):
            indptr[r + 1] = indptr[r] + counts[r]
    return tilde, indptr, idx, off, k, most


@njit(cache=True, parallel=True)
def neighbourhood_dense_par(P, TH, R, L, periodic, system_one, cap, dcap, d_idx, d_off):
    """``neighbourhood_all`` of a batch whose copies all take the dense path, one copy per
    thread iteration. With cap > 0 copy b records its lists into its own region
    [b dcap, (b + 1) dcap) of the scratch d_idx / d_off, then the regions are packed into CSR
    in copy order. Each copy runs the serial arithmetic on its own rows, so thetã and the
    lists are bitwise ``neighbourhood_all``'s for any number of threads.

    Returns (thetã, indptr, idx, off, nnz, most records of one copy): complete iff
    nnz < cap and most < dcap (else call again with more room).
    """
    B, n = TH.shape
    rec = cap > 0
    room = max(cap, 1)
    X = np.empty((B, n))
    Y = np.empty((B, n))
    C = np.empty((B, n))
    S = np.empty((B, n))
    counts = np.zeros(B * n, np.int64)
    acc = np.empty((B, n, 4))
    nrec = np.zeros(B, np.int64)
    tilde = np.empty((B, n))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    for b in prange(B):
        _unpack_rows(b, P, TH, X[b], Y[b], C[b], S[b], 0, n)
        lo = b * dcap if rec else 0
        hi = lo + dcap if rec else 1
        nrec[b] = _visit_dense(b, X, Y, TH, C, S, R, L, periodic, mode, acc, counts, counts,
                               d_idx[lo:hi], d_off[lo:hi], rec, 0)
        _aligned_row(acc[b], system_one, tilde[b], np.empty(2 * n))
    indptr = np.zeros(B * n + 1, np.int64)
    idx = np.empty(room, np.int64)
    off = np.empty((room, 2))
    most = 0
    nnz = 0
    if rec:
        for r in range(B * n):
            indptr[r + 1] = indptr[r] + counts[r]
        nnz = indptr[B * n]
        for b in range(B):
            most = max(most, nrec[b])
        if most < dcap and nnz < cap:
            for b in prange(B):
                k0 = indptr[b * n]
                s0 = b * dcap
                for t in range(nrec[b]):
                    idx[k0 + t] = d_idx[s0 + t]
                    off[k0 + t, 0] = d_off[s0 + t, 0]
                    off[k0 + t, 1] = d_off[s0 + t, 1]
    return tilde, indptr, idx, off, nnz, most


@njit(cache=True)
def update_all(X, Y, TILDE, INC, v, L, periodic):
    """The second half of ``step_all``: headings wrap(thetã + increment) and the move,
    returns new (X, Y, TH), each (B, n)."""
    B, n = TILDE.shape
    X2 = np.empty_like(X)
    Y2 = np.empty_like(Y)
    TH2 = np.empty_like(TILDE)
    c = np.empty(n)
    s = np.empty(n)
    bad = np.empty(n, np.bool_)
    for b in range(B):
        _move_row(TILDE[b], INC[b], X[b], Y[b], v, L, periodic, TH2[b], c, s, X2[b], Y2[b],
                  bad)
    return X2, Y2, TH2


@njit(cache=True, inline="always")
def _update_copy(b, P, TILDE, INC, v, L, periodic, P2, TH2, w, bad):
    """Copy b of ``update_state``: headings and positions moved, into TH2[b], P2[b]
    (scratch w (4, n): x, y, cos, sin as contiguous rows; bad (n,) bool). (Not
    ``_update_range`` over all agents: inside the engine's fused serial step that form ran
    about 15% slower at B = 64, n = 40.)"""
    n = TILDE.shape[1]
    x = w[0]
    y = w[1]
    for i in range(n):
        x[i] = P[b, i, 0]
        y[i] = P[b, i, 1]
    _move_row(TILDE[b], INC[b], x, y, v, L, periodic, TH2[b], w[2], w[3], x, y, bad)
    for i in range(n):
        P2[b, i, 0] = x[i]
        P2[b, i, 1] = y[i]


@njit(cache=True, inline="always")
def _update_range(b, P, TILDE, INC, v, L, periodic, P2, TH2, w, bad, lo, hi):
    """``_update_copy`` of agents lo <= i < hi (each agent's move is its own, so any split
    of range(n) gives the same bits)."""
    x = w[0, lo:hi]
    y = w[1, lo:hi]
    for i in range(lo, hi):
        x[i - lo] = P[b, i, 0]
        y[i - lo] = P[b, i, 1]
    _move_row(TILDE[b, lo:hi], INC[b, lo:hi], x, y, v, L, periodic, TH2[b, lo:hi],
              w[2, lo:hi], w[3, lo:hi], x, y, bad[lo:hi])
    for i in range(lo, hi):
        P2[b, i, 0] = x[i - lo]
        P2[b, i, 1] = y[i - lo]


@njit(cache=True)
def update_state(P, TILDE, INC, v, L, periodic):
    """``update_all`` on positions P (B, n, 2): returns (P2 (B, n, 2), TH2 (B, n), ok), ok
    False when an increment is not finite (then the caller raises; nothing is changed)."""
    B, n = TILDE.shape
    P2 = np.empty((B, n, 2))
    TH2 = np.empty((B, n))
    if not all_finite(INC):
        return P2, TH2, False
    w = np.empty((4, n))
    bad = np.empty(n, np.bool_)
    for b in range(B):
        _update_copy(b, P, TILDE, INC, v, L, periodic, P2, TH2, w, bad)
    return P2, TH2, True


@njit(cache=True, parallel=True)
def update_state_par(P, TILDE, INC, v, L, periodic):
    """``update_state`` with the copies spread over the threads (bitwise the same)."""
    B, n = TILDE.shape
    P2 = np.empty((B, n, 2))
    TH2 = np.empty((B, n))
    if not all_finite(INC):
        return P2, TH2, False
    for b in prange(B):
        _update_copy(b, P, TILDE, INC, v, L, periodic, P2, TH2, np.empty((4, n)),
                     np.empty(n, np.bool_))
    return P2, TH2, True


@njit(cache=True)
def step_all(X, Y, TH, R, INC, v, L, periodic, system_one, use_cells, max_cells_per_axis):
    """One fused step of B copies: ``align_all`` then ``update_all``; returns new (X, Y, TH)
    and thetã, each (B, n)."""
    tilde = align_all(X, Y, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis)
    X2, Y2, TH2 = update_all(X, Y, tilde, INC, v, L, periodic)
    return X2, Y2, TH2, tilde


# From this many headings on, ``_arc`` buckets in two levels: the one-level buckets (two
# arrays of n doubles, 4 MiB here) no longer fit in the last-level cache, and their random
# updates miss it. Per heading, uniform on the circle (this project's 2-core EPYC, 32 MiB
# L3): one level 3.7 ns at n = 1e4, 8.7 at 1e5, 9.1 at 3e5, 30 at 1e6; two levels about 11
# from 1e5 to 4e6. 1024 coarse bins: the scatter writes 1024 streams (64 KiB of lines,
# in L2) instead of 4096 (256 KiB); 4096 took 13 to 15 ns per heading at 1e5 to 4e6.
ARC_TWO_LEVEL_N = 1 << 18
ARC_COARSE_BINS = 1024


@njit(cache=True, nogil=True, inline="always")
def _min_max(v, a, e):
    """(min, max) of v[a:e] (a < e), each the first of equal values, as one scan takes
    them (the same bits whatever pieces a caller cuts the scan into)."""
    lo = v[a]
    hi = v[a]
    for i in range(a + 1, e):
        x = v[i]
        if x < lo:
            lo = x
        if x > hi:
            hi = x
    return lo, hi


@njit(cache=True, nogil=True, inline="always")
def _inner_gap(v, lo, hi, gap, buf):
    """max(gap, the largest difference of consecutive sorted values of v), v (m,) in [lo, hi]
    with lo and hi attained, in O(m) without a sort. ``buf`` (>= 2 m,) is scratch.

    [lo, hi] is cut into m buckets of width (hi - lo) / m, below the mean gap
    (hi - lo) / (m - 1), so the largest gap is never inside a bucket: it is one between the
    max of a non-empty bucket and the min of the next non-empty one. The bucket index is
    monotone in the value, so these are differences of sorted neighbours, computed with the
    same operations as after a sort: bitwise the sorted version's.
    """
    m = v.shape[0]
    if m < 2 or not hi > lo:
        return gap
    scale = m / (hi - lo)
    if not scale < np.inf:
        # hi - lo is below m / DBL_MAX (1e-300 and less), so are all its gaps: less than the
        # gap passed in (the callers' start at the wrap-around gap, >= 4e-16 for headings in
        # [-pi, pi)). The buckets would take an infinite scale to a garbage index.
        return gap
    bmin = buf[:m]
    bmax = buf[m: 2 * m]
    for k in range(m):
        bmin[k] = np.inf
        bmax[k] = -np.inf
    for i in range(m):
        x = v[i]
        k = min(int((x - lo) * scale), m - 1)
        # Selects, not branches: the buckets are hit at random, so a branch mispredicts.
        bmin[k] = min(bmin[k], x)
        bmax[k] = max(bmax[k], x)
    prev = bmax[0]  # bucket 0 holds lo
    for k in range(1, m):
        # Selects again: about a third of the buckets are empty, at random.
        filled = bmin[k] <= bmax[k]
        gap = max(gap, bmin[k] - prev if filled else gap)
        prev = bmax[k] if filled else prev
    return gap


@njit(cache=True, nogil=True)
def _arc(th, buf):
    """d_theta of one copy: 2 pi minus the largest circular gap, in O(n) without a sort.

    ``buf`` (2 n,) is scratch. The largest gap is the wrap-around gap or the largest gap
    between sorted neighbours (``_inner_gap``). From ``ARC_TWO_LEVEL_N`` headings on, they
    are first counting-sorted into ``ARC_COARSE_BINS`` bins by a monotone index (so a bin's
    values all lie below the next bin's: sequential passes, a histogram in L1), and the
    largest gap is the largest inside a bin (``_inner_gap`` on the bin, in cache) or between
    the max of a non-empty bin and the min of the next: the same differences of sorted
    neighbours, so the result is bitwise the one-level (and the sorted) one.
    """
    n = th.shape[0]
    lo, hi = _min_max(th, 0, n)
    gap = lo + TWO_PI - hi
    if n < ARC_TWO_LEVEL_N or not hi > lo:
        return max(TWO_PI - _inner_gap(th, lo, hi, gap, buf), 0.0)
    M = ARC_COARSE_BINS
    scale = M / (hi - lo)
    if not scale < np.inf:  # a range below 1e-300: its gaps cannot beat the wrap-around one
        return max(TWO_PI - gap, 0.0)
    pos = np.zeros(M + 1, np.int64)
    for i in range(n):
        pos[min(int((th[i] - lo) * scale), M - 1) + 1] += 1
    big = 0
    for c in range(M):
        big = max(big, pos[c + 1])
        pos[c + 1] += pos[c]
    if 2 * big > n:  # one bin holds most headings: its scratch would not fit in buf[n:]
        return max(TWO_PI - _inner_gap(th, lo, hi, gap, buf), 0.0)
    v = buf[:n]
    fill = pos[:M].copy()
    for i in range(n):
        x = th[i]
        c = min(int((x - lo) * scale), M - 1)
        v[fill[c]] = x
        fill[c] += 1
    scratch = buf[n: 2 * n]
    prev = lo
    for c in range(M):
        a = pos[c]
        e = pos[c + 1]
        if a == e:
            continue
        vmin, vmax = _min_max(v, a, e)
        g = vmin - prev  # from the previous non-empty bin's max (bin 0: lo - lo = 0)
        if g > gap:
            gap = g
        gap = _inner_gap(v[a:e], vmin, vmax, gap, scratch)
        prev = vmax
    return max(TWO_PI - gap, 0.0)


#: Pieces the one-copy parallel run (``_run_copy_cells_par``) splits each stage into: a
#: constant, so the pieces, and with them nothing but the schedule, are the same for every
#: thread count; enough of them for tbb's work stealing to move pieces off a starved thread.
INTRA_PIECES = 64


@njit(cache=True, inline="always")
def _piece(k, pieces, total):
    """[lo, hi) of piece k of ``pieces`` near-equal pieces of range(total)."""
    return k * total // pieces, (k + 1) * total // pieces


#: Headings from which the split d_theta (``_arc_split``) runs its passes in pieces.
ARC_SPLIT_MIN_N = 1 << 15


@njit(cache=True, inline="always")
def _arc_split(th, buf, pieces):
    """``_arc`` with its passes in ``pieces`` pieces (``prange``: every core inside a
    parallel kernel): bitwise ``_arc``. The two-level path for every n from
    ``ARC_SPLIT_MIN_N`` (the same differences of sorted neighbours as the one-level one,
    hence the same bits): lo and hi as the serial scan takes them (the first of equal
    values), a counting sort whose pieces fill each bin in index order, as the serial fill
    does, then each bin's min, max and inner gap (``_inner_gap`` from -inf) in pieces of
    bins, combined in bin order with the same maxima."""
    n = th.shape[0]
    if n < ARC_SPLIT_MIN_N or pieces <= 1:
        return _arc(th, buf)
    P = min(pieces, n)  # no empty piece (each scans from its first value)
    los = np.empty(P)
    his = np.empty(P)
    for k in prange(P):
        a, e = _piece(k, P, n)
        los[k], his[k] = _min_max(th, a, e)
    lo = _min_max(los, 0, P)[0]  # the pieces' first of equal values, in piece order
    hi = _min_max(his, 0, P)[1]
    gap = lo + TWO_PI - hi
    if not hi > lo:
        return max(TWO_PI - gap, 0.0)  # _inner_gap returns the gap at once
    M = ARC_COARSE_BINS
    scale = M / (hi - lo)
    if not scale < np.inf:  # a range below 1e-300: its gaps cannot beat the wrap-around one
        return max(TWO_PI - gap, 0.0)
    cnt = np.zeros((P, M), np.int64)
    for k in prange(P):
        a, e = _piece(k, P, n)
        for i in range(a, e):
            cnt[k, min(int((th[i] - lo) * scale), M - 1)] += 1
    pos = np.zeros(M + 1, np.int64)
    big = 0
    for c in range(M):
        tot = 0
        for k in range(P):
            tot += cnt[k, c]
        big = max(big, tot)
        pos[c + 1] = pos[c] + tot
    if 2 * big > n:  # one bin holds most headings: the one-level pass, as ``_arc`` takes it
        return max(TWO_PI - _inner_gap(th, lo, hi, gap, buf), 0.0)
    fill = np.empty((P, M), np.int64)  # piece k's first slot in bin c
    for c in range(M):
        run = pos[c]
        for k in range(P):
            fill[k, c] = run
            run += cnt[k, c]
    v = buf[:n]
    for k in prange(P):
        a, e = _piece(k, P, n)
        for i in range(a, e):
            x = th[i]
            c = min(int((x - lo) * scale), M - 1)
            v[fill[k, c]] = x
            fill[k, c] += 1
    bmin = np.empty(M)
    bmax = np.empty(M)
    inner = np.empty(M)
    for k in prange(P):
        c0, c1 = _piece(k, P, M)
        most = 0
        for c in range(c0, c1):
            most = max(most, pos[c + 1] - pos[c])
        scratch = np.empty(2 * most)
        for c in range(c0, c1):
            a = pos[c]
            e = pos[c + 1]
            if a == e:
                continue
            bmin[c], bmax[c] = _min_max(v, a, e)
            inner[c] = _inner_gap(v[a:e], bmin[c], bmax[c], -np.inf, scratch)
    prev = lo
    for c in range(M):
        if pos[c] == pos[c + 1]:
            continue
        g = bmin[c] - prev  # from the previous non-empty bin's max (bin 0: lo - lo = 0)
        if g > gap:
            gap = g
        gap = max(gap, inner[c])
        prev = bmax[c]
    return max(TWO_PI - gap, 0.0)


@njit(cache=True, nogil=True)
def _arc_sorted(th, buf):
    """d_theta of one copy by a sort (the reference of ``_arc``; ``buf`` (>= n,) scratch)."""
    n = th.shape[0]
    buf = buf[:n]
    buf[:] = th
    buf.sort()
    gap = buf[0] + TWO_PI - buf[n - 1]
    for i in range(n - 1):
        g = buf[i + 1] - buf[i]
        if g > gap:
            gap = g
    return max(TWO_PI - gap, 0.0)


@njit(cache=True)
def arc_all(TH, sorted_ref):
    """d_theta (B,) of headings (B, n): ``_arc`` (or, ``sorted_ref``, the sort it replaces)."""
    B, n = TH.shape
    out = np.empty(B)
    buf = np.empty(2 * n)
    for b in range(B):
        out[b] = _arc_sorted(TH[b], buf) if sorted_ref else _arc(TH[b], buf)
    return out


@njit(cache=True)
def _sort_cells(order, start, perm, c_lo, c_hi):
    """Within each cell c_lo <= c < c_hi of the counting sort, its agents by index (perm
    of each: an insertion sort, a few agents per cell), so the sums run in the same order
    as in ``step_all`` and do not depend on the history of the permutation: a run split
    into pieces is bit-identical to one run."""
    for c in range(c_lo, c_hi):
        for q in range(start[c] + 1, start[c + 1]):
            o = order[q]
            key = perm[o]
            j = q - 1
            while j >= start[c] and perm[order[j]] > key:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = o


@njit(cache=True)
def _permute_piece(order, perm, xs, ys, rs, cs, ss, ts, xs2, ys2, rs2, cs2, ss2, ts2, perm2,
                   lo, hi):
    """Slots lo <= p < hi of the new cell order: xs2[p] = xs[order[p]] (and so on for the
    six per-agent arrays), perm2[p] = perm[order[p]]."""
    _permute_into(order[lo:hi], xs, ys, rs, cs, ss, ts, xs2[lo:hi], ys2[lo:hi], rs2[lo:hi],
                  cs2[lo:hi], ss2[lo:hi], ts2[lo:hi])
    for p in range(lo, hi):
        perm2[p] = perm[order[p]]


@njit(cache=True)
def _move_piece(row, perm, sums, system_one, v, L, periodic, xs, ys, xs2, ys2, ts2, cs2, ss2,
                inc, tilde, bad, lo, hi):
    """Slots lo <= p < hi of a step's update: their increments row[perm[p]], thetã from the
    step's two sums as rows (2, n) (``_aligned_cols``: ``_aligned_row``'s operation) and the
    move (``_move_row``) of xs, ys into xs2, ys2, ts2, cs2, ss2 (the arrays the sums do not
    read, so another piece's sums may still run)."""
    # The increments in slot order, gathered in a loop of loads only: at large n each is a
    # cache miss, and this loop keeps many in flight (the update loop, long with its trig,
    # would wait for them one or two at a time).
    for p in range(lo, hi):
        inc[p] = row[perm[p]]
    if system_one:  # u: the sum of sines, w: of cosines
        _aligned_cols(sums[1, lo:hi], sums[0, lo:hi], True, tilde[lo:hi])
    else:  # u: the sum of headings, w: the count
        _aligned_cols(sums[0, lo:hi], sums[1, lo:hi], False, tilde[lo:hi])
    _move_row(tilde[lo:hi], inc[lo:hi], xs[lo:hi], ys[lo:hi], v, L, periodic, ts2[lo:hi],
              cs2[lo:hi], ss2[lo:hi], xs2[lo:hi], ys2[lo:hi], bad[lo:hi])


RUN_ROWS = 17  # the (RUN_ROWS, n) float rows of a run's scratch, named in ``_cells_run``


def run_scratch_shapes(n: int) -> tuple:
    """(shape, dtype) of each array of ``_cells_run``'s scratch for n agents: the float
    rows (the sums among them), d_theta's buffer, the integer rows (the two permutations,
    the counting sort's cells and order), the move's flags."""
    return (((RUN_ROWS, n), np.float64), ((2 * n,), np.float64), ((4, n), np.int64),
            ((n,), np.bool_))


@njit(cache=True)
def run_scratch(n):
    """``_cells_run``'s scratch for n agents (``run_scratch_shapes``), allocated here: the
    path of the copies run in parallel, one scratch per copy."""
    return (np.empty((RUN_ROWS, n)), np.empty(2 * n), np.empty((4, n), np.int64),
            np.empty(n, np.bool_))


@njit(cache=True)
def _fill(a, value):
    """a[:] = value, as a loop of its own (not inlined: in a parallel kernel an array
    expression would be a parallel region of its own)."""
    for p in range(a.shape[0]):
        a[p] = value


@njit(cache=True, inline="always")
def _cells_run(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis, phi,
               arc, with_arc, pieces, scratch):
    """T steps of copy b kept in cell order between steps, in ``scratch``
    (``run_scratch``; every element is written before it is read, so any earlier contents,
    another copy's or another call's, change nothing).

    The agents are stored permuted by cell (``perm[p]`` is the agent in slot p) and re-sorted
    every step; as they move little per step the re-sort touches memory almost in order, so
    nothing but the increment gather is a random access, whatever n is. Agents are written
    back in their own order at the end.

    Each stage but the counting sort and phi runs as ``pieces`` independent pieces
    (``prange``: threads in ``_run_copy_cells_par``, one piece in turn in the serial
    ``_run_copy_cells``; d_theta by ``_arc_split``). A piece computes each of its agents'
    values exactly as the whole pass does (no value carries across agents; phi's two sums
    over all agents stay serial), so the result is bitwise the same for any number of
    pieces and threads.
    """
    n = X.shape[1]
    T = INCS.shape[0]
    # Scratch from the caller: at large n, fresh arrays here cost a page fault per 4 KiB
    # each call (numba's allocations get no huge pages), ~1.8 us each on this VM.
    rows, buf, ints, bad = scratch
    xs, ys, ts, rs, cs, ss = rows[0], rows[1], rows[2], rows[3], rows[4], rows[5]
    xs2, ys2, ts2, rs2, cs2, ss2 = rows[6], rows[7], rows[8], rows[9], rows[10], rows[11]
    inc, tilde, ones = rows[12], rows[13], rows[14]
    # The step's two sums as rows, written through the transpose (n, 2): thetã reads
    # them as rows, with no (n, 4) block to clear, copy out and stream at large n.
    sums = rows[15:17]
    out = sums.T
    perm, perm2, cell, order = ints[0], ints[1], ints[2], ints[3]
    for p in range(n):
        xs[p] = X[b, p]
        ys[p] = Y[b, p]
        ts[p] = TH[b, p]
        rs[p] = R[b, p]
        ss[p], cs[p] = sin_cos(ts[p])
        perm[p] = p
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    if mode != MODE_SUM_I:
        _fill(ones, 1.0)  # the count column's summand (read only by System II's sums)
    x0, y0, h, mx, my = _grid(xs, ys, rs, L, periodic, max_cells_per_axis)
    for t in range(T):
        if not periodic:
            x0, y0, h, mx, my = _grid(xs, ys, rs, L, periodic, max_cells_per_axis)
        start = _cell_order_into(xs, ys, x0, y0, h, mx, my, cell, order)
        # Two parallel regions per step (each ends in a barrier, which waits for a thread
        # that another job keeps off its core): by ranges of cells, the within-cell sort
        # and the permutation of their slots into the free arrays; by ranges of cell
        # columns, the block sums, then the update of the same slots into the arrays the
        # sums do not read.
        ncell = mx * my
        for k in prange(pieces):
            c_lo, c_hi = _piece(k, pieces, ncell)
            _sort_cells(order, start, perm, c_lo, c_hi)
            _permute_piece(order, perm, xs, ys, rs, cs, ss, ts, xs2, ys2, rs2, cs2, ss2, ts2,
                           perm2, start[c_lo], start[c_hi])
        xs, xs2 = xs2, xs
        ys, ys2 = ys2, ys
        ts, ts2 = ts2, ts
        rs, rs2 = rs2, rs
        cs, cs2 = cs2, cs
        ss, ss2 = ss2, ss
        perm, perm2 = perm2, perm
        row = INCS[t, b]
        cols = min(pieces, mx)
        for k in prange(cols):
            cx0, cx1 = _piece(k, cols, mx)
            _sums_columns(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, ones,
                          cx0, cx1)
            _move_piece(row, perm, sums, system_one, v, L, periodic, xs, ys, xs2, ys2, ts2,
                        cs2, ss2, inc, tilde, bad, start[cx0 * my], start[cx1 * my])
        xs, xs2 = xs2, xs
        ys, ys2 = ys2, ys
        ts, ts2 = ts2, ts
        cs, cs2 = cs2, cs
        ss, ss2 = ss2, ss
        phi[t, b] = order_of(cs, ss)
        if with_arc:
            arc[t, b] = _arc_split(ts, buf, pieces)  # _arc itself for one piece
    for k in prange(pieces):
        lo, hi = _piece(k, pieces, n)
        for p in range(lo, hi):
            i = perm[p]
            X[b, i] = xs[p]
            Y[b, i] = ys[p]
            TH[b, i] = ts[p]


@njit(cache=True, parallel=True)
def arc_split_all(TH, pieces):
    """d_theta (B,) of headings (B, n), each copy's passes in ``pieces`` pieces on every
    core (``_arc_split``): bitwise ``arc_all``."""
    B, n = TH.shape
    out = np.empty(B)
    buf = np.empty(2 * n)
    for b in range(B):
        out[b] = _arc_split(TH[b], buf, pieces)
    return out


@njit(cache=True)
def _run_copy_cells(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis,
                    phi, arc, with_arc, scratch):
    """``_cells_run`` of copy b on this thread (one piece per stage)."""
    _cells_run(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis, phi,
               arc, with_arc, 1, scratch)


@njit(cache=True, parallel=True)
def _run_copy_cells_par(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis,
                        phi, arc, with_arc, pieces, scratch):
    """``_cells_run`` of copy b with each stage's ``pieces`` pieces on every core: bitwise
    ``_run_copy_cells``. (``pieces`` is an argument: with the global ``INTRA_PIECES`` read
    here, numba 0.68 compiled the inlined ``prange`` loops wrong: wrong values, then a
    segfault.)"""
    _cells_run(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis, phi,
               arc, with_arc, pieces, scratch)


@njit(cache=True)
def _run_copy_dense(b, X, Y, TH, R, INCS, v, L, periodic, system_one, phi, arc, with_arc):
    n = X.shape[1]
    T = INCS.shape[0]
    Xb = X[b: b + 1].copy()
    Yb = Y[b: b + 1].copy()
    THb = TH[b: b + 1].copy()
    Rb = R[b: b + 1].copy()
    Cb, Sb = _cos_sin_rows(THb)
    acc = np.empty((1, n, 4))
    tilde = np.empty(n)
    bad = np.empty(n, np.bool_)
    buf = np.empty(2 * n)
    e1 = np.zeros(1, np.int64)
    e2 = np.zeros((1, 2))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    for t in range(T):
        _visit_dense(0, Xb, Yb, THb, Cb, Sb, Rb, L, periodic, mode, acc, e1, e1, e1, e2, False,
                     0)
        _aligned_row(acc[0], system_one, tilde, buf)
        _move_row(tilde, INCS[t, b], Xb[0], Yb[0], v, L, periodic, THb[0], Cb[0], Sb[0], Xb[0],
                  Yb[0], bad)
        phi[t, b] = order_of(Cb[0], Sb[0])
        if with_arc:
            arc[t, b] = _arc(THb[0], buf)
    X[b] = Xb[0]
    Y[b] = Yb[0]
    TH[b] = THb[0]


@njit(cache=True, nogil=True)
def _run_copy(b, X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells, max_cells_per_axis,
              phi, arc, with_arc, scratch):
    if use_cells[b]:
        _run_copy_cells(b, X, Y, TH, R, INCS, v, L, periodic, system_one, max_cells_per_axis,
                        phi, arc, with_arc, scratch)
    else:
        _run_copy_dense(b, X, Y, TH, R, INCS, v, L, periodic, system_one, phi, arc, with_arc)


@njit(cache=True)
def run_all(X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells, max_cells_per_axis,
            phi, arc, with_arc, scratch):
    """T fused steps of every copy, in place on X, Y, TH (B, n); increments INCS (T, B, n).

    phi, arc (T, B) are measured after each step (arc, d_theta, only when ``with_arc``).
    Copies are independent, so each runs its T steps in turn (``run_all_par``: on every
    core, bitwise the same), the cell-list copies in ``scratch`` (``run_scratch``, n agents).
    """
    for b in range(X.shape[0]):
        _run_copy(b, X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells,
                  max_cells_per_axis, phi, arc, with_arc, scratch)


@njit(cache=True, parallel=True)
def run_all_par(X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells, max_cells_per_axis,
                phi, arc, with_arc):
    """``run_all`` with the copies spread over the threads (one copy per iteration, each
    with a scratch of its own)."""
    n = X.shape[1]
    for b in prange(X.shape[0]):
        _run_copy(b, X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells,
                  max_cells_per_axis, phi, arc, with_arc, run_scratch(n if use_cells[b] else 0))


@njit(cache=True)
def run_all_intra(X, Y, TH, R, INCS, v, L, periodic, system_one, use_cells,
                  max_cells_per_axis, phi, arc, with_arc, scratch):
    """``run_all`` with the copies in turn and each cell-list copy's stages spread over the
    threads (``_run_copy_cells_par``): the path for fewer copies than threads at large n.
    Bitwise ``run_all``."""
    for b in range(X.shape[0]):
        if use_cells[b]:
            _run_copy_cells_par(b, X, Y, TH, R, INCS, v, L, periodic, system_one,
                                max_cells_per_axis, phi, arc, with_arc, INTRA_PIECES, scratch)
        else:
            _run_copy_dense(b, X, Y, TH, R, INCS, v, L, periodic, system_one, phi, arc,
                            with_arc)


@njit(cache=True)
def fill_rows(v, out):
    """out[b, i] = v[b] for every i: each copy's value v (B,) in every agent's column of out
    (B, n), as numpy's ``v[:, None].repeat(n, 1)`` (one compiled pass: fewer calls per
    step)."""
    for b in range(out.shape[0]):
        x = v[b]
        for i in range(out.shape[1]):
            out[b, i] = x


# ---- one step of few large copies, each split over the cores ---------------------------------


@njit(cache=True)
def _unpack_rows(b, P, TH, X, Y, C, S, lo, hi):
    """Agents lo <= i < hi of copy b unpacked for the sums: x, y from P (B, n, 2), cos and
    sin of TH (B, n) (``_cos_sin_rows``' operation)."""
    for i in range(lo, hi):
        X[i] = P[b, i, 0]
        Y[i] = P[b, i, 1]
        S[i], C[i] = sin_cos(TH[b, i])


@njit(cache=True)
def _aligned_slots(out, system_one, order, tl, buf, tilde, p0, p1):
    """thetã of the cell-order slots p0 <= p < p1 from their sums out (n, 4)
    (``_aligned_row``), written to their agents' places tilde[order[p]]."""
    _aligned_row(out[p0:p1], system_one, tl[p0:p1], buf[2 * p0: 2 * p1])
    for p in range(p0, p1):
        tilde[order[p]] = tl[p]


@njit(cache=True)
def _dense_rows(b, X, Y, C, S, TH, R, L, periodic, system_one, mode, acc, buf, tilde, lo, hi):
    """thetã of the rows lo <= i < hi of dense copy b (``_dense_sums`` into acc (1, n, 4),
    then ``_aligned_row``) into tilde (n,)."""
    _dense_sums(0, X, Y, C, S, TH[b], R[b: b + 1], L, periodic, mode, acc, lo, hi)
    _aligned_row(acc[0, lo:hi], system_one, tilde[lo:hi], buf[2 * lo: 2 * hi])


@njit(cache=True, parallel=True)
def align_split(P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, pieces):
    """thetã (B, n) of positions P (B, n, 2) and headings TH (B, n), bitwise
    ``neighbourhood_all``'s, the copies in turn and each copy's stages in ``pieces`` pieces
    on every core (for fewer copies than threads, at large n): the unpacking by ranges of
    agents; on the cell list (the grid and the counting sort serial) the permutation into
    cell order by ranges of slots, then the block sums (``_sums_columns``) and thetã by
    ranges of cell columns; on the dense path the rows by ranges of agents. No value
    carries across agents, so any number of pieces and threads gives the same bits.
    (``pieces`` is an argument, as in ``_run_copy_cells_par``.)"""
    B, n = TH.shape
    tilde = np.empty((B, n))
    X = np.empty(n)
    Y = np.empty(n)
    C = np.empty(n)
    S = np.empty(n)
    xs, ys, rs, cs, ss, ts = _sorted_rows(n)
    out = np.empty((n, 4))
    tl = np.empty(n)
    buf = np.empty(2 * n)
    acc = np.empty((1, n, 4))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    ones = _ones_for(mode, n)
    for b in range(B):
        for k in prange(pieces):
            lo, hi = _piece(k, pieces, n)
            _unpack_rows(b, P, TH, X, Y, C, S, lo, hi)
        if use_cells[b]:
            x0, y0, h, mx, my = _grid(X, Y, R[b], L, periodic, max_cells_per_axis)
            order, start = _cell_order(X, Y, x0, y0, h, mx, my)
            Rb = R[b]
            Tb = TH[b]
            for k in prange(pieces):
                lo, hi = _piece(k, pieces, n)
                _permute_into(order[lo:hi], X, Y, Rb, C, S, Tb, xs[lo:hi], ys[lo:hi],
                              rs[lo:hi], cs[lo:hi], ss[lo:hi], ts[lo:hi])
            cols = min(pieces, mx)
            for k in prange(cols):
                cx0, cx1 = _piece(k, cols, mx)
                _sums_columns(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out,
                              ones, cx0, cx1)
                _aligned_slots(out, system_one, order, tl, buf, tilde[b], start[cx0 * my],
                               start[cx1 * my])
        else:
            for k in prange(pieces):
                lo, hi = _piece(k, pieces, n)
                _dense_rows(b, X, Y, C, S, TH, R, L, periodic, system_one, mode, acc, buf,
                            tilde[b], lo, hi)
    return tilde


@njit(cache=True, parallel=True)
def align_copies_par(P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis):
    """thetã (B, n), bitwise ``neighbourhood_all``'s, with the copies spread over the
    threads, each on its own path (dense or cell list) with the serial arithmetic on its
    own rows."""
    B, n = TH.shape
    tilde = np.empty((B, n))
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    for b in prange(B):
        X = np.empty((1, n))
        Y = np.empty((1, n))
        C = np.empty((1, n))
        S = np.empty((1, n))
        _unpack_rows(b, P, TH, X[0], Y[0], C[0], S[0], 0, n)
        acc = np.empty((1, n, 4))
        e1 = np.zeros(1, np.int64)
        e2 = np.zeros((1, 2))
        Tb = TH[b: b + 1]
        Rb = R[b: b + 1]
        if use_cells[b]:
            _visit_cells(0, X, Y, Tb, C, S, Rb, L, periodic, max_cells_per_axis, mode, acc, e1,
                         e1, e1, e2, False, e1, e1, e2)
        else:
            _visit_dense(0, X, Y, Tb, C, S, Rb, L, periodic, mode, acc, e1, e1, e1, e2, False,
                         0)
        _aligned_row(acc[0], system_one, tilde[b], np.empty(2 * n))
    return tilde


@njit(cache=True, parallel=True)
def update_split(P, TILDE, INC, v, L, periodic, pieces):
    """``update_state`` (bitwise) with each copy's agents in ``pieces`` ranges on every
    core, the copies in turn (each agent's move is its own)."""
    B, n = TILDE.shape
    P2 = np.empty((B, n, 2))
    TH2 = np.empty((B, n))
    if not all_finite(INC):
        return P2, TH2, False
    w = np.empty((4, n))
    bad = np.empty(n, np.bool_)
    for b in range(B):
        for k in prange(pieces):
            lo, hi = _piece(k, pieces, n)
            _update_range(b, P, TILDE, INC, v, L, periodic, P2, TH2, w, bad, lo, hi)
    return P2, TH2, True


# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
