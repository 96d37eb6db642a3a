"""The core's entry points check a caller's state before a kernel reads it: a wrong shape
would read out of bounds, a heading outside [-pi, pi) or a position outside the periodic
box would give wrong sums. Each bad state is refused with a ValueError naming the field,
on every neighbour search; a good one gives the same bits as before."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env import VicsekModel, VicsekParams, VicsekState
from vicsek_env.control import ControlConfig, ControlledVicsek
from vicsek_env.core.dynamics import (
    check_state,
    initial_state,
    neighbourhood,
    run_steps,
    step,
    update,
)
from vicsek_env.core.neighbors import neighbor_lists, neighbor_sums

N = 300  # above the dense threshold: "auto" takes the cell list
PARAMS = VicsekParams(n=N, L=8.0)
GOOD = initial_state(PARAMS, np.random.default_rng(0), 2)


def _with(**kw) -> VicsekState:
    parts = dict(positions=GOOD.positions, headings=GOOD.headings, radii=GOOD.radii)
    parts.update(kw)
    return VicsekState(parts["positions"], parts["headings"], parts["radii"])


def _bad(arr: np.ndarray, index, value) -> np.ndarray:
    out = np.array(arr, float)
    out[index] = value
    return out


BAD_STATES = [
    (_with(radii=np.full((2, 10), 1.0)), r"radii has shape \(2, 10\)"),
    (_with(radii=np.full((2, N + 1), 1.0)), r"radii has shape"),
    (_with(headings=np.zeros((2, N - 1))), r"headings has shape"),
    (_with(headings=np.zeros((1, N))), r"headings has shape \(1, 300\)"),
    (_with(positions=np.zeros((2, N, 3))), r"positions has shape \(2, 300, 3\)"),
    (_with(positions=GOOD.positions[:1]), r"positions has shape \(1, 300, 2\)"),
    (_with(headings=_bad(GOOD.headings, (1, 7), np.nan)), r"headings contains nan"),
    (_with(headings=_bad(GOOD.headings, (0, 3), 4.0)), r"headings is invalid.*\[-pi, pi\)"),
    (_with(headings=_bad(GOOD.headings, (0, 3), np.pi)), r"headings is invalid"),
    (_with(radii=_bad(GOOD.radii, (1, 0), -0.5)), r"radii is invalid.*>= 0"),
    (_with(radii=_bad(GOOD.radii, (1, 0), np.inf)), r"radii contains inf"),
    (_with(radii=_bad(GOOD.radii, (1, 0), np.nan)), r"radii contains nan"),
    (_with(positions=_bad(GOOD.positions, (0, 5, 1), 8.0)), r"positions is invalid.*\[0, 8"),
    (_with(positions=_bad(GOOD.positions, (0, 5, 0), -1e-9)), r"positions is invalid"),
    (_with(positions=_bad(GOOD.positions, (1, 5, 0), np.nan)), r"positions contains nan"),
    (_with(headings=np.full((2, N), "x")), r"headings (is invalid|contains .x.)"),
]


@pytest.mark.parametrize("method", ["auto", "dense", "cells"])
@pytest.mark.parametrize(("state", "match"), BAD_STATES)
def test_bad_states_are_refused_by_every_entry_point(state, match, method):
    inc = np.zeros((2, N))
    calls = [
        lambda: step(state, inc, PARAMS, method),
        lambda: run_steps(state, PARAMS, np.zeros((3, 2, N)), method),
        lambda: neighbourhood(state, PARAMS, method=method),
        lambda: update(state, np.zeros((2, N)), inc, PARAMS),
        lambda: VicsekModel(PARAMS, batch=2, seed=0, method=method).set_state(state),
        lambda: ControlledVicsek(PARAMS, ControlConfig(), batch=2,
                                 method=method).set_state(state),
    ]
    for call in calls:
        with pytest.raises(ValueError, match=match):
            call()


def test_raw_array_functions_check_their_arrays():
    with pytest.raises(ValueError, match=r"(radii|positions) has shape"):
        neighbor_sums(GOOD.headings, GOOD.positions, np.ones((2, 5)), 8.0)
    with pytest.raises(ValueError, match=r"positions is invalid"):
        neighbor_lists(GOOD.positions + 8.0, GOOD.radii, 8.0)
    with pytest.raises(ValueError, match=r"headings is invalid"):
        neighbor_sums(GOOD.headings + 7.0, GOOD.positions, GOOD.radii, 8.0)
    # The open plane takes any finite position.
    neighbor_lists(GOOD.positions + 100.0, GOOD.radii, None)


def test_a_bad_model_state_leaves_the_old_one():
    m = VicsekModel(PARAMS, batch=2, seed=1)
    before = m.state
    with pytest.raises(ValueError):
        m.set_state(BAD_STATES[0][0])
    assert m.state is before


def test_update_checks_aligned():
    with pytest.raises(ValueError, match=r"aligned has shape \(2, 10\)"):
        update(GOOD, np.zeros((2, 10)), np.zeros((2, N)), PARAMS)
    with pytest.raises(ValueError, match=r"aligned contains nan"):
        update(GOOD, np.full((2, N), np.nan), np.zeros((2, N)), PARAMS)


def test_lists_and_float32_states_give_the_float64_result():
    """A state of lists or float32 arrays is read as float64: the same bits as the float64
    state it holds (float32 values are exactly representable)."""
    p32 = GOOD.positions.astype(np.float32).astype(float)
    h32 = GOOD.headings.astype(np.float32).astype(float)
    ref = VicsekState(p32, h32, GOOD.radii)
    inc = np.zeros((2, N))
    want = step(ref, inc, PARAMS)[0]
    for got_state in (VicsekState(p32.astype(np.float32), h32.astype(np.float32), GOOD.radii),
                      VicsekState(p32.tolist(), h32.tolist(), GOOD.radii.tolist())):
        got = step(got_state, inc, PARAMS)[0]
        np.testing.assert_array_equal(got.headings, want.headings)
        np.testing.assert_array_equal(got.positions, want.positions)
    assert check_state(GOOD, PARAMS) is GOOD  # float64 arrays: no copy


@pytest.mark.parametrize(("kw", "match"), [
    (dict(seed=True), r"seed = True"),
    (dict(seed=-1), r"seed = -1"),
    (dict(seed=1.5), r"seed = 1\.5"),
    (dict(method="bogus"), r"method = 'bogus'"),
    (dict(batch=0), r"batch = 0"),
    (dict(batch=True), r"batch = True"),
])
def test_model_arguments_are_checked(kw, match):
    with pytest.raises(ValueError, match=match):
        VicsekModel(PARAMS, **kw)


def test_model_params_are_checked():
    with pytest.raises(ValueError, match=r"params = None"):
        VicsekModel(None)


@pytest.mark.parametrize(("kw", "match"), [
    (dict(method="bogus"), r"method = 'bogus'"),
    (dict(threads=1), r"threads = 1"),
    (dict(threads=1.0), r"threads = 1\.0"),
    (dict(threads=np.True_), r"threads = "),
    (dict(threads="yes"), r"threads = 'yes'"),
    (dict(clip_tol=-1.0), r"clip_tol = -1\.0"),
    (dict(clip_tol=float("nan")), r"clip_tol = nan"),
    (dict(clip_tol="x"), r"clip_tol = 'x'"),
    (dict(clip_tol=True), r"clip_tol = True"),
])
def test_engine_arguments_are_checked_at_construction(kw, match):
    with pytest.raises(ValueError, match=match):
        ControlledVicsek(PARAMS, ControlConfig(), batch=2, **kw)


# ---- the compiled checks against numpy ----------------------------------------------------
# ``state_in_range`` and ``all_finite`` count their misses in branch-free loops (SIMD lanes)
# instead of leaving at the first one: each must still agree with numpy's reading on every
# entry, at any index, on strided views, for every kind of bad value and at the edges.

_EDGES = [np.nan, np.inf, -np.inf, -0.0, 0.0, -1e-300, np.pi, -np.pi,
          np.nextafter(np.pi, 0.0), np.nextafter(-np.pi, -4.0), 8.0, np.nextafter(8.0, 0.0),
          -1.0, 1e300]


def _in_range_reference(P, TH, R, L, periodic, with_headings) -> bool:
    ok = bool(np.all(np.isfinite(R) & (R >= 0)) and np.all(np.isfinite(P)))
    if periodic:
        ok = ok and bool(np.all((P >= 0) & (P < L)))
    if with_headings:
        ok = ok and bool(np.all((TH >= -np.pi) & (TH < np.pi)))
    return ok


@settings(max_examples=300, deadline=None)
@given(B=st.integers(1, 3), n=st.integers(1, 70), periodic=st.booleans(),
       with_headings=st.booleans(), strided=st.booleans(),
       which=st.sampled_from(["P", "TH", "R", None]), value=st.sampled_from(_EDGES),
       where=st.integers(0, 10**6), seed=st.integers(0, 2**16))
def test_state_in_range_agrees_with_numpy(B, n, periodic, with_headings, strided, which, value,
                                          where, seed):
    from vicsek_env.core._kernels import state_in_range

    rng = np.random.default_rng(seed)
    L = 8.0
    P = rng.uniform(0.0, L, (B, 2 * n if strided else n, 2))
    TH = rng.uniform(-np.pi, np.pi, (B, 2 * n if strided else n))
    R = rng.uniform(0.0, 2.0, (B, 2 * n if strided else n))
    if strided:  # every other agent: views with a stride, as a caller's slices are
        P, TH, R = P[:, ::2], TH[:, ::2], R[:, ::2]
    target = {"P": P, "TH": TH, "R": R}.get(which)
    if target is not None:
        target[np.unravel_index(where % target.size, target.shape)] = value
    want = _in_range_reference(P, TH, R, L, periodic, with_headings)
    assert state_in_range(P, TH, R, L, periodic, with_headings) is want


@settings(max_examples=200, deadline=None)
@given(B=st.integers(1, 3), n=st.integers(1, 70), strided=st.booleans(),
       value=st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -0.0, None]),
       where=st.integers(0, 10**6), seed=st.integers(0, 2**16))
def test_all_finite_agrees_with_numpy(B, n, strided, value, where, seed):
    from vicsek_env.core._kernels import all_finite

    a = np.random.default_rng(seed).normal(size=(B, 2 * n if strided else n))
    if strided:
        a = a[:, 1::2]
    if value is not None:
        a[np.unravel_index(where % a.size, a.shape)] = value
    assert all_finite(a) is bool(np.isfinite(a).all())


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("with_headings", [True, False])
def test_state_in_range_every_edge_value_in_every_place(periodic, with_headings):
    """Each edge value in each array, at each component of one agent (first, middle, last
    of a row), against numpy: the hypothesis test above samples these, this one takes all."""
    from vicsek_env.core._kernels import state_in_range

    rng = np.random.default_rng(3)
    n, L = 33, 8.0
    base = (rng.uniform(0.0, L, (2, n, 2)), rng.uniform(-np.pi, np.pi, (2, n)),
            rng.uniform(0.0, 2.0, (2, n)))
    for which in range(3):
        shape = base[which].shape
        for index in {(0, 0), (1, n // 2), (1, n - 1)}:
            for comp in ((0, 1) if which == 0 else (None,)):
                for value in _EDGES:
                    P, TH, R = (a.copy() for a in base)
                    place = index if comp is None else (*index, comp)
                    (P, TH, R)[which][place] = value
                    want = _in_range_reference(P, TH, R, L, periodic, with_headings)
                    got = state_in_range(P, TH, R, L, periodic, with_headings)
                    assert got is want, (which, place, value, shape)
