"""BenchMARL tasks of every registered vicsek id: ``VicsekClass`` (a ``benchmarl`` ``TaskClass``
over ``VicsekTorchRLEnv``) and the enum ``VicsekTask`` with one member per id, named without
``/`` (BenchMARL builds its run folder from the name): ``vicsek/order-II-v0`` is ``order_ii``.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from vicsek_env.envs.benchmarl_tasks import VicsekTask

    task = VicsekTask.ORDER_V1.get_from_yaml()       # vicsek_env/envs/benchmarl_conf/order_v1.yaml
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
               seed=0, config=ExperimentConfig.get_from_yaml()).run()

Each task's YAML (package data, one file per id, ``task_name(id).yaml``) holds ``env_id``,
``backend`` ("numba" or "torch"), ``dtype``, ``max_steps`` (the episode length, also
BenchMARL's evaluation horizon) and ``overrides`` (any VicsekParams / ControlConfig field, e.g.
``n``). The env is vectorised: BenchMARL's ``n_envs_per_worker`` is its batch B. Agents are one
group ``"agents"``; the centralised critic of MAPPO / MASAC reads ``"state"`` (positions,
headings, radii). Logged per batch: the mean phi of the collected states.

Needs benchmarl (the ``torchrl`` extra): ``pip install torch==2.13.0 && pip install
"vicsek-env[torchrl]"``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vicsek_env.extras import missing_extra

try:
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.utils import _read_yaml_config
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise missing_extra("vicsek_env.envs.benchmarl_tasks", "torchrl", exc) from exc

from vicsek_env.envs.torchrl_env import GROUP, VicsekTorchRLEnv
from vicsek_env.tasks import ENV_IDS

__all__ = ["VicsekClass", "VicsekTask", "CONF_DIR", "task_name", "default_config", "get_task"]

#: The folder of the tasks' YAML files (package data).
CONF_DIR = Path(__file__).parent / "benchmarl_conf"
_KEYS = ("env_id", "backend", "dtype", "max_steps", "overrides")


def task_name(env_id: str) -> str:
    """The BenchMARL name of an env id: ``vicsek/order-II-v0`` -> ``order_ii`` (version 0
    dropped, ``_v<k>`` appended otherwise)."""
    _, eid = ENV_IDS[env_id]
    base = eid.name.lower().replace("-", "_")
    return base if eid.version == 0 else f"{base}_v{eid.version}"


_NAMES = {task_name(i): i for i in ENV_IDS}


def default_config(env_id: str) -> dict[str, Any]:
    """The config a task's YAML holds by default (what ``benchmarl_conf`` was written from)."""
    from vicsek_env.registry import resolve

    _, cfg = resolve(env_id)
    return {"env_id": env_id, "backend": "numba", "dtype": "float64",
            "max_steps": int(cfg.max_steps), "overrides": {}}


def _check(name: str, config: dict[str, Any]) -> dict[str, Any]:
    unknown = set(config) - set(_KEYS)
    if unknown:
        raise ValueError(f"vicsek task {name!r}: unknown config keys {sorted(unknown)}; "
                         f"expected {_KEYS}")
    out = {**default_config(_NAMES[name]), **config}
    out["overrides"] = dict(out.get("overrides") or {})
    return out


class VicsekClass(TaskClass):
    """A vicsek task for BenchMARL (see the module docstring)."""

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        name = name.lower()
        if name not in _NAMES:
            raise ValueError(f"vicsek task {name!r} is invalid: must be one of {tuple(_NAMES)}")
        super().__init__(name, _check(name, config or {}))

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("vicsek tasks have continuous actions only "
                             "(prefer_continuous_actions: True)")
        c = copy.deepcopy(self.config)

        def make() -> VicsekTorchRLEnv:
            return VicsekTorchRLEnv(c["env_id"], num_envs, backend=c["backend"], device=device,
                                    dtype=c["dtype"], seed=seed, max_steps=c["max_steps"],
                                    **c["overrides"])
        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["max_steps"])

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({GROUP: spec[GROUP].clone()})

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "vicsek"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        phi = batch.get(("next", "phi"), None)
        return {} if phi is None else {"collection/vicsek/phi_mean": float(phi.mean())}


class _VicsekTaskBase(Task):
    @staticmethod
    def associated_class():
        return VicsekClass

    def get_from_yaml(self, path: str | None = None) -> VicsekClass:
        """The task with its config from ``benchmarl_conf/<name>.yaml`` (or ``path``)."""
        path = CONF_DIR / f"{self.name.lower()}.yaml" if path is None else path
        return self.get_task(config=_read_yaml_config(str(path)))


#: One member per registered id (``VicsekTask.ORDER_V1``, ``VicsekTask.ORDER_II``, ...).
VicsekTask = _VicsekTaskBase("VicsekTask", {name.upper(): None for name in _NAMES})


def get_task(name: str, config: dict[str, Any] | None = None) -> VicsekClass:
    """``name`` (``order_v1``, ``order_ii``, or an env id) -> its task, config from YAML unless
    given."""
    name = task_name(name) if name in ENV_IDS else name.lower()
    if name not in _NAMES:
        raise ValueError(f"vicsek task {name!r} is invalid: must be one of {tuple(_NAMES)}")
    member = VicsekTask[name.upper()]
    return member.get_from_yaml() if config is None else member.get_task(config)
