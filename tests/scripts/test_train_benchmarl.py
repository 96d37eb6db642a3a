"""scripts/train_benchmarl.py end to end on a tiny budget (MAPPO and IPPO), and the tasks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from extras import require
from script_loader import load_script

require("benchmarl", "torchrl")

from vicsek_env.envs.benchmarl_tasks import CONF_DIR, VicsekTask, get_task, task_name  # noqa: E402
from vicsek_env.tasks import ENV_IDS  # noqa: E402


def _script():
    return load_script("train_benchmarl")


def test_every_id_has_a_task_and_its_yaml():
    for env_id in ENV_IDS:
        name = task_name(env_id)
        assert "/" not in name and (CONF_DIR / f"{name}.yaml").exists()
        assert get_task(name).config["env_id"] == env_id
    assert len(VicsekTask) == len(ENV_IDS) and get_task("vicsek/order-II-v0").name == "order_ii"
    with pytest.raises(ValueError, match="unknown config keys"):
        get_task("order_v1", {"bogus": 1})


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_train_tiny(algorithm, tmp_path):
    out = _script().main(["--algorithm", algorithm, "--task", "order_v1", "--n", "4",
                          "--max-steps", "5", "--num-envs", "2", "--frames-per-batch", "20",
                          "--max-n-frames", "40", "--minibatch-size", "10",
                          "--minibatch-iters", "1", "--eval-episodes", "1",
                          "--out-dir", str(tmp_path), "--plot", "false"])
    folder = Path(out["folder"])
    assert out["final"]["frames"] == 40 and set(out["baselines"]) == {"zero", "random"}
    assert (folder / "curve.csv").read_text().count("\n") == 3
    assert json.loads((folder / "args.json").read_text())["algorithm"] == algorithm
