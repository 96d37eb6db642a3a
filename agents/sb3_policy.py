"""A saved stable-baselines3 model as a baseline-style policy (``vicsek evaluate --policy sb3:PATH``).

``scripts/train_sb3.py`` saves ``PATH`` (an SB3 ``.zip``) and beside it ``PATH`` with the
suffix ``.vicsek.json`` (the *sidecar*): the algorithm, the training env id and overrides,
the resolved ``VicsekParams`` and ``ControlConfig`` and the form the model was trained on:

    form "shared":  the parameter-sharing ``VicsekVecEnv``: the model maps one agent's local
                    observation (``control.observe``, layout of the training config: K,
                    egocentric, obs_position, obs_time) to that agent's action; it runs on
                    any n.
    form "central": the centralised Gymnasium env ``vicsek_env.envs.gym_env.VicsekCentralEnv``:
                    the model maps all n local observations (``observation="local"``) or the
                    global state (``observation="state"``) to all n actions; n must match.

``SB3Policy`` implements ``agents.base.Policy``: ``reset(params, state)`` then
``act(state, aligned, t) -> (u, delta)`` (each (B, n)), deterministic actions. The model's
action is read as in the training env: fixed mode (u,) with delta = the training delta
(capped at the evaluated eta); adaptive mode (u, delta_i). Both are clipped into the
admissible set |u_i| <= eta - delta_i, delta_i in [delta_min, eta) of the evaluated params,
as the env clips (``control.clip_actions``), so the policy is admissible on any eta.

    policy = load("runs/.../model.zip")              # or agents.make("sb3:PATH") via the hook
    policy.reset(params, state); u, delta = policy.act(state, aligned, 0)

Security: an SB3 ``.zip`` holds pickled Python objects, and loading it runs pickle, which can
execute arbitrary code. Load only model files you trust (your own training runs). Before the
zip is opened, the sidecar is validated (JSON, algo, form, observation, the parameters and the
config) and the zip's structure and CRCs are checked, so a truncated or malformed file is a
``ValueError`` naming it, never a traceback from deep inside SB3.

Needs stable-baselines3 (extra ``train``).
"""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Policy
from vicsek_env.control.actions import clip_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.control.observations import observe
from vicsek_env.control.uncertainty import UNCERTAINTIES
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.core.params import VicsekParams
from vicsek_env.extras import missing_extra

__all__ = ["SB3Policy", "load", "sidecar_path", "write_sidecar", "read_sidecar", "check_model_zip",
           "ALGOS", "PREFIX"]

#: The prefix of ``--policy sb3:PATH``.
PREFIX = "sb3"
#: Algorithm names the sidecar may hold, and their SB3 class names.
ALGOS = {"ppo": "PPO", "a2c": "A2C", "sac": "SAC", "td3": "TD3", "ddpg": "DDPG"}


def _sb3():
    try:
        import stable_baselines3
    except ImportError as exc:  # pragma: no cover - only without the extra
        raise missing_extra("loading an sb3: policy", "train", exc) from exc
    return stable_baselines3


def sidecar_path(model_path: str | Path) -> Path:
    """``model.zip`` -> ``model.vicsek.json`` (a path without .zip gets the suffix added)."""
    p = Path(model_path)
    stem = p.with_suffix("") if p.suffix == ".zip" else p
    return stem.with_name(stem.name + ".vicsek.json")


def write_sidecar(model_path: str | Path, *, algo: str, form: str, env_id: str | None,
                  overrides: dict[str, Any], params: VicsekParams, config: ControlConfig,
                  observation: str = "local", extra: dict | None = None) -> Path:
    """Write the sidecar of ``model_path`` (see the module docstring). Returns its path."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is invalid: must be one of {list(ALGOS)}")
    if form not in ("shared", "central"):
        raise ValueError(f"form = {form!r} is invalid: must be 'shared' or 'central'")
    data = {"algo": algo, "form": form, "env_id": env_id, "observation": observation,
            "overrides": {k: v for k, v in overrides.items() if _jsonable(v)},
            "params": params.to_dict(), "config": config.to_dict(), **(extra or {})}
    path = sidecar_path(model_path)
    path.write_text(json.dumps(data, indent=2))
    return path


def read_sidecar(path: str | Path) -> dict:
    """The validated sidecar at ``path``: ValueError naming the file and the field otherwise.
    Reads JSON only (no pickle)."""
    path = Path(path)
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"sidecar {str(path)!r} is unreadable or not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"sidecar {str(path)!r} is invalid: must be a JSON object")
    algo = meta.get("algo", "ppo")
    if algo not in ALGOS:
        raise ValueError(f"sidecar {str(path)!r}: algo = {algo!r} is invalid: must be one of "
                         f"{list(ALGOS)}")
    if meta.get("form") not in ("shared", "central"):
        raise ValueError(f"sidecar {str(path)!r}: form = {meta.get('form')!r} is invalid: must "
                         "be 'shared' or 'central'")
    if meta.get("observation", "local") not in ("local", "state"):
        raise ValueError(f"sidecar {str(path)!r}: observation = {meta.get('observation')!r} is "
                         "invalid: must be 'local' or 'state'")
    for name in ("params", "config"):
        if not isinstance(meta.get(name), dict):
            raise ValueError(f"sidecar {str(path)!r}: {name} is missing or not a JSON object")
    try:
        VicsekParams.from_dict(meta["params"])
        cfg = dict(meta["config"])
        if not isinstance(cfg.get("uncertainty"), str) or cfg["uncertainty"] not in \
                UNCERTAINTIES or cfg["uncertainty"] == "adversary":
            cfg["uncertainty"] = "uniform"
        ControlConfig(**cfg)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"sidecar {str(path)!r}: invalid params or config ({exc})") from None
    return meta


def check_model_zip(path: str | Path) -> None:
    """Refuse (ValueError naming the file) a model file that is not a complete SB3 zip: not
    a zip, truncated, a bad CRC, or no ``data`` member. Reads no pickle."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            bad = zf.testzip()
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError,
            NotImplementedError) as exc:
        raise ValueError(f"sb3 model {str(path)!r} is not a readable zip ({exc})") from None
    if bad is not None:
        raise ValueError(f"sb3 model {str(path)!r} is damaged: bad CRC in member {bad!r}")
    if "data" not in names:
        raise ValueError(f"sb3 model {str(path)!r} is not a stable-baselines3 model: no 'data' "
                         "member")


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
        return True
    except TypeError:
        return False


class SB3Policy(Policy):
    """A trained SB3 model acting as a policy (see the module docstring).

    Arguments: ``model`` (an SB3 ``BaseAlgorithm``), ``meta`` (the sidecar dict),
    ``deterministic`` (default True: the mean action).
    """

    name = "sb3"
    lemma = "(learned)"

    def __init__(self, model: Any, meta: dict, deterministic: bool = True,
                 name: str | None = None) -> None:
        super().__init__()
        form = meta.get("form")
        if form not in ("shared", "central"):
            raise ValueError(f"sidecar form = {form!r} is invalid: must be 'shared' or 'central'")
        self.model = model
        self.meta = meta
        self.form = form
        self.deterministic = bool(deterministic)
        self.local = form == "shared"
        self.train_params = VicsekParams.from_dict(meta["params"])
        cfg = dict(meta["config"])
        if not isinstance(cfg.get("uncertainty"), str) or cfg["uncertainty"] not in \
                UNCERTAINTIES or cfg["uncertainty"] == "adversary":
            cfg["uncertainty"] = "uniform"  # an adversary function does not travel; obs ignore it
        self.train_config = ControlConfig(**cfg)
        if name is not None:
            self.name = name

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", deterministic: bool = True
             ) -> SB3Policy:
        """Load ``path`` (the .zip) and its sidecar: the sidecar and the zip's structure are
        validated first; then SB3 loads the zip, which runs pickle: trusted files only."""
        p = Path(path)
        if not p.exists() and p.with_suffix(".zip").exists():
            p = p.with_suffix(".zip")
        if not p.exists():
            raise ValueError(f"sb3 policy path {str(path)!r} does not exist")
        side = sidecar_path(p)
        if not side.exists():
            raise ValueError(f"sb3 policy {str(p)!r} has no sidecar {str(side)!r}: save models "
                             "with scripts/train_sb3.py (or agents.sb3_policy.write_sidecar)")
        meta = read_sidecar(side)
        algo = meta.get("algo", "ppo")
        check_model_zip(p)
        sb3 = _sb3()
        try:
            model = getattr(sb3, ALGOS[algo]).load(str(p), device=device)
        except ImportError:
            raise
        except Exception as exc:  # SB3/torch/pickle errors of a malformed file
            raise ValueError(f"sb3 model {str(p)!r} could not be loaded as {ALGOS[algo]} "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from None
        return cls(model, meta, deterministic=deterministic, name=f"sb3:{p.name}")

    # -- Policy interface
    def check(self, params: VicsekParams) -> None:
        if not (params.eta > 0 and math.isfinite(params.eta)):
            raise ValueError(f"{self.name}: params.eta = {params.eta!r} is invalid: needs a "
                             "noise with a finite eta > 0")
        if self.form == "central" and params.n != self.train_params.n:
            raise ValueError(f"{self.name}: params.n = {params.n} is invalid: this centralised "
                             f"model was trained with n = {self.train_params.n}")

    def _reset(self, params: VicsekParams, state: VicsekState) -> None:
        eta = params.eta
        c = self.train_config
        # The trained widths, capped at the evaluated eta (None: the env's default).
        self.cfg = c.replace(
            delta=c.delta if c.delta is not None and c.delta <= eta else None,
            delta_min=c.delta_min if c.delta_min is not None and c.delta_min <= eta else None,
            alpha=None, uncertainty="uniform",
        ).resolved(params)

    def observation(self, state: VicsekState, aligned: np.ndarray, t: int) -> np.ndarray:
        """The model's input for B copies: (B n, obs_dim) shared; (B, n obs_dim) or (B, 5 n)
        central."""
        p = self.params
        B, n = state.headings.shape
        if self.form == "central" and self.meta.get("observation") == "state":
            return np.concatenate((state.positions.reshape(B, -1), state.headings, state.radii),
                                  axis=1).astype(np.float32)
        nb = neighbor_lists(state.positions, state.radii, p.box)
        obs = observe(state, aligned, nb, self.cfg, p, np.full(B, t, np.int64))
        return obs.reshape(B * n, -1) if self.form == "shared" else obs.reshape(B, -1)

    def _act(self, state: VicsekState, aligned: np.ndarray, t: int):
        B, n = state.headings.shape
        action, _ = self.model.predict(self.observation(state, aligned, t),
                                       deterministic=self.deterministic)
        a = np.asarray(action, dtype=float).reshape(B, n, self.cfg.action_dim)
        u, delta, _ = clip_actions(a, self.cfg, self.params)
        # Policy convention: delta in (0, eta), so delta = eta (u forced to 0) is nudged in.
        delta = np.minimum(delta, self.params.eta * (1 - 1e-9))
        m = self.params.eta - delta
        return np.clip(u, -m, m), delta

    def __repr__(self) -> str:
        return f"SB3Policy(form={self.form!r}, algo={self.meta.get('algo')!r})"


def load(spec: str | Path, **kwargs: Any) -> SB3Policy:
    """``SB3Policy.load`` of ``spec``: a path, or ``"sb3:PATH"``."""
    s = str(spec)
    if s.startswith(PREFIX + ":"):
        s = s[len(PREFIX) + 1:]
    return SB3Policy.load(s, **kwargs)


def _register() -> None:
    """Register ``load`` as the "sb3" loader of ``agents.load_policy`` (the agents hook)."""
    import agents

    if hasattr(agents, "register_loader"):
        agents.register_loader(PREFIX, load)


_register()
