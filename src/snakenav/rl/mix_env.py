"""A batched SB3 ``VecEnv`` over a mix of worlds (``snakenav train --terrains``).

The ``n_envs`` slots are split into groups of ``group_size`` snakes.  Each group holds one
world of the :class:`~snakenav.rl.terrain_mix.TerrainMix` at a time and advances its snakes in
one engine call per step (a mesh and a plane cannot share an engine call; one world per group
keeps each call as fast as a single-world batch).  A group draws a new world after
``rotate_episodes`` of its world's time limits: the episodes then in flight end as truncated
(``TimeLimit.truncated``, so off-policy learners bootstrap them) and every slot of the group
starts again on the new world.  A finished episode restarts on the group's current world.

Seeding: slot i draws its episodes (start pose, target, sensor seed) from a generator seeded
``seed + i``, as in :class:`~snakenav.rl.env.SnakeVecEnv`; group g draws its worlds from a
generator seeded ``(seed, g)``.  ``reset()`` draws every group's world anew, so a run resumed
from a checkpoint (which stores both kinds of generator state) meets the same worlds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..calibration import load_calibration
from ..config import SnakeSpec
from ..sensing import FPFSpec
from .env import BatchVecEnv, action_space, end_episodes, observation_space
from .navigation import NavigationCore
from .terrain_mix import DEFAULT_GROUP_SIZE, DEFAULT_ROTATE_EPISODES, TerrainMix, World


def _set_states(generators, states, what: str, of: str) -> None:
    if len(states) != len(generators):
        raise ValueError(f"{len(states)} {what} {len(generators)} {of}")
    for r, st in zip(generators, states):
        r.bit_generator.state = st


class MixVecEnv(BatchVecEnv):
    """``n_envs`` snakes over the worlds of ``mix``, ``group_size`` per world at a time."""

    def __init__(self, n_envs: int, mix: TerrainMix, sensing: FPFSpec | None = None, calibration=None,
                 seed: int | None = None, group_size: int | None = None,
                 rotate_episodes: float = DEFAULT_ROTATE_EPISODES, lanes: int | None = None):
        if not isinstance(mix, TerrainMix):
            raise TypeError(f"mix must be a snakenav.rl.terrain_mix.TerrainMix, got {type(mix).__name__}")
        m = min(DEFAULT_GROUP_SIZE, n_envs) if group_size is None else group_size
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1 or n_envs % m:
            raise ValueError(f"group_size must be a positive divisor of n_envs = {n_envs}, got {group_size!r}")
        if not (isinstance(rotate_episodes, (int, float)) and rotate_episodes > 0):
            raise ValueError(f"rotate_episodes must be > 0, got {rotate_episodes!r}")
        self.mix = mix
        self.snake: SnakeSpec = mix.snake
        self.group_size = int(m)
        self.n_groups = n_envs // self.group_size
        self.rotate_episodes = float(rotate_episodes)
        self.lanes = lanes
        self._sensing = sensing or FPFSpec()
        self.calibration = calibration if calibration is not None else load_calibration(
            snake=self.snake, sensing=self._sensing)
        self.render_mode = None
        super().__init__(n_envs, observation_space(), action_space())
        self.slot_rngs = [np.random.default_rng() for _ in range(n_envs)]
        self.world_rngs = [np.random.default_rng() for _ in range(self.n_groups)]
        self.cores: list[NavigationCore | None] = [None] * self.n_groups
        self.worlds: list[World | None] = [None] * self.n_groups
        self.age = np.zeros(self.n_groups, dtype=np.int64)  # periods since the group's world was drawn
        self._actions = None
        self._pending_seed = seed
        if seed is not None:
            self._seed_all(seed)

    # -- seeding and generator states --------------------------------------------------------
    def _seed_all(self, seed: int) -> None:
        self.slot_rngs = [np.random.default_rng(seed + i) for i in range(self.num_envs)]
        self.world_rngs = [np.random.default_rng([seed, g]) for g in range(self.n_groups)]

    @property
    def sensing(self) -> FPFSpec:
        return self._sensing

    @property
    def task(self):
        """The first group's world's task (the observation scales are every world's)."""
        return self.worlds[0].task if self.worlds[0] is not None else self.mix.base

    def slot_rng_states(self) -> list[dict[str, Any]]:
        return [r.bit_generator.state for r in self.slot_rngs]

    def set_slot_rng_states(self, states) -> None:
        _set_states(self.slot_rngs, states, "slot generator states for", "env slots")

    def world_rng_states(self) -> list[dict[str, Any]]:
        return [r.bit_generator.state for r in self.world_rngs]

    def set_world_rng_states(self, states) -> None:
        _set_states(self.world_rngs, states, "world generator states for", "groups")

    # -- worlds ------------------------------------------------------------------------------
    def _slots(self, g: int) -> slice:
        return slice(g * self.group_size, (g + 1) * self.group_size)

    def _enter(self, g: int) -> np.ndarray:
        """Group g draws a world and starts an episode in each of its slots; returns their obs."""
        world = self.mix.sample(self.world_rngs[g])
        core = NavigationCore(self.group_size, world.task, self.snake, self._sensing, self.calibration,
                              lanes=self.lanes, ground=self.mix.ground(world), start=self.mix.start(world))
        core.rngs = self.slot_rngs[self._slots(g)]  # the slots' own generators, shared, not copied
        self.cores[g], self.worlds[g] = core, world
        self.age[g] = 0
        return core.reset()

    def world_names(self) -> list[str]:
        """The world of every slot now."""
        return [w.name for w in self.worlds for _ in range(self.group_size)] if self.worlds[0] else []

    # -- SB3 VecEnv interface ----------------------------------------------------------------
    def reset(self):
        seeds = [s for s in self._seeds if s is not None]
        if seeds:
            self._seed_all(int(self._seeds[0]))
        elif self._pending_seed is not None:
            self._seed_all(self._pending_seed)
        self._pending_seed = None
        self._reset_seeds()
        obs = np.concatenate([self._enter(g) for g in range(self.n_groups)])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs = np.empty((self.num_envs, observation_space().shape[0]), dtype=np.float32)
        rewards = np.empty(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict] = []
        for g in range(self.n_groups):
            core, world, sl = self.cores[g], self.worlds[g], self._slots(g)
            o, r, terminated, truncated, inf = core.step(self._actions[sl])
            o, terminated, truncated = core.go_on_after_success(o, terminated, truncated, inf)
            self.age[g] += 1
            rotate = self.age[g] >= self.rotate_episodes * core.max_steps
            done = terminated | truncated | rotate
            end_episodes(core, o, done, terminated, inf, world=world.name, kind=world.kind)
            for info in inf:
                info["world"] = world.name
            if rotate:
                o = self._enter(g)
            elif np.any(done):
                o = core.reset(np.flatnonzero(done))
            obs[sl], rewards[sl], dones[sl] = o, r, done
            infos.extend(inf)
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass


__all__ = ["MixVecEnv"]
