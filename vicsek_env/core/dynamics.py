"""The dynamics of Systems I and II as pure functions on batched arrays.

    thetã_i(t)   = atan2(sum_j f_ij sin theta_j, sum_j f_ij cos theta_j)   System I  (`m1_new`)
    thetã_i(t)   = sum_j f_ij theta_j / sum_j f_ij                        System II (`model1`)
    theta_i(t+1) = wrap(thetã_i(t) + increment_i(t))      increment = xi (noise) or u + b
    X_i(t+1)     = X_i(t) + v (cos theta_i(t+1), sin theta_i(t+1))   (mod L when periodic)

The increment is the noise xi for the noisy systems and u + b for the control protocols
(`model2_new`, `model2`); the position update uses the *new* heading. Shapes: B copies of n
agents; headings (B, n), positions (B, n, 2), radii (B, n). Nothing here knows about
PettingZoo; ``VicsekModel`` is a small stateful convenience over these functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from vicsek_env.core import _kernels, threading_layer
from vicsek_env.core._trig import arctan2, cos_sin
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.neighbors import (
    Method,
    Neighbors,
    Workspace,
    _max_cells_per_axis,
    check_arrays,
    check_method,
    choose_cells,
    neighbor_lists,
    neighbor_sums,
    sums_and_lists,
)
from vicsek_env.core.params import (
    CustomWeights,
    DefaultWeights,
    LeaderFollowerWeights,
    VicsekParams,
)
from vicsek_env.core.validation import check_array, check_int, check_seed

__all__ = [
    "VicsekState",
    "wrap_angle",
    "wrap_position",
    "aligned_headings",
    "weighted_sums",
    "advance",
    "Plan",
    "Neighbourhood",
    "neighbourhood",
    "update",
    "step",
    "run_steps",
    "noisy_step",
    "initial_state",
    "VicsekModel",
    "RunScratch",
]

PI = math.pi
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class VicsekState:
    """State of B copies. positions: (B, n, 2); headings: (B, n) in [-pi, pi); radii: (B, n)."""

    positions: np.ndarray
    headings: np.ndarray
    radii: np.ndarray
    t: int = 0

    @property
    def B(self) -> int:
        return self.headings.shape[0]

    @property
    def n(self) -> int:
        return self.headings.shape[1]

    def copy(self) -> VicsekState:
        return VicsekState(self.positions.copy(), self.headings.copy(), self.radii.copy(), self.t)

    def validate(self, params: VicsekParams | None = None) -> VicsekState:
        """Check shapes, finiteness and ranges (against ``params``' n and periodic box when
        given: ``neighbors.check_arrays``); return self. Raises ValueError naming the field."""
        check_arrays(self.positions, self.radii, None if params is None else params.box,
                     self.headings, None if params is None else params.n,
                     prefix="VicsekState.")
        return self


def check_state(state: Any, params: VicsekParams) -> VicsekState:
    """``state`` with float64 arrays (itself when they are), or ValueError naming the field
    unless it is a valid state of ``params`` (``neighbors.check_arrays`` with n =
    params.n): the check before a kernel reads a caller's state, one compiled pass in the
    usual case."""
    if not isinstance(state, VicsekState):
        raise ValueError(f"state = {type(state).__name__} is invalid: must be a VicsekState")
    state.validate(params)
    p, h, r = state.positions, state.headings, state.radii
    if all(type(a) is np.ndarray and a.dtype == np.float64 for a in (p, h, r)):
        return state
    return VicsekState(np.array(p, float), np.array(h, float), np.array(r, float), state.t)


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Map angles into [-pi, pi) modulo 2 pi (the paper's convention, pi itself goes to -pi)."""
    w = np.mod(np.asarray(theta, dtype=float) + PI, TWO_PI) - PI
    # np.mod can return exactly 2 pi for a tiny negative argument; keep the interval half-open.
    return np.where(w >= PI, -PI, w)


def wrap_position(x: np.ndarray, L: float) -> np.ndarray:
    """Map coordinates into [0, L)."""
    w = np.mod(x, L)
    return np.where(w >= L, 0.0, w)


def _leader_follower_sums(
    headings: np.ndarray, nb, weights: LeaderFollowerWeights
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    B, n = headings.shape
    rows = nb.rows
    i = rows % n
    j = nb.indices
    leader = np.asarray(weights.leader_of, dtype=np.int64)[i]
    follower = leader >= 0
    is_leader = follower & (j == leader)
    w = np.ones(rows.shape[0])
    if weights.exclusive:
        w[follower & (j != i)] = 0.0
    w[is_leader] = weights.gain
    flat = headings.reshape(-1)[nb.global_indices]
    size = B * n
    c, s = cos_sin(flat)
    sc = np.bincount(rows, w * c, minlength=size).reshape(B, n)
    ss = np.bincount(rows, w * s, minlength=size).reshape(B, n)
    st = np.bincount(rows, w * flat, minlength=size).reshape(B, n)
    sw = np.bincount(rows, w, minlength=size).reshape(B, n)
    return sc, ss, st / sw


def _custom_sums(headings, positions, radii, box, weights: CustomWeights, method):
    B, n = headings.shape
    nb = neighbor_lists(positions, radii, box, method)
    sc = np.empty((B, n))
    ss = np.empty((B, n))
    mean = np.empty((B, n))
    for b in range(B):
        mask = nb.dense_mask(b)
        f = np.asarray(weights.fn(positions[b], headings[b], radii[b], mask), dtype=float)
        if f.shape != (n, n):
            raise ValueError(f"CustomWeights.fn returned shape {f.shape}: expected ({n}, {n})")
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError("CustomWeights.fn returned a negative, NaN or inf weight: f_ij >= 0")
        if np.any(np.diag(f) <= 0):
            i = int(np.argmax(np.diag(f) <= 0))
            raise ValueError(
                f"CustomWeights.fn breaks (i): f_ii > 0, but f[{i}, {i}] = {float(f[i, i])!r}"
            )
        outside = (f != 0) & ~mask
        if np.any(outside):
            i, j = (int(x) for x in np.argwhere(outside)[0])
            raise ValueError(
                f"CustomWeights.fn breaks (ii): f_ij = 0 when |X_i - X_j| > r_i, but "
                f"f[{i}, {j}] = {float(f[i, j])!r}"
            )
        c, s = cos_sin(headings[b])
        sc[b] = f @ c
        ss[b] = f @ s
        mean[b] = (f @ headings[b]) / f.sum(axis=1)
    return sc, ss, mean


def weighted_sums(
    headings: np.ndarray,
    positions: np.ndarray,
    radii: np.ndarray,
    box: float | None,
    weights=None,
    method: Method = "auto",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sum_j f_ij cos theta_j, sum_j f_ij sin theta_j, weighted mean of theta_j): each (B, n)."""
    weights = weights or DefaultWeights()
    if isinstance(weights, DefaultWeights):
        acc = neighbor_sums(headings, positions, radii, box, method)
        return acc[..., 0], acc[..., 1], acc[..., 2] / acc[..., 3]
    if isinstance(weights, LeaderFollowerWeights):
        return _leader_follower_sums(headings, neighbor_lists(positions, radii, box, method),
                                     weights)
    if isinstance(weights, CustomWeights):
        return _custom_sums(headings, positions, radii, box, weights, method)
    raise ValueError(f"weights = {weights!r} is invalid: unknown weight specification")


def aligned_headings(
    headings: np.ndarray,
    positions: np.ndarray,
    radii: np.ndarray,
    *,
    system: str,
    box: float | None,
    weights=None,
    method: Method = "auto",
) -> np.ndarray:
    """thetã_i(t): (B, n), in [-pi, pi).

    System I: atan2 of the weighted sums (atan2(0, 0) = 0, numpy's convention, for the
    measure-zero case of exactly cancelling headings). System II: weighted mean of the
    headings themselves, which lies between their min and max, so in [-pi, pi).
    """
    sc, ss, mean = weighted_sums(headings, positions, radii, box, weights, method)
    if system == "I":
        return wrap_angle(arctan2(ss, sc))
    if system == "II":
        # Rounding of a mean of values just below pi must not reach pi itself (nor a mean of
        # values at -pi go below it).
        return np.clip(mean, -PI, np.nextafter(PI, 0.0))
    raise ValueError(f"system = {system!r} is invalid: must be 'I' or 'II'")


def advance(
    aligned: np.ndarray, increments: np.ndarray, positions: np.ndarray, v: float,
    box: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """New headings wrap(thetã + increment) and positions moved with them: ((B, n), (B, n, 2))."""
    theta = wrap_angle(aligned + increments)
    pos = positions + v * np.stack(cos_sin(theta), axis=-1)
    if box is not None:
        pos = wrap_position(pos, box)
    return theta, pos


@dataclass(frozen=True)
class Plan:
    """The radius-dependent part of the neighbour search of B copies, fixed from one reset to
    the next: which copies use the cell list (``use_cells`` (B,) bool) and the cap on cells per
    axis. Radii and the box do not change within an episode, so it is built once per reset.
    ``workspace`` (mutable) sizes the next neighbour lists from the last."""

    use_cells: np.ndarray
    max_cells_per_axis: int
    workspace: Workspace = field(default_factory=Workspace, compare=False, repr=False)

    @classmethod
    def of(cls, radii: np.ndarray, params: VicsekParams, method: Method = "auto") -> Plan:
        R = np.ascontiguousarray(radii, dtype=float)
        return cls(choose_cells(R, params.box, method), _max_cells_per_axis(R.shape[1]))


@dataclass(frozen=True)
class Neighbourhood:
    """What the dynamics and the observers need of one state: thetã (B, n) and, when asked
    for, the neighbour lists. One computation per state, shared by the step that follows and
    by whoever observes the state, so the observed thetã is bitwise the applied one."""

    aligned: np.ndarray
    lists: Neighbors | None = None


def _xy(state: VicsekState) -> tuple[np.ndarray, np.ndarray]:
    return (np.ascontiguousarray(state.positions[..., 0], dtype=float),
            np.ascontiguousarray(state.positions[..., 1], dtype=float))


_E1 = np.zeros(1, np.int64)
_EOFF = np.zeros((1, 2))

#: Agent-updates of one call below which the batched kernels stay on one thread when threads
#: are asked for (a parallel launch costs some microseconds).
PARALLEL_MIN_WORK = 1024
#: ``run_steps`` goes on every core by itself from this many agent-updates per call (~0.2 s):
#: a launch can wait a whole time slice for a worker when another process holds a core
#: (measured: tens of ms), which only a long call amortises. The step-by-step functions
#: spread their copies over the cores only when asked (``threads=True``); by default they
#: split a large copy (``threaded_form``).
RUN_MIN_WORK = 10**6


#: Agents per copy from which ``run_steps`` spreads one copy's stages over the cores when
#: there are fewer copies than threads (``_kernels.run_all_intra``): below it the parallel
#: launches per step (two, four more with d_theta) cost about what they save.
INTRA_MIN_N = 8192

#: Agents per copy from which the step-by-step functions (``neighbourhood``, ``update``,
#: ``step``, ``VicsekModel.step``) split each of fewer copies than threads over the cores
#: (``_kernels.align_split``, ``_kernels.update_split``), by default and with
#: ``threads=True``. Below it the three parallel regions of a step cost about what they
#: save (``scripts/benchmark.py --threads``' "VicsekModel.step" rows).
STEP_SPLIT_MIN_N = 4000
#: Pieces of each split stage: a constant, so the schedule alone depends on the threads.
STEP_SPLIT_PIECES = 16
_crowd = threading_layer.CrowdReading()  # the default's reading, shared by every caller


def use_threads(B: int, work: float, min_work: float = PARALLEL_MIN_WORK) -> bool:
    """Whether a call over B independent copies doing ``work`` agent-updates may run on every
    core (``numba.set_num_threads`` caps them; the result is the same either way)."""
    return B > 1 and work >= min_work and numba.get_num_threads() > 1


def check_threads(threads: Any) -> bool | None:
    """``threads`` of the step-by-step functions: None, False or True."""
    if threads is None or threads is False or threads is True:
        return threads
    raise ValueError(f"threads = {threads!r} is invalid: must be None, False or True")


def threaded_form(B: int, n: int, threads: bool | None) -> str | None:
    """How a step-by-step call over B copies of n agents runs: "split" (each copy's stages
    in ``STEP_SPLIT_PIECES`` pieces over the cores, the copies in turn), "copies" (the
    copies over the cores) or None (serial). Every form gives bitwise the same result.

    - None (the default): "split" for fewer copies than threads, each of at least
      ``STEP_SPLIT_MIN_N`` agents, while other jobs do not hold the cores
      (``threading_layer.cores_crowded``, read again after ``CROWD_CHECK_S`` seconds by a
      ``threading_layer.CrowdReading``: a parallel region waits for its slowest thread);
      else serial.
    - True: "split" where the default would split, whatever the load; else "copies" where
      ``use_threads`` allows.
    - False: serial.
    """
    if threads is False:
        return None
    nt = numba.get_num_threads()
    split = nt > 1 and B < nt and n >= STEP_SPLIT_MIN_N
    if threads is None:
        if not split:
            return None
        return None if _crowd(nt, threading_layer.cores_crowded) else "split"
    if split:
        return "split"
    return "copies" if use_threads(B, B * n) else None


def use_intra_threads(B: int, n: int, work: float) -> bool:
    """Whether each of B copies of n agents should run with its own stages spread over the
    cores (``_kernels.run_all_intra``, bitwise the serial run) instead of the copies over
    the cores: a call of at least ``RUN_MIN_WORK`` agent-updates, fewer copies than
    threads, each of at least ``INTRA_MIN_N`` agents, and cores that other jobs do not
    hold (``threading_layer.cores_crowded``, read once per call): each step ends in
    barriers, and under a busy loop on one core of two the split ran at 0.98x of serial,
    so it stays serial then."""
    threads = numba.get_num_threads()
    return (threads > 1 and B < threads and n >= INTRA_MIN_N and work >= RUN_MIN_WORK
            and not threading_layer.cores_crowded(threads))


def neighbourhood(state: VicsekState, params: VicsekParams, plan: Plan | None = None,
                  lists: bool = False, method: Method = "auto",
                  threads: bool | None = None) -> Neighbourhood:
    """thetã(t) of ``state`` (and its neighbour lists when ``lists``). ``plan``: the state's
    ``Plan`` (built here from the radii when None). ``threads`` (``threaded_form``): None,
    the default, splits each of fewer copies than threads over the cores when they are
    large and the cores free; True also runs the copies over the cores; False is serial. The
    result is bitwise the same either way. (With ``lists``, only a batch of dense copies is
    threaded, under True.)

    Default weights: the sums of ``_kernels.align_all`` (bitwise) with the lists recorded
    from the same distance tests (dense copies in the summing pass, cell-list copies in a
    second pass in the sums' order). Other weights: the numpy path. ``state`` is checked
    (``check_state``).
    """
    return _neighbourhood(check_state(state, params), params, plan, lists, method,
                          check_threads(threads))


def _neighbourhood(state: VicsekState, params: VicsekParams, plan: Plan | None, lists: bool,
                   method: Method, threads: bool | None) -> Neighbourhood:
    """``neighbourhood`` of a checked state (``check_state``) and ``threads``."""
    plan = Plan.of(state.radii, params, method) if plan is None else plan
    box = params.box
    if isinstance(params.weights, DefaultWeights):
        P = np.ascontiguousarray(state.positions, dtype=float)
        TH = np.ascontiguousarray(state.headings, dtype=float)
        R = np.ascontiguousarray(state.radii, dtype=float)
        one = params.system == "I"
        L, periodic = float(box or 0.0), box is not None
        if lists:
            copies = bool(threads) and use_threads(state.B, state.B * state.n)
            tilde, nb = sums_and_lists(P, TH, R, box, one, plan.use_cells,
                                       plan.max_cells_per_axis, plan.workspace, copies)
            return Neighbourhood(tilde, nb)
        form = threaded_form(state.B, state.n, threads)
        if form == "split":
            tilde = _kernels.align_split(P, TH, R, L, periodic, one, plan.use_cells,
                                         plan.max_cells_per_axis, STEP_SPLIT_PIECES)
        elif form == "copies":
            tilde = _kernels.align_copies_par(P, TH, R, L, periodic, one, plan.use_cells,
                                              plan.max_cells_per_axis)
        else:
            tilde = _kernels.neighbourhood_all(P, TH, R, L, periodic, one, plan.use_cells,
                                               plan.max_cells_per_axis, 0, _E1, _E1, _EOFF)[0]
        return Neighbourhood(tilde, None)
    nb = neighbor_lists(state.positions, state.radii, box, method) if lists else None
    tilde = aligned_headings(state.headings, state.positions, state.radii,
                             system=params.system, box=box, weights=params.weights,
                             method=method)
    return Neighbourhood(tilde, nb)


def update(state: VicsekState, aligned: np.ndarray, increments: np.ndarray,
           params: VicsekParams, threads: bool | None = None) -> VicsekState:
    """theta(t+1) = wrap(thetã(t) + increment) and the move: the state after ``state``, given
    its thetã (B, n) and the increments (B, n) (all three checked). ``threads`` as
    ``neighbourhood``."""
    threads = check_threads(threads)
    state = check_state(state, params)
    if not (type(aligned) is np.ndarray and aligned.dtype == np.float64
            and aligned.shape == state.headings.shape and np.isfinite(aligned).all()):
        aligned = check_array("aligned", aligned, np.shape(state.headings))
    if (type(increments) is np.ndarray and increments.dtype == np.float64
            and increments.shape == state.headings.shape
            and isinstance(params.weights, DefaultWeights)):
        # Fast path: the kernel checks finiteness itself (check_array raises otherwise).
        new = _update_kernel(state, aligned, increments, params, threads)
        if new is not None:
            return new
    return _update(state, aligned, check_array("increments", increments, state.headings.shape),
                   params, threads)


def _update_kernel(state: VicsekState, aligned: np.ndarray, inc: np.ndarray,
                   params: VicsekParams, threads: bool | None = False) -> VicsekState | None:
    """The default-weights update in one kernel (its form by ``threaded_form``); None when an
    increment is not finite."""
    box = params.box
    P = np.ascontiguousarray(state.positions, dtype=float)
    tilde = np.ascontiguousarray(aligned, dtype=float)
    L, periodic, v = float(box or 0.0), box is not None, float(params.v)
    form = threaded_form(state.B, state.n, threads)
    if form == "split":
        P2, TH, ok = _kernels.update_split(P, tilde, inc, v, L, periodic, STEP_SPLIT_PIECES)
    elif form == "copies":
        P2, TH, ok = _kernels.update_state_par(P, tilde, inc, v, L, periodic)
    else:
        P2, TH, ok = _kernels.update_state(P, tilde, inc, v, L, periodic)
    return VicsekState(P2, TH, state.radii, state.t + 1) if ok else None


def _update(state: VicsekState, aligned: np.ndarray, inc: np.ndarray,
            params: VicsekParams, threads: bool | None = False) -> VicsekState:
    if isinstance(params.weights, DefaultWeights):
        return _update_kernel(state, aligned, inc, params, threads)
    theta, pos = advance(aligned, inc, state.positions, params.v, params.box)
    return VicsekState(pos, theta, state.radii, state.t + 1)


def _kernel_args(state: VicsekState, params: VicsekParams, method: Method):
    box = params.box
    X, Y = _xy(state)
    TH = np.ascontiguousarray(state.headings, dtype=float)
    R = np.ascontiguousarray(state.radii, dtype=float)
    use_cells = choose_cells(R, box, method)
    return X, Y, TH, R, float(box or 0.0), box is not None, use_cells, _max_cells_per_axis(
        state.n)


def step(
    state: VicsekState, increments: np.ndarray, params: VicsekParams, method: Method = "auto",
    threads: bool | None = None,
) -> tuple[VicsekState, np.ndarray]:
    """One step with given heading increments (B, n): ``neighbourhood`` then ``update``.
    Returns (new state, thetã (B, n)). ``threads`` as ``neighbourhood`` (by default a large
    copy is split over free cores; bitwise the same result).

    Default weights run the numba kernels; other weights the numpy path, which computes the
    same formulas (they agree to rounding, ~1e-15). ``state`` is checked (``check_state``).
    """
    threads = check_threads(threads)
    state = check_state(state, params)
    inc = check_array("increments", increments, state.headings.shape)
    tilde = _neighbourhood(state, params, None, False, method, threads).aligned
    return _update(state, tilde, inc, params, threads), tilde


class RunScratch:
    """Working arrays of ``run_steps``' cell-list copies (about 200 bytes per agent), kept
    from one call to the next: a long run in many calls (``vicsek simulate``: one per noise
    chunk, every 8 steps at n = 1e6) then writes the same pages each call instead of
    faulting fresh ones in (numpy's large arrays get huge pages, numba's do not: at
    n = 1e6 about 90 ms a call as numba's, 13 as numpy's, none when kept). Resized when n
    changes. Every element is written before it is read, so what a call leaves in it
    changes no result. The kernels hold the GIL, so threads sharing one take turns."""

    __slots__ = ("_arrays",)

    def __init__(self) -> None:
        self._arrays: tuple[np.ndarray, ...] | None = None

    def arrays(self, n: int) -> tuple[np.ndarray, ...]:
        """The scratch for n agents (``_kernels.run_scratch_shapes``), reallocated when any
        array's shape differs from the layout's for n (not only one array's length)."""
        layout = _kernels.run_scratch_shapes(n)
        if self._arrays is None or [a.shape for a in self._arrays] != [s for s, _ in layout]:
            self._arrays = tuple(np.empty(shape, dtype) for shape, dtype in layout)
        return self._arrays


def run_steps(
    state: VicsekState, params: VicsekParams, increments: np.ndarray, method: Method = "auto",
    *, with_d_theta: bool = True, scratch: RunScratch | None = None,
) -> tuple[VicsekState, np.ndarray, np.ndarray]:
    """T steps with increments (T, B, n) in one call: (final state, phi (T, B), d_theta (T, B)).

    phi and d_theta are measured after each step (d_theta is NaN when ``with_d_theta`` is
    False, which saves a sort per step). Default weights run entirely inside one numba loop
    (the path for long runs); other weights loop over ``step``. ``state`` is checked
    (``check_state``). From ``RUN_MIN_WORK`` agent-updates the call uses every core: the
    copies spread over them, or, with fewer copies than threads and at least
    ``INTRA_MIN_N`` agents, each copy's stages (``use_intra_threads``); bitwise the same
    as one thread either way. ``scratch``: working arrays to keep across calls
    (``RunScratch``; a fresh one per call by default); it changes no result.
    """
    if scratch is not None and not isinstance(scratch, RunScratch):
        raise TypeError(f"scratch = {scratch!r} is invalid: must be a RunScratch or None")
    state = check_state(state, params)
    check_method(method)
    inc = check_array("increments", increments, (None,) + state.headings.shape)
    T = inc.shape[0]
    if isinstance(params.weights, DefaultWeights):
        X, Y, TH, R, L, periodic, use_cells, mc = _kernel_args(state, params, method)
        X, Y, TH = X.copy(), Y.copy(), TH.copy()
        phi = np.empty((T, state.B))
        arc = np.full((T, state.B), np.nan)
        work = T * state.B * state.n
        args = (X, Y, TH, R, inc, float(params.v), L, periodic, params.system == "I",
                use_cells, mc, phi, arc, with_d_theta)
        intra = use_intra_threads(state.B, state.n, work)  # few large copies: each on every core
        if intra or not use_threads(state.B, work, RUN_MIN_WORK):  # the copies in turn
            scratch = RunScratch() if scratch is None else scratch
            run = _kernels.run_all_intra if intra else _kernels.run_all
            run(*args, scratch.arrays(state.n if use_cells.any() else 0))
        else:  # the copies spread over the cores, each with a scratch of its own
            _kernels.run_all_par(*args)
        return VicsekState(np.stack((X, Y), axis=-1), TH, state.radii, state.t + T), phi, arc
    phi = np.empty((T, state.B))
    arc = np.empty((T, state.B))
    for t in range(T):
        state = step(state, inc[t], params, method)[0]
        phi[t] = order_parameter(state.headings)
        arc[t] = covering_arc(state.headings) if with_d_theta else np.nan
    return state, phi, arc


def noisy_step(
    state: VicsekState, params: VicsekParams, rng: np.random.Generator, method: Method = "auto",
    threads: bool | None = None,
) -> VicsekState:
    """One step of the noisy System I or II, noise from ``params.noise`` through ``rng``;
    ``threads`` as ``step``."""
    threads = check_threads(threads)
    xi = params.noise.sample(rng, state.headings.shape)
    return step(state, xi, params, method, threads)[0]


def initial_state(params: VicsekParams, rng: np.random.Generator, batch: int = 1) -> VicsekState:
    """Draw the initial state of ``batch`` copies (radii first, then positions, then headings)."""
    if not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch = {batch!r} is invalid: must be an integer >= 1")
    B, n = int(batch), params.n
    radii = params.sample_radii(rng, B)
    ini = params.initial
    if ini.kind == "given":
        pos = np.broadcast_to(np.asarray(ini.positions, float), (B, n, 2)).copy()
        hd = np.broadcast_to(np.asarray(ini.headings, float), (B, n)).copy()
    else:
        pos = rng.uniform(0.0, params.initial_region, size=(B, n, 2))
        if params.periodic:
            pos = wrap_position(pos, params.L)
        hd = wrap_angle(rng.uniform(-PI, PI, size=(B, n)))
    return VicsekState(pos, hd, radii, 0)


class VicsekModel:
    """Stateful convenience: the noisy model with its own seeded generator. ``threads``
    as ``step`` (None: a large copy split over free cores; bitwise the same trajectory).

    >>> m = VicsekModel(VicsekParams(n=10), batch=4, seed=0)
    >>> m.step(); m.state.headings.shape
    (4, 10)
    """

    def __init__(self, params: VicsekParams, batch: int = 1, seed: int | None = None,
                 method: Method = "auto", threads: bool | None = None) -> None:
        if not isinstance(params, VicsekParams):
            raise ValueError(f"params = {params!r} is invalid: must be a VicsekParams")
        self.params = params
        check_int("batch", batch, 1)
        self.batch = int(batch)
        self.method = check_method(method)
        self.threads = check_threads(threads)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> VicsekState:
        """Draw a new initial state; ``seed``: an integer >= 0, or None (fresh entropy)."""
        if seed is not None:
            seed = check_seed("seed", seed)
        self.rng = np.random.default_rng(seed)
        self.state = initial_state(self.params, self.rng, self.batch)
        return self.state

    def set_state(self, state: VicsekState) -> VicsekState:
        """Replace the state after validating it (as float64 copies); on error the old
        state is kept."""
        state = check_state(state, self.params)
        if state.B != self.batch:
            raise ValueError(f"state has B = {state.B} copies: expected {self.batch}")
        check_int("state.t", state.t, 0)
        self.state = VicsekState(state.positions.copy(), state.headings.copy(),
                                 state.radii.copy(), int(state.t))
        return self.state

    def aligned(self) -> np.ndarray:
        s = self.state
        return aligned_headings(s.headings, s.positions, s.radii, system=self.params.system,
                                box=self.params.box, weights=self.params.weights,
                                method=self.method)

    def step(self, increments: np.ndarray | None = None) -> VicsekState:
        """Advance one step: with the model's noise, or with the given increments (B, n)."""
        if increments is None:
            increments = self.params.noise.sample(self.rng, self.state.headings.shape)
        self.state = step(self.state, increments, self.params, self.method, self.threads)[0]
        return self.state
