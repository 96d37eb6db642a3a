"""The figures of ``vicsek evaluate``: what each task is about, on matplotlib's Agg backend.

    plot_env(env_id, episodes, path)    one env, every evaluated policy on the same axes
    plot_summary(rows, path)            success (95 % interval) and steps to target vs the bound
    plot_policy(name, episodes, path)   one policy's phi(t) and d_theta(t) on every env (legacy)

``plot_env`` plots the env task's own quantity (``Task.plot``, a ``Plotted`` in the task file:
max_i |theta_i| for order, phi for disorder, d_theta for spread, the unwrapped mean heading for
turn, the number of weak components of G(t) and of its union over a window for disconnect),
then phi(t); per policy the mean over seeds as a line with its min-max band (interquartile
with 5 seeds or more: the legend says which); the target as a labelled horizontal line, the
lemma's bound as a labelled vertical line. When the curves of some policy change within a
short stretch of a long time axis (lem3 splits the flock in its last few steps), a second
column zooms on that stretch. Every function returns the figure's path; ``build_*`` return
the open matplotlib Figure (for tests, which read its axes, lines and legends).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from vicsek_env import registry
from vicsek_env.tasks import TASKS
from vicsek_env.tasks.base import PHI, Plotted

__all__ = ["build_env_figure", "plot_env", "build_summary_figure", "plot_summary",
           "plot_policy", "action_window", "band", "env_title", "file_stem", "T_LABEL"]

#: The time axis' label.
T_LABEL = "t (steps)"
#: Distinct colours for policies (tab10 without its grey, which the target lines use).
_COLOURS = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def file_stem(name: str) -> str:
    """A file name for a policy or env id: vicsek/order-II-v0 -> order-II-v0."""
    name = name.removeprefix("vicsek/")
    return name.replace(":", "_").replace("/", "_").replace("+", "_then_")


def band(series: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Mean and band of equally long series: (mean, lo, hi, what the band is)."""
    Y = np.vstack(series)
    if len(series) >= 5:
        lo, hi = np.percentile(Y, [25, 75], axis=0)
        what = "interquartile"
    else:
        lo, hi = Y.min(axis=0), Y.max(axis=0)
        what = "min-max"
    return Y.mean(axis=0), lo, hi, what


def action_window(curves: list[np.ndarray], t_max: int, marks: tuple[int, ...] = (),
                  narrow: float = 0.25) -> tuple[int, int] | None:
    """The stretch [a, b] of the time axis (0..t_max) where the curves do their main move:
    per curve, from the last step within 10 % of its range of its start to the first step
    90 % of the range away (curves whose move is wider than ``narrow`` of the axis are left
    out), widened to the ``marks`` (e.g. the lemma's bounds) and padded. None when no curve
    moves in a short stretch or the stretch is not much shorter than the axis."""
    lo, hi = [], []
    for y in curves:
        y = np.asarray(y, float)
        if y.size < 3 or not np.all(np.isfinite(y)):
            continue
        dev = np.abs(y - y[0])
        R = dev.max()
        if R <= 1e-9:
            continue
        b = int(np.argmax(dev >= 0.9 * R))
        before = np.flatnonzero(dev[: b + 1] < 0.1 * R)
        a = int(before[-1]) if before.size else 0
        if b - a <= narrow * t_max:
            lo.append(a)
            hi.append(b)
    if not lo:
        return None
    a, b = min(lo), max(hi)
    for m in marks:
        if m is not None and m <= t_max:
            a, b = min(a, m), max(b, m)
    pad = max(3, math.ceil(0.25 * (b - a)))
    a, b = max(0, a - pad), min(t_max, b + pad)
    if b - a > 0.5 * t_max:
        return None
    return a, b


def env_title(env_id: str, overrides: dict | None = None) -> str:
    """The env id and its parameters (n, eta, system, boundary, L)."""
    params, _ = registry.resolve(env_id, **dict(overrides or {}))
    box = f"periodic L = {params.L:g}" if params.periodic else "open plane"
    return (f"{env_id}: n = {params.n}, eta = {params.eta:.3g}, System {params.system}, "
            f"{box}")


def _rows(plot: Plotted, with_joint: bool) -> list[tuple[str, Plotted | None]]:
    rows: list[tuple[str, Plotted | None]] = [("quantity", plot)]
    if with_joint:
        rows.append(("joint", None))
    if plot.value is not PHI.value:
        rows.append(("phi", PHI))
    return rows


def build_env_figure(env_id: str, episodes, overrides: dict | None = None):
    """The figure of one env id: rows the task's quantity (its window version for
    disconnect) and phi(t); columns the whole episode and, where the action is short, a
    zoom. Every policy of ``episodes`` (EpisodeResults on ``env_id``) is one line + band."""
    plt = _pyplot()
    episodes = [e for e in episodes if e.env_id == env_id]
    if not episodes:
        raise ValueError(f"no episodes on {env_id!r}")
    params, cfg = registry.resolve(env_id, **dict(overrides or {}))
    cfg = cfg.resolved(params)
    task = TASKS[registry.ENVS[env_id].task] if env_id in registry.ENVS else None
    plot = task.plot if task is not None else PHI
    joint = plot.window(cfg) if plot.window is not None else None
    has_joint = joint is not None and all(e.joint is not None for e in episodes)
    rows = _rows(plot, has_joint)
    policies = list(dict.fromkeys(e.policy for e in episodes))
    t_max = max(e.steps for e in episodes)

    def series(e, kind):
        if kind == "quantity":
            return e.quantity if e.quantity is not None else e.phi
        return e.joint if kind == "joint" else e.phi

    # the zoom follows the controllers (the policies with a bound): the others are driven
    # by the noise over the whole episode
    bounded = [p for p in policies if next(e for e in episodes if e.policy == p).bound]
    curves = [band([series(e, kind) for e in episodes if e.policy == p])[0]
              for p in bounded for kind, _ in rows]
    marks = tuple(next(e for e in episodes if e.policy == p).bound for p in bounded)
    zoom = action_window(curves, t_max, marks)
    ncols = 2 if zoom else 1
    fig, axes = plt.subplots(len(rows), ncols, figsize=(6.2 * ncols + 0.6, 2.5 * len(rows) + 1.1),
                             squeeze=False, sharex="col")
    for r, (kind, q) in enumerate(rows):
        for col in range(ncols):
            ax = axes[r, col]
            for k, p in enumerate(policies):
                eps = [e for e in episodes if e.policy == p]
                mean, lo, hi, what = band([series(e, kind) for e in eps])
                t = np.arange(mean.size)
                c = _COLOURS[k % len(_COLOURS)]
                ax.plot(t, mean, color=c, lw=1.4, drawstyle="steps-post" if
                        (kind != "phi" and plot.integer) else "default",
                        label=f"{p}: mean, {what} band over {len(eps)} seeds")
                ax.fill_between(t, lo, hi, color=c, alpha=0.2, lw=0,
                                step="post" if (kind != "phi" and plot.integer) else None)
                bound = eps[0].bound
                if bound is not None:
                    ax.axvline(bound, color=c, ls=":", lw=1.2,
                               label=f"{p}: the lemma's bound T = {bound}")
            _targets(ax, kind, q, plot, cfg, params)
            _axis_labels(ax, kind, q, joint)
            if col == 1:
                ax.set_xlim(*zoom)
                if r == 0:
                    ax.set_title(f"zoom: t in [{zoom[0]}, {zoom[1]}]", fontsize=9)
            else:
                ax.set_xlim(0, t_max * 1.01)
            if r == len(rows) - 1:
                ax.set_xlabel(T_LABEL)
    handles: dict[str, Any] = {}
    for ax in axes[:, 0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    task_line = f"task {task.name}: {task.description}" if task is not None else ""
    fig.suptitle(f"{env_title(env_id, overrides)}\n{task_line}", fontsize=10)
    ncol = 2 if ncols == 1 else 3
    nleg = math.ceil(len(handles) / ncol)
    fig.tight_layout(rect=(0, (0.16 * nleg + 0.12) / fig.get_figheight(), 1, 1))
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol,
               fontsize=7.5, frameon=False)
    return fig


def _targets(ax, kind, q, plot, cfg, params) -> None:
    if kind == "joint":
        ax.axhline(1.0, color="0.3", ls=(0, (1, 3)), lw=1.2,
                   label="1 component of the union: jointly connected over the window")
        top = max(line.get_ydata().max() for line in ax.get_lines() if len(line.get_ydata()) > 2)
        ax.set_ylim(0, top + 1)
        return
    target = q.target(cfg)
    if math.isfinite(target):
        ax.axhline(target, color="0.3", ls="--", lw=1,
                   label=q.target_label if q.integer else f"{q.target_label} = {target:.3g}")
    if kind == "phi":
        ax.set_ylim(-0.02, 1.02)
    elif q.integer:  # a count: up to the data, not to n
        top = max(max(line.get_ydata().max() for line in ax.get_lines()
                       if len(line.get_ydata()) > 2), target)
        ax.set_ylim(0, top + 1)
    elif not q.unwrap:
        top = q.top(cfg, params.n)
        ax.set_ylim(q.lo - 0.02 * (top - q.lo), top + 0.04 * (top - q.lo))


def _axis_labels(ax, kind, q, joint) -> None:
    if kind == "joint":
        ax.set_ylabel(f"components of the union\nover {joint[0] + 1} steps", fontsize=8)
    else:
        ax.set_ylabel(q.label.replace(", ", ",\n", 1), fontsize=8)
    ax.grid(alpha=0.3)


def plot_env(env_id: str, episodes, path: Path, overrides: dict | None = None) -> Path:
    """``build_env_figure`` saved to ``path``."""
    return _save(build_env_figure(env_id, episodes, overrides), path)


def _save(fig, path: Path, dpi: int = 100) -> Path:
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def build_summary_figure(rows: list[dict[str, Any]], episodes=None):
    """Every (policy, env id) row of the table in one chart: left its success rate (the
    engine's reached within the horizon) with its 95 % Wilson interval as a whisker, right
    the steps to the target (mean; min-max over the seeds when ``episodes`` are given)
    against the lemma's bound T, or the horizon for a policy without one."""
    plt = _pyplot()
    if not rows:
        raise ValueError("rows is empty: nothing to plot")
    envs = list(dict.fromkeys(r["env_id"] for r in rows))
    order = [r for e in envs for r in rows if r["env_id"] == e]
    names = list(dict.fromkeys(r["policy"] for r in order))
    colour = {p: _COLOURS[k % len(_COLOURS)] for k, p in enumerate(names)}
    y = np.arange(len(order))[::-1].astype(float)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 0.32 * len(order) + 1.8), sharey=True,
                                 gridspec_kw={"width_ratios": [1, 2]})
    steps_of: dict[tuple[str, str], list[int]] = {}
    length_of: dict[tuple[str, str], int] = {}
    for e in episodes or []:
        if e.hit is not None:
            steps_of.setdefault((e.policy, e.env_id), []).append(e.hit)
        length_of[(e.policy, e.env_id)] = e.steps
    xmax = 1.0
    for yi, r in zip(y, order):
        c = colour[r["policy"]]
        a1.barh(yi, r["success"], color=c, height=0.7)
        lo, hi = r.get("success_ci_low"), r.get("success_ci_high")
        right = r["success"]
        if isinstance(lo, float) and isinstance(hi, float) and not math.isnan(lo):
            a1.plot([lo, hi], [yi, yi], color="0.2", lw=1.0, solid_capstyle="butt")
            right = max(right, hi)
        a1.text(min(right, 1.0) + 0.02, yi, f"{r['success']:.2f}", va="center", fontsize=7)
        key = (r["policy"], r["env_id"])
        bound = r["bound"] if r["bound"] != "" else None
        hits = steps_of.get(key, [])
        if hits:
            a2.plot([min(hits) + 1, max(hits) + 1], [yi, yi], color=c, lw=2, alpha=0.5)
        if not math.isnan(r["steps"]):
            a2.plot(r["steps"] + 1, yi, "o", color=c, ms=6)
            xmax = max(xmax, r["steps"] + 1)
        if bound is not None:
            a2.plot(bound + 1, yi, "|", color="k", ms=12, mew=2)
            xmax = max(xmax, bound + 1)
        elif key in length_of:
            a2.plot(length_of[key] + 1, yi, "|", color="0.6", ms=12, mew=2)
            xmax = max(xmax, length_of[key] + 1)
    for yi, r in zip(y, order):
        if math.isnan(r["steps"]):
            a2.text(xmax * 1.6, yi, "never reached", va="center", ha="right", fontsize=7,
                    color="0.4")
    # one legend: what the markers are
    a2.plot([], [], "o", color="0.3", label="mean steps to the target (+1)")
    if steps_of:
        a2.plot([], [], "-", color="0.3", lw=2, alpha=0.5, label="min-max over the seeds")
    a2.plot([], [], "|", color="k", ms=12, mew=2, label="the lemma's bound T (+1)")
    a2.plot([], [], "|", color="0.6", ms=12, mew=2,
            label="horizon, no bound (+1)")
    a2.set_xscale("log")
    a2.set_xlim(0.8, xmax * 1.8)
    a2.set_xlabel("steps to the target + 1 (log scale)")
    fig.legend(*a2.get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=8,
               frameon=False)
    a2.grid(alpha=0.3, axis="x", which="both")
    a1.set_xlim(0, 1.18)
    a1.set_xlabel("success rate (target reached within the horizon; 95 % interval)")
    a1.set_yticks(y)
    a1.set_yticklabels([f"{r['env_id'].removeprefix('vicsek/')}  {r['policy']}" for r in order],
                       fontsize=8)
    for lab, r in zip(a1.get_yticklabels(), order):
        lab.set_color(colour[r["policy"]])
    # separate the envs
    k = 0
    for e in envs[:-1]:
        k += sum(1 for r in order if r["env_id"] == e)
        for ax in (a1, a2):
            ax.axhline(y[k - 1] - 0.5, color="0.8", lw=0.8)
    a1.set_ylim(-0.6, len(order) - 0.4)
    seeds = sorted({int(r["seeds"]) for r in order})
    fig.suptitle("vicsek evaluate: every policy on every env id "
                 f"({'/'.join(map(str, seeds))} seeds each)", fontsize=11)
    fig.tight_layout(rect=(0, 0.35 / fig.get_figheight(), 1, 1))
    return fig


def plot_summary(rows: list[dict[str, Any]], path: Path, episodes=None) -> Path:
    """``build_summary_figure`` saved to ``path``."""
    return _save(build_summary_figure(rows, episodes), path)


def plot_policy(name: str, episodes, path: Path) -> Path:
    """phi(t) and d_theta(t) of every episode of one policy, one line per env id and seed
    (dotted: the lemma's bound, where there is one)."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    colors: dict[str, str] = {}
    any_bound = False
    for e in episodes:
        c = colors.setdefault(e.env_id, _COLOURS[len(colors) % len(_COLOURS)])
        lab = e.env_id if e.seed == min(x.seed for x in episodes if x.env_id == e.env_id) \
            else None
        a1.plot(e.phi, color=c, lw=0.8, label=lab)
        a2.plot(e.d_theta, color=c, lw=0.8)
        if e.bound is not None:
            any_bound = True
            a1.axvline(e.bound, color=c, ls=":", lw=0.8)
            a2.axvline(e.bound, color=c, ls=":", lw=0.8)
    a1.set_ylabel("phi(t) (dimensionless)")
    a1.set_ylim(-0.02, 1.02)
    a2.set_ylabel("d_theta(t) (rad)")
    a2.axhline(math.pi, color="0.3", lw=0.8, ls="--", label="pi")
    a2.legend(fontsize=7, loc="best")
    a2.set_xlabel(T_LABEL + (" (dotted: the lemma's bound)" if any_bound else ""))
    a1.set_title(f"{name}")
    a1.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _save(fig, path)
