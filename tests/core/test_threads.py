"""The batched kernels give bitwise the same results for any number of threads."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from vicsek_env import UniformNoise, VicsekParams
from vicsek_env.core.dynamics import initial_state, run_steps, use_threads
from vicsek_env.core.params import UniformRadius


def _with_threads(k, fn):
    old = numba.get_num_threads()
    numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
    try:
        return fn()
    finally:
        numba.set_num_threads(old)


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
    one = _with_threads(1, lambda: run_steps(s, p, inc))
    two = _with_threads(2, lambda: run_steps(s, p, inc))
    for a, b in zip((one[0].positions, one[0].headings, one[1], one[2]),
                    (two[0].positions, two[0].headings, two[1], two[2])):
        assert np.array_equal(a, b)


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
        got, nb2 = _with_threads(k, lambda: sums_and_lists(P, TH, R, box, system_one, cells, 8,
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
