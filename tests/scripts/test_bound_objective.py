"""scripts/bound_objective.py: refuses bad arguments before work; a tiny run trains a residual
over the controller, evaluates under every uncertainty mode and writes the report with the
controller's bound."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from extras import require

require("stable_baselines3", "train")

ROOT = Path(__file__).resolve().parents[2]


def _script():
    sys.path.insert(0, str(ROOT / "scripts"))  # it imports train_sb3 as its sibling
    spec = importlib.util.spec_from_file_location("bound_objective",
                                                  ROOT / "scripts" / "bound_objective.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bound_objective"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("argv, what", [(["--tasks", "order"], "--tasks"),
                                        (["--minutes", "20"], "--minutes"),
                                        (["--seeds", "5"], "--seeds")])
def test_refuses_bad_arguments(argv, what, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        _script().main([*argv, "--out", str(tmp_path / "o"), "--doc", str(tmp_path / "d.md")])
    assert e.value.code == 2 and what in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "d.md").exists()


def test_tiny_run_writes_the_report(tmp_path):
    mod = _script()
    doc, out = tmp_path / "bound.md", tmp_path / "out"
    argv = ["--tasks", "disorder", "--minutes", "0.05", "--timesteps", "2000", "--seeds", "20",
            "--out", str(out), "--doc", str(doc)]
    zoo = tmp_path / "zoo"
    assert mod.main([*argv, "--zoo", "--zoo-dir", str(zoo)]) == 0
    res = json.loads((out / "results.json").read_text())["disorder"]
    modes = {r["mode"] for r in res["rows"]}
    assert modes == set(mod.MODES)
    lem3 = [r for r in res["rows"] if r["policy"] == "lem3"]
    assert all(r["success"] == 1.0 and r["log10_bound"] < -100 for r in lem3)
    # a residual over lem3: before it has learned anything it is lem3, and reaches the target
    side = json.loads(Path(res["model"]).with_suffix(".vicsek.json").read_text())
    assert side["residual"] == {"base": "lem3", "scale": 1.0}
    assert side["env_id"] == "vicsek/disorder-bound-v2"
    learned = [r for r in res["rows"] if r["policy"] == "learned" and r["mode"] == "uniform"]
    assert learned[0]["success"] == 1.0
    # --zoo ships the model only when it reaches the target in every episode of every mode
    robust = all(r["success"] == 1.0 for r in res["rows"] if r["policy"] == "learned")
    assert (zoo / "disorder-bound" / "card.json").exists() == robust
    done = {k: res[k] for k in ("model", "train_s", "timesteps", "command")}
    rows = [{**r, "success": 1.0} if r["policy"] == "learned" else r for r in res["rows"]]
    args = mod.Args(tasks=["disorder"], minutes=0.05, seeds=20, zoo=True,
                    zoo_dir=str(tmp_path / "zoo2"))
    assert "copied" in mod.to_zoo("disorder", done, rows, args)
    card = json.loads((tmp_path / "zoo2" / "disorder-bound" / "card.json").read_text())
    assert card["env_id"] == "vicsek/disorder-bound-v2" and card["residual"] == "lem3"
    assert set(card["eval"]) == set(mod.MODES) and card["eval"]["uniform"]["lem3"]["success"] == 1
    assert (tmp_path / "zoo2" / "disorder-bound" / "model.zip").stat().st_size < 1_000_000
    from agents import zoo as zoo_mod
    entry = tmp_path / "zoo2" / "disorder-bound" / "model.zip"
    assert zoo_mod.resolve("disorder-bound", root=tmp_path / "zoo2") == entry
    assert zoo_mod.resolve("disorder-bound-v2", root=tmp_path / "zoo2") == entry
    rows[0] = {**rows[0], "policy": "learned", "success": 0.95}
    assert "not copied" in mod.to_zoo("disorder", done, rows, mod.Args(
        tasks=["disorder"], minutes=0.05, seeds=20, zoo=True, zoo_dir=str(tmp_path / "zoo3")))
    assert not (tmp_path / "zoo3").exists()
    text = doc.read_text()
    assert "| adversary | lem3 | 1.00" in text and "learned" in text
    # a rerun reuses the model instead of training again; another set-up trains again
    mtime = Path(res["model"]).stat().st_mtime
    assert mod.main(argv) == 0 and Path(res["model"]).stat().st_mtime == mtime
    record = json.loads((out / "disorder.json").read_text())
    assert mod._setup(record["command"]) == mod._setup(
        record["command"].replace(str(out), "elsewhere"))
    (out / "disorder.json").write_text(json.dumps({**record, "command": "python x --seed 9"}))
    assert mod.main(argv) == 0
    assert json.loads((out / "disorder.json").read_text())["model"] != record["model"]
