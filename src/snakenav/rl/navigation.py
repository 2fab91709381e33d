"""Batches of navigation episodes of a :class:`~snakenav.rl.task.TaskSpec` around the compiled
engine: :class:`NavigationCore` (reset, step, observe, reward, per-snake episodes)."""

from __future__ import annotations

import numpy as np

from ..calibration import load_calibration
from ..config import FrictionMap, HeadRaiseSpec, SnakeSpec
from ..rod.batch import engine_batch
from ..rod.interval import Control
from ..rod.model import Ground, build_model
from ..rod.state import SensorState, StartPoseError, heading_of, init_state
from ..sensing import FPFSpec
from .misses import anterior_mass_share
from .task import EDGE_MARGIN, OBS_LAYOUT, REGIMES, TaskSpec, score_step, wrap_angle
from .worlds import friction_map_of, task_ground

# start poses drawn per episode before a world is declared too rough to start on
MAX_START_DRAWS = 100


class NavigationCore:
    """B independent navigation episodes advanced together by one engine call per step.

    Each slot b has its own generator (``seed(seeds)``); ``reset(idx)`` starts new episodes in
    the given slots, ``step(actions)`` advances every slot by one period and returns
    observations, rewards, terminated, truncated and per-slot info dicts (the caller resets
    finished slots).  ``set_targets`` fixes the targets of the episodes just reset (the
    reachability test).

    ``backend`` ("cpu", "cuda"; None: the process default, :func:`snakenav.rod.backends.get_backend`)
    picks the engine batch (:func:`snakenav.rod.batch.engine_batch`).  On the CUDA backend the
    batch's state stays on the GPU between steps: a step sends the controls and brings back the
    head, tail, centre of mass, sensing integral and failure flags only, a reset sends the
    columns of the snakes it resets.  ``state`` and ``last_output`` bring the full state and
    outputs back when they are read.
    """

    def __init__(self, n_envs: int, task: TaskSpec | None = None, snake: SnakeSpec | None = None,
                 sensing: FPFSpec | None = None, calibration=None, lanes: int | None = None,
                 friction_map: FrictionMap | None = None, backend: str | None = None,
                 ground: Ground | None = None, start=None, head_raise: HeadRaiseSpec | None = None):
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
        self.friction_map = friction_map if friction_map is not None else friction_map_of(self.task, self.snake)
        if ground is not None:
            if friction_map is not None or self.task.terrain is not None:
                raise ValueError("give either a ground or a friction_map / task terrain, not both")
            if not isinstance(ground, Ground):
                raise TypeError(f"ground must be a snakenav.ground.contact.Ground, got {type(ground).__name__}")
            self.friction_map = ground.friction
        elif self.task.terrain is not None:
            if friction_map is not None:
                raise ValueError("give either a friction_map or a task terrain (its faces carry their friction)")
            ground = task_ground(self.task, self.snake)
        else:
            ground = Ground(friction=self.friction_map, lateral_sensing=self.task.lateral_sensing)
        # start: None (every episode from the task's tail and heading) or a callable rng ->
        # (tail (2,) [m], heading [rad]) drawing each episode's start pose from its slot's generator
        if start is not None and not callable(start):
            raise TypeError(f"start must be a callable rng -> (tail, heading), got {type(start).__name__}")
        self.start = start
        self._anterior = None  # (the anterior elements, their weight [N]): anterior_support
        # head_raise: the head-raising input's design (None: the HeadRaiseSpec defaults)
        self.model = build_model(self.snake, ground, sensing=self.sensing, head_raise=head_raise)
        self.L = self.snake.length
        self.T = self.snake.period
        self.max_steps = self.task.max_steps(self.T)
        self.task.check_pose(self.L)
        tail, heading = self.task.tail, self.task.heading
        self._template = init_state(self.model, 1, tail=tail, heading=heading, seeds=[0])
        # the batch on its backend (host or GPU-resident): this class never branches on the device
        self.batch = engine_batch(self.model, init_state(self.model, self.n, tail=tail, heading=heading,
                                                         seeds=np.zeros(self.n, np.int64)),
                                  backend=backend, lanes=lanes)
        st = self.batch.host_state
        self._head = st.x[:2, -1, :].copy()  # head (2, B) [m] and heading (B,) [rad] after the last step
        self._heading = heading_of(st.x[:, -1], st.x[:, 0])
        self.rngs = [np.random.default_rng() for _ in range(self.n)]
        self.target = np.zeros((2, self.n))
        self.dist = np.zeros(self.n)
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.zones = np.zeros((len(self.task.zone_radii), self.n), dtype=bool)
        self.episode_return = np.zeros(self.n)
        self.reached = np.zeros(self.n, dtype=np.int64)  # targets reached this episode (on_success "retarget")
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
    def backend(self) -> str:
        """The engine backend the batch runs on ("cpu" or "cuda")."""
        return self.batch.backend

    @property
    def state(self):
        """The batch's :class:`snakenav.rod.state.RodState` (on the CUDA backend, copied from the
        device when it has moved since the last read)."""
        return self.batch.state

    @state.setter
    def state(self, value) -> None:
        self.batch.state = value

    @property
    def last_output(self):
        """The engine's full StepOutput of the last period (forces, hhat, tracks), or None before one."""
        return self.batch.last_output

    def anterior_support(self) -> np.ndarray:
        """(B,) the anterior segment's ground support of the last period: the vertical contact force
        on the head's 20 % of the body over that segment's weight (:mod:`snakenav.rl.misses`; about
        1 with the head down on flat ground, 0 in the air); NaN before the first period and on the
        CUDA backend (whose full outputs stay on the GPU)."""
        out = self.batch.last_output if self.backend == "cpu" else None
        if out is None:
            return np.full(self.n, np.nan)
        if self._anterior is None:
            mass = self.model.mass
            em = 0.5 * (mass[:-1] + mass[1:])  # each element's share of the nodal weights, as element_contact shares
            em[0] += 0.5 * mass[0]
            em[-1] += 0.5 * mass[-1]
            ant, ant_mass = anterior_mass_share(em)
            self._anterior = (ant, ant_mass * self.snake.gravity)
        ant, weight = self._anterior
        return out.contact_vertical[ant].sum(axis=0) / weight

    @property
    def last_com_track(self):
        """(K, 2, B) centre-of-mass samples of the last period [m]."""
        return self.batch.last_com_track

    # -- episodes ---------------------------------------------------------------------------
    def seed(self, seeds) -> None:
        seeds = np.broadcast_to(np.asarray(seeds, dtype=object), (self.n,))
        self.rngs = [np.random.default_rng(None if s is None else int(s)) for s in seeds]

    def _laid_start(self, b: int):
        """Slot ``b``'s start pose from the start sampler, laid on the ground: a pose whose body
        cannot be laid straight there (a rock edge under it) is drawn again, from the slot's own
        generator, so a seed still gives the same episodes."""
        for _ in range(MAX_START_DRAWS):
            tail, heading = self.start(self.rngs[b])
            try:
                return init_state(self.model, 1, tail=np.asarray(tail, dtype=np.float64), heading=float(heading),
                                  seeds=[0])
            except StartPoseError:
                continue
        raise StartPoseError(f"none of {MAX_START_DRAWS} start poses drawn for slot {b} could be laid on the ground "
                             "(every one too rough to lay the body straight): give a smoother world or a smaller "
                             "start region")

    def _draw_target(self, b: int, head=None) -> np.ndarray:
        x0, x1, y0, y1 = self.task.target_square(self.L)
        head = self._template.x[:2, -1, 0] if head is None else head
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
        st, tpl = self.batch.host_state, self._template  # only the slots idx are read or written (no download)
        for k, b in enumerate(idx):
            sensor_seed = int(self.rngs[b].integers(0, 2**31 - 1))
            if self.start is not None:  # this episode's own start pose, laid on the ground
                tpl = self._laid_start(b)
            g = self._draw_target(b, tpl.x[:2, -1, 0]) if targets is None else targets[:, k]
            for name in ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code"):
                getattr(st, name)[..., b] = getattr(tpl, name)[..., 0]
            sens = SensorState.init(self.sensing, [sensor_seed])
            for name in ("theta", "omega", "r", "hhat", "seed", "count"):
                getattr(st.sensors, name)[..., b] = getattr(sens, name)[..., 0]
            self.target[:, b] = g
            self.keys[b] = sensor_seed
        self.batch.write_slots(st, idx)
        head = st.x[:2, -1, idx]
        self._head[:, idx] = head
        self._heading[idx] = heading_of(st.x[:, -1, idx], st.x[:, 0, idx])
        self.dist[idx] = np.hypot(*(self.target[:, idx] - head))
        self.min_dist[idx] = self.dist[idx]
        self.steps[idx] = 0
        self.zones[:, idx] = self.dist[idx][None, :] < np.asarray(self.task.zone_radii)[:, None] * self.L
        self.episode_return[idx] = 0.0
        self.reached[idx] = 0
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
        interval = self.batch.advance(control)
        head, heading, com, H_raw = interval.head, interval.heading, interval.com, interval.H
        failed, fail_reason = interval.failed, interval.fail_reason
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

    def retarget(self, idx, near_head: bool = False) -> np.ndarray:
        """New targets for the slots ``idx`` (drawn by their generators) while their snakes go on
        (rod, sensors and period count unchanged; zone bonuses re-armed); returns all observations.
        A target is at least the success radius from the start pose's head, or from the snake's
        head now with ``near_head``."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        for b in idx:
            try:
                self.target[:, b] = self._draw_target(int(b), self._head[:, b] if near_head else None)
            except ValueError:  # the whole target square within reach of the head now: the start's rule
                self.target[:, b] = self._draw_target(int(b))
        head = self._head[:, idx]
        self.dist[idx] = np.hypot(*(self.target[:, idx] - head))
        self.min_dist[idx] = self.dist[idx]
        self.zones[:, idx] = self.dist[idx][None, :] < np.asarray(self.task.zone_radii)[:, None] * self.L
        vel = self.vel[:, idx]
        self._obs[idx] = self._observe(idx, vel, self.H[:, idx])
        return self._obs.copy()

    def go_on_after_success(self, obs, terminated, truncated, infos):
        """``task.on_success == "retarget"`` (training; None and "end": the paper's rule): the slots that reached their target this
        step go on toward a new one (:meth:`retarget`) instead of ending; ``infos`` count the
        targets reached (``targets_reached``).  Returns (obs, terminated, truncated)."""
        if self.task.on_success != "retarget":
            return obs, terminated, truncated
        hit = np.flatnonzero(terminated & np.array([info["success"] for info in infos], dtype=bool))
        self.reached[hit] += 1
        for b, info in enumerate(infos):
            info["targets_reached"] = int(self.reached[b])
        if hit.size == 0:
            return obs, terminated, truncated
        terminated = terminated.copy()
        terminated[hit] = False
        truncated = ~terminated & (self.steps >= self.max_steps)
        return self.retarget(hit, near_head=True), terminated, truncated

    def keep(self, idx) -> None:
        """Keep only the slots ``idx`` (in that order): finished episodes leave the batch."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.state = self.state.select(idx)
        self.rngs = [self.rngs[i] for i in idx]
        for name in ("target", "com", "zones", "H", "vel", "_head"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[:, idx]))
        for name in ("dist", "steps", "episode_return", "min_dist", "_obs", "keys", "_heading", "reached"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[idx]))
        self.n = int(idx.size)

    # -- introspection ----------------------------------------------------------------------
    @property
    def head(self) -> np.ndarray:
        """(2, B) head positions [m] now (after the last step or reset)."""
        return self._head.copy()


__all__ = ["NavigationCore"]
