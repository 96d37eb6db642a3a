"""Train a policy on a vicsek env with stable-baselines3 (CleanRL-style: one file, one run).

    python scripts/train_sb3.py --task order                  # the preset of a task (PPO)
    python scripts/train_sb3.py --task order --max-minutes 6  # the preset, a wall-clock cap
    python scripts/train_sb3.py --env-id vicsek/order-II-v0 --n 20 --total-timesteps 2000000
    python scripts/train_sb3.py --help                        # every argument, with its doc
    vicsek evaluate --policy sb3:runs/<run>/model.zip         # the saved model as a policy

Presets: ``--task NAME`` loads the PPO preset of that task from ``agents/presets/ppo_sb3.toml``
(``agents.presets.load_preset("sb3", NAME)``: env id, env overrides, hyperparameters,
timesteps); every flag given on the command line wins over the preset, and ``--overrides``
keys win over the preset's overrides.

Env: the id's own defaults (n, eta, max_steps, ...); ``--n``, ``--eta``, ``--max-steps`` and
``--overrides`` change them only when given. ``--action-scale normalized`` (default) trains on
actions in [-1, 1] (mapped by the env onto +-(eta - delta_i), and delta_i onto
[delta_min, eta) in adaptive mode), as Gymnasium's checker recommends; the sidecar records it
with every other override and the training command, so ``vicsek evaluate`` replays the policy
on the env it learned.

Forms: ``--form shared`` (default) trains one policy shared by all agents on the
array-native ``vicsek_env.envs.vec_env.VicsekVecEnv`` (B copies x n agents = B n slots; a
timestep is one agent-step), wrapped in SB3's ``VecMonitor``; ``--form central`` trains one
centralised agent on ``gymnasium.make("vicsek_env/<task>-v0")`` through SB3's
``make_vec_env`` (Monitor-wrapped; a timestep is one env step of all n agents).

Output, under ``runs/{env}__{exp}__{seed}__{time}/`` (``env`` = the id with "/" as "_"; a
new folder per run, ``..._2``, ``..._3`` for runs started in the same second):
TensorBoard event files and ``progress.csv`` (SB3's ``train/*``; ``rollout/ep_rew_mean`` and
``rollout/ep_len_mean`` (per agent in the shared form); ``rollout/success_rate``: the finished
episodes whose target set was reached at some step (the engine's ``reached``, the one
definition of success, ``is_success`` in the VecEnv's terminal infos), ``rollout/held_rate``
(in the target at the last step), ``rollout/phi_mean`` (mean phi over the episode's steps),
``rollout/log10_bound`` (log10 of the episode's path-probability lower bound of Lemma
`robust`); ``eval/*``: the learned policy's and, as flat lines, each baseline's evaluation),
``checkpoints/`` (every ``--checkpoint-every`` timesteps, with sidecars), ``model.zip`` +
``model.vicsek.json`` (the final model; ``agents.sb3_policy.load`` and ``vicsek evaluate
--policy sb3:PATH`` read them), ``args.json``, ``eval.csv`` (the evaluations),
``learning_curve.png`` and ``summary.json``. These are written atomically (a temp file
beside each, then renamed), so an interrupt never leaves a half-written one (progress.csv and
the event files are SB3's, appended and flushed row by row). Ctrl-C stops the
training and saves what was learned (model.zip, its sidecar, summary.json with
``"interrupted": true``, no final evaluation), says so in one line on stderr, exit 130.

Evaluation: every ``--eval-every`` timesteps the current model (deterministic) and, once,
each baseline of ``--baselines`` (names for ``agents.make``, plus "zero" and "random"
always available) run ``--eval-episodes`` episodes of ``--eval-steps`` steps (default: the
env's max_steps) on the training env's params from the same seeded initial states, under
uniform uncertainty b ~ U[-delta_i, delta_i], each policy choosing its own delta_i (the
learned one: the training delta). ``eval/success`` is the same definition as
``rollout/success_rate``: the target reached at some step t in [0, T].
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import io
import json
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

import agents
from agents.evaluate import check_env_id
from agents.sb3_policy import ALGOS
from vicsek_env.cli import (
    UsageError,
    check_output_dir,
    check_output_file,
    check_torch_device,
    fail,
    flag,
    new_run_dir,
    parse,
)
from vicsek_env.science.checkpoint import atomic_write, atomic_write_bytes

#: The program name of the one-line messages.
PROG = "train_sb3.py"
#: Seeds SB3 and RLlib accept (numpy's legacy global seed: 0 <= seed < 2**32).
SEED_LIMIT = 2**32

#: The choices of --algo: the SB3 algorithms agents.sb3_policy can load back.
Algo = Literal[tuple(ALGOS)]  # type: ignore[valid-type]


@dataclass
class EnvArgs:
    """The env and run-name options every training script shares (train_rllib.py too)."""

    env_id: str = "vicsek/order-II-v0"
    """registered PettingZoo id (`vicsek envs` lists them); the central form: its task's Gym id"""
    task: str | None = None
    """a task preset (agents/presets: order, disorder, spread, turn, disconnect): its env id, overrides and hyperparameters; flags given on the command line win"""
    exp_name: str = "ppo"
    """experiment name, part of the run directory"""
    seed: int = 1
    """seed of the env, the policy's initialisation and the evaluation episodes"""
    n: int | None = None
    """number of agents (None: the env id's own n)"""
    eta: float | None = None
    """uniform noise half-width eta (None: the env id's default)"""
    max_steps: int | None = None
    """episode length (truncation; None: the env id's own max_steps)"""
    action_scale: Literal["absolute", "normalized"] = "normalized"
    """normalized: actions in [-1, 1], mapped by the env onto +-(eta - delta_i) (and delta_i onto [delta_min, eta)); absolute: u_i (and delta_i) themselves"""
    overrides: str = "{}"
    """further env overrides as JSON, e.g. '{"K": 4, "egocentric": true}'"""
    max_minutes: float | None = None
    """stop training after this many minutes of wall time (None: only --total-timesteps / --iterations)"""

    def validate(self) -> None:
        """The env options, checked before any work (``vicsek_env.cli``'s hook): the id
        against the registry, the seed, and n, eta, max_steps and --overrides by resolving
        the env's params and config (nothing is built)."""
        check_env_args(self)


@dataclass
class Args(EnvArgs):
    algo: Algo = "ppo"
    """ppo, a2c (on-policy) or sac, td3, ddpg (off-policy)"""
    form: Literal["shared", "central"] = "shared"
    """shared: one policy for all agents on VicsekVecEnv; central: one agent for all n"""
    observation: Literal["local", "state"] = "local"
    """central form only: local (all n local observations) or state (the global state)"""
    num_copies: int = 16
    """B, copies of the system stepped together (shared form: B n slots)"""
    total_timesteps: int = 1_000_000
    """training budget in SB3 timesteps (shared form: agent-steps)"""
    learning_rate: float = 3e-4
    """optimizer learning rate"""
    n_steps: int = 32
    """PPO/A2C: steps per slot per rollout (rollout size n_steps x slots)"""
    batch_size: int = 1024
    """PPO/SAC/TD3 minibatch size"""
    n_epochs: int = 5
    """PPO: epochs per rollout"""
    gamma: float = 0.95
    """discount factor"""
    gae_lambda: float = 0.95
    """PPO/A2C: GAE lambda"""
    ent_coef: float = 0.0
    """PPO/A2C: entropy bonus"""
    clip_range: float = 0.2
    """PPO: clipping parameter of the surrogate objective"""
    log_std_init: float | None = None
    """initial log std of the Gaussian policy (None: -0.5 with normalized actions, std 0.6 of the range [-1, 1]; -1.5 with absolute ones)"""
    net_arch: str = "64,64"
    """hidden layer sizes of the policy and value networks"""
    torch_threads: int = 1
    """torch intra-op threads (the env is single-threaded)"""
    eval_every: int = 100_000
    """evaluate every this many timesteps (0: only at the end)"""
    eval_episodes: int = 8
    """episodes per evaluation (all run as one batch)"""
    eval_steps: int | None = None
    """steps per evaluation episode (None: the env's max_steps)"""
    baselines: str = "zero,random"
    """comma-separated baseline policies evaluated once, for comparison (agents.make names)"""
    checkpoint_every: int = 0
    """save a checkpoint every this many timesteps (0: none)"""
    runs_dir: str = "runs"
    """parent directory of the run directories"""
    figure: str | None = None
    """also write the learning curve PNG here (e.g. docs/figures/order.png)"""
    vicsek_evaluate: bool = True
    """at the end, also write the `vicsek evaluate` table of the model and baselines (CSV)"""
    progress: bool = True
    """show a progress bar (on stderr, and only when it is a terminal)"""
    device: str = "cpu"
    """torch device"""
    residual: str | None = None
    """a controller (agents.make name, e.g. lem3) whose action the learned one corrects: the env receives clip(a_controller + residual_scale a, -1, 1) in normalised actions (agents.residual), so training starts from the controller; shared form and --action-scale normalized only"""
    residual_scale: float = 1.0
    """scale of the learned correction in --residual mode, in (0, 2]"""
    init_model: str | None = None
    """start from this saved model (an SB3 zip of the same --algo and action layout) instead of a fresh network, e.g. to fine-tune on another reward; its network and hyperparameters are kept, --learning-rate, --gamma and --ent-coef apply"""

    def validate(self) -> None:
        """Every option checked before any work (before the run directory is created):
        raises ``UsageError`` (one line naming the flag, the value, what is allowed)."""
        params, _ = check_env_args(self)
        for name in ("num_copies", "total_timesteps", "n_steps", "n_epochs", "torch_threads",
                     "eval_episodes"):
            need_int(self, name, 1)
        for name in ("eval_every", "checkpoint_every"):
            need_int(self, name, 0)
        need_int(self, "batch_size", 2 if self.algo == "ppo" else 1,
                 "an integer >= 2 (PPO)" if self.algo == "ppo" else None)
        if self.eval_steps is not None:
            need_int(self, "eval_steps", 1)
        need_real(self, "learning_rate", lambda x: x > 0, "a finite number > 0")
        for name in ("gamma", "gae_lambda"):
            need_real(self, name, lambda x: 0 <= x <= 1, "a number in [0, 1]")
        need_real(self, "ent_coef", lambda x: x >= 0, "a finite number >= 0")
        need_real(self, "clip_range", lambda x: x > 0, "a finite number > 0")
        if self.log_std_init is not None:
            need_real(self, "log_std_init", lambda x: True, "a finite number or None")
        if self.algo == "ppo":
            slots = self.num_copies * (params.n if self.form == "shared" else 1)
            if self.n_steps * slots < 2:
                raise UsageError(f"--n-steps {self.n_steps!r} is invalid with {slots} slot: "
                                 "PPO needs a rollout of at least 2 steps (n_steps x slots)")
        check_net_arch("net_arch", self.net_arch)
        check_baselines("baselines", self.baselines)
        check_device("device", self.device, allow_auto=True)
        check_residual(self)
        check_init_model(self)
        check_output_dir("--runs-dir", self.runs_dir)
        if self.figure is not None:
            check_output_file("--figure", self.figure)


# ---- arguments: the dataclass through vicsek_env.cli.parse (tyro), then the preset ---------

def given_fields(argv: list[str], cls: type) -> set[str]:
    """The fields of the dataclass ``cls`` that ``argv`` sets explicitly (``--field-name``,
    ``--field-name=V``, ``--no-field-name``): the ones a preset must not change."""
    names = {f.name for f in dataclasses.fields(cls)}
    out: set[str] = set()
    for a in argv:
        if not a.startswith("--"):
            continue
        name = a[2:].partition("=")[0].replace("-", "_")
        if name not in names and name.startswith("no_") and name[3:] in names:
            name = name[3:]
        if name in names:
            out.add(name)
    return out


def overrides_dict(text: str) -> dict[str, Any]:
    """``--overrides`` as a dict (UsageError: not JSON, or not a JSON object)."""
    try:
        value = json.loads(text)
    except (json.JSONDecodeError, TypeError) as exc:
        raise UsageError(f"--overrides {text!r} is invalid: not JSON ({exc}); give a JSON "
                         """object, e.g. '{"K": 4}'""") from None
    if not isinstance(value, dict):
        raise UsageError(f"--overrides {text!r} is invalid: must be a JSON object, e.g. "
                         """'{"K": 4}'""")
    return value


def apply_preset(args: Any, preset: dict[str, Any], given: set[str]) -> Any:
    """``args`` with the preset's values for every field not in ``given`` (the flags of the
    command line win); the preset's env overrides go under ``--overrides`` (its keys win)."""
    fields = {f.name for f in dataclasses.fields(args)}
    changes: dict[str, Any] = {}
    for k, v in preset.items():
        if k in ("overrides", "description") or k not in fields or k in given:
            continue
        changes[k] = ",".join(map(str, v)) if k == "net_arch" else v
    mine = overrides_dict(args.overrides)
    changes["overrides"] = json.dumps({**preset.get("overrides", {}), **mine})
    return dataclasses.replace(args, **changes)


def preset_args(args: Any, argv: list[str], framework: str) -> Any:
    """``args`` under ``--task``'s preset of ``framework`` (UsageError: a bad task, preset or
    --overrides)."""
    if args.task is None:
        return args
    from agents.presets import load_preset

    overrides_dict(args.overrides)  # a bad --overrides is named as such, not as the task
    try:
        preset = load_preset(framework, args.task)
    except ValueError as exc:
        raise UsageError(f"--task {args.task!r} is invalid: {exc}") from None
    return apply_preset(args, preset, given_fields(argv, type(args)))


def resolve_args(args: Any, argv: list[str], framework: str, prog: str) -> Any:
    """Apply ``--task``'s preset of ``framework`` to the parsed ``args`` (a bad task or
    preset: one line on stderr, exit 2)."""
    try:
        return preset_args(args, argv, framework)
    except ValueError as exc:
        fail(prog, str(exc))


def checked_args(cls: type, argv: list[str], framework: str, prog: str,
                 description: str | None = None) -> Any:
    """``cls`` from the command line (a value tyro cannot parse: one line, exit 2), under
    ``--task``'s preset, validated (its ``validate()``): a ``ValueError`` otherwise, before
    any work."""
    args = parse(cls, argv, prog=prog, description=description)
    args = preset_args(args, argv, framework)
    args.validate()
    return args


def parse_args(argv: list[str] | None = None) -> Args:
    """``Args`` from the command line: ``--field-name VALUE`` per field, help = its docstring;
    with ``--task``, the task's preset under the flags given; then every option validated
    (``Args.validate``): a bad one is one line on stderr and exit 2, before any work."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return checked_args(Args, argv, "sb3", PROG, (__doc__ or "").split("\n\n")[0])
    except ValueError as exc:
        fail(PROG, str(exc))


# ---- validation (before any work) ----------------------------------------------------------

def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def need_int(args: Any, name: str, low: int, allowed: str | None = None) -> None:
    """UsageError unless ``args.<name>`` is an integer >= ``low``."""
    value = getattr(args, name)
    if not _is_int(value) or value < low:
        raise UsageError(f"{flag(name)} {value!r} is invalid: must be "
                         f"{allowed or f'an integer >= {low}'}")


def need_real(args: Any, name: str, ok, allowed: str) -> None:
    """UsageError unless ``args.<name>`` is a finite number with ``ok(value)``."""
    value = getattr(args, name)
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or not ok(value)):
        raise UsageError(f"{flag(name)} {value!r} is invalid: must be {allowed}")


#: Keywords the env classes take beside the params' and config's (not resolved).
ENV_CLASS_KEYWORDS = ("method", "render_mode", "threads")


def _resolved(env_id: str, overrides: dict[str, Any]):
    from vicsek_env.registry import resolve

    kw = {k: v for k, v in overrides.items() if k not in ENV_CLASS_KEYWORDS}
    params, config = resolve(env_id, **kw)
    config.resolved(params)
    return params, config


def _why(exc: Exception) -> str:
    return " ".join(str(exc).split())


def check_env_args(args: Any):
    """(VicsekParams, ControlConfig) of the run, or UsageError naming the bad flag: the env
    id, --exp-name, --seed, --max-minutes, --n / --eta / --max-steps (each resolved alone on
    the id) and --overrides (resolved with the rest). Builds nothing."""
    check_env_id("--env-id", args.env_id)
    name = args.exp_name
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise UsageError(f"--exp-name {name!r} is invalid: must be a non-empty name without "
                         "'/' (part of the run directory)")
    need_int(args, "seed", 0, "an integer in [0, 2**32) (numpy's seed range), e.g. 1")
    if args.seed >= SEED_LIMIT:
        raise UsageError(f"--seed {args.seed!r} is invalid: must be an integer in [0, 2**32)")
    if args.max_minutes is not None:
        need_real(args, "max_minutes", lambda x: x > 0, "a finite number of minutes > 0, or None")
    extra = overrides_dict(args.overrides)
    base = {"action_scale": args.action_scale}
    for key in ("n", "eta", "max_steps"):
        value = getattr(args, key)
        if value is None:
            continue
        try:
            _resolved(args.env_id, {**base, key: value})
        except ValueError as exc:
            raise UsageError(f"{flag(key)} {value!r} is invalid for {args.env_id}: "
                             f"{_why(exc)}") from None
    try:
        return _resolved(args.env_id, env_overrides(args))
    except ValueError as exc:
        given = [f"{flag(k)} {getattr(args, k)!r}" for k in ("n", "eta", "max_steps")
                 if getattr(args, k) is not None]
        what = (f"--overrides {args.overrides!r}" if extra
                else " ".join(given) or f"--action-scale {args.action_scale!r}")
        raise UsageError(f"{what} is invalid for {args.env_id}"
                         + (f" with {' '.join(given)}" if extra and given else "")
                         + f": {_why(exc)}") from None


def check_net_arch(name: str, text: str) -> list[int]:
    """The hidden layer sizes of ``--net-arch`` ('64,64'), or UsageError."""
    sizes = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            size = int(part)
        except ValueError:
            size = 0
        if size < 1:
            raise UsageError(f"{flag(name)} {text!r} is invalid: must be comma-separated "
                             "integer layer sizes >= 1, e.g. 64,64")
        sizes.append(size)
    return sizes


def check_baselines(name: str, text: str) -> list[str]:
    """The baseline names of ``--baselines``, each one ``agents.make`` builds, or UsageError."""
    names = [b.strip() for b in str(text).split(",") if b.strip()]
    for b in names:
        try:
            agents.make(b)
        except ValueError as exc:
            raise UsageError(f"{flag(name)} {text!r} is invalid: {b!r}: {_why(exc)}"
                             ) from None
    return names


def check_device(name: str, value: str, allow_auto: bool = False) -> None:
    """UsageError unless ``value`` is a torch device string (cpu, cuda, cuda:0, ...; 'auto'
    with ``allow_auto``): ``vicsek_env.cli.check_torch_device``, with torch imported only
    for a string other than cpu, auto and plain cuda."""
    if value in ("cpu", "cuda") or (allow_auto and value == "auto"):
        return
    check_torch_device(flag(name), value,
                       examples="cpu, cuda, cuda:0" + (", auto" if allow_auto else ""))


def check_residual(args: Args) -> None:
    """UsageError for a bad --residual / --residual-scale: an unknown name, a scale outside
    (0, 2], a scale without --residual, the central form or absolute actions, or a
    controller whose preconditions fail on the env's parameters."""
    if args.residual is None:
        if args.residual_scale != 1.0:
            raise UsageError(f"--residual-scale {args.residual_scale} is invalid without "
                             "--residual")
        return
    from agents.residual import check_residual as check
    from agents.residual import make_base

    try:
        check({"base": args.residual})
    except ValueError as exc:
        raise UsageError(f"--residual {args.residual!r} is invalid: "
                         f"{str(exc).split(': ', 1)[-1]}") from None
    try:
        check({"base": args.residual, "scale": args.residual_scale})
    except ValueError:
        raise UsageError(f"--residual-scale {args.residual_scale} is invalid: must be a "
                         "number in (0, 2]") from None
    if args.form != "shared" or args.action_scale != "normalized":
        raise UsageError(f"--residual {args.residual!r} is invalid with --form {args.form} "
                         f"--action-scale {args.action_scale}: needs the shared form and "
                         "normalized actions")
    from vicsek_env.registry import resolve

    try:
        params, config = resolve(args.env_id, **env_overrides(args))
        make_base(args.residual, config).check(params)
    except ValueError as exc:
        raise UsageError(f"--residual {args.residual!r} is invalid on {args.env_id}: "
                         f"{exc}") from None


def _zip_data(path: Path) -> dict:
    """The JSON ``data`` member of an SB3 zip (reads no pickle), or UsageError."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError, UnicodeDecodeError) as exc:
        data = exc
    if not isinstance(data, dict):
        raise UsageError(f"--init-model {str(path)!r} is invalid: its 'data' member is not "
                         "stable-baselines3's JSON")
    return data


def _zip_algos(data: dict) -> set[str] | None:
    """The --algo values an SB3 zip's ``data`` fits, from its policy class's module (SAC and
    TD3/DDPG have their own; PPO and A2C share ActorCriticPolicy, and only PPO saves
    n_epochs); None when it names no known policy class."""
    pc = data.get("policy_class")
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    if ".sac." in module:
        return {"sac"}
    if ".td3." in module:
        return {"td3", "ddpg"}
    if module == "stable_baselines3.common.policies":
        return {"ppo"} if "n_epochs" in data else {"a2c"}
    return None


def _zip_shape(data: dict, name: str) -> tuple | None:
    shape = data.get(name, {}).get("_shape") if isinstance(data.get(name), dict) else None
    return tuple(shape) if isinstance(shape, list) else None


def check_init_model(args: Args) -> None:
    """UsageError (one line, before any folder exists) unless ``--init-model`` is a saved
    stable-baselines3 model this run can continue: an existing file that passes the check of
    ``vicsek evaluate --policy sb3:PATH`` (``agents.sb3_policy.check``: its sidecar if it has
    one, the zip's structure and CRCs; no unpickling), of the run's ``--algo`` (its sidecar's
    algo, else its policy class) and with the observation and action shapes of the run's env
    (the zip's JSON against the env built here, which writes nothing)."""
    if args.init_model is None:
        return
    value = args.init_model
    what = f"--init-model {value!r} is invalid"
    path = Path(value)
    if not path.is_file():
        raise UsageError(f"{what}: no such file")
    from agents import sb3_policy

    try:
        sb3_policy.check(str(path), env_given=True)  # a plain SB3 zip (no sidecar) is fine
        side = sb3_policy.sidecar_path(path)
        algos = ({sb3_policy.read_sidecar(side).get("algo", "ppo")} if side.exists()
                 else None)
    except ValueError as exc:
        raise UsageError(f"{what}: {_why(exc)}") from None
    data = _zip_data(path)
    algos = algos or _zip_algos(data)
    if algos is not None and args.algo not in algos:
        names = "/".join(ALGOS[a] for a in sorted(algos))
        raise UsageError(f"{what}: it is a {names} model, not --algo {args.algo} "
                         f"({ALGOS[args.algo]})")
    obs, act = _zip_shape(data, "observation_space"), _zip_shape(data, "action_space")
    if obs is None or act is None:
        raise UsageError(f"{what}: its 'data' member records no observation or action space")
    venv, _, _ = build_env(args, env_overrides(args))
    try:
        want = (tuple(venv.observation_space.shape), tuple(venv.action_space.shape))
    finally:
        venv.close()
    if (obs, act) != want:
        raise UsageError(f"{what}: its spaces {obs} -> {act} differ from the env's "
                         f"{want[0]} -> {want[1]} ({args.env_id}, --form {args.form}): it was "
                         "trained on another env, form or overrides")


def residual_meta(args: Any) -> dict[str, Any]:
    """The sidecar's residual entry of the run ({"residual": {...}}), or {} without one."""
    if not getattr(args, "residual", None):
        return {}
    return {"residual": {"base": args.residual, "scale": args.residual_scale}}


def command_line(script: str, argv: list[str] | None) -> str:
    """The shell command that reproduces this run (``python scripts/<script> ARGS``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return " ".join(["python", f"scripts/{script}", *map(shlex.quote, argv)])


# ---- env and policy pieces -----------------------------------------------------------------

def env_overrides(args: EnvArgs) -> dict[str, Any]:
    """The env keyword overrides the run trains (and evaluates) with: only what was given
    (the id's own n, eta and max_steps otherwise), plus the action scale."""
    kw: dict[str, Any] = {}
    for name in ("n", "eta", "max_steps"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    kw["action_scale"] = args.action_scale
    kw.update(overrides_dict(args.overrides))
    return kw


def build_env(args: Args, overrides: dict[str, Any]):
    """(SB3 VecEnv with episode statistics, VicsekParams, ControlConfig) of the run: the
    shared form in ``VecMonitor``, the central form Monitor-wrapped by ``make_vec_env``."""
    if args.form == "shared":
        from stable_baselines3.common.vec_env import VecMonitor

        from vicsek_env.envs.vec_env import VicsekVecEnv

        if not getattr(args, "residual", None):
            venv = VicsekVecEnv(args.env_id, args.num_copies, seed=args.seed, **overrides)
            return VecMonitor(venv), venv.params, venv.config
        from agents.residual import inner_uncertainty, residual_vec_env

        # The residual form may train against the adversary of its controller's goal: the
        # env is built without it and the wrapper installs it (agents.residual).
        modes = overrides.get("uncertainty")
        kw = {**overrides, **({} if modes is None
                              else {"uncertainty": inner_uncertainty(modes, args.num_copies)})}
        venv = VicsekVecEnv(args.env_id, args.num_copies, seed=args.seed, **kw)
        venv = residual_vec_env(venv, args.residual, args.residual_scale, modes)
        return VecMonitor(venv), venv.venv.params, venv.venv.config
    if args.form == "central":
        from stable_baselines3.common.env_util import make_vec_env

        import vicsek_env.envs  # noqa: F401  (registers the Gymnasium ids)
        from vicsek_env.registry import gym_id

        kw = {**overrides, "observation": args.observation}
        venv = make_vec_env(gym_id(args.env_id), n_envs=args.num_copies, seed=args.seed,
                            env_kwargs=kw)
        inner = venv.envs[0].unwrapped
        return venv, inner.params, inner.config
    raise ValueError(f"--form = {args.form!r} is invalid: must be 'shared' or 'central'")


def build_model(args: Args, venv, n_agents: int = 1):
    """The model of the run, new or ``--init-model`` loaded (UsageError, one line, when
    that zip passes ``check_init_model`` but cannot be loaded: built before the run folder
    exists, so such a failure leaves nothing behind). Its logger is set by the caller."""
    import stable_baselines3 as sb3

    if args.algo not in ALGOS:
        raise ValueError(f"--algo = {args.algo!r} is invalid: must be one of {list(ALGOS)}")
    arch = [int(x) for x in args.net_arch.split(",") if x.strip()]
    log_std = args.log_std_init if args.log_std_init is not None else (
        -0.5 if args.action_scale == "normalized" else -1.5)
    # The shared form's VecMonitor reports one episode per slot (n per copy): a window of
    # 100 n slot-episodes is the last 100 episodes, as SB3's default is for one agent.
    common: dict[str, Any] = {"learning_rate": args.learning_rate, "gamma": args.gamma,
                              "seed": args.seed, "device": args.device, "verbose": 0,
                              "stats_window_size": 100 * max(n_agents, 1)}
    if args.algo in ("ppo", "a2c"):
        kw = {"n_steps": args.n_steps, "gae_lambda": args.gae_lambda,
              "ent_coef": args.ent_coef,
              "policy_kwargs": {"net_arch": arch, "log_std_init": log_std}}
        if args.algo == "ppo":
            kw.update(batch_size=args.batch_size, n_epochs=args.n_epochs,
                      clip_range=args.clip_range)
    else:
        kw = {"batch_size": args.batch_size, "policy_kwargs": {"net_arch": arch},
              "learning_starts": 1000, "buffer_size": 200_000}
    cls = getattr(sb3, ALGOS[args.algo])
    if args.init_model:
        if not Path(args.init_model).is_file():
            raise ValueError(f"--init-model = {args.init_model!r} is invalid: no such file")
        keep = {"learning_rate": args.learning_rate, "gamma": args.gamma}
        if args.algo in ("ppo", "a2c"):
            keep["ent_coef"] = args.ent_coef
        try:
            model = cls.load(args.init_model, env=venv, device=args.device,
                             custom_objects=keep)
        except Exception as exc:  # noqa: BLE001 - unpickling a foreign zip raises anything
            why = (str(exc).strip().splitlines() or [""])[0]
            raise UsageError(f"--init-model {args.init_model!r} is invalid: it cannot be "
                             f"loaded ({type(exc).__name__}: {why})") from None
        if (model.observation_space.shape != venv.observation_space.shape
                or model.action_space.shape != venv.action_space.shape):
            raise ValueError(f"--init-model = {args.init_model!r} is invalid: its spaces "
                             f"{model.observation_space.shape} -> {model.action_space.shape} "
                             f"differ from the env's {venv.observation_space.shape} -> "
                             f"{venv.action_space.shape}")
    else:
        model = cls("MlpPolicy", venv, **common, **kw)
    return model


#: ln 10: log10 of a natural-log probability.
LN10 = math.log(10.0)


class EpisodeStats:
    """The finished episodes' success figures, from the env's terminal infos: one entry per
    episode (the shared form's n slots of a copy end together with the same copy figures,
    so only its first slot, index % n == 0, is read). Keys: ``is_success`` (reached at some
    step: the one definition), ``held``, ``phi_mean``, ``log_path_prob`` (-> log10_bound)."""

    KEYS = {"success_rate": "is_success", "held_rate": "held", "phi_mean": "phi_mean",
            "log10_bound": "log_path_prob"}

    def __init__(self, slots_per_episode: int = 1, window: int = 100) -> None:
        self.every = max(int(slots_per_episode), 1)
        self.buf = {k: collections.deque(maxlen=window) for k in self.KEYS}
        self.episodes = 0

    def add(self, dones: np.ndarray, infos: list[dict]) -> None:
        """Record the episodes that ended in this step (``dones`` (N,), ``infos`` N dicts)."""
        for idx in np.flatnonzero(dones):
            if idx % self.every:
                continue
            info = infos[idx]
            self.episodes += 1
            for name, key in self.KEYS.items():
                v = info.get(key, info.get("success") if key == "is_success" else None)
                if v is None:
                    continue
                v = float(v)
                if name == "log10_bound":
                    v /= LN10
                self.buf[name].append(v)

    def means(self) -> dict[str, float]:
        """The mean of each figure over the window (those seen at least once)."""
        return {k: float(np.mean(b)) for k, b in self.buf.items() if len(b)}


def rollout_metrics(policy, params, config, episodes: int, steps: int, seed: int) -> dict:
    """Run ``policy`` on ``episodes`` copies for ``steps`` steps through the control engine
    (``agents.rollout.policy_engine``: adaptive, uniform b, each policy its own delta_i).
    ``success``: the fraction whose target set was reached at some step t in [0, steps]
    (the engine's ``reached``, the one definition); ``held``: in the target at the last step;
    ``mean_phi``, ``mean_d_theta``: over steps 1..T and copies; ``return``: mean return per
    agent (the env's reward); ``final_phi``; ``steps_to_target``: mean first hit over the
    successes (NaN if none); ``log10_bound``: log10 of the path-probability lower bound at
    the first hit, mean over the successes (NaN if none)."""
    from agents.rollout import drive, policy_engine

    # Policies act in absolute (u, delta): the engine must not read them as normalised.
    cfg = config.replace(action_scale="absolute") if hasattr(config, "action_scale") else config
    engine = policy_engine(policy, params, episodes, "uniform", config=cfg, observe=True,
                           max_steps=steps)
    rng = np.random.default_rng(seed)
    engine.reset(rng)
    phi = np.zeros(episodes)
    arc = np.zeros(episodes)
    ret = np.zeros(episodes)
    log_p_hit = np.where(engine.reached, 0.0, math.nan)  # (B,) at the first hit
    last: dict[str, Any] = {}

    def on_step(t: int, u: np.ndarray, delta: np.ndarray, r) -> None:
        phi[:] += r.phi
        arc[:] += r.d_theta
        ret[:] += r.rewards.mean(axis=1)
        new = r.first_hit == t + 1
        log_p_hit[new] = engine.log_prob[new]
        last["r"] = r

    drive(policy, engine, rng, steps, on_step, strict=False)
    r = last["r"]
    ok = engine.reached
    return {"mean_phi": float(phi.mean() / steps), "mean_d_theta": float(arc.mean() / steps),
            "success": float(ok.mean()), "held": float(r.in_target.mean()),
            "return": float(ret.mean()), "final_phi": float(r.phi.mean()),
            "steps_to_target": float(engine.first_hit[ok].mean()) if ok.any() else math.nan,
            "log10_bound": float(np.nanmean(log_p_hit[ok]) / LN10) if ok.any() else math.nan}


def evaluate(policies: dict[str, Any], params, config, episodes: int, steps: int,
             seed: int) -> dict[str, dict]:
    """Metrics of each policy (see ``rollout_metrics``); a policy whose preconditions fail
    on these params gets {"error": message}."""
    out = {}
    for name, pol in policies.items():
        try:
            out[name] = rollout_metrics(pol, params, config, episodes, steps, seed)
        except ValueError as exc:
            out[name] = {"error": str(exc)}
    return out


def vicsek_evaluate_table(model_path: Path, baselines: list[str], env_id: str,
                          overrides: dict[str, Any], episodes: int, seed: int,
                          path: Path) -> list[dict] | str:
    """The final table of ``vicsek evaluate`` (``agents.evaluate``: success, steps to target
    against the lemma's bound, return, log path-probability) for ``sb3:model_path`` and the
    baselines on ``env_id``, written to ``path``. Its episodes run the evaluation's own
    horizon rules, so they complement (not replace) the equal-horizon metrics above. The
    policies act in absolute (u, delta) (the learned one is denormalised by its loader), so
    the env runs without the training's action scale."""
    try:
        from agents.evaluate import evaluate as vicsek_evaluate
        from agents.evaluate import summarise, write_csv
    except ImportError as exc:
        return f"agents.evaluate not available: {exc}"
    env_kw = {k: v for k, v in overrides.items() if k != "action_scale"}
    eps, skipped = vicsek_evaluate([f"sb3:{model_path}", *baselines], [env_id],
                                   [seed + k for k in range(episodes)], env_kw,
                                   pairing="all", log=lambda *a: None)
    rows = summarise(eps)
    for spec, _, reason in skipped:
        rows.append({"policy": spec, "env_id": env_id, "note": f"skipped: {reason[:200]}"})
    write_csv(rows, path, columns=list(dict.fromkeys(k for r in rows for k in r)))
    return rows


def write_json(path: Path, data: Any) -> Path:
    """``data`` as indented JSON at ``path``, atomically (the old file or the whole new one)."""
    return atomic_write_bytes(path, json.dumps(data, indent=2, default=str).encode())


def save_zip(model, path: Path) -> Path:
    """``model.save`` onto ``path`` atomically (``checkpoint.atomic_write``: a temp file
    beside it, fsynced, renamed over; a failure or an interrupt midway removes it and leaves
    what was at ``path`` before, whole). SB3 is given the open file, so it adds no ".zip",
    and the temp name does not end in .zip, so no ``*.zip`` glob sees it."""
    return atomic_write(path, model.save)


def save_model(model, path: Path, args: Args, overrides, params, config,
               command: str | None = None) -> Path:
    """Save ``model`` at ``path`` (an SB3 zip) with its sidecar, each atomically.

    Order: the sidecar first, then the zip. ``agents.sb3_policy.load`` reads the sidecar,
    then the zip, so a reader never finds a model.zip without its sidecar (a new zip becomes
    visible only after its sidecar is complete), while a sidecar without its zip is refused
    as a missing model. What the loader uses of the sidecar (algo, form, env, params,
    config) is the same for every save of one run: only its "timesteps" can run ahead of an
    older zip it replaces, for the instant between the two renames. If the zip's save fails,
    the sidecar is put back as it was (or removed when there was none)."""
    from agents.sb3_policy import sidecar_path, write_sidecar

    path = Path(path)
    extra = {"timesteps": int(model.num_timesteps), "task": args.task, "seed": args.seed,
             **residual_meta(args)}
    if command is not None:
        extra["command"] = command
    side = sidecar_path(path)
    before = side.read_bytes() if side.is_file() else None
    write_sidecar(path, algo=args.algo, form=args.form, env_id=args.env_id,
                  overrides=overrides, params=params, config=config,
                  observation=args.observation, extra=extra)
    try:
        save_zip(model, path)
    except BaseException:
        if before is None:
            side.unlink(missing_ok=True)
        else:
            atomic_write_bytes(side, before)
        raise
    return path


def plot_curve(rows: list[dict], baselines: dict[str, dict], path: Path, title: str,
               metric: str = "mean_phi") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.2), dpi=100)
    x = [r["timesteps"] for r in rows]
    ax.plot(x, [r[metric] for r in rows], "o-", label="learned", color="C0")
    for k, (name, m) in enumerate(baselines.items()):
        if metric in m:
            ax.axhline(m[metric], ls="--", color=f"C{k + 1}", label=name)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(metric.replace("_", " "))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()  # written whole, atomically: the format from the suffix, as savefig
    fig.savefig(buf, format=Path(path).suffix.lstrip(".").lower() or None)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# ---- the run -------------------------------------------------------------------------------

class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``train``'s learning, raised after the model learned so far was saved
    (model.zip, its sidecar, summary.json with ``"interrupted": true``): ``summary`` is that
    summary. A KeyboardInterrupt still, so a caller that trains in a loop stops there."""

    def __init__(self, summary: dict) -> None:
        super().__init__(f"interrupted at {summary['timesteps']} timesteps")
        self.summary = summary


def train(args: Args, command: str | None = None) -> dict:
    """Train, evaluate, save. Returns a summary dict (also written as summary.json).
    ``command``: the command line recorded in the sidecar (default: this process's).

    Ctrl-C (KeyboardInterrupt) while learning stops it and saves what was learned as a
    finished run does (model.zip and sidecar, eval.csv, learning_curve.png, summary.json),
    without the final evaluations (``"interrupted": true``, ``"final"``: the last evaluation
    made, or None), then raises ``TrainingInterrupted``. A second Ctrl-C while saving aborts
    the save; every file is written atomically, so none is left half-written."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    from agents.sb3_policy import SB3Policy

    args.validate()  # every option, before the run directory exists
    command = command or command_line("train_sb3.py", None)
    torch.set_num_threads(max(1, args.torch_threads))
    overrides = env_overrides(args)
    # The env and the model first: neither writes anything, and a model that cannot be
    # loaded is refused before the run folder exists.
    venv, params, config = build_env(args, overrides)
    n_slots = params.n if args.form == "shared" else 1
    try:
        model = build_model(args, venv, n_slots)
    except BaseException:
        venv.close()
        raise
    # A fresh folder, never shared with a run started in the same second (..._2, ...);
    # its name is also the TensorBoard run's (the event files are written in it).
    run_dir = new_run_dir(args.runs_dir, args.env_id, args.exp_name, args.seed)
    run_name = run_dir.name
    (run_dir / "checkpoints").mkdir()
    write_json(run_dir / "args.json", {**dataclasses.asdict(args), "command": command})
    model.set_logger(configure(str(run_dir), ["tensorboard", "csv"]))
    steps = args.eval_steps or config.max_steps
    eval_seed = args.seed + 10_000
    names = [b.strip() for b in args.baselines.split(",") if b.strip()]
    base = evaluate({b: agents.make(b) for b in names}, params, config,
                    args.eval_episodes, steps, eval_seed)
    meta = {"algo": args.algo, "form": args.form, "observation": args.observation,
            "env_id": args.env_id, "overrides": overrides,
            "params": params.to_dict(), "config": config.to_dict(), **residual_meta(args)}
    rows: list[dict] = []
    csv_path = run_dir / "eval.csv"
    stats = EpisodeStats(n_slots)

    def do_eval() -> dict:
        pol = SB3Policy(model, meta)
        m = rollout_metrics(pol, params, config, args.eval_episodes, steps, eval_seed)
        row = {"timesteps": int(model.num_timesteps), "wall_s": time.time() - t_start, **m}
        rows.append(row)
        for k, v in m.items():
            model.logger.record(f"eval/{k}", v)
        for b, bm in base.items():
            for k, v in bm.items():
                if isinstance(v, float):
                    model.logger.record(f"eval/{b}/{k}", v)
        model.logger.dump(model.num_timesteps)
        buf = io.StringIO(newline="")  # the whole table, replaced atomically
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        atomic_write_bytes(csv_path, buf.getvalue().encode())
        return row

    class Periodic(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_eval = args.eval_every or math.inf
            self.next_ckpt = args.checkpoint_every or math.inf
            self.deadline = (t_start + 60.0 * args.max_minutes if args.max_minutes
                             else math.inf)
            self.stopped_by_clock = False
            self.bar = None

        def _on_training_start(self) -> None:
            if args.eval_every:
                do_eval()  # the untrained policy: the curve's first point
            if args.progress:
                from tqdm import tqdm

                self.bar = tqdm(total=args.total_timesteps, unit="step", unit_scale=True,
                                desc=run_name[:40], mininterval=2.0, file=sys.stderr,
                                disable=not sys.stderr.isatty())

        def _on_step(self) -> bool:
            stats.add(self.locals["dones"], self.locals["infos"])
            t = self.model.num_timesteps
            if self.bar is not None:
                self.bar.update(t - self.bar.n)
            if t >= self.next_eval:
                row = do_eval()
                if self.bar is not None:
                    self.bar.set_postfix(success=f"{row['success']:.2f}")
                self.next_eval += args.eval_every
            if t >= self.next_ckpt:
                save_model(self.model, run_dir / "checkpoints" / f"model_{t}.zip", args,
                           overrides, params, config, command)
                self.next_ckpt += args.checkpoint_every
            if time.time() >= self.deadline:
                self.stopped_by_clock = True
                return False  # --max-minutes: stop here, keep what was learned
            return True

        def _on_rollout_end(self) -> None:
            # recorded here, dumped by SB3 with its rollout/* at the end of the iteration;
            # SB3 records its own rollout/success_rate from the same is_success after this
            for k, v in stats.means().items():
                self.logger.record(f"rollout/{k}", v)

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()
                self.bar = None

    t_start = time.time()
    periodic = Periodic()
    interrupted = False
    try:
        model.learn(total_timesteps=args.total_timesteps, callback=periodic)
    except KeyboardInterrupt:
        # Ctrl-C: keep what was learned; SB3 skipped the callback's end, so close it here.
        interrupted = True
        periodic._on_training_end()
    train_s = time.time() - t_start
    if not interrupted:  # interrupted: no final evaluation, the user asked to stop
        try:
            do_eval()
        except KeyboardInterrupt:  # in the final evaluation: the model is saved all the same
            interrupted = True
    final = rows[-1] if rows else None
    model_path = save_model(model, run_dir / "model.zip", args, overrides, params, config,
                            command)
    title = f"{args.env_id} n={params.n} eta={params.eta:g} ({args.algo}, {args.form})"
    metric = "mean_d_theta" if config.task == "spread" else "mean_phi"
    if rows:
        plot_curve(rows, base, run_dir / "learning_curve.png", title, metric)
        if args.figure:
            plot_curve(rows, base, Path(args.figure), title, metric)
    summary = {"run_dir": str(run_dir), "model": str(model_path), "train_s": train_s,
               "timesteps": int(model.num_timesteps), "interrupted": interrupted,
               "stopped_by_clock": periodic.stopped_by_clock,
               "command": command, "env_id": args.env_id, "overrides": overrides,
               "episodes": stats.episodes, "rollout": stats.means(), "final": final,
               "baselines": base}
    if args.vicsek_evaluate and not interrupted:
        try:
            summary["vicsek_evaluate"] = vicsek_evaluate_table(
                model_path, names, args.env_id, overrides, args.eval_episodes, eval_seed,
                run_dir / "vicsek_evaluate.csv")
        except KeyboardInterrupt:  # the model is saved: write the summary all the same
            summary["vicsek_evaluate"] = "interrupted"
            summary["interrupted"] = interrupted = True
    write_json(run_dir / "summary.json", summary)
    venv.close()
    if interrupted:
        raise TrainingInterrupted(summary)
    return summary


#: The exit status of a run stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        summary = train(args, command_line("train_sb3.py", argv))
    except UsageError as exc:  # found only when the model is loaded, before any folder
        fail(PROG, str(exc))
    except TrainingInterrupted as exc:  # the model learned so far was saved
        s = exc.summary
        print(f"{PROG}: interrupted at {s['timesteps']} timesteps; model saved to "
              f"{s['model']} (summary: {Path(s['run_dir']) / 'summary.json'})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:  # before learning began, or a second Ctrl-C while saving
        print(f"{PROG}: interrupted before the run's files were all saved", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(json.dumps({"run_dir": summary["run_dir"], "train_s": round(summary["train_s"], 1),
                      "learned": summary["final"], "baselines": summary["baselines"]},
                     indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
