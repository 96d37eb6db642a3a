"""Turn, vortex, bifurcation and merging (`turn_1`, `vortex_1`, `turn_2`, `vortex_2`; proofs
`App_result_2`, `App_result_4`)."""

from __future__ import annotations

import math

import numpy as np

from agents.base import PI, Planned, Policy, steer_up
from agents.disorder import Lem3, Lem4
from agents.order import Order, effective_eta
from agents.sequence import Sequence
from vicsek_env.core.dynamics import wrap_angle
from vicsek_env.core.metrics import covering_arc
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import TARGET_TOL

__all__ = ["Turn", "Vortex", "BifurcateMerge", "turn_time", "turn_time_paper"]


def turn_time(eta: float, K: int, eps: float) -> int:
    """Steps for the turn of `turn_1` from S1_eps to pi/2 +- eta/(2K).

    The lowest heading starts at -eps/2 and gains at least eta (1 - 1/K) per step until it
    passes the switch point pi/2 + eta/(2K) - eta, then lands in the band:
    T = max(ceil(((pi + eps - 2 eta) K + eta) / (2 (K-1) eta)), 0) + 1
      = ceil(((pi + eps) K - eta) / (2 (K-1) eta)) when the first term is >= 0.
    The paper's T = ceil(((pi - eps) K + eta) / (2 (K-1) eta)) counts from +eps/2 and is one
    step short for some eps (e.g. eta = eps = 0.5, K = 8: 4 instead of 5); see docs."""
    k = math.ceil(((PI + eps - 2 * eta) * K + eta) / (2 * (K - 1) * eta))
    return max(k, 0) + 1


def turn_time_paper(eta: float, K: int, eps: float) -> int:
    """The paper's T = ceil(((pi - eps) K + eta) / (2 (K-1) eta)) (for comparison)."""
    return math.ceil(((PI - eps) * K + eta) / (2 * (K - 1) * eta))


class Turn(Policy):
    """`turn_1` / `turn_2`: turn a synchronised flock by pi/2, for System I and II.

    Start: S1_eps around ``start`` (max_i |theta_i - start| <= eps/2; start = 0 for System II).
    Preconditions: integer K >= 2; eps in (0, pi - eta/K) (the turning flock then stays inside
    an arc shorter than pi, which System I's thetã needs); any n, L, r_max, boundary (positions
    are not used: any interaction graph works). Target: every theta_i in
    start + pi/2 +- eta/(2K) at T = ``turn_time(eta, K, eps)``; during the turn
    d_theta(t) <= eps + t eta/K (the agents stay nearly synchronised).
    Control: delta = eta/(2K); u = eta - eta/(2K) if thetã < pi/2 + eta/(2K) - eta, else
    pi/2 - thetã (angles relative to ``start``). Afterwards the flock is held at the new
    heading (the same rule).
    """

    name = "turn"
    lemma = "turn_1"

    def __init__(self, K: int = 8, eps: float | None = None, start: float = 0.0,
                 eta: float | None = None) -> None:
        super().__init__()
        self.K, self.eps, self.start, self.eta_arg = K, eps, float(start), eta

    def _consts(self, params: VicsekParams) -> tuple[float, int, float]:
        eta = effective_eta(params, self.eta_arg, "turn")
        if isinstance(self.K, bool) or not isinstance(self.K, (int, np.integer)) or self.K < 2:
            raise ValueError(f"turn: K = {self.K!r} is invalid: must be an integer >= 2")
        eps = eta if self.eps is None else float(self.eps)
        if not (0 < eps < PI - eta / self.K):
            raise ValueError(f"turn: eps = {eps!r} is invalid: must be in (0, pi - eta/K) = "
                             f"(0, {PI - eta / self.K!r})")
        return eta, int(self.K), eps

    def check(self, params: VicsekParams) -> None:
        self._consts(params)
        if params.system == "II" and self.start != 0.0:
            raise ValueError(f"turn: start = {self.start!r} is invalid for System II: its linear "
                             "mean breaks where headings cross +-pi; only start = 0")

    def bound(self, params: VicsekParams | None = None) -> int:
        eta, K, eps = self._consts(params or self.params)
        return turn_time(eta, K, eps)

    def in_start(self, params, state) -> np.ndarray:
        eta, K, eps = self._consts(params)
        rel = wrap_angle(state.headings - self.start)
        return np.max(np.abs(rel), axis=-1) <= eps / 2 + TARGET_TOL

    def start_set_text(self) -> str:
        return "S1_eps around the start heading: max_i |theta_i - start| <= eps/2"

    def in_target(self, params, state) -> np.ndarray:
        eta, K, eps = self._consts(params)
        rel = wrap_angle(state.headings - self.start - PI / 2)
        return np.max(np.abs(rel), axis=-1) <= eta / (2 * K) + TARGET_TOL

    def sync_bound(self, params: VicsekParams, t: int) -> float:
        """The d_theta envelope during the turn: eps + min(t, T) eta / K."""
        eta, K, eps = self._consts(params)
        return eps + min(t, turn_time(eta, K, eps)) * eta / K

    def _reset(self, params, state):
        self.eta_, self.K_, self.eps_ = self._consts(params)

    def _act(self, state, aligned, t):
        eta, K = self.eta_, self.K_
        d = eta / (2 * K)
        rel = wrap_angle(aligned - self.start)
        u, _ = steer_up(rel, PI / 2, PI / 2 + d - eta, eta - d, d, d)
        self._set_goal(np.full_like(aligned, self.start + PI / 2))
        return u, np.full_like(aligned, d)


class Vortex(Planned):
    """`vortex_1` / `vortex_2`: ``turns`` successive turns by pi/2 (System I only).

    Start: S1_eps around 0. Preconditions: System I (rotation-equivariant: each turn runs
    `turn_1` in the frame rotated by the previous turns; System II's linear mean breaks at
    +-pi); K >= 2; eps as for ``Turn``. Target: every theta_i in turns * pi/2 +- eta/(2K)
    (mod 2 pi), at the sum of the turn times (turn 1 from S1_eps, the others from the band of
    width eta/K); the mean heading has then turned by turns * pi/2 (> 2 pi for turns >= 5: a
    vortex), the flock nearly synchronised throughout.
    """

    name = "vortex"
    lemma = "vortex_1"

    def __init__(self, turns: int = 5, K: int = 8, eps: float | None = None,
                 eta: float | None = None) -> None:
        super().__init__()
        self.turns, self.K, self.eps, self.eta_arg = turns, K, eps, eta

    def _plan(self, params: VicsekParams) -> Policy:
        if params.system != "I":
            raise ValueError(f"vortex: params.system = {params.system!r} is invalid: vortices are "
                             "proven for System I only (System II's linear mean breaks at +-pi)")
        if isinstance(self.turns, bool) or not isinstance(self.turns, (int, np.integer)) \
                or self.turns < 1:
            raise ValueError(f"vortex: turns = {self.turns!r} is invalid: must be an integer >= 1")
        eta = effective_eta(params, self.eta_arg, "vortex")
        band = eta / self.K  # each turn ends in pi/2 +- eta/(2K): S1 of width eta/K
        parts = [Turn(self.K, self.eps, 0.0, self.eta_arg)]
        parts += [Turn(self.K, band, float(wrap_angle(k * PI / 2)), self.eta_arg)
                  for k in range(1, self.turns)]
        seq = Sequence(parts, name="vortex", lemma="vortex_1")
        seq.in_target = parts[-1].in_target
        return seq

    def start_set_text(self) -> str:
        return "S1_eps: max_i |theta_i| <= eps/2"


class BifurcateMerge(Planned):
    """Bifurcation then merging (`turn_1`, `turn_2`): split, then order again.

    Start: S1_eta. Preconditions: those of the split (`lem3` on the open plane, `lem4` in the
    box, both with two halves of sizes ceil(n/2), floor(n/2)) and of the order controller
    (`lem1` for System II; `lem1_2`, eta > pi/2 - pi/n, for System I).
    Events: bifurcation at ``split_time``: the halves head to +pi/2 and -pi/2, each nearly
    synchronised (within the split's band); merging at ``bound``: S1_alpha again.
    """

    name = "bifurcate_merge"
    lemma = "turn_1 (bifurcation, merging)"

    def __init__(self, eps: float = 0.1, alpha: float | None = None, K: int | None = None,
                 eta: float | None = None) -> None:
        super().__init__()
        self.eps, self.alpha, self.K, self.eta_arg = eps, alpha, K, eta

    def split(self, params: VicsekParams) -> Policy:
        if params.boundary == "open":
            return Lem3(self.eps, self.eta_arg, halves=True)
        return Lem4(self.eps, self.K, self.eta_arg, halves=True)

    def split_time(self, params: VicsekParams | None = None) -> int:
        p = params or self.params
        return self.split(p).bound(p)

    def _plan(self, params: VicsekParams) -> Policy:
        merge = Order(alpha=self.alpha, eta=self.eta_arg)
        seq = Sequence([self.split(params), merge], name="bifurcate_merge",
                       lemma="lem3/lem4 split then lem1/lem1_2")
        seq.in_target = merge.in_target
        return seq

    def start_set_text(self) -> str:
        return "S1_eta: max_i |theta_i| <= eta/2"


def bifurcated(headings: np.ndarray, groups: np.ndarray, width: float) -> np.ndarray:
    """(B,) bool: groups 1 and 2 are each within an arc of ``width`` and their circular means
    differ by more than pi - width."""
    out = []
    for h, g in zip(headings, groups):
        a, b = h[g == 1], h[g == 2]
        ok = covering_arc(a) <= width + TARGET_TOL and covering_arc(b) <= width + TARGET_TOL
        ma = math.atan2(np.sin(a).sum(), np.cos(a).sum())
        mb = math.atan2(np.sin(b).sum(), np.cos(b).sum())
        ok = ok and abs(float(wrap_angle(np.array(ma - mb)))) >= PI - width - TARGET_TOL
        out.append(ok)
    return np.array(out)
