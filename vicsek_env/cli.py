"""The ``vicsek`` command. Subcommands come from the ``vicsek.commands`` entry points, each a
function ``register_cli(subparsers)`` that adds its parser and sets ``func``."""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vicsek", description="The Vicsek model as a simulator, a control problem and an env."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for ep in sorted(entry_points(group="vicsek.commands"), key=lambda e: e.name):
        try:
            register = ep.load()
        except ImportError as exc:  # a command whose optional dependency is missing
            p = sub.add_parser(ep.name, help=f"(unavailable: {exc})")
            p.set_defaults(func=lambda args, exc=exc: sys.exit(f"vicsek: {exc}"))
            continue
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
