"""Command-line options from a CleanRL-style argument dataclass, shared by the scripts.

Each field becomes ``--field-name``; its help is the string literal written under the field
(its docstring). Types are read from the annotation: ``int``, ``float``, ``str``, ``bool``
(``--flag``, ``--flag true|false`` or ``--no-flag``), ``X | None`` (``none`` gives None) and
``tuple[int, ...]`` / ``tuple[float, ...]`` (one or more values).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
from typing import Any

__all__ = ["field_docs", "parse_bool", "build_parser", "parse_args"]

_SCALARS = {"int": int, "float": float, "str": str}


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each field of a dataclass, by field name."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def parse_bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "y", "on"):
        return True
    if s.lower() in ("0", "false", "no", "n", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{s!r} is not a bool (true/false)")


def _annotation(f: dataclasses.Field) -> str:
    return f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))


def _scalar(name: str, optional: bool):
    kind = _SCALARS.get(name)
    if kind is None:
        raise TypeError(f"unsupported argument type {name!r}")

    def cast(s: str):
        if optional and s.lower() == "none":
            return None
        return kind(s)

    cast.__name__ = name  # argparse names the type in its error messages
    return cast


def build_parser(cls: type, description: str = "",
                 choices: dict[str, list[Any]] | None = None) -> argparse.ArgumentParser:
    docs = field_docs(cls)
    choices = choices or {}
    p = argparse.ArgumentParser(description=description,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else None
        kw: dict[str, Any] = {"dest": f.name, "default": default,
                              "help": docs.get(f.name, "").replace("%", "%%")}
        if f.name in choices:
            kw["choices"] = choices[f.name]
        ann = _annotation(f).replace(" ", "")
        if ann == "bool":
            p.add_argument(flag, type=parse_bool, nargs="?", const=True, **kw)
            p.add_argument("--no-" + f.name.replace("_", "-"), dest=f.name,
                           action="store_false", help=argparse.SUPPRESS)
        elif ann.startswith("tuple[") and ann.endswith(",...]"):
            kw["default"] = list(default)
            p.add_argument(flag, nargs="+", type=_scalar(ann[6:-5], False), **kw)
        else:
            optional = "|None" in ann or "None|" in ann
            base = ann.replace("|None", "").replace("None|", "")
            p.add_argument(flag, type=_scalar(base, optional), **kw)
    return p


def parse_args(cls: type, argv: list[str] | None = None, description: str = "",
               choices: dict[str, list[Any]] | None = None):
    """An instance of the dataclass ``cls`` from the command line (tuples stay tuples)."""
    ns = vars(build_parser(cls, description, choices).parse_args(argv))
    for f in dataclasses.fields(cls):
        if isinstance(ns[f.name], list):
            ns[f.name] = tuple(ns[f.name])
    return cls(**ns)
