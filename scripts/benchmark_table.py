"""The benchmark table: PPO trained on every task against the paper's controllers.

    python scripts/benchmark_table.py --minutes 6 --seeds 20 --zoo     # the table of docs/
    python scripts/benchmark_table.py --tasks order,turn --minutes 2   # some tasks
    python scripts/benchmark_table.py --help

For every task (``--tasks``; each task's main id, the medium rung of its ladder:
vicsek/order-v1, disorder-v1, spread-v1, turn-v0, disconnect-v1), one task at a time:

1. train PPO with ``scripts/train_sb3.py --task NAME`` (the task's preset in
   ``agents/presets/ppo_sb3.toml``: shared policy, normalised actions) for at most
   ``--minutes`` minutes of wall time (hard cap 15; the preset's timesteps may end it sooner);
2. evaluate the learned policy, every baseline of the task (its task file's ``baselines``)
   and ``zero`` and ``random`` over seeds 0..``--seeds``-1 (at least 20) on the main id,
   through ``agents.evaluate`` (the Python API of ``vicsek evaluate``: every policy from the
   same seeded starts, success = the target set reached at some step within the horizon);
3. with ``--zoo``, copy the model and its sidecar into ``agents/zoo/<task>/`` with a
   ``card.json`` (training command, timesteps, seed, wall time, evaluation success); a model
   file of 1 MB or more is not copied.

Then it writes ``--doc`` (docs/benchmark.md: a table per task with success and its 95%
interval, held, steps to the target, the lemma's bound, mean phi, return per step and the
log10 path-probability bound; the exact command, the machine and the wall times) and
``--figure`` (docs/figures/benchmark_curves.png: episode return and success rate against
timesteps, one panel per task, from the run's ``progress.csv``).

Resumable: each task's result is kept in ``--out-dir/<task>/result.json``; a finished task is
skipped on a rerun (``--redo`` trains it again; a failed redo keeps the finished result and
writes ``result.failed.json``; ``--reevaluate`` evaluates its model again, without training,
after a change of the ids or of the evaluation), a failed one is retried. The doc is never
replaced by one with fewer finished tasks than it has (that run's doc and figure go to
``--out-dir`` instead), and nothing is written when no task finished.

``--overrides`` and ``--train-args`` exist for quick checks (a smaller env, a tiny rollout;
give flags inside the value with "=": ``--train-args="--num-copies 2 --n-steps 16"``): the doc
then says the table is not the benchmark's.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import platform
import re
import shlex
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import train_sb3

from vicsek_env.cli import UsageError, check_output_dir, check_output_file, parse

#: The tasks of the table, in order.
TASKS = ("order", "disorder", "spread", "turn", "disconnect")
#: The hard cap on the training wall time per task (minutes).
MAX_MINUTES = 15.0
#: The fewest evaluation seeds the table accepts.
MIN_SEEDS = 20
#: Zoo files must stay below this size (bytes).
ZOO_LIMIT = 1_000_000
#: The label of the learned policy in the table.
LEARNED = "PPO (learned)"
#: The marker line of a written doc: how many tasks it holds (so a worse run never replaces it).
MARKER = "<!-- benchmark_table: finished={finished} tasks={tasks} -->"


@dataclass
class Args:
    tasks: str = ",".join(TASKS)
    """comma-separated tasks (each trained from its preset and evaluated on its main id)"""
    minutes: float = 15.0
    """training wall-clock budget per task, in minutes (at most 15)"""
    seeds: int = 20
    """evaluation episodes per policy, seeds 0..N-1 (at least 20)"""
    seed: int = 1
    """training seed"""
    out_dir: str = "runs/benchmark"
    """where the training runs and each task's result.json go (finished tasks are kept)"""
    doc: str = "docs/benchmark.md"
    """the Markdown table written at the end"""
    figure: str = "docs/figures/benchmark_curves.png"
    """the learning-curve PNG written at the end"""
    zoo: bool = False
    """copy each trained model (< 1 MB) with its sidecar and a card.json into --zoo-dir/<task>/"""
    zoo_dir: str = "agents/zoo"
    """the zoo folder (agents.zoo reads it)"""
    redo: bool = False
    """train and evaluate again the tasks already finished in --out-dir"""
    reevaluate: bool = False
    """evaluate the finished tasks' models again (no training): after a change of the env ids or of the evaluation"""
    eval_max_steps: int = 5000
    """cap on a lemma policy's episode length in the evaluation (its bound otherwise)"""
    overrides: str = "{}"
    """env overrides for training and evaluation, as JSON (quick checks only: not the benchmark)"""
    train_args: str = ""
    """more train_sb3.py flags, e.g. '--num-copies 2 --n-steps 16' (quick checks only)"""

    def validate(self) -> None:
        if not (isinstance(self.minutes, (int, float)) and 0 < self.minutes <= MAX_MINUTES):
            raise UsageError(f"--minutes {self.minutes!r} is invalid: must be in (0, "
                             f"{MAX_MINUTES:g}]")
        if self.seeds < MIN_SEEDS:
            raise UsageError(f"--seeds {self.seeds!r} is invalid: must be >= {MIN_SEEDS}")
        if self.eval_max_steps < 1:
            raise UsageError(f"--eval-max-steps {self.eval_max_steps!r} is invalid: must be >= 1")
        for t in task_list(self.tasks):
            if t not in TASKS:
                raise UsageError(f"--tasks {self.tasks!r} is invalid: {t!r} is not one of "
                                 f"{list(TASKS)}")
        try:
            ov = json.loads(self.overrides)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--overrides {self.overrides!r} is invalid: not JSON ({exc})"
                             ) from None
        if not isinstance(ov, dict):
            raise UsageError(f"--overrides {self.overrides!r} is invalid: must be a JSON object")
        # the output paths, before any training: a doc or figure that cannot be written
        # would otherwise fail only at the end, after the runs
        check_output_dir("--out-dir", self.out_dir)
        check_output_file("--doc", self.doc)
        check_output_file("--figure", self.figure)
        if self.zoo:
            check_output_dir("--zoo-dir", self.zoo_dir)
        # the training command of each task (preset + --overrides + --train-args), as
        # train_sb3.py would refuse it: before the first task trains, not at its turn
        try:
            shlex.split(self.train_args)
        except ValueError as exc:
            raise UsageError(f"--train-args {self.train_args!r} is invalid: {exc}") from None
        for t in task_list(self.tasks):
            try:
                # (a flag tyro cannot parse: one line "train_sb3.py: ...", exit 2)
                train_sb3.checked_args(train_sb3.Args, train_argv(self, t), "sb3",
                                       "train_sb3.py")
            except ValueError as exc:
                raise UsageError(f"{exc} (the training command of task {t!r}: --overrides, "
                                 "--train-args)") from None


def task_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line (``--field-name VALUE``), validated: one line, exit 2."""
    return parse(Args, argv, prog="benchmark_table.py",
                 description=(__doc__ or "").split("\n\n")[0], validate=True)


def main_id(task: str) -> str:
    """The task's main id: the medium rung of its ladder."""
    from vicsek_env import registry

    ids = [i for i, e in registry.ENVS.items() if e.task == task and e.level == "medium"]
    if len(ids) != 1:
        raise ValueError(f"task {task!r} has medium ids {ids}: expected exactly one")
    return ids[0]


# ---- one task ----------------------------------------------------------------------------

def train_argv(args: Args, task: str) -> list[str]:
    """The train_sb3.py command line of ``task`` (recorded in the sidecar and the card)."""
    argv = ["--task", task, "--seed", str(args.seed), "--max-minutes", f"{args.minutes:g}",
            "--runs-dir", str(Path(args.out_dir) / task), "--exp-name", "benchmark",
            "--eval-every", "0", "--vicsek-evaluate", "false", "--progress", "false",
            "--baselines", ""]
    if json.loads(args.overrides):
        argv += ["--overrides", args.overrides]
    return argv + shlex.split(args.train_args)


def learning_curve(run_dir: Path) -> dict[str, list[float]]:
    """timesteps, ep_rew_mean and success_rate per SB3 log dump, from ``progress.csv``."""
    out: dict[str, list[float]] = {"timesteps": [], "ep_rew_mean": [], "success_rate": []}
    path = run_dir / "progress.csv"
    if not path.exists():
        return out
    with path.open() as fh:
        for row in csv.DictReader(fh):
            t, r = row.get("time/total_timesteps"), row.get("rollout/ep_rew_mean")
            if not t or not r:
                continue  # an evaluation-only dump
            s = row.get("rollout/success_rate")
            out["timesteps"].append(float(t))
            out["ep_rew_mean"].append(float(r))
            out["success_rate"].append(float(s) if s else math.nan)
    return out


def evaluate_task(args: Args, task: str, env_id: str, model: Path) -> dict[str, Any]:
    """Every policy of the table on ``env_id`` over the seeds (``agents.evaluate``)."""
    import agents.sb3_policy  # noqa: F401  (registers the sb3: loader)
    from agents.evaluate import evaluate, summarise
    from vicsek_env.tasks import TASKS as TASK_FILES

    spec = f"sb3:{model}"
    names = list(dict.fromkeys([*TASK_FILES[task].baselines, "zero", "random"]))
    t0 = time.time()
    eps, skipped = evaluate([spec, *names], [env_id], list(range(args.seeds)),
                            json.loads(args.overrides) or None, args.eval_max_steps,
                            pairing="all", log=lambda *a: None)
    rows = summarise(eps)
    for r in rows:
        if r["policy"] == spec:
            r["policy"] = LEARNED
    return {"rows": rows, "skipped": [[p if p != spec else LEARNED, e, why]
                                      for p, e, why in skipped],
            "eval_s": time.time() - t0}


def train_task(args: Args, task: str) -> dict[str, Any]:
    """Train ``task``'s preset for the budget; the train_sb3 summary."""
    argv = train_argv(args, task)
    targs = train_sb3.parse_args(argv)
    return train_sb3.train(targs, train_sb3.command_line("train_sb3.py", argv))


def to_zoo(args: Args, task: str, env_id: str, summary: dict, ev: dict) -> dict[str, Any]:
    """Copy the model and its sidecar into the zoo with a card; returns what was done."""
    model = Path(summary["model"])
    side = model.with_name("model.vicsek.json")
    size = model.stat().st_size
    if size >= ZOO_LIMIT:
        return {"zoo": None, "note": f"model.zip is {size} bytes (>= {ZOO_LIMIT}): not copied"}
    dest = Path(args.zoo_dir) / task
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model, dest / "model.zip")
    shutil.copyfile(side, dest / "model.vicsek.json")  # written by agents.sb3_policy.write_sidecar
    row = next((r for r in ev["rows"] if r["policy"] == LEARNED), {})
    card = {"task": task, "env_id": env_id, "algo": "ppo", "form": "shared",
            "command": summary["command"],
            "benchmark_command": summary.get("benchmark_command") or args_command(args),
            "total_timesteps": summary["timesteps"], "seed": args.seed,
            "wall_s": round(summary["train_s"], 1),
            "stopped_by_clock": summary.get("stopped_by_clock"),
            "eval_seeds": args.seeds, "eval_success": row.get("success"),
            "eval_success_ci": [row.get("success_ci_low"), row.get("success_ci_high")],
            "eval_held": row.get("held"), "eval_phi_mean": row.get("phi_mean"),
            "date": time.strftime("%Y-%m-%d"), "versions": versions()}
    (dest / "card.json").write_text(json.dumps(card, indent=2, default=_json_default) + "\n")
    return {"zoo": str(dest), "bytes": size}


def run_task(args: Args, task: str, log=print, argv_text: str | None = None) -> dict[str, Any]:
    """Train, evaluate and (``--zoo``) ship ``task``; the result (also ``result.json``). A
    failure is recorded (status "failed", the error) rather than raised."""
    path = Path(args.out_dir) / task / "result.json"
    env_id = main_id(task)
    res: dict[str, Any] = {"task": task, "env_id": env_id, "minutes": args.minutes,
                           "seeds": args.seeds, "overrides": json.loads(args.overrides),
                           "train_args": args.train_args}
    t0 = time.time()
    try:
        log(f"[{task}] training on {env_id} for at most {args.minutes:g} min ...")
        summary = train_task(args, task)
        res["train"] = {k: summary.get(k) for k in ("run_dir", "model", "train_s", "timesteps",
                                                    "stopped_by_clock", "command", "rollout",
                                                    "final")}
        res["train"]["benchmark_command"] = argv_text or args_command(args)
        res["curve"] = learning_curve(Path(summary["run_dir"]))
        log(f"[{task}] {summary['timesteps']} timesteps in {summary['train_s']:.0f} s; "
            f"evaluating over {args.seeds} seeds ...")
        ev = evaluate_task(args, task, env_id, Path(summary["model"]))
        res.update(eval=ev["rows"], skipped=ev["skipped"], eval_s=ev["eval_s"])
        if args.zoo:
            res["zoo"] = to_zoo(args, task, env_id, summary, ev)
        res["status"] = "done"
    except Exception as exc:  # one task's failure must not lose the others'
        res.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:2000])
        log(f"[{task}] failed: {res['error'][:300]}")
    res["wall_s"] = time.time() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    prev = load_result(args, task)
    if res["status"] == "failed" and prev is not None and prev.get("status") == "done":
        path = path.with_name("result.failed.json")  # a failed redo never loses a finished one
    path.write_text(json.dumps(res, indent=2, default=_json_default))
    return res


def reevaluate(args: Args, res: dict[str, Any], log=print) -> dict[str, Any]:
    """``res`` with its model evaluated again on its main id (and, with ``--zoo``, its zoo
    card renewed); saved in place."""
    task, env_id = res["task"], main_id(res["task"])
    log(f"[{task}] evaluating the kept model again on {env_id} over {args.seeds} seeds ...")
    ev = evaluate_task(args, task, env_id, Path(res["train"]["model"]))
    res = {**res, "env_id": env_id, "seeds": args.seeds, "eval": ev["rows"],
           "skipped": ev["skipped"], "eval_s": ev["eval_s"],
           "reevaluated": time.strftime("%Y-%m-%d %H:%M")}
    if args.zoo:
        res["zoo"] = to_zoo(args, task, env_id, res["train"], ev)
    (Path(args.out_dir) / task / "result.json").write_text(
        json.dumps(res, indent=2, default=_json_default))
    return res


def _json_default(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    return str(v)


def load_result(args: Args, task: str) -> dict[str, Any] | None:
    path = Path(args.out_dir) / task / "result.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


# ---- the doc and the figure ----------------------------------------------------------------

def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for mod in ("numpy", "torch", "stable_baselines3"):
        try:
            out[mod] = __import__(mod).__version__
        except ImportError:
            pass
    return out


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    v = versions()
    return (f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; "
            + ", ".join(f"{k} {x}" for k, x in v.items()))


def args_command(args: Args) -> str:
    """The command line of this benchmark run (the non-default flags)."""
    default = Args()
    parts = ["python", "scripts/benchmark_table.py"]
    for f in dataclasses.fields(Args):
        v = getattr(args, f.name)
        if v == getattr(default, f.name):
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(v, bool):
            parts.append(flag if v else "--no-" + flag[2:])
        else:
            parts += [flag, shlex.quote(f"{v:g}" if isinstance(v, float) else str(v))]
    return " ".join(parts)


def _f(v: Any, nd: int = 3) -> str:
    """A table cell: a number with ``nd`` decimals, "–" when missing or NaN."""
    if v is None or v == "" or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def wilson(k: float, n: int) -> tuple[float, float]:
    """The 95% Wilson interval of k successes in n (``agents.evaluate``'s, the one definition)."""
    from agents.evaluate import wilson_interval

    return wilson_interval(int(k), n)


def success_cell(r: dict) -> str:
    s, n = r.get("success"), int(r.get("seeds") or 0)
    if s is None or s == "":
        return "–"
    lo, hi = r.get("success_ci_low"), r.get("success_ci_high")
    if lo in (None, "") or hi in (None, ""):
        lo, hi = wilson(round(float(s) * n), n)
    return f"{float(s):.2f} [{float(lo):.2f}, {float(hi):.2f}]"


COLUMNS = ("policy", "success [95% CI]", "held", "steps", "bound", "phi_mean",
           "return/step", "log10_bound")


def task_table(res: dict) -> list[str]:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "|".join("---" for _ in COLUMNS) + "|"]
    for r in res["eval"]:
        name = f"**{r['policy']}**" if r["policy"] == LEARNED else f"`{r['policy']}`"
        lines.append("| " + " | ".join([
            name, success_cell(r), _f(r.get("held"), 2), _f(r.get("steps"), 1),
            _f(r.get("bound")), _f(r.get("phi_mean")), _f(r.get("return_per_step")),
            _f(r.get("log10_bound"), 1)]) + " |")
    for p, _, why in res.get("skipped", []):
        lines.append(f"| `{p}` | not admissible here: {' '.join(why.split())[:140]} |"
                     + " |" * (len(COLUMNS) - 2))
    return lines


def verdict(res: dict) -> str:
    rows = {r["policy"]: r for r in res["eval"]}
    me = rows.get(LEARNED, {})
    s = float(me.get("success") or 0.0)
    n = int(me.get("seeds") or 0)
    others = [r for p, r in rows.items() if p not in (LEARNED, "zero", "random")]
    best = max(others, key=lambda r: float(r.get("success") or 0), default=None)
    tail = ""
    if best is not None:
        tail = f"; the best controller here, `{best['policy']}`, {float(best['success']):.2f}"
    mins = res["train"]["train_s"] / 60
    if s == 0:
        return (f"PPO did not learn to reach the target in {mins:.1f} minutes of training "
                f"(0 of {n} episodes){tail}.")
    return f"PPO reached the target in {round(s * n)} of {n} episodes after {mins:.1f} minutes{tail}."


def write_doc(args: Args, results: list[dict], figure: Path | None, path: Path,
              argv_text: str) -> Path:
    done = [r for r in results if r.get("status") == "done"]
    quick = any(r.get("overrides") or r.get("train_args") for r in done)
    lines = [MARKER.format(finished=len(done), tasks=",".join(r["task"] for r in done)), "",
             "# Benchmark: PPO against the paper's controllers", ""]
    if quick:
        lines += ["**A quick check, not the benchmark**: run with env overrides or extra "
                  "training flags (see below).", ""]
    made = list(dict.fromkeys(r["train"].get("benchmark_command") or argv_text for r in done))
    again = [r["task"] for r in done if r.get("reevaluated")]
    lines += [
        "Made by " + ", ".join(f"`{c}`" for c in made) + (
            f" (the models of {', '.join(again)} evaluated again by `{argv_text}`)"
            if again else "")
        + f" ({time.strftime('%Y-%m-%d')}), one task at a time, on {machine()} (the cores "
        "were shared with other work).", "",
        "Per task: PPO (stable-baselines3, one policy shared by every agent on `VicsekVecEnv`, "
        "normalised actions, MLP 64x64) trained from the task's preset "
        "(`agents/presets/ppo_sb3.toml`, `python scripts/train_sb3.py --task NAME`) with a "
        "wall-clock budget of "
        + ", ".join(f"{m:g}" for m in sorted({float(r.get("minutes", args.minutes))
                                                for r in done}))
        + " minutes (each task's training command below gives its own); then the learned policy "
        "(deterministic), every baseline of the task and `zero` and `random` ran on the task's "
        f"main id over seeds 0..{args.seeds - 1} from the same starts (`agents.evaluate`, the "
        "engine of `vicsek evaluate`; the `vicsek evaluate --policy zoo:TASK` model is the one "
        "trained here).", "",
        "Columns: **success**: fraction of episodes whose target set was reached at some step "
        "within the horizon (the env task's target set, the same for every policy; 95% "
        "Wilson interval); "
        "**held**: in the target at the last step; **steps**: mean first step in the target "
        "(successes); **bound**: the lemma's time bound; **phi_mean**: mean order parameter "
        "over the episode; **return/step**: the task's own reward per step (the presets' "
        "shaping terms are not in it); **log10_bound**: log10 of Lemma `robust`'s lower bound "
        "on the probability that the uncontrolled model follows the controlled path to the "
        "first hit (mean over successes).", ""]
    if figure is not None:
        lines += [f"![learning curves]({os.path.relpath(figure, path.parent)})", ""]
    lines += ["| task | env id | timesteps | train (s) | stopped by | eval (s) |",
              "|---|---|---|---|---|---|"]
    for r in results:
        if r.get("status") != "done":
            lines.append(f"| {r['task']} | `{r['env_id']}` | failed: "
                         f"{' '.join(str(r.get('error', '')).split())[:120]} | | | |")
            continue
        t = r["train"]
        lines.append(f"| {r['task']} | `{r['env_id']}` | {t['timesteps']:,} | "
                     f"{t['train_s']:.0f} | {'clock' if t.get('stopped_by_clock') else 'timesteps'}"
                     f" | {r['eval_s']:.0f} |")
    lines += ["", "Stopped by: *clock*, the wall-clock budget; *timesteps*, the preset's "
              "`total_timesteps` (agent-steps) came first."]
    zoo = [r["task"] for r in done if (r.get("zoo") or {}).get("zoo")]
    if zoo:
        lines += ["", "Zoo: the models of " + ", ".join(f"`zoo:{t}`" for t in zoo)
                  + " are these (`agents/zoo/<task>/`: `model.zip`, its sidecar, `card.json` "
                  "with the training command); `vicsek evaluate --policy zoo:TASK` replays one "
                  "on the env it was trained on."]
    lines.append("")
    for r in done:
        t = r["train"]
        lines += [f"## {r['task']} (`{r['env_id']}`)", "",
                  f"Training: `{t['command']}`", "", *task_table(r), "", verdict(r), ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path


def plot_curves(results: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in results if r.get("status") == "done"]
    k = max(len(done), 1)
    fig, axes = plt.subplots(2, k, figsize=(3.2 * k, 5.0), dpi=100, squeeze=False)
    for j, r in enumerate(done):
        c = r.get("curve", {})
        x = [t / 1e6 for t in c.get("timesteps", [])]
        top, bottom = axes[0][j], axes[1][j]
        top.plot(x, c.get("ep_rew_mean", []), color="C0")
        top.set_title(f"{r['task']} ({r['env_id'].split('/')[-1]})", fontsize=9)
        bottom.plot(x, c.get("success_rate", []), color="C2", label="training episodes")
        me = next((e for e in r["eval"] if e["policy"] == LEARNED), None)
        if me is not None and x:
            bottom.plot([x[-1]], [float(me["success"])], "o", color="C3",
                        label=f"evaluation ({me['seeds']} seeds)")
        bottom.set_ylim(-0.05, 1.05)
        bottom.set_xlabel("timesteps (millions of agent-steps)", fontsize=8)
        if j == 0:
            top.set_ylabel("ep_rew_mean (per agent)", fontsize=8)
            bottom.set_ylabel("success rate (target reached)", fontsize=8)
            bottom.legend(fontsize=7, loc="best")
        for ax in (top, bottom):
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    fig.suptitle("PPO learning curves", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def finished_in(doc: Path) -> int:
    """How many finished tasks an existing doc holds (its marker line); -1 if none."""
    try:
        head = doc.read_text().splitlines()[0]
    except (OSError, IndexError):
        return -1
    m = re.match(r"<!-- benchmark_table: finished=(\d+) ", head)
    return int(m.group(1)) if m else -1


def publish(args: Args, results: list[dict], argv_text: str, log=print) -> dict[str, Path]:
    """Write the doc and the figure, unless that would replace a doc with more finished tasks
    (then both go to --out-dir). Nothing when no task finished."""
    done = [r for r in results if r.get("status") == "done"]
    if not done:
        log("no task finished: nothing written")
        return {}
    doc, fig = Path(args.doc), Path(args.figure)
    old = finished_in(doc)
    if old > len(done):
        out = Path(args.out_dir)
        log(f"{doc} holds {old} finished tasks, this run {len(done)}: kept; this run's table "
            f"goes to {out / 'benchmark.md'}")
        doc, fig = out / "benchmark.md", out / "benchmark_curves.png"
    plot_curves(results, fig)
    write_doc(args, results, fig, doc, argv_text)
    return {"doc": doc, "figure": fig}


# ---- the run -------------------------------------------------------------------------------

def run(args: Args, argv_text: str | None = None, log=print) -> dict[str, Any]:
    argv_text = argv_text or args_command(args)
    results = []
    for task in task_list(args.tasks):
        old = load_result(args, task)
        if old is not None and old.get("status") == "done" and not args.redo:
            log(f"[{task}] finished before: kept ({Path(args.out_dir) / task / 'result.json'})")
            if args.reevaluate:
                old = reevaluate(args, old, log)
            results.append(old)
            continue
        res = run_task(args, task, log, argv_text)
        if res["status"] != "done" and old is not None and old.get("status") == "done":
            log(f"[{task}] the redo failed: the earlier finished result is kept")
            res = old
        results.append(res)
    files = publish(args, results, argv_text, log)
    for name, p in files.items():
        log(f"{name}: {p}")
    return {"results": results, "files": files}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    out = run(args, " ".join(["python", "scripts/benchmark_table.py", *map(shlex.quote, argv)]))
    return 0 if all(r.get("status") == "done" for r in out["results"]) else 1


if __name__ == "__main__":
    sys.exit(main())
