"""Residual policies (agents.residual): a zero correction is the controller itself, in the
training VecEnv (copies ending at different steps, each re-planned on its own reset, the
adversary against each copy's controller goal) and as an evaluated learned policy; the
residual entry of a sidecar and of train_sb3 is validated before any work."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from extras import require

import agents
from agents.residual import (
    CopyBases,
    check_residual,
    inner_uncertainty,
    make_base,
    residual_actions,
    residual_vec_env,
)
from agents.rollout import rollout
from agents.sb3_policy import LearnedPolicy, read_sidecar
from vicsek_env.control.actions import normalize_actions
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.registry import resolve

require("stable_baselines3", "train")
from vicsek_env.envs.vec_env import VicsekVecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENV = "vicsek/disorder-bound-v2"


def test_check_residual_names_the_field():
    assert check_residual({"base": "lem3"}) == {"base": "lem3", "scale": 1.0}
    for spec, what in (({"base": "nope"}, "base"), ({"base": "lem3", "scale": 0}, "scale"),
                       ({"base": "lem3", "scale": 3.0}, "scale"), ("lem3", "object"),
                       ({"base": "lem3", "scale": True}, "scale")):
        with pytest.raises(ValueError, match=what):
            check_residual(spec)


def test_residual_actions_clip_into_the_box():
    a = residual_actions(np.array([[[0.5, -0.9]]]), np.array([[[0.8, -0.5]]]))
    assert a.tolist() == [[[1.0, -1.0]]]
    assert residual_actions(np.array([[[0.2, 0.1]]]), np.zeros((1, 1, 2))).tolist() == \
        [[[0.2, 0.1]]]


def test_make_base_takes_the_env_eps():
    _, cfg = resolve(ENV, eps=0.2)
    assert make_base("lem3", cfg).eps == 0.2
    assert make_base("order+lem3", cfg).name == "order+lem3"
    assert make_base("lem3_new", cfg).name == "lem3_new"  # no eps argument: as made


def test_zero_correction_is_the_controller_bit_for_bit():
    # the wrapper with zero corrections against the same env stepped with the controller's
    # normalised actions by hand: the same trajectory, step for step
    wrapped = residual_vec_env(VicsekVecEnv(ENV, 2, seed=7, n=10), "lem3")
    plain = VicsekVecEnv(ENV, 2, seed=7, n=10)
    wrapped.reset()
    plain.reset()
    pols = [agents.make("lem3") for _ in range(2)]
    core = plain.core
    for b, pol in enumerate(pols):
        pol.reset(plain.params, VicsekState(core.state.positions[b:b + 1],
                                            core.state.headings[b:b + 1],
                                            core.state.radii[b:b + 1]))
    N = plain.num_envs
    ended = 0
    for _ in range(300):  # past the first episodes' end: the controllers are re-planned
        a = np.concatenate([normalize_actions(*pol.act(
            VicsekState(core.state.positions[b:b + 1], core.state.headings[b:b + 1],
                        core.state.radii[b:b + 1]), core.aligned[b:b + 1], int(core.t[b])),
            plain.config, plain.params)[0] for b, pol in enumerate(pols)])
        _, r1, d1, _ = wrapped.step(np.zeros((N, 2), np.float32))
        _, r2, d2, _ = plain.step(a.astype(np.float32))
        assert np.array_equal(wrapped.venv.core.state.headings, core.state.headings)
        assert np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for b in np.flatnonzero(d2[::plain.n]):  # the hand-driven controllers, re-planned
            ended += 1
            pols[b].reset(plain.params, VicsekState(core.state.positions[b:b + 1],
                                                    core.state.headings[b:b + 1],
                                                    core.state.radii[b:b + 1]))
    assert ended >= 2


def test_copies_end_apart_and_are_replanned():
    modes = ["uniform", "plus", "adversary"]
    venv = VicsekVecEnv(ENV, 3, seed=3, uncertainty=inner_uncertainty(modes, 3))
    env = residual_vec_env(venv, "lem3", uncertainty=modes)
    assert venv.core.config.uncertainty == tuple(modes)
    env.reset()
    bound = agents.make("lem3").bound(venv.params)
    ends: dict[int, list[tuple[int, bool]]] = {0: [], 1: [], 2: []}
    start = np.zeros(3, int)
    for step in range(1, 2 * bound + 10):
        _, _, done, infos = env.step(np.zeros((env.num_envs, 2), np.float32))
        for b in np.flatnonzero(done[::venv.n]):
            ends[int(b)].append((step - start[b], infos[b * venv.n]["is_success"]))
            start[b] = step
    for eps in ends.values():
        assert len(eps) >= 2, ends  # a second episode, planned on the copy's new start
        assert all(ok and 0 < length <= bound for length, ok in eps), ends
    # the modes differ, so the copies end at different steps (desynchronised resets)
    assert len({eps[0][0] for eps in ends.values()}) > 1, ends


def test_adversary_pushes_to_the_side_the_controller_fights():
    venv = VicsekVecEnv(ENV, 1, seed=0, n=10)
    bases = CopyBases("lem3", venv.params, venv.config, 1)
    venv.reset()
    bases.reset(venv.core.state)
    u, d = bases.act(venv.core.state, venv.core.aligned, np.zeros(1, int))
    s = bases.adverse_sign(venv.core.aligned, u)
    # lem3 separates the halves at +-3 eta / 8: the adversary pushes both halves towards
    # heading 0 (each towards the other), and on the goal it is the controller's own
    # adversary (Policy.adverse_sign)
    top = bases.goal > 0
    assert top.any() and (~top).any()
    assert np.all(s[top] == -1) and np.all(s[~top] == 1)
    assert np.array_equal(bases.policies[0].adverse_sign(venv.core.aligned, u), s)


def test_refuses_absolute_actions():
    with pytest.raises(ValueError, match="action_scale"):
        residual_vec_env(VicsekVecEnv(ENV, 1, action_scale="absolute"), "lem3")


def test_bad_modes_are_refused_and_leave_the_env_untouched():
    venv = VicsekVecEnv(ENV, 2, uncertainty=inner_uncertainty("plus", 2))
    before = venv.core.config
    with pytest.raises(ValueError, match="expected one per copy, B = 2"):
        residual_vec_env(venv, "lem3", uncertainty=["plus", "minus", "adversary"])
    assert venv.core.config is before and venv.core.adversary is None
    # one mode for every copy, the env built with one mode: the engine's fast path for it
    # was chosen at construction, so the wrapper refuses instead of being ignored
    single = VicsekVecEnv(ENV, 2, action_mode="fixed", action_scale="normalized")
    with pytest.raises(ValueError, match="per-copy modes"):
        residual_vec_env(single, "lem3", uncertainty="adversary")


@pytest.mark.parametrize("mode", ["adversary", "plus"])
def test_fixed_mode_gets_the_modes_it_is_given(mode):
    # action_mode fixed with one mode for every copy: b is +-delta, not the uniform draw
    venv = VicsekVecEnv(ENV, 2, seed=0, n=8, action_mode="fixed",
                        uncertainty=inner_uncertainty(mode, 2))
    env = residual_vec_env(venv, "lem3", uncertainty=mode)
    env.reset()
    for _ in range(5):
        env.step(np.zeros((env.num_envs, 1), np.float32))
        r = venv.last_result
        np.testing.assert_allclose(np.abs(r.b), r.delta, rtol=1e-12)


def test_training_and_evaluation_act_alike_with_a_correction():
    # a non-zero correction that reads the observation (its clock column included), b = +delta
    # in both: the wrapper's trajectory is the evaluated LearnedPolicy's, up to the float32
    # rounding of SB3's actions
    venv = VicsekVecEnv(ENV, 2, seed=11, n=10, obs_time=True, uncertainty="plus")
    env = residual_vec_env(venv, "lem3")
    obs = env.reset()
    params, start = venv.params, venv.core.state.copy()

    def correction(o):
        return np.stack((0.3 * np.sin(7 * o[:, 0] + 3 * o[:, -1]),
                         0.2 * np.cos(5 * o[:, 1])), axis=1).astype(np.float32)

    heads = [venv.core.state.headings.copy()]
    for _ in range(100):
        obs, *_ = env.step(correction(obs))
        heads.append(venv.core.state.headings.copy())

    class Fn(LearnedPolicy):
        def _raw(self, o):
            return correction(o)

    ro = rollout(Fn(_meta(residual={"base": "lem3", "scale": 1.0})), params, start, 100,
                 "plus", np.random.default_rng(0))
    np.testing.assert_allclose(ro.headings, np.array(heads), rtol=0, atol=1e-6)
    ref = rollout(agents.make("lem3"), params, start, 100, "plus", np.random.default_rng(0))
    assert np.abs(ro.headings - ref.headings).max() > 1e-3  # the correction did act


class _Zero(LearnedPolicy):
    def _raw(self, obs):
        return np.zeros((obs.shape[0], 2), np.float32)


def _meta(**extra) -> dict:
    params, cfg = resolve(ENV, n=10, obs_time=True)
    return {"algo": "ppo", "form": "shared", "observation": "local", "env_id": ENV,
            "overrides": {}, "params": params.to_dict(), "config": cfg.to_dict(), **extra}


@pytest.mark.parametrize("mode", ["uniform", "adversary"])
def test_learned_zero_residual_equals_its_controller(mode):
    venv = VicsekVecEnv(ENV, 3, seed=1, n=10)  # the id's own start: a flock in S1_eta
    venv.reset()
    params, state = venv.params, venv.core.state
    learned = _Zero(_meta(residual={"base": "lem3", "scale": 1.0}))
    ref = rollout(agents.make("lem3"), params, state, 140, mode, np.random.default_rng(5))
    got = rollout(learned, params, state, 140, mode, np.random.default_rng(5))
    np.testing.assert_allclose(got.headings, ref.headings, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.delta, ref.delta, rtol=1e-12)


def test_sidecar_residual_is_validated(tmp_path):
    side = tmp_path / "m.vicsek.json"
    side.write_text(json.dumps(_meta(residual={"base": "nope"})))
    with pytest.raises(ValueError, match="residual.base"):
        read_sidecar(side)
    side.write_text(json.dumps(_meta(residual={"base": "lem3"})))
    assert read_sidecar(side)["residual"]["base"] == "lem3"


@pytest.mark.parametrize("argv, what", [
    (["--residual", "nope"], "--residual 'nope' is invalid"),
    (["--residual", "lem3", "--residual-scale", "5"], "--residual-scale 5.0 is invalid"),
    (["--residual-scale", "0.5"], "--residual-scale 0.5 is invalid without --residual"),
    (["--residual", "lem3", "--action-scale", "absolute"], "normalized"),
    (["--residual", "lem3", "--form", "central"], "shared form"),
    # lem1 orders System II only: its preconditions fail on this System I env
    (["--residual", "lem1"], "--residual 'lem1' is invalid on vicsek/disorder-bound-v2"),
])
def test_train_sb3_refuses_bad_residual(argv, what, tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_sb3.py"), "--env-id", ENV,
                        "--runs-dir", str(tmp_path / "runs"), *argv],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and what in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()
