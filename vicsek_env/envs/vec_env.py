"""The array-native, parameter-sharing stable-baselines3 ``VecEnv`` of the controlled system.

B copies of the n-agent system are B * n *slots* of one SB3 vector env: slot ``b * n + i`` is
agent i of copy b. Every slot sees its own local observation (the PettingZoo env's
observation of that agent), acts with its own (u_i[, delta_i]) and gets its own reward, so
one SB3 policy trained on this env is a policy shared by all agents (parameter sharing).
A step is one batched call of ``ControlledVicsek(batch=B)``: no per-agent Python loop, the
observations, rewards and dones of a step are fresh arrays, returned without copies.

    venv = VicsekVecEnv("vicsek/order-v1", num_copies=64, n=20)   # 64 * 20 = 1280 slots
    venv.seed(0); obs = venv.reset()                               # (1280, obs_dim) float32
    obs, rew, done, infos = venv.step(actions)                     # actions (1280, a)

| SB3 field         | value                                                             |
|-------------------|-------------------------------------------------------------------|
| num_envs          | B * n                                                             |
| observation_space | the PettingZoo env's ``observation_space(agent)`` (Box, float32)  |
| action_space      | the PettingZoo env's ``action_space(agent)`` (Box (1,) or (2,))   |
| obs               | (B n, obs_dim) float32, rows copy-major                          |
| rewards           | (B n,) float32, the env's per-agent reward                        |
| dones             | (B n,) bool: the copy terminated or was truncated (all n together) |

Episode end and auto-reset (SB3 convention): when copy b ends, its n slots report done, their
infos hold ``terminal_observation`` (the slot's last observation, a copy) and
``TimeLimit.truncated`` (True when the copy hit ``max_steps`` without terminating), plus
``is_success`` (SB3's key, the one success of every front-end: the target set was reached at
some step t in [0, T] of the episode, ``ControlledVicsek.reached``), ``held`` (the final
state is in the target set), ``first_hit`` (the first such t, -1 if none), ``phi`` and
``d_theta`` (of the final state), ``phi_mean`` (mean phi over steps 1..T) and
``log_path_prob`` (the copy's Lemma `robust` bound); then copy b is reset at once and the
returned obs of its slots are the new episode's first ones. Info dicts of slots that did not
end are empty. Per-copy figures of the last step (phi, d_theta, in_target, log_prob, ...) are
in ``last_result`` (a ``control.StepResult``), without building per-slot dicts.

Seeding: one ``np.random.Generator`` drives all copies (one batched draw per step).
``seed(s)`` makes the next ``reset()`` start it from ``default_rng(s)``; ``reset()``
without a pending seed continues the stream. With B = 1 the env reproduces
``VicsekParallelEnv`` draw for draw: same seed, same observations, rewards and auto-resets
(a PettingZoo ``reset()`` without seed after each episode). With B > 1 copy b's stream is
interleaved with the others', so it is not the PettingZoo env with some other seed; the
dynamics of each copy are still exactly the PettingZoo env's (tested with ``set_state`` and
deterministic uncertainty).

Actions: float arrays (B n, a) or (B n,) when a = 1, in the config's ``action_scale``
(``"normalized"``: Box(-1, 1), the recommended scale for training); NaN or inf raise
ValueError (state untouched, and no actions stay pending: every refused ``step`` /
``step_wait`` and every ``reset`` drops them); out-of-range values are clipped and counted
(``core.clip_counts``) as in the PettingZoo env. SB3's ``VecMonitor`` wraps the env as it
is (its ``episode`` info: return r of each slot, length l, time t).

Needs stable-baselines3 (extra ``train``): ``pip install "vicsek-env[train]"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "vicsek_env.envs.vec_env needs stable-baselines3: install the `train` extra, "
        'pip install "vicsek-env[train]"'
    ) from exc

from vicsek_env.control.config import ControlConfig
from vicsek_env.control.engine import ControlledVicsek, StepResult
from vicsek_env.core.neighbors import Method
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.validation import check_seed
from vicsek_env.envs.parallel_env import VicsekParallelEnv
from vicsek_env.envs.render import EngineRenderer
from vicsek_env.envs.spaces import agent_spaces

__all__ = ["VicsekVecEnv", "make_vec_env"]


class VicsekVecEnv(VecEnv):
    """B copies x n agents as B * n parameter-sharing SB3 slots (see the module docstring).

    Arguments: ``env_id`` (a registered ``vicsek/<task>-v<k>`` id, or None for the defaults),
    ``num_copies`` (B >= 1), ``params`` / ``config`` (as ``VicsekParallelEnv``; applied
    before the overrides), ``seed`` (seeds the first reset), ``method`` (neighbour search),
    and keyword overrides of any VicsekParams / ControlConfig field or the env shorthands
    (``eta``, ``leader``, ``leader_gain``, ``max_cycles``). ``render_mode`` "rgb_array"
    renders copy 0. ``threads``: the step's kernels on every core (None, the default: the
    copies serial, one large copy split over free cores when there are fewer copies than
    threads; False, True or "auto": ``control.engine.ThreadChoice``; bitwise the same
    results).
    """

    def __init__(
        self,
        env_id: str | None = None,
        num_copies: int = 1,
        *,
        params: VicsekParams | None = None,
        config: ControlConfig | None = None,
        seed: int | None = None,
        method: Method = "auto",
        render_mode: str | None = None,
        threads: bool | str | None = None,
        **overrides: Any,
    ) -> None:
        if isinstance(num_copies, bool) or not isinstance(num_copies, (int, np.integer)) \
                or num_copies < 1:
            raise ValueError(f"num_copies = {num_copies!r} is invalid: must be an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r} is invalid: must be None or "
                             "'rgb_array'")
        from vicsek_env.registry import resolve

        params, config = resolve(env_id, params, config, **overrides)
        self.env_id = env_id
        self.params = params
        self.core = ControlledVicsek(params, config, batch=int(num_copies), method=method,
                                     threads=threads)
        self.config = self.core.config
        self.B, self.n = self.core.B, self.core.n
        self.render_mode = render_mode
        self._renderer = EngineRenderer(params, mode="rgb_array",
                                        fps=VicsekParallelEnv.metadata["render_fps"],
                                        copies=self.B)
        super().__init__(self.B * self.n, *agent_spaces(self.core))
        N, a = self.num_envs, self.core.action_dim
        self.action_dim = a
        self._actions: np.ndarray | None = None
        self._rng: np.random.Generator | None = None
        self._next_seed: int | None = None if seed is None else check_seed("seed", seed)
        self._closed = False
        # N references to one empty dict: map(dict.copy, ...) makes the N fresh info dicts of a
        # step in C (2.5x faster than map(dict, ((),) * N) at N = 2560).
        self._empty = [{}] * N
        self.last_result: StepResult | None = None

    # -- SB3 VecEnv API
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset()``; all slots share the one generator, so every slot
        reports the same seed. ``None``: fresh OS entropy (never the global numpy state)."""
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**32))
        self._next_seed = check_seed("seed", seed)  # before anything changes
        return [self._next_seed] * self.num_envs

    def _open(self, what: str) -> None:
        if self._closed:
            raise RuntimeError(f"{what}() on a closed VicsekVecEnv: make a new one")

    def reset(self) -> np.ndarray:
        """Reset every copy. Returns obs (B n, obs_dim) float32 (a copy of the engine's)."""
        self._open("reset")
        if self._next_seed is not None or self._rng is None:
            self._rng = np.random.default_rng(self._next_seed)
            self._next_seed = None
        self._reset_seeds()
        self._actions = None  # actions pending from before the reset are dropped
        obs = self.core.reset(self._rng)
        self.last_result = None
        return np.array(obs.reshape(self.num_envs, -1), dtype=np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = None  # a refused call leaves no actions pending
        self._open("step")
        if actions is None:
            raise ValueError(f"actions = None is invalid: must be an array of shape "
                             f"{(self.num_envs, self.action_dim)}"
                             + (f" or {(self.num_envs,)}" if self.action_dim == 1 else ""))
        self._actions = actions

    def _as_batch(self, actions: Any) -> np.ndarray:
        """(B n, a) or (B n,) slots -> (B, n, a): the front-end's one conversion (the engine
        validates dtype and finiteness)."""
        a = np.asarray(actions)
        N, ad = self.num_envs, self.action_dim
        if a.shape == (N,) and ad == 1:
            a = a[:, None]
        if a.shape != (N, ad):
            raise ValueError(f"actions have shape {a.shape}: expected {(N, ad)}"
                             + (f" or {(N,)}" if ad == 1 else ""))
        return a.reshape(self.B, self.n, ad)

    def _label(self, index: tuple[int, ...]) -> str:
        return f"actions[{index[0] * self.n + index[1]}]"

    def step_wait(self):
        # The pending actions are taken first: whatever fails below, none stay pending for a
        # later step_wait() (the engine refuses bad actions before it changes anything).
        pending, self._actions = self._actions, None
        self._open("step")
        if self._rng is None:
            raise ValueError("step() before reset(): call reset() first")
        if pending is None:
            raise ValueError("step_wait() without step_async(actions)")
        a = self._as_batch(pending)
        r = self.core.step(a, self._rng, label=self._label)
        self.last_result = r
        N = self.num_envs
        # The engine's obs, rewards and the dones are fresh arrays every step (no later step
        # writes into them), so they are returned as they are: no copy into a buffer and out.
        obs = r.obs.reshape(N, -1)
        rew = r.rewards.reshape(N).astype(np.float32)
        ended = r.terminated | r.truncated  # (B,)
        done = np.repeat(ended, self.n)
        infos: list[dict] = list(map(dict.copy, self._empty))
        if ended.any():
            copies = np.flatnonzero(ended)
            for b in copies.tolist():
                trunc = bool(r.truncated[b])
                t = int(self.core.t[b])  # >= 1: an episode ends on a step
                common = {"TimeLimit.truncated": trunc, "is_success": bool(r.reached[b]),
                          "held": bool(r.in_target[b]), "first_hit": int(r.first_hit[b]),
                          "phi": float(r.phi[b]), "phi_mean": float(self.core.phi_sum[b]) / t,
                          "d_theta": float(r.d_theta[b]),
                          "log_path_prob": float(self.core.log_prob[b])}
                base = b * self.n
                term_obs = obs[base: base + self.n].copy()
                for i in range(self.n):  # only at the end of an episode: SB3 needs one dict each
                    d = infos[base + i]
                    d.update(common)
                    d["terminal_observation"] = term_obs[i]
            obs = self.core.reset(self._rng, which=ended).reshape(N, -1)
        return obs, rew, done, infos

    def close(self) -> None:
        """Release the renderer; the env refuses reset and step afterwards."""
        self._renderer.close()
        self._closed = True

    def _slots(self, what: str, indices) -> list[int]:
        """``indices`` (None: every slot, an int, or an iterable of ints) as a list of slot
        indices, each checked to lie in [0, num_envs) (ValueError naming the bad one)."""
        if indices is None:
            return list(range(self.num_envs))
        items = [indices] if isinstance(indices, (int, np.integer)) else indices
        try:
            items = list(items)
        except TypeError:
            items = [indices]
        N = self.num_envs
        for i in items:
            if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) \
                    or not 0 <= i < N:
                raise ValueError(f"{what}(indices={indices!r}) is invalid: index {i!r} is not "
                                 f"a slot index; must be None or integers in [0, {N})")
        return [int(i) for i in items]

    def _all_slots(self, what: str, indices) -> None:
        got = self._slots(what, indices)
        if indices is not None and sorted(set(got)) != list(range(self.num_envs)):
            raise ValueError(f"{what}(indices={indices!r}) is invalid: the {self.num_envs} slots "
                             "share one batch, so it applies to all of them (indices=None)")

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Attributes of the one underlying batch (the same value for every slot)."""
        k = len(self._slots("get_attr", indices))
        return [getattr(self, attr_name)] * k

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set an attribute of the one batch: ``indices`` must be None or every slot (a
        subset is refused, not silently widened)."""
        self._all_slots("set_attr", indices)
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        """Call ``method_name`` once on this batch; the result is repeated for every slot
        of ``indices`` (checked before the call)."""
        k = len(self._slots("env_method", indices))
        out = getattr(self, method_name)(*method_args, **method_kwargs)
        return [out] * k

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._slots("env_is_wrapped", indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One image of copy 0 (``render_mode="rgb_array"``), else []."""
        if self.render_mode != "rgb_array" or self.core.state is None:
            return []
        return [self._renderer.draw(self.core)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        images = self.get_images()
        return images[0] if images else None

    def __repr__(self) -> str:
        return (f"VicsekVecEnv(env_id={self.env_id!r}, copies={self.B}, n={self.n}, "
                f"slots={self.num_envs})")


def make_vec_env(env_id: str | None = None, num_copies: int = 1, seed: int | None = None,
                 **overrides: Any) -> VicsekVecEnv:
    """``VicsekVecEnv(env_id, num_copies, seed=seed, **overrides)``."""
    return VicsekVecEnv(env_id, num_copies, seed=seed, **overrides)
