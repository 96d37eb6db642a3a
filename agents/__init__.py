"""Baseline policies: the paper's constructive controllers, each proven in code (tests).

    import agents
    agents.available()                         # the names
    pol = agents.make("lem3", eps=0.1)         # a fresh policy
    pol.reset(params, state); u, delta = pol.act(state, aligned, t)
    pol.bound(params)                          # the lemma's time bound

``make("a+b")`` chains policies (``Sequence``: a for its time bound, then b; keyword arguments
go to the last one), e.g. ``"order+lem3"`` to start lem3 from any state. ``load_policy(spec)``
(and ``make``) also understand ``"prefix:rest"`` specs through ``POLICY_LOADERS``, the hook for
learned policies: ``register_loader("sb3", fn)`` with ``fn(rest: str, **kwargs) -> Policy``;
an unregistered prefix p is looked up by importing ``agents.<p>_policy`` once (which is how
``agents.sb3_policy`` registers "sb3:PATH").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from agents.base import Planned, Policy
from agents.disconnect import Result2, Result4
from agents.disorder import Lem3, Lem4
from agents.misc import RandomPolicy, Switch, Zero
from agents.order import Lem1, Lem1_2, Order
from agents.sequence import Sequence
from agents.spread import Lem3New, Lem4New
from agents.turn import BifurcateMerge, Turn, Vortex
from vicsek_env.core.params import VicsekParams

__all__ = ["make", "available", "Policy", "Sequence", "POLICY_LOADERS", "register_loader",
           "load_policy", "describe"]


class _ByBoundary(Planned):
    """The open-plane lemma or its periodic twin, chosen from params.boundary at reset."""

    def __init__(self, name: str, open_cls, box_cls, **kwargs: Any) -> None:
        super().__init__()
        self.name, self.open_cls, self.box_cls, self.kwargs = name, open_cls, box_cls, kwargs
        self.lemma = f"{open_cls.lemma} / {box_cls.lemma}"

    def _plan(self, params: VicsekParams) -> Policy:
        cls = self.open_cls if params.boundary == "open" else self.box_cls
        kw = dict(self.kwargs)
        if cls in (Lem3, Lem3New, Result2):
            kw.pop("K", None)
        if cls is Lem4New:
            kw.pop("n2_gap", None)
        return cls(**kw)

    def start_set_text(self) -> str:
        return self.open_cls(**{}).start_set_text()


_REGISTRY: dict[str, Callable[..., Policy]] = {
    "lem1": Lem1,
    "lem1_2": Lem1_2,
    "order": Order,
    "lem3": Lem3,
    "lem4": Lem4,
    "disorder": lambda **kw: _ByBoundary("disorder", Lem3, Lem4, **kw),
    "lem3_new": Lem3New,
    "lem4_new": Lem4New,
    "spread": lambda **kw: _ByBoundary("spread", Lem3New, Lem4New, **kw),
    "result_2": Result2,
    "result_4": Result4,
    "disconnect": lambda **kw: _ByBoundary("disconnect", Result2, Result4, **kw),
    "turn": Turn,
    "vortex": Vortex,
    "bifurcate_merge": BifurcateMerge,
    "switch": Switch,
    "zero": Zero,
    "random": RandomPolicy,
}


def available() -> list[str]:
    """Names ``make`` accepts (besides "a+b" chains)."""
    return list(_REGISTRY)


def make(name: str, **kwargs: Any) -> Policy:
    """A fresh policy by name; "a+b+c" chains them (kwargs to the last)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name = {name!r} is invalid: must be one of {available()} or 'a+b'")
    if ":" in name:
        return load_policy(name, **kwargs)
    if "+" in name:
        names = name.split("+")
        parts = [make(n) for n in names[:-1]] + [make(names[-1], **kwargs)]
        seq = Sequence(parts, name=name)
        seq.in_target = parts[-1].in_target
        return seq
    if name not in _REGISTRY:
        raise ValueError(f"name = {name!r} is invalid: must be one of {available()} or 'a+b'")
    try:
        return _REGISTRY[name](**kwargs)
    except TypeError as e:
        raise ValueError(f"{name}: bad keyword arguments {sorted(kwargs)}: {e}") from None


#: prefix -> loader(rest, **kwargs) -> Policy, for ``load_policy("prefix:rest")``. The training
#: code registers "sb3" here (a saved Stable-Baselines3 model as a Policy).
POLICY_LOADERS: dict[str, Callable[..., Policy]] = {}


def register_loader(prefix: str, loader: Callable[..., Policy]) -> None:
    """Register ``loader(rest, **kwargs) -> Policy`` for specs "prefix:rest"."""
    if not prefix or ":" in prefix or "+" in prefix:
        raise ValueError(f"prefix = {prefix!r} is invalid: a non-empty name without ':' or '+'")
    POLICY_LOADERS[prefix] = loader


def load_policy(spec: str, **kwargs: Any) -> Policy:
    """``make(spec)`` for names and chains, a registered loader for "prefix:rest"."""
    if ":" in spec:
        prefix, rest = spec.split(":", 1)
        if prefix not in POLICY_LOADERS and prefix.isidentifier():
            # Convention: agents/<prefix>_policy.py registers its loader on import (sb3).
            import importlib

            try:
                importlib.import_module(f"agents.{prefix}_policy")
            except ModuleNotFoundError as e:
                if e.name != f"agents.{prefix}_policy":
                    raise
        if prefix not in POLICY_LOADERS:
            raise ValueError(f"policy {spec!r}: no loader for prefix {prefix!r}; registered: "
                             f"{sorted(POLICY_LOADERS)} (agents.register_loader adds one)")
        return POLICY_LOADERS[prefix](rest, **kwargs)
    return make(spec, **kwargs)


def describe(name: str) -> str:
    """First line of a policy's docstring."""
    p = make(name)
    doc = (type(p).__doc__ or "").strip().splitlines()
    return doc[0] if doc else name
