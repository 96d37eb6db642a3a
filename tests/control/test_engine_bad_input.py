"""Bad input to the engine and its config (second review): refused with a ValueError that
names what is wrong, before any generator moves, so a retry gives the trajectory the bad
call would not have changed."""

from __future__ import annotations

import numpy as np
import pytest

import vicsek_env
from vicsek_env import VicsekParams
from vicsek_env.control import ControlConfig, ControlledVicsek
from vicsek_env.control.uncertainty import check_rng, sample_uncertainty
from vicsek_env.core.noise import CustomNoise

B, N = 3, 4
ZERO = np.zeros((B, N, 1))


def _engine(**kw):
    e = ControlledVicsek(VicsekParams(n=N), batch=B, **kw)
    g = np.random.default_rng(0)
    e.reset(g)
    return e, g


def _same(a, b):
    return (np.array_equal(a.state.headings, b.state.headings)
            and np.array_equal(a.state.positions, b.state.positions))


@pytest.mark.parametrize("which", [True, np.True_, "abc", np.array([0, 1, 2]), [1, 0, 1],
                                   np.array([True, False]), np.ones((B, 1), bool),
                                   np.array([0.0, 1.0, 1.0]), {0: True}])
def test_a_bad_reset_mask_is_refused_before_any_draw(which):
    e, g = _engine()
    ref, gr = _engine()
    with pytest.raises(ValueError, match=rf"which is invalid .*: must be a bool mask of "
                                         rf"shape \({B},\)"):
        e.reset(g, which=which)
    assert _same(e, ref) and g.bit_generator.state == gr.bit_generator.state
    mask = np.array([True, False, True])
    e.reset(g, which=mask)
    ref.reset(gr, which=mask.tolist())  # a list of bools is a mask too
    assert _same(e, ref)


@pytest.mark.parametrize("rng", [None, 5, np.random.RandomState(0), "g"])
def test_reset_needs_a_generator(rng):
    e, _ = _engine()
    with pytest.raises(ValueError, match=r"rng = .* is invalid: must be a "
                                         r"numpy.random.Generator"):
        e.reset(rng)


@pytest.mark.parametrize("rng, match", [
    (None, r"rng = None is invalid: must be a numpy.random.Generator .* or a list of B = 3"),
    (5, r"rng = 5 is invalid"),
    (np.random.RandomState(0), r"rng = RandomState.* is invalid"),
    ([np.random.default_rng(0)] * 2, r"rng is a sequence of 2 generators: expected one per "
                                     r"copy, B = 3"),
    ("abc", r"rng = 'abc' is invalid"),
])
def test_step_needs_a_generator_or_one_per_copy(rng, match):
    cfg = ControlConfig(uncertainty="extreme")  # the general draw, not the uniform fast path
    e = ControlledVicsek(VicsekParams(n=N), cfg, batch=B)
    e.reset(np.random.default_rng(0))
    h = e.state.headings.copy()
    with pytest.raises(ValueError, match=match):
        e.step(ZERO, rng)
    assert np.array_equal(e.state.headings, h)


def test_one_bad_generator_among_the_copies_moves_none():
    cfg = ControlConfig(uncertainty="noise")
    e = ControlledVicsek(VicsekParams(n=N), cfg, batch=B)
    e.reset(np.random.default_rng(0))
    gens = [np.random.default_rng(k) for k in range(2)]
    before = [g.bit_generator.state for g in gens]
    with pytest.raises(ValueError, match=r"rng\[2\] = 5 is invalid: must be a "
                                         r"numpy.random.Generator"):
        e.step(ZERO, [*gens, 5])
    assert [g.bit_generator.state for g in gens] == before


def _bad_adversary(state, u, delta):
    return 2 * delta


def _raising_adversary(state, u, delta):
    raise RuntimeError("adversary failed")


@pytest.mark.parametrize("adversary, error", [(_bad_adversary, ValueError),
                                              (_raising_adversary, RuntimeError)])
def test_a_failing_adversary_among_mixed_modes_leaves_the_generator(adversary, error):
    cfg = ControlConfig(uncertainty=("uniform", "adversary", "uniform"))
    e = ControlledVicsek(VicsekParams(n=N), cfg, batch=B, adversary=adversary)
    ok = ControlledVicsek(VicsekParams(n=N), cfg, batch=B, adversary=lambda s, u, d: 0 * d)
    g, g2 = np.random.default_rng(0), np.random.default_rng(0)
    e.reset(g)
    ok.reset(g2)
    h = e.state.headings.copy()
    with pytest.raises(error):
        e.step(ZERO, g)
    assert g.bit_generator.state == g2.bit_generator.state
    assert np.array_equal(e.state.headings, h)


def _noise_engine(fail_on: int | None):
    calls = {"k": 0}

    def ppf(q):
        calls["k"] += 1
        if calls["k"] == fail_on:  # e.g. the second copy's conditioned draw fails
            raise RuntimeError("ppf failed")
        return -0.5 + np.asarray(q)

    noise = CustomNoise(sampler=lambda rng, shape: rng.uniform(-0.5, 0.5, shape),
                        cdf_fn=lambda x: np.clip(x + 0.5, 0, 1), eta=0.5, ppf_fn=ppf)
    e = ControlledVicsek(VicsekParams(n=N, noise=noise), ControlConfig(uncertainty="noise"),
                         batch=B)
    e.reset(np.random.default_rng(1))
    return e, [np.random.default_rng(k) for k in range(B)]


def test_a_failing_inverse_cdf_moves_no_generator():
    e, gens = _noise_engine(fail_on=2)
    ref, ref_gens = _noise_engine(fail_on=None)
    before = [g.bit_generator.state for g in gens]
    with pytest.raises(RuntimeError, match="ppf failed"):
        e.step(ZERO, gens)
    assert [g.bit_generator.state for g in gens] == before
    assert np.array_equal(e.state.headings, ref.state.headings)
    for _ in range(3):  # the retry and later steps draw what an engine never failed draws
        r, r_ref = e.step(ZERO, gens), ref.step(ZERO, ref_gens)
        assert np.array_equal(r.b, r_ref.b)
        assert np.array_equal(e.state.headings, ref.state.headings)
        assert np.array_equal(e.state.positions, ref.state.positions)


def test_check_rng_and_sample_uncertainty_agree_on_a_good_rng():
    g = np.random.default_rng(3)
    assert check_rng(g, 4) == [g]
    gens = [np.random.default_rng(k) for k in range(2)]
    assert check_rng(tuple(gens), 2) == gens
    p = VicsekParams(n=N)
    u = np.zeros((2, N))
    d = np.full((2, N), 0.1)
    b = sample_uncertainty("uniform", p, gens, None, u, d)
    assert b.shape == (2, N) and np.all(np.abs(b) <= d)


def test_k_is_bounded_by_what_can_be_observed():
    assert vicsek_env.make("vicsek/order-v1", n=12, K=20).config.K == 20  # spare slots: ok
    assert vicsek_env.make("vicsek/order-v1", n=2000, K=1999).config.K == 1999
    with pytest.raises(ValueError, match=r"ControlConfig.K = 100000000 is invalid for n = 5: "
                                         r"must be <= max\(n - 1, 1024\) = 1024"):
        vicsek_env.make("vicsek/order-v1", n=5, K=10**8)
    with pytest.raises(ValueError, match=r"ControlConfig.K = 2000 is invalid for n = 1500: "
                                         r"must be <= max\(n - 1, 1024\) = 1499"):
        vicsek_env.make("vicsek/order-v1", n=1500, K=2000)


def test_an_eta_above_two_pi_names_eta_not_alpha():
    with pytest.raises(ValueError, match=r"ControlConfig.alpha is not given, so it defaults "
                                         r"to eta = 7.0, which is above 2 pi"):
        vicsek_env.make("vicsek/order-v1", eta=7.0)
    assert vicsek_env.make("vicsek/order-v1", eta=7.0, alpha=3.0).config.alpha == 3.0
