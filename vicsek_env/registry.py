"""Named environments ``vicsek/<name>-v<version>``, read from the task files of ``vicsek_env.tasks``.

Each id's keyword arguments are its task's name and defaults (the start distribution among
them), then the id's own overrides, then the caller's. ``register_all`` (run by importing
``vicsek_env.envs``) registers every id with PettingZoo, in both the "parallel" and the "aec"
registry, and with Gymnasium as ``vicsek_env/<name>-v<version>`` (the centralised form), so that

    pettingzoo.make("parallel", "vicsek/order-v1", n=20)   # or "aec"
    gymnasium.make("vicsek_env/order-v1", n=10)
    vicsek_env.make("vicsek/order-v1", n=20)

build the env. Overrides are any ``VicsekParams`` field, any ``ControlConfig`` field, or the
shorthands ``eta``, ``leader``, ``leader_gain``, ``max_cycles`` (``control.split_overrides``).
``vicsek envs`` lists the ids. This module imports no RL package until an env is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any

from vicsek_env.cli import Command
from vicsek_env.tasks import ENV_IDS, TASKS

__all__ = ["EnvEntry", "ENVS", "GYM_NAMESPACE", "gym_id", "make", "make_aec", "list_envs",
           "describe", "resolve", "RETIRED", "register_all", "EnvsOptions",
           "COMMAND"]

GYM_NAMESPACE = "vicsek_env"


@dataclass(frozen=True)
class EnvEntry:
    """One registered id: its task, a one-line description and the keyword arguments of the
    env (the task's name and defaults, then the id's overrides)."""

    id: str
    task: str
    description: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    evaluate: bool = False
    level: str | None = None
    benchmark: bool = True


#: Every registered id and its entry, in task order.
ENVS: dict[str, EnvEntry] = {
    env_id: EnvEntry(env_id, task.name, e.description,
                     {"task": task.name, **task.defaults, **e.overrides}, e.evaluate,
                     e.level, e.benchmark)
    for env_id, (task, e) in ENV_IDS.items()
}

# An override replaces the registry's value of the same quantity given under another name.
_SAME_QUANTITY = {"noise": ("eta",), "eta": ("noise",), "weights": ("leader", "leader_gain"),
                  "max_cycles": ("max_steps",), "max_steps": ("max_cycles",)}


def _merge(defaults: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    kw = dict(defaults)
    for key in overrides:
        for other in _SAME_QUANTITY.get(key, ()):
            kw.pop(other, None)
    kw.update(overrides)
    return kw


#: Ids a task no longer registers (its meaning changed: a new version), with the reason.
RETIRED: dict[str, str] = {old: why for task in TASKS.values() for old, why in task.retired.items()}


def _entry(env_id: str) -> EnvEntry:
    if env_id in RETIRED:
        raise ValueError(RETIRED[env_id])
    if env_id not in ENVS:
        raise ValueError(f"env id {env_id!r} is not registered: known ids are {list(ENVS)}")
    return ENVS[env_id]


def env_kwargs(env_id: str, **overrides: Any) -> dict[str, Any]:
    """The keyword arguments that build ``env_id`` with ``overrides`` (as ``make`` merges them)."""
    return _merge(_entry(env_id).kwargs, overrides)


def resolve(env_id: str | None, params=None, config=None, **overrides: Any):
    """(VicsekParams, ControlConfig) of ``env_id`` (its defaults, then ``overrides``), or of
    ``params``/``config`` and the overrides when ``env_id`` is None. Every env form (PettingZoo,
    Gymnasium, SB3 VecEnv) and ``vicsek evaluate`` build from this."""
    from vicsek_env.control.config import split_overrides

    kwargs = env_kwargs(env_id, **overrides) if env_id is not None else overrides
    return split_overrides(params, config, kwargs)


def make(env_id: str, **overrides: Any):
    """Build the parallel env ``env_id`` with keyword overrides (see the module docstring)."""
    from vicsek_env.envs.parallel_env import VicsekParallelEnv

    env = VicsekParallelEnv(**env_kwargs(env_id, **overrides))
    # PettingZoo's name_vN form of the id, for wrappers and logs ("vicsek/order-v1" ->
    # "vicsek_order_v1"); the class default stays shared.
    env.metadata = {**env.metadata, "name": env_id.replace("/", "_").replace("-", "_")}
    return env


def make_aec(env_id: str, **overrides: Any):
    """The AEC form (``parallel_to_aec``, each action checked at its own step) of
    ``make(env_id, **overrides)``."""
    from vicsek_env.envs.parallel_env import aec_of

    return aec_of(make(env_id, **overrides))


def gym_id(env_id: str) -> str:
    """``vicsek/order-v1`` -> ``vicsek_env/order-v1``, the id of the Gymnasium form."""
    if not env_id.startswith("vicsek/"):
        raise ValueError(f"env id {env_id!r} is invalid: expected 'vicsek/<name>-v<version>'")
    return GYM_NAMESPACE + "/" + env_id[len("vicsek/"):]


def register_all() -> list[str]:
    """Register every id with PettingZoo (parallel and AEC) and Gymnasium (idempotent)."""
    import gymnasium
    import pettingzoo

    # The defaults stay out of PettingZoo's kwargs: its make() would merge them with the
    # overrides before we could tell which is which (an override eta must beat a default noise).
    for env_id in ENVS:
        if env_id not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", env_id, partial(make, env_id))
        if env_id not in pettingzoo.aec_registry:
            pettingzoo.register("aec", env_id, partial(make_aec, env_id))
        gid = gym_id(env_id)
        if gid not in gymnasium.registry:
            gymnasium.register(id=gid, entry_point="vicsek_env.envs.gym_env:VicsekCentralEnv",
                               kwargs={"env_id": env_id})
    return list(ENVS)


def list_envs() -> list[str]:
    """Every registered id, in task order."""
    return list(ENVS)


def describe(env_id: str) -> str:
    """The one-line description of ``env_id``."""
    return _entry(env_id).description


@dataclass
class EnvsOptions:
    """``vicsek envs`` takes no options."""


def _run(opts: EnvsOptions) -> int:
    width = max(len(i) for i in ENVS)
    for entry in ENVS.values():
        print(f"{entry.id:<{width}}  {entry.description}")
    return 0


#: ``vicsek envs`` (lists every id with a one-line description).
COMMAND = Command("envs", EnvsOptions, _run, "list the registered environment ids",
                  "List every registered vicsek/<name>-v<version> id.")
