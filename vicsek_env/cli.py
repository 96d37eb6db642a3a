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

Errors of the user (never a traceback). A value tyro cannot parse (``--n x``, ``--system
III``, an unknown flag) is one line on stderr, ``PROG: --FLAG 'VALUE' is invalid: ...``, and
exit 2, from ``parse`` itself. The *validation hook*: a config dataclass may define
``validate(self)``, which raises ``ValueError`` (or ``UsageError``) for what one field alone
cannot say: a flag that does not apply to the others (``--sigma`` with ``--noise uniform``),
sizes against the memory the run would allocate (``check_memory``), output paths that cannot
be written (``check_output_file``, ``check_output_dir``). ``main`` calls it after parsing and
before ``run`` (scripts get the same with ``parse(..., validate=True)``); its message becomes
the one line ``vicsek NAME: MESSAGE`` and the exit code 2, so that nothing runs, allocates or
writes before every argument and output path is known good. Inside ``run``, a ``ValueError``
still becomes one line and exit 2, an ``OSError`` one line and exit 1; ``VICSEK_TRACEBACK=1``
shows the traceback instead.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import os
import sys
import tempfile
import textwrap
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, NoReturn, TypeVar

__all__ = ["Command", "parse", "field_docs", "main", "GROUP", "UsageError", "fail",
           "validate_config", "check_output_file", "check_output_dir", "check_memory",
           "available_memory", "format_bytes", "flag"]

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


class UsageError(ValueError):
    """A user error of a command line: reported as one line on stderr, exit code 2."""


def flag(name: str) -> str:
    """The command-line spelling of a config field: ``record_stride`` -> ``--record-stride``."""
    return "--" + name.replace("_", "-")


def fail(prog: str | None, message: str, code: int = 2) -> NoReturn:
    """Print ``PROG: MESSAGE`` as one line on stderr and exit with ``code``."""
    line = " ".join(str(message).split())
    print(f"{prog}: {line}" if prog else line, file=sys.stderr)
    raise SystemExit(code)


def _values_of(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The tokens given after the last of the flags ``names`` in ``argv`` (for messages)."""
    found = None
    for i, a in enumerate(argv):
        name, eq, value = a.partition("=")
        if name in names:
            if eq:
                found = [value]
            else:
                vals = []
                for b in argv[i + 1:]:
                    if b.startswith("--"):
                        break
                    vals.append(b)
                found = vals
    return None if found is None else " ".join(found)


def _one_line(event: Any, argv: Sequence[str], config_cls: type) -> str:
    """One line for a tyro parse-error event: the flag, the value, what is allowed."""
    kind = type(event).__name__
    arg = getattr(event, "argument", None)
    names = tuple(getattr(getattr(arg, "lowered", None), "name_or_flags", ()) or ())
    shown = "/".join(names) or "an argument"
    metavar = getattr(getattr(arg, "lowered", None), "metavar", None)
    if kind == "InvalidChoice":
        return (f"{shown} {event.value!r} is invalid: choose from "
                f"{', '.join(map(str, event.choices))}")
    if kind == "BadValue":
        if getattr(event, "reason", "") == "fixed":
            return f"{shown} takes no value, got {event.offending_value!r}"
        return f"{shown} needs a value ({metavar or 'see --help'})"
    if kind == "InstantiationFailure":
        value = _values_of(argv, names)
        why = " ".join(str(event.message).split("\n\n")[0].split())
        allowed = f"expected {metavar}" if metavar else "see --help"
        if value is None:
            return f"{shown} is invalid: {why}"
        return f"{shown} {value!r} is invalid: {allowed} ({why})"
    if kind == "UnrecognizedArgs":
        flags = [flag(f.name) for f in dataclasses.fields(config_cls)] \
            if dataclasses.is_dataclass(config_cls) else []
        tokens = list(event.tokens)
        hint = ""
        close = difflib.get_close_matches(tokens[0].partition("=")[0], flags, n=1)
        if close:
            hint = f"; did you mean {close[0]}?"
        elif tokens[0].startswith("--") and flags:
            hint = "; the options are listed by --help"
        else:
            hint = " (a value without a flag, or more values than the flag takes)"
        word = "argument" if len(tokens) == 1 else "arguments"
        return f"unrecognized {word} {' '.join(map(repr, tokens))}{hint}"
    if kind in ("MissingArgs", "MissingMutexGroup"):
        missing = [getattr(a, "arg", a) for a in getattr(event, "missing_arguments", [])]
        shown = ", ".join("/".join(getattr(getattr(m, "lowered", None), "name_or_flags", ())
                                   or ("?",)) for m in missing)
        return f"missing required argument(s) {shown}"
    return f"invalid arguments ({kind}): see --help"


class _ParseFailure(Exception):
    pass


def validate_config(config: Any) -> Any:
    """Call ``config.validate()`` when the config defines it (the validation hook, see the
    module docstring); its ``ValueError`` propagates. Returns ``config``."""
    check = getattr(config, "validate", None)
    if callable(check):
        check()
    return config


def parse(config_cls: type[T], argv: Sequence[str] | None = None, prog: str | None = None,
          description: str | None = None, validate: bool = False) -> T:
    """An instance of the dataclass ``config_cls`` from the command line ``argv`` (default
    ``sys.argv[1:]``). ``--help`` prints the fields' docstrings and defaults and exits 0; a
    bad value prints one line on stderr (the flag, the value, what is allowed) and exits 2.
    A bool field also takes ``--flag true|false``. With ``validate=True`` the config's
    ``validate()`` runs too, and its ``ValueError`` is the same one line and exit 2."""
    import tyro  # lazily: `import vicsek_env` and the core stay light

    argv = list(sys.argv[1:] if argv is None else argv)
    prog_name = prog or Path(sys.argv[0]).name
    args = _legacy_bool_values(config_cls, argv)

    try:
        from tyro import _errors as tyro_errors  # private but pinned-API hook (tyro >= 1.0)
        hooks = tyro_errors.on_parse_error
    except (ImportError, AttributeError):  # pragma: no cover - another tyro: its own panel
        hooks = None

    def hook(event: Any) -> None:
        raise _ParseFailure(_one_line(event, args, config_cls))

    try:
        if hooks is None:  # pragma: no cover
            config = tyro.cli(config_cls, args=args, prog=prog, description=description or "",
                              registry=_registry())
        else:
            with hooks(hook):
                config = tyro.cli(config_cls, args=args, prog=prog,
                                  description=description or "", registry=_registry())
    except _ParseFailure as exc:
        fail(prog_name, f"{exc} (see {prog_name} --help)")
    if validate:
        try:
            validate_config(config)
        except ValueError as exc:
            fail(prog_name, str(exc))
    return config


# ---- checks shared by the commands' validate() --------------------------------------------

def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_dir(name: str, value: Any, directory: Path) -> None:
    """Raise UsageError unless a file can be created in the existing ``directory``."""
    try:
        with tempfile.TemporaryFile(dir=directory, prefix=".vicsek-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"{name} {str(value)!r} is invalid: cannot write in {str(directory)!r} "
                         f"({exc.strerror or exc}); give a writable path") from None


def check_output_file(name: str, path: str | os.PathLike) -> Path:
    """Refuse (UsageError naming the flag ``name`` and the value) an output file path that
    cannot be written: an empty path, a directory, a path under a regular file, or a
    directory where no file can be created. Creates nothing."""
    if str(path) == "":
        raise UsageError(f"{name} '' is invalid: must be a file path")
    p = Path(path)
    if p.is_dir() or str(path).endswith(("/", os.sep)):  # Path drops a trailing slash
        raise UsageError(f"{name} {str(path)!r} is invalid: it is a directory; give a file path")
    base = _nearest_existing(p.parent if p.parent != Path("") else Path("."))
    if not base.is_dir():
        raise UsageError(f"{name} {str(path)!r} is invalid: {str(base)!r} is a file, not a "
                         "directory")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{name} {str(path)!r} is invalid: the file exists and is not writable")
    _probe_dir(name, path, base)
    return p


def check_output_dir(name: str, path: str | os.PathLike) -> Path:
    """Refuse (UsageError) an output directory that is a file, lies under a file, or where no
    file can be created. Creates nothing."""
    if str(path) == "":
        raise UsageError(f"{name} '' is invalid: must be a directory path")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{name} {str(path)!r} is invalid: it is a file, not a directory")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise UsageError(f"{name} {str(path)!r} is invalid: {str(base)!r} is a file, not a "
                         "directory")
    _probe_dir(name, path, base)
    return p


def check_torch_device(name: str, value: str, *, need_cuda: bool = False,
                       missing: str = "pip install -e '.[train]'",
                       examples: str = "cpu, cuda, cuda:0", fallback: str = "") -> None:
    """Refuse (UsageError naming the flag ``name``) a ``value`` that torch (imported here)
    does not parse as a device; a CUDA index must name a device of this machine, and with
    ``need_cuda`` a CUDA device must exist. ``missing``: how to install torch; ``examples``
    and ``fallback`` finish the messages (e.g. ", auto" devices, "or --skip-torchrl")."""
    try:
        import torch
    except ImportError:
        raise UsageError(f"{name} {value!r} cannot be used: torch is not installed "
                         f"({missing})") from None
    try:
        dev = torch.device(value)
    except (RuntimeError, TypeError, ValueError) as exc:
        why = " ".join(str(exc).split())
        raise UsageError(f"{name} {value!r} is invalid: not a torch device ({why}); e.g. "
                         f"{examples}") from None
    if dev.type == "cuda" and (need_cuda or dev.index is not None):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if need_cuda and count == 0:
            raise UsageError(f"{name} {value!r} is invalid: CUDA is not available on this "
                             f"machine; use cpu{fallback}")
        if dev.index is not None and dev.index >= count:
            raise UsageError(
                f"{name} {value!r} is invalid: "
                + (f"this machine has {count} CUDA device(s), cuda:0 .. cuda:{count - 1}"
                   if count else f"CUDA is not available on this machine; use cpu{fallback}"))


def new_run_dir(runs_dir: str | os.PathLike, env_id: str, exp_name: str, seed: int,
                stamp: str | None = None) -> Path:
    """A new, empty run folder ``runs_dir/{env}__{exp}__{seed}__{time}`` (CleanRL's name,
    ``time`` in whole seconds unless ``stamp`` is given), created here and never reused: a
    second run started in the same second gets ``..._2``, ``..._3`` (it had shared the first
    one's folder and overwritten its model)."""
    base = f"{env_id.replace('/', '_')}__{exp_name}__{seed}__{stamp or int(time.time())}"
    root = Path(runs_dir)
    root.mkdir(parents=True, exist_ok=True)
    for k in range(1, 10_000):
        run_dir = root / (base if k == 1 else f"{base}_{k}")
        try:
            run_dir.mkdir()
        except FileExistsError:
            continue
        return run_dir
    raise OSError(f"no free run folder name for {str(root / base)!r}")


def available_memory() -> int | None:
    """Bytes of memory available now (MemAvailable, else the physical memory); None unknown.
    ``VICSEK_MEMORY_LIMIT`` (bytes) overrides it (tests, shared machines)."""
    env = os.environ.get("VICSEK_MEMORY_LIMIT")
    if env:
        try:
            return int(float(env))
        except ValueError:
            pass
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return None


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def check_memory(what: str, parts: dict[str, float], hint: str = "",
                 fraction: float = 0.9) -> float:
    """Refuse (UsageError) a run whose estimated allocation ``sum(parts)`` (bytes, by what
    they hold) exceeds ``fraction`` of the available memory; the message has the estimate.
    Returns the estimate."""
    total = float(sum(parts.values()))
    avail = available_memory()
    if avail is not None and total > fraction * avail:
        detail = ", ".join(f"{k} {format_bytes(v)}" for k, v in parts.items() if v)
        raise UsageError(f"{what}: the run would allocate about {format_bytes(total)} "
                         f"({detail}) but {format_bytes(avail)} of memory is available"
                         + (f"; {hint}" if hint else ""))
    return total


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
    print("usage: vicsek [-h] [-V] COMMAND ...\n\n" + DESCRIPTION + "\n\ncommands:", file=file)
    for name, cmd in zip(eps, cmds):
        print(f"  {name:<{width}}  {cmd.help}", file=file)
    print("\n`vicsek COMMAND --help` lists the options of a command; `vicsek --version` the "
          "version.", file=file)


def _version() -> str:
    from vicsek_env import __version__

    return __version__


def _run(name: str, cmd: Command, config: Any) -> int:
    """``cmd.run(config)``: a ValueError is one line and exit 2, an OSError one line and exit
    1 (``VICSEK_TRACEBACK=1``: the traceback)."""
    prog = f"vicsek {name}"
    if os.environ.get("VICSEK_TRACEBACK"):
        return int(cmd.run(config) or 0)
    try:
        return int(cmd.run(config) or 0)
    except ValueError as exc:
        fail(prog, str(exc), 2)
    except OSError as exc:
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        fail(prog, f"{exc.strerror or exc}{where}", 1)
    except MemoryError:
        fail(prog, "out of memory: lower the sizes of the run", 1)
    except KeyboardInterrupt:
        fail(prog, "interrupted", 130)


def main(argv: Sequence[str] | None = None) -> int:
    """``vicsek COMMAND [OPTIONS]``; ``vicsek`` alone prints the commands and returns 2;
    ``vicsek --version`` prints the version. The config is parsed, validated (its
    ``validate()``, see the module docstring) and only then run."""
    argv = list(sys.argv[1:] if argv is None else argv)
    eps = _commands()
    if not argv:
        _print_help(eps)
        return 2
    if argv[0] in ("-h", "--help"):
        _print_help(eps)
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"vicsek {_version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in eps:
        close = difflib.get_close_matches(name, list(eps), n=1)
        print(f"vicsek: unknown command {name!r}: choose from {', '.join(eps)}"
              + (f" (did you mean {close[0]}?)" if close else ""), file=sys.stderr)
        return 2
    cmd = _load(eps[name])
    if isinstance(cmd, _Unavailable):
        sys.exit(f"vicsek: {cmd.error}")
    config = parse(cmd.config, rest, prog=f"vicsek {name}",
                   description=cmd.description or cmd.help, validate=True)
    return _run(name, cmd, config)


if __name__ == "__main__":
    # `python -m vicsek_env.cli`: run the imported module's main, so that the commands'
    # `Command` (from vicsek_env.cli) is the class main checks against, not __main__'s copy.
    from vicsek_env.cli import main as _main

    sys.exit(_main())
