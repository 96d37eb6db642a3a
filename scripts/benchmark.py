"""Speed of the simulator core (and, where present, the env layers): prints a table, or JSON.

Core cases (issue 2): one copy at n = 1e2 ... 1e6, density n / L^2 = 4, r = 1, v = 0.03,
eta = 0.5, periodic, System I, from a fixed seeded state; and a batch of 256 copies of n = 40.
Figures are agent-updates per second (n x B x steps / s), the median of ``--repeats`` timings,
for two entry points: ``run_steps`` (T steps in one numba call, the long-run path, its working
arrays kept from one timed call to the next in a ``RunScratch`` as ``vicsek simulate`` keeps
them) and ``step`` (one call per step, the env's path). When the PyPI package ``pyvicsek`` is installed its
kernel is timed on the same cases in the same run (its model uses vectorial noise, the same
neighbour work) and the ratio is printed. ``--load`` runs a busy process on one core during
the measurements, to show what a shared 2-core machine does to the numbers.

The controlled env at n = 40 (``vicsek/order-v1`` at eta = 0.5, the same env on every revision): the PettingZoo dict API (reset, then
steps with random actions drawn from the action spaces, env-steps/s; also at n = 1000, L = 25,
the same density as ``scripts/bench_env.py``'s case, timed from step 50 and, once the flock
has crowded, from step 600) and the batched engine
``ControlledVicsek(params, cfg, batch=64)`` (agent-steps/s). ``--baseline-rev REV`` times
the same two rows for git revision REV in the same run: REV is checked out into a temporary
``git worktree`` and both trees are timed in subprocesses (PYTHONPATH at each tree),
interleaved A, B, A, B, ... for ``--rounds`` rounds; it prints the medians and the ratio.

    python scripts/benchmark.py            # the table
    python scripts/benchmark.py --json     # machine-readable
    python scripts/benchmark.py --load     # with another process loading a core
    python scripts/benchmark.py --skip-core --baseline-rev 478f1c5   # env rows, A/B
    python scripts/benchmark.py --skip-core --torchrl-device cuda  # TorchRL rows on a GPU
    python scripts/benchmark.py --baseline-rev 99efc33 --threads --memory --skip-torchrl

``--baseline-rev`` also times core rows of both trees, interleaved (``CORE_SNIPPET``:
n = 1e4 at density 4 and 16, with and without d_theta, n = 1e6, 256 x 40 on one thread and on
all) and prints the issue's ratios for each side; ``--skip-core-ab`` leaves them out.
``--ratios N``: the issue's in-column ratios (rho 16 / rho 4, d_theta on / off, n = 1e6 /
n = 1e4) from N rounds in which each case is timed once, in turn, in this process; the median
of the rounds' ratios, with their range.
``--threads``: ``run_steps`` at 256 x 40, 8 x 1e4, one copy of 1e5 and of 1e6 (with
d_theta), the engine (B = 64), the PettingZoo env at n = 1000 and 1e4 and
``VicsekModel.step`` at n = 1e4 and 1e5 (``THREAD_ROWS``) with 1 and 2 threads, quiet and
with a busy loop on one core, the two timed in turn for ``--rounds`` rounds (the median of
the rounds' 2 / 1 ratios, with their range). ``--memory``: bytes per agent of the state and of ``run_steps``' working
set at n = 1e6, the peak RSS of ``simulate`` at n = 1e6, a recorded run's RSS over its records.

The TorchRL env (extra ``torchrl``; skipped when absent or with ``--skip-torchrl``):
``make_torchrl("vicsek/order-v1", num_envs=B, backend=...)`` at n = 40, B = 64 and B = 4096,
both backends (torch in ``--torchrl-dtype``, on ``--torchrl-device``), timed over
``step_and_maybe_reset`` (what the collectors call: step, observations, rewards, partial
resets) with fixed zero actions, in agent-steps/s; next to them ``VicsekVecEnv`` at B = 64 (extra
``train``) in the same run, and the ratio of the TorchRL numba row to it.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from vicsek_env import UniformNoise, VicsekModel, VicsekParams
from vicsek_env.cli import check_torch_device, parse
from vicsek_env.core.dynamics import RunScratch, initial_state, run_steps

DENSITY = 4.0
RADIUS = 1.0
SPEED = 0.03
ETA = 0.5


def _seconds(fn) -> float:
    """Wall time of one call of fn."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _median_rate(fn, work: float, repeats: int) -> float:
    return work / statistics.median(_seconds(fn) for _ in range(repeats))


def _steps_for(n: int, B: int, budget: float = 3e6) -> int:
    # At least 50 steps: the first step of a run sorts agents from their random initial
    # order (a cache-missing pass at large n), which a long run amortises.
    return max(50, int(budget / (n * B)))


def _fused_run(n: int, B: int, density: float = DENSITY, with_d_theta: bool = False):
    """``run_steps`` of T steps from a fixed seeded state, compiled and warmed:
    (the timed call, its agent-updates, T, params, increments)."""
    L = math.sqrt(n / density)
    params = VicsekParams(n=n, L=L, v=SPEED, radius=RADIUS, noise=UniformNoise(ETA))
    state = initial_state(params, np.random.default_rng(12345), B)  # VicsekModel's, seed 12345
    T = _steps_for(n, B)
    incs = params.noise.sample(np.random.default_rng(1), (T, B, n))
    scratch = RunScratch()  # kept across the timed calls, as a long run keeps it
    run_steps(state, params, incs[:2], with_d_theta=with_d_theta, scratch=scratch)  # compile

    def fused():
        run_steps(state, params, incs, with_d_theta=with_d_theta, scratch=scratch)

    return fused, n * B * T, T, params, incs


def _pyvicsek_run(n: int, B: int):
    """(T steps of pyvicsek's kernel on B models, their agent-updates), or None without
    pyvicsek (extra ``bench``)."""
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

    return run, n * B * T


def _rate_of(fn, work: float) -> float:
    return work / _seconds(fn)


def core_case(n: int, B: int, repeats: int, with_pyvicsek: bool = True) -> dict:
    """run_steps and single steps, medians of ``repeats``; with pyvicsek's kernel timed
    in the same rounds (ours, pyvicsek, ours, ...) and the ratio as the median of the
    rounds' ratios, so a burst of foreign load skews one round, not the figure."""
    fused, work, T, params, incs = _fused_run(n, B)
    model = VicsekModel(params, batch=B, seed=12345)  # the same state, one call per step
    model.step(incs[0])

    def stepwise():
        for t in range(T):
            model.step(incs[t])

    ref = _pyvicsek_run(n, B) if with_pyvicsek else None
    ours, theirs = [], []
    for _ in range(repeats):
        ours.append(_rate_of(fused, work))
        if ref is not None:
            theirs.append(_rate_of(*ref))
    ratios = [a / b for a, b in zip(ours, theirs)]
    return {
        "n": n,
        "B": B,
        "L": math.sqrt(n / DENSITY),
        "steps": T,
        "run_steps": statistics.median(ours),
        "step": _median_rate(stepwise, work, repeats),
        "pyvicsek": statistics.median(theirs) if theirs else None,
        "ratio_vs_pyvicsek": statistics.median(ratios) if ratios else None,
    }


# The controlled-env timing, run in this process and (``--baseline-rev``) in subprocesses for
# another revision, so it uses only names that exist in every layout: vicsek_env.make,
# vicsek_env.VicsekParams, vicsek_env.control.{ControlConfig, ControlledVicsek}.
ENV_SNIPPET = r"""
import json, sys, time
import numpy as np
import vicsek_env
from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek

# The same env on every revision: the order task at eta = 0.5 (order-v1 raised its default
# eta to 1.6; revisions before it only register order-v0).
ORDER = {"eta": 0.5}


def order_id():
    try:
        vicsek_env.make("vicsek/order-v1", n=2)
        return "vicsek/order-v1"
    except ValueError:
        return "vicsek/order-v0"


def env_runner(n=40, warm=50):
    # (run(m): m more steps of one env, env-steps per step). The id's density at every n
    # (L = 5 at n = 40; n = 1000 at L = 25, issue 12's case). ``warm`` steps run first:
    # the flock crowds as it orders (at n = 1000 the mean degree is 5 at reset, 12 after
    # 300 steps, 18 after 600), and the observation pass with it.
    env = vicsek_env.make(order_id(), n=n, L=5.0 * (n / 40) ** 0.5, max_steps=10**9, **ORDER)
    env.reset(seed=0)
    for k, a in enumerate(env.possible_agents):
        env.action_space(a).seed(k)
    # Random actions from the action spaces, drawn before timing: the policy costs nothing.
    acts = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(16)]
    done = [0]

    def run(m):
        for _ in range(m):
            env.step(acts[done[0] % 16])
            done[0] += 1
            if not env.agents:
                env.reset()

    run(warm)
    return run, 1


def engine_runner(B=64, n=40, **engine_kw):
    # (run(m), agent-steps per step) of one batched engine, warmed by 10 steps.
    eng = ControlledVicsek(VicsekParams(n=n, L=5.0), ControlConfig(), batch=B, **engine_kw)
    rng = np.random.default_rng(0)
    eng.reset(rng)
    acts = [rng.uniform(eng.action_low, eng.action_high, size=(B, n, eng.action_dim))
            for _ in range(8)]
    done = [0]

    def run(m):
        for _ in range(m):
            eng.step(acts[done[0] % 8], rng)
            done[0] += 1

    run(10)
    return run, B * n


def vecenv_runner(B=64, n=40):
    # (run(m), agent-steps per step) of one VecEnv, warmed by 10 steps.
    try:
        from vicsek_env.envs.vec_env import VicsekVecEnv
    except ImportError:  # revisions before the layered package
        from vicsek_env.vec_env import VicsekVecEnv

    venv = VicsekVecEnv(order_id(), B, n=n, seed=0, **ORDER)
    venv.reset()
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-0.3, 0.3, size=(B * n, 1)) for _ in range(8)]
    done = [0]

    def run(m):
        for _ in range(m):
            venv.step(acts[done[0] % 8])
            done[0] += 1

    run(10)
    return run, B * n


def rate_of(runner, steps):
    run, per = runner
    t0 = time.perf_counter()
    run(steps)
    return steps * per / (time.perf_counter() - t0)


def env_steps_per_s(steps, n=40, warm=50):
    return rate_of(env_runner(n, warm), steps)


def engine_agent_steps_per_s(steps, B=64, n=40, **engine_kw):
    return rate_of(engine_runner(B, n, **engine_kw), steps)


def vecenv_agent_steps_per_s(steps, B=64, n=40):
    return rate_of(vecenv_runner(B, n), steps)


#: Each env row's runner (``rate_of``'s first argument), built on demand.
ROW_RUNNERS = {"env_steps_per_s": lambda: env_runner(40, 50),
               "env_steps_per_s_n1000": lambda: env_runner(1000, 50),
               "env_steps_per_s_n1000_crowded": lambda: env_runner(1000, 600),
               "engine_agent_steps_per_s": engine_runner,
               "vecenv_agent_steps_per_s": vecenv_runner}


def row_steps(env_steps, engine_steps):
    # The steps of one timing of each row (the n = 1000 rows: a tenth of n = 40's, >= 50).
    k = max(50, env_steps // 10)
    return {"env_steps_per_s": env_steps, "env_steps_per_s_n1000": k,
            "env_steps_per_s_n1000_crowded": k, "engine_agent_steps_per_s": engine_steps,
            "vecenv_agent_steps_per_s": engine_steps}


def env_rows(env_steps, engine_steps):
    # One timing of each row that needs no extra (the VecEnv's needs ``train``).
    steps = row_steps(env_steps, engine_steps)
    return {key: rate_of(ROW_RUNNERS[key](), m) for key, m in steps.items()
            if key != "vecenv_agent_steps_per_s"}


if __name__ == "__main__":
    env_steps, engine_steps = int(sys.argv[1]), int(sys.argv[2])
    print(json.dumps({**env_rows(env_steps, engine_steps),
                      "vecenv_agent_steps_per_s": vecenv_agent_steps_per_s(engine_steps)}))
"""
#: The env rows (``ENV_SNIPPET``) and their units.
ENV_UNITS = {"env_steps_per_s": "env-steps/s", "env_steps_per_s_n1000": "env-steps/s",
             "env_steps_per_s_n1000_crowded": "env-steps/s",
             "engine_agent_steps_per_s": "agent-steps/s",
             "vecenv_agent_steps_per_s": "agent-steps/s"}
ENV_KEYS = tuple(ENV_UNITS)

# Core rows for --baseline-rev (names present in every layout: run_steps(..., with_d_theta=)).
CORE_SNIPPET = r"""
import json, math, sys, time
import numba
import numpy as np
from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.dynamics import initial_state, run_steps

try:  # the run's working arrays kept across the timed calls, where the tree has them
    from vicsek_env.core.dynamics import RunScratch
    KEEP = {"scratch": RunScratch()}
except ImportError:
    KEEP = {}


def rate(n, B, rho, arc, threads, budget=3e6, reps=3):
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    L = math.sqrt(n / rho)
    p = VicsekParams(n=n, L=L, v=0.03, radius=1.0, noise=UniformNoise(0.5))
    s = initial_state(p, np.random.default_rng(12345), B)
    T = max(20, int(budget / (n * B)))
    inc = p.noise.sample(np.random.default_rng(1), (T, B, n))
    run_steps(s, p, inc[:2], with_d_theta=arc, **KEEP)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        run_steps(s, p, inc, with_d_theta=arc, **KEEP)
        ts.append(time.perf_counter() - t0)
    return n * B * T / sorted(ts)[len(ts) // 2]


if __name__ == "__main__":
    max_n = int(sys.argv[1])
    cases = {"n=1e4 rho=4": (10**4, 1, 4, False), "n=1e4 rho=16": (10**4, 1, 16, False),
             "n=1e4 rho=4 d_theta": (10**4, 1, 4, True), "256x40 1 thread": (40, 256, 4, False),
             "n=1e6 rho=4": (10**6, 1, 4, False), "n=1e6 rho=4 d_theta": (10**6, 1, 4, True)}
    out = {}
    for name, (n, B, rho, arc) in cases.items():
        if n <= max_n:
            out[name] = rate(n, B, rho, arc, 1)
    out["256x40 all threads"] = rate(40, 256, 4, False, 64)
    print(json.dumps(out))
"""


def _env_rows_in(tree: Path, env_steps: int, engine_steps: int) -> dict:
    """One measurement of the controlled-env rows with the package of ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    # Run from a neutral folder so that neither tree shadows the other on the import path.
    out = subprocess.run([sys.executable, "-c", ENV_SNIPPET, str(env_steps), str(engine_steps)],
                         env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def controlled_case(repeats: int, env_steps: int, engine_steps: int) -> dict:
    """The controlled-env rows in this process: medians of ``repeats`` timings."""
    ns = _definitions(ENV_SNIPPET)
    runs = [ns["env_rows"](env_steps, engine_steps) for _ in range(repeats)]
    out = {"n": 40, "engine_B": 64,
           **{k: statistics.median(r[k] for r in runs) for k in runs[0]}}
    try:
        out["vecenv_agent_steps_per_s"] = statistics.median(
            ns["vecenv_agent_steps_per_s"](engine_steps) for _ in range(repeats))
    except ImportError:  # no stable-baselines3 (extra ``train``)
        pass
    return out


def _interleaved(rev: str, rounds: int, label: str, measure) -> tuple[str, dict]:
    """``measure(root) -> dict`` of this tree (A) and of git revision ``rev`` (B, checked out
    into a temporary worktree, removed afterwards), interleaved A, B, A, B, ... ``rounds``
    times. Returns (the revision's sha, {"A": [...], "B": [...]})."""
    here = Path(__file__).resolve().parent.parent
    sha, tree, cleanup = _worktree(here, rev)
    runs: dict = {"A": [], "B": []}
    try:
        for r in range(rounds):
            for side, root in (("A", here), ("B", tree)):
                runs[side].append(measure(root))
            print(f"  {label} round {r + 1}/{rounds}", file=sys.stderr)
    finally:
        cleanup()
    return sha, runs


def _worktree(here: Path, rev: str):
    """(sha, path, cleanup) of git revision ``rev`` of the repository at ``here`` checked
    out into a temporary worktree; ``cleanup()`` removes it."""
    sha = subprocess.run(["git", "-C", str(here), "rev-parse", "--verify", f"{rev}^{{commit}}"],
                         capture_output=True, text=True, check=True).stdout.strip()
    tree = Path(tempfile.mkdtemp(prefix="vicsek-baseline-")) / "tree"
    subprocess.run(["git", "-C", str(here), "worktree", "add", "--detach", str(tree), sha],
                   capture_output=True, text=True, check=True)

    def cleanup() -> None:
        subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(tree)],
                       capture_output=True, text=True)
        subprocess.run(["git", "-C", str(here), "worktree", "prune"], capture_output=True)

    return sha, tree, cleanup


#: A worker of ``paired_compare``: the env snippet's builders, each row's env or engine built
#: once (on its first block) and stepped on from block to block; reads "ROW STEPS" lines,
#: answers each with the rate of that block (a JSON line).
PAIRED_WORKER = ENV_SNIPPET.split("if __name__")[0] + r"""

import os

if len(sys.argv) > 1 and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {int(sys.argv[1])})  # both workers on one core: see _shared_core
built = {}
print(json.dumps({"ready": True}), flush=True)
for line in sys.stdin:
    key, m = line.split()
    try:
        if key not in built:
            built[key] = ROW_RUNNERS[key]()
        print(json.dumps({"rate": rate_of(built[key], int(m))}), flush=True)
    except ImportError:  # the VecEnv's row without stable-baselines3 (extra ``train``)
        print(json.dumps({"rate": None}), flush=True)
"""


def _shared_core() -> list[str]:
    """The worker's argument that pins it to this process's first core (Linux): the two
    workers take turns, so one core serves both, and a core slowed by another tenant of a
    shared VM slows both sides alike instead of one."""
    if not hasattr(os, "sched_getaffinity"):
        return []
    return [str(min(os.sched_getaffinity(0)))]


class _Worker:
    """One ``PAIRED_WORKER`` process on the package of ``tree``."""

    def __init__(self, tree: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", PAIRED_WORKER, *_shared_core()],
            env=dict(os.environ, PYTHONPATH=str(tree)),
            cwd=tempfile.gettempdir(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True)
        self._answer()  # the imports done

    def _answer(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"a benchmark worker exited with {self.proc.wait()}")
        return json.loads(line)

    def rate(self, key: str, steps: int) -> float | None:
        self.proc.stdin.write(f"{key} {steps}\n")
        self.proc.stdin.flush()
        return self._answer()["rate"]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def paired_blocks(env_steps: int, engine_steps: int) -> dict:
    """The steps of one block of each env row in ``paired_compare``: one timing's (the env
    snippet's ``row_steps``)."""
    return _definitions(ENV_SNIPPET)["row_steps"](env_steps, engine_steps)


def _definitions(snippet: str) -> dict:
    """The names a snippet defines (run in this process, its ``__main__`` part left out)."""
    ns: dict = {}
    exec(compile(snippet.split("if __name__")[0], "<snippet>", "exec"), ns)
    return ns


def paired_compare(rev: str, rounds: int, env_steps: int, engine_steps: int) -> dict:
    """The controlled-env rows of this tree (A) and of git revision ``rev`` (B), each in a
    worker of its own that keeps its envs from block to block; per round and row one block
    on each side, in turn (A, B, then B, A the next round), one side running at a time.
    Each block takes a fraction of a second, so a phase of the host that lasts longer
    slows both sides of a pair alike; ``baseline_compare``'s rounds are a fresh process
    per side, tens of seconds apart. Medians per side, A / B, and the median of the
    per-round ratios."""
    blocks = paired_blocks(env_steps, engine_steps)
    runs: dict = {"A": [], "B": []}

    def measure(workers: dict) -> None:
        for r in range(rounds):
            got: dict = {"A": {}, "B": {}}
            for key, m in blocks.items():
                for side in ("AB" if r % 2 == 0 else "BA"):
                    rate = workers[side].rate(key, m)
                    if rate is not None:
                        got[side][key] = rate
            for side in runs:
                runs[side].append(got[side])
            print(f"  paired round {r + 1}/{rounds}", file=sys.stderr)

    here = Path(__file__).resolve().parent.parent
    sha, tree, cleanup = _worktree(here, rev)
    workers: dict = {}
    try:
        # Each tree's kernels compiled (or loaded) and cached in a process of their own
        # first: a worker that compiles them itself ran the n = 1000 step 1.07x to 1.18x
        # slower than one that loads them (the same tree against itself), for good.
        for root in (here, tree):
            _env_rows_in(root, 50, 2)
        workers = {"A": _Worker(here), "B": _Worker(tree)}
        for key, m in blocks.items():  # build and warm every row before the first round
            for w in workers.values():
                w.rate(key, max(1, m // 10))
        measure(workers)
    finally:
        for w in workers.values():
            w.close()
        cleanup()
    keys = [k for k in ENV_UNITS if all(k in x for side in runs for x in runs[side])]
    out = {**_ab_summary(rev, sha, rounds, runs, keys), "method": "paired", "runs": runs}
    out["ratio_per_round_median"] = {
        k: statistics.median(a[k] / b[k] for a, b in zip(runs["A"], runs["B"])) for k in keys}
    return out


def _ab_summary(rev: str, sha: str, rounds: int, runs: dict, keys) -> dict:
    med = {side: {k: statistics.median(x[k] for x in runs[side]) for k in keys} for side in runs}
    return {"rev": rev, "sha": sha, "rounds": rounds, "current": med["A"], "baseline": med["B"],
            "ratio_current_over_baseline": {k: med["A"][k] / med["B"][k] for k in keys}}


def baseline_compare(rev: str, rounds: int, env_steps: int, engine_steps: int) -> dict:
    """The controlled-env rows of this tree (A) and of git revision ``rev`` (B), interleaved
    A, B, A, B, ... in fresh subprocesses; medians per side and A / B."""
    sha, runs = _interleaved(rev, rounds, "baseline",
                             lambda root: _env_rows_in(root, env_steps, engine_steps))
    return {**_ab_summary(rev, sha, rounds, runs, ENV_KEYS), "runs": runs}


def core_baseline_compare(rev: str, rounds: int, max_n: int) -> dict:
    """The A/B core rows (``CORE_SNIPPET``) of this tree and of ``rev``, interleaved."""

    def measure(root: Path) -> dict:
        out = subprocess.run([sys.executable, "-c", CORE_SNIPPET, str(max_n)],
                             env=dict(os.environ, PYTHONPATH=str(root)),
                             cwd=tempfile.gettempdir(), capture_output=True, text=True,
                             check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    sha, runs = _interleaved(rev, rounds, "core baseline", measure)
    return _ab_summary(rev, sha, rounds, runs, list(runs["A"][0]))


def _core_ratios(rates: dict) -> dict:
    """The issue's ratios from one side's core rows (time ratios, lower is better)."""
    out = {}
    r = rates
    if "n=1e4 rho=16" in r:
        out["time per update rho=16 / rho=4"] = r["n=1e4 rho=4"] / r["n=1e4 rho=16"]
    out["time with d_theta / without, n=1e4"] = r["n=1e4 rho=4"] / r["n=1e4 rho=4 d_theta"]
    if "n=1e6 rho=4" in r:
        out["time per update n=1e6 / n=1e4"] = r["n=1e4 rho=4"] / r["n=1e6 rho=4"]
        out["time with d_theta / without, n=1e6"] = r["n=1e6 rho=4"] / r["n=1e6 rho=4 d_theta"]
    out["256x40 all threads / 1 thread"] = r["256x40 all threads"] / r["256x40 1 thread"]
    return out


RATIO_CASES = {  # name: (n, density, with_d_theta)
    "n=1e4 rho=4": (10**4, 4.0, False), "n=1e4 rho=16": (10**4, 16.0, False),
    "n=1e4 rho=4 d_theta": (10**4, 4.0, True), "n=1e6 rho=4": (10**6, 4.0, False),
    "n=1e6 rho=4 d_theta": (10**6, 4.0, True)}
RATIOS = {  # the time ratios (lower is better): (slower case, reference case)
    "time per update rho=16 / rho=4": ("n=1e4 rho=16", "n=1e4 rho=4"),
    "time with d_theta / without, n=1e4": ("n=1e4 rho=4 d_theta", "n=1e4 rho=4"),
    "time per update n=1e6 / n=1e4": ("n=1e6 rho=4", "n=1e4 rho=4"),
    "time with d_theta / without, n=1e6": ("n=1e6 rho=4 d_theta", "n=1e6 rho=4")}


def interleaved_ratios(rounds: int, max_n: int = 10**6) -> dict:
    """The issue's in-column ratios with every case timed once per round, the cases in turn
    (A, B, C, A, B, C, ...), in this process, one thread: per round each ratio of the
    per-update times, then the median over rounds. A burst of foreign load slows the one
    case it hits in one round; medians of separately timed cases carry it into the ratio."""
    import numba

    numba.set_num_threads(1)
    runs = {}
    try:
        for name, (n, rho, arc) in RATIO_CASES.items():
            if n > max_n:
                continue
            fused, work, *_ = _fused_run(n, 1, rho, arc)
            runs[name] = (fused, work)
        per_update: dict = {name: [] for name in runs}
        for _ in range(rounds):
            for name, (fn, work) in runs.items():
                per_update[name].append(1.0 / _rate_of(fn, work))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    out: dict = {"rounds": rounds, "ns_per_update": {
        k: 1e9 * statistics.median(v) for k, v in per_update.items()}, "ratios": {}}
    for key, (slow, ref) in RATIOS.items():
        if slow in per_update and ref in per_update:
            per_round = [a / b for a, b in zip(per_update[slow], per_update[ref])]
            out["ratios"][key] = {"median": statistics.median(per_round),
                                  "min": min(per_round), "max": max(per_round)}
    return out


#: The rows of ``thread_scaling``: ("run", n, B, budget[, d_theta]), ``run_steps`` of about
#: ``budget`` agent-updates on 1 and on 2 threads; ("engine", mode), the engine with
#: ``threads=mode`` on 2 threads against the serial engine (``threads=False``) on 1; or
#: ("env", n, steps), the PettingZoo env as built (its one copy split over the cores by
#: default) on 1 and on 2 threads; or ("model", n, steps), ``VicsekModel.step`` as built
#: (the same default split, ``core.dynamics.threaded_form``) on 1 and on 2 threads.
THREAD_ROWS = {
    "run_steps 256x40": ("run", 40, 256, 3e6),
    "run_steps 8x1e4": ("run", 10**4, 8, 4e6),
    # One copy: its stages spread over the cores (core.dynamics.use_intra_threads).
    "run_steps 1x1e5": ("run", 10**5, 1, 4e6),
    "run_steps 1x1e6, d_theta": ("run", 10**6, 1, 2e7, True),
    "engine B=64 n=40, threads=True": ("engine", True),
    "engine B=64 n=40, threads=auto": ("engine", "auto"),
    # One copy, step by step: the engine's split step (control.engine.ThreadChoice).
    "PettingZoo n=1000": ("env", 1000, 300),
    "PettingZoo n=1e4": ("env", 10**4, 40),
    # One copy, step by step, the core alone (core.dynamics.threaded_form's split).
    "VicsekModel.step n=1e4": ("model", 10**4, 200),
    "VicsekModel.step n=1e5": ("model", 10**5, 20),
}


def thread_scaling(load: bool, rounds: int = 5, rows: dict | None = None) -> dict:
    """Each row of ``rows`` (default ``THREAD_ROWS``) with 1 thread, then with 2, in turn,
    ``rounds`` times in this process, the machine quiet or one core loaded: per row the
    median rates and the median (min, max) over rounds of each round's 2-thread / 1-thread
    ratio. Timed in turn, a burst of foreign load slows one timing of one round, not one
    whole column."""
    import numba

    ns = _definitions(CORE_SNIPPET)
    env_ns = _definitions(ENV_SNIPPET)

    def timed(what, k: int) -> float:
        numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
        if what[0] == "run":
            _, n, B, budget, *arc = what
            return ns["rate"](n, B, 4, bool(arc and arc[0]), k, budget=budget)
        if what[0] == "env":
            return env_ns["env_steps_per_s"](what[2], what[1])
        if what[0] == "model":
            return _model_rate(what[1], what[2])
        return _engine_rate(what[1] if k > 1 else False, 300)

    rows = THREAD_ROWS if rows is None else rows
    _compile_threaded(rows)
    busy = _start_busy() if load else None
    runs: dict = {name: ([], []) for name in rows}
    try:
        for _ in range(rounds):
            for name, what in rows.items():
                runs[name][0].append(timed(what, 1))
                runs[name][1].append(timed(what, 2))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        if busy is not None:
            _stop_busy(*busy)
    rates, ratios = {}, {}
    for name, (r1, r2) in runs.items():
        rates[f"{name}, 1 thr"] = statistics.median(r1)
        rates[f"{name}, 2 thr"] = statistics.median(r2)
        per_round = [b / a for a, b in zip(r1, r2)]
        ratios[name] = {"median": statistics.median(per_round), "min": min(per_round),
                        "max": max(per_round)}
    return {"threading_layer": _layer(), "load": load, "rounds": rounds, "rows": rates,
            "ratios_2_over_1": ratios}


def _compile_threaded(rows: dict) -> None:
    """Compile (or load) the threaded forms of the step-by-step rows before any timing.
    Their default picks a form per step from the load (``threading_layer.cores_crowded``),
    so a warm-up under a passing burst may leave the split kernel cold, and its first
    compile (some 20 s after an edit: the cache keys on every kernel source) would land in
    one timed loop. ``threads=True`` forces the split; the ``run`` rows need nothing (their
    timing is the median of 3 calls)."""
    import numba

    from vicsek_env import VicsekParams, make
    from vicsek_env.core.dynamics import VicsekModel

    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        for what in rows.values():
            if what[0] == "model":
                m = VicsekModel(VicsekParams(n=what[1], L=(what[1] / 4.0) ** 0.5), seed=0,
                                threads=True)
                m.step()
            elif what[0] == "env":
                n = what[1]
                env = make("vicsek/order-v1", n=n, L=5.0 * (n / 40) ** 0.5, eta=0.5,
                           threads=True)
                env.reset(seed=0)
                env.step({a: env.action_space(a).sample() for a in env.agents})
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def _model_rate(n: int, steps: int, rho: float = 4.0) -> float:
    """Agent-updates/s of ``VicsekModel.step`` (its noise included) at density ``rho``,
    threads as built (the default)."""
    from vicsek_env import VicsekParams
    from vicsek_env.core.dynamics import VicsekModel

    m = VicsekModel(VicsekParams(n=n, L=(n / rho) ** 0.5), seed=0)
    for _ in range(3):
        m.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        m.step()
    return steps * n / (time.perf_counter() - t0)


def _engine_rate(mode, steps: int, B: int = 64, n: int = 40) -> float:
    """Agent-steps/s of ``ControlledVicsek(threads=mode)``: the env snippet's own timing."""
    return _definitions(ENV_SNIPPET)["engine_agent_steps_per_s"](steps, B, n, threads=mode)


def _layer() -> str:
    import numba

    try:
        return numba.threading_layer()
    except ValueError:
        return "not initialised"


MEM_SNIPPET = r"""
import json, resource, sys
import numpy as np
from vicsek_env import UniformNoise, VicsekParams


def _status(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def rss():
    # Peak RSS since the last reset() (Linux: VmHWM after clear_refs), else the process peak.
    return _status("VmHWM:")


def reset():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass
    return _status("VmRSS:")


what = sys.argv[1]
out = {}
if what == "layers":
    from vicsek_env.core.dynamics import initial_state, run_steps
    n = 10**6
    p = VicsekParams(n=n, L=500.0, v=0.03, radius=1.0, noise=UniformNoise(0.5))
    inc = p.noise.sample(np.random.default_rng(1), (1, 1, n))
    run_steps(initial_state(p, np.random.default_rng(0), 1), p, inc, with_d_theta=True)
    base = reset()
    s = initial_state(p, np.random.default_rng(0), 1)
    out["state"] = (rss() - base) / n
    base = reset()
    run_steps(s, p, inc, with_d_theta=True)
    out["run_steps working set"] = (rss() - base) / n
    from vicsek_env.science import simulate as sim
    out["noise chunk (at most CHUNK_BYTES)"] = getattr(sim, "CHUNK_BYTES", None)
elif what == "simulate_1e6":
    from vicsek_env.science.simulate import simulate
    p = VicsekParams(n=10**6, L=500.0, v=0.03, radius=1.0, noise=UniformNoise(0.5))
    simulate(p, 24, seed=0)
    out["peak RSS bytes"] = rss()
elif what == "records":
    from vicsek_env.science.simulate import simulate
    p = VicsekParams(n=10, L=1.6, v=0.03, radius=1.0, noise=UniformNoise(0.5))
    simulate(p, 10, seed=0)
    base = reset()
    r = simulate(p, 3_000_000, seed=0)
    rec = r.phi.nbytes + r.d_theta.nbytes
    out["records bytes"] = rec
    out["peak RSS growth / records"] = (rss() - base) / rec
print(json.dumps(out))
"""


def memory_rows(tree: Path | None = None) -> dict:
    """Bytes per agent of the core layers at n = 1e6, the peak RSS of ``simulate`` at
    n = 1e6 and of a recorded run over its records, each in a fresh process."""
    root = tree or Path(__file__).resolve().parent.parent
    out = {}
    for what in ("layers", "simulate_1e6", "records"):
        res = subprocess.run([sys.executable, "-c", MEM_SNIPPET, what],
                             env=dict(os.environ, PYTHONPATH=str(root)),
                             cwd=tempfile.gettempdir(), capture_output=True, text=True,
                             check=True)
        out.update(json.loads(res.stdout.strip().splitlines()[-1]))
    return out


def _timed_rate(fn, steps: int, work: float, warm: int = 3) -> float:
    for _ in range(warm):
        fn()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps * work / (time.perf_counter() - t0)


def torchrl_rows(device: str = "cpu", dtype: str = "float64", n: int = 40,
                 batches: tuple[int, ...] = (64, 4096), seconds: float = 2.0) -> dict | None:
    """Agent-steps/s of the TorchRL env (both backends) and of VicsekVecEnv (B = 64)."""
    try:
        import torch

        from vicsek_env.envs.torchrl_env import make_torchrl
    except ImportError:
        return None
    out: dict = {"n": n, "device": device, "dtype": dtype, "rows": []}
    for B in batches:
        for backend in ("numba", "torch"):
            dev = device if backend == "torch" else "cpu"
            env = make_torchrl("vicsek/order-v1", num_envs=B, backend=backend, device=dev,
                               dtype=dtype, n=n, seed=0, eta=0.5)
            td = env.reset()
            td.set(("agents", "action"), torch.zeros((B, n, env.action_dim), device=dev))
            box = [td]

            def one(env=env, box=box):
                _, box[0] = env.step_and_maybe_reset(box[0])

            t0 = time.perf_counter()
            one()
            if dev.startswith("cuda"):
                torch.cuda.synchronize()
            per = max(time.perf_counter() - t0, 1e-6)
            steps = int(min(max(seconds / per, 3), 2000))
            rate = _timed_rate(one, steps, B * n)
            if dev.startswith("cuda"):
                t0 = time.perf_counter()
                for _ in range(steps):
                    one()
                torch.cuda.synchronize()
                rate = steps * B * n / (time.perf_counter() - t0)
            out["rows"].append({"env": "TorchRL", "backend": backend, "device": dev, "B": B,
                                "steps": steps, "agent_steps_per_s": rate})
    try:
        from vicsek_env.envs.vec_env import VicsekVecEnv
    except ImportError:
        return out
    venv = VicsekVecEnv("vicsek/order-v1", 64, n=n, seed=0, eta=0.5)
    venv.reset()
    zeros = np.zeros((64 * n, 1))
    rate = _timed_rate(lambda: venv.step(zeros), 200, 64 * n)
    out["rows"].append({"env": "VicsekVecEnv", "backend": "numba", "device": "cpu", "B": 64,
                        "steps": 200, "agent_steps_per_s": rate})
    tl = next(r for r in out["rows"] if r["backend"] == "numba" and r["B"] == 64)
    out["torchrl_numba_over_vecenv_B64"] = tl["agent_steps_per_s"] / rate
    return out


def _busy(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def _start_busy():
    """A process holding one core with a busy loop (``--load``, ``--threads``' loaded half),
    running before this returns: (its stop event, the process) for ``_stop_busy``."""
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    proc = ctx.Process(target=_busy, args=(stop,), daemon=True)
    proc.start()
    time.sleep(0.5)
    return stop, proc


def _stop_busy(stop, proc) -> None:
    stop.set()
    proc.join()


#: The device types ``torch.device`` accepts (checked without importing torch).
TORCH_DEVICE_TYPES = ("cpu", "cuda", "ipu", "xpu", "mkldnn", "opengl", "opencl", "ideep", "hip",
                      "ve", "fpga", "maia", "xla", "lazy", "vulkan", "mps", "meta", "hpu", "mtia",
                      "privateuseone")


@dataclass
class Args:
    json: bool = False
    """print JSON instead of a table"""
    repeats: int = 5
    """timings per case (the median is reported)"""
    max_n: int = 10**6
    """largest single-copy n"""
    pyvicsek_max_n: int = 10**5
    """largest n timed with pyvicsek (its large cases are slow)"""
    load: bool = False
    """load one core with a busy process"""
    skip_env: bool = False
    """core only"""
    skip_core: bool = False
    """no core cases (the env rows only, e.g. with --baseline-rev)"""
    env_steps: int = 2000
    """PettingZoo env steps per controlled-env timing (n = 40)"""
    engine_steps: int = 100
    """batched engine steps (B = 64, n = 40) per timing"""
    baseline_rev: str | None = None
    """also time the controlled-env rows of git revision REV, interleaved"""
    rounds: int = 5
    """rounds of --baseline-rev (A, B in turn) and of --threads (1, 2 threads in turn)"""
    paired: bool = False
    """with --baseline-rev: the env rows in two long-lived workers (this tree, REV) that
    take turns in blocks of a fraction of a second, so that the host's slow phases hit both
    sides alike (``paired_compare``; take 15 rounds or more)"""
    core_ab_max_n: int = 10**6
    """largest n of the A/B core rows of --baseline-rev"""
    skip_core_ab: bool = False
    """with --baseline-rev: the env rows only"""
    ratios: int = 0
    """rounds of the issue's in-column ratios (rho 16 / rho 4, d_theta on / off, n = 1e6 /
    n = 1e4), their cases timed in turn each round in this process; 0: not measured"""
    threads: bool = False
    """thread scaling (1 and 2 threads), quiet and with one core loaded"""
    memory: bool = False
    """bytes per agent of each layer, simulate's peak RSS at n = 1e6"""
    skip_torchrl: bool = False
    """no TorchRL env rows"""
    torchrl_device: str = "cpu"
    """device of the TorchRL torch-backend rows (cpu, cuda)"""
    torchrl_dtype: Literal["float64", "float32"] = "float64"
    """dtype of the TorchRL torch-backend rows"""

    def validate(self) -> None:
        """Refuse counts that would fail after minutes of timing (a median of nothing)."""
        for name, low in (("repeats", 1), ("max_n", 100), ("pyvicsek_max_n", 0),
                          ("env_steps", 1), ("engine_steps", 1), ("rounds", 1),
                          ("core_ab_max_n", 100), ("ratios", 0)):
            value = getattr(self, name)
            if value < low:
                raise ValueError(f"--{name.replace('_', '-')} = {value} is invalid: must be "
                                 f">= {low}")
        if self.paired and not self.baseline_rev:
            raise ValueError("--paired is invalid without --baseline-rev: it says how the "
                             "A/B of that revision runs")
        self.check_torchrl_device()

    def check_torchrl_device(self) -> None:
        """Refuse a --torchrl-device that is not a torch device string, before any timing.
        When the TorchRL rows run, torch parses it (imported only then) and a CUDA device
        must exist here; when they do not (--skip-env, --skip-torchrl) it is checked by its
        form alone (torch is not imported)."""
        value = self.torchrl_device
        if value == "cpu":
            return  # the default: the rows are skipped quietly without torch
        name = "--torchrl-device"
        if self.skip_env or self.skip_torchrl:
            m = re.fullmatch(r"([a-z_]+)(?::(\d+))?", value)
            if m is None or m.group(1) not in TORCH_DEVICE_TYPES:
                raise ValueError(f"{name} {value!r} is invalid: must be a torch device, e.g. "
                                 "cpu, cuda, cuda:0")
            return
        check_torch_device(name, value, need_cuda=True,
                           missing="the TorchRL rows need the torchrl extra: pip install -e "
                                   "'.[torchrl]'; or give --skip-torchrl",
                           fallback=" (or --skip-torchrl)")


def main(argv: list[str] | None = None) -> int:
    args = parse(Args, argv, prog="benchmark.py", description=__doc__.splitlines()[0],
                 validate=True)

    busy = _start_busy() if args.load else None

    cases = [(n, 1) for n in (10**2, 10**3, 10**4, 10**5, 10**6) if n <= args.max_n]
    cases.append((40, 256))
    if args.skip_core:
        cases = []
    rows = []
    for n, B in cases:
        row = core_case(n, B, args.repeats if n < 10**6 else max(1, args.repeats // 2),
                        with_pyvicsek=n <= args.pyvicsek_max_n)
        rows.append(row)
        if not args.json:
            print(f"  measured n={n} B={B}", file=sys.stderr)
    per_agent = {r["n"]: 1.0 / r["run_steps"] for r in rows if r["B"] == 1}
    result: dict = {"core": rows, "load": bool(args.load)}
    if 10**4 in per_agent and 10**6 in per_agent:
        result["time_per_agent_1e6_over_1e4"] = per_agent[10**6] / per_agent[10**4]

    if not args.skip_env:
        result["controlled"] = controlled_case(args.repeats, args.env_steps, args.engine_steps)
        if not args.json:
            print("  measured the controlled env, n=40", file=sys.stderr)
    if args.baseline_rev:
        compare = paired_compare if args.paired else baseline_compare
        result["baseline"] = compare(args.baseline_rev, args.rounds, args.env_steps,
                                     args.engine_steps)
        if not args.skip_core_ab:
            result["core_baseline"] = core_baseline_compare(args.baseline_rev, args.rounds,
                                                            args.core_ab_max_n)
    if args.ratios:
        result["ratios"] = interleaved_ratios(args.ratios, args.max_n)
    if args.threads:
        result["threads"] = [thread_scaling(False, args.rounds),
                             thread_scaling(True, args.rounds)]
    if args.memory:
        result["memory"] = memory_rows()
    if not args.skip_env and not args.skip_torchrl:
        tr = torchrl_rows(args.torchrl_device, args.torchrl_dtype)
        if tr is not None:
            result["torchrl"] = tr
    if not args.skip_env and not args.skip_core:
        for name in ("bench_env", "bench_vecenv"):
            try:
                mod = __import__(name)  # a sibling script: scripts/ is first on the import path when run
            except ImportError:
                continue
            if hasattr(mod, "measure"):
                result[name] = mod.measure()
    if busy is not None:
        _stop_busy(*busy)

    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    if rows:
        print(f"\nSimulator core, System I, periodic, density {DENSITY}, r={RADIUS}, "
              f"v={SPEED}, eta={ETA}{' (one core loaded)' if args.load else ''}")
        print(f"{'n':>9} {'B':>5} {'steps':>6} {'run_steps /s':>14} {'step /s':>12} "
              f"{'pyvicsek /s':>12} {'ratio':>7}")
    for r in rows:
        pv = f"{r['pyvicsek']:.3g}" if r["pyvicsek"] else "-"
        ratio = f"{r['ratio_vs_pyvicsek']:.1f}x" if r["ratio_vs_pyvicsek"] else "-"
        print(f"{r['n']:>9} {r['B']:>5} {r['steps']:>6} {r['run_steps']:>14.3g} "
              f"{r['step']:>12.3g} {pv:>12} {ratio:>7}")
    if "time_per_agent_1e6_over_1e4" in result:
        print(f"time per agent, n=1e6 over n=1e4: {result['time_per_agent_1e6_over_1e4']:.2f}x")
    if "controlled" in result:
        c = result["controlled"]
        print("\nControlled env, vicsek/order-v1, n = 40 (random actions)")
        print(f"  PettingZoo dict API:        {c['env_steps_per_s']:>10.4g} env-steps/s")
        print(f"  PettingZoo dict API n=1000: {c['env_steps_per_s_n1000']:>10.4g} env-steps/s")
        print(f"  the same from step 600:     {c['env_steps_per_s_n1000_crowded']:>10.4g} "
              "env-steps/s (the flock crowded)")
        print(f"  ControlledVicsek, B = 64:   {c['engine_agent_steps_per_s']:>10.4g} "
              "agent-steps/s")
        if "vecenv_agent_steps_per_s" in c:
            print(f"  VicsekVecEnv, B = 64:       {c['vecenv_agent_steps_per_s']:>10.4g} "
                  "agent-steps/s (observations and rewards included)")
    if "baseline" in result:
        bl = result["baseline"]
        paired = bl.get("method") == "paired"
        how = "rounds of paired blocks in two workers" if paired else "interleaved rounds"
        print(f"\nA/B, this tree (A) vs {bl['rev']} ({bl['sha'][:10]}) (B), {bl['rounds']} "
              f"{how}, medians:")
        for key, unit in ENV_UNITS.items():
            if key not in bl["current"]:
                continue
            a, b = bl["current"][key], bl["baseline"][key]
            per_round = (f", per round {bl['ratio_per_round_median'][key]:.3f}x" if paired
                         else "")
            print(f"  {key:<29} A {a:>10.4g}   B {b:>10.4g}   A/B "
                  f"{bl['ratio_current_over_baseline'][key]:.2f}x{per_round}  ({unit})")
    if "core_baseline" in result:
        cb = result["core_baseline"]
        print(f"\nA/B core rows (run_steps, agent-updates/s), this tree (A) vs {cb['rev']} "
              f"({cb['sha'][:10]}) (B), {cb['rounds']} interleaved rounds, medians:")
        for k in cb["current"]:
            print(f"  {k:<24} A {cb['current'][k]:>10.4g}   B {cb['baseline'][k]:>10.4g}   "
                  f"A/B {cb['ratio_current_over_baseline'][k]:.2f}x")
        for side, name in (("current", "A"), ("baseline", "B")):
            rat = _core_ratios(cb[side])
            print(f"  ratios {name}: " + ", ".join(f"{k} {v:.2f}" for k, v in rat.items()))
    if "ratios" in result:
        ra = result["ratios"]
        print(f"\nThe issue's ratios, cases timed in turn, {ra['rounds']} rounds, one thread "
              "(median of the rounds' ratios, min to max):")
        for k, v in ra["ns_per_update"].items():
            print(f"  {k:<24} {v:>8.1f} ns per update")
        for k, v in ra["ratios"].items():
            print(f"  {k:<36} {v['median']:.2f}  ({v['min']:.2f} to {v['max']:.2f})")
    if "threads" in result:
        for t in result["threads"]:
            print(f"\nThreads ({t['threading_layer']}), "
                  f"{'one core loaded by a busy loop' if t['load'] else 'quiet'}, "
                  f"{t['rounds']} rounds timing 1 and 2 threads in turn (medians):")
            for k, v in t["rows"].items():
                print(f"  {k:<40} {v:>10.4g} /s")
            for k, v in t["ratios_2_over_1"].items():
                print(f"  2 thr / 1 thr, {k:<32} {v['median']:.2f}  ({v['min']:.2f} to "
                      f"{v['max']:.2f})")
    if "memory" in result:
        m = result["memory"]
        print("\nMemory: " + ", ".join(
            f"{k} {v:.4g}" + (" B/agent" if k in ("state", "run_steps working set") else "")
            for k, v in m.items() if v is not None))
    if "torchrl" in result:
        tr = result["torchrl"]
        print(f"\nTorchRL env, vicsek/order-v1, n = {tr['n']}, step_and_maybe_reset, zero actions "
              f"(torch backend: {tr['dtype']})")
        print(f"  {'env':<13} {'backend':<7} {'device':<7} {'B':>5} {'agent-steps/s':>14}")
        for r in tr["rows"]:
            print(f"  {r['env']:<13} {r['backend']:<7} {r['device']:<7} {r['B']:>5} "
                  f"{r['agent_steps_per_s']:>14.4g}")
        if "torchrl_numba_over_vecenv_B64" in tr:
            print(f"  TorchRL (numba) / VicsekVecEnv at B = 64: "
                  f"{tr['torchrl_numba_over_vecenv_B64']:.2f}")
    for key in ("bench_env", "bench_vecenv"):
        if key in result:
            print(f"\n{key}: {json.dumps(result[key])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
