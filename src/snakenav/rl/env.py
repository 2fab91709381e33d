"""Gymnasium and Stable-Baselines3 adapters of the navigation task.

* :class:`SnakeNavEnv`: one snake, a ``gymnasium.Env`` registered as ``snakenav/Flat-v0``
  (``gymnasium.make("snakenav/Flat-v0", friction="isotropic")``);
* :class:`SnakeVecEnv`: a native SB3 ``VecEnv`` that advances all B snakes in one engine
  call per step, resets finished snakes in the same step (their ``terminal_observation`` and
  ``TimeLimit.truncated`` go in ``infos``, as SB3 expects).

Both run :class:`snakenav.rl.task.NavigationCore`, so env i of a ``SnakeVecEnv`` seeded with
``seed`` plays the episodes of a ``SnakeNavEnv`` reset with ``seed + i``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..control import head_raise_rule
from .navigation import NavigationCore
from .task import TaskSpec, head_observation, layouts

ENV_ID = "snakenav/Flat-v0"


def observation_space(head_action: bool = False) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(len(layouts(head_action)[0]),), dtype=np.float32)


def action_space(head_action: bool = False) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(len(layouts(head_action)[1]),), dtype=np.float32)


def _task(task: TaskSpec | None, overrides: dict[str, Any]) -> TaskSpec:
    if task is not None and overrides:
        raise ValueError(f"give either task or task fields, not both (got {sorted(overrides)})")
    return task if task is not None else TaskSpec(**overrides)


def end_episodes(core: NavigationCore, obs, done, terminated, infos, **extra) -> None:
    """What SB3 reads of the episodes that end this step (``done``): each one's
    ``terminal_observation``, ``TimeLimit.truncated`` (every end but a termination) and its
    ``episode`` entry: return, length, success (with ``on_success`` "retarget": at least one
    target reached, and how many) and ``extra``."""
    for b in np.flatnonzero(done):
        info = infos[b]
        info["terminal_observation"] = obs[b].copy()
        info["TimeLimit.truncated"] = bool(not terminated[b])
        ep = {"r": float(core.episode_return[b]), "l": int(core.steps[b]), "success": bool(info["success"])}
        if core.task.on_success == "retarget":
            ep.update(success=bool(core.reached[b] > 0), targets_reached=int(core.reached[b]))
        info["episode"] = {**ep, **extra}


class SnakeNavEnv(gym.Env):
    """One soft snake reaching a random target on flat ground (see :mod:`snakenav.rl.task`)."""

    metadata = {"render_modes": []}

    def __init__(self, task: TaskSpec | None = None, snake=None, sensing=None, calibration=None,
                 lanes: int | None = None, friction_map=None, **task_fields):
        super().__init__()
        self.core = NavigationCore(1, _task(task, task_fields), snake, sensing, calibration, lanes=lanes,
                                   friction_map=friction_map)
        self.observation_space = observation_space()
        self.action_space = action_space()
        self._seeded = False

    @property
    def task(self) -> TaskSpec:
        return self.core.task

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self.core.seed([seed])
            self._seeded = True
        targets = None if not options or "target" not in options else np.asarray(options["target"]).reshape(2, 1)
        obs = self.core.reset([0], targets=targets)
        return obs[0], {"target": self.core.target[:, 0].copy(), "distance": float(self.core.dist[0] / self.core.L)}

    def step(self, action):
        obs, reward, terminated, truncated, infos = self.core.step(np.asarray(action).reshape(1, 2))
        obs, terminated, truncated = self.core.go_on_after_success(obs, terminated, truncated, infos)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), infos[0]


class BatchVecEnv(VecEnv):
    """A ``VecEnv`` whose slots are one object (a batch of snakes), not one env each: attribute
    access and method calls act once on that object and are replicated per index."""

    def get_attr(self, attr_name: str, indices=None):
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        # the slots share one object: call once, replicate the result per index
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


class SnakeVecEnv(BatchVecEnv):
    """B snakes as one SB3 ``VecEnv``: one engine call per step for the whole batch.

    ``head_action``: the learned head raising (``snakenav train --head-action``): a third action
    a2, the head-raising input h = (a2 + 1) / 2 of the period (``Control.head_raise``, the
    :class:`snakenav.config.HeadRaiseSpec` defaults), and h and the anterior support of the last
    period in the observation (:data:`snakenav.rl.task.HEAD_OBS_LAYOUT`).
    """

    def __init__(self, n_envs: int, task: TaskSpec | None = None, snake=None, sensing=None, calibration=None,
                 lanes: int | None = None, seed: int | None = None, friction_map=None, head_raising: bool = False,
                 head_action: bool = False, **task_fields):
        if head_raising and head_action:
            raise ValueError("head_raising (the rule in the loop) and head_action (the policy raises the head) "
                             "exclude each other")
        self.core = NavigationCore(n_envs, _task(task, task_fields), snake, sensing, calibration, lanes=lanes,
                                   friction_map=friction_map)
        # the head-raising reflex in the loop (``snakenav train --head-raising``): the rule of
        # ``reach --policy head-raising`` (snakenav.control.head_raise_rule) sets h every period
        self.head_raising = bool(head_raising)
        self.head_action = bool(head_action)
        self._h = np.zeros(n_envs)  # head_action: h and the anterior support of the last period per slot
        self._support = np.full(n_envs, np.nan)
        self.render_mode = None
        super().__init__(n_envs, observation_space(self.head_action), action_space(self.head_action))
        self._actions = None
        self._pending_seed = seed
        if seed is not None:  # seeded from the start, so that even a step-0 checkpoint is reproducible
            self.core.seed([seed + i for i in range(n_envs)])

    @property
    def task(self) -> TaskSpec:
        return self.core.task

    @property
    def sensing(self):
        """The :class:`snakenav.sensing.FPFSpec` the snakes sense with."""
        return self.core.sensing

    def slot_rng_states(self) -> list[dict[str, Any]]:
        """The state of every slot's episode generator (targets, sensor noise), for checkpoints."""
        return [r.bit_generator.state for r in self.core.rngs]

    def set_slot_rng_states(self, states) -> None:
        if len(states) != self.num_envs:
            raise ValueError(f"{len(states)} slot generator states for {self.num_envs} env slots")
        for r, s in zip(self.core.rngs, states):
            r.bit_generator.state = s

    # -- SB3 VecEnv interface ---------------------------------------------------------------
    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        if seeds is None and self._pending_seed is not None:
            seeds = [self._pending_seed + i for i in range(self.num_envs)]
        if seeds is not None:
            self.core.seed(seeds)
        self._pending_seed = None
        self._reset_seeds()
        obs = self.core.reset()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observe(obs, np.arange(self.num_envs))

    def _observe(self, obs, fresh=None):
        """The observation SB3 sees: the task's, with h and the support for ``head_action``
        (``fresh`` slots, new episodes: h = 0, support unmeasured)."""
        if not self.head_action:
            return obs
        if fresh is not None and len(fresh):
            self._h[fresh] = 0.0
            self._support[fresh] = np.nan
        return head_observation(obs, self._h, self._support)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    @property
    def head_raise_threshold(self) -> float | None:
        """H_r [N] of the head-raising reflex in the loop (the calibration's), None when it is off."""
        return float(self.core.calibration.H_r) if self.head_raising else None

    def step_wait(self):
        head_raise = None
        actions = np.asarray(self._actions, dtype=np.float64).reshape(self.num_envs, -1)
        if self.head_raising:
            head_raise = head_raise_rule(self.core.H[0], self.core.steps, self.head_raise_threshold)
        if self.head_action:
            head_raise = np.clip(0.5 * (actions[:, 2] + 1.0), 0.0, 1.0)
            actions = actions[:, :2]
        obs, reward, terminated, truncated, infos = self.core.step(actions, head_raise=head_raise)
        if self.head_action:
            self._h = head_raise.copy()
            self._support = self.core.anterior_support()
        obs, terminated, truncated = self.core.go_on_after_success(obs, terminated, truncated, infos)
        if head_raise is not None:
            for b, info in enumerate(infos):
                info["head_raise"] = float(head_raise[b])
        obs = self._observe(obs)
        done = terminated | truncated
        end_episodes(self.core, obs, done, terminated, infos)
        finished = np.flatnonzero(done)
        if finished.size:
            obs = self._observe(self.core.reset(finished), finished)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass



def register() -> None:
    """Register ``snakenav/Flat-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="snakenav.rl.env:SnakeNavEnv", max_episode_steps=None)


register()

__all__ = ["SnakeNavEnv", "SnakeVecEnv", "ENV_ID", "register", "observation_space", "action_space"]
