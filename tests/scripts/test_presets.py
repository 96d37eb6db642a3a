"""agents.presets: the per-task PPO presets (files, validation, one-line errors) and
`--task NAME` of scripts/train_sb3.py and scripts/train_rllib.py (parsing only: no training)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from agents.presets import KEYS, load_preset, preset_path, tasks

ROOT = Path(__file__).resolve().parents[2]
TASKS = ["order", "disorder", "spread", "turn", "disconnect"]
MAIN_IDS = {"order": "vicsek/order-v1", "disorder": "vicsek/disorder-v1",
            "spread": "vicsek/spread-v1", "turn": "vicsek/turn-v0",
            "disconnect": "vicsek/disconnect-v1"}


def _script(name: str):
    if str(ROOT / "scripts") not in sys.path:
        sys.path.insert(0, str(ROOT / "scripts"))  # train_rllib imports its sibling train_sb3
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("framework", ["sb3", "rllib"])
def test_every_task_has_a_valid_preset(framework):
    assert tasks(framework) == TASKS
    for t in TASKS:
        p = load_preset(framework, t)
        assert p["env_id"] == MAIN_IDS[t]
        assert set(p) <= set(KEYS[framework]) and isinstance(p["overrides"], dict)
        assert p["action_scale"] == "normalized"
        assert all(x <= 256 for x in p["net_arch"])  # small nets: zoo files < 1 MB
    assert preset_path(framework).suffix == ".toml"


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("body, match", [
    ('[t]\nenv_id = "vicsek/order-v1"\nbogus = 1\n', r"key 'bogus' is unknown"),
    ('[t]\nenv_id = "vicsek/order-v1"\nlearning_rate = -1.0\n',
     r"learning_rate = -1.0 is invalid: must be a number in \(0, 1\]"),
    ('[t]\nenv_id = "vicsek/order-v1"\nn_steps = 0\n', r"n_steps = 0 is invalid"),
    ('[t]\nenv_id = "vicsek/order-v1"\nnet_arch = [64, "x"]\n', r"net_arch = .* is invalid"),
    ('[t]\nenv_id = "vicsek/order-v0"\n', r"env_id = 'vicsek/order-v0' is invalid"),
    ('[t]\nn_steps = 8\n', r"key 'env_id' is missing"),
    ('[t]\nenv_id = "vicsek/order-v1"\n[t.overrides]\nK = -3\n', r"overrides = .* invalid"),
    ('[t]\nenv_id = "vicsek/order-v1"\naction_scale = "half"\n', r"action_scale = 'half'"),
    ("[t\n", r"is not valid TOML"),
])
def test_bad_presets_one_line(tmp_path, body, match):
    with pytest.raises(ValueError, match=match) as err:
        load_preset("sb3", "t", path=_write(tmp_path, body))
    assert "\n" not in str(err.value)


def test_unknown_names(tmp_path):
    with pytest.raises(ValueError, match=r"framework = 'tf' is invalid: must be one of"):
        load_preset("tf", "order")
    with pytest.raises(ValueError, match=r"task = 'nope' is invalid: ppo_sb3.toml has presets "
                                         r"for \['order', 'disorder'"):
        load_preset("sb3", "nope")
    with pytest.raises(ValueError, match="unreadable"):
        load_preset("sb3", "order", path=tmp_path / "missing.toml")


def test_sb3_task_applies_the_preset_and_flags_win():
    mod = _script("train_sb3")
    p = load_preset("sb3", "order")
    a = mod.parse_args(["--task", "order"])
    assert (a.env_id, a.n_steps, a.batch_size, a.gamma, a.clip_range, a.total_timesteps) == \
        (p["env_id"], p["n_steps"], p["batch_size"], p["gamma"], p["clip_range"],
         p["total_timesteps"])
    assert a.net_arch == ",".join(map(str, p["net_arch"]))
    assert json.loads(a.overrides) == p["overrides"]
    assert mod.env_overrides(a) == {"action_scale": "normalized", **p["overrides"]}
    b = mod.parse_args(["--task", "order", "--n-steps", "8", "--gamma=0.5", "--overrides",
                        '{"target_bonus": 1.0, "K": 4}', "--env-id", "vicsek/order-small-v1",
                        "--no-progress"])
    assert (b.n_steps, b.gamma, b.env_id, b.batch_size) == \
        (8, 0.5, "vicsek/order-small-v1", p["batch_size"])
    assert json.loads(b.overrides) == {**p["overrides"], "target_bonus": 1.0, "K": 4}
    assert mod.parse_args([]).n_steps == 32  # no --task: the script's own defaults


def test_bad_task_flag_is_one_line(capsys):
    mod = _script("train_sb3")
    with pytest.raises(SystemExit) as exc:
        mod.parse_args(["--task", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("train_sb3.py: --task 'nope' is invalid: task = 'nope'")
    assert "\n" not in err


def test_rllib_task_applies_its_preset():
    mod = _script("train_rllib")  # Ray is imported only when training
    p = load_preset("rllib", "disconnect")
    a = mod.parse_args(["--task", "disconnect", "--iterations", "3"])
    assert (a.env_id, a.iterations, a.train_batch_size, a.lr, a.gamma, a.net_arch) == \
        (p["env_id"], 3, p["train_batch_size"], p["lr"], p["gamma"],
         ",".join(map(str, p["net_arch"])))
    assert mod.env_overrides(a) == {"action_scale": "normalized", **p["overrides"]}
