"""The batched kernels give bitwise the same results for any number of threads."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from thread_count import with_threads

from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.dynamics import initial_state, run_steps, use_threads
from vicsek_env.core.params import UniformRadius

CASES = [
    VicsekParams(n=40, L=5.0, noise=UniformNoise(0.5)),  # dense copies
    VicsekParams(n=200, L=7.0, v=0.05, noise=UniformNoise(0.5), system="II"),  # cell list
    VicsekParams(n=90, L=4.0, radius=UniformRadius(0.3, 1.2), noise=UniformNoise(0.4),
                 boundary="open"),
]


@pytest.mark.parametrize("p", CASES)
def test_run_steps_is_the_same_for_one_and_two_threads(p, monkeypatch):
    from vicsek_env.core import dynamics

    monkeypatch.setattr(dynamics, "RUN_MIN_WORK", 0)  # these small runs on every core too
    rng = np.random.default_rng(5)
    s = initial_state(p, rng, 7)
    inc = p.noise.sample(rng, (30, 7, p.n))
    assert use_threads(7, inc.size, 0) or numba.config.NUMBA_NUM_THREADS == 1
    one = with_threads(1, lambda: run_steps(s, p, inc))
    two = with_threads(2, lambda: run_steps(s, p, inc))
    for a, b in zip((one[0].positions, one[0].headings, one[1], one[2]),
                    (two[0].positions, two[0].headings, two[1], two[2])):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("p", CASES)
@pytest.mark.parametrize("B", [1, 3])
def test_one_copy_on_every_core_is_the_serial_run(p, B, monkeypatch):
    # Fewer copies than threads: each copy's stages spread over the cores
    # (run_all_intra), bitwise the one-thread run; B = 3 on two threads takes the copies
    # over the cores instead.
    from vicsek_env.core import dynamics

    monkeypatch.setattr(dynamics, "RUN_MIN_WORK", 0)
    monkeypatch.setattr(dynamics, "INTRA_MIN_N", 0)
    monkeypatch.setattr(dynamics.threading_layer, "cores_crowded", lambda threads: False)
    rng = np.random.default_rng(11)
    s = initial_state(p, rng, B)
    inc = p.noise.sample(rng, (25, B, p.n))
    if numba.config.NUMBA_NUM_THREADS > 1:
        assert with_threads(2, lambda: dynamics.use_intra_threads(1, p.n, inc.size))
    one = with_threads(1, lambda: run_steps(s, p, inc))
    two = with_threads(2, lambda: run_steps(s, p, inc))
    for a, b in zip((one[0].positions, one[0].headings, one[1], one[2]),
                    (two[0].positions, two[0].headings, two[1], two[2])):
        assert np.array_equal(a, b, equal_nan=True)


def test_one_copy_stays_serial_when_the_cores_are_crowded(monkeypatch):
    from vicsek_env.core import dynamics

    monkeypatch.setattr(dynamics, "RUN_MIN_WORK", 0)
    monkeypatch.setattr(dynamics, "INTRA_MIN_N", 0)
    seen = []
    monkeypatch.setattr(dynamics.threading_layer, "cores_crowded",
                        lambda threads: seen.append(threads) or True)
    if numba.config.NUMBA_NUM_THREADS > 1:
        assert not with_threads(2, lambda: dynamics.use_intra_threads(1, 10**5, 10**7))
        assert seen == [2]
    # Not asked at all when the split does not apply (one thread, or many copies).
    assert not with_threads(1, lambda: dynamics.use_intra_threads(1, 10**5, 10**7))
    assert not dynamics.use_intra_threads(64, 10**5, 10**7)
    assert seen == [2] or numba.config.NUMBA_NUM_THREADS == 1


@pytest.mark.parametrize("system_one", [True, False])
@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("pieces", [1, 2, 7, 64, 5000])
def test_cell_run_in_pieces_is_the_serial_run(system_one, periodic, pieces):
    # The one-copy parallel run cuts each stage into pieces: any number of them (more than
    # there are cells or agents included) gives the serial run's bits, on any thread count.
    from vicsek_env.core import _kernels as K

    rng = np.random.default_rng(3)
    n, T, L = 600, 12, 12.0
    P = rng.uniform(0, L, (1, n, 2))
    X, Y = P[..., 0].copy(), P[..., 1].copy()
    TH = rng.uniform(-np.pi, np.pi, (1, n))
    R = rng.uniform(0.4, 1.0, (1, n))
    inc = rng.uniform(-0.5, 0.5, (T, 1, n))
    def run(split: bool) -> list[np.ndarray]:
        x, y, th = X.copy(), Y.copy(), TH.copy()
        phi = np.empty((T, 1))
        arc = np.empty((T, 1))
        args = (0, x, y, th, R, inc, 0.05, L, periodic, system_one, 64, phi, arc, True)
        if split:
            K._run_copy_cells_par(*args, pieces, K.run_scratch(n))
        else:
            K._run_copy_cells(*args, K.run_scratch(n))
        return [x, y, th, phi, arc]

    out = {(split, k): with_threads(k, lambda: run(split))  # noqa: B023 (called at once)
           for split in (False, True) for k in (1, 2)}
    for key, got in out.items():
        for a, b in zip(out[False, 1], got):
            assert np.array_equal(a, b), key


@pytest.mark.parametrize("system_one", [True, False])
@pytest.mark.parametrize("box", [5.0, None])
def test_threaded_dense_pass_is_the_serial_pass(system_one, box):
    from vicsek_env.core import _kernels as K
    from vicsek_env.core.neighbors import Workspace, sums_and_lists

    rng = np.random.default_rng(1)
    B, n = 33, 40
    P = rng.uniform(0, 5.0, (B, n, 2))
    TH = rng.uniform(-np.pi, np.pi, (B, n))
    R = rng.uniform(0.5, 1.5, (B, n))
    cells = np.zeros(B, bool)
    ref, nb = sums_and_lists(P, TH, R, box, system_one, cells, 8, Workspace(), threads=False)
    ws = Workspace()
    ws.dense_most = 3  # too small: the pass must grow its regions and redo
    for k in (1, 2):
        got, nb2 = with_threads(k, lambda: sums_and_lists(P, TH, R, box, system_one, cells, 8,
                                                           ws, threads=True))
        assert np.array_equal(ref, got)
        for a, b in ((nb.indptr, nb2.indptr), (nb.indices, nb2.indices),
                     (nb.offsets, nb2.offsets)):
            assert np.array_equal(a, b)
    sums_only = K.neighbourhood_dense_par(P, TH, R, float(box or 0.0), box is not None,
                                          system_one, 0, 1, np.zeros(1, np.int64),
                                          np.zeros((1, 2)))[0]
    assert np.array_equal(ref, sums_only)


def test_pip_tbb_is_the_threading_layer():
    # numba's tbb layer links libtbb by name only; vicsek_env loads pip's copy by its path so
    # the layer loads (numba then prefers it to omp, whose calls stall under foreign load).
    import importlib.metadata
    import os
    import platform
    import subprocess
    import sys

    if not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
        pytest.skip("the tbb dependency is Linux x86-64 only")
    try:
        importlib.metadata.version("tbb")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("tbb not installed: pip install -e .")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    code = ("import numba, numpy as np\n"
            "from vicsek_env.core import _kernels as K\n"
            "P = np.random.rand(4, 20, 2) * 3.0\n"
            "K.neighbourhood_dense_par(P, np.zeros((4, 20)), np.ones((4, 20)), 3.0, True, True,"
            " 0, 1, np.zeros(1, np.int64), np.zeros((1, 2)))\n"
            "print(numba.threading_layer())\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=600)
    assert out.stdout.strip().splitlines()[-1] == "tbb"


def test_cores_crowded_reads_the_runnable_count(monkeypatch, tmp_path):
    import builtins

    from vicsek_env.core import threading_layer

    real_open = builtins.open
    loadavg = tmp_path / "loadavg"

    def fake_open(path, *a, **k):
        return real_open(loadavg if path == "/proc/loadavg" else path, *a, **k)

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(threading_layer.os, "cpu_count", lambda: 2)
    # This process's runnable threads, fixed: a tbb worker of an earlier test may still spin.
    monkeypatch.setattr(threading_layer, "_own_running", lambda: 1)
    loadavg.write_text("0.50 0.40 0.30 1/120 999\n")  # this process alone
    assert threading_layer.cores_crowded(2) is False
    loadavg.write_text("1.50 1.40 1.30 2/120 999\n")  # one other job running
    assert threading_layer.cores_crowded(2) is True
    assert threading_layer.cores_crowded(1) is False  # one thread needs one core: it has it
    # Runnable threads of this process (a pool's spinning worker) are not foreign load.
    monkeypatch.setattr(threading_layer, "_own_running", lambda: 2)
    assert threading_layer.cores_crowded(2) is False
    loadavg.write_text("2.50 1.40 1.30 3/120 999\n")
    assert threading_layer.cores_crowded(2) is True
    monkeypatch.setattr(threading_layer, "_own_running", lambda: 1)
    loadavg.write_text("garbled\n")
    assert threading_layer.cores_crowded(2) is False
    loadavg.unlink()
    assert threading_layer.cores_crowded(2) is False


def test_own_running_counts_this_process():
    from vicsek_env.core import threading_layer

    assert threading_layer._own_running() >= 1  # the caller itself runs
