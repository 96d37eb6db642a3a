"""Named environments ``vicsek/<task>-v0``, registered with PettingZoo's own registry.

Importing this module registers every id with ``pettingzoo.register`` (PettingZoo >= 1.27
has it), in both the "parallel" and the "aec" registry, so that afterwards

    pettingzoo.make("parallel", "vicsek/order-v0", n=20)   # or "aec"
    vicsek_env.registry.make("vicsek/order-v0", n=20)

build the env. Overrides are any ``VicsekParams`` field, any ``ControlConfig`` field, or the
shorthands ``eta``, ``leader``, ``leader_gain``, ``max_cycles`` (see ``env.split_overrides``).
``vicsek envs`` lists the ids.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import pettingzoo

from vicsek_env.params import UniformRadius

__all__ = ["EnvEntry", "ENVS", "make", "make_aec", "list_envs", "describe", "register_cli"]


@dataclass(frozen=True)
class EnvEntry:
    """One registered id: a one-line description and the keyword arguments of the env."""

    id: str
    description: str
    kwargs: dict[str, Any] = field(default_factory=dict)


# The paper's `sim` setting: periodic box L = 5, v = 0.01, r = 1, noise uniform on [-0.6, 0.6].
_SIM = {"L": 5.0, "v": 0.01, "radius": 1.0, "eta": 0.6, "n": 40}
_ORDERED = {"start": "ordered"}

_TABLE: list[tuple[str, str, dict[str, Any]]] = [
    ("order", "order: reach S1_alpha (all |theta_i| <= alpha/2), System I, periodic L=5, n=40",
     {"task": "order"}),
    ("order-II", "order: reach S1_alpha, System II (linear mean, `model2`), periodic",
     {"task": "order", "system": "II"}),
    ("order-open", "order: reach S1_alpha, System I, open plane",
     {"task": "order", "boundary": "open"}),
    ("order-hetero", "order: reach S1_alpha, System I, periodic, radii r_i ~ U[0, 2]",
     {"task": "order", "radius": UniformRadius(0.0, 2.0)}),
    ("order-leader", "order: reach S1_alpha, System I, periodic, everybody follows agent_0",
     {"task": "order", "leader": 0}),
    ("disorder", "disorder: reach S2_eps (phi <= eps) from S1_eta, System I, open plane",
     {"task": "disorder", "boundary": "open", **_ORDERED}),
    ("disorder-II", "disorder: reach S2_eps from S1_eta, System II, open plane",
     {"task": "disorder", "boundary": "open", "system": "II", **_ORDERED}),
    ("disorder-periodic", "disorder: reach S2_eps from S1_eta, System I, periodic L=10",
     {"task": "disorder", "L": 10.0, **_ORDERED}),
    ("spread", "spread: reach d_theta >= pi from S1_eta, System I, open plane",
     {"task": "spread", "boundary": "open", **_ORDERED}),
    ("spread-periodic", "spread: reach d_theta >= pi from S1_eta, System I, periodic L=5",
     {"task": "spread", **_ORDERED}),
    ("turn", "turn: steer the ordered flock to heading pi/2, System I, periodic",
     {"task": "turn", "target_heading": math.pi / 2, **_ORDERED}),
    ("disconnect", "disconnect: make G(t) not weakly connected from S1_eta, System I, periodic",
     {"task": "disconnect", **_ORDERED}),
    ("sim", "the paper's `sim` setting (Fig 1): System I, L=5, v=0.01, r=1, eta=0.6, n=40",
     {"task": "order", **_SIM}),
    ("sim-II", "the paper's `sim` setting (Fig 2): System II, L=5, v=0.01, r=1, eta=0.6",
     {"task": "order", "system": "II", **_SIM}),
    ("sim-hetero", "the paper's `sim` setting (Fig 3): System I, r_i ~ U[0, 2], eta=0.6",
     {"task": "order", **{**_SIM, "radius": UniformRadius(0.0, 2.0)}}),
]

#: Every registered id and its entry.
ENVS: dict[str, EnvEntry] = {
    f"vicsek/{name}-v0": EnvEntry(f"vicsek/{name}-v0", desc, kw) for name, desc, kw in _TABLE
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


def _create(env_id: str, **overrides: Any):
    """Entry point of every registered id: the id's defaults, then the overrides."""
    from vicsek_env.env import VicsekParallelEnv

    return VicsekParallelEnv(**_merge(_entry(env_id).kwargs, overrides))


def _create_aec(env_id: str, **overrides: Any):
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(_create(env_id, **overrides))


def _register_all() -> None:
    # The defaults stay out of PettingZoo's kwargs: its make() would merge them with the
    # overrides before we could tell which is which (an override eta must beat a default noise).
    for entry in ENVS.values():
        if entry.id not in pettingzoo.parallel_registry:
            pettingzoo.register("parallel", entry.id, partial(_create, entry.id))
        if entry.id not in pettingzoo.aec_registry:
            pettingzoo.register("aec", entry.id, partial(_create_aec, entry.id))


def _entry(env_id: str) -> EnvEntry:
    if env_id not in ENVS:
        raise ValueError(f"env id {env_id!r} is not registered: known ids are {list(ENVS)}")
    return ENVS[env_id]


_register_all()


def resolve(env_id: str | None, params=None, config=None, **overrides: Any):
    """(VicsekParams, ControlConfig) of ``env_id`` (its defaults, then ``overrides``, merged as
    ``make`` merges them), or of ``params``/``config`` and the overrides when ``env_id`` is
    None. The other env forms (Gymnasium, SB3 VecEnv) build from this."""
    from vicsek_env.env import split_overrides

    kwargs = _merge(_entry(env_id).kwargs, overrides) if env_id is not None else overrides
    return split_overrides(params, config, kwargs)


def make(env_id: str, **overrides: Any):
    """Build the parallel env ``env_id`` with keyword overrides (see the module docstring)."""
    return _create(env_id, **overrides)


def make_aec(env_id: str, **overrides: Any):
    """The AEC form (``parallel_to_aec``) of ``make(env_id, **overrides)``."""
    return _create_aec(env_id, **overrides)


def list_envs() -> list[str]:
    """Every registered id, in registration order."""
    return list(ENVS)


def describe(env_id: str) -> str:
    """The one-line description of ``env_id``."""
    return _entry(env_id).description


def _run(args: argparse.Namespace) -> int:
    width = max(len(i) for i in ENVS)
    for entry in ENVS.values():
        print(f"{entry.id:<{width}}  {entry.description}")
    return 0


def register_cli(sub) -> None:
    """Add ``vicsek envs`` (lists every id with a one-line description)."""
    p = sub.add_parser("envs", help="list the registered environment ids",
                       description="List every registered vicsek/<task>-v0 id.")
    p.set_defaults(func=_run)
