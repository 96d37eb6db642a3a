"""A small zoo of trained policies shipped with the package: ``vicsek evaluate --policy zoo:<task>``.

Layout (one folder per entry, each file under 1 MB):

    agents/zoo/<task>/model.zip           the SB3 model (``agents.sb3_policy``)
    agents/zoo/<task>/model.vicsek.json   its sidecar: env id, overrides, params, config, form
    agents/zoo/<task>/card.json           optional: how it was made, e.g. {"command": "python
                                          scripts/train_sb3.py ...", "total_timesteps": ...,
                                          "seed": ..., "wall_s": ..., "eval_success": ...}

``zoo:<name>`` resolves ``name`` as an entry's folder (``zoo:disorder``), else as the env id
its sidecar names, with or without the ``vicsek/`` prefix (``zoo:disorder-v1``,
``zoo:vicsek/disorder-v1``); ``vicsek evaluate`` then evaluates it on that env id with its
training overrides by default, like any ``sb3:PATH`` with a sidecar. A missing entry is a
ValueError listing the entries there are.

The zoo folder is this package's directory, or ``$VICSEK_ZOO`` when that is set (tests and
private zoos); every function also takes ``root=``. Loading a model runs pickle: the zoo's
files are the repository's own.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["PREFIX", "ENV_VAR", "MODEL", "SIDECAR", "CARD", "zoo_dir", "entries", "resolve",
           "card", "load", "meta", "check"]

#: The prefix of ``--policy zoo:<task>``.
PREFIX = "zoo"
#: The environment variable that points the zoo elsewhere.
ENV_VAR = "VICSEK_ZOO"
MODEL = "model.zip"
SIDECAR = "model.vicsek.json"
CARD = "card.json"


def zoo_dir(root: str | Path | None = None) -> Path:
    """The zoo folder: ``root``, else ``$VICSEK_ZOO``, else this package's directory."""
    if root is not None:
        return Path(root)
    env = os.environ.get(ENV_VAR)
    return Path(env) if env else Path(__file__).resolve().parent


def entries(root: str | Path | None = None) -> dict[str, Path]:
    """Entry name -> its folder, for every folder of the zoo holding a model and a sidecar."""
    base = zoo_dir(root)
    if not base.is_dir():
        return {}
    return {d.name: d for d in sorted(base.iterdir())
            if d.is_dir() and (d / MODEL).is_file() and (d / SIDECAR).is_file()}


def _env_of(folder: Path) -> str | None:
    try:
        data = json.loads((folder / SIDECAR).read_text())
    except (OSError, ValueError):
        return None
    env_id = data.get("env_id") if isinstance(data, dict) else None
    return env_id if isinstance(env_id, str) else None


def resolve(name: str, root: str | Path | None = None) -> Path:
    """The model file of entry ``name`` (a folder name, or the env id of its sidecar with or
    without "vicsek/"). ValueError listing the entries when none matches."""
    found = entries(root)
    if name in found:
        return found[name] / MODEL
    env_id = name if name.startswith("vicsek/") else f"vicsek/{name}"
    by_env = [d for d in found.values() if _env_of(d) == env_id]
    if len(by_env) == 1:
        return by_env[0] / MODEL
    listing = ", ".join(f"{k} ({_env_of(d)})" for k, d in found.items()) or "none"
    if by_env:
        raise ValueError(f"zoo:{name} is ambiguous: entries {[d.name for d in by_env]} are "
                         f"trained on {env_id}; name the entry (zoo:<task>)")
    raise ValueError(f"zoo:{name} is not in the zoo {str(zoo_dir(root))!r}: the entries are "
                     f"{listing}")


def card(name: str, root: str | Path | None = None) -> dict[str, Any]:
    """The entry's ``card.json`` (its training command, timesteps, seed, wall time, eval
    success), or {} when it has none."""
    path = resolve(name, root).parent / CARD
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"zoo card {str(path)!r} is unreadable or not JSON ({exc})") from None
    return data if isinstance(data, dict) else {}


def meta(rest: str) -> dict | None:
    """The entry's validated sidecar (JSON only)."""
    from agents.sb3_policy import read_sidecar

    return read_sidecar(resolve(rest).parent / SIDECAR)


def check(rest: str, env_given: bool = True) -> None:
    """ValueError when entry ``rest`` cannot be evaluated (missing, bad sidecar or zip), without
    unpickling."""
    from agents.sb3_policy import check as check_model

    check_model(str(resolve(rest)), True)


def load(rest: str, **kwargs: Any):
    """The entry as an ``SB3Policy`` named "zoo:<rest>" (``agents.sb3_policy.load``)."""
    from agents.sb3_policy import load as load_model

    pol = load_model(str(resolve(rest)), **kwargs)
    pol.name = f"{PREFIX}:{rest}"
    return pol


def _register() -> None:
    import agents

    agents.register_loader(PREFIX, load, meta=meta, check=check)


_register()
