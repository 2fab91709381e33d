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

Episodes start with the tail at the origin and the snake straight along +x; the target is
drawn uniformly in the 6 L x 6 L square centred on the origin (redrawn while it would already
count as reached), with the episode's own generator, so the same seed gives the same episode.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..config import FRICTION_PRESETS, FrictionMap, SnakeSpec
from ..sensing import FPFSpec

OBS_LAYOUT = ("distance", "bearing", "v_forward", "v_lateral", "H1", "H2")
OBS_VERSION = "snakenav-nav-obs-1"
ACTION_LAYOUT = ("lift", "phase_prime")


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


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
    target_half_width: float = 3.0
    success_radius: float = 0.3
    zone_radii: tuple[float, ...] = (1.5, 0.75, 0.3)
    zone_bonuses: tuple[float, ...] = (1.0, 5.0, 10.0)
    progress_weight: float = 10.0
    distance_max: float = 8.0
    speed_max: float = 0.5
    force_max: float = 1.0

    def __post_init__(self) -> None:
        from ..ground.courts import court_names  # noqa: PLC0415

        if self.friction not in FRICTION_PRESETS and self.friction not in court_names():
            raise ValueError(f"friction must be a preset {sorted(FRICTION_PRESETS)} or a court "
                             f"{list(court_names())}, got {self.friction!r}")
        if self.remap is not None and self.remap not in FRICTION_PRESETS:
            raise ValueError(f"remap must be one of {sorted(FRICTION_PRESETS)}, got {self.remap!r}")
        for name in ("time_limit", "target_half_width", "success_radius", "progress_weight", "distance_max",
                     "speed_max", "force_max"):
            _positive(name, getattr(self, name))
        if len(self.zone_radii) != len(self.zone_bonuses):
            raise ValueError(f"zone_radii {self.zone_radii} and zone_bonuses {self.zone_bonuses} differ in length")
        for r in self.zone_radii:
            _positive("zone radius", r)

    @property
    def remap_regime(self) -> str:
        if self.remap is not None:
            return self.remap
        return self.friction if self.friction in FRICTION_PRESETS else "anisotropic"

    def friction_map(self) -> FrictionMap:
        if self.friction in FRICTION_PRESETS:
            return FrictionMap.uniform(self.friction)
        from ..ground.courts import court  # noqa: PLC0415
        return court(self.friction)

    def max_steps(self, period: float) -> int:
        k = self.time_limit / period
        if abs(k - round(k)) > 1e-6 * max(k, 1.0) or round(k) < 1:
            raise ValueError(f"time_limit = {self.time_limit:g} s must be a whole number of periods T = {period:g} s")
        return int(round(k))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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
    """

    def __init__(self, n_envs: int, task: TaskSpec | None = None, snake: SnakeSpec | None = None,
                 sensing: FPFSpec | None = None, calibration=None, lanes: int | None = None,
                 friction_map: FrictionMap | None = None):
        from ..calibration import load_calibration  # noqa: PLC0415
        from ..rod.model import Ground, build_model, init_state  # noqa: PLC0415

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
        self.friction_map = friction_map if friction_map is not None else self.task.friction_map()
        self.model = build_model(self.snake, Ground(friction=self.friction_map), sensing=self.sensing)
        self.L = self.snake.length
        self.T = self.snake.period
        self.max_steps = self.task.max_steps(self.T)
        self._template = init_state(self.model, 1, tail=(0.0, 0.0), heading=0.0, seeds=[0])
        self.state = init_state(self.model, self.n, tail=(0.0, 0.0), heading=0.0, seeds=np.zeros(self.n, np.int64))
        self.rngs = [np.random.default_rng() for _ in range(self.n)]
        self.target = np.zeros((2, self.n))
        self.dist = np.zeros(self.n)
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.zones = np.zeros((len(self.task.zone_radii), self.n), dtype=bool)
        self.episode_return = np.zeros(self.n)
        self.min_dist = np.zeros(self.n)
        self._obs = np.zeros((self.n, len(OBS_LAYOUT)), dtype=np.float32)
        self.com = np.zeros((2, self.n))

    # -- episodes ---------------------------------------------------------------------------
    def seed(self, seeds) -> None:
        seeds = np.broadcast_to(np.asarray(seeds, dtype=object), (self.n,))
        self.rngs = [np.random.default_rng(None if s is None else int(s)) for s in seeds]

    def _draw_target(self, b: int) -> np.ndarray:
        L, hw = self.L, self.task.target_half_width
        head = self._template.x[:2, -1, 0]
        for _ in range(1000):
            g = self.rngs[b].uniform(-hw * L, hw * L, size=2)
            if np.hypot(*(g - head)) >= self.task.success_radius * L:
                return g
        raise RuntimeError("could not draw a target outside the success radius")  # pragma: no cover

    def reset(self, idx=None, targets=None) -> np.ndarray:
        """Start new episodes in slots ``idx`` (default all); returns all observations (B, 6).

        ``targets`` (2, len(idx)) [m] fixes the targets instead of drawing them; the episode
        generator still draws the sensor seed, so the same seed gives the same episode.
        """
        from ..rod.model import SensorState  # noqa: PLC0415

        idx = np.arange(self.n) if idx is None else np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if targets is not None:
            targets = np.asarray(targets, dtype=np.float64).reshape(2, idx.size)
            self.check_targets(targets)
        st, tpl = self.state, self._template
        for k, b in enumerate(idx):
            sensor_seed = int(self.rngs[b].integers(0, 2**31 - 1))
            g = self._draw_target(b) if targets is None else targets[:, k]
            for name in ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code"):
                getattr(st, name)[..., b] = getattr(tpl, name)[..., 0]
            sens = SensorState.init(self.sensing, [sensor_seed])
            for name in ("theta", "omega", "r", "hhat", "seed", "count"):
                getattr(st.sensors, name)[..., b] = getattr(sens, name)[..., 0]
            self.target[:, b] = g
        head = st.x[:2, -1, idx]
        self.dist[idx] = np.hypot(*(self.target[:, idx] - head))
        self.min_dist[idx] = self.dist[idx]
        self.steps[idx] = 0
        self.zones[:, idx] = self.dist[idx][None, :] < np.asarray(self.task.zone_radii)[:, None] * self.L
        self.episode_return[idx] = 0.0
        mass = self.model.mass
        self.com[:, idx] = np.einsum("i,cib->cb", mass, st.x[:2][:, :, idx]) / mass.sum()
        zero_v = np.zeros((2, idx.size))
        H0 = np.zeros((2, idx.size))
        self._obs[idx] = self._observe(idx, zero_v, H0)
        return self._obs.copy()

    def check_targets(self, targets) -> None:
        """Refuse targets outside the court (the task's target square)."""
        targets = np.asarray(targets, dtype=np.float64)
        lim = self.task.target_half_width * self.L
        bad = ~np.all(np.isfinite(targets), axis=0) | np.any(np.abs(targets) > lim * (1 + 1e-9), axis=0)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"target ({targets[0, k]:g}, {targets[1, k]:g}) m is outside the court: "
                             f"both coordinates must lie within +-{lim:g} m "
                             f"({self.task.target_half_width:g} L)")

    # -- stepping ---------------------------------------------------------------------------
    def controls(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n, 2), -1.0, 1.0)
        lift = 0.5 * (a[:, 0] + 1.0)
        phase_prime = 0.5 * (a[:, 1] + 1.0)
        phase = np.clip(self.calibration.remap(phase_prime, self.task.remap_regime), 0.0, 1.0)
        return lift, phase

    def step(self, actions):
        """Advance every slot one period with ``actions`` (B, 2) in [-1, 1].

        Returns (obs (B, 6) float32, reward (B,), terminated (B,), truncated (B,), infos).
        """
        from ..rod.model import Control, advance  # noqa: PLC0415

        a = np.asarray(actions, dtype=np.float64).reshape(self.n, 2)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, got {a[~np.isfinite(a).all(axis=1)][0]!r}")
        lift, phase = self.controls(a)
        self.state, out = advance(self.model, self.state, Control(lift=lift, phase=phase), lanes=self.lanes)
        L = self.L
        head = out.x[:2, -1, :]
        dist = np.hypot(*(self.target - head))
        failed = ~out.finite
        dist = np.where(failed, self.dist, dist)  # a frozen snake keeps its last valid distance
        reward, self.zones, success = score_step(self.task, L, self.dist, dist, self.zones)
        reward = np.where(failed, 0.0, reward)
        com = out.com[:2]
        vel = (com - self.com) / self.T
        self.com = com.copy()
        self.dist = dist
        self.min_dist = np.minimum(self.min_dist, self.dist)
        self.steps += 1
        terminated = success | failed
        truncated = ~terminated & (self.steps >= self.max_steps)
        self.episode_return += reward
        idx = np.arange(self.n)
        H = np.where(np.isfinite(out.H), out.H, 0.0)
        self.last_com_track = out.com_track[:, :2]
        self._obs = self._observe(idx, vel, H, heading=out.heading, head=head)
        infos = []
        for b in range(self.n):
            info = {"distance": float(self.dist[b] / L), "success": bool(success[b]),
                    "failed": bool(failed[b]), "steps": int(self.steps[b]),
                    "lift": float(lift[b]), "phase": float(phase[b]),
                    "H1": float(H[0, b]), "H2": float(H[1, b])}
            if failed[b]:
                info["fail_reason"] = out.fail_reason[b]
            infos.append(info)
        return self._obs.copy(), reward.astype(np.float64), terminated, truncated, infos

    def _observe(self, idx, vel, H, heading=None, head=None) -> np.ndarray:
        st = self.state
        tp = self.task
        if head is None:
            head = st.x[:2, -1, :][:, idx]
        else:
            head = head[:, idx]
        if heading is None:
            d = st.x[:2, -1, idx] - st.x[:2, 0, idx]
            heading = np.arctan2(d[1], d[0])
        else:
            heading = heading[idx]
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

    def keep(self, idx) -> None:
        """Keep only the slots ``idx`` (in that order): finished episodes leave the batch."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.state = self.state.select(idx)
        self.rngs = [self.rngs[i] for i in idx]
        for name in ("target", "com", "zones"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, idx]))
        for name in ("dist", "steps", "episode_return", "min_dist", "_obs"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        self.n = int(idx.size)

    # -- introspection ----------------------------------------------------------------------
    @property
    def head(self) -> np.ndarray:
        return self.state.x[:2, -1, :].copy()


__all__ = ["TaskSpec", "NavigationCore", "score_step", "OBS_LAYOUT", "OBS_VERSION", "ACTION_LAYOUT", "wrap_angle"]
