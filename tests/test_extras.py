"""A missing optional dependency gives an ImportError naming the package and the extra."""

from __future__ import annotations

import subprocess
import sys

import pytest

CASES = [
    ("vicsek_env.control.torch_backend", "torch", "torchrl"),
    ("vicsek_env.envs.torchrl_env", "torch", "torchrl"),
    ("vicsek_env.envs.benchmarl_tasks", "benchmarl", "torchrl"),
]


@pytest.mark.parametrize("module, blocked, extra", CASES)
def test_missing_extra_names_the_package_and_the_extra(module, blocked, extra):
    code = (f"import sys; sys.modules[{blocked!r}] = None\n"
            f"try:\n    import {module}\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert f"needs {blocked}" in out.stdout and f"`{extra}` extra" in out.stdout
    assert "torch==2.13.0" in out.stdout
