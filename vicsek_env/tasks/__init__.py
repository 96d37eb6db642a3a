"""The tasks of the control view, one file each (VMAS-style scenarios).

Every module of this package except ``base`` defines ``TASK`` (a ``base.Task``); they are
collected here into ``TASKS`` (name -> Task, ordered by ``rank``), and every id they register
into ``ENV_IDS`` (id -> (Task, EnvId)). Adding a task is adding a file.
"""

from __future__ import annotations

import importlib
import pkgutil

from vicsek_env.tasks.base import EnvId, Snapshot, Task

__all__ = ["Task", "EnvId", "Snapshot", "TASKS", "ENV_IDS", "get_task"]


def _discover() -> dict[str, Task]:
    found: list[Task] = []
    for info in pkgutil.iter_modules(__path__):
        if info.name == "base" or info.name.startswith("_"):
            continue
        task = getattr(importlib.import_module(f"{__name__}.{info.name}"), "TASK", None)
        if isinstance(task, Task):
            found.append(task)
    found.sort(key=lambda t: (t.rank, t.name))
    return {t.name: t for t in found}


#: Every task, by name.
TASKS: dict[str, Task] = _discover()

#: Every registered env id -> (its task, its EnvId).
ENV_IDS: dict[str, tuple[Task, EnvId]] = {e.id: (t, e) for t in TASKS.values() for e in t.ids}


def get_task(name: str) -> Task:
    """The task ``name``; ValueError naming the known ones otherwise."""
    if name not in TASKS:
        raise ValueError(f"task = {name!r} is invalid: must be one of {tuple(TASKS)}")
    return TASKS[name]
