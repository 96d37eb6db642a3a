"""Proof in code of `result_2`, `result_4` (disconnection), `turn_1` / `turn_2` (turn),
`vortex_1` / `vortex_2`, bifurcation + merging, ``switch`` (`result_1`), and the ``zero`` /
``random`` baselines and the registry. Same batches as the lemma tests: 8 starts (4 extreme,
4 random) x the 6 uncertainty models."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents
from agents.disconnect import result_4_min_K, window_disconnected
from agents.proofs import prove, repeat_states, start_states, turned_angle
from agents.rollout import UNCERTAINTIES, rollout
from agents.turn import bifurcated, turn_time, turn_time_paper
from vicsek_env import UniformNoise, VicsekModel, VicsekParams
from vicsek_env.core.dynamics import VicsekState, initial_state
from vicsek_env.core.metrics import covering_arc, order_parameter
from vicsek_env.core.params import InitialCondition, UniformRadius

PI = math.pi


def params(system, boundary, n, eta, r, v, L):
    return VicsekParams(n=n, system=system, boundary=boundary, L=L, v=v, radius=r,
                        noise=UniformNoise(eta), initial=InitialCondition(region=L))


def proven(policy, p, seed, kind="S1", B=8, alpha=None, positions=False):
    rng = np.random.default_rng(seed)
    report = prove(policy, p, start_states(kind, p, rng, B, alpha=alpha), rng,
                   record_positions=positions)
    assert report.ok, f"{policy!r} on {p}: {report.failures()}"
    return report


# ---- disconnection -------------------------------------------------------------------------

@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [2, 3, 6, 9])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_result_2_window_disconnected(system, n, eta):
    for k, (r, v, T) in enumerate([(0.5, 0.1, 0), (1.0, 0.3, 15), (UniformRadius(0, 1), 0.2, 5)]):
        p = params(system, "open", n, eta, r, v, 2.0)
        pol = agents.make("result_2", T=T)
        rep = proven(pol, p, 10 * n + k, positions=True)
        first, last = pol.window(p)
        assert last - first == T
        assert window_disconnected(rep.run.positions[first:last + 1], rep.run.state.radii,
                                   None).all()


@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [2, 3, 6, 9])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_result_4_window_disconnected(system, n, eta):
    for k, (r, v, L, T) in enumerate([(0.5, 0.1, 1.2, 0), (1.0, 0.3, 3.0, 10),
                                      (UniformRadius(0, 0.4), 0.2, 1.0, 5)]):
        p = params(system, "periodic", n, eta, r, v, L)
        pol = agents.make("result_4", T=T)
        rep = proven(pol, p, 10 * n + k, positions=True)
        first, last = pol.window(p)
        assert window_disconnected(rep.run.positions[first:last + 1], rep.run.state.radii,
                                   p.L).all()


def test_result_4_needs_L_above_2r():
    p = params("II", "periodic", 4, 0.5, 1.0, 0.1, 2.0)
    with pytest.raises(ValueError, match="2 r_max"):
        agents.make("result_4").check(p)
    K = result_4_min_K(0.5, 0.9, 0.1, 2.0)
    assert K >= 4 and 1.0 - 2 * 0.1 * math.sin(1.0 / K) > 0.9
    with pytest.raises(ValueError, match="K = 4"):
        agents.make("result_4", K=4).check(params("II", "periodic", 4, 0.5, 0.96, 0.1, 2.0))


# ---- turn, vortex, bifurcation, merging ----------------------------------------------------

@pytest.mark.parametrize("system", ["I", "II"])
@pytest.mark.parametrize("n", [2, 5, 8])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_turn_reaches_pi_over_2_synchronised(system, n, eta):
    for k, (K, frac, boundary) in enumerate([(2, 0.5, "open"), (8, 1.0, "periodic"),
                                             (20, 0.05, "periodic")]):
        eps = min(frac * eta, 0.9 * (PI - eta / K))
        p = params(system, boundary, n, eta, 1.0, 0.1, 3.0)
        pol = agents.make("turn", K=K, eps=eps)
        rep = proven(pol, p, 10 * n + k, alpha=eps)
        assert rep.T == turn_time(eta, K, eps)
        d = covering_arc(rep.run.headings)  # (T+1, B)
        env = np.array([pol.sync_bound(p, t) for t in range(rep.T + 1)])
        assert (d <= env[:, None] + 1e-9).all()


def test_turn_paper_time_is_one_step_short_against_the_adversary():
    """eta = eps = 0.5, K = 8: the paper's T = 4 leaves the slowest agent at 1.5 < pi/2 -
    eta/(2K) = 1.5396 under b = -delta; the corrected T = 5 reaches the band."""
    eta = eps = 0.5
    K = 8
    assert (turn_time_paper(eta, K, eps), turn_time(eta, K, eps)) == (4, 5)
    p = params("II", "open", 3, eta, 1.0, 0.1, 2.0)
    s0 = start_states("S1", p, np.random.default_rng(0), 4, alpha=eps)
    s = VicsekState(s0.positions, np.full((4, 3), -eps / 2), s0.radii, 0)
    pol = agents.make("turn", K=K, eps=eps)
    run = rollout(pol, p, s, 5, "adversary")
    band = lambda h: (np.abs(h - PI / 2) <= eta / (2 * K) + 1e-9).all(-1)  # noqa: E731
    assert not band(run.headings[4]).any()
    assert band(run.headings[5]).all()


@pytest.mark.parametrize("n", [2, 5, 8])
@pytest.mark.parametrize("eta", [0.3, 1.0, 2.5])
def test_vortex_turns_more_than_2pi(n, eta):
    K = 8
    p = params("I", "periodic", n, eta, 1.0, 0.1, 3.0)
    pol = agents.make("vortex", turns=5, K=K, eps=0.2)
    rep = proven(pol, p, n, alpha=0.2)
    ang = turned_angle(rep.run.headings)
    assert (ang >= 5 * PI / 2 - 0.2 / 2 - eta / (2 * K) - 1e-9).all()
    assert (ang > 2 * PI).all()
    worst_turn = max(turn_time(eta, K, 0.2), turn_time(eta, K, eta / K))
    assert (covering_arc(rep.run.headings) <= 0.2 + worst_turn * eta / K + 1e-9).all()


def test_vortex_refuses_system_II():
    with pytest.raises(ValueError, match="System I only"):
        agents.make("vortex").check(params("II", "open", 4, 0.5, 1.0, 0.1, 2.0))


@pytest.mark.parametrize("system,eta", [("II", 0.3), ("II", 1.0), ("I", 1.3)])
@pytest.mark.parametrize("boundary", ["open", "periodic"])
@pytest.mark.parametrize("n", [4, 5])
def test_bifurcate_then_merge(system, eta, boundary, n):
    p = params(system, boundary, n, eta, 0.5, 0.1, 4.0)
    pol = agents.make("bifurcate_merge", eps=0.2, alpha=0.1)
    rep = proven(pol, p, n)  # merged: S1_0.1 at the bound
    ts = pol.split_time(p)
    split = pol.inner.parts[0].inner  # the direct split construction (groups, band)
    width = 2 * split.tm["beta"] if boundary == "open" else pol.inner.parts[0].inner.eta / \
        split.tm["K"]
    assert bifurcated(rep.run.headings[ts], split.group, width).all()


@pytest.mark.parametrize("boundary", ["open", "periodic"])
@pytest.mark.parametrize("system,eta", [("II", 0.4), ("I", 1.4)])
def test_switch_alternates_order_and_disorder(boundary, system, eta):
    eps = 0.2
    p = params(system, boundary, 6, eta, 0.5, 0.1, 4.0)
    pol = agents.make("switch", eps=eps)
    o, d = pol.half_times(p)
    rng = np.random.default_rng(3)
    s = repeat_states(start_states("any", p, rng, 4), len(UNCERTAINTIES))
    modes = np.tile(UNCERTAINTIES, 4)
    run = rollout(pol, p, s, 2 * (o + d), modes, rng)
    assert run.admissible.all() and (run.delta < p.eta).all()
    phi = order_parameter(run.headings)
    for c in range(2):
        assert (phi[c * (o + d) + o] >= 1 - eps - 1e-9).all()
        assert (phi[(c + 1) * (o + d)] <= eps + 1e-9).all()


# ---- zero, random, registry ----------------------------------------------------------------

def test_zero_with_uniform_b_is_the_noisy_model():
    p = VicsekParams(n=10, noise=UniformNoise(0.4))
    rng = np.random.default_rng(11)
    s = initial_state(p, rng, 3)
    run = rollout(agents.make("zero"), p, s, 20, "uniform", rng, strict=False)
    m = VicsekModel(p, batch=3, seed=11)
    for _ in range(20):
        m.step()
    np.testing.assert_allclose(run.state.headings, m.state.headings, atol=1e-12)
    assert (run.u == 0).all() and (run.delta == 0.4).all() and run.admissible.all()


def test_random_policy_is_admissible_and_seeded():
    p = params("I", "periodic", 7, 0.8, 1.0, 0.1, 3.0)
    s = start_states("any", p, np.random.default_rng(0), 4)
    a = rollout(agents.make("random", seed=5), p, s, 30, "uniform", np.random.default_rng(1))
    b = rollout(agents.make("random", seed=5), p, s, 30, "uniform", np.random.default_rng(1))
    assert a.admissible.all() and (a.delta < p.eta).all()
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_allclose(a.log_path_prob, np.log(a.delta / p.eta).sum(axis=(0, 2)))


ISSUE_NAMES = ["lem1", "lem1_2", "lem3", "lem3_new", "lem4", "lem4_new", "result_2",
               "result_4", "turn", "vortex", "bifurcate_merge", "switch", "zero", "random"]


def test_registry_has_the_issue_controllers():
    assert set(ISSUE_NAMES) <= set(agents.available())
    for name in agents.available():
        pol = agents.make(name)
        assert isinstance(pol, agents.Policy)
        assert agents.describe(name)


def test_make_and_loaders_reject_bad_input():
    with pytest.raises(ValueError, match="is invalid"):
        agents.make("nope")
    with pytest.raises(ValueError, match="bad keyword"):
        agents.make("lem1", nonsense=1)
    with pytest.raises(ValueError, match="no loader"):
        agents.load_policy("sb3x:some/path.zip")
    with pytest.raises(ValueError, match="prefix"):
        agents.register_loader("a:b", lambda rest: None)


def test_loader_hook():
    agents.register_loader("test-const", lambda rest, **kw: agents.make("zero", delta=float(rest)))
    try:
        pol = agents.load_policy("test-const:0.1")
        p = params("II", "open", 3, 0.5, 1.0, 0.1, 2.0)
        s = start_states("any", p, np.random.default_rng(0), 4)
        pol.reset(p, s)
        assert (pol.act(s, s.headings, 0)[1] == 0.1).all()
    finally:
        agents.POLICY_LOADERS.pop("test-const")


def test_chain_bound_is_the_sum():
    p = params("II", "open", 4, 0.5, 0.5, 0.1, 2.0)
    chain = agents.make("lem1+lem3", eps=0.3)
    assert chain.bound(p) == agents.make("lem1").bound(p) + agents.make("lem3", eps=0.3).bound(p)
    proven(chain, p, 0, kind="any")


def test_act_before_reset_and_bad_shapes_raise():
    p = params("II", "open", 4, 0.5, 0.5, 0.1, 2.0)
    pol = agents.make("lem1")
    s = start_states("any", p, np.random.default_rng(0), 4)
    with pytest.raises(ValueError, match="before reset"):
        pol.act(s, s.headings, 0)
    pol.reset(p, s)
    with pytest.raises(ValueError, match="shape"):
        pol.act(s, s.headings[:, :2], 0)
