"""``vicsek evaluate``: baseline (and learned) policies on registered env ids, over seeds.

    vicsek evaluate                                    # the default run (< 2 min), prints paths
    vicsek evaluate --policy lem3 --policy zero --env vicsek/disorder-v0 --seeds 5
    vicsek evaluate --policy sb3:runs/<run>/model.zip --env vicsek/order-II-v0

For every (policy, env id, seed) one episode on the PettingZoo env (``vicsek_env.registry``),
in the env's ``action_mode="adaptive"`` so every agent sends its own (u_i, delta_i)
(``EnvAdapter``). A lemma policy runs for its time bound T (capped by ``--max-steps``), a
policy without a bound (zero, random, learned) for the env's ``max_steps``. Task aliases get
the env's own target parameters (``eps``, ``alpha``). Pairing "task" (default) runs each task
policy on the ids of its task (``order`` on order ids, ``disorder`` on disorder ids, ...) and
the task-free ones (zero, random, learned) on every id; "all" runs every pair. A pair whose
parameters break the lemma's preconditions is listed as skipped with the reason; a start
outside the lemma's starting set gets an order prelude ("order+NAME") when one applies.

Outputs in ``--out`` (default runs/evaluate): ``evaluation.csv`` (the table), ``episodes.csv``
(one row per episode), ``<policy>.png`` (phi(t) and d_theta(t), one line per id and seed) and
``episode.gif`` (one controlled episode, by default lem3 splitting a flock on
vicsek/disorder-v0).

Table columns: success (fraction of seeds whose lemma target set, or for policies without a
lemma the env's task target, is reached within the bound / episode), steps (mean first step
in that target; NaN if never), bound (the lemma's T), env_target (fraction reaching the env
task's own target set), return (mean episode return: the sum over steps of the agents' mean
reward), log_p (mean of the env's ``log_path_prob`` info at the first step in the target:
log of Lemma `robust`'s lower bound on the probability that the uncontrolled noisy model
follows the controlled path that far; NaN if never).
"""

from __future__ import annotations

import argparse
import csv
import inspect
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import load_policy, make
from agents.base import Policy
from vicsek_env.core.dynamics import VicsekState, aligned_headings

__all__ = ["EnvAdapter", "EpisodeResult", "run_episode", "evaluate", "summarise", "write_csv",
           "plot_policy", "save_gif", "register_cli", "main", "DEFAULT_POLICIES", "DEFAULT_ENVS",
           "TASK_OF", "UNCERTAINTY_CHOICES"]

DEFAULT_POLICIES = ("order", "disorder", "spread", "turn", "disconnect", "zero", "random")
DEFAULT_ENVS = ("vicsek/order-II-v0", "vicsek/disorder-v0", "vicsek/disorder-periodic-v0",
                "vicsek/spread-v0", "vicsek/spread-periodic-v0", "vicsek/turn-v0",
                "vicsek/disconnect-v0")
#: The env task each policy name is a baseline for (names not listed run on every id).
TASK_OF = {
    "order": "order", "lem1": "order", "lem1_2": "order", "bifurcate_merge": "order",
    "disorder": "disorder", "lem3": "disorder", "lem4": "disorder", "switch": "disorder",
    "spread": "spread", "lem3_new": "spread", "lem4_new": "spread",
    "turn": "turn", "vortex": "turn",
    "disconnect": "disconnect", "result_2": "disconnect", "result_4": "disconnect",
}
UNCERTAINTY_CHOICES = ("uniform", "zero", "extreme", "noise", "adversary")


def _base_env(env):
    return getattr(env, "unwrapped", env)


class EnvAdapter:
    """A ``Policy`` acting on a ``VicsekParallelEnv`` in adaptive action mode.

    ``reset(seed)`` resets the env and the policy on the env's initial state; ``step(t)`` asks
    the policy for (u, delta) on the env's current state and thetã and sends each agent the
    action (u_i, delta_i) as float64 (the env takes float64 arrays as they are; float32
    rounding would move headings off the proofs' closed bands by ~1e-7). The state comes from
    the env's batch core (exact); without one it is rebuilt from ``env.state()`` (float32)
    and thetã recomputed with the core's ``aligned_headings``."""

    def __init__(self, policy: Policy, env) -> None:
        base = _base_env(env)
        if base.config.action_mode != "adaptive":
            raise ValueError("EnvAdapter needs the env's action_mode='adaptive' (each agent "
                             f"chooses delta_i); got {base.config.action_mode!r}")
        self.policy, self.env, self.base = policy, env, base
        self.params = base.params

    def state(self) -> tuple[VicsekState, np.ndarray]:
        core = getattr(self.base, "core", None)
        if core is not None:
            return core.state, core.aligned
        n = self.params.n
        s = np.asarray(self.env.state(), float)
        st = VicsekState(s[:2 * n].reshape(1, n, 2), s[2 * n:3 * n].reshape(1, n),
                         s[3 * n:].reshape(1, n))
        p = self.params
        return st, aligned_headings(st.headings, st.positions, st.radii, system=p.system,
                                    box=p.box, weights=p.weights)

    def reset(self, seed: int | None, strict: bool = True):
        obs, infos = self.env.reset(seed=seed)
        st, _ = self.state()
        self.policy.reset(self.params, st, strict=strict)
        return obs, infos

    def step(self, t: int):
        st, al = self.state()
        u, delta = self.policy.act(st, al, t)
        self.last = (al, u, delta)
        actions = {a: np.array([u[0, i], delta[0, i]]) for i, a in enumerate(self.env.agents)}
        return self.env.step(actions)


@dataclass
class EpisodeResult:
    """One episode. phi, d_theta: (steps + 1,) from the env's infos."""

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


def _make_env(env_id: str, overrides: dict[str, Any], steps: int | None, uncertainty,
              render: bool = False):
    from vicsek_env import registry

    probe = registry.make(env_id, **overrides)
    eta = probe.params.eta
    kw = dict(overrides)
    kw.update(action_mode="adaptive", delta_min=eta * 1e-6, terminate_on_target=False)
    if steps is not None:
        kw["max_steps"] = max(int(steps), 1)
    if uncertainty is not None and not callable(uncertainty):
        kw["uncertainty"] = uncertainty
    if render:
        kw["render_mode"] = "rgb_array"
    return registry.make(env_id, **kw), probe.config.resolved(probe.params)


def _prepare(spec: str, env_id: str, overrides: dict[str, Any], max_steps: int,
             uncertainty: str) -> tuple[Policy, Any, dict, str, int, int | None]:
    """The policy (maybe with an order prelude), the env and the episode length."""
    from vicsek_env import registry

    probe = registry.make(env_id, **overrides)
    params, cfg = probe.params, probe.config.resolved(probe.params)
    note = ""
    pol = load_policy(spec, **_policy_kwargs(spec, cfg))
    pol.check(params)  # raises ValueError: skipped
    bound = pol.bound(params)
    steps = cfg.max_steps if bound is None else min(bound, max_steps)
    if bound is not None and bound > max_steps:
        note = f"bound {bound} > --max-steps {max_steps}: cut"
    return pol, params, cfg, note, steps, bound


def run_episode(spec: str, env_id: str, seed: int, overrides: dict[str, Any] | None = None,
                max_steps: int = 5000, uncertainty: str = "uniform",
                frames: list | None = None, frame_every: int = 1) -> EpisodeResult:
    """One episode of policy ``spec`` on ``env_id`` (see the module doc). ``frames``: append
    the env's rgb_array frames (every ``frame_every`` steps) for a GIF."""
    overrides = dict(overrides or {})
    pol, params, cfg, note, steps, bound = _prepare(spec, env_id, overrides, max_steps,
                                                    uncertainty)
    holder: dict[str, Any] = {}

    def adversary(state, u, delta):
        al = holder["adapter"].last[0]
        return holder["adapter"].policy.adverse_sign(al, u) * delta

    unc = adversary if uncertainty == "adversary" else uncertainty
    if uncertainty == "adversary":
        overrides["uncertainty"] = adversary
    env, _ = _make_env(env_id, overrides, steps, None if uncertainty == "adversary" else unc,
                       render=frames is not None)
    adapter = EnvAdapter(pol, env)
    holder["adapter"] = adapter
    name = spec
    try:
        obs, infos = adapter.reset(seed)
    except ValueError as e:
        if "starting set" not in str(e) or ":" in spec:
            raise
        name = f"order+{spec}"
        pol = load_policy(name, **_policy_kwargs(spec, cfg))
        pol.check(params)
        bound = pol.bound(params)
        steps = min(bound, max_steps) if bound is not None else cfg.max_steps
        env, _ = _make_env(env_id, overrides, steps, None if uncertainty == "adversary" else unc,
                           render=frames is not None)
        adapter = EnvAdapter(pol, env)
        holder["adapter"] = adapter
        obs, infos = adapter.reset(seed)
        note = (note + "; " if note else "") + "start outside the starting set: order prelude"
    a0 = env.agents[0]
    phi = [infos[a0]["phi"]]
    dth = [infos[a0]["d_theta"]]
    st, _ = adapter.state()
    lemma_target = bound is not None
    hit = 0 if (lemma_target and pol.in_target(params, st)[0]) else None
    env_hit = 0 if infos[a0]["in_target"] else None
    if not lemma_target and env_hit == 0:
        hit = 0
    log_p_hit = 0.0 if hit == 0 else math.nan
    ret = 0.0
    if frames is not None:
        frames.append(env.render())
    for t in range(steps):
        obs, rew, term, trunc, infos = adapter.step(t)
        inf = infos[a0]
        phi.append(inf["phi"])
        dth.append(inf["d_theta"])
        ret += float(np.mean(list(rew.values())))
        if env_hit is None and inf["in_target"]:
            env_hit = t + 1
        if hit is None:
            st, _ = adapter.state()
            inside = pol.in_target(params, st)[0] if lemma_target else inf["in_target"]
            if inside:
                hit, log_p_hit = t + 1, inf["log_path_prob"]
        if frames is not None and ((t + 1) % frame_every == 0 or t + 1 == steps):
            frames.append(env.render())
        if not env.agents:
            break
    env.close()
    return EpisodeResult(name, env_id, seed, steps, bound, hit, env_hit, ret, log_p_hit,
                         float(inf["log_path_prob"]) if steps else 0.0, np.array(phi),
                         np.array(dth), note)


def _env_task(env_id: str) -> str:
    from vicsek_env import registry

    return registry.ENVS[env_id].kwargs.get("task", "order") if env_id in registry.ENVS \
        else "?"


def evaluate(policies, env_ids, seeds, overrides=None, max_steps: int = 5000,
             uncertainty: str = "uniform", pairing: str = "task", log=print):
    """Run every (policy, env, seed) episode; returns (episodes, skipped) where skipped is a
    list of (policy, env_id, reason)."""
    if pairing not in ("task", "all"):
        raise ValueError(f"pairing = {pairing!r} is invalid: must be 'task' or 'all'")
    episodes, skipped = [], []
    for spec in policies:
        task = TASK_OF.get(spec.split("+")[-1]) if ":" not in spec else None
        for env_id in env_ids:
            if pairing == "task" and task is not None and _env_task(env_id) != task:
                continue
            t0 = time.time()
            try:
                eps = [run_episode(spec, env_id, s, overrides, max_steps, uncertainty)
                       for s in seeds]
            except ValueError as e:
                skipped.append((spec, env_id, str(e)))
                log(f"  skip {spec} on {env_id}: {str(e)[:120]}")
                continue
            episodes.extend(eps)
            log(f"  {spec:>12} on {env_id:<28} {len(seeds)} seeds, {eps[0].steps} steps "
                f"({time.time() - t0:.1f} s)")
    return episodes, skipped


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


def plot_policy(name: str, episodes: list[EpisodeResult], path: Path) -> Path:
    """phi(t) and d_theta(t) of every episode of one policy, one line per env id and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    colors = {}
    for e in episodes:
        c = colors.setdefault(e.env_id, f"C{len(colors) % 10}")
        lab = e.env_id if e.seed == min(x.seed for x in episodes if x.env_id == e.env_id) \
            else None
        a1.plot(e.phi, color=c, lw=0.8, label=lab)
        a2.plot(e.d_theta, color=c, lw=0.8)
        if e.bound is not None:
            a1.axvline(e.bound, color=c, ls=":", lw=0.8)
            a2.axvline(e.bound, color=c, ls=":", lw=0.8)
    a1.set_ylabel("phi(t)")
    a1.set_ylim(-0.02, 1.02)
    a2.set_ylabel("d_theta(t)")
    a2.axhline(math.pi, color="k", lw=0.5, ls="--")
    a2.set_xlabel("t (dotted: the lemma's bound)")
    a1.set_title(f"{name}")
    a1.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_gif(spec: str, env_id: str, seed: int, path: Path, overrides=None,
             max_steps: int = 5000, uncertainty: str = "uniform", max_frames: int = 120) -> Path:
    """One controlled episode as a GIF (about ``max_frames`` frames)."""
    from vicsek_env.envs.render import save_episode

    pol, params, cfg, note, steps, bound = _prepare(spec, env_id, dict(overrides or {}),
                                                    max_steps, uncertainty)
    frames: list = []
    run_episode(spec, env_id, seed, overrides, max_steps, uncertainty, frames=frames,
                frame_every=max(1, math.ceil(steps / max_frames)))
    return save_episode([np.asarray(f)[..., :3] for f in frames], path, fps=10)


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """KEY=VALUE pairs, values read as Python literals when they parse (n=20, eta=0.5)."""
    import ast

    out: dict[str, Any] = {}
    for it in items or []:
        if "=" not in it:
            raise ValueError(f"--override {it!r} is invalid: expected KEY=VALUE")
        k, v = it.split("=", 1)
        try:
            out[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k] = v
    return out


def main(policies=None, envs=None, seeds: int = 3, out: str = "runs/evaluate",
         overrides: dict | None = None, max_steps: int = 5000, uncertainty: str = "uniform",
         pairing: str = "task", gif: str | None = "lem3@vicsek/disorder-v0",
         plots: bool = True, log=print) -> dict[str, Any]:
    """The whole evaluation; returns {"rows", "skipped", "files"}."""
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
    files = [write_csv(rows, outdir / "evaluation.csv"),
             write_csv(_episode_rows(episodes), outdir / "episodes.csv",
                       ("policy", "env_id", "seed", "steps", "bound", "hit", "env_hit",
                        "return", "log_p_hit", "log_p_end", "note"))]
    if plots:
        for name in dict.fromkeys(e.policy for e in episodes):
            safe = name.replace(":", "_").replace("/", "_").replace("+", "_then_")
            files.append(plot_policy(name, [e for e in episodes if e.policy == name],
                                     outdir / f"{safe}.png"))
    if gif:
        spec, _, env_id = gif.partition("@")
        try:
            files.append(save_gif(spec, env_id or envs[0], 0, outdir / "episode.gif",
                                  overrides, max_steps, uncertainty))
        except ValueError as e:
            log(f"  no GIF: {e}")
    log("")
    log(format_table(rows))
    for spec, env_id, why in skipped:
        log(f"skipped {spec} on {env_id}: {why[:160]}")
    log("")
    log(f"files ({time.time() - t0:.1f} s):")
    for f in files:
        log(f"  {f}")
    return {"rows": rows, "skipped": skipped, "files": files, "episodes": episodes}


def _run(args: argparse.Namespace) -> int:
    main(args.policy, args.env, args.seeds, args.out, parse_overrides(args.override),
         args.max_steps, args.uncertainty, args.pairing,
         None if args.no_gif else args.gif, not args.no_plots)
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", action="append", default=None,
                   help="policy (repeatable): an agents.make name, a chain 'a+b', or "
                        "'prefix:PATH' for a registered loader (sb3:PATH); default: "
                        + ", ".join(DEFAULT_POLICIES))
    p.add_argument("--env", action="append", default=None,
                   help="registered env id (repeatable; `vicsek envs` lists them); default: "
                        + ", ".join(DEFAULT_ENVS))
    p.add_argument("--seeds", type=int, default=3, help="episodes per pair, seeds 0..N-1")
    p.add_argument("--out", default="runs/evaluate", help="output directory")
    p.add_argument("--override", action="append", default=None, metavar="KEY=VALUE",
                   help="env override (repeatable), e.g. n=20, eta=0.4, v=0.05")
    p.add_argument("--max-steps", type=int, default=5000,
                   help="cap on the episode length of a lemma policy (its bound otherwise)")
    p.add_argument("--uncertainty", choices=UNCERTAINTY_CHOICES, default="uniform",
                   help="the env's b: uniform, zero, extreme (+-delta), noise, or adversary "
                        "(each step the sign against the policy's goal)")
    p.add_argument("--pairing", choices=("task", "all"), default="task",
                   help="task: each task policy on the ids of its task; all: every pair")
    p.add_argument("--gif", default="lem3@vicsek/disorder-v0", metavar="POLICY@ENV",
                   help="the episode saved as episode.gif")
    p.add_argument("--no-gif", action="store_true", help="do not write the GIF")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNGs")


def register_cli(sub) -> None:
    p = sub.add_parser("evaluate", help="run baseline / learned policies on env ids, table + "
                                        "CSV + plots + GIF",
                       description=__doc__.split("\n\n")[0])
    add_arguments(p)
    p.set_defaults(func=_run)
