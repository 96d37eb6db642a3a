"""The controlled Systems I and II (`model2_new`, `model2`) as pure batched functions.

    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)),  X_i(t+1) = X_i(t) + v e(theta_i(t+1))
    |u_i(t)| <= eta - delta_i(t),   |b_i(t)| <= delta_i(t),   delta_i(t) in (0, eta]

u is the control (the action), delta the uncertainty width (fixed by the env, or chosen by
the agent each step), b the uncertainty, drawn by an *uncertainty model*. Lemma `robust`:
the uncontrolled noisy model follows a controlled step with probability at least
prod_i P(xi in [u_i - delta_i, u_i + delta_i]) (for uniform noise, prod_i delta_i / eta), so
``log_path_prob`` (the sum of the logs over agents) is reported with every step.

Everything here works on B copies of n agents at once and knows nothing of PettingZoo:
headings (B, n), positions (B, n, 2), actions (B, n, action_dim), observations
(B, n, obs_dim). ``ControlledVicsek`` is a small stateful batch over the functions, the core
of both the PettingZoo env (B = 1) and the array-native vector env.

Random stream (one ``np.random.Generator``): ``reset`` draws ``initial_state(params, rng, B)``
exactly as ``VicsekModel.reset`` does (then, with ``start="ordered"``, the headings again);
each ``step`` draws only the uncertainty b. So with u = 0, delta = eta and uniform b the
controlled system reproduces ``VicsekModel`` draw for draw (same seed, same trajectory).

Public API (stable):
    TASKS, REWARDS, UNCERTAINTIES, ACTION_MODES
    ControlConfig(task, K, action_mode, delta, delta_min, uncertainty, reward, reward_scope,
                  terminate_on_target, max_steps, alpha, eps, target_heading, start,
                  obs_position, obs_time, egocentric).resolved(params) -> ControlConfig
    action_bounds(cfg, params) -> (low (a,), high (a,))          a = 1 fixed, 2 adaptive
    clip_actions(actions (B,n,a), cfg, params) -> (u (B,n), delta (B,n), clipped (B,n) bool)
    sample_uncertainty(cfg, params, rng, state, u, delta) -> b (B,n)
    log_prob_agents(noise, u, delta) -> (B,n);  log_path_prob(noise, u, delta) -> (B,)
    controlled_step(state, u, b, params, tilde=None) -> (new_state, tilde_used (B,n))
    observation_layout(cfg, params) -> list[ObsField];  observation_bounds(cfg, params)
    observe(state, tilde, nb, cfg, params, t (B,)) -> (B,n,obs_dim) float32
    k_nearest(nb, K) -> (entry (B*n, K) int64 into nb arrays, -1 empty; count (B*n,))
    reward(name, scope, headings, nb, cfg) -> (B,n)
    target_reached(task, headings, nb, cfg) -> (B,) bool
    n_components(nb) -> (B,);  component_sizes(nb) -> (B,n)
    ControlledVicsek(params, cfg, batch=1, method="auto"): reset(rng, which=None) -> obs,
        step(actions, rng) -> StepResult, set_state(state) -> obs, aligned, neighbors, t, ...
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numba import njit
from scipy import sparse
from scipy.sparse import csgraph

from vicsek_env.metrics import covering_arc, order_parameter
from vicsek_env.model import (
    VicsekState,
    advance,
    aligned_headings,
    initial_state,
    step,
    wrap_angle,
)
from vicsek_env.neighbors import Method, Neighbors, neighbor_lists
from vicsek_env.noise import CustomNoise, Noise, UniformNoise, ZeroNoise
from vicsek_env.params import DefaultWeights, VicsekParams
from vicsek_env.validation import check_int, check_positive_finite

__all__ = [
    "TASKS",
    "REWARDS",
    "UNCERTAINTIES",
    "ACTION_MODES",
    "ControlConfig",
    "ObsField",
    "StepResult",
    "ControlledVicsek",
    "action_bounds",
    "clip_actions",
    "check_actions",
    "sample_uncertainty",
    "log_prob_agents",
    "log_path_prob",
    "controlled_step",
    "observation_layout",
    "observation_bounds",
    "observe",
    "k_nearest",
    "reward",
    "target_reached",
    "n_components",
    "component_sizes",
    "local_order",
    "local_covering_arc",
]

PI = math.pi
TWO_PI = 2.0 * math.pi

#: The paper's tasks; each names its target set and default reward (see ``target_reached``).
TASKS = ("order", "disorder", "spread", "turn", "disconnect")
REWARDS = ("order", "disorder", "spread", "turn", "disconnect")
UNCERTAINTIES = ("uniform", "zero", "extreme", "noise")
ACTION_MODES = ("fixed", "adaptive")
STARTS = ("params", "ordered")

#: An action component counts as clipped only if it lies outside its bound by more than this
#: fraction of eta: float32 action spaces round their bounds, which is not a real violation.
CLIP_TOL = 1e-6

Adversary = Callable[[VicsekState, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ControlConfig:
    """Env-level options of the control problem; with ``VicsekParams`` it fixes an env.

    Fields (angles in radians):
        task: "order" (target S1_alpha), "disorder" (S2_eps), "spread" ((S3_pi)^c),
            "turn" (S1_alpha rotated to ``target_heading``), "disconnect" (G not weakly
            connected).
        K: neighbour slots in the observation (>= 0).
        action_mode: "fixed" (action = u, delta = ``delta``) or "adaptive" (action =
            (u, delta_i), delta_i in [delta_min, eta]).
        delta: the fixed uncertainty width, in (0, eta]; None: eta / 4. delta = eta forces
            u = 0 (the uncontrolled model under uniform b).
        delta_min: the smallest delta in adaptive mode, in (0, eta]; None: eta / 100.
        uncertainty: "uniform" b ~ U[-delta, delta] (default), "zero", "extreme" (+-delta,
            random sign), "noise" (xi ~ the model's noise conditioned on [u - delta, u + delta],
            b = xi - u), or an adversary ``fn(state, u (B,n), delta (B,n)) -> b (B,n)``,
            checked to satisfy |b| <= delta.
        reward: one of ``REWARDS``; None: the task's own.
        reward_scope: "shared" (every agent gets the global value) or "local" (a
            neighbourhood version, see ``reward``).
        terminate_on_target: end the episode (terminated) when the target set is reached.
        max_steps: truncation horizon (>= 1).
        alpha: width of S1 (order, turn), in (0, 2 pi]; None: eta.
        eps: S2_eps threshold (disorder), in (0, 1).
        target_heading: the turn task's heading, in [-pi, pi).
        start: "params" (the params' initial condition) or "ordered" (positions as params,
            headings then redrawn uniform on [-alpha/2, alpha/2], i.e. inside S1_alpha,
            the starting set of the paper's disorder, spread, turn and disconnect results).
        obs_position: add own position / L to the observation.
        obs_time: add t / max_steps.
        egocentric: express thetã, neighbour offsets and headings in the agent's frame.
    """

    task: Literal["order", "disorder", "spread", "turn", "disconnect"] = "order"
    K: int = 8
    action_mode: Literal["fixed", "adaptive"] = "fixed"
    delta: float | None = None
    delta_min: float | None = None
    uncertainty: str | Adversary = "uniform"
    reward: str | None = None
    reward_scope: Literal["shared", "local"] = "shared"
    terminate_on_target: bool = False
    max_steps: int = 500
    alpha: float | None = None
    eps: float = 0.1
    target_heading: float = PI / 2
    start: Literal["params", "ordered"] = "params"
    obs_position: bool = False
    obs_time: bool = False
    egocentric: bool = False

    def __post_init__(self) -> None:
        def choice(name: str, value: Any, allowed: tuple) -> None:
            if value not in allowed:
                raise ValueError(
                    f"ControlConfig.{name} = {value!r} is invalid: must be one of {allowed}"
                )

        choice("task", self.task, TASKS)
        check_int("ControlConfig.K", self.K, 0)
        choice("action_mode", self.action_mode, ACTION_MODES)
        if self.delta is not None:
            check_positive_finite("ControlConfig.delta", self.delta, "a finite width in (0, eta]")
        if self.delta_min is not None:
            check_positive_finite("ControlConfig.delta_min", self.delta_min,
                                  "a finite width in (0, eta]")
        if not callable(self.uncertainty):
            choice("uncertainty", self.uncertainty, UNCERTAINTIES)
        if self.reward is not None:
            choice("reward", self.reward, REWARDS)
        choice("reward_scope", self.reward_scope, ("shared", "local"))
        for name in ("terminate_on_target", "obs_position", "obs_time", "egocentric"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(
                    f"ControlConfig.{name} = {getattr(self, name)!r} is invalid: must be a bool"
                )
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
        delta = eta / 4.0 if self.delta is None else float(self.delta)
        delta_min = eta / 100.0 if self.delta_min is None else float(self.delta_min)
        for name, value in (("delta", delta), ("delta_min", delta_min)):
            if value > eta * (1 + 1e-12):
                raise ValueError(
                    f"ControlConfig.{name} = {value!r} is invalid: must be in (0, eta] = "
                    f"(0, {eta!r}]"
                )
        if self.uncertainty == "noise" and isinstance(params.noise, CustomNoise) \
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


# ---- actions and uncertainty --------------------------------------------------------------

def action_bounds(cfg: ControlConfig, params: VicsekParams) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds of one agent's action: fixed (u,) in [-(eta - delta), eta - delta];
    adaptive (u, delta) in [-(eta - delta_min), eta - delta_min] x [delta_min, eta]."""
    cfg = cfg if cfg.delta is not None else cfg.resolved(params)
    eta = params.eta
    if cfg.action_mode == "fixed":
        m = eta - cfg.delta
        return np.array([-m]), np.array([m])
    m = eta - cfg.delta_min
    return np.array([-m, cfg.delta_min]), np.array([m, eta])


def check_actions(actions: Any, B: int, n: int, action_dim: int) -> np.ndarray:
    """Actions as a float64 (B, n, action_dim) array; ValueError on shape, dtype, NaN, inf."""
    a = np.asarray(actions)
    if a.dtype.kind not in "fiu":
        raise ValueError(
            f"actions have dtype {a.dtype}: expected a real number type (float or int)"
        )
    if a.shape != (B, n, action_dim):
        raise ValueError(f"actions have shape {a.shape}: expected {(B, n, action_dim)}")
    a = a.astype(np.float64, copy=False)
    if not np.isfinite(a).all():
        bad = tuple(int(x) for x in np.argwhere(~np.isfinite(a))[0])
        raise ValueError(
            f"actions contain {a[bad]!r} at index {bad}: NaN and inf are not allowed"
        )
    return a


def clip_actions(
    actions: np.ndarray, cfg: ControlConfig, params: VicsekParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip (B, n, a) actions into the admissible set: (u, delta, clipped), each (B, n).

    Adaptive mode clips delta into [delta_min, eta] first, then u into +-(eta - delta_i).
    ``clipped`` is true where some component was out of range by more than CLIP_TOL * eta.
    """
    eta = params.eta
    tol = CLIP_TOL * eta
    if cfg.action_mode == "fixed":
        delta = np.full(actions.shape[:2], cfg.delta)
        raw_u = actions[..., 0]
        m = eta - cfg.delta
        u = np.minimum(np.maximum(raw_u, -m), m)
        clipped = np.abs(raw_u) > m + tol
        return u, delta, clipped
    raw_u, raw_d = actions[..., 0], actions[..., 1]
    delta = np.clip(raw_d, cfg.delta_min, eta)
    m = eta - delta
    u = np.clip(raw_u, -m, m)
    clipped = (np.abs(raw_u) > m + tol) | (raw_d < cfg.delta_min - tol) | (raw_d > eta + tol)
    return u, delta, clipped


def sample_uncertainty(
    cfg: ControlConfig,
    params: VicsekParams,
    rng: np.random.Generator,
    state: VicsekState,
    u: np.ndarray,
    delta: np.ndarray,
) -> np.ndarray:
    """b: (B, n), |b| <= delta, by ``cfg.uncertainty`` (see ``ControlConfig``)."""
    kind = cfg.uncertainty
    if callable(kind):
        b = np.asarray(kind(state, u, delta), dtype=float)
        if b.shape != u.shape:
            raise ValueError(f"uncertainty adversary returned shape {b.shape}: expected {u.shape}")
        if not np.isfinite(b).all():
            raise ValueError("uncertainty adversary returned NaN or inf")
        over = np.abs(b) > delta * (1 + 1e-9)
        if over.any():
            idx = tuple(int(x) for x in np.argwhere(over)[0])
            raise ValueError(
                f"uncertainty adversary returned b{list(idx)} = {b[idx]!r}, outside "
                f"[-delta, delta] = [-{delta[idx]!r}, {delta[idx]!r}]"
            )
        return np.clip(b, -delta, delta)
    if kind == "uniform":
        # numpy's uniform(low, high) is low + (high - low) * random(): written out (faster
        # with array bounds), and with delta = eta it is draw for draw UniformNoise(eta).sample.
        return -delta + (delta + delta) * rng.random(delta.shape)
    if kind == "zero":
        return np.zeros_like(u)
    if kind == "extreme":
        return np.where(rng.random(u.shape) < 0.5, -delta, delta)
    if kind == "noise":
        xi = params.noise.sample_interval(rng, u - delta, u + delta)
        return np.clip(xi - u, -delta, delta)
    raise ValueError(f"uncertainty = {kind!r} is invalid: must be one of {UNCERTAINTIES} or callable")


def log_prob_agents(noise: Noise, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """log P(xi_i in [u_i - delta_i, u_i + delta_i]) per agent: (B, n) (Lemma `robust`).

    Admissible (|u| <= eta - delta) uniform noise: exactly log(delta / eta)."""
    if isinstance(noise, UniformNoise):
        return np.log(delta / noise.eta)
    return noise.log_prob_interval(u - delta, u + delta)


def log_path_prob(noise: Noise, u: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Log of the lower bound on the probability that the noisy model follows this controlled
    step, summed over agents: (B,). For uniform noise it is sum_i log(delta_i / eta)."""
    return log_prob_agents(noise, u, delta).sum(axis=-1)


def controlled_step(
    state: VicsekState,
    u: np.ndarray,
    b: np.ndarray,
    params: VicsekParams,
    tilde: np.ndarray | None = None,
    method: Method = "auto",
) -> tuple[VicsekState, np.ndarray]:
    """theta(t+1) = wrap(thetã(t) + u + b) and the move, through the core.

    Without ``tilde`` this is ``model.step(state, u + b, params)``, bitwise. With ``tilde``
    (thetã(t) of ``state``, already known) it skips recomputing it and only moves
    (``model.advance``); the core's fused step kernel may round differently (~1e-16).
    Returns (new state, thetã(t)).
    """
    if tilde is None:
        return step(state, u + b, params, method)
    theta, pos = advance(tilde, u + b, state.positions, params.v, params.box)
    return VicsekState(pos, theta, state.radii, state.t + 1), tilde


# ---- observations --------------------------------------------------------------------------

@dataclass(frozen=True)
class ObsField:
    """One block of the observation vector: columns [start, stop), bounds and meaning."""

    name: str
    start: int
    stop: int
    low: float
    high: float
    description: str


def observation_layout(cfg: ControlConfig, params: VicsekParams) -> list[ObsField]:
    """The observation vector of one agent, block by block (the docstring table is this)."""
    out: list[ObsField] = []
    pos = 0

    def add(name: str, width: int, low: float, high: float, desc: str) -> None:
        nonlocal pos
        out.append(ObsField(name, pos, pos + width, low, high, desc))
        pos += width

    frame = "relative to own heading" if cfg.egocentric else "absolute"
    add("heading", 2, -1.0, 1.0, "own heading theta_i: (cos, sin)")
    add("aligned", 2, -1.0, 1.0, f"thetã_i, the neighbourhood's aligned heading ({frame}): "
        "(cos, sin)")
    add("n_neighbors", 1, 0.0, 1.0, "number of other agents inside r_i, divided by n - 1")
    for k in range(cfg.K):
        add(f"nb{k}_offset", 2, -1.0, 1.0,
            f"{k}-th nearest neighbour: X_j - X_i (minimal image) / r_i ({frame}); 0 if empty")
        add(f"nb{k}_heading", 2, -1.0, 1.0, f"{k}-th nearest neighbour heading ({frame}): "
            "(cos, sin); 0 if empty")
        add(f"nb{k}_mask", 1, 0.0, 1.0, f"1 if slot {k} holds a neighbour, else 0")
    if cfg.obs_position:
        if params.periodic:
            add("position", 2, 0.0, 1.0, "own position X_i / L")
        else:
            add("position", 2, -np.inf, np.inf, "own position X_i / L (open plane: unbounded)")
    if cfg.obs_time:
        add("time", 1, 0.0, 1.0, "step counter t / max_steps")
    return out


def observation_bounds(cfg: ControlConfig, params: VicsekParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high): (obs_dim,) float32 each."""
    layout = observation_layout(cfg, params)
    dim = layout[-1].stop
    low = np.empty(dim, np.float32)
    high = np.empty(dim, np.float32)
    for f in layout:
        low[f.start:f.stop] = f.low
        high[f.start:f.stop] = f.high
    return low, high


def obs_dim(cfg: ControlConfig) -> int:
    return 5 + 5 * cfg.K + 2 * bool(cfg.obs_position) + bool(cfg.obs_time)


def _others(nb: Neighbors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entries of nb that are not the agent itself: (entry ids, rows, counts per row)."""
    rows = nb.rows
    keep = np.flatnonzero(nb.indices != rows % nb.n)
    return keep, rows[keep], np.bincount(rows[keep], minlength=nb.B * nb.n)


def k_nearest(nb: Neighbors, K: int) -> tuple[np.ndarray, np.ndarray]:
    """The K nearest other agents of every row, nearest first (ties: stable by list order).

    Returns (entry (B*n, K) int64: index into nb.indices / nb.offsets, -1 for an empty slot;
    count (B*n,): number of other agents inside r_i).
    """
    R = nb.B * nb.n
    keep, rows, cnt = _others(nb)
    entry = np.full((R, K), -1, np.int64)
    if K == 0 or keep.size == 0:
        return entry, cnt
    start = np.zeros(R + 1, np.int64)
    np.cumsum(cnt, out=start[1:])
    col = np.arange(keep.size) - start[rows]
    width = int(cnt.max())
    off = nb.offsets[keep]
    D = np.full((R, width), np.inf)
    D[rows, col] = off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1]
    E = np.full((R, width), -1, np.int64)
    E[rows, col] = keep
    if width > K:
        part = np.argpartition(D, K - 1, axis=1)[:, :K]
        order = np.argsort(np.take_along_axis(D, part, axis=1), axis=1, kind="stable")
        sel = np.take_along_axis(part, order, axis=1)
    else:
        sel = np.argsort(D, axis=1, kind="stable")
    chosen = np.take_along_axis(E, sel, axis=1)
    entry[:, : chosen.shape[1]] = chosen
    return entry, cnt


_PI_BELOW = float(np.nextafter(PI, 0.0))


@njit(cache=True)
def _obs_kernel(indptr, indices, offsets, n, theta, cos_t, sin_t, radii, K, ego, mode,
                tilde, out):
    """One pass over the CSR neighbour lists of all R = B*n rows, writing obs columns
    [0, 5 + 5K) of ``out`` (R, obs_dim) float32.

    mode 0: ``tilde`` (R,) is given (thetã from the core, any weights). mode 1 / 2: thetã is
    computed here from the default-weight sums over N_i (sum cos, sum sin / sum theta, |N_i|:
    the terms of the core's alignment), System I (atan2, pi mapped to -pi) / System II
    (mean, kept below pi), and written into ``tilde``. The K nearest others come from an
    insertion into a sorted buffer (nearest first, ties by list order).
    """
    R = theta.shape[0]
    bd = np.empty(max(K, 1))
    be = np.empty(max(K, 1), np.int64)
    inv_n = 1.0 / max(n - 1, 1)
    for r in range(R):
        base = (r // n) * n
        i = r - base
        sc = 0.0
        ss = 0.0
        st = 0.0
        m = 0
        for e in range(indptr[r], indptr[r + 1]):
            g = base + indices[e]
            sc += cos_t[g]
            ss += sin_t[g]
            st += theta[g]
            if indices[e] == i or K == 0:
                continue
            d = offsets[e, 0] * offsets[e, 0] + offsets[e, 1] * offsets[e, 1]
            if m < K:
                pos = m
                m += 1
            elif d < bd[K - 1]:
                pos = K - 1
            else:
                continue
            while pos > 0 and bd[pos - 1] > d:
                bd[pos] = bd[pos - 1]
                be[pos] = be[pos - 1]
                pos -= 1
            bd[pos] = d
            be[pos] = e
        deg = indptr[r + 1] - indptr[r]
        if mode == 1:
            a = math.atan2(ss, sc)
            tilde[r] = -PI if a >= PI else a
        elif mode == 2:
            tilde[r] = min(st / deg, _PI_BELOW)
        ci = cos_t[r]
        si = sin_t[r]
        ct = math.cos(tilde[r])
        sn = math.sin(tilde[r])
        if ego:
            ct, sn = ct * ci + sn * si, sn * ci - ct * si
        out[r, 0] = ci
        out[r, 1] = si
        out[r, 2] = ct
        out[r, 3] = sn
        out[r, 4] = (deg - 1) * inv_n
        inv = 1.0 / radii[r] if radii[r] > 0 else 0.0
        for k in range(K):
            c0 = 5 + 5 * k
            if k >= m:
                for q in range(5):
                    out[r, c0 + q] = 0.0
                continue
            e = be[k]
            g = base + indices[e]
            dx = offsets[e, 0] * inv
            dy = offsets[e, 1] * inv
            cj = cos_t[g]
            sj = sin_t[g]
            if ego:
                dx, dy = dx * ci + dy * si, dy * ci - dx * si
                cj, sj = cj * ci + sj * si, sj * ci - cj * si
            out[r, c0] = min(max(dx, -1.0), 1.0)
            out[r, c0 + 1] = min(max(dy, -1.0), 1.0)
            out[r, c0 + 2] = cj
            out[r, c0 + 3] = sj
            out[r, c0 + 4] = 1.0


@njit(cache=True)
def _measures_kernel(theta, cos_t, sin_t, phi, d_theta, max_abs):
    """Per copy of (B, n) headings: phi, d_theta (as ``metrics.covering_arc``), max |theta|."""
    B, n = theta.shape
    for b in range(B):
        sc = 0.0
        ss = 0.0
        m = 0.0
        for i in range(n):
            sc += cos_t[b, i]
            ss += sin_t[b, i]
            m = max(m, abs(theta[b, i]))
        phi[b] = math.sqrt(sc * sc + ss * ss) / n
        max_abs[b] = m
        h = np.sort(theta[b])
        gap = h[0] + TWO_PI - h[n - 1]
        for i in range(n - 1):
            gap = max(gap, h[i + 1] - h[i])
        d_theta[b] = max(TWO_PI - gap, 0.0)


def _observe_into(state: VicsekState, nb: Neighbors, cfg: ControlConfig, params: VicsekParams,
                  t, tilde: np.ndarray | None):
    """(obs (B, n, obs_dim) float32, thetã (B, n), cos theta (B, n), sin theta (B, n)).

    tilde None: thetã computed in the pass (default weights only); else used as given."""
    B, n = state.headings.shape
    R = B * n
    theta = np.ascontiguousarray(state.headings, float).reshape(R)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    if tilde is None:
        mode = 1 if params.system == "I" else 2
        tl = np.empty(R)
    else:
        mode = 0
        tl = np.ascontiguousarray(tilde, float).reshape(R)
    out = np.empty((R, obs_dim(cfg)), np.float32)
    _obs_kernel(nb.indptr, nb.indices, np.ascontiguousarray(nb.offsets), n, theta, cos_t,
                sin_t, np.ascontiguousarray(state.radii, float).reshape(R), cfg.K,
                bool(cfg.egocentric), mode, tl, out)
    col = 5 + 5 * cfg.K
    if cfg.obs_position:
        p = state.positions.reshape(R, 2) / params.L
        if params.periodic:
            p = np.clip(p, 0.0, 1.0)
        out[:, col: col + 2] = p
        col += 2
    if cfg.obs_time:
        tt = np.zeros(B) if t is None else np.asarray(t, float)
        out[:, col] = np.clip(np.repeat(tt / cfg.max_steps, n), 0.0, 1.0)
    return out.reshape(B, n, -1), tl.reshape(B, n), cos_t.reshape(B, n), sin_t.reshape(B, n)


def observe(
    state: VicsekState,
    tilde: np.ndarray,
    nb: Neighbors,
    cfg: ControlConfig,
    params: VicsekParams,
    t: np.ndarray | None = None,
) -> np.ndarray:
    """Local observations of all B*n agents: (B, n, obs_dim) float32, layout
    ``observation_layout``. tilde: thetã (B, n) of ``state``; nb: its neighbour lists;
    t: (B,) step counters (for ``obs_time``). One compiled pass over the lists (no per-agent
    Python loop); ``k_nearest`` is the same selection in plain numpy."""
    return _observe_into(state, nb, cfg, params, t, tilde)[0]


# ---- measures, rewards and targets ---------------------------------------------------------

def _covering_arc(headings: np.ndarray) -> np.ndarray:
    """``metrics.covering_arc`` (the same numbers), without its arc-start bookkeeping."""
    h = np.sort(headings, axis=-1)
    gap = np.maximum(np.diff(h, axis=-1).max(axis=-1, initial=0.0),
                     h[..., 0] + TWO_PI - h[..., -1])
    return np.maximum(TWO_PI - gap, 0.0)


def _row_sums(nb: Neighbors, values: np.ndarray) -> np.ndarray:
    """sum over j in N_i (self included) of values[b, j]: (B, n)."""
    flat = values.reshape(-1)[nb.global_indices]
    return np.bincount(nb.rows, flat, minlength=nb.B * nb.n).reshape(nb.B, nb.n)


def local_order(headings: np.ndarray, nb: Neighbors) -> np.ndarray:
    """phi of each neighbourhood N_i (self included): (B, n) in [0, 1]."""
    sc = _row_sums(nb, np.cos(headings))
    ss = _row_sums(nb, np.sin(headings))
    cnt = np.maximum(nb.counts, 1)
    return np.clip(np.hypot(sc, ss) / cnt, 0.0, 1.0)


def local_covering_arc(headings: np.ndarray, nb: Neighbors) -> np.ndarray:
    """d_theta of each neighbourhood N_i (self included): (B, n) in [0, 2 pi)."""
    R = nb.B * nb.n
    rows = nb.rows
    cnt = np.diff(nb.indptr)
    start = nb.indptr[:-1]
    col = np.arange(rows.size) - start[rows]
    width = max(int(cnt.max()) if cnt.size else 1, 1)
    H = np.full((R, width), np.inf)
    H[rows, col] = headings.reshape(-1)[nb.global_indices]
    H.sort(axis=1)
    gaps = np.full((R, width), -np.inf)
    if width > 1:
        with np.errstate(invalid="ignore"):  # inf - inf in the padding, masked below
            gaps[:, :-1] = np.diff(H, axis=1)
    first = H[:, 0]
    last = H[np.arange(R), np.maximum(cnt - 1, 0)]
    wrap_gap = first + TWO_PI - last
    pos = np.arange(width)[None, :]
    gaps[pos >= (cnt - 1)[:, None]] = -np.inf
    gap = np.maximum(gaps.max(axis=1), wrap_gap)
    return np.maximum(TWO_PI - gap, 0.0).reshape(nb.B, nb.n)


def _block_graph(nb: Neighbors) -> sparse.csr_matrix:
    R = nb.B * nb.n
    return sparse.csr_matrix(
        (np.ones(nb.indices.size, np.int8), nb.global_indices, nb.indptr), shape=(R, R)
    )


def _component_labels(nb: Neighbors) -> np.ndarray:
    """Weak component label of every agent over all copies (labels unique across copies)."""
    return csgraph.connected_components(_block_graph(nb), directed=True, connection="weak")[1]


def n_components(nb: Neighbors) -> np.ndarray:
    """Number of weakly connected components of G of every copy: (B,) int."""
    lab = _component_labels(nb).reshape(nb.B, nb.n)
    s = np.sort(lab, axis=1)
    return 1 + (np.diff(s, axis=1) != 0).sum(axis=1)


def component_sizes(nb: Neighbors) -> np.ndarray:
    """Size of agent i's weak component: (B, n) int."""
    lab = _component_labels(nb)
    return np.bincount(lab)[lab].reshape(nb.B, nb.n)


def reward(
    name: str, scope: str, headings: np.ndarray, nb: Neighbors, cfg: ControlConfig
) -> np.ndarray:
    """Reward of every agent: (B, n) float64. headings, nb: of the new state theta(t+1).

    shared (same value for all agents of a copy) / local (agent i's neighbourhood N_i):
        order:      phi(t+1)                     / phi of N_i
        disorder:   1 - phi(t+1)                 / 1 - phi of N_i
        spread:     min(d_theta(t+1) / pi, 1)    / min(d_theta of N_i / pi, 1)
        turn:       mean_i cos(theta_i - psi)    / cos(theta_i - psi)    (psi: target_heading)
        disconnect: 1 if G(t+1) is not weakly connected, else 0  /  1 - |C_i| / n, C_i the
                    weak component of i
    """
    B, n = headings.shape
    if scope == "shared":
        if name == "order":
            v = order_parameter(headings)
        elif name == "disorder":
            v = 1.0 - order_parameter(headings)
        elif name == "spread":
            v = np.minimum(covering_arc(headings) / PI, 1.0)
        elif name == "turn":
            v = np.cos(headings - cfg.target_heading).mean(axis=-1)
        elif name == "disconnect":
            v = (n_components(nb) > 1).astype(float)
        else:
            raise ValueError(f"reward = {name!r} is invalid: must be one of {REWARDS}")
        return np.repeat(v[:, None], n, axis=1)
    if scope != "local":
        raise ValueError(f"reward_scope = {scope!r} is invalid: must be 'shared' or 'local'")
    if name == "order":
        return local_order(headings, nb)
    if name == "disorder":
        return 1.0 - local_order(headings, nb)
    if name == "spread":
        return np.minimum(local_covering_arc(headings, nb) / PI, 1.0)
    if name == "turn":
        return np.cos(headings - cfg.target_heading)
    if name == "disconnect":
        return 1.0 - component_sizes(nb) / n
    raise ValueError(f"reward = {name!r} is invalid: must be one of {REWARDS}")


def target_reached(
    task: str, headings: np.ndarray, nb: Neighbors | None, cfg: ControlConfig
) -> np.ndarray:
    """Whether each copy is in the task's target set: (B,) bool. cfg must be ``resolved``.

        order:      S1_alpha = {max_i |theta_i| <= alpha / 2}
        disorder:   S2_eps = {phi <= eps}
        spread:     (S3_pi)^c = {d_theta >= pi}
        turn:       {max_i |wrap(theta_i - psi)| <= alpha / 2}
        disconnect: G not weakly connected (needs nb)
    """
    if task == "order":
        return np.max(np.abs(headings), axis=-1) <= cfg.alpha / 2.0
    if task == "disorder":
        return order_parameter(headings) <= cfg.eps
    if task == "spread":
        return covering_arc(headings) >= PI
    if task == "turn":
        return np.max(np.abs(wrap_angle(headings - cfg.target_heading)), axis=-1) <= cfg.alpha / 2
    if task == "disconnect":
        if nb is None:
            raise ValueError("target_reached('disconnect') needs the neighbour lists nb")
        return n_components(nb) > 1
    raise ValueError(f"task = {task!r} is invalid: must be one of {TASKS}")


# ---- the stateful batch -------------------------------------------------------------------

@dataclass
class StepResult:
    """What one batched step returns. B copies, n agents."""

    obs: np.ndarray            # (B, n, obs_dim) float32, of the new state
    rewards: np.ndarray        # (B, n) float64
    in_target: np.ndarray      # (B,) bool
    terminated: np.ndarray     # (B,) bool: terminate_on_target and in_target
    truncated: np.ndarray      # (B,) bool: t == max_steps and not terminated
    phi: np.ndarray            # (B,)
    d_theta: np.ndarray        # (B,)
    clipped: np.ndarray        # (B, n) bool, this step
    log_prob: np.ndarray       # (B,) this step's log path-probability bound
    u: np.ndarray = field(repr=False, default=None)      # (B, n) applied control
    delta: np.ndarray = field(repr=False, default=None)  # (B, n) applied width
    b: np.ndarray = field(repr=False, default=None)      # (B, n) drawn uncertainty


class ControlledVicsek:
    """B copies of the controlled system with their episode bookkeeping, arrays only.

    Attributes after ``reset``: state (VicsekState), aligned (thetã of state, (B, n)),
    neighbors (Neighbors of state), t (B,) int, clip_counts (B, n) int64 (episode totals),
    log_prob (B,) and log_prob_agents (B, n) (episode totals of the Lemma `robust` bound),
    obs (B, n, obs_dim). The caller owns the generator.
    """

    def __init__(self, params: VicsekParams, config: ControlConfig | None = None,
                 batch: int = 1, method: Method = "auto") -> None:
        if not isinstance(params, VicsekParams):
            raise ValueError(f"params = {params!r} is invalid: must be a VicsekParams")
        config = ControlConfig() if config is None else config
        if not isinstance(config, ControlConfig):
            raise ValueError(f"config = {config!r} is invalid: must be a ControlConfig")
        check_int("batch", batch, 1)
        self.params = params
        self.config = config.resolved(params)
        self.B = int(batch)
        self.n = params.n
        self.method = method
        self.obs_dim = obs_dim(self.config)
        self.action_dim = self.config.action_dim
        self.obs_low, self.obs_high = observation_bounds(self.config, params)
        B, n = self.B, self.n
        self._no_clip = np.zeros((B, n), bool)
        self._delta_fixed = np.full((B, n), self.config.delta)
        self._lp_fixed = log_prob_agents(params.noise, np.zeros((B, n)), self._delta_fixed)
        self._lp_fixed_sum = self._lp_fixed.sum(axis=1)
        for arr in (self._no_clip, self._delta_fixed, self._lp_fixed, self._lp_fixed_sum):
            arr.flags.writeable = False
        self.action_low, self.action_high = action_bounds(self.config, params)
        self.state: VicsekState | None = None

    # -- state
    def _refresh(self) -> None:
        s = self.state
        p, cfg = self.params, self.config
        self.neighbors = nb = neighbor_lists(s.positions, s.radii, p.box, self.method)
        tilde = None
        if not isinstance(p.weights, DefaultWeights):
            tilde = aligned_headings(s.headings, s.positions, s.radii, system=p.system,
                                     box=p.box, weights=p.weights, method=self.method)
        self.obs, self.aligned, self._cos, self._sin = _observe_into(s, nb, cfg, p, self.t,
                                                                     tilde)
        self._phi = np.empty(self.B)
        self._d_theta = np.empty(self.B)
        self._max_abs = np.empty(self.B)
        _measures_kernel(np.ascontiguousarray(s.headings, float), self._cos, self._sin,
                         self._phi, self._d_theta, self._max_abs)

    def _draw(self, rng: np.random.Generator, k: int) -> VicsekState:
        s = initial_state(self.params, rng, k)
        if self.config.start == "ordered":
            a = self.config.alpha / 2.0
            s = VicsekState(s.positions, wrap_angle(rng.uniform(-a, a, size=(k, self.n))),
                            s.radii, 0)
        return s

    def reset(self, rng: np.random.Generator, which: np.ndarray | None = None) -> np.ndarray:
        """Draw new initial states (all copies, or those where ``which`` (B,) bool is true)
        and clear their bookkeeping. Returns obs (B, n, obs_dim)."""
        if which is None or self.state is None:
            self.state = self._draw(rng, self.B)
            self.t = np.zeros(self.B, np.int64)
            self.clip_counts = np.zeros((self.B, self.n), np.int64)
            self.log_prob = np.zeros(self.B)
            self.log_prob_agents = np.zeros((self.B, self.n))
        else:
            which = np.asarray(which, bool)
            k = int(which.sum())
            if k == 0:
                return self.obs
            new = self._draw(rng, k)
            pos, hd, rad = (self.state.positions.copy(), self.state.headings.copy(),
                            self.state.radii.copy())
            pos[which], hd[which], rad[which] = new.positions, new.headings, new.radii
            self.state = VicsekState(pos, hd, rad, 0)
            self.t[which] = 0
            self.clip_counts[which] = 0
            self.log_prob[which] = 0.0
            self.log_prob_agents[which] = 0.0
        self._refresh()
        return self.obs

    def set_state(self, state: VicsekState) -> np.ndarray:
        """Start every copy from ``state`` (validated; B must match). Returns obs."""
        state.validate(self.params)
        if state.B != self.B:
            raise ValueError(f"state has B = {state.B} copies: expected {self.B}")
        self.state = VicsekState(np.array(state.positions, float), np.array(state.headings, float),
                                 np.array(state.radii, float), 0)
        self.t = np.zeros(self.B, np.int64)
        self.clip_counts = np.zeros((self.B, self.n), np.int64)
        self.log_prob = np.zeros(self.B)
        self.log_prob_agents = np.zeros((self.B, self.n))
        self._refresh()
        return self.obs

    def in_target(self) -> np.ndarray:
        """(B,) bool for the current state (``target_reached`` of the task)."""
        cfg = self.config
        if cfg.task == "order":
            return self._max_abs <= cfg.alpha / 2.0
        if cfg.task == "disorder":
            return self._phi <= cfg.eps
        if cfg.task == "spread":
            return self._d_theta >= PI
        return target_reached(cfg.task, self.state.headings, self.neighbors, cfg)

    def measures(self) -> tuple[np.ndarray, np.ndarray]:
        """(phi (B,), d_theta (B,)) of the current state."""
        return self._phi.copy(), self._d_theta.copy()

    def global_state(self) -> np.ndarray:
        """(B, 4 n) float32: positions (x, y per agent), headings, radii; see env.state()."""
        s = self.state
        return np.concatenate(
            (s.positions.reshape(self.B, -1), s.headings, s.radii), axis=1
        ).astype(np.float32)

    # -- dynamics
    def step(self, actions: np.ndarray, rng: np.random.Generator, *,
             checked: bool = False) -> StepResult:
        """Apply (B, n, action_dim) actions (validated, clipped and counted). The state is
        untouched if validation or the adversary raises. ``checked=True``: the caller has
        already validated ``actions`` as ``check_actions`` does (a finite float array of
        the right shape), so the check is skipped."""
        if self.state is None:
            raise ValueError("step() before reset(): call reset(rng) first")
        a = actions if checked else check_actions(actions, self.B, self.n, self.action_dim)
        cfg, p = self.config, self.params
        if cfg.action_mode == "fixed":
            # Fast path: the common case of no clipping, the constant delta and log bound.
            raw = a[..., 0]
            m = p.eta - cfg.delta
            if raw.min() >= -m and raw.max() <= m:
                u, clipped = raw.astype(float, copy=False), self._no_clip
            else:
                u, _, clipped = clip_actions(a, cfg, p)
            delta = self._delta_fixed
            # log(delta / eta) whatever u is for uniform noise; other noises depend on u.
            lp_agents = (self._lp_fixed if isinstance(p.noise, UniformNoise)
                         else log_prob_agents(p.noise, u, delta))
        else:
            u, delta, clipped = clip_actions(a, cfg, p)
            lp_agents = log_prob_agents(p.noise, u, delta)
        b = sample_uncertainty(cfg, p, rng, self.state, u, delta)
        # Through the core's own step (not ``advance`` with the cached thetã), so that the
        # trajectory is bitwise the core's: its fused kernel rounds differently from numpy.
        new, _ = controlled_step(self.state, u, b, p, method=self.method)
        # Commit only after everything that can raise.
        self.state = new
        self.t = self.t + 1
        if clipped is not self._no_clip:
            self.clip_counts += clipped
        lp = self._lp_fixed_sum if lp_agents is self._lp_fixed else lp_agents.sum(axis=1)
        self.log_prob = self.log_prob + lp
        self.log_prob_agents = self.log_prob_agents + lp_agents
        self._refresh()
        h = new.headings
        phi = self._phi
        name = cfg.reward_name
        if cfg.reward_scope == "shared" and name in ("order", "disorder", "spread"):
            if name == "order":
                v = phi
            elif name == "disorder":
                v = 1.0 - phi
            else:
                v = np.minimum(self._d_theta / PI, 1.0)
            rew = np.repeat(v[:, None], self.n, axis=1)
        else:
            rew = reward(cfg.reward_name, cfg.reward_scope, h, self.neighbors, cfg)
        hit = self.in_target()
        term = hit & bool(cfg.terminate_on_target)
        trunc = (self.t >= cfg.max_steps) & ~term
        return StepResult(self.obs, rew, hit, term, trunc, phi.copy(), self._d_theta.copy(),
                          clipped, lp, u, delta, b)
