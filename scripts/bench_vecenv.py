"""Speed of the parameter-sharing VecEnv, and the env's share of a short PPO run.

    python scripts/bench_vecenv.py            # prints the figures (JSON)
    python scripts/bench_vecenv.py --no-ppo   # figure 1 only; --help lists the options
    python scripts/benchmark.py               # includes them (imports ``measure``)

1. ``VicsekVecEnv("vicsek/order-v1", B=64, n=40)`` (2560 slots, K = 8): agent-steps per second
   of ``step`` (observations, rewards, dones, infos and auto-resets included; fixed random
   actions), the median of ``repeats`` timings. Target (issue 12): >= 3e6 (issue 7's first
   bar was 1e6).
2. A short PPO run (SB3 defaults but n_steps = 32, batch 1024, 2 epochs; B = 16, n = 40):
   the fraction of the wall time of ``model.learn`` spent inside the env's ``step_wait`` /
   ``reset``, measured by a timing wrapper. Target: < 20 %.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from vicsek_env.cli import UsageError, flag, parse

PROG = "bench_vecenv.py"
#: The env of both figures.
ENV_ID = "vicsek/order-v1"


@dataclass
class Args:
    B: int = 64
    """copies of the VecEnv of figure 1 (B n slots)"""
    n: int = 40
    """agents per copy (both figures)"""
    steps: int = 200
    """VecEnv steps per timed run of figure 1"""
    repeats: int = 3
    """timed runs of figure 1 (the figure is their median)"""
    ppo: bool = True
    """also measure figure 2, the env's share of a short PPO run (needs the train extra)"""
    ppo_copies: int = 16
    """copies of the PPO run's VecEnv"""
    timesteps: int = 200_000
    """timesteps of the measured PPO run"""

    def validate(self) -> None:
        """Every option, before any timing: raises ``UsageError`` (one line naming the flag,
        the value, what is allowed); --n is resolved on the env of the figures."""
        for name in ("B", "steps", "repeats", "ppo_copies", "timesteps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"{flag(name)} {value!r} is invalid: must be an integer >= 1")
        from vicsek_env.registry import resolve

        try:
            params, config = resolve(ENV_ID, n=self.n, max_steps=200)  # the PPO run's env
            config.resolved(params)
        except (ValueError, TypeError) as exc:
            why = " ".join(str(exc).split())
            raise UsageError(f"--n {self.n!r} is invalid for {ENV_ID}: {why}") from None


def vecenv_rate(B: int = 64, n: int = 40, steps: int = 200, repeats: int = 3,
                env_id: str = ENV_ID) -> dict:
    from vicsek_env.envs.vec_env import VicsekVecEnv

    venv = VicsekVecEnv(env_id, B, n=n, seed=0)
    venv.reset()
    rng = np.random.default_rng(0)
    hi = venv.action_space.high
    acts = (hi * rng.uniform(-1, 1, (venv.num_envs, venv.action_dim))).astype(np.float32)
    for _ in range(5):  # compile the kernels
        venv.step(acts)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(acts)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {"B": B, "n": n, "K": venv.config.K, "slots": venv.num_envs, "steps": steps,
            "agent_steps_per_s": venv.num_envs * steps / med,
            "env_steps_per_s": B * steps / med, "ms_per_step": 1e3 * med / steps}


def ppo_env_share(B: int = 16, n: int = 40, timesteps: int = 200_000, seed: int = 0) -> dict:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from vicsek_env.envs.vec_env import VicsekVecEnv

    class Timed(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.env_s = 0.0

        def reset(self):
            t0 = time.perf_counter()
            out = self.venv.reset()
            self.env_s += time.perf_counter() - t0
            return out

        def step_wait(self):
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.env_s += time.perf_counter() - t0
            return out

    torch.set_num_threads(1)
    venv = Timed(VicsekVecEnv(ENV_ID, B, n=n, max_steps=200, seed=seed))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=1024, n_epochs=2, seed=seed,
                device="cpu", policy_kwargs={"log_std_init": -1.5})
    model.learn(2 * venv.num_envs * 32)  # warm-up: kernels, torch
    venv.env_s = 0.0
    t0 = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    return {"B": B, "n": n, "timesteps": timesteps, "wall_s": wall, "env_s": venv.env_s,
            "env_share": venv.env_s / wall, "timesteps_per_s": timesteps / wall,
            "torch_threads": 1}


def measure(args: Args | None = None) -> dict:
    """Both figures (the ``scripts/benchmark.py`` hook calls it with the defaults)."""
    args = args or Args()
    out = {"vecenv": vecenv_rate(args.B, args.n, args.steps, args.repeats)}
    if args.ppo:
        try:
            out["ppo"] = ppo_env_share(args.ppo_copies, args.n, args.timesteps)
        except ImportError as exc:  # pragma: no cover - SB3 is the `train` extra
            out["ppo"] = {"skipped": str(exc)}
    out["targets"] = {"agent_steps_per_s": 3e6, "env_share": 0.20}
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse(Args, argv, prog=PROG, description=(__doc__ or "").splitlines()[0],
                 validate=True)
    print(json.dumps(measure(args), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
