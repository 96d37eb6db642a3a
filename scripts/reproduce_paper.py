"""Reproduce the paper's Section `sim` (Figs 1-4) and check its four claims.

CleanRL-style: every option is a field of ``Args`` with its docstring, parsed from the command
line (``--full``, ``--fig4-noise std``, ...). It calls the same code as ``vicsek reproduce``
(``vicsek_env.science.reproduce.reproduce``), so both give the same numbers for the same options.

    python scripts/reproduce_paper.py            # 10^5 steps per run, < 20 s on 2 cores
    python scripts/reproduce_paper.py --full     # the paper's 10^6 steps, < 2 min
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dataclass_args  # noqa: E402

from vicsek_env.science.reproduce import ReproduceOptions, main_options  # noqa: E402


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


_field_docs = dataclass_args.field_docs


def parse_args(argv: list[str] | None = None) -> Args:
    return dataclass_args.parse_args(Args, argv, __doc__.split("\n\n")[0],
                                     choices={"fig4_noise": ["variance", "std"]})


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    opts = ReproduceOptions(**{f.name: getattr(args, f.name) for f in fields(Args)})
    return main_options(opts)


if __name__ == "__main__":
    sys.exit(main())
