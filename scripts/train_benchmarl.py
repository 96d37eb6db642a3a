"""Train a vicsek task with BenchMARL (MAPPO, IPPO, MASAC, ... on the batched TorchRL env).

    python scripts/train_benchmarl.py --algorithm mappo --task order_v1
    python scripts/train_benchmarl.py --algorithm ippo --task order_ii --n 20 --max-n-frames 2000000
    python scripts/train_benchmarl.py --help                 # every argument, with its doc

``--task`` is a BenchMARL task name (``vicsek_env.envs.benchmarl_tasks``: an env id without
``/``, e.g. ``order_v1``, ``order_ii``, ``disorder_periodic_v1``) or a registered id; its config is
the task's YAML (``vicsek_env/envs/benchmarl_conf/<task>.yaml``), with ``--n``,
``--max-steps``, ``--backend`` and ``--overrides`` on top. The algorithm, model and experiment
configs are BenchMARL's own YAML defaults with the budget flags below applied (CPU by default).

Output, under ``runs/benchmarl_{task}__{algorithm}__{seed}__{time}/``: BenchMARL's run folder
(CSV logs, ``<run>.json`` with the evaluations), ``args.json``, ``curve.csv`` (per collected
batch: frames, mean per-agent reward, mean phi of the collected states), ``baselines.json``
(each ``--baselines`` policy's mean reward per step over ``--eval-episodes`` episodes of the
same length: "zero" u = 0, "random" uniform actions, or an ``agents.make`` name driven through
``agents.rollout``) and ``learning_curve.png`` (the curve against the baselines).

Needs the ``torchrl`` extra: ``pip install torch==2.13.0 && pip install "vicsek-env[torchrl]"``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

try:
    from benchmarl.experiment.callback import Callback
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise SystemExit('train_benchmarl.py needs benchmarl: pip install torch==2.13.0 && '
                     'pip install "vicsek-env[torchrl]"') from exc

from vicsek_env.cli import parse

#: BenchMARL algorithms with continuous actions (the vicsek actions are continuous).
Algorithm = Literal["mappo", "ippo", "masac", "isac", "maddpg", "iddpg"]


@dataclass
class Args:
    algorithm: Algorithm = "mappo"
    """BenchMARL algorithm: mappo, ippo (on-policy) or masac, isac, maddpg, iddpg"""
    task: str = "order_v1"
    """BenchMARL task name (an env id without '/', e.g. order_v1, order_ii) or an env id"""
    seed: int = 0
    """seed of the env, the policy and the evaluation"""
    n: int | None = None
    """number of agents (None: the task's YAML / the env id's default)"""
    max_steps: int | None = None
    """episode length, also the evaluation horizon (None: the task's YAML)"""
    backend: Literal["numba", "torch"] | None = None
    """engine of the env (None: the task's YAML, numba)"""
    overrides: str = "{}"
    """further env overrides as JSON, e.g. '{"K": 4, "egocentric": true}'"""
    device: str = "cpu"
    """sampling and training device"""
    num_envs: int = 32
    """B, batched copies of the system per collector (BenchMARL's n_envs_per_worker)"""
    frames_per_batch: int = 6400
    """env steps (of B copies together, counted per copy) collected per iteration"""
    max_n_frames: int = 640_000
    """total env frames to train for"""
    minibatch_size: int = 800
    """on-policy minibatch size"""
    minibatch_iters: int = 10
    """on-policy optimisation passes per batch"""
    lr: float = 3e-4
    """learning rate"""
    eval_interval: int | None = None
    """frames between BenchMARL evaluations (None: at the end only; a multiple of
    frames_per_batch)"""
    eval_episodes: int = 4
    """episodes per evaluation (and per baseline)"""
    baselines: str = "zero,random"
    """comma-separated policies evaluated once for comparison: zero, random, or agents.make names"""
    out_dir: str = "runs"
    """parent directory of the run"""
    plot: bool = True
    """write learning_curve.png"""


def make_task(args: Args):
    from vicsek_env.envs.benchmarl_tasks import get_task

    task = get_task(args.task)
    c = dict(task.config)
    c["overrides"] = {**c["overrides"], **json.loads(args.overrides)}
    if args.n is not None:
        c["overrides"]["n"] = args.n
    if args.max_steps is not None:
        c["max_steps"] = args.max_steps
    if args.backend is not None:
        c["backend"] = args.backend
    return get_task(task.name, c)


def make_experiment(args: Args, task, folder: Path, callbacks=()):
    import benchmarl.algorithms as algos
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    algo_cls = {"mappo": algos.MappoConfig, "ippo": algos.IppoConfig,
                "masac": algos.MasacConfig, "isac": algos.IsacConfig,
                "maddpg": algos.MaddpgConfig, "iddpg": algos.IddpgConfig}[args.algorithm]
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = args.device
    cfg.prefer_continuous_actions = True
    cfg.lr = args.lr
    cfg.max_n_frames = args.max_n_frames
    cfg.max_n_iters = None
    for prefix in ("on_policy", "off_policy"):
        setattr(cfg, f"{prefix}_collected_frames_per_batch", args.frames_per_batch)
        setattr(cfg, f"{prefix}_n_envs_per_worker", args.num_envs)
    cfg.on_policy_minibatch_size = min(args.minibatch_size, args.frames_per_batch)
    cfg.on_policy_n_minibatch_iters = args.minibatch_iters
    cfg.off_policy_train_batch_size = min(args.minibatch_size, args.frames_per_batch)
    cfg.off_policy_n_optimizer_steps = args.minibatch_iters
    cfg.off_policy_memory_size = max(args.frames_per_batch * 10, 1000)
    cfg.evaluation = True
    cfg.evaluation_interval = args.eval_interval or args.max_n_frames
    cfg.evaluation_episodes = args.eval_episodes
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = True
    cfg.save_folder = str(folder)
    cfg.checkpoint_at_end = False
    return Experiment(task=task, algorithm_config=algo_cls.get_from_yaml(),
                      model_config=MlpConfig.get_from_yaml(),
                      critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed,
                      config=cfg, callbacks=list(callbacks))


def baseline_rewards(args: Args, task, names: list[str]) -> dict[str, float]:
    """Mean per-agent reward per step of each baseline on the task's env (B = eval_episodes
    copies, one episode of max_steps each, seeded with args.seed)."""
    import torch

    c = task.config
    out: dict[str, float] = {}
    for name in names:
        env = task.get_env_fun(args.eval_episodes, True, args.seed, "cpu")()
        td = env.reset()
        spec = env.full_action_spec[("agents", "action")]
        if name not in ("zero", "random"):
            try:
                out[name] = _agent_baseline(name, env, c["max_steps"], args.seed)
            except ValueError as exc:  # the lemma's conditions do not hold for these params
                print(f"baseline {name} skipped: {exc}")
            continue
        total = 0.0
        for _ in range(c["max_steps"]):
            a = spec.rand() if name == "random" else torch.zeros(spec.shape)
            td.set(("agents", "action"), a)
            td = env.step(td)
            total += float(td["next", "agents", "reward"].mean())
            td = td["next"]
        out[name] = total / c["max_steps"]
    return out


def _agent_baseline(name: str, env, steps: int, seed: int) -> float:
    """A paper controller through agents.rollout from the env's initial states: the mean of
    the env's shared reward (the task file's) over the steps."""
    import agents
    from agents.rollout import rollout
    from vicsek_env.core.dynamics import VicsekState
    from vicsek_env.tasks import Snapshot

    core = env.core
    state = core.draw_states(np.random.default_rng(seed), env.batch_size[0]) \
        if hasattr(core, "draw_states") else core.host.draw_states(
            np.random.default_rng(seed), env.batch_size[0])
    ro = rollout(agents.make(name), env.params, state, steps, rng=np.random.default_rng(seed),
                 strict=False)
    task = core.reward_task
    vals = [np.mean(task.shared_reward(Snapshot.of_state(
        VicsekState(state.positions, h, state.radii), env.params, core.config)))
        for h in ro.headings[1:]]
    return float(np.mean(vals))


class Curve(Callback):
    """Per collected batch: frames so far, mean per-agent reward, mean phi of the batch."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict] = []

    def on_batch_collected(self, batch) -> None:
        self.rows.append({"frames": int(self.experiment.total_frames),
                          "reward": float(batch["next", "agents", "reward"].mean()),
                          "phi": float(batch["next", "phi"].mean())})


def plot_curve(rows: list[dict], base: dict[str, float], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot([r["frames"] for r in rows], [r["reward"] for r in rows], label="learned (collection)")
    for k, (name, v) in enumerate(base.items()):
        ax.axhline(v, ls="--", color=f"C{k + 1}", label=name)
    ax.set_xlabel("env frames (copies x steps)")
    ax.set_ylabel("mean per-agent reward per step")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    args = parse(Args, argv, description=__doc__)
    task = make_task(args)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder = Path(args.out_dir) / f"benchmarl_{task.name}__{args.algorithm}__{args.seed}__{stamp}"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "args.json").write_text(json.dumps(
        {**dataclasses.asdict(args), "task_config": task.config}, indent=2))
    names = [b.strip() for b in args.baselines.split(",") if b.strip()]
    base = baseline_rewards(args, task, names)
    (folder / "baselines.json").write_text(json.dumps(base, indent=2))
    curve = Curve()
    exp = make_experiment(args, task, folder, [curve])
    exp.run()
    rows = curve.rows
    with open(folder / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["frames", "reward", "phi"])
        w.writeheader()
        w.writerows(rows)
    if args.plot and rows:
        plot_curve(rows, base, folder / "learning_curve.png",
                   f"{args.algorithm} on {task.config['env_id']}")
    summary = {"folder": str(folder), "final": rows[-1] if rows else None, "baselines": base}
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
