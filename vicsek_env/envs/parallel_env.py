"""The PettingZoo parallel environment of the controlled Systems I and II.

A thin dict layer over the control engine (``vicsek_env.control.engine``) with one copy (B = 1); the specification is the
docstring of ``VicsekParallelEnv``.
"""

from __future__ import annotations

import copy
import operator
from itertools import repeat
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from vicsek_env.control.actions import check_actions, stack_agent_actions
from vicsek_env.control.config import ControlConfig, split_overrides
from vicsek_env.control.engine import ControlledVicsek
from vicsek_env.control.observations import observation_layout
from vicsek_env.core.dynamics import VicsekState
from vicsek_env.core.neighbors import Method
from vicsek_env.core.params import VicsekParams
from vicsek_env.envs.frontend import OneCopyFrontEnd, ResetNeeded, check_reset
from vicsek_env.envs.render import EngineRenderer, check_render_options
from vicsek_env.envs.spaces import agent_spaces, state_space

__all__ = ["VicsekParallelEnv", "ResetNeeded", "given_state", "parallel_env", "aec_env", "aec_of",
           "env"]

_NDARRAY = {np.ndarray}
_DTYPE = operator.attrgetter("dtype")
_NDIM = operator.attrgetter("ndim")


def _state_field(field: str, value: Any, base: tuple[int, ...],
                 copy_axis: bool | None) -> np.ndarray:
    """``value`` as a float64 array of the field's unbatched shape ``base`` ((n, 2) for
    positions, (n,) otherwise) or of its one-copy shape (1, *base), as ``copy_axis`` says
    (False: unbatched, True: one copy, None: either). A list or an array of real numbers only
    (not bool, str or object): no reshaping, no conversion of strings. Returns the one-copy
    (1, *base) array, a new one."""
    shapes = {False: [base], True: [(1, *base)], None: [base, (1, *base)]}[copy_axis]
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise ValueError(f"{field} is invalid: cannot be read as an array of shape {base} "
                         f"({exc})") from None
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{field} has dtype {arr.dtype}: expected real numbers (float or int; "
                         "not bool, str or object)")
    if arr.shape not in shapes:
        want = " or ".join(map(str, shapes))
        raise ValueError(f"{field} has shape {arr.shape}: expected {want}")
    return np.array(arr, dtype=np.float64).reshape((1, *base))


def given_state(given: Any, params: VicsekParams, rng: np.random.Generator) -> VicsekState:
    """``reset(options={"state": ...})`` as a one-copy state (B = 1), checked before anything
    is touched (ValueError naming the field):

    * a ``VicsekState`` of one copy, positions (1, n, 2), headings (1, n), radii (1, n), or
      unbatched, (n, 2), (n,), (n,) (all three in the layout its headings have);
    * a dict of positions (n, 2), headings (n,) and optionally radii (n,) (drawn from ``rng``
      when missing), or the same with a leading copy axis of 1: (1, n, 2), (1, n), (1, n).

    Arrays or (nested) lists of real numbers, exactly of these shapes: a transposed (2, n)
    or flat (2 n,) positions array, (n, 1) headings, bool, string or object entries raise.
    Ranges (headings in [-pi, pi), positions in the box, radii >= 0, finiteness) are checked
    by the engine's ``set_state``."""
    n = params.n
    if isinstance(given, VicsekState):
        # The headings first: their layout (unbatched or one copy) is the state's.
        hd = _state_field("options['state'].headings", given.headings, (n,), None)
        batched = np.ndim(given.headings) == 2
        pos = _state_field("options['state'].positions", given.positions, (n, 2), batched)
        rad = _state_field("options['state'].radii", given.radii, (n,), batched)
        return VicsekState(pos, hd, rad)
    if isinstance(given, dict):
        unknown = set(given) - {"positions", "headings", "radii"}
        if unknown:
            raise ValueError(f"options['state'] has unknown keys {sorted(map(str, unknown))}: "
                             "allowed are positions, headings, radii")
        missing = [k for k in ("positions", "headings") if k not in given]
        if missing:
            raise ValueError(f"options['state'] misses {missing}: needs positions and headings "
                             "(radii optional)")
        pos = _state_field("options['state']['positions']", given["positions"], (n, 2), None)
        hd = _state_field("options['state']['headings']", given["headings"], (n,), None)
        if "radii" in given:
            rad = _state_field("options['state']['radii']", given["radii"], (n,), None)
        else:
            rad = params.sample_radii(rng, 1)
        return VicsekState(pos, hd, rad)
    raise ValueError(f"options['state'] = {given!r} is invalid: must be a VicsekState "
                     "or a dict with positions, headings and optionally radii")


class VicsekParallelEnv(OneCopyFrontEnd, ParallelEnv):
    """The controlled Vicsek model (`model2_new`: System I, `model2`: System II) for n agents.

    Summary (defaults: ``VicsekParams()``, ``ControlConfig()``, so n = 40, K = 8)

    | Item              | Value                                                        |
    |-------------------|--------------------------------------------------------------|
    | Agents            | agent_0 ... agent_{n-1}, all acting every step               |
    | Action space      | Box(-(eta - delta), eta - delta, (1,), float32)              |
    | Action (adaptive) | Box([-(eta - delta_min), delta_min], [eta - delta_min, eta], (2,), float32) |
    | Action normalized | Box(-1, 1, (1,) or (2,), float32) (``action_scale="normalized"``) |
    | Observation space | Box(low, high, (5 + 5 K,), float32), (45,) for K = 8         |
    | State space       | Box(low, high, (4 n,), float32), (160,) for n = 40           |
    | Rewards           | order, disorder, spread, turn, disconnect; shared or local   |
    | Render modes      | rgb_array, human; render_fps 20                              |
    | Success (infos)   | success: target set reached at some step; first_hit: that t  |
    | Make              | vicsek_env.make("vicsek/order-v1", n=20, ...)                |

    Dynamics. Each step applies, for every agent i,
    theta_i(t+1) = wrap(thetã_i(t) + u_i(t) + b_i(t)) into [-pi, pi), then moves
    X_i(t+1) = X_i(t) + v (cos, sin)(theta_i(t+1)) (mod L when periodic), through the core.
    thetã_i is the System I (atan2) or System II (linear mean) alignment of the weights f_ij.

    Action. u_i, clipped into [-(eta - delta_i), eta - delta_i]. ``action_mode="fixed"``:
    delta_i = ``delta`` (default eta / 4) for all i and t. ``action_mode="adaptive"``: the
    action is (u_i, delta_i); delta_i is clipped into [delta_min, eta] first, then u_i into
    +-(eta - delta_i). A component outside its range by more than 1e-6 eta is counted in
    ``infos[agent]["clipped"]`` (episode total); a component barely outside (float32
    rounding of the bounds) is clipped silently. NaN or inf, a wrong shape, a non-numeric
    dtype, a missing or an extra agent key raise ``ValueError`` and leave the state as it
    was. delta = eta forces u = 0.

    Normalised actions (``action_scale="normalized"``, the scale Gymnasium's checker and
    SB3 recommend for training): every component a lies in [-1, 1] and
    maps affinely onto the same admissible set: fixed u_i = a_i0 (eta - delta); adaptive
    delta_i = delta_min + (a_i1 + 1) / 2 (eta - delta_min), then u_i = a_i0 (eta - delta_i).
    Components outside [-1, 1] are clipped and counted as above (beyond 1e-6 of the unit
    range). ``control.actions.normalize_actions(u, delta, cfg, params)`` is the inverse map
    (for controllers that output absolute (u, delta)), ``denormalize_actions`` the map;
    ``StepResult.u`` / ``delta`` of the engine are the applied absolute values.

    Uncertainty b_i in [-delta_i, delta_i] (``uncertainty``, the vocabulary of
    ``vicsek_env.control.uncertainty``): "uniform" (default), "zero", "plus" (+delta_i),
    "minus" (-delta_i), "extreme" (+-delta_i, random sign), "noise" (xi from the model's
    noise conditioned on [u_i - delta_i, u_i + delta_i], b = xi - u: the env then samples the
    uncontrolled noisy model conditioned on the controller's event), or
    ``fn(state, u, delta) -> b`` (an adversary; |b| <= delta is checked). With u = 0, delta = eta and uniform b the env is
    the original noisy model, draw for draw the same as ``VicsekModel`` with the same seed.

    Observation of agent i (columns; k = 0 ... K - 1; p = 1 if obs_position else 0)

    | columns     | field         | low | high | meaning                                     |
    |-------------|---------------|-----|------|---------------------------------------------|
    | 0-1         | heading       | -1  | 1    | own heading theta_i: (cos, sin)             |
    | 2-3         | aligned       | -1  | 1    | thetã_i: (cos, sin)                         |
    | 4           | n_neighbors   | 0   | 1    | other agents inside r_i, / (n - 1)          |
    | 5+5k-6+5k   | nb{k}_offset  | -1  | 1    | k-th nearest: (X_j - X_i) / r_i, min. image |
    | 7+5k-8+5k   | nb{k}_heading | -1  | 1    | k-th nearest: heading (cos, sin)            |
    | 9+5k        | nb{k}_mask    | 0   | 1    | 1 if slot k holds a neighbour, else 0       |
    | 5+5K-6+5K   | position      | 0   | 1    | obs_position: X_i / L (open plane: +-inf)   |
    | 5+5K+2p     | time          | 0   | 1    | obs_time: t / max_steps                     |

    Neighbours are the agents j != i with |X_i - X_j| <= r_i, nearest first (equal distances:
    the lower index j first, on every neighbour search); empty slots are all zero. With ``egocentric=True``, thetã, the offsets and the neighbour headings are
    rotated by -theta_i (own heading stays absolute, so heading targets stay observable).

    State (``state()``, ``state_space``): float32 (4 n,) = positions (x_0, y_0, ..., x_{n-1},
    y_{n-1}), headings (n), radii (n); bounds [0, L] (periodic; open: +-inf), [-pi, pi],
    [0, r_max].

    Rewards (float; ``reward`` default = the task's, ``reward_scope`` "shared" or "local"),
    on the new state: order phi(t+1) / local phi of N_i; disorder 1 - phi(t+1) / 1 - local
    phi; spread min(d_theta / pi, 1) / the same on N_i; turn mean_i cos(theta_i - psi) /
    cos(theta_i - psi); disconnect 1 if G(t+1) is not weakly connected / 1 - |C_i| / n
    (C_i: i's weak component). See the task files of ``vicsek_env.tasks``. Composition
    (ControlConfig fields, finite and >= 0; the defaults give the task's reward bit for bit):

        r_i = reward_weight * task reward_i
              + target_bonus * [the target set is first reached at this step]
              + bound_weight * (shared: mean_j l_j, local: l_i),
        l_j = log P(xi_j in [u_j - delta_j, u_j + delta_j]) of this step,

    so with shared rewards an episode's return carries bound_weight / n * ``log_path_prob``:
    a policy that reaches the target with the largest Lemma `robust` lower bound. No step
    earns the bonus when the episode starts in the target set (first_hit = 0).

    Starting state. ``reset(seed)`` draws the params' initial condition (default: positions
    uniform on [0, L)^2, headings uniform on [-pi, pi)); with ``start="ordered"`` the
    headings are redrawn uniform on [-alpha/2, alpha/2] (inside S1_alpha); with
    ``start="flock"`` also the positions, uniform in a disc of diameter min_i r_i (a
    cohesive ordered flock, G(0) complete: the start of the v1 disorder, spread and
    disconnect ids).
    ``reset(options={"state": VicsekState | dict(positions, headings[, radii])})`` starts
    from a given state instead: positions (n, 2), headings (n,), radii (n,) (drawn from the
    generator when missing), or the same with a leading copy axis of 1; real numbers of
    exactly these shapes (``given_state``: no reshaping, no bool or string entries).

    Episode end. Truncation at ``max_steps`` (PettingZoo's ``max_cycles`` is an alias).
    With ``terminate_on_target`` the episode terminates when the task's target set is
    reached (its task file in ``vicsek_env.tasks``): order S1_alpha (max |theta_i| <= alpha/2,
    alpha default eta), disorder S2_eps (phi <= eps), spread (S3_pi)^c (d_theta >= pi), turn
    (max |theta_i - psi| <= alpha/2), disconnect (G not weakly connected); the closed sets
    with 1e-9 of slack (``core.targets.TARGET_TOL``, the controllers' tolerance). All agents end together; ``agents`` is then empty
    and ``step`` raises ``ResetNeeded`` until ``reset``. ``step`` before ``reset`` too.

    Infos (every agent, every step and at reset): ``phi``, ``d_theta``, ``in_target``
    (the current state is in the target set), ``success`` (the one success of every
    front-end, ``ControlledVicsek.reached``: the target set was hit at some step t in
    [0, now] of the episode, with the tolerance above), ``first_hit`` (the first such t, an
    int, -1 if none), ``clipped`` (this agent's clipped actions
    so far), ``log_path_prob`` (sum over agents and steps so far of
    log P(xi in [u_i - delta_i, u_i + delta_i]): the log of the Lemma `robust` lower bound on
    the probability that the uncontrolled noisy model follows this path; log(delta_i / eta)
    per agent and step for uniform noise), ``log_path_prob_agent`` (this agent's part).

    Arguments: ``params`` (VicsekParams), ``config`` (ControlConfig), ``render_mode``,
    ``render_options`` (dict for ``vicsek_env.envs.render.EngineRenderer``: the ``Renderer``
    drawing options size, circles, trail, arrow_length, wheel, circle_agent, label, gauge,
    and fps, copy; all checked at construction), ``method`` (neighbour
    search), ``threads`` (the step on every core; None, the default, splits the copy's
    stages over the cores from ``ControlledVicsek``'s ``ThreadChoice.SPLIT_MIN_N`` agents
    while no other job holds them; False keeps one thread; the same bits either way), and
    keyword overrides of any VicsekParams / ControlConfig field or the
    shorthands ``eta``, ``leader``, ``leader_gain``, ``max_cycles``.

    Randomness: only the env's generator, seeded by ``reset(seed=...)`` (reset without a
    seed continues the stream). Pickles (a user adversary must be picklable).

    Version history: v0, the first version (its target sets take the controllers' 1e-9
    slack, so a controller landing on the closed edge of its band counts as reached). v1
    (``vicsek envs`` lists the ids): the System I order ids at eta = 1.6, where an order
    controller is admissible; disorder, spread and disconnect from ``start="flock"`` with
    per-id horizons (``max_steps``, the controller's bound rounded up); size and noise
    ladders (-small, -large, -quiet); the retired v0 ids raise ``ValueError`` naming their
    successor. Options added with v1 (defaults unchanged): ``action_scale``, the infos
    ``success`` / ``first_hit``, and the reward composition ``reward_weight``,
    ``target_bonus``, ``bound_weight``. A fix within v1: neighbours at exactly equal
    distances fill the K slots by agent index on every neighbour search (the cell list, for
    n > 64, and the torch backend had ordered them by their own traversal), so a state's
    observation no longer depends on ``method``. Fixes within v1: ``phi`` in the infos is
    ``order_parameter`` of the state bit for bit, in any agent order (the sums are taken in
    fixed point; before, each path rounded its own sum, a last-bit difference); the AEC form
    checks each action at its agent's own step (a NaN had stayed in PettingZoo's buffer and
    failed every later step); ``K`` is refused above max(n - 1, 1024); ``metadata["name"]``
    is PettingZoo's form of the id (``vicsek_order_v1``), or ``vicsek_v1`` for an env built
    directly (it had said ``vicsek_v0`` for every id). Added within v1: ``threads`` (a copy
    of 2000 agents or more steps on every core by default; the same bits).
    """

    metadata = {
        "name": "vicsek_v1",  # registry.make: the id's own, e.g. "vicsek_order_v1"
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        params: VicsekParams | None = None,
        config: ControlConfig | None = None,
        *,
        render_mode: str | None = None,
        render_options: dict | None = None,
        method: Method = "auto",
        threads: bool | str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r} is invalid: must be None, 'human' or 'rgb_array'"
            )
        params, config = split_overrides(params, config, overrides)
        # Every render option is checked now, not at the first render().
        self.render_options = check_render_options(render_options, params, copies=1)
        self.core = ControlledVicsek(params, config, batch=1, method=method, threads=threads)
        self.params = params
        self.config = self.core.config
        self.render_mode = render_mode
        n = params.n
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._agent_set = frozenset(self.possible_agents)
        # Every agent acts every step and all end together, so a step's flag dicts are
        # copies of these two (a C-level copy, no hashing).
        self._false = dict.fromkeys(self.possible_agents, False)
        self._true = dict.fromkeys(self.possible_agents, True)
        # One Box per agent, as PettingZoo envs do: each samples from its own generator.
        boxes = {a: agent_spaces(self.core) for a in self.possible_agents}
        self.observation_spaces = {a: b[0] for a, b in boxes.items()}
        self.action_spaces = {a: b[1] for a, b in boxes.items()}
        self.state_space = state_space(params)
        self._rng: np.random.Generator | None = None
        self._done = True
        # render_options' fps (the human window's) overrides the metadata's.
        self._renderer = EngineRenderer(params, mode=render_mode or "rgb_array", copies=1,
                                        **{"fps": self.metadata["render_fps"],
                                           **self.render_options})
        self.max_cycles = self.config.max_steps

    # -- spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def observation_layout(self):
        """The observation columns, block by block (``control.observations.ObsField`` list)."""
        return observation_layout(self.config, self.params)

    # -- episode
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        given = check_reset(seed, options)  # before anything is touched
        rng = np.random.default_rng(seed) if seed is not None or self._rng is None \
            else self._rng
        if given is not None:
            if rng is self._rng:  # radii may be drawn: a rejected state leaves the stream
                rng = copy.deepcopy(rng)
            self.core.set_state(given_state(given, self.params, rng))
        else:
            self.core.reset(rng)
        self._rng = rng
        self.agents = self.possible_agents[:]
        self._done = False
        obs = dict(zip(self.agents, self.core.obs[0]))
        hit = bool(self.core.in_target()[0])
        phi, d_theta = self.core.measures()
        infos = self._infos(float(phi[0]), float(d_theta[0]), hit)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _infos(self, phi: float, d_theta: float, hit: bool) -> dict[str, dict]:
        # One template dict copied per agent (a C-level copy), then its two own entries;
        # when every agent's clip count and log-probability total are the same (no clipping,
        # fixed delta, uniform noise), the copies alone, all in C.
        core = self.core
        base = {"phi": phi, "d_theta": d_theta, "in_target": hit,
                "success": bool(core.reached[0]),
                "first_hit": int(core.first_hit[0]), "clipped": 0,
                "log_path_prob": float(core.log_prob[0]), "log_path_prob_agent": 0.0}
        agents = self.agents
        if core.agent_totals_equal:
            base["clipped"] = int(core.clip_counts[0, 0])
            base["log_path_prob_agent"] = float(core.log_prob_agents[0, 0])
            out = self._false.copy()  # the agents' keys first: the update then rehashes none
            out.update(zip(agents, map(dict.copy, repeat(base, len(agents)))))
            return out
        out = {}
        copy_ = base.copy
        for a, c, la in zip(agents, core.clip_counts[0].tolist(),
                            core.log_prob_agents[0].tolist()):
            d = out[a] = copy_()
            d["clipped"] = c
            d["log_path_prob_agent"] = la
        return out

    def _actions_array(self, actions: dict) -> np.ndarray:
        """The dict as (1, n, a): the front-end's one conversion (the engine validates)."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions = {type(actions).__name__} is invalid: must be a dict "
                             "{agent: action}")
        agents = self.agents
        if list(actions) == agents:  # the usual dict, in the agents' order: no lookups
            values = list(actions.values())
        else:
            if actions.keys() != self._agent_set:
                missing = [a for a in agents if a not in actions]
                extra = [a for a in actions if a not in self._agent_set]
                raise ValueError(
                    f"actions must have exactly one entry per agent: missing {missing[:5]}"
                    f"{' ...' if len(missing) > 5 else ''}, unknown {extra[:5]}"
                )
            values = list(map(actions.__getitem__, agents))
        ad = self.core.action_dim
        # Fast path, C-level passes only: arrays of one numeric dtype, each of shape (a,),
        # joined byte for byte (a non-contiguous one makes the join raise TypeError).
        # Anything else goes through the checks that name the bad agent.
        # Counting in lists, not sets: hashing a dtype costs more than comparing one (the
        # same object, as a rule, which list.count takes at once).
        try:
            k = len(values)
            dt = values[0].dtype
            if (dt.kind in "fiu" and list(map(_DTYPE, values)).count(dt) == k
                    and list(map(_NDIM, values)).count(1) == k
                    and list(map(len, values)).count(ad) == k):
                buf = bytearray().join(values)
                return np.ndarray((1, k, ad), dt, buf)  # one call: the bytes as (1, n, a)
        except (AttributeError, TypeError, IndexError):
            pass
        # Mixed dtypes, array-likes: numpy arrays of numeric dtypes stacking to (n, a).
        if set(map(type, values)) == _NDARRAY and all(
                d.kind in "fiu" for d in set(map(_DTYPE, values))):
            try:
                arr = np.array(values)
            except ValueError:
                arr = None
            if arr is not None and arr.shape == (len(values), ad):
                return arr[None]
        return stack_agent_actions(values, agents, ad)[None]

    def _label(self, index: tuple[int, ...]) -> str:
        return f"actions[{self.agents[index[1]]!r}]"

    def check_action(self, agent: str, action: Any) -> None:
        """One agent's action checked as ``step`` checks it (dtype, shape, NaN or inf), with
        the same message: the AEC form runs this at each agent's own step, before it buffers
        the action for the joint step (``aec_of``)."""
        if agent not in self._index:
            raise ValueError(f"agent = {agent!r} is not one of this env's agents")
        ad = self.core.action_dim
        one = stack_agent_actions([action], [agent], ad)
        check_actions(one[None], 1, 1, ad, lambda index: f"actions[{agent!r}]")

    def step(self, actions: dict[str, np.ndarray]):
        if self._done:
            if self._rng is None:
                raise ResetNeeded("step() called before reset(): call reset() first")
            raise ResetNeeded("step() called after the episode ended: call reset() first")
        r = self.core.step(self._actions_array(actions), self._rng, label=self._label)
        agents = self.agents
        obs = self._false.copy()  # the agents' keys, then the rows (no rehashing)
        obs.update(zip(agents, r.obs[0]))
        if self.config.reward_scope == "shared":  # one value for every agent
            rewards = dict.fromkeys(self._false, float(r.rewards[0, 0]))
        else:
            rewards = dict(zip(agents, r.rewards[0].tolist()))
        term = bool(r.terminated[0])
        trunc = bool(r.truncated[0])
        terminations = (self._true if term else self._false).copy()
        truncations = (self._true if trunc else self._false).copy()
        infos = self._infos(float(r.phi[0]), float(r.d_theta[0]), bool(r.in_target[0]))
        if term or trunc:
            self.agents = []
            self._done = True
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    # -- global state, rendering, lifecycle
    def __repr__(self) -> str:
        return (f"VicsekParallelEnv(task={self.config.task!r}, n={self.params.n}, "
                f"system={self.params.system!r}, boundary={self.params.boundary!r})")


def parallel_env(**kwargs: Any) -> VicsekParallelEnv:
    """The parallel env; keyword arguments as ``VicsekParallelEnv``."""
    return VicsekParallelEnv(**kwargs)


class _CheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's parallel-to-AEC conversion, but each agent's action is checked at that
    agent's own ``step``: the plain conversion buffers a NaN until the last agent's step,
    where the joint step refuses it, and the buffer keeps it, so every later step fails."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            self.env.check_action(agent, action)
        super().step(action)


def aec_of(par_env: VicsekParallelEnv):
    """The AEC form of a parallel env: PettingZoo's ``parallel_to_aec`` (its order
    enforcement included), with every action checked when it is given."""
    return OrderEnforcingWrapper(_CheckedAEC(par_env))


def aec_env(**kwargs: Any):
    """The AEC form (``aec_of``) of the parallel env."""
    return aec_of(VicsekParallelEnv(**kwargs))


#: PettingZoo's module convention: ``env`` is the AEC constructor.
env = aec_env
