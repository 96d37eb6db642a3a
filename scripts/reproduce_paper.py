"""Reproduce the paper's Section `sim` (Figs 1-4) and check its four claims.

CleanRL-style: every option is a field of ``ReproduceOptions``
(``vicsek_env.science.reproduce``) with its docstring, parsed from the command line by
``vicsek_env.cli.parse`` (``--full``, ``--fig4-noise std``, ...). It is the same dataclass and
the same code as ``vicsek reproduce``, so both give the same numbers for the same options.

    python scripts/reproduce_paper.py            # 10^5 steps per run, < 20 s on 2 cores
    python scripts/reproduce_paper.py --full     # the paper's 10^6 steps, < 2 min
    python scripts/reproduce_paper.py --help     # every option, with its doc
"""

from __future__ import annotations

import sys

from vicsek_env.cli import parse
from vicsek_env.science.reproduce import ReproduceOptions, main_options

#: The script's arguments: the options of ``vicsek reproduce`` themselves.
Args = ReproduceOptions


def parse_args(argv: list[str] | None = None) -> ReproduceOptions:
    return parse(ReproduceOptions, argv, prog="reproduce_paper.py",
                 description=(__doc__ or "").split("\n\n")[0])


def main(argv: list[str] | None = None) -> int:
    return main_options(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
