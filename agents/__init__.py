"""Baseline policies: the paper's constructive controllers, each proven in code (tests).

    import agents
    agents.available()                         # the names
    pol = agents.make("lem3", eps=0.1)         # a fresh policy
    pol.reset(params, state); u, delta = pol.act(state, aligned, t)
    pol.bound(params)                          # the lemma's time bound

``make("a+b")`` chains policies (``Sequence``: a for its time bound, then b; keyword arguments
go to the last one), e.g. ``"order+lem3"`` to start lem3 from any state. ``load_policy(spec)``
(and ``make``) also understand ``"prefix:rest"`` specs through ``POLICY_LOADERS``, the hook for
learned policies: ``register_loader("sb3", fn, meta=..., check=...)`` with
``fn(rest: str, **kwargs) -> Policy``; an unregistered prefix p is looked up by importing its
module once: ``LOADER_MODULES[p]`` ("zoo": ``agents.zoo``) or ``agents.<p>_policy`` (which is
how ``agents.sb3_policy`` registers "sb3:PATH" and ``agents.rllib_policy`` "rllib:DIR").

A loader may also register ``meta(rest) -> dict | None``: the policy's training metadata (its
sidecar: env id, overrides, params, config) read without unpickling anything, None when it has
none (``policy_meta``); and ``check(rest, env_given: bool) -> None``: a ValueError when the
spec cannot be evaluated, again without unpickling (``check_policy``; default: build it).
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

__all__ = ["make", "available", "target_kwargs", "Policy", "Sequence", "POLICY_LOADERS",
           "POLICY_META", "POLICY_CHECKS", "LOADER_MODULES", "register_loader", "load_policy",
           "policy_meta", "check_policy", "describe"]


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
#: prefix -> meta(rest) -> dict | None: the training metadata (sidecar), no unpickling.
POLICY_META: dict[str, Callable[[str], dict | None]] = {}
#: prefix -> check(rest, env_given) -> None (ValueError when unusable), no unpickling.
POLICY_CHECKS: dict[str, Callable[[str, bool], None]] = {}
#: The module that registers a prefix, where it is not ``agents.<prefix>_policy``.
LOADER_MODULES: dict[str, str] = {"zoo": "agents.zoo"}


def register_loader(prefix: str, loader: Callable[..., Policy],
                    meta: Callable[[str], dict | None] | None = None,
                    check: Callable[[str, bool], None] | None = None) -> None:
    """Register ``loader(rest, **kwargs) -> Policy`` for specs "prefix:rest" (and optionally
    its ``meta`` and ``check``, see the module docstring)."""
    if not prefix or ":" in prefix or "+" in prefix:
        raise ValueError(f"prefix = {prefix!r} is invalid: a non-empty name without ':' or '+'")
    POLICY_LOADERS[prefix] = loader
    for table, fn in ((POLICY_META, meta), (POLICY_CHECKS, check)):
        if fn is None:
            table.pop(prefix, None)
        else:
            table[prefix] = fn


def _prefix(spec: str) -> tuple[str, str]:
    """("prefix", "rest") of "prefix:rest", its loader module imported once; ValueError when
    no loader is registered for the prefix."""
    prefix, rest = spec.split(":", 1)
    if prefix not in POLICY_LOADERS and prefix.isidentifier():
        # Convention: agents/<prefix>_policy.py (or LOADER_MODULES) registers it on import.
        import importlib

        module = LOADER_MODULES.get(prefix, f"agents.{prefix}_policy")
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
    if prefix not in POLICY_LOADERS:
        raise ValueError(f"policy {spec!r}: no loader for prefix {prefix!r}; registered: "
                         f"{sorted(POLICY_LOADERS)} (agents.register_loader adds one)")
    return prefix, rest


def load_policy(spec: str, **kwargs: Any) -> Policy:
    """``make(spec)`` for names and chains, a registered loader for "prefix:rest"."""
    if ":" in spec:
        prefix, rest = _prefix(spec)
        return POLICY_LOADERS[prefix](rest, **kwargs)
    return make(spec, **kwargs)


def policy_meta(spec: str) -> dict | None:
    """The training metadata of a learned spec ("prefix:rest" whose loader registered
    ``meta``): its sidecar as a dict (env_id, overrides, params, config, ...), read without
    unpickling; None for names, chains, loaders without metadata and models without one."""
    if ":" not in spec:
        return None
    prefix, rest = _prefix(spec)
    fn = POLICY_META.get(prefix)
    return fn(rest) if fn is not None else None


def check_policy(spec: str, env_given: bool = True) -> None:
    """ValueError when ``spec`` cannot be evaluated: the loader's ``check`` (no unpickling;
    ``env_given``: an env id is given, so a model without a sidecar is usable), else by
    building it."""
    if ":" in spec:
        prefix, rest = _prefix(spec)
        fn = POLICY_CHECKS.get(prefix)
        if fn is not None:
            fn(rest, env_given)
            return
    load_policy(spec)


def target_kwargs(name: str, config: Any) -> dict[str, Any]:
    """The env's own target parameters for the policies that take them: eps for the disorder
    task's controllers, alpha for the order task's (``config``: a resolved ``ControlConfig``);
    ``{}`` for learned specs and the rest. ``vicsek evaluate`` and ``agents.residual`` make
    a task's controllers with them."""
    import inspect

    from vicsek_env.tasks import TASKS

    if ":" in name:
        return {}
    last = name.split("+")[-1]
    try:
        pol = make(last)
    except ValueError:
        return {}
    task_of = {b: t.name for t in TASKS.values() for b in t.baselines}
    cls = getattr(pol, "open_cls", type(pol))  # the aliases disorder, spread, disconnect
    sig = inspect.signature(cls.__init__).parameters
    kw: dict[str, Any] = {}
    if "eps" in sig and task_of.get(last) == "disorder":
        kw["eps"] = config.eps
    if "alpha" in sig and task_of.get(last) == "order":
        kw["alpha"] = config.alpha
    return kw


def describe(name: str) -> str:
    """First line of a policy's docstring."""
    p = make(name)
    doc = (type(p).__doc__ or "").strip().splitlines()
    return doc[0] if doc else name
