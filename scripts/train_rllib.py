"""Train one policy shared by all agents with Ray RLlib (PPO), beyond one machine if needed.

    python scripts/train_rllib.py --task order                          # the task's preset
    python scripts/train_rllib.py --env-id vicsek/order-II-v0 --n 20 --iterations 50
    python scripts/train_rllib.py --address auto --num-env-runners 8     # an existing cluster
    python scripts/train_rllib.py --help
    vicsek evaluate --policy rllib:runs/<run>/checkpoint                # the trained policy

Presets: ``--task NAME`` loads the PPO preset of that task from ``agents/presets/ppo_rllib.toml``
(``agents.presets.load_preset("rllib", NAME)``); flags given on the command line win. The env
is the id's own (``--n``, ``--eta``, ``--max-steps``, ``--overrides`` change it only when
given), with ``--action-scale normalized`` (default: actions in [-1, 1]).

The env is the PettingZoo parallel env of the registry, wrapped by RLlib's own
``ParallelPettingZooEnv``; every agent maps to the one RLModule "shared" (parameter sharing,
the RLlib counterpart of ``vicsek_env.envs.vec_env``). Ray runs locally by default
(``ray.init()`` with ``--num-cpus``), or joins the cluster at ``--address`` ("auto" or
"ray://host:10001"); ``--num-env-runners 0`` samples in the driver process.

Output, under ``runs/{env}__{exp}__{seed}__{time}/``: ``args.json``; TensorBoard scalars with
the names of ``scripts/train_sb3.py`` (x = env steps): ``rollout/ep_rew_mean`` (RLlib's
episode return, summed over agents), ``rollout/ep_len_mean``, ``rollout/success_rate`` (the
finished episodes whose target set was reached at some step: the env's ``success`` info, the
engine's ``reached``), ``rollout/held_rate``, ``rollout/phi_mean``, ``rollout/log10_bound``
(from a custom-metrics callback), and ``rllib/*`` (env steps, learner losses); the RLlib
checkpoint of the algorithm in ``checkpoint/`` (every ``--checkpoint-every`` iterations and
at the end; ``Algorithm.from_checkpoint`` restores it; each save is written beside it and
swapped in whole, ``save_checkpoint_atomically``: after a kill at the swap the last complete
save is ``checkpoint.prev/``, which the ``rllib:`` loader picks) with the sidecar
``checkpoint/policy.vicsek.json`` (env id, overrides, params, config, module id and the
command; ``vicsek evaluate --policy rllib:PATH`` reads it), ``summary.json`` and, unless
``--eval-episodes 0``, an evaluation of the learned policy (deterministic, the mean action)
against ``--baselines`` with the metrics of ``scripts/train_sb3.py``.

Needs the ``ray`` extra: ``pip install "vicsek-env[ray]"``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from train_sb3 import (  # shared with the sibling script
    LN10,
    EnvArgs,
    check_baselines,
    check_env_args,
    check_net_arch,
    checked_args,
    command_line,
    env_overrides,
    evaluate,
    need_int,
    need_real,
)

import agents
from agents.rllib_policy import sidecar_of
from vicsek_env.cli import UsageError, check_output_dir, fail, new_run_dir

PROG = "train_rllib.py"

POLICY_ID = "shared"
#: The per-episode figures of the metrics callback: (RLlib metric name, TensorBoard name).
EPISODE_METRICS = {"vicsek_success": "rollout/success_rate", "vicsek_held": "rollout/held_rate",
                   "vicsek_phi_mean": "rollout/phi_mean",
                   "vicsek_log10_bound": "rollout/log10_bound"}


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
    gae_lambda: float = 0.95
    """GAE lambda (RLlib's lambda_)"""
    ent_coef: float = 0.0
    """entropy bonus (RLlib's entropy_coeff)"""
    clip_range: float = 0.2
    """PPO clipping parameter (RLlib's clip_param)"""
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
    """steps per evaluation episode (None: the env's max_steps)"""
    baselines: str = "zero,random"
    """comma-separated baselines of the final evaluation (agents.make names)"""
    runs_dir: str = "runs"
    """parent directory of the run directories"""

    def validate(self) -> None:
        """Every option checked before any work (before the run directory exists and Ray
        starts): raises ``UsageError`` (one line naming the flag, the value, what is
        allowed)."""
        check_env_args(self)
        for name in ("iterations", "train_batch_size", "minibatch_size", "num_epochs"):
            need_int(self, name, 1)
        for name in ("num_env_runners", "checkpoint_every", "eval_episodes"):
            need_int(self, name, 0)
        if self.eval_steps is not None:
            need_int(self, "eval_steps", 1)
        if self.num_cpus is not None:
            need_int(self, "num_cpus", 1)
        if self.minibatch_size > self.train_batch_size:
            raise UsageError(f"--minibatch-size {self.minibatch_size!r} is invalid: must be "
                             f"<= --train-batch-size ({self.train_batch_size})")
        need_real(self, "lr", lambda x: x > 0, "a finite number > 0")
        for name in ("gamma", "gae_lambda"):
            need_real(self, name, lambda x: 0 <= x <= 1, "a number in [0, 1]")
        need_real(self, "ent_coef", lambda x: x >= 0, "a finite number >= 0")
        need_real(self, "clip_range", lambda x: x > 0, "a finite number > 0")
        check_net_arch("net_arch", self.net_arch)
        check_baselines("baselines", self.baselines)
        if self.address is not None and not self.address.strip():
            raise UsageError("--address '' is invalid: give a Ray address ('auto', "
                             "'ray://host:10001') or leave it out (a local Ray)")
        check_output_dir("--runs-dir", self.runs_dir)


def _ray():
    try:
        import ray
        from ray.rllib.algorithms.ppo import PPOConfig
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise ImportError('scripts/train_rllib.py needs Ray RLlib: install the `ray` extra, '
                          'pip install "vicsek-env[ray]"') from exc
    return ray, PPOConfig


def with_episode_figures(env):
    """The parallel env with ``phi_mean`` (mean phi over the episode's steps 1..t, from the
    engine's ``phi_sum``) added to every agent's infos, for the metrics callback."""
    core = env.unwrapped.core
    step = env.step

    def stepped(actions):
        obs, rew, term, trunc, infos = step(actions)
        m = float(core.phi_sum[0] / max(int(core.t[0]), 1))
        for d in infos.values():
            d["phi_mean"] = m
        return obs, rew, term, trunc, infos

    env.step = stepped  # an instance attribute: the wrapped env is ours alone
    return env


def make_env_creator(env_id: str, overrides: dict[str, Any]):
    """RLlib's env creator: the registry's parallel env in ``ParallelPettingZooEnv``."""

    def creator(_config=None):
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

        from vicsek_env.registry import make

        return ParallelPettingZooEnv(with_episode_figures(make(env_id, **overrides)))

    return creator


def episode_figures(infos: dict[str, dict]) -> dict[str, float]:
    """The callback's figures of one finished episode from its last infos (agent -> dict;
    every agent holds the same copy-level values): success (reached at some step), held (in
    the target at the last step), phi_mean, log10_bound."""
    info = next((d for d in infos.values() if isinstance(d, dict) and "success" in d), None)
    if info is None:
        return {}
    out = {"vicsek_success": float(info["success"]),
           "vicsek_held": float(info.get("in_target", math.nan))}
    if "phi_mean" in info:
        out["vicsek_phi_mean"] = float(info["phi_mean"])
    if "log_path_prob" in info:
        out["vicsek_log10_bound"] = float(info["log_path_prob"]) / LN10
    return out


def _callback_class():
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class VicsekMetrics(RLlibCallback):
        """Logs ``episode_figures`` of every finished episode (windowed means)."""

        def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
            if metrics_logger is None:
                return
            try:
                infos = episode.get_infos(-1)
            except (IndexError, KeyError, ValueError):
                return
            for k, v in episode_figures(infos).items():
                metrics_logger.log_value(k, v, reduce="mean", window=100)

    return VicsekMetrics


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
        .callbacks(_callback_class())
        .multi_agent(policies={POLICY_ID},
                     policy_mapping_fn=lambda agent_id, *a, **k: POLICY_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            POLICY_ID: RLModuleSpec(model_config={"fcnet_hiddens": arch})}))
        .training(train_batch_size_per_learner=args.train_batch_size,
                  minibatch_size=args.minibatch_size, num_epochs=args.num_epochs,
                  lr=args.lr, gamma=args.gamma, lambda_=args.gae_lambda,
                  entropy_coeff=args.ent_coef, clip_param=args.clip_range)
        .debugging(seed=args.seed)
    )


def write_policy_sidecar(checkpoint_dir: Path, args: Args, overrides: dict[str, Any], params,
                         config, command: str, iterations: int,
                         normalize_actions: bool = True) -> Path:
    """``<checkpoint_dir>/policy.vicsek.json``: the SB3 sidecar schema (``write_sidecar``)
    plus the framework, the RLModule id, RLlib's ``normalize_actions`` (its env runners map
    the module's output from [-1, 1] onto the env's box) and the command, for the ``rllib:``
    loader."""
    from agents.sb3_policy import write_sidecar

    return write_sidecar(Path(checkpoint_dir) / "policy.zip", algo="ppo", form="shared",
                         env_id=args.env_id, overrides=overrides, params=params, config=config,
                         extra={"framework": "rllib", "module_id": POLICY_ID,
                                "normalize_actions": bool(normalize_actions),
                                "command": command, "task": args.task, "seed": args.seed,
                                "iterations": iterations})


def make_run_dir(args: Args, stamp: str | None = None) -> Path:
    """A new run directory ``runs_dir/{env}__{exp}__{seed}__{time}`` (absolute; ``time``:
    ``stamp``, default now in whole seconds), created here and never another run's
    (``vicsek_env.cli.new_run_dir``: a second run started in the same second gets
    ``..._2``)."""
    return new_run_dir(args.runs_dir, args.env_id, args.exp_name, args.seed,
                       stamp=stamp).resolve()


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def save_checkpoint_atomically(save: Callable[[Path], Any], ckpt_dir: str | os.PathLike) -> Path:
    """Write a checkpoint with ``save(folder)`` (``folder``: a new, empty directory) and put
    it in place of ``ckpt_dir`` whole, so a kill never leaves a mix of two saves there.

    ``save`` writes into ``<ckpt_dir>.tmp-<pid>`` beside it; if it raises, that folder is
    removed and ``ckpt_dir`` is left as it was. Then the swap: the old ``ckpt_dir`` is
    renamed ``<ckpt_dir>.prev`` (replacing an older one), the new folder is renamed
    ``ckpt_dir``, and ``.prev`` is removed. Each rename is atomic on one file system; a kill
    between the two leaves no ``ckpt_dir`` but the last complete save in ``<ckpt_dir>.prev``
    (``agents.rllib_policy.checkpoint_to_load``, the ``rllib:`` loader's rule, falls back to
    it). A kill during ``save`` leaves only a stale ``.tmp-<pid>`` folder beside the intact
    checkpoint. Returns ``ckpt_dir`` as a Path."""
    ckpt = Path(ckpt_dir)
    tmp = ckpt.with_name(f"{ckpt.name}.tmp-{os.getpid()}")
    prev = ckpt.with_name(f"{ckpt.name}.prev")
    _remove(tmp)  # a leftover of a failed save of this process
    tmp.mkdir(parents=True)
    try:
        save(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if ckpt.exists() or ckpt.is_symlink():
        _remove(prev)
        ckpt.rename(prev)
    # a kill here: no ckpt; the previous complete save is prev (checkpoint_to_load takes it)
    tmp.rename(ckpt)
    _remove(prev)
    return ckpt


def _scalar(d: dict, key: str):
    v = d.get(key)
    return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def train(args: Args, command: str | None = None) -> dict:
    args.validate()  # every option, before the run directory exists and Ray starts
    ray, _ = _ray()
    from torch.utils.tensorboard import SummaryWriter

    from vicsek_env.registry import make

    command = command or command_line("train_rllib.py", None)
    overrides = env_overrides(args)
    run_dir = make_run_dir(args)  # a fresh folder: never shared with a run of the same second
    (run_dir / "args.json").write_text(json.dumps({**dataclasses.asdict(args),
                                                   "command": command}, indent=2))
    env = make(args.env_id, **overrides)  # the params and config of the run
    params, config = env.params, env.config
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
    deadline = t0 + 60.0 * args.max_minutes if args.max_minutes else math.inf
    ckpt = run_dir / "checkpoint"

    def save(it: int) -> Path:
        """The algorithm and its sidecar, swapped into ``ckpt`` whole (a kill mid-save
        leaves the previous save intact: ``save_checkpoint_atomically``)."""
        def write(folder: Path) -> None:
            algo.save_to_path(str(folder))
            write_policy_sidecar(folder, args, overrides, params, config, command, it,
                                 algo.config.normalize_actions)

        save_checkpoint_atomically(write, ckpt)
        return sidecar_of(ckpt)  # the sidecar, now inside ckpt

    from tqdm import tqdm

    bar = tqdm(total=args.iterations, unit="iter", desc="train_rllib", file=sys.stderr,
               disable=not sys.stderr.isatty())  # quiet when stderr is not a terminal
    it = 0
    try:
        for it in range(1, args.iterations + 1):
            res = algo.train()
            er = res.get("env_runners", {})
            row = {"iteration": it,
                   "env_steps": int(res.get("num_env_steps_sampled_lifetime",
                                            er.get("num_env_steps_sampled_lifetime", 0)) or 0),
                   "episode_return_mean": _scalar(er, "episode_return_mean"),
                   "episode_len_mean": _scalar(er, "episode_len_mean"),
                   "wall_s": time.time() - t0}
            for k in EPISODE_METRICS:
                row[k] = _scalar(er, k)
            history.append(row)
            x = row["env_steps"]
            named = {"rollout/ep_rew_mean": row["episode_return_mean"],
                     "rollout/ep_len_mean": row["episode_len_mean"],
                     **{tb: row[k] for k, tb in EPISODE_METRICS.items()},
                     "rllib/env_steps": x, "rllib/wall_s": row["wall_s"]}
            for k, v in named.items():
                if v is not None:
                    writer.add_scalar(k, v, x)
            learner = res.get("learners", {}).get(POLICY_ID, {})
            for k in ("total_loss", "policy_loss", "vf_loss", "entropy"):
                if _scalar(learner, k) is not None:
                    writer.add_scalar(f"rllib/learner/{k}", learner[k], x)
            bar.update(1)
            if row["episode_return_mean"] is not None:
                bar.set_postfix(ret=f"{row['episode_return_mean']:.3g}")
            print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v)
                              for k, v in row.items()}), flush=True)
            if args.checkpoint_every and it % args.checkpoint_every == 0:
                save(it)
            if time.time() >= deadline:
                break  # --max-minutes
        train_s = time.time() - t0
        side = save(it)
        result: dict[str, Any] = {"run_dir": str(run_dir), "checkpoint": str(ckpt),
                                  "sidecar": str(side), "train_s": train_s,
                                  "iterations": it, "command": command, "history": history}
        if args.eval_episodes:
            from agents.rllib_policy import RLlibPolicy
            from agents.sb3_policy import read_sidecar

            # the rllib: loader's policy, on the module in memory and the sidecar just written
            pols = {"learned": RLlibPolicy(algo.get_module(POLICY_ID), read_sidecar(side),
                                           name="learned")}
            pols.update({b.strip(): agents.make(b.strip())
                         for b in args.baselines.split(",") if b.strip()})
            result["eval"] = evaluate(pols, params, config, args.eval_episodes,
                                      args.eval_steps or config.max_steps, args.seed + 10_000)
        (run_dir / "summary.json").write_text(json.dumps(result, indent=2, default=str))
        return result
    finally:
        bar.close()
        writer.close()
        algo.stop()
        if started:
            ray.shutdown()


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: ``--field-name VALUE`` per field, help = its docstring;
    with ``--task``, the task's RLlib preset under the flags given."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return checked_args(Args, argv, "rllib", PROG, (__doc__ or "").split("\n\n")[0])
    except ValueError as exc:
        fail(PROG, str(exc))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = train(args, command_line("train_rllib.py", argv))
    print(json.dumps({k: result[k] for k in ("run_dir", "checkpoint", "train_s", "eval")
                      if k in result}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
