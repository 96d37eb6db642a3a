"""Train one policy shared by all agents with Ray RLlib (PPO), beyond one machine if needed.

    python scripts/train_rllib.py --env-id vicsek/order-II-v0 --n 20 --iterations 50
    python scripts/train_rllib.py --address auto --num-env-runners 8     # an existing cluster
    python scripts/train_rllib.py --help

The env is the PettingZoo parallel env of the registry, wrapped by RLlib's own
``ParallelPettingZooEnv``; every agent maps to the one policy "shared" (parameter sharing,
the RLlib counterpart of ``vicsek_env.envs.vec_env``). Ray runs locally by default
(``ray.init()`` with ``--num-cpus``), or joins the cluster at ``--address`` ("auto" or
"ray://host:10001"); ``--num-env-runners 0`` samples in the driver process.

Output, under ``runs/{env}__{exp}__{seed}__{time}/``: ``args.json``, TensorBoard scalars
(``rllib/*``: episode return mean, episode length, env steps, learner losses), the RLlib
checkpoint of the algorithm in ``checkpoint/`` (every ``--checkpoint-every`` iterations and at
the end; ``ray.rllib.algorithms.Algorithm.from_checkpoint`` restores it), ``summary.json`` and,
unless ``--eval-episodes 0``, an evaluation of the learned policy (deterministic, the mean
action) against ``--baselines`` with the same metrics as ``scripts/train_sb3.py``.

Needs the ``ray`` extra: ``pip install "vicsek-env[ray]"``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from train_sb3 import EnvArgs, env_overrides, evaluate  # shared with the sibling script

import agents
from vicsek_env.cli import parse

POLICY_ID = "shared"


@dataclass
class Args(EnvArgs):
    exp_name: str = "rllib_ppo"
    """experiment name, part of the run directory"""
    iterations: int = 20
    """training iterations (algo.train() calls)"""
    train_batch_size: int = 4000
    """env steps per iteration (RLlib's train_batch_size_per_learner)"""
    minibatch_size: int = 1024
    """PPO minibatch size (agent steps)"""
    num_epochs: int = 5
    """PPO epochs per iteration"""
    lr: float = 3e-4
    """learning rate"""
    gamma: float = 0.95
    """discount factor"""
    net_arch: str = "64,64"
    """hidden layer sizes"""
    num_env_runners: int = 0
    """remote sampling workers (0: sample in the driver)"""
    address: str | None = None
    """Ray cluster address ("auto", "ray://host:10001"); None: start a local Ray"""
    num_cpus: int | None = 2
    """CPUs of the local Ray instance (ignored with --address)"""
    checkpoint_every: int = 10
    """save the algorithm every this many iterations (0: only at the end)"""
    eval_episodes: int = 8
    """episodes of the final evaluation (0: none)"""
    eval_steps: int | None = None
    """steps per evaluation episode (None: max_steps)"""
    baselines: str = "zero,random"
    """comma-separated baselines of the final evaluation (agents.make names)"""
    runs_dir: str = "runs"
    """parent directory of the run directories"""


def _ray():
    try:
        import ray
        from ray.rllib.algorithms.ppo import PPOConfig
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise ImportError('scripts/train_rllib.py needs Ray RLlib: install the `ray` extra, '
                          'pip install "vicsek-env[ray]"') from exc
    return ray, PPOConfig


def make_env_creator(env_id: str, overrides: dict[str, Any]):
    """RLlib's env creator: the registry's parallel env in ``ParallelPettingZooEnv``."""

    def creator(_config=None):
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

        from vicsek_env.registry import make

        return ParallelPettingZooEnv(make(env_id, **overrides))

    return creator


def build_config(args: Args, overrides: dict[str, Any]):
    """The PPOConfig: one RLModule "shared" for every agent."""
    _, PPOConfig = _ray()
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    name = f"vicsek_rllib::{args.env_id}"
    register_env(name, make_env_creator(args.env_id, overrides))
    arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
    return (
        PPOConfig()
        .environment(name)
        .env_runners(num_env_runners=args.num_env_runners)
        .multi_agent(policies={POLICY_ID},
                     policy_mapping_fn=lambda agent_id, *a, **k: POLICY_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            POLICY_ID: RLModuleSpec(model_config={"fcnet_hiddens": arch})}))
        .training(train_batch_size_per_learner=args.train_batch_size,
                  minibatch_size=args.minibatch_size, num_epochs=args.num_epochs,
                  lr=args.lr, gamma=args.gamma)
        .debugging(seed=args.seed)
    )


class RLlibPolicy:
    """The trained RLModule as an ``agents`` policy (reset / act), deterministic: the mean of
    its Gaussian, clipped into the admissible set like ``agents.sb3_policy.SB3Policy``."""

    name = "rllib"

    def __init__(self, module, params, config) -> None:
        self.module, self.train_params, self.train_config = module, params, config

    def reset(self, params, state, strict: bool = False) -> None:
        self.params = params
        self.cfg = self.train_config.replace(delta=None, delta_min=None, alpha=None
                                             ).resolved(params)

    def act(self, state, aligned, t):
        import torch

        from vicsek_env.control import clip_actions, observe
        from vicsek_env.core.neighbors import neighbor_lists

        B, n = aligned.shape
        nb = neighbor_lists(state.positions, state.radii, self.params.box)
        obs = observe(state, aligned, nb, self.cfg, self.params, np.full(B, t, np.int64))
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(obs.reshape(B * n, -1))})
        a_dim = self.cfg.action_dim
        mean = out["action_dist_inputs"][:, :a_dim].numpy().astype(float).reshape(B, n, a_dim)
        u, delta, _ = clip_actions(mean, self.cfg, self.params)
        delta = np.minimum(delta, self.params.eta * (1 - 1e-9))
        m = self.params.eta - delta
        return np.clip(u, -m, m), delta


def train(args: Args) -> dict:
    ray, _ = _ray()
    from torch.utils.tensorboard import SummaryWriter

    from vicsek_env.registry import make

    overrides = env_overrides(args)
    run_name = f"{args.env_id.replace('/', '_')}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = (Path(args.runs_dir) / run_name).resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2))
    started = not ray.is_initialized()
    if started:
        if args.address:
            ray.init(address=args.address)
        else:
            ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    writer = SummaryWriter(str(run_dir))
    algo = build_config(args, overrides).build_algo()
    history = []
    t0 = time.time()
    from tqdm import tqdm

    bar = tqdm(total=args.iterations, unit="iter", desc="train_rllib", file=sys.stderr,
               disable=not sys.stderr.isatty())  # quiet when stderr is not a terminal
    try:
        for it in range(1, args.iterations + 1):
            res = algo.train()
            er = res.get("env_runners", {})
            row = {"iteration": it,
                   "env_steps": int(res.get("num_env_steps_sampled_lifetime",
                                            er.get("num_env_steps_sampled_lifetime", 0)) or 0),
                   "episode_return_mean": er.get("episode_return_mean"),
                   "episode_len_mean": er.get("episode_len_mean"),
                   "wall_s": time.time() - t0}
            history.append(row)
            for k, v in row.items():
                if isinstance(v, (int, float)) and k != "iteration":
                    writer.add_scalar(f"rllib/{k}", v, it)
            learner = res.get("learners", {}).get(POLICY_ID, {})
            for k in ("total_loss", "policy_loss", "vf_loss", "entropy"):
                if isinstance(learner.get(k), (int, float)):
                    writer.add_scalar(f"rllib/learner/{k}", learner[k], it)
            bar.update(1)
            if isinstance(row["episode_return_mean"], (int, float)):
                bar.set_postfix(ret=f"{row['episode_return_mean']:.3g}")
            print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v)
                              for k, v in row.items()}), flush=True)
            if args.checkpoint_every and it % args.checkpoint_every == 0:
                algo.save_to_path(str(run_dir / "checkpoint"))
        train_s = time.time() - t0
        algo.save_to_path(str(run_dir / "checkpoint"))
        result: dict[str, Any] = {"run_dir": str(run_dir), "train_s": train_s,
                                  "history": history}
        if args.eval_episodes:
            env = make(args.env_id, **overrides)
            pols = {"learned": RLlibPolicy(algo.get_module(POLICY_ID), env.params, env.config)}
            pols.update({b.strip(): agents.make(b.strip())
                         for b in args.baselines.split(",") if b.strip()})
            result["eval"] = evaluate(pols, env.params, env.config, args.eval_episodes,
                                      args.eval_steps or args.max_steps, args.seed + 10_000)
        (run_dir / "summary.json").write_text(json.dumps(result, indent=2, default=str))
        return result
    finally:
        bar.close()
        writer.close()
        algo.stop()
        if started:
            ray.shutdown()


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: ``--field-name VALUE`` per field, help = its docstring."""
    return parse(Args, argv, prog="train_rllib.py", description=(__doc__ or "").split("\n\n")[0])


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = train(args)
    print(json.dumps({k: result[k] for k in ("run_dir", "train_s", "eval") if k in result},
                     indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
