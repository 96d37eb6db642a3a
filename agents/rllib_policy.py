"""An RLlib checkpoint as a baseline-style policy (``vicsek evaluate --policy rllib:CHECKPOINT_DIR``).

``scripts/train_rllib.py`` trains one RLModule shared by every agent (parameter sharing, like
the "shared" form of ``agents.sb3_policy``) on the PettingZoo env in RLlib's new API stack and
saves the algorithm with ``algo.save_to_path(CHECKPOINT_DIR)``; beside the checkpoint it writes
the sidecar ``CHECKPOINT_DIR/policy.vicsek.json`` (the schema of the SB3 sidecar, written by
``agents.sb3_policy.write_sidecar(Path(CHECKPOINT_DIR) / "policy.zip", algo="ppo",
form="shared", ..., extra={"framework": "rllib", "module_id": "shared", "normalize_actions":
algo.config.normalize_actions})``). ``load`` reads the sidecar (JSON, validated first), then
the module with ``ray.rllib.core.rl_module.rl_module.RLModule.from_checkpoint`` from
``CHECKPOINT_DIR/learner_group/learner/rl_module/<module_id>`` (an RLModule's own checkpoint
directory works too). Loading it unpickles: trusted checkpoints only.

Acting: each agent's local observation (the training config's layout) goes through the
module's ``forward_inference``; the action is the deterministic one of its action
distribution (the Gaussian's mean). RLlib's env runners by default (``normalize_actions``)
map that output from [-1, 1] onto the training env's action box (``unsquash_action``: low +
(a + 1) (high - low) / 2, clipped), so the same map runs here (off when the sidecar says
``"normalize_actions": false``). Then the action is read as the training env reads it (fixed
or adaptive, absolute or ``action_scale="normalized"``) and clipped into the admissible set of
the evaluated params, as for SB3 models (``agents.sb3_policy.LearnedPolicy``).

A checkpoint without a sidecar loads only with an env (``env_id=``, ``--env``): its metadata
is then built from that env (``agents.sb3_policy.infer_meta``, shared form only).

Needs Ray RLlib and torch (extra ``ray``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.sb3_policy import LearnedPolicy, infer_meta, read_sidecar
from vicsek_env.extras import missing_extra

__all__ = ["RLlibPolicy", "load", "meta", "check", "sidecar_of", "module_dir", "PREFIX",
           "SIDECAR", "NO_SIDECAR"]

#: The prefix of ``--policy rllib:CHECKPOINT_DIR``.
PREFIX = "rllib"
#: The sidecar's name inside the checkpoint directory.
SIDECAR = "policy.vicsek.json"
#: Where an algorithm checkpoint keeps its modules.
_MODULES = Path("learner_group") / "learner" / "rl_module"
NO_SIDECAR = ("the sidecar records the env id and overrides it was trained with "
              "(scripts/train_rllib.py writes it with agents.sb3_policy.write_sidecar); "
              "without one, give the env to evaluate it on (--env ID)")


def sidecar_of(ckpt: str | Path) -> Path:
    """``CHECKPOINT_DIR/policy.vicsek.json``."""
    return Path(ckpt) / SIDECAR


def checkpoint_to_load(ckpt: str | Path) -> Path:
    """The checkpoint directory to load for ``ckpt``: itself, or, when it is missing,
    ``<ckpt>.prev``, the last complete save (``scripts/train_rllib.py`` swaps a new save in by
    two renames and a kill between them leaves that). FileNotFoundError when neither is."""
    p = Path(ckpt)
    if p.is_dir():
        return p
    prev = p.with_name(f"{p.name}.prev")
    if prev.is_dir():
        return prev
    raise FileNotFoundError(f"no checkpoint at {str(p)!r} (nor {str(prev)!r})")


def _checkpoint(rest: str | Path) -> Path:
    try:
        return checkpoint_to_load(rest)
    except FileNotFoundError:
        raise ValueError(f"rllib checkpoint {str(rest)!r} is not a directory (give the "
                         "directory algo.save_to_path wrote)") from None


def module_dir(ckpt: str | Path, module_id: str | None = None) -> Path:
    """The RLModule checkpoint inside ``ckpt``: ``learner_group/learner/rl_module/<id>`` of an
    algorithm checkpoint (``module_id``, or the only module there), or ``ckpt`` itself when it
    is a module's own checkpoint. ValueError naming what is missing. Reads no pickle."""
    ckpt = _checkpoint(ckpt)
    root = ckpt / _MODULES
    if root.is_dir():
        ids = sorted(d.name for d in root.iterdir() if d.is_dir())
        if module_id is None:
            if len(ids) != 1:
                raise ValueError(f"rllib checkpoint {str(ckpt)!r} holds modules {ids}: name one "
                                 "with module_id in its sidecar")
            module_id = ids[0]
        if module_id not in ids:
            raise ValueError(f"rllib checkpoint {str(ckpt)!r}: module_id = {module_id!r} is "
                             f"invalid: it holds {ids}")
        return root / module_id
    if (ckpt / "metadata.json").exists() and any(ckpt.glob("module_state*")):
        return ckpt
    raise ValueError(f"rllib checkpoint {str(ckpt)!r} holds no RLModule (no {str(_MODULES)!r} "
                     "and no module_state)")


def meta(rest: str) -> dict | None:
    """The validated sidecar of checkpoint ``rest``, or None when it has none (JSON only)."""
    side = sidecar_of(_checkpoint(rest))
    if not side.exists():
        return None
    m = read_sidecar(side)
    if m.get("form") != "shared":
        raise ValueError(f"sidecar {str(side)!r}: form = {m.get('form')!r} is invalid: an "
                         "RLlib module acts on one agent's observation ('shared')")
    return m


def check(rest: str, env_given: bool = True) -> None:
    """ValueError when checkpoint ``rest`` cannot be evaluated, without unpickling: not a
    directory, a bad sidecar, no sidecar and no env given, or no module inside."""
    m = meta(rest)
    if m is None and not env_given:
        raise ValueError(f"the checkpoint has no sidecar {str(sidecar_of(rest))!r}: {NO_SIDECAR}")
    module_dir(rest, (m or {}).get("module_id"))


def _torch():
    try:
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise missing_extra("loading an rllib: policy", "ray", exc) from exc
    return torch, RLModule


class RLlibPolicy(LearnedPolicy):
    """An RLModule acting as a shared policy (see the module docstring).

    Arguments: ``module`` (an RLModule: ``forward_inference`` and its action space), ``meta``
    (the sidecar dict), ``name``."""

    name = "rllib"

    def __init__(self, module: Any, meta: dict, name: str | None = None) -> None:
        super().__init__(meta, name)
        if self.form != "shared":
            raise ValueError(f"sidecar form = {self.form!r} is invalid: an RLlib module acts "
                             "on one agent's observation ('shared')")
        self.module = module
        self.normalize_actions = bool(meta.get("normalize_actions", True))
        space = module.action_space
        self._low = np.asarray(space.low, float)
        self._high = np.asarray(space.high, float)

    @classmethod
    def load(cls, ckpt: str | Path, env_id: str | None = None,
             overrides: dict[str, Any] | None = None) -> RLlibPolicy:
        """Load checkpoint ``ckpt`` and its sidecar (validated first); then the RLModule,
        which unpickles: trusted checkpoints only. Without a sidecar, ``env_id`` (and
        ``overrides``) give the env its metadata is built from."""
        ckpt = _checkpoint(ckpt)
        m = meta(str(ckpt))
        if m is None and env_id is None:
            raise ValueError(f"rllib checkpoint {str(ckpt)!r} has no sidecar "
                             f"{str(sidecar_of(ckpt))!r}: {NO_SIDECAR}")
        where = module_dir(ckpt, (m or {}).get("module_id"))
        _, RLModule = _torch()
        try:
            module = RLModule.from_checkpoint(str(where))
        except ImportError:
            raise
        except Exception as exc:  # ray/torch/pickle errors of a malformed checkpoint
            raise ValueError(f"rllib checkpoint {str(where)!r} could not be loaded "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from None
        if m is None:
            space = module.action_space
            try:
                m = infer_meta(module.observation_space.shape, space.low, space.high, env_id,
                               overrides, "ppo", forms=("shared",))
            except ValueError as exc:
                raise ValueError(f"rllib checkpoint {str(ckpt)!r} without a sidecar does not "
                                 f"fit {env_id}: {exc}") from None
            m["framework"] = "rllib"
        return cls(module, m, name=f"rllib:{ckpt.name}")

    def _raw(self, obs: np.ndarray) -> np.ndarray:
        torch, _ = _torch()
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(obs, dtype=torch.float32)})
            logits = out["action_dist_inputs"]
            dist = self.module.get_inference_action_dist_cls().from_logits(logits)
            a = dist.to_deterministic().sample().cpu().numpy().astype(float)
        a = a.reshape(obs.shape[0], -1)  # (B n, a)
        if self.normalize_actions:
            # RLlib's unsquash_action onto the training env's box (the module's action space).
            a = np.clip(self._low + (a + 1.0) * (self._high - self._low) / 2.0,
                        self._low, self._high)
        return a

    def __repr__(self) -> str:
        return f"RLlibPolicy(module={type(self.module).__name__})"


def load(spec: str | Path, **kwargs: Any) -> RLlibPolicy:
    """``RLlibPolicy.load`` of ``spec``: a checkpoint directory, or ``"rllib:DIR"``."""
    s = str(spec)
    if s.startswith(PREFIX + ":"):
        s = s[len(PREFIX) + 1:]
    return RLlibPolicy.load(s, **kwargs)


def _register() -> None:
    """Register ``load`` (with ``meta`` and ``check``) as the "rllib" loader of
    ``agents.load_policy``."""
    import agents

    agents.register_loader(PREFIX, load, meta=meta, check=check)


_register()
