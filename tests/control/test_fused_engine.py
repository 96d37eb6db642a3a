"""The engine's fused dense step (update, neighbourhood, observations and measures in one
kernel, no neighbour lists) is bitwise the list path it replaces, and is taken only where it
applies (dense copies, default weights, a task that reads no lists)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek
from vicsek_env.core.dynamics import VicsekState, neighbourhood
from vicsek_env.core.params import LeaderFollowerWeights, UniformRadius

CASES = [
    (dict(n=30, L=4.0), dict()),
    (dict(n=400, L=20.0), dict()),                                    # the cell list
    (dict(n=300, L=10.0, system="II"), dict(K=3)),
    (dict(n=200, L=8.0, boundary="open"), dict(egocentric=True, obs_time=True)),
    (dict(n=150, L=9.0, radius=UniformRadius(0.0, 2.0)), dict(K=0, obs_position=True)),
    (dict(n=100, L=2.0), dict(K=20)),                                 # many candidates
    (dict(n=60, L=1.0), dict(K=8)),                                   # dense: many candidates
    (dict(n=30, L=4.0, system="II"), dict(K=3)),
    (dict(n=25, L=3.0, boundary="open"), dict(egocentric=True, obs_time=True)),
    (dict(n=20, L=3.0, radius=UniformRadius(0.0, 2.0)), dict(K=0, obs_position=True)),
    (dict(n=12, L=2.0), dict(K=20, action_mode="adaptive", egocentric=True)),
]


def _pair(params: VicsekParams, cfg: ControlConfig, B: int, threads=False):
    """The same engine twice from the same draws: fused, and forced onto the list path."""
    fused = ControlledVicsek(params, cfg, batch=B, threads=threads)
    fused.reset(np.random.default_rng(4))
    ref = copy.deepcopy(fused)
    ref._fused = False
    return fused, ref


@pytest.mark.parametrize(("pkw", "ckw"), CASES)
@pytest.mark.parametrize("B", [1, 5])
def test_fused_step_is_the_list_path_bit_for_bit(pkw, ckw, B):
    params, cfg = VicsekParams(**pkw), ControlConfig(**ckw)
    fused, ref = _pair(params, cfg, B)
    assert fused._fused and not ref._fused
    ref._refresh()  # its reset outputs from the list path too
    np.testing.assert_array_equal(fused.obs, ref.obs)
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    for _ in range(25):
        a = rng_a.uniform(-1.2, 1.2, (B, params.n, cfg.action_dim)) * fused.action_high
        rng_b.uniform(size=a.shape)  # keep the streams in step
        ra, rb = fused.step(a, rng_a), ref.step(a, rng_b)
        for x, y in ((ra.obs, rb.obs), (ra.rewards, rb.rewards), (ra.phi, rb.phi),
                     (ra.d_theta, rb.d_theta), (ra.in_target, rb.in_target),
                     (fused.aligned, ref.aligned), (fused.state.positions, ref.state.positions),
                     (fused.state.headings, ref.state.headings)):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
    # Lists built on demand are the ones the list path recorded.
    assert fused.snapshot._nb is None
    nf, nr = fused.neighbors, ref.neighbors
    for f in ("indptr", "indices", "offsets"):
        np.testing.assert_array_equal(getattr(nf, f), getattr(nr, f))


@pytest.mark.parametrize(("n", "L", "B"), [(40, 5.0, 40), (200, 10.0, 8)])
def test_fused_threads_are_the_serial_kernel(n, L, B):
    params, cfg = VicsekParams(n=n, L=L), ControlConfig()
    serial, _ = _pair(params, cfg, B)
    threaded, _ = _pair(params, cfg, B, threads=True)
    assert serial._plan.use_cells.all() == (n > 64)
    rng_a, rng_b = np.random.default_rng(2), np.random.default_rng(2)
    for _ in range(10):
        a = np.full((B, n, 1), 0.05)
        ra, rb = serial.step(a, rng_a), threaded.step(a, rng_b)
        np.testing.assert_array_equal(ra.obs, rb.obs)
        np.testing.assert_array_equal(serial.state.positions, threaded.state.positions)


@pytest.mark.parametrize(("pkw", "ckw", "fused"), [
    (dict(n=20), dict(task="order"), True),
    (dict(n=20), dict(task="disconnect"), False),          # its target reads the lists
    (dict(n=20), dict(task="disorder", reward_scope="local"), False),  # local reward: lists
    (dict(n=20, weights=LeaderFollowerWeights.single_leader(20, 0)), dict(), False),
    (dict(n=400, L=40.0), dict(), True),                   # the cell list, fused too
])
def test_fused_only_where_it_applies(pkw, ckw, fused):
    eng = ControlledVicsek(VicsekParams(**pkw), ControlConfig(**ckw), batch=2)
    eng.reset(np.random.default_rng(0))
    assert eng._fused is fused
    # Either way the lists the task reads are the state's.
    s = eng.state
    ref = neighbourhood(s, eng.params, lists=True).lists
    np.testing.assert_array_equal(eng.neighbors.indices, ref.indices)


def test_not_observing_has_no_lists_and_no_fused_step():
    eng = ControlledVicsek(VicsekParams(n=10), ControlConfig(), batch=2, observe=False)
    eng.reset(np.random.default_rng(0))
    assert not eng._fused and eng.neighbors is None


def test_fused_update_refuses_non_finite_increments():
    """A non-finite increment (which the action and adversary checks stop before) makes the
    fused kernel decline, so ``update`` validates and raises; the state is untouched."""
    eng = ControlledVicsek(VicsekParams(n=10), ControlConfig(), batch=2)
    eng.reset(np.random.default_rng(0))
    before = eng.state
    inc = np.zeros((2, 10))
    inc[1, 3] = np.nan
    assert eng._fused_update(inc, False) is None
    assert eng._fused_update(inc.astype(np.float32), False) is None  # not float64: declined
    assert eng.state is before and eng._pending is None
    assert eng._fused_update(np.zeros((2, 10)), False) is not None


def test_engine_with_a_lazy_snapshot_pickles():
    eng = ControlledVicsek(VicsekParams(n=10), ControlConfig(), batch=1)
    eng.reset(np.random.default_rng(0))
    clone = pickle.loads(pickle.dumps(eng))
    np.testing.assert_array_equal(clone.neighbors.indices, eng.neighbors.indices)


def _lockstep(params: VicsekParams, cfg: ControlConfig, state: VicsekState, steps: int):
    """Fused and list-path engines from ``state``, stepped with zero actions."""
    fused = ControlledVicsek(params, cfg, batch=state.B)
    fused.set_state(state)
    ref = copy.deepcopy(fused)
    ref._fused = False
    ref._refresh()
    assert fused._fused
    np.testing.assert_array_equal(fused.obs, ref.obs)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(steps):
        a = np.zeros((state.B, params.n, cfg.action_dim))
        ra, rb = fused.step(a, rng_a), ref.step(a, rng_b)
        np.testing.assert_array_equal(ra.obs, rb.obs)
        np.testing.assert_array_equal(fused.aligned, ref.aligned)
    return fused


@pytest.mark.parametrize(("n", "L", "side"), [(36, 3.0, 6), (100, 10.0, 10), (400, 20.0, 20)])
@pytest.mark.parametrize("K", [3, 8])
def test_fused_ties_in_distance_go_by_agent_index(n, L, side, K):
    """On a lattice every agent has neighbours at equal distances: the K nearest (and their
    order) are then decided by the agent index, fused and list path alike."""
    g = (np.arange(side) + 0.25) * (L / side)
    X, Y = np.meshgrid(g, g)
    state = VicsekState(np.stack((X.ravel(), Y.ravel()), -1)[None],
                        np.linspace(-3.0, 3.0, n)[None], np.full((1, n), 1.01 * L / side))
    _lockstep(VicsekParams(n=n, L=L), ControlConfig(K=K, uncertainty="zero"), state, 3)


def _reference_slots(state: VicsekState, L: float, K: int) -> np.ndarray:
    """(n, K) the agents of each agent's K slots by brute force: the others within r_i
    sorted by (squared minimal-image distance, agent index), -1 past the last."""
    P, r = state.positions[0], state.radii[0]
    n = P.shape[0]
    out = np.full((n, K), -1)
    for i in range(n):
        d = P - P[i]
        d -= L * np.round(d / L)
        d2 = d[:, 0] ** 2 + d[:, 1] ** 2
        js = [j for j in range(n) if j != i and d2[j] <= r[i] ** 2]
        js.sort(key=lambda j: (d2[j], j))
        out[i, :len(js[:K])] = js[:K]
    return out


@pytest.mark.parametrize("method", ["dense", "cells"])
@pytest.mark.parametrize(("n", "L", "side", "jitter"),
                         [(81, 9.0, 9, False), (100, 10.0, 10, True), (64, 4.0, 8, True)])
def test_ties_pick_the_same_agents_on_every_path(method, n, L, side, jitter):
    """The K slots hold the same agents whatever the neighbour search: on a lattice
    (distance ties everywhere, some rows shifted to break the symmetry) the dense path, the
    cell list and a brute-force sort by (distance, agent index) agree, fused and list path."""
    g = (np.arange(side) + 0.25) * (L / side)
    X, Y = np.meshgrid(g, g)
    P = np.stack((X.ravel(), Y.ravel()), -1)
    if jitter:  # a random agent order on the lattice: the cell order differs from it
        P = P[np.random.default_rng(n).permutation(n)]
    hd = np.random.default_rng(0).uniform(-3.0, 3.0, n)
    state = VicsekState(P[None], hd[None], np.full((1, n), 1.5 * L / side))
    K = 6
    fused, listed = _fused_and_list_obs(state, L, K, method)
    for got in (fused, listed):
        _assert_slots(got, _reference_slots(state, L, K), hd)


def _fused_and_list_obs(state: VicsekState, L: float, K: int, method: str):
    """The (n, obs_dim) observations of one state, from the fused pass on the neighbour
    search ``method`` and from the list path."""
    eng = ControlledVicsek(VicsekParams(n=state.n, L=L),
                           ControlConfig(K=K, uncertainty="zero"), batch=1, method=method)
    obs = eng.set_state(state)[0]
    ref = copy.deepcopy(eng)
    ref._fused = False
    ref._refresh()
    assert eng._fused and eng._plan.use_cells.tolist() == [method == "cells"]
    return obs, ref.obs[0]


def _assert_slots(obs: np.ndarray, want: np.ndarray, hd: np.ndarray,
                  offsets: np.ndarray | None = None) -> None:
    """The K slots of obs (n, obs_dim) hold the agents want (n, K) (-1: empty): mask,
    heading, and (given the (n, K, 2) offsets / r) the offset."""
    cos_j = np.cos(hd).astype(np.float32)
    sin_j = np.sin(hd).astype(np.float32)
    for k in range(want.shape[1]):
        slot = obs[:, 5 + 5 * k: 10 + 5 * k]
        j = want[:, k]
        present = j >= 0
        np.testing.assert_array_equal(slot[:, 4], present.astype(np.float32))
        np.testing.assert_allclose(slot[present, 2], cos_j[j[present]], atol=1e-6)
        np.testing.assert_allclose(slot[present, 3], sin_j[j[present]], atol=1e-6)
        if offsets is not None:
            np.testing.assert_allclose(slot[present, :2],
                                       offsets[present, k].astype(np.float32), atol=1e-5)


def test_fused_mixed_batch_each_copy_on_its_own_path():
    n, L = 70, 4.0
    rng = np.random.default_rng(1)
    radii = np.ones((2, n))
    radii[1, 5] = 1.5  # two cells per axis: this copy takes the dense path
    state = VicsekState(rng.uniform(0.0, L, (2, n, 2)), rng.uniform(-np.pi, np.pi, (2, n)),
                        radii)
    fused = _lockstep(VicsekParams(n=n, L=L, radius=UniformRadius(0.5, 1.5)),
                      ControlConfig(), state, 20)
    assert fused._plan.use_cells.tolist() == [True, False]


def _crowded_states(L: float) -> dict[str, tuple[np.ndarray, float]]:
    """Positions (n, 2) and a radius where many agents have more than
    max(PREFILTER_MIN, 2 K) candidates: a flock's dense core (Gaussian blobs), a square
    lattice with a radius of three spacings (rings of equal distances), and a ring at 0.9 r
    around agent 0 with two agents near it, so fewer than K lie inside the prefilter's
    radius (its fall-back)."""
    rng = np.random.default_rng(7)
    blobs = (rng.uniform(0.0, L, (6, 1, 2)) + rng.normal(0.0, 0.5, (6, 50, 2))).reshape(-1, 2)
    side = 12
    g = (np.arange(side) + 0.25) * (L / side)
    X, Y = np.meshgrid(g, g)
    lattice = np.stack((X.ravel(), Y.ravel()), -1)
    ang = np.linspace(0.0, 2 * np.pi, 28, endpoint=False)
    c = np.array([L / 2, L / 2])
    ring = np.concatenate((c[None], c + 0.9 * np.stack((np.cos(ang), np.sin(ang)), -1),
                           c + [[0.2, 0.1], [-0.1, -0.25]], rng.uniform(0.0, L, (60, 2))))
    return {"blobs": (blobs % L, 1.0), "lattice": (lattice, 3.05 * L / side), "ring": (ring, 1.0)}


@pytest.mark.parametrize("method", ["dense", "cells"])
@pytest.mark.parametrize("case", ["blobs", "lattice", "ring"])
@pytest.mark.parametrize("K", [1, 5, 8, 12])
def test_k_nearest_of_many_candidates_are_the_brute_force_pick(method, case, K):
    """Agents with many candidates take the prefilter (``engine._nearest_prefilter``): their
    K slots still hold the first K of all the others within r_i sorted by (distance, agent
    index), on the dense path and the cell list, fused and list path alike."""
    from vicsek_env.control.observations import PREFILTER_MIN, PREFILTER_SHARE

    L = 12.0
    P, r = _crowded_states(L)[case]
    n = P.shape[0]
    hd = np.random.default_rng(n).uniform(-3.0, 3.0, n)
    state = VicsekState(P[None], hd[None], np.full((1, n), r))
    obs, listed = _fused_and_list_obs(state, L, K, method)
    np.testing.assert_array_equal(obs, listed)
    # The prefilter's branches are taken: many agents past its threshold, and (the ring)
    # agent 0 with fewer than K inside its radius.
    d = P[None] - P[:, None]
    d -= L * np.round(d / L)
    d2 = (d ** 2).sum(-1)
    ko = (d2 <= r * r).sum(1) - 1
    crowded = ko > max(PREFILTER_MIN, 2 * K)
    assert crowded[0] if case == "ring" else crowded.sum() >= 20
    if case == "ring" and K >= 5:
        inner = (d2[0] <= r * r * PREFILTER_SHARE * K / ko[0]).sum() - 1
        assert crowded[0] and inner < K
    want = _reference_slots(state, L, K)
    _assert_slots(obs, want, hd, d[np.arange(n)[:, None], want] / r)


def test_nearest_prefilter_keeps_every_candidate_that_can_be_one_of_the_k():
    from vicsek_env.control.observations import PREFILTER_MIN, PREFILTER_SHARE, _nearest_prefilter

    rng = np.random.default_rng(3)
    for ko in (PREFILTER_MIN, PREFILTER_MIN + 1, 40, 200):
        for K in (1, 8, 30):
            hd = rng.uniform(0.0, 1.0, ko + 3)
            hd[ko // 2] = hd[1]  # a tie
            hj = np.arange(ko + 3) * 7
            a, b = hd.copy(), hj.copy()
            m = _nearest_prefilter(a, b, ko, K, 1.0)
            if ko <= max(PREFILTER_MIN, 2 * K):
                assert m == ko
            tau = PREFILTER_SHARE * K / ko
            if m < ko:  # kept: those within tau, in their order, at least K of them
                keep = hd[:ko] <= tau
                assert m == keep.sum() >= K
                np.testing.assert_array_equal(a[:m], hd[:ko][keep])
                np.testing.assert_array_equal(b[:m], hj[:ko][keep])
            else:
                np.testing.assert_array_equal(a, hd)
                np.testing.assert_array_equal(b, hj)
    # Fewer than K inside tau: all kept, untouched.
    hd = np.concatenate(([0.01], np.full(39, 0.9)))
    a = hd.copy()
    assert _nearest_prefilter(a, np.arange(40), 40, 8, 1.0) == 40
    np.testing.assert_array_equal(a, hd)
