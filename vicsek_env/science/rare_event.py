"""Rare-event probabilities of the *uncontrolled* noisy model by importance sampling, with the
paper's controllers as proposals.

The quantity: p = P(tau <= T), tau = min{t >= 1 : state(t) in S}, the noisy System I or II
from a given start, S one of the target sets: disorder {phi <= eps} (S2_eps), spread
{d_theta >= pi} ((S3_pi)^c), disconnection {G(t) not weakly connected}.

The proposal (``mixture="agent"``, the default): at every step t < tau and for every agent i,
with (u, delta) the controller's action at the current state and I = [u - delta, u + delta],
the noise is drawn from

    q(xi) = (1 - w) p(xi) + w p(xi | xi in I) = p(xi) ((1 - w) + w 1[xi in I] / P(I)),

p the model's noise density. The likelihood ratio per agent and step is exactly
p(xi) / q(xi) = 1 / ((1 - w) + w 1[xi in I] / P(I)) (no density is evaluated: only P(I),
``noise.prob_interval``), at most 1 / (1 - w); the path's ratio is their product up to
min(tau, T). Since q > 0 wherever p > 0 and the controller only looks at the past, Z =
1[tau <= T] prod(p / q) is an unbiased estimate of p for every w in (0, 1) (w = 0 is plain Monte
Carlo). ``mixture="path"`` mixes whole paths instead (each sample follows the controller's
intervals with probability w, the plain noise otherwise; ratio 1 / ((1 - w) + w prod 1[xi in
I] / P(I))), a defensive mixture whose weights never exceed 1 / (1 - w).

Reported: the estimate (mean of Z over the samples), its 95% interval (normal, from the
sample variance of Z; with no hit: [0, 3/N] for plain Monte Carlo, the "rule of three"), the
effective sample size ESS = (sum Z)^2 / sum Z^2, the relative variance per sample of Z
against plain Monte Carlo's (1 - p)/p (their ratio: the speed-up, in samples for the same
relative error), and the Lemma `robust` bound: the proposal with w = 1 (every draw in I, the
controlled system with the noise as its uncertainty) reaches S on the sampled paths, and
P(tau <= T) >= E[prod_{t < tau} P(xi in I_t)] over those paths, a lower bound (with uniform
noise and the lemmas' fixed delta = eta/8 etc. it is prod (delta/eta), the Lemma's own).

The controller is passed in (any object with the ``agents.base.Policy`` interface: ``reset``,
``act``): ``vicsek_env`` does not import ``agents``; ``vicsek rare-event`` lives in
``agents.proposals``, which builds the proposals.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from vicsek_env.control.actions import clip_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.control.uncertainty import log_prob_agents
from vicsek_env.core.dynamics import VicsekState, neighbourhood, update
from vicsek_env.core.params import VicsekParams
from vicsek_env.tasks import Snapshot, get_task

__all__ = ["TARGETS", "in_target", "ordered_start", "RareEventResult", "importance_sample",
           "plain_monte_carlo", "relative_variance"]

TARGETS = ("disorder", "spread", "disconnect")
Target = Literal["disorder", "spread", "disconnect"]


def in_target(kind: str, state: VicsekState, params: VicsekParams, eps: float = 0.1
              ) -> np.ndarray:
    """(B,) bool: which copies lie in the target set ``kind``: the task file's own target
    (``vicsek_env.tasks``), so the estimate is of the set the env and the controllers use."""
    if kind not in TARGETS:
        raise ValueError(f"target = {kind!r} is invalid: must be one of {TARGETS}")
    cfg = ControlConfig(task=kind, eps=eps).resolved(params)
    return np.asarray(get_task(kind).target(Snapshot.of_state(state, params, cfg)), bool)


def ordered_start(params: VicsekParams, seed: int = 0, *, heading: float = 0.0,
                  width: float | None = None) -> VicsekState:
    """One start (B = 1): radii and positions drawn as ``initial_state`` does (seed), headings
    all ``heading`` (or uniform on heading +- width / 2): a state in S1."""
    from vicsek_env.core.dynamics import initial_state

    rng = np.random.default_rng(seed)
    s = initial_state(params, rng, 1)
    h = np.full((1, params.n), float(heading))
    if width:
        h = h + rng.uniform(-width / 2, width / 2, size=h.shape)
    return VicsekState(s.positions, h, s.radii, 0)


def _tile(state: VicsekState, B: int) -> VicsekState:
    if state.B != 1:
        raise ValueError(f"start has B = {state.B} copies: expected one start (B = 1)")
    return VicsekState(np.repeat(state.positions, B, 0), np.repeat(state.headings, B, 0),
                       np.repeat(state.radii, B, 0), 0)


def _projection(params: VicsekParams) -> ControlConfig:
    """The adaptive action config whose clip (``control.actions.clip_actions``) projects a
    controller's (u, delta) onto |u| <= eta - delta, delta in [1e-12 eta, eta]."""
    return ControlConfig(action_mode="adaptive", delta_min=1e-12 * params.eta).resolved(params)


@dataclass
class RareEventResult:
    """The estimate of P(tau <= T) and its diagnostics (see the module docstring)."""

    estimate: float
    ci_low: float
    ci_high: float
    ess: float
    bound: float
    samples: int
    hits: int
    w: float
    mixture: str
    target: str
    T: int
    rel_var: float  # Var(Z) / E[Z]^2 per sample (nan without hits)
    speedup: float  # (1 - p)/p / rel_var: plain MC samples per IS sample, same rel. error
    log10_bound: float
    seconds: float

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json_dict(self) -> dict:
        """The ``--json`` keys first, then the rest."""
        d = self.to_dict()
        head = {k: d.pop(k) for k in ("estimate", "ci_low", "ci_high", "ess", "bound", "samples")}
        return head | d


def relative_variance(z: np.ndarray) -> float:
    z = np.asarray(z, float)
    m = z.mean() if z.size else 0.0
    if m <= 0:
        return math.nan
    return float(z.var(ddof=1) / m**2) if z.size > 1 else math.nan


def _summary(logz: np.ndarray, hits: int, N: int, *, w: float, mixture: str, target: str,
             T: int, log_bound: float, seconds: float) -> RareEventResult:
    """From log Z per sample (-inf: no hit)."""
    finite = np.isfinite(logz)
    if not finite.any():
        hi = 3.0 / N if w == 0 else math.nan
        return RareEventResult(0.0, 0.0, hi, 0.0, math.exp(log_bound), N, 0, w, mixture, target,
                               T, math.nan, math.nan, log_bound / math.log(10), seconds)
    c = float(np.max(logz[finite]))
    z = np.where(finite, np.exp(logz - c), 0.0)  # scaled by e^-c
    m = float(z.mean())
    sd = float(z.std(ddof=1)) if N > 1 else 0.0
    est = m * math.exp(c)
    se = sd / math.sqrt(N) * math.exp(c)
    ess = float(z.sum() ** 2 / np.sum(z * z))
    rel = (sd / m) ** 2 if m > 0 else math.nan
    speed = ((1 - est) / est) / rel if rel and rel > 0 and est < 1 else math.nan
    return RareEventResult(est, max(est - 1.96 * se, 0.0), est + 1.96 * se, ess,
                           math.exp(log_bound), N, hits, w, mixture, target, T, rel, speed,
                           log_bound / math.log(10), seconds)


def _run_batch(params, start, policy, target, eps, T, B, w, mixture, rng):
    """B samples: (log Z (B,) with -inf for no hit, log prod P(I) up to the hit (B,))."""
    noise = params.noise
    state = _tile(start, B)
    n = params.n
    if policy is not None:
        policy.reset(params, state, strict=False)
        proj = _projection(params)
    logw = np.zeros(B)
    logpi = np.zeros(B)  # log prod P(I) (the Lemma `robust` path probability)
    active = ~in_target(target, state, params, eps)
    hit = ~active
    follow = rng.random(B) < w if mixture == "path" else None
    for t in range(T):
        if not active.any():
            break
        aligned = neighbourhood(state, params).aligned
        if policy is None or w == 0:
            xi = noise.sample(rng, (B, n))
        else:
            u, delta = policy.act(state, aligned, t)
            u, delta, _ = clip_actions(np.stack((u, delta), axis=-1), proj, params)
            lo, hi = u - delta, u + delta
            with np.errstate(divide="ignore"):
                lp = log_prob_agents(noise, u, delta)
            plain = noise.sample(rng, (B, n))
            cond = noise.sample_interval(rng, lo, hi)
            if mixture == "agent":
                pick = rng.random((B, n)) < w
            else:
                pick = np.broadcast_to(follow[:, None], (B, n))
            xi = np.where(pick, cond, plain)
            inside = (xi >= lo) & (xi <= hi)
            if mixture == "agent":
                with np.errstate(over="ignore"):
                    ratio = (1.0 - w) + w * np.where(inside, np.exp(-lp), 0.0)
                step_logw = -np.log(ratio).sum(axis=1)
                logw = np.where(active, logw + step_logw, logw)
            else:
                # log r = sum (log 1[inside] - log P(I)); -inf once a draw left I
                with np.errstate(divide="ignore"):
                    lr = np.where(inside, -lp, -np.inf).sum(axis=1)
                logw = np.where(active, logw + lr, logw)  # accumulates log r here
            logpi = np.where(active, logpi + lp.sum(axis=1), logpi)
        state = update(state, aligned, np.ascontiguousarray(xi, dtype=float), params)
        now = in_target(target, state, params, eps) & active
        hit |= now
        active &= ~now
    if policy is not None and w > 0 and mixture == "path":
        # log Z = -log((1 - w) + w r) on the hits
        logw = -np.logaddexp(math.log1p(-w), math.log(w) + logw) if w < 1 else -logw
    logz = np.where(hit, logw, -np.inf)
    return logz, np.where(hit, logpi, -np.inf)


def _check(params, start, target, T, samples, batch, w, mixture):
    if target not in TARGETS:
        raise ValueError(f"target = {target!r} is invalid: must be one of {TARGETS}")
    for name, v, lo in (("T", T, 1), ("samples", samples, 1), ("batch", batch, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} = {v!r} is invalid: must be an integer >= {lo}")
    if not (0.0 <= w < 1.0):
        raise ValueError(f"w = {w!r} is invalid: must lie in [0, 1) (w = 1 is not unbiased)")
    if mixture not in ("agent", "path"):
        raise ValueError(f"mixture = {mixture!r} is invalid: must be 'agent' or 'path'")
    if start.n != params.n:
        raise ValueError(f"start has n = {start.n}: params.n = {params.n}")


def importance_sample(params: VicsekParams, start: VicsekState, target: Target, T: int,
                      policy, *, samples: int = 10_000, w: float = 0.5,
                      mixture: Literal["agent", "path"] = "agent", eps: float = 0.1,
                      batch: int = 2000, seed: int = 0, bound_samples: int = 64
                      ) -> RareEventResult:
    """Estimate P(tau <= T) from ``start`` (B = 1) with ``policy`` as the proposal (see the
    module docstring); ``policy=None`` or ``w=0``: plain Monte Carlo. ``bound_samples`` paths
    of the w = 1 proposal give the Lemma `robust` bound (0: none)."""
    _check(params, start, target, T, samples, batch, w, mixture)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    logz, hits = [], 0
    done = 0
    while done < samples:
        B = min(batch, samples - done)
        lz, _ = _run_batch(params, start, policy, target, eps, T, B, w, mixture, rng)
        logz.append(lz)
        hits += int(np.isfinite(lz).sum())
        done += B
    logz = np.concatenate(logz)
    log_bound = -math.inf
    if policy is not None and bound_samples:
        _, lp = _run_batch(params, start, policy, target, eps, T, bound_samples, 1.0, "path",
                           np.random.default_rng([seed, 1]))
        if np.isfinite(lp).any():
            c = float(np.max(lp[np.isfinite(lp)]))
            log_bound = c + math.log(float(np.mean(np.where(np.isfinite(lp),
                                                            np.exp(lp - c), 0.0))))
    return _summary(logz, hits, samples, w=0.0 if policy is None else w, mixture=mixture,
                    target=target, T=T, log_bound=log_bound,
                    seconds=time.perf_counter() - t0)


def plain_monte_carlo(params: VicsekParams, start: VicsekState, target: Target, T: int, *,
                      samples: int = 10_000, eps: float = 0.1, batch: int = 2000,
                      seed: int = 0) -> RareEventResult:
    """P(tau <= T) by plain Monte Carlo (the noisy model itself)."""
    return importance_sample(params, start, target, T, None, samples=samples, w=0.0, eps=eps,
                             batch=batch, seed=seed, bound_samples=0)
