"""scripts/train_sb3.py end to end on a tiny budget, and the saved model as an agents policy."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from extras import require  # noqa: E402
from script_loader import load_script

require("stable_baselines3", "train")


def _script():
    return load_script("train_sb3")


def _run(tmp_path, *extra):
    mod = _script()
    argv = ["--n", "4", "--num-copies", "2", "--max-steps", "10", "--n-steps", "16",
            "--batch-size", "32", "--n-epochs", "1", "--total-timesteps", "256",
            "--eval-every", "128", "--eval-episodes", "2", "--checkpoint-every", "128",
            "--runs-dir", str(tmp_path), "--progress", "false", *extra]
    return mod, mod.train(mod.parse_args(argv))


def test_args_from_dataclass_with_field_docs():
    from vicsek_env.cli import field_docs

    mod = _script()
    docs = field_docs(mod.Args)
    assert set(docs) == {f for f in mod.Args.__dataclass_fields__}
    a = mod.parse_args(["--eta", "none", "--n", "7", "--progress", "false",
                        "--eval-steps", "3"])
    assert a.eta is None and a.n == 7 and a.progress is False and a.eval_steps == 3
    assert mod.parse_args(["--no-progress", "--eta", "0.4"]).progress is False
    with pytest.raises(SystemExit):
        mod.parse_args(["--n", "x"])


def test_shared_form_end_to_end(tmp_path):
    import agents
    import agents.sb3_policy  # noqa: F401  (registers the "sb3" loader)
    from vicsek_env.control import ControlConfig, ControlledVicsek
    from vicsek_env.core.params import VicsekParams

    mod, summary = _run(tmp_path, "--baselines", "zero,lem1", "--env-id", "vicsek/order-II-v0",
                        "--figure", str(tmp_path / "fig.png"))
    run = Path(summary["run_dir"])
    assert run.parent == tmp_path
    env_, exp, seed, stamp = run.name.split("__")
    assert (env_, exp, seed) == ("vicsek_order-II-v0", "ppo", "1") and stamp.isdigit()
    assert list(run.glob("events.out.tfevents.*"))
    assert (run / "model.zip").exists() and (run / "model.vicsek.json").exists()
    assert sorted(p.name for p in (run / "checkpoints").glob("*.zip")) == \
        ["model_128.zip", "model_256.zip"]
    rows = (run / "eval.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,") and len(rows) >= 4  # t = 0, 128, 256, final
    assert (run / "learning_curve.png").stat().st_size > 1000
    assert (tmp_path / "fig.png").exists()
    assert set(summary["baselines"]) == {"zero", "lem1"}
    assert 0 <= summary["final"]["mean_phi"] <= 1
    assert json.loads((run / "args.json").read_text())["n"] == 4
    # the `vicsek evaluate` table of the model and the baselines
    table = (run / "vicsek_evaluate.csv").read_text().splitlines()
    assert table[0].startswith("policy,env_id,seeds,success")
    assert [r.split(",")[0] for r in table[1:]] == [f"sb3:{run / 'model.zip'}", "zero", "lem1"]
    # The saved model is a policy: through the agents hook, on another n, admissible.
    pol = agents.load_policy(f"sb3:{run / 'model.zip'}")
    params = VicsekParams(n=9, system="II")
    core = ControlledVicsek(params, ControlConfig(action_mode="adaptive"), batch=3)
    rng = np.random.default_rng(0)
    core.reset(rng)
    pol.reset(params, core.state)
    for t in range(5):
        u, delta = pol.act(core.state, core.aligned, t)
        assert u.shape == delta.shape == (3, 9)
        assert np.all((delta > 0) & (delta < params.eta))
        assert np.all(np.abs(u) <= params.eta - delta + 1e-12)
        core.step(np.stack((u, delta), -1), rng)
    # deterministic: the same observations, the same actions as the model itself
    obs = pol.observation(core.state, core.aligned, 5)
    direct, _ = pol.model.predict(obs, deterministic=True)
    u, _ = pol.act(core.state, core.aligned, 5)
    # normalised actions (the default): u = clip(a, -1, 1) (eta - delta), delta = eta / 4
    np.testing.assert_allclose(u.reshape(-1), np.clip(direct.reshape(-1), -1, 1) * 0.375,
                               atol=1e-6)


def test_central_form_end_to_end(tmp_path):
    from agents.sb3_policy import load
    from vicsek_env.core.dynamics import initial_state
    from vicsek_env.core.params import VicsekParams

    _, summary = _run(tmp_path, "--form", "central", "--env-id", "vicsek/order-v1",
                      "--baselines", "zero", "--checkpoint-every", "0")
    pol = load(summary["model"])
    assert pol.form == "central"
    params = VicsekParams(n=4)
    state = initial_state(params, np.random.default_rng(0), 2)
    pol.reset(params, state)
    u, delta = pol.act(state, state.headings, 0)
    assert u.shape == (2, 4)
    with pytest.raises(ValueError, match="n = 4"):
        pol.reset(VicsekParams(n=5), initial_state(VicsekParams(n=5),
                                                   np.random.default_rng(0), 1))


def test_load_errors(tmp_path):
    from agents.sb3_policy import load

    with pytest.raises(ValueError, match="does not exist"):
        load(tmp_path / "nothing.zip")
    (tmp_path / "m.zip").write_bytes(b"")
    with pytest.raises(ValueError, match="sidecar"):
        load(f"sb3:{tmp_path / 'm.zip'}")


def _progress(run: Path) -> list[dict]:
    import csv

    with (run / "progress.csv").open() as fh:
        return list(csv.DictReader(fh))


def _last(rows: list[dict], key: str) -> float:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    assert vals, f"{key} was never logged"
    return vals[-1]


def test_episode_curves_and_one_success(tmp_path):
    """VecMonitor's ep_rew_mean / ep_len_mean are logged; success is `reached`: headings
    uniform at the start (d_theta >= pi: in the spread target at t = 0), then the flock
    orders under small noise and leaves it, so success 1 and held 0."""
    ov = {"start": "params", "eta": 0.1, "L": 3.0, "boundary": "periodic"}
    _, summary = _run(tmp_path, "--env-id", "vicsek/spread-v1", "--n", "10", "--max-steps",
                      "40", "--total-timesteps", "1280", "--eval-every", "0",
                      "--checkpoint-every", "0", "--vicsek-evaluate", "false",
                      "--overrides", json.dumps(ov))
    rows = _progress(Path(summary["run_dir"]))
    assert _last(rows, "rollout/ep_len_mean") == 40
    assert math.isfinite(_last(rows, "rollout/ep_rew_mean"))
    assert _last(rows, "rollout/success_rate") == 1.0
    assert _last(rows, "rollout/held_rate") == 0.0
    assert 0.5 < _last(rows, "rollout/phi_mean") <= 1.0
    assert _last(rows, "rollout/log10_bound") < 0
    # the evaluation: the same definition
    assert summary["final"]["success"] == 1.0 and summary["final"]["held"] == 0.0
    assert summary["final"]["steps_to_target"] == 0
    assert summary["episodes"] == 2  # 64 steps of 2 copies: one 40-step episode each


def test_episode_stats_one_entry_per_copy():
    """A copy hit the target mid-episode and left it: success 1, held 0; its n slots count
    once; the central form (one slot per episode) counts every done."""
    mod = _script()
    st = mod.EpisodeStats(slots_per_episode=3)
    dones = np.array([True] * 3 + [False] * 3)
    info = {"is_success": True, "held": False, "first_hit": 17, "phi_mean": 0.5,
            "log_path_prob": -math.log(10) * 4}
    st.add(dones, [dict(info) for _ in range(3)] + [{} for _ in range(3)])
    assert st.episodes == 1
    assert st.means() == pytest.approx({"success_rate": 1.0, "held_rate": 0.0,
                                        "phi_mean": 0.5, "log10_bound": -4.0})
    central = mod.EpisodeStats(1)
    central.add(np.array([True, True]), [{"success": False}, {"is_success": True}])
    assert central.episodes == 2 and central.means() == {"success_rate": 0.5}


def test_env_defaults_and_the_clock(tmp_path):
    """No --n / --max-steps: the id's own (nothing overridden but the action scale); the
    wall-clock cap stops a long budget early."""
    mod = _script()
    assert mod.env_overrides(mod.parse_args([])) == {"action_scale": "normalized"}
    assert mod.env_overrides(mod.parse_args(["--action-scale", "absolute", "--n", "5"])) == \
        {"n": 5, "action_scale": "absolute"}
    _, summary = _run(tmp_path, "--total-timesteps", "10000000", "--max-minutes", "0.002",
                      "--eval-every", "0", "--checkpoint-every", "0", "--baselines", "",
                      "--vicsek-evaluate", "false")
    assert summary["stopped_by_clock"] and summary["timesteps"] < 10_000_000
    side = json.loads((Path(summary["run_dir"]) / "model.vicsek.json").read_text())
    assert side["overrides"]["action_scale"] == "normalized"
    assert side["config"]["action_scale"] == "normalized"
    assert side["command"].startswith("python scripts/train_sb3.py")


def test_init_model_continues_from_a_saved_model(tmp_path):
    mod, first = _run(tmp_path / "a")
    mod, second = _run(tmp_path / "b", "--init-model", first["model"], "--learning-rate", "1e-4")
    import stable_baselines3 as sb3

    a = sb3.PPO.load(first["model"])
    b = sb3.PPO.load(second["model"])
    # the same network, trained further (its weights moved), with the new learning rate
    wa = a.policy.state_dict()["mlp_extractor.policy_net.0.weight"]
    wb = b.policy.state_dict()["mlp_extractor.policy_net.0.weight"]
    assert wa.shape == wb.shape and not (wa == wb).all()
    assert b.learning_rate == pytest.approx(1e-4)
    with pytest.raises(SystemExit) as exc:  # refused before any work, one line, exit 2
        _run(tmp_path / "c", "--init-model", str(tmp_path / "missing.zip"))
    assert exc.value.code == 2 and not (tmp_path / "c").exists()
