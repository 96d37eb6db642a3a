"""vicsek-env: the Vicsek model (Systems I and II of G. Chen, *Small noise may diversify
collective motion in Vicsek model*) as a simulator, a control problem and a PettingZoo env.

``import vicsek_env`` loads only the core (numpy, numba, scipy). The RL layers load on first
use: ``vicsek_env.make`` builds an env (importing PettingZoo), and importing
``vicsek_env.envs`` registers the ``vicsek/<task>-v0`` ids with PettingZoo and the
``vicsek_env/<task>-v0`` ids with Gymnasium (done at once here when either is imported already).
"""

import sys as _sys

from vicsek_env.core import *  # noqa: F403
from vicsek_env.core import __all__ as _core_all
from vicsek_env.registry import list_envs

__version__ = "0.1.0"

__all__ = [*_core_all, "make", "make_torchrl", "list_envs"]


def make(env_id: str, **overrides):
    """The PettingZoo parallel env ``env_id`` with keyword overrides (``vicsek_env.registry``)."""
    from vicsek_env.registry import make as _make

    return _make(env_id, **overrides)


def make_torchrl(env_id: str | None = None, num_envs: int = 1, backend: str = "numba",
                 device="cpu", **overrides):
    """The batched TorchRL env of ``env_id`` (``vicsek_env.envs.torchrl_env``; extra
    ``torchrl``): B = ``num_envs`` copies on the numba engine or the dense torch backend."""
    from vicsek_env.envs.torchrl_env import make_torchrl as _make_torchrl

    return _make_torchrl(env_id, num_envs, backend=backend, device=device, **overrides)


if any(_sys.modules.get(m) is not None for m in ("pettingzoo", "gymnasium")):
    import vicsek_env.envs  # noqa: F401  (registers the ids where the RL stack is loaded)
