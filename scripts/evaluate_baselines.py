"""Evaluate the paper's controllers (and learned policies) on registered env ids: the same as
``vicsek evaluate``, as a CleanRL-style script: its arguments are ``vicsek evaluate``'s own
dataclass (``agents.evaluate.EvaluateConfig``), so the flags, defaults and docs are one.

    python scripts/evaluate_baselines.py                       # the default run (< 2 min)
    python scripts/evaluate_baselines.py --policy lem3 --policy zero --env vicsek/disorder-v1 --seeds 5
    python scripts/evaluate_baselines.py --policy sb3:runs/<run>/model.zip --env vicsek/order-II-v0
    python scripts/evaluate_baselines.py --help                # every argument, with its doc

Writes ``evaluation.csv``, ``episodes.csv``, one ``<env>.png`` per env id (the task's quantity
and phi(t), every policy), ``summary.png`` and ``episode.gif`` (the first evaluated pair) into
``--out`` and prints the table and the paths (see ``agents.evaluate`` for the columns).

As ``vicsek evaluate``: every argument is validated (``EvaluateConfig.validate``) before any
episode runs (a bad one: one line on stderr, exit 2); exit 1, with one line per cause, when
some pair could not run or nothing ran.
"""

from __future__ import annotations

import sys

from agents.evaluate import EvaluateConfig, evaluate_config
from vicsek_env.cli import parse

Args = EvaluateConfig
PROG = "evaluate_baselines.py"


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: one ``--field-name`` per field, help = its docstring;
    validated as ``vicsek evaluate`` does (a bad value: one line on stderr, exit 2)."""
    return parse(Args, argv, prog=PROG, description=(__doc__ or "").split("\n\n")[0],
                 validate=True)


def run(args: Args) -> dict:
    return evaluate_config(args)


def main(argv: list[str] | None = None) -> int:
    """Parse, validate, evaluate; the exit code of ``vicsek evaluate`` (``agents.evaluate.run``):
    0 when every pair ran, 1 (one line per cause on stderr) otherwise."""
    args = parse_args(argv)
    result = run(args)
    for spec, env_id, why in result["skipped"]:
        print(f"{PROG}: {spec} on {env_id} did not run: {' '.join(why.split())}",
              file=sys.stderr)
    if not result["episodes"]:
        print(f"{PROG}: nothing ran, no file was written", file=sys.stderr)
        return 1
    return 1 if result["skipped"] else 0


if __name__ == "__main__":
    sys.exit(main())
