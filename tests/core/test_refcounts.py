"""Reference counts in the hot loops: numba's increments and decrements of array reference
counts are atomic operations (about 25 ns a pair per call inside a loop), and its pruner
removes them only where an ``inline`` helper's arrays are released at one exit. These
tests compile small drivers afresh (no cache, so the LLVM IR can be read) and check that the
per-agent helpers of the engine's passes add none to a loop around them
(``core._kernels.held``)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from numba import njit

from vicsek_env.control import engine
from vicsek_env.control import observations as obs_mod
from vicsek_env.core._kernels import held


def _driver_refops(driver, *args) -> int:
    """How many NRT_incref / NRT_decref calls the driver's own compiled function holds."""
    driver(*args)
    ir = driver.inspect_llvm(driver.signatures[0])
    # The driver's own function is the first definition; callees numba links in follow.
    body = re.split(r"\ndefine ", ir)[1]
    return body.count("@NRT_incref(") + body.count("@NRT_decref(")


@njit(inline="always")
def _branchy(a, c, k):
    s = 0.0
    if k > 3:  # the arrays' last use inside a branch
        s = a[k] + c[k]
    return s


@njit(inline="always")
def _branchy_held(a, c, k):
    s = 0.0
    if k > 3:
        s = a[k] + c[k]
    held((a, c))
    return s


def _loop_over(helper):
    """A driver that calls helper(a, c, k) in a loop."""

    @njit
    def driver(a, c, reps):
        t = 0.0
        for r in range(reps):
            t += helper(a, c, r % 8)
        return t

    return driver


def test_the_pattern_and_its_cure():
    """Without ``held`` the loop keeps its reference counts; with it, none are left."""
    plain, cured = _loop_over(_branchy), _loop_over(_branchy_held)
    a = np.ones(16)
    assert _driver_refops(plain, a, a, 10) > 0  # the pattern (if numba fixes it, drop `held`)
    assert _driver_refops(cured, a, a, 10) == 0
    assert plain(a, a, 10) == cured(a, a, 10)


def _pick_data(ko: int):
    rng = np.random.default_rng(ko)
    hd = np.empty(64)
    hd[:ko] = rng.random(ko)
    hj = np.arange(64, dtype=np.int64)
    return hd, hj


@pytest.mark.parametrize("ko", [5, 40])  # the rank count and the insertion
def test_k_nearest_picks_add_no_refcounts(ko):
    K = 8

    @njit
    def dense(hd, hj, ko, K, bd, be, reps):
        m = 0
        for _ in range(reps):
            m += engine._k_nearest(hd, hj, hj, hj,
                                   obs_mod._nearest_prefilter(hd, hj, ko, K, 1.0), K, bd, be,
                                   be, True)
        return m

    @njit
    def block(hd, hj, qi, order, ko, K, bd, be, bk, reps):
        m = 0
        for _ in range(reps):
            m += engine._k_nearest(hd, hj, qi, order, ko, K, bd, be, bk, False)
        return m

    hd, hj = _pick_data(ko)
    bd, be, bk = np.empty(K + 1), np.empty(K + 1, np.int64), np.empty(K + 1, np.int64)
    assert _driver_refops(dense, hd, hj, ko, K, bd, be, 3) == 0
    assert _driver_refops(block, hd, hj, hj, hj, ko, K, bd, be, bk, 3) == 0


def test_push_nearest_and_distances_add_no_refcounts():
    @njit
    def push(bd, be, d, reps):
        m = 0
        for r in range(reps):
            m = obs_mod._push_nearest(bd, be, be, min(m, 3), 4, d[r % 16], r, r)
        return m

    @njit
    def dists(xs, D, reps, periodic):
        t = 0.0
        for r in range(reps):
            engine._sq_dists(xs, xs, 0.1 * r, 0.2, 5.0, 2.5, periodic, D)
            t += D[2, 0]
        return t

    d = np.random.default_rng(0).random(16)
    assert _driver_refops(push, np.empty(5), np.empty(5, np.int64), d, 20) == 0
    assert _driver_refops(dists, np.linspace(0, 4, 9), np.empty((3, 9)), 3, True) == 0


def test_per_cell_and_per_copy_helpers_add_no_refcounts():
    """A block's column of cells (three per cell) and the hit record (once per copy): the
    same branch shape as the picks. (The drivers take every array as an argument: an
    allocation inside would add its own release. ``held`` in ``_sq_dists``, the block pick,
    the prefilter, ``_move_row`` and ``_aligned_cols`` shows only inside the engine's
    passes, not in a driver of its own: see docs/speed.md.)"""
    from vicsek_env.core import _kernels

    @njit
    def column(start, lo, hi, sx, sy, reps, periodic):
        m = 0
        for r in range(reps):
            m += _kernels._add_column(start, 0, r % 3, 3, 0.0, periodic, 5.0, lo, hi, sx, sy, 0)
        return m

    @njit
    def hits(hit, reached, first, t, reps):
        for r in range(reps):
            engine._record_hit(r % hit.shape[0], hit, reached, first, t)
        return first[0]

    B = 4
    seg = np.empty(9, np.int64)
    assert _driver_refops(column, np.arange(10, dtype=np.int64), seg, seg.copy(), np.empty(9),
                          np.empty(9), 3, True) == 0
    assert _driver_refops(hits, np.ones(B, np.bool_), np.zeros(B, np.bool_),
                          np.zeros(B, np.int64), np.arange(B, dtype=np.int64), 3) == 0
