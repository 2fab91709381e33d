"""The reachability test's core, in memory: a controller on a task over an array of targets,
one snake per target, returning a :class:`ReachResult` (no folder, no files).

    import snakenav as sn
    from snakenav.rl.policies import load_controller

    result = sn.evaluate(load_controller("anisotropic"), sn.TaskSpec(), 7)   # a 7 x 7 grid, 40 s
    print(result.success_rate, result.summary["within_1L_rate"])

:func:`evaluate` runs the targets in batches of ``batch`` snakes; snakes that reach their target
(d < ``task.success_radius`` L) or fail leave the batch, so the engine only advances the ones
still going.  Each target's episode is seeded by its index in ``targets``, so a target's run
does not depend on the batch it falls in.  ``snakenav reach`` (:func:`snakenav.rl.reach.run_reach`)
is this core with a run folder around it: the same batches, saved as they finish and resumed,
optionally run as Ray tasks, and the result written as ``targets.csv``, ``reach.npz``,
``summary.json`` and figures, which :meth:`ReachResult.load` reads back.
"""

from __future__ import annotations

import json
import sys
import time as _time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ..config import HeadRaiseSpec, SnakeSpec
from ..control import Sensed, as_controller
from ..extras import require
from ..rod.engine import FAIL_NAMES
from ..rod.model import Ground
from ..run_folders import InputError, read_csv
from .misses import classify as classify_misses
from .misses import summary as miss_summary
from .navigation import NavigationCore
from .policies import PPOController, combined_parts, policy_meta, policy_snake, switch_parts
from .policy_format import LoadedPolicy, PolicyFile, card_from_sb3
from .task import HEAD_OBS_LAYOUT, TaskSpec
from .worlds import preflight

TARGETS_CSV = "targets.csv"
SUMMARY = "summary.json"
ARRAYS = "reach.npz"
N_EXAMPLES = 8
CSV_COLUMNS = ["index", "x", "y", "x_L", "y_L", "final_distance_L", "min_distance_L", "time_s", "success", "failed",
               "fail_reason", "left_terrain", "miss_cause"]
# the engine's blow-up guards (snakenav.rod.engine.FAIL_NAMES) by short name, for targets.csv and summary.json
FAIL_TAGS = {0: "", 1: "non-finite", 2: "speed", 3: "stretch", 4: "rotation", 5: "penetration"}


def target_grid(n: int, half_width: float | None = None, square=None) -> np.ndarray:
    """(2, n*n) targets [m]: an n x n grid over [-h, h]^2, or over ``square`` (xmin, xmax, ymin,
    ymax), both ends included, x fastest (row-major in y); n = 1: the square's centre."""
    if square is None:
        square = (-half_width, half_width, -half_width, half_width)
    x0, x1, y0, y1 = (float(v) for v in square)
    if n == 1:
        ax, ay = np.array([0.5 * (x0 + x1)]), np.array([0.5 * (y0 + y1)])
    else:
        ax, ay = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
    X, Y = np.meshgrid(ax, ay)
    return np.stack([X.ravel(), Y.ravel()])


def example_indices(targets: np.ndarray, L: float, k: int = N_EXAMPLES) -> np.ndarray:
    """Grid targets nearest to k points evenly spread on a circle around the grid's centre
    (radius 2.5 L, or 80 % of the grid's half-size if that is smaller)."""
    ang = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    centre = 0.5 * (targets.min(axis=1) + targets.max(axis=1))
    half = 0.5 * float(np.min(targets.max(axis=1) - targets.min(axis=1)))
    rad = 2.5 * L if half <= 0 else min(2.5 * L, 0.8 * half) if half < 2.5 * L / 0.8 else 2.5 * L
    pts = centre[:, None] + rad * np.stack([np.cos(ang), np.sin(ang)])
    d = np.hypot(targets[0][:, None] - pts[0][None], targets[1][:, None] - pts[1][None])
    return np.unique(np.argmin(d, axis=0))


def sensed_of(core: NavigationCore, obs: np.ndarray, support: np.ndarray | None = None):
    """The :class:`snakenav.control.Sensed` record of a NavigationCore's batch (``support``: the
    anterior segment's ground support of the last period per slot, where the caller measures it)."""
    return Sensed(obs=obs, H=core.H, time=core.steps * core.T, step=core.steps.copy(), keys=core.keys.copy(),
                  support=None if support is None else np.asarray(support, dtype=np.float64).copy(),
                  heading=np.array(core._heading, dtype=np.float64, copy=True))


def run_targets(controller, task: TaskSpec, targets: np.ndarray, snake: SnakeSpec | None = None,
                track: np.ndarray | None = None, bar=None, seeds=None, lanes: int | None = None,
                head_raise: HeadRaiseSpec | None = None, ground: Ground | None = None) -> dict[str, np.ndarray]:
    """Run one snake per target (2, M) with ``controller``; finished snakes leave the batch.

    ``controller``: a :class:`snakenav.control.Controller` (or any object with ``act(obs)``).
    ``seeds`` (M,) seed each target's episode generator (its sensors' noise and its key for
    sampled actions); default 0..M-1.  ``snakenav reach`` passes the targets' global indices, so
    a target's run does not depend on the chunk it falls in (nor on the batch composition: the
    engine's result for a snake does not depend on its batch, docs/engine.md).  ``lanes``: snakes
    per SIMD block (speed only; None: the engine's default).  ``head_raise``: the head-raising
    input's design (None: the controller's ``head_raise_spec`` if it has one, else the
    :class:`snakenav.config.HeadRaiseSpec` defaults).  ``ground``: a
    ground already built (a mesh kept across calls; then ``task`` names no terrain).

    Returns per target: final and minimum distance [L], time [s], success, failed, the actions
    (M, steps, 2), the active sub-controller (M, steps) (index into ``controller.labels``; -1
    after the run ended), H1 per period (M, steps) [N], the actions NaN after the run ended,
    and, for the indices ``track``, the centre-of-mass and head tracks
    (len(track), steps * samples + 1, 2) [m].
    """
    ctrl = as_controller(controller)
    if head_raise is None:  # the controller's own raising physics (a head-raising design), if it has one
        head_raise = getattr(ctrl, "head_raise_spec", None)
    M = targets.shape[1]
    seeds = np.arange(M) if seeds is None else np.asarray(seeds)
    live = np.arange(M)  # slot -> target index
    core = NavigationCore(M, task, snake, lanes=lanes, head_raise=head_raise, ground=ground)
    core.check_targets(targets)
    core.seed(seeds)
    obs = core.reset(targets=targets)
    ctrl.start(live.size)
    steps = core.max_steps
    L, T = core.L, core.T
    K = core.snake.samples_per_period
    track = np.zeros(0, np.int64) if track is None else np.asarray(track, dtype=np.int64)
    tracks = np.full((track.size, steps * K + 1, 2), np.nan)
    head_tracks = np.full((track.size, steps + 1, 2), np.nan)
    mass = core.model.mass
    com0 = np.einsum("i,cib->cb", mass, core.state.x[:2]) / mass.sum()
    tracks[:, 0] = com0[:, track].T
    head_tracks[:, 0] = core.head[:, track].T
    actions = np.full((M, steps, 2), np.nan)
    active = np.full((M, steps), -1, dtype=np.int8)
    regime = np.full((M, steps), -1, dtype=np.int8)  # remap regime used (-1: the task's), for replays
    H1 = np.full((M, steps), np.nan)
    # per period: the head's pose (x, y [m], heading [rad]) and the anterior segment's ground
    # support (snakenav.rl.misses; NaN on the CUDA backend, whose full outputs stay on the GPU)
    head_pose = np.full((M, steps, 3), np.nan, dtype=np.float32)
    support = np.full((M, steps), np.nan, dtype=np.float32)
    head_raise = np.full((M, steps), np.nan, dtype=np.float32)  # the adaptation inputs per period (NaN: ended)
    lift_gain = np.full((M, steps), np.nan, dtype=np.float32)
    final = np.full(M, np.nan)
    mind = np.full(M, np.nan)
    t_used = np.full(M, np.nan)
    success = np.zeros(M, bool)
    failed = np.zeros(M, bool)
    left = np.zeros(M, bool)
    fail_code = np.zeros(M, np.int8)  # which guard flagged a failed snake (snakenav.rod.engine.FAIL_NAMES)
    codes = _fail_codes()
    where_track = {int(t): j for j, t in enumerate(track)}
    last_support = np.full(M, np.nan)  # per live slot: the anterior support of the last period
    for k in range(steps):
        dec = ctrl.decide(sensed_of(core, obs, last_support))
        a = np.asarray(dec.actions, dtype=np.float64).reshape(live.size, 2)
        actions[live, k] = np.clip(a, -1.0, 1.0)
        active[live, k] = np.asarray(dec.active)
        if dec.regime is not None:
            regime[live, k] = np.asarray(dec.regime)
        if dec.head_raise is not None:
            head_raise[live, k] = np.asarray(dec.head_raise)
        if dec.lift_gain is not None:
            lift_gain[live, k] = np.asarray(dec.lift_gain)
        obs, _, term, trunc, infos = core.step(a, regime=dec.regime, head_raise=dec.head_raise,
                                               lift_gain=dec.lift_gain)
        H1[live, k] = core.H[0]
        head_pose[live, k, :2] = core.head.T
        head_pose[live, k, 2] = core._heading
        last_support = core.anterior_support()
        support[live, k] = last_support
        if track.size:
            seg = core.last_com_track
            for s, t in enumerate(live):
                j = where_track.get(int(t))
                if j is not None:
                    tracks[j, 1 + k * K: 1 + (k + 1) * K] = seg[:, :, s]
                    head_tracks[j, 1 + k] = core.head[:, s]
        done = term | trunc
        if bar is not None:
            bar.update(int(live.size))
        if np.any(done):
            idx = np.flatnonzero(done)
            tgt = live[idx]
            final[tgt] = core.dist[idx] / L
            mind[tgt] = core.min_dist[idx] / L
            t_used[tgt] = core.steps[idx] * T
            success[tgt] = [infos[i]["success"] for i in idx]
            failed[tgt] = [infos[i]["failed"] for i in idx]
            left[tgt] = [infos[i].get("left_terrain", False) for i in idx]
            fail_code[tgt] = [codes.get(infos[i].get("fail_reason", ""), -1) if infos[i]["failed"] else 0
                              for i in idx]
            keep = np.flatnonzero(~done)
            if bar is not None:
                bar.total -= int(idx.size) * (steps - k - 1)
                bar.refresh()
            if keep.size == 0:
                break
            core.keep(keep)
            ctrl.keep(keep)
            obs = obs[keep]
            last_support = last_support[keep]
            live = live[keep]
    return {"final_distance": final, "min_distance": mind, "time": t_used, "success": success, "failed": failed,
            "left_terrain": left, "fail_code": fail_code, "actions": actions, "active": active, "H1": H1, "tracks": tracks, "head_tracks": head_tracks,
            "regime": regime, "head_raise": head_raise, "lift_gain": lift_gain, "head_pose": head_pose,
            "anterior_support": support}


def _fail_codes() -> dict[str, int]:
    return {name: int(code) for code, name in FAIL_NAMES.items()}


def run_chunk(controller, task: TaskSpec, snake: SnakeSpec, targets: np.ndarray, index: np.ndarray,
              track: np.ndarray, bar=None) -> dict[str, np.ndarray]:
    """One chunk of a test (as ``snakenav reach`` saves it in ``chunks/``): :func:`run_targets` of the targets (2, m)
    with global indices ``index`` (their seeds), the example tracks ``track`` (positions in the
    chunk), and the chunk's compute time.  The same function runs locally and as a Ray task."""
    t0 = _time.perf_counter()
    res = run_targets(controller, task, targets, snake, track=track, bar=bar, seeds=index)
    return {**res, "index": index, "track_index": index[track], "wall_s": np.float64(_time.perf_counter() - t0)}



@dataclass(frozen=True)
class ReachResult:
    """The outcome of a reachability test: ``targets`` (2, M) [m]; ``arrays``, per target (the
    arrays of reach.npz: final and minimum distance [L], time [s], success, failed, fail_code,
    left_terrain, actions, tracks ...); ``rows``, the table of targets.csv (one dict per target, its values typed); ``summary``, the
    numbers of summary.json (success rate, within 1 L, failures by reason, the protocol)."""

    targets: np.ndarray
    arrays: dict
    rows: list
    summary: dict

    @property
    def success_rate(self) -> float:
        return float(self.summary["success_rate"])

    @classmethod
    def load(cls, folder: str | Path) -> "ReachResult":
        """The result of the finished reach run folder ``folder`` (InputError where it is not one)."""
        folder = Path(folder)
        try:
            summary = json.loads((folder / SUMMARY).read_text())
            with np.load(folder / ARRAYS, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
            rows = read_csv(folder / TARGETS_CSV)
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"{str(folder)!r} is not a finished `snakenav reach` run folder ({exc})") from None
        return cls(arrays.pop("targets"), arrays, [_typed_row(r) for r in rows], summary)


_ROW_TYPES = {"index": int, "success": lambda s: s == "True", "failed": lambda s: s == "True",
              "left_terrain": lambda s: s == "True", "fail_reason": str, "miss_cause": str}


def _typed_row(row: dict[str, str]) -> dict[str, Any]:
    """A row of targets.csv with the types :func:`collect_results` gives it."""
    return {k: _ROW_TYPES.get(k, float)(v) for k, v in row.items()}


def collect_results(parts, targets: np.ndarray, task: TaskSpec, snake: SnakeSpec, *, grid: int | None, policy: str,
                    actions: str, chunk: int, resumed: bool = False) -> ReachResult:
    """The :class:`ReachResult` of a test's chunks ``parts`` (:func:`run_chunk` results, in
    target order) of ``targets`` on ``task``; ``grid`` (N of an N x N grid, or None), ``policy``
    (its name), ``actions`` (its mode), ``chunk`` (the batch size) and ``resumed`` (whether
    some chunks came from an earlier run) are recorded in the summary."""
    L = snake.length
    wall = sum(float(p["wall_s"]) for p in parts)  # compute time of every chunk, resumed or not
    cat = {k: np.concatenate([p[k] for p in parts]) for k in
           ("final_distance", "min_distance", "time", "success", "failed", "actions", "index", "active", "H1")}
    tracks = np.concatenate([p["tracks"] for p in parts]) if parts else np.zeros((0, 1, 2))
    head_tracks = np.concatenate([p["head_tracks"] for p in parts]) if parts else np.zeros((0, 1, 2))
    track_index = np.concatenate([p["track_index"] for p in parts])
    M = targets.shape[1]
    left = np.concatenate([p["left_terrain"] if "left_terrain" in p else np.zeros(p["success"].shape, bool)
                           for p in parts])  # chunks from before it was recorded: none left
    fail_code = np.concatenate([p["fail_code"] if "fail_code" in p else np.where(p["failed"], -1, 0).astype(np.int8)
                                for p in parts])  # -1: flagged by a guard not recorded (an older chunk)
    rows = [{"index": i, "x": float(targets[0, i]), "y": float(targets[1, i]), "x_L": float(targets[0, i] / L),
             "y_L": float(targets[1, i] / L), "final_distance_L": float(cat["final_distance"][i]),
             "min_distance_L": float(cat["min_distance"][i]), "time_s": float(cat["time"][i]),
             "success": bool(cat["success"][i]), "failed": bool(cat["failed"][i]),
             "fail_reason": FAIL_TAGS.get(int(fail_code[i]), "unrecorded"),
             "left_terrain": bool(left[i])} for i in range(M)]
    regime = np.concatenate([p["regime"] if "regime" in p else np.full(p["actions"].shape[:2], -1, np.int8)
                             for p in parts])  # chunks from before regimes were recorded: the task's
    adapt = {}
    for key in ("head_raise", "lift_gain", "anterior_support"):  # chunks from before they were recorded: NaN
        adapt[key] = np.concatenate([p[key] if key in p else np.full(p["actions"].shape[:2], np.nan, np.float32)
                                     for p in parts])
    adapt["head_pose"] = np.concatenate([p["head_pose"] if "head_pose" in p else
                                         np.full((*p["actions"].shape[:2], 3), np.nan, np.float32) for p in parts])
    arrays = dict(track_index=track_index, tracks=tracks, head_tracks=head_tracks, regime=regime, left_terrain=left,
                  fail_code=fail_code, **adapt, **cat)
    causes = classify_misses(arrays, targets, L)
    for row, cause in zip(rows, causes):
        row["miss_cause"] = cause
    ok = cat["success"]
    ran = cat["active"] >= 0
    summary = {
        "success_rate": float(ok.mean()), "n_targets": int(M), "n_success": int(ok.sum()),
        "n_failed": int(cat["failed"].sum()), "n_left_terrain": int(left.sum()),
        "failed_by_reason": {FAIL_TAGS.get(int(c), "unrecorded"): int((fail_code == c).sum())
                             for c in np.unique(fail_code[cat["failed"]])},
        "grid": None if grid is None else int(grid), "time_limit": float(task.time_limit),
        "policy": policy, "friction": task.friction, "remap": task.remap_regime,
        "actions": actions,
        "mean_time_success_s": float(cat["time"][ok].mean()) if ok.any() else None,
        "within_1L_rate": float((cat["min_distance"] < 1.0).mean()),  # the paper's Figure 5e "within 1 L"
        "misses_by_cause": miss_summary(causes),  # snakenav.rl.misses
        "median_final_distance_L": float(np.median(cat["final_distance"])),
        "wall_time_s": float(wall), "resumed": bool(resumed), "chunk": int(chunk),
        "chunks_wall_s": [float(p["wall_s"]) for p in parts],
        "target_square_m": list(task.target_square(L)), "half_width_L": float(task.target_half_width),
        "tail_m": list(task.tail), "heading_rad": float(task.heading),
    }
    for key, off, name in (("head_raise", 0.0, "fraction_of_periods_head_raising"),
                           ("lift_gain", 1.0, "fraction_of_periods_lift_amplified")):
        vals = adapt[key][ran]
        if np.isfinite(vals).any() and np.nanmax(np.abs(vals - off)) > 0:
            summary[name] = float((np.nan_to_num(vals, nan=off) != off).mean())
            if key == "head_raise":  # a policy that raises its own head chooses h in [0, 1]
                summary["mean_head_raise"] = float(np.nanmean(vals))
    if int(cat["active"].max(initial=0)) > 0 or switch_parts(policy) is not None or combined_parts(policy) is not None:
        summary["fraction_of_periods_isotropic_policy"] = float((cat["active"][ran] == 1).mean()) if ran.any() else None
    return ReachResult(targets, arrays, rows, summary)


def example_targets(targets: np.ndarray, L: float) -> np.ndarray:
    """The targets whose tracks a test keeps (and ``trajectories.png`` draws): the
    :func:`example_indices` of a grid of at least :data:`N_EXAMPLES` targets, else every target."""
    return example_indices(targets, L) if targets.shape[1] >= N_EXAMPLES else np.arange(targets.shape[1])


def chunk_jobs(targets: np.ndarray, batch: int, examples: np.ndarray) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """(chunk number, :func:`run_chunk` arguments) of each batch of at most ``batch`` targets, in order."""
    M = targets.shape[1]
    for c, s0 in enumerate(range(0, M, batch)):
        idx = np.arange(s0, min(s0 + batch, M))
        yield c, {"targets": targets[:, idx], "index": idx, "track": np.flatnonzero(np.isin(idx, examples))}


def run_chunks(controller, task: TaskSpec, snake: SnakeSpec, targets: np.ndarray, examples: np.ndarray, batch: int,
               bar=None, saved: Callable[[int, np.ndarray], dict | None] | None = None,
               save: Callable[[int, dict], None] | None = None, cluster=None) -> list[dict[str, np.ndarray]]:
    """Every chunk's :func:`run_chunk` results, in target order.

    ``saved(c, index)``: chunk c's results kept from an earlier run, or None (it is run);
    ``save(c, part)``: called with each chunk as it finishes; ``cluster`` (a
    :class:`snakenav.cluster.Cluster`): the chunks to run go out as one Ray task each, else
    they run here in order.  ``bar``: a tqdm bar counting snake-periods."""
    steps = task.max_steps(snake.period)
    parts: dict[int, dict[str, np.ndarray]] = {}

    def keep(c: int, part: dict[str, np.ndarray]) -> None:
        if save is not None:
            save(c, part)
        parts[c] = part

    todo = []
    n = 0
    for c, job in chunk_jobs(targets, batch, examples):
        n += 1
        part = saved(c, job["index"]) if saved is not None else None
        if part is not None:
            if bar is not None:
                bar.total -= job["index"].size * steps
                bar.refresh()
            parts[c] = part
            continue
        if cluster is None:
            keep(c, run_chunk(controller, task, snake, **job, bar=bar))
        else:
            todo.append((c, job, float(job["index"].size * steps)))
    if todo:
        cluster.map(run_chunk, {"controller": controller, "task": task, "snake": snake}, todo, keep, bar=bar,
                    what="reach chunk")
    return [parts[c] for c in range(n)]


def controller_name(controller) -> str:
    """The name a test records for ``controller``: its ``name``, or its class."""
    name = getattr(controller, "name", None)
    return str(name) if name else f"{type(controller).__module__}.{type(controller).__qualname__}"


def action_mode(controller) -> str:
    """How ``controller`` acts as recorded: ``"mean"``, ``"sampled"``, or ``"auto"`` for one that does not say."""
    mode = getattr(controller, "actions", None)
    return mode if mode in ("mean", "sampled") else "auto"


def model_controller(model, meta: dict[str, Any] | None = None, deterministic: bool = True, seed: int = 0):
    """A live Stable-Baselines3 model (PPO, SAC or TQC) as a :class:`~snakenav.rl.policies.PPOController`:
    its policy copied into snakenav's policy format, so training on does not change the controller.
    ``meta``: the policy metadata (default: the model's ``snakenav_meta``)."""
    meta = dict(meta if meta is not None else getattr(model, "snakenav_meta", {}) or {})
    card, tensors = card_from_sb3(model, meta, {"algorithm": type(model).__name__.lower()})
    return PPOController(LoadedPolicy(PolicyFile(card, tensors)), type(model).__name__, meta,
                         deterministic=deterministic, seed=seed)


def _as_controller(controller, task: TaskSpec, snake: SnakeSpec | None, deterministic: bool, seed: int):
    """``controller`` as something :func:`run_targets` drives: a Stable-Baselines3 model (an
    object with ``predict`` and ``policy`` but neither ``decide`` nor ``act``) becomes a
    :class:`~snakenav.rl.policies.PPOController` acting on ``task`` (its remap regime)."""
    if any(callable(getattr(controller, m, None)) for m in ("decide", "act")):
        return controller
    if callable(getattr(controller, "predict", None)) and getattr(controller, "policy", None) is not None:
        head = tuple(getattr(controller, "observation_space", None).shape or ()) == (len(HEAD_OBS_LAYOUT),) \
            if getattr(controller, "observation_space", None) is not None else False
        meta = policy_meta(task.to_dict(), {"snake": snake.to_dict()} if snake is not None else None, head_action=head)
        return model_controller(controller, meta, deterministic=deterministic, seed=seed)
    raise TypeError(f"controller must be a snakenav Controller, an object with act(obs) or a Stable-Baselines3 "
                    f"model (predict and policy), got {type(controller).__name__}")


def _target_array(targets, task: TaskSpec, L: float) -> tuple[int | None, np.ndarray]:
    """(grid side or None, targets (2, M) [m]) of an int N (the N x N grid over the task's target
    square) or an array of targets (2, M) [m]; ValueError naming what is wrong."""
    if isinstance(targets, (int, np.integer)) and not isinstance(targets, bool):
        if targets < 1:
            raise ValueError(f"targets: a grid needs N >= 1 targets per side, got {targets!r}")
        return int(targets), target_grid(int(targets), square=task.target_square(L))
    try:
        arr = np.asarray(targets, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"targets must be an int N (an N x N grid) or an array (2, M) of positions [m], "
                         f"got {type(targets).__name__}") from None
    if arr.ndim != 2 or arr.shape[0] != 2:
        raise ValueError(f"targets must be an array of shape (2, M): x and y [m] of M targets, got shape {arr.shape}")
    if arr.shape[1] == 0:
        raise ValueError("targets holds no target (shape (2, 0)); give at least one")
    bad = ~np.isfinite(arr).all(axis=0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"target {k} is not finite: ({arr[0, k]:g}, {arr[1, k]:g}) m")
    return None, arr


def evaluate(controller, task: TaskSpec, targets, snake: SnakeSpec | None = None, *, time_limit: float | None = None,
             deterministic: bool = True, seed: int = 0, batch: int = 1024, progress: bool = False) -> ReachResult:
    """The reachability test of ``controller`` on ``task``, in memory: one snake per target.

    ``controller``: a :class:`snakenav.control.Controller` (a loaded policy, the switch ...),
    any object with ``act(obs)``, or a Stable-Baselines3 model trained on ``task`` (as during
    training), which acts with its mean action (``deterministic``) or with actions sampled
    from its Gaussian, seeded by ``seed`` and each target's index.  ``targets``: an array
    (2, M) of positions [m] inside the task's court, or an int N, the N x N grid over the task's
    target square (as ``snakenav reach --grid N``).  ``snake``: default the one the controller
    was trained with (its ``meta``), else :class:`~snakenav.config.SnakeSpec`.  ``time_limit``
    [s] replaces the task's.  ``batch``: most snakes per engine call.

    Returns the :class:`ReachResult` that ``snakenav reach`` writes for the same inputs (its
    ``summary["grid"]`` is N for a grid, else None); ValueError naming a bad value.
    """
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be an int >= 1, got {batch!r}")
    if time_limit is not None:
        task = replace(task, time_limit=float(time_limit))
    ctrl = _as_controller(controller, task, snake, deterministic, seed)
    if snake is None:
        snake = policy_snake(getattr(ctrl, "meta", None))
    grid, targets = _target_array(targets, task, snake.length)
    preflight(task, snake, command="evaluate")
    examples = example_targets(targets, snake.length)
    tqdm = require("tqdm", "tqdm")
    with tqdm(total=targets.shape[1] * task.max_steps(snake.period), unit="snake-s", disable=not progress,
              file=sys.stderr, dynamic_ncols=True, desc="evaluate") as bar:
        parts = run_chunks(ctrl, task, snake, targets, examples, int(batch), bar=bar)
    return collect_results(parts, targets, task, snake, grid=grid, policy=controller_name(ctrl),
                           actions=action_mode(ctrl), chunk=int(batch))


__all__ = ["evaluate", "ReachResult", "run_targets", "run_chunk", "run_chunks", "chunk_jobs", "collect_results",
           "target_grid", "example_indices", "example_targets", "sensed_of", "controller_name",
           "action_mode", "FAIL_TAGS", "CSV_COLUMNS", "N_EXAMPLES", "TARGETS_CSV", "SUMMARY", "ARRAYS"]
