"""Policies driven through the control engine: the one path by which a baseline or a learned
policy acts, in rollouts, proofs, ``vicsek evaluate`` and the training scripts' evaluations.

    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)),   |b_i(t)| <= delta_i(t)

``policy_engine`` builds a ``vicsek_env.control.engine.ControlledVicsek`` in adaptive action
mode (every agent sends its own (u_i, delta_i)), with the uncertainty per copy from the one
vocabulary of ``vicsek_env.control.uncertainty`` ("adversary": b = s delta with s the
policy's ``adverse_sign``, the sign that works against the controller's goal). ``drive``
resets the policy on the engine's state and steps it; ``rollout`` records a run.

Admissibility is the engine's clip test with an absolute tolerance of 1e-12 (a step is
admissible when no (u_i, delta_i) had to be clipped), stricter than the env's float32 one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agents.base import Policy
from vicsek_env.control.config import ControlConfig
from vicsek_env.control.engine import ControlledVicsek, StepResult
from vicsek_env.control.uncertainty import UNCERTAINTIES
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.params import VicsekParams

__all__ = ["UNCERTAINTIES", "Rollout", "rollout", "policy_engine", "drive", "ADMISSIBLE_TOL",
           "DELTA_MIN"]

#: Absolute tolerance of the admissibility test |u_i| <= eta - delta_i of policies' actions.
ADMISSIBLE_TOL = 1e-12
#: The engine's delta_min for policies, as a fraction of eta: far below any controller's delta.
DELTA_MIN = 1e-9


def _modes(uncertainty: str | Sequence[str], B: int) -> str | tuple[str, ...]:
    if isinstance(uncertainty, str):
        return uncertainty
    modes = tuple(str(m) for m in uncertainty)
    if len(modes) != B:
        raise ValueError(f"uncertainty has {len(modes)} entries: expected one or B = {B}")
    return modes


def policy_engine(policy: Policy, params: VicsekParams, batch: int,
                  uncertainty: str | Sequence[str] = "uniform", *,
                  config: ControlConfig | None = None, observe: bool = False,
                  max_steps: int | None = None) -> ControlledVicsek:
    """The engine a policy acts through: ``config`` (default ``ControlConfig()``) in adaptive
    mode with absolute actions (a policy hands over (u_i, delta_i) themselves, whatever
    ``action_scale`` the env's config has), delta_min = DELTA_MIN eta, no termination, the
    per-copy ``uncertainty``; ``observe``: also compute observations and rewards (for
    evaluations that report them)."""
    absolute = {"action_scale": "absolute"} if hasattr(ControlConfig, "action_scale") else {}
    cfg = (config or ControlConfig()).replace(
        action_mode="adaptive", delta_min=params.eta * DELTA_MIN, terminate_on_target=False,
        uncertainty=_modes(uncertainty, batch), **absolute,
        **({} if max_steps is None else {"max_steps": max(int(max_steps), 1)}))
    holder: dict[str, ControlledVicsek] = {}

    def adversary(state: VicsekState, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return policy.adverse_sign(holder["engine"].aligned, u) * delta

    engine = ControlledVicsek(params, cfg, batch=batch, adversary=adversary, observe=observe,
                              clip_tol=ADMISSIBLE_TOL)
    holder["engine"] = engine
    return engine


def drive(policy: Policy, engine: ControlledVicsek, rng: np.random.Generator, steps: int,
          on_step: Callable[[int, np.ndarray, np.ndarray, StepResult], None] | None = None,
          strict: bool = True) -> None:
    """Reset ``policy`` on the engine's current state and run ``steps`` steps; after each,
    ``on_step(t, u, delta, result)`` with the policy's raw (u, delta) (B, n)."""
    policy.reset(engine.params, engine.state, strict=strict)
    for t in range(steps):
        u, delta = policy.act(engine.state, engine.aligned, t)
        r = engine.step(np.stack((u, delta), axis=-1), rng)
        if on_step is not None:
            on_step(t, u, delta, r)


@dataclass
class Rollout:
    """headings (T+1, B, n), positions (T+1, B, n, 2) or None, u and delta (T, B, n) (the
    policy's own), admissible (T, B) (every agent's (u, delta) admissible at that step),
    final state, log_path_prob (B,): sum over steps and agents of
    log P(xi in [u - delta, u + delta])."""

    headings: np.ndarray
    positions: np.ndarray | None
    u: np.ndarray
    delta: np.ndarray
    admissible: np.ndarray
    state: VicsekState
    log_path_prob: np.ndarray


def rollout(
    policy: Policy,
    params: VicsekParams,
    state: VicsekState,
    steps: int,
    uncertainty: str | Sequence[str] = "uniform",
    rng: np.random.Generator | None = None,
    record_positions: bool = False,
    strict: bool = True,
) -> Rollout:
    """Reset ``policy`` on ``state`` and run ``steps`` controlled steps through the engine
    (``uncertainty``: one mode, or one per copy)."""
    B, n = state.B, state.n
    engine = policy_engine(policy, params, B, uncertainty, max_steps=steps)
    engine.set_state(state)
    rng = rng if rng is not None else np.random.default_rng(0)
    heads = np.empty((steps + 1, B, n))
    pos = np.empty((steps + 1, B, n, 2)) if record_positions else None
    us = np.empty((steps, B, n))
    ds = np.empty((steps, B, n))
    adm = np.empty((steps, B), dtype=bool)
    heads[0] = engine.state.headings
    if pos is not None:
        pos[0] = engine.state.positions

    def record(t: int, u: np.ndarray, delta: np.ndarray, r: StepResult) -> None:
        us[t], ds[t] = u, delta
        adm[t] = ~r.clipped.any(axis=1)
        heads[t + 1] = engine.state.headings
        if pos is not None:
            pos[t + 1] = engine.state.positions

    drive(policy, engine, rng, steps, record, strict=strict)
    return Rollout(heads, pos, us, ds, adm, engine.state, engine.log_prob.copy())
