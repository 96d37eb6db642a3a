"""Speed of the simulator core (and, where present, the env layers): prints a table, or JSON.

Core cases (issue 2): one copy at n = 1e2 ... 1e6, density n / L^2 = 4, r = 1, v = 0.03,
eta = 0.5, periodic, System I, from a fixed seeded state; and a batch of 256 copies of n = 40.
Figures are agent-updates per second (n x B x steps / s), the median of ``--repeats`` timings,
for two entry points: ``run_steps`` (T steps in one numba call, the long-run path) and ``step``
(one call per step, the env's path). When the PyPI package ``pyvicsek`` is installed its
kernel is timed on the same cases in the same run (its model uses vectorial noise, the same
neighbour work) and the ratio is printed. ``--load`` runs a busy process on one core during
the measurements, to show what a shared 2-core machine does to the numbers.

    python scripts/benchmark.py            # the table
    python scripts/benchmark.py --json     # machine-readable
    python scripts/benchmark.py --load     # with another process loading a core
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from vicsek_env import UniformNoise, VicsekModel, VicsekParams  # noqa: E402
from vicsek_env.core.dynamics import run_steps  # noqa: E402

DENSITY = 4.0
RADIUS = 1.0
SPEED = 0.03
ETA = 0.5


def _median_rate(fn, work: float, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return work / statistics.median(times)


def _steps_for(n: int, B: int, budget: float = 3e6) -> int:
    # At least 50 steps: the first step of a run sorts agents from their random initial
    # order (a cache-missing pass at large n), which a long run amortises.
    return max(50, int(budget / (n * B)))


def core_case(n: int, B: int, repeats: int) -> dict:
    L = math.sqrt(n / DENSITY)
    params = VicsekParams(n=n, L=L, v=SPEED, radius=RADIUS, noise=UniformNoise(ETA))
    model = VicsekModel(params, batch=B, seed=12345)
    state = model.state
    T = _steps_for(n, B)
    incs = params.noise.sample(np.random.default_rng(1), (T, B, n))
    run_steps(state, params, incs[:1], with_d_theta=False)  # compile
    model.step(incs[0])

    def fused():
        run_steps(state, params, incs, with_d_theta=False)

    def stepwise():
        for t in range(T):
            model.step(incs[t])

    return {
        "n": n,
        "B": B,
        "L": L,
        "steps": T,
        "run_steps": _median_rate(fused, n * B * T, repeats),
        "step": _median_rate(stepwise, n * B * T, repeats),
    }


def pyvicsek_case(n: int, B: int, repeats: int) -> float | None:
    try:
        import vicsek as pv
    except ImportError:
        return None
    L = math.sqrt(n / DENSITY)
    models = []
    for b in range(B):
        parts = pv.initialize_random_particles(n, L, SPEED, 2, seed=100 + b)
        models.append(pv.Vicsek(length=L, particles=parts, interaction_range=RADIUS,
                                speed=SPEED, noise_factor=ETA, seed=b))
    T = max(2, _steps_for(n, B) // 8)
    for m in models:
        m.step()

    def run():
        for _ in range(T):
            for m in models:
                m.step()

    return _median_rate(run, n * B * T, repeats)


def _busy(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--max-n", type=int, default=10**6, help="largest single-copy n")
    ap.add_argument("--pyvicsek-max-n", type=int, default=10**5,
                    help="largest n timed with pyvicsek (its large cases are slow)")
    ap.add_argument("--load", action="store_true", help="load one core with a busy process")
    ap.add_argument("--skip-env", action="store_true", help="core only")
    args = ap.parse_args(argv)

    stop = None
    if args.load:
        ctx = mp.get_context("spawn")
        stop = ctx.Event()
        proc = ctx.Process(target=_busy, args=(stop,), daemon=True)
        proc.start()

    cases = [(n, 1) for n in (10**2, 10**3, 10**4, 10**5, 10**6) if n <= args.max_n]
    cases.append((40, 256))
    rows = []
    for n, B in cases:
        row = core_case(n, B, args.repeats if n < 10**6 else max(1, args.repeats // 2))
        ref = pyvicsek_case(n, B, max(1, args.repeats // 2)) if n <= args.pyvicsek_max_n else None
        row["pyvicsek"] = ref
        row["ratio_vs_pyvicsek"] = row["run_steps"] / ref if ref else None
        rows.append(row)
        if not args.json:
            print(f"  measured n={n} B={B}", file=sys.stderr)
    per_agent = {r["n"]: 1.0 / r["run_steps"] for r in rows if r["B"] == 1}
    result: dict = {"core": rows, "load": bool(args.load)}
    if 10**4 in per_agent and 10**6 in per_agent:
        result["time_per_agent_1e6_over_1e4"] = per_agent[10**6] / per_agent[10**4]

    if not args.skip_env:
        for name in ("bench_env", "bench_vecenv"):
            try:
                mod = __import__(name)
            except ImportError:
                continue
            if hasattr(mod, "measure"):
                result[name] = mod.measure()
    if stop is not None:
        stop.set()

    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"\nSimulator core, System I, periodic, density {DENSITY}, r={RADIUS}, v={SPEED}, "
          f"eta={ETA}{' (one core loaded)' if args.load else ''}")
    print(f"{'n':>9} {'B':>5} {'steps':>6} {'run_steps /s':>14} {'step /s':>12} "
          f"{'pyvicsek /s':>12} {'ratio':>7}")
    for r in rows:
        pv = f"{r['pyvicsek']:.3g}" if r["pyvicsek"] else "-"
        ratio = f"{r['ratio_vs_pyvicsek']:.1f}x" if r["ratio_vs_pyvicsek"] else "-"
        print(f"{r['n']:>9} {r['B']:>5} {r['steps']:>6} {r['run_steps']:>14.3g} "
              f"{r['step']:>12.3g} {pv:>12} {ratio:>7}")
    if "time_per_agent_1e6_over_1e4" in result:
        print(f"time per agent, n=1e6 over n=1e4: {result['time_per_agent_1e6_over_1e4']:.2f}x")
    for key in ("bench_env", "bench_vecenv"):
        if key in result:
            print(f"\n{key}: {json.dumps(result[key])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
