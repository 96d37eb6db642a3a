"""``switch`` (order and disorder forever, what `result_1` / `result_3` rest on), ``zero``
(u = 0) and ``random`` (uniformly random admissible actions)."""

from __future__ import annotations

import numpy as np

from agents.base import Planned, Policy
from agents.disorder import Lem3, Lem4
from agents.order import Order, effective_eta
from agents.sequence import Sequence
from vicsek_env.core.metrics import lem2_threshold, order_parameter
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.targets import TARGET_TOL

__all__ = ["Switch", "Zero", "RandomPolicy"]


class Switch(Planned):
    """``switch`` (`result_1`, `result_3`): order, then disorder, then order, ... forever.

    Start: any state. Preconditions: those of the order controller (System I: eta > pi/2 - pi/n)
    and of the disorder one (`lem3` open, `lem4` periodic with L above `theo2_00`); eps in (0, 1).
    Targets, alternately: Sbar_eps = {phi >= 1 - eps} within the order time (the order phase
    reaches S1_alpha with alpha = min(eta, arccos((1 - eps)^2)), inside Sbar_eps by `lem2`, and
    inside the disorder lemma's start S1_eta), then S2_eps = {phi <= eps} within the disorder
    time. ``bound`` is one cycle; ``half_times`` the two halves; ``in_target`` is S2_eps.
    """

    name = "switch"
    lemma = "result_1"

    def __init__(self, eps: float = 0.1, K: int | None = None, eta: float | None = None) -> None:
        super().__init__()
        self.eps, self.K, self.eta_arg = eps, K, eta

    def _parts(self, params: VicsekParams) -> tuple[Policy, Policy]:
        eta = effective_eta(params, self.eta_arg, "switch")
        alpha = min(eta, lem2_threshold(self.eps))
        order = Order(alpha=alpha, eta=self.eta_arg)
        dis = (Lem3(self.eps, self.eta_arg) if params.boundary == "open"
               else Lem4(self.eps, self.K, self.eta_arg))
        return order, dis

    def half_times(self, params: VicsekParams | None = None) -> tuple[int, int]:
        p = params or self.params
        o, d = self._parts(p)
        return o.bound(p), d.bound(p)

    def _plan(self, params: VicsekParams) -> Policy:
        o, d = self._parts(params)
        seq = Sequence([o, d], repeat=True, name="switch", lemma="result_1")
        seq.in_target = d.in_target
        return seq

    def in_ordered(self, params: VicsekParams, state) -> np.ndarray:
        return order_parameter(state.headings) >= 1 - self.eps - TARGET_TOL


class Zero(Policy):
    """``zero``: u = 0 with delta = ``delta`` (default eta: with uniform b the controlled step
    is then exactly the noisy System I / II; delta = eta is the closed end of the env's
    (0, eta]). No lemma, no target, no bound."""

    name = "zero"
    local = True

    def __init__(self, delta: float | None = None) -> None:
        super().__init__()
        self.delta = delta

    def check(self, params):
        eta = effective_eta(params, None, "zero")
        if self.delta is not None and not (0 < float(self.delta) <= eta):
            raise ValueError(f"zero: delta = {self.delta!r} is invalid: must be in (0, eta]")

    def _reset(self, params, state):
        self.d = params.eta if self.delta is None else float(self.delta)

    def _act(self, state, aligned, t):
        self._set_goal(aligned)
        return np.zeros_like(aligned), np.full_like(aligned, self.d)


class RandomPolicy(Policy):
    """``random``: delta_i uniform on [delta_low, delta_high] * eta, then u_i uniform on
    [-(eta - delta_i), eta - delta_i], independently per agent and step, from
    ``np.random.default_rng(seed)`` (re-seeded at every reset)."""

    name = "random"
    local = True

    def __init__(self, seed: int | None = 0, delta_low: float = 0.05,
                 delta_high: float = 0.95) -> None:
        super().__init__()
        self.seed, self.lo, self.hi = seed, float(delta_low), float(delta_high)

    def check(self, params):
        if not (0 < self.lo <= self.hi < 1):
            raise ValueError(f"random: delta_low, delta_high = {self.lo!r}, {self.hi!r} are "
                             "invalid: need 0 < delta_low <= delta_high < 1 (fractions of eta)")

    def _reset(self, params, state):
        self.rng = np.random.default_rng(self.seed)

    def _act(self, state, aligned, t):
        eta = self.params.eta
        delta = eta * self.rng.uniform(self.lo, self.hi, aligned.shape)
        u = (eta - delta) * self.rng.uniform(-1.0, 1.0, aligned.shape)
        self._set_goal(aligned + u)
        return u, delta
