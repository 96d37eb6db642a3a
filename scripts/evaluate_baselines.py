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
"""

from __future__ import annotations

from agents.evaluate import EvaluateConfig, evaluate_config
from vicsek_env.cli import parse

Args = EvaluateConfig


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: one ``--field-name`` per field, help = its docstring."""
    return parse(Args, argv, prog="evaluate_baselines.py",
                 description=(__doc__ or "").split("\n\n")[0])


def run(args: Args) -> dict:
    return evaluate_config(args)


if __name__ == "__main__":
    run(parse_args())
