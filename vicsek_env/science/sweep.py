"""``vicsek sweep``: a grid of long runs (system, n, L or density, v, radius, noise, seeds),
each point a checkpointed ``simulate`` run, on a local process pool or a Ray cluster.

The grid is ``SweepConfig``: from flags (``--n 100 400 --eta 0.5 1.0 1.5 --seeds 3``) or a TOML
file (``--config grid.toml``, its keys the field names, at the top level or under ``[sweep]``;
a flag that differs from its default wins over the file). Every combination of the tuple
fields is a point; each point runs ``seeds`` seeds (``seed``, ``seed + 1``, ...). Exactly one of
``L`` and ``density`` (rho = n / L^2, so L = sqrt(n / rho)) gives the box.

Each (point, seed) is one ``vicsek_env.science.simulate.simulate`` run with its own checkpoint
directory under ``out_dir/points/<id>.ckpt`` (``checkpoint_every``) and its summary written to
``out_dir/points/<id>.json`` when it finishes. A sweep started again skips the finished points
(their JSON matches their parameters) and resumes the others from their checkpoints, so an
interrupted sweep loses at most ``checkpoint_every`` steps per running point.

Execution: a local spawned process pool (``jobs``) by default; with ``--address`` the points
are ``ray.remote`` tasks on a Ray cluster (``auto``, ``ray://host:10001``, or ``local`` for a
local Ray with ``jobs`` CPUs); Ray does the scheduling. Ray is the optional extra ``ray``.

Output: ``results.csv`` (or ``results.parquet`` with ``--format parquet``, pyarrow imported
only then), one tidy row per (point, seed): every parameter, the seed, the
steps and burn-in, mean and std of phi, <phi^2>, <phi^4>, the susceptibility
chi = n (<phi^2> - <phi>^2), the Binder cumulant G = 1 - <phi^4> / (3 <phi^2>^2), the number of
switches of `result_1` at ``eps`` and the mean cycle, the d_theta >= pi fraction and the
run's seconds; ``phase.png``: phi, chi and G against the noise, one line per (system, n, ...),
mean over the seeds with 95% t-intervals as error bars; ``sweep_info.json``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Literal, get_type_hints

import numpy as np

from vicsek_env.cli import Command, UsageError, check_output_dir, fail
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import UniformRadius, VicsekParams
from vicsek_env.science.checkpoint import atomic_write_bytes

__all__ = ["SweepConfig", "Point", "grid_points", "point_stats", "run_point", "run_sweep",
           "load_config", "COMMAND", "RESULT_COLUMNS"]

_FORMAT = 1


@dataclass
class SweepConfig:
    """The grid and how to run it (``vicsek sweep``)."""

    config: str | None = None
    """TOML file with the grid (keys: these field names; top level or a [sweep] table); a flag
    that differs from its default wins over the file"""
    system: tuple[Literal["I", "II"], ...] = ("I",)
    """systems: I (atan2, Vicsek) and/or II (linear mean)"""
    boundary: Literal["periodic", "open"] = "periodic"
    """periodic box of side L, or the open plane"""
    n: tuple[int, ...] = (100,)
    """numbers of agents"""
    L: tuple[float, ...] = ()
    """box sides (give L or density, not both)"""
    density: tuple[float, ...] = (4.0,)
    """densities rho = n / L^2 (L = sqrt(n / rho)); ignored when L is given"""
    v: tuple[float, ...] = (0.03,)
    """speeds per step"""
    radius: tuple[float, ...] = (1.0,)
    """interaction radii r (with radius_max: the lower end of U[r, radius_max])"""
    radius_max: float | None = None
    """if given, per-agent radii uniform on [radius, radius_max]"""
    noise: Literal["uniform", "gaussian"] = "uniform"
    """the noise law"""
    eta: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    """uniform noise: half-widths of [-eta, eta] (radians), the swept noise size"""
    sigma: tuple[float, ...] = ()
    """gaussian noise: standard deviations (radians), the swept noise size (required)"""
    steps: int = 10_000
    """steps per run"""
    burn_in: int | None = None
    """steps left out of the statistics (None: 10% of steps)"""
    seeds: int = 3
    """seeds per point: seed, seed + 1, ..."""
    seed: int = 0
    """first seed"""
    eps: float = 0.1
    """switching thresholds of result_1: phi >= 1 - eps and phi <= eps"""
    checkpoint_every: int = 0
    """checkpoint each run every that many steps (0: steps // 4, at least 1000)"""
    jobs: int | None = None
    """local worker processes (None: all cores); with --address local, Ray's CPUs"""
    address: str | None = None
    """run on Ray: a cluster address ('auto', 'ray://host:10001') or 'local' (a local Ray)"""
    out_dir: str = "runs/sweep"
    """where points/, results.csv, phase.png and sweep_info.json go"""
    fresh: bool = False
    """discard finished points and checkpoints under out_dir/points and start afresh"""
    plots: bool = True
    """write phase.png (--no-plots: none)"""
    format: Literal["csv", "parquet"] = "csv"
    """results table: results.csv, or results.parquet (needs pyarrow)"""
    quiet: bool = False
    """no progress bar, no table"""

    @property
    def n_burn_in(self) -> int:
        return self.steps // 10 if self.burn_in is None else self.burn_in

    @property
    def levels(self) -> tuple[float, ...]:
        """The noise sizes swept: eta (uniform) or sigma (gaussian)."""
        return self.eta if self.noise == "uniform" else self.sigma

    def validate(self) -> SweepConfig:
        """Every check before any work; raises UsageError (one line, exit 2)."""
        if self.config is not None:
            load_config(self)  # the file's errors first
        c = resolved(self)
        for name, lo in (("steps", 1), ("seeds", 1), ("seed", 0), ("checkpoint_every", 0)):
            v = getattr(c, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise UsageError(f"--{name.replace('_', '-')} {v!r} is invalid: must be an "
                                 f"integer >= {lo}")
        if c.jobs is not None and (not isinstance(c.jobs, int) or c.jobs < 1):
            raise UsageError(f"--jobs {c.jobs!r} is invalid: must be an integer >= 1")
        if not (0 <= c.n_burn_in < c.steps):
            raise UsageError(f"--burn-in {c.burn_in!r} is invalid: must lie in [0, steps)")
        if not (0 < c.eps < 0.5):
            raise UsageError(f"--eps {c.eps!r} is invalid: must lie in (0, 0.5)")
        if c.noise == "gaussian" and not c.sigma:
            raise UsageError("--noise gaussian needs --sigma S [S ...] (the standard deviations;"
                             " --eta is the uniform half-width)")
        if c.noise == "uniform" and c.sigma:
            raise UsageError("--sigma does not apply to --noise uniform (its width is --eta)")
        default = SweepConfig()
        if c.noise == "gaussian" and c.eta != default.eta:
            raise UsageError(f"--eta {' '.join(map(str, c.eta))} does not apply to --noise "
                             "gaussian (its sizes are --sigma): drop --eta")
        if c.L and c.density != default.density:
            raise UsageError(f"--density {' '.join(map(str, c.density))} does not apply with "
                             f"--L {' '.join(map(str, c.L))}: give --L or --density, not both")
        for name in ("system", "n", "v", "radius"):
            if not getattr(c, name):
                raise UsageError(f"--{name} is empty: give at least one value")
        if not c.levels:
            raise UsageError("--eta is empty: give at least one noise size")
        if not c.L and not c.density:
            raise UsageError("give --L or --density")
        if not c.L:
            for rho in c.density:
                if not (math.isfinite(rho) and rho > 0) or not math.isfinite(
                        math.sqrt(max(c.n) / rho)) or math.sqrt(min(c.n) / rho) <= 0:
                    raise UsageError(f"--density {rho!r} is invalid: must be a finite number > 0"
                                     " (L = sqrt(n / density) finite and > 0)")
        if c.address is not None and not c.address:
            raise UsageError("--address '' is invalid: 'local', 'auto' or a cluster address")
        try:
            pts = grid_points(c)
        except ValueError as exc:
            from vicsek_env.science.simulate import _as_flags

            raise UsageError(_as_flags(str(exc), None)) from None
        if len(pts) > 100_000:
            raise UsageError(f"the grid has {len(pts)} runs: more than 100000")
        if c.format == "parquet":
            try:
                _pyarrow()
            except ImportError as exc:
                raise UsageError(str(exc)) from None
        out = check_output_dir("--out-dir", c.out_dir)
        # What the sweep will write there, checked now: not after every point has run.
        pdir = out / "points"
        if pdir.exists() and not pdir.is_dir():
            raise UsageError(f"--out-dir {str(c.out_dir)!r} is invalid: {str(pdir)!r} is a file; "
                             "the sweep keeps its points in that directory")
        # results and sweep_info are written beside and renamed over (the folder's write
        # permission is what counts, checked above); phase.png is written in place.
        names = [f"results.{c.format}", "sweep_info.json"] + (["phase.png"] if c.plots else [])
        for name in names:
            target = out / name
            why = ("a directory" if target.is_dir() else
                   "a file that is not writable" if name == "phase.png" and target.exists()
                   and not os.access(target, os.W_OK) else None)
            if why:
                raise UsageError(f"--out-dir {str(c.out_dir)!r} is invalid: the sweep writes "
                                 f"{str(target)!r}, which is {why}; remove it or choose another "
                                 "--out-dir")
        return self


_TUPLES = {f.name for f in fields(SweepConfig)
           if str(f.type).startswith("tuple")}
_HINTS = get_type_hints(SweepConfig)


def load_config(cfg: SweepConfig) -> dict:
    """The TOML file's grid as field values (tuples for the grid axes); UsageError when the
    file cannot be read or names an unknown field."""
    import tomllib

    try:
        with open(cfg.config, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise UsageError(f"--config {cfg.config!r}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config {cfg.config!r} is not valid TOML: {exc}") from None
    data = data.get("sweep", data)
    if not isinstance(data, dict):
        raise UsageError(f"--config {cfg.config!r}: sweep = {data!r} is invalid: must be a "
                         "table of the grid's keys")
    names = {f.name for f in fields(SweepConfig)} - {"config"}
    out = {}
    for k, v in data.items():
        key = k.replace("-", "_")
        if key not in names:
            raise UsageError(f"--config {cfg.config!r}: unknown key {k!r}; known: "
                             f"{', '.join(sorted(names))}")
        out[key] = _toml_value(cfg.config, k, v, _HINTS[key])
    return out


def _toml_value(path: str, key: str, value, hint):
    """``value`` of the TOML key ``key`` checked against the field's type ``hint`` (a tuple
    field takes one value or a list), as the field holds it; UsageError (one line) else."""
    import typing

    def kind_of(tp) -> tuple[str, Callable[[object], bool]]:
        args = typing.get_args(tp)
        if typing.get_origin(tp) is Literal:
            return (" or ".join(map(repr, args)),
                    lambda x: any(type(x) is type(a) and x == a for a in args))
        if tp is bool:
            return "true or false", lambda x: isinstance(x, bool)
        if tp is int:
            return "an integer", lambda x: isinstance(x, int) and not isinstance(x, bool)
        if tp is float:
            return "a number", lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
        if tp is str:
            return "a string", lambda x: isinstance(x, str)
        non_none = [a for a in args if a is not type(None)]  # X | None: TOML has no null
        if len(non_none) == 1:
            return kind_of(non_none[0])
        raise TypeError(f"no TOML check for {tp!r}")  # pragma: no cover - a new field type

    def bad(want: str):
        raise UsageError(f"--config {path!r}: {key} = {value!r} is invalid: must be {want}")

    if typing.get_origin(hint) is tuple:
        want, ok = kind_of(typing.get_args(hint)[0])
        items = value if isinstance(value, list) else [value]
        if not all(ok(x) for x in items):
            bad(f"{want}, or a list of them")
        return tuple(items)
    want, ok = kind_of(hint)
    if not ok(value):
        bad(want)
    return value


def resolved(cfg: SweepConfig) -> SweepConfig:
    """The config with its TOML file merged in (flags that differ from the default win)."""
    if cfg.config is None:
        return cfg
    default = SweepConfig()
    merged = {k: v for k, v in load_config(cfg).items() if getattr(cfg, k) == getattr(default, k)}
    return replace(cfg, **merged)


@dataclass(frozen=True)
class Point:
    """One run of the sweep: its parameters, seed and id (a readable name and a hash)."""

    params: VicsekParams
    seed: int
    steps: int
    burn_in: int
    eps: float
    info: dict

    @property
    def id(self) -> str:
        key = json.dumps({"p": self.params.to_dict(), "seed": self.seed, "steps": self.steps,
                          "burn_in": self.burn_in, "eps": self.eps, "f": _FORMAT},
                         sort_keys=True)
        h = hashlib.sha1(key.encode()).hexdigest()[:10]
        i = self.info
        return (f"{i['system']}_n{i['n']}_L{i['L']:.4g}_{i['noise']}{i['level']:g}"
                f"_s{self.seed}_{h}")


def grid_points(cfg: SweepConfig) -> list[Point]:
    """Every (point, seed) of the grid, in grid order (ValueError for bad parameters)."""
    cfg = resolved(cfg)
    out = []
    boxes = [("L", x) for x in cfg.L] if cfg.L else [("density", x) for x in cfg.density]
    for system, n, (kind, box), v, r, level in itertools.product(
            cfg.system, cfg.n, boxes, cfg.v, cfg.radius, cfg.levels):
        L = float(box) if kind == "L" else math.sqrt(n / float(box))
        noise = UniformNoise(float(level)) if cfg.noise == "uniform" else \
            GaussianNoise(std=float(level))
        radius = float(r) if cfg.radius_max is None else UniformRadius(float(r), cfg.radius_max)
        params = VicsekParams(n=int(n), system=system, boundary=cfg.boundary, L=L, v=float(v),
                              radius=radius, noise=noise)
        info = {"system": system, "boundary": cfg.boundary, "n": int(n), "L": L,
                "density": n / L**2, "v": float(v), "radius": float(r),
                "radius_max": cfg.radius_max, "noise": cfg.noise, "level": float(level)}
        for k in range(cfg.seeds):
            out.append(Point(params, cfg.seed + k, cfg.steps, cfg.n_burn_in, cfg.eps, info))
    return out


def point_stats(phi: np.ndarray, d_theta: np.ndarray, n: int, eps: float) -> dict:
    """The statistics of one run's series (after the burn-in)."""
    from vicsek_env.science.switching import switching_stats

    phi = np.asarray(phi, float)
    m1, m2, m4 = float(phi.mean()), float(np.mean(phi**2)), float(np.mean(phi**4))
    sw, cycles = switching_stats(phi, eps)
    return {"phi_mean": m1, "phi_std": float(phi.std()), "phi2": m2, "phi4": m4,
            "chi": n * (m2 - m1 * m1), "binder": 1.0 - m4 / (3.0 * m2 * m2) if m2 > 0 else math.nan,
            "switch_count": sw.n_times, "switch_cycles": sw.n_durations,
            "switch_mean_cycle": sw.mean_duration,
            "frac_spread": float(np.mean(np.asarray(d_theta) >= math.pi))}


def run_point(point: Point, points_dir: str, checkpoint_every: int) -> dict:
    """Run one point (resuming its checkpoint) unless its summary exists; return its row."""
    from vicsek_env.science.simulate import simulate

    d = Path(points_dir)
    done = d / f"{point.id}.json"
    if done.exists():
        try:
            row = json.loads(done.read_text())
            if row.get("id") == point.id:
                return row | {"skipped": True}
        except (OSError, ValueError):
            pass
    t = time.perf_counter()
    res = simulate(point.params, point.steps, batch=1, seed=point.seed, record_dtype="float32",
                   checkpoint_dir=d / f"{point.id}.ckpt", checkpoint_every=checkpoint_every,
                   resume=True)
    b = point.burn_in
    row = {"id": point.id} | point.info | {"seed": point.seed, "steps": point.steps,
                                           "burn_in": b, "eps": point.eps}
    row |= point_stats(res.phi[0][b:], res.d_theta[0][b:], point.params.n, point.eps)
    row["seconds"] = round(time.perf_counter() - t, 3)
    atomic_write_bytes(done, json.dumps(row).encode())
    _remove_tree(d / f"{point.id}.ckpt")
    return row | {"skipped": False}


def _remove_tree(p: Path) -> None:
    import shutil

    shutil.rmtree(p, ignore_errors=True)


RESULT_COLUMNS = ["system", "boundary", "n", "L", "density", "v", "radius", "radius_max",
                  "noise", "level", "seed", "steps", "burn_in", "eps", "phi_mean", "phi_std",
                  "phi2", "phi4", "chi", "binder", "switch_count", "switch_cycles",
                  "switch_mean_cycle", "frac_spread", "seconds", "id"]


def _progress(total: int, quiet: bool):
    if quiet:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="sweep points", unit="run", file=sys.stderr)


def _run_local(points, points_dir, ck_every, jobs, bar) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    rows = []
    if jobs == 1:
        for p in points:
            rows.append(run_point(p, points_dir, ck_every))
            if bar is not None:
                bar.update(1)
        return rows
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        futs = [pool.submit(run_point, p, points_dir, ck_every) for p in points]
        for f in as_completed(futs):
            rows.append(f.result())
            if bar is not None:
                bar.update(1)
    return rows


def _run_ray(points, points_dir, ck_every, address, jobs, bar) -> list[dict]:
    try:
        import ray
    except ImportError as exc:
        raise ImportError("--address needs Ray: pip install 'vicsek-env[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        if address == "local":
            ray.init(num_cpus=jobs or os.cpu_count() or 1, include_dashboard=False,
                     log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(run_point)
        pending = [task.remote(p, points_dir, ck_every) for p in points]
        rows = []
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            rows += ray.get(ready)
            if bar is not None:
                bar.update(len(ready))
        return rows
    finally:
        if started:
            ray.shutdown()


@dataclass
class SweepReport:
    rows: list[dict]
    ran: int
    skipped: int
    wall_seconds: float
    files: list[str]


def run_sweep(cfg: SweepConfig) -> SweepReport:
    """Run (or resume) the sweep; write results.csv (or .parquet), phase.png,
    sweep_info.json."""
    cfg.validate()
    cfg = resolved(cfg)
    t0 = time.perf_counter()
    out = Path(cfg.out_dir)
    pdir = out / "points"
    if cfg.fresh:
        _remove_tree(pdir)
    pdir.mkdir(parents=True, exist_ok=True)
    points = grid_points(cfg)
    ck_every = cfg.checkpoint_every or max(cfg.steps // 4, 1000)
    # biggest first, so the last to finish is short
    order = sorted(points, key=lambda p: -p.params.n)
    bar = _progress(len(order), cfg.quiet)
    try:
        if cfg.address is None:
            jobs = min(cfg.jobs or os.cpu_count() or 1, len(order))
            rows = _run_local(order, str(pdir), ck_every, jobs, bar)
        else:
            rows = _run_ray(order, str(pdir), ck_every, cfg.address, cfg.jobs, bar)
    finally:
        if bar is not None:
            bar.close()
    by_id = {r["id"]: r for r in rows}
    rows = [by_id[p.id] for p in points]  # grid order
    skipped = sum(bool(r.pop("skipped", False)) for r in rows)
    files = [str(_write_results(out / f"results.{cfg.format}", rows, cfg.format))]
    if cfg.plots:
        files.append(str(plot_phase(rows, out / "phase.png")))
    wall = time.perf_counter() - t0
    info = {"config": asdict(cfg), "runs": len(rows), "ran": len(rows) - skipped,
            "skipped": skipped, "wall_seconds": round(wall, 2),
            "executor": "ray " + cfg.address if cfg.address else f"local pool ({cfg.jobs})"}
    atomic_write_bytes(out / "sweep_info.json", json.dumps(info, indent=2).encode())
    files.append(str(out / "sweep_info.json"))
    return SweepReport(rows, len(rows) - skipped, skipped, wall, files)


def _pyarrow():
    """pyarrow and pyarrow.parquet, imported only for ``--format parquet``."""
    try:
        import pyarrow
        import pyarrow.parquet as pq
    except ImportError as exc:
        from vicsek_env.extras import EXTRAS, missing_extra

        if "parquet" in EXTRAS:
            raise missing_extra("--format parquet", "parquet", exc) from None
        raise ImportError("--format parquet needs pyarrow: pip install pyarrow (or use "
                          "--format csv)") from None
    return pyarrow, pq


def _write_results(path: Path, rows: list[dict], fmt: str = "csv") -> Path:
    if fmt == "parquet":
        pa, pq = _pyarrow()
        cols = {k: [r.get(k) for r in rows] for k in RESULT_COLUMNS}
        # radius_max is null without a radius distribution: give the column its type anyway
        types = {"radius_max": pa.float64()}
        table = pa.table({k: pa.array(v, type=types.get(k)) for k, v in cols.items()})
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        return atomic_write_bytes(path, buf.getvalue().to_pybytes())
    f = io.StringIO(newline="")
    w = csv.DictWriter(f, fieldnames=RESULT_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.8g}" if isinstance(v, float) else ("" if v is None else v))
                    for k, v in r.items()})
    return atomic_write_bytes(path, f.getvalue().encode())


def _series_key(r: dict) -> tuple:
    return (r["system"], r["n"], round(r["density"], 6), r["v"], r["radius"], r["radius_max"])


def plot_phase(rows: list[dict], path: Path) -> Path:
    """phi, chi and G against the noise size, one line per (system, n, density, v, radius):
    the mean over the seeds with its 95% t-interval as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vicsek_env.science.reproduce import _savefig, mean_ci

    groups: dict[tuple, dict[float, list[dict]]] = {}
    for r in rows:
        groups.setdefault(_series_key(r), {}).setdefault(r["level"], []).append(r)
    noise = rows[0]["noise"] if rows else "uniform"
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for key, by_level in groups.items():
        system, n, rho, v, r, rmax = key
        levels = sorted(by_level)
        label = f"System {system}, N = {n}, rho = {rho:.3g}" + (
            f", v = {v:g}" if len({k[3] for k in groups}) > 1 else "") + (
            f", r = {r:g}" if len({k[4] for k in groups}) > 1 else "")
        for ax, stat in zip(axes, ("phi_mean", "chi", "binder")):
            cis = [mean_ci([x[stat] for x in by_level[lv]]) for lv in levels]
            m = np.array([c[0] for c in cis])
            lo = np.array([c[1] for c in cis])
            hi = np.array([c[2] for c in cis])
            err = np.where(np.isfinite(lo), np.vstack((m - lo, hi - m)), 0.0)
            ax.errorbar(levels, m, yerr=err, marker="o", ms=3, capsize=2, lw=0.9, label=label)
    xl = r"noise half-width $\eta$" if noise == "uniform" else r"noise std $\sigma$"
    for ax, yl in zip(axes, (r"$\langle\varphi\rangle$",
                             r"$\chi = N(\langle\varphi^2\rangle - \langle\varphi\rangle^2)$",
                             r"$G = 1 - \langle\varphi^4\rangle / 3\langle\varphi^2\rangle^2$")):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
    axes[0].legend(fontsize=7)
    seeds = max((len(v) for g in groups.values() for v in g.values()), default=0)
    fig.suptitle(f"vicsek sweep: mean over {seeds} seeds, error bars 95% t-intervals",
                 fontsize=10)
    fig.tight_layout()
    _savefig(fig, path)
    plt.close(fig)
    return path


def format_results(rows: list[dict]) -> str:
    """Per (series, noise): the means over the seeds of phi, chi, G, switches."""
    from vicsek_env.science.reproduce import mean_ci

    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_series_key(r) + (r["level"],), []).append(r)
    lines = [f"{'system':>6} {'n':>5} {'rho':>6} {'noise':>6} {'seeds':>5} {'phi':>16} "
             f"{'chi':>16} {'G':>16} {'switches':>9}"]
    for key, rs in groups.items():
        cells = []
        for st in ("phi_mean", "chi", "binder"):
            m, lo, hi = mean_ci([r[st] for r in rs])
            cells.append(f"{m:.3f}+-{(hi - lo) / 2:.3f}" if math.isfinite(lo) else f"{m:.3f}")
        lines.append(f"{key[0]:>6} {key[1]:>5} {key[2]:>6.3g} {key[-1]:>6g} {len(rs):>5} "
                     f"{cells[0]:>16} {cells[1]:>16} {cells[2]:>16} "
                     f"{np.mean([r['switch_count'] for r in rs]):>9.1f}")
    return "\n".join(lines)


def run_cli(cfg: SweepConfig) -> int:
    prog = "vicsek sweep"
    try:
        rep = run_sweep(cfg)
    except ImportError as exc:
        fail(prog, str(exc), 2)
    except ValueError as exc:
        fail(prog, str(exc), 2)
    except OSError as exc:
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        fail(prog, f"{exc.strerror or exc}{where}", 1)
    if not cfg.quiet:
        print(format_results(rep.rows))
        print(f"{len(rep.rows)} runs ({rep.ran} run now, {rep.skipped} already finished); "
              f"wrote {', '.join(rep.files)}; wall time {rep.wall_seconds:.1f} s")
    return 0


COMMAND = Command("sweep", SweepConfig, run_cli,
                  "a grid of long runs (local pool or Ray) -> results.csv, phase.png",
                  __doc__.split("\n\n")[0])
