"""Normalised actions, the one success bookkeeping and the reward composition of the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vicsek_env import control as C
from vicsek_env.control.actions import denormalize_actions, normalize_actions
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.noise import UniformNoise
from vicsek_env.core.params import VicsekParams
from vicsek_env.tasks import TASKS

ETA = 0.5


def _params(n=6, eta=ETA, **kw):
    return VicsekParams(n=n, noise=UniformNoise(eta), **kw)


def _engine(params=None, batch=2, **cfg):
    return C.ControlledVicsek(params or _params(), C.ControlConfig(**cfg), batch=batch)


def _cluster(headings):
    """One copy, every agent within every radius of the others (a complete graph)."""
    h = np.asarray(headings, float)[None]
    n = h.shape[1]
    pos = 2.0 + 0.01 * np.stack((np.arange(n), np.zeros(n)), -1)[None]
    return VicsekState(pos, h, np.ones((1, n)))


# ---- config ----------------------------------------------------------------------------------

@pytest.mark.parametrize("kw, match", [
    ({"action_scale": "unit"}, "action_scale = 'unit'"),
    ({"action_scale": None}, "action_scale = None"),
    ({"reward_weight": -1.0}, "reward_weight = -1.0"),
    ({"reward_weight": math.nan}, "reward_weight = nan"),
    ({"target_bonus": math.inf}, "target_bonus = inf"),
    ({"target_bonus": "1"}, "target_bonus = '1'"),
    ({"bound_weight": -0.5}, "bound_weight = -0.5"),
    ({"bound_weight": True}, "bound_weight = True"),
])
def test_config_rejects_bad_scale_and_weights(kw, match):
    with pytest.raises(ValueError, match=match):
        C.ControlConfig(**kw)


def test_config_defaults_and_default_reward():
    cfg = C.ControlConfig()
    assert cfg.action_scale == "absolute" and cfg.default_reward
    assert not C.ControlConfig(target_bonus=1.0).default_reward
    assert not C.ControlConfig(reward_weight=0.0).default_reward
    assert not C.ControlConfig(bound_weight=0.1).default_reward


# ---- the normalised map ----------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["fixed", "adaptive"])
def test_normalized_bounds(mode):
    cfg = C.ControlConfig(action_mode=mode, action_scale="normalized")
    lo, hi = C.action_bounds(cfg, _params())
    d = 1 if mode == "fixed" else 2
    assert lo.tolist() == [-1.0] * d and hi.tolist() == [1.0] * d
    # absolute bounds unchanged
    lo, hi = C.action_bounds(cfg.replace(action_scale="absolute"), _params())
    assert hi[0] == pytest.approx(ETA - (ETA / 4 if mode == "fixed" else ETA / 100))


@pytest.mark.parametrize("mode", ["fixed", "adaptive"])
@pytest.mark.parametrize("eta, delta", [(0.5, None), (1.6, 0.3), (2.0, 2.0)])
def test_normalize_denormalize_round_trip(mode, eta, delta):
    params = _params(eta=eta)
    cfg = C.ControlConfig(action_mode=mode, action_scale="normalized", delta=delta,
                          delta_min=delta).resolved(params)
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, size=(3, 6, cfg.action_dim))
    a[0, 0] = 1.0
    a[0, 1] = -1.0
    u, d = denormalize_actions(a, cfg, params)
    assert u.shape == d.shape == (3, 6)
    # admissible: delta in [delta_min, eta], |u| <= eta - delta
    assert np.all(d >= cfg.delta_min - 1e-15) and np.all(d <= eta)
    assert np.all(np.abs(u) <= eta - d + 1e-15)
    back = normalize_actions(u, d, cfg, params)
    free = d < eta  # where delta = eta, u is forced to 0 and a0 is not recoverable
    assert free.sum() >= (17 if eta > cfg.delta_min else 0)
    np.testing.assert_allclose(back[..., 0][free], a[..., 0][free], atol=1e-12)
    if mode == "adaptive" and cfg.delta_min < eta:
        np.testing.assert_allclose(back[..., 1], a[..., 1], atol=1e-12)
    # and the other way: an admissible absolute (u, delta) round-trips
    lo, hi = C.action_bounds(cfg.replace(action_scale="absolute"), params)
    if mode == "fixed":
        u0 = rng.uniform(lo[0], hi[0], size=(3, 6))
        d0 = np.full((3, 6), cfg.delta)
    else:
        d0 = rng.uniform(lo[1], hi[1], size=(3, 6))
        u0 = (eta - d0) * rng.uniform(-1, 1, size=(3, 6))
    a0 = normalize_actions(u0, d0 if mode == "adaptive" else None, cfg, params)
    assert np.all(np.abs(a0) <= 1 + 1e-12)
    u1, d1 = denormalize_actions(a0, cfg, params)
    np.testing.assert_allclose(u1, u0, atol=1e-12)
    np.testing.assert_allclose(d1, d0, atol=1e-12)


def test_denormalize_is_the_documented_map():
    params = _params(eta=1.0)
    cfg = C.ControlConfig(action_mode="adaptive", action_scale="normalized",
                          delta_min=0.2).resolved(params)
    u, d = denormalize_actions(np.array([[[0.5, 0.0], [-1.0, -1.0], [1.0, 1.0]]]), cfg, params)
    # delta = 0.2 + (a1 + 1) / 2 * 0.8; u = a0 * (1 - delta)
    np.testing.assert_allclose(d[0], [0.6, 0.2, 1.0])
    np.testing.assert_allclose(u[0], [0.2, -0.8, 0.0])


@pytest.mark.parametrize("mode", ["fixed", "adaptive"])
def test_clip_normalized_counts_like_absolute(mode):
    params = _params()
    cfg = C.ControlConfig(action_mode=mode, action_scale="normalized").resolved(params)
    d = cfg.action_dim
    a = np.zeros((1, 4, d))
    a[0, 0, 0] = 1.0 + 1e-7    # float32-rounding size: clipped silently
    a[0, 1, 0] = 1.0 + 1e-5    # counted
    a[0, 2, -1] = -3.0         # counted (u in fixed mode, delta in adaptive mode)
    u, delta, clipped = C.clip_actions(a, cfg, params)
    assert clipped[0].tolist() == [False, True, True, False]
    inside = np.clip(a, -1, 1)
    u2, d2 = denormalize_actions(inside, cfg, params)
    assert np.array_equal(u, u2) and np.array_equal(delta, d2)
    assert np.all(np.abs(u) <= params.eta - delta)


@pytest.mark.parametrize("mode", ["fixed", "adaptive"])
def test_normalized_engine_is_the_absolute_engine(mode):
    """The same seed, normalised actions a and absolute denormalize(a): the same run."""
    params = _params(n=8)
    norm = _engine(params, 3, action_mode=mode, action_scale="normalized")
    absl = _engine(params, 3, action_mode=mode)
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    norm.reset(r1)
    absl.reset(r2)
    act = np.random.default_rng(9)
    for _ in range(20):
        a = act.uniform(-1, 1, size=(3, 8, norm.action_dim))
        u, d = denormalize_actions(a, norm.config, params)
        ab = u[..., None] if mode == "fixed" else np.stack((u, d), -1)
        s1, s2 = norm.step(a, r1), absl.step(ab, r2)
        assert np.array_equal(s1.u, s2.u) and np.array_equal(s1.delta, s2.delta)
        assert np.array_equal(norm.state.headings, absl.state.headings)
        assert np.array_equal(s1.rewards, s2.rewards) and np.array_equal(s1.obs, s2.obs)
    assert not norm.clip_counts.any()


def test_fixed_fast_path_equals_the_clip():
    params = _params()
    eng = _engine(params, 2, action_scale="normalized")
    eng.reset(np.random.default_rng(0))
    a = np.random.default_rng(1).uniform(-1, 1, size=(2, 6, 1))
    u, delta, clipped, _ = eng._controls(a)
    u2, d2, c2 = C.clip_actions(a, eng.config, params)
    assert np.array_equal(u, u2) and np.array_equal(delta, d2) and not clipped.any()
    assert not c2.any()


# ---- one success -----------------------------------------------------------------------------

def test_reached_first_hit_and_phi_sum():
    """Order task, zero uncertainty, a complete graph: the spread headings align in one step
    (reached, first_hit = 1), then alternating +-(eta - delta) leaves the band: reached stays
    true, hit does not."""
    params = _params(n=4)
    eng = _engine(params, 1, uncertainty="zero", delta=0.125)
    eng.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))
    assert not eng.hit[0] and not eng.reached[0] and eng.first_hit[0] == -1
    r = eng.step(np.zeros((1, 4, 1)), np.random.default_rng(0))
    assert r.in_target[0] and r.reached[0] and r.first_hit[0] == 1
    phi1 = r.phi[0]
    m = ETA - 0.125
    r = eng.step(np.array([m, -m, m, -m]).reshape(1, 4, 1), np.random.default_rng(0))
    assert not r.in_target[0] and r.reached[0] and r.first_hit[0] == 1
    assert eng.phi_sum[0] == pytest.approx(phi1 + r.phi[0])


def test_closed_edge_counts_as_in_target_and_terminates():
    """A controller landing on the edge max |theta| = alpha/2 (up to the float rounding of
    the step) is in S1_alpha (the 1e-9 slack) and terminate_on_target fires."""
    params = _params(n=4)
    eng = _engine(params, 1, uncertainty="zero", delta=0.125, terminate_on_target=True)
    eng.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))  # thetã = 0 for everybody
    edge = eng.config.alpha / 2
    r = eng.step(np.full((1, 4, 1), edge), np.random.default_rng(0))
    assert np.abs(eng.state.headings).max() == pytest.approx(edge, abs=1e-15)
    assert r.in_target[0] and r.terminated[0] and not r.truncated[0] and r.first_hit[0] == 1
    # just beyond the slack: not in the target set
    eng.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))
    r = eng.step(np.full((1, 4, 1), edge + 1e-6), np.random.default_rng(0))
    assert not r.in_target[0] and not r.terminated[0]


@pytest.mark.parametrize("excess, inside", [(1e-12, True), (1e-6, False)])
def test_disorder_edge_phi_eps(excess, inside):
    params = _params(n=2)
    eng = _engine(params, 1, task="disorder", eps=0.1)
    x = math.acos(0.1 + excess)  # headings +-x: phi = cos(x)
    eng.set_state(_cluster([-x, x]))
    assert eng.measures()[0][0] == pytest.approx(0.1 + excess, abs=1e-15)
    assert bool(eng.hit[0]) is inside and bool(eng.reached[0]) is inside
    assert eng.first_hit[0] == (0 if inside else -1)


# ---- reward composition ----------------------------------------------------------------------

@pytest.mark.parametrize("task", list(TASKS))
@pytest.mark.parametrize("scope", ["shared", "local"])
def test_default_rewards_are_the_task_rewards_bit_for_bit(task, scope):
    params = _params(n=10)
    eng = _engine(params, 2, task=task, reward_scope=scope, action_mode="adaptive")
    rng = np.random.default_rng(3)
    eng.reset(rng)
    act = np.random.default_rng(5)
    for _ in range(5):
        a = act.uniform(eng.action_low, eng.action_high, size=(2, 10, 2))
        r = eng.step(a, rng)
        assert np.array_equal(r.rewards, TASKS[task].reward(scope, eng.snapshot))


@pytest.mark.parametrize("scope", ["shared", "local"])
def test_reward_weight_and_bound_weight(scope):
    params = _params(n=8)
    kw = dict(action_mode="adaptive", task="disorder", reward_scope=scope)
    base = _engine(params, 2, **kw)
    comp = _engine(params, 2, reward_weight=0.5, bound_weight=2.0, **kw)
    r1, r2 = np.random.default_rng(1), np.random.default_rng(1)
    base.reset(r1)
    comp.reset(r2)
    act = np.random.default_rng(2)
    ret = np.zeros((2, 8))
    for _ in range(10):
        a = act.uniform(base.action_low, base.action_high, size=(2, 8, 2))
        lp_before = comp.log_prob_agents.copy()
        s1, s2 = base.step(a, r1), comp.step(a, r2)
        lp = comp.log_prob_agents - lp_before  # (B, n) this step's per-agent log bound
        assert np.ptp(lp) > 0  # per-agent deltas differ, so shared and local differ
        bound = lp if scope == "local" else np.repeat(lp.mean(1, keepdims=True), 8, 1)
        np.testing.assert_allclose(s2.rewards, 0.5 * s1.rewards + 2.0 * bound, rtol=1e-12)
        ret += s2.rewards - 0.5 * s1.rewards
    if scope == "shared":  # the return carries w / n * the log path-probability bound
        np.testing.assert_allclose(ret, np.repeat(2.0 / 8 * comp.log_prob[:, None], 8, 1))
    else:
        np.testing.assert_allclose(ret, 2.0 * comp.log_prob_agents)


def test_target_bonus_on_the_first_hit_only():
    params = _params(n=4)
    eng = _engine(params, 1, uncertainty="zero", delta=0.125, target_bonus=10.0,
                  reward_weight=0.0)
    eng.set_state(_cluster([-0.8, 0.8, -0.8, 0.8]))
    rng = np.random.default_rng(0)
    zero = np.zeros((1, 4, 1))
    assert eng.step(zero, rng).rewards.tolist() == [[10.0] * 4]   # reached at t = 1
    assert eng.step(zero, rng).rewards.tolist() == [[0.0] * 4]    # still in, no new bonus
    # in target already at reset: the first hit is t = 0, no step earns the bonus
    eng.set_state(_cluster([0.0] * 4))
    assert eng.first_hit[0] == 0
    assert eng.step(zero, rng).rewards.tolist() == [[0.0] * 4]
