"""Train a policy on a vicsek env with stable-baselines3 (CleanRL-style: one file, one run).

    python scripts/train_sb3.py --env-id vicsek/order-II-v0 --n 20 --total-timesteps 2000000
    python scripts/train_sb3.py --help                       # every argument, with its doc
    vicsek evaluate --policy sb3:runs/<run>/model.zip        # the saved model as a policy

Forms: ``--form shared`` (default) trains one policy shared by all agents on the
array-native ``vicsek_env.envs.vec_env.VicsekVecEnv`` (B copies x n agents = B n slots; a
timestep is one agent-step); ``--form central`` trains one centralised agent on
``gymnasium.make("vicsek_env/<task>-v0")`` through SB3's ``make_vec_env`` (a timestep is one
env step of all n agents).

Output, under ``runs/{env}__{exp}__{seed}__{time}/`` (``env`` = the id with "/" as "_"):
TensorBoard event files (SB3's ``train/*``, ``rollout/*`` and ``eval/*``: the learned
policy's mean phi, mean d_theta, success rate and return, and each baseline's as a flat
line), ``checkpoints/`` (every ``--checkpoint-every`` timesteps, with sidecars),
``model.zip`` + ``model.vicsek.json`` (the final model; ``agents.sb3_policy.load`` and
``vicsek evaluate --policy sb3:PATH`` read them), ``args.json``, ``eval.csv`` (the
evaluations) and ``learning_curve.png``.

Evaluation: every ``--eval-every`` timesteps the current model (deterministic) and, once,
each baseline of ``--baselines`` (names for ``agents.make``, plus "zero" and "random"
always available) run ``--eval-episodes`` episodes of ``--eval-steps`` steps on the training
env's params from the same seeded initial states, under uniform uncertainty b ~ U[-delta_i,
delta_i], each policy choosing its own delta_i (the learned one: the training delta).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

import agents
from agents.sb3_policy import ALGOS
from vicsek_env.cli import parse

#: The choices of --algo: the SB3 algorithms agents.sb3_policy can load back.
Algo = Literal[tuple(ALGOS)]  # type: ignore[valid-type]


@dataclass
class EnvArgs:
    """The env and run-name options every training script shares (train_rllib.py too)."""

    env_id: str = "vicsek/order-II-v0"
    """registered PettingZoo id (`vicsek envs` lists them); the central form: its task's Gym id"""
    exp_name: str = "ppo"
    """experiment name, part of the run directory"""
    seed: int = 1
    """seed of the env, the policy's initialisation and the evaluation episodes"""
    n: int = 20
    """number of agents"""
    eta: float | None = None
    """uniform noise half-width eta (None: the env id's default)"""
    max_steps: int = 200
    """episode length (truncation)"""
    overrides: str = "{}"
    """further env overrides as JSON, e.g. '{"K": 4, "egocentric": true}'"""


@dataclass
class Args(EnvArgs):
    algo: Algo = "ppo"
    """ppo, a2c (on-policy) or sac, td3, ddpg (off-policy)"""
    form: Literal["shared", "central"] = "shared"
    """shared: one policy for all agents on VicsekVecEnv; central: one agent for all n"""
    observation: Literal["local", "state"] = "local"
    """central form only: local (all n local observations) or state (the global state)"""
    num_copies: int = 16
    """B, copies of the system stepped together (shared form: B n slots)"""
    total_timesteps: int = 1_000_000
    """training budget in SB3 timesteps (shared form: agent-steps)"""
    learning_rate: float = 3e-4
    """optimizer learning rate"""
    n_steps: int = 32
    """PPO/A2C: steps per slot per rollout (rollout size n_steps x slots)"""
    batch_size: int = 1024
    """PPO/SAC/TD3 minibatch size"""
    n_epochs: int = 5
    """PPO: epochs per rollout"""
    gamma: float = 0.95
    """discount factor"""
    gae_lambda: float = 0.95
    """PPO/A2C: GAE lambda"""
    ent_coef: float = 0.0
    """PPO/A2C: entropy bonus"""
    log_std_init: float = -1.5
    """initial log std of the Gaussian policy (the action range is +-(eta - delta))"""
    net_arch: str = "64,64"
    """hidden layer sizes of the policy and value networks"""
    torch_threads: int = 1
    """torch intra-op threads (the env is single-threaded)"""
    eval_every: int = 100_000
    """evaluate every this many timesteps (0: only at the end)"""
    eval_episodes: int = 8
    """episodes per evaluation (all run as one batch)"""
    eval_steps: int | None = None
    """steps per evaluation episode (None: max_steps)"""
    baselines: str = "zero,random"
    """comma-separated baseline policies evaluated once, for comparison (agents.make names)"""
    checkpoint_every: int = 0
    """save a checkpoint every this many timesteps (0: none)"""
    runs_dir: str = "runs"
    """parent directory of the run directories"""
    figure: str | None = None
    """also write the learning curve PNG here (e.g. docs/figures/order.png)"""
    vicsek_evaluate: bool = True
    """at the end, also write the `vicsek evaluate` table of the model and baselines (CSV)"""
    progress: bool = True
    """show a progress bar (on stderr, and only when it is a terminal)"""
    device: str = "cpu"
    """torch device"""


# ---- arguments: the dataclass through vicsek_env.cli.parse (tyro) ------------------------

def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: ``--field-name VALUE`` per field, help = its docstring."""
    return parse(Args, argv, prog="train_sb3.py", description=(__doc__ or "").split("\n\n")[0])


# ---- env and policy pieces -----------------------------------------------------------------

def env_overrides(args: Args) -> dict[str, Any]:
    """The env keyword overrides the run trains (and evaluates) with."""
    kw: dict[str, Any] = {"n": args.n, "max_steps": args.max_steps}
    if args.eta is not None:
        kw["eta"] = args.eta
    extra = json.loads(args.overrides)
    if not isinstance(extra, dict):
        raise ValueError(f"--overrides = {args.overrides!r} is invalid: must be a JSON object")
    kw.update(extra)
    return kw


def build_env(args: Args, overrides: dict[str, Any]):
    """(SB3 VecEnv, VicsekParams, ControlConfig) of the run."""
    if args.form == "shared":
        from vicsek_env.envs.vec_env import VicsekVecEnv

        venv = VicsekVecEnv(args.env_id, args.num_copies, seed=args.seed, **overrides)
        return venv, venv.params, venv.config
    if args.form == "central":
        from stable_baselines3.common.env_util import make_vec_env

        import vicsek_env.envs  # noqa: F401  (registers the Gymnasium ids)
        from vicsek_env.registry import gym_id

        kw = {**overrides, "observation": args.observation}
        venv = make_vec_env(gym_id(args.env_id), n_envs=args.num_copies, seed=args.seed,
                            env_kwargs=kw)
        inner = venv.envs[0].unwrapped
        return venv, inner.params, inner.config
    raise ValueError(f"--form = {args.form!r} is invalid: must be 'shared' or 'central'")


def build_model(args: Args, venv, run_dir: Path):
    import stable_baselines3 as sb3
    from stable_baselines3.common.logger import configure

    if args.algo not in ALGOS:
        raise ValueError(f"--algo = {args.algo!r} is invalid: must be one of {list(ALGOS)}")
    arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
    common: dict[str, Any] = {"learning_rate": args.learning_rate, "gamma": args.gamma,
                              "seed": args.seed, "device": args.device, "verbose": 0}
    if args.algo in ("ppo", "a2c"):
        kw = {"n_steps": args.n_steps, "gae_lambda": args.gae_lambda,
              "ent_coef": args.ent_coef,
              "policy_kwargs": {"net_arch": arch, "log_std_init": args.log_std_init}}
        if args.algo == "ppo":
            kw.update(batch_size=args.batch_size, n_epochs=args.n_epochs)
    else:
        kw = {"batch_size": args.batch_size, "policy_kwargs": {"net_arch": arch},
              "learning_starts": 1000, "buffer_size": 200_000}
    model = getattr(sb3, ALGOS[args.algo])("MlpPolicy", venv, **common, **kw)
    model.set_logger(configure(str(run_dir), ["tensorboard", "csv"]))
    return model


def rollout_metrics(policy, params, config, episodes: int, steps: int, seed: int) -> dict:
    """Run ``policy`` on ``episodes`` copies for ``steps`` steps through the control engine
    (``agents.rollout.policy_engine``: adaptive, uniform b, each policy its own delta_i): mean
    phi and d_theta over steps 1..T and copies, success rate (target reached at some step),
    mean return per agent (the env's reward), final phi."""
    from agents.rollout import drive, policy_engine

    engine = policy_engine(policy, params, episodes, "uniform", config=config, observe=True,
                           max_steps=steps)
    rng = np.random.default_rng(seed)
    engine.reset(rng)
    phi = np.zeros(episodes)
    arc = np.zeros(episodes)
    ret = np.zeros(episodes)
    hit = np.zeros(episodes, bool)
    last: dict[str, Any] = {}

    def on_step(t: int, u: np.ndarray, delta: np.ndarray, r) -> None:
        phi[:] += r.phi
        arc[:] += r.d_theta
        ret[:] += r.rewards.mean(axis=1)
        hit[:] |= r.in_target
        last["phi"] = r.phi

    drive(policy, engine, rng, steps, on_step, strict=False)
    return {"mean_phi": float(phi.mean() / steps), "mean_d_theta": float(arc.mean() / steps),
            "success": float(hit.mean()), "return": float(ret.mean()),
            "final_phi": float(last["phi"].mean())}


def evaluate(policies: dict[str, Any], params, config, episodes: int, steps: int,
             seed: int) -> dict[str, dict]:
    """Metrics of each policy (see ``rollout_metrics``); a policy whose preconditions fail
    on these params gets {"error": message}."""
    out = {}
    for name, pol in policies.items():
        try:
            out[name] = rollout_metrics(pol, params, config, episodes, steps, seed)
        except ValueError as exc:
            out[name] = {"error": str(exc)}
    return out


def vicsek_evaluate_table(model_path: Path, baselines: list[str], env_id: str,
                          overrides: dict[str, Any], episodes: int, seed: int,
                          path: Path) -> list[dict] | str:
    """The final table of ``vicsek evaluate`` (``agents.evaluate``: success, steps to target
    against the lemma's bound, return, log path-probability) for ``sb3:model_path`` and the
    baselines on ``env_id``, written to ``path``. Its episodes run each lemma for its own
    time bound, so they complement (not replace) the equal-horizon metrics above."""
    try:
        from agents.evaluate import evaluate as vicsek_evaluate
        from agents.evaluate import summarise, write_csv
    except ImportError as exc:
        return f"agents.evaluate not available: {exc}"
    eps, skipped = vicsek_evaluate([f"sb3:{model_path}", *baselines], [env_id],
                                   [seed + k for k in range(episodes)], overrides,
                                   pairing="all", log=lambda *a: None)
    rows = summarise(eps)
    for spec, _, reason in skipped:
        rows.append({"policy": spec, "env_id": env_id, "note": f"skipped: {reason[:200]}"})
    write_csv(rows, path)
    return rows


def save_model(model, path: Path, args: Args, overrides, params, config) -> Path:
    from agents.sb3_policy import write_sidecar

    model.save(str(path))
    write_sidecar(path, algo=args.algo, form=args.form, env_id=args.env_id,
                  overrides=overrides, params=params, config=config,
                  observation=args.observation, extra={"timesteps": int(model.num_timesteps)})
    return path


def plot_curve(rows: list[dict], baselines: dict[str, dict], path: Path, title: str,
               metric: str = "mean_phi") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=100)
    x = [r["timesteps"] for r in rows]
    ax.plot(x, [r[metric] for r in rows], "o-", label="learned", color="C0")
    for k, (name, m) in enumerate(baselines.items()):
        if metric in m:
            ax.axhline(m[metric], ls="--", color=f"C{k + 1}", label=name)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(metric.replace("_", " "))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


# ---- the run -------------------------------------------------------------------------------

def train(args: Args) -> dict:
    """Train, evaluate, save. Returns a summary dict (also written as summary.json)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.sb3_policy import SB3Policy

    torch.set_num_threads(max(1, args.torch_threads))
    overrides = env_overrides(args)
    run_name = f"{args.env_id.replace('/', '_')}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.runs_dir) / run_name
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2))
    venv, params, config = build_env(args, overrides)
    model = build_model(args, venv, run_dir)
    steps = args.eval_steps or args.max_steps
    eval_seed = args.seed + 10_000
    names = [b.strip() for b in args.baselines.split(",") if b.strip()]
    base = evaluate({b: agents.make(b) for b in names}, params, config,
                    args.eval_episodes, steps, eval_seed)
    meta = {"algo": args.algo, "form": args.form, "observation": args.observation,
            "params": params.to_dict(), "config": config.to_dict()}
    rows: list[dict] = []
    csv_path = run_dir / "eval.csv"

    def do_eval() -> dict:
        pol = SB3Policy(model, meta)
        m = rollout_metrics(pol, params, config, args.eval_episodes, steps, eval_seed)
        row = {"timesteps": int(model.num_timesteps), "wall_s": time.time() - t_start, **m}
        rows.append(row)
        for k, v in m.items():
            model.logger.record(f"eval/{k}", v)
        for b, bm in base.items():
            for k, v in bm.items():
                if isinstance(v, float):
                    model.logger.record(f"eval/{b}/{k}", v)
        model.logger.dump(model.num_timesteps)
        with csv_path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        return row

    class Periodic(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_eval = args.eval_every or math.inf
            self.next_ckpt = args.checkpoint_every or math.inf
            self.bar = None

        def _on_training_start(self) -> None:
            if args.eval_every:
                do_eval()  # the untrained policy: the curve's first point
            if args.progress:
                from tqdm import tqdm

                self.bar = tqdm(total=args.total_timesteps, unit="step", unit_scale=True,
                                desc=run_name[:40], mininterval=2.0, file=sys.stderr,
                                disable=not sys.stderr.isatty())

        def _on_step(self) -> bool:
            t = self.model.num_timesteps
            if self.bar is not None:
                self.bar.update(t - self.bar.n)
            if t >= self.next_eval:
                row = do_eval()
                if self.bar is not None:
                    self.bar.set_postfix(mean_phi=f"{row['mean_phi']:.3f}")
                self.next_eval += args.eval_every
            if t >= self.next_ckpt:
                save_model(self.model, run_dir / "checkpoints" / f"model_{t}.zip", args,
                           overrides, params, config)
                self.next_ckpt += args.checkpoint_every
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    t_start = time.time()
    model.learn(total_timesteps=args.total_timesteps, callback=Periodic())
    train_s = time.time() - t_start
    final = do_eval()
    model_path = save_model(model, run_dir / "model.zip", args, overrides, params, config)
    title = f"{args.env_id} n={params.n} eta={params.eta:g} ({args.algo}, {args.form})"
    metric = "mean_phi" if config.task == "order" else (
        "mean_d_theta" if config.task == "spread" else "mean_phi")
    plot_curve(rows, base, run_dir / "learning_curve.png", title, metric)
    if args.figure:
        plot_curve(rows, base, Path(args.figure), title, metric)
    summary = {"run_dir": str(run_dir), "model": str(model_path), "train_s": train_s,
               "timesteps": int(model.num_timesteps), "final": final, "baselines": base}
    if args.vicsek_evaluate:
        summary["vicsek_evaluate"] = vicsek_evaluate_table(
            model_path, names, args.env_id, overrides, args.eval_episodes, eval_seed,
            run_dir / "vicsek_evaluate.csv")
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    venv.close()
    return summary


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    summary = train(args)
    print(json.dumps({"run_dir": summary["run_dir"], "train_s": round(summary["train_s"], 1),
                      "learned": summary["final"], "baselines": summary["baselines"]},
                     indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
