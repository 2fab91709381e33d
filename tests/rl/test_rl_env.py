"""The navigation task, its Gymnasium env and its batched SB3 VecEnv (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from snakenav.rl.env import ENV_ID, SnakeNavEnv, SnakeVecEnv  # noqa: E402
from snakenav.rl.navigation import NavigationCore  # noqa: E402
from snakenav.rl.task import OBS_LAYOUT, TaskSpec, score_step, wrap_angle  # noqa: E402

L = 0.8


def test_gymnasium_env_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, friction="isotropic", time_limit=3.0)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (len(OBS_LAYOUT),) and obs.dtype == np.float32
    assert np.all(np.abs(obs) <= 1.0)
    assert np.all(np.abs(info["target"]) <= 3.0 * L)


def test_sb3_env_checker_passes():
    from stable_baselines3.common.env_checker import check_env

    check_env(SnakeNavEnv(time_limit=3.0), warn=True)


def test_same_seed_same_episode_and_other_seed_other_target():
    env = SnakeNavEnv(time_limit=3.0)
    runs = []
    for seed in (11, 11, 12):
        obs, info = env.reset(seed=seed)
        traj = [obs]
        for a in ([1.0, 0.2], [0.0, -0.5], [0.5, 0.9]):
            traj.append(env.step(np.array(a, np.float32))[0])
        runs.append((info["target"], np.array(traj)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert not np.array_equal(runs[0][0], runs[2][0])


@pytest.mark.slow
def test_vecenv_matches_single_envs_step_for_step():
    """Env i of a VecEnv seeded s plays the episodes of a single env reset with s + i, through
    terminations/truncations and automatic resets (lanes=1: the same instruction path, so
    the comparison is exact; wider SIMD blocks differ only by round-off)."""
    B, seed, steps = 3, 7, 50
    task = TaskSpec(time_limit=6.0)
    vec = SnakeVecEnv(B, task=task, seed=seed, lanes=1)
    singles = [SnakeNavEnv(task=task, lanes=1) for _ in range(B)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, B, 2)).astype(np.float32)
    vobs = vec.reset()
    sobs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(vobs, sobs)
    n_done = 0
    for k in range(steps):
        vobs, vrew, vdone, vinfo = vec.step(actions[k])
        for i, env in enumerate(singles):
            o, r, term, trunc, info = env.step(actions[k, i])
            assert vdone[i] == (term or trunc), (k, i)
            assert vrew[i] == pytest.approx(r, abs=1e-5)
            if term or trunc:
                n_done += 1
                assert np.array_equal(vinfo[i]["terminal_observation"], o)
                assert vinfo[i]["TimeLimit.truncated"] == (trunc and not term)
                o, _ = env.reset()
            assert np.array_equal(vobs[i], o), (k, i)
    assert n_done >= B * (steps // 6) - B  # episodes of at most 6 steps: many automatic resets


def test_reward_zone_bonuses_are_paid_once_and_success_terminates():
    task = TaskSpec()
    zones = np.zeros((3, 1), bool)
    # 2.0 L -> 1.4 L: progress 10 * 0.6 and the first zone (1.5 L): +1
    r, zones, ok = score_step(task, L, [2.0 * L], [1.4 * L], zones)
    assert r[0] == pytest.approx(6.0 + 1.0) and zones[:, 0].tolist() == [True, False, False] and not ok[0]
    # back out and in again: the first zone is not paid twice
    r, zones, _ = score_step(task, L, [1.4 * L], [1.6 * L], zones)
    assert r[0] == pytest.approx(-2.0)
    r, zones, _ = score_step(task, L, [1.6 * L], [1.45 * L], zones)
    assert r[0] == pytest.approx(1.5)
    # a long jump into the success radius pays the two remaining zones at once and succeeds
    r, zones, ok = score_step(task, L, [1.45 * L], [0.25 * L], zones)
    assert r[0] == pytest.approx(12.0 + 5.0 + 10.0) and zones.all() and ok[0]


def test_entry_exit_zone_bonuses_are_a_function_of_the_distance():
    """--zone-bonus entry-exit: entering pays, leaving takes it back; any two paths between the same
    distances earn the same, and a path that ends inside every zone it entered earns the paper's return."""
    task = TaskSpec(zone_bonus="entry-exit")
    paper = TaskSpec()

    def total(t, path):
        zones = np.array([[path[0] * L < r * L] for r in t.zone_radii])
        out = 0.0
        for a, b in zip(path, path[1:]):
            r, zones, _ = score_step(t, L, [a * L], [b * L], zones)
            out += float(r[0])
        return out

    straight = [2.0, 1.4, 0.7, 0.25]
    wander = [2.0, 1.4, 0.7, 0.9, 1.6, 1.4, 0.7, 0.5, 0.25]  # in and out of two zones on the way
    assert total(task, straight) == pytest.approx(total(task, wander)) == pytest.approx(17.5 + 16.0)
    assert total(paper, straight) == pytest.approx(total(task, straight))
    # hovering across the 0.75 L edge pays nothing with entry-exit, +5 once with the paper's bonus
    hover = [0.8, 0.7, 0.8, 0.7, 0.8]
    assert total(task, hover) == pytest.approx(0.0)
    assert total(paper, hover) == pytest.approx(5.0)
    with pytest.raises(ValueError, match="zone_bonus must be one of"):
        TaskSpec(zone_bonus="always")


def test_truncation_is_flagged_as_truncation_not_termination():
    env = SnakeNavEnv(time_limit=2.0)
    env.reset(seed=0, options={"target": [-2.0, 2.0]})
    _, _, term, trunc, _ = env.step(np.zeros(2, np.float32))
    assert not term and not trunc
    _, _, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert not term and trunc and info["steps"] == 2
    vec = SnakeVecEnv(2, time_limit=2.0, seed=0)
    vec.reset()
    vec.step(np.zeros((2, 2)))
    _, _, done, infos = vec.step(np.zeros((2, 2)))
    assert done.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all("terminal_observation" in i for i in infos)


def test_observation_definitions_at_reset():
    core = NavigationCore(2, TaskSpec(time_limit=2.0))
    targets = np.array([[1.0 * L, 1.0 * L], [2.0 * L, -2.0 * L]])
    obs = core.reset(targets=targets)
    # head at (L, 0) heading +x: target 1 straight left of the head (bearing +pi/2), target 2 right
    assert obs[0, 0] == pytest.approx(2 * 2.0 / 8.0 - 1.0, abs=1e-3)
    assert obs[0, 1] == pytest.approx(0.5, abs=1e-3) and obs[1, 1] == pytest.approx(-0.5, abs=1e-3)
    assert np.all(obs[:, 2:4] == 0.0)
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)


def test_targets_outside_the_court_are_refused():
    env = SnakeNavEnv()
    with pytest.raises(ValueError, match=r"outside the court.*2\.4"):
        env.reset(seed=0, options={"target": [3.0, 0.0]})
    with pytest.raises(ValueError, match="friction must be"):
        TaskSpec(friction="ice")
    with pytest.raises(ValueError, match="time_limit = 2.5 s"):
        NavigationCore(1, TaskSpec(time_limit=2.5))
    with pytest.raises(ValueError, match="actions must be finite"):
        env.reset(seed=0)
        env.step(np.array([np.nan, 0.0]))


def test_friction_map_parameter_sets_the_ground():
    from snakenav.config import FrictionMap

    env = SnakeNavEnv(friction_map=FrictionMap.uniform("isotropic"), time_limit=2.0)
    mu = env.core.model.ground_arrays[2]
    assert mu[0][2] == pytest.approx(mu[0][0])  # isotropic: lateral = forward coefficient
    with pytest.raises(TypeError, match="FrictionMap"):
        SnakeNavEnv(friction_map="isotropic")


def test_observation_in_the_heading_frame_during_steps():
    core = NavigationCore(1, TaskSpec(time_limit=2.0))
    core.reset(targets=np.array([[0.0], [2.0 * L]]))
    head = np.array([[0.0], [0.5 * L]])
    heading = np.array([np.pi / 2])  # pointing +y, target straight ahead
    core._head, core._heading = head, heading  # as a step leaves them
    obs = core._observe(np.arange(1), np.array([[0.0], [0.2]]), np.array([[0.5], [0.25]]))
    assert obs[0, 0] == pytest.approx(2 * 1.5 / 8.0 - 1.0, abs=1e-6)
    assert obs[0, 1] == pytest.approx(0.0, abs=1e-6)
    assert obs[0, 2] == pytest.approx(0.2 / 0.5) and obs[0, 3] == pytest.approx(0.0, abs=1e-7)
    obs = core._observe(np.arange(1), np.array([[-0.1], [0.0]]), np.zeros((2, 1)))
    assert obs[0, 3] == pytest.approx(0.1 / 0.5)  # moving -x while heading +y: to the left
    assert obs[0, 4] == pytest.approx(-1.0) and obs[0, 5] == pytest.approx(-1.0)
