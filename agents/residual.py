"""Residual policies: a learned correction on top of one of the paper's controllers
(residual policy learning: Silver et al. 2018, Johannink et al. 2019).

In normalised actions (``action_scale="normalized"``: every component in [-1, 1], see
``vicsek_env.control.actions.denormalize_actions``) agent i's action is

    a_i = clip(a_base_i + scale * a_res_i, -1, 1),   a_base = normalize_actions(base.act(...))

with a_res_i the network's output. A zero correction is the controller itself, so learning
starts from a policy that reaches the target under every uncertainty, and the reward (the
``-bound`` ids: the Lemma `robust` bound, paid on success) teaches it where it can widen
delta_i and steer sooner. The controller is part of the environment as the learner sees it:
the network reads the env's own observation (``obs_time`` gives it the controller's clock)
and ``ResidualVecEnv`` adds the controller's action before the env steps.

Copies of a batch end their episodes at different steps (``terminate_on_target``), and the
paper's controllers plan per episode (groups by height at their reset, phase times), so
``CopyBases`` keeps one controller per copy, reset with its copy, each acting on its own clock.
At evaluation (``agents.sb3_policy.LearnedPolicy`` with a sidecar ``"residual"`` entry) the
copies run in step, and one controller acts for the batch.

The adversarial uncertainty of a corrected controller is b_i = s_i delta_i with s_i the
controller's tie sign (``Policy._set_goal``: -sign(goal_i), towards heading 0 in the
controller's frame, the side its proof fights: for `lem3` the two halves pushed towards each
other, for `lem3_new` the groups pushed back together). It is what the controller's own
adversary (``Policy.adverse_sign``: away from the goal) does whenever its nominal heading is on
its goal, as `lem3`'s is while it separates the halves; "away from the goal" would be no
adversary for a correction, whose nominal heading may sit beyond the goal, where that sign
pushes it on.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import Policy
from vicsek_env.control.actions import clip_normalized, normalize_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.params import VicsekParams

__all__ = ["make_base", "residual_actions", "check_residual", "CopyBases", "residual_vec_env",
           "inner_uncertainty"]


def check_residual(spec: Any, where: str = "residual") -> dict:
    """The validated residual entry {"base": NAME, "scale": s}: ValueError naming the field.
    NAME is an ``agents.make`` name, or a chain "a+b" of them."""
    import agents

    if not isinstance(spec, dict):
        raise ValueError(f"{where} = {spec!r} is invalid: must be an object "
                         "{'base': NAME, 'scale': S}")
    base = spec.get("base")
    if not isinstance(base, str) or not base \
            or any(part not in agents.available() for part in base.split("+")):
        raise ValueError(f"{where}.base = {base!r} is invalid: must be one of "
                         f"{agents.available()} or a chain 'a+b' of them")
    scale = spec.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) \
            or not (0 < float(scale) <= 2):
        raise ValueError(f"{where}.scale = {scale!r} is invalid: must be a number in (0, 2]")
    return {"base": base, "scale": float(scale)}


def make_base(name: str, config: ControlConfig) -> Policy:
    """A fresh controller ``name`` with the env's target parameters where it takes them
    (``agents.target_kwargs``: eps for disorder's controllers, alpha for order's), as
    ``vicsek evaluate`` makes a task's controllers."""
    import agents

    return agents.make(name, **agents.target_kwargs(name, config))


def residual_actions(a_base: np.ndarray, a_res: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """clip(a_base + scale clip(a_res), -1, 1): (B, n, action_dim) normalised actions (the
    correction is read inside the box, as the env reads any action)."""
    return clip_normalized(a_base + scale * clip_normalized(np.asarray(a_res, float)))


def _copy(state: VicsekState, b: int) -> VicsekState:
    return VicsekState(state.positions[b:b + 1], state.headings[b:b + 1], state.radii[b:b + 1])


class CopyBases:
    """One controller per copy of a batch whose copies reset at different steps (see the
    module docstring). ``act`` takes each copy's own step counter t: (B,)."""

    def __init__(self, name: str, params: VicsekParams, config: ControlConfig, B: int) -> None:
        self.name, self.params, self.config, self.B = name, params, config, int(B)
        self.policies: list[Policy] = [make_base(name, config) for _ in range(self.B)]
        self.goal = np.zeros((self.B, params.n))
        self.tie = np.ones((self.B, params.n))

    def reset(self, state: VicsekState, which: np.ndarray | None = None) -> None:
        """Plan copies ``which`` (indices; None: all) afresh on their current state."""
        copies = range(self.B) if which is None else np.asarray(which).tolist()
        for b in copies:
            pol = self.policies[b]
            pol.reset(self.params, _copy(state, b), strict=False)

    def act(self, state: VicsekState, aligned: np.ndarray, t: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
        """(u, delta), each (B, n): copy b's controller at its step t[b]."""
        u = np.empty_like(aligned)
        d = np.empty_like(aligned)
        for b, pol in enumerate(self.policies):
            ub, db = pol.act(_copy(state, b), aligned[b:b + 1], int(t[b]))
            u[b], d[b] = ub[0], db[0]
            self.goal[b], self.tie[b] = pol._goal[0], pol._tie[0]
        return u, d

    def adverse_sign(self, aligned: np.ndarray, u: np.ndarray) -> np.ndarray:
        """(B, n) in {-1, +1}: the "adversary" uncertainty of a corrected controller (while
        training; ``adverse_sign`` at evaluation): each controller's tie sign, the side it
        fights (module docstring)."""
        return self.tie.copy()

    def normalized(self, state: VicsekState, aligned: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The controllers' actions as normalised env actions: (B, n, action_dim)."""
        u, d = self.act(state, aligned, t)
        return normalize_actions(u, d, self.config, self.params)


_WRAPPER: type | None = None


def inner_uncertainty(modes: Any, B: int) -> list[str]:
    """The modes ``modes`` (one, or one per copy) as B per-copy modes with "adversary" as
    "uniform": what the wrapped env is built with (its constructor needs an adversary
    function, which ``ResidualVecEnv`` installs with the real modes once the controllers
    exist; per-copy modes keep the engine on its general uncertainty path)."""
    per_copy = list(modes) if isinstance(modes, (list, tuple)) else [modes] * int(B)
    return ["uniform" if m == "adversary" else m for m in per_copy]


def residual_vec_env(venv: Any, base: str, scale: float = 1.0, uncertainty: Any = None) -> Any:
    """``venv`` (a ``VicsekVecEnv`` with normalised actions) with ``base``'s action added to
    every action (``ResidualVecEnv``, an SB3 ``VecEnvWrapper``; extra ``train``).
    ``uncertainty``: the modes to train under (one, or one per copy), "adversary" included:
    b = +-delta_i against each copy's controller goal (None: the env's own)."""
    global _WRAPPER
    if _WRAPPER is None:
        from vicsek_env.extras import missing_extra

        try:
            from stable_baselines3.common.vec_env import VecEnvWrapper
        except ImportError as exc:
            raise missing_extra("residual_vec_env", "train", exc) from None

        class ResidualVecEnv(VecEnvWrapper):
            """The learner's action is the correction a_res; the env receives
            clip(a_base + scale a_res, -1, 1), a_base the controller's (module docstring).
            Observations, rewards, dones and infos are the wrapped env's."""

            def __init__(self, venv: Any, base: str, scale: float = 1.0,
                         uncertainty: Any = None) -> None:
                cfg = venv.config
                if getattr(cfg, "action_scale", "absolute") != "normalized":
                    raise ValueError("residual_vec_env: the env's action_scale = "
                                     f"{cfg.action_scale!r} is invalid: must be 'normalized'")
                spec = check_residual({"base": base, "scale": scale})
                super().__init__(venv)
                self.scale = spec["scale"]
                self.bases = CopyBases(spec["base"], venv.params, cfg, venv.B)
                if uncertainty is not None:
                    core = venv.core
                    modes = (tuple(uncertainty) if isinstance(uncertainty, (list, tuple))
                             else (uncertainty,) * venv.B)
                    if len(modes) != venv.B:
                        raise ValueError(f"uncertainty = {list(modes)!r} has {len(modes)} "
                                         f"per-copy modes: expected one per copy, B = {venv.B}")
                    if not isinstance(core.config.uncertainty, tuple):
                        # the engine chose its fast path for one mode at construction
                        raise ValueError("residual_vec_env: the env's uncertainty = "
                                         f"{core.config.uncertainty!r} is invalid with "
                                         "uncertainty=...: build it with per-copy modes, "
                                         "uncertainty=inner_uncertainty(modes, B)")
                    config = core.config.replace(uncertainty=modes)  # validates them
                    bases = self.bases
                    core.adversary = lambda state, u, delta: (
                        bases.adverse_sign(core.aligned, u) * delta)
                    core.config = venv.config = config

            def reset(self) -> np.ndarray:
                obs = self.venv.reset()
                self.bases.reset(self.venv.core.state)
                return obs

            def step_async(self, actions: np.ndarray) -> None:
                env = self.venv
                a_res = np.asarray(actions, float).reshape(env.B, env.n, env.action_dim)
                core = env.core
                a_base = self.bases.normalized(core.state, core.aligned, core.t)
                a = residual_actions(a_base, a_res, self.scale)
                # float32, as SB3 hands actions to any VecEnv (evaluation stays in float64:
                # the two differ by float32 rounding only)
                self.venv.step_async(a.reshape(env.num_envs, env.action_dim).astype(np.float32))

            def step_wait(self):
                obs, rew, done, infos = self.venv.step_wait()
                env = self.venv
                ended = np.flatnonzero(done[::env.n])
                if ended.size:  # those copies were reset by the env: plan them afresh
                    self.bases.reset(env.core.state, ended)
                return obs, rew, done, infos

        _WRAPPER = ResidualVecEnv
    return _WRAPPER(venv, base, scale, uncertainty)
