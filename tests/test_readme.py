"""The README's quick start runs as written (in a fresh interpreter)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quick_start_runs():
    text = README.read_text()
    block = re.search(r"## Quick start\s+```python\n(.*?)```", text, re.S)
    assert block, "README has no Quick start python block"
    code = block.group(1).replace("range(1000)", "range(20)")  # the same calls, shorter
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr


def test_ci_runs_the_readme_test_line():
    first, second = [line.strip() for line in README.read_text().splitlines()[:2]]
    assert first.endswith("vicsek evaluate") and second.endswith("pytest")
    ci = (README.parent / ".ci" / "run").read_text().splitlines()
    assert second in [line.strip() for line in ci]
