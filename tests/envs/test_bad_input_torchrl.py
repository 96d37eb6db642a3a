"""Bad input to the TorchRL env: seeds (constructor and ``set_seed``) checked as every other
front-end checks them, before a generator changes; options that do not apply to the chosen
backend refused, naming both."""

from __future__ import annotations

import numpy as np
import pytest
from extras import require

torch = require("torch", "torchrl")
require("torchrl", "torchrl")

from vicsek_env.envs.torchrl_env import BACKENDS, VicsekTorchRLEnv, make_torchrl  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore:backend='torch'")

BAD_SEEDS = [True, False, -1, 1.5, np.float64(2.0), "3", [1], -(2**70)]
SEED_MSG = r"seed = .* is invalid: must be an integer >= 0 \(any size\) or None"


def _env(backend, **kw):
    return make_torchrl("vicsek/order-v1", num_envs=2, n=4, backend=backend, **kw)


def _roll(env, steps=3):
    td = env.reset()
    out = [td["state"].clone()]
    a = torch.full((2, 4, env.action_dim), 0.05)
    for _ in range(steps):
        td = env.step(td.set(("agents", "action"), a))["next"]
        out.append(td["state"].clone())
    return torch.stack(out)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_a_bad_constructor_seed_is_refused(backend, seed):
    with pytest.raises(ValueError, match=SEED_MSG):
        _env(backend, seed=seed)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_a_bad_set_seed_is_refused_and_changes_nothing(backend, seed):
    env, ref = _env(backend), _env(backend)
    env.set_seed(3)
    ref.set_seed(3)
    with pytest.raises(ValueError, match=SEED_MSG):
        env.set_seed(seed)
    assert torch.equal(_roll(env), _roll(ref))


@pytest.mark.parametrize("backend", BACKENDS)
def test_good_seeds_still_work(backend):
    a, b = _env(backend, seed=5), _env(backend)
    b.set_seed(np.int64(5))
    assert torch.equal(_roll(a), _roll(b))
    assert isinstance(_env(backend).set_seed(2**64 - 1), int)


def test_seeds_beyond_the_torch_generator_range():
    """numba takes any size (as every other front-end); torch.Generator stops at 2**64."""
    assert isinstance(_env("numba", seed=2**70).set_seed(2**70), int)
    with pytest.raises(ValueError, match=r"seed = 1180591620717411303424 is invalid for "
                                         r"backend='torch': must be an integer in \[0, 2\*\*64\)"):
        _env("torch", seed=2**70)
    env, ref = _env("torch"), _env("torch")
    env.set_seed(3)
    ref.set_seed(3)
    with pytest.raises(ValueError, match="backend='torch'"):
        env.set_seed(2**64)
    assert torch.equal(_roll(env), _roll(ref))


def test_dtype_does_not_apply_to_the_numba_backend():
    for dtype in ("float32", torch.float32):
        with pytest.raises(ValueError, match=r"dtype = .*float32.* does not apply to "
                                             r"backend='numba'"):
            _env("numba", dtype=dtype)
    # float64 is what the numba engine computes in (BenchMARL's configs pass it).
    assert _env("numba", dtype="float64").backend == "numba"
    assert _env("numba", dtype=torch.float64).backend == "numba"


@pytest.mark.parametrize("method", ["cells", "bogus"])
def test_method_does_not_apply_to_the_torch_backend(method):
    with pytest.raises(ValueError, match=rf"method = '{method}' does not apply to "
                                         r"backend='torch'"):
        _env("torch", method=method)


def test_the_options_of_each_backend_still_work():
    assert _env("torch", method="dense").backend == "torch"
    assert _env("torch", dtype="float32").core.dtype == torch.float32
    assert _env("torch").core.dtype == torch.float64
    assert VicsekTorchRLEnv("vicsek/order-v1", 2, n=70, method="cells").backend == "numba"


# ---- reset masks and missing actions (second review) ---------------------------------------

BAD_MASKS = [torch.full((2, 1), 0.7), torch.full((2, 1), 2), torch.zeros((2, 1), dtype=torch.int8),
             torch.ones((2, 2), dtype=torch.bool)]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mask", BAD_MASKS, ids=lambda m: f"{m.dtype}{tuple(m.shape)}")
def test_a_bad_reset_mask_is_refused_before_any_copy_resets(backend, mask):
    from tensordict import TensorDict

    env, ref = _env(backend, seed=3), _env(backend, seed=3)
    env.reset()
    ref.reset()
    before = env.core.global_state().copy() if backend == "numba" else \
        env.core.global_state().clone()
    with pytest.raises(ValueError, match=r'"_reset" is invalid .*: must be a bool tensor of '
                                         r"shape \(2, 1\) or \(2,\), one entry per copy"):
        env.reset(TensorDict({"_reset": mask}, batch_size=(2,)))
    after = env.core.global_state()
    assert (after == before).all()
    a = torch.full((2, 4, env.action_dim), 0.05)
    for e in (env, ref):
        e.step(TensorDict({("agents", "action"): a}, batch_size=(2,)))
    assert (torch.as_tensor(env.core.global_state()) ==
            torch.as_tensor(ref.core.global_state())).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_step_without_actions_names_the_key(backend):
    from tensordict import TensorDict

    env = _env(backend, seed=0)
    env.reset()
    with pytest.raises(ValueError, match=r"the tensordict has no \('agents', 'action'\) "
                                         r"tensor"):
        env.step(TensorDict({}, batch_size=(2,)))


def test_the_torch_backend_checks_its_reset_mask_before_drawing():
    from vicsek_env.control.torch_backend import TorchControlledVicsek

    env = _env("torch", seed=5)
    env.reset()
    core = env.core
    assert isinstance(core, TorchControlledVicsek)
    state = core.rng.bit_generator.state
    for bad in (torch.tensor([True, False, True]), torch.tensor([1, 0]), [True, False]):
        with pytest.raises(ValueError, match=r"which is invalid .*: must be a bool tensor of "
                                             r"shape \(2,\)"):
            core.reset(bad)
    assert core.rng.bit_generator.state == state
