"""scripts/benchmark.py: the interleaved ratios and the refusal of bad counts (its timings
themselves are not tested: a timed test on a shared machine would only test the machine)."""

from __future__ import annotations

import math

import pytest
from extras import require
from script_loader import load_script


def _benchmark():
    return load_script("benchmark")


def test_interleaved_ratios_time_every_case_in_each_round():
    b = _benchmark()
    calls: list[str] = []
    real = b.run_steps

    scratches: dict[str, set] = {}

    def counting(state, params, inc, with_d_theta=False, scratch=None):
        case = f"{params.n} {params.L:.3f} {with_d_theta}"
        calls.append(f"{case} {inc.shape[0]}")
        scratches.setdefault(case, set()).add(id(scratch))
        assert isinstance(scratch, b.RunScratch)  # kept as a long run keeps it
        return real(state, params, inc, with_d_theta=with_d_theta, scratch=scratch)

    b.run_steps = counting
    out = b.interleaved_ratios(3, max_n=10**4)
    n1e4 = {k for k, (n, _, _) in b.RATIO_CASES.items() if n <= 10**4}
    assert set(out["ns_per_update"]) == n1e4
    assert set(out["ratios"]) == {"time per update rho=16 / rho=4",
                                  "time with d_theta / without, n=1e4"}
    for v in out["ratios"].values():
        assert v["min"] <= v["median"] <= v["max"] and math.isfinite(v["median"])
    assert all(0 < v < 1e6 for v in out["ns_per_update"].values())
    # One warm-up call per case, then the cases in turn: A, B, C, A, B, C, A, B, C.
    timed = [c for c in calls if not c.endswith(" 2")]
    assert len(timed) == 3 * len(n1e4)
    assert timed[: len(n1e4)] * 3 == timed
    # Each case's warm-up and timed calls share one scratch, as a long run's chunks do.
    assert all(len(ids) == 1 for ids in scratches.values()) and len(scratches) == len(n1e4)


@pytest.mark.parametrize("flag, value", [("--repeats", "0"), ("--rounds", "0"),
                                         ("--ratios", "-1"), ("--max-n", "10"),
                                         ("--engine-steps", "0")])
def test_bad_counts_are_refused_before_any_timing(flag, value, capsys):
    b = _benchmark()
    b.core_case = None  # would raise TypeError if main got as far as timing
    with pytest.raises(SystemExit) as exc:
        b.main([flag, value])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and value in err[0]


def test_paired_without_a_baseline_is_refused_before_any_timing(capsys):
    b = _benchmark()
    b.core_case = None  # would raise TypeError if main got as far as timing
    with pytest.raises(SystemExit) as exc:
        b.main(["--paired"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--paired" in err[0] and "--baseline-rev" in err[0]


def test_thread_scaling_times_one_and_two_threads_in_turn():
    import numba

    b = _benchmark()
    order: list[tuple] = []
    real = b._engine_rate

    def engine_rate(mode, steps, B=64, n=40):
        order.append((numba.get_num_threads(), mode))
        return real(mode, 5, 2, 10)

    b._engine_rate = engine_rate
    before = numba.get_num_threads()
    rows = {"engine small": ("engine", True)}
    out = b.thread_scaling(False, rounds=3, rows=rows)
    assert numba.get_num_threads() == before  # restored
    two = min(2, numba.config.NUMBA_NUM_THREADS)
    # serial on 1 thread, threads=True on 2, in turn, every round
    assert order == [(1, False), (two, True)] * 3
    assert set(out["rows"]) == {"engine small, 1 thr", "engine small, 2 thr"}
    r = out["ratios_2_over_1"]["engine small"]
    assert r["min"] <= r["median"] <= r["max"] and math.isfinite(r["median"])
    assert out["rounds"] == 3 and out["load"] is False


def test_thread_scaling_times_the_step_by_step_model():
    import numba

    b = _benchmark()
    seen: list[tuple] = []
    real = b._model_rate

    def model_rate(n, steps):
        seen.append((numba.get_num_threads(), n))
        return real(n, 2)

    b._model_rate = model_rate
    out = b.thread_scaling(False, rounds=2, rows={"model": ("model", 5000, 50)})
    two = min(2, numba.config.NUMBA_NUM_THREADS)
    assert seen == [(1, 5000), (two, 5000)] * 2
    assert set(out["rows"]) == {"model, 1 thr", "model, 2 thr"}
    assert all(math.isfinite(v) and v > 0 for v in out["rows"].values())
    assert all(w[0] == "model" for k, w in b.THREAD_ROWS.items() if "VicsekModel" in k)


def test_thread_scaling_compiles_the_threaded_forms_before_any_timing(monkeypatch):
    """The step-by-step rows pick their form per step from the load, so the warm-up forces
    the threaded one (``threads=True``), once, before the first timed call: a cold split
    kernel would otherwise compile inside one timed loop."""
    import vicsek_env.core.dynamics as dyn
    import vicsek_env.envs.parallel_env as penv

    b = _benchmark()
    events: list[str] = []
    real_compile = b._compile_threaded

    def compile_threaded(rows):
        events.append("compile")
        real_compile(rows)

    b._compile_threaded = compile_threaded
    b._model_rate = lambda n, steps: events.append("timed") or 1.0
    asked: list = []
    real_form = dyn.threaded_form
    monkeypatch.setattr(dyn, "threaded_form",
                        lambda B, n, threads: asked.append(threads) or real_form(B, n, threads))
    b.thread_scaling(False, rounds=2, rows={"model": ("model", 500, 5)})
    assert events == ["compile", "timed", "timed", "timed", "timed"]
    assert True in asked  # the warm-up's model asked for the threaded form
    made: list = []
    real_engine = penv.ControlledVicsek
    monkeypatch.setattr(penv, "ControlledVicsek",
                        lambda *a, **kw: made.append(kw.get("threads")) or real_engine(*a, **kw))
    real_compile({"env": ("env", 60, 2)})
    assert made == [True]


def test_paired_compare_takes_turns_in_blocks_after_warming_every_row():
    """Two workers, one per tree: each row built and warmed on both before the first round,
    then per round one block per row on each side, A first and B first in turn; the VecEnv
    row left out where a side cannot build it (no stable-baselines3)."""
    from pathlib import Path

    b = _benchmark()
    calls: list[tuple] = []

    class FakeWorker:
        def __init__(self, tree):
            self.side = "A" if tree == Path(b.__file__).resolve().parent.parent else "B"

        def rate(self, key, steps):
            calls.append((self.side, key, steps))
            if key == "vecenv_agent_steps_per_s" and self.side == "B":
                return None
            return 100.0 if self.side == "A" else 50.0

        def close(self):
            calls.append((self.side, "closed", 0))

    cleaned: list = []
    b._Worker = FakeWorker
    b._worktree = lambda here, rev: ("f" * 40, Path("/nonexistent"), lambda: cleaned.append(1))
    compiled: list = []
    b._env_rows_in = lambda root, env_steps, engine_steps: compiled.append(root) or {}
    out = b.paired_compare("HEAD~1", 2, 200, 10)
    blocks = b.paired_blocks(200, 10)
    assert len(compiled) == 2 and cleaned == [1]
    warm = [(s, k, max(1, m // 10)) for k, m in blocks.items() for s in "AB"]
    timed = [(s, k, m) for r in range(2) for k, m in blocks.items()
             for s in ("AB" if r % 2 == 0 else "BA")]
    assert calls == warm + timed + [("A", "closed", 0), ("B", "closed", 0)]
    keys = [k for k in blocks if k != "vecenv_agent_steps_per_s"]
    assert set(out["ratio_current_over_baseline"]) == set(keys)
    assert all(v == 2.0 for v in out["ratio_per_round_median"].values())
    assert out["method"] == "paired" and len(out["runs"]["A"]) == 2


def test_paired_worker_answers_each_block_with_its_rate():
    """The worker itself, on this tree: one JSON answer per "ROW STEPS" line, its env kept
    from block to block."""
    from pathlib import Path

    b = _benchmark()
    w = b._Worker(Path(b.__file__).resolve().parent.parent)
    try:
        rates = [w.rate("env_steps_per_s", 5) for _ in range(2)]
        rates.append(w.rate("engine_agent_steps_per_s", 2))
    finally:
        w.close()
    assert all(isinstance(r, float) and r > 0 for r in rates)
    assert w.proc.returncode == 0


def test_env_rows_report_every_env_key_for_a_tree():
    """The env rows' snippet, run in a subprocess at a tree as ``--baseline-rev`` runs it,
    reports every row of ENV_KEYS (the crowded n = 1000 row included), each a rate > 0."""
    from pathlib import Path

    require("stable_baselines3", "train")  # the VecEnv row's extra: skips locally, fails in CI
    b = _benchmark()
    rows = b._env_rows_in(Path(b.__file__).resolve().parent.parent, 60, 5)
    assert set(rows) == set(b.ENV_KEYS)
    assert all(math.isfinite(v) and v > 0 for v in rows.values())
