"""``vicsek reproduce``: the paper's Section `sim` (Figs 1-4) rerun, summarised and checked.

Settings (the text of `sim`): periodic box L = 5, v = 0.01, positions uniform on [0, 5)^2,
headings uniform on [-pi, pi), f_ij = 1 inside r_i.

* Fig 1: System I, r = 1, noise uniform on [-0.6, 0.6], n = 10, 25, 40.
* Fig 2: System II, otherwise as Fig 1.
* Fig 3: System I, r_i uniform on [0, 2], noise as Fig 1, n = 40, 55, 80.
* Fig 4: System I, r = 1, Gaussian noise with "variance delta" = 0.06, 0.12, 0.18. The paper
  gives no n: ``fig4_n`` (default 40, the n at which the paper compares Figs 1 and 3), and
  whether delta is the variance or the standard deviation: ``fig4_noise`` (default
  "variance", the caption's word).

Each run: B = 1, ``steps`` steps (10^5 by default, the paper's 10^6 with ``full``), seed
``1000 * (seed + k) + index`` for replicate k = 0 .. ``seeds`` - 1 (recorded; replicate k is
the run ``--seed seed+k`` would make). ``seeds`` defaults to 5 with ``full``, else 1. The runs go in parallel over the cores (spawned worker
processes). Outputs in ``out_dir``: ``fig1.png`` ... ``fig4.png`` (one panel per setting:
phi(t) as its per-bin min-max band and mean), ``survival.png`` (the survival functions of the
switching cycles and of the d_theta >= pi gaps, log scale, with the fitted geometric tails),
``tail_qq.png`` (their goodness of fit: Q-Q plots of the excesses against the fits),
``summary.csv`` (one row per run), ``summary_ci.csv`` (per setting: every statistic's mean
over the replicates and its 95% t-interval), ``claims.json`` and ``run_info.json``.

Claims with confidence: with several replicates each claim compares 95% intervals (Welch
intervals of the differences it is about) and is "agrees", "disagrees" or "not resolved"
when an interval does not decide; with one replicate the point estimates decide (as before)
and the verdict says so. Every threshold is printed next to its verdict; claim (a) is checked
at the given thresholds and at the switching thresholds of `result_1` (phi >= 1 - eps, phi <=
eps). Each setting is flagged where it lies outside a theorem's hypotheses (``hypotheses``:
`result_1` for System I needs eta > pi/2 - pi/n; the periodic results need L above
`theo2_00` / `theo2_org_00`, evaluated at r_max = the largest radius the setting allows).

The four claims of `sim`, each evaluated from the summary numbers:

(a) every setting shows ordered moments (phi >= ``ordered``) and disordered moments
    (phi < ``disordered``), at least ``min_moments`` samples of each;
(b) higher density, smaller fluctuations: within Figs 1, 2 and 3, std(phi) strictly
    decreases as n grows;
(c) at n = 40 homogeneous radii order better: mean phi of Fig 1's n = 40 run exceeds Fig 3's;
(d) larger Gaussian noise, larger fluctuations: in Fig 4 std(phi) strictly increases with
    the noise level.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Literal

import numpy as np

from vicsek_env.cli import Command, UsageError, check_memory, check_output_dir, fail
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import PAPER_SIM, UniformRadius, VicsekParams
from vicsek_env.science.checkpoint import atomic_write, atomic_write_bytes, publish, staging_dir
from vicsek_env.science.switching import (
    count_excursions,
    plot_tail_fit,
    plot_tail_qq,
    recurrence_stats,
    survival,
    switching_stats,
    tail_fit,
)

__all__ = [
    "Setting",
    "paper_settings",
    "ReproduceOptions",
    "summarize_series",
    "Claim",
    "evaluate_claims",
    "run_settings",
    "ReproduceReport",
    "format_table",
    "reproduce",
    "main_options",
    "COMMAND",
    "hypotheses",
    "theo2_00_rhs",
    "mean_ci",
    "aggregate_rows",
    "DEFAULT_STEPS",
    "FULL_STEPS",
]

DEFAULT_STEPS = 10**5
FULL_STEPS = 10**6
FIG_TITLES = {
    1: "Fig 1: homogeneous System I (r = 1, uniform noise on [-0.6, 0.6])",
    2: "Fig 2: homogeneous System II (r = 1, uniform noise on [-0.6, 0.6])",
    3: "Fig 3: heterogeneous System I (r_i uniform on [0, 2], uniform noise on [-0.6, 0.6])",
    4: "Fig 4: homogeneous System I, Gaussian noise",
}


@dataclass(frozen=True)
class Setting:
    """One run of the paper's simulations."""

    key: str  # e.g. "fig1_n10"
    figure: int
    label: str  # the panel title
    params: VicsekParams
    seed: int
    level: float  # the quantity the figure varies: n for Figs 1-3, delta for Fig 4
    replicate: int = 0

    @property
    def run_id(self) -> str:
        """The run's name: the setting's key, with ``_s<k>`` for replicate k > 0."""
        return self.key if self.replicate == 0 else f"{self.key}_s{self.replicate}"

    def row_info(self, eps: float = 0.1) -> dict:
        p = self.params
        r = p.radius
        return {"setting": self.key, "figure": self.figure, "system": p.system, "n": p.n,
                "radius": f"U[{r.low:g},{r.high:g}]" if isinstance(r, UniformRadius) else f"{r:g}",
                "noise": _noise_label(p), "level": self.level, "seed": self.seed,
                "replicate": self.replicate, "outside": "; ".join(hypotheses(p, eps))}


def theo2_00_rhs(eta: float, n: int, r_max: float, v: float, eps: float) -> float:
    """The right-hand side of `theo2_00` (L must exceed it); its first case is `theo2_org_00`."""
    if n % 2 == 0 or eps > 1.0 / n:
        c, top = 2.0, math.floor(math.pi / (2 * eta) - 0.5)
    else:
        c, top = 3.0, math.floor(math.pi / (2 * eta) + math.asin(1.0 / (n - 1)) / eta - 0.5)
    return c * r_max + 2 * v * sum(math.sin(eta / 2 + k * eta) for k in range(top + 1))


def hypotheses(p: VicsekParams, eps: float = 0.1) -> list[str]:
    """The theorems' hypotheses that ``p`` violates, one line each ([] when none).

    `result_1` / `result_3` (switching) for System I need eta > pi/2 - pi/n; a Gaussian noise
    satisfies `noise_cond_2` for every eta < pi, so only a bounded noise can fail it. The
    periodic results need L above `theo2_00` (switching, at this eps) and `theo2_org_00`
    (spread), with r_max the largest radius the setting can draw."""
    out = []
    bounded = isinstance(p.noise, UniformNoise)
    eta = float(p.noise.eta) if bounded else math.pi - 1e-9
    if p.system == "I" and bounded and not eta > math.pi / 2 - math.pi / p.n:
        out.append(f"result_1: System I needs eta > pi/2 - pi/n = {math.pi / 2 - math.pi / p.n:.3f}"
                   f", eta = {eta:g}")
    if p.periodic:
        r = p.radius
        r_max = float(r.high) if isinstance(r, UniformRadius) else float(p.r_max)
        need = theo2_00_rhs(eta, p.n, r_max, p.v, eps)
        if not p.L > need:
            out.append(f"theo2_00: L = {p.L:g} <= {need:.3f} (n = {p.n}, eps = {eps:g}, "
                       f"r_max = {r_max:g})")
        need = theo2_00_rhs(eta, 2, r_max, p.v, eps)
        if not p.L > need:
            out.append(f"theo2_org_00: L = {p.L:g} <= {need:.3f} (r_max = {r_max:g})")
    return out


def _noise_label(p: VicsekParams) -> str:
    z = p.noise
    if isinstance(z, UniformNoise):
        return f"U[-{z.eta:g},{z.eta:g}]"
    if isinstance(z, GaussianNoise):
        return f"N(0,var={z.variance:.4g})"
    return z.name


def paper_settings(*, seed: int = 0, fig4_n: int = 40,
                   fig4_noise: Literal["variance", "std"] = "variance",
                   figures: tuple[int, ...] = (1, 2, 3, 4), L: float = 5.0, v: float = 0.01,
                   eta: float = 0.6) -> list[Setting]:
    """The twelve settings of `sim` (or those of the chosen ``figures``), in figure order."""
    if fig4_noise not in ("variance", "std"):
        raise ValueError(f"fig4_noise = {fig4_noise!r} is invalid: must be 'variance' or 'std'")
    bad = [f for f in figures if f not in (1, 2, 3, 4)]
    if bad or not figures:
        raise ValueError(f"figures = {figures!r} is invalid: must be a non-empty subset of 1-4")
    base = VicsekParams(**PAPER_SIM).replace(n=10, L=L, v=v, noise=UniformNoise(eta))
    out: list[tuple[int, str, VicsekParams, float]] = []
    for n in (10, 25, 40):
        out.append((1, f"System I, n = {n}", base.replace(n=n), n))
    for n in (10, 25, 40):
        out.append((2, f"System II, n = {n}", base.replace(n=n, system="II"), n))
    for n in (40, 55, 80):
        out.append((3, f"System I, r_i ~ U[0, 2], n = {n}",
                    base.replace(n=n, radius=UniformRadius(0.0, 2.0)), n))
    for d in (0.06, 0.12, 0.18):
        noise = GaussianNoise(variance=d) if fig4_noise == "variance" else GaussianNoise(std=d)
        out.append((4, f"System I, n = {fig4_n}, Gaussian {fig4_noise} = {d:g}",
                    base.replace(n=fig4_n, noise=noise), d))
    settings = []
    for i, (fig, label, p, level) in enumerate(out):
        if fig in figures:
            key = f"fig{fig}_n{p.n}" if fig != 4 else f"fig4_{fig4_noise}{level:g}"
            settings.append(Setting(key, fig, label, p, 1000 * seed + i, float(level)))
    return settings


@dataclass
class ReproduceOptions:
    """Options of ``vicsek reproduce`` and of ``scripts/reproduce_paper.py``: one dataclass,
    the command line of both parsed from it by ``vicsek_env.cli.parse``."""

    full: bool = False
    """run the paper's 10^6 steps per setting instead of the fast default of 10^5"""
    steps: int | None = None
    """steps per run; overrides --full when given"""
    seed: int = 0
    """base seed: run i (in figure order) of replicate k uses seed 1000 * (seed + k) + i
    (recorded in the outputs)"""
    seeds: int | None = None
    """replicates (independent seeds) per setting; None: 5 with --full, else 1"""
    jobs: int | None = None
    """worker processes running the settings in parallel (None: all cores)"""
    out_dir: str = "runs/reproduce"
    """where fig1-4.png, survival.png, tail_qq.png, summary.csv, claims.json, run_info.json
    go"""
    fig4_n: int = 40
    """n of Fig 4, which the paper does not state (40: where it compares Figs 1 and 3)"""
    fig4_noise: Literal["variance", "std"] = "variance"
    """read Fig 4's delta = 0.06, 0.12, 0.18 as the Gaussian variance (the caption) or std"""
    figures: tuple[Literal[1, 2, 3, 4], ...] = (1, 2, 3, 4)
    """which figures to run"""
    eps: float = 0.1
    """switching thresholds of Theorem result_1: phi >= 1 - eps (order), phi <= eps (disorder)"""
    ordered: float = 0.9
    """claim (a): a sample with phi >= this is an ordered moment"""
    disordered: float = 0.5
    """claim (a): a sample with phi < this is a disordered moment"""
    min_moments: int = 1
    """claim (a): ordered and disordered samples needed in every setting"""
    excursion_thresholds: tuple[float, ...] = (0.5, 0.3)
    """count the excursions of phi below each of these"""
    spread_threshold: float = math.pi
    """recurrences of d_theta >= this (Theorem result_org_1 uses pi)"""
    tail_quantile: float | None = None
    """fit the geometric tail of the switching cycles beyond this quantile (None: the
    threshold rule of switching.tail_fit, min KS distance with >= 50 excesses)"""
    spread_tail_quantile: float | None = None
    """fit the geometric tail of the d_theta >= pi gaps beyond this quantile (None: the
    threshold rule of switching.tail_fit)"""
    burn_in: int | None = None
    """steps left out of the statistics, the transient from the random start (None: 10%)"""
    plots: bool = True
    """write the PNG figures (--no-plots: none)"""
    save_runs: bool = False
    """also write each run's .npz (phi, d_theta, final state) under out_dir/runs"""
    quiet: bool = False
    """print nothing"""

    @property
    def n_burn_in(self) -> int:
        """Steps left out of the statistics: the transient from the random initial state."""
        return self.n_steps // 10 if self.burn_in is None else self.burn_in

    @property
    def n_seeds(self) -> int:
        """Replicates per setting: ``seeds``, else 5 with ``full`` and 1 otherwise."""
        if self.seeds is not None:
            return self.seeds
        return 5 if self.full and self.steps is None else 1

    @property
    def n_steps(self) -> int:
        if self.steps is not None:
            return self.steps
        return FULL_STEPS if self.full else DEFAULT_STEPS

    def validate(self) -> ReproduceOptions:
        if isinstance(self.n_steps, bool) or not isinstance(self.n_steps, int) or self.n_steps < 1:
            raise ValueError(f"steps = {self.steps!r} is invalid: must be an integer >= 1")
        if self.jobs is not None and (not isinstance(self.jobs, int) or self.jobs < 1):
            raise ValueError(f"jobs = {self.jobs!r} is invalid: must be an integer >= 1 or None")
        if not (0 < self.eps < 0.5):
            raise ValueError(f"eps = {self.eps!r} is invalid: must lie in (0, 0.5)")
        for name in ("ordered", "disordered"):
            x = getattr(self, name)
            if not (0 <= x <= 1):  # phi lies in [0, 1]
                raise ValueError(f"{name} = {x!r} is invalid: must lie in [0, 1] (phi's range)")
        m = self.min_moments
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"min_moments = {m!r} is invalid: must be an integer >= 1 (the "
                             "ordered and disordered samples claim (a) needs per setting)")
        for c in self.excursion_thresholds:
            if not (0 < c <= 1):  # excursions of phi in [0, 1] below c: none for c <= 0
                raise ValueError(f"excursion_thresholds value {c!r} is invalid: each must lie "
                                 "in (0, 1] (phi's range; an excursion is phi < it)")
        if len(set(self.excursion_thresholds)) != len(self.excursion_thresholds):
            raise ValueError(f"excursion_thresholds = {self.excursion_thresholds!r} is "
                             "invalid: each threshold at most once")
        st = self.spread_threshold
        if not (0 < st < 2 * math.pi):  # d_theta lies in [0, 2 pi)
            raise ValueError(f"spread_threshold = {st!r} is invalid: must lie in (0, 2 pi) "
                             "(d_theta's range; Theorem result_org_1 uses pi)")
        if not isinstance(self.n_burn_in, int) or not (0 <= self.n_burn_in < self.n_steps):
            raise ValueError(
                f"burn_in = {self.burn_in!r} is invalid: must be an integer in [0, steps)"
            )
        if self.fig4_n < 2:
            raise ValueError(f"fig4_n = {self.fig4_n!r} is invalid: must be an integer >= 2")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise UsageError(f"seed = {self.seed!r} is invalid: must be an integer >= 0")
        if isinstance(self.n_seeds, bool) or not isinstance(self.n_seeds, int) \
                or self.n_seeds < 1:
            raise UsageError(f"seeds = {self.seeds!r} is invalid: must be an integer >= 1")
        for name in ("tail_quantile", "spread_tail_quantile"):
            q = getattr(self, name)
            if q is not None and not (0 <= q < 1):
                raise UsageError(f"{name} = {q!r} is invalid: must lie in [0, 1) or be None")
        runs = 3 * len(set(self.figures)) * self.n_seeds
        check_memory(f"--steps {self.n_steps} ({runs} runs)",
                     {"records": 3.0 * runs * (self.n_steps + 1) * 2 * 4,
                      "plots and statistics": 4.0 * runs * (self.n_steps + 1) * 8},
                     "lower --steps")
        check_output_dir("--out-dir", self.out_dir)
        return self


# ---- statistics of one series ------------------------------------------------------------

def summarize_series(phi: np.ndarray, d_theta: np.ndarray, *, eps: float = 0.1,
                     ordered: float = 0.9, disordered: float = 0.5,
                     excursion_thresholds: tuple[float, ...] = (0.5, 0.3),
                     spread_threshold: float = math.pi, tail_quantile: float | None = 0.5,
                     spread_tail_quantile: float | None = 0.9, t0: int = 0) -> dict:
    """The summary row of one run. phi, d_theta: (T,) samples at times t0, t0 + 1, ..."""
    phi = np.asarray(phi, dtype=float)
    d = np.asarray(d_theta, dtype=float)
    if phi.ndim != 1 or phi.shape != d.shape or phi.size == 0:
        raise ValueError(f"phi {phi.shape} and d_theta {d.shape}: expected equal shapes (T,)")
    times = t0 + np.arange(phi.size, dtype=np.int64)
    row = {
        "phi_mean": float(phi.mean()),
        "phi_std": float(phi.std()),
        "frac_phi_lt_0.5": float(np.mean(phi < 0.5)),
        "n_ordered": int(np.count_nonzero(phi >= ordered)),
        "n_disordered": int(np.count_nonzero(phi < disordered)),
        "frac_ordered": float(np.mean(phi >= ordered)),
        "frac_disordered": float(np.mean(phi < disordered)),
        "n_ordered_eps": int(np.count_nonzero(phi >= 1.0 - eps)),
        "n_disordered_eps": int(np.count_nonzero(phi <= eps)),
        "phi_min": float(phi.min()),
        "phi_max": float(phi.max()),
    }
    for c in excursion_thresholds:
        row[f"excursions_lt_{c:g}"] = count_excursions(phi, c)
    sw, _ = switching_stats(phi, eps, times, tail_quantile=tail_quantile)
    row.update(sw.to_dict("switch"))
    rc, _ = recurrence_stats(d, spread_threshold, times, tail_quantile=spread_tail_quantile)
    row.update(rc.to_dict("spread"))
    row["frac_spread"] = float(np.mean(d >= spread_threshold))
    return row


# ---- the claims --------------------------------------------------------------------------

@dataclass
class Claim:
    """A claim of `sim` and what the numbers say. agrees is None when not evaluable or, with
    several replicates, when the 95% intervals do not decide (verdict "not resolved")."""

    name: str
    statement: str
    measured: str
    agrees: bool | None
    details: dict = field(default_factory=dict)
    verdict: str = ""
    thresholds: str = ""

    def __post_init__(self) -> None:
        if not self.verdict:
            self.verdict = {True: "agrees", False: "disagrees", None: "not evaluated"}[self.agrees]


def _strictly(values: list[float], decreasing: bool) -> bool:
    d = np.diff(values)
    return bool(np.all(d < 0) if decreasing else np.all(d > 0))


def _tq(df: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, df))


def mean_ci(values) -> tuple[float, float, float]:
    """(mean, low, high): the mean of independent replicates and its 95% t-interval (nan
    bounds for fewer than two values)."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    h = _tq(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return m, m - h, m + h


def _diff_ci(a, b) -> tuple[float, float, float]:
    """mean(a) - mean(b) with its 95% Welch interval (nan bounds with < 2 values in either)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return d, math.nan, math.nan
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return d, d, d
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    h = _tq(max(df, 1.0)) * se
    return d, d - h, d + h


def _sign_verdict(cis: list[tuple[float, float, float]], want_negative: bool) -> bool | None:
    """All differences on the wanted side (their whole interval): True; one wholly on the
    other side: False; else None. Point estimates decide when there are no intervals."""
    if not cis:
        return None
    if all(math.isnan(lo) for _, lo, _ in cis):
        ok = [(d < 0) if want_negative else (d > 0) for d, _, _ in cis]
        return all(ok)
    good = [(hi < 0) if want_negative else (lo > 0) for _, lo, hi in cis]
    bad = [(lo >= 0) if want_negative else (hi <= 0) for _, lo, hi in cis]
    if all(good):
        return True
    if any(bad):
        return False
    return None


def _verdict(agrees: bool | None, k: int) -> str:
    if agrees is None:
        return "not resolved" if k > 1 else "not evaluated"
    word = "agrees" if agrees else "disagrees"
    return word if k > 1 else f"{word} (one seed: point estimates, no interval)"


def _fmt_ci(m: float, lo: float, hi: float, f: str = "{:.4f}") -> str:
    if math.isnan(lo):
        return f.format(m)
    return f"{f.format(m)} [{f.format(lo)}, {f.format(hi)}]"


def _moments_check(groups: dict[str, list[dict]], k_ord: str, k_dis: str, min_moments: int
                   ) -> tuple[bool | None, list[str], list[str]]:
    """(a) on per-setting groups of replicates: True when every replicate of every setting
    has both moments, False when some setting has them in no replicate, else None."""
    none, some = [], []
    for key, rs in groups.items():
        have = [r[k_ord] >= min_moments and r[k_dis] >= min_moments for r in rs]
        if not any(have):
            none.append(key)
        elif not all(have):
            some.append(f"{key} ({sum(have)}/{len(have)} seeds)")
    return (False if none else (None if some else True)), none, some


def evaluate_claims(rows: list[dict], *, ordered: float = 0.9, disordered: float = 0.5,
                    min_moments: int = 1, eps: float | None = None) -> list[Claim]:
    """Evaluate claims (a)-(d) from summary rows (keys: setting, figure, n, level, phi_mean,
    phi_std, n_ordered, n_disordered; with ``eps``, n_ordered_eps and n_disordered_eps too).
    Several rows with the same setting are replicates: the claims then compare 95% intervals
    (see the module docstring)."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["setting"], []).append(r)
    k = min((len(g) for g in groups.values()), default=1)
    first = {key: g[0] for key, g in groups.items()}
    by_fig: dict[int, list[str]] = {}
    for key, r in first.items():
        by_fig.setdefault(int(r["figure"]), []).append(key)
    for f in by_fig:
        by_fig[f].sort(key=lambda key: first[key]["level"])

    def vals(key: str, stat: str) -> list[float]:
        return [float(r[stat]) for r in groups[key]]

    claims = []

    # (a)
    if rows:
        th = f"ordered phi >= {ordered:g}, disordered phi < {disordered:g}, >= {min_moments} " \
             "samples each"
        ok, none, some = _moments_check(groups, "n_ordered", "n_disordered", min_moments)
        meas = "; ".join(
            f"{key}: {np.mean(vals(key, 'n_ordered')):.0f} ordered, "
            f"{np.mean(vals(key, 'n_disordered')):.0f} disordered" + (" (mean)" if k > 1 else "")
            for key in groups)
        if none:
            meas += f" (missing in: {', '.join(none)})"
        if some:
            meas += f" (only in some seeds: {', '.join(some)})"
        det = {"failing": none, "partial": some}
        verdict = _verdict(ok, k)
        have_eps = eps is not None and all("n_ordered_eps" in r for r in rows)
        if have_eps:
            ok_e, none_e, some_e = _moments_check(groups, "n_ordered_eps", "n_disordered_eps",
                                                  min_moments)
            det["eps"] = {"eps": eps, "agrees": ok_e, "failing": none_e, "partial": some_e}
            th += f"; and at the switching eps = {eps:g}: phi >= {1 - eps:g}, phi <= {eps:g}"
            meas += (f"; at eps = {eps:g}: " + ("all settings" if ok_e else
                     f"never in {', '.join(none_e) or '-'}"
                     + (f", some seeds only in {', '.join(some_e)}" if some_e else "")))
            verdict += f" at phi < {disordered:g}; {_verdict(ok_e, k)} at eps = {eps:g}"
        claims.append(Claim("a", f"every setting shows ordered (phi >= {ordered:g}) and "
                                 f"disordered (phi < {disordered:g}) moments, >= {min_moments} "
                                 "samples each", meas, ok, det, verdict, th))
    else:
        claims.append(Claim("a", "every setting shows ordered and disordered moments",
                            "no runs", None))

    # (b)
    parts, cis, det, frac = [], [], {}, []
    for f in (1, 2, 3):
        keys = by_fig.get(f, [])
        if len(keys) < 2:
            continue
        stds = [mean_ci(vals(key, "phi_std")) for key in keys]
        diffs = [_diff_ci(vals(b, "phi_std"), vals(a, "phi_std")) for a, b in zip(keys, keys[1:])]
        cis += diffs
        kk = min(len(groups[key]) for key in keys)
        held = [_strictly([groups[key][j]["phi_std"] for key in keys], True) for j in range(kk)]
        frac.append((sum(held), kk))
        det[f"fig{f}"] = {"n": [first[key]["n"] for key in keys],
                          "phi_std": [s[0] for s in stds],
                          "phi_std_ci": [[s[1], s[2]] for s in stds],
                          "diff_ci": [list(d) for d in diffs],
                          "seeds_in_order": sum(held), "seeds": kk,
                          "decreasing": _sign_verdict(diffs, True)}
        parts.append(f"Fig {f}: std(phi) = " + ", ".join(
            f"{_fmt_ci(*s)} (n={first[key]['n']})" for s, key in zip(stds, keys))
            + (f", order in {sum(held)}/{kk} seeds" if kk > 1 else ""))
    ok = _sign_verdict(cis, True) if cis else None
    claims.append(Claim("b", "higher density gives smaller fluctuations of phi "
                             "(std(phi) strictly decreasing in n within Figs 1, 2, 3)",
                        "; ".join(parts) or "Figs 1-3 not run", ok, det,
                        _verdict(ok, k) if cis else "not evaluated",
                        "each step in n: the 95% Welch interval of the change of std(phi) "
                        "below 0" if k > 1 else "std(phi) strictly decreasing"))

    # (c)
    hom = [key for key in by_fig.get(1, []) if first[key]["n"] == 40]
    het = [key for key in by_fig.get(3, []) if first[key]["n"] == 40]
    if hom and het:
        a, b = vals(hom[0], "phi_mean"), vals(het[0], "phi_mean")
        d = _diff_ci(a, b)
        ok = _sign_verdict([d], False)
        claims.append(Claim("c", "at n = 40 homogeneous radii order better than heterogeneous "
                                 "(mean phi of Fig 1 n = 40 > Fig 3 n = 40)",
                            f"mean phi homogeneous {_fmt_ci(*mean_ci(a))} vs heterogeneous "
                            f"{_fmt_ci(*mean_ci(b))}; difference {_fmt_ci(*d)}", ok,
                            {"homogeneous": float(np.mean(a)), "heterogeneous": float(np.mean(b)),
                             "diff_ci": list(d)}, _verdict(ok, k),
                            "difference of mean phi > 0 (its 95% interval)" if k > 1 else
                            "difference of mean phi > 0"))
    else:
        claims.append(Claim("c", "at n = 40 homogeneous radii order better than heterogeneous",
                            "Fig 1 or Fig 3 (n = 40) not run", None))

    # (d)
    keys = by_fig.get(4, [])
    if len(keys) >= 2:
        stds = [mean_ci(vals(key, "phi_std")) for key in keys]
        diffs = [_diff_ci(vals(b, "phi_std"), vals(a, "phi_std")) for a, b in zip(keys, keys[1:])]
        ok = _sign_verdict(diffs, False)
        claims.append(Claim("d", "larger Gaussian noise gives larger fluctuations "
                                 "(std(phi) strictly increasing with delta in Fig 4)",
                            "Fig 4: std(phi) = " + ", ".join(
                                f"{_fmt_ci(*s)} (delta={first[key]['level']:g})"
                                for s, key in zip(stds, keys)), ok,
                            {"delta": [first[key]["level"] for key in keys],
                             "phi_std": [s[0] for s in stds],
                             "diff_ci": [list(d) for d in diffs]}, _verdict(ok, k),
                            "each step in delta: the 95% Welch interval of the change of "
                            "std(phi) above 0" if k > 1 else "std(phi) strictly increasing"))
    else:
        claims.append(Claim("d", "larger Gaussian noise gives larger fluctuations",
                            "Fig 4 not run", None))
    return claims


#: The statistics ``aggregate_rows`` summarises over replicates.
CI_STATS = ("phi_mean", "phi_std", "frac_phi_lt_0.5", "frac_ordered", "frac_disordered",
            "n_ordered_eps", "n_disordered_eps", "excursions_lt_0.5", "switch_count",
            "switch_mean_duration", "switch_tail_rate", "spread_count", "spread_tail_rate",
            "frac_spread")


def aggregate_rows(rows: list[dict]) -> list[dict]:
    """One row per setting: its parameters, the number of seeds, and for each statistic of
    ``CI_STATS`` its mean over the replicates with the 95% t-interval (``_lo``, ``_hi``)."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["setting"], []).append(r)
    out = []
    for rs in groups.values():
        r0 = rs[0]
        row = {c: r0[c] for c in ("setting", "figure", "system", "n", "radius", "noise", "level",
                                  "outside") if c in r0}
        row["seeds"] = len(rs)
        for st in CI_STATS:
            if st in r0:
                m, lo, hi = mean_ci([r[st] for r in rs])
                row[st], row[f"{st}_lo"], row[f"{st}_hi"] = m, lo, hi
        out.append(row)
    return out


# ---- running -----------------------------------------------------------------------------

def _run_one(setting: Setting, steps: int, save_path: str | None) -> dict:
    """Worker: one run, B = 1. Returns the series as float32 and the run's seconds."""
    from vicsek_env.science.simulate import simulate

    t = time.perf_counter()
    res = simulate(setting.params, steps, batch=1, seed=setting.seed, record_dtype="float32",
                   out=save_path)
    return {"key": setting.run_id, "phi": res.phi[0], "d_theta": res.d_theta[0],
            "seconds": time.perf_counter() - t}


def run_settings(settings: list[Setting], steps: int, jobs: int | None = None,
                 save_dir: str | os.PathLike | None = None) -> dict[str, dict]:
    """Run every setting (in parallel over ``jobs`` spawned processes; 1: in this process)."""
    jobs = jobs or os.cpu_count() or 1
    # Biggest runs first, so the last to finish is short (the cost grows with n).
    order = sorted(settings, key=lambda s: -s.params.n)
    paths = {s.run_id: (str(Path(save_dir) / f"{s.run_id}.npz") if save_dir else None)
             for s in order}
    if jobs == 1 or len(order) == 1:
        return {s.run_id: _run_one(s, steps, paths[s.run_id]) for s in order}
    with ProcessPoolExecutor(max_workers=min(jobs, len(order)),
                             mp_context=get_context("spawn")) as pool:
        futs = [pool.submit(_run_one, s, steps, paths[s.run_id]) for s in order]
        out = [f.result() for f in futs]
    return {r["key"]: r for r in out}


@dataclass
class ReproduceReport:
    settings: list[Setting]
    rows: list[dict]
    claims: list[Claim]
    series: dict[str, dict]
    wall_seconds: float
    files: list[str]


def all_settings(opts: ReproduceOptions) -> list[Setting]:
    """Every run: the settings of replicate k = 0 .. n_seeds - 1 (base seed ``seed + k``)."""
    out = []
    for k in range(opts.n_seeds):
        out += [replace(s, replicate=k) for s in paper_settings(
            seed=opts.seed + k, fig4_n=opts.fig4_n, fig4_noise=opts.fig4_noise,
            figures=tuple(opts.figures))]
    return out


def reproduce(opts: ReproduceOptions) -> ReproduceReport:
    """Run the settings, write figures, summary.csv, claims.json, run_info.json."""
    opts.validate()
    t_start = time.perf_counter()
    settings = all_settings(opts)
    out = Path(opts.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    series = run_settings(settings, opts.n_steps, opts.jobs,
                          out / "runs" if opts.save_runs else None)
    # Summaries, claims and figures go into a staging folder and are moved into ``out``
    # only once all are written: an interrupted or failed rerun leaves the previous complete
    # result as it was, never a mix of the two runs' files.
    stage = staging_dir(out, "reproduce")
    try:
        rep = _finish(opts, settings, series, stage, t_start)
    except OSError as exc:  # the runs are done: never lose them
        shutil.rmtree(stage, ignore_errors=True)
        import tempfile

        alt = Path(tempfile.mkdtemp(prefix="vicsek-reproduce-"))
        try:
            _finish(opts, settings, series, alt, t_start)
        except OSError:
            raise OSError(exc.errno, f"could not write into {out} ({exc.strerror or exc}), "
                          f"nor into {alt}") from None
        raise OSError(exc.errno, f"could not write into {out} ({exc.strerror or exc}); the "
                      f"finished results are in {alt}") from None
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    moved = publish([Path(f) for f in rep.files], stage, out,
                    lambda m: print(m, file=sys.stderr), "vicsek reproduce")
    return replace(rep, files=[str(f) for f in moved])


def _finish(opts: ReproduceOptions, settings, series, out: Path, t_start: float
            ) -> ReproduceReport:
    """Summaries, claims and figures of the finished runs, written atomically into ``out``."""
    t_runs = time.perf_counter() - t_start
    rows = []
    for s in settings:
        r = series[s.run_id]
        b = opts.n_burn_in
        row = s.row_info(opts.eps) | {"steps": opts.n_steps, "burn_in": b}
        row |= summarize_series(r["phi"][b:], r["d_theta"][b:], eps=opts.eps,
                                ordered=opts.ordered, disordered=opts.disordered,
                                excursion_thresholds=tuple(opts.excursion_thresholds),
                                spread_threshold=opts.spread_threshold,
                                tail_quantile=opts.tail_quantile,
                                spread_tail_quantile=opts.spread_tail_quantile, t0=b)
        row["run_seconds"] = round(r["seconds"], 2)
        rows.append(row)
    claims = evaluate_claims(rows, ordered=opts.ordered, disordered=opts.disordered,
                             min_moments=opts.min_moments, eps=opts.eps)
    files = [str(_write_csv(out / "summary.csv", rows))]
    files.append(str(_write_csv(out / "summary_ci.csv", aggregate_rows(rows))))
    atomic_write_bytes(out / "claims.json",
                       json.dumps([asdict(c) for c in claims], indent=2).encode())
    files.append(str(out / "claims.json"))
    if opts.plots:
        files += _plot_all(settings, series, opts, out)
    wall = time.perf_counter() - t_start
    info = {"options": _jsonable(asdict(opts)), "steps": opts.n_steps,
            "seeds": {s.run_id: s.seed for s in settings}, "replicates": opts.n_seeds,
            "params": {s.key: s.params.to_dict() for s in settings},
            "outside": {s.key: hypotheses(s.params, opts.eps) for s in settings},
            "wall_seconds": round(wall, 2), "runs_wall_seconds": round(t_runs, 2),
            "jobs": opts.jobs or os.cpu_count()}
    atomic_write_bytes(out / "run_info.json", json.dumps(info, indent=2).encode())
    files.append(str(out / "run_info.json"))
    return ReproduceReport(settings, rows, claims, series, wall, files)


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _write_csv(path: Path, rows: list[dict]) -> Path:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    f = io.StringIO(newline="")
    w = csv.DictWriter(f, fieldnames=keys)
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return atomic_write_bytes(path, f.getvalue().encode())


def _savefig(fig, path: Path) -> None:
    """``fig.savefig`` atomically (``checkpoint.atomic_write``; the format from the suffix)."""
    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format=path.suffix.lstrip(".").lower()))


TABLE_COLUMNS = [("setting", "{}"), ("phi_mean", "{:.3f}"), ("phi_std", "{:.3f}"),
                 ("frac_phi_lt_0.5", "{:.3f}"), ("excursions_lt_0.5", "{}"),
                 ("excursions_lt_0.3", "{}"), ("switch_count", "{}"),
                 ("switch_mean_duration", "{:.0f}"), ("switch_tail_rate", "{:.2e}"),
                 ("spread_count", "{}"), ("spread_tail_rate", "{:.2e}")]


CI_COLUMNS = [("phi_mean", "{:.3f}"), ("phi_std", "{:.4f}"), ("frac_phi_lt_0.5", "{:.3f}"),
              ("switch_count", "{:.0f}"), ("switch_mean_duration", "{:.0f}"),
              ("switch_tail_rate", "{:.2e}"), ("spread_tail_rate", "{:.2e}")]


def _cell(r: dict, k: str, f: str) -> str:
    if k not in r:
        return "-"
    v = r[k]
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    lo, hi = r.get(f"{k}_lo"), r.get(f"{k}_hi")
    if lo is not None and not math.isnan(lo):
        return f"{f.format(v)} [{f.format(lo)}, {f.format(hi)}]"
    return f.format(v)


def format_table(rows: list[dict]) -> str:
    """The summary table: one line per run (rows of ``summarize_series``), or, for rows of
    ``aggregate_rows`` (several seeds), each statistic as mean [95% interval]. Settings
    outside a theorem's hypotheses are flagged in the last column (``outside``)."""
    agg = any("seeds" in r for r in rows)
    cols = ([("setting", "{}"), ("seeds", "{}")] + CI_COLUMNS) if agg else TABLE_COLUMNS
    cols = [(k, f) for k, f in cols if any(k in r for r in rows)]
    flag = any(r.get("outside") for r in rows)
    cells = [[k for k, _ in cols] + (["outside hypotheses"] if flag else [])]
    for r in rows:
        cells.append([_cell(r, k, f) for k, f in cols] + (
            [_short_flags(r.get("outside", ""))] if flag else []))
    cols = cols + ([("outside", "")] if flag else [])
    widths = [max(len(c[i]) for c in cells) for i in range(len(cols))]
    return "\n".join("  ".join(c[i].rjust(widths[i]) if i < len(cols) - flag else c[i]
                               for i in range(len(cols))) for c in cells)


def _short_flags(text: str) -> str:
    """The theorem labels of an ``outside`` cell ("" -> "-")."""
    return ", ".join(part.split(":")[0] for part in text.split("; ") if part) or "-"


def _envelope(x: np.ndarray, bins: int = 2000):
    """Per-bin min, max, mean of a long series (so short excursions stay visible)."""
    T = x.shape[0]
    k = max(1, math.ceil(T / bins))
    m = T // k
    xs = x[: m * k].reshape(m, k)
    t = (np.arange(m) * k + k / 2.0)
    return t, xs.min(1), xs.max(1), xs.mean(1)


def _plot_all(settings, series, opts: ReproduceOptions, out: Path) -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise ImportError("figures need matplotlib: pip install matplotlib") from exc
    files = []
    for fig_no in sorted({s.figure for s in settings}):
        ss = [s for s in settings if s.figure == fig_no and s.replicate == 0]
        fig, axes = plt.subplots(len(ss), 1, figsize=(9, 2.3 * len(ss)), sharex=True,
                                 squeeze=False)
        for ax, s in zip(axes[:, 0], ss):
            t, lo, hi, mean = _envelope(np.asarray(series[s.run_id]["phi"], float))
            ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.3, lw=0, label="min-max")
            ax.plot(t, mean, color="tab:blue", lw=0.6, label="mean")
            ax.set_ylim(0, 1.02)
            if opts.n_burn_in:
                ax.axvline(opts.n_burn_in, color="grey", ls=":", lw=0.8)
            ax.set_ylabel(r"$\varphi(t)$")
            ax.set_title(f"{s.label} (seed {s.seed})", fontsize=9)
        axes[-1, 0].set_xlabel("t (steps)")
        title = FIG_TITLES[fig_no]
        if fig_no == 4:
            title += f" ({opts.fig4_noise} delta = 0.06, 0.12, 0.18)"
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        p = out / f"fig{fig_no}.png"
        _savefig(fig, p)
        plt.close(fig)
        files.append(str(p))
    # survival functions of the switching cycles and of the spread recurrences, pooled over
    # the replicates of each setting, with the maximum-likelihood tails of tail_fit
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    b = opts.n_burn_in
    pooled: dict[str, list[list[np.ndarray]]] = {}
    for s in settings:
        r = series[s.run_id]
        times = b + np.arange(len(r["phi"]) - b)
        _, cyc = switching_stats(np.asarray(r["phi"][b:], float), opts.eps, times)
        _, gaps = recurrence_stats(np.asarray(r["d_theta"][b:], float), opts.spread_threshold,
                                   times)
        acc = pooled.setdefault(s.key, [[], []])
        acc[0].append(cyc)
        acc[1].append(gaps)
    floor: dict = {}
    for key, (cycs, gapss) in pooled.items():
        for ax, parts, q in zip(axes, (cycs, gapss),
                                (opts.tail_quantile, opts.spread_tail_quantile)):
            dur = np.concatenate(parts)
            if dur.size < 2:
                continue
            if q is None:
                fit = tail_fit(dur)
            else:
                t0 = float(np.floor(np.quantile(dur, q))) if q > 0 else 0.0
                fit = tail_fit(dur, t0=t0)
            plot_tail_fit(ax, dur, fit, label=key)
            _, sf = survival(dur)
            floor[ax] = min(floor.get(ax, 1.0), float(sf[-2]))
    axes[0].set_title(rf"switching cycles $\tau_{{2k+2}}-\tau_{{2k}}$ ($\epsilon$ = {opts.eps:g})",
                      fontsize=9)
    axes[1].set_title(r"gaps between $d_\theta \geq \pi$ recurrences", fontsize=9)
    for ax in axes:
        ax.set_yscale("log")
        if ax in floor:
            ax.set_ylim(0.3 * floor[ax], 1.5)
        ax.set_xlabel("t (steps)")
        ax.set_ylabel("P(D > t)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=5)
    rule = ("threshold t0 (dotted) by min KS distance, >= 50 excesses"
            if opts.tail_quantile is None else "threshold at the given quantile (dotted)")
    fig.suptitle("Empirical survival functions (pooled over seeds); dashed: maximum-likelihood "
                 f"geometric tails, shaded: 95% interval of the rate; {rule}", fontsize=8)
    fig.tight_layout()
    p = out / "survival.png"
    _savefig(fig, p)
    plt.close(fig)
    files.append(str(p))
    files.append(str(_plot_qq(pooled, opts, out)))
    return files


def _plot_qq(pooled: dict, opts: ReproduceOptions, out: Path) -> Path:
    """tail_qq.png: the goodness of fit of each tail of survival.png, as a Q-Q plot of the
    excesses over t0 against the fitted geometric law (on the diagonal: the fit holds)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for key, (cycs, gapss) in pooled.items():
        for ax, parts, q in zip(axes, (cycs, gapss),
                                (opts.tail_quantile, opts.spread_tail_quantile)):
            dur = np.concatenate(parts)
            if dur.size < 2:
                continue
            fit = tail_fit(dur) if q is None else tail_fit(
                dur, t0=float(np.floor(np.quantile(dur, q))) if q > 0 else 0.0)
            plot_tail_qq(ax, dur, fit, label=key)
    axes[0].set_title(rf"switching cycles ($\epsilon$ = {opts.eps:g}): excesses over $t_0$",
                      fontsize=9)
    axes[1].set_title(r"gaps between $d_\theta \geq \pi$ recurrences: excesses over $t_0$",
                      fontsize=9)
    for ax in axes:
        ax.set_xlabel("fitted geometric quantile (steps)")
        ax.set_ylabel("observed excess (steps)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=5)
        else:  # say why the panel is empty
            ax.text(0.5, 0.5, "no fit: fewer than 50 excesses in every setting\n(run longer)",
                    ha="center", va="center", transform=ax.transAxes, fontsize=8)
    fig.suptitle("Goodness of fit of the maximum-likelihood geometric tails (pooled over "
                 "seeds): Q-Q plot, dashed the diagonal", fontsize=8)
    fig.tight_layout()
    p = out / "tail_qq.png"
    _savefig(fig, p)
    plt.close(fig)
    return p


# ---- CLI ---------------------------------------------------------------------------------

def print_report(rep: ReproduceReport, opts: ReproduceOptions, file=None) -> None:
    file = file or sys.stdout
    k = opts.n_seeds
    print(f"vicsek reproduce: {len(rep.settings)} runs x {opts.n_steps} steps, B = 1, "
          f"{k} seed{'s' if k > 1 else ''} per setting, seeds "
          f"{', '.join(f'{s.run_id}={s.seed}' for s in rep.settings)}", file=file)
    print(format_table(aggregate_rows(rep.rows) if k > 1 else rep.rows), file=file)
    if k > 1:
        print("(mean over the seeds [95% t-interval])", file=file)
    flagged = {r["setting"]: r["outside"] for r in rep.rows if r.get("outside")}
    if flagged:
        print("outside a theorem's hypotheses:", file=file)
        for key, text in flagged.items():
            print(f"  {key}: {text}", file=file)
    print("\nclaims of the paper's Section sim, from these numbers:", file=file)
    for c in rep.claims:
        print(f"  ({c.name}) {c.statement}\n      threshold: {c.thresholds or '-'}\n"
              f"      measured: {c.measured}\n      -> {c.verdict.upper()}", file=file)
    print(f"\nwrote {', '.join(rep.files)}", file=file)
    print(f"wall time {rep.wall_seconds:.1f} s", file=file)


def main_options(opts: ReproduceOptions) -> int:
    """Run and print; the return code is 0 (claims that disagree are a finding, not an error)."""
    try:
        rep = reproduce(opts)
    except ValueError as exc:
        fail("vicsek reproduce", str(exc), 2)
    except OSError as exc:
        fail("vicsek reproduce", exc.strerror or str(exc), 1)
    if not opts.quiet:
        print_report(rep, opts)
    return 0


COMMAND = Command("reproduce", ReproduceOptions, main_options,
                  "rerun the paper's Figs 1-4 and check its claims", __doc__.split("\n\n")[0])
