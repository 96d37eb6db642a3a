"""scripts/benchmark_table.py on one task with a tiny budget: the table, the PNG, the zoo
entry, resuming, and never replacing a better doc."""

from __future__ import annotations

import json

import pytest
from extras import require
from script_loader import load_script

require("stable_baselines3", "train")


def _script():
    return load_script("benchmark_table")


def _argv(tmp_path, *extra):
    return ["--tasks", "order", "--minutes", "0.03", "--seeds", "20",
            "--out-dir", str(tmp_path / "runs"), "--doc", str(tmp_path / "docs" / "bench.md"),
            "--figure", str(tmp_path / "docs" / "figures" / "curves.png"),
            "--zoo", "--zoo-dir", str(tmp_path / "zoo"), "--eval-max-steps", "100",
            "--overrides", '{"n": 5, "max_steps": 20}',
            "--train-args=--num-copies 2 --n-steps 16 --batch-size 80 --n-epochs 1 "
            "--eval-episodes 2", *extra]


def test_one_task_table_png_zoo_and_resume(tmp_path, monkeypatch):
    mod = _script()
    logs: list[str] = []
    out = mod.run(mod.parse_args(_argv(tmp_path)), log=logs.append)
    (res,) = out["results"]
    assert res["status"] == "done", res.get("error")
    doc = (tmp_path / "docs" / "bench.md").read_text()
    assert doc.startswith("<!-- benchmark_table: finished=1 tasks=order -->")
    assert "not the benchmark" in doc  # overrides were given
    assert "## order (`vicsek/order-v1`)" in doc and "python scripts/train_sb3.py --task order" in doc
    assert "![learning curves](figures/curves.png)" in doc
    table = [ln for ln in doc.splitlines() if ln.startswith("| ")]
    names = [ln.split("|")[1].strip() for ln in table]
    assert {"**PPO (learned)**", "`zero`", "`random`", "`order`", "`lem1_2`"} <= set(names)
    learned = next(ln for ln in table if "PPO (learned)" in ln)
    assert "[" in learned.split("|")[2]  # success with its interval
    assert (tmp_path / "docs" / "figures" / "curves.png").stat().st_size > 5000
    rows = {r["policy"]: r for r in res["eval"]}
    assert all(r["seeds"] == 20 for r in rows.values())
    assert res["curve"]["timesteps"] and len(res["curve"]["ep_rew_mean"]) == \
        len(res["curve"]["timesteps"])
    # the zoo entry: model + sidecar + card, each under 1 MB
    zoo = tmp_path / "zoo" / "order"
    for name in ("model.zip", "model.vicsek.json", "card.json"):
        assert 0 < (zoo / name).stat().st_size < 1_000_000
    card = json.loads((zoo / "card.json").read_text())
    assert card["command"].startswith("python scripts/train_sb3.py --task order")
    assert card["total_timesteps"] == res["train"]["timesteps"] > 0
    assert card["eval_success"] == rows["PPO (learned)"]["success"] and card["seed"] == 1
    side = json.loads((zoo / "model.vicsek.json").read_text())
    assert side["env_id"] == "vicsek/order-v1" and side["overrides"]["action_scale"] == "normalized"
    import agents  # the entry loads as zoo:order (agents.zoo, pointed at this zoo)

    monkeypatch.setenv("VICSEK_ZOO", str(tmp_path / "zoo"))
    assert agents.load_policy("zoo:order").form == "shared"

    # a rerun keeps the finished task (no training)
    def boom(*a, **k):
        raise RuntimeError("must not train again")

    monkeypatch.setattr(mod, "train_task", boom)
    again = mod.run(mod.parse_args(_argv(tmp_path)), log=logs.append)
    assert again["results"][0]["status"] == "done" and any("kept" in m for m in logs)
    # --reevaluate: the kept model evaluated again (no training), the doc says so
    ree = mod.run(mod.parse_args(_argv(tmp_path, "--reevaluate")), "python x --reevaluate",
                  log=logs.append)
    assert ree["results"][0]["reevaluated"] and ree["results"][0]["eval"][0]["seeds"] == 20
    assert "evaluated again by `python x --reevaluate`" in (tmp_path / "docs" / "bench.md").read_text()
    # --redo with a failing training: recorded beside, the finished result and the doc kept
    failed = mod.run(mod.parse_args(_argv(tmp_path, "--redo")), log=logs.append)
    assert "must not train again" in json.loads(
        (tmp_path / "runs" / "order" / "result.failed.json").read_text())["error"]
    assert json.loads((tmp_path / "runs" / "order" / "result.json").read_text())["status"] == "done"
    assert failed["results"][0]["status"] == "done"
    assert (tmp_path / "docs" / "bench.md").read_text().startswith(
        "<!-- benchmark_table: finished=1 tasks=order -->")
    # a task that never finished: nothing is written
    monkeypatch.setattr(mod, "train_task", boom)
    none = mod.run(mod.parse_args(_argv(tmp_path, "--tasks", "turn", "--doc",
                                        str(tmp_path / "other.md"))), log=logs.append)
    assert none["results"][0]["status"] == "failed" and none["files"] == {}
    assert not (tmp_path / "other.md").exists()


def test_a_better_doc_is_kept(tmp_path):
    mod = _script()
    args = mod.parse_args(_argv(tmp_path))
    doc = tmp_path / "docs" / "bench.md"
    doc.parent.mkdir(parents=True)
    doc.write_text(mod.MARKER.format(finished=5, tasks="a,b,c,d,e") + "\nthe full table\n")
    fake = {"task": "order", "env_id": "vicsek/order-v1", "status": "done", "overrides": {},
            "train_args": "", "eval_s": 1.0, "skipped": [], "curve": {},
            "train": {"timesteps": 10, "train_s": 1.0, "command": "python scripts/train_sb3.py",
                      "stopped_by_clock": True},
            "eval": [{"policy": mod.LEARNED, "seeds": 20, "success": 0.0}]}
    files = mod.publish(args, [fake], "python scripts/benchmark_table.py", log=lambda *a: None)
    assert doc.read_text().endswith("the full table\n")
    assert files["doc"] == tmp_path / "runs" / "benchmark.md" and files["doc"].exists()
    assert "did not learn" in files["doc"].read_text()


@pytest.mark.parametrize("flags, match", [
    (["--minutes", "20"], "--minutes 20.0 is invalid: must be in (0, 15]"),
    (["--seeds", "5"], "--seeds 5 is invalid: must be >= 20"),
    (["--tasks", "order,fly"], "'fly' is not one of"),
    (["--overrides", "[1]"], "must be a JSON object"),
])
def test_bad_arguments_one_line(flags, match, capsys):
    mod = _script()
    with pytest.raises(SystemExit) as exc:
        mod.parse_args(flags)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err


def test_wilson_interval():
    mod = _script()
    lo, hi = mod.wilson(20, 20)
    assert hi == 1.0 and lo == pytest.approx(0.8389, abs=1e-4)
    lo, hi = mod.wilson(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-4)
