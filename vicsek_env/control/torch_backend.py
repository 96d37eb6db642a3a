"""The controlled Systems I and II in torch: dynamics, observations and measures, dense per copy,
on any device, in float32 or float64 (the second implementation of ``engine.ControlledVicsek``,
for accelerators; ``backend="torch"`` of ``vicsek_env.make_torchrl``).

Everything that is not arithmetic on the state comes from the existing modules, so the two
backends cannot drift apart in meaning:

* parameters, the resolved ``ControlConfig``, the start distribution (``draw_states``), the
  observation bounds and the action bounds: a host ``ControlledVicsek(observe=False)`` that
  this class holds (``self.host``), i.e. ``config.py``, ``observations.observation_bounds``
  and ``actions.action_bounds``;
* the uncertainty vocabulary: ``uncertainty.UNCERTAINTIES``; this backend draws "uniform" and
  "zero" and refuses the others (and per-copy tuples, adversaries) with a message naming
  ``backend="numba"``;
* the target sets and rewards: the task files' own ``target`` and ``shared_reward``
  functions, evaluated on a ``tasks.Snapshot`` whose arrays are ``TorchArray`` (a thin
  wrapper that routes numpy ufuncs and functions to torch through ``__array_ufunc__`` /
  ``__array_function__``, so ``np.minimum(s.d_theta / math.pi, 1.0)`` runs on the device).
  A task function that converts its input to numpy (``np.asarray``; today only the turn
  task's target, through ``core.targets.turned_within``) still works, on the host: it is
  listed in ``host_evaluated`` (one device-to-host copy per step for that function).
  Functions that need the neighbour lists (every ``reward_scope="local"`` reward, the
  disconnect task's graph) are refused at construction.

What is computed here, in torch, is the state arithmetic of ``core._kernels`` (minimal image,
the ``|X_i - X_j| <= r_i`` test, the System I atan2 / System II mean of the weighted sums with
default or leader-follower weights, the wrap of angles and positions), the observation rows of
``observations._obs_kernel`` (the same columns, ``observation_layout``), phi, d_theta and
max |theta| (``engine._measures_kernel``), and the clip of actions into the admissible set
(as ``actions.clip_actions``). Dense: B x n x n pair tensors, meant for the n of RL tasks (up to
a few hundred); the numba engine's cell lists are the path for large n.

Random stream: resets draw on the host, from ``numpy.random.default_rng(seed)`` through the
core's ``initial_state`` (one definition of the start distribution), and move the states to the
device; every step draws b on the device from a ``torch.Generator`` seeded with the same seed.
A step issues no host synchronisation (no ``.item()``, no data-dependent shapes) unless a
task function is host-evaluated, so a GPU runs a rollout as one stream; action finiteness is
checked only on the CPU (``check_finite``), where it costs no synchronisation.

Needs torch (the ``torchrl`` extra): ``pip install torch==2.13.0 && pip install
"vicsek-env[torchrl]"``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from vicsek_env.extras import missing_extra

try:
    import torch
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise missing_extra("vicsek_env.control.torch_backend", "torchrl", exc) from exc
from numpy.lib.mixins import NDArrayOperatorsMixin

from vicsek_env.control.config import ControlConfig
from vicsek_env.control.uncertainty import UNCERTAINTIES
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.noise import UniformNoise
from vicsek_env.core.params import DefaultWeights, LeaderFollowerWeights, VicsekParams
from vicsek_env.core.validation import check_seed

__all__ = ["TorchArray", "TorchStepResult", "TorchControlledVicsek", "TORCH_UNCERTAINTIES"]

PI = math.pi
TWO_PI = 2.0 * math.pi
#: The uncertainty modes (of ``uncertainty.UNCERTAINTIES``) that the torch backend draws.
TORCH_UNCERTAINTIES = tuple(m for m in UNCERTAINTIES if m in ("uniform", "zero"))


# -- the array-protocol wrapper that lets the task files' numpy code run on torch tensors

_UFUNCS = {
    "cos": torch.cos, "sin": torch.sin, "tan": torch.tan, "exp": torch.exp, "log": torch.log,
    "sqrt": torch.sqrt, "absolute": torch.abs, "negative": torch.neg, "positive": torch.positive,
    "add": torch.add, "subtract": torch.sub, "multiply": torch.mul, "true_divide": torch.div,
    "divide": torch.div, "power": torch.pow, "remainder": torch.remainder, "mod": torch.remainder,
    "minimum": torch.minimum, "maximum": torch.maximum, "fmin": torch.fmin, "fmax": torch.fmax,
    "arctan2": torch.atan2, "hypot": torch.hypot, "floor": torch.floor, "ceil": torch.ceil,
    "less": torch.lt, "less_equal": torch.le, "greater": torch.gt, "greater_equal": torch.ge,
    "equal": torch.eq, "not_equal": torch.ne, "logical_and": torch.logical_and,
    "logical_or": torch.logical_or, "logical_not": torch.logical_not,
    "logical_xor": torch.logical_xor, "isfinite": torch.isfinite, "isnan": torch.isnan,
    "invert": lambda x: torch.logical_not(x) if x.dtype == torch.bool else torch.bitwise_not(x),
    "bitwise_and": torch.bitwise_and, "bitwise_or": torch.bitwise_or,
}


def _reduce(name: str):
    def f(x, axis=None, **kw):
        t = _unwrap(x)
        if name in ("max", "min"):
            return getattr(torch, "amax" if name == "max" else "amin")(
                t, dim=tuple(range(t.ndim)) if axis is None else axis)
        if axis is None:
            return getattr(torch, name)(t)
        return getattr(torch, name)(t, dim=axis)
    return f


def _where(c, x=None, y=None):
    if x is None:
        raise TypeError("np.where with one argument has a data-dependent shape")
    ref = next(a for a in (c, x, y) if isinstance(a, TorchArray)).t
    return torch.where(_as_tensor(c, ref), _as_tensor(x, ref), _as_tensor(y, ref))


def _clip(a, lo, hi):
    t = _unwrap(a)
    return torch.clamp(t, _as_tensor(lo, t), _as_tensor(hi, t))


_FUNCS = {
    np.mean: _reduce("mean"), np.sum: _reduce("sum"), np.max: _reduce("max"),
    np.min: _reduce("min"), np.amax: _reduce("max"), np.amin: _reduce("min"),
    np.any: _reduce("any"), np.all: _reduce("all"), np.where: _where, np.clip: _clip,
    np.abs: lambda x: torch.abs(_unwrap(x)),
}


def _unwrap(x):
    return x.t if isinstance(x, TorchArray) else x


def _as_tensor(x, ref: torch.Tensor) -> torch.Tensor:
    x = _unwrap(x)
    if isinstance(x, torch.Tensor):
        return x
    dtype = torch.bool if isinstance(x, (bool, np.bool_)) else ref.dtype if ref.is_floating_point() \
        else None
    return torch.as_tensor(x, dtype=dtype, device=ref.device)


class TorchArray(NDArrayOperatorsMixin):
    """A torch tensor that numpy code can use: ufuncs (``np.cos``, ``np.minimum``, operators,
    comparisons) and a few functions (``np.mean``, ``np.where``, ``np.clip``, ...) dispatch to
    torch on the tensor's device; ``.mean(axis)``, ``.max(axis)``, ``.astype(float)`` as
    ndarray methods. Anything else (``np.asarray``) falls back to a host copy."""

    __slots__ = ("t",)

    def __init__(self, t: torch.Tensor) -> None:
        self.t = t

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        fn = _UFUNCS.get(ufunc.__name__)
        if method != "__call__" or fn is None or kwargs.get("out") is not None:
            return NotImplemented
        ref = next(x for x in inputs if isinstance(x, TorchArray)).t
        return TorchArray(fn(*(_as_tensor(x, ref) for x in inputs)))

    def __array_function__(self, func, types, args, kwargs):
        fn = _FUNCS.get(func)
        if fn is None:
            return NotImplemented
        out = fn(*args, **kwargs)
        return TorchArray(out) if isinstance(out, torch.Tensor) else out

    def __array__(self, dtype=None, copy=None):
        a = self.t.detach().cpu().numpy()
        return a if dtype is None else a.astype(dtype)

    def __getitem__(self, key):
        return TorchArray(self.t[_unwrap(key)])

    @property
    def shape(self):
        return tuple(self.t.shape)

    @property
    def ndim(self) -> int:
        return self.t.ndim

    @property
    def dtype(self):
        return self.t.dtype

    def astype(self, dtype, copy=True):
        kind = np.dtype(dtype).kind
        if kind == "b":
            return TorchArray(self.t.to(torch.bool))
        if kind == "f":
            ft = self.t.dtype if self.t.is_floating_point() else torch.get_default_dtype()
            return TorchArray(self.t.to(ft))
        return TorchArray(self.t.to(torch.int64))

    def mean(self, axis=None):
        return TorchArray(_reduce("mean")(self, axis))

    def sum(self, axis=None):
        return TorchArray(_reduce("sum")(self, axis))

    def max(self, axis=None):
        return TorchArray(_reduce("max")(self, axis))

    def min(self, axis=None):
        return TorchArray(_reduce("min")(self, axis))

    def any(self, axis=None):
        return TorchArray(_reduce("any")(self, axis))

    def all(self, axis=None):
        return TorchArray(_reduce("all")(self, axis))

    def __repr__(self) -> str:
        return f"TorchArray({self.t!r})"


# -- the arithmetic of core._kernels, elementwise in torch


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """``core._kernels._wrap_angle``: one shift of 2 pi, the modulo as fallback, [-pi, pi)."""
    x = torch.where(x >= PI, x - TWO_PI, torch.where(x < -PI, x + TWO_PI, x))
    x = torch.where((x >= PI) | (x < -PI), torch.remainder(x + PI, TWO_PI) - PI, x)
    return torch.where(x >= PI, torch.full_like(x, -PI), x)


def wrap_position(x: torch.Tensor, L: float) -> torch.Tensor:
    """``core._kernels._wrap_pos``: one shift of L, the modulo as fallback, [0, L)."""
    x = torch.where(x >= L, x - L, torch.where(x < 0.0, x + L, x))
    x = torch.where((x >= L) | (x < 0.0), torch.remainder(x, L), x)
    return torch.where(x >= L, torch.zeros_like(x), x)


def check_torch_mask(field: str, value: Any, shapes: list[tuple[int, ...]]) -> None:
    """Refuse (ValueError naming ``field``) anything but a bool tensor of one of ``shapes``
    (one entry per copy): torch would cast a float or int mask, or fail after the draw."""
    if isinstance(value, torch.Tensor) and value.dtype == torch.bool \
            and tuple(value.shape) in shapes:
        return
    got = (f"dtype {value.dtype}, shape {tuple(value.shape)}" if isinstance(value, torch.Tensor)
           else repr(value))
    want = " or ".join(map(str, shapes))
    raise ValueError(f"{field} is invalid ({got}): must be a bool tensor of shape {want}, one "
                     "entry per copy")


@dataclass
class TorchStepResult:
    """What one batched step returns (tensors on the engine's device; as ``StepResult``)."""

    obs: torch.Tensor          # (B, n, obs_dim) float32
    rewards: torch.Tensor      # (B, n) engine dtype
    in_target: torch.Tensor    # (B,) bool
    terminated: torch.Tensor   # (B,) bool
    truncated: torch.Tensor    # (B,) bool
    phi: torch.Tensor          # (B,)
    d_theta: torch.Tensor      # (B,)
    clipped: torch.Tensor      # (B, n) bool
    log_prob: torch.Tensor     # (B,) this step's log path-probability bound
    u: torch.Tensor            # (B, n)
    delta: torch.Tensor        # (B, n)
    b: torch.Tensor            # (B, n)
    reached: torch.Tensor | None = None  # (B,) bool: the target hit at some t <= now


def _refuse(what: str) -> ValueError:
    return ValueError(f"{what}: not supported by backend='torch'; use backend='numba' (the "
                      "ControlledVicsek engine, which supports every option)")


class TorchControlledVicsek:
    """B copies of the controlled system in torch (see the module docstring).

    Arguments: ``params``, ``config`` (resolved as ``ControlledVicsek`` resolves it),
    ``batch`` (B), ``device``, ``dtype`` (torch.float64 or torch.float32; observations are
    float32 either way), ``seed`` (of the first reset and the b stream), ``check_finite``
    (raise on NaN / inf actions; default: on the CPU only, where it needs no device sync).

    Attributes after ``reset``: positions (B, n, 2), headings (B, n), radii (B, n), aligned
    (thetã of the state), t (B,) int64, clip_counts (B, n), log_prob (B,), obs, phi, d_theta,
    max_abs.
    """

    def __init__(self, params: VicsekParams, config: ControlConfig | None = None,
                 batch: int = 1, *, device: Any = "cpu", dtype: torch.dtype = torch.float64,
                 seed: int | None = None, check_finite: bool | None = None) -> None:
        from vicsek_env.control.engine import ControlledVicsek

        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype = {dtype!r} is invalid: must be torch.float32 or "
                             "torch.float64")
        # The host engine validates params / config / batch and owns the start distribution
        # and the bounds: one definition of each.
        self.host = ControlledVicsek(params, config, batch, observe=False)
        # Its clip and reward are the absolute, uncomposed ones: refuse what it would get wrong.
        cfg = self.host.config
        for name, default in (("action_scale", "absolute"), ("reward_weight", 1.0),
                              ("target_bonus", 0.0), ("bound_weight", 0.0)):
            if getattr(cfg, name) != default:
                raise ValueError(f"ControlConfig.{name} = {getattr(cfg, name)!r} is not "
                                 f"supported by the torch backend (only {default!r}); use "
                                 "the numba engine (backend='numba')")
        self.params, self.config = params, self.host.config
        self.B, self.n = self.host.B, self.host.n
        cfg, p = self.config, params
        unc = cfg.uncertainty
        if callable(unc) or isinstance(unc, tuple) or unc not in TORCH_UNCERTAINTIES:
            raise _refuse(f"uncertainty = {unc!r} (this backend draws {TORCH_UNCERTAINTIES} "
                          f"of {UNCERTAINTIES})")
        if not isinstance(p.noise, UniformNoise):
            raise _refuse(f"noise = {p.noise!r} (the log path-probability is computed for "
                          "uniform noise only)")
        if not isinstance(p.weights, (DefaultWeights, LeaderFollowerWeights)):
            raise _refuse(f"weights = {p.weights!r} (default and leader-follower weights only)")
        if cfg.reward_scope != "shared":
            raise _refuse("reward_scope = 'local' (local rewards read the neighbour lists)")
        self.device = torch.device(device)
        self.dtype = dtype
        self.check_finite = (self.device.type == "cpu") if check_finite is None \
            else bool(check_finite)
        self.task, self.reward_task = self.host.task, self.host.reward_task
        self.obs_dim, self.action_dim = self.host.obs_dim, self.host.action_dim
        self.obs_low, self.obs_high = self.host.obs_low, self.host.obs_high
        self.action_low, self.action_high = self.host.action_low, self.host.action_high
        self.clip_tol = self.host.clip_tol
        self._eta = float(p.eta)
        self._L = float(p.L)
        self._periodic = bool(p.periodic)
        self._system_one = p.system == "I"
        self._below_pi = float(np.nextafter(PI, 0.0))
        kw = {"device": self.device, "dtype": dtype}
        self._kw = kw
        if cfg.action_mode == "fixed":
            self._delta_fixed = torch.full((self.B, self.n), float(cfg.delta), **kw)
            self._lp_fixed = torch.log(self._delta_fixed / self._eta)
        self._leader = None
        if isinstance(p.weights, LeaderFollowerWeights):
            lead = torch.as_tensor(p.weights.leader_of, dtype=torch.int64, device=self.device)
            self._leader = lead
            cols = torch.arange(self.n, device=self.device)
            follower = (lead >= 0)[:, None]
            eye = torch.eye(self.n, dtype=torch.bool, device=self.device)
            base = torch.ones((self.n, self.n), **kw)
            if p.weights.exclusive:
                base = torch.where(follower & ~eye, torch.zeros_like(base), base)
            is_leader = follower & (cols[None, :] == lead[:, None])
            self._lf = torch.where(is_leader, torch.full_like(base, p.weights.gain), base)
        self._eye = torch.eye(self.n, dtype=torch.bool, device=self.device)
        self.host_evaluated: set[str] = set()
        self._probe()
        self.gen = torch.Generator(device=self.device)
        self.seed(seed)
        self.positions: torch.Tensor | None = None

    # -- task functions
    def _probe(self) -> None:
        """Evaluate the task functions once on a 1-copy zero state: refuse those that need the
        neighbour lists, record those that fall back to the host."""
        z = torch.zeros((1, self.n), **self._kw)
        snap = self._snapshot(z, z[:, 0], z[:, 0], z[:, 0])
        for name, fn in (("target", self.task.target),
                         ("shared_reward", self.reward_task.shared_reward)):
            try:
                self._call(fn, snap, name)
            except ValueError as exc:
                if "neighbour lists" in str(exc):
                    task = self.task if name == "target" else self.reward_task
                    raise _refuse(f"the {task.name} task's {name} (it reads the neighbour "
                                  "lists)") from exc
                raise

    def _snapshot(self, headings, phi, d_theta, max_abs):
        from vicsek_env.tasks import Snapshot

        return Snapshot(TorchArray(headings), self.config, phi=TorchArray(phi),
                        d_theta=TorchArray(d_theta), max_abs=TorchArray(max_abs))

    def _call(self, fn, snap, name: str) -> torch.Tensor:
        out = fn(snap)
        if isinstance(out, TorchArray):
            return out.t
        if isinstance(out, torch.Tensor):
            return out
        if name not in self.host_evaluated:
            self.host_evaluated.add(name)
            warnings.warn(f"backend='torch': the {self.task.name} task's {name} converts its "
                          "input to numpy; it is evaluated on the host (one device-to-host "
                          "copy per step)", RuntimeWarning, stacklevel=3)
        return torch.as_tensor(np.asarray(out), device=self.device)

    # -- seeding and state
    def seed(self, seed: int | None) -> None:
        """Seed the host generator of resets and the device generator of b. ``seed``: an
        integer >= 0 of any size, or None; checked before either generator changes. The
        device generator takes seeds below 2**63 as they are, larger ones through a
        ``SeedSequence`` (torch's manual_seed stops at 64 signed bits)."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        seed = check_seed("seed", seed)
        device_seed = seed if seed < 2**63 else int(
            np.random.SeedSequence(seed).generate_state(1, np.uint64)[0] >> np.uint64(1))
        self.rng = np.random.default_rng(seed)
        self.gen.manual_seed(device_seed)

    def _tensor(self, a) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a, float), device=self.device).to(self.dtype)

    def _load(self, state: VicsekState, which: torch.Tensor | None) -> None:
        pos, hd, rad = (self._tensor(state.positions), self._tensor(state.headings),
                        self._tensor(state.radii))
        B, n = self.B, self.n
        full = which is None or self.positions is None
        if full:
            self.positions, self.headings, self.radii = pos, hd, rad
            self.t = torch.zeros(B, dtype=torch.int64, device=self.device)
            self.clip_counts = torch.zeros((B, n), dtype=torch.int64, device=self.device)
            self.log_prob = torch.zeros(B, **self._kw)
        else:
            w = which.to(self.device, torch.bool).reshape(B)
            self.positions = torch.where(w[:, None, None], pos, self.positions)
            self.headings = torch.where(w[:, None], hd, self.headings)
            self.radii = torch.where(w[:, None], rad, self.radii)
            self.t = torch.where(w, torch.zeros_like(self.t), self.t)
            self.clip_counts = torch.where(w[:, None], torch.zeros_like(self.clip_counts),
                                           self.clip_counts)
            self.log_prob = torch.where(w, torch.zeros_like(self.log_prob), self.log_prob)
        self._refresh()
        # Success, as the numba engine's ``reached``: the target hit at some t in [0, now].
        hit = self._call(self.task.target, self.snapshot, "target").to(torch.bool)
        self.reached = hit if full else torch.where(w, hit, self.reached)
        self.hit = hit

    def reset(self, which: torch.Tensor | None = None) -> torch.Tensor:
        """New initial states (all copies, or where ``which`` (B,) bool is true; drawn for all
        B on the host and selected on the device, so no mask is read back). Returns obs.
        ``which`` is checked before anything is drawn."""
        if which is not None:
            check_torch_mask("which", which, [(self.B,)])
        self._load(self.host.draw_states(self.rng, self.B), which)
        return self.obs

    def set_state(self, state: VicsekState) -> torch.Tensor:
        """Start every copy from ``state`` (validated; B must match). Returns obs."""
        state.validate(self.params)
        if state.B != self.B:
            raise ValueError(f"state has B = {state.B} copies: expected {self.B}")
        self.positions = None
        self._load(state, None)
        return self.obs

    def global_state(self) -> torch.Tensor:
        """(B, 4 n) float32: positions (x, y per agent), headings, radii (as the numba one)."""
        return torch.cat((self.positions.reshape(self.B, -1), self.headings, self.radii),
                         dim=1).to(torch.float32)

    # -- the neighbourhood, observations and measures of the current state
    def _refresh(self) -> None:
        P, th, r = self.positions, self.headings, self.radii
        x, y = P[..., 0], P[..., 1]
        dx = x[:, None, :] - x[:, :, None]  # [b, i, j] = X_j - X_i
        dy = y[:, None, :] - y[:, :, None]
        if self._periodic:
            L, half = self._L, 0.5 * self._L
            dx = dx - L * ((dx > half).to(dx.dtype) - (dx < -half).to(dx.dtype))
            dy = dy - L * ((dy > half).to(dy.dtype) - (dy < -half).to(dy.dtype))
        d2 = dx * dx + dy * dy
        A = d2 <= (r * r)[:, :, None]
        W = A.to(self.dtype) if self._leader is None else A * self._lf
        cos_t, sin_t = torch.cos(th), torch.sin(th)
        if self._system_one:
            sc = (W * cos_t[:, None, :]).sum(-1)
            ss = (W * sin_t[:, None, :]).sum(-1)
            tilde = wrap_angle(torch.atan2(ss, sc))
        else:
            tilde = torch.clamp_max((W * th[:, None, :]).sum(-1) / W.sum(-1), self._below_pi)
        self.aligned = tilde
        self.obs = self._observe(dx, dy, d2, A, cos_t, sin_t, tilde)
        n = self.n
        self.phi = torch.sqrt(cos_t.sum(-1) ** 2 + sin_t.sum(-1) ** 2) / n
        h = torch.sort(th, dim=-1).values
        gap = h[:, 0] + TWO_PI - h[:, -1]
        if n > 1:
            gap = torch.maximum(gap, (h[:, 1:] - h[:, :-1]).amax(-1))
        self.d_theta = torch.clamp_min(TWO_PI - gap, 0.0)
        self.max_abs = th.abs().amax(-1)
        self.snapshot = self._snapshot(th, self.phi, self.d_theta, self.max_abs)

    def _observe(self, dx, dy, d2, A, ci, si, tilde) -> torch.Tensor:
        cfg, B, n, K = self.config, self.B, self.n, self.config.K
        ego = bool(cfg.egocentric)
        ct, sn = torch.cos(tilde), torch.sin(tilde)
        if ego:
            ct, sn = ct * ci + sn * si, sn * ci - ct * si
        deg = A.sum(-1).to(self.dtype)
        cols = [ci, si, ct, sn, (deg - 1.0) / max(n - 1, 1)]
        out = [torch.stack(cols, dim=-1)]
        if K > 0:
            k = min(K, n - 1)
            if k > 0:
                D = torch.where(A & ~self._eye, d2, torch.full_like(d2, math.inf))
                # A stable sort over the agents in index order: equal distances go by agent
                # index, as in the numba engine (topk leaves the order of ties open).
                vals, idx = torch.sort(D, dim=-1, stable=True)
                vals, idx = vals[..., :k], idx[..., :k]
                mask = torch.isfinite(vals)
                r = self.radii
                inv = torch.where(r > 0, 1.0 / torch.where(r > 0, r, torch.ones_like(r)),
                                  torch.zeros_like(r))[..., None]
                ox = torch.gather(dx, -1, idx) * inv
                oy = torch.gather(dy, -1, idx) * inv
                cj = torch.gather(ci[:, None, :].expand(B, n, n), -1, idx)
                sj = torch.gather(si[:, None, :].expand(B, n, n), -1, idx)
                if ego:
                    c0, s0 = ci[..., None], si[..., None]
                    ox, oy = ox * c0 + oy * s0, oy * c0 - ox * s0
                    cj, sj = cj * c0 + sj * s0, sj * c0 - cj * s0
                blk = torch.stack((ox.clamp(-1.0, 1.0), oy.clamp(-1.0, 1.0), cj, sj,
                                   torch.ones_like(cj)), dim=-1)
                blk = torch.where(mask[..., None], blk, torch.zeros_like(blk))
                out.append(blk.reshape(B, n, 5 * k))
            if K > k:
                out.append(torch.zeros((B, n, 5 * (K - k)), **self._kw))
        if cfg.obs_position:
            p = self.positions / self._L
            out.append(p.clamp(0.0, 1.0) if self._periodic else p)
        if cfg.obs_time:
            tt = (self.t.to(self.dtype) / cfg.max_steps).clamp(0.0, 1.0)
            out.append(tt[:, None, None].expand(B, n, 1))
        return torch.cat(out, dim=-1).to(torch.float32)

    # -- dynamics
    def _controls(self, a: torch.Tensor):
        """(u, delta, clipped, log-prob per agent): ``actions.clip_actions`` in torch."""
        cfg, eta, tol = self.config, self._eta, self.clip_tol
        if cfg.action_mode == "fixed":
            raw = a[..., 0]
            m = eta - float(cfg.delta)
            u = torch.clamp(raw, -m, m)
            return u, self._delta_fixed, raw.abs() > m + tol, self._lp_fixed
        raw_u, raw_d = a[..., 0], a[..., 1]
        delta = torch.clamp(raw_d, float(cfg.delta_min), eta)
        m = eta - delta
        u = torch.minimum(torch.maximum(raw_u, -m), m)
        clipped = (raw_u.abs() > m + tol) | (raw_d < cfg.delta_min - tol) | (raw_d > eta + tol)
        return u, delta, clipped, torch.log(delta / eta)

    def step(self, actions: torch.Tensor, b: torch.Tensor | None = None) -> TorchStepResult:
        """Apply (B, n, action_dim) actions (clipped and counted as the numba engine does).
        ``b``: inject the uncertainty (B, n) instead of drawing it (tests, equivalence)."""
        if self.positions is None:
            raise ValueError("step() before reset(): call reset() first")
        a = torch.as_tensor(actions, device=self.device)
        shape = (self.B, self.n, self.action_dim)
        if tuple(a.shape) != shape:
            raise ValueError(f"actions have shape {tuple(a.shape)}: expected {shape}")
        if not (a.is_floating_point() or a.dtype in (torch.int32, torch.int64)):
            raise ValueError(f"actions have dtype {a.dtype}: expected a real number type")
        a = a.to(self.dtype)
        if self.check_finite and not bool(torch.isfinite(a).all()):
            bad = tuple(int(x) for x in torch.nonzero(~torch.isfinite(a))[0])
            raise ValueError(f"actions[{', '.join(map(str, bad))}] is invalid: it contains "
                             "NaN or inf (must be finite)")
        u, delta, clipped, lp_agents = self._controls(a)
        if b is None:
            if self.config.uncertainty == "uniform":
                r = torch.rand((self.B, self.n), generator=self.gen, **self._kw)
                b = -delta + (delta + delta) * r
            else:
                b = torch.zeros_like(u)
        else:
            b = torch.as_tensor(b, **self._kw)
        th = wrap_angle(self.aligned + (u + b))
        pos = self.positions + self.params.v * torch.stack((torch.cos(th), torch.sin(th)), -1)
        if self._periodic:
            pos = wrap_position(pos, self._L)
        self.positions, self.headings = pos, th
        self.t = self.t + 1
        self.clip_counts = self.clip_counts + clipped
        lp = lp_agents.sum(-1)
        self.log_prob = self.log_prob + lp
        self._refresh()
        cfg = self.config
        rew = self._call(self.reward_task.shared_reward, self.snapshot, "shared_reward")
        rew = rew.to(self.dtype)[:, None].expand(self.B, self.n)
        hit = self._call(self.task.target, self.snapshot, "target").to(torch.bool)
        self.hit = hit
        self.reached = self.reached | hit
        term = hit & bool(cfg.terminate_on_target)
        trunc = (self.t >= cfg.max_steps) & ~term
        return TorchStepResult(self.obs, rew, hit, term, trunc, self.phi, self.d_theta,
                               clipped, lp, u, delta, b, self.reached)
