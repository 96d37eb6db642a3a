"""Bad input to the parameter objects (review of bad-input defects 5, 6 and 7): a ValueError
at construction naming the field, the value and what is allowed; valid input unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vicsek_env import (
    GaussianNoise,
    InitialCondition,
    LeaderFollowerWeights,
    UniformNoise,
    VicsekParams,
)
from vicsek_env.core.params import noise_from_dict
from vicsek_env.core.validation import check_array

# ---- LeaderFollowerWeights (defect 5) ------------------------------------------------------

BAD_WEIGHTS = [
    (dict(leader_of=(1.5, 0)), r"leader_of\[0\] = 1\.5 is invalid: must be an integer"),
    (dict(leader_of=(1.0, -1)), r"leader_of\[0\] = 1\.0 is invalid: must be an integer"),
    (dict(leader_of=(True, -1)), r"leader_of\[0\] = True is invalid"),
    (dict(leader_of=(np.True_, -1)), r"leader_of\[0\] = np\.True_ is invalid"),
    (dict(leader_of=("1", -1)), r"leader_of\[0\] = '1' is invalid"),
    (dict(leader_of=(math.nan, 0)), r"leader_of\[0\] = nan is invalid"),
    (dict(leader_of=(-1, None)), r"leader_of\[1\] = None is invalid"),
    (dict(leader_of=((1,), (0,))), r"LeaderFollowerWeights\.leader_of = \(\(1,\), \(0,\)\) is "
                                   r"invalid: must be a sequence of agent indices"),
    (dict(leader_of="10"), r"LeaderFollowerWeights\.leader_of = '10' is invalid"),
    (dict(leader_of=5), r"LeaderFollowerWeights\.leader_of = 5 is invalid"),
    (dict(leader_of=()), r"LeaderFollowerWeights\.leader_of = \(\) is invalid: .*at least 2"),
    (dict(leader_of=(1, -1), exclusive="no"),
     r"LeaderFollowerWeights\.exclusive = 'no' is invalid: must be True or False"),
    (dict(leader_of=(1, -1), exclusive=None), r"LeaderFollowerWeights\.exclusive = None"),
    (dict(leader_of=(1, -1), exclusive=1), r"LeaderFollowerWeights\.exclusive = 1 "),
    (dict(leader_of=(1, -1), gain=True), r"LeaderFollowerWeights\.gain = True is invalid"),
    (dict(leader_of=(1, -1), gain="10"), r"LeaderFollowerWeights\.gain = '10' is invalid"),
    (dict(leader_of=(1, -1), gain=math.nan), r"LeaderFollowerWeights\.gain = nan is invalid"),
]


@pytest.mark.parametrize("kwargs, pattern", BAD_WEIGHTS, ids=[repr(k) for k, _ in BAD_WEIGHTS])
def test_leader_follower_weights_refuse_bad_fields(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        LeaderFollowerWeights(**kwargs)


def test_leader_follower_weights_valid_input_is_unchanged():
    w = LeaderFollowerWeights(np.array([1, -1, 1]), gain=np.float64(3.0), exclusive=np.True_)
    assert w.leader_of == (1, -1, 1) and all(type(x) is int for x in w.leader_of)
    assert w.exclusive is True and w.gain == 3.0
    w = LeaderFollowerWeights([np.int32(2), -1, 1], gain=4, exclusive=False)
    assert w.leader_of == (2, -1, 1) and w.exclusive is False and w.gain == 4
    assert LeaderFollowerWeights.single_leader(4, 2).leader_of == (2, 2, -1, 2)


# ---- per-agent and given arrays (defect 6) -------------------------------------------------

@pytest.mark.parametrize("radius, shown", [
    ((True,) * 4, r"True at index \(0,\)"),
    (("1",) * 4, r"'1' at index \(0,\)"),
    ((1.0, 1.0, 1.0, True), r"True at index \(3,\)"),  # numpy would cast it to float64
    ((1.0, "2", 1.0, 1.0), r"'2' at index \(1,\)"),
    ((1.0, None, 1.0, 1.0), r"None at index \(1,\)"),
    ([1 + 1j] * 4, r"\(1\+1j\) at index \(0,\)"),
    (np.ones(4, dtype=bool), r"True at index \(0,\)"),
])
def test_per_agent_radii_must_be_real_numbers(radius, shown):
    with pytest.raises(ValueError, match=r"VicsekParams\.radius contains " + shown
                       + r".*real numbers \(int or float, not bool or str\)"):
        VicsekParams(n=4, radius=radius)


def test_per_agent_radii_valid_input_is_unchanged():
    assert VicsekParams(n=3, radius=(1, 2.5, np.float32(0.5))).radius == (1.0, 2.5, 0.5)
    assert VicsekParams(n=3, radius=np.array([1, 2, 3])).radius == (1.0, 2.0, 3.0)
    assert VicsekParams(n=3, radius=[np.int64(1), 2**40, 0.0]).radius == (1.0, 2.0**40, 0.0)


def test_check_array_refuses_bool_and_str_entries_and_keeps_numbers():
    with pytest.raises(ValueError, match=r"f contains True at index \(1, 0\)"):
        check_array("f", ((0.0, 1.0), (True, 0.0)), (None, 2))
    with pytest.raises(ValueError, match=r"f contains 'garbage' at index \(\)"):
        check_array("f", "garbage", (None, 2))
    with pytest.raises(ValueError, match=r"f is invalid: cannot be read as a float array"):
        check_array("f", [[1.0], [1.0, 2.0]], (None, 2))
    out = check_array("f", [np.arange(2.0), np.arange(2.0)], (None, 2))
    assert out.dtype == np.float64 and out.shape == (2, 2)
    assert check_array("f", np.zeros((0, 2)), (None, 2)).shape == (0, 2)


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(kind="given", positions=((True, False), (1, 1)), headings=(0.0, 0.0)),
     r"InitialCondition\.positions contains True at index \(0, 0\)"),
    (dict(kind="given", positions=(("0", "0"), ("1", "1")), headings=(0.0, 0.0)),
     r"InitialCondition\.positions contains '0' at index \(0, 0\)"),
    (dict(kind="given", positions=((0, 0), (1, 1)), headings=(0.0, False)),
     r"InitialCondition\.headings contains False at index \(1,\)"),
    (dict(kind="given", positions="garbage", headings=(0.0,)),
     r"InitialCondition\.positions contains 'garbage'"),
    (dict(kind="uniform", positions="garbage", headings="x"),
     r"InitialCondition\.positions = 'garbage' does not apply to kind = 'uniform'"),
    (dict(positions=((0.0, 0.0), (1.0, 1.0))),
     r"InitialCondition\.positions = .* does not apply to kind = 'uniform'"),
    (dict(headings=(0.0, 0.0)),
     r"InitialCondition\.headings = \(0\.0, 0\.0\) does not apply to kind = 'uniform'"),
])
def test_initial_condition_checks_what_it_uses_and_refuses_the_rest(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        InitialCondition(**kwargs)


def test_initial_condition_valid_input_is_unchanged():
    ic = InitialCondition("given", positions=np.array([[0, 1], [2.5, 3]]), headings=[0, 0.5])
    assert ic.positions == ((0.0, 1.0), (2.5, 3.0)) and ic.headings == (0.0, 0.5)
    assert InitialCondition(region=2.0).positions is None


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(std=1e-300), r"GaussianNoise\.std = 1e-300 is invalid: its variance std\^2 = 0\.0"),
    (dict(std=1e200), r"GaussianNoise\.std = 1e\+200 is invalid: its variance std\^2 = inf"),
    (dict(std=1e-170), r"GaussianNoise\.std = 1e-170 .*must lie in \[2\.22e-162, 1\.34e\+154\]"),
])
def test_gaussian_std_whose_variance_under_or_overflows_is_refused(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        GaussianNoise(**kwargs)


def test_gaussian_noise_valid_sizes_keep_a_finite_positive_variance():
    for kw in (dict(std=1e-160), dict(std=1e150), dict(variance=1e-320), dict(variance=1e300),
               dict(std=0.3)):
        g = GaussianNoise(**kw)
        assert math.isfinite(g.variance) and g.variance > 0 and g.std > 0
    assert GaussianNoise(std=0.3).variance == 0.3 * 0.3


# ---- from_dict (defect 7) ------------------------------------------------------------------

def _full(**changes):
    d = VicsekParams(n=3, weights=LeaderFollowerWeights((1, -1, 1), 4.0, False)).to_dict()
    d.update(changes)
    return d


@pytest.mark.parametrize("key", ["n", "system", "boundary", "L", "v", "noise"])
def test_from_dict_names_a_missing_top_level_key(key):
    d = _full()
    del d[key]
    with pytest.raises(ValueError, match=rf"VicsekParams\.from_dict: the key '{key}' is missing"):
        VicsekParams.from_dict(d)


@pytest.mark.parametrize("changes, pattern", [
    (dict(noise={"kind": "uniform"}), r"the key 'noise\.eta' is missing"),
    (dict(noise={"kind": "gaussian"}), r"the key 'noise\.std' is missing"),
    (dict(radius={"kind": "uniform", "high": 2.0}), r"the key 'radius\.low' is missing"),
    (dict(radius={"kind": "uniform", "low": 0.0}), r"the key 'radius\.high' is missing"),
    (dict(weights={}), r"the key 'weights\.kind' is missing"),
    (dict(weights={"kind": "leader_follower"}), r"the key 'weights\.leader_of' is missing"),
    (dict(initial={"region": 2.0}), r"the key 'initial\.kind' is missing"),
    (dict(initial=[1]), r"initial = \[1\] is invalid: must be a dict"),
    (dict(noise="uniform"), r"noise = 'uniform' is invalid: must be a dict"),
    (dict(weights={"kind": "leader_follower", "leader_of": [1.5, 0, 1]}),
     r"LeaderFollowerWeights\.leader_of\[0\] = 1\.5"),
    (dict(initial={"kind": "uniform", "positions": [[0, 0]] * 3}),
     r"InitialCondition\.positions = .* does not apply to kind = 'uniform'"),
])
def test_from_dict_names_a_missing_or_bad_part(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        VicsekParams.from_dict(_full(**changes))


def test_from_dict_refuses_a_non_dict():
    with pytest.raises(ValueError, match=r"the params = \[1, 2\] is invalid: must be a dict"):
        VicsekParams.from_dict([1, 2])
    with pytest.raises(ValueError, match=r"noise_from_dict: the key 'noise\.eta' is missing"):
        noise_from_dict({"kind": "uniform"})


def test_from_dict_round_trips_valid_params():
    ps = [
        VicsekParams(n=3, weights=LeaderFollowerWeights((1, -1, 1), 4.0, False)),
        VicsekParams(n=2, noise=GaussianNoise(variance=0.06)),
        VicsekParams(n=2, noise=UniformNoise(0.6), radius=(0.5, 1.5)),
        VicsekParams(n=2, initial=InitialCondition("given", positions=((0, 0), (1, 1)),
                                                   headings=(0.0, 1.0))),
    ]
    for p in ps:
        assert VicsekParams.from_dict(p.to_dict()) == p
    minimal = {"n": 4, "system": "I", "boundary": "periodic", "L": 5.0, "v": 0.03,
               "noise": {"kind": "uniform", "eta": 0.5}}
    assert VicsekParams.from_dict(minimal) == VicsekParams(n=4)
    w = {"kind": "leader_follower", "leader_of": [1, -1, 1, 1]}  # gain, exclusive: defaults
    assert VicsekParams.from_dict({**minimal, "weights": w}).weights == \
        LeaderFollowerWeights((1, -1, 1, 1))


# ---- numpy scalars, huge and meaningless noise widths (second review) ----------------------


def test_numpy_scalars_are_stored_as_python_numbers():
    """A fixed-width int kept as given overflowed in the observation size (n * K in int8)
    and json could not write it."""
    import json

    import vicsek_env
    from vicsek_env.control import ControlConfig

    p = VicsekParams(n=np.int8(100), L=np.float32(5.0), v=np.float64(0.03),
                     radius=np.float32(1.0), noise=UniformNoise(np.float32(0.5)))
    assert type(p.n) is int and p.n == 100
    assert type(p.L) is float and type(p.v) is float and type(p.radius) is float
    assert type(p.noise.eta) is float
    assert json.loads(p.to_json())["n"] == 100
    c = ControlConfig(K=np.int8(30), max_steps=np.int16(300), eps=np.float32(0.25),
                      egocentric=np.True_)
    assert type(c.K) is int and type(c.max_steps) is int and type(c.eps) is float
    assert c.egocentric is True
    env = vicsek_env.make("vicsek/order-v1", n=np.int8(100), K=np.int8(30))
    obs, _ = env.reset(seed=0)
    assert obs["agent_0"].shape == (5 + 5 * 30,)
    with pytest.raises(ValueError, match="VicsekParams.n = True is invalid"):
        VicsekParams(n=np.True_)


def test_uniform_noise_needs_a_finite_width():
    assert UniformNoise(8.9e307).eta == 8.9e307
    with pytest.raises(ValueError, match=r"UniformNoise.eta = 1e\+308 is invalid: must be a "
                                         r"half-width in \(0, 8.988e\+307\]"):
        UniformNoise(1e308)


@pytest.mark.parametrize("eta", ["x", None, math.nan, 0.5, -1.0, True, [0.0]])
def test_zero_noise_has_no_width(eta):
    from vicsek_env.core.noise import ZeroNoise

    with pytest.raises(ValueError, match=r"ZeroNoise.eta = .* is invalid: must be 0"):
        ZeroNoise(eta=eta)


def test_zero_noise_takes_zero_in_any_number_type():
    from vicsek_env.core.noise import ZeroNoise

    for zero in (0, 0.0, np.float32(0.0), np.int64(0), -0.0):
        z = ZeroNoise(zero)
        assert z.eta == 0.0 and type(z.eta) is float
    assert noise_from_dict(ZeroNoise().to_dict()) == ZeroNoise()
