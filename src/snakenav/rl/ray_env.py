"""PPO rollouts on Ray: ``snakenav train --ray ADDRESS --workers K``.

:class:`RayVecEnv` is the SB3 ``VecEnv`` the PPO learner in the driver sees: K Ray actors each
host a batched :class:`snakenav.rl.env.SnakeVecEnv` shard (``n_envs`` split into K nearly equal
parts, one engine batch per actor), and ``step_async`` / ``step_wait`` / ``reset`` fan the
actions out to the actors and gather their observations, rewards, dones and infos in slot order.
Slot i of the whole env is seeded ``seed + i`` whatever shard it lands in, and a snake's
engine result does not depend on its batch, so K actors collect the rollouts one
``SnakeVecEnv`` would (the learner, its sampling and its updates stay in the driver): a run is
reproducible, and a checkpoint taken with K actors resumes with any other K, or locally.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numba
import numpy as np

from ..cluster import ClusterError
from ..sensing import FPFSpec
from .env import BatchVecEnv, SnakeVecEnv, action_space, observation_space


class EnvShard:
    """The state of one rollout actor: ``n`` slots of the whole env, a :class:`SnakeVecEnv`."""

    def __init__(self, n_envs: int, task, snake, cpus: int, head_raising: bool = False):
        numba.set_num_threads(max(1, min(int(cpus), numba.config.NUMBA_NUM_THREADS)))
        self.env = SnakeVecEnv(n_envs, task=task, snake=snake, head_raising=head_raising)

    def seed(self, seeds) -> None:
        self.env.core.seed(seeds)

    def reset(self, seeds):
        """Reset every slot; ``seeds`` (one per slot) reseed the slot generators first, None keeps them."""
        if seeds is not None:
            self.env.core.seed(seeds)
        self.env._pending_seed = None
        self.env._reset_seeds()
        return self.env.reset()

    def step(self, actions):
        self.env.step_async(actions)
        return self.env.step_wait()

    def slot_rng_states(self) -> list[dict[str, Any]]:
        return self.env.slot_rng_states()

    def set_slot_rng_states(self, states) -> None:
        self.env.set_slot_rng_states(states)

    def sensing(self) -> dict[str, Any]:
        return asdict(self.env.sensing)


class RayVecEnv(BatchVecEnv):
    """``n_envs`` snakes in ``workers`` Ray actors, as one SB3 ``VecEnv`` (see the module docstring)."""

    def __init__(self, cluster, n_envs: int, workers: int, task=None, snake=None, seed: int | None = None,
                 head_raising: bool = False):
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= n_envs:
            raise ValueError(f"workers must be an int in [1, n_envs = {n_envs}], got {workers!r}")
        ray = self._ray = cluster.ray
        self.sizes = [len(p) for p in np.array_split(np.arange(n_envs), workers)]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)])
        shard = ray.remote(EnvShard).options(num_cpus=cluster.spec.cpus, max_restarts=0)
        self.actors = [shard.remote(n, task, snake, cluster.spec.cpus, head_raising) for n in self.sizes]
        self.render_mode = None
        super().__init__(n_envs, observation_space(), action_space())
        self._pending_seed = seed
        self._stepping = None
        self.sensing = FPFSpec(**self._get(self.actors[0].sensing.remote()))
        if seed is not None:  # seeded from the start, as SnakeVecEnv: even a step-0 checkpoint is reproducible
            self._fan("seed", self._split([seed + i for i in range(n_envs)]))

    def _split(self, values):
        return [list(values[a:b]) for a, b in zip(self.offsets[:-1], self.offsets[1:])]

    def _get(self, refs):
        try:
            return self._ray.get(refs)
        except self._ray.exceptions.RayActorError as exc:
            raise ClusterError(f"a rollout actor of the Ray cluster died ({type(exc).__name__}); resume the run "
                               f"with --resume RUN from its last checkpoint") from None

    def _fan(self, method: str, per_actor):
        return self._get([getattr(a, method).remote(x) for a, x in zip(self.actors, per_actor)])

    @property
    def slot_seeds(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        if seeds is None and self._pending_seed is not None:
            seeds = [self._pending_seed + i for i in range(self.num_envs)]
        return seeds

    # -- SB3 VecEnv interface (as SnakeVecEnv's, slot for slot) ---------------------------------
    def reset(self):
        seeds = self.slot_seeds
        obs = self._fan("reset", self._split(seeds) if seeds is not None else [None] * len(self.actors))
        self._pending_seed = None
        self._reset_seeds()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        self._stepping = [a.step.remote(actions[lo:hi]) for a, lo, hi in
                          zip(self.actors, self.offsets[:-1], self.offsets[1:])]

    def step_wait(self):
        parts, self._stepping = self._get(self._stepping), None
        obs, reward, done = (np.concatenate([p[j] for p in parts]) for j in range(3))
        return obs, reward, done, [info for p in parts for info in p[3]]

    def slot_rng_states(self) -> list[dict[str, Any]]:
        return [s for part in self._get([a.slot_rng_states.remote() for a in self.actors]) for s in part]

    def set_slot_rng_states(self, states) -> None:
        if len(states) != self.num_envs:
            raise ValueError(f"{len(states)} slot generator states for {self.num_envs} env slots")
        self._fan("set_slot_rng_states", self._split(list(states)))

    def close(self) -> None:
        for a in getattr(self, "actors", []):
            self._ray.kill(a)
        self.actors = []



__all__ = ["RayVecEnv", "EnvShard"]
