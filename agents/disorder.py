"""Disorder controllers: `lem3` (open plane) and `lem4` (periodic box), S1_eta -> S2_eps.

Both split the flock by height x_i2 into groups, drive the groups apart until no edge joins
them (after that each group's thetã depends on that group only), then steer the groups to
headings whose unit vectors cancel: +-pi/2 for two equal halves, +-c_n and 0 with
c_n = pi/2 + arcsin(1/(n-1)) for n odd ((n-1) cos c_n + 1 = 0).

Shared interpretation (documented in docs/baselines.md): the direct proofs use sin being
increasing on the headings of the separation phase, and (System I) thetã lying in the arc of
its neighbours' headings, which needs them in an arc shorter than pi; they are run as written
when eta <= pi (System II) or eta < pi/2 (System I, as the paper says). Otherwise the
controller first orders the flock into S1_eta' (`lem1` / `lem1_2`) and then runs the direct
proof with eta' in place of eta, which is admissible because [-eta' + delta, eta' - delta] is
inside [-eta + delta, eta - delta]; eta' = ``eta_prime`` (default pi/3 for System I, pi for II).
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import (
    PI,
    Planned,
    Policy,
    groups_by_height,
    sin_max,
    sin_min,
    steer_down,
    steer_up,
)
from agents.order import Order, effective_eta
from agents.sequence import Sequence
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import in_S1, in_S2

__all__ = ["Lem3", "Lem4", "Lem3Direct", "Lem4Direct", "lem3_times", "lem4_times", "lem4_K_ok",
           "lem4_min_K", "theo2_00_bound", "c_n", "direct_eta_ok", "K_MAX"]

#: The largest K searched for by ``lem4_min_K`` (t0 grows like K).
K_MAX = 4096


def c_n(n: int) -> float:
    """pi/2 + arcsin(1/(n-1)): n-1 unit vectors at +-c_n and one at 0 sum to zero."""
    return PI / 2 + math.asin(1.0 / (n - 1))


def _eps(eps: float, who: str) -> float:
    e = float(eps)
    if not (0 < e < 1):
        raise ValueError(f"{who}: eps = {eps!r} is invalid: must be in (0, 1) (phi <= eps for "
                         "eps >= 1 holds in every state)")
    return e


def direct_eta_ok(system: str, eta: float) -> bool:
    """Whether the split-and-steer proofs run directly with this eta (see module)."""
    return eta < PI / 2 if system == "I" else eta <= PI


def _default_eta_prime(system: str, eta: float) -> float:
    return min(eta, PI / 3) if system == "I" else min(eta, PI)


# ---- lem3 ----------------------------------------------------------------------------------

def lem3_times(eta: float, n: int, r_max: float, v: float, eps: float, beta: float | None = None,
               halves: bool = False) -> dict:
    """`App_lem3`'s constants: beta, the separation end t_sep (t1 or t3) and the end T (t2, t4).

    n even (or ``halves``): t1 = floor(r_max / (2 v sin(eta/4))) + 1,
        t2 = max(t1 + ceil((pi - 2 beta)/eta - 1/2), t1 + 1).
    n odd: t3 = floor(r_max / (v (sin(eta/4) - sin(eta/8)))) + 1,
        t4 = max(t3 + ceil((2 c_n - 2 beta)/eta - 1/2), t3 + 1).
    beta = min(eta/2, 2 arcsin(eps/2)).
    """
    if beta is None:
        beta = min(eta / 2, 2 * math.asin(eps / 2))
    if n % 2 == 0 or halves:
        t_sep = math.floor(r_max / (2 * v * math.sin(eta / 4))) + 1
        T = max(t_sep + math.ceil((PI - 2 * beta) / eta - 0.5), t_sep + 1)
        c = PI / 2
    else:
        t_sep = math.floor(r_max / (v * (math.sin(eta / 4) - math.sin(eta / 8)))) + 1
        c = c_n(n)
        T = max(t_sep + math.ceil((2 * c - 2 * beta) / eta - 0.5), t_sep + 1)
    return {"beta": beta, "t_sep": t_sep, "T": T, "c": c}


class Lem3Direct(Policy):
    """`lem3`'s construction (`App_lem3`) with the eta given, no prelude; see ``Lem3``.

    ``beta`` overrides the final half-width of the bands (the `lem3_new` n = 2 fallback uses it);
    ``halves`` forces two groups of sizes ceil(n/2), floor(n/2) (bifurcation, `result_2`).
    """

    name = "lem3"
    lemma = "lem3"

    def __init__(self, eps: float = 0.1, eta: float | None = None, beta: float | None = None,
                 halves: bool = False) -> None:
        super().__init__()
        self.eps, self.eta_arg, self.beta, self.halves = eps, eta, beta, halves

    def check(self, params: VicsekParams) -> None:
        if params.boundary != "open":
            raise ValueError(f"lem3: params.boundary = {params.boundary!r} is invalid: `lem3` is "
                             "proven on the open plane; use lem4 in the periodic box")
        _eps(self.eps, "lem3")
        eta = effective_eta(params, self.eta_arg, "lem3")
        # _relaxed (the two-agent fallback of lem3_new): headings stay in an arc < pi for
        # eta < pi, which is all the construction needs; the paper's eta < pi/2 is for n > 2.
        ok = eta < PI if getattr(self, "_relaxed", False) else direct_eta_ok(params.system, eta)
        if not ok:
            lim = "< pi/2" if params.system == "I" else "<= pi"
            raise ValueError(f"lem3: eta = {eta!r} is invalid for the direct construction on "
                             f"System {params.system}: needs eta {lim} (Lem3 adds an order prelude)")
        if self.beta is not None and not (0 < self.beta <= eta / 2):
            raise ValueError(f"lem3: beta = {self.beta!r} is invalid: must be in (0, eta/2]")

    def _times(self, params: VicsekParams) -> dict:
        eta = effective_eta(params, self.eta_arg, "lem3")
        return lem3_times(eta, params.n, params.r_max, params.v, _eps(self.eps, "lem3"),
                          self.beta, self.halves)

    def bound(self, params: VicsekParams | None = None) -> int:
        return self._times(params or self.params)["T"]

    def in_start(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return in_S1(state.headings, effective_eta(params, self.eta_arg, "lem3"))

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return in_S2(state.headings, _eps(self.eps, "lem3"))

    def _reset(self, params, state) -> None:
        self.eta = effective_eta(params, self.eta_arg, "lem3")
        self.tm = self._times(params)
        n = params.n
        if n % 2 == 0 or self.halves:
            top = (n + 1) // 2
            g = groups_by_height(state.positions, (top, n - top))
            self.group = np.where(g == 0, 1, 2)  # A1 top, A2 bottom
        else:
            h = (n - 1) // 2
            g = groups_by_height(state.positions, (h, 1, h))
            self.group = np.choose(g, [1, 3, 2])  # A1 top, A3 middle, A2 bottom

    def _act(self, state, aligned, t):
        eta, tm, g = self.eta, self.tm, self.group
        A1, A2 = g == 1, g == 2
        if t < tm["t_sep"]:
            # `lem3_1_b` / `lem3_7`: u = +-3eta/8 - thetã (A3: -thetã), delta = eta/8.
            goal = np.where(A1, 3 * eta / 8, np.where(A2, -3 * eta / 8, 0.0))
            self._set_goal(goal)
            return goal - aligned, np.full_like(aligned, eta / 8)
        c, beta = tm["c"], tm["beta"]
        # `lem3_3`, `lem3_4` (c = pi/2) or `lem3_14`, `lem3_15` (c = c_n); A3: (beta, -thetã).
        uu, du = steer_up(aligned, c, c + beta - eta, 0.75 * eta, eta / 4, beta)
        ud, dd = steer_down(aligned, -c, -c - beta + eta, 0.75 * eta, eta / 4, beta)
        u = np.where(A1, uu, np.where(A2, ud, -aligned))
        delta = np.where(A1, du, np.where(A2, dd, beta))
        self._set_goal(np.where(A1, c, np.where(A2, -c, 0.0)))
        return u, delta


class Lem3(Planned):
    """`lem3` (proof `App_lem3`): disorder on the open plane, S1_eta -> S2_eps.

    Start: S1_eta = {max_i |theta_i| <= eta/2}. Preconditions: open boundary; eps in (0, 1);
    any n >= 2, v > 0, r_max >= 0; System I and II.
    Target: S2_eps = {phi <= eps} at T = t2 (n even) or t4 (n odd), ``lem3_times``.
    Construction: n even: A1 = the n/2 highest agents (x_i2 at t = 0), A2 the rest; for
    t < t1 delta = eta/8 and u = 3eta/8 - thetã (A1), -3eta/8 - thetã (A2), so the halves climb
    and sink until their heights differ by more than r_max; then `lem3_3` / `lem3_4` steer A1 to
    pi/2 and A2 to -pi/2 within beta, phi <= 2 sin(beta/2) <= eps. n odd: A1, A3 (the one
    middle agent, held at heading 0 with u = -thetã) and A2, steered to c_n, 0 and -c_n.
    System I with eta >= pi/2 (the paper: "first order to S1_eta' with eta' < pi/2") and
    System II with eta > pi: `lem1_2` / `lem1` to S1_eta' first, T adds its time (module doc).
    """

    name = "lem3"
    lemma = "lem3"

    def __init__(self, eps: float = 0.1, eta: float | None = None,
                 eta_prime: float | None = None, halves: bool = False) -> None:
        super().__init__()
        self.eps, self.eta_arg, self.eta_prime, self.halves = eps, eta, eta_prime, halves

    def _plan(self, params: VicsekParams) -> Policy:
        eta = effective_eta(params, self.eta_arg, "lem3")
        if direct_eta_ok(params.system, eta):
            return Lem3Direct(self.eps, eta, halves=self.halves)
        ep = self.eta_prime if self.eta_prime is not None else _default_eta_prime(params.system, eta)
        if not direct_eta_ok(params.system, ep):
            raise ValueError(f"lem3: eta_prime = {ep!r} is invalid: must be < pi/2 (System I) or "
                             "<= pi (System II)")
        return Sequence([Order(alpha=ep), Lem3Direct(self.eps, ep, halves=self.halves)], name="lem3",
                        lemma="lem1_2 then lem3" if params.system == "I" else "lem1 then lem3")

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"

    def __repr__(self) -> str:
        return f"Lem3(eps={self.eps!r}, eta={self.eta_arg!r}, eta_prime={self.eta_prime!r})"


# ---- lem4 ----------------------------------------------------------------------------------

def theo2_00_bound(eta: float, n: int, r_max: float, v: float, eps: float) -> float:
    """The right-hand side of `theo2_00` (the K -> infinity limit the proof needs L above)."""
    if n % 2 == 0 or eps > 1.0 / n:
        m = math.floor(PI / (2 * eta) - 0.5)
        return 2 * r_max + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(m + 1))
    m = math.floor(PI / (2 * eta) + math.asin(1.0 / (n - 1)) / eta - 0.5)
    return 3 * r_max + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(m + 1))


def lem4_times(eta: float, n: int, r_max: float, v: float, L: float, eps: float, K: int,
               halves: bool = False) -> dict:
    """`App_lem4`'s times for a given K (delta = eta/(2K) throughout):
    t0 = ceil(L / (2 v sin(eta/K))) (gather on x_2 = L/2);
    Case I (n even, eps > 1/n or ``halves``): t1 = t0 + floor(r_max / (2 v sin(eta/2 - eta/K))) + 1,
        t2 = max(t1 + ceil(((pi - eta) K + eta) / (2 (K-1) eta)), t1 + 1);
    Case II: t3 = t0 + floor(r_max / (v (sin(eta/2 - eta/K) - sin(eta/(2K))))) + 1,
        t4 = max(t3 + ceil(((c_n - eta/2) K + eta/2) / ((K-1) eta)), t3 + 1)."""
    t0 = math.ceil(L / (2 * v * math.sin(eta / K)))
    case1 = n % 2 == 0 or eps > 1.0 / n or halves
    if case1:
        t_sep = t0 + math.floor(r_max / (2 * v * math.sin(eta / 2 - eta / K))) + 1
        T = max(t_sep + math.ceil(((PI - eta) * K + eta) / (2 * (K - 1) * eta)), t_sep + 1)
        c = PI / 2
    else:
        t_sep = t0 + math.floor(
            r_max / (v * (math.sin(eta / 2 - eta / K) - math.sin(eta / (2 * K))))) + 1
        c = c_n(n)
        T = max(t_sep + math.ceil(((c - eta / 2) * K + eta / 2) / ((K - 1) * eta)), t_sep + 1)
    return {"t0": t0, "t_sep": t_sep, "T": T, "c": c, "case": 1 if case1 else 2}


def _excursion(eta: float, v: float, K: int, tm: dict, cap: float, floor: float
               ) -> tuple[float, float]:
    """(D, s_min): a bound on how far any agent of a moving group gets from x_2 = L/2 before
    the last step of the steering phase, and the least vertical speed / v of such an agent in
    that phase (from the heading envelopes of `lem4_8`, `lem4_9_1`; [floor, cap] = the final
    band of the climbing group)."""
    D = v * math.sin(2 * eta / K) + (tm["t_sep"] - tm["t0"]) * v * math.sin(eta / 2)
    lo, hi = eta / 2 - eta / K, eta / 2
    s_min = math.inf
    for _ in range(1, tm["T"] - tm["t_sep"]):
        lo = min(lo + eta * (1 - 1 / K), floor)
        hi = min(hi + eta, cap)
        D += v * sin_max(lo, hi)
        s_min = min(s_min, sin_min(lo, hi))
    return D, s_min


def lem4_K_ok(eta: float, n: int, r_max: float, v: float, L: float, eps: float, K: int,
              halves: bool = False, spread_cap: float | None = None) -> tuple[bool, str]:
    """Whether the finite-K version of `App_lem4`'s argument holds (the proof takes
    K -> infinity; here every inequality is checked with K's own times):
    the groups stay apart across the box, 2 D + r_max < L (Case I) or 2 D + r_max < L with the
    middle agent slower than the climbing group (Case II); and phi <= eps at the end:
    2 sin(eta/(4K)) <= eps (n even, Case II), 2 sin(eta/(4K)) + 1/n <= eps (n odd, Case I).
    ``spread_cap``: the band top used by `lem4_new` (pi/2 + eta/K) instead of c + eta/(2K)."""
    if K < 4:
        return False, f"K = {K} < 4"
    tm = lem4_times(eta, n, r_max, v, L, eps, K, halves)
    d = eta / (2 * K)
    if spread_cap is None:
        cap, floor = tm["c"] + d, tm["c"] - d
    else:
        cap, floor = spread_cap, PI / 2 - eta / K
    D, s_min = _excursion(eta, v, K, tm, cap, floor)
    if not 2 * D + r_max < L:
        return False, f"2 D + r_max = {2 * D + r_max:.6g} >= L = {L}"
    if tm["case"] == 2 and not (s_min >= math.sin(d) and cap < PI):
        return False, "the middle agent may climb faster than its neighbours' group"
    if spread_cap is None and not halves:
        phi = 2 * math.sin(d / 2) + (1.0 / n if (n % 2 == 1 and tm["case"] == 1) else 0.0)
        if not phi <= eps:
            return False, f"final phi bound {phi:.6g} > eps = {eps}"
    return True, ""


def lem4_min_K(eta: float, n: int, r_max: float, v: float, L: float, eps: float,
               halves: bool = False, spread_cap_of_K=None) -> int | None:
    """The smallest K in [4, K_MAX] for which ``lem4_K_ok`` holds, or None."""
    for K in range(4, K_MAX + 1):
        cap = spread_cap_of_K(K) if spread_cap_of_K else None
        if lem4_K_ok(eta, n, r_max, v, L, eps, K, halves, cap)[0]:
            return K
    return None


def gather_rule(aligned: np.ndarray, x2: np.ndarray, level, eta: float, K: int):
    """`lem4_1` (and `result_4` with level 3L/4 or L/4): u = -3eta/(2K) - thetã if x_2 >= level,
    3eta/(2K) - thetã otherwise; returns (u, goal heading)."""
    goal = np.where(x2 >= level, -1.5 * eta / K, 1.5 * eta / K)
    return goal - aligned, goal


class Lem4Direct(Policy):
    """`lem4`'s construction (`App_lem4`) with the eta given, no prelude; see ``Lem4``."""

    name = "lem4"
    lemma = "lem4"

    def __init__(self, eps: float = 0.1, K: int | None = None, eta: float | None = None,
                 halves: bool = False) -> None:
        super().__init__()
        self.eps, self.K, self.eta_arg, self.halves = eps, K, eta, halves

    def _K(self, params: VicsekParams) -> int:
        eta = effective_eta(params, self.eta_arg, "lem4")
        eps = _eps(self.eps, "lem4")
        args = (eta, params.n, params.r_max, params.v, params.L, eps)
        if self.K is not None:
            K = int(self.K)
            ok, why = lem4_K_ok(*args, K, self.halves)
            if not ok:
                raise ValueError(f"lem4: K = {self.K!r} is invalid for these parameters: {why}")
            return K
        K = lem4_min_K(*args, self.halves)
        if K is None:
            lim = theo2_00_bound(eta, params.n, params.r_max, params.v, eps)
            raise ValueError(
                f"lem4: params.L = {params.L!r} is invalid: no K in [4, {K_MAX}] makes the proof "
                f"work; `theo2_00` needs L > {lim:.6g} (and finite K needs some margin)")
        return K

    def check(self, params: VicsekParams) -> None:
        if params.boundary != "periodic":
            raise ValueError(f"lem4: params.boundary = {params.boundary!r} is invalid: `lem4` is "
                             "the periodic-box lemma; use lem3 on the open plane")
        _eps(self.eps, "lem4")
        eta = effective_eta(params, self.eta_arg, "lem4")
        if not direct_eta_ok(params.system, eta):
            lim = "< pi/2" if params.system == "I" else "<= pi"
            raise ValueError(f"lem4: eta = {eta!r} is invalid for the direct construction on "
                             f"System {params.system}: needs eta {lim} (Lem4 adds an order prelude)")
        self._K(params)

    def _times(self, params: VicsekParams) -> dict:
        eta = effective_eta(params, self.eta_arg, "lem4")
        K = self._K(params)
        tm = lem4_times(eta, params.n, params.r_max, params.v, params.L, self.eps, K, self.halves)
        tm["K"] = K
        return tm

    def bound(self, params: VicsekParams | None = None) -> int:
        return self._times(params or self.params)["T"]

    def in_start(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return in_S1(state.headings, effective_eta(params, self.eta_arg, "lem4"))

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        return in_S2(state.headings, _eps(self.eps, "lem4"))

    def _reset(self, params, state) -> None:
        self.eta = effective_eta(params, self.eta_arg, "lem4")
        self.tm = self._times(params)
        self.group = None

    def _act(self, state, aligned, t):
        eta, tm, K, L = self.eta, self.tm, self.tm["K"], self.params.L
        d = eta / (2 * K)
        delta = np.full_like(aligned, d)
        if t < tm["t0"]:
            u, goal = gather_rule(aligned, state.positions[..., 1], L / 2, eta, K)
            self._set_goal(goal)
            return u, delta
        if self.group is None:
            n = self.n
            if tm["case"] == 1:
                top = (n + 1) // 2
                g = groups_by_height(state.positions, (top, n - top))
                self.group = np.where(g == 0, 1, 2)
            else:
                h = (n - 1) // 2
                self.group = np.choose(groups_by_height(state.positions, (h, 1, h)), [1, 3, 2])
        A1, A2 = self.group == 1, self.group == 2
        if t < tm["t_sep"]:
            # `lem4_4_a`: u = +-(eta/2 - eta/(2K)) - thetã; A3: -thetã.
            goal = np.where(A1, eta / 2 - d, np.where(A2, -eta / 2 + d, 0.0))
            self._set_goal(goal)
            return goal - aligned, delta
        c = tm["c"]
        # `lem4_6`, `lem4_7` (c = pi/2) or `lem4_15`, `lem4_16` (c = c_n).
        uu, _ = steer_up(aligned, c, c + d - eta, eta - d, d, d)
        ud, _ = steer_down(aligned, -c, -c - d + eta, eta - d, d, d)
        self._set_goal(np.where(A1, c, np.where(A2, -c, 0.0)))
        return np.where(A1, uu, np.where(A2, ud, -aligned)), delta


class Lem4(Planned):
    """`lem4` (proof `App_lem4`): disorder in the periodic box, S1_eta -> S2_eps.

    Start: S1_eta. Preconditions: periodic boundary; eps in (0, 1); L above `theo2_00`:
    L > 2 r_max + 2 v sum_{k=0}^{floor(pi/(2eta) - 1/2)} sin(eta/2 + k eta) if n is even or
    eps > 1/n, else L > 3 r_max + 2 v sum_{k=0}^{floor(c_n/eta - 1/2)} sin(eta/2 + k eta)
    (``theo2_00_bound``; the proof's Case II text writes 2 r_max, its statement 3 r_max: the
    three groups need 3). The proof takes K -> infinity; K here is the smallest integer >= 4 for
    which every inequality of the proof holds at that K (``lem4_K_ok``), or the K given.
    Target: S2_eps at T = t2 (Case I) or t4 (Case II), ``lem4_times``.
    Construction (delta = eta/(2K) throughout): gather everybody onto x_2 = L/2 (`lem4_1`,
    t < t0), split by height, separate (`lem4_4_a`), steer to +-pi/2 (`lem4_6`, `lem4_7`) or to
    +-c_n and 0 (`lem4_15`, `lem4_16`). Prelude for large eta as in ``Lem3``.
    """

    name = "lem4"
    lemma = "lem4"

    def __init__(self, eps: float = 0.1, K: int | None = None, eta: float | None = None,
                 eta_prime: float | None = None, halves: bool = False) -> None:
        super().__init__()
        self.eps, self.K, self.eta_arg, self.eta_prime, self.halves = eps, K, eta, eta_prime, halves

    def _plan(self, params: VicsekParams) -> Policy:
        eta = effective_eta(params, self.eta_arg, "lem4")
        if direct_eta_ok(params.system, eta):
            return Lem4Direct(self.eps, self.K, eta, halves=self.halves)
        ep = self.eta_prime if self.eta_prime is not None else _default_eta_prime(params.system, eta)
        if not direct_eta_ok(params.system, ep):
            raise ValueError(f"lem4: eta_prime = {ep!r} is invalid: must be < pi/2 (System I) or "
                             "<= pi (System II)")
        return Sequence([Order(alpha=ep), Lem4Direct(self.eps, self.K, ep, halves=self.halves)],
                        name="lem4",
                        lemma="lem1_2 then lem4" if params.system == "I" else "lem1 then lem4")

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"

    def __repr__(self) -> str:
        return f"Lem4(eps={self.eps!r}, K={self.K!r}, eta={self.eta_arg!r})"
