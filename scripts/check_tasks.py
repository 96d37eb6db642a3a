"""Print, for every benchmark id, how often ``zero``, ``random`` and the task's controller reach
the target within the id's horizon (the claim of ``agents.need_control``).

    python scripts/check_tasks.py                       # every benchmark id, 50 episodes
    python scripts/check_tasks.py --ids vicsek/spread-v1 --episodes 200
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from vicsek_env.cli import parse


@dataclass
class Args:
    """Options of ``check_tasks.py``."""

    ids: list[str] = field(default_factory=list)
    """env ids to check; none given: every id its task marks as a benchmark id"""
    episodes: int = 50
    """episodes per (policy, id), from one seeded batch"""
    seed: int = 0
    """seed of the batch's start states and uncertainty"""

    def validate(self) -> None:
        from vicsek_env.core.validation import check_seed
        from vicsek_env.registry import ENVS, RETIRED

        if isinstance(self.episodes, bool) or self.episodes < 1:
            raise ValueError(f"--episodes {self.episodes!r} is invalid: must be an integer >= 1")
        try:
            check_seed("seed", self.seed)
        except ValueError:
            raise ValueError(f"--seed {self.seed!r} is invalid: must be an integer >= 0"
                             ) from None
        for i in self.ids:
            if i in RETIRED:
                raise ValueError(f"--ids {i!r} is invalid: {' '.join(RETIRED[i].split())}")
            if i not in ENVS:
                raise ValueError(f"--ids {i!r} is invalid: not a registered env id "
                                 "(`vicsek envs` lists them)")


def main(argv: list[str] | None = None) -> int:
    args = parse(Args, argv, prog="check_tasks.py", validate=True)
    from agents.need_control import MAX_UNCONTROLLED, benchmark_ids, controller, rates

    ids = args.ids or benchmark_ids()
    print(f"{'env id':<28} {'horizon':>7}  {'zero':>6} {'random':>6}  {'controller':<11}"
          f"{'success':>7} {'last hit':>8} {'bound':>6}  verdict")
    bad = 0
    t0 = time.perf_counter()
    for env_id in ids:
        z = rates(env_id, "zero", args.episodes, args.seed)
        r = rates(env_id, "random", args.episodes, args.seed)
        name = controller(env_id)
        c = rates(env_id, name, args.episodes, args.seed)
        ok = (z.success <= MAX_UNCONTROLLED and r.success <= MAX_UNCONTROLLED
              and c.success == 1.0 and c.bound is not None and c.last_hit <= c.bound
              <= c.horizon)
        bad += not ok
        print(f"{env_id:<28} {c.horizon:>7}  {z.success:>6.2f} {r.success:>6.2f}  {name:<11}"
              f"{c.success:>7.2f} {c.last_hit:>8} {c.bound!s:>6}  {'ok' if ok else 'FAILS'}")
    print(f"{len(ids)} ids, {args.episodes} episodes each, {time.perf_counter() - t0:.0f} s; "
          f"{bad} failing")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
