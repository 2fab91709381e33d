"""Hindsight goal relabelling (`snakenav train --her`, snakenav.rl.relabel): a relabelled
transition is the one the env gives a snake sent to that target (observation, reward, episode
end), the transitions it must not touch keep their own target, the buffer's extra arrays resume
bit for bit, and the refusals are one line each."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402
from snakenav.rl.env import SnakeVecEnv, action_space, observation_space  # noqa: E402
from snakenav.rl.relabel import RelabelReplayBuffer  # noqa: E402
from snakenav.rl.task import TaskSpec  # noqa: E402

N = 4


def _roll(task: TaskSpec, seed: int, steps: int):
    """Random actions for ``steps`` steps of N snakes, stored as SB3 stores them; returns the
    buffer and the actions."""
    env = SnakeVecEnv(N, task=task, seed=seed)
    buf = RelabelReplayBuffer(1000, observation_space(), action_space(), n_envs=N, task=task, length=env.core.L)
    rng = np.random.default_rng(100 + seed)
    acts = rng.uniform(-1, 1, size=(steps, N, 2)).astype(np.float32)
    obs = env.reset()
    for a in acts:
        new_obs, reward, done, infos = env.step(a)
        stored = new_obs.copy()
        for b in np.flatnonzero(done):
            stored[b] = infos[b]["terminal_observation"]
        buf.add(obs, stored, a, reward, done, infos)
        obs = new_obs
    return buf, acts


def _replay_with_target(task, seed, acts, slot, goal, upto):
    """The same episodes with slot ``slot`` sent to ``goal``: (obs before, reward, obs after,
    terminated-or-truncated flags, info) of step ``upto`` of that slot."""
    env = SnakeVecEnv(N, task=task, seed=seed)
    env.reset()
    core = env.core
    core.target[:, slot] = goal
    core.dist[slot] = np.hypot(*(goal - core.head[:, slot]))
    core.zones[:, slot] = core.dist[slot] < np.asarray(task.zone_radii) * core.L
    obs = core._observe(np.arange(N), np.zeros((2, N)), np.zeros((2, N)))
    for t, a in enumerate(acts[: upto + 1]):
        new_obs, reward, done, infos = env.step(a)
        if t == upto:
            after = infos[slot].get("terminal_observation", new_obs[slot])
            return obs[slot], reward[slot], after, done[slot], infos[slot]
        obs = new_obs
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed, on_success, zone_bonus", [
    (0, "retarget", "first-entry"), (1, "end", "first-entry"), (2, "retarget", "entry-exit"),
])
def test_a_relabelled_transition_is_the_envs_for_that_target(seed, on_success, zone_bonus):
    task = TaskSpec(time_limit=10.0, on_success=on_success, zone_bonus=zone_bonus)
    buf, acts = _roll(task, seed, 10)
    slot = seed % N
    rows = np.arange(10)
    envs = np.full(10, slot)
    obs = buf.observations[rows, envs].copy()
    nxt = buf.next_observations[rows, envs].copy()
    rew = buf.rewards[rows, envs].copy()
    dones = buf.dones[rows, envs].copy()
    touts = buf.timeouts[rows, envs].copy()
    np.random.seed(seed)
    goals = buf.relabel_samples(rows, envs, obs, nxt, rew, dones, touts, pick=np.ones(10, bool))
    done_rows = np.flatnonzero(np.isfinite(goals[:, 0]))
    assert done_rows.size >= 5  # most rows come before the head passes its own later position
    # each goal is where the head was after a step of the same episode, at or after the row
    after = buf.poses[:10, slot, 3:5]
    for r in done_rows:
        assert any(np.array_equal(goals[r], after[t]) for t in range(r, 10))
    for r in done_rows[:: max(1, done_rows.size // 4)]:
        o, reward, o_next, done, info = _replay_with_target(task, seed, acts, slot, goals[r], r)
        assert np.array_equal(obs[r], o)
        assert np.float32(reward) == rew[r]
        assert bool(dones[r]) == bool(done) and bool(touts[r]) == bool(info.get("TimeLimit.truncated", False))
        if info["success"] and on_success == "retarget":  # the env moved on to a new target
            assert np.array_equal(nxt[r, 2:], o_next[2:])
            assert 2.0 * task.success_radius / task.distance_max - 1.0 <= nxt[r, 0] + 1e-6
        else:
            assert np.array_equal(nxt[r], o_next)


def _one(buf, row, env, seed=0):
    inds, envs = np.array([row]), np.array([env])
    np.random.seed(seed)
    return buf.relabel_samples(inds, envs, buf.observations[inds, envs].copy(),
                               buf.next_observations[inds, envs].copy(), buf.rewards[inds, envs].copy(),
                               buf.dones[inds, envs].copy(), buf.timeouts[inds, envs].copy(),
                               pick=np.ones(1, bool))[0]


def test_rows_after_an_arrival_and_failed_snakes_keep_their_target():
    task = TaskSpec(time_limit=20.0)
    buf, _ = _roll(task, 0, 12)
    assert any(np.isfinite(_one(buf, 0, 2, s)[0]) for s in range(10))  # an untouched row is relabelled
    buf.failed[0, 1] = True
    assert not any(np.isfinite(_one(buf, 0, 1, s)[0]) for s in range(10))  # a failed step never is
    # slot 0: every later position is where the head already was at the start of row 3, so the
    # relabelled episode has arrived before row 3 and the row keeps its own target
    buf.poses[3:12, 0, 3:5] = buf.poses[3, 0, 0:2]
    assert not any(np.isfinite(_one(buf, 3, 0, s)[0]) for s in range(10))


def test_the_env_gives_the_pose_before_and_after_each_step():
    env = SnakeVecEnv(2, task=TaskSpec(time_limit=4.0), seed=3)
    env.reset()
    before = env.core.pose
    _, _, _, infos = env.step(np.zeros((2, 2)))
    for b, info in enumerate(infos):
        assert np.allclose(info["pose"][:3], before[:, b])
        assert np.allclose(info["pose"][3:5], env.core.head[:, b])


def test_sac_with_her_trains_and_resumes_bit_for_bit(tmp_path):
    from safetensors.numpy import load_file

    from snakenav.rl.checkpoint_files import read_checkpoint_files
    from snakenav.rl.train import TrainConfig, resume_train, run_train

    def config(out, total):
        return TrainConfig(algo="sac", her=True, n_envs=4, batch_size=16, learning_starts=16, net_arch=(16, 16),
                           buffer_size=1000, checkpoint_every=32, eval_every=0, progress=False,
                           task=TaskSpec(time_limit=8.0), total_steps=total, out=str(out), seed=1)

    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    run_train(config(straight, 96))
    run_train(config(resumed, 32))
    resume_train(resumed, total_steps=96, progress=False)
    a, b = straight / "checkpoints" / "step-000000096", resumed / "checkpoints" / "step-000000096"
    for name in ("policy.safetensors", "critic.safetensors"):
        ta, tb = load_file(str(a / name)), load_file(str(b / name))
        assert all(np.array_equal(ta[k], tb[k]) for k in ta), name
    ra, rb = read_checkpoint_files(a, False)["replay"], read_checkpoint_files(b, False)["replay"]
    assert {"poses", "ep_start", "ep_end", "added"} <= set(ra)
    assert all(np.array_equal(ra[k], rb[k], equal_nan=True) for k in ra)
    assert int(ra["added"]) == 96 // 4
    card = read_checkpoint_files(a, False)["state"]["meta"]
    assert card["learner"]["her"] is True


@pytest.mark.parametrize("argv, match", [
    (["--algo", "ppo", "--her"], "--her is a SAC/TQC option"),
    (["--algo", "sac", "--her", "--friction", "court-I"], "--her relabels targets on a plane"),
    (["--algo", "tqc", "--her", "--terrains", "anisotropic,isotropic"], "not with --terrains"),
    (["--algo", "sac", "--her", "--head-raising"], "--head-raising is not supported with --her"),
])
def test_her_refusals_get_one_line(tmp_path, capsys, argv, match):
    try:
        rc = main(["train", *argv, "--total-steps", "8", "--no-progress", "--out", str(tmp_path / "x")])
    except SystemExit as exc:  # the learner-option check runs while the arguments are parsed
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[-1], err
    assert not (tmp_path / "x").exists()


def test_relabelling_refuses_a_bad_share():
    with pytest.raises(ValueError, match="share"):
        RelabelReplayBuffer(100, observation_space(), action_space(), n_envs=2, task=TaskSpec(), length=0.8,
                            ratio=1.5)
    with pytest.raises(ValueError, match="task and the snake length"):
        RelabelReplayBuffer(100, observation_space(), action_space(), n_envs=2)
    assert replace(TaskSpec(), on_success="end").on_success == "end"
