"""Runs of the noisy model, and the ``vicsek simulate`` command.

The output ``.npz`` holds ``phi`` and ``d_theta`` per step (shape ``(steps + 1,)`` for one
copy, ``(B, steps + 1)`` for B copies) and ``params_json``, the parameters as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vicsek_env.metrics import covering_arc, order_parameter
from vicsek_env.model import VicsekModel
from vicsek_env.noise import GaussianNoise, UniformNoise
from vicsek_env.params import UniformRadius, VicsekParams

__all__ = ["SimulationResult", "simulate", "params_from_args", "register_cli"]


@dataclass
class SimulationResult:
    """phi, d_theta: (B, steps + 1); final state of the model."""

    params: VicsekParams
    seed: int | None
    phi: np.ndarray
    d_theta: np.ndarray
    model: VicsekModel

    def save(self, path: str | os.PathLike) -> Path:
        """Write the .npz atomically (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        squeeze = self.phi.shape[0] == 1
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            phi=self.phi[0] if squeeze else self.phi,
            d_theta=self.d_theta[0] if squeeze else self.d_theta,
            params_json=np.array(self.params.to_json()),
            seed=np.array(-1 if self.seed is None else self.seed),
        )
        os.replace(tmp, path)
        return path


def simulate(
    params: VicsekParams,
    steps: int,
    *,
    batch: int = 1,
    seed: int | None = 0,
    progress: bool = False,
) -> SimulationResult:
    """Run ``steps`` noisy steps of ``batch`` copies and record phi and d_theta at every step."""
    if not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps = {steps!r} is invalid: must be an integer >= 0")
    model = VicsekModel(params, batch=batch, seed=seed)
    phi = np.empty((batch, steps + 1))
    dth = np.empty((batch, steps + 1))
    phi[:, 0] = order_parameter(model.state.headings)
    dth[:, 0] = covering_arc(model.state.headings)
    it = range(1, steps + 1)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="simulate", unit="step", mininterval=0.5)
    for t in it:
        h = model.step().headings
        phi[:, t] = order_parameter(h)
        dth[:, t] = covering_arc(h)
    return SimulationResult(params, seed, phi, dth, model)


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """The flags that define a ``VicsekParams``; shared by the commands that run the model."""
    p.add_argument("--system", choices=["I", "II"], default="I", help="I: atan2 rule; II: linear mean")
    p.add_argument("--boundary", choices=["periodic", "open"], default="periodic")
    p.add_argument("--n", type=int, default=40, help="number of agents")
    p.add_argument("--L", type=float, default=5.0, help="box side (open: initial region side)")
    p.add_argument("--v", type=float, default=0.03, help="speed per step")
    p.add_argument("--radius", type=float, default=1.0, help="interaction radius r")
    p.add_argument("--radius-max", type=float, default=None,
                   help="if given, radii are drawn uniformly on [--radius, --radius-max] per agent")
    p.add_argument("--noise", choices=["uniform", "gaussian"], default="uniform")
    p.add_argument("--eta", type=float, default=0.5,
                   help="uniform: half-width eta of [-eta, eta] (radians)")
    p.add_argument("--sigma", type=float, default=None, help="gaussian: standard deviation")
    p.add_argument("--variance", type=float, default=None, help="gaussian: variance")


def params_from_args(args: argparse.Namespace) -> VicsekParams:
    if args.noise == "uniform":
        noise = UniformNoise(args.eta)
    elif args.sigma is not None and args.variance is not None:
        raise SystemExit("vicsek: give only one of --sigma and --variance")
    elif args.variance is not None:
        noise = GaussianNoise(variance=args.variance)
    else:
        noise = GaussianNoise(std=args.sigma if args.sigma is not None else args.eta)
    radius = args.radius if args.radius_max is None else UniformRadius(args.radius, args.radius_max)
    return VicsekParams(n=args.n, system=args.system, boundary=args.boundary, L=args.L, v=args.v,
                        radius=radius, noise=noise)


def _run(args: argparse.Namespace) -> int:
    try:
        params = params_from_args(args)
    except ValueError as exc:
        raise SystemExit(f"vicsek simulate: {exc}") from None
    res = simulate(params, args.steps, batch=args.batch, seed=args.seed,
                   progress=not args.quiet and args.steps * args.batch * params.n > 10**6)
    path = res.save(args.out)
    phi = res.phi[:, -1]
    print(json.dumps({"out": str(path), "steps": args.steps, "batch": args.batch,
                      "final_phi_mean": float(phi.mean()),
                      "mean_phi": float(res.phi.mean()),
                      "final_d_theta_mean": float(res.d_theta[:, -1].mean()),
                      "pi": math.pi}))
    return 0


def register_cli(sub) -> None:
    p = sub.add_parser("simulate", help="run the noisy model and write phi, d_theta to .npz")
    add_model_arguments(p)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--batch", type=int, default=1, help="number of independent copies B")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/simulate.npz")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
