"""Hindsight goal relabelling for SAC and TQC on a plane (``snakenav train --her``).

:class:`RelabelReplayBuffer` is SB3's replay buffer plus, for every stored transition, the
head's pose (x, y, heading) before and after it (the env's ``info["pose"]``), whether the snake
failed in it, and the rows where its episode starts and ends.  When a minibatch is drawn, each
transition is given another target with probability ``ratio`` (default 0.8: the "future"
strategy with k = 4 of Andrychowicz et al. 2017, *Hindsight Experience Replay*): the head's
position after a transition drawn uniformly from the same episode, from this one to the
episode's last stored one.  What depends on the target is then recomputed as the env computes
it for a snake sent to that target from the same start:

* the observation's ``distance`` and ``bearing`` before and after (:func:`~snakenav.rl.task.goal_features`);
  the velocities and H1, H2 do not depend on the target;
* the reward (:func:`~snakenav.rl.task.score_step`): progress, plus the first-entry zone
  bonuses, the zones already paid found from every head position of the episode up to this
  transition;
* the episode end: a reached target ends the episode (``on_success`` "end"), or (``"retarget"``)
  the snake goes on toward a new target, drawn as the env draws it (uniform over the target
  square, at least the success radius from the head), which the next observation then shows.

A transition comes after its episode's first arrival at the new target only in an episode that
would already have ended or moved on to another target, so such transitions keep their own
target; so do those of failed snakes and those whose episode start has been overwritten.

Valid only where the snake's motion does not depend on where its target is: on a plane of one
friction (``anisotropic``, ``isotropic``).  On a court or a mesh the ground under the snake
differs with the place, not with the target, so relabelling would still be valid for the
dynamics, but the phase remap and the policy switch depend on the ground; ``snakenav train``
refuses ``--her`` there (and with PPO, which has no replay buffer).
"""

from __future__ import annotations

import numpy as np

from ..extras import require
from .task import TaskSpec, goal_features, score_step

HER_RATIO = 0.8  # the share of a minibatch relabelled: "future" with k = 4 (Andrychowicz et al. 2017)
# the arrays kept beside SB3's, rows x snakes (checkpoints save them with the replay buffer)
EXTRA_FIELDS = ("poses", "failed", "ep_start", "ep_end")
EXTRA_STATE = ("added", "open_start")


def _replay_buffer_base():
    return require("stable_baselines3.common.buffers", "ReplayBuffer")


class _Relabel:
    """The relabelling of a minibatch (the buffer's arrays in, the recomputed ones out); kept
    apart from the SB3 class so that it is testable on hand-made rows."""

    def __init__(self, task: TaskSpec, length: float, ratio: float):
        if not isinstance(task, TaskSpec):
            raise TypeError(f"task must be a snakenav.rl.task.TaskSpec, got {type(task).__name__}")
        if not (isinstance(length, (int, float)) and np.isfinite(length) and length > 0):
            raise ValueError(f"the snake length must be a positive number of metres, got {length!r}")
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0.0 <= ratio <= 1.0:
            raise ValueError(f"the relabelled share must lie in [0, 1], got {ratio!r}")
        self.task, self.length, self.ratio = task, float(length), float(ratio)
        self.radii = np.asarray(task.zone_radii, dtype=np.float64) * self.length
        self.success = task.success_radius * self.length
        self.square = task.target_square(self.length)


def draw_targets(square, heads: np.ndarray, min_dist: float) -> np.ndarray:
    """Targets (2, n) uniform over ``square`` (x0, x1, y0, y1) [m], each at least ``min_dist`` from
    its head (heads (2, n)), from numpy's global generator (the learner's, so a resumed run
    draws the same ones)."""
    x0, x1, y0, y1 = square
    n = heads.shape[1]
    out = np.empty((2, n))
    todo = np.arange(n)
    for _ in range(1000):
        g = np.random.uniform((x0, y0), (x1, y1), size=(todo.size, 2)).T
        ok = np.hypot(g[0] - heads[0, todo], g[1] - heads[1, todo]) >= min_dist
        out[:, todo[ok]] = g[:, ok]
        todo = todo[~ok]
        if todo.size == 0:
            return out
    raise ValueError(f"no target can be drawn: the target square {x0:g} {x1:g} {y0:g} {y1:g} m lies within "
                     f"{min_dist:g} m of the head")


class RelabelReplayBuffer(_replay_buffer_base()):
    """SB3's ``ReplayBuffer`` with hindsight goal relabelling (see the module's text).

    Extra keyword arguments (``replay_buffer_kwargs``): ``task`` (the :class:`TaskSpec` trained on),
    ``length`` (the snake's length [m]) and ``ratio`` (the share relabelled, default
    :data:`HER_RATIO`).  The env must give ``info["pose"]`` (:class:`~snakenav.rl.env.SnakeVecEnv` does).
    """

    def __init__(self, buffer_size, observation_space, action_space, device="auto", n_envs: int = 1,
                 optimize_memory_usage: bool = False, handle_timeout_termination: bool = True,
                 task: TaskSpec | None = None, length: float | None = None, ratio: float = HER_RATIO):
        if optimize_memory_usage:
            raise ValueError("hindsight relabelling keeps next observations apart: optimize_memory_usage is not "
                             "supported")
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=False, handle_timeout_termination=handle_timeout_termination)
        if task is None or length is None:
            raise ValueError("RelabelReplayBuffer needs the task and the snake length (replay_buffer_kwargs "
                             "task=, length=)")
        self.relabel = _Relabel(task, length, ratio)
        rows, n = self.buffer_size, self.n_envs
        self.poses = np.zeros((rows, n, 6))  # head x, y, heading before the step, then after it
        self.failed = np.zeros((rows, n), dtype=bool)
        self.ep_start = np.zeros((rows, n), dtype=np.int64)  # the episode's first row (rows counted from 0)
        self.ep_end = np.full((rows, n), -1, dtype=np.int64)  # its last row, -1 while it goes on
        self.added = 0  # rows added so far: the number of the next row
        self.open_start = np.zeros(n, dtype=np.int64)  # first row of each snake's episode in progress

    # -- storing --------------------------------------------------------------------------
    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        p, row = self.pos, self.added
        try:
            self.poses[p] = np.asarray([info["pose"] for info in infos], dtype=np.float64).reshape(self.n_envs, 6)
        except (KeyError, TypeError, ValueError):
            raise ValueError("hindsight relabelling needs the head pose of every step (info['pose'], 6 numbers), "
                             "which this env does not give") from None
        self.failed[p] = [bool(info.get("failed", False)) for info in infos]
        self.ep_start[p] = self.open_start
        self.ep_end[p] = -1
        super().add(obs, next_obs, action, reward, done, infos)
        self.added += 1
        for e in np.flatnonzero(np.asarray(done, dtype=bool).reshape(self.n_envs)):
            rows = np.arange(max(self.open_start[e], row - self.buffer_size + 1), row + 1)
            self.ep_end[rows % self.buffer_size, e] = row
            self.open_start[e] = row + 1

    def extra_state(self) -> dict[str, np.ndarray]:
        """The relabelling's arrays and counters (the first ``rows`` rows), for a checkpoint."""
        n = self.buffer_size if self.full else self.pos
        out = {k: getattr(self, k)[:n] for k in EXTRA_FIELDS}
        out.update(added=np.int64(self.added), open_start=self.open_start.copy())
        return out

    def set_extra_state(self, saved) -> None:
        """Restore what :meth:`extra_state` saved (after the SB3 fields and ``pos``)."""
        missing = [k for k in (*EXTRA_FIELDS, *EXTRA_STATE) if k not in saved]
        if missing:
            raise ValueError(f"the checkpoint's replay buffer has no {missing[0]!r} (it was not written with --her)")
        n = saved["poses"].shape[0]
        for k in EXTRA_FIELDS:
            if saved[k].shape[1:] != getattr(self, k).shape[1:] or saved[k].shape[0] != n:
                raise ValueError(f"the checkpoint's {k} ({saved[k].shape}) does not fit the run's buffer")
            getattr(self, k)[:n] = saved[k]
        self.added = int(saved["added"])
        self.open_start[:] = saved["open_start"]

    # -- sampling -------------------------------------------------------------------------
    def _rows(self, inds: np.ndarray) -> np.ndarray:
        """The row numbers (counted from the first add) stored at buffer positions ``inds``."""
        size = self.buffer_size
        return inds + size * ((self.added - 1 - inds) // size)

    def _get_samples(self, batch_inds, env=None):
        ReplayBufferSamples = require("stable_baselines3.common.type_aliases", "ReplayBufferSamples")

        env_inds = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        obs = self.observations[batch_inds, env_inds].copy()
        next_obs = self.next_observations[batch_inds, env_inds].copy()
        rewards = self.rewards[batch_inds, env_inds].copy()
        dones = self.dones[batch_inds, env_inds].copy()
        timeouts = self.timeouts[batch_inds, env_inds].copy()
        self.relabel_samples(batch_inds, env_inds, obs, next_obs, rewards, dones, timeouts)
        data = (self._normalize_obs(obs, env), self.actions[batch_inds, env_inds], self._normalize_obs(next_obs, env),
                (dones * (1 - timeouts)).reshape(-1, 1), self._normalize_reward(rewards.reshape(-1, 1), env))
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))

    def relabel_samples(self, inds, envs, obs, next_obs, rewards, dones, timeouts, pick=None) -> np.ndarray:
        """Relabel the sampled transitions (buffer rows ``inds``, snakes ``envs``) in place:
        ``obs``, ``next_obs`` (n, 6), ``rewards``, ``dones``, ``timeouts`` (n,).  ``pick`` (n,)
        bool forces which to try (default: each with probability ``ratio``).  Returns the
        targets (n, 2) [m] given, NaN where a transition kept its own."""
        rl = self.relabel
        n = len(inds)
        draw = np.random.random(n)  # drawn whatever the data, so the generator's use is fixed per batch
        u = np.random.random(n)
        pick = draw < rl.ratio if pick is None else np.asarray(pick, dtype=bool)
        goals = np.full((n, 2), np.nan)
        size = self.buffer_size
        row = self._rows(np.asarray(inds))
        start = self.ep_start[inds, envs]
        end = self.ep_end[inds, envs]
        end = np.where(end < 0, self.added - 1, end)
        end = end - self.failed[end % size, envs]  # a failed last step has no valid pose after it
        ok = pick & ~self.failed[inds, envs] & (start > self.added - 1 - size) & (row <= end)
        if not np.any(ok):
            return goals
        k = np.flatnonzero(ok)
        row, start, end, e = row[k], start[k], end[k], np.asarray(envs)[k]
        future = row + np.floor(u[k] * (end - row + 1)).astype(np.int64)
        goal = self.poses[future % size, e, 3:5]  # (m, 2)
        # the head's positions from the episode's start to this step (before each step)
        span = int((row - start).max()) + 1
        hist_rows = start[:, None] + np.arange(span)[None, :]
        valid = hist_rows <= row[:, None]
        hist = self.poses[np.where(valid, hist_rows, row[:, None]) % size, e[:, None], 0:2]
        d_hist = np.hypot(goal[:, None, 0] - hist[..., 0], goal[:, None, 1] - hist[..., 1])
        d_min = np.where(valid, d_hist, np.inf).min(axis=1)
        keep = d_min >= rl.success  # not yet arrived: the relabelled episode still runs at this step
        k, goal, row, start, e, d_min = k[keep], goal[keep], row[keep], start[keep], e[keep], d_min[keep]
        if k.size == 0:
            return goals
        before = self.poses[row % size, e, 0:3]
        after = self.poses[row % size, e, 3:6]
        d0 = np.hypot(*(goal.T - before[:, :2].T))
        d1 = np.hypot(*(goal.T - after[:, :2].T))
        if rl.task.zone_bonus == "entry-exit":
            zones = d0[None, :] < rl.radii[:, None]
        else:
            zones = d_min[None, :] < rl.radii[:, None]
        reward, _, success = score_step(rl.task, rl.length, d0, d1, zones)
        seen = goal.T.copy()  # the target the next observation shows
        if rl.task.on_success == "retarget" and np.any(success):
            seen[:, success] = draw_targets(rl.square, after[success, :2].T, rl.success)
        for out, pose, target in ((obs, before, goal.T), (next_obs, after, seen)):
            dist, bearing = goal_features(rl.task, rl.length, pose[:, :2].T, pose[:, 2], target)
            out[k, 0] = np.clip(dist, -1.0, 1.0).astype(np.float32)
            out[k, 1] = np.clip(bearing, -1.0, 1.0).astype(np.float32)
        rewards[k] = reward.astype(np.float32)
        ends = success if rl.task.on_success != "retarget" else np.zeros(k.size, dtype=bool)
        timed_out = timeouts[k].astype(bool) & ~ends
        dones[k] = (ends | timed_out).astype(dones.dtype)
        timeouts[k] = timed_out.astype(timeouts.dtype)
        goals[k] = goal
        return goals


__all__ = ["RelabelReplayBuffer", "HER_RATIO", "EXTRA_FIELDS", "EXTRA_STATE", "draw_targets"]
