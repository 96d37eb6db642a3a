"""sin, cos and atan2 in plain double arithmetic, for the numba kernels and the numpy paths
that must agree with them bit for bit.

Why not libm: glibc's ``sin``, ``cos`` and ``atan2`` are opaque calls, three per
agent-update (the atan2 of System I, the cos and sin of the new heading), and a call keeps
a loop scalar: they were most of the update's cost. These functions are straight-line
arithmetic (adds, multiplies, one division, selects), so LLVM inlines them and runs a loop
of them in SIMD lanes (atan2 and sin+cos together: about 7 ns per agent against about 50
with libm on an AVX2 core). A lane computes exactly what a scalar register does: IEEE
operations round the same either way, and numba neither contracts a * b + c into an FMA nor
reorders without ``fastmath``. ``tests/core/test_trig.py`` checks that the compiled code,
vectorised or not, equals plain Python floats. So every kernel that calls them, on any thread
count and any batch layout, gets the same bits: the contract between the core, ``run_steps``
and the env.

Accuracy, against mpmath (the tests): at most 1.5 ulp for sin and cos on |x| <= 8e5 (libm's
are called beyond) and 2 ulp for atan2. glibc is below 1 ulp; the model's trajectories are
chaotic, so either rounding is as good a trajectory as the other. The algorithms are the
classic ones of fdlibm (Sun Microsystems, 1993; FreeBSD msun), whose minimax coefficients
are used:

* sin, cos: x = k pi/2 + r with k = round(2x / pi), pi/2 split into 33-bit parts with their
  tails (Cody and Waite), so the reduced argument r + rr is exact to about 2^-100 while
  |k| < 2^20; then the degree-13 sin and degree-14 cos kernels on |r| <= pi/4 with the tail
  rr folded in, and the quadrant by selects;
* atan2: t = min(|x|, |y|) / max(|x|, |y|) in [0, 1], reduced to |t| <= tan(pi/8) by
  atan(t) = pi/4 + atan((t - 1) / (t + 1)) (one division either way), the degree-23 atan
  kernel, then pi/2 - a and pi - a by selects. Signed zeros follow C99 (atan2(+-0, -0) =
  +-pi, as numpy); an inf or NaN goes to libm (``atan2``; ``atan2_finite`` assumes none).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vicsek_env.core import kernel_cache

# pi/2 in three 33-bit parts (fn * part is exact while |fn| < 2^20) and their tails.
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (v + _ROUND) - _ROUND rounds v to an integer
_REDUCE_MAX = 8.0e5  # |x| below 2^19 pi / 2 keeps |k| < 2^20

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11

_AT0 = 3.33333333333329318027e-01
_AT1 = -1.99999999998764832476e-01
_AT2 = 1.42857142725034663711e-01
_AT3 = -1.11111104054623557880e-01
_AT4 = 9.09088713343650656196e-02
_AT5 = -7.69187620504482999495e-02
_AT6 = 6.66107313738753120669e-02
_AT7 = -5.83357013379057348645e-02
_AT8 = 4.97687799461593236017e-02
_AT9 = -3.65315727442169155270e-02
_AT10 = 1.62858201153657823623e-02

_TAN_PI_8 = 0.41421356237309503  # tan(pi/8), rounded
_PIO4_HI = 7.85398163397448278999e-01
_PIO4_LO = 3.06161699786838301793e-17
_PIO2_HI = 1.57079632679489655800e+00
_PIO2_LO = 6.12323399573676603587e-17
_PI_HI = 3.14159265358979311600e+00
_PI_LO = 1.22464679914735317720e-16


@njit(cache=True, inline="always")
def _reduce(x):
    """x = k pi/2 + (r + rr): (k as a float, r, rr), |r| <= ~pi/4, rr the tail of r."""
    fn = (x * _INV_PIO2 + _ROUND) - _ROUND
    r = x - fn * _PIO2_1  # exact: fn * _PIO2_1 is exact and within a factor 2 of x
    t = r
    w = fn * _PIO2_2
    r = t - w  # the second 33 bits of pi/2 off
    t = r
    w = fn * _PIO2_3
    r = t - w  # the third, and the rounding error of that subtraction into the tail w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    return fn, y0, y1


@njit(cache=True, inline="always")
def _kernel_sin(x, y):
    """sin(x + y) on |x| <= ~pi/4, y the tail of x."""
    z = x * x
    w = z * z
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    v = z * x
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(cache=True, inline="always")
def _kernel_cos(x, y):
    """cos(x + y) on |x| <= ~pi/4, y the tail of x."""
    z = x * x
    w = z * z
    r = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(cache=True, inline="always")
def sin_cos_small(x: float) -> tuple[float, float]:
    """(sin x, cos x) for |x| <= 8e5 (not checked): no call, no branch, so SIMD lanes."""
    fn, r, rr = _reduce(x)
    ks = _kernel_sin(r, rr)
    kc = _kernel_cos(r, rr)
    q = int(fn) & 3
    odd = (q & 1) == 1
    s = kc if odd else ks
    c = ks if odd else kc
    s = -s if (q & 2) == 2 else s
    c = -c if ((q + 1) & 2) == 2 else c
    return s, c


@njit(cache=True, inline="always")
def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x) of any float64: ``sin_cos_small``, libm's beyond |x| = 8e5 or for inf
    or NaN (a call: a loop with it stays scalar)."""
    if not abs(x) <= _REDUCE_MAX:
        return math.sin(x), math.cos(x)
    return sin_cos_small(x)


@njit(cache=True, inline="always")
def atan2_finite(y: float, x: float) -> float:
    """atan2(y, x) of finite float64s (not checked), in [-pi, pi], C99's signed zeros
    (atan2(+-0, -0) = +-pi, atan2(+-0, +0) = +-0): selects and one division, SIMD lanes."""
    ax = abs(x)
    ay = abs(y)
    hi = max(ax, ay)
    lo = min(ax, ay)
    big = lo > _TAN_PI_8 * hi
    num = lo - hi if big else lo
    den = lo + hi if big else hi
    den = den if den > 0.0 else 1.0  # atan2(+-0, +-0): t = 0 / 1 (one select per line:
    t = num / den                    # a nested one keeps LLVM from vectorising)
    z = t * t
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    base_hi = _PIO4_HI if big else 0.0
    base_lo = _PIO4_LO if big else 0.0
    a = base_hi - ((t * (s1 + s2) - base_lo) - t)  # atan(lo / hi) in [0, pi/4]
    a = _PIO2_HI - (a - _PIO2_LO) if ay > ax else a
    a = _PI_HI - (a - _PI_LO) if math.copysign(1.0, x) < 0.0 else a
    return math.copysign(a, y)


@njit(cache=True, inline="always")
def atan2(y: float, x: float) -> float:
    """atan2(y, x) of any float64s: ``atan2_finite``, libm's for an inf or a NaN."""
    if not (abs(x) < math.inf and abs(y) < math.inf):
        return math.atan2(y, x)
    return atan2_finite(y, x)


@njit(cache=True)
def _cos_sin_flat(th, c, s):
    for i in range(th.shape[0]):
        s[i], c[i] = sin_cos(th[i])


@njit(cache=True)
def _arctan2_flat(y, x, out):
    for i in range(y.shape[0]):
        out[i] = atan2(y[i], x[i])


def cos_sin(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos theta, sin theta) of an array of any shape, as the kernels compute them."""
    th = np.asarray(theta, dtype=np.float64, order="C")
    c = np.empty(th.shape)
    s = np.empty(th.shape)
    _cos_sin_flat(th.reshape(-1), c.reshape(-1), s.reshape(-1))
    return c, s


def arctan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """atan2(y, x) of two arrays (broadcast), as the kernels compute it."""
    yy, xx = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    yy = np.asarray(yy, order="C")
    xx = np.asarray(xx, order="C")
    out = np.empty(yy.shape)
    _arctan2_flat(yy.reshape(-1), xx.reshape(-1), out.reshape(-1))
    return out

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
