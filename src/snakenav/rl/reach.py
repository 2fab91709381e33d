"""``snakenav reach``: the reachability test of a controller (the paper's Figure 2c-e).

    snakenav reach --policy anisotropic --out runs/reach-aniso               # 49 x 49 targets, 40 s
    snakenav reach --policy runs/train-iso --friction isotropic --grid 9 --out runs/r9

Every target of an N x N grid over the 6 L x 6 L court (both ends included) gets one snake,
started as in training (tail at the origin, heading +x).  The test itself is
:mod:`snakenav.rl.evaluation` (:func:`~snakenav.rl.evaluation.evaluate` runs it in memory);
this module is the command around it: the controller named by ``--policy``, the run folder,
chunks of ``--chunk`` targets, each saved as soon as it is done (``chunks/``), so that running
the command again with the same ``--out`` and the same options resumes from them.

The run folder holds ``config.json``; ``targets.csv`` (one row per target: its position, the
final distance d_e, the minimum distance, the time used, success, failure and the engine guard
that flagged it, whether it left a terrain); ``summary.json``
(``success_rate``, ``n_targets``, ``grid``, ``time_limit`` and more); ``reach.npz`` (all arrays,
including every run's actions); ``heatmap.png`` (d_e over the grid, like Figure 2c);
``actions.png`` (the distributions of A and Phi' over the first and the second half of each
run, like Figure 2d) and ``trajectories.png`` (example head tracks, like Figure 2e).  With
``--record-bodies HZ`` it also holds ``bodies.npz``, the whole bodies of the example targets
(or ``--record-targets``) at HZ frames per second for ``snakenav view`` and ``snakenav video``
(:mod:`snakenav.rl.recording`: replayed from the recorded actions after the run; adding it to
a finished run folder only replays).

With ``--ray [ADDRESS]`` the chunks run as Ray tasks on a cluster (:mod:`snakenav.cluster`,
docs/cluster.md), each snake seeded by its target's index as here, so the run folder is the
same bit for bit; the driver saves each finished chunk, and a rerun resumes from them.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..cluster import RaySpec, cluster_session
from ..config import FRICTION_PRESETS, RunOptions, SnakeSpec
from ..control import TRIGGERS
from ..extras import require
from ..ground.contact import LATERAL_SENSING
from ..ground.loading import MeshLoad
from ..plots import plot_reach
from ..run_folders import (
    atomic_file,
    atomic_write_text,
    check_budget,
    finish_run,
    open_resumable,
    out_path,
    relative_to,
    run_started,
    write_csv,
    write_npz,
)
from ..validation import opt
from .evaluation import (
    ARRAYS,
    CSV_COLUMNS,
    FAIL_TAGS,
    SUMMARY,
    TARGETS_CSV,
    ReachResult,
    action_mode,
    collect_results,
    controller_name,
    example_targets,
    run_chunks,
    target_grid,
)
from .policies import (
    check_clip_distance,
    combined_parts,
    head_raising_inner,
    load_combined,
    load_controller,
    load_head_raising,
    load_reflex_design,
    load_switch,
    policy_task,
    switch_parts,
    weights_digest,
)
from .policy_format import PolicyError
from .recording import check_record_rate, record_reach_bodies
from .task import TaskSpec, terrain_options
from .worlds import preflight, task_ground

CHUNKS = "chunks"


@dataclass(frozen=True)
class ReachConfig(RunOptions):
    """One reachability test: a controller, a ground and a grid of targets."""

    policy: str = field(default="anisotropic", metadata=opt(
        "shipped policy name, policy .zip, training run folder, the baseline 'steer', 'switch' (the paper's "
        "policy switch over the shipped anisotropic and isotropic policies), 'switch:ANISO,ISO' (the switch "
        "over two other policies), 'head-raising' (the anisotropic policy with head raising while H1 < H_r, "
        "Figure 4), 'head-raising:POLICY' (another policy with it, e.g. one trained with train --head-raising) "
        "'combined' (the switch with head raising and lift amplification, Figure 5c) or 'combined:ANISO,ISO' "
        "(it over two other policies); each controller takes the thresholds measured with its policies "
        "(the shipped calibration of that pair, else the default one)",
        metavar="NAME_OR_FILE"))
    friction: str | None = field(default=None, metadata=opt(
        "ground: friction preset or court (default: the policy's training ground)", metavar="PRESET"))
    grid: int = field(default=49, metadata=opt("targets per side of the N x N grid", metavar="N"))
    time: float | None = field(default=None, metadata=opt(
        "time limit per target [s] (whole periods; default: the policy's training time limit, 40 s for the shipped "
        "flat policies, 80 s for the switch as on the paper's courts)", metavar="S"))
    success_radius: float = field(default=0.3, metadata=opt("success: final head-target distance below this [L]",
                                                             metavar="D"))
    lateral_sensing: str | None = field(default=None, metadata=opt(
        "the lateral contact force the snakes sense (H1): 'total' (of the whole contact force) or 'friction' "
        "(of the friction force alone); default: the policy's own (the shipped policies: total)",
        choices=LATERAL_SENSING))
    actions: str = field(default="auto", metadata=opt(
        "a PPO policy's actions: 'mean' of its Gaussian, 'sampled' from it as in training (seeded by --seed), "
        "or 'auto': the mode the policy records for itself (the shipped SAC policies: mean; isotropic-ppo: sampled)",
        choices=("auto", "mean", "sampled")))
    seed: int = field(default=0, metadata=opt("seed of the sampled actions (with --actions sampled)", metavar="S"))
    half_width: float | None = field(default=None, metadata=opt(
        "court half-width [L]: targets fill the square |x|, |y| <= H L (default: the policy's training court, "
        "3 L for the shipped policies; the paper's courts I-IV: 5)", metavar="H"))
    targets: tuple[float, ...] | None = field(default=None, metadata=opt(
        "target square XMIN XMAX YMIN YMAX [m] covered by the grid (default: the whole court)", metavar="M"))
    tail: tuple[float, ...] | None = field(default=None, metadata=opt(
        "start position of the tail X Y [m] (default: the policy's, the origin)", metavar="X"))
    heading: float | None = field(default=None, metadata=opt(
        "start heading [rad] from +x (default: the policy's, 0)", metavar="RAD"))
    hysteresis: float | None = field(default=None, metadata=opt(
        "--policy switch: hysteresis delta [N] around H_s (default 0: the paper's single threshold)", metavar="N"))
    dwell: int | None = field(default=None, metadata=opt(
        "--policy switch, combined: periods a policy the switch chose acts before H1 may switch again "
        "(default 0: the paper's rule; ours, against chatter at court edges, docs/learning.md)", metavar="K"))
    warmup: int | None = field(default=None, metadata=opt(
        "--policy switch: periods after the start run with the anisotropic policy whatever H1 says "
        "(default 8: H1 is valid from then on, docs/sensing.md)", metavar="K"))
    clip_distance: bool = field(default=False, metadata=opt(
        "trained policies observe a target farther than any at the start of their training episodes at that "
        "distance, in its own direction (the shipped flat policies: 5 L; for the +-5 L courts; docs/learning.md)"))
    reflex_design: str | None = field(default=None, metadata=opt(
        "--policy head-raising: the head-raising design, a `snakenav tune-reflex` run folder (its best trial) or a "
        "design .json (default: the shipped design, snakenav/data/head-raising.json)", metavar="FILE"))
    trigger: str | None = field(default=None, metadata=opt(
        "--policy head-raising: the design of this trigger (h1: the paper's H1 < H_r; head-contact: the "
        "anterior segment's support lost; turn-deficit: the policy's turn not happening), from --reflex-design "
        "or the shipped designs (default: the best, or the shipped default)", choices=TRIGGERS))
    head_raising: bool = field(default=True, metadata=opt(
        "--policy combined: with head raising under the anisotropic policy (--no-head-raising: without)"))
    lift_amplification: bool = field(default=True, metadata=opt(
        "--policy combined: with lift amplification under the isotropic policy (--no-lift-amplification: without)"))
    chunk: int = field(default=1024, metadata=opt("most snakes per engine batch", metavar="B"))
    record_bodies: float = field(default=0.0, metadata=opt(
        "record whole bodies of the example targets at this many frames per second for `snakenav view` "
        "(bodies.npz; 0: off)", metavar="HZ"))
    record_targets: tuple[int, ...] = field(default=(), metadata=opt(
        "target indices (rows of targets.csv) whose bodies --record-bodies records (default: the example "
        "targets drawn in trajectories.png)", metavar="I"))
    terrain: str | None = field(default=None, metadata=opt(
        "mesh terrain to run on (OBJ/PLY/STL, read with --up-axis --scale --translate --crop as `snakenav simulate "
        "--terrain` reads it; faces without a material get --friction); default: the analytic plane",
        metavar="FILE"))
    load: MeshLoad = field(default_factory=MeshLoad)
    snake: SnakeSpec = field(default_factory=SnakeSpec)
    ray: RaySpec = field(default_factory=RaySpec)

    def __post_init__(self) -> None:
        check_record_rate(self.record_bodies, self.snake)
        if not isinstance(self.record_targets, tuple) or not all(
                isinstance(i, int) and not isinstance(i, bool) and 0 <= i < self.grid ** 2 for i in self.record_targets):
            raise ValueError(f"record_targets must be target indices in [0, {self.grid ** 2 - 1}] "
                             f"(grid {self.grid} x {self.grid}), got {self.record_targets!r}")
        if self.actions not in ("auto", "mean", "sampled"):
            raise ValueError(f"actions must be 'auto', 'mean' or 'sampled', got {self.actions!r}")
        if isinstance(self.grid, bool) or not isinstance(self.grid, int) or self.grid < 1:
            raise ValueError(f"grid must be an int >= 1, got {self.grid!r}")
        if isinstance(self.success_radius, bool) or not isinstance(self.success_radius, (int, float)) \
                or not math.isfinite(self.success_radius) or self.success_radius <= 0:
            raise ValueError(f"success_radius must be a finite number > 0 L, got {self.success_radius!r}")
        if isinstance(self.chunk, bool) or not isinstance(self.chunk, int) or self.chunk < 1:
            raise ValueError(f"chunk must be an int >= 1, got {self.chunk!r}")
        if self.time is not None and (isinstance(self.time, bool) or not isinstance(self.time, (int, float))
                                      or not math.isfinite(self.time) or self.time <= 0):
            raise ValueError(f"time must be a finite number > 0 s, got {self.time!r}")
        check_clip_distance(self.policy, self.clip_distance)
        combined = combined_parts(self.policy) is not None
        switching = combined or switch_parts(self.policy) is not None
        given = [n for n in ("hysteresis", "dwell", "warmup") if getattr(self, n) is not None
                 and not (switching or (n == "warmup" and head_raising_inner(self.policy) is not None))]
        if not combined:
            off = [n for n in ("head_raising", "lift_amplification") if not getattr(self, n)]
            if off:
                raise ValueError(f"--no-{off[0].replace('_', '-')} applies to --policy combined only, "
                                 f"not to {self.policy!r}")
        if given:
            raise ValueError(f"--{given[0]} applies to --policy switch, combined" + (" or head-raising" if
                             given[0] == "warmup" else "") + f" only, not to {self.policy!r}")
        for n in ("reflex_design", "trigger"):
            if getattr(self, n) is not None and head_raising_inner(self.policy) is None:
                raise ValueError(f"--{n.replace('_', '-')} applies to --policy head-raising only, not to {self.policy!r}")
        if self.trigger is not None and self.trigger not in TRIGGERS:
            raise ValueError(f"unknown trigger {self.trigger!r}; choose one of {', '.join(TRIGGERS)}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _policy_task(controller, config: ReachConfig) -> TaskSpec:
    """The policy's own training task (observation scales, remap regime, court) on the
    requested ground, court, start pose and targets and with the requested time limit."""
    base = policy_task(getattr(controller, "meta", None))
    given = {k: getattr(config, k) for k in ("tail", "heading", "targets") if getattr(config, k) is not None}
    if config.half_width is not None:
        given["target_half_width"] = float(config.half_width)
    if config.lateral_sensing is not None:
        given["lateral_sensing"] = config.lateral_sensing
    elif getattr(controller, "lateral_sensing", None) is not None:  # a head-raising design's H1
        given["lateral_sensing"] = controller.lateral_sensing
    time_limit = base.time_limit if config.time is None else float(config.time)
    if config.terrain is not None:
        given.update(terrain_options(config.terrain, config.load))
    friction = config.friction or base.friction
    if config.terrain is not None and config.friction is None and friction not in FRICTION_PRESETS:
        # a court named by the controller's own task (the switch's court I) must not be painted over
        # the terrain's materials: faces without a material of their own get the anisotropic class
        friction = "anisotropic"
    return replace(base, friction=friction, remap=base.remap_regime,
                   time_limit=time_limit, success_radius=float(config.success_radius), **given)


def _policy_snake(controller, config: ReachConfig) -> SnakeSpec:
    """The snake the policy was trained with, unless the command asks for another one."""
    meta_snake = (getattr(controller, "meta", None) or {}).get("snake")
    if meta_snake and config.snake == SnakeSpec():
        return SnakeSpec.from_dict(meta_snake)
    return config.snake


def run_reach(config: ReachConfig, controller=None) -> Path:
    """Run the test of ``config`` (or of the given ``controller`` object) into its run folder:
    :func:`snakenav.rl.evaluation.run_chunks` with each chunk saved as it finishes (and loaded
    on a rerun), then the :class:`ReachResult` written; returns the folder."""
    digest = None
    if controller is None:
        parts, combined = switch_parts(config.policy), combined_parts(config.policy)
        if parts is not None:
            if config.actions != "auto":
                raise PolicyError("the switch runs each sub-policy with its own default action mode "
                                  "(the shipped SAC policies: mean; isotropic-ppo: sampled); give no --actions with --policy switch")
            opts = {k: getattr(config, k) for k in ("hysteresis", "dwell", "warmup") if getattr(config, k) is not None}
            controller = load_switch(*parts, seed=config.seed, clip_distance=config.clip_distance, **opts)
            digest = "+".join(weights_digest(s) or "" for s in controller.subs)
        elif combined is not None or head_raising_inner(config.policy) is not None:
            if config.actions != "auto":
                raise PolicyError(f"--policy {config.policy} runs each policy with its own default action mode "
                                  "(the shipped SAC policies: mean; isotropic-ppo: sampled); give no --actions")
            opts = {k: getattr(config, k) for k in ("hysteresis", "dwell", "warmup") if getattr(config, k) is not None}
            if combined is not None:
                controller = load_combined(*combined, seed=config.seed, head_raising=config.head_raising,
                                           lift_amplification=config.lift_amplification,
                                           clip_distance=config.clip_distance, **opts)
                digest = "+".join(weights_digest(s) or "" for s in controller.subs)
            else:
                design = load_reflex_design(config.reflex_design, config.trigger)
                controller = load_head_raising(head_raising_inner(config.policy), seed=config.seed,
                                               clip_distance=config.clip_distance, design=design, **opts)
                digest = weights_digest(controller)
        else:
            controller = load_controller(config.policy, actions=None if config.actions == "auto" else config.actions,
                                         seed=config.seed, clip_distance=config.clip_distance)
            digest = weights_digest(controller)
    else:
        config = replace(config, policy=controller_name(controller))
    # the mode actually used is recorded ('auto' resolved), so that a resumed run compares like with like
    # ('auto' stays for controllers that do not say how they act, e.g. the steer baseline)
    config = replace(config, actions=action_mode(controller))
    if config.actions == "sampled":  # objects that sample through PyTorch's generator (act(obs))
        torch = require("torch")
        torch.manual_seed(int(config.seed))
    task = _policy_task(controller, config)
    snake = _policy_snake(controller, config)
    config = replace(config, snake=snake, time=task.time_limit)  # the time limit used is recorded
    preflight(task, snake, command="reach")
    M = config.grid ** 2
    steps = task.max_steps(snake.period)
    # kept per target: actions (2), H1, active, regime per period and the summary row; a chunk's
    # batch holds the engine state and the example tracks on top
    check_budget(f"reach of {M} targets for {task.time_limit:g} s",
                 memory_bytes=3.0 * M * (steps * 8.0 * 4 + 256.0) + 2.0e5 * min(config.chunk, M),
                 element_steps=float(M) * task.time_limit / snake.dt * snake.n_elem)
    if getattr(controller, "describe", None) is not None:
        config_extra = {"switch": controller.describe()}
    else:
        config_extra = {}
    out = out_path(config.out, f"runs/reach-{Path(config.policy).stem}-%Y%m%d-%H%M%S")
    record = {**config.to_dict(), "task": task.to_dict(), "controller": controller_name(controller),
              "policy_sha256": digest, **config_extra}
    with cluster_session(config.ray, "reach") as cluster:  # before any file: an unreachable cluster writes nothing
        folder, resume = open_resumable(out, "reach", record, overwrite=config.overwrite, comparable=_comparable)
        (folder / CHUNKS).mkdir(exist_ok=True)
        L = config.snake.length
        targets = target_grid(config.grid, square=task.target_square(L))
        examples = example_targets(targets, L)
        parts = _run_chunks(folder, config, controller, task, snake, targets, examples, steps, cluster)
    result = collect_results(parts, targets, task, snake, grid=config.grid, policy=relative_to(config.policy, folder),
                             actions=config.actions, chunk=config.chunk, resumed=resume)
    folder = write_results(folder, config, task, result)
    if config.record_bodies:
        record_reach_bodies(folder, config, task, targets, examples)
    failed = np.concatenate([np.asarray(p["failed"], bool) for p in parts]) if parts else np.zeros(0, bool)
    codes = np.concatenate([np.asarray(p["fail_code"]) if "fail_code" in p else np.full(len(p["failed"]), -1)
                            for p in parts]) if parts else np.zeros(0)
    why = None
    if failed.size and failed.all():  # every snake flagged by the engine's guards: the map is all failures
        tags = {FAIL_TAGS.get(int(c), "unrecorded") or "flagged": int((codes == c).sum()) for c in np.unique(codes)}
        why = (f"every snake ({failed.size} targets) was flagged by the engine's guards "
               f"({', '.join(f'{k}: {n}' for k, n in tags.items())})")
    finish_run(folder, "reach", failed=why)
    return folder


def _run_chunks(folder: Path, config: ReachConfig, controller, task: TaskSpec, snake: SnakeSpec,
                targets: np.ndarray, examples: np.ndarray, steps: int, cluster=None) -> list[dict[str, np.ndarray]]:
    """Every chunk's results, in target order (:func:`snakenav.rl.evaluation.run_chunks`): the
    ones saved in ``chunks/`` loaded, the others run here in order or, with a ``cluster``
    (:class:`snakenav.cluster.Cluster`), as one Ray task each; each finished chunk is saved as
    it comes in."""
    tqdm = require("tqdm", "tqdm")

    def chunk_file(c: int) -> Path:
        return folder / CHUNKS / f"chunk-{c:04d}.npz"

    def saved(c: int, idx: np.ndarray) -> dict[str, np.ndarray] | None:
        return _load_chunk(chunk_file(c), idx) if chunk_file(c).is_file() else None

    def save(c: int, part: dict[str, np.ndarray]) -> None:
        with atomic_file(chunk_file(c)) as fh:
            np.savez_compressed(fh, **part)
        run_started(folder)

    with tqdm(total=targets.shape[1] * steps, unit="snake-s", disable=not config.progress, file=sys.stderr,
              dynamic_ncols=True,
              desc="reach" if cluster is None else f"reach on Ray ({cluster.slots} tasks at once)") as bar:
        return run_chunks(controller, task, snake, targets, examples, config.chunk, bar=bar, saved=saved, save=save,
                          cluster=cluster)


_CHUNK_KEYS = ("final_distance", "min_distance", "time", "success", "failed", "actions", "index", "active", "H1",
               "tracks", "head_tracks", "track_index", "wall_s")


def _load_chunk(path: Path, idx: np.ndarray) -> dict[str, np.ndarray] | None:
    """A saved chunk, or None (with a warning: it is recomputed) when it is truncated, corrupt or another chunk's."""
    try:
        with np.load(path) as data:
            part = {k: data[k] for k in data.files}
        missing = [k for k in _CHUNK_KEYS if k not in part]
        if missing:
            raise ValueError(f"it lacks {', '.join(missing)}")
        if not np.array_equal(part["index"], idx):
            raise ValueError("it holds other targets than this chunk's")
    except Exception as exc:  # noqa: BLE001 -- any damage: recompute the chunk
        print(f"snakenav reach: warning: {str(path)!r} is unreadable ({type(exc).__name__}: {exc}); recomputing "
              f"its targets", file=sys.stderr)
        return None
    return part


def _comparable(d: dict[str, Any]) -> dict[str, Any]:
    # where it ran (--ray) does not change a result: a local run resumes on a cluster and back; the reflex
    # switches at their defaults compare equal to a run folder written before they existed
    return {k: v for k, v in d.items()
            if k not in ("overwrite", "progress", "out", "record_bodies", "record_targets", "ray")
            and not (k in ("head_raising", "lift_amplification") and v is True)}


def write_results(folder: Path, config: ReachConfig, task: TaskSpec, result: ReachResult) -> Path:
    """targets.csv, reach.npz, summary.json and the figures of ``result`` into ``folder``."""
    a = result.arrays
    write_csv(folder, TARGETS_CSV, result.rows, CSV_COLUMNS)
    write_npz(folder, ARRAYS, targets=result.targets, **a)
    atomic_write_text(folder / SUMMARY, json.dumps(result.summary, indent=2) + "\n")
    plot_reach(folder, config, task, result.targets, a, a["tracks"], a["track_index"], head_tracks=a["head_tracks"],
               ground=task_ground(task, config.snake))
    return folder


__all__ = ["ReachConfig", "run_reach", "write_results", "CHUNKS"]
