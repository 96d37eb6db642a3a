"""The native batched TorchRL env of the controlled system: ``EnvBase`` with ``batch_size=[B]``.

    env = make_torchrl("vicsek/order-v1", num_envs=64, n=40)              # numba engine
    env = make_torchrl("vicsek/order-v1", num_envs=4096, backend="torch", device="cuda")
    env.set_seed(0); td = env.reset(); td = env.rand_step(td)

B copies of the n-agent system are the env's batch; the n agents are one TorchRL group
``"agents"`` (VMAS / BenchMARL conventions). A step is one batched call of the engine:
``ControlledVicsek`` (``backend="numba"``, the engine every front-end steps, with its one action
validator and clip) or ``TorchControlledVicsek`` (``backend="torch"``, dense, on ``device``).

| key                               | shape          | what                                    |
|-----------------------------------|----------------|-----------------------------------------|
| ("agents", "observation")         | (B, n, obs_dim)| float32, the PettingZoo env's local obs |
| ("agents", "action")              | (B, n, a)      | float32 u (a = 1) or (u, delta) (a = 2) |
| ("next", "agents", "reward")      | (B, n, 1)      | float32, the per-agent reward           |
| "done", "terminated", "truncated" | (B, 1)         | bool: a copy ends for all its agents    |
| "state"                           | (B, 4 n)       | float32 positions, headings, radii      |
| "phi", "d_theta", "log_path_prob" | (B, 1)         | float32 measures of the copy; the       |
|                                   |                | episode's Lemma `robust` log bound      |
| "success", "in_target"            | (B, 1)         | bool: the target reached at some step   |
|                                   |                | of the episode (the one success of the  |
|                                   |                | env infos and the VecEnv); in it now    |

The observation and action specs are ``Bounded`` with the bounds of ``observation_bounds`` and
``action_bounds`` (``Unbounded`` for an unbounded observation, the open-plane position).
Out-of-range actions are clipped and counted by the engine; NaN or inf raise (numba backend;
the torch backend checks on the CPU only, see ``control.torch_backend``). The numba backend
takes every ControlConfig option (``action_scale="normalized"``: Bounded(-1, 1) actions; the
reward composition ``reward_weight``, ``target_bonus``, ``bound_weight``); the torch backend
refuses those other than their defaults.

Seeding: ``set_seed(s)`` (numba: one ``np.random.default_rng(s)`` for resets and b, as the
VecEnv; torch: the host generator of resets and the device generator of b). Resets: a
``reset()`` without ``"_reset"`` resets every copy; with a ``"_reset"`` (B, 1) mask (what
``step_and_maybe_reset`` and the collectors pass) only the finished copies.

Needs torchrl and tensordict (the ``torchrl`` extra): ``pip install torch==2.13.0 && pip
install "vicsek-env[torchrl]"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vicsek_env.extras import missing_extra

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise missing_extra("vicsek_env.envs.torchrl_env", "torchrl", exc) from exc

from vicsek_env.control.config import ControlConfig
from vicsek_env.control.torch_backend import check_torch_mask
from vicsek_env.core.neighbors import Method
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.validation import check_seed

__all__ = ["VicsekTorchRLEnv", "make_torchrl", "BACKENDS", "GROUP"]

BACKENDS = ("numba", "torch")
#: The one agent group of the env.
GROUP = "agents"
_DTYPES = {"float64": torch.float64, "float32": torch.float32}


def _check_seed(seed: Any, backend: str) -> int | None:
    """None, or an integer >= 0 (``check_seed``, the rule of every front-end) that the
    backend's generators take: any size for numba; below 2**64 for torch (the range of
    ``torch.Generator.manual_seed``). Returns it as a Python int."""
    if seed is None:
        return None
    seed = check_seed("seed", seed)
    if backend == "torch" and seed >= 2**64:
        raise ValueError(f"seed = {seed!r} is invalid for backend='torch': must be an "
                         "integer in [0, 2**64) (the range of torch.Generator) or None")
    return seed


class VicsekTorchRLEnv(EnvBase):
    """B copies x n agents as a batched TorchRL env (see the module docstring).

    Arguments: ``env_id`` (a registered id, or None), ``num_envs`` (B), ``backend`` ("numba"
    or "torch"), ``device`` (where the tensordicts live; the torch backend also computes
    there), ``dtype`` (torch backend: "float64" default or "float32"; the numba engine
    computes in float64 and refuses "float32"), ``seed`` (None or an integer >= 0),
    ``params`` / ``config`` (applied before the overrides), ``method`` (numba neighbour
    search; the torch backend searches densely and refuses "cells") and keyword overrides of
    any VicsekParams / ControlConfig field or shorthand, as ``VicsekVecEnv``. An option that
    does not apply to the chosen backend raises ``ValueError`` naming both.
    """

    batch_locked = True

    def __init__(self, env_id: str | None = None, num_envs: int = 1, *,
                 backend: str = "numba", device: Any = "cpu",
                 dtype: str | torch.dtype | None = None,
                 seed: int | None = None, params: VicsekParams | None = None,
                 config: ControlConfig | None = None, method: Method = "auto",
                 **overrides: Any) -> None:
        from vicsek_env.registry import resolve

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid: must be an integer >= 1")
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r} is invalid: must be one of {BACKENDS}")
        seed = _check_seed(seed, backend)
        dt = torch.float64 if dtype is None else (
            _DTYPES.get(dtype, dtype) if isinstance(dtype, str) else dtype)
        if dt not in (torch.float32, torch.float64):
            raise ValueError(f"dtype = {dtype!r} is invalid: must be 'float64' or 'float32'")
        if backend == "numba" and dt != torch.float64:
            raise ValueError(f"dtype = {dtype!r} does not apply to backend='numba' (the numba "
                             "engine computes in float64): use backend='torch' or leave dtype "
                             "out")
        if backend == "torch" and method not in ("auto", "dense"):
            raise ValueError(f"method = {method!r} does not apply to backend='torch' (it "
                             "searches neighbours densely; allowed there: 'auto' or 'dense'): "
                             "use backend='numba' or leave method out")
        params, config = resolve(env_id, params, config, **overrides)
        B = int(num_envs)
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.env_id, self.params, self.backend = env_id, params, backend
        if backend == "numba":
            from vicsek_env.control.engine import ControlledVicsek

            self.core = ControlledVicsek(params, config, batch=B, method=method)
            self._rng = np.random.default_rng(seed)
        else:
            from vicsek_env.control.torch_backend import TorchControlledVicsek

            # It refuses the options it does not implement (normalised actions, composed rewards).
            self.core = TorchControlledVicsek(params, config, batch=B, device=self.device,
                                              dtype=dt, seed=seed)
        self.config = self.core.config
        self.n, self.obs_dim, self.action_dim = self.core.n, self.core.obs_dim, \
            self.core.action_dim
        self.agent_names = [f"agent_{i}" for i in range(self.n)]
        self.group_map = {GROUP: list(self.agent_names)}
        self._make_specs()

    # -- specs
    def _make_specs(self) -> None:
        B, n, dev = self.batch_size[0], self.n, self.device
        lo, hi = self.core.obs_low, self.core.obs_high
        shape = (B, n, self.obs_dim)
        if np.isfinite(lo).all() and np.isfinite(hi).all():
            obs = Bounded(low=torch.as_tensor(lo).expand(shape).clone(),
                          high=torch.as_tensor(hi).expand(shape).clone(), shape=shape,
                          dtype=torch.float32, device=dev)
        else:
            obs = Unbounded(shape=shape, dtype=torch.float32, device=dev)
        one = (B, 1)
        self.observation_spec = Composite(
            {GROUP: Composite(observation=obs, shape=(B, n), device=dev),
             "state": Unbounded(shape=(B, 4 * n), dtype=torch.float32, device=dev),
             "phi": Unbounded(shape=one, dtype=torch.float32, device=dev),
             "d_theta": Unbounded(shape=one, dtype=torch.float32, device=dev),
             "log_path_prob": Unbounded(shape=one, dtype=torch.float32, device=dev),
             "success": Categorical(2, shape=one, dtype=torch.bool, device=dev),
             "in_target": Categorical(2, shape=one, dtype=torch.bool, device=dev)},
            shape=(B,), device=dev)
        ashape = (B, n, self.action_dim)
        alo = torch.as_tensor(self.core.action_low, dtype=torch.float32)
        ahi = torch.as_tensor(self.core.action_high, dtype=torch.float32)
        self.action_spec = Composite(
            {GROUP: Composite(action=Bounded(low=alo.expand(ashape).clone(),
                                             high=ahi.expand(ashape).clone(), shape=ashape,
                                             dtype=torch.float32, device=dev),
                              shape=(B, n), device=dev)}, shape=(B,), device=dev)
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded(shape=(B, n, 1), dtype=torch.float32,
                                               device=dev), shape=(B, n), device=dev)},
            shape=(B,), device=dev)
        self.done_spec = Composite(
            {k: Categorical(2, shape=one, dtype=torch.bool, device=dev)
             for k in ("done", "terminated", "truncated")}, shape=(B,), device=dev)

    # -- helpers
    def _t(self, x, dtype=torch.float32) -> torch.Tensor:
        if isinstance(x, torch.Tensor):
            return x.to(device=self.device, dtype=dtype)
        return torch.as_tensor(np.asarray(x), device=self.device).to(dtype)

    def _global_state(self) -> torch.Tensor:
        return self._t(self.core.global_state())

    def _measures(self) -> tuple[Any, Any]:
        if self.backend == "numba":
            return self.core.measures()
        return self.core.phi, self.core.d_theta

    def _out(self, obs, rew=None, term=None, trunc=None) -> TensorDictBase:
        B, n = self.batch_size[0], self.n
        phi, dth = self._measures()
        out = {GROUP: TensorDict({"observation": self._t(obs)}, batch_size=(B, n),
                                 device=self.device),
               "state": self._global_state(),
               "phi": self._t(phi).reshape(B, 1), "d_theta": self._t(dth).reshape(B, 1),
               "log_path_prob": self._t(self.core.log_prob).reshape(B, 1),
               "success": self._t(self.core.reached, torch.bool).reshape(B, 1),
               "in_target": self._t(self.core.hit, torch.bool).reshape(B, 1)}
        if rew is None:
            term = trunc = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        else:
            out[GROUP]["reward"] = self._t(rew).reshape(B, n, 1)
            term = self._t(term, torch.bool).reshape(B, 1)
            trunc = self._t(trunc, torch.bool).reshape(B, 1)
        out.update(done=term | trunc, terminated=term, truncated=trunc)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # -- EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is not None:
            B = self.batch_size[0]
            check_torch_mask('"_reset"', mask, [(B, 1), (B,)])
        if self.backend == "numba":
            which = None if mask is None else mask.reshape(-1).cpu().numpy()
            obs = self.core.reset(self._rng, which=which)
        else:
            which = None if mask is None else mask.reshape(-1)
            obs = self.core.reset(which)
        return self._out(obs)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get((GROUP, "action"), None)
        if not isinstance(a, torch.Tensor):
            raise ValueError(f"the tensordict has no {(GROUP, 'action')!r} tensor (got "
                             f"{type(a).__name__}): the agents' actions, shape "
                             f"({self.batch_size[0]}, {self.n}, action_dim)")
        if self.backend == "numba":
            r = self.core.step(a.detach().cpu().numpy(), self._rng)
        else:
            r = self.core.step(a.detach())
        return self._out(r.obs, r.rewards, r.terminated, r.truncated)

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """``EnvBase.set_seed``, with the seed checked first (None or an integer >= 0, not a
        bool or a float): a refused seed leaves the generators as they were."""
        _check_seed(seed, self.backend)
        return super().set_seed(seed, static_seed)

    def _set_seed(self, seed: int | None) -> None:
        seed = _check_seed(seed, self.backend)
        if self.backend == "numba":
            self._rng = np.random.default_rng(seed)
        else:
            self.core.seed(seed)

    def __repr__(self) -> str:
        return (f"VicsekTorchRLEnv(env_id={self.env_id!r}, num_envs={self.batch_size[0]}, "
                f"n={self.n}, backend={self.backend!r}, device={self.device})")


def make_torchrl(env_id: str | None = None, num_envs: int = 1, backend: str = "numba",
                 device: Any = "cpu", **overrides: Any) -> VicsekTorchRLEnv:
    """``VicsekTorchRLEnv(env_id, num_envs, backend=backend, device=device, **overrides)``."""
    return VicsekTorchRLEnv(env_id, num_envs, backend=backend, device=device, **overrides)
