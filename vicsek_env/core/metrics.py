"""Order measures of the paper: phi, d_theta, the mean heading and `lem2`'s bound (the target
sets built on them are in ``vicsek_env.core.targets``)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vicsek_env.core import kernel_cache
from vicsek_env.core._trig import arctan2, cos_sin

__all__ = [
    "order_parameter",
    "covering_arc",
    "covering_arc_center",
    "mean_heading",
    "lem2_threshold",
]

TWO_PI = 2.0 * math.pi


# phi's two sums are taken in fixed point, so that phi is a function of the set of headings,
# bit for bit, whatever order the agents are stored in: the engine sums in agent order, the
# long-run kernel in cell order, numpy pairwise, and before this they differed in the last
# bit. Each value x in [-1, 1] is split as x s = hi + lo / s with hi, lo integers (rounded
# by adding and removing 1.5 * 2^52), s = 2^(52 - bits(n)); every partial sum of n such
# integers stays below 2^52, so it is exact, and exact sums do not depend on their order.
# Then sum = sum(hi) / s + sum(lo) / s^2, one rounding. Each lo drops what lies below
# 2^-(105 - 2 bits(n)) (2^-65 at n = 1e6), so the sum is within 1 ulp plus n times that of
# the true one: phi to about 1e-16, absolute, however much the sums cancel, up to n = 1e7
# (the bound on the dropped parts grows as n: 2^-51 at n = 2^27).
_ROUND = 6755399441055744.0  # 1.5 * 2^52


@njit(cache=True)
def _split(x, s):
    """x s = h + l / s, h and l integers (x in [-1, 1]). Strict IEEE arithmetic: compiled on
    its own (never inlined by numba), so no caller's fast-math flag reaches the rounding."""
    a = x * s
    h = (a + _ROUND) - _ROUND  # round(a): an integer, |h| <= s
    r = (a - h) * s            # a - h is exact (Sterbenz), |r| <= s / 2
    return h, (r + _ROUND) - _ROUND


@njit(cache=True, fastmath={"reassoc"})
def _fixed_parts(cs, ss, s):
    """(sum h, sum l) of cs, then of ss (each (n,)), see above, in one loop. Only these four
    sums may be reassociated, which lets LLVM run the loop in SIMD lanes: they are sums of
    integers below 2^52, exact in any grouping, so the bits are the serial loop's."""
    hc = 0.0
    lc = 0.0
    hs = 0.0
    ls = 0.0
    for p in range(cs.shape[0]):
        h, low = _split(cs[p], s)
        hc += h
        lc += low
        h, low = _split(ss[p], s)
        hs += h
        ls += low
    return hc, lc, hs, ls


@njit(cache=True, inline="always")
def order_of(cs, ss):
    """phi of one copy from its cosines and sines (n,), n >= 1: the one definition every
    kernel and ``order_parameter`` use (the order of the agents does not change a bit)."""
    n = cs.shape[0]
    bits = 1
    while (1 << bits) <= n:
        bits += 1
    s = float(1 << (52 - bits))  # 2^(52 - bits(n)), exactly (no pow call)
    hc, lc, hs, ls = _fixed_parts(cs, ss, s)
    sc = hc / s + lc / (s * s)
    sn = hs / s + ls / (s * s)
    return np.sqrt(sc * sc + sn * sn) / n


@njit(cache=True)
def _order_rows(C, S, out):
    for b in range(C.shape[0]):
        out[b] = order_of(C[b], S[b])


def order_parameter(headings: np.ndarray) -> np.ndarray:
    """phi = |mean_i (cos theta_i, sin theta_i)|. headings: (..., n) -> (...).

    Bitwise what the env, the engine and ``run_steps`` report, and the same for any order
    of the agents (the sums are exact, see ``order_of``); NaN where n = 0."""
    c, s = cos_sin(headings)
    if c.ndim == 0:
        raise ValueError("headings must have at least one axis (..., n): got a scalar")
    shape, n = c.shape[:-1], c.shape[-1]
    if n == 0:
        return np.full(shape, np.nan)[()]
    out = np.empty(math.prod(shape))
    _order_rows(c.reshape(-1, n), s.reshape(-1, n), out)
    return out.reshape(shape)[()]


def mean_heading(headings: np.ndarray) -> np.ndarray:
    """atan2 of the summed unit vectors: (..., n) -> (...), in (-pi, pi]."""
    c, s = cos_sin(headings)
    return arctan2(s.sum(axis=-1), c.sum(axis=-1))


def _largest_gap(headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest empty arc between circularly consecutive headings and its end (the arc's start).

    headings: (..., n). Returns (gap (...), start of the covering arc (...)).
    """
    h = np.sort(np.asarray(headings, dtype=float), axis=-1)
    n = h.shape[-1]
    gaps = np.empty_like(h)
    gaps[..., :-1] = np.diff(h, axis=-1)
    gaps[..., -1] = h[..., 0] + TWO_PI - h[..., -1]
    k = np.argmax(gaps, axis=-1)
    gap = np.take_along_axis(gaps, k[..., None], axis=-1)[..., 0]
    start = np.take_along_axis(h, ((k + 1) % n)[..., None], axis=-1)[..., 0]
    return gap, start


def covering_arc(headings: np.ndarray) -> np.ndarray:
    """d_theta: length of the shortest arc covering all headings, exact. (..., n) -> (...).

    It is 2 pi minus the largest gap between circularly consecutive headings, so it lies in
    [0, 2 pi (1 - 1/n)] subset of [0, 2 pi).
    """
    gap, _ = _largest_gap(headings)
    return np.maximum(TWO_PI - gap, 0.0)


def covering_arc_center(headings: np.ndarray) -> np.ndarray:
    """Midpoint of the shortest covering arc (the theta* of `lem1_2`), wrapped into [-pi, pi)."""
    gap, start = _largest_gap(headings)
    c = start + 0.5 * (TWO_PI - gap)
    return (c + math.pi) % TWO_PI - math.pi


def lem2_threshold(eps: float) -> float:
    """`lem2`: d_theta <= arccos((1 - eps)^2) implies phi >= 1 - eps."""
    return math.acos((1.0 - eps) ** 2)

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
