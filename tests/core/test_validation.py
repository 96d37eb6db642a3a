"""Every invalid input raises a ValueError that names the field, the value and what is allowed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vicsek_env import (
    CustomNoise,
    CustomWeights,
    GaussianNoise,
    InitialCondition,
    LeaderFollowerWeights,
    UniformNoise,
    UniformRadius,
    VicsekModel,
    VicsekParams,
    VicsekState,
    step,
)
from vicsek_env.core.dynamics import initial_state, run_steps

INVALID_PARAMS = [
    (dict(n=1), r"VicsekParams\.n = 1 .*integer >= 2"),
    (dict(n=2.5), r"VicsekParams\.n = 2\.5"),
    (dict(n=True), r"VicsekParams\.n = True"),
    (dict(system="III"), r"VicsekParams\.system = 'III' .*'I' or 'II'"),
    (dict(boundary="torus"), r"VicsekParams\.boundary = 'torus'"),
    (dict(L=0.0), r"VicsekParams\.L = 0\.0 .*> 0"),
    (dict(L=-2.0), r"VicsekParams\.L = -2\.0"),
    (dict(L=math.inf), r"VicsekParams\.L = inf"),
    (dict(L=math.nan), r"VicsekParams\.L = nan"),
    (dict(v=0.0), r"VicsekParams\.v = 0\.0 .*> 0"),
    (dict(v=-1.0), r"VicsekParams\.v = -1\.0"),
    (dict(v=math.nan), r"VicsekParams\.v = nan"),
    (dict(radius=-0.5), r"VicsekParams\.radius = -0\.5 .*>= 0"),
    (dict(radius=math.inf), r"VicsekParams\.radius = inf"),
    (dict(n=3, radius=(1.0, -1.0, 1.0)), r"VicsekParams\.radius\[1\] = -1\.0 .*>= 0"),
    (dict(n=3, radius=(1.0, 1.0)), r"VicsekParams\.radius has shape \(2,\): expected \(3\)"),
    (dict(n=3, radius=(1.0, math.nan, 1.0)), r"VicsekParams\.radius contains nan"),
    (dict(noise="uniform"), r"VicsekParams\.noise = 'uniform' .*Noise"),
    (dict(weights="default"), r"VicsekParams\.weights = 'default'"),
    (dict(n=3, weights=LeaderFollowerWeights((-1, 0))), r"leader_of has 2 entries: expected"),
    (dict(n=2, L=1.0, initial=InitialCondition("given", positions=((0.5, 0.5), (1.5, 0.2)),
                                                headings=(0.0, 0.0))),
     r"initial\.positions is invalid: must lie in \[0, L\)"),
    (dict(n=3, initial=InitialCondition("given", positions=((0, 0), (1, 1)),
                                        headings=(0.0, 0.1))),
     r"initial has 2 agents: expected n = 3"),
]


@pytest.mark.parametrize("kwargs,pattern", INVALID_PARAMS)
def test_invalid_params_are_rejected_with_a_clear_message(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        VicsekParams(**kwargs)


@pytest.mark.parametrize(
    "make,pattern",
    [
        (lambda: UniformNoise(0.0), r"UniformNoise\.eta = 0\.0 .*> 0"),
        (lambda: UniformNoise(-0.1), r"UniformNoise\.eta = -0\.1"),
        (lambda: UniformNoise(math.nan), r"UniformNoise\.eta = nan"),
        (lambda: GaussianNoise(), r"exactly one of std and variance"),
        (lambda: GaussianNoise(std=0.1, variance=0.01), r"exactly one of std and variance"),
        (lambda: GaussianNoise(std=-1.0), r"GaussianNoise\.std = -1\.0"),
        (lambda: GaussianNoise(variance=0.0), r"GaussianNoise\.variance = 0\.0"),
        (lambda: GaussianNoise(std=0.1, eta=math.inf), r"GaussianNoise\.eta = inf"),
        (lambda: CustomNoise(sampler=1, cdf_fn=abs, eta=1.0), r"CustomNoise\.sampler"),
        (lambda: UniformRadius(-1.0, 2.0), r"UniformRadius\.low = -1\.0"),
        (lambda: UniformRadius(2.0, 1.0), r"UniformRadius\.high = 1\.0 .*>= low"),
        (lambda: LeaderFollowerWeights((0, -1)), r"leader_of\[0\] = 0 .*another agent"),
        (lambda: LeaderFollowerWeights((5, -1)), r"leader_of\[0\] = 5"),
        (lambda: LeaderFollowerWeights((1, -1), gain=0.0), r"LeaderFollowerWeights\.gain"),
        (lambda: CustomWeights(fn=None), r"CustomWeights\.fn"),
        (lambda: InitialCondition(kind="grid"), r"InitialCondition\.kind = 'grid'"),
        (lambda: InitialCondition("given", positions=((0, 0),), headings=(4.0,)),
         r"headings is invalid: every heading must lie in \[-pi, pi\)"),
        (lambda: InitialCondition("given", positions=((0, math.nan),), headings=(0.0,)),
         r"InitialCondition\.positions contains nan"),
        (lambda: InitialCondition("given", positions=((0, 0, 0),), headings=(0.0,)),
         r"InitialCondition\.positions has shape \(1, 3\)"),
    ],
)
def test_invalid_components_are_rejected(make, pattern):
    with pytest.raises(ValueError, match=pattern):
        make()


def _state(B=2, n=5, L=3.0, seed=0):
    rng = np.random.default_rng(seed)
    return VicsekState(rng.uniform(0, L, (B, n, 2)), rng.uniform(-3, 3, (B, n)), np.ones((B, n)))


def test_step_rejects_bad_increments_and_leaves_state_untouched():
    params = VicsekParams(n=5, L=3.0)
    state = _state()
    before = state.copy()
    with pytest.raises(ValueError, match=r"increments has shape \(2, 4\): expected \(2, 5\)"):
        step(state, np.zeros((2, 4)), params)
    bad = np.zeros((2, 5))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"increments contains nan at index \(1, 3\)"):
        step(state, bad, params)
    bad[1, 3] = np.inf
    with pytest.raises(ValueError, match=r"increments contains inf"):
        run_steps(state, params, bad[None])
    np.testing.assert_array_equal(state.headings, before.headings)
    np.testing.assert_array_equal(state.positions, before.positions)


def test_state_validation_names_the_field():
    params = VicsekParams(n=5, L=3.0)
    good = _state()
    assert good.validate(params) is good
    cases = [
        (VicsekState(good.positions, good.headings[:, :4], good.radii), r"n = 4 agents"),
        (VicsekState(good.positions[:, :, :1], good.headings, good.radii),
         r"VicsekState\.positions has shape \(2, 5, 1\)"),
        (VicsekState(np.where(good.positions > 2, np.nan, good.positions), good.headings,
                     good.radii), r"VicsekState\.positions contains nan"),
        (VicsekState(good.positions, good.headings + 10, good.radii), r"\[-pi, pi\)"),
        (VicsekState(good.positions + 5, good.headings, good.radii), r"\[0, L\)"),
        (VicsekState(good.positions, good.headings, -good.radii), r"radii must be >= 0"),
        (VicsekState(good.positions, good.headings[0], good.radii), r"expected \(B, n\)"),
    ]
    for state, pattern in cases:
        with pytest.raises(ValueError, match=pattern):
            state.validate(params)


def test_model_set_state_validates_and_keeps_the_old_state():
    params = VicsekParams(n=5, L=3.0)
    model = VicsekModel(params, batch=2, seed=0)
    old = model.state
    bad = VicsekState(old.positions, old.headings + 10, old.radii)
    with pytest.raises(ValueError):
        model.set_state(bad)
    assert model.state is old


def test_custom_weights_that_break_the_conditions_are_rejected():
    n = 6
    params_i = VicsekParams(n=n, L=2.0, radius=0.3,
                            weights=CustomWeights(lambda p, h, r, m: np.zeros((n, n))))
    params_ii = VicsekParams(n=n, L=2.0, radius=0.3,
                             weights=CustomWeights(lambda p, h, r, m: np.ones((n, n))))
    params_neg = VicsekParams(n=n, L=2.0, radius=0.3,
                              weights=CustomWeights(lambda p, h, r, m: -np.eye(n)))
    positions = np.array([[[0.1 + 0.3 * i, 0.1] for i in range(n)]])
    state = VicsekState(positions, np.zeros((1, n)), np.full((1, n), 0.3))
    with pytest.raises(ValueError, match=r"breaks \(i\): f_ii > 0, but f\[0, 0\] = 0\.0"):
        step(state, np.zeros((1, n)), params_i)
    with pytest.raises(ValueError, match=r"breaks \(ii\): f_ij = 0 when"):
        step(state, np.zeros((1, n)), params_ii)
    with pytest.raises(ValueError, match=r"negative, NaN or inf"):
        step(state, np.zeros((1, n)), params_neg)


def test_initial_state_rejects_bad_batch():
    params = VicsekParams(n=4)
    with pytest.raises(ValueError, match=r"batch = 0 is invalid"):
        initial_state(params, np.random.default_rng(0), 0)


def test_params_round_trip_through_json():
    import json

    p = VicsekParams(n=4, system="II", boundary="open", L=3.0, radius=UniformRadius(0.0, 2.0),
                     noise=GaussianNoise(variance=0.06),
                     weights=LeaderFollowerWeights.single_leader(4, leader=1, gain=3.0))
    q = VicsekParams.from_dict(json.loads(p.to_json()))
    assert q == p
