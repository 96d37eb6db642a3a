"""Reproduce the paper's Section `sim` (Figs 1-4) and check its four claims.

CleanRL-style: every option is a field of ``Args`` with its docstring, parsed from the command
line (``--full``, ``--fig4-noise std``, ...). It calls the same code as ``vicsek reproduce``
(``vicsek_env.reproduce.reproduce``), so both give the same numbers for the same options.

    python scripts/reproduce_paper.py            # 10^5 steps per run, < 20 s on 2 cores
    python scripts/reproduce_paper.py --full     # the paper's 10^6 steps, < 2 min
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import sys
from dataclasses import MISSING, dataclass, fields

from vicsek_env.reproduce import ReproduceOptions, main_options


@dataclass
class Args:
    full: bool = False
    """run the paper's 10^6 steps per setting instead of the fast default of 10^5"""
    steps: int | None = None
    """steps per run; overrides --full when given"""
    seed: int = 0
    """base seed: run i (in figure order) uses seed 1000 * seed + i (recorded in the outputs)"""
    jobs: int | None = None
    """worker processes running the settings in parallel (default: all cores)"""
    out_dir: str = "runs/reproduce"
    """where fig1-4.png, survival.png, summary.csv, claims.json, run_info.json go"""
    fig4_n: int = 40
    """number of agents of Fig 4, which the paper does not state"""
    fig4_noise: str = "variance"
    """read Fig 4's delta = 0.06, 0.12, 0.18 as the Gaussian 'variance' (the caption) or 'std'"""
    figures: tuple[int, ...] = (1, 2, 3, 4)
    """which figures to run"""
    eps: float = 0.1
    """switching thresholds of Theorem result_1: phi >= 1 - eps (order), phi <= eps (disorder)"""
    ordered: float = 0.9
    """claim (a): a sample with phi >= this is an ordered moment"""
    disordered: float = 0.5
    """claim (a): a sample with phi < this is a disordered moment"""
    min_moments: int = 1
    """claim (a): ordered and disordered samples needed in every setting"""
    excursion_thresholds: tuple[float, ...] = (0.5, 0.3)
    """count the excursions of phi below each of these"""
    spread_threshold: float = math.pi
    """recurrences of d_theta >= this (Theorem result_org_1 uses pi)"""
    tail_quantile: float = 0.5
    """fit the geometric tail of the switching cycles beyond this quantile"""
    spread_tail_quantile: float = 0.9
    """fit the geometric tail of the d_theta >= pi gaps beyond this quantile"""
    burn_in: int | None = None
    """steps left out of the statistics, the transient from the random start (default: 10%)"""
    plots: bool = True
    """write the PNG figures"""
    save_runs: bool = False
    """also write each run's .npz (phi, d_theta, final state) under out_dir/runs"""
    quiet: bool = False
    """print nothing"""


def _field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass, read from its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if (isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
            docs[a.target.id] = b.value.value.strip()
    return docs


def parse_args(argv: list[str] | None = None) -> Args:
    docs = _field_docs(Args)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for f in fields(Args):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else None
        help_ = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        if f.type in ("bool", bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=default,
                           help=help_)
        elif f.name in ("figures", "excursion_thresholds"):
            p.add_argument(flag, nargs="+", type=int if f.name == "figures" else float,
                           default=list(default), help=help_)
        elif f.name == "fig4_noise":
            p.add_argument(flag, choices=["variance", "std"], default=default, help=help_)
        else:
            typ = {"int": int, "float": float, "str": str}.get(
                str(f.type).replace(" | None", ""), str)
            p.add_argument(flag, type=typ, default=default, help=help_)
    ns = p.parse_args(argv)
    args = Args(**vars(ns))
    args.figures = tuple(args.figures)
    args.excursion_thresholds = tuple(args.excursion_thresholds)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    opts = ReproduceOptions(**{f.name: getattr(args, f.name) for f in fields(Args)})
    return main_options(opts)


if __name__ == "__main__":
    sys.exit(main())
