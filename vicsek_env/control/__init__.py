"""The control protocol of the paper (`model2_new`, `model2`), once.

- ``config``: ``ControlConfig`` and ``split_overrides`` (keyword overrides -> params, config);
- ``actions``: the action box, the one validator and the clip into the admissible set;
- ``uncertainty``: the modes of b (one vocabulary) and the Lemma `robust` log-probability;
- ``observations``: the observation layout and its compiled pass;
- ``rewards``: the neighbourhood pieces the tasks' rewards share;
- ``engine``: ``ControlledVicsek``, the batched stateful engine every front-end steps.
"""

from vicsek_env.control.actions import (
    CLIP_TOL,
    action_bounds,
    check_actions,
    clip_actions,
    denormalize_actions,
    normalize_actions,
    stack_agent_actions,
)
from vicsek_env.control.config import (
    ACTION_MODES,
    ACTION_SCALES,
    STARTS,
    ControlConfig,
    split_overrides,
    task_names,
)
from vicsek_env.control.engine import ControlledVicsek, StepResult, controlled_step
from vicsek_env.control.observations import (
    ObsField,
    k_nearest,
    obs_dim,
    observation_bounds,
    observation_layout,
    observe,
)
from vicsek_env.control.rewards import local_covering_arc, local_order
from vicsek_env.control.uncertainty import (
    UNCERTAINTIES,
    log_path_prob,
    log_prob_agents,
    sample_uncertainty,
)

__all__ = [
    "ACTION_MODES", "ACTION_SCALES", "STARTS", "normalize_actions", "denormalize_actions", "UNCERTAINTIES", "CLIP_TOL", "ControlConfig", "split_overrides",
    "task_names", "action_bounds", "check_actions", "clip_actions", "stack_agent_actions",
    "sample_uncertainty", "log_prob_agents", "log_path_prob", "ObsField", "observation_layout",
    "observation_bounds", "obs_dim", "observe", "k_nearest", "local_order",
    "local_covering_arc", "ControlledVicsek", "StepResult", "controlled_step",
]
