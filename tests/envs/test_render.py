"""Rendering: rgb_array frames, the human window (Agg in CI), GIF/MP4 export, lazy import."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import vicsek_env.registry as registry
from vicsek_env.envs.render import Renderer, save_episode


def _frames(k=3, **opts):
    env = registry.make("vicsek/order-v1", n=8, render_mode="rgb_array",
                        render_options={"size": (96, 80), **opts})
    env.reset(seed=1)
    frames = [env.render()]
    for _ in range(k - 1):
        env.step({a: np.zeros(1, np.float32) for a in env.agents})
        frames.append(env.render())
    env.close()
    return frames


def test_rgb_array_frames_change_with_the_state():
    frames = _frames()
    assert all(f.shape == (80, 96, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])


def test_circles_trails_and_open_boundary():
    a = _frames(k=4, circles=True, trail=3)
    b = _frames(k=4)
    assert not np.array_equal(a[-1], b[-1])
    env = registry.make("vicsek/spread-v1", n=5, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (480, 480, 3)


def test_render_arguments_checked():
    env = registry.make("vicsek/order-v1", n=4)
    with pytest.raises(ValueError, match="mode"):
        Renderer(env.params, mode="ascii")
    with pytest.raises(ValueError, match="size"):
        Renderer(env.params, size=(4, 4))
    with pytest.raises(ValueError, match="trail"):
        Renderer(env.params, trail=-1)
    with pytest.warns(UserWarning, match="render_mode=None"):
        env.reset(seed=0)
        assert env.render() is None


def test_save_gif(tmp_path):
    from PIL import Image

    frames = _frames(k=4)
    path = save_episode(frames, tmp_path / "ep.gif", fps=10)
    with Image.open(path) as im:
        assert im.n_frames == 4 and im.size == (96, 80)
    with pytest.raises(ValueError, match="suffix"):
        save_episode(frames, tmp_path / "ep.avi")
    with pytest.raises(ValueError, match="empty"):
        save_episode([], tmp_path / "ep.gif")
    with pytest.raises(ValueError, match="frames\\[1\\]"):
        save_episode([frames[0], frames[1][:10]], tmp_path / "ep.gif")


def test_save_mp4(tmp_path):
    frames = _frames(k=3)
    if shutil.which("ffmpeg") is None:
        with pytest.raises(RuntimeError, match="ffmpeg"):
            save_episode(frames, tmp_path / "ep.mp4")
    else:
        assert save_episode(frames, tmp_path / "ep.mp4").stat().st_size > 0


def test_import_needs_no_display_and_no_matplotlib():
    code = ("import sys, vicsek_env, vicsek_env.envs.parallel_env, vicsek_env.registry, vicsek_env.control; "
            "e = vicsek_env.registry.make('vicsek/order-v1', n=4); e.reset(seed=0); "
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported eagerly'")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)


def test_human_mode_runs_headless():
    code = ("import numpy as np, vicsek_env.registry as r; "
            "e = r.make('vicsek/order-v1', n=4, render_mode='human'); e.reset(seed=0); "
            "e.step({a: np.zeros(1, np.float32) for a in e.agents}); e.close()")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MPLBACKEND"] = "Agg"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)


def test_episode_frame_title_wheel_circle_and_gauge():
    """evaluate's episode frames: the title names policy, env, t and phi; a colour-wheel key;
    one agent's radius circle; the task's quantity as a gauge with its target line."""
    from matplotlib.patches import Circle

    from vicsek_env.envs.render import EngineRenderer
    from vicsek_env.tasks import TASKS

    env = registry.make("vicsek/spread-v1", n=6)
    env.reset(seed=0)
    cfg = env.core.config
    r = EngineRenderer(env.params, label="zero on vicsek/spread-v1", circle_agent=2,
                       gauge=(TASKS["spread"].plot, cfg), size=(200, 200))
    frame = r.draw(env.core)
    assert frame.shape == (200, 200, 3)
    ren = r._renderer
    title = ren.ax.get_title()
    assert title.startswith("zero on vicsek/spread-v1\nt = 0, phi = ")
    assert [t.get_text() for t in ren.wheel_ax.get_xticklabels()] == ["0", "pi/2", "pi",
                                                                      "-pi/2"]
    circles = [p for p in ren.ax.patches if isinstance(p, Circle)]
    assert len(circles) == 1 and circles[0].get_radius() == env.params.radius
    d_theta = float(env.core.measures()[1][0])
    assert abs(ren._bar.get_width() - d_theta) < 1e-12
    assert any(abs(ln.get_xdata()[0] - np.pi) < 1e-12 for ln in ren.gauge_ax.get_lines())
    assert ren._gauge_text.get_text().startswith("d_theta(t) = ")
    r.close()
    with pytest.raises(ValueError, match="circle_agent"):
        Renderer(env.params, circle_agent=6)
