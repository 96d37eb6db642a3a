"""Pictures of the flock: arrows coloured by heading, optional radius circles and trails.

matplotlib is imported only when a ``Renderer`` is built, so importing the package needs
neither matplotlib nor a display. "rgb_array" draws on an Agg canvas of its own (the global
pyplot backend is not touched); "human" opens a pyplot window. ``save_episode`` writes a
list of frames as a GIF (Pillow) or an MP4 (only when an ``ffmpeg`` executable is found).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from collections import deque
from pathlib import Path

import numpy as np

from vicsek_env.core.params import VicsekParams

__all__ = ["Renderer", "EngineRenderer", "save_episode"]


def _matplotlib():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - matplotlib is installed with the package
        raise ImportError(
            "rendering needs matplotlib: pip install matplotlib"
        ) from exc
    return matplotlib


class Renderer:
    """Draws one copy of the state.

    Args:
        params: the model (box side, boundary).
        mode: "rgb_array" (``draw`` returns an (H, W, 3) uint8 array) or "human" (a window).
        fps: frames per second of the human window.
        size: (width, height) in pixels.
        circles: draw every agent's interaction radius r_i.
        trail: number of past positions drawn behind each agent (0: none).
        arrow_length: arrow length in box units (default L / 25).
    """

    def __init__(self, params: VicsekParams, mode: str = "rgb_array", fps: int = 20,
                 size: tuple[int, int] = (480, 480), circles: bool = False, trail: int = 0,
                 arrow_length: float | None = None) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode = {mode!r} is invalid: must be 'rgb_array' or 'human'")
        w, h = size
        if not (isinstance(w, int) and isinstance(h, int) and w >= 16 and h >= 16):
            raise ValueError(f"size = {size!r} is invalid: must be two integers >= 16")
        if not isinstance(trail, int) or trail < 0:
            raise ValueError(f"trail = {trail!r} is invalid: must be an integer >= 0")
        self.params = params
        self.mode = mode
        self.fps = fps
        self.size = (w, h)
        self.circles = bool(circles)
        self.trail: deque = deque(maxlen=trail) if trail else deque(maxlen=1)
        self.trail_len = trail
        self.arrow_length = arrow_length or params.L / 25.0
        mpl = _matplotlib()
        dpi = 80
        if mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
            self.canvas = FigureCanvasAgg(self.fig)
        else:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(w / dpi, h / dpi), dpi=dpi)
            self.canvas = self.fig.canvas
        self._mpl = mpl
        self.ax = self.fig.add_axes((0.02, 0.02, 0.96, 0.9))
        self.ax.set_aspect("equal")
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        self._quiver = None
        self._circles = None
        self._trail = None

    def draw(self, positions: np.ndarray, headings: np.ndarray, radii: np.ndarray,
             t: int = 0) -> np.ndarray | None:
        """positions (n, 2), headings (n,), radii (n,). Returns the frame in rgb_array mode."""
        from matplotlib.collections import EllipseCollection

        p = self.params
        pos = np.asarray(positions, float)
        th = np.asarray(headings, float)
        ax = self.ax
        if self.trail_len:
            self.trail.append(pos.copy())
        if p.periodic:
            ax.set_xlim(0, p.L)
            ax.set_ylim(0, p.L)
        else:
            lo = pos.min(axis=0)
            hi = pos.max(axis=0)
            c = 0.5 * (lo + hi)
            half = 0.5 * max(float((hi - lo).max()), p.L) * 1.1
            ax.set_xlim(c[0] - half, c[0] + half)
            ax.set_ylim(c[1] - half, c[1] + half)
        hue = (th + math.pi) / (2 * math.pi)
        U = self.arrow_length * np.cos(th)
        V = self.arrow_length * np.sin(th)
        if self._quiver is None:
            self._quiver = ax.quiver(pos[:, 0], pos[:, 1], U, V, hue, cmap="hsv", clim=(0, 1),
                                     angles="xy", scale_units="xy", scale=1, width=0.006,
                                     pivot="middle")
        else:
            self._quiver.set_offsets(pos)
            self._quiver.set_UVC(U, V, hue)
        if self.circles:
            if self._circles is not None:
                self._circles.remove()
            d = 2 * np.asarray(radii, float)
            self._circles = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=pos,
                                              offset_transform=ax.transData, facecolors="none",
                                              edgecolors="0.7", linewidths=0.5)
            ax.add_collection(self._circles)
        if self.trail_len and len(self.trail) > 1:
            pts = np.concatenate(list(self.trail)[:-1])
            if self._trail is None:
                self._trail = ax.scatter(pts[:, 0], pts[:, 1], s=1, c="0.6")
            else:
                self._trail.set_offsets(pts)
        phi = float(np.hypot(np.cos(th).mean(), np.sin(th).mean()))
        ax.set_title(f"System {p.system}, n = {p.n}, t = {t}, phi = {phi:.3f}", fontsize=10)
        if self.mode == "rgb_array":
            self.canvas.draw()
            buf = np.asarray(self.canvas.buffer_rgba())
            return buf[..., :3].copy()
        import matplotlib.pyplot as plt

        self.fig.canvas.draw_idle()
        plt.pause(1.0 / max(self.fps, 1))
        return None

    def close(self) -> None:
        if self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None


class EngineRenderer:
    """Copy ``copy`` of a control engine, drawn by a ``Renderer`` built on the first frame:
    what every front-end renders (the PettingZoo and Gymnasium envs, the VecEnv, evaluate's
    GIF). Pickles without its figure, which is rebuilt on demand."""

    def __init__(self, params: VicsekParams, mode: str = "rgb_array", fps: int = 20,
                 copy: int = 0, **options) -> None:
        self.params, self.mode, self.fps, self.copy, self.options = params, mode, fps, copy, options
        self._renderer: Renderer | None = None

    def draw(self, engine) -> np.ndarray | None:
        """The frame of the engine's current state (``engine``: a ``ControlledVicsek``)."""
        if self._renderer is None:
            self._renderer = Renderer(self.params, mode=self.mode, fps=self.fps, **self.options)
        s, b = engine.state, self.copy
        return self._renderer.draw(s.positions[b], s.headings[b], s.radii[b],
                                   t=int(engine.t[b]))

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        d = self.__dict__.copy()
        d["_renderer"] = None  # a matplotlib figure does not pickle
        return d


def save_episode(frames: list[np.ndarray], path: str | os.PathLike, fps: int = 20) -> Path:
    """Write (H, W, 3) uint8 frames to ``path``: ``.gif`` with Pillow, ``.mp4`` with ffmpeg."""
    path = Path(path)
    if not frames:
        raise ValueError("frames is empty: nothing to save")
    arrs = [np.asarray(f) for f in frames]
    shape = arrs[0].shape
    for k, f in enumerate(arrs):
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3 or f.shape != shape:
            raise ValueError(f"frames[{k}] has shape {f.shape} and dtype {f.dtype}: expected "
                             f"{shape[:2] + (3,)} uint8 like frames[0]")
    if not isinstance(fps, int) or fps < 1:
        raise ValueError(f"fps = {fps!r} is invalid: must be an integer >= 1")
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        try:
            from PIL import Image
        except ImportError as exc:  # pragma: no cover
            raise ImportError("GIF output needs Pillow: pip install pillow") from exc
        images = [Image.fromarray(f) for f in arrs]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=max(1, round(1000 / fps)), loop=0)
        return path
    if suffix == ".mp4":
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise RuntimeError("MP4 output needs an ffmpeg executable on PATH; "
                               "install ffmpeg or save as .gif")
        h, w = shape[:2]
        cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-pix_fmt", "yuv420p",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", str(path)]
        subprocess.run(cmd, input=b"".join(f.tobytes() for f in arrs), check=True)
        return path
    raise ValueError(f"path = {str(path)!r} is invalid: the suffix must be .gif or .mp4")
