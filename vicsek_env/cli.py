"""The ``vicsek`` command, and the one builder of every command line of the project.

Configuration lives in dataclasses (CleanRL style): each field is ``name: type = default``
with its help as the string literal under it. ``parse(config_cls, argv, prog, description)``
turns such a dataclass into a command line with tyro (``--field-name VALUE``; bools as
``--flag/--no-flag``; ``X | None`` takes ``None``; ``tuple[int, ...]`` takes one or more
values; ``Literal[...]`` gives the choices). The defaults and the help of the command line
are the dataclass's own: nothing is written twice. The subcommands of ``vicsek`` and the
scripts under ``scripts/`` all parse through it.

Subcommands come from the ``vicsek.commands`` entry points (so that ``vicsek_env`` never
imports ``agents``), each a ``Command``: its name, its config dataclass, ``run(config) -> int``
and a one-line help. A command whose optional dependency is missing is still listed, with
its import error.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import sys
import textwrap
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, TypeVar

__all__ = ["Command", "parse", "field_docs", "main", "GROUP"]

GROUP = "vicsek.commands"
DESCRIPTION = "The Vicsek model as a simulator, a control problem and an env."
T = TypeVar("T")

_TRUE = ("1", "true", "yes", "y", "on")
_FALSE = ("0", "false", "no", "n", "off")


@dataclass(frozen=True)
class Command:
    """A subcommand of ``vicsek``: ``vicsek NAME ...`` parses ``config`` and calls ``run``."""

    name: str
    config: type
    run: Callable[[Any], int | None]
    help: str
    description: str | None = None  # the --help text above the options (default: help)


def field_docs(cls: type) -> dict[str, str]:
    """The string literal written under each field of the dataclass ``cls`` (and of its
    dataclass bases), by field name, whitespace collapsed."""
    docs: dict[str, str] = {}
    for klass in reversed([k for k in cls.__mro__ if dataclasses.is_dataclass(k)]):
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, nxt in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _bool_flags(config_cls: type) -> set[str]:
    hints = typing.get_type_hints(config_cls)
    return {"--" + f.name.replace("_", "-") for f in dataclasses.fields(config_cls)
            if hints.get(f.name) is bool}


def _legacy_bool_values(config_cls: type, argv: Sequence[str]) -> list[str]:
    """``--flag true|false`` (the scripts' former spelling) as tyro's ``--flag``/``--no-flag``."""
    flags = _bool_flags(config_cls)
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            out.extend(argv[i:])
            break
        name, eq, value = a.partition("=")
        if name.replace("_", "-") in flags:
            name = name.replace("_", "-")
            if not eq and i + 1 < len(argv) and argv[i + 1].lower() in _TRUE + _FALSE:
                value, eq = argv[i + 1], "="
                i += 1
            if eq and value.lower() in _TRUE + _FALSE:
                a = name if value.lower() in _TRUE else "--no-" + name[2:]
        out.append(a)
        i += 1
    return out


def _registry():
    """tyro's rules, except that ``None`` is read case-insensitively (``--eta none``)."""
    from tyro.constructors import ConstructorRegistry, PrimitiveConstructorSpec

    registry = ConstructorRegistry()

    def none_from(args: list[str]) -> None:
        if args[0].lower() != "none":
            raise ValueError(f"{args[0]!r} is not None")

    @registry.primitive_rule
    def none_rule(info):
        if info.type is not type(None):
            return None
        return PrimitiveConstructorSpec(nargs=1, metavar="{None}", instance_from_str=none_from,
                                        is_instance=lambda x: x is None,
                                        str_from_instance=lambda x: ["None"])

    return registry


def parse(config_cls: type[T], argv: Sequence[str] | None = None, prog: str | None = None,
          description: str | None = None) -> T:
    """An instance of the dataclass ``config_cls`` from the command line ``argv`` (default
    ``sys.argv[1:]``). ``--help`` prints the fields' docstrings and defaults and exits 0; a
    bad value prints the error and exits 2. A bool field also takes ``--flag true|false``."""
    import tyro  # lazily: `import vicsek_env` and the core stay light

    argv = list(sys.argv[1:] if argv is None else argv)
    return tyro.cli(config_cls, args=_legacy_bool_values(config_cls, argv), prog=prog,
                    description=description or "", registry=_registry())


# ---- the `vicsek` command ------------------------------------------------------------------

@dataclass(frozen=True)
class _Unavailable:
    """A command whose entry point failed to import (an optional dependency is missing)."""

    name: str
    error: str

    @property
    def help(self) -> str:
        return f"(unavailable: {self.error})"


def _load(ep) -> Command | _Unavailable:
    try:
        obj = ep.load()
    except ImportError as exc:  # a command whose optional dependency is missing
        return _Unavailable(ep.name, str(exc))
    except AttributeError as exc:  # stale entry-point metadata: reinstall the package
        return _Unavailable(ep.name, f"{exc} (reinstall: pip install -e .)")
    if not isinstance(obj, Command):
        return _Unavailable(ep.name, f"entry point {ep.value} is not a vicsek_env.cli.Command")
    return obj


def _commands() -> dict[str, Any]:
    return {ep.name: ep for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name)}


def _print_help(eps: dict[str, Any], file=None) -> None:
    file = file or sys.stdout
    cmds = [_load(ep) for ep in eps.values()]
    width = max([len(name) for name in eps] + [8])
    print("usage: vicsek [-h] COMMAND ...\n\n" + DESCRIPTION + "\n\ncommands:", file=file)
    for name, cmd in zip(eps, cmds):
        print(f"  {name:<{width}}  {cmd.help}", file=file)
    print("\n`vicsek COMMAND --help` lists the options of a command.", file=file)


def main(argv: Sequence[str] | None = None) -> int:
    """``vicsek COMMAND [OPTIONS]``; ``vicsek`` alone prints the commands and returns 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    eps = _commands()
    if not argv:
        _print_help(eps)
        return 2
    if argv[0] in ("-h", "--help"):
        _print_help(eps)
        return 0
    name, rest = argv[0], argv[1:]
    if name not in eps:
        print(f"vicsek: unknown command {name!r}: choose from {', '.join(eps)}",
              file=sys.stderr)
        _print_help(eps, sys.stderr)
        return 2
    cmd = _load(eps[name])
    if isinstance(cmd, _Unavailable):
        sys.exit(f"vicsek: {cmd.error}")
    config = parse(cmd.config, rest, prog=f"vicsek {name}",
                   description=cmd.description or cmd.help)
    return int(cmd.run(config) or 0)


if __name__ == "__main__":
    # `python -m vicsek_env.cli`: run the imported module's main, so that the commands'
    # `Command` (from vicsek_env.cli) is the class main checks against, not __main__'s copy.
    from vicsek_env.cli import main as _main

    sys.exit(_main())
