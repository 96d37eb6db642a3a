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

Splitting (``splitting``, ``vicsek rare-event --method splitting``): no controller. N
particles start at the start and move with the model's own noise; after each step t < T they
are resampled (systematic resampling) in proportion to G_t = exp(lam (V(X_t) - V(X_{t-1}))),
V = ``score`` an importance function (disorder arccos(phi) / arccos(eps), spread d_theta / pi,
disconnect the spanning tree's bottleneck); a particle that hit the target is frozen. The
estimate prod_t mean(G_t) x mean(1[hit] / prod G along the ancestry) (Del Moral and Garnier
2005) is unbiased for every lam and V: they only change its variance. lam is chosen by a
pilot run on its own random stream (``choose_lambda``); ``replicates`` independent runs give
the 95% t-interval. The warnings (``RareEventResult.warning``, printed instead of a speed-up):
a low ESS of the importance weights (``MIN_ESS``), an importance-sampling estimate at the
Lemma bound (``TUBE_FACTOR``: the controller's tube only, however high its ESS), replicates
without a hit, and a resampling step that collapsed onto a few particles
(``MIN_RESAMPLE_FRAC``: lam too large, the estimate then heavy-tailed). ``exact_two_walkers``
is a case with a known answer (two agents that do not interact), to 1e-9 and below.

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
           "splitting", "choose_lambda", "score", "exact_two_walkers", "MIN_ESS", "LAM_GRID",
           "MIN_RESAMPLE_FRAC", "Pilot", "TUBE_FACTOR", "plot_exact_check",
           "plain_monte_carlo", "relative_variance"]

TARGETS = ("disorder", "spread", "disconnect")
Target = Literal["disorder", "spread", "disconnect"]


def in_target(kind: str, state: VicsekState, params: VicsekParams, eps: float = 0.1
              ) -> np.ndarray:
    """(B,) bool: which copies lie in the target set ``kind``: the task file's own target
    (``vicsek_env.tasks``), so the estimate is of the set the env and the controllers use."""
    return _target_test(kind, params, eps)(state)


def _target_test(kind: str, params: VicsekParams, eps: float):
    """``in_target`` with its resolved config built once (it is called every step)."""
    if kind not in TARGETS:
        raise ValueError(f"target = {kind!r} is invalid: must be one of {TARGETS}")
    cfg = ControlConfig(task=kind, eps=eps).resolved(params)
    fn = get_task(kind).target
    return lambda state: np.asarray(fn(Snapshot.of_state(state, params, cfg)), bool)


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
    method: str = "is"  # "is" (importance sampling), "plain", "splitting"
    replicates: int = 0  # splitting: independent runs the interval comes from
    lam: float = math.nan  # splitting: the tilt lambda of the potentials
    cost_steps: int = 0  # path-steps simulated (the work the speed-up is counted in)
    warning: str = ""  # why the interval (and the speed-up) should not be trusted
    resample_ess: float = math.nan  # splitting: the smallest ESS of a resampling step

    @property
    def trusted(self) -> bool:
        return not self.warning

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


#: An importance-sampling estimate within this factor of the Lemma bound is warned about.
TUBE_FACTOR = 1e3

#: Below this effective sample size the normal interval of an importance-sampling estimate is
#: not trusted (nor the speed-up from its variance): a warning replaces the speed-up.
MIN_ESS = 50.0


def _summary(logz: np.ndarray, hits: int, N: int, *, w: float, mixture: str, target: str,
             T: int, log_bound: float, seconds: float, cost: int = 0) -> RareEventResult:
    """From log Z per sample (-inf: no hit)."""
    finite = np.isfinite(logz)
    method = "plain" if w == 0 else "is"
    if not finite.any():
        hi = 3.0 / N if w == 0 else math.nan
        warn = "" if w == 0 else "no sample reached the target: no estimate"
        return RareEventResult(0.0, 0.0, hi, 0.0, math.exp(log_bound), N, 0, w, mixture, target,
                               T, math.nan, math.nan, log_bound / math.log(10), seconds,
                               method=method, cost_steps=cost, warning=warn)
    c = float(np.max(logz[finite]))
    z = np.where(finite, np.exp(logz - c), 0.0)  # scaled by e^-c
    m = float(z.mean())
    sd = float(z.std(ddof=1)) if N > 1 else 0.0
    est = m * math.exp(c)
    se = sd / math.sqrt(N) * math.exp(c)
    ess = float(z.sum() ** 2 / np.sum(z * z))
    rel = (sd / m) ** 2 if m > 0 else math.nan
    speed = ((1 - est) / est) / rel if rel and rel > 0 and est < 1 else math.nan
    warn = ""
    if w > 0 and ess < MIN_ESS:
        # a handful of weights carry the estimate: its sample variance (so the interval and
        # the speed-up) is itself unreliable
        warn = (f"ESS {ess:.1f} < {MIN_ESS:g}: the weights are degenerate, the interval and "
                "the speed-up are not reliable")
        speed = math.nan
    return RareEventResult(est, max(est - 1.96 * se, 0.0), est + 1.96 * se, ess,
                           math.exp(log_bound), N, hits, w, mixture, target, T, rel, speed,
                           log_bound / math.log(10), seconds, method=method, cost_steps=cost,
                           warning=warn)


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
    test = _target_test(target, params, eps)
    active = ~test(state)
    hit = ~active
    follow = rng.random(B) < w if mixture == "path" else None
    cost = 0
    for t in range(T):
        if not active.any():
            break
        cost += int(active.sum())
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
        now = test(state) & active
        hit |= now
        active &= ~now
    if policy is not None and w > 0 and mixture == "path":
        # log Z = -log((1 - w) + w r) on the hits
        logw = -np.logaddexp(math.log1p(-w), math.log(w) + logw) if w < 1 else -logw
    logz = np.where(hit, logw, -np.inf)
    return logz, np.where(hit, logpi, -np.inf), cost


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
    done = cost = 0
    while done < samples:
        B = min(batch, samples - done)
        lz, _, c = _run_batch(params, start, policy, target, eps, T, B, w, mixture, rng)
        cost += c
        logz.append(lz)
        hits += int(np.isfinite(lz).sum())
        done += B
    logz = np.concatenate(logz)
    log_bound = -math.inf
    if policy is not None and bound_samples:
        _, lp, _ = _run_batch(params, start, policy, target, eps, T, bound_samples, 1.0,
                              "path", np.random.default_rng([seed, 1]))
        if np.isfinite(lp).any():
            c = float(np.max(lp[np.isfinite(lp)]))
            log_bound = c + math.log(float(np.mean(np.where(np.isfinite(lp),
                                                            np.exp(lp - c), 0.0))))
    res = _summary(logz, hits, samples, w=0.0 if policy is None else w, mixture=mixture,
                   target=target, T=T, log_bound=log_bound,
                   seconds=time.perf_counter() - t0, cost=cost)
    if (res.method == "is" and not res.warning and res.estimate > 0
            and res.estimate <= TUBE_FACTOR * res.bound):
        # a high ESS does not show a missed route: an estimate at the Lemma bound is the
        # controller's tube alone (measured: 4e-68 with ESS 8800 where splitting finds 4e-9)
        res.warning = (f"the estimate is within {TUBE_FACTOR:g}x of the Lemma bound: the "
                       "proposal only finds the controller's tube and likely misses the likely "
                       "routes (cross-check with --method splitting)")
        res.speedup = math.nan
    return res


def plain_monte_carlo(params: VicsekParams, start: VicsekState, target: Target, T: int, *,
                      samples: int = 10_000, eps: float = 0.1, batch: int = 2000,
                      seed: int = 0) -> RareEventResult:
    """P(tau <= T) by plain Monte Carlo (the noisy model itself)."""
    return importance_sample(params, start, target, T, None, samples=samples, w=0.0, eps=eps,
                             batch=batch, seed=seed, bound_samples=0)


# ---- splitting: interacting particles with exponential potentials -----------------------

def _bottleneck(state: VicsekState, params: VicsekParams) -> np.ndarray:
    """(B,): the largest edge of the minimum spanning tree of d_ij / max(r_i, r_j) (minimum
    image in the box): G(t) is weakly connected iff it is <= 1. Batched Prim, O(B n^2)."""
    x = state.positions
    d = x[:, :, None, :] - x[:, None, :, :]  # (B, n, n, 2)
    if params.box is not None:
        d -= params.box * np.round(d / params.box)
    r = np.maximum(state.radii[:, :, None], state.radii[:, None, :])  # (B, n, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        W = np.where(r > 0, np.hypot(d[..., 0], d[..., 1]) / np.where(r > 0, r, 1.0), np.inf)
    B, n = state.B, state.n
    rows = np.arange(B)
    inside = np.zeros((B, n), bool)
    inside[:, 0] = True
    best = W[:, 0, :].copy()
    worst = np.zeros(B)
    for _ in range(n - 1):
        k = np.argmin(np.where(inside, np.inf, best), axis=1)
        worst = np.maximum(worst, best[rows, k])
        inside[rows, k] = True
        best = np.minimum(best, W[rows, k, :])
    return np.minimum(worst, 1e6)


def score(kind: str, state: VicsekState, params: VicsekParams, eps: float = 0.1
          ) -> np.ndarray:
    """The importance function V (B,) of the splitting: how far towards the target set a state
    is (larger: nearer), 1 on the target's edge. disorder arccos(phi) / arccos(eps), spread
    d_theta / pi, disconnect the spanning tree's bottleneck (> 1 disconnected). Only a guide: any V leaves the estimator unbiased (the
    target test is ``in_target``'s)."""
    from vicsek_env.core.metrics import covering_arc, order_parameter

    if kind == "disorder":
        # arccos(phi), not 1 - phi: linear in the headings' spread (for two agents it is half
        # their difference), so a fixed lam tilts every step alike (measured: 1 - phi, and
        # mixtures with -log phi, need larger lam and collapse more)
        return np.arccos(np.clip(order_parameter(state.headings), 0.0, 1.0)) / math.acos(eps)
    if kind == "spread":
        return covering_arc(state.headings) / math.pi
    if kind == "disconnect":
        return _bottleneck(state, params)
    raise ValueError(f"target = {kind!r} is invalid: must be one of {TARGETS}")


def _index(state: VicsekState, idx: np.ndarray) -> VicsekState:
    return VicsekState(state.positions[idx], state.headings[idx], state.radii[idx], state.t)


def _systematic(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: N ancestors with E[#offspring of i] = N w_i (unbiased)."""
    N = w.shape[0]
    c = np.cumsum(w)
    c[-1] = 1.0
    return np.minimum(np.searchsorted(c, (rng.random() + np.arange(N)) / N), N - 1)


@dataclass
class _Run:
    """One splitting run: its estimate and diagnostics."""

    estimate: float
    ess: float  # ESS of the final weights (effective hits)
    hits: int
    cost: int  # path-steps simulated
    resample_ess: float  # the smallest ESS of a resampling step
    chi: float  # sum over resampling steps of 1/ESS_t - 1/N

    @property
    def rel_var_proxy(self) -> float:
        """The relative variance one run would have if its steps were independent: 1/ESS of
        the hits plus the resampling steps' chi^2 / N (a pilot's criterion, from one run)."""
        return 1.0 / self.ess + self.chi if self.ess > 0 else math.inf


def _smc_once(params, start, test, kind, T, N, lam, rng, eps=0.1) -> _Run:
    """One run of the splitting with N particles. The estimator (Del Moral and Garnier 2005):

        p_hat = prod_{t=1}^{T-1} mean_i G_t^i  x  mean_i 1[hit_i] / prod_t G_t(ancestry of i),

    G_t = exp(lam (V(X_t) - V(X_{t-1}))), particles resampled in proportion to G_t after
    every step but the last; a particle that hit the target is frozen (the stopped chain, so
    {hit by T} is a property of its final state). Unbiased for every lam and V."""
    noise = params.noise
    state = _tile(start, N)
    hit = test(state)
    if hit.all():
        return _Run(1.0, float(N), N, 0, float(N), 0.0)
    V = score(kind, state, params, eps)
    acc = np.zeros(N)  # log prod G along each particle's ancestry
    logZ = 0.0
    cost = 0
    ess_min = float(N)  # the smallest ESS of the resampling weights
    chi = 0.0  # sum over the resampling steps of 1/ESS - 1/N
    for t in range(T):
        act = ~hit
        if not act.any():
            break
        cost += int(act.sum())
        aligned = neighbourhood(state, params).aligned
        xi = noise.sample(rng, (N, params.n))
        new = update(state, aligned, xi, params)
        if hit.any():  # frozen at their hit
            new = VicsekState(np.where(hit[:, None, None], state.positions, new.positions),
                              np.where(hit[:, None], state.headings, new.headings),
                              state.radii, new.t)
        state = new
        hit = hit | test(state)
        Vn = score(kind, state, params, eps)
        if t < T - 1 and lam > 0:
            logG = lam * (Vn - V)
            m = float(logG.max())
            G = np.exp(logG - m)
            logZ += m + math.log(float(G.mean()))
            ess_t = float(G.sum() ** 2 / np.sum(G * G))
            ess_min = min(ess_min, ess_t)
            chi += 1.0 / ess_t - 1.0 / N
            idx = _systematic(G / G.sum(), rng)
            state, hit, acc, Vn = _index(state, idx), hit[idx], (acc + logG)[idx], Vn[idx]
        V = Vn
    if not hit.any():
        return _Run(0.0, 0.0, 0, cost, ess_min, chi)
    f = np.where(hit, np.exp(-(acc - acc[hit].min())), 0.0)  # scaled by e^{min acc}
    est = math.exp(logZ - float(acc[hit].min())) * float(f.mean())
    return _Run(est, float(f.sum() ** 2 / np.sum(f * f)), int(hit.sum()), cost, ess_min, chi)


#: The tilts the pilot tries, in this order (factors of sqrt 2: V moves by O(1) between the
#: start and the target, so the useful lam are O(1) to O(100)).
LAM_GRID = tuple(float(2 ** (k / 2)) for k in range(0, 19))

#: A resampling step whose weights have an ESS below this fraction of the particles has
#: collapsed onto a few of them: the run's estimate is then heavy-tailed (typically far too
#: small, rarely far too large) and its replicates' spread understates the error.
MIN_RESAMPLE_FRAC = 0.05


@dataclass
class Pilot:
    """The pilot's choice of lam and, per lam tried, what it saw."""

    lam: float
    table: list[dict]


def choose_lambda(params: VicsekParams, start: VicsekState, target: Target, T: int, *,
                  particles: int = 500, replicates: int = 6, lams=LAM_GRID, eps: float = 0.1,
                  seed: int = 0) -> Pilot:
    """The pilot: for lam = ``lams`` in turn (ascending), ``replicates`` runs of ``particles``
    particles, until the resampling collapses (an ESS below ``MIN_RESAMPLE_FRAC`` of the
    particles: a larger lam only collapses more). Chosen: the lam that did not collapse with
    the smallest median relative-variance proxy (``_Run.rel_var_proxy``: 1/ESS of the hits
    plus the resampling steps' chi^2/N, from each run alone, far steadier than the spread of
    a few replicates) times the work. The pilot has its own random stream and the estimate is
    computed from fresh runs, so the choice does not bias it."""
    test = _target_test(target, params, eps)
    table = []
    for k, lam in enumerate(lams):
        ss = np.random.SeedSequence([seed, 7, k])
        runs = [_smc_once(params, start, test, target, T, particles, float(lam),
                          np.random.default_rng(c), eps) for c in ss.spawn(replicates)]
        z = np.array([r.estimate for r in runs])
        cost = float(np.mean([r.cost for r in runs]))
        proxy = float(np.median([r.rel_var_proxy for r in runs]))
        row = {"lam": float(lam), "estimate": float(z.mean()),
               "replicates_hit": int(np.count_nonzero(z > 0)), "rel_var": relative_variance(z),
               "rel_var_proxy": proxy, "work": proxy * cost,
               "resample_ess_frac": min(r.resample_ess for r in runs) / particles}
        table.append(row)
        if row["resample_ess_frac"] < MIN_RESAMPLE_FRAC:
            break
    ok = [r for r in table if r["resample_ess_frac"] >= MIN_RESAMPLE_FRAC] or table[:1]
    best = min(ok, key=lambda r: (r["work"], -r["lam"]))
    if not math.isfinite(best["work"]):  # nothing hit: the strongest tilt that held
        best = ok[-1]
    return Pilot(best["lam"], table)


def splitting(params: VicsekParams, start: VicsekState, target: Target, T: int, *,
              particles: int = 2000, replicates: int = 20, lam: float | None = None,
              pilot_particles: int | None = None, pilot_replicates: int = 6,
              eps: float = 0.1, seed: int = 0, min_ess: float = MIN_ESS) -> RareEventResult:
    """P(tau <= T) by splitting: ``replicates`` independent runs of the interacting-particle
    estimator of ``_smc_once`` (each unbiased, so their mean is), the 95% t-interval from
    their spread. ``lam=None``: chosen by ``choose_lambda`` on ``pilot_particles`` (default
    particles / 4) particles. ``samples`` = particles x replicates; ``rel_var`` is the relative
    variance of one run, the speed-up counts work in path-steps: (1 - p) / p plain Monte Carlo
    paths of min(tau, T) <= T steps against rel_var x (steps of one run).

    Warned (``warning``): fewer than 10 replicates, a replicate without any hit, fewer than
    ``min_ess`` effective hits in all, or a resampling step whose ESS fell below
    ``MIN_RESAMPLE_FRAC`` of the particles (the estimate is then heavy-tailed: tested against
    the exact answer, such runs are typically far too small with a narrow interval)."""
    from scipy import stats

    _check(params, start, target, T, particles, 1, 0.0, "agent")
    for name, v, lo in (("replicates", replicates, 2), ("pilot_replicates", pilot_replicates, 2)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} = {v!r} is invalid: must be an integer >= {lo}")
    if lam is not None and not (math.isfinite(lam) and lam >= 0):
        raise ValueError(f"lam = {lam!r} is invalid: must be a finite number >= 0")
    t0 = time.perf_counter()
    if lam is None:
        lam = choose_lambda(params, start, target, T, eps=eps, seed=seed,
                            particles=pilot_particles or max(particles // 4, 50),
                            replicates=pilot_replicates).lam
    test = _target_test(target, params, eps)
    rngs = [np.random.default_rng(c) for c in np.random.SeedSequence([seed, 3]).spawn(replicates)]
    runs = [_smc_once(params, start, test, target, T, particles, float(lam), r, eps)
            for r in rngs]
    z = np.array([r.estimate for r in runs])
    ess = float(sum(r.ess for r in runs))
    hits = int(sum(r.hits for r in runs))
    cost = int(sum(r.cost for r in runs))
    resample_ess = float(min(r.resample_ess for r in runs))
    est = float(z.mean())
    R = replicates
    half = float(stats.t.ppf(0.975, R - 1) * z.std(ddof=1) / math.sqrt(R))
    rel = relative_variance(z)
    speed = (((1 - est) / est) * T / (rel * cost / R)
             if est > 0 and est < 1 and math.isfinite(rel) and rel > 0 else math.nan)
    warn = []
    if R < 10:
        warn.append(f"only {R} replicates")
    if np.any(z == 0):
        warn.append(f"{int(np.count_nonzero(z == 0))} of {R} replicates never hit the target")
    if ess < min_ess:
        warn.append(f"ESS {ess:.1f} < {min_ess:g} effective hits")
    if resample_ess < MIN_RESAMPLE_FRAC * particles:
        warn.append(f"a resampling step kept an ESS of {resample_ess:.1f} of {particles} "
                    f"particles (< {MIN_RESAMPLE_FRAC:g}: lam = {lam:g} too large)")
    warning = ("; ".join(warn) + ": the interval and the speed-up are not reliable") if warn \
        else ""
    if warning:
        speed = math.nan
    return RareEventResult(est, max(est - half, 0.0), est + half, ess, math.nan,
                           particles * R, hits, 0.0, "splitting", target, T, rel, speed,
                           math.nan, time.perf_counter() - t0, method="splitting",
                           replicates=R, lam=float(lam), cost_steps=cost, warning=warning,
                           resample_ess=resample_ess)


# ---- a case with an exact answer -------------------------------------------------------

def exact_two_walkers(eta: float, eps: float, T: int, grid: int = 40001) -> float:
    """P(tau <= T) for the disorder target of two agents that do not interact (radius 0, so
    each is its own only neighbour) under uniform noise on [-eta, eta], from headings 0, 0.

    Then D_t = theta_1 - theta_2 is a random walk with triangular increments on
    [-2 eta, 2 eta], phi = |cos(D / 2)| and the target is |wrap(D)| >= a = 2 arccos(eps). With
    2 eta < 2 pi - 2 a no step jumps over the target arc, so p = sum_t P(survive to t - 1,
    hit at t), from the density of the surviving D on a grid of (-a, a) (each hit term is
    the closed-form triangular tail, integrated against the density by the trapezoid rule;
    the density is propagated by FFT convolution). Accurate to ~1e-4 relative at the default
    grid (compare grid and 2 grid)."""
    from scipy.signal import fftconvolve

    if not (0 < eps < 1):
        raise ValueError(f"eps = {eps!r} is invalid: must lie in (0, 1)")
    a = 2.0 * math.acos(eps)
    if not (0 < eta and 2 * eta < 2 * math.pi - 2 * a):
        raise ValueError(f"eta = {eta!r} is invalid: must lie in (0, pi - a) = "
                         f"(0, {math.pi - a:.6g}) (no step may jump over the target arc)")
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 1:
        raise ValueError(f"T = {T!r} is invalid: must be an integer >= 1")
    c = 2.0 * eta

    def tail(y):  # P(inc >= y), inc triangular on [-c, c]
        y = np.asarray(y, float)
        return np.where(y <= -c, 1.0, np.where(y >= c, 0.0, np.where(
            y >= 0, (c - y) ** 2 / (2 * c * c), 1.0 - (c + y) ** 2 / (2 * c * c))))

    def hit_prob(x):  # P(|x + inc| >= a)
        return tail(a - x) + tail(a + x)  # P(inc >= a - x) + P(inc <= -a - x)

    p = float(hit_prob(np.zeros(1))[0])  # t = 1, from D_0 = 0
    if T == 1:
        return p
    x = np.linspace(-a, a, grid)
    h = x[1] - x[0]
    wts = np.full(grid, h)
    wts[[0, -1]] = h / 2
    k_half = int(math.ceil(c / h))
    kx = np.arange(-k_half, k_half + 1) * h
    kern = np.clip(c - np.abs(kx), 0.0, None) / (c * c)  # triangular density
    f = np.clip(c - np.abs(x), 0.0, None) / (c * c)  # density of D_1 on (-a, a)
    hp = hit_prob(x)
    for _ in range(2, T + 1):
        p += float(np.sum(f * wts * hp))
        f = fftconvolve(f * wts, kern, mode="same")
        f = np.clip(f, 0.0, None)
    return p


def plot_exact_check(path, *, eta: float = 0.15, eps: float = 0.5,
                     Ts=(6, 8, 10, 12, 16, 20, 30), particles: int = 1000,
                     replicates: int = 20, plain: int = 100_000, seed: int = 0) -> dict:
    """The figure of docs/long_runs.md: for the two non-interacting agents of
    ``exact_two_walkers``, P(tau <= T) exactly (line), by splitting (points, 95% intervals)
    and by plain Monte Carlo with ``plain`` paths (where it sees a hit; else its
    rule-of-three upper bound, a triangle), on log axes. Returns the numbers drawn."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    from vicsek_env.core.noise import UniformNoise
    from vicsek_env.science.reproduce import _savefig

    p = VicsekParams(n=2, system="I", boundary="open", L=1.0, v=0.01, radius=0.0,
                     noise=UniformNoise(eta))
    s = ordered_start(p, 0)
    tt = np.arange(1, max(Ts) + 1)
    exact = np.array([exact_two_walkers(eta, eps, int(t)) for t in tt])
    rows = []
    for T in Ts:
        r = splitting(p, s, "disorder", int(T), particles=particles, replicates=replicates,
                      eps=eps, seed=seed)
        mc = plain_monte_carlo(p, s, "disorder", int(T), samples=plain, eps=eps, seed=seed + 1)
        rows.append({"T": int(T), "exact": float(exact[T - 1]), "estimate": r.estimate,
                     "ci_low": r.ci_low, "ci_high": r.ci_high, "speedup": r.speedup,
                     "warning": r.warning, "plain": mc.estimate, "plain_hi": mc.ci_high,
                     "plain_lo": mc.ci_low})
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    keep = exact > 1e-15
    ax.plot(tt[keep], exact[keep], "k-", lw=1, label="exact (grid, n = 2, radius 0)")
    Tv = np.array([r["T"] for r in rows])
    est = np.array([r["estimate"] for r in rows])
    lo = np.array([r["ci_low"] for r in rows])
    hi = np.array([r["ci_high"] for r in rows])
    ax.errorbar(Tv, est, yerr=np.vstack((est - np.maximum(lo, est * 1e-3), hi - est)),
                fmt="o", color="tab:blue", ms=4, capsize=3,
                label=f"splitting, {replicates} x {particles} particles, 95% interval")
    seen = np.array([r["plain"] > 0 for r in rows])
    if seen.any():
        ax.errorbar(Tv[seen], [r["plain"] for r, k in zip(rows, seen) if k],
                    yerr=np.vstack(([r["plain"] - max(r["plain_lo"], r["plain"] * 1e-3)
                                     for r, k in zip(rows, seen) if k],
                                    [r["plain_hi"] - r["plain"] for r, k in zip(rows, seen)
                                     if k])),
                    fmt="s", color="tab:orange", ms=4, capsize=3,
                    label=f"plain Monte Carlo, {plain} paths")
    if (~seen).any():
        ax.plot(Tv[~seen], [r["plain_hi"] for r, k in zip(rows, seen) if not k], "v",
                color="tab:orange", ms=5, label="plain Monte Carlo: no hit (3/N bound)")
    ax.set_yscale("log")
    ax.set_xlabel("horizon T (steps)")
    ax.set_ylabel(r"P($\tau \leq T$)")
    ax.set_title(rf"disorder $\varphi \leq {eps:g}$, two free agents, uniform noise "
                 rf"$\eta$ = {eta:g}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _savefig(fig, Path(path))
    plt.close(fig)
    return {"eta": eta, "eps": eps, "rows": rows}
