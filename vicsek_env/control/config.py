"""``ControlConfig``: the env-level options of the control problem, and ``split_overrides``,
the one place that maps keyword overrides onto (``VicsekParams``, ``ControlConfig``).

Its vocabularies are fixed once: tasks (and so rewards) are the task files of
``vicsek_env.tasks``; the uncertainty modes are ``vicsek_env.control.uncertainty.UNCERTAINTIES``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import numpy as np

from vicsek_env.control.uncertainty import UNCERTAINTIES, Adversary
from vicsek_env.core.noise import CustomNoise, UniformNoise, ZeroNoise
from vicsek_env.core.params import LeaderFollowerWeights, VicsekParams
from vicsek_env.core.validation import (
    check_int,
    check_nonneg_finite,
    check_positive_finite,
    plain_numbers,
)

__all__ = ["ControlConfig", "ACTION_MODES", "ACTION_SCALES", "STARTS", "SHORTHANDS",
           "split_overrides", "task_names"]

PI = math.pi
TWO_PI = 2.0 * math.pi

ACTION_MODES = ("fixed", "adaptive")
ACTION_SCALES = ("absolute", "normalized")
STARTS = ("params", "ordered", "flock")
#: Override names that are not fields: eta (uniform noise), leader, leader_gain, max_cycles.
SHORTHANDS = ("eta", "leader", "leader_gain", "max_cycles")


def task_names() -> tuple[str, ...]:
    """The registered tasks (one per file of ``vicsek_env.tasks``); rewards use the same names."""
    from vicsek_env.tasks import TASKS

    return tuple(TASKS)


# The most neighbour slots beyond n - 1 (empty ones): room for one observation size across n.
K_SPARE = 1024


@dataclass(frozen=True)
class ControlConfig:
    """Env-level options of the control problem; with ``VicsekParams`` it fixes an env.

    Fields (angles in radians):
        task: a task of ``vicsek_env.tasks`` ("order": S1_alpha, "disorder": S2_eps,
            "spread": (S3_pi)^c, "turn": S1_alpha rotated to ``target_heading``,
            "disconnect": G not weakly connected).
        K: neighbour slots in the observation, in [0, max(n - 1, 1024)] (slots past the
            n - 1 other agents stay empty: a fixed K keeps one observation size across n).
        action_mode: "fixed" (action = u, delta = ``delta``) or "adaptive" (action =
            (u, delta_i), delta_i in [delta_min, eta]).
        action_scale: "absolute" (the action is (u[, delta]) itself) or "normalized" (every
            component in [-1, 1], as Gymnasium's checker recommends: fixed u = a0 (eta -
            delta); adaptive delta = delta_min + (a1 + 1) / 2 (eta - delta_min), then u =
            a0 (eta - delta); see ``actions.denormalize_actions``).
        delta: the fixed uncertainty width, in (0, eta]; None: eta / 4. delta = eta forces
            u = 0 (the uncontrolled model under uniform b).
        delta_min: the smallest delta in adaptive mode, in (0, eta]; None: eta / 100.
        uncertainty: how b in [-delta, delta] is drawn, one of
            ``vicsek_env.control.uncertainty.UNCERTAINTIES`` ("uniform" default, "zero",
            "plus", "minus", "extreme", "noise", "adversary"), a tuple of them (one per copy),
            or an adversary ``fn(state, u (B,n), delta (B,n)) -> b (B,n)``, checked to satisfy
            |b| <= delta.
        reward: a task name whose reward is used; None: the task's own.
        reward_scope: "shared" (every agent gets the global value) or "local" (a
            neighbourhood version, see the task files).
        terminate_on_target: end the episode (terminated) when the target set is reached.
        reward_weight: scales the task's reward (>= 0; 0 drops it).
        target_bonus: added to every agent's reward on the step the target set is first
            reached in the episode (>= 0).
        bound_weight: adds w * log P(xi_i in [u_i - delta_i, u_i + delta_i]) of the step
            (>= 0; the Lemma `robust` bound): shared scope the mean over agents, local scope
            each agent's own, so a shared episode return carries w / n * log_path_prob.
        max_steps: truncation horizon (>= 1).
        alpha: width of S1 (order, turn), in (0, 2 pi]; None: eta.
        eps: S2_eps threshold (disorder), in (0, 1).
        target_heading: the turn task's heading, in [-pi, pi).
        start: "params" (the params' initial condition) or "ordered" (positions as params,
            headings then redrawn uniform on [-alpha/2, alpha/2], i.e. inside S1_alpha,
            the starting set of the paper's disorder, spread, turn and disconnect results)
            or "flock" (a cohesive ordered flock: headings as "ordered", positions uniform
            in a disc of diameter min_i r_i around a uniform centre, so G(0) is complete;
            the uncontrolled model then stays ordered and connected, which is what makes
            the disorder, spread and disconnect tasks need control).
        obs_position: add own position / L to the observation.
        obs_time: add t / max_steps.
        egocentric: express thetã, neighbour offsets and headings in the agent's frame.
    """

    task: str = "order"
    K: int = 8
    action_mode: Literal["fixed", "adaptive"] = "fixed"
    action_scale: Literal["absolute", "normalized"] = "absolute"
    delta: float | None = None
    delta_min: float | None = None
    uncertainty: str | tuple[str, ...] | Adversary = "uniform"
    reward: str | None = None
    reward_scope: Literal["shared", "local"] = "shared"
    terminate_on_target: bool = False
    reward_weight: float = 1.0
    target_bonus: float = 0.0
    bound_weight: float = 0.0
    max_steps: int = 500
    alpha: float | None = None
    eps: float = 0.1
    target_heading: float = PI / 2
    start: Literal["params", "ordered", "flock"] = "params"
    obs_position: bool = False
    obs_time: bool = False
    egocentric: bool = False

    def __post_init__(self) -> None:
        plain_numbers(self)

        def choice(name: str, value: Any, allowed: tuple) -> None:
            if not isinstance(value, str) or value not in allowed:
                raise ValueError(
                    f"ControlConfig.{name} = {value!r} is invalid: must be one of {allowed}"
                )

        tasks = task_names()
        choice("task", self.task, tasks)
        check_int("ControlConfig.K", self.K, 0)
        choice("action_mode", self.action_mode, ACTION_MODES)
        choice("action_scale", self.action_scale, ACTION_SCALES)
        if self.delta is not None:
            check_positive_finite("ControlConfig.delta", self.delta, "a finite width in (0, eta]")
        if self.delta_min is not None:
            check_positive_finite("ControlConfig.delta_min", self.delta_min,
                                  "a finite width in (0, eta]")
        unc = self.uncertainty
        if isinstance(unc, (tuple, list)):
            if not unc:
                raise ValueError("ControlConfig.uncertainty = () is invalid: a per-copy tuple "
                                 "needs one mode per copy")
            for k, m in enumerate(unc):
                choice(f"uncertainty[{k}]", m, UNCERTAINTIES)
            object.__setattr__(self, "uncertainty", tuple(unc))
        elif not callable(unc):
            choice("uncertainty", unc, UNCERTAINTIES)
        if self.reward is not None:
            choice("reward", self.reward, tasks)
        choice("reward_scope", self.reward_scope, ("shared", "local"))
        for name in ("terminate_on_target", "obs_position", "obs_time", "egocentric"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(
                    f"ControlConfig.{name} = {getattr(self, name)!r} is invalid: must be a bool"
                )
        for name in ("reward_weight", "target_bonus", "bound_weight"):
            check_nonneg_finite(f"ControlConfig.{name}", getattr(self, name))
        check_int("ControlConfig.max_steps", self.max_steps, 1)
        if self.alpha is not None:
            check_positive_finite("ControlConfig.alpha", self.alpha, "a width in (0, 2 pi]")
            if self.alpha > TWO_PI:
                raise ValueError(
                    f"ControlConfig.alpha = {self.alpha!r} is invalid: must be in (0, 2 pi]"
                )
        check_positive_finite("ControlConfig.eps", self.eps, "a threshold in (0, 1)")
        if self.eps >= 1:
            raise ValueError(f"ControlConfig.eps = {self.eps!r} is invalid: must be in (0, 1)")
        th = self.target_heading
        if not isinstance(th, (int, float, np.floating, np.integer)) or isinstance(th, bool) \
                or not (-PI <= float(th) < PI):
            raise ValueError(
                f"ControlConfig.target_heading = {th!r} is invalid: must be in [-pi, pi)"
            )
        choice("start", self.start, STARTS)

    @property
    def reward_name(self) -> str:
        return self.reward if self.reward is not None else self.task

    @property
    def action_dim(self) -> int:
        return 1 if self.action_mode == "fixed" else 2

    @property
    def default_reward(self) -> bool:
        """The task's reward unchanged: weight 1, no bonus, no bound term."""
        return self.reward_weight == 1.0 and self.target_bonus == 0.0 \
            and self.bound_weight == 0.0

    def replace(self, **changes: Any) -> ControlConfig:
        return replace(self, **changes)

    def resolved(self, params: VicsekParams) -> ControlConfig:
        """A copy with every None filled in from ``params``, checked against its eta."""
        eta = params.eta
        if isinstance(params.noise, ZeroNoise) or not eta > 0:
            raise ValueError(
                f"VicsekParams.noise = {params.noise!r} is invalid for the control view: it "
                "needs a noise with eta > 0 (the interval [-eta, eta] of `noise_cond_2`)"
            )
        k_max = max(params.n - 1, K_SPARE)
        if self.K > k_max:  # past n - 1 every slot is empty: only the memory would grow
            raise ValueError(
                f"ControlConfig.K = {self.K!r} is invalid for n = {params.n}: must be <= "
                f"max(n - 1, {K_SPARE}) = {k_max} (slots past the n - 1 other agents are always "
                f"empty; up to {K_SPARE} keep one observation size across n)"
            )
        if self.alpha is None and eta > TWO_PI:
            raise ValueError(
                f"ControlConfig.alpha is not given, so it defaults to eta = {eta!r}, which is "
                "above 2 pi: give alpha in (0, 2 pi] (the width of S1_alpha), or eta <= 2 pi"
            )
        delta = eta / 4.0 if self.delta is None else float(self.delta)
        delta_min = eta / 100.0 if self.delta_min is None else float(self.delta_min)
        for name, value in (("delta", delta), ("delta_min", delta_min)):
            if value > eta * (1 + 1e-12):
                raise ValueError(
                    f"ControlConfig.{name} = {value!r} is invalid: must be in (0, eta] = "
                    f"(0, {eta!r}]"
                )
        modes = self.uncertainty if isinstance(self.uncertainty, tuple) else (self.uncertainty,)
        if "noise" in modes and isinstance(params.noise, CustomNoise) \
                and params.noise.ppf_fn is None:
            raise ValueError(
                "ControlConfig.uncertainty = 'noise' is invalid for this CustomNoise: "
                "conditioned sampling needs its ppf_fn (the inverse CDF)"
            )
        alpha = eta if self.alpha is None else float(self.alpha)
        return replace(self, delta=min(delta, eta), delta_min=min(delta_min, eta), alpha=alpha)

    def to_dict(self) -> dict:
        d = asdict(self)
        if callable(self.uncertainty):
            d["uncertainty"] = getattr(self.uncertainty, "__name__", "adversary")
        return d


_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(VicsekParams))
_CONFIG_FIELDS = tuple(f.name for f in dataclasses.fields(ControlConfig))


def split_overrides(
    params: VicsekParams | None, config: ControlConfig | None, overrides: dict[str, Any]
) -> tuple[VicsekParams, ControlConfig]:
    """Apply keyword overrides to (params, config): each key is a ``VicsekParams`` field, a
    ``ControlConfig`` field or a shorthand: ``eta`` (uniform noise half-width: noise =
    UniformNoise(eta)), ``leader`` (index of the single leader every other agent follows,
    or None: default weights; built after n is known), ``leader_gain`` (its f_ij, default
    10), ``max_cycles`` (PettingZoo's name for ``max_steps``)."""
    params = VicsekParams() if params is None else params
    config = ControlConfig() if config is None else config
    if not isinstance(params, VicsekParams):
        raise ValueError(f"params = {params!r} is invalid: must be a VicsekParams or None")
    if not isinstance(config, ControlConfig):
        raise ValueError(f"config = {config!r} is invalid: must be a ControlConfig or None")
    p_kw: dict[str, Any] = {}
    c_kw: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in _PARAM_FIELDS:
            p_kw[key] = value
        elif key in _CONFIG_FIELDS:
            c_kw[key] = value
        elif key not in SHORTHANDS:
            raise ValueError(
                f"{key} = {value!r} is not an option: allowed are the VicsekParams fields "
                f"{_PARAM_FIELDS}, the ControlConfig fields {_CONFIG_FIELDS} and {SHORTHANDS}"
            )
    if overrides.get("max_cycles") is not None:
        if "max_steps" in c_kw and c_kw["max_steps"] != overrides["max_cycles"]:
            raise ValueError(
                f"max_cycles = {overrides['max_cycles']!r} and max_steps = {c_kw['max_steps']!r}"
                " disagree: give one of them"
            )
        c_kw["max_steps"] = overrides["max_cycles"]
    if "eta" in overrides:
        if "noise" in p_kw:
            raise ValueError("eta and noise are both given: eta is short for "
                             "noise=UniformNoise(eta), give one of them")
        p_kw["noise"] = UniformNoise(overrides["eta"])
    leader = overrides.get("leader")
    if "weights" in p_kw and (leader is not None or "leader_gain" in overrides):
        raise ValueError("weights and leader / leader_gain are both given: leader is short "
                         "for weights=LeaderFollowerWeights.single_leader(n, leader, "
                         "leader_gain), give one of them")
    if "leader_gain" in overrides:
        gain = overrides["leader_gain"]
        if leader is None:
            raise ValueError(f"leader_gain = {gain!r} does not apply without leader (the "
                             "index of the agent every other one follows)")
        check_positive_finite("leader_gain", gain)
    if p_kw:
        params = params.replace(**p_kw)
    if leader is not None:
        if isinstance(leader, bool) or not isinstance(leader, (int, np.integer)) \
                or not 0 <= leader < params.n:
            raise ValueError(
                f"leader = {leader!r} is invalid: must be an agent index in [0, {params.n - 1}]"
            )
        params = params.replace(weights=LeaderFollowerWeights.single_leader(
            params.n, int(leader), float(overrides.get("leader_gain", 10.0))))
    if c_kw:
        config = config.replace(**c_kw)
    return params, config
