"""``snakenav reach``: the reachability test of a controller (the paper's Figure 2c-e).

    snakenav reach --policy anisotropic --out runs/reach-aniso               # 49 x 49 targets, 40 s
    snakenav reach --policy runs/train-iso --friction isotropic --grid 9 --out runs/r9

Every target of an N x N grid over the 6 L x 6 L court (both ends included) gets one snake,
started as in training (tail at the origin, heading +x).  The snakes run as one batch per
chunk of ``--chunk`` targets; snakes that reach their target (d < 0.3 L) or fail leave the
batch, so the engine only advances the ones still going.  Each chunk's results are saved as
soon as it is done (``chunks/``), and running the command again with the same ``--out`` and
the same options resumes from them.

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
import time as _time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..cluster import RaySpec, cluster_session
from ..config import FRICTION_PRESETS, RunOptions, SnakeSpec
from ..control import Sensed, as_controller
from ..extras import require
from ..ground.loading import MeshLoad
from ..plots import plot_reach
from ..rod.engine import FAIL_NAMES
from ..run_folders import (
    InputError,
    atomic_file,
    atomic_write_text,
    check_budget,
    finish_run,
    open_resumable,
    out_path,
    read_csv,
    run_started,
    write_csv,
    write_npz,
)
from ..validation import opt
from .navigation import NavigationCore
from .policies import (
    check_clip_distance,
    head_raising_inner,
    load_combined,
    load_head_raising,
    load_switch,
    policy_task,
    resolve_policy_path,
)
from .policy_format import PolicyError, read_policy
from .recording import check_record_rate, record_reach_bodies
from .task import TaskSpec, terrain_options
from .worlds import preflight, task_ground

TARGETS_CSV = "targets.csv"
SUMMARY = "summary.json"
ARRAYS = "reach.npz"
CHUNKS = "chunks"
N_EXAMPLES = 8
CSV_COLUMNS = ["index", "x", "y", "x_L", "y_L", "final_distance_L", "min_distance_L", "time_s", "success", "failed",
               "fail_reason", "left_terrain"]
# the engine's blow-up guards (snakenav.rod.engine.FAIL_NAMES) by short name, for targets.csv and summary.json
FAIL_TAGS = {0: "", 1: "non-finite", 2: "speed", 3: "stretch", 4: "rotation", 5: "penetration"}


@dataclass(frozen=True)
class ReachConfig(RunOptions):
    """One reachability test: a controller, a ground and a grid of targets."""

    policy: str = field(default="anisotropic", metadata=opt(
        "shipped policy name, policy .zip, training run folder, the baseline 'steer', 'switch' (the paper's "
        "policy switch over the shipped anisotropic and isotropic policies), 'switch:ANISO,ISO' (the switch "
        "over two other policies), 'head-raising' (the anisotropic policy with head raising while H1 < H_r, "
        "Figure 4), 'head-raising:POLICY' (another policy with it, e.g. one trained with train --head-raising) "
        "or 'combined' (the switch with head raising and lift amplification, Figure 5c)",
        metavar="NAME_OR_FILE"))
    friction: str | None = field(default=None, metadata=opt(
        "ground: friction preset or court (default: the policy's training ground)", metavar="PRESET"))
    grid: int = field(default=49, metadata=opt("targets per side of the N x N grid", metavar="N"))
    time: float | None = field(default=None, metadata=opt(
        "time limit per target [s] (whole periods; default: the policy's training time limit, 40 s for the shipped "
        "flat policies, 80 s for the switch as on the paper's courts)", metavar="S"))
    success_radius: float = field(default=0.3, metadata=opt("success: final head-target distance below this [L]",
                                                             metavar="D"))
    actions: str = field(default="auto", metadata=opt(
        "a PPO policy's actions: 'mean' of its Gaussian, 'sampled' from it as in training (seeded by --seed), "
        "or 'auto': the mode the policy records for itself (the shipped isotropic policy: sampled)",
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
        switching = switch_parts(self.policy) is not None or self.policy == "combined"
        given = [n for n in ("hysteresis", "dwell", "warmup") if getattr(self, n) is not None
                 and not (switching or (n == "warmup" and head_raising_inner(self.policy) is not None))]
        if self.policy != "combined":
            off = [n for n in ("head_raising", "lift_amplification") if not getattr(self, n)]
            if off:
                raise ValueError(f"--no-{off[0].replace('_', '-')} applies to --policy combined only, "
                                 f"not to {self.policy!r}")
        if given:
            raise ValueError(f"--{given[0]} applies to --policy switch, combined" + (" or head-raising" if
                             given[0] == "warmup" else "") + f" only, not to {self.policy!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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


def sensed_of(core: NavigationCore, obs: np.ndarray):
    """The :class:`snakenav.control.Sensed` record of a NavigationCore's batch."""
    return Sensed(obs=obs, H=core.H, time=core.steps * core.T, step=core.steps.copy(), keys=core.keys.copy())


def run_targets(controller, task: TaskSpec, targets: np.ndarray, snake: SnakeSpec | None = None,
                track: np.ndarray | None = None, bar=None, seeds=None, lanes: int | None = None) -> dict[str, np.ndarray]:
    """Run one snake per target (2, M) with ``controller``; finished snakes leave the batch.

    ``controller``: a :class:`snakenav.control.Controller` (or any object with ``act(obs)``).
    ``seeds`` (M,) seed each target's episode generator (its sensors' noise and its key for
    sampled actions); default 0..M-1.  ``snakenav reach`` passes the targets' global indices, so
    a target's run does not depend on the chunk it falls in (nor on the batch composition: the
    engine's result for a snake does not depend on its batch, docs/engine.md).  ``lanes``: snakes
    per SIMD block (speed only; None: the engine's default).

    Returns per target: final and minimum distance [L], time [s], success, failed, the actions
    (M, steps, 2), the active sub-controller (M, steps) (index into ``controller.labels``; -1
    after the run ended), H1 per period (M, steps) [N], the actions NaN after the run ended,
    and, for the indices ``track``, the centre-of-mass and head tracks
    (len(track), steps * samples + 1, 2) [m].
    """
    ctrl = as_controller(controller)
    M = targets.shape[1]
    seeds = np.arange(M) if seeds is None else np.asarray(seeds)
    live = np.arange(M)  # slot -> target index
    core = NavigationCore(M, task, snake, lanes=lanes)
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
    for k in range(steps):
        dec = ctrl.decide(sensed_of(core, obs))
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
            live = live[keep]
    return {"final_distance": final, "min_distance": mind, "time": t_used, "success": success, "failed": failed,
            "left_terrain": left, "fail_code": fail_code, "actions": actions, "active": active, "H1": H1, "tracks": tracks, "head_tracks": head_tracks,
            "regime": regime, "head_raise": head_raise, "lift_gain": lift_gain}


def _fail_codes() -> dict[str, int]:
    return {name: int(code) for code, name in FAIL_NAMES.items()}


def switch_parts(policy: str):
    """(anisotropic, isotropic) of ``--policy switch`` (the shipped pair) or
    ``--policy switch:ANISO,ISO`` (any two policies: names, .zip files or training run folders);
    None for any other policy."""
    if policy == "switch":
        return ("anisotropic", "isotropic")
    if not policy.startswith("switch:"):
        return None
    parts = tuple(p.strip() for p in policy[len("switch:"):].split(","))
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"--policy switch:ANISO,ISO needs two policies separated by a comma, got {policy!r}")
    return parts


def _policy_task(controller, config: ReachConfig) -> TaskSpec:
    """The policy's own training task (observation scales, remap regime, court) on the
    requested ground, court, start pose and targets and with the requested time limit."""
    base = policy_task(getattr(controller, "meta", None))
    given = {k: getattr(config, k) for k in ("tail", "heading", "targets") if getattr(config, k) is not None}
    if config.half_width is not None:
        given["target_half_width"] = float(config.half_width)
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


def _controller_name(controller) -> str:
    name = getattr(controller, "name", None)
    return str(name) if name else f"{type(controller).__module__}.{type(controller).__qualname__}"


def _file_digest(path) -> str | None:
    """The weights' digest of the policy at ``path`` (a policy zip or folder, a run folder); None for none."""
    if path is None:
        return None
    try:
        return read_policy(resolve_policy_path(str(path))).digest()
    except PolicyError:
        return None


def run_reach(config: ReachConfig, controller=None) -> Path:
    """Run the test of ``config`` (or of the given ``controller`` object); returns the folder."""
    from .policies import PolicyError, head_raising_inner, load_controller  # noqa: PLC0415

    digest = None
    if controller is None:
        parts = switch_parts(config.policy)
        if parts is not None:
            if config.actions != "auto":
                raise PolicyError("the switch runs each sub-policy with its own default action mode "
                                  "(anisotropic: mean, isotropic: sampled); give no --actions with --policy switch")
            opts = {k: getattr(config, k) for k in ("hysteresis", "dwell", "warmup") if getattr(config, k) is not None}
            controller = load_switch(*parts, seed=config.seed, clip_distance=config.clip_distance, **opts)
            digest = "+".join(_file_digest(s.path) or "" for s in controller.subs)
        elif config.policy == "combined" or head_raising_inner(config.policy) is not None:
            if config.actions != "auto":
                raise PolicyError(f"--policy {config.policy} runs each policy with its own default action mode "
                                  "(anisotropic: mean, isotropic: sampled); give no --actions")
            opts = {k: getattr(config, k) for k in ("hysteresis", "dwell", "warmup") if getattr(config, k) is not None}
            if config.policy == "combined":
                controller = load_combined(seed=config.seed, head_raising=config.head_raising,
                                           lift_amplification=config.lift_amplification,
                                           clip_distance=config.clip_distance, **opts)
                digest = "+".join(_file_digest(s.path) or "" for s in controller.subs)
            else:
                controller = load_head_raising(head_raising_inner(config.policy), seed=config.seed,
                                               clip_distance=config.clip_distance, **opts)
                digest = _file_digest(controller.path)
        else:
            controller = load_controller(config.policy, actions=None if config.actions == "auto" else config.actions,
                                         seed=config.seed, clip_distance=config.clip_distance)
            digest = _file_digest(getattr(controller, "path", config.policy))
    else:
        config = replace(config, policy=_controller_name(controller))
    # the mode actually used is recorded ('auto' resolved), so that a resumed run compares like with like
    # ('auto' stays for controllers that do not say how they act, e.g. the steer baseline)
    mode = getattr(controller, "actions", None)
    config = replace(config, actions=mode if mode in ("mean", "sampled") else "auto")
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
    record = {**config.to_dict(), "task": task.to_dict(), "controller": _controller_name(controller),
              "policy_sha256": digest, **config_extra}
    with cluster_session(config.ray, "reach") as cluster:  # before any file: an unreachable cluster writes nothing
        folder, resume = open_resumable(out, "reach", record, overwrite=config.overwrite, comparable=_comparable)
        (folder / CHUNKS).mkdir(exist_ok=True)
        L = config.snake.length
        targets = target_grid(config.grid, square=task.target_square(L))
        M = targets.shape[1]
        examples = example_indices(targets, L) if M >= N_EXAMPLES else np.arange(M)
        parts = _run_chunks(folder, config, controller, task, snake, targets, examples, steps, cluster)
    wall = float(sum(float(p["wall_s"]) for p in parts))  # compute time of every chunk, resumed or not
    folder = write_results(folder, config, task, collect_results(config, task, targets, parts, wall, resume))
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


def run_chunk(controller, task: TaskSpec, snake: SnakeSpec, targets: np.ndarray, index: np.ndarray,
              track: np.ndarray, bar=None) -> dict[str, np.ndarray]:
    """One chunk of a reach as saved in ``chunks/``: :func:`run_targets` of the targets (2, m)
    with global indices ``index`` (their seeds), the example tracks ``track`` (positions in the
    chunk), and the chunk's compute time.  The same function runs locally and as a Ray task."""
    t0 = _time.perf_counter()
    res = run_targets(controller, task, targets, snake, track=track, bar=bar, seeds=index)
    return {**res, "index": index, "track_index": index[track], "wall_s": np.float64(_time.perf_counter() - t0)}


def _run_chunks(folder: Path, config: ReachConfig, controller, task: TaskSpec, snake: SnakeSpec,
                targets: np.ndarray, examples: np.ndarray, steps: int, cluster=None) -> list[dict[str, np.ndarray]]:
    """Every chunk's results, in target order: the saved ones loaded, the others run here in
    order or, with a ``cluster`` (:class:`snakenav.cluster.Cluster`), as one Ray task each;
    each finished chunk is saved as it comes in."""
    tqdm = require("tqdm", "tqdm")

    M = targets.shape[1]
    starts = list(range(0, M, config.chunk))
    parts: dict[int, dict[str, np.ndarray]] = {}

    def save(c: int, part: dict[str, np.ndarray]) -> None:
        path = folder / CHUNKS / f"chunk-{c:04d}.npz"
        with atomic_file(path) as fh:
            np.savez_compressed(fh, **part)
        run_started(folder)
        parts[c] = part

    with tqdm(total=M * steps, unit="snake-s", disable=not config.progress, file=sys.stderr, dynamic_ncols=True,
              desc="reach" if cluster is None else f"reach on Ray ({cluster.slots} tasks at once)") as bar:
        todo = []
        for c, s0 in enumerate(starts):
            path = folder / CHUNKS / f"chunk-{c:04d}.npz"
            idx = np.arange(s0, min(s0 + config.chunk, M))
            part = _load_chunk(path, idx) if path.is_file() else None
            if part is not None:
                bar.total -= idx.size * steps
                bar.refresh()
                parts[c] = part
                continue
            job = {"targets": targets[:, idx], "index": idx, "track": np.flatnonzero(np.isin(idx, examples))}
            if cluster is None:
                save(c, run_chunk(controller, task, snake, **job, bar=bar))
            else:
                todo.append((c, job, float(idx.size * steps)))
        if todo:
            cluster.map(run_chunk, {"controller": controller, "task": task, "snake": snake}, todo, save, bar=bar,
                        what="reach chunk")
    return [parts[c] for c in range(len(starts))]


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


@dataclass(frozen=True)
class ReachResult:
    """The outcome of a reachability test: ``targets`` (2, M) [m]; ``arrays``, per target (the
    arrays of reach.npz: final and minimum distance [L], time [s], success, failed, fail_code,
    left_terrain, actions, tracks ...); ``rows``, the table of targets.csv; ``summary``, the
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
        return cls(arrays.pop("targets"), arrays, rows, summary)


def collect_results(config: ReachConfig, task: TaskSpec, targets, parts, wall, resumed) -> ReachResult:
    """The :class:`ReachResult` of a run's chunks ``parts`` (in target order)."""
    L = config.snake.length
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
    for key in ("head_raise", "lift_gain"):  # chunks from before the adaptations were recorded: NaN (not recorded)
        adapt[key] = np.concatenate([p[key] if key in p else np.full(p["actions"].shape[:2], np.nan, np.float32)
                                     for p in parts])
    arrays = dict(track_index=track_index, tracks=tracks, head_tracks=head_tracks, regime=regime, left_terrain=left,
                  fail_code=fail_code, **adapt, **cat)
    ok = cat["success"]
    ran = cat["active"] >= 0
    summary = {
        "success_rate": float(ok.mean()), "n_targets": int(M), "n_success": int(ok.sum()),
        "n_failed": int(cat["failed"].sum()), "n_left_terrain": int(left.sum()),
        "failed_by_reason": {FAIL_TAGS.get(int(c), "unrecorded"): int((fail_code == c).sum())
                             for c in np.unique(fail_code[cat["failed"]])},
        "grid": int(config.grid), "time_limit": float(config.time),
        "policy": config.policy, "friction": task.friction, "remap": task.remap_regime,
        "actions": config.actions,
        "mean_time_success_s": float(cat["time"][ok].mean()) if ok.any() else None,
        "within_1L_rate": float((cat["min_distance"] < 1.0).mean()),  # the paper's Figure 5e "within 1 L"
        "median_final_distance_L": float(np.median(cat["final_distance"])),
        "wall_time_s": float(wall), "resumed": bool(resumed), "chunk": int(config.chunk),
        "chunks_wall_s": [float(p["wall_s"]) for p in parts],
        "target_square_m": list(task.target_square(L)), "half_width_L": float(task.target_half_width),
        "tail_m": list(task.tail), "heading_rad": float(task.heading),
    }
    for key, off, name in (("head_raise", 0.0, "fraction_of_periods_head_raising"),
                           ("lift_gain", 1.0, "fraction_of_periods_lift_amplified")):
        vals = adapt[key][ran]
        if np.isfinite(vals).any() and np.nanmax(np.abs(vals - off)) > 0:
            summary[name] = float((np.nan_to_num(vals, nan=off) != off).mean())
    if int(cat["active"].max(initial=0)) > 0 or switch_parts(config.policy) is not None:
        summary["fraction_of_periods_isotropic_policy"] = float((cat["active"][ran] == 1).mean()) if ran.any() else None
    return ReachResult(targets, arrays, rows, summary)


def write_results(folder: Path, config: ReachConfig, task: TaskSpec, result: ReachResult) -> Path:
    """targets.csv, reach.npz, summary.json and the figures of ``result`` into ``folder``."""
    a = result.arrays
    write_csv(folder, TARGETS_CSV, result.rows, CSV_COLUMNS)
    write_npz(folder, ARRAYS, targets=result.targets, **a)
    atomic_write_text(folder / SUMMARY, json.dumps(result.summary, indent=2) + "\n")
    plot_reach(folder, config, task, result.targets, a, a["tracks"], a["track_index"], head_tracks=a["head_tracks"],
               ground=task_ground(task, config.snake))
    return folder


__all__ = ["ReachConfig", "ReachResult", "run_reach", "run_targets", "run_chunk", "target_grid", "example_indices",
           "collect_results", "write_results"]
