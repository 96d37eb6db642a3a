"""Train a vicsek task with BenchMARL (MAPPO, IPPO, MASAC, ... on the batched TorchRL env).

    python scripts/train_benchmarl.py --algorithm mappo --task order_v1
    python scripts/train_benchmarl.py --algorithm ippo --task order_ii --n 20 --max-n-frames 2000000
    python scripts/train_benchmarl.py --help                 # every argument, with its doc

``--task`` is a BenchMARL task name (``vicsek_env.envs.benchmarl_tasks``: an env id without
``/``, e.g. ``order_v1``, ``order_ii``, ``disorder_periodic_v1``) or a registered id; its config is
the task's YAML (``vicsek_env/envs/benchmarl_conf/<task>.yaml``), with ``--n``,
``--max-steps``, ``--backend`` and ``--overrides`` on top. The algorithm, model and experiment
configs are BenchMARL's own YAML defaults with the budget flags below applied (CPU by default).

Every option is checked before any work (the task's env is built once, one copy, to check
the env options): a bad one is one line on stderr and exit status 2, and no folder is made.

Output, under ``runs/benchmarl_{task}__{algorithm}__{seed}__{time}/`` (a new folder per run,
``..._2`` for a second run started in the same second): BenchMARL's run folder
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
from typing import Any, Literal

import numpy as np

try:
    from benchmarl.experiment.callback import Callback
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise SystemExit('train_benchmarl.py needs benchmarl: pip install torch==2.13.0 && '
                     'pip install "vicsek-env[torchrl]"') from exc

from train_sb3 import (  # shared with the sibling script
    SEED_LIMIT,
    check_baselines,
    need_int,
    need_real,
    overrides_dict,
)

from vicsek_env.cli import (
    UsageError,
    check_output_dir,
    check_torch_device,
    flag,
    new_run_dir,
    parse,
)

PROG = "train_benchmarl.py"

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

    def validate(self) -> None:
        """Every option, before any work (no folder exists yet): raises ``UsageError`` (one
        line naming the flag, the value, what is allowed). The env options (--task, --n,
        --max-steps, --backend, --overrides, --seed) are checked by building the task's env
        (one copy, on the cpu), so whatever the env refuses is refused here."""
        need_int(self, "seed", 0, "an integer in [0, 2**32) (numpy's seed range), e.g. 0")
        if self.seed >= SEED_LIMIT:
            raise UsageError(f"--seed {self.seed!r} is invalid: must be an integer in "
                             "[0, 2**32)")
        for name in ("num_envs", "frames_per_batch", "max_n_frames", "minibatch_size",
                     "minibatch_iters", "eval_episodes"):
            need_int(self, name, 1)
        if self.max_n_frames % self.frames_per_batch:
            raise UsageError(f"--max-n-frames {self.max_n_frames!r} is invalid: must be a "
                             f"multiple of --frames-per-batch ({self.frames_per_batch}): "
                             "BenchMARL evaluates at the end")
        if self.eval_interval is not None:
            need_int(self, "eval_interval", 1, "an integer >= 1, or None")
            if self.eval_interval % self.frames_per_batch:
                raise UsageError(f"--eval-interval {self.eval_interval!r} is invalid: must "
                                 "be a multiple of --frames-per-batch "
                                 f"({self.frames_per_batch})")
        need_real(self, "lr", lambda x: x > 0, "a finite number > 0")
        check_torch_device("--device", self.device, need_cuda=self.device.startswith("cuda"),
                           missing='pip install "vicsek-env[torchrl]"')
        check_baselines("baselines", self.baselines)
        check_env_options(self)
        check_output_dir("--out-dir", self.out_dir)


def make_task(args: Args, only: tuple[str, ...] | None = None):
    """The BenchMARL task of ``args``: ``--task``'s YAML config with ``--overrides``, ``--n``,
    ``--max-steps`` and ``--backend`` on top (``only``: just these of them)."""
    from vicsek_env.envs.benchmarl_tasks import get_task

    def given(name: str) -> bool:
        return only is None or name in only

    task = get_task(args.task)
    c = dict(task.config)
    c["overrides"] = {**c["overrides"],
                      **(json.loads(args.overrides) if given("overrides") else {})}
    if args.n is not None and given("n"):
        c["overrides"]["n"] = args.n
    if args.max_steps is not None and given("max_steps"):
        c["max_steps"] = args.max_steps
    if args.backend is not None and given("backend"):
        c["backend"] = args.backend
    return get_task(task.name, c)


def _why(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _build(args: Args, only: tuple[str, ...] | None = None) -> Any:
    """The task of ``args`` (``make_task``) with its env built once (one copy, on the cpu, the
    run's seed): ValueError when the task or the env refuses an option."""
    task = make_task(args, only)
    env = task.get_env_fun(1, True, args.seed, "cpu")()
    env.close()
    return task


def check_env_options(args: Args):
    """The task of the run, or UsageError naming the bad flag: --task, --overrides (JSON),
    then the env of the task's config with --overrides, --n, --max-steps and --backend, built
    (one copy, no file); when it is refused, the flag to blame: --n / --max-steps /
    --backend alone on the task's config, else --overrides with the rest."""
    from vicsek_env.envs.benchmarl_tasks import get_task

    extra = overrides_dict(args.overrides)
    try:
        name = get_task(args.task).name
    except ValueError as exc:
        raise UsageError(f"--task {args.task!r} is invalid: {_why(exc)}") from None
    try:
        return _build(args)
    except (ValueError, TypeError) as exc:
        why = _why(exc)
    given = [k for k in ("n", "max_steps", "backend") if getattr(args, k) is not None]
    for key in given:
        try:
            _build(args, (key,))
        except (ValueError, TypeError) as exc:
            raise UsageError(f"{flag(key)} {getattr(args, key)!r} is invalid for task "
                             f"{name}: {_why(exc)}") from None
    shown = " ".join(f"{flag(k)} {getattr(args, k)!r}" for k in given)
    what = f"--overrides {args.overrides!r}" if extra else shown or f"--task {args.task!r}"
    raise UsageError(f"{what} is invalid for task {name}"
                     + (f" with {shown}" if extra and shown else "") + f": {why}")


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


def make_run_dir(args: Args, task_name: str, stamp: str | None = None) -> Path:
    """A new run folder ``out_dir/benchmarl_{task}__{algorithm}__{seed}__{stamp}`` (stamp:
    now, %Y%m%d-%H%M%S), created here and never another run's: a second run started in the
    same second gets ``..._2`` (``vicsek_env.cli.new_run_dir``)."""
    return new_run_dir(args.out_dir, f"benchmarl_{task_name}", args.algorithm, args.seed,
                       stamp=stamp or time.strftime("%Y%m%d-%H%M%S"))


def main(argv=None) -> dict:
    args = parse(Args, argv, prog=PROG, description=__doc__, validate=True)
    task = make_task(args)
    folder = make_run_dir(args, task.name)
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
