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
