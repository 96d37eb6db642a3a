"""The control engine: B copies of the controlled Systems I and II (`model2_new`, `model2`)
with their episode bookkeeping, arrays only. Every front-end (the PettingZoo env, the
Gymnasium form, the SB3 VecEnv, ``agents.rollout`` and ``vicsek evaluate``) steps through it.

    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)),  X_i(t+1) = X_i(t) + v e(theta_i(t+1))
    |u_i(t)| <= eta - delta_i(t),   |b_i(t)| <= delta_i(t),   delta_i(t) in (0, eta]

One step: validate the (B, n, a) actions once (``actions.check_actions``), clip them into
the admissible set, draw b (``uncertainty``), add the Lemma `robust` log-probability, then
``core.dynamics.update`` with the thetã already known for the current state. After the step
the engine computes the new state's ``Neighbourhood`` once (thetã and the neighbour lists)
and serves the observations, rewards and target test from it, so the thetã an agent observes
is bitwise the thetã the next step applies. The cell plan depends on the radii and the box
only, so it is built once per reset. Where the weights are the default ones and the task
reads no lists (probed once: the order, disorder, spread and turn tasks with shared
rewards), one kernel does the update, thetã, the observations and the measures
(``_dense_step_kernel``), each copy on its own path, dense or cell list (``_observe_any``):
no lists are built, and they are built on demand, the same ones, when something asks
(``neighbors``, ``snapshot.nb``). With a fixed delta and uniform b, float actions inside their
box take the fast step: one compiled pass tests them (``actions._inside``: finite and not
clipped), a second makes u, b and u + b (``_fixed_increments``); anything else (NaN, a clip,
other dtypes) takes the general path above, before anything is drawn. Either way the step's
bookkeeping (log-probability sums, phi_sum, reached, first_hit, the end flags) is one
compiled pass (``_advance``). Both are the numpy operations entry by entry: bitwise the same.

Random stream (one ``np.random.Generator``, owned by the caller): ``reset`` draws
``initial_state(params, rng, B)`` exactly as ``VicsekModel.reset`` does (then, with
``start="ordered"``, the headings again); each ``step`` draws only the uncertainty b. So with
u = 0, delta = eta and uniform b the controlled system reproduces ``VicsekModel`` draw for
draw (same seed, same trajectory, bit for bit).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numba
import numpy as np
from numba import njit, prange

from vicsek_env.control.actions import (
    CLIP_TOL,
    _inside,
    action_bounds,
    check_actions,
    clip_actions,
)
from vicsek_env.control.config import ControlConfig
from vicsek_env.control.observations import (
    _nearest_prefilter,
    _push_nearest,
    _to_frame,
    _write_degree,
    _write_head_cs,
    _write_slot,
    _zero_slots,
    extra_columns,
    obs_dim,
    observation_bounds,
    observe,
)
from vicsek_env.control.uncertainty import (
    Adversary,
    Rng,
    check_generator,
    log_prob_agents,
    sample_uncertainty,
    uses_adversary,
)
from vicsek_env.core import kernel_cache
from vicsek_env.core._kernels import (
    MODE_SUM_I,
    MODE_SUM_II,
    _aligned_cols,
    _aligned_slots,
    _arc_split,
    _block_segments,
    _cell_order,
    _grid,
    _max_occupancy,
    _ones_for,
    _permute_into,
    _piece,
    _segment_buffers,
    _sorted_rows,
    _sums_columns,
    _update_copy,
    _update_range,
    all_finite,
    held,
)
from vicsek_env.core._trig import cos_sin, sin_cos, sin_cos_small
from vicsek_env.core.dynamics import (
    Plan,
    VicsekState,
    check_state,
    initial_state,
    neighbourhood,
    step,
    update,
    use_threads,
    wrap_angle,
    wrap_position,
)
from vicsek_env.core.metrics import order_of
from vicsek_env.core.neighbors import Method, Neighbors, check_method
from vicsek_env.core.noise import UniformNoise
from vicsek_env.core.params import DefaultWeights, VicsekParams
from vicsek_env.core.threading_layer import CrowdReading, cores_crowded
from vicsek_env.core.validation import check_int, check_mask, check_nonneg_finite
from vicsek_env.tasks.base import Snapshot

__all__ = ["StepResult", "ControlledVicsek", "controlled_step", "flock_positions"]

TWO_PI = 2.0 * math.pi
#: The action dtypes of the fast step: native float32 and float64 (numba types no other
#: byte order; such arrays take the general path).
_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def controlled_step(
    state: VicsekState,
    u: np.ndarray,
    b: np.ndarray,
    params: VicsekParams,
    tilde: np.ndarray | None = None,
    method: Method = "auto",
) -> tuple[VicsekState, np.ndarray]:
    """theta(t+1) = wrap(thetã(t) + u + b) and the move, through the core.

    Without ``tilde`` this is ``core.dynamics.step(state, u + b, params)``; with ``tilde``
    (thetã(t) of ``state``, from its ``neighbourhood``) only ``update``: bitwise the same.
    Returns (new state, thetã(t)).
    """
    if tilde is None:
        return step(state, u + b, params, method)
    return update(state, tilde, u + b, params), tilde


def flock_positions(params: VicsekParams, radii: np.ndarray, rng: np.random.Generator
                    ) -> np.ndarray:
    """(B, n, 2) positions uniform in a disc of diameter min_i r_i (per copy; radii (B, n))
    around a centre uniform on the params' initial region: every pair is within every
    radius, so G(0) is complete (the ``start="flock"`` positions)."""
    B, n = radii.shape
    centre = rng.uniform(0.0, params.initial_region, size=(B, 1, 2))
    R = 0.5 * radii.min(axis=1)[:, None]                       # (B, 1)
    rho = R * np.sqrt(rng.uniform(0.0, 1.0, size=(B, n)))      # uniform in the disc
    ang = rng.uniform(-math.pi, math.pi, size=(B, n))
    pos = centre + np.stack((rho * np.cos(ang), rho * np.sin(ang)), axis=-1)
    return wrap_position(pos, params.L) if params.periodic else pos


@dataclass
class StepResult:
    """What one batched step returns. B copies, n agents."""

    obs: np.ndarray | None     # (B, n, obs_dim) float32, of the new state (None: not observed)
    rewards: np.ndarray | None  # (B, n) float64 (None: not observed)
    in_target: np.ndarray      # (B,) bool
    terminated: np.ndarray     # (B,) bool: terminate_on_target and in_target
    truncated: np.ndarray      # (B,) bool: t == max_steps and not terminated
    phi: np.ndarray            # (B,)
    d_theta: np.ndarray        # (B,)
    clipped: np.ndarray        # (B, n) bool, this step
    log_prob: np.ndarray       # (B,) this step's log path-probability bound
    u: np.ndarray = field(repr=False, default=None)      # (B, n) applied control
    delta: np.ndarray = field(repr=False, default=None)  # (B, n) applied width
    b: np.ndarray = field(repr=False, default=None)      # (B, n) drawn uncertainty
    reached: np.ndarray = field(repr=False, default=None)    # (B,) bool: hit at some t <= now
    first_hit: np.ndarray = field(repr=False, default=None)  # (B,) int64: first such t, or -1


@njit(cache=True, inline="always")
def _measure_copy(b, theta, cos_t, sin_t, phi, d_theta, max_abs, buf):
    """Copy b of ``_measures_kernel``: phi, d_theta, max |theta| into phi[b], ..."""
    _measures_of(b, theta[b], cos_t[b], sin_t[b], phi, d_theta, max_abs, buf, 1)


@njit(cache=True)
def _measures_kernel(theta, cos_t, sin_t, phi, d_theta, max_abs):
    """Per copy of (B, n) headings: phi, d_theta (as ``metrics.covering_arc``, bitwise, by
    buckets: no sort), max |theta|."""
    buf = np.empty(2 * theta.shape[1])
    for b in range(theta.shape[0]):
        _measure_copy(b, theta, cos_t, sin_t, phi, d_theta, max_abs, buf)


@njit(cache=True, parallel=True)
def _measures_kernel_par(theta, cos_t, sin_t, phi, d_theta, max_abs):
    """``_measures_kernel`` with the copies spread over the threads (bitwise the same)."""
    for b in prange(theta.shape[0]):
        _measure_copy(b, theta, cos_t, sin_t, phi, d_theta, max_abs,
                      np.empty(2 * theta.shape[1]))


@njit(cache=True)
def _fixed_increments(a, m, scaled, U, neg_delta, two_delta, u, b, inc):
    """u, b and inc = u + b (each (B, n)) from actions a (B, n, 1) inside
    their box (``_inside``), the fixed delta and uniform draws U (B, n): u = a m
    (``scaled``: normalised actions) or a, b = -delta + 2 delta U. ``_controls``' and the
    uniform draw's numpy operations on each entry, in their order, so bitwise theirs (no
    fast-math: nothing is contracted)."""
    B, n = U.shape
    for k in range(B):
        for i in range(n):
            x = np.float64(a[k, i, 0])
            ui = x * m if scaled else x
            bi = neg_delta[k, i] + two_delta[k, i] * U[k, i]
            u[k, i] = ui
            b[k, i] = bi
            inc[k, i] = ui + bi


@njit(cache=True, inline="always")
def _record_hit(b, hit, reached, first_hit, t):
    """Copy b's target test into its success bookkeeping: reached, and first_hit = t where
    it is hit for the first time in the episode."""
    if hit[b] and not reached[b]:
        reached[b] = True
        first_hit[b] = t[b]
    held((hit, reached, first_hit, t))  # released after the branch (``held``)


@njit(cache=True)
def _record_hits(hit, which, reached, first_hit, t):
    """``_record_hit`` of the copies where which (B,) is true (a reset's)."""
    for b in range(hit.shape[0]):
        if which[b]:
            _record_hit(b, hit, reached, first_hit, t)


@njit(cache=True)
def _advance(hit, lp, lp_agents, phi, d_theta, max_steps, terminate, t, log_prob,
             log_prob_agents, phi_sum, reached, first_hit, phi_out, d_theta_out, term_out,
             trunc_out, reached_out, first_out):
    """A step's bookkeeping once its new state is known (hit (B,): its target test, phi and
    d_theta (B,) its measures, lp (B,) and lp_agents (B, n) this step's log-probability
    bounds, t (B,) the new time), in one compiled pass, in place: log_prob += lp,
    log_prob_agents += lp_agents, phi_sum += phi, the test recorded (``_record_hit``); and the
    step's own outputs into new arrays for the caller (``*_out``: phi, d_theta, terminated,
    truncated, reached, first_hit). numpy's additions, one per entry: bitwise theirs."""
    B, n = lp_agents.shape
    for b in range(B):
        log_prob[b] += lp[b]
        for i in range(n):
            log_prob_agents[b, i] += lp_agents[b, i]
        phi_sum[b] += phi[b]
        _record_hit(b, hit, reached, first_hit, t)
        term = terminate and hit[b]
        term_out[b] = term
        trunc_out[b] = t[b] >= max_steps and not term
        reached_out[b] = reached[b]
        phi_out[b] = phi[b]
        d_theta_out[b] = d_theta[b]
        first_out[b] = first_hit[b]


@njit(cache=True, inline="always")
def _fill_copy(b, P, TH, w4):
    """Copy b of a state into the scratch w4 (4, n): x, y, cos theta, sin theta."""
    for i in range(TH.shape[1]):
        w4[0, i] = P[b, i, 0]
        w4[1, i] = P[b, i, 1]
        w4[3, i], w4[2, i] = sin_cos(TH[b, i])


@njit(cache=True, inline="always")
def _min_image_sel(d, L, half):
    """``_kernels._min_image`` as two selects: bitwise the same value (d - L * 1.0 is d - L,
    d - L * -1.0 is d + L, d - L * 0.0 is d), and a form LLVM turns into SIMD blends."""
    d = d - L if d > half else d
    return d + L if d < -half else d


@njit(cache=True, inline="always")
def _sq_dists(xs, ys, xi, yi, L, half, periodic, D):
    """D[0, j], D[1, j] = X_j - X_i (minimal image) and D[2, j] its squared length, for
    every j: the displacement and distance of ``_visit_dense``, bitwise, in a loop with no
    carried sum, so it runs in SIMD lanes."""
    if periodic:
        for j in range(xs.shape[0]):
            dx = _min_image_sel(xs[j] - xi, L, half)
            dy = _min_image_sel(ys[j] - yi, L, half)
            D[0, j] = dx
            D[1, j] = dy
            D[2, j] = dx * dx + dy * dy
    else:
        for j in range(xs.shape[0]):
            dx = xs[j] - xi
            dy = ys[j] - yi
            D[0, j] = dx
            D[1, j] = dy
            D[2, j] = dx * dx + dy * dy
    held((xs, ys, D))  # the arrays released after both loops (``_kernels.held``)


@njit(cache=True, inline="always")
def _rank_of(hd, ko, e):
    """(#{f: hd[f] < hd[e]}, #{f: hd[f] == hd[e]}) over the ko candidates: two counts in
    one loop with no branch (it runs in SIMD lanes)."""
    de = hd[e]
    lo = 0
    eq = 0
    for f in range(ko):
        lo += hd[f] < de
        eq += hd[f] == de
    return lo, eq


@njit(cache=True, inline="always")
def _tie_key(hj, qi, order, e, by_index):
    """Candidate e's tie key, its agent index: hj[e] itself when ``by_index`` (the dense
    path's candidates are agent indices), else order[qi[hj[e]]] (the cell list's are
    positions in the 3 x 3 block, qi their slots, order the slots' agents)."""
    return hj[e] if by_index else order[qi[hj[e]]]


@njit(cache=True, inline="always")
def _lower_ties(hd, hj, qi, order, ko, e, by_index):
    """How many of the ko candidates lie at candidate e's distance with a lower tie key
    (``_tie_key``); exact ties are rare. (Inlined, as the insertion: as calls from the
    pick, the cell pass ran 0.93x to 1.02x of the twin picks they replace, inlined 1.00x
    to 1.07x.)"""
    de = hd[e]
    ke = _tie_key(hj, qi, order, e, by_index)
    lower = 0
    for f in range(ko):
        lower += (hd[f] == de) & (_tie_key(hj, qi, order, f, by_index) < ke)
    return lower


@njit(cache=True, inline="always")
def _insert_nearest(hd, hj, qi, order, ko, K, bd, be, bk, by_index):
    """The insertion of ``_k_nearest`` (many candidates), the keys (``_tie_key``) in bk."""
    m = 0
    for e in range(ko):
        m = _push_nearest(bd, be, bk, m, K, hd[e], hj[e], _tie_key(hj, qi, order, e, by_index))
    return m


@njit(cache=True, inline="always")
def _k_nearest(hd, hj, qi, order, ko, K, bd, be, bk, by_index):
    """The K nearest of the ko candidates (hd squared distances, hj the candidates) into
    bd, be, nearest first, equal distances by agent index (``_tie_key``): the first K of a
    stable sort by (distance, agent index), what ``observations._obs_rows`` picks from the
    lists. Returns the number kept. The dense path passes its agent indices as hj with
    ``by_index`` (qi, order unused, bk = be: every candidate is its own key); the cell list
    its block positions (and the block's slots qi, the slots' agents order).

    Few candidates: each one's rank counted (the lower keys at its distance added where
    there is a tie, ``_lower_ties``) and the candidate written to slot min(rank, K), slot
    K a discard (bd, be hold K + 1: no branch on the rank, which a flock's data leaves
    unpredictable); many: the insertion (``_insert_nearest``)."""
    if ko <= 32:
        for e in range(ko):
            rank, eq = _rank_of(hd, ko, e)
            if eq > 1:  # an exact tie: rare
                rank += _lower_ties(hd, hj, qi, order, ko, e, by_index)
            slot = rank if rank < K else K
            bd[slot] = hd[e]
            be[slot] = hj[e]
        m = min(ko, K)
    else:
        m = _insert_nearest(hd, hj, qi, order, ko, K, bd, be, bk, by_index)
    held((hd, hj, qi, order, bd, be, bk))  # one exit, the arrays released there (``held``)
    return m


@njit(cache=True, inline="always")
def _measures_of(b, ts, cs, ss, phi, d_theta, max_abs, buf, pieces):
    """phi, d_theta, max |theta| of copy b (its (n,) headings, cosines, sines) into phi[b],
    d_theta[b], max_abs[b]; d_theta's passes in ``pieces`` pieces (``_kernels._arc_split``:
    ``_arc`` itself for one piece or few headings)."""
    mx = 0.0
    for i in range(ts.shape[0]):
        mx = max(mx, abs(ts[i]))
    phi[b] = order_of(cs, ss)
    max_abs[b] = mx
    d_theta[b] = _arc_split(ts, buf, pieces)


@njit(cache=True, inline="always")
def _head_cols(a, cs, ss, ego, ct, st):
    """cos and sin of every agent's thetã a (n,), in its own frame (heading cs, ss) when
    ego, into ct, st: the values ``_write_head`` computes, bitwise, in a loop with no call
    (SIMD lanes; thetã is in [-pi, pi]: ``sin_cos_small``). With thetã itself from
    ``_kernels._aligned_cols`` or ``_aligned_row`` (lanes too), this replaces one scalar
    atan2 and sin/cos per agent inside its pass."""
    for i in range(a.shape[0]):
        sn, c = sin_cos_small(a[i])
        if ego:
            c, sn = _to_frame(c, sn, cs[i], ss[i])
        ct[i] = c
        st[i] = sn


@njit(cache=True, inline="always")
def _observe_copy(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, phi, d_theta,
                  max_abs, w4, D, hj, hd, bd, be, buf, hv):
    """Copy b of ``_dense_kernel`` from its filled scratch w4. Scratch: D (3, n), hj, hd
    (n + 1,), bd, be (K,), buf (2 n), hv (5, n). Every agent's rows (``_observe_rows``),
    then the measures."""
    _observe_rows(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, w4, D, hj, hd, bd,
                  be, hv, 0, TH.shape[1])
    _measures_of(b, TH[b], w4[2], w4[3], phi, d_theta, max_abs, buf, 1)


@njit(cache=True)
def _observe_rows_piece(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, w4, hv, lo,
                        hi):
    """``_observe_rows`` of agents lo <= i < hi with scratch of its own: one piece of
    ``_dense_step_kernel_intra`` (a function of its own, not inlined into the ``prange``
    body, as ``_kernels._sums_columns``)."""
    n = TH.shape[1]
    _observe_rows(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, w4, np.empty((3, n)),
                  np.empty(n + 1, np.int64), np.empty(n + 1), np.empty(K + 1),
                  np.empty(K + 1, np.int64), hv, lo, hi)


@njit(cache=True, inline="always")
def _observe_rows(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, w4, D, hj, hd, bd,
                  be, hv, lo, hi):
    """The obs rows and thetã of agents lo <= i < hi of copy b (dense pass, from the filled
    scratch w4). Per agent its sums (into hv[0], hv[1]), degree and K nearest (the slots);
    then thetã and the head columns of those agents at once (``_aligned_cols``,
    ``_head_cols``). Each agent's values are its own, so any split of range(n) gives the
    same bits."""
    n = TH.shape[1]
    half = 0.5 * L
    xs, ys, cs, ss = w4[0], w4[1], w4[2], w4[3]
    ts = TH[b]
    inv_n = 1.0 / max(n - 1, 1)
    for i in range(lo, hi):
        xi = xs[i]
        yi = ys[i]
        r2 = R[b, i] * R[b, i]
        _sq_dists(xs, ys, xi, yi, L, half, periodic, D)
        D2 = D[2]
        # The other agents inside r_i, in index order (branch-free: a rejected j is
        # overwritten by the next); i itself (distance 0) always is one.
        ko = 0
        for j in range(i):
            hj[ko] = j
            ko += D2[j] <= r2
        kb = ko
        for j in range(i + 1, n):
            hj[ko] = j
            ko += D2[j] <= r2
        for e in range(ko):
            hd[e] = D2[hj[e]]
        # The sums of ``_kernels._visit_dense`` over every j with weights 0 or 1 in index
        # order, taken over the neighbours only: bitwise the same, since adding a zero
        # product leaves a sum unchanged (a round-to-nearest sum started at +0.0 is never
        # -0.0) and the headings are finite.
        if system_one:
            sc = 0.0
            sn = 0.0
            for e in range(kb):
                j = hj[e]
                sc += cs[j]
                sn += ss[j]
            sc += cs[i]
            sn += ss[i]
            for e in range(kb, ko):
                j = hj[e]
                sc += cs[j]
                sn += ss[j]
            hv[0, i] = sn
            hv[1, i] = sc
        else:
            st = 0.0
            cnt = 0.0
            for e in range(kb):
                st += ts[hj[e]]
                cnt += 1.0
            st += ts[i]
            cnt += 1.0
            for e in range(kb, ko):
                st += ts[hj[e]]
                cnt += 1.0
            hv[0, i] = st
            hv[1, i] = cnt
        # The K nearest others, as ``observations._obs_rows`` picks them from the lists;
        # the candidates are agent indices, their own tie keys.
        m = _k_nearest(hd, hj, hj, hj, _nearest_prefilter(hd, hj, ko, K, r2), K, bd, be, be,
                       True)
        r = b * n + i
        ci = cs[i]
        si = ss[i]
        _write_degree(obs, r, ko + 1, inv_n)
        inv = 1.0 / R[b, i] if R[b, i] > 0 else 0.0
        for k in range(m):
            j = be[k]
            _write_slot(obs, r, k, D[0, j] * inv, D[1, j] * inv, cs[j], ss[j], ci, si, ego)
        _zero_slots(obs, r, m, K)
    _aligned_cols(hv[0, lo:hi], hv[1, lo:hi], system_one, hv[2, lo:hi])
    _head_cols(hv[2, lo:hi], cs[lo:hi], ss[lo:hi], ego, hv[3, lo:hi], hv[4, lo:hi])
    for i in range(lo, hi):
        tilde[b, i] = hv[2, i]
        _write_head_cs(obs, b * n + i, cs[i], ss[i], hv[3, i], hv[4, i])


@njit(cache=True)
def _cells_observe(b, TH, R, L, periodic, system_one, max_cells_per_axis, K, ego, obs,
                   tilde, phi, d_theta, max_abs, w4, buf):
    """Copy b on the cell list, from its filled scratch w4: thetã, obs rows and measures as
    ``_observe_copy``, with no neighbour lists (``_cells_observe_run`` in one piece)."""
    _cells_observe_run(b, TH, R, L, periodic, system_one, max_cells_per_axis, K, ego, obs,
                       tilde, phi, d_theta, max_abs, w4, buf, 1)


@njit(cache=True, inline="always")
def _cells_observe_run(b, TH, R, L, periodic, system_one, max_cells_per_axis, K, ego, obs,
                       tilde, phi, d_theta, max_abs, w4, buf, pieces):
    """``_cells_observe`` with its stages in ``pieces`` pieces (``prange``: threads in
    ``_dense_step_kernel_intra``, one piece in turn in the serial kernels). thetã from the
    core's block sums (``_kernels._sums_columns``: bitwise ``neighbourhood``'s), then the
    rows of the same columns (``_observe_columns``). The grid, the counting sort and phi
    stay serial; no value carries across agents otherwise, so the result is bitwise the
    same for any number of pieces and threads."""
    n = TH.shape[1]
    X, Y, C, S = w4[0], w4[1], w4[2], w4[3]
    Tb = TH[b]
    Rb = R[b]
    x0, y0, h, mx, my = _grid(X, Y, Rb, L, periodic, max_cells_per_axis)
    order, start = _cell_order(X, Y, x0, y0, h, mx, my)
    xs, ys, rs, cs, ss, ts = _sorted_rows(n)
    for k in prange(pieces):
        lo, hi = _piece(k, pieces, n)
        _permute_into(order[lo:hi], X, Y, Rb, C, S, Tb, xs[lo:hi], ys[lo:hi], rs[lo:hi],
                      cs[lo:hi], ss[lo:hi], ts[lo:hi])
    mode = MODE_SUM_I if system_one else MODE_SUM_II
    ones = _ones_for(mode, n)
    out = np.empty((n, 4))
    hv = np.empty((3, n))  # thetã and the head columns in sorted order (``_head_cols``)
    # A 3 x 3 block holds at most nine cells' agents: each piece's block scratch.
    room = min(n, 9 * _max_occupancy(start, 0, mx * my)) + 1
    cols = min(pieces, mx)
    for k in prange(cols):
        cx0, cx1 = _piece(k, cols, mx)
        _sums_columns(xs, ys, cs, ss, ts, rs, start, mx, my, L, periodic, mode, out, ones,
                      cx0, cx1)
        _observe_columns(b, order, start, mx, my, L, periodic, system_one, K, ego, obs,
                         tilde, xs, ys, rs, cs, ss, out, hv, buf, C, S, Rb, room, cx0, cx1)
    _measures_of(b, Tb, C, S, phi, d_theta, max_abs, buf, pieces)


@njit(cache=True)
def _observe_columns(b, order, start, mx, my, L, periodic, system_one, K, ego, obs, tilde,
                     xs, ys, rs, cs, ss, out, hv, buf, C, S, Rb, room, cx0, cx1):
    """The obs rows and thetã of the agents in cell columns cx0 <= cx < cx1 (slots
    start[cx0 my] to start[cx1 my] of the sorted xs, ...; their sums in out): thetã from
    the sums, then per cell its 3 x 3 block gathered once, and per agent its squared
    distances to all of it (a loop with no carried value: SIMD lanes), its neighbours picked
    out in block order (the order the lists hold, ``_kernels._scan_sorted``) and their K
    nearest by ``_k_nearest`` (ties by agent index): the K the list path picks,
    with the offsets the lists hold, bitwise. Scratch of its own (``room`` >= a block's
    agents + 1); a function of its own, not inlined, as ``_kernels._sums_columns``."""
    p0 = start[cx0 * my]
    p1 = start[cx1 * my]
    n = xs.shape[0]
    _aligned_slots(out, system_one, order, hv[0], buf, tilde[b], p0, p1)
    _head_cols(hv[0, p0:p1], cs[p0:p1], ss[p0:p1], ego, hv[1, p0:p1], hv[2, p0:p1])
    qx = np.empty(room)
    qy = np.empty(room)
    qsx = np.empty(room)
    qsy = np.empty(room)
    qi = np.empty(room, np.int64)
    dd = np.empty(room)
    cd = np.empty(room)
    cj = np.empty(room, np.int64)
    bd = np.empty(K + 1)  # the K nearest and a discard slot (``_k_nearest``)
    be = np.empty(K + 1, np.int64)
    bk = np.empty(K + 1, np.int64)
    seg_lo, seg_hi, seg_sx, seg_sy = _segment_buffers()
    inv_n = 1.0 / max(n - 1, 1)
    for gx in range(cx0, cx1):
        for gy in range(my):
            c0 = gx * my + gy
            if start[c0] == start[c0 + 1]:
                continue
            nseg = _block_segments(start, gx, gy, mx, my, periodic, L, seg_lo, seg_hi, seg_sx,
                                   seg_sy)
            nq = 0
            for g in range(nseg):
                for q in range(seg_lo[g], seg_hi[g]):
                    qx[nq] = xs[q]
                    qy[nq] = ys[q]
                    qsx[nq] = seg_sx[g]
                    qsy[nq] = seg_sy[g]
                    qi[nq] = q
                    nq += 1
            for p in range(start[c0], start[c0 + 1]):
                xi = xs[p]
                yi = ys[p]
                r2 = rs[p] * rs[p]
                for c in range(nq):
                    dx = (qx[c] - xi) - qsx[c]
                    dy = (qy[c] - yi) - qsy[c]
                    dd[c] = dx * dx + dy * dy
                # The other agents inside r_i (branch-free: a rejected one is overwritten).
                ko = 0
                for c in range(nq):
                    cj[ko] = c
                    ko += (dd[c] <= r2) & (qi[c] != p)
                for e in range(ko):
                    cd[e] = dd[cj[e]]
                i = order[p]
                m = (_k_nearest(cd, cj, qi, order, _nearest_prefilter(cd, cj, ko, K, r2), K,
                                bd, be, bk, False)
                     if K > 0 else 0)
                r = b * n + i
                ci = C[i]
                si = S[i]
                _write_head_cs(obs, r, ci, si, hv[1, p], hv[2, p])
                _write_degree(obs, r, ko + 1, inv_n)
                inv = 1.0 / Rb[i] if Rb[i] > 0 else 0.0
                for k in range(m):
                    c = be[k]
                    dx = (qx[c] - xi) - qsx[c]  # the distance pass's offset, bitwise
                    dy = (qy[c] - yi) - qsy[c]
                    j = order[qi[c]]
                    _write_slot(obs, r, k, dx * inv, dy * inv, C[j], S[j], ci, si, ego)
                _zero_slots(obs, r, m, K)


@njit(cache=True, inline="always")
def _copy_buffers(n, K):
    """The scratch of one copy's pass: the agents' (x, y, cos, sin) rows, the displacements
    and squared distances of a row, the candidate neighbours (index, squared distance), the
    K nearest (distance, index) and ``_k_nearest``'s discard slot (K + 1), the arc
    buffer, the move's flags, the agents' sums, thetã and head columns (``_observe_copy``)."""
    return (np.empty((4, n)), np.empty((3, n)), np.empty(n + 1, np.int64), np.empty(n + 1),
            np.empty(K + 1), np.empty(K + 1, np.int64), np.empty(2 * n),
            np.empty(n, np.bool_), np.empty((5, n)))


#: The most runs of copies a ``prange`` twin splits its B copies into (``_par_chunks``).
PAR_RUNS = 16


@njit(cache=True, inline="always")
def _par_chunks(B):
    """How many runs of copies a ``prange`` twin splits B copies into: at most ``PAR_RUNS``,
    so the scratch (``_copy_buffers``, nine arrays) is allocated once per run, not once per
    copy, while there are still runs enough for work stealing to move some off a starved
    thread. (A constant: reading the thread count in the kernel would stop its caching.)"""
    return max(1, min(B, PAR_RUNS))


@njit(cache=True, inline="always")
def _observe_any(b, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, K, ego,
                 obs, tilde, phi, d_theta, max_abs, w4, D, hj, hd, bd, be, buf, hv):
    """Copy b on its own path (``use_cells[b]``): ``_cells_observe`` or ``_observe_copy``."""
    if use_cells[b]:
        _cells_observe(b, TH, R, L, periodic, system_one, max_cells_per_axis, K, ego, obs,
                       tilde, phi, d_theta, max_abs, w4, buf)
    else:
        _observe_copy(b, TH, R, L, periodic, system_one, K, ego, obs, tilde, phi, d_theta,
                      max_abs, w4, D, hj, hd, bd, be, buf, hv)


@njit(cache=True, inline="always")
def _rows(obs):
    """obs (B, n, obs_dim) as its (B n, obs_dim) rows, the form the copies write (a view)."""
    return obs.reshape(obs.shape[0] * obs.shape[1], obs.shape[2])


@njit(cache=True)
def _dense_kernel(P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, K, ego,
                  obs, tilde, phi, d_theta, max_abs):
    """A state's neighbourhood, observations and measures in one pass per copy, for batches
    with default weights (each copy on its own path, dense or cell list): thetã (B, n)
    bitwise ``dynamics.neighbourhood``'s, obs (B, n, obs_dim) columns [0, 5 + 5K) bitwise
    ``observe``'s from the lists, phi, d_theta, max |theta| (B,) bitwise
    ``_measures_kernel``'s. No neighbour lists are built."""
    n = TH.shape[1]
    obs = _rows(obs)
    w4, D, hj, hd, bd, be, buf, bad, hv = _copy_buffers(n, K)
    for b in range(TH.shape[0]):
        _fill_copy(b, P, TH, w4)
        _observe_any(b, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, K, ego,
                     obs, tilde, phi, d_theta, max_abs, w4, D, hj, hd, bd, be, buf, hv)


@njit(cache=True, parallel=True)
def _dense_kernel_par(P, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, K,
                      ego, obs, tilde, phi, d_theta, max_abs):
    """``_dense_kernel`` with the copies spread over the threads (bitwise the same), in
    ``_par_chunks`` runs of copies that share one scratch."""
    B, n = TH.shape
    obs = _rows(obs)
    m = _par_chunks(B)
    for c in prange(m):
        w4, D, hj, hd, bd, be, buf, bad, hv = _copy_buffers(n, K)
        for b in range(c * B // m, (c + 1) * B // m):
            _fill_copy(b, P, TH, w4)
            _observe_any(b, TH, R, L, periodic, system_one, use_cells, max_cells_per_axis, K,
                         ego, obs, tilde, phi, d_theta, max_abs, w4, D, hj, hd, bd, be, buf,
                         hv)


@njit(cache=True)
def _dense_step_kernel(P, TILDE, INC, v, R, L, periodic, system_one, use_cells,
                       max_cells_per_axis, K, ego, P2, TH2, obs, tilde, phi, d_theta, max_abs):
    """``_kernels.update_state`` (into P2, TH2) then ``_dense_kernel`` of the new state, in
    one pass per copy. Returns False, having changed nothing the caller keeps, when an
    increment is not finite."""
    if not all_finite(INC):
        return False
    n = TILDE.shape[1]
    obs = _rows(obs)
    w4, D, hj, hd, bd, be, buf, bad, hv = _copy_buffers(n, K)
    for b in range(TILDE.shape[0]):
        _update_copy(b, P, TILDE, INC, v, L, periodic, P2, TH2, w4, bad)
        _observe_any(b, TH2, R, L, periodic, system_one, use_cells, max_cells_per_axis, K,
                     ego, obs, tilde, phi, d_theta, max_abs, w4, D, hj, hd, bd, be, buf, hv)
    return True


@njit(cache=True, parallel=True)
def _dense_step_kernel_par(P, TILDE, INC, v, R, L, periodic, system_one, use_cells,
                           max_cells_per_axis, K, ego, P2, TH2, obs, tilde, phi, d_theta,
                           max_abs):
    """``_dense_step_kernel`` with the copies spread over the threads (bitwise the same)."""
    if not all_finite(INC):
        return False
    B, n = TILDE.shape
    obs = _rows(obs)
    m = _par_chunks(B)
    for c in prange(m):
        w4, D, hj, hd, bd, be, buf, bad, hv = _copy_buffers(n, K)
        for b in range(c * B // m, (c + 1) * B // m):
            _update_copy(b, P, TILDE, INC, v, L, periodic, P2, TH2, w4, bad)
            _observe_any(b, TH2, R, L, periodic, system_one, use_cells, max_cells_per_axis,
                         K, ego, obs, tilde, phi, d_theta, max_abs, w4, D, hj, hd, bd, be,
                         buf, hv)
    return True


@njit(cache=True, parallel=True)
def _dense_step_kernel_intra(P, TILDE, INC, v, R, L, periodic, system_one, use_cells,
                             max_cells_per_axis, K, ego, P2, TH2, obs, tilde, phi, d_theta,
                             max_abs, pieces):
    """``_dense_step_kernel`` with each copy's stages in ``pieces`` pieces on every core,
    the copies in turn (for fewer copies than threads): the move by ranges of agents, then
    the cell list's stages (``_cells_observe_run``) or the dense rows by ranges of agents
    (``_observe_rows_piece``). Bitwise ``_dense_step_kernel``. (``pieces`` is an argument,
    as in ``_kernels._run_copy_cells_par``.)"""
    if not all_finite(INC):
        return False
    B, n = TILDE.shape
    obs = _rows(obs)
    w4 = np.empty((4, n))
    buf = np.empty(2 * n)
    bad = np.empty(n, np.bool_)
    hv = np.empty((5, n))
    for b in range(B):
        for k in prange(pieces):
            lo, hi = _piece(k, pieces, n)
            _update_range(b, P, TILDE, INC, v, L, periodic, P2, TH2, w4, bad, lo, hi)
        if use_cells[b]:
            _cells_observe_run(b, TH2, R, L, periodic, system_one, max_cells_per_axis, K, ego,
                               obs, tilde, phi, d_theta, max_abs, w4, buf, pieces)
        else:
            for k in prange(pieces):
                lo, hi = _piece(k, pieces, n)
                _observe_rows_piece(b, TH2, R, L, periodic, system_one, K, ego, obs, tilde,
                                    w4, hv, lo, hi)
            _measures_of(b, TH2[b], w4[2], w4[3], phi, d_theta, max_abs, buf, pieces)
    return True


class _ListsHit(Exception):
    """Raised by ``_ListsProbe.nb``: the probed task function reads the neighbour lists."""


class _ListsProbe(Snapshot):
    """A dummy snapshot whose neighbour lists raise ``_ListsHit`` (``_needs_lists``)."""

    @property
    def nb(self) -> Neighbors:
        raise _ListsHit


def _lists_of(state: VicsekState, params: VicsekParams, plan: Plan, method: Method
              ) -> Neighbors:
    """The neighbour lists of ``state`` as a recording step builds them (module level, so a
    snapshot that holds it pickles)."""
    return neighbourhood(state, params, plan, lists=True, method=method).lists


class ThreadChoice:
    """Serial or threaded kernels for one engine's steps.

    Every form gives bitwise the same results, so the choice changes only the speed. A
    threaded step runs the copies over the threads when there are at least as many copies as
    threads (``use_threads``), and otherwise each copy's stages in ``SPLIT_PIECES`` pieces
    (``_dense_step_kernel_intra``, the fused step of copies of at least ``SPLIT_MIN_N``
    agents). Short parallel regions (the env's step is a few of ~0.1 ms) gain on a quiet
    machine but lose several times over when another process holds a core (a worker waits
    for its time slice).

    ``mode``:

    - None (the default): the copies serial; a copy split over the cores when there are
      fewer copies than threads, each of at least ``SPLIT_MIN_N`` agents, and other jobs do
      not hold the cores (``crowded(threads)``, ``cores_crowded``, read again after
      ``threading_layer.CROWD_CHECK_S`` seconds, ``CrowdReading``): so a one-copy env of 1000 agents uses every core, and
      never waits for a core another job holds for longer than that.
    - False: serial.
    - True: threaded whenever a threaded form applies.
    - "auto": the faster of serial and threaded so far runs, and now and then the other is
      timed again (a probe). A probe that loses doubles the wait before the next one (up to
      ``MAX_WAIT`` steps), one that wins resets it to ``PROBE``. Each keeps an exponential
      average of its step time (its first time dropped: it includes the pool's start). A
      threaded trial (the first threaded steps, or a threaded probe while serial leads) is
      not paid while ``crowded(threads)`` says other jobs hold the cores it needs (read once
      per trial): it counts as a lost probe, and the steps run serial until the next one.
      On a quiet 2-core machine ~1.6x at B = 64, n = 40; under load it stays serial.
    """

    PROBE = 16
    MAX_WAIT = 4096

    #: Agents per copy from which a step of fewer copies than threads splits each copy.
    #: Measured on 2 cores, the PettingZoo step against serial: about 1.0 at n = 1000 (the
    #: kernel alone 1.65x, but between steps the dict work lets the workers fall asleep,
    #: and the first of the three parallel regions per step wakes them), 1.2 at 2000 and
    #: at 1e4.
    SPLIT_MIN_N = 2000
    #: Pieces of each split stage: a constant, so the schedule alone depends on the threads.
    SPLIT_PIECES = 16

    def __init__(self, B: int, n: int, mode: bool | str | None = None,
                 crowded: Callable[[int], bool] = cores_crowded) -> None:
        self.B, self.n = B, n
        self.mode = mode
        self.crowded = crowded
        self.reading = CrowdReading()  # the default mode's reading of ``crowded``
        self.split = False  # the last pick's threaded form: each copy split
        self.avg = [None, None]
        self.seen = [0, 0]
        self.k = 0
        self.wait = self.PROBE
        self.next_probe = self.PROBE
        self.hold = 0  # no threaded step before step ``hold`` (a trial deferred by load)
        self.probing = False

    def pick(self) -> bool:
        """Whether this step runs threaded; ``split`` then says in which form (each copy
        split, or the copies over the threads)."""
        mode = self.mode
        self.split = False
        if mode is False:
            return False
        # The size first: the thread count is a call into numba.
        split = self.n >= self.SPLIT_MIN_N and self.B < numba.get_num_threads()
        if mode is None:
            if not split:
                return False
            self.split = not self.reading(numba.get_num_threads(), self.crowded)
            return self.split
        if not (split or use_threads(self.B, self.B * self.n)):
            return False
        self.split = split
        if mode is True:
            return True
        self.k += 1
        if self.k < self.hold:
            return False
        serial, threaded = self.avg
        if threaded is None or serial is None:
            choice = trial = threaded is None  # each twice: its first time is dropped
        else:
            best = threaded < serial
            self.probing = self.k >= self.next_probe
            choice = (not best) if self.probing else best
            trial = choice and self.probing
        if trial and self.crowded(numba.get_num_threads()):
            self.probing = False
            self.wait = min(2 * self.wait, self.MAX_WAIT)
            self.hold = self.next_probe = self.k + self.wait
            return False
        return choice

    def record(self, threaded: bool, seconds: float) -> None:
        self.seen[threaded] += 1
        if self.seen[threaded] == 1:
            return
        old = self.avg[threaded]
        self.avg[threaded] = seconds if old is None else 0.5 * old + 0.5 * seconds
        if self.probing:
            other = self.avg[not threaded]
            won = other is not None and seconds < other
            self.wait = self.PROBE if won else min(2 * self.wait, self.MAX_WAIT)
            self.next_probe = self.k + self.wait
            self.probing = False


class ControlledVicsek:
    """B copies of the controlled system with their episode bookkeeping, arrays only.

    Arguments: ``params``, ``config`` (resolved here against params), ``batch`` (B),
    ``method`` (neighbour search), ``adversary`` (the function of the "adversary"
    uncertainty mode), ``observe`` (False: no observations and rewards, for rollouts of
    baselines that read the state), ``clip_tol`` (how far outside its bound an action
    component may lie before it counts as clipped; default CLIP_TOL * eta) and ``threads``
    (the step's kernels on every core: None, the default, splits a large copy when there
    are fewer copies than threads and the cores are free; False, True or "auto", see
    ``ThreadChoice``; the results are bitwise the same).

    Attributes after ``reset``: state (VicsekState), aligned (thetã of state, (B, n)),
    neighbors (its Neighbors, built on first use when the step needed none; None when not
    observed), t (B,) int, clip_counts (B, n)
    int64 (episode totals), log_prob (B,) and log_prob_agents (B, n) (episode totals of the
    Lemma `robust` bound), obs (B, n, obs_dim), and success: hit (B,) bool (the current
    state is in the target set), reached (B,) bool (hit at some t in [0, now] of the
    episode: *the* success of every front-end), first_hit (B,) int64 (the first such t, -1
    if none), phi_sum (B,) (sum of phi over steps 1..t). ``agent_totals_equal``: True while
    every step since the last full reset took the fixed-delta path without clipping, so
    within each copy every agent's clip count and log-probability total are the same (the
    front-ends then build per-agent infos from one template). The caller owns the
    generator.

    Actions are in the config's ``action_scale`` (absolute or normalised, see
    ``control.actions``); ``StepResult.u`` / ``delta`` are the applied absolute values.
    Rewards are the task's, composed by the config's ``reward_weight``, ``target_bonus`` and
    ``bound_weight`` (``_compose``; the defaults return the task's reward untouched).
    """

    def __init__(self, params: VicsekParams, config: ControlConfig | None = None,
                 batch: int = 1, method: Method = "auto", *, adversary: Adversary | None = None,
                 observe: bool = True, clip_tol: float | None = None,
                 threads: bool | str | None = None) -> None:
        from vicsek_env.tasks import get_task

        if not isinstance(params, VicsekParams):
            raise ValueError(f"params = {params!r} is invalid: must be a VicsekParams")
        config = ControlConfig() if config is None else config
        if not isinstance(config, ControlConfig):
            raise ValueError(f"config = {config!r} is invalid: must be a ControlConfig")
        check_int("batch", batch, 1)
        self.params = params
        self.config = config.resolved(params)
        self.B = int(batch)
        self.n = params.n
        self.method = check_method(method)
        unc = self.config.uncertainty
        if isinstance(unc, tuple) and len(unc) != self.B:
            raise ValueError(f"ControlConfig.uncertainty has {len(unc)} per-copy modes: "
                             f"expected one per copy, B = {self.B}")
        if uses_adversary(unc) and adversary is None:
            raise ValueError("ControlConfig.uncertainty = 'adversary' needs an adversary "
                             "function: ControlledVicsek(..., adversary=fn), fn(state, u, "
                             "delta) -> b (or give fn itself as the uncertainty)")
        self.adversary = adversary
        self.observing = bool(observe)
        if clip_tol is not None:
            check_nonneg_finite("clip_tol", clip_tol,
                                "a finite number >= 0, or None (CLIP_TOL * eta)")
        self.clip_tol = CLIP_TOL * params.eta if clip_tol is None else float(clip_tol)
        self.task = get_task(self.config.task)
        self.reward_task = get_task(self.config.reward_name)
        self.obs_dim = obs_dim(self.config)
        self.action_dim = self.config.action_dim
        self.obs_low, self.obs_high = observation_bounds(self.config, params)
        B, n = self.B, self.n
        self._no_clip = np.zeros((B, n), bool)
        self._delta_fixed = np.full((B, n), self.config.delta)
        self._lp_fixed = log_prob_agents(params.noise, np.zeros((B, n)), self._delta_fixed)
        self._lp_fixed_sum = self._lp_fixed.sum(axis=1)
        self._neg_delta = -self._delta_fixed
        self._two_delta = self._delta_fixed + self._delta_fixed
        unc = self.config.uncertainty
        self._uniform_fixed = isinstance(unc, str) and unc == "uniform"
        # The fast step (``_fast_controls``): fixed delta and uniform b; its box, +-1 for
        # normalised actions, +-(eta - delta) for absolute ones.
        self._fast = self.config.action_mode == "fixed" and self._uniform_fixed
        self._fast_scaled = self.config.action_scale == "normalized"
        self._fast_m = params.eta - self.config.delta
        self._fast_bound = 1.0 if self._fast_scaled else self._fast_m
        self._fast_shape = (B, n, self.config.action_dim)
        self._uniform_noise = isinstance(params.noise, UniformNoise)
        self._copies = (B,)
        self._default_reward = self.config.default_reward
        self._every_copy = np.ones(B, bool)
        # Read-only: the step hands these out. (_neg_delta and _two_delta stay private and
        # writable: numba types a writable array faster.)
        for arr in (self._no_clip, self._delta_fixed, self._lp_fixed, self._lp_fixed_sum):
            arr.flags.writeable = False
        self.action_low, self.action_high = action_bounds(self.config, params)
        # The kernels' scalar arguments, once (params are frozen; ``box`` is a property).
        self._box = box = params.box
        self._geometry = (float(box or 0.0), box is not None, params.system == "I")
        self.state: VicsekState | None = None
        self.obs: np.ndarray | None = None
        self._lists_needed = self._needs_lists()
        self._fused = False
        self._pending: tuple[np.ndarray, ...] | None = None
        if not (threads is None or threads is False or threads is True
                or (isinstance(threads, str) and threads == "auto")):
            raise ValueError(f"threads = {threads!r} is invalid: must be None, False, True or "
                             "'auto'")
        self.threads = ThreadChoice(B, n, threads)

    # -- state
    def _needs_lists(self) -> bool:
        """Whether the task's target or reward reads the neighbour lists: probed once, on a
        one-copy dummy state whose ``nb`` raises. Then every step records them in its
        traversal; otherwise a step builds none, and the snapshot builds them on demand."""
        probe = _ListsProbe(np.zeros((1, self.n)), self.config)
        try:
            self.task.target(probe)
            if self.observing:
                self.reward_task.reward(self.config.reward_scope, probe)
        except Exception:  # noqa: BLE001 - _ListsHit, or a task that needs a real state
            return True
        return False

    def _fuse(self) -> bool:
        """The new state's neighbourhood, observations and measures in one pass
        (``_dense_kernel``): observed, default weights and a task that needs no lists; each
        copy on its own neighbour path, dense or cell list (bitwise the list path)."""
        return (self.observing and isinstance(self.params.weights, DefaultWeights)
                and not self._lists_needed)

    def _outputs(self) -> tuple[np.ndarray, ...]:
        """Fresh arrays for one refresh: obs (B, n, obs_dim) float32, thetã (B, n), phi,
        d_theta, max |theta| (B,). Fresh each step: a caller may keep the last ones. (Five
        allocations cost less than rows unpacked from one.)"""
        B, n = self.B, self.n
        return (np.empty((B, n, self.obs_dim), np.float32), np.empty((B, n)), np.empty(B),
                np.empty(B), np.empty(B))

    def _fused_update(self, inc: np.ndarray, threads: bool) -> VicsekState | None:
        """The step's update and the new state's refresh in one kernel (``_fuse``): the new
        state, its outputs pending for ``_refresh``; None when an increment is not finite or
        not a (B, n) float64 array (then ``update`` validates and raises)."""
        s = self.state
        if not (type(inc) is np.ndarray and inc.dtype == np.float64
                and inc.shape == (self.B, self.n)):
            return None
        cfg = self.config
        P2 = np.empty((self.B, self.n, 2))
        TH2 = np.empty((self.B, self.n))
        out = self._outputs()
        plan = self._plan
        args = (s.positions, self.aligned, inc, float(self.params.v), s.radii, *self._geometry,
                plan.use_cells, plan.max_cells_per_axis, cfg.K, bool(cfg.egocentric), P2, TH2,
                *out)
        if not threads:
            ok = _dense_step_kernel(*args)
        elif self.threads.split:
            ok = _dense_step_kernel_intra(*args, ThreadChoice.SPLIT_PIECES)
        else:
            ok = _dense_step_kernel_par(*args)
        if not ok:
            return None
        self._pending = out
        return VicsekState(P2, TH2, s.radii, s.t + 1)

    def _refresh(self, threads: bool | None = None) -> None:
        """The neighbourhood of the current state, once: thetã, obs and measures (and the
        lists when the task or the observations read them). Pending outputs of
        ``_fused_update`` are taken as they are."""
        s = self.state
        p, cfg = self.params, self.config
        B, n = self.B, self.n
        if threads is None:  # a reset's refresh: copies over the threads only when asked
            threads = self.threads.mode not in (None, False)
        threads = bool(threads) and use_threads(B, B * n)
        lists = None
        if self._fused:
            out = self._pending
            self._pending = None
            if out is None:
                out = self._outputs()
                fn = _dense_kernel_par if threads else _dense_kernel
                fn(np.ascontiguousarray(s.positions, float),
                   np.ascontiguousarray(s.headings, float), np.ascontiguousarray(s.radii, float),
                   *self._geometry, self._plan.use_cells, self._plan.max_cells_per_axis, cfg.K,
                   bool(cfg.egocentric), *out)
            obs, self.aligned, self._phi, self._d_theta, self._max_abs = out
            if cfg.obs_position or cfg.obs_time:
                extra_columns(obs.reshape(B * n, -1), s, cfg, p, self.t)
            self.obs = obs
        else:
            self._phi = np.empty(B)
            self._d_theta = np.empty(B)
            self._max_abs = np.empty(B)
            nbh = neighbourhood(s, p, self._plan, lists=self.observing, method=self.method,
                                threads=threads)
            self.aligned = nbh.aligned
            lists = nbh.lists
            headings = np.ascontiguousarray(s.headings, float)
            cos_t, sin_t = cos_sin(headings)
            if self.observing:
                self.obs = observe(s, self.aligned, lists, cfg, p, self.t, cos_t, sin_t,
                                   threads)
            fn = _measures_kernel_par if threads else _measures_kernel
            fn(headings, cos_t, sin_t, self._phi, self._d_theta, self._max_abs)
        build = (partial(_lists_of, s, p, self._plan, self.method)
                 if self.observing and lists is None else None)
        self.snapshot = Snapshot(s.headings, cfg, lists, phi=self._phi, d_theta=self._d_theta,
                                 max_abs=self._max_abs, positions=s.positions, radii=s.radii,
                                 box=self._box, build=build)

    @property
    def neighbors(self) -> Neighbors | None:
        """The current state's neighbour lists (None when not observed or before reset);
        built on first use when the step did not need them (the same lists as a step that
        records them)."""
        if not self.observing or self.state is None:
            return None
        return self.snapshot.nb

    def draw_states(self, rng: np.random.Generator, k: int) -> VicsekState:
        """k initial states as ``reset`` draws them: the params' initial condition, then with
        ``start="ordered"`` the headings uniform on [-alpha/2, alpha/2]; with ``"flock"``
        also the positions (``flock_positions``) after the headings."""
        s = initial_state(self.params, rng, k)
        if self.config.start in ("ordered", "flock"):
            a = self.config.alpha / 2.0
            hd = wrap_angle(rng.uniform(-a, a, size=(k, self.n)))
            pos = (flock_positions(self.params, s.radii, rng) if self.config.start == "flock"
                   else s.positions)
            s = VicsekState(pos, hd, s.radii, 0)
        return s

    def _clear(self, which: np.ndarray | slice = slice(None)) -> None:
        if self.state is None or isinstance(which, slice):
            self.t = np.zeros(self.B, np.int64)
            self.clip_counts = np.zeros((self.B, self.n), np.int64)
            self.log_prob = np.zeros(self.B)
            self.log_prob_agents = np.zeros((self.B, self.n))
            self.reached = np.zeros(self.B, bool)
            self.first_hit = np.full(self.B, -1, np.int64)
            self.phi_sum = np.zeros(self.B)
            self.agent_totals_equal = True
            return
        self.t[which] = 0
        self.clip_counts[which] = 0
        self.log_prob[which] = 0.0
        self.log_prob_agents[which] = 0.0
        self.reached[which] = False
        self.first_hit[which] = -1
        self.phi_sum[which] = 0.0

    def _mark(self, which: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Record the target test of the current state (copies ``which``) into the episode's
        success bookkeeping; returns the (B,) test. Success, everywhere (env infos, VecEnv
        infos, training logs, ``vicsek evaluate``), is ``reached``: the target set was hit at
        some step t in [0, now] of the episode, with the task file's tolerance."""
        hit = self.in_target()
        _record_hits(hit, self._every_copy if isinstance(which, slice) else which,
                     self.reached, self.first_hit, self.t)
        return hit

    def reset(self, rng: np.random.Generator, which: np.ndarray | None = None) -> np.ndarray:
        """Draw new initial states (all copies, or those where ``which`` (B,) bool is true)
        and clear their bookkeeping. Returns obs (B, n, obs_dim). Checked before anything
        is drawn: ``rng`` a Generator, ``which`` None or a (B,) bool mask."""
        check_generator("rng", rng)
        if which is not None:
            which = check_mask("which", which, self.B)
        if which is None or self.state is None:
            self.state = self.draw_states(rng, self.B)
            self._clear()
            which = None
        else:
            k = int(which.sum())
            if k == 0:
                return self.obs
            new = self.draw_states(rng, k)
            pos, hd, rad = (self.state.positions.copy(), self.state.headings.copy(),
                            self.state.radii.copy())
            pos[which], hd[which], rad[which] = new.positions, new.headings, new.radii
            self.state = VicsekState(pos, hd, rad, 0)
            self._clear(which)
        self._plan = Plan.of(self.state.radii, self.params, self.method)
        self._fused = self._fuse()
        self._refresh()
        self.hit = self._mark(slice(None) if which is None else which)
        return self.obs

    def set_state(self, state: VicsekState) -> np.ndarray:
        """Start every copy from ``state`` (validated; B must match). Returns obs."""
        state = check_state(state, self.params)
        if state.B != self.B:
            raise ValueError(f"state has B = {state.B} copies: expected {self.B}")
        self.state = VicsekState(np.array(state.positions, float), np.array(state.headings, float),
                                 np.array(state.radii, float), 0)
        self._clear()
        self._plan = Plan.of(self.state.radii, self.params, self.method)
        self._fused = self._fuse()
        self._refresh()
        self.hit = self._mark()
        return self.obs

    def in_target(self) -> np.ndarray:
        """(B,) bool: the current state is in the task's target set (its task file)."""
        hit = np.asarray(self.task.target(self.snapshot), bool)
        # A task's test is (B,) as a rule; one value for every copy is broadcast.
        return hit if hit.shape == self._copies else np.broadcast_to(hit, self._copies).copy()

    def measures(self) -> tuple[np.ndarray, np.ndarray]:
        """(phi (B,), d_theta (B,)) of the current state."""
        return self._phi.copy(), self._d_theta.copy()

    def global_state(self) -> np.ndarray:
        """(B, 4 n) float32: positions (x, y per agent), headings, radii; see env.state()."""
        s = self.state
        return np.concatenate(
            (s.positions.reshape(self.B, -1), s.headings, s.radii), axis=1
        ).astype(np.float32)

    # -- dynamics
    def _controls(self, a: np.ndarray):
        """(u, delta, clipped, log-prob per agent) of validated actions a (B, n, action_dim)."""
        cfg, p = self.config, self.params
        if cfg.action_mode == "fixed":
            # Fast path: the common case of no clipping, the constant delta and log bound.
            raw = a[..., 0]
            m = p.eta - cfg.delta
            if cfg.action_scale == "absolute":
                if _inside(a, -m, m):
                    u, clipped = raw.astype(float, copy=False), self._no_clip
                else:
                    u, _, clipped = clip_actions(a, cfg, p, self.clip_tol)
            elif _inside(a, -1.0, 1.0):
                u, clipped = raw * m, self._no_clip  # = denormalize_actions, bitwise
            else:
                u, _, clipped = clip_actions(a, cfg, p, self.clip_tol)
            delta = self._delta_fixed
            # log(delta / eta) whatever u is for uniform noise; other noises depend on u.
            lp_agents = (self._lp_fixed if isinstance(p.noise, UniformNoise)
                         else log_prob_agents(p.noise, u, delta))
            return u, delta, clipped, lp_agents
        u, delta, clipped = clip_actions(a, cfg, p, self.clip_tol)
        return u, delta, clipped, log_prob_agents(p.noise, u, delta)

    def _fast_controls(self, actions: Any, rng: Rng):
        """(u, b, u + b) of the common step, in two compiled passes, or None: native float32
        or float64 (B, n, 1) actions inside their box (so finite, and none clipped), fixed delta,
        uniform b from one Generator. The same values as the general path (``check_actions``,
        ``_controls``, the uniform draw), bitwise, and the same draw; None (the general path
        then validates, clips or raises) before anything is drawn."""
        if not (type(actions) is np.ndarray and actions.shape == self._fast_shape
                and actions.dtype in _FAST_DTYPES and type(rng) is np.random.Generator):
            return None
        bound = self._fast_bound
        if not _inside(actions, -bound, bound):
            return None
        shape = (self.B, self.n)
        u, b, inc = np.empty(shape), np.empty(shape), np.empty(shape)
        _fixed_increments(actions, self._fast_m, self._fast_scaled, rng.random(shape),
                          self._neg_delta, self._two_delta, u, b, inc)
        return u, b, inc

    def _compose(self, rew: np.ndarray, lp_agents: np.ndarray) -> np.ndarray:
        """The task's (B, n) reward with the config's composition: reward_weight * reward,
        + target_bonus on the step the target set is first reached (first_hit == t), +
        bound_weight * this step's log P(xi_i in [u_i - delta_i, u_i + delta_i]) (shared:
        the mean over agents; local: the agent's own)."""
        cfg = self.config
        if cfg.reward_weight != 1.0:
            rew = cfg.reward_weight * rew
        if cfg.target_bonus != 0.0:
            new = self.first_hit == self.t  # (B,): t >= 1 here, so never a hit at reset
            rew = rew + cfg.target_bonus * new[:, None]
        if cfg.bound_weight != 0.0:
            lp = (lp_agents if cfg.reward_scope == "local"
                  else np.repeat(lp_agents.mean(axis=1, keepdims=True), self.n, axis=1))
            rew = rew + cfg.bound_weight * lp
        return rew

    def step(self, actions: np.ndarray, rng: Rng,
             label: Callable[[tuple[int, ...]], str] | None = None) -> StepResult:
        """Apply (B, n, action_dim) actions: validated (the one check of every front-end;
        ``label(index)`` names a bad entry in the front-end's terms), clipped and counted.
        ``rng``: one generator, or one per copy (``uncertainty.sample_uncertainty``). The
        state is untouched if validation or the adversary raises."""
        if self.state is None:
            raise ValueError("step() before reset(): call reset(rng) first")
        cfg, p = self.config, self.params
        fast = self._fast_controls(actions, rng) if self._fast else None
        if fast is not None:
            u, b, inc = fast
            delta, clipped = self._delta_fixed, self._no_clip
            lp_agents = (self._lp_fixed if self._uniform_noise
                         else log_prob_agents(p.noise, u, delta))
        else:
            a = (check_actions(actions, self.B, self.n, self.action_dim) if label is None
                 else check_actions(actions, self.B, self.n, self.action_dim, label))
            u, delta, clipped, lp_agents = self._controls(a)
            if (delta is self._delta_fixed and self._uniform_fixed
                    and isinstance(rng, np.random.Generator)):
                # ``uncertainty``'s uniform draw, -delta + (delta + delta) * U[0, 1), with
                # the constant delta's two terms computed once: the same operations, bitwise.
                b = self._neg_delta + self._two_delta * rng.random((self.B, self.n))
            else:
                b = sample_uncertainty(cfg.uncertainty, p, rng, self.state, u, delta,
                                       self.adversary)
            inc = u + b
        threads = self.threads.pick()
        timed = self.threads.mode == "auto"  # only the timed choice reads the step time
        t0 = time.perf_counter() if timed else 0.0
        new = self._fused_update(inc, threads) if self._fused else None
        if new is None:
            new = update(self.state, self.aligned, inc, p, threads)
        # Commit only after everything that can raise (a task's target test aside).
        self.state = new
        self.t = self.t + 1  # before the refresh: an observed time column reads it
        if clipped is not self._no_clip:
            self.clip_counts += clipped
        if clipped is not self._no_clip or lp_agents is not self._lp_fixed:
            self.agent_totals_equal = False  # until the next full reset
        lp = self._lp_fixed_sum if lp_agents is self._lp_fixed else lp_agents.sum(axis=1)
        self._refresh(threads)
        if timed:
            self.threads.record(threads, time.perf_counter() - t0)
        hit = self.hit = self.in_target()
        # The bookkeeping in one compiled pass (a dozen numpy calls otherwise), into the
        # step's small outputs.
        B = self.B
        phi, d_theta, first = np.empty(B), np.empty(B), np.empty(B, np.int64)
        term, trunc, reached = np.empty(B, bool), np.empty(B, bool), np.empty(B, bool)
        _advance(hit, lp, lp_agents, self._phi, self._d_theta, cfg.max_steps,
                 cfg.terminate_on_target, self.t, self.log_prob, self.log_prob_agents,
                 self.phi_sum, self.reached, self.first_hit, phi, d_theta, term, trunc,
                 reached, first)
        rew = (self.reward_task.reward(cfg.reward_scope, self.snapshot) if self.observing
               else None)
        if rew is not None and not self._default_reward:
            rew = self._compose(rew, lp_agents)
        return StepResult(self.obs, rew, hit, term, trunc, phi, d_theta, clipped, lp, u,
                          delta, b, reached, first)

# Last: every kernel above keyed on all kernel sources (``core.kernel_cache``).
kernel_cache.seal(globals())
