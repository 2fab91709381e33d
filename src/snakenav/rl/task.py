r"""The target-reaching task of the paper on flat ground: state, action, reward, episodes.

Everything here is batched NumPy around the compiled engine and knows nothing of Gymnasium
or Stable-Baselines3; :mod:`snakenav.rl.env` wraps it as a single Gymnasium env and as a
native SB3 ``VecEnv``.

One step is one gait period T.  For snake b with head position p (the head node), planar
centre of mass c and heading psi (the tail-to-head direction in the x-y plane), target g:

* **observation** (``OBS_LAYOUT``, each clipped to [-1, 1]):

  ===========  =========================================================  ===============
  index/name   definition                                                 scale
  ===========  =========================================================  ===============
  0 distance   ``2 d / d_max - 1``, d = \|g - p\| head-target distance      d_max = 8 L
  1 bearing    ``alpha / pi``, alpha = angle of g - p from psi, (-pi, pi]  pi
  2 v_forward  period-mean COM velocity along psi / v_max                  v_max = 0.5 m/s
  3 v_lateral  period-mean COM velocity to the left of psi / v_max         v_max = 0.5 m/s
  4 H1         ``2 H1 / H_max - 1`` (lateral sensing group)                 H_max = 1 N
  5 H2         ``2 H2 / H_max - 1`` (vertical sensing group)                H_max = 1 N
  ===========  =========================================================  ===============

  The velocity is the paper's "v (centre-of-mass velocity)", taken as the mean over the last
  period (the instantaneous one oscillates with the gait) and expressed in the heading frame
  so that the policy is the same for every direction.

* **action** a in [-1, 1]^2: lift A = (a0 + 1) / 2 and Phi' = (a1 + 1) / 2, mapped to the
  vertical wave's phase Phi by the calibration's phase remap of the task's friction regime;
* **reward** ``10 (d_prev - d) / L`` plus a one-time bonus r_i on first entering zone i,
  (r_i, D_i) = (1, 1.5 L), (5, 0.75 L), (10, 0.3 L);
* **termination**: success d < 0.3 L, or a numerical blow-up of the snake (reported in
  ``info["failed"]``); **truncation**: the time limit.

Episodes start with the tail at ``tail`` (default the origin) and the snake straight along
``heading`` (default +x), resting on the ground; the target is drawn uniformly in the target
square (default the whole court, the 2 h x 2 h square centred on the origin with
h = ``target_half_width``, 3 L on flat ground as in the paper and 5 L for its courts) and
redrawn while it would already count as reached, with the episode's own generator, so the same
seed gives the same episode.

The remap regime turning Phi' into Phi is per snake: ``step(actions, regime=...)`` takes one
regime per snake (indices into :data:`REGIMES`), so that a policy switch runs each sub-policy
with its own remap.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import StaleCalibration, load_calibration
from ..config import FRICTION_PRESETS, FrictionMap, SnakeSpec, friction_scale
from ..ground.courts import court, court_names
from ..ground.loading import MeshLoad, make_ground
from ..rod.engine import FAIL_NAMES
from ..rod.model import (
    Control,
    Ground,
    SensorState,
    advance,
    advance_resident,
    build_model,
    get_backend,
    heading_of,
    init_state,
    step_output,
)
from ..sensing import FPFSpec
from ..validation import check_positive

REGIMES = ("anisotropic", "isotropic")  # remap regimes, indexed by ``step(..., regime=)``
OBS_LAYOUT = ("distance", "bearing", "v_forward", "v_lateral", "H1", "H2")
OBS_VERSION = "snakenav-nav-obs-1"
ACTION_LAYOUT = ("lift", "phase_prime")


def _is_real(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)


# the largest distance_max [L] (1000 L = 800 m for the default snake, far past any court or terrain)
MAX_DISTANCE_L = 1000.0


@dataclass(frozen=True)
class TaskSpec:
    """The navigation task: ground, targets, reward, limits and observation scales.

    Lengths marked [L] are in body lengths.  ``friction`` is a friction preset
    (``anisotropic``, ``isotropic``) or a court (``court-I`` ... ``court-IV``) (any other
    :class:`~snakenav.config.FrictionMap` can be passed to :class:`NavigationCore` and the envs
    as ``friction_map``); ``remap`` names the calibration regime whose phase remap turns Phi' into Phi (default: the preset itself,
    ``anisotropic`` for a court).
    """

    friction: str = "anisotropic"
    remap: str | None = None
    time_limit: float = 40.0
    target_half_width: float = field(default=3.0, metadata={
        "option": "half-width", "metavar": "H",
        "help": "court half-width [L]: the court is the square |x|, |y| <= H L centred on the origin; start pose "
                "and targets must lie on it (paper: 3 L on flat ground, 5 L for the courts I-IV)"})
    tail: tuple[float, ...] = field(default=(0.0, 0.0), metadata={
        "metavar": "X", "help": "start position of the tail X Y [m] (the snake starts straight, resting on the ground)"})
    heading: float = field(default=0.0, metadata={
        "metavar": "RAD", "help": "start heading [rad] from +x (tail-to-head direction)"})
    targets: tuple[float, ...] | None = field(default=None, metadata={
        "metavar": "M", "help": "target square XMIN XMAX YMIN YMAX [m] (default: the whole court)"})
    terrain: str | None = field(default=None, metadata={
        "metavar": "FILE", "help": "mesh terrain the task runs on (OBJ/PLY/STL, read with --up-axis --scale --translate --crop as "
                                   "`snakenav simulate --terrain` reads it; faces without a material get the task's "
                                   "friction); default: the analytic plane"})
    terrain_up_axis: str = field(default="z", metadata={
        "option": "up-axis", "choices": ("z", "y", "x", "-z", "-y", "-x"),
        "help": "the terrain file's up axis, turned to +z (Y-up files are common)"})
    terrain_scale: float = field(default=1.0, metadata={"option": "scale", "metavar": "S",
                                                        "help": "terrain file units to metres"})
    terrain_translate: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={
        "option": "translate", "metavar": "D", "help": "terrain translation after scaling and turning [m]"})
    terrain_crop: tuple[float, ...] | None = field(default=None, metadata={
        "option": "crop", "metavar": "C", "help": "keep terrain faces with centroid in XMIN XMAX YMIN YMAX [m]"})
    terrain_surface: str = field(default="raw", metadata={
        "option": "surface", "choices": ("raw", "top"),
        "help": "raw: the terrain's faces as read; top: a raw scan's upper layer resampled, holes filled"})
    terrain_surface_resolution: float = field(default=0.01, metadata={
        "option": "surface-resolution", "metavar": "M", "help": "--surface top: grid spacing [m]"})
    terrain_fill_holes: bool | None = field(default=None, metadata={
        "option": "fill-holes", "help": "fill the terrain's holes: a scan's with --surface top (default), an "
                                        "elevation raster's nodata (default: left open)"})
    success_radius: float = 0.3
    zone_radii: tuple[float, ...] = (1.5, 0.75, 0.3)
    zone_bonuses: tuple[float, ...] = (1.0, 5.0, 10.0)
    progress_weight: float = 10.0
    distance_max: float = 8.0
    speed_max: float = 0.5
    force_max: float = 1.0

    def __post_init__(self) -> None:
        if self.friction not in FRICTION_PRESETS and self.friction not in court_names():
            raise ValueError(f"friction must be a preset {sorted(FRICTION_PRESETS)} or a court "
                             f"{list(court_names())}, got {self.friction!r}")
        if self.remap is not None and self.remap not in FRICTION_PRESETS:
            raise ValueError(f"remap must be one of {sorted(FRICTION_PRESETS)}, got {self.remap!r}")
        for name in ("time_limit", "target_half_width", "success_radius", "progress_weight", "distance_max",
                     "speed_max", "force_max"):
            check_positive(name, getattr(self, name))
        # in L: the observation scales distances by distance_max; a court or a success radius past it
        # puts the targets out of what the policy sees (or every target reached at the start)
        if self.distance_max > MAX_DISTANCE_L:
            raise ValueError(f"distance_max must be <= {MAX_DISTANCE_L:g} L, got {self.distance_max!r}")
        for name in ("target_half_width", "success_radius"):
            if getattr(self, name) > self.distance_max:
                raise ValueError(f"{name} must be <= distance_max = {self.distance_max:g} L (the distance the "
                                 f"observation is scaled by), got {getattr(self, name)!r}")
        if len(self.zone_radii) != len(self.zone_bonuses):
            raise ValueError(f"zone_radii {self.zone_radii} and zone_bonuses {self.zone_bonuses} differ in length")
        for r in self.zone_radii:
            check_positive("zone radius", r)
        tail = tuple(self.tail) if isinstance(self.tail, (tuple, list)) else self.tail
        if not isinstance(tail, tuple) or len(tail) != 2 or not all(_is_real(v) for v in tail):
            raise ValueError(f"tail needs 2 finite values X Y [m], got {self.tail!r}")
        object.__setattr__(self, "tail", tuple(float(v) for v in tail))
        if not _is_real(self.heading):
            raise ValueError(f"heading must be a finite number [rad], got {self.heading!r}")
        if self.targets is not None:
            sq = tuple(self.targets) if isinstance(self.targets, (tuple, list)) else self.targets
            if not isinstance(sq, tuple) or len(sq) != 4 or not all(_is_real(v) for v in sq):
                raise ValueError(f"targets needs 4 finite values XMIN XMAX YMIN YMAX [m], got {self.targets!r}")
            if not (sq[0] <= sq[1] and sq[2] <= sq[3]):
                raise ValueError(f"targets square XMIN XMAX YMIN YMAX = {' '.join(f'{v:g}' for v in sq)} m needs "
                                 f"XMIN <= XMAX and YMIN <= YMAX")
            object.__setattr__(self, "targets", tuple(float(v) for v in sq))
        if self.terrain is not None and (not isinstance(self.terrain, str) or not self.terrain.strip()):
            raise ValueError(f"terrain must be a mesh file path, got {self.terrain!r}")
        for name in ("terrain_translate", "terrain_crop"):
            v = getattr(self, name)
            if isinstance(v, list):
                object.__setattr__(self, name, tuple(v))
        self.mesh_load()  # the load options' own checks

    def mesh_load(self):
        """The :class:`~snakenav.ground.loading.MeshLoad` of the terrain-* options."""
        return MeshLoad(up_axis=self.terrain_up_axis, scale=self.terrain_scale, translate=self.terrain_translate,
                        crop=self.terrain_crop, surface=self.terrain_surface,
                        surface_resolution=self.terrain_surface_resolution, fill_holes=self.terrain_fill_holes)

    def ground(self, snake: SnakeSpec | None = None):
        """The task's :class:`~snakenav.ground.contact.Ground` for ``snake``: the friction map's plane,
        or the terrain mesh (loaded and indexed once per process for the same file, options and snake)."""
        snake = snake or SnakeSpec()
        if self.terrain is None:
            return Ground(friction=self.friction_map(snake))
        return _terrain_ground(self, snake)

    def target_square(self, length: float) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the targets for a snake of length L [m]."""
        if self.targets is not None:
            return tuple(self.targets)  # type: ignore[return-value]
        h = self.target_half_width * length
        return (-h, h, -h, h)

    def start_distance_range(self, length: float) -> float:
        """The largest head-target distance [m] at the start of an episode of this task: from the
        start pose's head to the farthest corner of the target square (snake length ``length`` [m])."""
        head = np.asarray(self.tail) + length * np.array([math.cos(self.heading), math.sin(self.heading)])
        x0, x1, y0, y1 = self.target_square(length)
        return float(max(math.hypot(x - head[0], y - head[1]) for x in (x0, x1) for y in (y0, y1)))

    def check_pose(self, length: float) -> None:
        """Refuse a start pose or a target square that leaves the court (ValueError naming it)."""
        h = self.target_half_width * length
        tol = h * 1e-9
        tail = np.asarray(self.tail)
        head = tail + length * np.array([math.cos(self.heading), math.sin(self.heading)])
        for name, p in (("tail", tail), ("head", head)):
            if np.any(np.abs(p) > h + tol):
                extra = "" if name == "tail" else f" (tail {tail[0]:g} {tail[1]:g} m, heading {self.heading:g} rad)"
                raise ValueError(f"start pose off the court: the {name} at ({p[0]:g}, {p[1]:g}) m{extra} lies "
                                 f"outside |x|, |y| <= {h:g} m (half-width {self.target_half_width:g} L of "
                                 f"L = {length:g} m); move --tail/--heading or widen --half-width")
        if self.targets is not None:
            x0, x1, y0, y1 = self.targets
            if max(abs(x0), abs(x1), abs(y0), abs(y1)) > h + tol:
                raise ValueError(f"target square {x0:g} {x1:g} {y0:g} {y1:g} m lies (partly) off the court "
                                 f"|x|, |y| <= {h:g} m (half-width {self.target_half_width:g} L); shrink --targets "
                                 f"or widen --half-width")

    @property
    def remap_regime(self) -> str:
        if self.remap is not None:
            return self.remap
        return self.friction if self.friction in FRICTION_PRESETS else "anisotropic"

    def friction_map(self, snake: SnakeSpec | None = None) -> FrictionMap:
        """The task's ground for ``snake`` (default: the default snake): court sizes in its L, friction
        from its Froude number (snakenav.config.friction_scale), as in ``snakenav simulate``."""
        scale = friction_scale(snake)
        if self.friction in FRICTION_PRESETS:
            return FrictionMap.uniform(self.friction, **scale)
        return court(self.friction, **scale)

    def preflight(self, snake: SnakeSpec, sensing: FPFSpec | None = None, command: str = "reach") -> None:
        """Refuse (ValueError naming the value) what a NavigationCore of this task and ``snake``
        cannot run (time limit, start pose, target square, calibration), before any file is written."""
        self.max_steps(snake.period)
        self.check_pose(snake.length)
        if self.terrain is not None:
            self.check_terrain(snake)
        try:
            load_calibration(snake=snake, sensing=sensing or FPFSpec())
        except StaleCalibration as exc:
            raise ValueError(
                f"`snakenav {command}` uses the shipped calibration, made for the default {exc.spec}, and the "
                f"given options differ from it ({exc.differs}); leave those options at their defaults, or make a "
                f"calibration for them with `snakenav sweep` and pass it from Python "
                f"(NavigationCore(..., calibration=load_calibration(PATH)))") from None

    def check_terrain(self, snake: SnakeSpec) -> None:
        """Load the terrain (an InputError names a missing or unusable file) and refuse a target
        square off its indexed region or a start pose with no surface under it."""
        ground = self.ground(snake)
        x0, x1, y0, y1 = ground.mesh.region
        tx0, tx1, ty0, ty1 = self.target_square(snake.length)
        if tx0 < x0 or tx1 > x1 or ty0 < y0 or ty1 > y1:
            raise ValueError(f"target square {tx0:g} {tx1:g} {ty0:g} {ty1:g} m is off the terrain, whose indexed "
                             f"region is x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m; shrink --targets or --half-width")
        tail = np.asarray(self.tail)
        head = tail + snake.length * np.array([math.cos(self.heading), math.sin(self.heading)])
        ground.surface_height(np.array([tail[0], head[0]]), np.array([tail[1], head[1]]))  # names a point off it
        mid = 0.5 * (tail + head)
        m = EDGE_MARGIN * snake.length
        if not (x0 + m <= mid[0] <= x1 - m and y0 + m <= mid[1] <= y1 - m):
            raise ValueError(f"start pose (tail {tail[0]:g} {tail[1]:g} m, heading {self.heading:g} rad) puts the "
                             f"snake's middle within {EDGE_MARGIN:g} L of the terrain's edge (indexed region x "
                             f"{x0:g}..{x1:g}, y {y0:g}..{y1:g} m), where an episode ends as having left the terrain")

    def max_steps(self, period: float) -> int:
        k = self.time_limit / period
        if abs(k - round(k)) > 1e-6 * max(k, 1.0) or round(k) < 1:
            raise ValueError(f"time_limit = {self.time_limit:g} s must be a whole number of periods T = {period:g} s")
        return int(round(k))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_TERRAINS: dict = {}


def terrain_options(terrain: str, load) -> dict:
    """The TaskSpec fields of mesh file ``terrain`` read with ``load`` (a
    :class:`~snakenav.ground.loading.MeshLoad`): ``replace(task, **terrain_options(...))``."""
    return dict(terrain=terrain, terrain_up_axis=load.up_axis, terrain_scale=load.scale,
                terrain_translate=load.translate, terrain_crop=load.crop, terrain_surface=load.surface,
                terrain_surface_resolution=load.surface_resolution, terrain_fill_holes=load.fill_holes)


def _terrain_ground(task: TaskSpec, snake: SnakeSpec):
    path = Path(task.terrain).expanduser()
    try:
        st = path.resolve().stat()
        stamp = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = (str(path), None, None)  # make_ground names the problem
    key = (stamp, task.mesh_load(), task.friction, snake.radius, snake.length, snake.period, snake.gravity)
    ground = _TERRAINS.get(key)
    if ground is None:
        court = task.friction if task.friction not in FRICTION_PRESETS else None
        preset = task.friction if court is None else "anisotropic"
        ground = make_ground(preset, court, str(path), task.mesh_load(), snake)
        _TERRAINS.clear()  # one terrain at a time: meshes are large
        _TERRAINS[key] = ground
    return ground


EDGE_MARGIN = 0.5  # L: an episode on a mesh ends when the centre of mass comes this close to the terrain's edge


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2.0 * np.pi)


def score_step(task: TaskSpec, length: float, prev_dist, dist, zones):
    """Reward, updated zone flags and success of one step, for distances [m] before and after.

    reward = progress_weight (prev_dist - dist) / L + the bonus of every zone entered for the
    first time (zones (Z, B) bool: already paid); success when dist < success_radius L.
    """
    prev_dist = np.asarray(prev_dist, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    reward = task.progress_weight * (prev_dist - dist) / length
    inside = dist[None, :] < np.asarray(task.zone_radii)[:, None] * length
    new = inside & ~zones
    reward = reward + (np.asarray(task.zone_bonuses)[:, None] * new).sum(axis=0)
    return reward, zones | inside, dist < task.success_radius * length


class NavigationCore:
    """B independent navigation episodes advanced together by one engine call per step.

    Each slot b has its own generator (``seed(seeds)``); ``reset(idx)`` starts new episodes in
    the given slots, ``step(actions)`` advances every slot by one period and returns
    observations, rewards, terminated, truncated and per-slot info dicts (the caller resets
    finished slots).  ``set_targets`` fixes the targets of the episodes just reset (the
    reachability test).

    On the CUDA backend (:func:`snakenav.rod.model.set_backend`, read when the core is built)
    the batch's state stays on the GPU between steps (:class:`snakenav.rod.cuda_engine.ResidentBatch`):
    a step sends the controls and brings back the head, tail, centre of mass, sensing integral
    and failure flags only, a reset sends the columns of the snakes it resets.  ``state`` and
    ``last_output`` bring the full state and outputs back when they are read.
    """

    def __init__(self, n_envs: int, task: TaskSpec | None = None, snake: SnakeSpec | None = None,
                 sensing: FPFSpec | None = None, calibration=None, lanes: int | None = None,
                 friction_map: FrictionMap | None = None):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive int, got {n_envs!r}")
        self.n = int(n_envs)
        self.task = task or TaskSpec()
        self.snake = snake or SnakeSpec()
        self.sensing = sensing or FPFSpec()
        self.calibration = calibration if calibration is not None else load_calibration(
            snake=self.snake, sensing=self.sensing)
        self.lanes = lanes
        if friction_map is not None and not isinstance(friction_map, FrictionMap):
            raise TypeError(f"friction_map must be a snakenav.config.FrictionMap, got {type(friction_map).__name__}")
        self.friction_map = friction_map if friction_map is not None else self.task.friction_map(self.snake)
        if self.task.terrain is not None:
            if friction_map is not None:
                raise ValueError("give either a friction_map or a task terrain (its faces carry their friction)")
            ground = self.task.ground(self.snake)
        else:
            ground = Ground(friction=self.friction_map)
        self.model = build_model(self.snake, ground, sensing=self.sensing)
        self.L = self.snake.length
        self.T = self.snake.period
        self.max_steps = self.task.max_steps(self.T)
        self.task.check_pose(self.L)
        tail, heading = self.task.tail, self.task.heading
        self._template = init_state(self.model, 1, tail=tail, heading=heading, seeds=[0])
        self.backend = get_backend()
        self._dev = None  # the CUDA backend's device-resident batch
        self._stale = False  # the host state lags the device batch
        self._last_output = None
        self._last_com_track = None
        self.state = init_state(self.model, self.n, tail=tail, heading=heading, seeds=np.zeros(self.n, np.int64))
        self._head = self._state.x[:2, -1, :].copy()  # head (2, B) [m] and heading (B,) [rad] after the last step
        self._heading = heading_of(self._state.x[:, -1], self._state.x[:, 0])
        self.rngs = [np.random.default_rng() for _ in range(self.n)]
        self.target = np.zeros((2, self.n))
        self.dist = np.zeros(self.n)
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.zones = np.zeros((len(self.task.zone_radii), self.n), dtype=bool)
        self.episode_return = np.zeros(self.n)
        self.min_dist = np.zeros(self.n)
        self._obs = np.zeros((self.n, len(OBS_LAYOUT)), dtype=np.float32)
        self.com = np.zeros((2, self.n))
        self.keys = np.zeros(self.n, dtype=np.int64)  # per-episode key (its sensor seed): seeds sampled actions
        self.H = np.zeros((2, self.n))  # H1, H2 of the last period [N] (0 before the first)
        self.vel = np.zeros((2, self.n))  # period-mean centre-of-mass velocity of the last period [m/s]
        # on a mesh, an episode ends (a miss, "left_terrain") once the centre of mass comes within
        # EDGE_MARGIN L of the edge of the terrain's indexed region: past it there is no ground
        mesh = self.model.ground.mesh
        self.terrain_box = None
        if mesh is not None:
            x0, x1, y0, y1 = mesh.region
            m = EDGE_MARGIN * self.L
            self.terrain_box = (x0 + m, x1 - m, y0 + m, y1 - m)

    # -- the batch's state (on the host, or mirrored from the GPU) ------------------------------
    @property
    def state(self):
        """The batch's :class:`snakenav.rod.model.RodState` (on the CUDA backend, copied from the
        device when it has moved since the last read)."""
        if self._dev is not None and self._stale:
            self._dev.download(self._state)
            self._stale = False
        return self._state

    @state.setter
    def state(self, value) -> None:
        self._state = value
        self._stale = False
        if self.backend == "cuda":
            if self._dev is None:
                from ..rod.cuda_engine import ResidentBatch  # noqa: PLC0415

                self._dev = ResidentBatch(self.model, value)
            else:
                self._dev.upload(value)
        self._last_output = None
        self._last_com_track = None

    @property
    def last_output(self):
        """The engine's full StepOutput of the last period (forces, hhat, tracks), or None before one."""
        if self._last_output is None and self._dev is not None and self._dev.d_out is not None:
            self._last_output = step_output(self.model, self.state, self._dev.outputs(), self.T)
        return self._last_output

    @property
    def last_com_track(self):
        """(K, 2, B) centre-of-mass samples of the last period [m]."""
        if self._last_com_track is None and self._dev is not None and self._dev.d_out is not None:
            self._last_com_track = self._dev.d_out.com_samples.copy_to_host()[:, :2]
        return self._last_com_track

    # -- episodes ---------------------------------------------------------------------------
    def seed(self, seeds) -> None:
        seeds = np.broadcast_to(np.asarray(seeds, dtype=object), (self.n,))
        self.rngs = [np.random.default_rng(None if s is None else int(s)) for s in seeds]

    def _draw_target(self, b: int) -> np.ndarray:
        x0, x1, y0, y1 = self.task.target_square(self.L)
        head = self._template.x[:2, -1, 0]
        for _ in range(1000):
            g = self.rngs[b].uniform((x0, y0), (x1, y1))
            if np.hypot(*(g - head)) >= self.task.success_radius * self.L:
                return g
        raise ValueError(f"no target can be drawn: the target square {x0:g} {x1:g} {y0:g} {y1:g} m lies within "
                         f"the success radius of the start head position ({head[0]:g}, {head[1]:g}) m")

    def reset(self, idx=None, targets=None) -> np.ndarray:
        """Start new episodes in slots ``idx`` (default all); returns all observations (B, 6).

        ``targets`` (2, len(idx)) [m] fixes the targets instead of drawing them; the episode
        generator still draws the sensor seed, so the same seed gives the same episode.
        """
        idx = np.arange(self.n) if idx is None else np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if targets is not None:
            targets = np.asarray(targets, dtype=np.float64).reshape(2, idx.size)
            self.check_targets(targets)
        st, tpl = self._state, self._template  # only the slots idx are read or written (no download)
        for k, b in enumerate(idx):
            sensor_seed = int(self.rngs[b].integers(0, 2**31 - 1))
            g = self._draw_target(b) if targets is None else targets[:, k]
            for name in ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code"):
                getattr(st, name)[..., b] = getattr(tpl, name)[..., 0]
            sens = SensorState.init(self.sensing, [sensor_seed])
            for name in ("theta", "omega", "r", "hhat", "seed", "count"):
                getattr(st.sensors, name)[..., b] = getattr(sens, name)[..., 0]
            self.target[:, b] = g
            self.keys[b] = sensor_seed
        if self._dev is not None:
            self._dev.write_slots(st, idx)
        head = st.x[:2, -1, idx]
        self._head[:, idx] = head
        self._heading[idx] = heading_of(st.x[:, -1, idx], st.x[:, 0, idx])
        self.dist[idx] = np.hypot(*(self.target[:, idx] - head))
        self.min_dist[idx] = self.dist[idx]
        self.steps[idx] = 0
        self.zones[:, idx] = self.dist[idx][None, :] < np.asarray(self.task.zone_radii)[:, None] * self.L
        self.episode_return[idx] = 0.0
        self.H[:, idx] = 0.0
        self.vel[:, idx] = 0.0
        mass = self.model.mass
        self.com[:, idx] = np.einsum("i,cib->cb", mass, st.x[:2][:, :, idx]) / mass.sum()
        zero_v = np.zeros((2, idx.size))
        H0 = np.zeros((2, idx.size))
        self._obs[idx] = self._observe(idx, zero_v, H0)
        return self._obs.copy()

    def check_targets(self, targets) -> None:
        """Refuse targets outside the court (|x|, |y| <= target_half_width L) or off the terrain mesh."""
        targets = np.asarray(targets, dtype=np.float64)
        mesh = self.model.ground.mesh
        if mesh is not None:
            x0, x1, y0, y1 = mesh.region
            off = ~((targets[0] >= x0) & (targets[0] <= x1) & (targets[1] >= y0) & (targets[1] <= y1))
            if np.any(off):
                k = int(np.flatnonzero(off)[0])
                raise ValueError(f"target ({targets[0, k]:g}, {targets[1, k]:g}) m is off the terrain, whose indexed "
                                 f"region is x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m")
        lim = self.task.target_half_width * self.L
        bad = ~np.all(np.isfinite(targets), axis=0) | np.any(np.abs(targets) > lim * (1 + 1e-9), axis=0)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"target ({targets[0, k]:g}, {targets[1, k]:g}) m is outside the court: "
                             f"both coordinates must lie within +-{lim:g} m "
                             f"({self.task.target_half_width:g} L)")

    # -- stepping ---------------------------------------------------------------------------
    def controls(self, actions: np.ndarray, regime=None) -> tuple[np.ndarray, np.ndarray]:
        """(lift A, phase Phi) per snake from actions (B, 2); ``regime`` (B,) indices into
        :data:`REGIMES` choose each snake's phase remap (None: the task's ``remap_regime``)."""
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n, 2), -1.0, 1.0)
        lift = 0.5 * (a[:, 0] + 1.0)
        phase_prime = 0.5 * (a[:, 1] + 1.0)
        if regime is None:
            phase = self.calibration.remap(phase_prime, self.task.remap_regime)
        else:
            regime = np.broadcast_to(np.asarray(regime), (self.n,))
            if regime.dtype.kind not in "iu" or regime.min(initial=0) < 0 or regime.max(initial=0) >= len(REGIMES):
                raise ValueError(f"regime must be indices into {list(REGIMES)}, got {regime!r}")
            phase = np.empty(self.n)
            for k, name in enumerate(REGIMES):
                sel = regime == k
                if np.any(sel):
                    phase[sel] = self.calibration.remap(phase_prime[sel], name)
        return lift, np.clip(phase, 0.0, 1.0)

    def step(self, actions, regime=None, head_raise=None, lift_gain=None):
        """Advance every slot one period with ``actions`` (B, 2) in [-1, 1]; ``regime`` (B,)
        (indices into :data:`REGIMES`, None: the task's) picks each snake's phase remap;
        ``head_raise`` (B,) in [0, 1] and ``lift_gain`` (B,) >= 1 are the engine's adaptation
        inputs (``Control.head_raise``, ``Control.lift_gain``; None: 0 and 1).

        Returns (obs (B, 6) float32, reward (B,), terminated (B,), truncated (B,), infos).
        """
        a = np.asarray(actions, dtype=np.float64).reshape(self.n, 2)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, got {a[~np.isfinite(a).all(axis=1)][0]!r}")
        lift, phase = self.controls(a, regime)
        control = Control(lift=lift, phase=phase, head_raise=head_raise, lift_gain=lift_gain)
        if self._dev is None:
            self.state, out = advance(self.model, self.state, control, lanes=self.lanes)
            self._last_output = out
            self._last_com_track = out.com_track[:, :2]
            head, heading, com, H_raw = out.x[:2, -1, :], out.heading, out.com[:2], out.H
            failed = ~out.finite
            fail_reason = out.fail_reason
        else:
            summary = advance_resident(self.model, self._dev, self._state, control)
            self._stale = True
            self._last_output = self._last_com_track = None
            head, com = summary.head[:2], summary.com[:2]
            heading = heading_of(summary.head, summary.tail)
            H_raw = summary.H_acc / self.T
            failed = ~summary.alive.astype(bool)
            fail_reason = [FAIL_NAMES[int(c)] for c in summary.fail_code]
        self._head = np.array(head, copy=True)
        self._heading = np.array(heading, copy=True)
        L = self.L
        dist = np.hypot(*(self.target - head))
        dist = np.where(failed, self.dist, dist)  # a frozen snake keeps its last valid distance
        reward, self.zones, success = score_step(self.task, L, self.dist, dist, self.zones)
        reward = np.where(failed, 0.0, reward)
        vel = (com - self.com) / self.T
        self.vel = vel
        self.com = com.copy()
        self.dist = dist
        self.min_dist = np.minimum(self.min_dist, self.dist)
        self.steps += 1
        left = np.zeros(self.n, dtype=bool)
        if self.terrain_box is not None:
            x0, x1, y0, y1 = self.terrain_box
            left = ~failed & ~success & ((com[0] < x0) | (com[0] > x1) | (com[1] < y0) | (com[1] > y1))
        terminated = success | failed | left
        truncated = ~terminated & (self.steps >= self.max_steps)
        self.episode_return += reward
        idx = np.arange(self.n)
        H = np.where(np.isfinite(H_raw), H_raw, 0.0)
        self.H = H
        self._obs = self._observe(idx, vel, H)
        infos = []
        for b in range(self.n):
            info = {"distance": float(self.dist[b] / L), "success": bool(success[b]),
                    "failed": bool(failed[b]), "steps": int(self.steps[b]),
                    "lift": float(lift[b]), "phase": float(phase[b]),
                    "H1": float(H[0, b]), "H2": float(H[1, b])}
            if failed[b]:
                info["fail_reason"] = fail_reason[b]
            if left[b]:
                info["left_terrain"] = True
            infos.append(info)
        return self._obs.copy(), reward.astype(np.float64), terminated, truncated, infos

    def _observe(self, idx, vel, H) -> np.ndarray:
        """Observations (len(idx), 6) of the slots idx from their head and heading (``_head``,
        ``_heading``), their velocity ``vel`` (2, len(idx)) and sensing ``H`` (2, len(idx))."""
        tp = self.task
        head = self._head[:, idx]
        heading = self._heading[idx]
        rel = self.target[:, idx] - head
        dist = np.hypot(rel[0], rel[1])
        bearing = wrap_angle(np.arctan2(rel[1], rel[0]) - heading)
        c, s = np.cos(heading), np.sin(heading)
        v_f = c * vel[0] + s * vel[1]
        v_l = -s * vel[0] + c * vel[1]
        obs = np.stack([
            2.0 * dist / (tp.distance_max * self.L) - 1.0,
            bearing / np.pi,
            v_f / tp.speed_max,
            v_l / tp.speed_max,
            2.0 * H[0] / tp.force_max - 1.0,
            2.0 * H[1] / tp.force_max - 1.0,
        ], axis=1)
        return np.clip(obs, -1.0, 1.0).astype(np.float32)

    def retarget(self, idx) -> np.ndarray:
        """New targets for the slots ``idx`` (drawn by their generators) while their snakes go on
        (rod, sensors and period count unchanged; zone bonuses re-armed); returns all observations."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        for b in idx:
            self.target[:, b] = self._draw_target(int(b))
        head = self._head[:, idx]
        self.dist[idx] = np.hypot(*(self.target[:, idx] - head))
        self.min_dist[idx] = self.dist[idx]
        self.zones[:, idx] = self.dist[idx][None, :] < np.asarray(self.task.zone_radii)[:, None] * self.L
        vel = self.vel[:, idx]
        self._obs[idx] = self._observe(idx, vel, self.H[:, idx])
        return self._obs.copy()

    def keep(self, idx) -> None:
        """Keep only the slots ``idx`` (in that order): finished episodes leave the batch."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.state = self.state.select(idx)
        self.rngs = [self.rngs[i] for i in idx]
        for name in ("target", "com", "zones", "H", "vel", "_head"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, idx]))
        for name in ("dist", "steps", "episode_return", "min_dist", "_obs", "keys", "_heading"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        self.n = int(idx.size)

    # -- introspection ----------------------------------------------------------------------
    @property
    def head(self) -> np.ndarray:
        """(2, B) head positions [m] now (after the last step or reset)."""
        return self._head.copy()


__all__ = ["TaskSpec", "NavigationCore", "score_step", "REGIMES", "OBS_LAYOUT", "OBS_VERSION", "ACTION_LAYOUT", "wrap_angle"]
