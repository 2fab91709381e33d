"""``snakenav video``: an MP4 of a run, drawn with matplotlib frame by frame.

    snakenav video runs/steer --out steer.mp4                 # top view, real time, 20 fps
    snakenav video runs/asphalt --view 3d --speed 2 --out a.mp4

The same scene as ``snakenav view`` (:mod:`snakenav.viewer.scene`) with the same colours: the
ground's materials (a mesh terrain shaded by elevation the way the viewer shades it), each
snake's body as a band of its diameter with a darker head, its head track, the targets and
success circles of a reachability test, the time and each snake's status.  ``--view top``
(x-y), ``side`` (x-z, heights exaggerated) or ``3d``.  The video lasts the run's time divided by
``--speed``: ``round(T / speed * fps)`` frames, the first at t = 0 and the last at the end of the
run.  Frames are encoded to H.264 by the ffmpeg binary that the ``imageio-ffmpeg`` package
(PyPI) ships.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import output_options
from ..extras import require
from ..plots import _pyplot
from ..run_folders import InputError, check_budget, check_out_path, temporary_path
from ..validation import opt
from .scene import load_scene

__all__ = ["VideoConfig", "run_video", "write_video", "frame_times", "ground_rgb", "status_text"]

LOW = np.array([0x2F, 0x3A, 0x4A]) / 255.0  # the viewer's elevation shade (viewer.js: low)
NONE = np.array([0xCC, 0xCC, 0xCC]) / 255.0


VideoOutput = output_options("VideoOutput", "MP4 file to write (default: RUN_FOLDER/run.mp4)", metavar="FILE",
    overwrite="replace an existing video file")


@dataclass(frozen=True)
class VideoConfig(VideoOutput):
    """One ``snakenav video`` call."""

    run_folder: str = field(default="", metadata=opt("run folder of simulate, reach or sweep", positional=True,
                                                      metavar="RUN_FOLDER"))
    view: str = field(default="top", metadata=opt("camera: top (x-y), side (x-z) or 3d",
                                                   choices=("top", "side", "3d")))
    fps: int = field(default=20, metadata=opt("frames per second of the video", metavar="N"))
    speed: float = field(default=1.0, metadata=opt("simulated seconds per second of video", metavar="X"))
    size: tuple[int, ...] = field(default=(960, 720), metadata=opt(
        "width and height in pixels (multiples of 16)", metavar="PX"))
    thick: float = field(default=1.0, metadata=opt("draw the bodies this many times their real radius",
                                                    metavar="X"))

    def __post_init__(self) -> None:
        if not isinstance(self.run_folder, str) or not self.run_folder:
            raise ValueError(f"run_folder must be a folder name, got {self.run_folder!r}")
        if self.view not in ("top", "side", "3d"):
            raise ValueError(f"view must be 'top', 'side' or '3d', got {self.view!r}")
        if isinstance(self.fps, bool) or not isinstance(self.fps, int) or not 1 <= self.fps <= 120:
            raise ValueError(f"fps must be an int in [1, 120], got {self.fps!r}")
        for name in ("speed", "thick"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if (not isinstance(self.size, tuple) or len(self.size) != 2
                or not all(isinstance(v, int) and 64 <= v <= 4096 and v % 16 == 0 for v in self.size)):
            raise ValueError(f"size needs 2 values WIDTH HEIGHT in [64, 4096], multiples of 16, got {self.size!r}")


def frame_times(duration: float, fps: int, speed: float) -> np.ndarray:
    """Simulated times of the video frames: round(duration / speed * fps) >= 2 frames from 0 to the end."""
    n = max(2, int(round(duration / speed * fps)))
    return np.linspace(0.0, float(duration), n)


def _rgb(hexes) -> np.ndarray:
    return np.array([[int(h[i:i + 2], 16) / 255.0 for i in (1, 3, 5)] for h in hexes])


def ground_rgb(ground) -> np.ndarray:
    """(ny, nx, 3) colours of the ground raster: material colours, a mesh shaded by elevation
    as the viewer shades it (towards a dark slate at the lowest points)."""
    pal = _rgb(ground.colours) if ground.colours else np.zeros((1, 3))
    cls = ground.cls
    rgb = np.where((cls >= 0)[..., None], pal[np.clip(cls, 0, len(pal) - 1)], NONE)
    if ground.z is not None:
        z = ground.z
        ok = np.isfinite(z)
        if ok.any():
            lo, hi = float(z[ok].min()), float(z[ok].max())
            e = np.where(ok, (z - lo) / (hi - lo) if hi > lo else 0.5, 0.5)
            a = (0.55 * (1.0 - e))[..., None]
            rgb = rgb * (1 - a) + LOW * a
        rgb = np.where(ok[..., None], rgb, 1.0)
    return rgb


def status_text(scene, s: int, t: float) -> str:
    """The viewer's per-snake status at time t."""
    k = scene.frame_at(t, s)
    over = t >= float(scene.end_time[s]) - 1e-9
    d = ""
    if scene.targets is not None:
        h = scene.x[k, s, -1, :2]
        d = f"d = {np.hypot(*(h - scene.targets[s])) / scene.length:.2f} L"
    if not over:
        return f"going, {d}" if d else "moving"
    when = f"at {scene.time[k]:.1f} s"
    return {"reached": f"reached {when}, {d}", "missed": f"missed (time out), {d}",
            "failed": f"failed {when}"}.get(scene.outcome[s], f"finished {when}")


def _band(xy: np.ndarray, r: float) -> np.ndarray:
    """Outline (2N, 2) of a band of half-width r around the polyline xy (N, 2)."""
    d = np.gradient(xy, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.concatenate([xy + r * n, (xy - r * n)[::-1]])


def write_video(scene, out: str | Path, view: str = "top", fps: int = 20, speed: float = 1.0,
                size=(960, 720), thick: float = 1.0, progress: bool = False) -> tuple[Path, int]:
    """Render ``scene`` to an MP4; returns (path, number of frames)."""
    try:
        imageio_ffmpeg = require("imageio_ffmpeg")
    except ImportError:
        raise InputError("snakenav video needs imageio-ffmpeg: pip install -e '.[viz]' (or pip install "
                         "imageio-ffmpeg)") from None
    plt = _pyplot()
    Circle = require("matplotlib.patches", "Circle")
    Polygon = require("matplotlib.patches", "Polygon")

    W, H = size
    dpi = 100
    fig = plt.figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    L, R = scene.length, scene.radius * thick
    S = scene.n_snakes
    cols = _rgb(scene.colours)
    g = scene.ground
    times = frame_times(float(scene.time[-1]), fps, speed)
    ax = fig.add_axes([0.07, 0.08, 0.62, 0.84], projection="3d" if view == "3d" else None)
    ext = (g.xs[0], g.xs[-1], g.ys[0], g.ys[-1])
    bodies, heads, tracks = [], [], []
    head_track = scene.x[:, :, -1, :]  # (F, S, 3)
    if view == "top":
        ax.imshow(ground_rgb(g), origin="lower", extent=ext, interpolation="nearest")
        if scene.targets is not None:
            for s in range(S):
                ax.add_patch(Circle(scene.targets[s], scene.success_radius, fill=False, color=cols[s], lw=1.2))
                ax.plot(*scene.targets[s], "+", color=cols[s], ms=8)
        for s in range(S):
            tracks.append(ax.plot([], [], "-", color=cols[s], lw=0.9)[0])
            bodies.append(ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, color=cols[s], lw=0)))
            heads.append(ax.add_patch(Circle((0, 0), 1.25 * R, color=cols[s] * 0.55)))
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    elif view == "side":
        zs = scene.x[..., 2]
        lo, hi = float(np.nanmin(zs)), float(np.nanmax(zs))
        if g.z is not None and np.isfinite(g.z).any():
            lo = min(lo, float(np.nanmin(g.z)))
        else:
            ax.axhline(g.height, color=_rgb(g.colours)[0] * 0.8 if g.colours else "0.5", lw=3)
        pad = max(hi - lo, 4 * R) * 0.15
        for s in range(S):
            tracks.append(ax.plot([], [], "-", color=cols[s], lw=0.6, alpha=0.6)[0])
            bodies.append(ax.plot([], [], "-", color=cols[s], lw=2.5, solid_capstyle="round")[0])
            heads.append(ax.plot([], [], "o", color=cols[s] * 0.55, ms=5)[0])
        xs = scene.x[..., 0]
        ax.set_xlim(float(np.nanmin(xs)) - 0.1 * L, float(np.nanmax(xs)) + 0.1 * L)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m] (exaggerated)")
    else:
        step = max(1, int(math.ceil(max(g.xs.size, g.ys.size) / 60)))
        gx, gy = np.meshgrid(g.xs[::step], g.ys[::step])
        gz = (g.z[::step, ::step] if g.z is not None else np.full(gx.shape, g.height))
        rgb = ground_rgb(g)[::step, ::step]
        ax.computed_zorder = False  # the snakes on top of the ground (mplot3d's depth sort hides thin lines)
        ax.plot_surface(gx, gy, np.where(np.isfinite(gz), gz, np.nan), facecolors=rgb, rstride=1, cstride=1,
                        linewidth=0, antialiased=False, shade=False, zorder=0)
        if scene.targets is not None:
            a = np.linspace(0, 2 * np.pi, 64)
            for s in range(S):
                cx, cy = scene.targets[s]
                ax.plot(cx + scene.success_radius * np.cos(a), cy + scene.success_radius * np.sin(a),
                        np.full(a.shape, float(np.nanmin(gz)) if np.isfinite(gz).any() else 0.0), color=cols[s])
        for s in range(S):
            tracks.append(ax.plot([], [], [], "-", color=cols[s], lw=0.8, zorder=4)[0])
            bodies.append(ax.plot([], [], [], "-", color=cols[s], lw=3.0, solid_capstyle="round", zorder=5)[0])
            heads.append(ax.plot([], [], [], "o", color=cols[s] * 0.55, ms=5, zorder=6)[0])
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        span = max(ext[1] - ext[0], ext[3] - ext[2])
        zc = float(np.nanmean(gz)) if np.isfinite(gz).any() else 0.0
        ax.set_zlim(zc - 0.25 * span, zc + 0.25 * span)
        ax.set_box_aspect((ext[1] - ext[0], ext[3] - ext[2], 0.5 * span))
        ax.view_init(elev=35, azim=-60)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    fig.suptitle(scene.title, fontsize=10)
    clock = fig.text(0.72, 0.9, "", fontsize=11, family="monospace")
    rows = [fig.text(0.72, 0.85 - 0.035 * s, "", fontsize=7.5, color=cols[s]) for s in range(min(S, 22))]
    if S > len(rows):
        fig.text(0.72, 0.85 - 0.035 * len(rows), f"... and {S - len(rows)} more", fontsize=7.5)
    if scene.note:
        fig.text(0.07, 0.015, scene.note, fontsize=7, color="#8a4b00")

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(out)  # ffmpeg writes there (format given: the name's suffix is not .mp4)
    writer = imageio_ffmpeg.write_frames(str(tmp), (W, H), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=16, quality=7, ffmpeg_log_level="error",
                                         output_params=["-f", "mp4"])
    writer.send(None)
    done = False
    try:
        for i, t in enumerate(times):
            for s in range(S):
                k = scene.frame_at(t, s)
                body = scene.x[k, s]
                ht = head_track[: k + 1, s]
                if view == "top":
                    bodies[s].set_xy(_band(body[:, :2].astype(float), R))
                    heads[s].center = (float(body[-1, 0]), float(body[-1, 1]))
                    tracks[s].set_data(ht[:, 0], ht[:, 1])
                elif view == "side":
                    bodies[s].set_data(body[:, 0], body[:, 2])
                    heads[s].set_data([body[-1, 0]], [body[-1, 2]])
                    tracks[s].set_data(ht[:, 0], ht[:, 2])
                else:
                    bodies[s].set_data_3d(body[:, 0], body[:, 1], body[:, 2] + R)
                    heads[s].set_data_3d([body[-1, 0]], [body[-1, 1]], [body[-1, 2] + R])
                    tracks[s].set_data_3d(ht[:, 0], ht[:, 1], ht[:, 2] + R)
            clock.set_text(f"t = {t:6.2f} s")
            for s, row in enumerate(rows):
                row.set_text(f"{scene.labels[s]}: {status_text(scene, s, t)}")
            fig.canvas.draw()
            frame = np.asarray(fig.canvas.buffer_rgba())[..., :3]
            writer.send(np.ascontiguousarray(frame))
            if progress and i % 50 == 0:
                print(f"snakenav video: frame {i + 1}/{len(times)}", file=sys.stderr)
        writer.close()
        os.replace(tmp, out)
        done = True
    finally:
        if not done:
            with contextlib.suppress(Exception):  # the error that stopped the frames is the one to report
                writer.close()
            tmp.unlink(missing_ok=True)
        plt.close(fig)
    return out, len(times)


def run_video(config: VideoConfig) -> Path:
    scene = load_scene(config.run_folder, pixels=200)
    frames = float(scene.time[-1]) / config.speed * config.fps + 1
    w, h = config.size
    # frames are encoded one at a time; the compute estimate counts one draw as 1e5 element-steps
    check_budget(f"video of {frames:.3g} frames at {w} x {h}", memory_bytes=40.0 * w * h + 1e8,
                 element_steps=1e5 * frames * max(1.0, w * h / 7e5), cores=1)
    out = check_out_path(config.out) if config.out is not None else Path(config.run_folder) / "run.mp4"
    if out.exists() and not config.overwrite:
        raise InputError(f"{str(out)!r} exists; pass --overwrite to replace it or choose another --out")
    if out.suffix.lower() != ".mp4":
        raise InputError(f"out must end in .mp4, got {str(out)!r}")
    path, n = write_video(scene, out, config.view, config.fps, config.speed, config.size, config.thick)
    print(f"snakenav video: {n} frames at {config.fps} fps ({n / config.fps:.2f} s, {config.view} view); wrote {path}")
    if scene.note:
        print(f"snakenav video: {scene.note}", file=sys.stderr)
    return path

