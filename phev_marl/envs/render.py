"""The env's pictures: ``render_mode="rgb_array"`` frames, the ``"human"`` window and the ``"ansi"`` line.

A frame (:data:`HEIGHT` x :data:`WIDTH` x 3, uint8) shows, for one vehicle of a
:class:`~phev_marl.envs.core.BatchedCore`:

* top bar: time, speed, SoC, fuel so far and the mode (EV / SERIES / PARALLEL, coloured);
* left: the SoC trace so far, as ``SoC - soc_ref`` (clipped at +-0.05), over the cycle's speed trace
  (grey) with a cursor at the current step;
* right: the engine's BSFC map (g/kWh, from the vehicle's fuel map), its torque limit and optimal
  operating line, and the engine's operating point (red; its last 30 points fade behind it);
* bottom: the power flow between engine, MG1, battery, MG2 and wheels, in kW: a link's width grows
  with its power, orange towards the wheels, green back towards the battery (regeneration, charging).

Cost: everything static (axes, labels, the map, the glyphs of the text) is drawn once with
matplotlib's Agg canvas (0.6-0.8 s, on the first ``render()``); every frame is then numpy only: a
copy of the episode canvas (on which the SoC trace is drawn incrementally), a few overlays and about
120 glyphs: 1.1 ms a frame at load average 3.2 on the project's 2-core machine
(``benchmarks/bench_render.py``; docs/env.md, "Rendering").

matplotlib is needed for ``"rgb_array"`` and ``"human"`` (it is in the ``train`` and ``dev`` extras);
creating an env with those modes does not import it, the first ``render()`` does.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

import numpy as np

from phev_marl.sim import kernel as _k
from phev_marl.sim.params import RPM_PER_RAD_PER_S

__all__ = ["HEIGHT", "RENDER_FPS", "RENDER_MODES", "WIDTH", "FrameRenderer", "HumanWindow", "Rendering",
           "check_render_mode"]

WIDTH, HEIGHT = 640, 400
"""Frame size in pixels."""

RENDER_MODES: list[str] = ["ansi", "rgb_array", "human"]
"""The render modes of the single-vehicle envs (Gymnasium and PettingZoo)."""

RENDER_FPS: int = 30
"""Frames per second of a recording: one frame per 1 s step, so a video plays the cycle 30x faster
than real time (the 1128 s learning cycle in 38 s)."""

SOC_SPAN = 0.05
"""The SoC panel shows ``SoC - soc_ref`` in [-SOC_SPAN, SOC_SPAN] (clipped beyond)."""

_LOG = logging.getLogger(__name__)
_HEADLESS_NOTED = False
"""Whether the no-display message of ``render_mode="human"`` was logged (it is logged once per process,
to the ``logging`` warning channel, not as a Python warning: a headless human env is not an error, and
gymnasium's ``check_env`` builds one for every mode in ``metadata["render_modes"]``)."""

_TRAIL = 30
_F = _k.FIELD_INDEX
_BG = (255, 255, 255)
_SOC_RGB = np.array([31, 119, 180], np.uint8)
_SPEED_RGB = np.array([200, 200, 200], np.uint8)
_OP_RGB = np.array([214, 39, 40], np.float32)
_FWD_RGB = np.array([255, 127, 14], np.uint8)
_REV_RGB = np.array([44, 160, 44], np.uint8)
_IDLE_RGB = np.array([215, 215, 215], np.uint8)
_TEXT_RGB = np.array([20, 20, 20], np.float32)
_MODE_RGB = {0: (44, 160, 44), 1: (255, 127, 14), 2: (214, 39, 40)}
_MODE_LABEL = {0: "EV", 1: "SERIES", 2: "PARALLEL"}

# Power-flow boxes (image pixels: x0, y0, x1, y1) and links (from box side to box side).
_BOXES = {"engine": (40, 256, 140, 290), "mg1": (40, 338, 140, 372), "battery": (270, 338, 370, 372),
          "mg2": (500, 338, 600, 372), "wheels": (500, 256, 600, 290)}
_P_SCALE_W = 100e3  # a link is at its widest at 100 kW


def check_render_mode(render_mode: str | None, modes: list[str]) -> str | None:
    """``render_mode`` if it is None or one of ``modes``, else a ValueError naming them."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}.")
    return render_mode


def _require_matplotlib(what: str) -> Any:
    try:
        import matplotlib
    except ImportError:
        raise ImportError(f"render_mode={what!r} draws with matplotlib, which is not installed; "
                          "pip install matplotlib (or phev-marl[train]), or use render_mode='ansi'.") from None
    return matplotlib


class _Glyphs:
    """A monospace bitmap font rendered once by matplotlib: one alpha mask per character."""

    CHARS = " 0123456789.,:;-+=/%()<>_abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
    W, H, BASE = 8, 13, 10  # cell width, height, baseline row

    def __init__(self) -> None:
        _require_matplotlib("rgb_array")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        pitch = 16
        fig = Figure(figsize=(len(self.CHARS) * pitch / 100, 0.3), dpi=100)
        canvas = FigureCanvasAgg(fig)
        height = 30
        for j, ch in enumerate(self.CHARS):
            fig.text(j * pitch, height - 5 - self.BASE, ch, transform=None, fontfamily="DejaVu Sans Mono",
                     fontsize=9, color="black", va="baseline", ha="left")
        canvas.draw()
        img = np.asarray(canvas.buffer_rgba())[:, :, 0].astype(np.float32)
        alpha = 1.0 - img / 255.0
        top = 5
        self.mask = {ch: alpha[top:top + self.H, j * pitch:j * pitch + self.W].copy()
                     for j, ch in enumerate(self.CHARS)}

    def draw(self, frame: np.ndarray, x: int, y: int, text: str, rgb: np.ndarray = _TEXT_RGB) -> None:
        """Write ``text`` with its top-left corner at (x, y) (one blend for the whole string; characters
        outside :attr:`CHARS` are blank; clipped at the right edge)."""
        h, w = frame.shape[:2]
        n = min(len(text), (w - x) // self.W)
        if n <= 0 or y < 0 or y + self.H > h:
            return
        blank = self.mask[" "]
        m = np.concatenate([self.mask.get(ch, blank) for ch in text[:n]], axis=1)[..., None]
        cell = frame[y:y + self.H, x:x + n * self.W]
        cell[:] = (cell * (1.0 - m) + rgb * m).astype(np.uint8)


class _Background:
    """The static part of every frame of one vehicle, drawn once with matplotlib, and the pixel maps
    of its two panels."""

    def __init__(self, vehicle: Any) -> None:
        _require_matplotlib("rgb_array")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import FancyBboxPatch

        fig = Figure(figsize=(WIDTH / 100, HEIGHT / 100), dpi=100, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        small = dict(fontsize=7)
        # SoC panel.
        ax = fig.add_axes((0.08, 0.44, 0.39, 0.43))
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(-SOC_SPAN, SOC_SPAN)
        ax.axhline(0.0, color="0.4", lw=0.8, ls="--")
        ax.set_title("SoC - SoC_ref (blue), speed (grey)", **small)
        ax.set_xlabel("cycle progress", **small, labelpad=1)
        ax.tick_params(labelsize=6, pad=1)
        self.soc_axes = ax
        # Engine map panel.
        eng = vehicle.engine
        fm = eng.fuel_map
        rpm = fm.x * RPM_PER_RAD_PER_S
        w, t = np.meshgrid(fm.x, fm.y, indexing="ij")
        with np.errstate(divide="ignore", invalid="ignore"):
            bsfc = np.where(t > 1.0, fm.z / (w * t) * 3.6e6, np.nan)
        bsfc[t > np.interp(w, eng.max_torque.x, eng.max_torque.y) + 1e-9] = np.nan
        ax2 = fig.add_axes((0.585, 0.44, 0.39, 0.43))
        levels = [200, 210, 220, 230, 240, 250, 265, 280, 300, 330, 370, 420, 500]
        cs = ax2.contourf(rpm, fm.y, bsfc.T, levels=levels, cmap="viridis_r", extend="max", alpha=0.85)
        ax2.contour(rpm, fm.y, bsfc.T, levels=levels[::2], colors="k", linewidths=0.3)
        ax2.plot(eng.max_torque.x * RPM_PER_RAD_PER_S, eng.max_torque.y, color="k", lw=1.2)
        ool_p, ool_w = eng.optimal_line.x[1:], eng.optimal_line.y[1:]
        ax2.plot(ool_w * RPM_PER_RAD_PER_S, ool_p / ool_w, color="white", lw=1.0, ls="--")
        self.rpm_lim = (float(rpm[0]) - 200.0, float(rpm[-1]) + 200.0)
        self.nm_lim = (0.0, float(np.max(eng.max_torque.y)) * 1.08)
        ax2.set_xlim(*self.rpm_lim)
        ax2.set_ylim(*self.nm_lim)
        ax2.set_title("engine: BSFC g/kWh, WOT (black), optimal line (white)", **small)
        ax2.set_xlabel("speed (rpm)", **small, labelpad=1)
        ax2.set_ylabel("torque (N m)", **small, labelpad=1)
        ax2.tick_params(labelsize=6, pad=1)
        cb = fig.colorbar(cs, ax=ax2, fraction=0.05, pad=0.01)
        cb.ax.tick_params(labelsize=5, pad=1)
        self.map_axes = ax2
        # Power-flow boxes.
        for name, (x0, y0, x1, y1) in _BOXES.items():
            box = FancyBboxPatch((x0, HEIGHT - y1), x1 - x0, y1 - y0, boxstyle="round,pad=0,rounding_size=4",
                                 transform=None, facecolor="0.95", edgecolor="0.3", lw=1.0)
            fig.patches.append(box)
            fig.text((x0 + x1) / 2, HEIGHT - y0 - 8, name.upper(), transform=None, ha="center", va="center",
                     fontsize=7, weight="bold")
        fig.text(320, HEIGHT - 284, "clutch (parallel mode)", transform=None, ha="center", fontsize=6, color="0.4")
        fig.text(320, HEIGHT - 392, "power flow, kW: orange towards the wheels, green towards the battery",
                 transform=None, ha="center", fontsize=6, color="0.4")
        canvas.draw()
        self.image = np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[:, :, :3])
        self.soc_box = self._pixels(ax)
        self.map_box = self._pixels(ax2)

    @staticmethod
    def _pixels(ax: Any) -> tuple[int, int, int, int]:
        """The axes' data area in image pixels: (x0, y0, x1, y1) with y0 the top row."""
        bb = ax.get_window_extent()
        return (int(round(bb.x0)) + 1, int(round(HEIGHT - bb.y1)) + 1, int(round(bb.x1)) - 1,
                int(round(HEIGHT - bb.y0)) - 1)


_CACHE: dict[int, tuple[Any, _Background, _Glyphs]] = {}  # id(vehicle) -> (vehicle, background, glyphs)


def _static(vehicle: Any) -> tuple[_Background, _Glyphs]:
    """The background and glyphs of ``vehicle`` (drawn once per vehicle and process; the cache holds the
    vehicle, so that its id cannot be reused by another one)."""
    key = id(vehicle)
    if key not in _CACHE:
        glyphs = next(iter(_CACHE.values()))[2] if _CACHE else _Glyphs()
        _CACHE[key] = (vehicle, _Background(vehicle), glyphs)
    return _CACHE[key][1:]


def _vspan(img: np.ndarray, x: int, ya: int, yb: int, rgb: np.ndarray, width: int = 2) -> None:
    lo, hi = (ya, yb) if ya <= yb else (yb, ya)
    img[lo:hi + 1, x:x + width] = rgb


def _link(img: np.ndarray, glyphs: _Glyphs, a: tuple[int, int], b: tuple[int, int], p_w: float, forward: bool,
          label_at: tuple[int, int]) -> None:
    """A horizontal or vertical link from ``a`` to ``b`` whose width and colour show the power ``p_w`` (W,
    > 0 in the link's drawing direction); ``forward``: that direction leads to the wheels."""
    mag = abs(p_w)
    if mag < 50.0:
        rgb, half = _IDLE_RGB, 1
    else:
        rgb = _FWD_RGB if (p_w > 0) == forward else _REV_RGB
        half = 1 + int(round(6.0 * min(mag / _P_SCALE_W, 1.0)))
    (xa, ya), (xb, yb) = a, b
    if ya == yb:
        img[ya - half:ya + half + 1, min(xa, xb):max(xa, xb)] = rgb
    else:
        img[min(ya, yb):max(ya, yb), xa - half:xa + half + 1] = rgb
    glyphs.draw(img, label_at[0], label_at[1], f"{round(p_w * 1e-3, 1) + 0.0:6.1f}")  # + 0.0: no "-0.0"


class FrameRenderer:
    """Draws vehicle ``i`` of ``core`` into RGB frames.

    The env calls :meth:`record` after every reset and step (it stores a few floats of the step: the
    SoC trace needs every step even if ``render()`` is called only now and then); :meth:`frame` draws.
    """

    def __init__(self, core: Any, i: int = 0) -> None:
        self.core, self.i = core, int(i)
        n = core.n_steps + 1
        self.soc_dev = np.zeros(n)
        self.op = np.zeros((n, 3))  # rpm, N m, engine on
        self._episode = 0
        self._drawn = (-1, -1)  # (episode, steps) already on the canvas
        self._canvas: np.ndarray | None = None

    def record(self) -> None:
        """Store vehicle ``i``'s state after its last reset or step."""
        c, i = self.core, self.i
        k = int(c.k[i])
        if k == 0:
            self._episode += 1
        self.soc_dev[k] = float(c.soc[i] - c.soc_ref[i])
        if k > 0:
            b = c.out.buffer
            self.op[k] = (b[_F["eng_speed_rad_per_s"], i] * RPM_PER_RAD_PER_S, b[_F["eng_torque_nm"], i],
                          float(b[_F["mode"], i] >= _k.MODE_SERIES))
        else:
            self.op[0] = 0.0

    # -- drawing ---------------------------------------------------------------------------------

    def _soc_y(self, dev: np.ndarray | float) -> np.ndarray:
        x0, y0, x1, y1 = self._bg.soc_box
        frac = (np.clip(dev, -SOC_SPAN, SOC_SPAN) + SOC_SPAN) / (2 * SOC_SPAN)
        return np.round(y1 - frac * (y1 - y0)).astype(int)

    def _step_x(self, k: np.ndarray | int) -> np.ndarray:
        x0, _, x1, _ = self._bg.soc_box
        steps = int(self.core.episode_steps[self.i])  # this episode's cycle (a cycle mix has several lengths)
        return np.round(x0 + np.asarray(k) / steps * (x1 - x0 - 2)).astype(int)

    def _new_canvas(self) -> np.ndarray:
        """The background with this episode's speed trace."""
        img = self._bg.image.copy()
        c, i = self.core, self.i
        x0, y0, x1, y1 = self._bg.soc_box
        v = c.speed_mps[int(c.variant[i]), :int(c.episode_steps[i])]
        vmax = max(1.1 * float(np.max(v)), 1.0)
        ys = np.round(y1 - np.clip(v / vmax, 0.0, 1.0) * (y1 - y0)).astype(int)
        xs = self._step_x(np.arange(1, v.size + 1))
        prev = int(ys[0])
        for x, y in zip(xs.tolist(), ys.tolist()):
            _vspan(img, x, prev, y, _SPEED_RGB, 1)
            prev = y
        return img

    def frame(self) -> np.ndarray:
        """The frame of vehicle ``i`` now: (HEIGHT, WIDTH, 3) uint8."""
        self._bg, self._glyphs = _static(self.core.vehicle)
        c, i, g = self.core, self.i, self._glyphs
        k = int(c.k[i])
        if self._canvas is None or self._drawn[0] != self._episode or self._drawn[1] > k:
            self._canvas = self._new_canvas()
            self._drawn = (self._episode, 0)
        canvas = self._canvas
        start = self._drawn[1]
        if k > start:  # the SoC trace's new steps
            ys = self._soc_y(self.soc_dev[start:k + 1])
            xs = self._step_x(np.arange(start + 1, k + 1))
            for j, x in enumerate(xs.tolist()):
                _vspan(canvas, x, int(ys[j]), int(ys[j + 1]), _SOC_RGB)
        self._drawn = (self._episode, k)
        img = canvas.copy()
        # Cursor.
        x0, y0, x1, y1 = self._bg.soc_box
        img[y0:y1, int(self._step_x(k)), :] = (120, 120, 120)
        # Operating point and its trail.
        mx0, my0, mx1, my1 = self._bg.map_box
        (r0, r1), (t0, t1) = self._bg.rpm_lim, self._bg.nm_lim
        lo = max(1, k - _TRAIL + 1)
        for j in range(lo, k + 1):
            rpm, nm, on = self.op[j]
            if not on:
                continue
            px = int(round(mx0 + (rpm - r0) / (r1 - r0) * (mx1 - mx0)))
            py = int(round(my1 - (nm - t0) / (t1 - t0) * (my1 - my0)))
            r = 4 if j == k else 2
            a = 1.0 if j == k else 0.25 + 0.5 * (j - lo) / _TRAIL
            ya, yb, xa, xb = max(py - r, my0), min(py + r + 1, my1), max(px - r, mx0), min(px + r + 1, mx1)
            if ya < yb and xa < xb:
                cell = img[ya:yb, xa:xb]
                cell[:] = (cell * (1.0 - a) + _OP_RGB * a).astype(np.uint8)
        # Power flow.
        b = c.out.buffer[:, i] if k > 0 else np.zeros(_k.N_FIELDS)
        p_mg1_mech = b[_F["mg1_torque_nm"]] * b[_F["mg1_speed_rad_per_s"]]  # > 0: MG1 loads the engine
        p_mg2_mech = b[_F["mg2_torque_nm"]] * b[_F["mg2_speed_rad_per_s"]]  # > 0: MG2 drives the wheels
        p_clutch = (b[_F["p_eng_w"]] - p_mg1_mech) if b[_F["clutch_closed"]] > 0.5 else 0.0
        bx = _BOXES
        ym, yt = (bx["mg1"][1] + bx["mg1"][3]) // 2, (bx["engine"][1] + bx["engine"][3]) // 2
        _link(img, g, (90, bx["engine"][3]), (90, bx["mg1"][1]), p_mg1_mech, False, (100, 308))
        _link(img, g, (bx["mg1"][2], ym), (bx["battery"][0], ym), -b[_F["p_mg1_elec_w"]], False, (180, ym - 22))
        _link(img, g, (bx["battery"][2], ym), (bx["mg2"][0], ym), b[_F["p_mg2_elec_w"]], True, (410, ym - 22))
        _link(img, g, (550, bx["mg2"][1]), (550, bx["wheels"][3]), p_mg2_mech, True, (560, 308))
        _link(img, g, (bx["engine"][2], yt), (bx["wheels"][0], yt), p_clutch, True, (296, yt - 22))
        for name, text in (("engine", f"{b[_F['fuel_rate_g_per_s']]:5.2f} g/s"),
                           ("mg1", f"{b[_F['mg1_torque_nm']]:6.1f} N m"),
                           ("battery", f"{b[_F['p_batt_w']] * 1e-3:6.1f} kW"),
                           ("mg2", f"{b[_F['mg2_torque_nm']]:6.1f} N m"),
                           ("wheels", f"{b[_F['p_wheel_w']] * 1e-3:6.1f} kW")):
            x0, y0, x1, _ = bx[name]
            g.draw(img, (x0 + x1) // 2 - 4 * len(text), y0 + 17, text)
        # Top bar.
        v_kmh = (float(c.speed_mps[c.variant[i], k - 1]) if k > 0 else 0.0) * 3.6
        g.draw(img, 8, 5, f"t {k:4d}/{int(c.episode_steps[i])} s   v {v_kmh:5.1f} km/h   SoC {float(c.soc[i]):.4f}   "
                          f"fuel {float(c.fuel_g[i]):7.1f} g")
        mode = int(b[_F["mode"]]) if k > 0 else -1
        rgb = _MODE_RGB.get(mode, (150, 150, 150))
        img[3:20, 548:636] = rgb
        label = _MODE_LABEL.get(mode, "-")
        g.draw(img, 592 - 4 * len(label), 5, label, np.array([255, 255, 255], np.float32))
        return img


class HumanWindow:
    """``render_mode="human"``: the frames in a matplotlib window, or, where no display exists, one logged
    warning per process (and no window, no frames drawn)."""

    def __init__(self, fps: int = RENDER_FPS) -> None:
        self.fps = fps
        self._fig: Any = None
        self._image: Any = None
        self.available: bool | None = None

    def _open(self) -> bool:
        matplotlib = _require_matplotlib("human")
        headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                              or os.environ.get("WAYLAND_DISPLAY"))
        import matplotlib.pyplot as plt

        backend = str(matplotlib.get_backend()).lower()
        if headless or backend in {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"} \
                or backend.startswith("module://matplotlib_inline"):
            global _HEADLESS_NOTED
            if not _HEADLESS_NOTED:  # once per process: check_env and libraries make several envs
                _HEADLESS_NOTED = True
                _LOG.warning(
                    f"render_mode='human' found no display (matplotlib backend {backend!r}"
                    f"{', no DISPLAY' if headless else ''}); no window is shown. Use render_mode='rgb_array' (e.g. "
                    "with gymnasium.wrappers.RecordVideo) to get the frames.")
            return False
        self._fig = plt.figure("phev_marl", figsize=(WIDTH / 100, HEIGHT / 100), dpi=100)
        ax = self._fig.add_axes((0, 0, 1, 1))
        ax.axis("off")
        self._image = ax.imshow(np.zeros((HEIGHT, WIDTH, 3), np.uint8))
        self._plt = plt
        return True

    def ready(self) -> bool:
        """Whether a window is (or can be) open; the first call opens it or warns once."""
        if self.available is None:
            self.available = self._open()
        return self.available

    def show(self, frame: np.ndarray) -> None:
        if not self.ready():
            return
        self._image.set_data(frame)
        self._plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._fig is not None:
            self._plt.close(self._fig)
            self._fig = None
            self.available = None


class Rendering:
    """What a single-vehicle env does for its ``render_mode`` (one implementation for the Gymnasium and
    PettingZoo envs): validates the mode, records every step for the frames (:meth:`update`, called
    after each reset and step; in ``"human"`` mode it also shows the frame, as Gymnasium's API asks) and
    answers ``render()``."""

    def __init__(self, core: Any, render_mode: str | None) -> None:
        self.mode = check_render_mode(render_mode, RENDER_MODES)
        self.core = core
        self.frames = FrameRenderer(core) if self.mode in ("rgb_array", "human") else None
        self.window = HumanWindow() if self.mode == "human" else None

    def update(self) -> None:
        if self.frames is not None:
            self.frames.record()
            if self.window is not None and self.window.ready():  # no frame is drawn without a display
                self.window.show(self.frames.frame())

    def render(self) -> str | np.ndarray | None:
        if self.mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; create the env with render_mode="
                                  f"one of {RENDER_MODES}.")
            return None
        if self.mode == "ansi":
            return self.core.status_line(0)
        if self.mode == "rgb_array":
            return self.frames.frame()
        if self.window.ready():
            self.window.show(self.frames.frame())
        return None

    def close(self) -> None:
        if self.window is not None:
            self.window.close()
