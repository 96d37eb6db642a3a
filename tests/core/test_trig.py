"""The kernels' own sin, cos and atan2 (``vicsek_env.core._trig``): accuracy against mpmath,
libm's conventions at the edges, and the same bits in SIMD lanes, in scalar code and in plain
Python (no FMA contraction, no reassociation), which is what makes every path of the model
agree bit for bit."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import mpmath
import numpy as np
import pytest
from numba import njit

from vicsek_env.core import _kernels as K
from vicsek_env.core._trig import (
    arctan2,
    atan2,
    atan2_finite,
    cos_sin,
    sin_cos,
    sin_cos_small,
)

SIN_COS_ULP = 1.5
ATAN2_ULP = 2.0


def _ulps(got: np.ndarray, fn, args: list[tuple[float, ...]]) -> float:
    worst = 0.0
    for g, a in zip(got, args):
        ref = fn(*(mpmath.mpf(float(v)) for v in a))
        r = float(ref)
        if r == 0.0:
            assert abs(float(g)) < 1e-300
            continue
        worst = max(worst, float(abs(mpmath.mpf(float(g)) - ref) / math.ulp(r)))
    return worst


def _angles(rng: np.random.Generator) -> np.ndarray:
    k = np.arange(-64, 65) * (np.pi / 2)
    return np.concatenate([
        rng.uniform(-np.pi, np.pi, 4000),  # the headings
        rng.uniform(-3 * np.pi, 3 * np.pi, 2000),  # thetã + increment before the wrap
        rng.uniform(-8e5, 8e5, 1000),  # the far end of the reduction
        rng.uniform(-1e-6, 1e-6, 500),
        k, np.nextafter(k, np.inf), np.nextafter(k, -np.inf),  # next to k pi/2: cancellation
        [np.pi, -np.pi, np.nextafter(np.pi, 0), 0.0, -0.0, 5e-324, 1e-300, 8e5, -8e5],
    ])


@pytest.mark.parametrize("seed", [0, 1])
def test_sin_cos_within_their_ulp_bound(seed):
    mpmath.mp.prec = 160
    x = _angles(np.random.default_rng(seed))
    c, s = cos_sin(x)
    assert _ulps(s, mpmath.sin, [(v,) for v in x]) <= SIN_COS_ULP
    assert _ulps(c, mpmath.cos, [(v,) for v in x]) <= SIN_COS_ULP


def _atan2_args(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = 4000
    y = np.concatenate([rng.normal(size=n), rng.normal(size=n) * np.exp(rng.uniform(-40, 40, n)),
                        rng.integers(-3, 4, 200).astype(float)])
    x = np.concatenate([rng.normal(size=n), rng.normal(size=n) * np.exp(rng.uniform(-40, 40, n)),
                        rng.integers(-3, 4, 200).astype(float)])
    t = np.tan(np.pi / 8)  # the reduction's switch, and the octant boundaries
    y = np.concatenate([y, [t, np.nextafter(t, 0), np.nextafter(t, 2), 1.0, 1.0, -1.0, 1e-308]])
    x = np.concatenate([x, [1.0, 1.0, 1.0, 1.0, np.nextafter(1.0, 2), -1.0, 1e308]])
    return y, x


@pytest.mark.parametrize("seed", [0, 1])
def test_atan2_within_its_ulp_bound(seed):
    mpmath.mp.prec = 160
    y, x = _atan2_args(np.random.default_rng(seed))
    assert _ulps(arctan2(y, x), mpmath.atan2, list(zip(y, x))) <= ATAN2_ULP


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))


@njit
def _atan2_scalar(y, x):
    return atan2(y, x)


@njit
def _sin_cos_scalar(x):
    return sin_cos(x)


EDGES = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e308, -1e308, math.inf, -math.inf, math.nan]


@pytest.mark.parametrize("y", EDGES)
@pytest.mark.parametrize("x", EDGES)
def test_atan2_follows_libm_at_zeros_infinities_and_nan(y, x):
    got = _atan2_scalar(y, x)
    want = math.atan2(y, x)
    if math.isfinite(want) and want != 0.0:
        assert abs(got - want) <= ATAN2_ULP * math.ulp(want), (y, x, got, want)
        assert math.copysign(1, got) == math.copysign(1, want)
    else:
        assert _same(got, want), (y, x, got, want)


@pytest.mark.parametrize("x", [0.0, -0.0, 5e-324, -5e-324, 8e5, 8.000001e5, 1e22, -1e300,
                               math.inf, -math.inf, math.nan])
def test_sin_cos_edges(x):
    s, c = _sin_cos_scalar(x)
    with np.errstate(invalid="ignore"):
        ws, wc = float(np.sin(x)), float(np.cos(x))  # math.sin(inf) raises
    if abs(x) > 8e5 or not math.isfinite(x):  # libm's
        assert abs(s - ws) <= math.ulp(ws) or _same(s, ws)
        assert abs(c - wc) <= math.ulp(wc) or _same(c, wc)
    else:
        assert _same(s, ws) or abs(s - ws) <= SIN_COS_ULP * math.ulp(s)
        assert abs(c - wc) <= SIN_COS_ULP * math.ulp(c)


@njit
def _lanes(x, y, s, c, a):
    # No call and no branch in the loop: LLVM runs it in SIMD lanes (checked below).
    for i in range(x.shape[0]):
        s[i], c[i] = sin_cos_small(x[i])
        a[i] = atan2_finite(y[i], x[i])


@njit
def _one_at_a_time(x, y, s, c, a):
    # A loop-carried dependence keeps this one scalar: lane i + 1 waits on lane i.
    dep = 0.0
    for i in range(x.shape[0]):
        xi = x[i] - dep  # x - (+0.0) is x, -0.0 included
        s[i], c[i] = sin_cos_small(xi)
        a[i] = atan2_finite(y[i], xi)
        dep = abs(0.0 * a[i])  # +0.0 for finite a: the same inputs, in a serial chain


def test_simd_lanes_and_scalar_code_give_the_same_bits():
    rng = np.random.default_rng(3)
    x = _angles(rng)
    y = rng.normal(size=x.shape[0])
    outs = []
    for fn in (_lanes, _one_at_a_time):
        s, c, a = (np.empty_like(x) for _ in range(3))
        fn(x, y, s, c, a)
        outs.append((s, c, a))
    for u, w in zip(*outs):
        np.testing.assert_array_equal(u.view(np.int64), w.view(np.int64))
    asm = next(iter(_lanes.inspect_asm().values()))
    assert "ymm" in asm or "zmm" in asm or "xmm" in asm


_PY = """
import json, sys
from vicsek_env.core._trig import atan2_finite, sin_cos_small
xs, ys = json.loads(sys.stdin.read())
print(json.dumps([[sin_cos_small(x), atan2_finite(y, x)] for x, y in zip(xs, ys)]))
"""


def test_compiled_code_equals_plain_python_floats():
    """numba without the JIT runs the same source as Python floats: correctly rounded IEEE
    operations one at a time. Equal bits mean no FMA and no reordering in the compiled code."""
    rng = np.random.default_rng(4)
    x = _angles(rng)[::7]
    y = rng.normal(size=x.shape[0])
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", _PY], input=json.dumps([x.tolist(), y.tolist()]),
                         capture_output=True, text=True, env=env, check=True)
    py = json.loads(out.stdout)
    s, c, a = (np.empty_like(x) for _ in range(3))
    _lanes(x, y, s, c, a)
    np.testing.assert_array_equal(s, [r[0][0] for r in py])
    np.testing.assert_array_equal(c, [r[0][1] for r in py])
    np.testing.assert_array_equal(a, [r[1] for r in py])


def test_array_helpers_take_any_shape_and_broadcast():
    th = np.linspace(-4, 4, 24).reshape(2, 3, 4)
    c, s = cos_sin(th)
    assert c.shape == s.shape == th.shape
    np.testing.assert_allclose(c, np.cos(th), rtol=0, atol=4e-16)
    np.testing.assert_allclose(s, np.sin(th), rtol=0, atol=4e-16)
    assert cos_sin(0.5)[0].shape == ()
    a = arctan2(np.ones((3, 1)), np.array([-1.0, 0.0, 1.0]))
    assert a.shape == (3, 3)
    np.testing.assert_allclose(a, np.arctan2(np.ones((3, 1)), [-1.0, 0.0, 1.0]), rtol=0,
                               atol=1e-15)
    c, s = cos_sin(th[:, ::2, 1:])  # not contiguous
    np.testing.assert_allclose(c, np.cos(th[:, ::2, 1:]), rtol=0, atol=4e-16)


@njit
def _move_each(tilde, inc, x, y, v, L, periodic):
    n = tilde.shape[0]
    out = np.empty((5, n))
    for i in range(n):
        th, c, s, xx, yy = K._move(tilde[i], inc[i], x[i], y[i], v, L, periodic)
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = th, c, s, xx, yy
    return out


@njit
def _move_by_row(tilde, inc, x, y, v, L, periodic):
    n = tilde.shape[0]
    out = np.empty((5, n))
    xs = x.copy()
    ys = y.copy()
    K._move_row(tilde, inc, xs, ys, v, L, periodic, out[0], out[1], out[2], xs, ys,
                np.empty(n, np.bool_))
    out[3] = xs
    out[4] = ys
    return out


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("v", [0.03, 0.7, 2.5])  # 2.5 > L: one shift of L is not enough
def test_the_vectorised_move_is_the_scalar_move(periodic, v):
    """``_move_row`` (SIMD lanes, then ``_move`` for the lanes one shift cannot wrap:
    increments beyond 2 pi, steps beyond L) is ``_move`` for every agent, bit for bit."""
    rng = np.random.default_rng(5)
    n = 4099
    L = 2.0
    tilde = rng.uniform(-np.pi, np.pi, n)
    inc = rng.uniform(-0.5, 0.5, n)
    big = rng.random(n) < 0.05
    inc[big] = rng.uniform(-1e6, 1e6, big.sum())  # beyond 3 pi: the modulo fallback
    inc[:4] = [2 * np.pi, -2 * np.pi, np.pi, -np.pi]
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, L, n)
    x[:8] = [0.0, np.nextafter(L, 0), 1e-17, L - 1e-17, 0.0, 0.0, 1.0, 1.0]
    a = _move_each(tilde, inc, x, y, v, L, periodic)
    b = _move_by_row(tilde, inc, x, y, v, L, periodic)
    np.testing.assert_array_equal(a.view(np.int64), b.view(np.int64))
    assert np.all((a[0] >= -np.pi) & (a[0] < np.pi))
    if periodic:
        assert np.all((a[3:] >= 0) & (a[3:] < L))
