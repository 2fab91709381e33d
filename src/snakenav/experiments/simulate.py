"""``snakenav simulate``: open-loop gaits of a batch of snakes on flat ground, a friction
court or a mesh terrain.

Every (lift, phase) pair of the grid ``lift x phase`` is one snake; the whole grid runs as
one batch, one control interval (period T) per compiled call.  The ground is the analytic
plane with uniform ``--friction``, or a court (``--court court-I``: its friction map), or a
mesh terrain (``--terrain FILE`` with the load options ``--up-axis --scale --translate
--crop``; faces take their friction class from the file's material groups, faces without
one get ``--friction``, and with ``--court`` too the court's map assigns the classes).  The
run folder holds:

* ``config.json``: this config (with the full SnakeSpec), snakenav version, git commit;
* ``trajectories.npz``: ``time`` (K+1,) [s] and ``com`` (K+1, 3, B) [m] centre-of-mass
  track sampled ``samples_per_period`` times per period (row 0: the start);
  ``period_time`` (P+1,) [s], ``heading`` (P+1, B) [rad] (unwrapped), ``nodes``
  (P+1, 3, n+1, B) [m] node positions at the end of every interval (row 0: the start);
  ``contact_lateral`` / ``contact_vertical`` (P, n, B) [N] interval means; per snake
  ``lift``, ``phase``, ``finite``, ``fail_time``;
* ``bodies.npz`` with ``--record-bodies HZ``: every snake's nodes at HZ frames per second
  (:mod:`snakenav.rl.recording`), for ``snakenav view`` and ``snakenav video``;
* ``summary.csv``: one row per snake (displacement of the centre of mass, heading change,
  finite flag, failure);
* ``top_view.png`` (over the court's regions or the terrain's elevation when given) and
  ``side_view.png``.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import plots
from ..config import FRICTION_PRESETS, RunOptions, SnakeSpec
from ..extras import require
from ..ground import rasters
from ..ground.contact import LATERAL_SENSING
from ..ground.courts import COURTS
from ..ground.loading import MeshLoad
from ..ground.loading import make_ground as ground_of
from ..ground.terrain import surface_heights
from ..rl.recording import BodyRecorder, advance_recorded, check_record_rate, size_note
from ..rod.engine import FAIL_NAMES
from ..rod.interval import Control
from ..rod.model import build_model
from ..rod.state import heading_of, init_state
from ..run_folders import (
    InputError,
    check_budget,
    create_run_folder,
    finish_run,
    out_path,
    run_started,
    write_config,
    write_csv,
    write_npz,
)
from ..validation import opt

TRAJECTORIES = "trajectories.npz"
SUMMARY = "summary.csv"
MAX_SAMPLES = 1e12  # sampling intervals of one run at most (the compute limit refuses far fewer)
TOP_VIEW = "top_view.png"
SIDE_VIEW = "side_view.png"

SUMMARY_COLUMNS = ["snake", "friction", "lift", "phase", "com_dx", "com_dy", "com_dz",
                   "com_along", "com_across", "heading_change_rad", "turning_rate_rad_s",
                   "finite", "fail_time_s", "fail_reason", "off_ground_element_steps"]


@dataclass(frozen=True)
class SimulateConfig(RunOptions):
    """One ``snakenav simulate`` run.  The batch is the grid ``lift x phase``."""

    friction: str = field(default="anisotropic", metadata=opt(
        "ground friction preset (uniform ground; on a terrain: faces without a material)",
        choices=tuple(sorted(FRICTION_PRESETS))))
    court: str | None = field(default=None, metadata=opt(
        "heterogeneous friction court (replaces --friction; on a terrain: assigns face classes)",
        choices=tuple(COURTS), metavar="COURT"))
    terrain: str | None = field(default=None, metadata=opt(
        "mesh terrain file (.obj, .ply, .stl) or elevation raster (.tif) instead of the analytic plane",
        metavar="FILE"))
    tail: tuple[float, ...] = field(default=(0.0, 0.0), metadata=opt(
        "initial tail position X Y [m] (the snakes start straight along --heading, on the ground)",
        metavar="XY"))
    heading: float = field(default=0.0, metadata=opt(
        "initial heading of the body, tail to head [rad] (0: along +x); --heading-spread adds random "
        "deviations around it", metavar="RAD"))
    lift: tuple[float, ...] = field(default=(0.0,), metadata=opt(
        "vertical-wave activation ratio(s) A in [0, 1]", metavar="A"))
    phase: tuple[float, ...] = field(default=(0.0,), metadata=opt(
        "vertical-wave phase offset(s) Phi in [0, 1]", metavar="P"))
    time: float = field(default=10.0, metadata=opt("simulated time [s]", metavar="S"))
    seed: int = field(default=0, metadata=opt("seed of the random initial headings"))
    heading_spread: float = field(default=0.0, metadata=opt(
        "standard deviation of random initial headings around --heading [rad] (0: all along --heading)"))
    snapshots: int = field(default=5, metadata=opt("body snapshots drawn in the figures"))
    penetration_limit: float | None = field(default=None, metadata=opt(
        "penetration [m] past which a snake is flagged 'deep penetration' and frozen instead of pushed out "
        "(default: the radius R, i.e. an element's centreline reached the surface; inf: never flag)", metavar="M"))
    friction_law: str = field(default="total", metadata=opt(
        "how kinetic friction scales with the contact: 'total' (with the whole normal force, the default and "
        "the law of every shipped result) or 'cancellation' (with its part that cancels the body's push into "
        "the ground only: PyElastica 1.0's law)", choices=("total", "cancellation")))
    lateral_sensing: str = field(default="total", metadata=opt(
        "the lateral contact force the snakes sense (H1): 'total' (the horizontal part across the body of the "
        "whole contact force, the default) or 'friction' (of the friction force alone; the same on a "
        "horizontal plane)", choices=LATERAL_SENSING))
    record_bodies: float = field(default=0.0, metadata=opt(
        "record every snake's whole body at this many frames per second for `snakenav view` / "
        "`snakenav video` (bodies.npz; 0: off, the viewer then shows the bodies at the period ends)",
        metavar="HZ"))
    snake: SnakeSpec = field(default_factory=SnakeSpec)
    load: MeshLoad = field(default_factory=MeshLoad)

    def __post_init__(self) -> None:
        if self.friction not in FRICTION_PRESETS:
            raise ValueError(f"friction must be one of {sorted(FRICTION_PRESETS)}, got {self.friction!r}")
        if self.court is not None and self.court not in COURTS:
            raise ValueError(f"court must be one of {list(COURTS)}, got {self.court!r}")
        if self.terrain is not None and (not isinstance(self.terrain, str) or not self.terrain):
            raise ValueError(f"terrain must be a file name, got {self.terrain!r}")
        if not isinstance(self.tail, tuple) or len(self.tail) != 2 or not all(
                isinstance(v, (int, float)) and math.isfinite(v) for v in self.tail):
            raise ValueError(f"tail needs 2 finite values X Y [m], got {self.tail!r}")
        for name in ("lift", "phase"):
            vals = getattr(self, name)
            if not isinstance(vals, tuple) or not vals:
                raise ValueError(f"{name} needs at least one value, got {vals!r}")
            for v in vals:
                if not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 <= v <= 1.0:
                    raise ValueError(f"{name} values must be in [0, 1], got {v!r}")
        if not isinstance(self.time, (int, float)) or not math.isfinite(self.time) or self.time <= 0:
            raise ValueError(f"time must be a finite number > 0 s, got {self.time!r}")
        interval = self.sample_interval
        k = self.time / interval
        if not k <= MAX_SAMPLES:
            raise ValueError(f"time = {self.time:g} s is {k:.3g} sampling intervals ({interval:g} s each), more "
                             f"than the {MAX_SAMPLES:.0e} a run can hold")
        if abs(k - round(k)) > 1e-6 * max(k, 1.0) or round(k) < 1:
            raise ValueError(f"time = {self.time:g} s must be a whole number of sampling intervals "
                             f"({interval:g} s = period / samples_per_period)")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2 ** 63:
            raise ValueError(f"seed must be an int in [0, 2^63), got {self.seed!r}")
        if not isinstance(self.heading, (int, float)) or not math.isfinite(self.heading):
            raise ValueError(f"heading must be a finite angle [rad], got {self.heading!r}")
        if not math.isfinite(self.heading_spread) or self.heading_spread < 0:
            raise ValueError(f"heading_spread must be >= 0 rad, got {self.heading_spread!r}")
        if self.penetration_limit is not None and not (self.penetration_limit > 0):
            raise ValueError(f"penetration_limit must be > 0 m (inf: never flag), got {self.penetration_limit!r}")
        if not isinstance(self.snapshots, int) or self.snapshots < 1:
            raise ValueError(f"snapshots must be an int >= 1, got {self.snapshots!r}")
        check_record_rate(self.record_bodies, self.snake)

    @property
    def sample_interval(self) -> float:
        return self.snake.period / self.snake.samples_per_period

    @property
    def batch(self) -> int:
        return len(self.lift) * len(self.phase)

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(lift, phase) per snake, each (B,): lift outer, phase inner."""
        lift, phase = np.meshgrid(np.asarray(self.lift, float), np.asarray(self.phase, float), indexing="ij")
        return lift.ravel(), phase.ravel()

    def intervals(self) -> list[float]:
        """Durations of the compiled calls: whole periods, then the remainder."""
        T = self.snake.period
        n_full = int(math.floor(self.time / T + 1e-9))
        rest = self.time - n_full * T
        out = [T] * n_full
        if rest > 1e-9 * T:
            out.append(round(rest / self.sample_interval) * self.sample_interval)
        return out

    def check_budget(self) -> None:
        """Refuse (run_folders.TooLarge) a run whose recorded arrays or compute are past the limits."""
        spec, B = self.snake, self.batch
        periods = math.ceil(self.time / spec.period)
        # per period: the node snapshot, the COM track, contact samples (x2 while gathered and stacked)
        per_period = 8.0 * B * (3 * (spec.n_elem + 1) + 6 * spec.samples_per_period + 8)
        check_budget(f"simulate of {B} snakes for {self.time:g} s", memory_bytes=2.0 * periods * per_period,
                     element_steps=self.time / spec.dt * spec.n_elem * B, cores=1)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SimulateConfig":
        data = dict(data)
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown SimulateConfig field(s): {sorted(unknown)}")
        if "snake" in data and isinstance(data["snake"], dict):
            data["snake"] = SnakeSpec.from_dict(data["snake"])
        if "load" in data and isinstance(data["load"], dict):
            load = {k: tuple(v) if isinstance(v, list) else v for k, v in data["load"].items()}
            data["load"] = MeshLoad(**load)
        for k in ("lift", "phase", "tail"):
            if k in data:
                data[k] = tuple(data[k])
        return cls(**data)


def _report_failure(b: int, lift: float, phase: float, t: float, reason: str) -> None:
    tqdm = require("tqdm", "tqdm")

    tqdm.write(f"snakenav simulate: snake {b} (lift {lift:g}, phase {phase:g}) became non-finite "
               f"at t = {t:.4g} s: {reason}; it is frozen and the rest of the batch goes on",
               file=sys.stderr)


def run_simulate(config: SimulateConfig) -> Path:
    """Run the batch of ``config`` and write its run folder; returns the folder."""
    tqdm = require("tqdm", "tqdm")

    spec = config.snake
    B = config.batch
    config.check_budget()
    out = out_path(config.out, "runs/simulate-%Y%m%d-%H%M%S")
    lift, phase = config.grid()
    ground = make_ground(config)  # before the run folder: a bad terrain leaves nothing behind
    model = build_model(spec, ground)
    rng = np.random.default_rng(config.seed)
    heading0 = config.heading + (rng.normal(0.0, config.heading_spread, B) if config.heading_spread > 0
                                 else np.zeros(B))
    try:
        state = init_state(model, B, tail=config.tail, heading=heading0)
    except ValueError as exc:  # no terrain under the start
        raise InputError(f"cannot place the snakes: {exc}") from None
    control = Control(lift=lift, phase=phase)

    folder = create_run_folder(out, overwrite=config.overwrite, command="simulate")
    write_config(folder, "simulate", config.to_dict())
    run_started(folder)

    mass = model.mass
    com0 = np.einsum("i,cib->cb", mass, state.x) / mass.sum()
    times, coms = [np.zeros(1)], [com0[None]]
    period_time, headings, nodes = [0.0], [heading_of(state.x[:, -1, :], state.x[:, 0, :])], [state.x.copy()]
    c_lat, c_vert = [], []
    off_ground = np.zeros(B, dtype=np.int64)
    reported = np.zeros(B, dtype=bool)
    edge_box = face_box(model)
    at_edge = np.zeros(B, dtype=bool)  # flagged with the body at the terrain's edge (EDGE_NOTE)
    t = 0.0
    hz = config.record_bodies
    bodies = BodyRecorder(hz, state.x) if hz else None
    if hz:
        print(size_note("simulate", hz, config.time, spec.n_elem + 1, B), file=sys.stderr)
    with tqdm(total=config.time, unit="s", desc="simulated time", disable=not config.progress,
              file=sys.stderr, bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]") as bar:
        for duration in config.intervals():
            state, step, frames, offsets = advance_recorded(model, state, control, duration, hz=hz)
            if bodies is not None:
                bodies.add(t, frames, offsets)
            K = step.com_track.shape[0]
            times.append(t + duration * np.arange(1, K + 1) / K)
            coms.append(step.com_track)
            t += duration
            period_time.append(t)
            headings.append(step.heading)
            nodes.append(step.x)
            c_lat.append(step.contact_lateral)
            c_vert.append(step.contact_vertical)
            off_ground += step.off_ground
            failed = np.flatnonzero(~step.finite & ~reported)
            if failed.size:
                at_edge[failed] = terrain_edge_reached(edge_box, step.x[:, :, failed], 2.0 * spec.radius)
            for b in failed:
                _report_failure(int(b), lift[b], phase[b], float(step.fail_time[b]),
                                step.fail_reason[b] + (EDGE_NOTE if at_edge[b] else ""))
                reported[b] = True
            bar.update(duration)

    time_track = np.concatenate(times)
    com = np.concatenate(coms, axis=0)
    heading = np.unwrap(np.stack(headings), axis=0)
    nodes = np.stack(nodes)
    finite = state.alive.astype(bool)
    write_npz(folder, TRAJECTORIES, time=time_track, com=com, period_time=np.asarray(period_time),
              heading=heading, nodes=nodes, contact_lateral=np.stack(c_lat),
              contact_vertical=np.stack(c_vert), off_ground=off_ground, lift=lift, phase=phase, finite=finite,
              fail_time=state.fail_time, heading0=heading0)
    if bodies is not None:
        bodies.save(folder, radius=spec.radius, length=spec.length)

    ground_name = config.court or config.friction
    disp = com[-1] - com[0]
    along = disp[0] * np.cos(heading0) + disp[1] * np.sin(heading0)
    across = -disp[0] * np.sin(heading0) + disp[1] * np.cos(heading0)
    dh = heading[-1] - heading[0]
    reasons = [_reason(c) + (EDGE_NOTE if at_edge[b] else "") for b, c in enumerate(state.fail_code)]
    rows = [{
        "snake": b, "friction": ground_name, "lift": float(lift[b]), "phase": float(phase[b]),
        "com_dx": float(disp[0, b]), "com_dy": float(disp[1, b]), "com_dz": float(disp[2, b]),
        "com_along": float(along[b]), "com_across": float(across[b]),
        "heading_change_rad": float(dh[b]), "turning_rate_rad_s": float(dh[b] / config.time),
        "finite": bool(finite[b]), "fail_time_s": float(state.fail_time[b]), "fail_reason": reasons[b],
        "off_ground_element_steps": int(off_ground[b]),
    } for b in range(B)]
    write_csv(folder, SUMMARY, rows, SUMMARY_COLUMNS)

    labels = [f"\u03a6 = {phase[b]:.2f}, A = {lift[b]:.2f}" + ("" if finite[b] else " (failed)")
              for b in range(B)]
    picks = np.unique(np.round(np.linspace(0, len(period_time) - 1, config.snapshots + 1)[1:]).astype(int))
    snap_times = [float(period_time[i]) for i in picks]
    title = f"{ground_name} friction, {config.time:g} s"
    if config.terrain:
        title = f"{Path(config.terrain).name} ({ground_name} where unassigned), {config.time:g} s"
        if config.court:
            title = f"{Path(config.terrain).name} with {config.court} friction, {config.time:g} s"
    plots.top_view(com, nodes[picks], labels, spec.length, folder / TOP_VIEW, snap_times,
                   title=f"Top view: {title}", radius=spec.radius,
                   **_underlay(ground, config, com, nodes, spec.length))
    under = ground.height
    if ground.mesh is not None:
        under = surface_heights(ground.mesh, nodes[picks][:, 0], nodes[picks][:, 1])
    plots.side_view(nodes[picks], labels, spec.length, folder / SIDE_VIEW, under,
                    spec.radius, snap_times, title=f"Side view: {title}")
    finish_run(folder, "simulate", failed=all_flagged(reasons, finite))
    return folder


def all_flagged(reasons, finite) -> str | None:
    """The failure of a run whose every snake was flagged (``finite`` all False), with the count of
    each reason; None when a snake ran to the end."""
    finite = np.asarray(finite, dtype=bool)
    if finite.size == 0 or finite.any():
        return None
    counts = Counter(str(r).split(" (")[0] or "flagged" for r in reasons)
    return (f"every snake ({finite.size}) was flagged by the engine's guards and frozen "
            f"({', '.join(f'{why}: {n}' for why, n in counts.most_common())})")


def make_ground(config: SimulateConfig):
    """The :class:`~snakenav.ground.contact.Ground` of ``config``: plane, court or mesh terrain
    (:func:`snakenav.ground.loading.make_ground`)."""
    return ground_of(config.friction, config.court, config.terrain, config.load, config.snake,
                     config.penetration_limit, config.friction_law, config.lateral_sensing)


def _underlay(ground, config: SimulateConfig, com, nodes, length: float) -> dict[str, Any]:
    """Court regions or terrain elevation under the tracks (a box 1 L around them)."""
    if config.court is None and config.terrain is None:
        return {}
    xy = np.concatenate([com[:, :2].transpose(1, 0, 2).reshape(2, -1),
                         nodes[:, :2].transpose(1, 0, 2, 3).reshape(2, -1)], axis=1)
    xy = xy[:, np.all(np.isfinite(xy), axis=0)]
    lo, hi = xy.min(axis=1) - length, xy.max(axis=1) + length
    if ground.mesh is None:
        xs, ys, cls = rasters.court_raster(ground.friction, (lo[0], hi[0]), (lo[1], hi[1]), 400)
        return {"materials": (xs, ys, cls, [m.name for m in ground.friction.materials])}
    x0, x1, y0, y1 = ground.mesh.region
    box = (max(lo[0], x0), min(hi[0], x1)), (max(lo[1], y0), min(hi[1], y1))
    xs, ys, z, cls = rasters.elevation_raster(ground.mesh, *box, pixels=400)
    return {"elevation": (xs, ys, z, cls, ground.mesh.class_names)}


def _reason(code) -> str:
    return FAIL_NAMES.get(int(code), f"failure code {int(code)}")


EDGE_NOTE = " (the body had reached the terrain's edge, past which there is no ground)"


def face_box(model) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax) [m] of the faces of the model's mesh (None on the analytic plane)."""
    mesh = model.ground.mesh
    if mesh is None:
        return None
    fd = mesh.face_data  # columns 12..15: each face's x and y extent (snakenav.ground.grid)
    return float(fd[:, 12].min()), float(fd[:, 13].max()), float(fd[:, 14].min()), float(fd[:, 15].max())


def terrain_edge_reached(box, x, margin: float) -> np.ndarray:
    """(B,) True where a snake's nodes x (3, n+1, B) reach within ``margin`` [m] of the edge of
    the faces' ``box`` (:func:`face_box`), or past it (always False without a box): a flag there
    is the body dropping over the edge, not a failure of the contact."""
    if box is None:
        return np.zeros(x.shape[-1], dtype=bool)
    x0, x1, y0, y1 = box
    out = (x[0] < x0 + margin) | (x[0] > x1 - margin) | (x[1] < y0 + margin) | (x[1] > y1 - margin)
    return out.any(axis=0)


__all__ = ["SimulateConfig", "run_simulate", "make_ground", "SUMMARY_COLUMNS"]
