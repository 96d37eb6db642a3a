"""Importance-sampling proposals from the paper's controllers, and ``vicsek rare-event``.

``proposal(target, params, eps=..., widen=...)`` is the controller that drives the
noise towards the target: disorder -> ``disorder`` (``lem3`` on the plane, ``lem4`` in the box),
spread -> ``spread`` (``lem3_new`` / ``lem4_new``), disconnect -> ``disconnect`` (``result_2`` /
``result_4``); any ``agents.make`` name is accepted too. ``Widened(policy, frac)`` keeps the
controller's u but widens its interval to delta >= frac * eta (|u| clipped to eta - delta): a
softer proposal, whose per-agent likelihood ratios stay nearer 1.

The estimator is ``vicsek_env.science.rare_event.importance_sample`` (it takes the policy as
an argument: ``vicsek_env`` never imports ``agents``); this module builds the proposal and is
the home of the ``vicsek rare-event`` command (entry point ``agents.proposals:COMMAND``).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents.base import Policy
from vicsek_env.cli import Command, UsageError, fail
from vicsek_env.control.actions import clip_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.core.params import VicsekParams
from vicsek_env.science.simulate import ModelOptions

__all__ = ["proposal", "Widened", "RareEventConfig", "COMMAND", "DEFAULT_PROPOSAL"]

DEFAULT_PROPOSAL = {"disorder": "disorder", "spread": "spread", "disconnect": "disconnect"}


class Widened(Policy):
    """``policy`` with its interval widened to delta >= frac * eta (u kept, then clipped into
    the admissible set by the one clip, ``control.actions.clip_actions``)."""

    def __init__(self, policy: Policy, frac: float) -> None:
        super().__init__()
        if not (0.0 < frac < 1.0):
            raise ValueError(f"frac = {frac!r} is invalid: must lie in (0, 1)")
        self.inner, self.frac = policy, float(frac)
        self.name = f"{policy.name}~{frac:g}"
        self.lemma = policy.lemma

    def reset(self, params: VicsekParams, state, strict: bool = True) -> None:
        self.inner.reset(params, state, strict=strict)
        self.params, self.B, self.n = params, state.B, state.n
        self._clip = ControlConfig(action_mode="adaptive",
                                   delta_min=self.frac * params.eta).resolved(params)

    def act(self, state, aligned, t):
        u, delta = self.inner.act(state, aligned, t)
        u, delta, _ = clip_actions(np.stack((u, delta), axis=-1), self._clip, self.params)
        return u, delta

    def bound(self, params=None):
        return self.inner.bound(params)


def proposal(target: str, params: VicsekParams, *, name: str | None = None, eps: float = 0.1,
             widen: float | None = None, T: int | None = None) -> Policy:
    """The controller for ``target`` (or ``name``), optionally ``Widened``."""
    import agents

    name = name or DEFAULT_PROPOSAL[target]
    kwargs = {}
    if name in ("disorder", "lem3", "lem4"):
        kwargs["eps"] = eps
    if name in ("disconnect", "result_2", "result_4") and T is not None:
        kwargs["T"] = T
    try:
        pol = agents.make(name, **kwargs)
    except ValueError:
        pol = agents.make(name)
    return Widened(pol, widen) if widen else pol


@dataclass
class RareEventConfig(ModelOptions):
    """Options of ``vicsek rare-event``: the model (``vicsek simulate``'s model options, with
    a small flock on the open plane by default), the start, the target, the estimator."""

    boundary: Literal["periodic", "open"] = "open"
    """periodic box of side L, or the open plane"""
    n: int = 4
    """number of agents"""
    L: float = 1.0
    """box side (open: the side of the initial region)"""
    target: Literal["disorder", "spread", "disconnect"] = "spread"
    """the target set: disorder phi <= eps, spread d_theta >= pi, disconnection of G(t)"""
    eps: float = 0.1
    """disorder: the threshold of phi"""
    T: int = 30
    """the horizon: P(the target is reached at some t in 1..T)"""
    method: Literal["is", "splitting"] = "is"
    """is: importance sampling with the controller as proposal; splitting: interacting
    particles resampled by exp(lam dV) (no controller; unbiased for any lam)"""
    samples: int = 10_000
    """importance samples (method is)"""
    particles: int = 2000
    """splitting: particles per run"""
    replicates: int = 20
    """splitting: independent runs (the interval comes from their spread)"""
    lam: float | None = None
    """splitting: the tilt lambda (None: chosen by a pilot run)"""
    w: float = 0.5
    """weight of the controller's conditioned noise in the mixture, in (0, 1)"""
    mixture: Literal["agent", "path"] = "agent"
    """mix per agent and step (the default) or per whole path (defensive)"""
    proposal: str | None = None
    """the controller (an agents.make name; None: disorder / spread / disconnect by target)"""
    widen: float | None = None
    """widen the controller's interval to delta >= widen * eta (a softer proposal)"""
    plain: int = 0
    """also run this many plain Monte Carlo samples (0: none)"""
    start_seed: int = 0
    """seed of the start: positions (and radii) drawn as initial_state does, headings 0"""
    seed: int = 0
    """seed of the sampling"""
    batch: int = 2000
    """samples per batch"""
    json: bool = False
    """print one JSON object {estimate, ci_low, ci_high, ess, bound, samples, ...}"""

    def validate(self) -> RareEventConfig:
        for name in ("sigma", "variance"):
            if self.noise == "uniform" and getattr(self, name) is not None:
                raise UsageError(f"--{name} does not apply to --noise uniform (its width is "
                                 "--eta)")
        try:
            self.params()
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        for name, lo in (("T", 1), ("samples", 1), ("batch", 1), ("plain", 0),
                         ("start_seed", 0), ("seed", 0), ("particles", 2), ("replicates", 2)):
            v = getattr(self, name)
            if v < lo:
                raise UsageError(f"--{name.replace('_', '-')} {v} is invalid: must be an "
                                 f"integer >= {lo}")
        # An option of the other estimator, changed from its default, would be dropped.
        default = RareEventConfig()
        for method, names in (("is", ("samples", "mixture")),
                              ("splitting", ("particles", "replicates", "lam"))):
            for name in names:
                if self.method != method and getattr(self, name) != getattr(default, name):
                    raise UsageError(f"--{name} does not apply to --method {self.method} (it "
                                     f"is an option of --method {method})")
        if not (0.0 < self.w < 1.0):
            raise UsageError(f"--w {self.w!r} is invalid: must lie in (0, 1)")
        if self.widen is not None and not (0.0 < self.widen < 1.0):
            raise UsageError(f"--widen {self.widen!r} is invalid: must lie in (0, 1)")
        if self.lam is not None and not (math.isfinite(self.lam) and self.lam >= 0):
            raise UsageError(f"--lam {self.lam!r} is invalid: must be a finite number >= 0")
        if not (0.0 < self.eps < 1.0):
            raise UsageError(f"--eps {self.eps!r} is invalid: must lie in (0, 1)")
        if self.proposal is not None:
            import agents

            if self.proposal.split("+")[-1] not in agents.available():
                raise UsageError(f"--proposal {self.proposal!r} is invalid: must be one of "
                                 f"{agents.available()}")
        return self


def _fmt(r) -> str:
    if r.method == "splitting":
        return (f"{r.estimate:.3e} [{r.ci_low:.3e}, {r.ci_high:.3e}], {r.replicates} runs x "
                f"{r.samples // max(r.replicates, 1)} particles, lam = {r.lam:g}, ESS {r.ess:.0f}"
                f" (hits), smallest resampling ESS {r.resample_ess:.0f}, {r.seconds:.1f} s")
    return (f"{r.estimate:.3e} [{r.ci_low:.3e}, {r.ci_high:.3e}], ESS {r.ess:.0f}, "
            f"hits {r.hits}/{r.samples}, {r.seconds:.1f} s")


def run_cli(cfg: RareEventConfig) -> int:
    from vicsek_env.science.rare_event import (
        importance_sample,
        ordered_start,
        plain_monte_carlo,
        splitting,
    )

    prog = "vicsek rare-event"
    cfg.validate()
    params = cfg.params()
    start = ordered_start(params, cfg.start_seed)
    try:
        pol = proposal(cfg.target, params, name=cfg.proposal, eps=cfg.eps, widen=cfg.widen,
                       T=cfg.T)
        if cfg.method == "splitting":
            res = splitting(params, start, cfg.target, cfg.T, particles=cfg.particles,
                            replicates=cfg.replicates, lam=cfg.lam, eps=cfg.eps, seed=cfg.seed)
            # the Lemma bound comes from the controller's paths, as for importance sampling
            b = importance_sample(params, start, cfg.target, cfg.T, pol, samples=1, w=cfg.w,
                                  eps=cfg.eps, seed=cfg.seed)
            res.bound, res.log10_bound = b.bound, b.log10_bound
            name = "splitting"
        else:
            res = importance_sample(params, start, cfg.target, cfg.T, pol, samples=cfg.samples,
                                    w=cfg.w, mixture=cfg.mixture, eps=cfg.eps, batch=cfg.batch,
                                    seed=cfg.seed)
            name = pol.name
        mc = (plain_monte_carlo(params, start, cfg.target, cfg.T, samples=cfg.plain,
                                eps=cfg.eps, batch=cfg.batch, seed=cfg.seed + 1)
              if cfg.plain else None)
    except ValueError as exc:
        fail(prog, str(exc), 2)
    if res.warning:
        print(f"{prog}: warning: {res.warning}", file=sys.stderr)
    if cfg.json:
        d = res.to_json_dict()
        d["proposal"] = name
        if mc is not None:
            d["plain"] = {k: mc.to_dict()[k] for k in ("estimate", "ci_low", "ci_high",
                                                       "samples", "hits")}
        print(json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                          for k, v in d.items()}))
        return 0
    print(f"P(tau <= {cfg.T}) for target {cfg.target!r}, n = {cfg.n}, System {cfg.system}, "
          f"{cfg.boundary}, {params.noise.to_dict()}", file=sys.stdout)
    if cfg.method == "splitting":
        print(f"  splitting: {_fmt(res)}")
    else:
        print(f"  importance sampling ({pol.name}, w = {cfg.w:g}, {cfg.mixture}): {_fmt(res)}")
    if res.warning:
        print(f"  warning: {res.warning} (no speed-up reported)")
    elif math.isfinite(res.speedup):
        unit = "path-steps of work" if cfg.method == "splitting" else "samples"
        print(f"  speed-up over plain Monte Carlo at the same relative error: {res.speedup:.3g}x"
              f" in {unit} (relative variance {res.rel_var:.3g} vs (1-p)/p = "
              f"{(1 - res.estimate) / res.estimate:.3g})")
    if mc is not None:
        print(f"  plain Monte Carlo: {_fmt(mc)}")
    print(f"  Lemma robust lower bound: {res.bound:.3e} (log10 {res.log10_bound:.2f})")
    return 0


COMMAND = Command("rare-event", RareEventConfig, run_cli,
                  "P(the noisy model reaches a target within T) by importance sampling",
                  "Estimate the probability that the uncontrolled noisy model reaches a target "
                  "set (disorder, spread, disconnection) within T steps, by importance sampling "
                  "with the paper's controllers as proposals, or by splitting (interacting "
                  "particles); both unbiased.")
