"""Per-task PPO hyperparameters (zoo-style presets) for ``scripts/train_sb3.py --task NAME``
and ``scripts/train_rllib.py --task NAME``.

One TOML file per framework (``ppo_sb3.toml``, ``ppo_rllib.toml`` beside this module), one
table per task. A table's keys are the training script's own argument names (so a preset is
exactly a set of flags), plus ``env_id`` and an ``overrides`` sub-table of env overrides:

    from agents.presets import load_preset
    p = load_preset("sb3", "order")     # {"env_id": "vicsek/order-v1", "n_steps": 64, ...}

Every value is checked on loading (its type and range, the env id against the registry, the
overrides against the env's ``resolve``): a bad preset is one ``ValueError`` line naming the
file, the table, the key, the value and what is allowed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10: the tomli backport
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["FRAMEWORKS", "PRESET_DIR", "preset_path", "tasks", "load_preset", "check_preset"]

#: The directory of the preset files.
PRESET_DIR = Path(__file__).resolve().parent
#: Framework name -> its preset file name.
FRAMEWORKS = {"sb3": "ppo_sb3.toml", "rllib": "ppo_rllib.toml"}

# Checks of one value: (description of what is allowed, test).
_INT_POS = ("an integer >= 1", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1)
_INT_NN = ("an integer >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0)


def _num(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    text = f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def ok(v: Any) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return False
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)

    return text, ok


_NET = ("a non-empty list of integers >= 1, e.g. [64, 64]",
        lambda v: isinstance(v, list) and len(v) > 0
        and all(isinstance(x, int) and not isinstance(x, bool) and x >= 1 for x in v))
_SCALE = ("'absolute' or 'normalized'", lambda v: v in ("absolute", "normalized"))
_STR = ("a string", lambda v: isinstance(v, str))
_TABLE = ("a table of env overrides", lambda v: isinstance(v, dict))
_LR = _num(0.0, 1.0, lo_open=True)
_GAMMA = _num(0.0, 1.0, lo_open=True)
_UNIT = _num(0.0, 1.0)
_NONNEG = _num(0.0, math.inf, hi_open=True)
_POS = _num(0.0, math.inf, lo_open=True, hi_open=True)
_ANY = _num(-math.inf, math.inf, True, True)

#: Every key a preset of each framework may hold, and its check. The names are the training
#: script's argument names (``--n-steps`` is ``n_steps``).
KEYS: dict[str, dict[str, tuple[str, Any]]] = {
    "sb3": {
        "description": _STR, "env_id": _STR, "overrides": _TABLE, "action_scale": _SCALE,
        "total_timesteps": _INT_POS, "num_copies": _INT_POS, "n_steps": _INT_POS,
        "batch_size": _INT_POS, "n_epochs": _INT_POS, "learning_rate": _LR, "gamma": _GAMMA,
        "gae_lambda": _UNIT, "ent_coef": _NONNEG, "clip_range": _POS, "log_std_init": _ANY,
        "net_arch": _NET, "max_minutes": _POS, "eval_every": _INT_NN,
    },
    "rllib": {
        "description": _STR, "env_id": _STR, "overrides": _TABLE, "action_scale": _SCALE,
        "iterations": _INT_POS, "train_batch_size": _INT_POS, "minibatch_size": _INT_POS,
        "num_epochs": _INT_POS, "lr": _LR, "gamma": _GAMMA, "gae_lambda": _UNIT,
        "ent_coef": _NONNEG, "clip_range": _POS, "net_arch": _NET, "max_minutes": _POS,
        "num_env_runners": _INT_NN,
    },
}
#: Keys every preset must have.
REQUIRED = ("env_id",)


def _framework(framework: str) -> str:
    if framework not in FRAMEWORKS:
        raise ValueError(f"framework = {framework!r} is invalid: must be one of "
                         f"{list(FRAMEWORKS)}")
    return framework


def preset_path(framework: str) -> Path:
    """The preset file of ``framework`` ("sb3" or "rllib")."""
    return PRESET_DIR / FRAMEWORKS[_framework(framework)]


def _read(framework: str, path: str | Path | None) -> tuple[Path, dict[str, Any]]:
    p = Path(path) if path is not None else preset_path(framework)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"preset file {str(p)!r} is unreadable ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"preset file {str(p)!r} is not valid TOML ({exc})") from None
    return p, data


def tasks(framework: str, path: str | Path | None = None) -> list[str]:
    """The task names (tables) of ``framework``'s preset file, in file order."""
    _framework(framework)
    _, data = _read(framework, path)
    return [k for k, v in data.items() if isinstance(v, dict)]


def check_preset(framework: str, task: str, preset: dict[str, Any], where: str = "") -> None:
    """Refuse (one-line ``ValueError``) a preset with an unknown or missing key, a value of
    the wrong type or range, an unregistered env id or overrides the env rejects."""
    keys = KEYS[_framework(framework)]
    at = where or f"{framework} preset [{task}]"
    for k, v in preset.items():
        if k not in keys:
            raise ValueError(f"{at}: key {k!r} is unknown: allowed keys are {sorted(keys)}")
        text, ok = keys[k]
        if not ok(v):
            raise ValueError(f"{at}: {k} = {v!r} is invalid: must be {text}")
    for k in REQUIRED:
        if k not in preset:
            raise ValueError(f"{at}: key {k!r} is missing")
    from vicsek_env import registry

    env_id = preset["env_id"]
    if env_id not in registry.ENVS:
        raise ValueError(f"{at}: env_id = {env_id!r} is invalid: not a registered id "
                         "(`vicsek envs` lists them)")
    overrides = dict(preset.get("overrides", {}))
    if "action_scale" in preset:
        overrides["action_scale"] = preset["action_scale"]
    try:
        params, cfg = registry.resolve(env_id, **overrides)
        cfg.resolved(params)
    except (TypeError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        raise ValueError(f"{at}: overrides = {preset.get('overrides', {})!r} are invalid for "
                         f"{env_id}: {msg}") from None


def load_preset(framework: str, task: str, path: str | Path | None = None) -> dict[str, Any]:
    """The validated preset of ``task`` for ``framework`` ("sb3" or "rllib"), read from its
    file (or from ``path``): a new dict, ``overrides`` always present (maybe empty)."""
    _framework(framework)
    p, data = _read(framework, path)
    names = [k for k, v in data.items() if isinstance(v, dict)]
    if task not in names:
        raise ValueError(f"task = {task!r} is invalid: {p.name} has presets for {names}")
    preset = dict(data[task])
    check_preset(framework, task, preset, where=f"preset {p.name} [{task}]")
    preset["overrides"] = dict(preset.get("overrides", {}))
    return preset
