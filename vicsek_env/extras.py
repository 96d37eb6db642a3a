"""The optional extras of the package, and the one message for a missing one.

Heavy dependencies (stable-baselines3, torch, torchrl, benchmarl, ray) are imported only by
the modules that need them, inside ``try``; on ``ImportError`` those modules raise
``missing_extra(...)``, which names the package and the extra that installs it.
"""

from __future__ import annotations

__all__ = ["EXTRAS", "missing_extra"]

#: extra -> how to install it (torch pinned first: unpinned it resolves to a CUDA build here).
EXTRAS = {
    "train": 'pip install torch==2.13.0 && pip install "vicsek-env[train]"',
    "torchrl": 'pip install torch==2.13.0 && pip install "vicsek-env[torchrl]"',
    "ray": 'pip install torch==2.13.0 && pip install "vicsek-env[ray]"',
    "parquet": 'pip install "vicsek-env[parquet]"',
}


def missing_extra(feature: str, extra: str, exc: ImportError) -> ImportError:
    """The ImportError for ``feature`` when a package of the ``extra`` extra is missing."""
    name = getattr(exc, "name", None) or "an optional package"
    return ImportError(f"{feature} needs {name}: install the `{extra}` extra, {EXTRAS[extra]}")
