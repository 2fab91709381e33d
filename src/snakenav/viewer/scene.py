"""What the viewer and the videos show, read from a run folder: one :class:`Scene`.

A scene is the recorded bodies over time (``bodies.npz``, :mod:`snakenav.rl.recording`), the
ground under them as a raster (the friction map's materials, or a mesh terrain's elevation and
materials, from the same compiled lookups the engine uses), the targets and the success radius
of a reachability test, and per snake a label, a colour and how its run ended.

* ``simulate``: every snake of the batch; without ``bodies.npz`` the bodies stored at the end
  of every period (``trajectories.npz``: ``nodes``) are shown instead, with a note.
* ``reach``: the recorded targets (``--record-bodies``), with their targets and outcomes.
* ``sweep``: every (friction, phase) snake; each friction's row of snakes is laid out on its own
  strip of ground (they ran on separate grounds from the same start), one column per phase.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..config import SnakeSpec
from ..experiments.simulate import SimulateConfig, make_ground
from ..ground import rasters
from ..ground.rasters import pixel_axes
from ..plots import _material_colours, snake_colours
from ..rl.recording import BODIES
from ..rl.task import TaskSpec
from ..rl.worlds import friction_map_of
from ..run_folders import CONFIG_NAME, InputError, read_config, read_csv

__all__ = ["Scene", "GroundRaster", "load_scene", "snake_hex_colours", "material_hex_colours", "RUN_KINDS"]

RUN_KINDS = ("simulate", "reach", "sweep")


@dataclass
class GroundRaster:
    """The ground on a pixel grid: xs (nx,), ys (ny,) [m]; z (ny, nx) [m] (NaN: no surface) or
    None for a plane at ``height``; cls (ny, nx) material index into ``names`` (-1: none)."""

    kind: str  # "plane" or "mesh"
    xs: np.ndarray
    ys: np.ndarray
    cls: np.ndarray
    names: list[str]
    colours: list[str]
    z: np.ndarray | None = None
    height: float = 0.0
    source: str = ""


@dataclass
class Scene:
    """Bodies x (F, S, N, 3) float32 [m] at ``time`` (F,) [s] of S snakes of N nodes (tail first)."""

    kind: str
    title: str
    time: np.ndarray
    x: np.ndarray
    labels: list[str]
    colours: list[str]
    end_time: np.ndarray
    outcome: list[str]
    radius: float
    length: float
    ground: GroundRaster
    targets: np.ndarray | None = None  # (S, 2) [m]
    success_radius: float = 0.0
    note: str = ""
    hz: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_snakes(self) -> int:
        return self.x.shape[1]

    def head(self, frame: int = -1) -> np.ndarray:
        """(S, 3) head positions at a frame [m]."""
        return self.x[frame, :, -1, :]

    def frame_at(self, t: float, snake: int | None = None) -> int:
        """Index of the last frame at or before ``t`` (clamped to a snake's end when given)."""
        if snake is not None:
            t = min(t, float(self.end_time[snake]))
        return int(np.clip(np.searchsorted(self.time, t + 1e-9, side="right") - 1, 0, len(self.time) - 1))


def _hex(c) -> str:
    r, g, b = (int(round(255 * float(v))) for v in c[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


def snake_hex_colours(n: int) -> list[str]:
    """The figures' snake colours (:func:`snakenav.plots.snake_colours`) as hex strings."""
    return [_hex(c) for c in snake_colours(max(n, 1))][:n]


def material_hex_colours(names) -> list[str]:
    return list(_material_colours(list(names)))


def load_scene(folder: str | Path, pixels: int = 256) -> Scene:
    """The :class:`Scene` of a ``simulate``, ``reach`` or ``sweep`` run folder.

    Raises :class:`~snakenav.run_folders.InputError` (naming the folder and what is missing) for
    anything else.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"run folder {str(folder)!r} does not exist")
    if not (folder / CONFIG_NAME).is_file():
        raise InputError(f"{str(folder)!r} is not a snakenav run folder (no {CONFIG_NAME})")
    try:
        cfg = read_config(folder)
    except ValueError as exc:
        raise InputError(f"{str(folder / CONFIG_NAME)!r} cannot be read: {exc}") from None
    kind = cfg.get("command")
    if kind not in RUN_KINDS:
        raise InputError(f"{str(folder)!r} is a {kind!r} run folder; snakenav view shows the run folders of "
                         f"{', '.join(RUN_KINDS)}")
    pixels = int(pixels)
    if kind == "simulate":
        return _simulate_scene(folder, cfg["config"], pixels)
    if kind == "reach":
        return _reach_scene(folder, cfg["config"], pixels)
    return _sweep_scene(folder, cfg["config"], pixels)


def _bodies(folder: Path, command: str, required: bool):
    path = folder / BODIES
    if not path.is_file():
        if required:
            raise InputError(f"{str(folder)!r} holds no recorded bodies ({BODIES}): run `snakenav {command} ... "
                             f"--record-bodies 10` with the same options and --out (a reach run then only replays)")
        return None
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{str(path)!r} cannot be read: {exc}") from None


def _box(x: np.ndarray, margin: float, extra=None):
    """(xlim, ylim) around the finite x-y points of x (..., 3) and the (k, 2) ``extra``."""
    pts = x[..., :2].reshape(-1, 2)
    if extra is not None:
        pts = np.concatenate([pts, np.asarray(extra, float).reshape(-1, 2)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _plane_raster(fmap, xlim, ylim, pixels, height=0.0) -> GroundRaster:
    xs, ys, cls = rasters.court_raster(fmap, xlim, ylim, pixels)
    names = [m.name for m in fmap.materials]
    return GroundRaster("plane", xs, ys, np.asarray(cls, np.int16), names, material_hex_colours(names),
                        height=float(height))


def _simulate_scene(folder: Path, config: dict, pixels: int) -> Scene:
    try:
        sim = SimulateConfig.from_dict(config)
    except (ValueError, TypeError) as exc:
        raise InputError(f"the config of {str(folder)!r} cannot be read: {exc}") from None
    bodies = _bodies(folder, "simulate", required=False)
    path = folder / "trajectories.npz"
    if not path.is_file():
        raise InputError(f"{str(folder)!r} has no trajectories.npz: the simulate run did not finish")
    with np.load(path) as traj:
        lift, phase, finite, fail_time = traj["lift"], traj["phase"], traj["finite"], traj["fail_time"]
        if bodies is None:
            time, x = traj["period_time"], traj["nodes"].astype(np.float32)
            note = ("bodies at the end of every period only: record them with `snakenav simulate ... "
                    "--record-bodies 10`")
            hz = 1.0 / sim.snake.period
        else:
            time, x, note, hz = bodies["time"], bodies["x"], "", float(bodies["hz"])
    x = np.ascontiguousarray(x.transpose(0, 3, 2, 1))  # (F, 3, N, S) -> (F, S, N, 3)
    B = x.shape[1]
    end = np.where(np.isfinite(fail_time), fail_time, time[-1])
    outcome = ["finished" if finite[b] else "failed" for b in range(B)]
    labels = [f"A = {lift[b]:.2f}, \u03a6 = {phase[b]:.2f}" for b in range(B)]
    L = sim.snake.length
    try:
        ground = make_ground(sim)
    except (OSError, ValueError) as exc:
        raise InputError(f"the ground of {str(folder)!r} cannot be rebuilt ({sim.terrain or sim.court}): {exc}") from None
    xlim, ylim = _box(x, 1.0 * L)
    name = sim.court or sim.friction
    if ground.mesh is None:
        raster = _plane_raster(ground.friction, xlim, ylim, pixels, ground.height)
        raster.source = name
    else:
        x0, x1, y0, y1 = ground.mesh.region
        xlim = (max(xlim[0], x0), min(xlim[1], x1))
        ylim = (max(ylim[0], y0), min(ylim[1], y1))
        xs, ys, z, cls = rasters.elevation_raster(ground.mesh, xlim, ylim, pixels=pixels)
        names = list(ground.mesh.class_names)
        raster = GroundRaster("mesh", xs, ys, np.asarray(cls, np.int16), names, material_hex_colours(names),
                              z=np.asarray(z, np.float32), source=Path(sim.terrain).name)
        name = f"{Path(sim.terrain).name}" + (f" with {sim.court}" if sim.court else "")
    title = f"simulate: {B} snake(s) on {name}, {float(time[-1]):g} s"
    return Scene("simulate", title, np.asarray(time, float), x, labels, snake_hex_colours(B), end, outcome,
                 sim.snake.radius, L, raster, note=note, hz=hz)


def _reach_scene(folder: Path, config: dict, pixels: int) -> Scene:
    bodies = _bodies(folder, "reach", required=True)
    names = {f.name for f in fields(TaskSpec)}
    try:
        task = TaskSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.get("task", {}).items()
                           if k in names})
        snake = SnakeSpec.from_dict(config["snake"])
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"the config of {str(folder)!r} cannot be read: {exc}") from None
    x = np.ascontiguousarray(bodies["x"].transpose(0, 3, 2, 1))
    S = x.shape[1]
    idx = bodies["snake"]
    targets = bodies["targets"].T
    L = snake.length
    outcome = ["failed" if f else ("reached" if s else "missed") for s, f in zip(bodies["success"], bodies["failed"])]
    labels = [f"target {int(i)} ({targets[j, 0] / L:+.1f} L, {targets[j, 1] / L:+.1f} L)" for j, i in enumerate(idx)]
    hw = task.target_half_width * L
    xlim, ylim = _box(x, 0.5 * L, extra=[[-hw, -hw], [hw, hw]])
    raster = _plane_raster(friction_map_of(task), xlim, ylim, pixels)
    raster.source = task.friction
    title = (f"reach: {config.get('policy', '?')} on {task.friction}, {S} of {config.get('grid', '?')}^2 targets, "
             f"{task.time_limit:g} s")
    return Scene("reach", title, bodies["time"], x, labels, snake_hex_colours(S), bodies["end_time"], outcome,
                 float(bodies["radius"]), L, raster, targets=targets, success_radius=float(bodies["success_radius"]),
                 hz=float(bodies["hz"]))


def _sweep_scene(folder: Path, config: dict, pixels: int) -> Scene:
    bodies = _bodies(folder, "sweep", required=True)
    snake = SnakeSpec.from_dict(config["snake"])
    frictions = list(config["frictions"])
    K = int(config["phases"])
    rows = read_csv(folder / "sweep.csv")
    x = np.ascontiguousarray(bodies["x"].transpose(0, 3, 2, 1)).copy()
    S = x.shape[1]
    if S != K * len(frictions) or len(rows) != S:
        raise InputError(f"{str(folder)!r}: {BODIES} holds {S} snakes, the sweep has {K} x {len(frictions)}")
    L = snake.length
    # lay the snakes out: row = friction, column = phase, spaced by the largest excursion
    rel = x[..., :2] - x[:1, :, :1, :2]
    ok = np.isfinite(rel)
    span = float(np.nanmax(np.abs(np.where(ok, rel, np.nan)))) if ok.any() else L
    step = 2.0 * span + 0.5 * L
    offsets = np.zeros((S, 2))
    for s in range(S):
        offsets[s] = ((s % K) * step, -(s // K) * step)
    x[..., :2] += offsets[None, :, None, :].astype(np.float32)
    xlim, ylim = _box(x, 0.5 * L)
    raster = _sweep_raster(frictions, xlim, ylim, pixels, step)
    labels = [f"{r['friction']}, \u03a6 = {float(r['phase']):.2f}" for r in rows]
    outcome = ["finished" if r["finite"] == "True" else "failed" for r in rows]
    title = f"sweep: A = {config['lift']:g}, {K} phases on {' and '.join(frictions)}, {float(bodies['time'][-1]):g} s"
    cols = snake_hex_colours(K)
    return Scene("sweep", title, bodies["time"], x, labels, [cols[s % K] for s in range(S)], bodies["end_time"],
                 outcome, float(bodies["radius"]), L, raster, hz=float(bodies["hz"]),
                 info={"layout": "rows: " + ", ".join(frictions) + "; columns: phase"})


def _sweep_raster(frictions, xlim, ylim, pixels, step) -> GroundRaster:
    """One material strip per friction row (rows centred at y = -i * step)."""
    xs, ys = pixel_axes(xlim, ylim, pixels)
    row = np.clip(np.round(-ys / step).astype(int), 0, len(frictions) - 1)
    names = list(dict.fromkeys(frictions))
    cls = np.repeat(np.array([names.index(frictions[r]) for r in row], np.int16)[:, None], xs.size, axis=1)
    return GroundRaster("plane", xs, ys, cls, names, material_hex_colours(names), source=", ".join(frictions))
