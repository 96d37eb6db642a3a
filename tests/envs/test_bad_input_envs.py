"""Bad input to the env front-ends: refused before anything changes (the generator included)."""

from __future__ import annotations

import numpy as np
import pytest
from extras import require

from vicsek_env.envs.gym_env import VicsekCentralEnv
from vicsek_env.envs.parallel_env import VicsekParallelEnv

BAD_SEEDS = [-1, 1.7, True, False, "3", np.float64(2.0), [1], -(2**70)]
N = 5


def _par():
    return VicsekParallelEnv(n=N)


def _gym():
    return VicsekCentralEnv(n=N)


def _draws_par(env) -> np.ndarray:
    return env._rng.random(4)


def _draws_gym(env) -> np.ndarray:
    return env.np_random.random(4)


FRONTS = {"parallel": (_par, _draws_par), "gym": (_gym, _draws_gym)}


def _good_state(n=N):
    return {"positions": np.full((n, 2), 1.0), "headings": np.zeros(n)}


BAD_STATES = {
    "nan positions": {"positions": np.full((N, 2), np.nan), "headings": np.zeros(N)},
    "headings +100": {"positions": np.ones((N, 2)), "headings": np.full(N, 100.0)},
    "wrong shape": {"positions": np.ones((N + 1, 2)), "headings": np.zeros(N)},
    "missing headings": {"positions": np.ones((N, 2))},
    "unknown key": {**_good_state(), "velocity": 1},
    "strings": {"positions": "abc", "headings": np.zeros(N)},
    "negative radii": {**_good_state(), "radii": -np.ones(N)},
    "not a dict": 42,
}


@pytest.mark.parametrize("front", sorted(FRONTS))
@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_a_bad_seed_is_refused_and_changes_nothing(front, seed):
    make, draws = FRONTS[front]
    env, ref = make(), make()
    env.reset(seed=3)
    ref.reset(seed=3)
    with pytest.raises(ValueError, match="seed = .* is invalid: must be an integer >= 0"):
        env.reset(seed=seed)
    assert np.array_equal(draws(env), draws(ref))
    assert np.array_equal(env.state(), ref.state())


@pytest.mark.parametrize("front", sorted(FRONTS))
@pytest.mark.parametrize("seed", [0, 2**63, 2**64 + 1, 10**30, np.uint64(2**63)], ids=repr)
def test_any_seed_size_works(front, seed):
    make, _ = FRONTS[front]
    a, b = make(), make()
    a.reset(seed=seed)
    b.reset(seed=int(seed))
    assert np.array_equal(a.state(), b.state())


@pytest.mark.parametrize("front", sorted(FRONTS))
@pytest.mark.parametrize("options", [{"stat": 1}, {"state": _good_state(), "seed": 1}, [1], "x"],
                         ids=repr)
def test_bad_options_are_refused_before_the_generator(front, options):
    make, draws = FRONTS[front]
    env, ref = make(), make()
    env.reset(seed=3)
    ref.reset(seed=3)
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=5, options=options)
    assert np.array_equal(draws(env), draws(ref))


@pytest.mark.parametrize("front", sorted(FRONTS))
@pytest.mark.parametrize("bad", sorted(BAD_STATES))
@pytest.mark.parametrize("seed", [None, 5])
def test_a_bad_state_leaves_the_generator_and_the_state(front, bad, seed):
    make, draws = FRONTS[front]
    env, ref = make(), make()
    env.reset(seed=3)
    ref.reset(seed=3)
    with pytest.raises(ValueError):
        env.reset(seed=seed, options={"state": BAD_STATES[bad]})
    assert np.array_equal(env.state(), ref.state())
    assert np.array_equal(draws(env), draws(ref))


def test_a_good_state_still_draws_the_radii_from_the_stream():
    env, ref = _par(), _par()
    env.reset(seed=3)
    ref.reset(seed=3)
    env.reset(options={"state": _good_state()})
    ref.reset(options={"state": _good_state()})
    assert np.array_equal(env.state(), ref.state())
    assert np.array_equal(_draws_par(env), _draws_par(ref))


def _vec_env_cls():
    # The VecEnv needs the `train` extra: a skip locally without it, a failure under CI.
    require("stable_baselines3", "train")
    from vicsek_env.envs.vec_env import VicsekVecEnv

    return VicsekVecEnv


def _venv():
    return _vec_env_cls()("vicsek/order-v1", num_copies=2, n=N)


@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_vec_env_refuses_bad_seeds(seed):
    v = _venv()
    v.seed(4)
    with pytest.raises(ValueError, match="seed = .* is invalid"):
        v.seed(seed)
    with pytest.raises(ValueError, match="seed = .* is invalid"):
        _vec_env_cls()("vicsek/order-v1", num_copies=1, n=N, seed=seed)
    ref = _venv()
    ref.seed(4)
    assert np.array_equal(v.reset(), ref.reset())  # the pending seed is still 4


def test_vec_env_takes_big_seeds():
    v = _venv()
    assert v.seed(2**80)[0] == 2**80
    v.reset()


@pytest.mark.parametrize("indices", [0, [0], [0, 1], range(3)], ids=repr)
def test_vec_env_set_attr_refuses_a_subset(indices):
    v = _venv()
    with pytest.raises(ValueError, match="share one batch"):
        v.set_attr("custom", 1, indices=indices)
    assert not hasattr(v, "custom")


def test_vec_env_set_attr_on_every_slot():
    v = _venv()
    v.set_attr("custom", 1, indices=list(range(v.num_envs)))
    v.set_attr("other", 2)
    assert v.get_attr("custom") == [1] * v.num_envs and v.other == 2


def test_a_closed_vec_env_refuses_to_step_and_reset():
    v = _venv()
    v.seed(0)
    v.reset()
    v.close()
    with pytest.raises(RuntimeError, match="closed"):
        v.step(np.zeros((v.num_envs, v.action_dim)))
    with pytest.raises(RuntimeError, match="closed"):
        v.reset()
