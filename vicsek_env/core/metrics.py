"""Order measures of the paper: phi, d_theta, the mean heading and `lem2`'s bound (the target
sets built on them are in ``vicsek_env.core.targets``)."""

from __future__ import annotations

import math

import numpy as np

from vicsek_env.core._trig import arctan2, cos_sin

__all__ = [
    "order_parameter",
    "covering_arc",
    "covering_arc_center",
    "mean_heading",
    "lem2_threshold",
]

TWO_PI = 2.0 * math.pi


def order_parameter(headings: np.ndarray) -> np.ndarray:
    """phi = |mean_i (cos theta_i, sin theta_i)|. headings: (..., n) -> (...)."""
    c, s = cos_sin(headings)
    return np.hypot(c.mean(axis=-1), s.mean(axis=-1))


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
