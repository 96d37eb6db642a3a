"""``agents.figures``: each figure holds what it should, read from the matplotlib objects."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from agents.evaluate import main, run_episodes, summarise
from agents.figures import (
    T_LABEL,
    action_window,
    build_env_figure,
    build_summary_figure,
    plot_env,
)
from vicsek_env import registry
from vicsek_env.tasks import TASKS

matplotlib.use("Agg")

KW = {"n": 6}


def _episodes(env_id, policies, seeds=(0, 1, 2), kw=KW):
    return [e for p in policies for e in run_episodes(p, env_id, list(seeds), kw)]


def _legend_texts(fig):
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _hlines(ax):
    """y of the horizontal lines (axhline: constant y over the axes' x in axes coords)."""
    return [ln.get_ydata()[0] for ln in ax.get_lines()
            if len(ln.get_ydata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1]
            and list(ln.get_xdata()) == [0, 1]]


def _vlines(ax):
    return [ln.get_xdata()[0] for ln in ax.get_lines()
            if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1]
            and list(ln.get_ydata()) == [0, 1]]


@pytest.fixture(scope="module")
def disorder():
    return _episodes("vicsek/disorder-v1", ["lem3", "zero"])


def test_env_figure_compares_policies_with_bands_target_and_bound(disorder):
    import matplotlib.pyplot as plt

    fig = build_env_figure("vicsek/disorder-v1", disorder, KW)
    try:
        title = fig._suptitle.get_text()
        assert "vicsek/disorder-v1" in title and "n = 6" in title and "eta = 0.5" in title
        assert "System I" in title and "open plane" in title
        texts = _legend_texts(fig)
        # one entry per policy (mean + band stated), the bound and the target line
        assert "lem3: mean, min-max band over 3 seeds" in texts
        assert "zero: mean, min-max band over 3 seeds" in texts
        bound = disorder[0].bound
        assert f"lem3: the lemma's bound T = {bound}" in texts
        assert "target eps (S2_eps) = 0.1" in texts
        full = fig.axes[0]
        # disorder plots phi only: one row; a zoom column on lem3's last steps
        assert len(fig.axes) == 2
        zoom = fig.axes[1]
        assert zoom.get_title().startswith("zoom")
        a, b = zoom.get_xlim()
        assert a > 0 and b - a < 0.25 * disorder[-1].steps and a <= disorder[0].hit <= b
        for ax in (full, zoom):
            assert ax.get_xlabel() == T_LABEL
            assert "phi(t)" in ax.get_ylabel() and "dimensionless" in ax.get_ylabel()
            assert 0.1 in _hlines(ax) and bound in _vlines(ax)
        # one mean line per policy, and one band (PolyCollection) per policy
        assert len(full.collections) == 2
    finally:
        plt.close(fig)


@pytest.mark.parametrize("env_id, policy, target, unit", [
    ("vicsek/order-II-v0", "order", None, "max_i |theta_i(t)| (rad)"),
    ("vicsek/spread-v1", "spread", math.pi, "d_theta(t)"),
    ("vicsek/turn-v0", "turn", math.pi / 2, "mean heading (rad, unwrapped)"),
])
def test_each_task_plots_its_own_quantity_then_phi(env_id, policy, target, unit):
    import matplotlib.pyplot as plt

    eps = _episodes(env_id, [policy, "random"], seeds=(0, 1))
    fig = build_env_figure(env_id, eps, KW)
    try:
        q_ax = fig.axes[0]
        assert unit in q_ax.get_ylabel().replace("\n", " ")
        if target is None:  # order: alpha / 2 with alpha = eta
            target = registry.make(env_id, **KW).params.eta / 2
        assert any(abs(y - target) < 1e-12 for y in _hlines(q_ax))
        labels = [a.get_ylabel() for a in fig.axes]
        assert any("phi(t)" in lab for lab in labels)
        assert f"{policy}: mean, min-max band over 2 seeds" in _legend_texts(fig)
        assert all(a.get_xlabel() == T_LABEL for a in fig.axes[-2:])
    finally:
        plt.close(fig)


def test_disconnect_figure_shows_components_and_joint_connectivity():
    import matplotlib.pyplot as plt

    eps = _episodes("vicsek/disconnect-v1", ["zero"], seeds=(0, 1), kw={**KW, "max_steps": 80})
    fig = build_env_figure("vicsek/disconnect-v1", eps, {**KW, "max_steps": 80})
    try:
        ylabels = [a.get_ylabel().replace("\n", " ") for a in fig.axes]
        assert ylabels[0] == "weakly connected components of G(t)"
        assert ylabels[1] == "components of the union over 51 steps"
        assert 1.0 in _hlines(fig.axes[0]) and 1.0 in _hlines(fig.axes[1])
        texts = _legend_texts(fig)
        assert "1 component: connected (the target is > 1)" in texts
        assert any("jointly connected" in t for t in texts)
    finally:
        plt.close(fig)


def test_every_task_names_a_plotted_quantity_with_a_unit():
    import pickle

    for task in TASKS.values():
        q = task.plot
        assert "(" in q.label and q.target_label
    pickle.loads(pickle.dumps(TASKS))  # the envs that hold a task pickle


def test_action_window():
    t = np.arange(501)
    step = np.where(t < 130, 1.0, 0.0)
    ramp = t / 500.0  # moves over the whole axis: left out
    a, b = action_window([step, ramp], 500)
    assert a < 130 <= b and b - a < 20
    assert action_window([ramp], 500) is None
    assert action_window([step], 500, marks=(400,)) is None  # the bound is far: no zoom


def test_summary_figure_has_every_pair(tmp_path):
    import matplotlib.pyplot as plt

    eps = _episodes("vicsek/disorder-v1", ["lem3", "zero"], seeds=(0, 1))
    eps += _episodes("vicsek/turn-v0", ["turn"], seeds=(0, 1))
    rows = summarise(eps)
    fig = build_summary_figure(rows, eps)
    try:
        a1, a2 = fig.axes
        ticks = [t.get_text() for t in a1.get_yticklabels()]
        assert ticks == ["disorder-v1  lem3", "disorder-v1  zero", "turn-v0  turn"]
        assert a1.get_xlabel().startswith("success rate")
        assert "steps to the target" in a2.get_xlabel() and a2.get_xscale() == "log"
        assert [p.get_width() for p in a1.patches] == [r["success"] for r in rows]
        texts = _legend_texts(fig)
        assert "the lemma's bound T (+1)" in texts and "mean steps to the target (+1)" in texts
        # the bounds are drawn at T + 1
        bounds = {ln.get_xdata()[0] for ln in a2.get_lines()
                  if ln.get_marker() == "|" and len(ln.get_xdata())}
        assert {r["bound"] + 1 for r in rows if r["bound"] != ""} <= bounds
    finally:
        plt.close(fig)
    assert plot_env("vicsek/turn-v0", eps, tmp_path / "t.png").stat().st_size > 0


def test_main_writes_per_env_figures_summary_and_the_chosen_gif(tmp_path):
    from PIL import Image

    out = main(["turn", "zero"], ["vicsek/turn-v0"], seeds=2, out=str(tmp_path),
               overrides={"n": 5, "max_steps": 20}, gif="zero@vicsek/turn-v0",
               log=lambda *a: None)
    names = [p.name for p in out["files"]]
    assert names[:5] == ["evaluation.csv", "episodes.csv", "turn-v0.png", "summary.png",
                         "episode.gif"]
    with Image.open(tmp_path / "episode.gif") as im:
        assert im.n_frames >= 10
