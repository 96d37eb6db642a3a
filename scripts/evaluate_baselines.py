"""Evaluate the paper's controllers (and learned policies) on registered env ids: the same as
``vicsek evaluate``, as a CleanRL-style script (one dataclass of arguments, one run).

    python scripts/evaluate_baselines.py                       # the default run (< 2 min)
    python scripts/evaluate_baselines.py --policies lem3,zero --envs vicsek/disorder-v0 --seeds 5
    python scripts/evaluate_baselines.py --policies sb3:runs/<run>/model.zip --envs vicsek/order-II-v0
    python scripts/evaluate_baselines.py --help                # every argument, with its doc

Writes ``evaluation.csv``, ``episodes.csv``, one ``<policy>.png`` (phi(t), d_theta(t)) per
policy and ``episode.gif`` into ``--out`` and prints the table and the paths (see
``agents.evaluate`` for the columns).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from typing import Literal

from agents.evaluate import DEFAULT_ENVS, DEFAULT_POLICIES, UNCERTAINTY_CHOICES
from vicsek_env.cli import parse

#: The choices of --uncertainty: the one vocabulary of the engine (as in `vicsek evaluate`).
Uncertainty = Literal[tuple(UNCERTAINTY_CHOICES)]  # type: ignore[valid-type]


@dataclass
class Args:
    policies: str = ",".join(DEFAULT_POLICIES)
    """comma-separated policies: agents.make names, chains 'a+b', or 'prefix:PATH' (sb3:PATH)"""
    envs: str = ",".join(DEFAULT_ENVS)
    """comma-separated registered env ids (`vicsek envs` lists them)"""
    seeds: int = 3
    """episodes per (policy, env) pair, seeds 0..seeds-1"""
    out: str = "runs/evaluate"
    """output directory"""
    overrides: str = "{}"
    """env overrides as a Python/JSON dict, e.g. '{"n": 20, "eta": 0.4}'"""
    max_steps: int = 5000
    """cap on the episode length of a lemma policy (its time bound otherwise)"""
    uncertainty: Uncertainty = "uniform"
    """the env's uncertainty b (adversary: each step the sign against the policy's goal)"""
    pairing: Literal["task", "all"] = "task"
    """task: each task policy on the ids of its task, the others on all; all: every pair"""
    gif: str = "lem3@vicsek/disorder-v0"
    """POLICY@ENV of the episode saved as episode.gif ('' for none)"""
    plots: bool = True
    """write the phi(t) / d_theta(t) PNG of each policy"""


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: one ``--field-name`` per field, help = its docstring."""
    return parse(Args, argv, prog="evaluate_baselines.py",
                 description=(__doc__ or "").split("\n\n")[0])


def run(args: Args) -> dict:
    import json

    from agents.evaluate import main

    try:
        overrides = json.loads(args.overrides) if args.overrides else {}
    except json.JSONDecodeError:
        overrides = ast.literal_eval(args.overrides)
    if not isinstance(overrides, dict):
        raise ValueError(f"--overrides {args.overrides!r} is invalid: must be a dict")
    return main([s for s in args.policies.split(",") if s],
                [s for s in args.envs.split(",") if s], args.seeds, args.out, overrides,
                args.max_steps, args.uncertainty, args.pairing, args.gif or None, args.plots)


if __name__ == "__main__":
    run(parse_args())
