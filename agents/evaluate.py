"""``vicsek evaluate``: baseline (and learned) policies on registered env ids, over seeds.

    vicsek evaluate                                    # the default run, prints paths
    vicsek evaluate --policy lem3 --policy zero --env vicsek/disorder-v1 --seeds 5
    vicsek evaluate --policy sb3:runs/<run>/model.zip            # on the env it was trained on
    vicsek evaluate --policy rllib:runs/<run>/checkpoint --policy order
    vicsek evaluate --policy zoo:disorder                         # a policy of agents/zoo

Loading a model file (``sb3:PATH``, ``rllib:DIR``, ``zoo:TASK``) runs pickle, which can execute
arbitrary code: load only files you trust. (Its JSON sidecar and the file's structure are
checked first, without unpickling anything.)

Every option is checked before any episode runs (``EvaluateConfig.validate``): a bad one is
refused with one line naming the flag, the value and what is allowed, exit 2. A pair that
cannot run (its lemma's preconditions fail on the env's parameters) is reported on its own
line and the command exits 1; the pairs that ran are written. Files are staged and then
moved over the old ones, so an earlier evaluation is never replaced by an empty or partial
one, and a result that cannot be moved into ``--out`` stays where the message says.

Learned policies carry their env. A model's sidecar (``PATH.vicsek.json`` beside an SB3 zip,
``DIR/policy.vicsek.json`` in an RLlib checkpoint, ``model.vicsek.json`` of a zoo entry) names
the env id and overrides it was trained with: without ``--env`` the run evaluates on the
learned policies' env ids, and an env id a learned policy was trained on gets its training
overrides (n, eta, max_steps, ...) with ``--override`` KEY=VALUE on top; every policy on that
env runs with the same parameters. When the evaluated env or a value differs from the
trained one, one line ``warning: POLICY was trained with ...; evaluated with ...`` names both
(the observation and action layout, K, egocentric, action_mode, action_scale, delta, ..., is
not compared: the policy always acts with its own; the reward-shaping overrides of training,
``TRAINING_ONLY`` = reward, reward_scope, reward_weight, target_bonus, bound_weight, and the
training's uncertainty modes, are neither replayed nor compared: every policy is scored on the env id's own reward). A plain
SB3 zip without a sidecar is
evaluated only with ``--env`` (its form inferred from its observation space, with a warning
that its training overrides are unknown), and refused otherwise with one line saying why.

Every (policy, env id) pair runs its seeds as one batch through the control engine the env
itself steps (``agents.rollout.policy_engine``: adaptive actions, every agent sends its own
(u_i, delta_i)); copy b starts from the state ``env.reset(seed=seeds[b])`` draws and draws its
uncertainty from that seed's generator, so each episode is exactly the PettingZoo env's with
that seed. All policies on one env id run over the same seeds and the same horizon: the env's
``max_steps``, raised to the largest bound of the lemma policies evaluated on it (so every
controller gets its proven time) and capped by ``--max-steps``. Task aliases get the env's own
target parameters (``eps``, ``alpha``). Pairing "task" (default) runs each task policy on the
ids of its task (the task files' ``baselines``: ``order`` on order ids, ``disorder`` on
disorder ids, ...) and the task-free ones (zero, random, learned) on every id; "all" runs
every pair. A pair whose parameters break the lemma's preconditions is listed as skipped with
the reason; the copies whose start lies outside the lemma's starting set get an order
prelude ("order+NAME", with its longer bound) when one applies.

Success has one definition, the engine's (``ControlledVicsek.reached``, the same in the env's
infos and the training logs): the env task's target set (its task file, 1e-9 tolerance) is
hit at some step t in [0, horizon]. A lemma's own target test (``Policy.in_target``) is not
used. For the baselines on their task's ids, with the task's eps and alpha, it first holds at
the same step as the task's (measured on the default ids, n = 10: order, lem1, lem1_2,
bifurcate_merge, disorder, lem3, lem4, spread, lem3_new, lem4_new, turn, vortex, disconnect,
result_4); they differ where the lemma says more than the task: ``vortex`` turns on past the
task's heading, ``switch`` leaves disorder again, ``result_2`` / ``result_4`` promise a whole
window of disconnected graphs. The table counts the task's set (for disconnect: one
disconnected step) and compares the first hit with the lemma's bound in ``within_bound``.

Table columns (``evaluation.csv`` and the printed table):

    policy, env_id, seeds    the pair and its number of episodes (seeds 0..N-1)
    success                  fraction of episodes reaching the env task's target within the
                             horizon (the engine's ``reached``)
    success_ci_low/_high     its 95 % Wilson score interval
    held                     fraction in the target at the last step (the horizon)
    steps                    mean first step in the target over the successful episodes
                             (the engine's ``first_hit``; NaN if none)
    bound                    the lemma's time bound T ("" for policies without one; the
                             largest when some seeds needed the order prelude)
    within_bound             fraction of episodes reaching the target at a step <= their T
                             ("" without a bound)
    phi_mean                 mean over episodes of the mean order parameter phi over steps
                             1..horizon (the engine's ``phi_sum / t``)
    phi_final                mean over episodes of phi at the last step
    return_per_step          mean over episodes of (sum over steps of the agents' mean
                             reward) / horizon: comparable across policies (same horizon)
    log10_bound              mean over the successful episodes of log10 of Lemma `robust`'s
                             lower bound, at the first hit, on the probability that the
                             uncontrolled noisy model follows the controlled path (the
                             engine's ``log_prob`` / ln 10; 0 for ``zero``: it is the noise)
    horizon                  the episode length of every policy on this env id

``episodes.csv`` has one row per episode (policy, runner: the policy that ran, e.g. the
``order+NAME`` prelude, env_id, seed, horizon, bound, hit, within_bound, held, phi_mean,
phi_final, return, return_per_step, log10_bound, log10_end, note), ``evaluation.csv`` a
``note`` column too.

Other outputs in ``--out`` (default runs/evaluate): ``<env>.png`` per env id (e.g.
``disorder-v1.png``: every policy on the same axes, the task's own quantity from its task file
and phi(t), mean over seeds with a band, the target line, the lemma's bound, a zoom where the
action is; ``agents.figures``), ``summary.png`` (success rate with its 95 % interval and the
steps to the target against the bound, every pair) and ``episode.gif``: seed 0 of the first
evaluated (policy, env) pair, filmed during its evaluated episode (``--gif POLICY@ENV`` picks
another pair; ``--gif-all`` writes ``episode__<policy>__<env>.gif`` for every pair; also .mp4
when ffmpeg is on PATH). A progress bar over the pairs shows on a terminal.
"""

from __future__ import annotations

import csv
import inspect
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tyro.conf import FlagCreatePairsOff, UseAppendAction

import agents
from agents import load_policy, policy_meta
from agents.base import Policy
from agents.figures import file_stem, plot_env, plot_policy, plot_summary
from agents.rollout import UNCERTAINTIES, drive, policy_engine
from vicsek_env import registry
from vicsek_env.cli import Command, UsageError, check_output_dir, flag
from vicsek_env.control.engine import ControlledVicsek
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.science.checkpoint import publish, staging_dir
from vicsek_env.tasks import TASKS

__all__ = ["EpisodeResult", "run_episodes", "run_episode", "evaluate", "summarise",
           "write_csv", "plot_policy", "plot_env", "plot_summary", "save_gif", "progress",
           "EvaluateConfig", "COMMAND", "run", "evaluate_config", "main", "DEFAULT_POLICIES",
           "DEFAULT_ENVS", "TASK_OF", "UNCERTAINTY_CHOICES", "COLUMNS", "EPISODE_COLUMNS",
           "wilson_interval", "horizon_of", "plan_evaluation", "format_table"]

#: Each task's own controller, then the two task-free references.
DEFAULT_POLICIES = (*(t.baseline for t in TASKS.values() if t.baseline), "zero", "random")
#: The ids the task files mark for the default evaluation.
DEFAULT_ENVS = tuple(i for i, e in registry.ENVS.items() if e.evaluate)
#: The env task each policy name is a baseline for, from the task files (names not listed run
#: on every id).
TASK_OF = {name: t.name for t in TASKS.values() for name in t.baselines}
UNCERTAINTY_CHOICES = UNCERTAINTIES
#: The 97.5 % quantile of the standard normal: the 95 % two-sided interval.
Z95 = 1.959963984540054
LN10 = math.log(10.0)
#: Override keys a learned policy carries itself (its observation and action layout): not
#: compared with the evaluated env's.
POLICY_SIDE = ("K", "egocentric", "obs_position", "obs_time", "action_mode", "action_scale",
               "delta", "delta_min", "observation")
#: Training overrides that only shape the training reward (the presets' shaping) or its
#: uncertainty (evaluate has its own ``--uncertainty``): not replayed and not compared, so
#: every policy on an env id is scored on that id's own reward (they change neither the
#: dynamics nor the target, so success is the same either way).
TRAINING_ONLY = ("reward", "reward_scope", "reward_weight", "target_bonus", "bound_weight",
                 "uncertainty")


@dataclass
class EpisodeResult:
    """One episode. phi, d_theta, quantity: (steps + 1,) from the engine's measures; ``steps``
    is the horizon; ``hit`` the engine's first_hit (None: never reached)."""

    policy: str
    env_id: str
    seed: int
    steps: int
    bound: int | None
    hit: int | None
    held: bool
    ret: float
    log_p_hit: float
    log_p_end: float
    phi_mean: float
    phi: np.ndarray = field(repr=False)
    d_theta: np.ndarray = field(repr=False)
    note: str = ""
    #: the env task's plotted quantity (``Task.plot``) per step, (steps + 1,); unwrapped
    #: along time when it is an angle.
    quantity: np.ndarray | None = field(default=None, repr=False)
    #: its window version (``Plotted.window``: e.g. joint connectivity), or None.
    joint: np.ndarray | None = field(default=None, repr=False)
    #: the policy that ran (``order+NAME`` with a prelude; else ``policy``).
    runner: str = ""

    @property
    def within_bound(self) -> bool | None:
        """Reached at a step <= the bound (None without a bound)."""
        if self.bound is None:
            return None
        return self.hit is not None and self.hit <= self.bound


def _loader_kwargs(spec: str, env_id: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """For a learned spec whose loader takes them: the env it is evaluated on (a model
    without a sidecar builds its metadata from it)."""
    if ":" not in spec:
        return {}
    loader = agents.POLICY_LOADERS.get(spec.split(":", 1)[0])
    if loader is None:
        return {}
    try:
        params = inspect.signature(loader).parameters
    except (TypeError, ValueError):
        return {}
    takes_all = any(p.kind is p.VAR_KEYWORD for p in params.values())
    if "env_id" in params or takes_all:
        return {"env_id": env_id, "overrides": dict(overrides)}
    return {}


def _load(spec: str, env_id: str, params, cfg, overrides) -> Policy:
    if ":" in spec:
        return load_policy(spec, **_loader_kwargs(spec, env_id, overrides))
    return load_policy(spec, **agents.target_kwargs(spec, cfg))


@dataclass
class _Group:
    """The copies (indices into the seeds) one policy runs."""

    idx: np.ndarray
    runner: str
    policy: Policy
    bound: int | None
    note: str = ""


@dataclass
class _Pair:
    """One (policy, env id) pair ready to run: its params, config and groups of seeds."""

    spec: str
    env_id: str
    overrides: dict[str, Any]
    params: Any
    cfg: Any
    seeds: list[int]
    groups: list[_Group]

    @property
    def bound(self) -> int | None:
        bounds = [g.bound for g in self.groups if g.bound is not None]
        return max(bounds) if bounds else None


def _starts(params, cfg, seeds: list[int]) -> tuple[VicsekState, list[np.random.Generator]]:
    """The starts of ``env.reset(seed=s)`` for each seed, and the generators after drawing
    them (each episode then draws its uncertainty from its own)."""
    drawer = ControlledVicsek(params, cfg.replace(uncertainty="uniform"), batch=1,
                              observe=False)
    rngs = [np.random.default_rng(s) for s in seeds]
    drawn = [drawer.draw_states(g, 1) for g in rngs]
    starts = VicsekState(*(np.concatenate([getattr(d, f) for d in drawn])
                           for f in ("positions", "headings", "radii")))
    return starts, rngs


def _take(state: VicsekState, idx: np.ndarray) -> VicsekState:
    return VicsekState(state.positions[idx], state.headings[idx], state.radii[idx], 0)


def _plan_pair(spec: str, env_id: str, seeds, overrides: dict[str, Any] | None) -> _Pair:
    """Load and check ``spec`` on ``env_id`` (ValueError: it cannot run there) and split the
    seeds: those starting in its starting set, and the rest with an order prelude."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds is empty: give at least one seed")
    overrides = dict(overrides or {})
    params, cfg = registry.resolve(env_id, **overrides)
    cfg = cfg.resolved(params)
    pol = _load(spec, env_id, params, cfg, overrides)
    pol.check(params)  # raises ValueError: skipped
    starts, _ = _starts(params, cfg, seeds)
    inside = np.asarray(pol.in_start(params, starts), bool)
    groups = [_Group(np.flatnonzero(inside), spec, pol, pol.bound(params))]
    if not inside.all():
        if ":" in spec:
            raise ValueError(f"{spec}: seeds {[seeds[b] for b in np.flatnonzero(~inside)]} "
                             "start outside its starting set")
        pre = f"order+{spec}"
        pol2 = load_policy(pre, **agents.target_kwargs(pre, cfg))
        pol2.check(params)
        groups.append(_Group(np.flatnonzero(~inside), pre, pol2, pol2.bound(params),
                             "start outside the starting set: order prelude"))
    groups = [g for g in groups if g.idx.size]
    return _Pair(spec, env_id, overrides, params, cfg, seeds, groups)


def horizon_of(env_max_steps: int, bounds, max_steps: int) -> int:
    """The common episode length on one env: its ``max_steps`` raised to the largest lemma
    bound among ``bounds`` (None entries ignored), capped by ``max_steps``."""
    longest = max([int(env_max_steps), *(int(b) for b in bounds if b is not None)])
    return max(1, min(longest, int(max_steps)))


def _run_batch(pair: _Pair, g: _Group, seeds: list[int], starts: VicsekState,
               rngs: list[np.random.Generator], steps: int, uncertainty: str,
               frames: list | None, frame_every: int,
               render_options: dict | None = None) -> list[EpisodeResult]:
    params, cfg, pol = pair.params, pair.cfg, g.policy
    B = len(seeds)
    engine = policy_engine(pol, params, B, uncertainty, config=cfg, observe=True,
                           max_steps=steps)
    engine.set_state(starts)
    log_p_hit = np.where(engine.reached, 0.0, math.nan)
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

        renderer = EngineRenderer(params, label=f"{pair.spec} on {pair.env_id}",
                                  gauge=(plot, cfg), **(render_options or {}))
        frames.append(renderer.draw(engine))

    def on_step(t: int, u, delta, r) -> None:
        phi[t + 1], dth[t + 1] = r.phi, r.d_theta
        qty[t + 1] = plot.value(engine.snapshot)
        if joint_of is not None:
            joint[t + 1] = joint_of(engine.snapshot)
        ret[:] += r.rewards.mean(axis=1)
        new = r.reached & (r.first_hit == t + 1)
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
    note = g.note
    if g.bound is not None and g.bound > steps:
        note = (note + "; " if note else "") + f"bound {g.bound} > horizon {steps}: cut"
    first = engine.first_hit
    phi_mean = engine.phi_sum / max(steps, 1)
    return [EpisodeResult(pair.spec, pair.env_id, seeds[b], steps, g.bound,
                          int(first[b]) if engine.reached[b] else None, bool(engine.hit[b]),
                          float(ret[b]), float(log_p_hit[b]), float(engine.log_prob[b]),
                          float(phi_mean[b]), phi[:, b].copy(), dth[:, b].copy(), note,
                          qty[:, b].copy(), None if joint is None else joint[:, b].copy(),
                          g.runner) for b in range(B)]


def _run_pair(pair: _Pair, horizon: int, uncertainty: str = "uniform",
              frames: list | None = None, frame_every: int = 1,
              render_options: dict | None = None) -> list[EpisodeResult]:
    starts, rngs = _starts(pair.params, pair.cfg, pair.seeds)
    results: dict[int, EpisodeResult] = {}
    for g in pair.groups:
        idx = g.idx
        film = frames if (frames is not None and 0 in idx) else None
        if film is not None:  # the filmed seed first
            idx = np.concatenate(([0], idx[idx != 0]))
        eps = _run_batch(pair, g, [pair.seeds[b] for b in idx], _take(starts, idx),
                         [rngs[b] for b in idx], horizon, uncertainty, film, frame_every,
                         render_options)
        results.update(zip(idx.tolist(), eps))
    return [results[b] for b in range(len(pair.seeds))]


def run_episodes(spec: str, env_id: str, seeds, overrides: dict[str, Any] | None = None,
                 max_steps: int = 5000, uncertainty: str = "uniform",
                 frames: list | None = None, frame_every: int = 1,
                 render_options: dict | None = None,
                 horizon: int | None = None) -> list[EpisodeResult]:
    """The episodes of policy ``spec`` on ``env_id``, one per seed, as one batch through the
    engine (see the module doc), ``horizon`` steps each (default: the env's max_steps raised
    to this policy's bound, capped by ``max_steps``; ``evaluate`` gives every policy on an
    env the same). ``frames``: append rgb_array frames of the first seed's episode (every
    ``frame_every`` steps) for a GIF, titled with the policy and the env and with the task's
    gauge; ``render_options``: more ``Renderer`` options (circle_agent, ...)."""
    pair = _plan_pair(spec, env_id, seeds, overrides)
    if horizon is None:
        horizon = horizon_of(pair.cfg.max_steps, [pair.bound], max_steps)
    return _run_pair(pair, int(horizon), uncertainty, frames, frame_every, render_options)


def run_episode(spec: str, env_id: str, seed: int, overrides: dict[str, Any] | None = None,
                max_steps: int = 5000, uncertainty: str = "uniform",
                frames: list | None = None, frame_every: int = 1,
                render_options: dict | None = None,
                horizon: int | None = None) -> EpisodeResult:
    """One episode of policy ``spec`` on ``env_id`` with ``seed`` (``run_episodes``)."""
    return run_episodes(spec, env_id, [seed], overrides, max_steps, uncertainty, frames,
                        frame_every, render_options, horizon)[0]


def _env_task(env_id: str) -> str:
    return registry.ENVS[env_id].task if env_id in registry.ENVS else "?"


def _pairs(policies, env_ids, pairing: str) -> list[tuple[str, str]]:
    """The (policy, env id) pairs of a run, env by env."""
    if pairing not in ("task", "all"):
        raise ValueError(f"pairing = {pairing!r} is invalid: must be 'task' or 'all'")
    out = []
    for env_id in env_ids:
        for spec in policies:
            task = TASK_OF.get(spec.split("+")[-1]) if ":" not in spec else None
            if not (pairing == "task" and task is not None and _env_task(env_id) != task):
                out.append((spec, env_id))
    return out


def evaluate(policies, env_ids, seeds, overrides=None, max_steps: int = 5000,
             uncertainty: str = "uniform", pairing: str = "task", log=print, *,
             env_overrides: dict[str, dict] | None = None,
             film: Callable[[str, str], bool] | None = None,
             on_film: Callable[[str, str, list], None] | None = None,
             max_frames: int = 120, render_options: dict | None = None):
    """Run every (policy, env, seed) episode; returns (episodes, skipped) where skipped is a
    list of (policy, env_id, reason). Env by env: every paired policy is loaded and checked,
    then all run over the same ``seeds`` and the same horizon (``horizon_of``).
    ``env_overrides``: per env id its overrides (default ``overrides`` for every id; see
    ``plan_evaluation``). ``film(policy, env_id)``: whether to film seed 0 of that pair (asked
    when it is about to run); ``on_film(policy, env_id, frames)`` receives the frames (about
    ``max_frames``)."""
    pairs = _pairs(policies, env_ids, pairing)
    episodes, skipped = [], []
    with progress(None, total=len(pairs), desc="evaluate", unit="pair") as bar:
        emit = bar.write if (log is print and not bar.disable) else log
        for env_id in dict.fromkeys(e for _, e in pairs):
            ov = dict((env_overrides or {}).get(env_id, overrides or {}))
            ready = []
            for spec in [s for s, e in pairs if e == env_id]:
                try:
                    ready.append(_plan_pair(spec, env_id, seeds, ov))
                except ValueError as e:
                    skipped.append((spec, env_id, str(e)))
                    emit(f"  skip {spec} on {env_id}: {str(e)[:120]}")
                    bar.update(1)
            if not ready:
                continue
            horizon = horizon_of(ready[0].cfg.max_steps, [p.bound for p in ready], max_steps)
            for pair in ready:
                bar.set_postfix_str(f"{pair.spec} on {env_id}", refresh=False)
                t0 = time.time()
                frames = [] if (film is not None and film(pair.spec, env_id)) else None
                try:
                    eps = _run_pair(pair, horizon, uncertainty, frames,
                                    max(1, math.ceil(horizon / max_frames)),
                                    render_options)
                except ValueError as e:
                    skipped.append((pair.spec, env_id, str(e)))
                    emit(f"  skip {pair.spec} on {env_id}: {str(e)[:120]}")
                    bar.update(1)
                    continue
                episodes.extend(eps)
                if frames and on_film is not None:
                    on_film(pair.spec, env_id, frames)
                emit(f"  {pair.spec:>12} on {env_id:<28} {len(eps)} seeds, {horizon} steps "
                     f"({time.time() - t0:.1f} s)")
                bar.update(1)
    return episodes, skipped


def progress(items, **kw):
    """A tqdm bar over ``items`` (or ``total=`` steps with ``items`` None) on stderr, quiet
    when stderr is not a terminal."""
    from tqdm import tqdm

    return tqdm(items, disable=not sys.stderr.isatty(), file=sys.stderr, leave=False, **kw)


COLUMNS = ("policy", "env_id", "seeds", "success", "success_ci_low", "success_ci_high", "held",
           "steps", "bound", "within_bound", "phi_mean", "phi_final", "return_per_step",
           "log10_bound", "horizon", "note")
EPISODE_COLUMNS = ("policy", "runner", "env_id", "seed", "horizon", "bound", "hit",
                   "within_bound", "held", "phi_mean", "phi_final", "return", "return_per_step",
                   "log10_bound", "log10_end", "note")


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate k / n (95 % with the default z)."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # the ends are exact at k = 0 and k = n (no rounding residue)
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def summarise(episodes: list[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (policy, env id): the table's columns (module doc)."""
    rows = []
    keys = list(dict.fromkeys((e.policy, e.env_id) for e in episodes))
    for key in keys:
        eps = [e for e in episodes if (e.policy, e.env_id) == key]
        hits = [e.hit for e in eps if e.hit is not None]
        bounds = [e.bound for e in eps if e.bound is not None]
        lo, hi = wilson_interval(len(hits), len(eps))
        logs = [e.log_p_hit / LN10 for e in eps if e.hit is not None]
        rows.append({
            "policy": key[0], "env_id": key[1], "seeds": len(eps),
            "success": len(hits) / len(eps),
            "success_ci_low": lo, "success_ci_high": hi,
            "held": float(np.mean([e.held for e in eps])),
            "steps": float(np.mean(hits)) if hits else math.nan,
            "bound": max(bounds) if bounds else "",
            "within_bound": float(np.mean([bool(e.within_bound) for e in eps])) if bounds
            else "",
            "phi_mean": float(np.mean([e.phi_mean for e in eps])),
            "phi_final": float(np.mean([e.phi[-1] for e in eps])),
            "return_per_step": float(np.mean([e.ret / max(e.steps, 1) for e in eps])),
            "log10_bound": float(np.mean(logs)) if logs else math.nan,
            "horizon": max(e.steps for e in eps),
            "note": "; ".join(dict.fromkeys(e.note for e in eps if e.note)),
        })
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    cols = [c for c in COLUMNS if c != "note"]
    cells = [[fmt(r.get(c, "")) for c in cols] for r in rows]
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


def _episode_rows(episodes: list[EpisodeResult]) -> list[dict[str, Any]]:
    def blank(v):
        return "" if v is None else v

    return [{"policy": e.policy, "runner": e.runner or e.policy, "env_id": e.env_id,
             "seed": e.seed, "horizon": e.steps, "bound": blank(e.bound), "hit": blank(e.hit),
             "within_bound": blank(e.within_bound), "held": e.held, "phi_mean": e.phi_mean,
             "phi_final": float(e.phi[-1]), "return": e.ret,
             "return_per_step": e.ret / max(e.steps, 1), "log10_bound": e.log_p_hit / LN10,
             "log10_end": e.log_p_end / LN10, "note": e.note} for e in episodes]


# ---- learned policies: their env and overrides ------------------------------------------

_MISSING = object()


def _value(key: str, params, cfg) -> Any:
    """The value an override ``key`` sets, read back from (params, config)."""
    if key == "eta":
        return params.eta
    if key == "max_cycles":
        return cfg.max_steps
    for obj in (params, cfg):
        if hasattr(obj, key):
            return getattr(obj, key)
    return _MISSING


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and \
            not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    try:
        return bool(a == b)
    except Exception:  # arrays and the like
        return False


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _differences(meta: dict, env_id: str, overrides: dict[str, Any]
                 ) -> list[tuple[str, Any, Any]]:
    """(what, trained value, evaluated value) for the env id and every training override
    (besides the policy's own layout, ``POLICY_SIDE``) that differ."""
    from agents.sb3_policy import train_config
    from vicsek_env.core.params import VicsekParams

    out: list[tuple[str, Any, Any]] = []
    trained_env = meta.get("env_id")
    if trained_env is not None and trained_env != env_id:
        out.append(("env", trained_env, env_id))
    try:
        tp = VicsekParams.from_dict(meta["params"])
        tc = train_config(meta["config"])
        ep, ec = registry.resolve(env_id, **overrides)
    except (KeyError, TypeError, ValueError):
        return out
    for key in meta.get("overrides") or {}:
        if key in POLICY_SIDE or key in TRAINING_ONLY:
            continue
        a, b = _value(key, tp, tc), _value(key, ep, ec)
        if a is not _MISSING and b is not _MISSING and not _same(a, b):
            out.append((key, a, b))
    return out


def plan_evaluation(policies, envs=None, overrides: dict[str, Any] | None = None
                    ) -> tuple[list[str], dict[str, dict[str, Any]], list[str]]:
    """(env ids, overrides per env id, warning lines) of a run (module doc): ``envs`` or the
    learned policies' training env ids (else ``DEFAULT_ENVS``); per env id the training
    overrides of the first learned policy trained on it, then ``overrides`` on top; one
    warning per learned policy and env id whose evaluated env or values differ from the
    trained ones, or whose training env is unknown (no sidecar). Reward-shaping overrides
    (``TRAINING_ONLY``) are dropped: every policy is scored on the env id's own reward. Reads sidecars only (no
    unpickling); ValueError from a bad one."""
    policies = list(policies)
    user = dict(overrides or {})
    metas: dict[str, dict | None] = {}
    has_meta: dict[str, bool] = {}
    for spec in policies:
        if ":" in spec and spec not in metas:
            metas[spec] = policy_meta(spec)
            has_meta[spec] = spec.split(":", 1)[0] in agents.POLICY_META
    if envs:
        env_ids = list(dict.fromkeys(envs))
    else:
        env_ids = list(dict.fromkeys(m["env_id"] for m in metas.values()
                                     if m and isinstance(m.get("env_id"), str)))
        env_ids = env_ids or list(DEFAULT_ENVS)
    env_overrides: dict[str, dict[str, Any]] = {}
    for env_id in env_ids:
        base = next(({k: v for k, v in (m.get("overrides") or {}).items()
                      if k not in TRAINING_ONLY}
                     for m in metas.values() if m and m.get("env_id") == env_id), {})
        env_overrides[env_id] = {**base, **user}
    warnings: list[str] = []
    for spec, m in metas.items():
        for env_id in env_ids:
            ov = env_overrides[env_id]
            if m is None:
                if has_meta[spec]:
                    given = ", ".join(f"{k}={_fmt(v)}" for k, v in ov.items()) or "its defaults"
                    warnings.append(f"warning: {spec} has no sidecar: the env and overrides it "
                                    f"was trained with are unknown; evaluated on {env_id} with "
                                    f"{given}, its form inferred from its observation space")
                continue
            diff = _differences(m, env_id, ov)
            if diff:
                a = ", ".join(f"{k} {_fmt(x)}" for k, x, _ in diff)
                b = ", ".join(f"{k} {_fmt(y)}" for k, _, y in diff)
                warnings.append(f"warning: {spec} was trained with {a}; evaluated with {b}")
    return env_ids, env_overrides, warnings


# ---- GIFs ----------------------------------------------------------------------------------

def _write_gif(frames: list, path: Path, mp4: bool, hold: int = 15, log=None) -> list[Path]:
    """``frames`` as a GIF at ``path`` (the last one held ``hold`` more), and an MP4 beside
    it when ``mp4`` and ffmpeg is on PATH. Returns the files written."""
    from vicsek_env.envs.render import save_episode

    frames = [np.asarray(f)[..., :3] for f in frames]
    frames += [frames[-1]] * hold
    path = Path(path)
    save_episode(frames, path, fps=10)
    out = [path]
    if mp4:
        if shutil.which("ffmpeg"):
            save_episode(frames, path.with_suffix(".mp4"), fps=10)
            out.append(path.with_suffix(".mp4"))
        elif log is not None:
            log("  no MP4: no ffmpeg executable on PATH (the GIF is written)")
    return out


def gif_name(spec: str, env_id: str) -> str:
    """The ``--gif-all`` file of a pair: episode__<policy>__<env>.gif."""
    return f"episode__{file_stem(spec)}__{file_stem(env_id)}.gif"


RENDER = {"circle_agent": 0, "size": (480, 480)}


def save_gif(spec: str, env_id: str, seed: int, path: Path, overrides=None,
             max_steps: int = 5000, uncertainty: str = "uniform", max_frames: int = 120,
             mp4: bool = False, hold: int = 15, circle_agent: int | None = 0,
             size: tuple[int, int] = (480, 480), log=None,
             horizon: int | None = None) -> Path:
    """One controlled episode as a GIF (about ``max_frames`` frames, the last one held for
    ``hold`` more): titled with the policy, the env, t and phi, arrows coloured by heading
    with a colour-wheel key, ``circle_agent``'s radius circle and a gauge of the task's
    plotted quantity against its target. ``horizon``: as ``run_episodes``. ``mp4``: the same
    episode as ``path`` with the suffix .mp4 too, when an ffmpeg executable is on PATH
    (``log`` says so when it is not). Returns the GIF's path."""
    pair = _plan_pair(spec, env_id, [seed], overrides)
    if horizon is None:
        horizon = horizon_of(pair.cfg.max_steps, [pair.bound], max_steps)
    frames: list = []
    _run_pair(pair, int(horizon), uncertainty, frames, max(1, math.ceil(horizon / max_frames)),
              {"circle_agent": circle_agent, "size": size})
    return _write_gif(frames, Path(path), mp4, hold, log)[0]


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


def main(policies=None, envs=None, seeds: int = 3, out: str = "runs/evaluate",
         overrides: dict | None = None, max_steps: int = 5000, uncertainty: str = "uniform",
         pairing: str = "task", gif: str | None = "", plots: bool = True, log=print,
         gif_all: bool = False) -> dict[str, Any]:
    """The whole evaluation; returns {"rows", "skipped", "files", "episodes", "warnings",
    "env_overrides", "gif_pairs"} (gif_pairs: the (policy, env id) pairs filmed).

    ``gif``: "" films seed 0 of the first evaluated pair as ``episode.gif``, "POLICY@ENV"
    that pair (run on its own when it is not among the evaluated ones), None none;
    ``gif_all``: one ``episode__<policy>__<env>.gif`` per pair instead. Files are written into
    a staging folder and then moved over the old ones, so an earlier ``evaluation.csv`` is
    replaced only by a complete new one, and never by an empty table: when no pair ran,
    nothing is written. Loading a model file (``sb3:PATH``, ``rllib:DIR``, ``zoo:TASK``) runs
    pickle: load only files you trust."""
    t0 = time.time()
    policies = list(policies or DEFAULT_POLICIES)
    env_ids, env_ov, warnings = plan_evaluation(policies, envs, overrides)
    seed_list = list(range(seeds))
    outdir = Path(out)
    log(f"vicsek evaluate: {len(policies)} policies x {len(env_ids)} ids x {seeds} seeds "
        f"(pairing {pairing}, uncertainty {uncertainty})")
    for w in warnings:
        log(w)
    stage = staging_dir(outdir, "evaluate")
    gifs: list[Path] = []
    filmed: list[tuple[str, str]] = []
    want = None
    if gif and not gif_all:
        g_spec, _, g_env = gif.partition("@")
        want = (g_spec, g_env)

    def film(spec: str, env_id: str) -> bool:
        if gif_all:
            return True
        if gif is None or filmed:
            return False
        return want is None or want == (spec, env_id)

    def on_film(spec: str, env_id: str, frames: list) -> None:
        name = gif_name(spec, env_id) if gif_all else "episode.gif"
        filmed.append((spec, env_id))
        try:
            gifs.extend(_write_gif(frames, stage / name, mp4=True, log=log))
        except (OSError, ValueError) as e:
            log(f"  no GIF of {spec} on {env_id}: {e}")

    try:
        episodes, skipped = evaluate(policies, env_ids, seed_list, overrides, max_steps,
                                     uncertainty, pairing, log, env_overrides=env_ov,
                                     film=film if (gif is not None or gif_all) else None,
                                     on_film=on_film, render_options=dict(RENDER))
        rows = summarise(episodes)
        files: list[Path] = []
        if episodes:
            staged = [write_csv(rows, stage / "evaluation.csv"),
                      write_csv(_episode_rows(episodes), stage / "episodes.csv",
                                EPISODE_COLUMNS)]
            if plots:
                ran = list(dict.fromkeys(e.env_id for e in episodes))
                for env_id in progress(ran, desc="figures", unit="env"):
                    staged.append(plot_env(env_id, episodes,
                                           stage / f"{file_stem(env_id)}.png", env_ov[env_id]))
                staged.append(plot_summary(rows, stage / "summary.png", episodes))
            if want is not None and not filmed:
                # the chosen pair was not among the evaluated ones: run it on its own
                g_ov = plan_evaluation([want[0]], [want[1]], overrides)[1][want[1]]
                try:
                    path = save_gif(want[0], want[1], 0, stage / "episode.gif", g_ov,
                                    max_steps, uncertainty, mp4=True, log=log)
                    gifs += [p for p in (path, path.with_suffix(".mp4")) if p.exists()]
                    filmed.append(want)
                except ValueError as e:
                    log(f"  no GIF: {e}")
            staged += gifs
            files = publish(staged, stage, outdir, log, "vicsek evaluate")
        else:
            shutil.rmtree(stage, ignore_errors=True)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)  # nothing half-made stays behind
        raise
    log("")
    log(format_table(rows) if rows else "nothing ran: no file was written")
    for spec, env_id, why in skipped:
        log(f"skipped {spec} on {env_id}: {why[:160]}")
    log("")
    log(f"files ({time.time() - t0:.1f} s):")
    for f in files:
        log(f"  {f}")
    return {"rows": rows, "skipped": skipped, "files": files, "episodes": episodes,
            "warnings": warnings, "env_overrides": env_ov, "gif_pairs": filmed}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _check_policy(spec: str, option: str, env_given: bool = True) -> None:
    """Refuse (UsageError) a policy spec that cannot be built; a saved model is checked
    without unpickling it (sidecar, then the file's structure: ``agents.check_policy``)."""
    try:
        agents.check_policy(spec, env_given)
    except ValueError as exc:
        raise UsageError(f"{option} {spec!r} is invalid: {_one_line(exc)}") from None


def check_env_id(option: str, env_id: str) -> None:
    """UsageError (naming ``option``) unless ``env_id`` is registered (``vicsek envs``)."""
    if env_id in registry.RETIRED:
        raise UsageError(f"{option} {env_id!r} is invalid: {_one_line(registry.RETIRED[env_id])}")
    if env_id not in registry.ENVS:
        raise UsageError(f"{option} {env_id!r} is invalid: not a registered env id "
                         "(`vicsek envs` lists them)")


@dataclass
class EvaluateConfig:
    """Options of ``vicsek evaluate`` (and ``scripts/evaluate_baselines.py``)."""

    policy: UseAppendAction[tuple[str, ...]] = ()
    """a policy: an agents.make name, a chain 'a+b', or 'prefix:PATH' for a registered loader (sb3:PATH, rllib:CHECKPOINT_DIR, zoo:TASK; loading a model file runs pickle: trusted files only); none given: every task's own controller, then zero and random"""
    env: UseAppendAction[tuple[str, ...]] = ()
    """a registered env id (`vicsek envs` lists them); none given: the env ids the learned policies were trained on (their sidecars), else the ids the task files mark for evaluation"""
    seeds: int = 3
    """episodes per pair, seeds 0..N-1 (the same for every policy)"""
    out: str = "runs/evaluate"
    """output directory"""
    override: UseAppendAction[tuple[str, ...]] = ()
    """an env override KEY=VALUE, e.g. n=20, eta=0.4, v=0.05 (on top of a learned policy's training overrides on its own env id)"""
    max_steps: int = 5000
    """cap on the horizon (the env's max_steps raised to the largest lemma bound on it)"""
    uncertainty: Literal[UNCERTAINTIES] = "uniform"
    """the engine's b: uniform, zero, plus, minus, extreme (+-delta), noise, or adversary (each step the sign against the policy's goal; a residual learned policy: the side its controller fights)"""
    pairing: Literal["task", "all"] = "task"
    """task: each task policy on the ids of its task; all: every pair"""
    gif: str = ""
    """the pair filmed as episode.gif (and episode.mp4 with ffmpeg), POLICY@ENV, seed 0; empty: the first evaluated pair"""
    gif_all: FlagCreatePairsOff[bool] = False
    """film every pair: episode__<policy>__<env>.gif each"""
    no_gif: FlagCreatePairsOff[bool] = False
    """do not write any GIF"""
    no_plots: FlagCreatePairsOff[bool] = False
    """do not write the PNGs (one per env id, summary.png)"""

    def validate(self) -> None:
        """Every option checked before any episode runs (``vicsek_env.cli``'s hook)."""
        for name in ("seeds", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"{flag(name)} {value!r} is invalid: must be an integer >= 1")
        overrides = parse_overrides(list(self.override))
        if self.no_gif and (self.gif or self.gif_all):
            given = f"--gif {self.gif!r}" if self.gif else "--gif-all"
            raise UsageError(f"{given} does not apply with --no-gif (which writes no GIF)")
        gif_spec, gif_env = None, None
        if not self.no_gif and not self.gif_all and self.gif:
            gif_spec, sep, gif_env = self.gif.partition("@")
            if not sep or not gif_spec or not gif_env:
                raise UsageError(f"--gif {self.gif!r} is invalid: expected POLICY@ENV, e.g. "
                                 "lem3@vicsek/disorder-v1 (or leave it out: the first pair)")
        for env_id in self.env:
            check_env_id("--env", env_id)
        if gif_env:
            check_env_id("--gif", gif_env)
        for spec in self.policy:
            _check_policy(spec, "--policy", env_given=bool(self.env))
        if gif_spec:
            _check_policy(gif_spec, "--gif", env_given=True)
        policies = list(self.policy) or list(DEFAULT_POLICIES)
        try:
            env_ids, env_ov, _ = plan_evaluation(policies, list(self.env) or None, overrides)
        except ValueError as exc:
            raise UsageError(f"--policy is invalid: {_one_line(exc)}") from None
        if not self.env:
            for env_id in env_ids:
                if env_id in registry.ENVS:
                    continue
                learned = next((s for s in self.policy if ":" in s and
                                (policy_meta(s) or {}).get("env_id") == env_id), "?")
                why = registry.RETIRED.get(env_id, "not a registered env id")
                raise UsageError(f"--policy {learned!r} is invalid: it was trained on "
                                 f"{env_id!r}: {_one_line(why)}; give --env")
        for env_id in env_ids + ([gif_env] if gif_env else []):
            try:
                params, cfg = registry.resolve(env_id, **overrides)
                cfg.resolved(params)
            except ValueError as exc:
                given = " ".join(self.override)
                raise UsageError(f"--override {given!r} is invalid for {env_id}: "
                                 f"{_one_line(exc)}") from None
            if env_id in env_ov and env_ov[env_id] != overrides:
                try:
                    params, cfg = registry.resolve(env_id, **env_ov[env_id])
                    cfg.resolved(params)
                except ValueError as exc:
                    raise UsageError(f"--policy is invalid: its training overrides "
                                     f"{env_ov[env_id]} do not build {env_id}: "
                                     f"{_one_line(exc)}") from None
        check_output_dir("--out", self.out)


def evaluate_config(cfg: EvaluateConfig, log=print) -> dict[str, Any]:
    """The whole evaluation of ``cfg`` (``main``'s result)."""
    return main(list(cfg.policy) or None, list(cfg.env) or None, cfg.seeds, cfg.out,
                parse_overrides(list(cfg.override)), cfg.max_steps, cfg.uncertainty,
                cfg.pairing, None if cfg.no_gif else cfg.gif, not cfg.no_plots, log,
                gif_all=cfg.gif_all and not cfg.no_gif)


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
