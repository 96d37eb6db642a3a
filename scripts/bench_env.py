"""Speed of the PettingZoo env through its dict API: env-steps per second.

Cases: ``vicsek/order-v1`` (System I, periodic, r = 1, v = 0.03, eta = 0.5, delta = eta / 4,
uniform b) with K = 8, observations, rewards and infos built every step, at n = 40 (L = 5, the
id's default) and n = 1000 at the same density (L = 5 sqrt(n / 40)). Actions are fixed
random dicts of float32 arrays (drawn once, cycled), so the policy costs nothing. Each figure
is the median over ``--repeats`` timed runs (after a warm-up). Targets (issue 12): at least
15,000 env-steps/s at n = 40 and 1,500 at n = 1000 (issue 4's first bar was 5,000 at n = 40).

    python scripts/bench_env.py           # a table
    python scripts/bench_env.py --json    # machine-readable
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

import vicsek_env.registry as registry
from vicsek_env.cli import parse

CASES = ((40, 2000), (1000, 40))  # (n, steps per timed run)
#: env-steps/s to reach per n (issue 12).
TARGETS = {40: 15000, 1000: 1500}


@dataclass
class Args:
    json: bool = False
    """print JSON instead of a table"""
    repeats: int = 5
    """timed runs per case (the figure is their median)"""


def _actions(env, rng: np.random.Generator, k: int = 8) -> list[dict]:
    lo, hi = env.core.action_low, env.core.action_high
    return [{a: rng.uniform(lo, hi).astype(np.float32) for a in env.possible_agents}
            for _ in range(k)]


def measure_case(n: int, steps: int, repeats: int = 5, K: int = 8) -> dict:
    L = 5.0 * math.sqrt(n / 40.0)
    env = registry.make("vicsek/order-v1", n=n, L=L, K=K, max_steps=10**9)
    env.reset(seed=0)
    acts = _actions(env, np.random.default_rng(0))
    for k in range(20):  # warm-up: compiled kernels, caches
        env.step(acts[k % len(acts)])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            env.step(acts[k % len(acts)])
        times.append((time.perf_counter() - t0) / steps)
    t = statistics.median(times)
    return {"n": n, "L": L, "K": K, "steps": steps, "repeats": repeats,
            "env_steps_per_s": 1.0 / t, "us_per_step": t * 1e6,
            "agent_steps_per_s": n / t, "best_env_steps_per_s": 1.0 / min(times)}


def measure(repeats: int = 5) -> dict:
    """All cases, as a JSON-able dict (``scripts/benchmark.py`` folds this in)."""
    rows = [measure_case(n, steps, repeats) for n, steps in CASES]
    targets = {40: TARGETS[40], 1000: TARGETS[1000]}
    return {"env": "vicsek/order-v1", "api": "pettingzoo parallel dict", "cases": rows,
            "target_env_steps_per_s_n40": TARGETS[40],
            "target_env_steps_per_s_n1000": TARGETS[1000],
            "meets_target": all(r["env_steps_per_s"] >= targets[r["n"]] for r in rows)}


def main(argv: list[str] | None = None) -> int:
    args = parse(Args, argv, prog="bench_env.py", description=(__doc__ or "").splitlines()[0])
    if args.repeats < 1:
        print(f"bench_env.py: --repeats = {args.repeats} is invalid: must be >= 1",
              file=sys.stderr)
        return 2
    result = measure(args.repeats)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print("PettingZoo dict API, vicsek/order-v1, K = 8, obs + rewards + infos every step "
          f"(median of {args.repeats})")
    print(f"{'n':>6} {'L':>7} {'env-steps/s':>12} {'us/step':>9} {'agent-steps/s':>14}")
    for r in result["cases"]:
        print(f"{r['n']:>6} {r['L']:>7.2f} {r['env_steps_per_s']:>12.0f} "
              f"{r['us_per_step']:>9.1f} {r['agent_steps_per_s']:>14.3g}")
    print(f"targets >= {TARGETS[40]} env-steps/s at n = 40, >= {TARGETS[1000]} at n = 1000: "
          f"{'met' if result['meets_target'] else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
