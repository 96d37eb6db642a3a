"""The probability bound as the objective: PPO on the ``-bound`` ids against the paper's
controllers, compared by the Lemma `robust` lower bound they reach, under every uncertainty.

    python scripts/bound_objective.py                          # disorder and spread, 12 min each
    python scripts/bound_objective.py --tasks disorder --minutes 3 --seeds 20

For each task (``disorder``, ``spread``) it trains PPO with ``scripts/train_sb3.py`` on
``vicsek/<task>-bound-v2`` (adaptive delta, normalised actions, the episode ends on the
target; reward 100 on reaching it + 0.05 x each step's log P(xi_i in [u_i - delta_i, u_i +
delta_i]): ``vicsek_env.tasks.base.BOUND_OBJECTIVE``) for ``--minutes`` of wall time, as a
residual over the paper's controller for the setting (``--residual``, ``agents.residual``:
`lem3` for disorder, `lem3_new` for spread on the open plane; they fix delta = eta / 8), so
the policy reaches the target from its first episode and the objective widens its delta_i
where the margins allow. The bound term is each agent's own (``reward_scope`` local), the
training copies draw b under the uniform, +delta, -delta, +-delta and adversarial modes, and
the clock is in the observation. It then runs ``agents.evaluate`` on the same id with the
learned policy, the controller and ``zero``, over ``--seeds`` seeds, under each uncertainty
mode (uniform, plus, minus, extreme, adversary: for the controller b = +-delta_i away from its
goal (``Policy.adverse_sign``), for the learned correction the controller's tie sign, the side
the controller fights (``agents.residual``)). It writes ``--doc`` (docs/bound_objective.md): per task and
mode, success with its 95% interval, the steps to the target and log10 of the bound at the
first hit, and the gap in orders of magnitude between the learned policy and the
controller. A learned policy counts as better only where it succeeds in every episode under
every mode; the table says so either way.

Resumable: a task whose model exists under ``--out`` is not trained again (``--retrain``).
"""

from __future__ import annotations

import json
import math
import shlex
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import train_sb3

from vicsek_env.cli import check_output_dir, check_output_file, parse

#: The paper's controller on each bound id's setting (the open plane).
CONTROLLER = {"disorder": "lem3", "spread": "lem3_new"}
MODES = ("uniform", "plus", "minus", "extreme", "adversary")


@dataclass
class Args:
    """Options of ``bound_objective.py``."""

    tasks: list[str] = field(default_factory=lambda: ["disorder", "spread"])
    """tasks with a -bound id (disorder, spread)"""
    minutes: float = 12.0
    """wall-clock training budget per task (at most 15)"""
    timesteps: int = 200_000_000
    """training budget in agent-steps (the clock usually stops first)"""
    seeds: int = 20
    """evaluation episodes per (policy, mode), seeds 0..N-1 (at least 20)"""
    seed: int = 1
    """training seed"""
    out: str = "runs/bound_objective"
    """directory of the training runs and results.json"""
    doc: str = "docs/bound_objective.md"
    """the Markdown report"""
    retrain: bool = False
    """train again even when a finished model exists"""
    zoo: bool = False
    """copy each learned model (< 1 MB) with its sidecar and a card.json into --zoo-dir/<task>-bound/"""
    zoo_dir: str = "agents/zoo"
    """the zoo folder (agents.zoo reads it)"""

    def validate(self) -> None:
        for t in self.tasks:
            if t not in CONTROLLER:
                raise ValueError(f"--tasks {t!r} is invalid: must be one of {tuple(CONTROLLER)}")
        if not 0 < self.minutes <= 15:
            raise ValueError(f"--minutes = {self.minutes} is invalid: must be in (0, 15]")
        if self.seeds < 20:
            raise ValueError(f"--seeds = {self.seeds} is invalid: must be >= 20")
        if self.timesteps < 1:
            raise ValueError(f"--timesteps = {self.timesteps} is invalid: must be >= 1")
        if self.zoo and Path(self.zoo_dir).exists() and not Path(self.zoo_dir).is_dir():
            raise ValueError(f"--zoo-dir = {self.zoo_dir!r} is invalid: not a directory")
        # the outputs, before minutes of training: a path under a file, a directory as --doc
        check_output_dir("--out", self.out)
        check_output_file("--doc", self.doc)
        if self.zoo:
            check_output_dir("--zoo-dir", self.zoo_dir)


#: The training copies' uncertainty, one mode per copy (16 copies): half of them the
#: adversary (the controller's tie sign, the mode that breaks a correction which only widens
#: delta_i), the rest the systematic extremes and the uniform draw, so the correction
#: learns margins that hold for each.
TRAIN_MODES = ("adversary", "uniform", "adversary", "plus", "adversary", "minus", "adversary",
               "extreme") * 2
#: The training's bound weight (the id's is 0.05): the term is each agent's own while
#: training, and a failure costs every agent the shared bonus, so each agent's pull towards a
#: wider delta_i is weighed against a bonus it barely sees itself lose; a smaller weight keeps
#: the correction on the side where every uncertainty mode still reaches the target.
TRAIN_BOUND_WEIGHT = 0.02


def env_id(task: str) -> str:
    """The bound id of ``task``."""
    return f"vicsek/{task}-bound-v2"


def train_argv(task: str, args: Args, runs: Path) -> list[str]:
    """The train_sb3.py command line for ``task``: PPO on a residual over the task's
    controller (``--residual``: the env receives the controller's normalised action plus the
    learned correction), the bound term per agent (``reward_scope`` local: each agent's own
    log P, so its delta_i is credited to it, not averaged over n), the clock in the
    observation (the controller's phases are timed), uncertainty modes per copy."""
    overrides = {"obs_time": True, "reward_scope": "local", "bound_weight": TRAIN_BOUND_WEIGHT,
                 "uncertainty": list(TRAIN_MODES)}
    return ["--env-id", env_id(task), "--exp-name", "residual", "--seed", str(args.seed),
            "--residual", CONTROLLER[task], "--total-timesteps", str(args.timesteps),
            "--max-minutes", str(args.minutes), "--num-copies", str(len(TRAIN_MODES)),
            "--n-steps", "128", "--batch-size", "4096", "--n-epochs", "5", "--gamma", "0.99",
            "--learning-rate", "3e-4", "--log-std-init", "-2.0", "--net-arch", "64,64",
            "--eval-every", "0", "--baselines", CONTROLLER[task], "--runs-dir", str(runs),
            "--no-vicsek-evaluate", "--no-progress", "--overrides", json.dumps(overrides)]


def _setup(command: str) -> list[str]:
    """A training command without its --runs-dir (where it ran, not what it trained)."""
    words = shlex.split(command)
    if "--runs-dir" in words:
        k = words.index("--runs-dir")
        del words[k:k + 2]
    return words


def train(task: str, args: Args, out: Path, log=print) -> dict:
    """Train (or reuse) the model of ``task`` for ``minutes``: a residual over the paper's
    controller, which reaches the target from the first episode, so the bound objective
    (paid only on success) widens delta_i where the margins allow. (From scratch, PPO on
    these ids never reached the target within 15 minutes.) Returns {"model", "train_s",
    "timesteps", "command"}."""
    record = out / f"{task}.json"
    argv = train_argv(task, args, out / "runs")
    command = train_sb3.command_line("train_sb3.py", argv)
    if record.exists() and not args.retrain:
        done = json.loads(record.read_text())
        if not Path(done.get("model", "")).exists():
            log(f"{task}: {record}'s model is missing: training again")
        elif _setup(done.get("command", "")) != _setup(command):
            log(f"{task}: {record} was trained with another set-up: training again")
        else:
            log(f"{task}: reusing {done['model']}")
            return done
    log(f"{task} ({args.minutes:g} min): {command}")
    summary = train_sb3.train(train_sb3.parse_args(argv), command)
    done = {"model": summary["model"], "train_s": summary["train_s"],
            "timesteps": summary["timesteps"], "command": command}
    record.write_text(json.dumps(done, indent=2))
    return done


def evaluate(task: str, model: str, seeds: int, log=print) -> list[dict]:
    """Rows (mode, policy, success, ci, steps, log10_bound) on ``task``'s bound id."""
    import agents.sb3_policy  # noqa: F401  (registers the sb3: loader)
    from agents.evaluate import evaluate as run
    from agents.evaluate import summarise

    policies = [f"sb3:{model}", CONTROLLER[task], "zero"]
    rows = []
    for mode in MODES:
        episodes, skipped = run(policies, [env_id(task)], list(range(seeds)), uncertainty=mode,
                                pairing="all", log=lambda *a, **k: None)
        for name, _env, why in skipped:
            log(f"{task} {mode}: {name} skipped ({why})")
        for r in summarise(episodes):
            rows.append({"task": task, "mode": mode, **r,
                         "policy": "learned" if r["policy"].startswith("sb3:") else r["policy"]})
    return rows


#: The zoo's size limit per file.
ZOO_LIMIT = 1_000_000


def to_zoo(task: str, done: dict, rows: list[dict], args: Args) -> str:
    """Copy ``task``'s learned model and sidecar into ``--zoo-dir``/<task>-bound/ with a card
    (the training command and, per uncertainty mode, success and log10 bound of the learned
    policy and the controller); returns what was done."""
    failing = sorted({r["mode"] for r in rows if r["policy"] == "learned" and r["success"] < 1})
    if failing:
        return f"not copied: the learned policy fails some episodes under {failing}"
    model = Path(done["model"])
    size = model.stat().st_size
    if size >= ZOO_LIMIT:
        return f"{model} is {size} bytes (>= {ZOO_LIMIT}): not copied"
    dest = Path(args.zoo_dir) / f"{task}-bound"
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model, dest / "model.zip")
    shutil.copyfile(model.with_name("model.vicsek.json"), dest / "model.vicsek.json")
    per_mode = {r["mode"]: {} for r in rows}
    for r in rows:
        if r["policy"] in ("learned", CONTROLLER[task]):
            per_mode[r["mode"]][r["policy"]] = {"success": r["success"],
                                                "log10_bound": r["log10_bound"]}
    card = {"task": f"{task}-bound", "env_id": env_id(task), "algo": "ppo", "form": "shared",
            "residual": CONTROLLER[task], "command": done["command"],
            "benchmark_command": "python scripts/bound_objective.py "
            f"--minutes {args.minutes:g} --seeds {args.seeds} --zoo",
            "total_timesteps": done["timesteps"], "seed": args.seed,
            "wall_s": round(done["train_s"], 1), "eval_seeds": args.seeds,
            "eval": per_mode, "date": time.strftime("%Y-%m-%d")}
    (dest / "card.json").write_text(json.dumps(card, indent=2, default=str) + "\n")
    return f"copied to {dest} ({size} bytes)"


def _f(v, fmt: str) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def write_doc(path: Path, results: dict, args: Args, wall: float) -> None:
    lines = ["# The probability bound as the objective", "",
             "Written by `python scripts/bound_objective.py "
             f"--minutes {args.minutes:g} --seeds {args.seeds}` on a 2-core machine "
             f"(this run: {wall / 60:.0f} min, the training of a reused model not counted; "
             "each task's training time is below; the machine was shared with other jobs).",
             "",
             "PPO (SB3, shared policy, normalised actions, a 64-64 MLP) trained on "
             "`vicsek/<task>-bound-v2` (adaptive delta; the episode ends on the target; "
             "reward 100 on reaching it + 0.05 x each step's log P(xi_i in [u_i - delta_i, "
             "u_i + delta_i]), each agent's own while training) as a residual over the "
             "paper's controller: the env receives the controller's normalised action plus "
             "the network's correction (`agents.residual`), so every episode reaches the "
             "target from the start and the objective widens delta_i where the margins "
             "allow. The training copies draw b uniformly, at +delta, -delta, +-delta, and "
             "adversarially (half of them). `log10_bound` is log10 of the Lemma `robust` "
             "lower bound on the probability that the uncontrolled noisy model follows the "
             "controlled path up to the first hit (mean over successful episodes; more is "
             "better). Uncertainty modes: b uniform, +delta, -delta, +-delta at random, and "
             "the adversary: for the controller +-delta_i away from its goal, for the "
             "learned correction the controller's tie sign (the side the controller fights: "
             "towards heading 0 in its frame; `agents.residual`).", ""]
    for task, res in results.items():
        rows = res["rows"]
        lines += [f"## {task}", "", f"Training: `{res['command']}` "
                  f"({res['timesteps']:,} agent-steps in {res['train_s'] / 60:.1f} min).", "",
                  "| mode | policy | success [95%] | steps | log10 bound |", "|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['mode']} | {r['policy']} | {_f(r['success'], '.2f')} "
                         f"[{_f(r['success_ci_low'], '.2f')}, {_f(r['success_ci_high'], '.2f')}] "
                         f"| {_f(r['steps'], '.1f')} | {_f(r['log10_bound'], '.1f')} |")
        learned = [r for r in rows if r["policy"] == "learned"]
        ctrl = [r for r in rows if r["policy"] == CONTROLLER[task]]
        robust = all(r["success"] == 1.0 for r in learned)
        gap = [lr["log10_bound"] - cr["log10_bound"] for lr, cr in zip(learned, ctrl)
               if lr["success"] > 0 and cr["success"] > 0]
        lines += ["", ("The learned policy succeeds in every episode under every mode."
                       if robust else "The learned policy does NOT succeed in every episode "
                       "under every mode, so its bound does not count as a robust result."),
                  (f"Its bound minus {CONTROLLER[task]}'s, in orders of magnitude, per mode "
                   f"where both succeed: {', '.join(f'{g:+.0f}' for g in gap)}." if gap else
                   "No mode where both succeed."), ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    args = parse(Args, argv, prog="bound_objective.py", validate=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    results = {}
    for task in args.tasks:
        done = train(task, args, out)
        results[task] = {**done, "rows": evaluate(task, done["model"], args.seeds)}
        if args.zoo:
            print(f"{task}: zoo: {to_zoo(task, done, results[task]['rows'], args)}")
        (out / "results.json").write_text(json.dumps(results, indent=2, default=str))
    write_doc(Path(args.doc), results, args, time.time() - t0)
    print(f"wrote {args.doc} and {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
