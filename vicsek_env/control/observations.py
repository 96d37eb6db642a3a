"""Local observations of the control view: the layout (the env docstring's table is this)
and one compiled pass that writes every agent's row from the neighbour lists.

Agent i sees its own heading, thetã_i, its neighbour count and its K nearest neighbours
(offset / r_i, heading, mask), optionally its position and the time; ``egocentric`` rotates
everything but its own heading into its frame. Shapes: (B, n, obs_dim) float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from vicsek_env.control.config import ControlConfig
from vicsek_env.core import kernel_cache
from vicsek_env.core._kernels import held
from vicsek_env.core._trig import cos_sin, sin_cos
from vicsek_env.core.dynamics import VicsekState, use_threads
from vicsek_env.core.neighbors import Neighbors
from vicsek_env.core.params import VicsekParams

__all__ = ["ObsField", "observation_layout", "observation_bounds", "obs_dim", "k_nearest",
           "observe"]

PI = math.pi


@dataclass(frozen=True)
class ObsField:
    """One block of the observation vector: columns [start, stop), bounds and meaning."""

    name: str
    start: int
    stop: int
    low: float
    high: float
    description: str


def observation_layout(cfg: ControlConfig, params: VicsekParams) -> list[ObsField]:
    """The observation vector of one agent, block by block (the docstring table is this)."""
    out: list[ObsField] = []
    pos = 0

    def add(name: str, width: int, low: float, high: float, desc: str) -> None:
        nonlocal pos
        out.append(ObsField(name, pos, pos + width, low, high, desc))
        pos += width

    frame = "relative to own heading" if cfg.egocentric else "absolute"
    add("heading", 2, -1.0, 1.0, "own heading theta_i: (cos, sin)")
    add("aligned", 2, -1.0, 1.0, f"thetã_i, the neighbourhood's aligned heading ({frame}): "
        "(cos, sin)")
    add("n_neighbors", 1, 0.0, 1.0, "number of other agents inside r_i, divided by n - 1")
    for k in range(cfg.K):
        add(f"nb{k}_offset", 2, -1.0, 1.0,
            f"{k}-th nearest neighbour: X_j - X_i (minimal image) / r_i ({frame}); 0 if empty")
        add(f"nb{k}_heading", 2, -1.0, 1.0, f"{k}-th nearest neighbour heading ({frame}): "
            "(cos, sin); 0 if empty")
        add(f"nb{k}_mask", 1, 0.0, 1.0, f"1 if slot {k} holds a neighbour, else 0")
    if cfg.obs_position:
        if params.periodic:
            add("position", 2, 0.0, 1.0, "own position X_i / L")
        else:
            add("position", 2, -np.inf, np.inf, "own position X_i / L (open plane: unbounded)")
    if cfg.obs_time:
        add("time", 1, 0.0, 1.0, "step counter t / max_steps")
    return out


def observation_bounds(cfg: ControlConfig, params: VicsekParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high): (obs_dim,) float32 each."""
    layout = observation_layout(cfg, params)
    dim = layout[-1].stop
    low = np.empty(dim, np.float32)
    high = np.empty(dim, np.float32)
    for f in layout:
        low[f.start:f.stop] = f.low
        high[f.start:f.stop] = f.high
    return low, high


def obs_dim(cfg: ControlConfig) -> int:
    return 5 + 5 * cfg.K + 2 * bool(cfg.obs_position) + bool(cfg.obs_time)


def _others(nb: Neighbors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entries of nb that are not the agent itself: (entry ids, rows, counts per row)."""
    rows = nb.rows
    keep = np.flatnonzero(nb.indices != rows % nb.n)
    return keep, rows[keep], np.bincount(rows[keep], minlength=nb.B * nb.n)


def k_nearest(nb: Neighbors, K: int) -> tuple[np.ndarray, np.ndarray]:
    """The K nearest other agents of every row, nearest first (ties: the lower agent index).

    Returns (entry (B*n, K) int64: index into nb.indices / nb.offsets, -1 for an empty slot;
    count (B*n,): number of other agents inside r_i).
    """
    R = nb.B * nb.n
    keep, rows, cnt = _others(nb)
    entry = np.full((R, K), -1, np.int64)
    if K == 0 or keep.size == 0:
        return entry, cnt
    start = np.zeros(R + 1, np.int64)
    np.cumsum(cnt, out=start[1:])
    col = np.arange(keep.size) - start[rows]
    width = int(cnt.max())
    off = nb.offsets[keep]
    D = np.full((R, width), np.inf)
    D[rows, col] = off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1]
    E = np.full((R, width), -1, np.int64)
    E[rows, col] = keep
    J = np.full((R, width), nb.n, np.int64)  # the tie key: the agent index (pads last)
    J[rows, col] = nb.indices[keep]
    # Each row sorted by distance, then agent index (argpartition would keep an arbitrary
    # entry at a tie on the K-th distance).
    sel = np.lexsort((J, D), axis=1)[:, :K]
    chosen = np.take_along_axis(E, sel, axis=1)
    entry[:, : chosen.shape[1]] = chosen
    return entry, cnt


@njit(cache=True)
def _obs_kernel(indptr, indices, offsets, n, cos_t, sin_t, radii, K, ego, tilde, out):
    """One pass over the CSR neighbour lists of all R = B*n rows, writing obs columns
    [0, 5 + 5K) of ``out`` (R, obs_dim) float32. ``tilde`` (R,): thetã from the state's
    ``Neighbourhood`` (any weights), the one the next step applies. The K nearest others come
    from an insertion into a sorted buffer (nearest first, ties by agent index).
    """
    _obs_rows(0, cos_t.shape[0], indptr, indices, offsets, n, cos_t, sin_t, radii, K, ego,
              tilde, out)


@njit(cache=True, parallel=True)
def _obs_kernel_par(indptr, indices, offsets, n, cos_t, sin_t, radii, K, ego, tilde, out):
    """``_obs_kernel`` with the copies spread over the threads (rows are independent)."""
    for b in prange(cos_t.shape[0] // n):
        _obs_rows(b * n, (b + 1) * n, indptr, indices, offsets, n, cos_t, sin_t, radii, K, ego,
                  tilde, out)


#: The K nearest of more candidates than this (and than 2 K) are sought among those inside
#: a smaller radius first (``_nearest_prefilter``), which holds about PREFILTER_SHARE x K.
PREFILTER_MIN = 16
PREFILTER_SHARE = 1.5


@njit(cache=True, inline="always")
def _nearest_prefilter(hd, hj, ko, K, r2):
    """The candidates (hd squared distances, within r2 as a rule; hj their indices) that can
    hold the K nearest, kept in order, in place: those with hd <= tau = r2 PREFILTER_SHARE
    K / ko, when at least K lie there (each one left out is then farther than K kept ones,
    so the K nearest and their order are the same, for any tau). Returns how many are kept:
    ko when it keeps all (few candidates, or fewer than K inside tau). The selection costs
    about ko^2 compares (the engine's rank count) or ko K (the lists' insertion), this pass
    2 ko: in a flock's core ko is 20 to 60, while the squared distances of agents spread
    evenly over a disc are uniform on [0, r2], so about PREFILTER_SHARE K remain. Used by
    every K-nearest pick: the engine's fused passes and ``_obs_rows``."""
    m = ko
    if ko > max(PREFILTER_MIN, 2 * K):
        tau = r2 * (PREFILTER_SHARE * K / ko)
        inside = 0
        for e in range(ko):  # a count first (SIMD lanes): a failed filter changes nothing
            inside += hd[e] <= tau
        if inside >= K:
            m = 0
            for e in range(ko):  # branch-free; m <= e, so in place
                d = hd[e]
                hd[m] = d
                hj[m] = hj[e]
                m += d <= tau
    held((hd, hj))  # one exit, the arrays released there (``_kernels.held``)
    return m


@njit(cache=True, inline="always")
def _push_nearest(bd, be, bk, m, K, d, e, key):
    """Offer candidate e at squared distance d with tie key ``key`` (its agent index) to the
    K nearest so far (bd, be, bk sorted nearest first, equal distances by key; m filled).
    Returns the new fill m. ``bk`` may be ``be`` where every candidate is its own key."""
    pos = -1
    if m < K:
        pos = m
        m += 1
    elif d < bd[K - 1] or (d == bd[K - 1] and key < bk[K - 1]):
        pos = K - 1
    if pos >= 0:
        while pos > 0 and (bd[pos - 1] > d or (bd[pos - 1] == d and bk[pos - 1] > key)):
            bd[pos] = bd[pos - 1]
            be[pos] = be[pos - 1]
            bk[pos] = bk[pos - 1]
            pos -= 1
        bd[pos] = d
        be[pos] = e
        bk[pos] = key
    held((bd, be, bk))  # one exit, the arrays released there (``_kernels.held``)
    return m


@njit(cache=True, inline="always")
def _to_frame(x, y, ci, si):
    """The vector (x, y) in the frame of the heading (ci, si) = (cos theta_i, sin theta_i):
    rotated by -theta_i (the egocentric observation's offsets and headings)."""
    return x * ci + y * si, y * ci - x * si


@njit(cache=True, inline="always")
def _write_head(out, r, ci, si, tilde_r, deg, inv_n, ego):
    """Columns 0-4 of row r: own heading, thetã (rotated when ego), (deg - 1) / (n - 1)."""
    sn, ct = sin_cos(tilde_r)
    if ego:
        ct, sn = _to_frame(ct, sn, ci, si)
    _write_head_cs(out, r, ci, si, ct, sn)
    _write_degree(out, r, deg, inv_n)


@njit(cache=True, inline="always")
def _write_degree(out, r, deg, inv_n):
    """Column 4 of row r: (deg - 1) / (n - 1), deg = |N_i| with i itself (inv_n = 1 / (n - 1))."""
    out[r, 4] = (deg - 1) * inv_n


@njit(cache=True, inline="always")
def _write_head_cs(out, r, ci, si, ct, sn):
    """Columns 0-3 of row r: own heading (ci, si), thetã's (ct, sn), already rotated."""
    out[r, 0] = ci
    out[r, 1] = si
    out[r, 2] = ct
    out[r, 3] = sn


@njit(cache=True, inline="always")
def _write_slot(out, r, k, dx, dy, cj, sj, ci, si, ego):
    """Slot k of row r: offset (dx, dy) / r_i (clipped to [-1, 1]), heading, mask."""
    c0 = 5 + 5 * k
    if ego:
        dx, dy = _to_frame(dx, dy, ci, si)
        cj, sj = _to_frame(cj, sj, ci, si)
    out[r, c0] = min(max(dx, -1.0), 1.0)
    out[r, c0 + 1] = min(max(dy, -1.0), 1.0)
    out[r, c0 + 2] = cj
    out[r, c0 + 3] = sj
    out[r, c0 + 4] = 1.0


@njit(cache=True, inline="always")
def _zero_slots(out, r, m, K):
    """Empty slots m..K-1 of row r: all zero."""
    for c in range(5 + 5 * m, 5 + 5 * K):
        out[r, c] = 0.0


@njit(cache=True, nogil=True)
def _obs_rows(r0, r1, indptr, indices, offsets, n, cos_t, sin_t, radii, K, ego, tilde, out):
    bd = np.empty(max(K, 1))
    be = np.empty(max(K, 1), np.int64)
    width = 1
    for r in range(r0, r1):
        width = max(width, indptr[r + 1] - indptr[r] + 1)
    hd = np.empty(width)  # a row's candidates: squared distance, list entry
    he = np.empty(width, np.int64)
    inv_n = 1.0 / max(n - 1, 1)
    for r in range(r0, r1):
        base = (r // n) * n
        i = r - base
        m = 0
        if K > 0:
            # The row's others, branch-free (i's own entry is overwritten by the next), then
            # only those that can be among the K nearest (``_nearest_prefilter``).
            ko = 0
            for e in range(indptr[r], indptr[r + 1]):
                hd[ko] = offsets[e, 0] * offsets[e, 0] + offsets[e, 1] * offsets[e, 1]
                he[ko] = e
                ko += indices[e] != i
            ko = _nearest_prefilter(hd, he, ko, K, radii[r] * radii[r])
            for c in range(ko):
                d = hd[c]
                e = he[c]
                j = indices[e]
                # Written out, not through _push_nearest: inlined helper ran this hot loop
                # 4x slower at n = 1000, L = 5 (many candidates per row). Equal distances
                # go by agent index, whatever order the lists hold (dense: index order;
                # cell lists: block order).
                if m < K:
                    pos = m
                    m += 1
                elif d < bd[K - 1] or (d == bd[K - 1] and j < indices[be[K - 1]]):
                    pos = K - 1
                else:
                    continue
                while pos > 0 and (bd[pos - 1] > d
                                   or (bd[pos - 1] == d and indices[be[pos - 1]] > j)):
                    bd[pos] = bd[pos - 1]
                    be[pos] = be[pos - 1]
                    pos -= 1
                bd[pos] = d
                be[pos] = e
        ci = cos_t[r]
        si = sin_t[r]
        _write_head(out, r, ci, si, tilde[r], indptr[r + 1] - indptr[r], inv_n, ego)
        inv = 1.0 / radii[r] if radii[r] > 0 else 0.0
        for k in range(m):
            e = be[k]
            g = base + indices[e]
            _write_slot(out, r, k, offsets[e, 0] * inv, offsets[e, 1] * inv, cos_t[g],
                        sin_t[g], ci, si, ego)
        _zero_slots(out, r, m, K)


def extra_columns(out: np.ndarray, state: VicsekState, cfg: ControlConfig,
                  params: VicsekParams, t: np.ndarray | None) -> None:
    """Write the optional columns after the neighbour slots of ``out`` (B n, obs_dim):
    the position X_i / L (``obs_position``) and the time t / max_steps (``obs_time``)."""
    B, n = state.headings.shape
    R = B * n
    col = 5 + 5 * cfg.K
    if cfg.obs_position:
        p = state.positions.reshape(R, 2) / params.L
        if params.periodic:
            p = np.clip(p, 0.0, 1.0)
        out[:, col: col + 2] = p
        col += 2
    if cfg.obs_time:
        tt = np.zeros(B) if t is None else np.asarray(t, float)
        out[:, col] = np.clip(np.repeat(tt / cfg.max_steps, n), 0.0, 1.0)


def observe(
    state: VicsekState,
    tilde: np.ndarray,
    nb: Neighbors,
    cfg: ControlConfig,
    params: VicsekParams,
    t: np.ndarray | None = None,
    cos_t: np.ndarray | None = None,
    sin_t: np.ndarray | None = None,
    threads: bool | None = None,
) -> np.ndarray:
    """Local observations of all B*n agents: (B, n, obs_dim) float32, layout
    ``observation_layout``. tilde: thetã (B, n) of ``state``; nb: its neighbour lists;
    t: (B,) step counters (for ``obs_time``); cos_t, sin_t: cos and sin of the headings when
    the caller has them. One compiled pass over the lists (no per-agent Python loop);
    ``k_nearest`` is the same selection in plain numpy. ``threads``: the copies on every
    core where ``dynamics.use_threads`` allows (None: serial), bitwise the same."""
    B, n = state.headings.shape
    R = B * n
    if cos_t is None or sin_t is None:
        theta = np.ascontiguousarray(state.headings, float)
        cos_t, sin_t = cos_sin(theta)
    out = np.empty((R, obs_dim(cfg)), np.float32)
    threads = bool(threads) and use_threads(B, R)
    fn = _obs_kernel_par if threads else _obs_kernel
    fn(nb.indptr, nb.indices, np.ascontiguousarray(nb.offsets), n,
                np.ascontiguousarray(cos_t, float).reshape(R),
                np.ascontiguousarray(sin_t, float).reshape(R),
                np.ascontiguousarray(state.radii, float).reshape(R), cfg.K,
                bool(cfg.egocentric), np.ascontiguousarray(tilde, float).reshape(R), out)
    extra_columns(out, state, cfg, params, t)
    return out.reshape(B, n, -1)

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
