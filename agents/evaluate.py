"""``vicsek evaluate``: baseline (and learned) policies on registered env ids, over seeds.

    vicsek evaluate                                    # the default run (< 2 min), prints paths
    vicsek evaluate --policy lem3 --policy zero --env vicsek/disorder-v0 --seeds 5
    vicsek evaluate --policy sb3:runs/<run>/model.zip --env vicsek/order-II-v0

Loading a model file (``sb3:PATH``) runs pickle, which can execute arbitrary code: load only
files you trust. (Its JSON sidecar and the zip's structure are checked first, without
unpickling anything.)

Every option is checked before any episode runs (``EvaluateConfig.validate``): a bad one is
refused with one line naming the flag, the value and what is allowed, exit 2. A pair that
cannot run (its lemma's preconditions fail on the env's parameters) is reported on its own
line and the command exits 1; the pairs that ran are written. Files are staged and then
moved over the old ones, so an earlier evaluation is never replaced by an empty or partial
one, and a result that cannot be moved into ``--out`` stays where the message says.

Every (policy, env id) pair runs its seeds as one batch through the control engine the env
itself steps (``agents.rollout.policy_engine``: adaptive actions, every agent sends its own
(u_i, delta_i)); copy b starts from the state ``env.reset(seed=seeds[b])`` draws and draws its
uncertainty from that seed's generator, so each episode is exactly the PettingZoo env's with
that seed. A lemma policy runs for its time bound T (capped by ``--max-steps``), a policy
without a bound (zero, random, learned) for the env's ``max_steps``. Task aliases get the
env's own target parameters (``eps``, ``alpha``). Pairing "task" (default) runs each task
policy on the ids of its task (the task files' ``baselines``: ``order`` on order ids,
``disorder`` on disorder ids, ...) and the task-free ones (zero, random, learned) on every id;
"all" runs every pair. A pair whose parameters break the lemma's preconditions is listed as
skipped with the reason; the copies whose start lies outside the lemma's starting set get an
order prelude ("order+NAME") when one applies.

Outputs in ``--out`` (default runs/evaluate): ``evaluation.csv`` (the table), ``episodes.csv``
(one row per episode), ``<env>.png`` per env id (e.g. ``disorder-v0.png``: every policy on
the same axes, the task's own quantity from its task file and phi(t), mean over seeds with a
band, the target line, the lemma's bound, a zoom where the action is; ``agents.figures``),
``summary.png`` (success rate and steps to the target against the bound, every pair) and
``episode.gif`` (one controlled episode, ``--gif POLICY@ENV``, by default lem3 splitting a
flock on vicsek/disorder-v0; also ``episode.mp4`` when ffmpeg is on PATH). A progress bar
over the (policy, env) pairs shows on a terminal.

Table columns: success (fraction of seeds whose lemma target set, or for policies without a
lemma the env's task target, is reached within the bound / episode), steps (mean first step
in that target; NaN if never), bound (the lemma's T), env_target (fraction reaching the env
task's own target set), return (mean episode return: the sum over steps of the agents' mean
reward), log_p (mean of the engine's log path-probability at the first step in the target:
log of Lemma `robust`'s lower bound on the probability that the uncontrolled noisy model
follows the controlled path that far; NaN if never).
"""

from __future__ import annotations

import csv
import inspect
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tyro.conf import FlagCreatePairsOff, UseAppendAction

from agents import load_policy, make
from agents.base import Policy
from agents.figures import file_stem, plot_env, plot_policy, plot_summary
from agents.rollout import UNCERTAINTIES, drive, policy_engine
from vicsek_env import registry
from vicsek_env.cli import Command, UsageError, check_output_dir, flag
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.tasks import TASKS

__all__ = ["EpisodeResult", "run_episodes", "run_episode", "evaluate", "summarise",
           "write_csv", "plot_policy", "plot_env", "plot_summary", "save_gif", "progress",
           "EvaluateConfig", "COMMAND", "run", "evaluate_config", "main", "DEFAULT_POLICIES",
           "DEFAULT_ENVS", "TASK_OF", "UNCERTAINTY_CHOICES"]

#: Each task's own controller, then the two task-free references.
DEFAULT_POLICIES = (*(t.baseline for t in TASKS.values() if t.baseline), "zero", "random")
#: The ids the task files mark for the default evaluation.
DEFAULT_ENVS = tuple(i for i, e in registry.ENVS.items() if e.evaluate)
#: The env task each policy name is a baseline for, from the task files (names not listed run
#: on every id).
TASK_OF = {name: t.name for t in TASKS.values() for name in t.baselines}
UNCERTAINTY_CHOICES = UNCERTAINTIES


@dataclass
class EpisodeResult:
    """One episode. phi, d_theta, quantity: (steps + 1,) from the engine's measures."""

    policy: str
    env_id: str
    seed: int
    steps: int
    bound: int | None
    hit: int | None
    env_hit: int | None
    ret: float
    log_p_hit: float
    log_p_end: float
    phi: np.ndarray = field(repr=False)
    d_theta: np.ndarray = field(repr=False)
    note: str = ""
    #: the env task's plotted quantity (``Task.plot``) per step, (steps + 1,); unwrapped
    #: along time when it is an angle.
    quantity: np.ndarray | None = field(default=None, repr=False)
    #: its window version (``Plotted.window``: e.g. joint connectivity), or None.
    joint: np.ndarray | None = field(default=None, repr=False)


def _policy_kwargs(name: str, config) -> dict[str, Any]:
    """The env's own target parameters for the policies that take them (eps, alpha)."""
    if ":" in name:
        return {}
    last = name.split("+")[-1]
    try:
        pol = make(last)
    except ValueError:
        return {}
    cls = getattr(pol, "open_cls", type(pol))  # the aliases disorder, spread, disconnect
    sig = inspect.signature(cls.__init__).parameters
    kw: dict[str, Any] = {}
    if "eps" in sig and TASK_OF.get(last) == "disorder":
        kw["eps"] = config.eps
    if "alpha" in sig and TASK_OF.get(last) == "order":
        kw["alpha"] = config.alpha
    return kw


def _prepare(spec: str, params, cfg, max_steps: int) -> tuple[Policy, str, int, int | None]:
    """The policy, a note, the episode length and the lemma's bound."""
    pol = load_policy(spec, **_policy_kwargs(spec, cfg))
    pol.check(params)  # raises ValueError: skipped
    bound = pol.bound(params)
    steps = cfg.max_steps if bound is None else min(bound, max_steps)
    note = f"bound {bound} > --max-steps {max_steps}: cut" if bound is not None \
        and bound > max_steps else ""
    return pol, note, steps, bound


def _take(state: VicsekState, idx: np.ndarray) -> VicsekState:
    return VicsekState(state.positions[idx], state.headings[idx], state.radii[idx], 0)


def _run_batch(spec: str, pol: Policy, params, cfg, env_id: str, seeds: list[int],
               starts: VicsekState, rngs: list[np.random.Generator], steps: int,
               bound: int | None, uncertainty: str, note: str,
               frames: list | None, frame_every: int,
               render_options: dict | None = None) -> list[EpisodeResult]:
    B = len(seeds)
    engine = policy_engine(pol, params, B, uncertainty, config=cfg, observe=True,
                           max_steps=steps)
    engine.set_state(starts)
    lemma_target = bound is not None
    hit = np.full(B, -1)
    env_hit = np.where(engine.in_target(), 0, -1)
    if lemma_target:
        hit[pol.in_target(params, engine.state)] = 0
    else:
        hit[:] = env_hit
    log_p_hit = np.where(hit == 0, 0.0, math.nan)
    phi = np.empty((steps + 1, B))
    dth = np.empty((steps + 1, B))
    phi[0], dth[0] = engine.measures()
    ret = np.zeros(B)
    plot = engine.task.plot
    qty = np.empty((steps + 1, B))
    qty[0] = plot.value(engine.snapshot)
    joint_of = joint = None
    if plot.window is not None:
        joint_of = plot.window(cfg)[2]()
        joint = np.empty((steps + 1, B))
        joint[0] = joint_of(engine.snapshot)
    renderer = None
    if frames is not None:
        from vicsek_env.envs.render import EngineRenderer

        renderer = EngineRenderer(params, label=f"{spec} on {env_id}",
                                  gauge=(plot, cfg), **(render_options or {}))
        frames.append(renderer.draw(engine))

    def on_step(t: int, u, delta, r) -> None:
        phi[t + 1], dth[t + 1] = r.phi, r.d_theta
        qty[t + 1] = plot.value(engine.snapshot)
        if joint_of is not None:
            joint[t + 1] = joint_of(engine.snapshot)
        ret[:] += r.rewards.mean(axis=1)
        env_hit[(env_hit < 0) & r.in_target] = t + 1
        inside = pol.in_target(params, engine.state) if lemma_target else r.in_target
        new = (hit < 0) & inside
        hit[new] = t + 1
        log_p_hit[new] = engine.log_prob[new]
        if renderer is not None and ((t + 1) % frame_every == 0 or t + 1 == steps):
            frames.append(renderer.draw(engine))

    try:
        drive(pol, engine, rngs, steps, on_step)
    finally:
        if renderer is not None:
            renderer.close()
    if plot.unwrap:
        qty = np.unwrap(qty, axis=0)
    return [EpisodeResult(spec, env_id, seeds[b], steps, bound,
                          int(hit[b]) if hit[b] >= 0 else None,
                          int(env_hit[b]) if env_hit[b] >= 0 else None, float(ret[b]),
                          float(log_p_hit[b]), float(engine.log_prob[b]), phi[:, b].copy(),
                          dth[:, b].copy(), note, qty[:, b].copy(),
                          None if joint is None else joint[:, b].copy()) for b in range(B)]


def run_episodes(spec: str, env_id: str, seeds, overrides: dict[str, Any] | None = None,
                 max_steps: int = 5000, uncertainty: str = "uniform",
                 frames: list | None = None, frame_every: int = 1,
                 render_options: dict | None = None) -> list[EpisodeResult]:
    """The episodes of policy ``spec`` on ``env_id``, one per seed, as one batch through the
    engine (see the module doc). ``frames``: append rgb_array frames of the first seed's
    episode (every ``frame_every`` steps) for a GIF, titled with the policy and the env and
    with the task's gauge; ``render_options``: more ``Renderer`` options (circle_agent, ...)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds is empty: give at least one seed")
    params, cfg = registry.resolve(env_id, **dict(overrides or {}))
    cfg = cfg.resolved(params)
    pol, note, steps, bound = _prepare(spec, params, cfg, max_steps)
    # Copy b: the start and the generator of env.reset(seed=seeds[b]).
    drawer = policy_engine(pol, params, 1, "uniform", config=cfg)
    rngs = [np.random.default_rng(s) for s in seeds]
    drawn = [drawer.draw_states(g, 1) for g in rngs]
    starts = VicsekState(*(np.concatenate([getattr(d, f) for d in drawn])
                           for f in ("positions", "headings", "radii")))
    inside = np.asarray(pol.in_start(params, starts), bool)
    groups = [(np.flatnonzero(inside), spec, pol, note, steps, bound)]
    if not inside.all():
        if ":" in spec:
            raise ValueError(f"{spec}: seeds {[seeds[b] for b in np.flatnonzero(~inside)]} "
                             "start outside its starting set")
        pre = f"order+{spec}"
        pol2, note2, steps2, bound2 = _prepare(pre, params, cfg, max_steps)
        note2 = (note2 + "; " if note2 else "") + "start outside the starting set: order prelude"
        groups.append((np.flatnonzero(~inside), pre, pol2, note2, steps2, bound2))
    results: dict[int, EpisodeResult] = {}
    for idx, name, p, nt, st, bd in groups:
        if idx.size == 0:
            continue
        film = frames if (frames is not None and 0 in idx) else None
        if film is not None:  # the filmed seed first
            idx = np.concatenate(([0], idx[idx != 0]))
        eps = _run_batch(name, p, params, cfg, env_id, [seeds[b] for b in idx],
                         _take(starts, idx), [rngs[b] for b in idx], st, bd, uncertainty, nt,
                         film, frame_every, render_options)
        results.update(zip(idx.tolist(), eps))
    return [results[b] for b in range(len(seeds))]


def run_episode(spec: str, env_id: str, seed: int, overrides: dict[str, Any] | None = None,
                max_steps: int = 5000, uncertainty: str = "uniform",
                frames: list | None = None, frame_every: int = 1,
                render_options: dict | None = None) -> EpisodeResult:
    """One episode of policy ``spec`` on ``env_id`` with ``seed`` (``run_episodes``)."""
    return run_episodes(spec, env_id, [seed], overrides, max_steps, uncertainty, frames,
                        frame_every, render_options)[0]


def _env_task(env_id: str) -> str:
    return registry.ENVS[env_id].task if env_id in registry.ENVS else "?"


def evaluate(policies, env_ids, seeds, overrides=None, max_steps: int = 5000,
             uncertainty: str = "uniform", pairing: str = "task", log=print):
    """Run every (policy, env, seed) episode; returns (episodes, skipped) where skipped is a
    list of (policy, env_id, reason)."""
    if pairing not in ("task", "all"):
        raise ValueError(f"pairing = {pairing!r} is invalid: must be 'task' or 'all'")
    pairs = []
    for spec in policies:
        task = TASK_OF.get(spec.split("+")[-1]) if ":" not in spec else None
        pairs += [(spec, env_id) for env_id in env_ids
                  if not (pairing == "task" and task is not None and _env_task(env_id) != task)]
    episodes, skipped = [], []
    with progress(pairs, desc="evaluate", unit="pair") as bar:
        emit = bar.write if (log is print and not bar.disable) else log
        for spec, env_id in bar:
            bar.set_postfix_str(f"{spec} on {env_id}", refresh=False)
            t0 = time.time()
            try:
                eps = run_episodes(spec, env_id, seeds, overrides, max_steps, uncertainty)
            except ValueError as e:
                skipped.append((spec, env_id, str(e)))
                emit(f"  skip {spec} on {env_id}: {str(e)[:120]}")
                continue
            episodes.extend(eps)
            emit(f"  {spec:>12} on {env_id:<28} {len(seeds)} seeds, {eps[0].steps} steps "
                 f"({time.time() - t0:.1f} s)")
    return episodes, skipped


def progress(items, **kw):
    """A tqdm bar over ``items`` on stderr, quiet when stderr is not a terminal."""
    import sys

    from tqdm import tqdm

    return tqdm(items, disable=not sys.stderr.isatty(), file=sys.stderr, leave=False, **kw)


COLUMNS = ("policy", "env_id", "seeds", "success", "steps", "bound", "env_target", "return",
           "log_p", "note")


def summarise(episodes: list[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (policy, env id): the table's columns (module doc)."""
    rows = []
    keys = []
    for e in episodes:
        if (e.policy, e.env_id) not in keys:
            keys.append((e.policy, e.env_id))
    for key in keys:
        eps = [e for e in episodes if (e.policy, e.env_id) == key]
        hits = [e.hit for e in eps if e.hit is not None]
        bound = eps[0].bound
        ok = [e.hit is not None and (bound is None or e.hit <= bound) for e in eps]
        rows.append({
            "policy": key[0], "env_id": key[1], "seeds": len(eps),
            "success": float(np.mean(ok)),
            "steps": float(np.mean(hits)) if hits else math.nan,
            "bound": bound if bound is not None else "",
            "env_target": float(np.mean([e.env_hit is not None for e in eps])),
            "return": float(np.mean([e.ret for e in eps])),
            "log_p": float(np.nanmean([e.log_p_hit for e in eps])) if hits else math.nan,
            "note": eps[0].note,
        })
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    cols = [c for c in COLUMNS if c != "note"]
    cells = [[fmt(r[c]) for c in cols] for r in rows]
    width = [max(len(c), *(len(x[k]) for x in cells)) if cells else len(c)
             for k, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, width))]
    lines += ["  ".join(x.ljust(w) for x, w in zip(row, width)) for row in cells]
    return "\n".join(lines)


def write_csv(rows: list[dict[str, Any]], path: Path, columns=COLUMNS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in columns})
    return path


def _episode_rows(episodes):
    return [{"policy": e.policy, "env_id": e.env_id, "seed": e.seed, "steps": e.steps,
             "bound": e.bound if e.bound is not None else "", "hit": e.hit if e.hit is not None
             else "", "env_hit": e.env_hit if e.env_hit is not None else "", "return": e.ret,
             "log_p_hit": e.log_p_hit, "log_p_end": e.log_p_end, "note": e.note}
            for e in episodes]


def save_gif(spec: str, env_id: str, seed: int, path: Path, overrides=None,
             max_steps: int = 5000, uncertainty: str = "uniform", max_frames: int = 120,
             mp4: bool = False, hold: int = 15, circle_agent: int | None = 0,
             size: tuple[int, int] = (480, 480), log=None) -> Path:
    """One controlled episode as a GIF (about ``max_frames`` frames, the last one held for
    ``hold`` more): titled with the policy, the env, t and phi, arrows coloured by heading
    with a colour-wheel key, ``circle_agent``'s radius circle and a gauge of the task's
    plotted quantity against its target. ``mp4``: the same episode as ``path`` with the
    suffix .mp4 too, when an ffmpeg executable is on PATH (``log`` says so when it is not).
    Returns the GIF's path."""
    from vicsek_env.envs.render import save_episode

    params, cfg = registry.resolve(env_id, **dict(overrides or {}))
    cfg = cfg.resolved(params)
    steps = _prepare(spec, params, cfg, max_steps)[2]
    frames: list = []
    run_episode(spec, env_id, seed, overrides, max_steps, uncertainty, frames=frames,
                frame_every=max(1, math.ceil(steps / max_frames)),
                render_options={"circle_agent": circle_agent, "size": size})
    frames = [np.asarray(f)[..., :3] for f in frames]
    frames += [frames[-1]] * hold
    path = Path(path)
    save_episode(frames, path, fps=10)
    if mp4:
        if shutil.which("ffmpeg"):
            save_episode(frames, path.with_suffix(".mp4"), fps=10)
        elif log is not None:
            log("  no MP4: no ffmpeg executable on PATH (the GIF is written)")
    return path


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """KEY=VALUE pairs, values read as Python literals when they parse (n=20, eta=0.5)."""
    import ast

    out: dict[str, Any] = {}
    for it in items or []:
        if "=" not in it or not it.split("=", 1)[0]:
            raise UsageError(f"--override {it!r} is invalid: expected KEY=VALUE")
        k, v = it.split("=", 1)
        try:
            out[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k] = v
    return out


def _staging(outdir: Path) -> Path:
    """A fresh folder for this run's files: beside their final place (so publishing them is
    a rename on one filesystem), else in the temp directory."""
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=".evaluate-", dir=outdir))
    except OSError:
        return Path(tempfile.mkdtemp(prefix="vicsek-evaluate-"))


def _publish(staged: list[Path], stage: Path, outdir: Path, log) -> list[Path]:
    """Move the ``staged`` files (in this order) into ``outdir``, each an atomic rename over
    the old one. If that fails, the rest stay in ``stage`` and the message says where:
    nothing finished is lost."""
    moved: list[Path] = []
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        for f in staged:
            dest = outdir / f.name
            os.replace(f, dest)
            moved.append(dest)
        shutil.rmtree(stage, ignore_errors=True)
    except OSError as exc:
        log(f"vicsek evaluate: could not write into {str(outdir)!r} ({exc}): the results are "
            f"in {str(stage)!r}")
        moved += [f for f in staged if f.exists()]
    return moved


def main(policies=None, envs=None, seeds: int = 3, out: str = "runs/evaluate",
         overrides: dict | None = None, max_steps: int = 5000, uncertainty: str = "uniform",
         pairing: str = "task", gif: str | None = "lem3@vicsek/disorder-v0",
         plots: bool = True, log=print) -> dict[str, Any]:
    """The whole evaluation; returns {"rows", "skipped", "files", "episodes"}.

    Files are written into a staging folder and then moved over the old ones, so an earlier
    ``evaluation.csv`` is replaced only by a complete new one, and never by an empty table:
    when no pair ran, nothing is written. Loading a model file (``sb3:PATH``) runs pickle:
    load only files you trust."""
    t0 = time.time()
    policies = list(policies or DEFAULT_POLICIES)
    envs = list(envs or DEFAULT_ENVS)
    seed_list = list(range(seeds))
    outdir = Path(out)
    log(f"vicsek evaluate: {len(policies)} policies x {len(envs)} ids x {seeds} seeds "
        f"(pairing {pairing}, uncertainty {uncertainty})")
    episodes, skipped = evaluate(policies, envs, seed_list, overrides, max_steps, uncertainty,
                                 pairing, log)
    rows = summarise(episodes)
    files: list[Path] = []
    if episodes:
        stage = _staging(outdir)
        staged = [write_csv(rows, stage / "evaluation.csv"),
                  write_csv(_episode_rows(episodes), stage / "episodes.csv",
                            ("policy", "env_id", "seed", "steps", "bound", "hit", "env_hit",
                             "return", "log_p_hit", "log_p_end", "note"))]
        if plots:
            env_ids = list(dict.fromkeys(e.env_id for e in episodes))
            for env_id in progress(env_ids, desc="figures", unit="env"):
                staged.append(plot_env(env_id, episodes, stage / f"{file_stem(env_id)}.png",
                                       overrides))
            staged.append(plot_summary(rows, stage / "summary.png", episodes))
        if gif:
            spec, _, env_id = gif.partition("@")
            try:
                path = save_gif(spec, env_id or envs[0], 0, stage / "episode.gif", overrides,
                                max_steps, uncertainty, mp4=True, log=log)
                staged += [p for p in (path, path.with_suffix(".mp4")) if p.exists()]
            except ValueError as e:
                log(f"  no GIF: {e}")
        files = _publish(staged, stage, outdir, log)
    log("")
    log(format_table(rows) if rows else "nothing ran: no file was written")
    for spec, env_id, why in skipped:
        log(f"skipped {spec} on {env_id}: {why[:160]}")
    log("")
    log(f"files ({time.time() - t0:.1f} s):")
    for f in files:
        log(f"  {f}")
    return {"rows": rows, "skipped": skipped, "files": files, "episodes": episodes}


def _check_policy(spec: str, option: str) -> None:
    """Refuse (UsageError) a policy spec that cannot be built; a saved model is checked
    without unpickling it (sidecar, then zip)."""
    prefix, sep, rest = spec.partition(":")
    try:
        if sep and prefix == PREFIX_SB3:
            from agents.sb3_policy import check_model_zip, read_sidecar, sidecar_path

            path = Path(rest)
            if not path.exists() and path.with_suffix(".zip").exists():
                path = path.with_suffix(".zip")
            if not path.exists():
                raise ValueError(f"the model file {rest!r} does not exist")
            read_sidecar(sidecar_path(path))
            check_model_zip(path)
        else:
            load_policy(spec)
    except ValueError as exc:
        raise UsageError(f"{option} {spec!r} is invalid: {exc}") from None


PREFIX_SB3 = "sb3"


@dataclass
class EvaluateConfig:
    """Options of ``vicsek evaluate`` (and ``scripts/evaluate_baselines.py``)."""

    policy: UseAppendAction[tuple[str, ...]] = ()
    """a policy: an agents.make name, a chain 'a+b', or 'prefix:PATH' for a registered loader (sb3:PATH; loading a model file runs pickle: trusted files only); none given: every task's own controller, then zero and random"""
    env: UseAppendAction[tuple[str, ...]] = ()
    """a registered env id (`vicsek envs` lists them); none given: the ids the task files mark for evaluation"""
    seeds: int = 3
    """episodes per pair, seeds 0..N-1"""
    out: str = "runs/evaluate"
    """output directory"""
    override: UseAppendAction[tuple[str, ...]] = ()
    """an env override KEY=VALUE, e.g. n=20, eta=0.4, v=0.05"""
    max_steps: int = 5000
    """cap on the episode length of a lemma policy (its bound otherwise)"""
    uncertainty: Literal[UNCERTAINTIES] = "uniform"
    """the engine's b: uniform, zero, plus, minus, extreme (+-delta), noise, or adversary (each step the sign against the policy's goal)"""
    pairing: Literal["task", "all"] = "task"
    """task: each task policy on the ids of its task; all: every pair"""
    gif: str = "lem3@vicsek/disorder-v0"
    """the episode saved as episode.gif (and episode.mp4 with ffmpeg), POLICY@ENV, seed 0"""
    no_gif: FlagCreatePairsOff[bool] = False
    """do not write the GIF"""
    no_plots: FlagCreatePairsOff[bool] = False
    """do not write the PNGs (one per env id, summary.png)"""

    def validate(self) -> None:
        """Every option checked before any episode runs (``vicsek_env.cli``'s hook)."""
        for name in ("seeds", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"{flag(name)} {value!r} is invalid: must be an integer >= 1")
        overrides = parse_overrides(list(self.override))
        envs = list(self.env) or list(DEFAULT_ENVS)
        gif_spec, gif_env = None, None
        if not self.no_gif:
            gif_spec, sep, gif_env = self.gif.partition("@")
            if not sep or not gif_spec or not gif_env:
                raise UsageError(f"--gif {self.gif!r} is invalid: expected POLICY@ENV, e.g. "
                                 "lem3@vicsek/disorder-v0 (or --no-gif)")
        for option, env_id in [("--env", e) for e in envs] + (
                [("--gif", gif_env)] if gif_env else []):
            if env_id not in registry.ENVS:
                raise UsageError(f"{option} {env_id!r} is invalid: not a registered env id "
                                 "(`vicsek envs` lists them)")
            try:
                params, cfg = registry.resolve(env_id, **overrides)
                cfg.resolved(params)
            except ValueError as exc:
                given = " ".join(self.override)
                raise UsageError(f"--override {given!r} is invalid for {env_id}: {exc}") from None
        for spec in self.policy:
            _check_policy(spec, "--policy")
        if gif_spec:
            _check_policy(gif_spec, "--gif")
        check_output_dir("--out", self.out)


def evaluate_config(cfg: EvaluateConfig, log=print) -> dict[str, Any]:
    """The whole evaluation of ``cfg`` (``main``'s result)."""
    return main(list(cfg.policy) or None, list(cfg.env) or None, cfg.seeds, cfg.out,
                parse_overrides(list(cfg.override)), cfg.max_steps, cfg.uncertainty,
                cfg.pairing, None if cfg.no_gif else cfg.gif, not cfg.no_plots, log)


def run(cfg: EvaluateConfig) -> int:
    """``vicsek evaluate`` with ``cfg``: 0 when every requested pair ran; 1, with one line per
    cause on stderr, when some pair could not run (its lemma's preconditions, a policy that
    fails to load) or nothing ran at all."""
    result = evaluate_config(cfg)
    for spec, env_id, why in result["skipped"]:
        print(f"vicsek evaluate: {spec} on {env_id} did not run: {' '.join(why.split())}",
              file=sys.stderr)
    if not result["episodes"]:
        print("vicsek evaluate: nothing ran, no file was written", file=sys.stderr)
        return 1
    return 1 if result["skipped"] else 0


#: ``vicsek evaluate`` (entry point of the ``vicsek`` command).
COMMAND = Command("evaluate", EvaluateConfig, run,
                  help="run baseline / learned policies on env ids: table, CSV, figures, GIF",
                  description=__doc__.split("\n\n")[0])
