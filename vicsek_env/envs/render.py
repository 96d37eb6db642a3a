"""Pictures of the flock: arrows coloured by heading (with a colour-wheel key), optional
radius circles (every agent's, or one agent's), trails, a title naming what is filmed and a
gauge of the task's plotted quantity (``vicsek_env.tasks.base.Plotted``) against its target.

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
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vicsek_env.core.metrics import order_parameter
from vicsek_env.core.params import VicsekParams
from vicsek_env.core.validation import check_int, check_positive_finite

__all__ = ["Renderer", "EngineRenderer", "save_episode", "RENDER_OPTIONS", "ENGINE_OPTIONS",
           "check_render_options"]

#: The drawing options of ``Renderer`` (keyword arguments after ``mode`` and ``fps``).
RENDER_OPTIONS = ("size", "circles", "trail", "arrow_length", "wheel", "circle_agent", "label",
                  "gauge")
#: What an env's ``render_options`` (and ``EngineRenderer``) take: the drawing options, the
#: human window's ``fps`` and the ``copy`` of the engine drawn.
ENGINE_OPTIONS = ("fps", "copy", *RENDER_OPTIONS)
MODES = ("rgb_array", "human")


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _check_option(field: str, key: str, value, params: VicsekParams,
                  copies: int | None) -> None:
    """Raise ValueError naming ``field`` (e.g. "render_options['trail']") unless ``value``
    is an allowed value of the option ``key``."""

    def bad(allowed: str):
        return ValueError(f"{field} = {value!r} is invalid: must be {allowed}")

    if key == "size":
        if not (isinstance(value, (tuple, list)) and len(value) == 2
                and all(_is_int(v) and v >= 16 for v in value)):
            raise bad("two integers >= 16 (width, height)")
    elif key in ("circles", "wheel"):
        if not isinstance(value, (bool, np.bool_)):
            raise bad("True or False")
    elif key == "trail":
        check_int(field, value, 0)
    elif key == "arrow_length":
        if value is not None:
            check_positive_finite(field, value, "None (L / 25) or a finite number > 0")
    elif key == "circle_agent":
        if value is not None and not (_is_int(value) and 0 <= value < params.n):
            raise bad(f"None or an agent index in [0, {params.n})")
    elif key == "label":
        if value is not None and not isinstance(value, str):
            raise bad("None or a string")
    elif key == "gauge":
        if value is not None and not (isinstance(value, (tuple, list)) and len(value) == 2
                                      and callable(getattr(value[0], "value", None))):
            raise bad("None or a pair (Plotted, ControlConfig)")
    elif key == "fps":
        check_int(field, value, 1)
    elif key == "copy":
        if copies is None:
            check_int(field, value, 0, "a copy index >= 0")
        elif not (_is_int(value) and 0 <= value < copies):
            raise bad(f"a copy index in [0, {copies})")


def check_render_options(options, params: VicsekParams, *, copies: int | None = None,
                         field: str = "render_options") -> dict:
    """Validate an env's ``render_options`` (None or a dict of ``ENGINE_OPTIONS``) before
    anything is drawn: unknown keys and bad values raise ValueError naming them. ``copies``:
    the engine's number of copies (``copy`` must lie in [0, copies)). Returns a new dict."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"{field} = {options!r} is invalid: must be None or a dict of "
                         f"options, keys from {ENGINE_OPTIONS}")
    unknown = [k for k in options if k not in ENGINE_OPTIONS]
    if unknown:
        raise ValueError(f"{field} has unknown keys {', '.join(map(repr, unknown))}: allowed "
                         "are " + ", ".join(ENGINE_OPTIONS))
    for k, v in options.items():
        _check_option(f"{field}[{k!r}]", k, v, params, copies)
    return dict(options)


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
        wheel: draw the colour wheel that keys the arrows' colours to headings.
        circle_agent: draw this agent's interaction radius (dashed) and mark it.
        label: the title's first line (e.g. "lem3 on vicsek/disorder-v1"); None: the system
            and n.
        gauge: (plotted, cfg): a bar of the task's plotted quantity at each frame, with its
            target line (``Plotted`` and the resolved ``ControlConfig``).
    """

    def __init__(self, params: VicsekParams, mode: str = "rgb_array", fps: int = 20,
                 size: tuple[int, int] = (480, 480), circles: bool = False, trail: int = 0,
                 arrow_length: float | None = None, wheel: bool = True,
                 circle_agent: int | None = None, label: str | None = None,
                 gauge: tuple | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r} is invalid: must be 'rgb_array' or 'human'")
        given = {"fps": fps, "size": size, "circles": circles, "trail": trail,
                 "arrow_length": arrow_length, "wheel": wheel, "circle_agent": circle_agent,
                 "label": label, "gauge": gauge}
        for k, v in given.items():
            _check_option(k, k, v, params, None)
        w, h = (int(x) for x in size)
        trail = int(trail)
        self.params = params
        self.mode = mode
        self.fps = int(fps)
        self.size = (w, h)
        self.circles = bool(circles)
        self.trail: deque = deque(maxlen=trail) if trail else deque(maxlen=1)
        self.trail_len = trail
        self.arrow_length = params.L / 25.0 if arrow_length is None else float(arrow_length)
        self.circle_agent = None if circle_agent is None else int(circle_agent)
        self.label = label
        self.gauge = gauge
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
        bottom = 0.13 if gauge is not None else 0.02
        right = 0.8 if wheel else 0.98
        self.ax = self.fig.add_axes((0.02, bottom, right - 0.02, 0.88 - bottom))
        self.ax.set_aspect("equal")
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        self.wheel_ax = self._wheel((0.845, 0.64, 0.11, 0.11)) if wheel else None
        self.gauge_ax = self._gauge_axes() if gauge is not None else None
        self._quiver = None
        self._circles = None
        self._trail = None
        self._one = None

    def _wheel(self, rect):
        """The key: hue of an arrow heading theta, on a ring with 0, pi/2, pi, -pi/2 marked."""
        ax = self.fig.add_axes(rect, projection="polar")
        th = np.linspace(-math.pi, math.pi, 181)
        r = np.array([0.55, 1.0])
        T, _ = np.meshgrid(th, r)
        ax.pcolormesh(th, r, (T[:-1, :-1] + math.pi) / (2 * math.pi), cmap="hsv", vmin=0,
                      vmax=1, shading="flat")
        ax.set_ylim(0, 1)
        ax.set_yticks([])
        ax.set_xticks([0, math.pi / 2, math.pi, 3 * math.pi / 2])
        ax.set_xticklabels(["0", "pi/2", "pi", "-pi/2"], fontsize=7)
        ax.tick_params(pad=0)
        ax.grid(False)
        ax.spines["polar"].set_visible(False)
        ax.set_title("heading", fontsize=8, pad=12)
        return ax

    def _gauge_axes(self):
        plotted, cfg = self.gauge
        ax = self.fig.add_axes((0.08, 0.045, 0.84, 0.035))
        lo, hi = plotted.lo, plotted.top(cfg, self.params.n)
        ax.set_xlim(lo, hi)
        ax.set_yticks([])
        ax.tick_params(labelsize=7, pad=1)
        target = plotted.target(cfg)
        self._bar = ax.barh([0], [0.0], left=lo, height=1.0, color="0.35")[0]
        if math.isfinite(target):
            ax.axvline(target, color="C3", lw=2)
        ax.set_ylim(-0.5, 0.5)
        self._gauge_text = ax.set_title("", fontsize=8, pad=2)
        return ax

    def _draw_gauge(self, value: float) -> None:
        plotted, cfg = self.gauge
        lo = plotted.lo
        self._bar.set_width(value - lo)
        target = plotted.target(cfg)
        short = plotted.label.split(",")[0]
        val = f"{value:.0f}" if plotted.integer else f"{value:.3f}"
        tgt = f" ({plotted.target_label} = {target:.3g}, red)" if math.isfinite(target) else ""
        self._gauge_text.set_text(f"{short} = {val}{tgt}")

    def draw(self, positions: np.ndarray, headings: np.ndarray, radii: np.ndarray,
             t: int = 0, value: float | None = None) -> np.ndarray | None:
        """positions (n, 2), headings (n,), radii (n,); ``value``: the gauge's quantity.
        Returns the frame in rgb_array mode."""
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
        if self.circle_agent is not None:
            from matplotlib.patches import Circle

            i = self.circle_agent
            r_i = float(np.asarray(radii, float)[i])
            if self._one is None:
                self._one = (ax.add_patch(Circle(pos[i], r_i, fill=False, ls="--", lw=0.8,
                                                 ec="0.3")),
                             ax.plot(*pos[i], "o", ms=9, mfc="none", mec="k", mew=0.8)[0],
                             ax.text(0, 0, f"agent {i}, r = {r_i:.3g}", fontsize=7,
                                     color="0.3"))
            circle, mark, text = self._one
            circle.center = tuple(pos[i])
            mark.set_data([pos[i, 0]], [pos[i, 1]])
            text.set_position((pos[i, 0] + 0.72 * r_i, pos[i, 1] + 0.72 * r_i))
        if self.gauge is not None and value is not None:
            self._draw_gauge(float(value))
        phi = float(order_parameter(th))  # the infos' phi, bit for bit
        head = self.label or f"System {p.system}, n = {p.n}"
        sep = "\n" if self.label else ", "
        ax.set_title(f"{head}{sep}t = {t}, phi = {phi:.3f}", fontsize=10)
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
                 copy: int = 0, *, copies: int | None = None, **options) -> None:
        """``copies``: the engine's number of copies, when known (``copy`` must lie in
        [0, copies)); ``options``: ``Renderer``'s drawing options (``RENDER_OPTIONS``). All
        are checked here, before the first frame (ValueError naming the option)."""
        if mode not in MODES:
            raise ValueError(f"mode = {mode!r} is invalid: must be 'rgb_array' or 'human'")
        check_render_options({"fps": fps, "copy": copy, **options}, params, copies=copies)
        self.params, self.mode, self.fps, self.copy, self.options = params, mode, fps, copy, options
        self._renderer: Renderer | None = None

    def draw(self, engine) -> np.ndarray | None:
        """The frame of the engine's current state (``engine``: a ``ControlledVicsek``)."""
        if self._renderer is None:
            self._renderer = Renderer(self.params, mode=self.mode, fps=self.fps, **self.options)
        s, b = engine.state, self.copy
        if b >= engine.B:
            raise ValueError(f"render_options['copy'] = {b} is invalid: the engine has "
                             f"{engine.B} copies, indices [0, {engine.B})")
        gauge = self.options.get("gauge")
        value = None if gauge is None else float(gauge[0].value(engine.snapshot)[b])
        return self._renderer.draw(s.positions[b], s.headings[b], s.radii[b],
                                   t=int(engine.t[b]), value=value)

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
