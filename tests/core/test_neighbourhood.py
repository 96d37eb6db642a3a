"""neighbourhood(..., lists=True): one call gives thetã (bitwise the step's) and the
neighbour lists (the sets and offsets of the two-pass count/fill search; on the cell list
also their order, the order of the sums)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env import VicsekModel, VicsekParams, VicsekState
from vicsek_env.core import _kernels as K
from vicsek_env.core.dynamics import Plan, neighbourhood, run_steps, step, update
from vicsek_env.core.neighbors import _max_cells_per_axis, choose_cells, neighbor_lists
from vicsek_env.core.params import LeaderFollowerWeights

SETTINGS = settings(max_examples=40, deadline=None)


def two_pass_lists(state: VicsekState, box, use_cells):
    """The neighbour search before the one-pass lists: a MODE_COUNT then a MODE_FILL pass."""
    B, n = state.radii.shape
    X = np.ascontiguousarray(state.positions[..., 0])
    Y = np.ascontiguousarray(state.positions[..., 1])
    R = np.ascontiguousarray(state.radii)
    e1, eo, dummy = np.zeros(1, np.int64), np.zeros((1, 2)), np.zeros((1, 1, 4))
    L, mc = float(box or 0.0), _max_cells_per_axis(n)
    counts = np.zeros(B * n, np.int64)
    K.visit_all(X, Y, X, X, X, R, L, box is not None, use_cells, mc, K.MODE_COUNT, dummy,
                counts, e1, e1, eo)
    indptr = np.zeros(B * n + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    idx = np.empty(indptr[-1] + 1, np.int64)
    off = np.empty((indptr[-1] + 1, 2))
    K.visit_all(X, Y, X, X, X, R, L, box is not None, use_cells, mc, K.MODE_FILL, dummy,
                counts, indptr, idx, off)
    return indptr, idx[:-1], off[:-1]


def sorted_rows(indptr, idx, off):
    """Each row sorted by neighbour index: (indices, offsets as raw bits)."""
    rows = np.repeat(np.arange(indptr.shape[0] - 1), np.diff(indptr))
    order = np.lexsort((idx, rows))
    return idx[order], off[order].view(np.uint64)


def assert_same_lists(nb, indptr, idx, off):
    assert np.array_equal(nb.indptr, indptr)
    a_idx, a_off = sorted_rows(nb.indptr, nb.indices, nb.offsets)
    b_idx, b_off = sorted_rows(indptr, idx, off)
    assert np.array_equal(a_idx, b_idx)
    assert np.array_equal(a_off, b_off)  # bitwise


@st.composite
def states(draw):
    """Periodic or open, heterogeneous radii (zeros included), clusters, L < 3 r_max."""
    n = draw(st.integers(2, 160))
    B = draw(st.integers(1, 3))
    periodic = draw(st.booleans())
    L = draw(st.floats(0.5, 12.0))
    rmax = draw(st.sampled_from([0.05, 0.3, 1.0, L / 2.5, L]))  # the last two: L < 3 r_max
    seed = draw(st.integers(0, 2**32 - 1))
    clustered = draw(st.booleans())
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, L, size=(B, n, 2))
    if clustered:
        # Many agents at one point (and the rest near it): one crowded cell.
        k = max(1, n // 2)
        pos[:, :k] = pos[:, :1]
        pos[:, k:] = np.mod(pos[:, :1] + rng.normal(0, rmax, size=(B, n - k, 2)), L)
    pos = np.where(pos >= L, 0.0, pos) + 0.0  # in [0, L), no -0.0
    radii = rmax * rng.choice([0.0, 0.2, 0.7, 1.0], size=(B, n))
    heads = rng.uniform(-math.pi, math.pi, size=(B, n))
    system = draw(st.sampled_from(["I", "II"]))
    method = draw(st.sampled_from(["auto", "dense", "cells"]))
    params = VicsekParams(n=n, L=L, radius=max(rmax, 1e-3), system=system,
                          boundary="periodic" if periodic else "open")
    return VicsekState(pos, heads, radii), params, method


@SETTINGS
@given(states())
def test_lists_are_the_two_pass_sets_and_offsets(case):
    state, params, method = case
    plan = Plan.of(state.radii, params, method)
    nb = neighbourhood(state, params, plan, lists=True, method=method).lists
    assert_same_lists(nb, *two_pass_lists(state, params.box, plan.use_cells))
    ref = neighbor_lists(state.positions, state.radii, params.box, method)
    assert_same_lists(nb, ref.indptr, ref.indices, ref.offsets)


@SETTINGS
@given(states())
def test_cell_lists_hold_the_two_pass_order(case):
    # Cell-list copies sum each agent's neighbours in its 3 x 3 block's order, record them
    # in that order, and the two-pass search fills them in it: the same arrays, unsorted.
    state, params, _ = case
    plan = Plan.of(state.radii, params, "cells")
    nb = neighbourhood(state, params, plan, lists=True, method="cells").lists
    indptr, idx, off = two_pass_lists(state, params.box, plan.use_cells)
    assert np.array_equal(nb.indptr, indptr)
    cells = np.repeat(np.repeat(plan.use_cells, state.n), np.diff(indptr))
    assert np.array_equal(nb.indices[cells], idx[cells])
    assert np.array_equal(nb.offsets[cells].view(np.uint64), off[cells].view(np.uint64))


@SETTINGS
@given(states())
def test_aligned_is_bitwise_the_steps(case):
    state, params, method = case
    plan = Plan.of(state.radii, params, method)
    with_lists = neighbourhood(state, params, plan, lists=True, method=method).aligned
    without = neighbourhood(state, params, plan, method=method).aligned
    _, from_step = step(state, np.zeros(state.headings.shape), params, method)
    fused = K.align_all(np.ascontiguousarray(state.positions[..., 0]),
                        np.ascontiguousarray(state.positions[..., 1]), state.headings,
                        state.radii, float(params.box or 0.0), params.box is not None,
                        params.system == "I", plan.use_cells, plan.max_cells_per_axis)
    for a in (with_lists, without, from_step):
        assert np.array_equal(a.view(np.uint64), fused.view(np.uint64))


def test_default_method_and_plan_choice_agree():
    params = VicsekParams(n=200, L=8.0)
    state = VicsekModel(params, batch=2, seed=3).state
    assert choose_cells(state.radii, params.box).all()  # the cell list
    nb = neighbourhood(state, params, lists=True).lists
    assert_same_lists(nb, *two_pass_lists(state, params.box, np.ones(2, bool)))


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
@pytest.mark.parametrize("n, method", [(40, "auto"), (150, "cells"), (150, "dense")])
def test_neighbourhood_then_update_is_the_fused_step_for_many_steps(system, boundary, n,
                                                                     method):
    params = VicsekParams(n=n, L=6.0, system=system, boundary=boundary)
    B, T = 3, 60
    model = VicsekModel(params, batch=B, seed=11, method=method)
    s0 = model.state
    incs = params.noise.sample(np.random.default_rng(5), (T, B, n))
    plan = Plan.of(s0.radii, params, method)
    s, nbh = s0, neighbourhood(s0, params, plan, lists=True, method=method)
    X, Y, TH = (np.ascontiguousarray(s0.positions[..., 0]),
                np.ascontiguousarray(s0.positions[..., 1]), s0.headings.copy())
    use_cells = choose_cells(s0.radii, params.box, method)
    L, periodic = float(params.box or 0.0), params.box is not None
    for t in range(T):
        X, Y, TH, tilde = K.step_all(X, Y, TH, s0.radii, incs[t], float(params.v), L, periodic,
                                     system == "I", use_cells, _max_cells_per_axis(n))
        assert np.array_equal(nbh.aligned, tilde)
        s = update(s, nbh.aligned, incs[t], params)
        nbh = neighbourhood(s, params, plan, lists=True, method=method)
        model.step(incs[t])
        assert np.array_equal(s.headings, TH) and np.array_equal(s.headings, model.state.headings)
        assert np.array_equal(s.positions[..., 0], X) and np.array_equal(s.positions[..., 1], Y)
        assert np.array_equal(s.positions, model.state.positions)
    fin = run_steps(s0, params, incs, method)[0]
    assert np.array_equal(fin.headings, s.headings) and np.array_equal(fin.positions, s.positions)


@pytest.mark.parametrize("hint", [0, 1, 10**6])
@pytest.mark.parametrize("method", ["dense", "cells"])
def test_workspace_too_small_or_large_still_gives_the_lists(hint, method):
    params = VicsekParams(n=300, L=6.0)
    state = VicsekModel(params, batch=2, seed=2).state
    # A crowd at one point in copy 1: far more pairs than the last call's count.
    pos = state.positions.copy()
    pos[1, :200] = pos[1, 0]
    state = VicsekState(pos, state.headings, state.radii)
    plan = Plan.of(state.radii, params, method)
    plan.workspace.nnz = hint
    for _ in range(2):  # the second call reuses the grown room
        nbh = neighbourhood(state, params, plan, lists=True, method=method)
        assert_same_lists(nbh.lists, *two_pass_lists(state, params.box, plan.use_cells))
    assert plan.workspace.nnz == nbh.lists.indices.shape[0]


def test_lists_of_one_call_survive_the_next():
    params = VicsekParams(n=40, L=5.0)
    model = VicsekModel(params, seed=0)
    plan = Plan.of(model.state.radii, params)
    first = neighbourhood(model.state, params, plan, lists=True).lists
    kept = (first.indptr.copy(), first.indices.copy(), first.offsets.copy())
    model.step()
    neighbourhood(model.state, params, plan, lists=True)
    assert all(np.array_equal(a, b) for a, b in zip(kept, (first.indptr, first.indices,
                                                            first.offsets)))


def test_leader_follower_weights_keep_the_numpy_path():
    params = VicsekParams(n=30, L=4.0, weights=LeaderFollowerWeights(leader_of=(1,) + (-1,) * 29))
    state = VicsekModel(params, batch=2, seed=4).state
    nbh = neighbourhood(state, params, lists=True)
    ref = neighbor_lists(state.positions, state.radii, params.box)
    assert np.array_equal(nbh.lists.indices, ref.indices)
    assert np.array_equal(nbh.aligned, step(state, np.zeros((2, 30)), params)[1])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_update_rejects_a_non_finite_increment_and_keeps_the_state(bad):
    params = VicsekParams(n=10, L=3.0)
    state = VicsekModel(params, batch=2, seed=1).state
    before = state.copy()
    nbh = neighbourhood(state, params)
    inc = np.zeros((2, 10))
    inc[1, 3] = bad
    with pytest.raises(ValueError, match=r"increments contains .* at index \(1, 3\)"):
        update(state, nbh.aligned, inc, params)
    assert np.array_equal(state.positions, before.positions)
    assert np.array_equal(state.headings, before.headings)


def _sums_in_list_order(state: VicsekState, nb, system: str) -> np.ndarray:
    """thetã from plain Python sums over each agent's list in the order it holds, from +0.0,
    with the kernels' trig: no lanes, no padding, no select."""
    from vicsek_env.core._trig import arctan2, cos_sin

    B, n = state.headings.shape
    th = state.headings.reshape(-1)
    c, s = cos_sin(th)
    out = np.empty(B * n)
    for r in range(B * n):
        base = (r // n) * n
        sc = sn = st = cnt = 0.0
        for e in range(nb.indptr[r], nb.indptr[r + 1]):
            j = base + int(nb.indices[e])
            sc += float(c[j])
            sn += float(s[j])
            st += float(th[j])
            cnt += 1.0
        if system == "I":
            a = float(arctan2(np.float64(sn), np.float64(sc)))
            out[r] = -math.pi if a >= math.pi else a
        else:
            out[r] = min(max(st / cnt, -math.pi), math.nextafter(math.pi, 0.0))
    return out.reshape(B, n)


@settings(max_examples=30, deadline=None)
@given(states(), st.integers(1, 24))
def test_cell_sums_are_plain_sums_in_list_order_for_any_cell_occupancy(case, crowd):
    # The block sums run a cell's agents as SIMD lanes, padded to a multiple of 8 with lanes that
    # hear no one, and add a miss as +0.0: bitwise the plain sum over the list in its order,
    # whatever the cell's occupancy (``crowd`` agents stacked near one point makes cells of
    # 1 to 24 and more).
    state, params, _ = case
    B, n = state.headings.shape
    k = min(crowd, n)
    pos = state.positions.copy()
    rng = np.random.default_rng(crowd)
    pos[:, :k] = np.mod(pos[:, :1] + rng.uniform(0.0, 1e-3, size=(B, k, 2)), params.L)
    pos = np.where(pos >= params.L, 0.0, pos) + 0.0
    state = VicsekState(pos, state.headings, state.radii)
    plan = Plan.of(state.radii, params, "cells")
    res = neighbourhood(state, params, plan, lists=True, method="cells")
    want = _sums_in_list_order(state, res.lists, params.system)
    cells = plan.use_cells
    assert np.array_equal(res.aligned[cells].view(np.uint64), want[cells].view(np.uint64))


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
@pytest.mark.parametrize("crowd", [1, 3, 4, 5, 8, 9, 12, 16, 17, 40])
def test_cell_sums_in_list_order_at_fixed_occupancies(system, boundary, crowd):
    # A cell list for sure (n = 400 on a 10 x 10 box of 1 x 1 cells), with one cell of
    # ``crowd`` agents besides the random ones.
    params = VicsekParams(n=400, L=10.0, radius=1.0, system=system, boundary=boundary)
    rng = np.random.default_rng(crowd)
    pos = rng.uniform(0.0, 10.0, size=(2, 400, 2))
    pos[:, :crowd] = 5.5 + rng.uniform(0.0, 0.2, size=(2, crowd, 2))
    state = VicsekState(pos, rng.uniform(-math.pi, math.pi, size=(2, 400)),
                        rng.choice([0.0, 0.5, 1.0], size=(2, 400)))
    plan = Plan.of(state.radii, params, "cells")
    assert plan.use_cells.all()
    res = neighbourhood(state, params, plan, lists=True, method="cells")
    want = _sums_in_list_order(state, res.lists, system)
    assert np.array_equal(res.aligned.view(np.uint64), want.view(np.uint64))


def _cell_sorted(pos, th, radii, L, periodic):
    """One copy's agents in cell order, as the block sums read them: (xs, ys, cs, ss, ts,
    rs, start, mx, my)."""
    X, Y = np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1])
    x0, y0, h, mx, my = K._grid(X, Y, radii, L, periodic, _max_cells_per_axis(X.shape[0]))
    order, start = K._cell_order(X, Y, x0, y0, h, mx, my)
    xs, ys, rs, cs, ss, ts = K._gather_sorted(order, X, Y, radii, np.cos(th), np.sin(th), th)
    return xs, ys, cs, ss, ts, rs, start, mx, my


@pytest.mark.parametrize("boundary", ["periodic", "open"])
@pytest.mark.parametrize("crowd", [1, 2, 7, 8, 9, 15, 16, 17, 20, 24, 25, 33, 64])
def test_both_lane_passes_give_the_same_sums(boundary, crowd):
    # The block sums take two candidates per lane pass on AVX-512 targets and one elsewhere
    # (``K.LANE_PAIRS``), with lanes padded to 8 or to 4: both must give the bits of the
    # default kernel, whichever of them this host runs. One cell of ``crowd`` agents (odd
    # and even segment lengths, every lane remainder) besides random ones; all three modes.
    periodic = boundary == "periodic"
    n, L = 400, 10.0
    rng = np.random.default_rng(crowd)
    pos = rng.uniform(0.0, L, size=(n, 2))
    pos[:crowd] = 5.5 + rng.uniform(0.0, 0.3, size=(crowd, 2))
    th = rng.uniform(-math.pi, math.pi, size=n)
    radii = rng.choice([0.0, 0.5, 1.0], size=n)
    xs, ys, cs, ss, ts, rs, start, mx, my = _cell_sorted(pos, th, radii, L, periodic)
    ones = np.ones(n)
    for mode in (K.MODE_SUM_I, K.MODE_SUM_II, K.MODE_SUM):
        want = np.full((n, 4), np.nan)
        K._sums_block(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, want)
        for pairs in (True, False):
            got = np.full((n, 4), np.nan)
            K._sums_columns_as(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, got,
                               ones, 0, mx, pairs)
            assert np.array_equal(got.view(np.uint64), want.view(np.uint64)), (mode, pairs)
            if mode == K.MODE_SUM:
                continue
            # One half's two sums into an (n, 2) block, as the fused run writes them (the
            # transpose of two rows): its columns are that half's of the (n, 4) block.
            half = want[:, :2] if mode == K.MODE_SUM_I else want[:, 2:]
            rows = np.full((2, n), np.nan)
            K._sums_columns_as(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode,
                               rows.T, ones, 0, mx, pairs)
            assert np.array_equal(rows.T.view(np.uint64), half.view(np.uint64)), (mode, pairs)


def test_lane_pairs_follow_numbas_target(monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+fma,-avx512f")
    assert not K._target_has_avx512()
    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+avx512f,+avx512dq")
    assert K._target_has_avx512()
    # Unset, numba takes the host's features, all AVX off with NUMBA_ENABLE_AVX=0.
    monkeypatch.setattr(config, "CPU_FEATURES", None)
    monkeypatch.setattr(config, "ENABLE_AVX", False)
    assert not K._target_has_avx512()
