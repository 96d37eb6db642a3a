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
(capped at the evaluated eta); adaptive mode (u, delta_i); with the training config's
``action_scale="normalized"`` every component in [-1, 1], denormalised into (u, delta) at the
evaluated eta (``control.actions.denormalize_actions``). All are clipped into the admissible
set |u_i| <= eta - delta_i, delta_i in [delta_min, eta) of the evaluated params, as the env
clips (``control.clip_actions``), so the policy is admissible on any eta. ``LearnedPolicy`` is
that common part (sidecar, observation, clip), shared with ``agents.rllib_policy``.

A sidecar with a ``"residual"`` entry ({"base": NAME, "scale": s}, ``train_sb3.py
--residual``) is a correction of the controller NAME (``agents.residual``): the action is
clip(a_base + s a, -1, 1) in normalised actions, a_base the controller's own action, planned
on the evaluated episode's start; the adversarial uncertainty pushes to the side the
controller fights (its tie sign, ``agents.residual``).

A model saved with plain SB3 (no sidecar) loads only with an env: ``load(path, env_id=ID,
overrides=...)`` (``vicsek evaluate --policy sb3:PATH --env ID``) builds the metadata from that
env and infers the form from the model's observation space (one agent's observation: "shared";
n of them or the global state: "central"), the action mode from its action space (1
component: fixed, 2: adaptive) and the scale from its bounds ([-1, 1] where the env's absolute
box is not: normalised); the env and overrides it was trained with are then unknown
(``meta["inferred"]`` is True). Without an env it is refused, naming the missing sidecar.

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
from vicsek_env.control.actions import clip_actions, normalize_actions
from vicsek_env.control.config import ControlConfig
from vicsek_env.control.observations import observe
from vicsek_env.control.uncertainty import UNCERTAINTIES
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.neighbors import neighbor_lists
from vicsek_env.core.params import VicsekParams
from vicsek_env.extras import missing_extra

__all__ = ["LearnedPolicy", "SB3Policy", "load", "meta", "check", "sidecar_path",
           "write_sidecar", "read_sidecar", "check_model_zip", "train_config", "infer_meta",
           "ALGOS", "PREFIX", "NO_SIDECAR"]

#: The prefix of ``--policy sb3:PATH``.
PREFIX = "sb3"
#: Algorithm names the sidecar may hold, and their SB3 class names.
ALGOS = {"ppo": "PPO", "a2c": "A2C", "sac": "SAC", "td3": "TD3", "ddpg": "DDPG"}
#: What a model without a sidecar needs (the refusal's text, also ``vicsek evaluate``'s).
NO_SIDECAR = ("the sidecar records the env id and overrides it was trained with "
              "(scripts/train_sb3.py writes it; agents.sb3_policy.write_sidecar for models "
              "saved otherwise); without one, give the env to evaluate it on (--env ID)")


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
    """Write the sidecar of ``model_path`` (see the module docstring), atomically. Returns
    its path."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r} is invalid: must be one of {list(ALGOS)}")
    if form not in ("shared", "central"):
        raise ValueError(f"form = {form!r} is invalid: must be 'shared' or 'central'")
    data = {"algo": algo, "form": form, "env_id": env_id, "observation": observation,
            "overrides": {k: v for k, v in overrides.items() if _jsonable(v)},
            "params": params.to_dict(), "config": config.to_dict(), **(extra or {})}
    path = sidecar_path(model_path)
    # Atomically (a temp file beside it, then os.replace): an interrupt mid-write leaves the
    # previous sidecar or none, never a truncated JSON that refuses the model beside it.
    from vicsek_env.science.checkpoint import atomic_write_bytes

    atomic_write_bytes(path, json.dumps(data, indent=2).encode())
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
        train_config(meta["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"sidecar {str(path)!r}: invalid params or config ({exc})") from None
    overrides = meta.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ValueError(f"sidecar {str(path)!r}: overrides = {overrides!r} is invalid: must be "
                         "a JSON object")
    env_id = meta.get("env_id")
    if env_id is not None and not isinstance(env_id, str):
        raise ValueError(f"sidecar {str(path)!r}: env_id = {env_id!r} is invalid: must be a "
                         "string or null")
    if meta.get("residual") is not None:
        from agents.residual import check_residual

        check_residual(meta["residual"], f"sidecar {str(path)!r}: residual")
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


def train_config(data: dict) -> ControlConfig:
    """The ``ControlConfig`` of a sidecar's "config": an adversary function does not travel
    (observations ignore the uncertainty), so a non-string uncertainty reads as "uniform". A
    field this vicsek_env lacks (a model from a newer version, e.g. ``action_scale``) is a
    ValueError naming it."""
    import dataclasses

    cfg = dict(data)
    if not isinstance(cfg.get("uncertainty"), str) or cfg["uncertainty"] not in \
            UNCERTAINTIES or cfg["uncertainty"] == "adversary":
        cfg["uncertainty"] = "uniform"
    known = {f.name for f in dataclasses.fields(ControlConfig)}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"config fields {unknown} are unknown to this vicsek_env's "
                         "ControlConfig (the model comes from a newer version: update it)")
    return ControlConfig(**cfg)


def _data_json(path: Path) -> dict:
    """The JSON ``data`` member of an SB3 zip (no pickle: the serialised parts stay strings)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError, UnicodeDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def guess_algos(path: Path) -> list[str]:
    """The algorithms to try on a model without a sidecar, most likely first, from the policy
    class's module named in its ``data`` JSON (SAC and TD3/DDPG have their own policies;
    PPO and A2C share ActorCriticPolicy)."""
    pc = _data_json(path).get("policy_class", {})
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    first = ["sac"] if ".sac." in module else ["td3", "ddpg"] if ".td3." in module else ["ppo", "a2c"]
    return first + [a for a in ALGOS if a not in first]


def infer_meta(obs_shape: tuple, action_low: np.ndarray, action_high: np.ndarray, env_id: str,
               overrides: dict[str, Any] | None = None, algo: str = "ppo",
               forms: tuple[str, ...] = ("shared", "central")) -> dict:
    """Sidecar-like metadata of a model without one, from the env it is evaluated on: the
    form from ``obs_shape`` (one agent's observation: shared; n of them: central, local; 4 n:
    central, state), the action mode from the action's size per agent (1: fixed, 2: adaptive),
    the scale from its bounds (all [-1, 1] while the env's absolute box is not: normalised).
    ValueError when the shapes fit no form of ``env_id``."""
    from vicsek_env import registry
    from vicsek_env.control.actions import action_bounds
    from vicsek_env.control.observations import obs_dim

    params, cfg = registry.resolve(env_id, **dict(overrides or {}))
    size = int(np.prod(obs_shape))
    low = np.asarray(action_low, float).reshape(-1)
    high = np.asarray(action_high, float).reshape(-1)
    n = params.n
    dim = obs_dim(cfg)
    if "shared" in forms and size == dim:
        form, observation, per_agent = "shared", "local", low.size
    elif "central" in forms and size == n * dim:
        form, observation, per_agent = "central", "local", low.size // n
    elif "central" in forms and size == 4 * n:
        form, observation, per_agent = "central", "state", low.size // n
    else:
        raise ValueError(f"its observation has {size} components: {env_id} (n = {n}) gives "
                         f"{dim} per agent{'' if forms == ('shared',) else f', {n * dim} (all n) or {4 * n} (state)'}"
                         ": it was trained on another env or overrides (give them with --override)")
    if per_agent not in (1, 2):
        raise ValueError(f"its action has {low.size} components: expected 1 or 2 per agent")
    cfg = cfg.replace(action_mode="fixed" if per_agent == 1 else "adaptive")
    has_scale = hasattr(cfg, "action_scale")
    unit = bool(np.all(low == -1.0) and np.all(high == 1.0))
    if has_scale and unit:
        abs_low, abs_high = action_bounds(cfg.replace(action_scale="absolute"), params)
        if not (np.allclose(abs_low, -1.0) and np.allclose(abs_high, 1.0)):
            cfg = cfg.replace(action_scale="normalized")
    return {"algo": algo, "form": form, "env_id": env_id, "observation": observation,
            "overrides": {k: v for k, v in (overrides or {}).items() if _jsonable(v)},
            "params": params.to_dict(), "config": cfg.to_dict(), "inferred": True}


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
        return True
    except TypeError:
        return False


class LearnedPolicy(Policy):
    """A trained network acting as a policy from its sidecar ``meta`` (see the module
    docstring): the observation of its training layout, its raw action (``_raw``, one row per
    agent (shared) or per copy (central)) read as the training env reads it and clipped into
    the admissible set of the evaluated params. Subclasses implement ``_raw(obs)``."""

    name = "learned"
    lemma = "(learned)"

    def __init__(self, meta: dict, name: str | None = None) -> None:
        super().__init__()
        form = meta.get("form")
        if form not in ("shared", "central"):
            raise ValueError(f"sidecar form = {form!r} is invalid: must be 'shared' or 'central'")
        self.meta = meta
        self.form = form
        self.local = form == "shared"
        self.train_params = VicsekParams.from_dict(meta["params"])
        self.train_config = train_config(meta["config"])
        self.residual = None
        if meta.get("residual") is not None:
            from agents.residual import check_residual

            self.residual = check_residual(meta["residual"])
            if self.train_config.action_scale != "normalized":
                raise ValueError("sidecar residual needs the training config's action_scale "
                                 f"= 'normalized', not {self.train_config.action_scale!r}")
        self.base: Policy | None = None
        if name is not None:
            self.name = name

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
        if self.residual is not None:
            from agents.residual import make_base

            # The controller the network corrects, planned on this episode's start, with
            # its target parameters (eps, alpha) as it had them in training.
            self.base = make_base(self.residual["base"],
                                  self.train_config.replace(uncertainty="uniform").resolved(params))
            self.base.reset(params, state, strict=False)

    def observation(self, state: VicsekState, aligned: np.ndarray, t: int) -> np.ndarray:
        """The model's input for B copies: (B n, obs_dim) shared; (B, n obs_dim) or (B, 4 n)
        central."""
        p = self.params
        B, n = state.headings.shape
        if self.form == "central" and self.meta.get("observation") == "state":
            return np.concatenate((state.positions.reshape(B, -1), state.headings, state.radii),
                                  axis=1).astype(np.float32)
        nb = neighbor_lists(state.positions, state.radii, p.box)
        obs = observe(state, aligned, nb, self.cfg, p, np.full(B, t, np.int64))
        return obs.reshape(B * n, -1) if self.form == "shared" else obs.reshape(B, -1)

    def _raw(self, obs: np.ndarray) -> np.ndarray:
        """The network's deterministic action for ``obs``, in the training env's terms."""
        raise NotImplementedError

    def _act(self, state: VicsekState, aligned: np.ndarray, t: int):
        B, n = state.headings.shape
        raw = self._raw(self.observation(state, aligned, t))
        a = np.asarray(raw, dtype=float).reshape(B, n, self.cfg.action_dim)
        if self.base is not None:
            from agents.residual import residual_actions

            u0, d0 = self.base.act(state, aligned, t)
            a_base = normalize_actions(u0, d0, self.cfg, self.params)
            a = residual_actions(a_base, a, self.residual["scale"])
            self._goal, self._tie = self.base._goal, self.base._tie
        # clip_actions reads the training layout: fixed/adaptive, absolute or normalised
        # ([-1, 1] components denormalised at the evaluated eta).
        u, delta, _ = clip_actions(a, self.cfg, self.params)
        # Policy convention: delta in (0, eta), so delta = eta (u forced to 0) is nudged in.
        delta = np.minimum(delta, self.params.eta * (1 - 1e-9))
        m = self.params.eta - delta
        return np.clip(u, -m, m), delta

    def adverse_sign(self, aligned: np.ndarray, u: np.ndarray) -> np.ndarray:
        """A correction of a controller (``residual``): the controller's tie sign, the side it
        fights (``agents.residual``); otherwise ``Policy.adverse_sign``."""
        if self.base is not None:
            return np.array(self._tie, dtype=float, copy=True)
        return super().adverse_sign(aligned, u)


class SB3Policy(LearnedPolicy):
    """A trained SB3 model acting as a policy (see the module docstring).

    Arguments: ``model`` (an SB3 ``BaseAlgorithm``), ``meta`` (the sidecar dict),
    ``deterministic`` (default True: the mean action).
    """

    name = "sb3"

    def __init__(self, model: Any, meta: dict, deterministic: bool = True,
                 name: str | None = None) -> None:
        super().__init__(meta, name)
        self.model = model
        self.deterministic = bool(deterministic)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", deterministic: bool = True,
             env_id: str | None = None, overrides: dict[str, Any] | None = None
             ) -> SB3Policy:
        """Load ``path`` (the .zip) and its sidecar: the sidecar and the zip's structure are
        validated first; then SB3 loads the zip, which runs pickle: trusted files only.
        Without a sidecar, ``env_id`` (and ``overrides``) give the env its metadata is built
        from (``infer_meta``); without either, ValueError."""
        p = _model_path(path)
        side = sidecar_path(p)
        if side.exists():
            meta = read_sidecar(side)
            algos = [meta.get("algo", "ppo")]
        elif env_id is None:
            raise ValueError(f"sb3 policy {str(p)!r} has no sidecar {str(side)!r}: {NO_SIDECAR}")
        else:
            meta = None
            algos = guess_algos(p)
        check_model_zip(p)
        sb3 = _sb3()
        model, errors = None, []
        for algo in algos:
            try:
                model = getattr(sb3, ALGOS[algo]).load(str(p), device=device)
                break
            except ImportError:
                raise
            except Exception as exc:  # SB3/torch/pickle errors of a malformed file
                errors.append(f"as {ALGOS[algo]}: {type(exc).__name__}: {str(exc)[:200]}")
        if model is None:
            raise ValueError(f"sb3 model {str(p)!r} could not be loaded ({'; '.join(errors)})")
        if meta is None:
            space = model.action_space
            try:
                meta = infer_meta(model.observation_space.shape, space.low, space.high, env_id,
                                  overrides, algo)
            except ValueError as exc:
                raise ValueError(f"sb3 model {str(p)!r} without a sidecar does not fit "
                                 f"{env_id}: {exc}") from None
        return cls(model, meta, deterministic=deterministic, name=f"sb3:{p.name}")

    def _raw(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return action

    def __repr__(self) -> str:
        return f"SB3Policy(form={self.form!r}, algo={self.meta.get('algo')!r})"


def _model_path(path: str | Path) -> Path:
    """The model file of ``path`` (".zip" added when only that exists); ValueError if none."""
    p = Path(path)
    if not p.exists() and p.with_suffix(".zip").exists():
        p = p.with_suffix(".zip")
    if not p.exists():
        raise ValueError(f"sb3 policy path {str(path)!r} does not exist")
    return p


def meta(rest: str) -> dict | None:
    """The validated sidecar of the model ``rest`` (a path), or None when it has none; reads
    JSON only."""
    side = sidecar_path(_model_path(rest))
    return read_sidecar(side) if side.exists() else None


def check(rest: str, env_given: bool = True) -> None:
    """ValueError when the model ``rest`` cannot be evaluated, without unpickling: a missing
    file, a bad sidecar, no sidecar and no env given, or a damaged zip."""
    p = _model_path(rest)
    side = sidecar_path(p)
    if side.exists():
        read_sidecar(side)
    elif not env_given:
        raise ValueError(f"the model has no sidecar {str(side)!r}: {NO_SIDECAR}")
    check_model_zip(p)


def load(spec: str | Path, **kwargs: Any) -> SB3Policy:
    """``SB3Policy.load`` of ``spec``: a path, or ``"sb3:PATH"``."""
    s = str(spec)
    if s.startswith(PREFIX + ":"):
        s = s[len(PREFIX) + 1:]
    return SB3Policy.load(s, **kwargs)


def _register() -> None:
    """Register ``load`` (with ``meta`` and ``check``) as the "sb3" loader of
    ``agents.load_policy`` (the agents hook)."""
    import agents

    if hasattr(agents, "register_loader"):
        agents.register_loader(PREFIX, load, meta=meta, check=check)


_register()
