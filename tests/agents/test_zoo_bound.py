"""The shipped bound-objective policies (zoo:disorder-bound, zoo:spread-bound): residuals over
the paper's controllers that reach the target under the adversary, with a larger Lemma
`robust` bound than the controller's on the same seeds (docs/bound_objective.md has the full
table: 20 seeds, every uncertainty mode)."""

from __future__ import annotations

import pytest
from extras import require

require("stable_baselines3", "train")

from agents.evaluate import evaluate, summarise  # noqa: E402


@pytest.mark.parametrize("task, controller", [("disorder", "lem3"), ("spread", "lem3_new")])
@pytest.mark.parametrize("mode", ["adversary", "minus"])
def test_shipped_policy_beats_the_controllers_bound(task, controller, mode):
    episodes, skipped = evaluate([f"zoo:{task}-bound", controller], [f"vicsek/{task}-bound-v2"],
                                 [0, 1, 2], uncertainty=mode, pairing="all",
                                 log=lambda *a, **k: None)
    assert not skipped
    rows = {r["policy"]: r for r in summarise(episodes)}
    learned, ctrl = rows[f"zoo:{task}-bound"], rows[controller]
    assert learned["success"] == 1.0 and ctrl["success"] == 1.0
    # at least a thousand orders of magnitude above the controller's bound
    assert learned["log10_bound"] > ctrl["log10_bound"] + 1000
