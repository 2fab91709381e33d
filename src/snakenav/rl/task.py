r"""The target-reaching task of the paper: state, action, reward, episodes, as plain data.

:class:`TaskSpec` names the task (ground, targets, reward, limits, observation scales) and does
no I/O; :mod:`snakenav.rl.worlds` resolves what it names (the friction map, the terrain mesh,
the calibration) and :class:`snakenav.rl.navigation.NavigationCore` runs batches of episodes
of it around the compiled engine (batched NumPy, no Gymnasium or Stable-Baselines3:
:mod:`snakenav.rl.env` wraps it as a single Gymnasium env and as a native SB3 ``VecEnv``).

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
from typing import Any

import numpy as np

from ..config import FRICTION_PRESETS
from ..ground.contact import LATERAL_SENSING
from ..ground.courts import court_names
from ..ground.loading import MeshLoad
from ..validation import check_positive

REGIMES = ("anisotropic", "isotropic")  # remap regimes, indexed by ``step(..., regime=)``
OBS_LAYOUT = ("distance", "bearing", "v_forward", "v_lateral", "H1", "H2")
OBS_VERSION = "snakenav-nav-obs-1"
ACTION_LAYOUT = ("lift", "phase_prime")
# the learned head raising (``snakenav train --head-action``): a third action, the head-raising
# input h = (a2 + 1) / 2 in [0, 1], and two more observations: h of the last period (2 h - 1) and
# the anterior segment's ground support of the last period (clipped to [0, 2], minus 1)
HEAD_OBS_LAYOUT = OBS_LAYOUT + ("head_raise", "anterior_support")
HEAD_OBS_VERSION = "snakenav-nav-obs-1+head-1"
HEAD_ACTION_LAYOUT = ACTION_LAYOUT + ("head_raise",)


def layouts(head_action: bool = False) -> tuple[tuple[str, ...], tuple[str, ...], str]:
    """(observation layout, action layout, observation version) of the plain task or, with
    ``head_action``, of the task with the learned head raising."""
    if head_action:
        return HEAD_OBS_LAYOUT, HEAD_ACTION_LAYOUT, HEAD_OBS_VERSION
    return OBS_LAYOUT, ACTION_LAYOUT, OBS_VERSION


def head_observation(obs, head_raise, support) -> np.ndarray:
    """The observation of the head-action task: ``obs`` (B, 6) with h (B,) in [0, 1] of the last
    period and the anterior support (B,) of the last period (NaN, not measured: 1, the head down
    on flat ground) appended, scaled to [-1, 1]."""
    sup = np.asarray(support, dtype=np.float64)
    sup = np.where(np.isfinite(sup), sup, 1.0)
    extra = np.stack([2.0 * np.clip(np.asarray(head_raise, dtype=np.float64), 0.0, 1.0) - 1.0,
                      np.clip(sup, 0.0, 2.0) - 1.0], axis=1)
    return np.concatenate([np.asarray(obs, dtype=np.float32), extra.astype(np.float32)], axis=1)


ZONE_BONUS_MODES = ("first-entry", "entry-exit")
ON_SUCCESS_MODES = ("end", "retarget")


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
    zone_bonus: str = field(default="first-entry", metadata={
        "choices": ZONE_BONUS_MODES, "metavar": "MODE",
        "help": "first-entry: a zone's bonus is paid on the first entry only (the paper); entry-exit: paid on "
                "every entry and taken back on every exit, so the reward is a function of the observed distance "
                "(the same return for every episode that ends inside the zones it entered; docs/learning.md)"})
    on_success: str | None = field(default=None, metadata={
        "choices": ON_SUCCESS_MODES, "metavar": "MODE",
        "help": "training only: end: a reached target ends the episode (the paper); retarget: the snake goes on "
                "toward a new target until the time limit, so no episode ends on a success (docs/learning.md: "
                "it removes the collapse of SAC and TQC); default: retarget for --algo sac and tqc, end for ppo "
                "and for the envs; the reachability test always ends a snake's run at its target"})
    lateral_sensing: str = field(default="total", metadata={
        "choices": LATERAL_SENSING, "metavar": "WHAT",
        "help": "the lateral contact force the snake senses (H1): total: the horizontal part across the body of "
                "the whole contact force, normal reaction included (the engine's default); friction: of the "
                "friction force alone (the same on a horizontal plane; on a slope the reaction's part is left "
                "out; docs/adaptations.md)"})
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
        if self.lateral_sensing not in LATERAL_SENSING:
            raise ValueError(f"lateral_sensing must be one of {list(LATERAL_SENSING)}, got {self.lateral_sensing!r}")
        if self.on_success is not None and self.on_success not in ON_SUCCESS_MODES:
            raise ValueError(f"on_success must be one of {list(ON_SUCCESS_MODES)}, got {self.on_success!r}")
        if self.zone_bonus not in ZONE_BONUS_MODES:
            raise ValueError(f"zone_bonus must be one of {list(ZONE_BONUS_MODES)}, got {self.zone_bonus!r}")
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

    def max_steps(self, period: float) -> int:
        k = self.time_limit / period
        if abs(k - round(k)) > 1e-6 * max(k, 1.0) or round(k) < 1:
            raise ValueError(f"time_limit = {self.time_limit:g} s must be a whole number of periods T = {period:g} s")
        return int(round(k))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def terrain_options(terrain: str, load) -> dict:
    """The TaskSpec fields of mesh file ``terrain`` read with ``load`` (a
    :class:`~snakenav.ground.loading.MeshLoad`): ``replace(task, **terrain_options(...))``."""
    return dict(terrain=terrain, terrain_up_axis=load.up_axis, terrain_scale=load.scale,
                terrain_translate=load.translate, terrain_crop=load.crop, terrain_surface=load.surface,
                terrain_surface_resolution=load.surface_resolution, terrain_fill_holes=load.fill_holes)


EDGE_MARGIN = 0.5  # L: an episode on a mesh ends when the centre of mass comes this close to the terrain's edge


def wrap_angle(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2.0 * np.pi)


def score_step(task: TaskSpec, length: float, prev_dist, dist, zones):
    """Reward, updated zone flags and success of one step, for distances [m] before and after.

    reward = progress_weight (prev_dist - dist) / L + the zone bonuses; success when dist <
    success_radius L.  ``task.zone_bonus`` ``"first-entry"`` (the paper): the bonus of every zone
    entered for the first time (zones (Z, B) bool: already paid); ``"entry-exit"``: + the bonus of
    every zone entered, - that of every zone left (zones: inside at the step before), a function
    of the distances alone.
    """
    prev_dist = np.asarray(prev_dist, dtype=np.float64)
    dist = np.asarray(dist, dtype=np.float64)
    reward = task.progress_weight * (prev_dist - dist) / length
    inside = dist[None, :] < np.asarray(task.zone_radii)[:, None] * length
    bonuses = np.asarray(task.zone_bonuses)[:, None]
    if task.zone_bonus == "entry-exit":
        change = inside.astype(np.float64) - zones.astype(np.float64)
        return reward + (bonuses * change).sum(axis=0), inside, dist < task.success_radius * length
    new = inside & ~zones
    reward = reward + (bonuses * new).sum(axis=0)
    return reward, zones | inside, dist < task.success_radius * length


__all__ = ["TaskSpec", "score_step", "REGIMES", "OBS_LAYOUT", "OBS_VERSION", "ACTION_LAYOUT", "wrap_angle",
           "HEAD_OBS_LAYOUT", "HEAD_OBS_VERSION", "HEAD_ACTION_LAYOUT", "layouts", "head_observation",
           "terrain_options", "EDGE_MARGIN"]
