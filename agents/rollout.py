"""Controlled rollouts of a policy over the simulator core, under chosen uncertainties b.

    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)),   |b_i(t)| <= delta_i(t)

Uncertainty models (per copy, so one batched call covers several): "zero" (b = 0), "uniform"
(b ~ U[-delta, delta]), "plus" (b = +delta), "minus" (b = -delta), "extreme" (b = +-delta with
a fair random sign per agent and step) and "adversary" (b = s delta with s the policy's
``adverse_sign``: each step, the sign that works against the controller's goal).

The step goes through the core: thetã from ``aligned_headings`` (what the policy sees) and
``advance`` with it, bitwise the same as ``vicsek_env.core.dynamics.step(state, u + b, params)``
(which recomputes thetã).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from dataclasses import dataclass

import numpy as np

from agents.base import Policy
from vicsek_env.core.dynamics import VicsekState, advance, aligned_headings
from vicsek_env.core.params import VicsekParams

__all__ = ["UNCERTAINTIES", "Rollout", "rollout", "aligned_of", "draw_uncertainty"]

UNCERTAINTIES = ("zero", "uniform", "plus", "minus", "extreme", "adversary")


def aligned_of(state: VicsekState, params: VicsekParams) -> np.ndarray:
    """thetã(t) of every copy: (B, n)."""
    return aligned_headings(state.headings, state.positions, state.radii, system=params.system,
                            box=params.box, weights=params.weights)


def draw_uncertainty(modes: np.ndarray, policy: Policy, aligned: np.ndarray, u: np.ndarray,
                     delta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """b (B, n) for per-copy ``modes`` (B,) of ``UNCERTAINTIES``."""
    B, n = u.shape
    b = np.zeros((B, n))
    m = modes[:, None]
    r = rng.random((B, n))
    b = np.where(m == "uniform", -delta + 2.0 * delta * r, b)
    b = np.where(m == "plus", delta, b)
    b = np.where(m == "minus", -delta, b)
    b = np.where(m == "extreme", np.where(r < 0.5, -delta, delta), b)
    if np.any(modes == "adversary"):
        b = np.where(m == "adversary", policy.adverse_sign(aligned, u) * delta, b)
    return b


@dataclass
class Rollout:
    """headings (T+1, B, n), positions (T+1, B, n, 2) or None, u and delta (T, B, n),
    admissible (T, B) (every agent's (u, delta) admissible at that step), final state,
    log_path_prob (B,): sum over steps and agents of log P(xi in [u - delta, u + delta])."""

    headings: np.ndarray
    positions: np.ndarray | None
    u: np.ndarray
    delta: np.ndarray
    admissible: np.ndarray
    state: VicsekState
    log_path_prob: np.ndarray


def admissible(u: np.ndarray, delta: np.ndarray, eta: float, tol: float = 1e-12) -> np.ndarray:
    """(B, n) -> (B,): delta_i in (0, eta] and |u_i| <= eta - delta_i (up to rounding); the
    paper's controllers also keep delta_i < eta (checked by agents.proofs)."""
    ok = (delta > 0) & (delta <= eta) & (np.abs(u) <= eta - delta + tol) & np.isfinite(u)
    return ok.all(axis=-1)


def rollout(
    policy: Policy,
    params: VicsekParams,
    state: VicsekState,
    steps: int,
    uncertainty: str | Seq[str] = "uniform",
    rng: np.random.Generator | None = None,
    record_positions: bool = False,
    strict: bool = True,
) -> Rollout:
    """Reset ``policy`` on ``state`` and run ``steps`` controlled steps."""
    B, n = state.B, state.n
    modes = np.asarray([uncertainty] * B if isinstance(uncertainty, str) else list(uncertainty))
    if modes.shape != (B,):
        raise ValueError(f"uncertainty has {modes.shape} entries: expected one or B = {B}")
    bad = set(modes.tolist()) - set(UNCERTAINTIES)
    if bad:
        raise ValueError(f"uncertainty = {sorted(bad)} is invalid: must be in {UNCERTAINTIES}")
    rng = rng if rng is not None else np.random.default_rng(0)
    policy.reset(params, state, strict=strict)
    heads = np.empty((steps + 1, B, n))
    pos = np.empty((steps + 1, B, n, 2)) if record_positions else None
    us = np.empty((steps, B, n))
    ds = np.empty((steps, B, n))
    adm = np.empty((steps, B), dtype=bool)
    logp = np.zeros(B)
    heads[0] = state.headings
    if pos is not None:
        pos[0] = state.positions
    for t in range(steps):
        tilde = aligned_of(state, params)
        u, delta = policy.act(state, tilde, t)
        adm[t] = admissible(u, delta, params.eta)
        b = draw_uncertainty(modes, policy, tilde, u, delta, rng)
        theta, p = advance(tilde, u + b, state.positions, params.v, params.box)
        state = VicsekState(p, theta, state.radii, state.t + 1)
        with np.errstate(divide="ignore"):
            logp += params.noise.log_prob_interval(u - delta, u + delta).sum(axis=-1)
        us[t], ds[t] = u, delta
        heads[t + 1] = theta
        if pos is not None:
            pos[t + 1] = p
    return Rollout(heads, pos, us, ds, adm, state, logp)
