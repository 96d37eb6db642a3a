"""Rare-event estimates: exact likelihood ratios (unbiased against plain Monte Carlo), the
JSON of ``vicsek rare-event``, and the layering (the proposal is passed in)."""

import json
import math

import numpy as np
import pytest

from vicsek_env.core.noise import UniformNoise
from vicsek_env.core.params import VicsekParams
from vicsek_env.science import rare_event as re_


class FixedTilt:
    """A duck-typed proposal: agent 0 pushed up, agent 1 down, delta = eta / 4."""

    name = "fixed"

    def reset(self, params, state, strict=True):
        self.eta = params.eta

    def act(self, state, aligned, t):
        B, n = aligned.shape
        u = np.where(np.arange(n) % 2 == 0, 0.5, -0.5) * self.eta
        return np.broadcast_to(u, (B, n)).copy(), np.full((B, n), self.eta / 4)


def two_walkers():
    # radius 0: each agent its own neighbour, headings are independent random walks
    p = VicsekParams(n=2, system="I", boundary="open", L=1.0, v=0.01, radius=0.0,
                     noise=UniformNoise(1.0))
    return p, re_.ordered_start(p, 0)


@pytest.mark.parametrize("mixture", ["agent", "path"])
def test_importance_sampling_is_unbiased_against_plain_monte_carlo(mixture):
    p, s = two_walkers()
    mc = re_.plain_monte_carlo(p, s, "disorder", 3, samples=40_000, eps=0.05, seed=1)
    assert 1e-3 < mc.estimate < 0.1
    est = re_.importance_sample(p, s, "disorder", 3, FixedTilt(), samples=40_000, w=0.5,
                                mixture=mixture, eps=0.05, seed=2, bound_samples=16)
    half = lambda r: (r.ci_high - r.ci_low) / 2  # noqa: E731
    assert abs(est.estimate - mc.estimate) < 1.5 * math.hypot(half(est), half(mc))
    assert est.ess > (10 if mixture == "agent" else 100) and est.bound > 0
    # the bound: the w = 1 paths' prod P(I) = (1/8)^(2 t) up to their hit
    assert est.bound <= est.ci_high


def test_plain_monte_carlo_with_no_hit_is_the_rule_of_three():
    p, s = two_walkers()
    r = re_.plain_monte_carlo(p, s, "disorder", 1, samples=300, eps=0.05)
    assert r.estimate == 0 and r.ci_high == pytest.approx(3 / 300)


def test_targets_and_bad_arguments():
    p, s = two_walkers()
    assert not re_.in_target("spread", s, p)[0] and not re_.in_target("disorder", s, p)[0]
    assert re_.in_target("disconnect", s, p)[0] == (
        np.linalg.norm(s.positions[0, 0] - s.positions[0, 1]) > 0)
    with pytest.raises(ValueError, match="target"):
        re_.importance_sample(p, s, "nowhere", 3, FixedTilt())
    with pytest.raises(ValueError, match="w = 1"):
        re_.importance_sample(p, s, "spread", 3, FixedTilt(), w=1.0)


def test_the_rare_event_command_prints_json(capsys):
    from vicsek_env.cli import main

    rc = main(["rare-event", "--target", "disorder", "--n", "4", "--L", "0.3", "--v", "0.2",
               "--radius", "0.2", "--eta", "1.0", "--T", "6", "--samples", "2000",
               "--mixture", "path", "--plain", "2000", "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(d)[:6] == ["estimate", "ci_low", "ci_high", "ess", "bound", "samples"]
    assert d["samples"] == 2000 and 0 < d["estimate"] < 1 and d["bound"] < d["estimate"]
    pl = d["plain"]
    assert abs(d["estimate"] - pl["estimate"]) < 1.5 * math.hypot(
        (d["ci_high"] - d["ci_low"]) / 2, (pl["ci_high"] - pl["ci_low"]) / 2)


def test_rare_event_refuses_gaussian_without_sigma(capsys):
    from vicsek_env.cli import main

    with pytest.raises(SystemExit) as info:
        main(["rare-event", "--noise", "gaussian"])
    assert info.value.code == 2 and "--sigma" in capsys.readouterr().err


# ---- splitting, the exact two-walker case, the warnings ----------------------------------

def walkers(eta):
    p = VicsekParams(n=2, system="I", boundary="open", L=1.0, v=0.01, radius=0.0,
                     noise=UniformNoise(eta))
    return p, re_.ordered_start(p, 0)


def flock(eta=0.8):
    p = VicsekParams(n=8, system="I", boundary="open", L=0.3, v=0.2, radius=0.2,
                     noise=UniformNoise(eta))
    return p, re_.ordered_start(p, 0)


def test_exact_two_walkers_is_exact():
    # T = 1: P(|xi_1 - xi_2| >= a) = (2 eta - a)^2 / (2 eta)^2 in closed form
    a = 2 * math.acos(0.9)
    assert re_.exact_two_walkers(0.6, 0.9, 1) == pytest.approx((1.2 - a) ** 2 / 1.2**2,
                                                                rel=1e-12)
    # converged in the grid, and against plain Monte Carlo at ~1e-3
    e = re_.exact_two_walkers(0.25, 0.5, 10)
    assert e == pytest.approx(re_.exact_two_walkers(0.25, 0.5, 10, grid=80001), rel=1e-5)
    assert 1e-3 < e < 1.2e-3
    p, s = walkers(0.25)
    mc = re_.plain_monte_carlo(p, s, "disorder", 10, samples=60_000, eps=0.5, seed=3)
    assert mc.ci_low <= e <= mc.ci_high
    with pytest.raises(ValueError, match="eta = 1.5 is invalid"):
        re_.exact_two_walkers(1.5, 0.5, 3)


def test_splitting_matches_the_exact_answer_at_1e_9():
    """p = 2.3e-9, where plain Monte Carlo would need ~10^10 paths for 10% error."""
    p, s = walkers(0.1)
    exact = re_.exact_two_walkers(0.1, 0.5, 20)
    assert 2e-9 < exact < 3e-9
    r = re_.splitting(p, s, "disorder", 20, particles=600, replicates=12, eps=0.5, seed=1)
    assert r.ci_low <= exact <= r.ci_high and r.trusted, r
    assert abs(r.estimate / exact - 1) < 0.5 and r.speedup > 1e5
    assert r.samples == 600 * 12 and r.replicates == 12 and r.method == "splitting"


def test_splitting_agrees_with_plain_monte_carlo_on_a_flock():
    p, s = flock(0.8)
    mc = re_.plain_monte_carlo(p, s, "disorder", 12, samples=20_000, eps=0.1, seed=5)
    assert 1e-2 < mc.estimate < 5e-2
    r = re_.splitting(p, s, "disorder", 12, particles=400, replicates=10, eps=0.1, seed=2)
    half = lambda x: (x.ci_high - x.ci_low) / 2  # noqa: E731
    assert abs(r.estimate - mc.estimate) < 1.5 * math.hypot(half(r), half(mc)) and r.trusted


def test_splitting_on_disconnection_uses_the_bottleneck_score():
    p = VicsekParams(n=6, system="I", boundary="open", L=0.3, v=0.05, radius=0.3,
                     noise=UniformNoise(0.5))
    rng = np.random.default_rng(0)
    from vicsek_env.core.dynamics import initial_state

    st = initial_state(p, rng, 200)
    # the score is on the target's edge at 1: > 1 exactly when G(t) is disconnected
    np.testing.assert_array_equal(re_.score("disconnect", st, p) > 1,
                                  re_.in_target("disconnect", st, p))
    s = re_.ordered_start(p, 0)
    mc = re_.plain_monte_carlo(p, s, "disconnect", 20, samples=4000, seed=1)
    r = re_.splitting(p, s, "disconnect", 20, particles=300, replicates=10, lam=2.0, seed=3)
    half = lambda x: (x.ci_high - x.ci_low) / 2  # noqa: E731
    assert abs(r.estimate - mc.estimate) < 1.5 * math.hypot(half(r), half(mc))


def test_an_over_tilted_splitting_is_warned_about():
    """lam far too large: the resampling collapses onto a few particles and the estimate is
    heavy-tailed (typically far too small); the warning says so and no speed-up is given."""
    p, s = walkers(0.25)
    r = re_.splitting(p, s, "disorder", 10, particles=300, replicates=10, lam=256.0, eps=0.5)
    assert "resampling" in r.warning and math.isnan(r.speedup) and not r.trusted
    with pytest.raises(ValueError, match="replicates"):
        re_.splitting(p, s, "disorder", 10, replicates=1)
    with pytest.raises(ValueError, match="lam"):
        re_.splitting(p, s, "disorder", 10, lam=-1.0)


def test_a_degenerate_importance_sample_is_warned_about():
    # two weights of 1e-20 and 1: ESS ~ 1
    logz = np.array([0.0, -46.0] + [-np.inf] * 998)
    r = re_._summary(logz, 2, 1000, w=0.5, mixture="agent", target="spread", T=3,
                     log_bound=-10.0, seconds=0.0)
    assert r.ess < 2 and "ESS" in r.warning and math.isnan(r.speedup)


def test_the_rare_event_command_runs_splitting(capsys):
    from vicsek_env.cli import main

    rc = main(["rare-event", "--target", "disorder", "--method", "splitting", "--n", "2",
               "--radius", "0", "--eta", "0.25", "--eps", "0.5", "--T", "10",
               "--particles", "300", "--replicates", "10", "--lam", "16", "--json"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(d)[:6] == ["estimate", "ci_low", "ci_high", "ess", "bound", "samples"]
    exact = re_.exact_two_walkers(0.25, 0.5, 10)
    assert d["ci_low"] <= exact <= d["ci_high"] and d["samples"] == 3000
    assert d["method"] == "splitting" and d["speedup"] > 1 and d["warning"] == ""


def test_an_importance_sample_stuck_in_the_controllers_tube_is_warned_about():
    """The per-path mixture at p ~ 4e-9: a high ESS, but the estimate is the Lemma bound's
    ~4e-68 (only the controller's tube): the warning points to splitting."""
    from agents.proposals import proposal

    p, s = flock(0.37)
    pol = proposal("disorder", p, eps=0.1, T=12)
    r = re_.importance_sample(p, s, "disorder", 12, pol, samples=1000, w=0.5, mixture="path",
                              eps=0.1, batch=1000, bound_samples=16)
    assert r.ess > 100 and r.estimate < 1e-50
    assert "tube" in r.warning and math.isnan(r.speedup)
