"""The package's layers: the core needs no RL stack, ``import vicsek_env`` stays light, and
``vicsek_env`` never imports ``agents`` (agents depends on vicsek_env, never the reverse)."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
from extras import require

import vicsek_env

RL = ("gymnasium", "pettingzoo", "torch", "ray", "stable_baselines3", "supersuit", "tensorboard")
PACKAGE = Path(vicsek_env.__file__).parent


def _loaded_after(statement: str) -> set[str]:
    code = (f"import sys, json\n{statement}\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("statement", [
    "import vicsek_env.core",
    "import vicsek_env",
    "import vicsek_env.tasks, vicsek_env.control, vicsek_env.registry",
    "import vicsek_env.science.simulate, vicsek_env.science.reproduce",
])
def test_core_and_top_level_import_no_rl_package(statement):
    loaded = _loaded_after(statement)
    assert not loaded & set(RL), f"{statement} pulls in {sorted(loaded & set(RL))}"
    assert "agents" not in loaded


def test_the_core_runs_without_the_rl_stack():
    # Every RL package made unimportable: the core still simulates.
    block = "; ".join(f"sys.modules[{m!r}] = None" for m in RL)
    code = (f"import sys; {block}\n"
            "from vicsek_env import VicsekModel, VicsekParams\n"
            "m = VicsekModel(VicsekParams(n=20), batch=2, seed=0); m.step()\n"
            "print(m.state.headings.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "(2, 20)" in out.stdout


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_vicsek_env_never_imports_agents():
    offenders = [str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
                 if "agents" in _imports(p)]
    assert offenders == []


def test_core_sources_import_no_rl_package_even_lazily():
    core = PACKAGE / "core"
    for p in core.rglob("*.py"):
        bad = _imports(p) & set(RL)
        assert not bad, f"{p.name} imports {sorted(bad)}"


def test_every_module_imports():
    # With the RL stack installed every module of the package loads (the optional VecEnv
    # needs stable-baselines3, installed with the `train` extra).
    for info in pkgutil.walk_packages([str(PACKAGE)], prefix="vicsek_env."):
        if info.name == "vicsek_env.envs.vec_env":
            require("stable_baselines3", "train")
        __import__(info.name)
