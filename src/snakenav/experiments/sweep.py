"""``snakenav sweep``: the pre-training sensing sweep (the paper's Figure 2a) and calibration.

At lift A = 1 the vertical phase offset Phi runs over ``--phases`` values evenly spaced on
[0, 1] (both ends included), all of them as one batch per ground friction (anisotropic and
isotropic by default), for ``--time`` seconds, one period per compiled call.  Over the last
``--window`` seconds, per snake:

* ``H1_mean``, ``H1_std``, ``H2_mean``, ``H2_std`` [N]: mean and (population) standard
  deviation of the per-period sensing outputs H_j = (1/T) int |hhat_j| dt of the lateral (1)
  and vertical (2) FPF groups;
* ``turn_rate`` [rad/s]: heading change over the window (unwrapped) / window;
* ``speed`` [m/s]: mean over the window's periods of the horizontal centre-of-mass
  displacement per period / T (the COM track sampled at the period ends).

The run folder holds ``config.json``, ``sweep.csv`` (one row per friction and Phi),
``tracks.npz`` (COM tracks and per-period H, heading), ``sweep.png`` (H1 and H2 against Phi
with error bars for both frictions, and a row of COM-track insets per friction coloured by
Phi) and ``calibration.json`` (:mod:`snakenav.calibration`: H_s, H_r, H_i, phase remaps),
written when both the anisotropic and the isotropic ground were swept.  ``--record-bodies HZ``
adds ``bodies.npz`` (every snake's nodes at HZ frames per second, in the rows' order, for
``snakenav view``; :mod:`snakenav.rl.recording`).

With ``--ray [ADDRESS]`` each ground's phases run as Ray tasks (split into as many parts as
the cluster runs at once, one part per ground with ``--record-bodies``; :mod:`snakenav.cluster`):
each snake's run does not depend on its batch, so the files are those of a local sweep.
"""

from __future__ import annotations

import io
import math
import sys
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..calibration import CALIBRATION_NAME, calibrate
from ..cluster import RaySpec, cluster_session
from ..config import FRICTION_PRESETS, FrictionMap, RunOptions, SnakeSpec, friction_scale
from ..extras import require
from ..rl.recording import BodyRecorder, advance_recorded, check_record_rate, save_sweep_bodies, size_note
from ..rod.interval import Control
from ..rod.model import Ground, build_model
from ..rod.state import heading_of, init_state
from ..run_folders import (
    atomic_write_bytes,
    check_budget,
    finish_run,
    open_resumable,
    out_path,
    package_version,
    run_started,
    save_figure,
    write_config,
    write_csv,
    write_npz,
)
from ..sensing import FPFSpec
from ..validation import opt

SWEEP_CSV = "sweep.csv"
SWEEP_PNG = "sweep.png"
TRACKS = "tracks.npz"
COLUMNS = ["friction", "phase", "lift", "H1_mean", "H1_std", "H2_mean", "H2_std", "turn_rate", "speed",
           "finite"]


@dataclass(frozen=True)
class SweepConfig(RunOptions):
    """One ``snakenav sweep`` run: Phi over [0, 1] at A = ``lift``, one batch per friction."""

    phases: int = field(default=21, metadata=opt("number K of phase offsets Phi, evenly spaced on [0, 1]",
                                                  metavar="K"))
    time: float = field(default=30.0, metadata=opt("simulated time per friction [s] (whole periods)",
                                                    metavar="S"))
    window: float = field(default=20.0, metadata=opt(
        "averaging window: the last S seconds of the run (whole periods)", metavar="S"))
    lift: float = field(default=1.0, metadata=opt("vertical-wave activation ratio A in [0, 1]", metavar="A"))
    frictions: tuple[str, ...] = field(default=("anisotropic", "isotropic"), metadata=opt(
        "ground friction presets to sweep", metavar="F"))
    record_bodies: float = field(default=0.0, metadata=opt(
        "record whole bodies at this many frames per second for `snakenav view` (bodies.npz; 0: off)",
        metavar="HZ"))
    snake: SnakeSpec = field(default_factory=SnakeSpec)
    sensing: FPFSpec = field(default_factory=FPFSpec, metadata={"option_prefix": "fpf"})
    ray: RaySpec = field(default_factory=RaySpec)

    def __post_init__(self) -> None:
        if isinstance(self.phases, bool) or not isinstance(self.phases, int) or self.phases < 2:
            raise ValueError(f"phases must be an int >= 2, got {self.phases!r}")
        T = self.snake.period
        for name in ("time", "window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0 s, got {v!r}")
            k = v / T
            if abs(k - round(k)) > 1e-6 * max(k, 1.0):
                raise ValueError(f"{name} = {v:g} s must be a whole number of periods T = {T:g} s")
        if self.window > self.time + 1e-9:
            raise ValueError(f"window = {self.window:g} s must not exceed time = {self.time:g} s")
        if not isinstance(self.lift, (int, float)) or not math.isfinite(self.lift) or not 0 <= self.lift <= 1:
            raise ValueError(f"lift must be in [0, 1], got {self.lift!r}")
        if not isinstance(self.frictions, tuple) or not self.frictions:
            raise ValueError(f"frictions needs at least one preset, got {self.frictions!r}")
        for f in self.frictions:
            if f not in FRICTION_PRESETS:
                raise ValueError(f"frictions must be among {sorted(FRICTION_PRESETS)}, got {f!r}")
        if len(set(self.frictions)) != len(self.frictions):
            raise ValueError(f"frictions must not repeat, got {self.frictions!r}")
        if abs(self.sensing.period - T) > 1e-9 * T:
            # the filter's oscillators run at 2 pi / its period; the sweep's signals repeat with T
            raise ValueError(f"the FPF period {self.sensing.period:g} s differs from the gait period "
                             f"T = {T:g} s: give both --period and --fpf-period")
        check_record_rate(self.record_bodies, self.snake)

    @property
    def periods(self) -> int:
        return int(round(self.time / self.snake.period))

    @property
    def window_periods(self) -> int:
        return int(round(self.window / self.snake.period))

    def phase_values(self) -> np.ndarray:
        return np.round(np.linspace(0.0, 1.0, self.phases), 12)

    def settings(self) -> dict[str, Any]:
        """The sweep settings that the calibration's fingerprint covers."""
        return {"phases": self.phases, "time": float(self.time), "window": float(self.window),
                "lift": float(self.lift)}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def sweep_friction(config: SweepConfig, friction: str, bar=None, index: np.ndarray | None = None
                   ) -> dict[str, np.ndarray]:
    """Run the K snakes of one friction; per-period H (P, 2, K), heading (P+1, K), COM track.

    ``index``: the phases (indices into ``config.phase_values()``) to run instead of all of them,
    a Ray task's share; each snake's sensors are seeded by its phase's index, as in the whole
    batch, and ``bar`` advances by the share's fraction of each period."""
    phase = config.phase_values() if index is None else config.phase_values()[np.asarray(index)]
    K = phase.size
    model = build_model(config.snake, Ground(friction=FrictionMap.uniform(friction, **friction_scale(config.snake))),
                        sensing=config.sensing)
    state = init_state(model, K, seeds=index)
    control = Control(lift=np.full(K, float(config.lift)), phase=phase)
    mass = model.mass
    com0 = np.einsum("i,cib->cb", mass, state.x) / mass.sum()
    H, headings, tracks, ends = [], [heading_of(state.x[:, -1, :], state.x[:, 0, :])], [com0[None]], [com0]
    bodies = BodyRecorder(config.record_bodies, state.x) if config.record_bodies else None
    for p in range(config.periods):
        state, out, frames, offsets = advance_recorded(model, state, control, hz=config.record_bodies)
        if bodies is not None:
            bodies.add(p * config.snake.period, frames, offsets)
        H.append(out.H)
        headings.append(out.heading)
        tracks.append(out.com_track)
        ends.append(out.com_track[-1])
        if bar is not None:
            bar.update(config.snake.period * K / config.phases)
    return {"phase": phase, "H": np.stack(H), "heading": np.unwrap(np.stack(headings), axis=0),
            "com": np.concatenate(tracks, axis=0), "com_end": np.stack(ends),
            "finite": state.alive.astype(bool), "bodies": bodies}


def summarize(config: SweepConfig, friction: str, res: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """One CSV row per Phi: window statistics of H1, H2, turning rate and speed."""
    W, T = config.window_periods, config.snake.period
    Hw = res["H"][-W:]  # (W, 2, K)
    mean, std = Hw.mean(axis=0), Hw.std(axis=0)
    head = res["heading"]
    turn = (head[-1] - head[-1 - W]) / (W * T)
    ends = res["com_end"][-1 - W:]  # (W+1, 3, K)
    step = np.linalg.norm(np.diff(ends[:, :2], axis=0), axis=1)  # (W, K)
    speed = step.mean(axis=0) / T
    rows = []
    for k, phi in enumerate(res["phase"]):
        fin = bool(res["finite"][k]) and bool(np.all(np.isfinite(Hw[:, :, k])))
        nan = float("nan")
        rows.append({"friction": friction, "phase": float(phi), "lift": float(config.lift),
                     "H1_mean": float(mean[0, k]) if fin else nan, "H1_std": float(std[0, k]) if fin else nan,
                     "H2_mean": float(mean[1, k]) if fin else nan, "H2_std": float(std[1, k]) if fin else nan,
                     "turn_rate": float(turn[k]) if fin else nan, "speed": float(speed[k]) if fin else nan,
                     "finite": fin})
    return rows


PIECES = "pieces"
_NOT_COMPARED = ("overwrite", "progress", "out", "ray")  # --ray: where it runs, not what it computes


def _open_sweep_folder(config: SweepConfig) -> tuple[Path, bool]:
    """(run folder, resumed): a new folder, or the folder of an interrupted run of the same sweep."""
    out = out_path(config.out, "runs/sweep-%Y%m%d-%H%M%S")
    return open_resumable(out, "sweep", config.to_dict(), overwrite=config.overwrite,
                          comparable=lambda d: {k: v for k, v in d.items() if k not in _NOT_COMPARED})


def _save_piece(path: Path, res: dict[str, Any]) -> None:
    arrays = {k: v for k, v in res.items() if k != "bodies"}
    if res.get("bodies") is not None:
        arrays["bodies_time"] = np.asarray(res["bodies"].time)
        arrays["bodies_x"] = np.stack(res["bodies"].frames)
        arrays["bodies_hz"] = np.float64(res["bodies"].hz)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _load_piece(path: Path, config: SweepConfig) -> dict[str, Any] | None:
    """A saved ground of an interrupted sweep; None (with a warning) if it is unreadable or does not fit."""
    try:
        with np.load(path) as data:
            res = {k: data[k] for k in data.files}
        if res["H"].shape != (config.periods, 2, config.phases) or (config.record_bodies and "bodies_x" not in res):
            raise ValueError("its shape does not fit this sweep")
    except Exception as exc:  # noqa: BLE001 -- any damage: recompute this ground
        print(f"snakenav sweep: {str(path)!r} is unreadable or partial ({type(exc).__name__}: {exc}); "
              f"recomputing it", file=sys.stderr)
        return None
    res["bodies"] = (SimpleNamespace(time=list(res.pop("bodies_time")), frames=res.pop("bodies_x"),
                                     hz=float(res.pop("bodies_hz"))) if "bodies_x" in res else None)
    return res


def _sweep_on_ray(config: SweepConfig, folder: Path, cluster, bar) -> dict[str, dict[str, Any]]:
    """Every ground's results: the saved pieces loaded, the others run as Ray tasks (parts of
    their phases) and saved as pieces as each ground completes."""
    done: dict[str, dict[str, Any]] = {}
    for f in config.frictions:
        piece = folder / PIECES / f"{f}.npz"
        res = _load_piece(piece, config) if piece.is_file() else None
        if res is not None:
            done[f] = res
            bar.total -= config.time
            bar.refresh()
    todo = [f for f in config.frictions if f not in done]
    if not todo:
        return done
    n_parts = 1 if config.record_bodies else max(1, min(config.phases, -(-cluster.slots // len(todo))))
    splits = np.array_split(np.arange(config.phases), n_parts)
    jobs = [((f, j), {"friction": f, "index": ix}, config.time * ix.size / config.phases)
            for f in todo for j, ix in enumerate(splits)]
    got: dict[str, dict[int, dict[str, Any]]] = {f: {} for f in todo}

    def collect(key, res) -> None:
        f, j = key
        got[f][j] = res
        if len(got[f]) == n_parts:  # the ground is complete: one piece, as a local run saves it
            parts = [got[f][i] for i in range(n_parts)]
            last = {"phase": 0, "H": 2, "heading": 1, "com": 2, "com_end": 2, "finite": 0}
            res = {k: np.concatenate([p[k] for p in parts], axis=a) for k, a in last.items()}
            res["bodies"] = parts[0]["bodies"]
            _save_piece(folder / PIECES / f"{f}.npz", res)
            run_started(folder)
            done[f] = res

    cluster.map(sweep_friction, {"config": config}, jobs, collect, bar=bar, what="sweep part")
    return done


def run_sweep(config: SweepConfig) -> Path:
    """Run the sweep of ``config`` and write its run folder; returns the folder.

    Each ground's batch (every phase of it in one engine call) is saved in ``pieces/`` as soon
    as it is done; rerunning the same command on the same ``--out`` resumes from them.
    """
    with cluster_session(config.ray, "sweep") as cluster:  # before any file: an unreachable cluster writes nothing
        return _run_sweep(config, cluster)


def _run_sweep(config: SweepConfig, cluster=None) -> Path:
    tqdm = require("tqdm", "tqdm")

    K, G = config.phases, len(config.frictions)
    check_budget(f"sweep of {K} phases x {G} grounds for {config.time:g} s",
                 memory_bytes=3.0 * 8.0 * G * K * config.periods * (8 + 3 * config.snake.samples_per_period),
                 element_steps=config.time / config.snake.dt * config.snake.n_elem * K * G)
    folder, resumed = _open_sweep_folder(config)
    (folder / PIECES).mkdir(exist_ok=True)
    t0 = _time.perf_counter()
    if config.record_bodies:
        print(size_note("sweep", config.record_bodies, config.time, config.snake.n_elem + 1,
                        config.phases * len(config.frictions)), file=sys.stderr)
    results, rows = {}, []
    total = config.time * len(config.frictions)
    with tqdm(total=total, unit="s", desc="simulated time", disable=not config.progress, file=sys.stderr,
              bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]") as bar:
        ready = _sweep_on_ray(config, folder, cluster, bar) if cluster is not None else {}
        for friction in config.frictions:
            bar.set_description(f"{friction}")
            piece = folder / PIECES / f"{friction}.npz"
            res = ready.get(friction)  # on Ray: run or loaded there, and counted on the bar
            if res is None:
                res = _load_piece(piece, config) if piece.is_file() else None
                if res is None:
                    res = sweep_friction(config, friction, bar)
                    _save_piece(piece, res)
                    run_started(folder)
                else:
                    bar.total -= config.time
                    bar.refresh()
            results[friction] = res
            rows.extend(summarize(config, friction, res))
            for r in rows[-config.phases:]:
                if not r["finite"]:
                    tqdm.write(f"snakenav sweep: snake phase {r['phase']:g} on {friction} ground became "
                               f"non-finite; its row is NaN", file=sys.stderr)
    wall = _time.perf_counter() - t0
    write_csv(folder, SWEEP_CSV, rows, COLUMNS)
    write_npz(folder, TRACKS, phase=config.phase_values(), frictions=np.array(config.frictions),
              **{f"{f}_{k}": results[f][k] for f in results for k in ("H", "heading", "com", "finite")})
    if config.record_bodies:
        save_sweep_bodies(folder, config, [results[f]["bodies"] for f in config.frictions])
    cal = None
    if {"anisotropic", "isotropic"} <= set(config.frictions):
        try:
            cal = calibrate(rows, config.snake, config.sensing, config.settings(), version=package_version())
        except ValueError as exc:
            print(f"snakenav sweep: no calibration written: {exc}", file=sys.stderr)
        else:
            cal.save(folder / CALIBRATION_NAME)
    else:
        print("snakenav sweep: no calibration written (it needs both anisotropic and isotropic ground)",
              file=sys.stderr)
    plot_sweep(rows, results, folder / SWEEP_PNG, cal, title=f"A = {config.lift:g}, {config.time:g} s, "
               f"statistics over the last {config.window:g} s")
    write_config(folder, "sweep", config.to_dict(), extra={"wall_time_s": round(wall, 2), "resumed": resumed})
    flagged = rows and not any(r["finite"] for r in rows)  # every snake flagged: no row holds a value
    finish_run(folder, "sweep", failed=(f"every snake ({len(rows)}: every phase on every ground) became non-finite"
                                        if flagged else None))
    return folder


def plot_sweep(rows, results, path: Path, cal=None, title: str = "") -> Path:
    """H1, H2 against Phi with error bars per friction; COM-track insets coloured by Phi."""
    matplotlib = require("matplotlib")

    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot")
    cm = require("matplotlib", "cm")

    frictions = list(results)
    K = len(next(iter(results.values()))["phase"])
    fig = plt.figure(figsize=(max(10.0, 0.6 * K), 4.8 + 0.75 * len(frictions)), constrained_layout=True)
    top, bottom = fig.subfigures(2, 1, height_ratios=[4.0, 1.15 * len(frictions)])
    tops = top.subplots(1, 2)
    grid = bottom.add_gridspec(len(frictions), K)
    style = {"anisotropic": ("tab:blue", "o"), "isotropic": ("tab:orange", "s")}
    for j, (key, label) in enumerate((("H1", "H$_1$ (lateral) [N]"), ("H2", "H$_2$ (vertical) [N]"))):
        ax = tops[j]
        for f in frictions:
            color, marker = style.get(f, (None, "^"))
            rr = [r for r in rows if r["friction"] == f]
            ax.errorbar([r["phase"] for r in rr], [r[f"{key}_mean"] for r in rr],
                        yerr=[r[f"{key}_std"] for r in rr], color=color, marker=marker, ms=4, capsize=2,
                        lw=1.2, label=f)
        if key == "H1" and cal is not None:
            for v, name, ls in ((cal.H_s, "H$_s$", "-"), (cal.H_r, "H$_r$", "--"), (cal.H_i, "H$_i$", ":")):
                ax.axhline(v, color="0.35", ls=ls, lw=0.9, label=f"{name} = {v:.3f} N")
        ax.set_xlabel("vertical phase offset $\\Phi$")
        ax.set_ylabel(label)
        ax.set_xlim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Sensing sweep: {title}" if title else "Sensing sweep", fontsize=10)
    cmap = plt.get_cmap("viridis")
    for i, f in enumerate(frictions):
        res = results[f]
        com = res["com"]
        for k in range(K):
            ax = bottom.add_subplot(grid[i, k])
            xy = com[:, :2, k]
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            if len(xy):
                ax.plot(xy[:, 0] - xy[0, 0], xy[:, 1] - xy[0, 1], color=cmap(res["phase"][k]), lw=0.8)
                ax.plot(0, 0, "k.", ms=2)
            ax.set_box_aspect(1.0)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xticks([])
            ax.set_yticks([])
            for s in ax.spines.values():
                s.set_linewidth(0.4)
            if k == 0:
                ax.set_ylabel(f"{f[:5]}.", fontsize=7)
            if i == len(frictions) - 1 and (k % max(1, K // 5) == 0 or k == K - 1):
                ax.set_xlabel(f"{res['phase'][k]:.2f}", fontsize=6)
    sm = cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(0, 1))
    cax = tops[1].inset_axes([0.55, 0.07, 0.4, 0.035])
    fig.colorbar(sm, cax=cax, orientation="horizontal")
    cax.tick_params(labelsize=7)
    cax.set_title("$\\Phi$: colour of the COM tracks below", fontsize=7)
    save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


# ---- command line ----------------------------------------------------------------------------
# SnakeSpec and FPFSpec both have a field ``period``: on the command line the gait's is
# ``--period`` and the filter's ``--fpf-period`` (snakenav.cli prefixes clashing nested options).

__all__ = ["SweepConfig", "run_sweep", "sweep_friction", "summarize", "plot_sweep", "COLUMNS"]
