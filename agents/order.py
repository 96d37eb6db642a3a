"""Order controllers: `lem1` (System II) and `lem1_2` (System I), and ``order`` picking one.

Both reach S1_alpha = {max_i |theta_i| <= alpha / 2} from any state. Under periodic
boundaries they hold unchanged ("with the same proofs", Section `mrs_2`): neither uses
positions.
"""

from __future__ import annotations

import math

import numpy as np

from agents.base import PI, Policy, lem1_rule
from vicsek_env.core.dynamics import VicsekState, wrap_angle
from vicsek_env.core.metrics import covering_arc_center
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import in_S1

__all__ = ["Lem1", "Lem1_2", "Order", "lem1_bound", "lem1_2_bound", "effective_eta"]


def effective_eta(params: VicsekParams, eta: float | None, who: str) -> float:
    """The eta the formulas use: ``params.eta`` or a given smaller one.

    A controller designed for eta' <= eta is admissible for eta, since
    [-eta' + delta, eta' - delta] is inside [-eta + delta, eta - delta]."""
    if eta is None:
        e = params.eta
    else:
        e = float(eta)
        if not (0 < e <= params.eta):
            raise ValueError(f"{who}: eta = {eta!r} is invalid: must be in (0, params.eta = "
                             f"{params.eta!r}]")
    if not (e > 0 and math.isfinite(e)):
        raise ValueError(f"{who}: params.eta = {params.eta!r} is invalid: the control view needs "
                         "a noise with a finite eta > 0")
    return e


def _alpha(alpha: float | None, eta: float, who: str) -> float:
    if alpha is None:
        return eta
    a = float(alpha)
    if not (a > 0 and math.isfinite(a)):
        raise ValueError(f"{who}: alpha = {alpha!r} is invalid: must be a finite angle > 0")
    return a


def lem1_bound(eta: float, alpha: float) -> int:
    """`lem1`: t1 = ceil((2 pi - alpha) / eta) with alpha reduced to (0, eta] (the proof's
    "without loss of generality": S1_eta is inside S1_alpha for alpha > eta); 0 if alpha >= 2 pi
    (every state is in S1_alpha)."""
    a = min(alpha, eta)
    if alpha >= 2 * PI:
        return 0
    return max(0, math.ceil((2 * PI - a) / eta))


class Lem1(Policy):
    """`lem1`: order for System II (protocol `model2`), purely local.

    Start: any state. Preconditions: System II; any n >= 2, eta > 0, L, r_max, boundary.
    Target: S1_alpha, reached at t1 = ceil((2 pi - alpha) / eta) (``lem1_bound``) and kept
    afterwards (`lem1_7`). Control (`lem1_1`, alpha taken in (0, eta]):
        (delta, u) = (eta/4, -3eta/4)    if thetã > eta - alpha/2
                     (alpha/2, -thetã)   if thetã in [alpha/2 - eta, eta - alpha/2]
                     (eta/4, 3eta/4)     if thetã < alpha/2 - eta.
    System II's thetã_i is a weighted mean, so it lies in [theta_min, theta_max]; that is all
    the proof uses (any weights with f_ii > 0 qualify).
    """

    name = "lem1"
    lemma = "lem1"
    local = True

    def __init__(self, alpha: float | None = None, eta: float | None = None) -> None:
        super().__init__()
        self.alpha, self.eta_arg = alpha, eta

    def check(self, params: VicsekParams) -> None:
        if params.system != "II":
            raise ValueError(f"lem1: params.system = {params.system!r} is invalid: `lem1` is "
                             "proven for System II (protocol model2); use lem1_2 for System I")
        effective_eta(params, self.eta_arg, "lem1")
        _alpha(self.alpha, params.eta, "lem1")

    def bound(self, params: VicsekParams | None = None) -> int:
        p = params or self.params
        eta = effective_eta(p, self.eta_arg, "lem1")
        return lem1_bound(eta, _alpha(self.alpha, eta, "lem1"))

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        eta = effective_eta(params, self.eta_arg, "lem1")
        return in_S1(state.headings, _alpha(self.alpha, eta, "lem1"))

    def _reset(self, params, state) -> None:
        self.eta = effective_eta(params, self.eta_arg, "lem1")
        self.a = min(_alpha(self.alpha, self.eta, "lem1"), self.eta)

    def _act(self, state, aligned, t):
        self._set_goal(np.zeros_like(aligned))
        return lem1_rule(aligned, self.eta, self.a)

    def __repr__(self) -> str:
        return f"Lem1(alpha={self.alpha!r}, eta={self.eta_arg!r})"


def lem1_2_constants(eta: float, n: int, alpha: float) -> dict:
    """eps1, eps2, t1, t2 of `lem1_2`'s proof."""
    eps1 = min((eta - PI / 2 + PI / n) / 3.0, PI / 8)
    eps2 = min(PI / 8, eta / 4.0, alpha / 2.0)
    t1 = math.ceil((PI / 2 - eta + eps2) / (eta - 2 * eps2)) + 2
    t2 = math.ceil(PI / (eta - 2 * eps2)) + t1
    return {"eps1": eps1, "eps2": eps2, "t1": t1, "t2": t2}


def lem1_2_bound(eta: float, n: int, alpha: float) -> int:
    """`lem1_2`: t2 = t1 + ceil(pi / (eta - 2 eps2)), t1 = ceil((pi/2 - eta + eps2) /
    (eta - 2 eps2)) + 2, eps2 = min(pi/8, eta/4, alpha/2)."""
    return lem1_2_constants(eta, n, alpha)["t2"]


class Lem1_2(Policy):
    """`lem1_2`: order for System I (protocol `model2_new`).

    Start: any state. Preconditions: System I and eta > pi/2 - pi/n; any L, r_max, boundary.
    Target: S1_alpha at t2 (``lem1_2_bound``). Three phases (theta* = midpoint of the shortest
    arc covering the thetã_i(0), per copy; rel = thetã - theta* wrapped):
      t = 0: delta = eps1 = min((eta - pi/2 + pi/n)/3, pi/8),
             u = -2 eps1 - (n-2)/(2(n-1)) rel if rel >= 0, 2 eps1 - (n-2)/(2(n-1)) rel if rel < 0:
             every heading lands within pi/2 - eps1 of theta*;
      1 <= t < t1: delta = eps2, u = -eta + eps2 if rel > eta - eps2, -rel if |rel| <= eta - eps2,
             eta - eps2 if rel < eps2 - eta (the proof's zones (eta - eps2, pi/2) etc.
             extended to the whole circle; the proof shows rel stays in (-pi/2, pi/2));
      t >= t1: delta = eps2, u = eta - eps2 if thetã in [-pi - eps2, eps2 - eta) (thetã read
             in [-pi - eps2, pi - eps2): the headings near -pi may have wrapped to near pi),
             else -thetã. The proof assumes theta* in [-pi, 0]; otherwise this runs on the
             mirror image -theta (System I commutes with theta -> -theta), i.e. u is negated.
    The first step needs the shortest covering arc of the thetã_i(0) to be at most
    2 pi (1 - 1/n), true for any n headings; that is where eta > pi/2 - pi/n comes in.
    """

    name = "lem1_2"
    lemma = "lem1_2"

    def __init__(self, alpha: float | None = None, eta: float | None = None) -> None:
        super().__init__()
        self.alpha, self.eta_arg = alpha, eta

    def check(self, params: VicsekParams) -> None:
        if params.system != "I":
            raise ValueError(f"lem1_2: params.system = {params.system!r} is invalid: `lem1_2` is "
                             "proven for System I (protocol model2_new); use lem1 for System II")
        eta = effective_eta(params, self.eta_arg, "lem1_2")
        need = PI / 2 - PI / params.n
        if not eta > need:
            raise ValueError(f"lem1_2: eta = {eta!r} is invalid: `lem1_2` needs eta > pi/2 - pi/n "
                             f"= {need!r} for n = {params.n}")
        _alpha(self.alpha, eta, "lem1_2")

    def bound(self, params: VicsekParams | None = None) -> int:
        p = params or self.params
        eta = effective_eta(p, self.eta_arg, "lem1_2")
        return lem1_2_bound(eta, p.n, _alpha(self.alpha, eta, "lem1_2"))

    def in_target(self, params: VicsekParams, state: VicsekState) -> np.ndarray:
        eta = effective_eta(params, self.eta_arg, "lem1_2")
        return in_S1(state.headings, _alpha(self.alpha, eta, "lem1_2"))

    def _reset(self, params, state) -> None:
        self.eta = effective_eta(params, self.eta_arg, "lem1_2")
        self.c = lem1_2_constants(self.eta, params.n, _alpha(self.alpha, self.eta, "lem1_2"))
        self.theta_star = None

    def _act(self, state, aligned, t):
        eta, n, c = self.eta, self.n, self.c
        if t == 0 or self.theta_star is None:
            self.theta_star = covering_arc_center(aligned)  # (B,)
            # theta* in [-pi, 0]: as in the proof; else work on the mirror image.
            self.sign = np.where(self.theta_star <= 0, 1.0, -1.0)
        ts = self.theta_star[:, None]
        if t == 0:
            e1 = c["eps1"]
            rel = wrap_angle(aligned - ts)
            k = (n - 2) / (2.0 * (n - 1))
            u = np.where(rel >= 0, -2 * e1, 2 * e1) - k * rel
            self._set_goal(np.broadcast_to(ts, aligned.shape))
            return u, np.full_like(aligned, e1)
        e2 = c["eps2"]
        delta = np.full_like(aligned, e2)
        if t < c["t1"]:
            rel = wrap_angle(aligned - ts)
            u = np.where(rel > eta - e2, -eta + e2, np.where(rel < e2 - eta, eta - e2, -rel))
            self._set_goal(np.broadcast_to(ts, aligned.shape))
            return u, delta
        s = self.sign[:, None]
        y = wrap_angle(s * aligned)
        # thetã in [-pi - eps2, eps2 - eta), with thetã read in [-pi - eps2, pi - eps2) (the
        # proof's headings lie within eps2 of theta* in [-pi, 0]); they sit exactly on
        # -pi - eps2 when theta* = -pi, which rounding may put a hair outside: 1e-9 of slack.
        # For eta > pi + 2 eps2 the zone is empty and -thetã is admissible everywhere.
        y_low = np.where(y >= PI - e2 - 1e-9, y - 2 * PI, y)
        far = y_low < e2 - eta
        u_y = np.where(far, eta - e2, -y)
        self._set_goal(np.zeros_like(aligned), tie=-s * np.ones_like(aligned))
        return s * u_y, delta

    def __repr__(self) -> str:
        return f"Lem1_2(alpha={self.alpha!r}, eta={self.eta_arg!r})"


class Order(Policy):
    """``order``: `lem1` for System II, `lem1_2` for System I (chosen at reset), alpha as given."""

    name = "order"
    lemma = "lem1 / lem1_2"

    def __init__(self, alpha: float | None = None, eta: float | None = None) -> None:
        super().__init__()
        self.alpha, self.eta_arg = alpha, eta

    def _inner(self, params: VicsekParams) -> Policy:
        cls = Lem1 if params.system == "II" else Lem1_2
        return cls(alpha=self.alpha, eta=self.eta_arg)

    def check(self, params):
        self._inner(params).check(params)

    def bound(self, params=None):
        p = params or self.params
        return self._inner(p).bound(p)

    def in_target(self, params, state):
        return self._inner(params).in_target(params, state)

    def _reset(self, params, state):
        self.inner = self._inner(params)
        self.inner.reset(params, state)
        self.lemma = self.inner.lemma

    def _act(self, state, aligned, t):
        out = self.inner.act(state, aligned, t)
        self._goal, self._tie = self.inner._goal, self.inner._tie
        return out

    def __repr__(self) -> str:
        return f"Order(alpha={self.alpha!r}, eta={self.eta_arg!r})"
