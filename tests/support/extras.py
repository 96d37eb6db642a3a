"""Optional extras in tests: a missing extra skips locally, but fails under CI.

CI (``CI`` set in the environment, as `.ci/run` runs) installs every extra, so there an
absent module is a broken install step that must not hide behind a skip.
"""

from __future__ import annotations

import importlib
import os

import pytest


def require(module: str, extra: str):
    """Import ``module`` (from the ``extra`` extra), or skip; under CI, fail instead."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"{module} is missing under CI: install the `{extra}` extra ({exc})",
                        pytrace=False)
        pytest.skip(f"{module} not installed: pip install 'vicsek-env[{extra}]'",
                    allow_module_level=True)
