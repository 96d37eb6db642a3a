"""The centralised single-agent Gymnasium form of the controlled system, and its registration.

One Gymnasium agent controls all n agents of one copy: its action is the vector of all n
actions, its observation all n local observations (or the global state), its reward the mean
over agents of the PettingZoo env's rewards. The paper's controllers are of this kind
(centralised, with the global state); learning in this form does not share parameters
across agents, so it is practical for small n only (use ``vicsek_env.envs.vec_env`` beyond).

| Item              | Value                                                                  |
|-------------------|------------------------------------------------------------------------|
| Action space      | Box((n a,), float32): agent i's action in [i a, (i + 1) a), a = 1 or 2 |
| Observation       | ``observation="local"``: Box((n obs_dim,), float32), agent i's local   |
|                   | observation (the PettingZoo table) in [i obs_dim, (i + 1) obs_dim);   |
|                   | ``observation="state"``: the env's ``state_space``, (4 n,)             |
| Reward            | mean over agents of the env's per-agent reward (shared: the value)     |
| terminated        | ``terminate_on_target`` and the task's target set is reached           |
| truncated         | t == max_steps (the env's own horizon; no TimeLimit wrapper needed)    |
| info              | phi, d_theta, in_target (the current state is in the target set),     |
|                   | success and is_success (SB3's key; both = the target set was reached  |
|                   | at some step of the episode so far), first_hit (that step, -1 if     |
|                   | none), clipped (episode total over agents), log_path_prob (the Lemma  |
|                   | `robust` bound, summed)                                                |
| action_scale      | "normalized": every component in [-1, 1] (see the PettingZoo env)    |

Random stream: ``reset(seed=s)`` seeds ``self.np_random`` (= ``np.random.default_rng(s)``)
and the dynamics draw from it exactly as ``VicsekParallelEnv`` draws from its generator, so
the same seed gives the same trajectory as the PettingZoo env for the same actions.

Registration: importing this module registers ``vicsek_env/<task>-v<k>`` with
``gymnasium.register`` for every PettingZoo id ``vicsek/<task>-v<k>`` of ``vicsek_env.registry``
(same defaults; keyword arguments of ``gymnasium.make`` override any VicsekParams /
ControlConfig field or shorthand, and ``observation``). Needs no stable-baselines3:

    import vicsek_env.envs
    env = gymnasium.make("vicsek_env/order-v1", n=10)
    # or without the import: gymnasium.make("vicsek_env.envs:vicsek_env/order-v1")
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from vicsek_env.control.config import ControlConfig
from vicsek_env.control.engine import ControlledVicsek
from vicsek_env.core.neighbors import Method
from vicsek_env.core.params import VicsekParams
from vicsek_env.envs.frontend import OneCopyFrontEnd, ResetNeeded, check_reset
from vicsek_env.envs.parallel_env import given_state
from vicsek_env.envs.render import EngineRenderer
from vicsek_env.envs.spaces import state_space
from vicsek_env.registry import resolve

__all__ = ["VicsekCentralEnv", "OBSERVATIONS"]

OBSERVATIONS = ("local", "state")


class VicsekCentralEnv(OneCopyFrontEnd, gymnasium.Env):
    """All n agents of one copy as one Gymnasium agent (see the module docstring).

    Arguments: ``env_id`` (a registered ``vicsek/<task>-v<k>`` id or None), ``params``,
    ``config``, ``observation`` ("local" or "state"), ``render_mode`` (None, "rgb_array",
    "human"), ``method``, ``threads`` and keyword overrides as ``VicsekParallelEnv``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        env_id: str | None = None,
        *,
        params: VicsekParams | None = None,
        config: ControlConfig | None = None,
        observation: str = "local",
        render_mode: str | None = None,
        method: Method = "auto",
        threads: bool | str | None = None,
        **overrides: Any,
    ) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation = {observation!r} is invalid: must be one of "
                             f"{OBSERVATIONS}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r} is invalid: must be None, 'human' or 'rgb_array'"
            )
        params, config = resolve(env_id, params, config, **overrides)
        self.core = ControlledVicsek(params, config, batch=1, method=method, threads=threads)
        self.params = params
        self.config = self.core.config
        self.env_id = env_id
        self.observation_kind = observation
        self.render_mode = render_mode
        n, a = params.n, self.core.action_dim
        self.n = n
        self.action_space = spaces.Box(np.tile(self.core.action_low, n).astype(np.float32),
                                       np.tile(self.core.action_high, n).astype(np.float32),
                                       dtype=np.float32)
        if observation == "local":
            self.observation_space = spaces.Box(np.tile(self.core.obs_low, n),
                                                np.tile(self.core.obs_high, n),
                                                dtype=np.float32)
        else:
            self.observation_space = state_space(params)
        self._shape = (1, n, a)
        self._renderer = EngineRenderer(params, mode=render_mode or "rgb_array",
                                        fps=self.metadata["render_fps"], copies=1)
        self._done = True

    def _observation(self) -> np.ndarray:
        if self.observation_kind == "local":
            return self.core.obs[0].reshape(-1).copy()
        return self.core.global_state()[0]

    def _info(self, phi: float, d_theta: float, hit: bool) -> dict[str, Any]:
        success = bool(self.core.reached[0])
        return {"phi": phi, "d_theta": d_theta, "in_target": hit, "success": success,
                "is_success": success, "first_hit": int(self.core.first_hit[0]),
                "clipped": int(self.core.clip_counts.sum()),
                "log_path_prob": float(self.core.log_prob[0])}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        given = check_reset(seed, options)  # before the generator is touched
        seed = None if seed is None else int(seed)  # gymnasium takes Python ints only
        if given is not None:  # a rejected state leaves the generator as it was
            saved = (copy.deepcopy(self._np_random), getattr(self, "_np_random_seed", None))
            super().reset(seed=seed)
            try:
                self.core.set_state(given_state(given, self.params, self.np_random))
            except BaseException:
                self._np_random = saved[0]
                if hasattr(self, "_np_random_seed"):
                    self._np_random_seed = saved[1]
                raise
        else:
            super().reset(seed=seed)
            self.core.reset(self.np_random)
        self._done = False
        phi, d_theta = self.core.measures()
        info = self._info(float(phi[0]), float(d_theta[0]), bool(self.core.in_target()[0]))
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def step(self, action: np.ndarray):
        if self._done:
            raise ResetNeeded("step() called before reset() or after the episode ended: "
                              "call reset() first")
        a = np.asarray(action)
        if a.shape not in (self.action_space.shape, self._shape[1:], self._shape):
            raise ValueError(f"action has shape {a.shape}: expected {self.action_space.shape}")
        r = self.core.step(a.reshape(self._shape), self.np_random,
                           label=lambda index: self._label(index, a.shape))
        term, trunc = bool(r.terminated[0]), bool(r.truncated[0])
        self._done = term or trunc
        info = self._info(float(r.phi[0]), float(r.d_theta[0]), bool(r.in_target[0]))
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(r.rewards[0].mean()), term, trunc, info

    def _label(self, index: tuple[int, ...], shape: tuple[int, ...]) -> str:
        """The engine's (0, i, k) as an index of the action the caller gave (shape)."""
        flat = int(np.ravel_multi_index(index, self._shape))
        return f"action[{', '.join(str(int(j)) for j in np.unravel_index(flat, shape))}]"

    def __repr__(self) -> str:
        return (f"VicsekCentralEnv(env_id={self.env_id!r}, n={self.n}, "
                f"observation={self.observation_kind!r})")
