"""Disconnection controllers: `result_2` (open plane) and `result_4` (periodic box).

From S1_eta they keep two halves of the flock apart for an arbitrary number T of steps, so the
union of the graphs G(t) over [T1, T1 + T] is not weakly connected (proofs `App_result_2`,
`App_result_4`); with Lemma `robust` this gives "not uniformly jointly weakly connected with
probability 1". ``in_target`` is the one-step version (G(t) not weakly connected); the window
version is ``window_disconnected``.
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import Planned, Policy, groups_by_height
from agents.disorder import _default_eta_prime, direct_eta_ok, gather_rule
from agents.order import Order, effective_eta
from agents.sequence import Sequence
from vicsek_env.core import graph
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import in_S1

__all__ = ["Result2", "Result4", "result_2_times", "result_4_times", "result_4_min_K",
           "window_disconnected", "disconnected"]


def _T(T: int, who: str) -> int:
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 0:
        raise ValueError(f"{who}: T = {T!r} is invalid: must be an integer >= 0 (window length)")
    return int(T)


def disconnected(positions: np.ndarray, radii: np.ndarray, box: float | None) -> np.ndarray:
    """(B,) bool: G(t) is not weakly connected. positions (B, n, 2), radii (B, n)."""
    return graph.disconnected(neighbor_lists(positions, radii, box))


def window_disconnected(positions: np.ndarray, radii: np.ndarray, box: float | None) -> np.ndarray:
    """positions (W, B, n, 2), radii (B, n): (B,) bool, the union of G over the W steps is not
    weakly connected."""
    B, n = radii.shape
    total = None
    for w in range(positions.shape[0]):
        A = graph.block_adjacency(neighbor_lists(positions[w], radii, box))
        total = A if total is None else total + A
    return graph.components_per_copy(total, B, n) > 1


def result_2_times(eta: float, r_max: float, v: float, T: int) -> dict:
    """T1 = floor(r_max / (2 v sin(eta/4))) + 1; the window is [T1, T1 + T]."""
    T1 = math.floor(r_max / (2 * v * math.sin(eta / 4))) + 1
    return {"T1": T1, "T": T1 + T}


class _Result2Direct(Policy):
    name = "result_2"
    lemma = "result_2"

    def __init__(self, T: int, eta: float) -> None:
        super().__init__()
        self.T, self.eta_ = T, eta

    def bound(self, params=None):
        p = params or self.params
        return result_2_times(self.eta_, p.r_max, p.v, self.T)["T"]

    def _reset(self, params, state):
        top = (params.n + 1) // 2
        self.group = np.where(groups_by_height(state.positions, (top, params.n - top)) == 0, 1, 2)

    def _act(self, state, aligned, t):
        eta = self.eta_
        goal = np.where(self.group == 1, 3 * eta / 8, -3 * eta / 8)
        self._set_goal(goal)
        return goal - aligned, np.full_like(aligned, eta / 8)


class _Disconnect(Planned):
    """What ``result_2`` and ``result_4`` share: the target (G(t) not weakly connected), the
    start set S1_eta and the window of T steps that ends at the bound."""

    name = "disconnect"

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return disconnected(state.positions, state.radii, params.box)

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"

    def window(self, params: VicsekParams | None = None) -> tuple[int, int]:
        """[first, last] step of the disconnected window (last = bound)."""
        p = params or self.params
        b = self.bound(p)
        return b - _T(self.T, self.name), b


class Result2(_Disconnect):
    """`result_2` (proof `App_result_2`): keep the halves apart on the open plane.

    Start: S1_eta. Preconditions: open boundary; T >= 0 (the window length); any n >= 2, v, r_max;
    System I and II (the paper's theorem adds eta > pi/2 - pi/n for System I, which is what
    reaching S1_eta from anywhere with `lem1_2` needs; the controller itself starts in S1_eta).
    Target: for every t in [T1, T1 + T] no edge joins A1 (the ceil(n/2) highest agents) and
    A2, so the union of G over the window is not weakly connected; bound T1 + T with
    T1 = floor(r_max / (2 v sin(eta/4))) + 1. Control: (`lem3_1_a`, `lem3_1_b`) delta = eta/8,
    u = 3eta/8 - thetã on A1, -3eta/8 - thetã on A2, for all t (the halves climb and sink at
    least 2 v sin(eta/4) apart per step). Large eta: order prelude as `lem3` (agents.disorder).
    """

    name = "result_2"
    lemma = "result_2"

    def __init__(self, T: int = 50, eta: float | None = None,
                 eta_prime: float | None = None) -> None:
        super().__init__()
        self.T, self.eta_arg, self.eta_prime = T, eta, eta_prime

    def _plan(self, params: VicsekParams) -> Policy:
        if params.boundary != "open":
            raise ValueError(f"result_2: params.boundary = {params.boundary!r} is invalid: use "
                             "result_4 in the periodic box")
        T = _T(self.T, "result_2")
        eta = effective_eta(params, self.eta_arg, "result_2")
        if direct_eta_ok(params.system, eta):
            d = _Result2Direct(T, eta)
            d.in_start = lambda p, s: in_S1(s.headings, eta)
            return d
        ep = self.eta_prime if self.eta_prime is not None else _default_eta_prime(params.system, eta)
        return Sequence([Order(alpha=ep), _Result2Direct(T, ep)], name="result_2")


# ---- result_4 ------------------------------------------------------------------------------

def result_4_min_K(eta: float, r_max: float, v: float, L: float) -> int | None:
    """Smallest K >= 4 with L/2 - 2 v sin(2 eta/K) > r_max (the two lines 3L/4 and L/4 are L/2
    apart and each group stays within v sin(2eta/K) of its line), or None if L <= 2 r_max."""
    if not L > 2 * r_max:
        return None
    K = 4
    while not (L / 2 - 2 * v * math.sin(2 * eta / K) > r_max):
        K *= 2
    lo, hi = K // 2 if K > 4 else 4, K
    while lo < hi:  # smallest K in (lo, hi] that works
        mid = (lo + hi) // 2
        if L / 2 - 2 * v * math.sin(2 * eta / mid) > r_max:
            hi = mid
        else:
            lo = mid + 1
    return max(4, lo)


def result_4_times(eta: float, v: float, L: float, K: int, T: int) -> dict:
    """T1 = ceil(3L / (4 v sin(eta/K))): the rule of `App_result_4` compares x_i2 with the
    line without wrapping, so an agent may be 3L/4 from its line (the proof's T1, copied
    from `result_2`, is not enough time to gather); the window is [T1, T1 + T]."""
    T1 = math.ceil(3 * L / (4 * v * math.sin(eta / K)))
    return {"T1": T1, "T": T1 + T}


class _Result4Direct(Policy):
    name = "result_4"
    lemma = "result_4"

    def __init__(self, T: int, eta: float, K: int) -> None:
        super().__init__()
        self.T, self.eta_, self.K = T, eta, K

    def bound(self, params=None):
        p = params or self.params
        return result_4_times(self.eta_, p.v, p.L, self.K, self.T)["T"]

    def _reset(self, params, state):
        top = (params.n + 1) // 2
        self.group = np.where(groups_by_height(state.positions, (top, params.n - top)) == 0, 1, 2)

    def _act(self, state, aligned, t):
        L = self.params.L
        level = np.where(self.group == 1, 3 * L / 4, L / 4)
        u, goal = gather_rule(aligned, state.positions[..., 1], level, self.eta_, self.K)
        self._set_goal(goal)
        return u, np.full_like(aligned, self.eta_ / (2 * self.K))


class Result4(_Disconnect):
    """`result_4` (proof `App_result_4`): keep the halves apart in the periodic box.

    Start: S1_eta. Preconditions: periodic boundary; L > 2 r_max; T >= 0; K >= 4 with
    L/2 - 2 v sin(2eta/K) > r_max (``result_4_min_K`` when K is None).
    Target: for every t in [T1, T1 + T], A1 (the ceil(n/2) highest agents) lies within
    v sin(2eta/K) of x_2 = 3L/4 and A2 within v sin(2eta/K) of x_2 = L/4, so no edge joins
    them; bound T1 + T (``result_4_times``).
    Control: delta = eta/(2K); on A1 u = -3eta/(2K) - thetã if x_i2 >= 3L/4 else
    3eta/(2K) - thetã; on A2 the same with L/4. The paper's second case writes L/2 for A2's
    line in one place; with L/2 the lines are only L/4 apart and L > 2 r_max would not do, so
    L/4 (its own conclusion's choice) is used. Large eta: order prelude as `lem3`.
    """

    name = "result_4"
    lemma = "result_4"

    def __init__(self, T: int = 50, K: int | None = None, eta: float | None = None,
                 eta_prime: float | None = None) -> None:
        super().__init__()
        self.T, self.K, self.eta_arg, self.eta_prime = T, K, eta, eta_prime

    def _K(self, params: VicsekParams, eta: float) -> int:
        if not params.L > 2 * params.r_max:
            raise ValueError(f"result_4: params.L = {params.L!r} is invalid: `result_4` needs "
                             f"L > 2 r_max = {2 * params.r_max!r}")
        if self.K is not None:
            K = int(self.K)
            if K < 4 or not (params.L / 2 - 2 * params.v * math.sin(2 * eta / K) > params.r_max):
                raise ValueError(f"result_4: K = {self.K!r} is invalid: needs K >= 4 and "
                                 "L/2 - 2 v sin(2 eta / K) > r_max")
            return K
        return result_4_min_K(eta, params.r_max, params.v, params.L)

    def _plan(self, params: VicsekParams) -> Policy:
        if params.boundary != "periodic":
            raise ValueError(f"result_4: params.boundary = {params.boundary!r} is invalid: use "
                             "result_2 on the open plane")
        T = _T(self.T, "result_4")
        eta = effective_eta(params, self.eta_arg, "result_4")
        if direct_eta_ok(params.system, eta):
            d = _Result4Direct(T, eta, self._K(params, eta))
            d.in_start = lambda p, s: in_S1(s.headings, eta)
            return d
        ep = self.eta_prime if self.eta_prime is not None else _default_eta_prime(params.system, eta)
        return Sequence([Order(alpha=ep), _Result4Direct(T, ep, self._K(params, ep))],
                        name="result_4")
