"""Reward building blocks on a neighbourhood: the local versions of phi and d_theta (each
agent's N_i, itself included). The rewards of each task, shared and local, are in its task file
(``vicsek_env.tasks``); these are the pieces they share.
"""

from __future__ import annotations

import math

import numpy as np

from vicsek_env.core._trig import cos_sin
from vicsek_env.core.neighbors import Neighbors

__all__ = ["local_order", "local_covering_arc", "row_sums"]

TWO_PI = 2.0 * math.pi


def row_sums(nb: Neighbors, values: np.ndarray) -> np.ndarray:
    """sum over j in N_i (self included) of values[b, j]: (B, n)."""
    flat = values.reshape(-1)[nb.global_indices]
    return np.bincount(nb.rows, flat, minlength=nb.B * nb.n).reshape(nb.B, nb.n)


def local_order(headings: np.ndarray, nb: Neighbors) -> np.ndarray:
    """phi of each neighbourhood N_i (self included): (B, n) in [0, 1]."""
    c, s = cos_sin(headings)
    sc = row_sums(nb, c)
    ss = row_sums(nb, s)
    cnt = np.maximum(nb.counts, 1)
    return np.clip(np.hypot(sc, ss) / cnt, 0.0, 1.0)


def local_covering_arc(headings: np.ndarray, nb: Neighbors) -> np.ndarray:
    """d_theta of each neighbourhood N_i (self included): (B, n) in [0, 2 pi)."""
    R = nb.B * nb.n
    rows = nb.rows
    cnt = np.diff(nb.indptr)
    start = nb.indptr[:-1]
    col = np.arange(rows.size) - start[rows]
    width = max(int(cnt.max()) if cnt.size else 1, 1)
    H = np.full((R, width), np.inf)
    H[rows, col] = headings.reshape(-1)[nb.global_indices]
    H.sort(axis=1)
    gaps = np.full((R, width), -np.inf)
    if width > 1:
        with np.errstate(invalid="ignore"):  # inf - inf in the padding, masked below
            gaps[:, :-1] = np.diff(H, axis=1)
    first = H[:, 0]
    last = H[np.arange(R), np.maximum(cnt - 1, 0)]
    wrap_gap = first + TWO_PI - last
    pos = np.arange(width)[None, :]
    gaps[pos >= (cnt - 1)[:, None]] = -np.inf
    gap = np.maximum(gaps.max(axis=1), wrap_gap)
    return np.maximum(TWO_PI - gap, 0.0).reshape(nb.B, nb.n)
