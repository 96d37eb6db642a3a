"""Learned policies in ``vicsek evaluate``: the sb3:, rllib: and zoo: loaders, their sidecars
(the env id and overrides evaluate uses by default, with a warning when the user changes
them), plain SB3 zips, normalised actions. Tiny models trained here (seconds)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from extras import require  # noqa: E402

import agents
from agents.evaluate import main
from agents.sb3_policy import LearnedPolicy, infer_meta, write_sidecar
from vicsek_env import registry
from vicsek_env.cli import main as vicsek_main
from vicsek_env.control.actions import denormalize_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.core.dynamics import initial_state
from vicsek_env.core.params import VicsekParams

QUIET = {"log": lambda *a: None}


def _cli(argv: list[str]) -> int:
    try:
        return vicsek_main(argv)
    except SystemExit as exc:  # refused arguments exit from the parser
        return exc.code
ENV = "vicsek/order-II-v0"
#: The training overrides of the tiny model (the env id's defaults are n = 40, eta = 0.5).
TRAINED = {"n": 4, "eta": 1.0, "max_steps": 30}


@pytest.fixture(scope="module")
def sb3_model(tmp_path_factory) -> Path:
    """A PPO trained for 64 agent-steps on order-II-v0 with n = 4, eta = 1.0, saved with
    its sidecar as scripts/train_sb3.py saves it."""
    require("stable_baselines3", "train")
    from stable_baselines3 import PPO

    from vicsek_env.envs.vec_env import VicsekVecEnv

    venv = VicsekVecEnv(ENV, 2, seed=0, **TRAINED)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, verbose=0,
                device="cpu")
    model.learn(64)
    path = tmp_path_factory.mktemp("sb3") / "model.zip"
    model.save(str(path))
    write_sidecar(path, algo="ppo", form="shared", env_id=ENV, overrides=TRAINED,
                  params=venv.params, config=venv.config)
    return path


def _plain(model: Path, tmp_path: Path) -> Path:
    """The same model without its sidecar (as plain SB3 saves it)."""
    p = tmp_path / "plain.zip"
    shutil.copy(model, p)
    return p


def test_sidecar_env_and_overrides_are_the_default(sb3_model, tmp_path):
    out = main([f"sb3:{sb3_model}"], None, seeds=2, out=str(tmp_path), gif=None, plots=False,
               **QUIET)
    assert [r["env_id"] for r in out["rows"]] == [ENV]
    assert out["env_overrides"] == {ENV: TRAINED} and out["warnings"] == []
    assert {e.steps for e in out["episodes"]} == {30}  # the trained max_steps
    assert all(e.phi.shape == (31,) for e in out["episodes"])
    # baselines on that env get the same parameters: one comparison
    out = main([f"sb3:{sb3_model}", "zero"], [ENV], seeds=1, out=str(tmp_path), gif=None,
               plots=False, **QUIET)
    assert [r["horizon"] for r in out["rows"]] == [30, 30] and out["warnings"] == []


def test_a_changed_value_or_env_runs_and_warns_once(sb3_model, tmp_path):
    lines: list[str] = []
    out = main([f"sb3:{sb3_model}"], [ENV], seeds=1, out=str(tmp_path),
               overrides={"n": 6, "eta": 0.5}, gif=None, plots=False, log=lines.append)
    assert out["env_overrides"][ENV] == {**TRAINED, "n": 6, "eta": 0.5}
    assert out["episodes"][0].phi.shape == (31,)
    warn = [x for x in lines if x.startswith("warning:")]
    assert warn == [f"warning: sb3:{sb3_model} was trained with n 4, eta 1; evaluated with "
                    "n 6, eta 0.5"]
    out = main([f"sb3:{sb3_model}"], ["vicsek/turn-v0"], seeds=1, out=str(tmp_path),
               gif=None, plots=False, **QUIET)
    (w,) = out["warnings"]
    assert f"trained with env {ENV}, n 4, eta 1, max_steps 30; evaluated with env " \
           "vicsek/turn-v0, n 40, eta 0.5, max_steps 500" in w


def test_a_plain_sb3_zip_needs_env_and_then_infers_its_form(sb3_model, tmp_path, capsys):
    plain = _plain(sb3_model, tmp_path)
    with pytest.raises(ValueError, match="has no sidecar.*--env"):
        agents.load_policy(f"sb3:{plain}")
    out_dir = tmp_path / "out"
    rc = _cli(["evaluate", "--policy", f"sb3:{plain}", "--seeds", "1", "--out",
                      str(out_dir), "--no-gif", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and "no sidecar" in err and "--env" in err
    out = main([f"sb3:{plain}"], [ENV], seeds=1, out=str(out_dir), overrides={"n": 4},
               gif=None, plots=False, **QUIET)
    (w,) = out["warnings"]
    assert "no sidecar" in w and "unknown" in w
    pol = agents.load_policy(f"sb3:{plain}", env_id=ENV, overrides={"n": 4})
    assert pol.form == "shared" and pol.meta["inferred"] is True
    assert pol.train_config.action_mode == "fixed"
    assert out["rows"][0]["seeds"] == 1


def test_infer_meta_forms():
    params, cfg = registry.resolve(ENV, n=5)
    from vicsek_env.control.actions import action_bounds
    from vicsek_env.control.observations import obs_dim

    d = obs_dim(cfg)
    lo, hi = action_bounds(cfg, params)
    assert infer_meta((d,), lo, hi, ENV, {"n": 5})["form"] == "shared"
    central = infer_meta((5 * d,), np.tile(lo, 5), np.tile(hi, 5), ENV, {"n": 5})
    assert (central["form"], central["observation"]) == ("central", "local")
    assert infer_meta((20,), np.tile(lo, 5), np.tile(hi, 5), ENV, {"n": 5})["observation"] \
        == "state"
    norm = infer_meta((d,), -np.ones(2), np.ones(2), ENV, {"n": 5})
    assert norm["config"]["action_mode"] == "adaptive"
    assert norm["config"]["action_scale"] == "normalized"
    with pytest.raises(ValueError, match="observation has 7 components"):
        infer_meta((7,), lo, hi, ENV, {"n": 5})


class _Constant(LearnedPolicy):
    """A learned policy whose network outputs one constant action."""

    def __init__(self, meta, action):
        super().__init__(meta)
        self.action = np.asarray(action, float)

    def _raw(self, obs):
        return np.tile(self.action, (obs.shape[0], 1))


def test_normalised_actions_are_denormalised():
    params = VicsekParams(n=4, system="II")
    cfg = ControlConfig(action_mode="adaptive", action_scale="normalized")
    meta = {"form": "shared", "params": params.to_dict(), "config": cfg.to_dict()}
    pol = _Constant(meta, [0.5, 0.0])
    ev = VicsekParams(n=4, system="II")
    state = initial_state(ev, np.random.default_rng(0), 2)
    pol.reset(ev, state)
    u, delta = pol.act(state, state.headings, 0)
    want_u, want_d = denormalize_actions(np.array([0.5, 0.0]), cfg, ev)
    np.testing.assert_allclose(delta, want_d)
    np.testing.assert_allclose(u, want_u)
    assert 0 < want_d < ev.eta and want_u == pytest.approx(0.5 * (ev.eta - want_d))


def test_zoo_resolves_tasks_and_env_ids(sb3_model, tmp_path, monkeypatch, capsys):
    from agents import zoo

    root = tmp_path / "zoo"
    entry = root / "order"
    entry.mkdir(parents=True)
    shutil.copy(sb3_model, entry / "model.zip")
    shutil.copy(sb3_model.with_name("model.vicsek.json"), entry / "model.vicsek.json")
    (entry / "card.json").write_text(json.dumps({"command": "python scripts/train_sb3.py ...",
                                                 "total_timesteps": 64, "seed": 0}))
    monkeypatch.setenv(zoo.ENV_VAR, str(root))
    assert list(zoo.entries()) == ["order"]
    assert zoo.resolve("order") == zoo.resolve("order-II-v0") == zoo.resolve(ENV) \
        == entry / "model.zip"
    assert zoo.card("order")["total_timesteps"] == 64
    with pytest.raises(ValueError, match=r"the entries are order \(vicsek/order-II-v0\)"):
        zoo.resolve("disorder")
    out = main(["zoo:order"], None, seeds=1, out=str(tmp_path / "out"), gif=None,
               plots=False, **QUIET)
    assert [r["env_id"] for r in out["rows"]] == [ENV] and out["rows"][0]["policy"] == "zoo:order"
    assert out["env_overrides"][ENV] == TRAINED
    rc = _cli(["evaluate", "--policy", "zoo:disorder", "--out", str(tmp_path / "o2")])
    err = capsys.readouterr().err
    assert rc == 2 and "order (vicsek/order-II-v0)" in err


def test_zoo_files_are_package_data():
    import tomllib

    root = Path(__file__).resolve().parents[2]
    data = tomllib.loads((root / "pyproject.toml").read_text())
    pkg = data["tool"]["setuptools"]["package-data"]["agents.zoo"]
    assert "*/*.zip" in pkg and "*/*.json" in pkg


# ---- RLlib ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rllib_checkpoint(tmp_path_factory) -> Path:
    """One PPO iteration on order-II-v0 (n = 4, eta = 1.0), the module "shared" for every
    agent as scripts/train_rllib.py builds it, saved with its sidecar."""
    require("ray", "ray")
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    register_env("vicsek_test_loaders", lambda _: ParallelPettingZooEnv(
        registry.make(ENV, **TRAINED)))
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    config = (PPOConfig().environment("vicsek_test_loaders")
              .env_runners(num_env_runners=0)
              .multi_agent(policies={"shared"}, policy_mapping_fn=lambda *a, **k: "shared")
              .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
                  "shared": RLModuleSpec(model_config={"fcnet_hiddens": [16]})}))
              .training(train_batch_size_per_learner=120, minibatch_size=60, num_epochs=1)
              .debugging(seed=0))
    algo = config.build_algo()
    try:
        algo.train()
        ckpt = tmp_path_factory.mktemp("rllib") / "checkpoint"
        algo.save_to_path(str(ckpt))
        env = registry.make(ENV, **TRAINED)
        write_sidecar(ckpt / "policy.zip", algo="ppo", form="shared", env_id=ENV,
                      overrides=TRAINED, params=env.params, config=env.config,
                      extra={"framework": "rllib", "module_id": "shared",
                             "normalize_actions": bool(algo.config.normalize_actions)})
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    return ckpt


def test_rllib_checkpoint_evaluates_end_to_end(rllib_checkpoint, tmp_path):
    import torch

    from agents.rllib_policy import RLlibPolicy

    out = main([f"rllib:{rllib_checkpoint}", "zero"], None, seeds=2, out=str(tmp_path),
               plots=False, **QUIET)
    assert [r["env_id"] for r in out["rows"]] == [ENV, ENV]
    assert out["env_overrides"][ENV] == TRAINED and out["warnings"] == []
    assert {e.steps for e in out["episodes"]} == {30}
    assert out["gif_pairs"] == [(f"rllib:{rllib_checkpoint}", ENV)]
    assert (tmp_path / "episode.gif").exists()
    # the action is RLlib's: the module's mean, unsquashed onto the training box, clipped
    pol = agents.load_policy(f"rllib:{rllib_checkpoint}")
    assert isinstance(pol, RLlibPolicy) and pol.normalize_actions
    params = registry.resolve(ENV, n=6, eta=1.0)[0]
    state = initial_state(params, np.random.default_rng(1), 2)
    pol.reset(params, state)
    obs = pol.observation(state, state.headings, 0)
    with torch.no_grad():
        mean = pol.module.forward_inference({"obs": torch.as_tensor(obs)})[
            "action_dist_inputs"][:, :1].numpy()
    low, high = pol.module.action_space.low, pol.module.action_space.high
    want = np.clip(low + (mean + 1) * (high - low) / 2, low, high).reshape(2, 6)
    u, delta = pol.act(state, state.headings, 0)
    np.testing.assert_allclose(u, want, atol=1e-6)
    assert np.all(np.abs(u) <= params.eta - delta + 1e-12)


def test_rllib_checkpoint_without_sidecar_needs_env(rllib_checkpoint, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(rllib_checkpoint, bare)
    (bare / "policy.vicsek.json").unlink()
    with pytest.raises(ValueError, match="no sidecar"):
        agents.check_policy(f"rllib:{bare}", env_given=False)
    out = main([f"rllib:{bare}"], [ENV], seeds=1, out=str(tmp_path / "o"), overrides=TRAINED,
               gif=None, plots=False, **QUIET)
    assert out["rows"][0]["seeds"] == 1 and "no sidecar" in out["warnings"][0]


def test_reward_shaping_of_training_is_not_replayed():
    # the presets shape the training reward (order: the turn reward and a bonus); evaluate
    # scores every policy on the id's own reward and does not warn about it
    from agents.evaluate import TRAINING_ONLY, plan_evaluation

    zoo_spec = "zoo:order"
    env_ids, per_env, warnings = plan_evaluation([zoo_spec, "order"])
    assert env_ids == ["vicsek/order-v1"]
    assert not set(per_env["vicsek/order-v1"]) & set(TRAINING_ONLY)
    assert not any("reward" in w or "target_bonus" in w for w in warnings)
