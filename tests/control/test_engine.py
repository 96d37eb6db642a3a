"""The controlled system as batched functions (vicsek_env.control)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vicsek_env import control as C
from vicsek_env.core.dynamics import VicsekModel, VicsekState, aligned_headings, initial_state
from vicsek_env.core.graph import n_components
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.core.noise import GaussianNoise, UniformNoise, ZeroNoise
from vicsek_env.core.params import UniformRadius, VicsekParams
from vicsek_env.tasks import TASKS, Snapshot

ETA = 0.5


def _reward(name, scope, headings, nb, cfg):
    return TASKS[name].reward(scope, Snapshot(headings, cfg, nb))


def _target(task, headings, nb, cfg):
    return TASKS[task].target(Snapshot(headings, cfg, nb))


def _system(params=None, batch=1, seed=0, **cfg):
    params = params or VicsekParams(n=12, noise=UniformNoise(ETA))
    sysm = C.ControlledVicsek(params, C.ControlConfig(**cfg), batch=batch)
    rng = np.random.default_rng(seed)
    sysm.reset(rng)
    return sysm, rng


# ---- the core equivalence --------------------------------------------------------------------

@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
def test_zero_control_full_delta_is_the_noisy_model(system, boundary):
    """u = 0, delta = eta, uniform b: the same draws and the same trajectory as VicsekModel."""
    params = VicsekParams(n=15, system=system, boundary=boundary, noise=UniformNoise(0.6))
    sysm = C.ControlledVicsek(params, C.ControlConfig(delta=0.6), batch=3)
    rng = np.random.default_rng(7)
    sysm.reset(rng)
    model = VicsekModel(params, batch=3, seed=7)
    zero = np.zeros((3, 15, 1))
    for _ in range(300):
        sysm.step(zero, rng)
        model.step()
        assert np.array_equal(sysm.state.headings, model.state.headings)
        assert np.array_equal(sysm.state.positions, model.state.positions)
    assert sysm.t.tolist() == [300] * 3
    # log bound: log(delta / eta) = 0 per agent and step
    assert np.all(sysm.log_prob == 0.0)


@pytest.mark.parametrize("n", [30, 150])
@pytest.mark.parametrize("system", ["I", "II"])
def test_aligned_from_one_pass_is_the_core(n, system):
    """The observation's thetã (from the one compiled pass) is the core's aligned_headings."""
    params = VicsekParams(n=n, system=system, L=4.0, radius=UniformRadius(0.2, 1.2))
    sysm, rng = _system(params)
    for _ in range(5):
        s = sysm.state
        ref = aligned_headings(s.headings, s.positions, s.radii, system=system, box=params.box)
        np.testing.assert_allclose(sysm.aligned, ref, rtol=0, atol=1e-12)
        sysm.step(np.zeros((1, n, 1)), rng)


# ---- observations ----------------------------------------------------------------------------

def _reference_obs(state, tilde, cfg, params):
    """Per-agent loops: the slow, obvious observation."""
    B, n = state.headings.shape
    out = np.zeros((B, n, C.obs_dim(cfg)))
    for b in range(B):
        for i in range(n):
            th = state.headings[b, i]
            r = state.radii[b, i]
            d = state.positions[b] - state.positions[b, i]
            if params.periodic:
                d = d - params.L * np.floor(d / params.L + 0.5)
            dist2 = (d ** 2).sum(axis=1)
            nbrs = [j for j in range(n) if j != i and dist2[j] <= r * r]
            nbrs.sort(key=lambda j: dist2[j])
            rot = -th if cfg.egocentric else 0.0
            row = [math.cos(th), math.sin(th), math.cos(tilde[b, i] + rot),
                   math.sin(tilde[b, i] + rot), len(nbrs) / (n - 1)]
            for k in range(cfg.K):
                if k < len(nbrs):
                    j = nbrs[k]
                    dx, dy = d[j] / r if r > 0 else (0.0, 0.0)
                    dx, dy = (dx * math.cos(rot) - dy * math.sin(rot),
                              dx * math.sin(rot) + dy * math.cos(rot))
                    hj = state.headings[b, j] + rot
                    row += [np.clip(dx, -1, 1), np.clip(dy, -1, 1), math.cos(hj), math.sin(hj),
                            1.0]
                else:
                    row += [0.0] * 5
            if cfg.obs_position:
                row += list(state.positions[b, i] / params.L)
            if cfg.obs_time:
                row += [0.0]
            out[b, i] = row
    return out


@pytest.mark.parametrize("boundary", ["periodic", "open"])
@pytest.mark.parametrize("ego", [False, True])
@pytest.mark.parametrize("K", [0, 3, 8])
def test_observation_matches_per_agent_reference(boundary, ego, K):
    params = VicsekParams(n=25, boundary=boundary, L=3.0, radius=UniformRadius(0.0, 1.5))
    cfg = C.ControlConfig(K=K, egocentric=ego, obs_position=True, obs_time=True)
    sysm, rng = _system(params, batch=2, **dict(K=K, egocentric=ego, obs_position=True,
                                                obs_time=True))
    ref = _reference_obs(sysm.state, sysm.aligned, cfg.resolved(params), params)
    assert sysm.obs.dtype == np.float32 and sysm.obs.shape == (2, 25, C.obs_dim(cfg))
    np.testing.assert_allclose(sysm.obs, ref, atol=2e-6)
    # the plain-numpy K-nearest selection agrees with the compiled one
    entry, cnt = C.k_nearest(sysm.neighbors, K)
    assert np.array_equal(cnt, np.rint(sysm.obs[..., 4] * 24).astype(int).reshape(-1))
    if K:
        nb = sysm.neighbors
        d2 = np.where(entry >= 0, (nb.offsets[np.maximum(entry, 0)] ** 2).sum(-1), 0.0)
        mask = sysm.obs.reshape(50, -1)[:, 9:5 + 5 * K:5]
        assert np.array_equal(mask > 0, entry >= 0)
        assert np.all(np.diff(np.where(entry >= 0, d2, 1e9), axis=1) >= 0)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(["periodic", "open"]), st.booleans())
def test_observation_inside_bounds(seed, boundary, ego):
    params = VicsekParams(n=10, boundary=boundary, L=2.0, radius=UniformRadius(0.0, 2.0))
    sysm, rng = _system(params, seed=seed, egocentric=ego, obs_position=True, obs_time=True)
    for _ in range(3):
        o = sysm.obs
        assert np.all(o >= sysm.obs_low) and np.all(o <= sysm.obs_high)
        sysm.step(rng.uniform(-1, 1, (1, 10, 1)), rng)


# ---- actions, uncertainty, the log bound -----------------------------------------------------

def test_clip_fixed_and_adaptive():
    params = VicsekParams(n=4, noise=UniformNoise(ETA))
    cfg = C.ControlConfig(delta=0.1).resolved(params)
    a = np.array([[[0.0], [0.4], [0.41], [-3.0]]])
    u, delta, clipped = C.clip_actions(a, cfg, params)
    assert np.allclose(u, [[0.0, 0.4, 0.4, -0.4]]) and np.all(delta == 0.1)
    assert clipped.tolist() == [[False, False, True, True]]
    cfg = C.ControlConfig(action_mode="adaptive", delta_min=0.05).resolved(params)
    a = np.array([[[0.3, 0.2], [0.3, 0.01], [0.0, 0.9], [0.2, 0.3]]])
    u, delta, clipped = C.clip_actions(a, cfg, params)
    assert np.allclose(delta, [[0.2, 0.05, 0.5, 0.3]])
    assert np.allclose(u, [[0.3, 0.3, 0.0, 0.2]])
    assert clipped.tolist() == [[False, True, True, False]]
    lo, hi = C.action_bounds(cfg, params)
    assert np.allclose(lo, [-0.45, 0.05]) and np.allclose(hi, [0.45, 0.5])


def test_clip_counts_accumulate_and_reset():
    sysm, rng = _system(delta=0.1)
    a = np.zeros((1, 12, 1))
    a[0, 3, 0] = 5.0
    for _ in range(3):
        r = sysm.step(a, rng)
    assert r.clipped[0, 3] and r.clipped.sum() == 1
    assert sysm.clip_counts[0, 3] == 3 and sysm.clip_counts.sum() == 3
    sysm.reset(rng)
    assert sysm.clip_counts.sum() == 0


@pytest.mark.parametrize("kind", ["uniform", "zero", "extreme", "noise"])
@pytest.mark.parametrize("noise", [UniformNoise(ETA), GaussianNoise(std=0.3, eta=0.6)])
def test_uncertainty_models_stay_inside_the_bound(kind, noise):
    params = VicsekParams(n=50, noise=noise)
    cfg = C.ControlConfig(uncertainty=kind, delta=0.1).resolved(params)
    rng = np.random.default_rng(1)
    state = initial_state(params, rng, 4)
    u = rng.uniform(-(noise.eta - 0.1), noise.eta - 0.1, (4, 50))
    delta = np.full((4, 50), 0.1)
    b = C.sample_uncertainty(cfg.uncertainty, params, rng, state, u, delta)
    assert b.shape == (4, 50) and np.all(np.abs(b) <= delta)
    if kind == "zero":
        assert np.all(b == 0)
    elif kind == "extreme":
        assert np.allclose(np.abs(b), 0.1) and 0 < (b > 0).mean() < 1
    else:
        assert np.unique(b).size == b.size


def test_noise_uncertainty_is_the_conditioned_noise():
    """b = xi - u with xi ~ noise | [u - delta, u + delta]: for a Gaussian pushed to one side
    of the interval the mass sits near the side closer to 0."""
    params = VicsekParams(n=2, noise=GaussianNoise(std=0.1, eta=0.6))
    cfg = C.ControlConfig(uncertainty="noise", delta=0.2).resolved(params)
    rng = np.random.default_rng(0)
    u = np.full((1, 20000), 0.3)
    delta = np.full((1, 20000), 0.2)
    b = C.sample_uncertainty(cfg.uncertainty, params, rng, None, u, delta)
    xi = u + b
    assert np.all((xi >= 0.1) & (xi <= 0.5))
    assert np.median(xi) < 0.2


def _push(state, u, delta):
    return np.clip(0.5 - u, -delta, delta)


def _cheat(state, u, delta):
    return 2 * delta


def test_adversary_checked_and_state_untouched():
    sysm, rng = _system(uncertainty=_push, delta=0.1)
    r = sysm.step(np.zeros((1, 12, 1)), rng)
    assert np.allclose(r.b, 0.1)
    bad, rng = _system(uncertainty=_cheat, delta=0.1)
    before = bad.state.copy()
    rng_state = rng.bit_generator.state
    with pytest.raises(ValueError, match="outside"):
        bad.step(np.zeros((1, 12, 1)), rng)
    assert np.array_equal(bad.state.headings, before.headings) and bad.t[0] == 0
    assert rng.bit_generator.state == rng_state


def test_log_path_prob():
    params = VicsekParams(n=6, noise=UniformNoise(ETA))
    sysm, rng = _system(params, action_mode="adaptive", delta_min=0.01)
    a = np.zeros((1, 6, 2))
    a[..., 1] = [0.1, 0.2, 0.25, 0.3, 0.4, 0.5]
    r = sysm.step(a, rng)
    assert np.isclose(r.log_prob[0], np.log(a[0, :, 1] / ETA).sum())
    g = GaussianNoise(std=0.2, eta=0.6)
    u = np.array([[0.1, -0.3]])
    d = np.array([[0.2, 0.1]])
    want = np.log(g.prob_interval(u - d, u + d)).sum()
    assert np.isclose(C.log_path_prob(g, u, d)[0], want)
    assert np.allclose(C.log_prob_agents(UniformNoise(ETA), u, d), np.log(d / ETA))


def test_step_rejects_bad_arrays():
    sysm, rng = _system()
    for bad in (np.zeros((1, 11, 1)), np.full((1, 12, 1), np.nan), np.array([["x"] * 12])):
        with pytest.raises(ValueError):
            sysm.step(bad, rng)
    assert sysm.t[0] == 0


# ---- rewards and targets ---------------------------------------------------------------------

def _state(pos, hd, r=1.0):
    pos = np.asarray(pos, float)[None]
    hd = np.asarray(hd, float)[None]
    return VicsekState(pos, hd, np.full(hd.shape, r))


def test_rewards_on_constructed_states():
    # two clusters far apart, each aligned, opposite headings
    pos = [[0, 0], [0.1, 0], [5, 5], [5.1, 5]]
    hd = [0.0, 0.0, 3.0, 3.0]
    s = _state(pos, hd)
    nb = neighbor_lists(s.positions, s.radii, None)
    cfg = C.ControlConfig(target_heading=0.0).resolved(VicsekParams(n=4))
    phi = order_parameter(s.headings)[0]
    assert np.allclose(_reward("order", "shared", s.headings, nb, cfg), phi)
    assert np.allclose(_reward("disorder", "shared", s.headings, nb, cfg), 1 - phi)
    assert np.allclose(_reward("order", "local", s.headings, nb, cfg), 1.0)
    assert np.allclose(_reward("spread", "shared", s.headings, nb, cfg), 3.0 / math.pi)
    assert np.allclose(_reward("spread", "local", s.headings, nb, cfg), 0.0)
    assert np.allclose(_reward("turn", "local", s.headings, nb, cfg), np.cos(hd))
    assert np.allclose(_reward("disconnect", "shared", s.headings, nb, cfg), 1.0)
    assert np.allclose(_reward("disconnect", "local", s.headings, nb, cfg), 0.5)
    assert n_components(nb).tolist() == [2]
    assert _target("disconnect", s.headings, nb, cfg).tolist() == [True]
    assert _target("spread", s.headings, nb, cfg).tolist() == [False]
    # connected: one cluster
    s2 = _state([[0, 0], [0.5, 0], [1.0, 0], [1.5, 0]], [0.1, -0.1, 0.05, 0.0])
    nb2 = neighbor_lists(s2.positions, s2.radii, None)
    assert np.allclose(_reward("disconnect", "shared", s2.headings, nb2, cfg), 0.0)
    assert _target("order", s2.headings, nb2, cfg.replace(alpha=0.2)).tolist() == [True]
    assert _target("order", s2.headings, nb2, cfg.replace(alpha=0.1)).tolist() == [False]


def test_local_covering_arc_matches_per_agent():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 3, (2, 30, 2))
    hd = rng.uniform(-math.pi, math.pi, (2, 30))
    rad = rng.uniform(0, 1.5, (2, 30))
    nb = neighbor_lists(pos, rad, 3.0)
    got = C.local_covering_arc(hd, nb)
    lo = C.local_order(hd, nb)
    for b in range(2):
        for i in range(30):
            members = sorted(nb.sets(b, i))
            assert np.isclose(got[b, i], covering_arc(hd[b, members]))
            assert np.isclose(lo[b, i], order_parameter(hd[b, members]))


def test_targets():
    cfg = C.ControlConfig(eps=0.1, target_heading=1.0).resolved(VicsekParams(n=4, noise=UniformNoise(0.4)))
    assert cfg.alpha == 0.4
    h = np.array([[0.19, -0.19, 0, 0.1], [0.21, 0, 0, 0]])
    assert _target("order", h, None, cfg).tolist() == [True, False]
    spread = np.array([[0, math.pi / 2, -math.pi / 2, 3.0], [0, 0.1, 0.2, 0.3]])
    assert _target("spread", spread, None, cfg).tolist() == [True, False]
    dis = np.array([[0, math.pi / 2, math.pi, -math.pi / 2], [0, 0, 0, 0]])
    assert _target("disorder", dis, None, cfg).tolist() == [True, False]
    turn = np.array([[1.0, 1.1, 0.9, 1.0], [0, 0, 0, 0]])
    assert _target("turn", turn, None, cfg).tolist() == [True, False]


# ---- config and batching ---------------------------------------------------------------------

@pytest.mark.parametrize("kw,match", [
    ({"task": "fly"}, "task"), ({"K": -1}, "K"), ({"delta": 0.0}, "delta"),
    ({"delta": float("nan")}, "delta"), ({"action_mode": "x"}, "action_mode"),
    ({"uncertainty": "gauss"}, "uncertainty"), ({"reward": "fun"}, "reward"),
    ({"reward_scope": "global"}, "reward_scope"), ({"max_steps": 0}, "max_steps"),
    ({"eps": 1.0}, "eps"), ({"alpha": 7.0}, "alpha"), ({"target_heading": 4.0}, "target"),
    ({"start": "sorted"}, "start"), ({"egocentric": 1}, "egocentric"),
])
def test_config_rejects(kw, match):
    with pytest.raises(ValueError, match=match):
        C.ControlConfig(**kw)


def test_config_resolution_checks_eta():
    with pytest.raises(ValueError, match="delta"):
        C.ControlConfig(delta=0.6).resolved(VicsekParams(noise=UniformNoise(0.5)))
    with pytest.raises(ValueError, match="eta > 0"):
        C.ControlConfig().resolved(VicsekParams(noise=ZeroNoise()))
    r = C.ControlConfig().resolved(VicsekParams(noise=UniformNoise(0.8)))
    assert (r.delta, r.delta_min, r.alpha) == (0.2, 0.008, 0.8)
    assert C.ControlConfig(uncertainty=_push).to_dict()["uncertainty"] == "_push"


def test_partial_reset_and_ordered_start():
    params = VicsekParams(n=8, noise=UniformNoise(ETA))
    sysm, rng = _system(params, batch=3, start="ordered")
    assert np.all(np.abs(sysm.state.headings) <= ETA / 2)
    for _ in range(4):
        sysm.step(np.zeros((3, 8, 1)), rng)
    keep = sysm.state.positions[[0, 2]].copy()
    sysm.reset(rng, which=np.array([False, True, False]))
    assert sysm.t.tolist() == [4, 0, 4]
    assert np.array_equal(sysm.state.positions[[0, 2]], keep)
    assert np.all(np.abs(sysm.state.headings[1]) <= ETA / 2)
    assert sysm.log_prob[1] == 0 and sysm.log_prob[0] < 0


def test_observe_with_given_tilde_and_leader_weights():
    """observe() with thetã from the core (any weights) is the batch's own observation."""
    from vicsek_env.core.params import LeaderFollowerWeights

    params = VicsekParams(n=9, L=2.0, weights=LeaderFollowerWeights.single_leader(9, 0))
    sysm, rng = _system(params, egocentric=True)
    for _ in range(3):
        s = sysm.state
        tilde = aligned_headings(s.headings, s.positions, s.radii, system="I", box=params.box,
                                 weights=params.weights)
        assert np.array_equal(tilde, sysm.aligned)
        obs = C.observe(s, tilde, sysm.neighbors, sysm.config, params, sysm.t)
        assert np.array_equal(obs, sysm.obs)
        sysm.step(np.zeros((1, 9, 1)), rng)


def test_log_bound_fixed_mode_gaussian_depends_on_u():
    g = GaussianNoise(std=0.2, eta=0.6)
    sysm, rng = _system(VicsekParams(n=3, noise=g), delta=0.1)
    a = np.array([[[0.0], [0.3], [-0.5]]])
    r = sysm.step(a, rng)
    u = a[..., 0]
    want = np.log(g.prob_interval(u - 0.1, u + 0.1)).sum()
    assert np.isclose(r.log_prob[0], want) and np.isclose(sysm.log_prob[0], want)


def test_noise_uncertainty_needs_a_ppf_for_custom_noise():
    from vicsek_env.core.noise import CustomNoise

    noise = CustomNoise(lambda rng, shape: rng.uniform(-1, 1, shape),
                        lambda x: np.clip((x + 1) / 2, 0, 1), eta=1.0)
    with pytest.raises(ValueError, match="ppf_fn"):
        C.ControlledVicsek(VicsekParams(n=3, noise=noise), C.ControlConfig(uncertainty="noise"))
