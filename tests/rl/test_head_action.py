"""The learned head raising (``snakenav train --head-action``): the third action reaches the
engine's head-raising input, the observation carries h and the anterior support of the last
period, and a policy trained so raises its own head in ``snakenav reach``."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402
from snakenav.rl.env import SnakeVecEnv  # noqa: E402
from snakenav.rl.navigation import NavigationCore  # noqa: E402
from snakenav.rl.task import HEAD_OBS_LAYOUT, TaskSpec  # noqa: E402

TASK = TaskSpec(time_limit=6.0)


@pytest.mark.parametrize("seed", [0, 3])
def test_the_third_action_reaches_the_engine_and_the_observation_carries_h(seed):
    env = SnakeVecEnv(4, task=TASK, seed=seed, head_action=True)
    assert env.observation_space.shape == (8,) and env.action_space.shape == (3,)
    obs = env.reset()
    assert np.all(obs[:, 6] == -1.0) and np.all(obs[:, 7] == 0.0)  # h = 0, the support not measured yet
    ref = NavigationCore(4, TASK)  # the same episodes, h given to the engine directly
    ref.seed([seed + i for i in range(4)])
    ref.reset()
    np.testing.assert_array_equal(ref.state.x, env.core.state.x)
    rng = np.random.default_rng(seed)
    head_z = []
    for k in range(3):
        a = np.tile(rng.uniform(-1, 1, (1, 3)), (4, 1))  # one gait for all four: they differ in h only
        a[:, 2] = [-1.0, 1.0, 0.0, 0.5]
        obs, _, done, infos = env.step(a)
        h = np.array([0.0, 1.0, 0.5, 0.75])
        ref.step(a[:, :2], head_raise=h)
        np.testing.assert_array_equal(ref.state.x, env.core.state.x)  # bit for bit: the engine got h
        assert not done.any()
        np.testing.assert_allclose(obs[:, 6], 2 * h - 1, atol=1e-7)
        np.testing.assert_allclose(obs[:, 7], np.clip(ref.anterior_support(), 0, 2) - 1, atol=1e-6)
        assert [i["head_raise"] for i in infos] == pytest.approx(h.tolist())
        np.testing.assert_array_equal(obs[:, :6], ref._obs)
        head_z.append(env.core.state.x[2, -1] / env.core.snake.radius)
    # the head raised: with h = 1 it stays above 2 R, higher on average than with h = 0 (the lift wave's crest)
    head_z = np.array(head_z)
    assert head_z[:, 1].min() > 2.0 and head_z[:, 1].mean() > head_z[:, 0].mean() + 0.3


def test_a_policy_trained_with_the_third_action_raises_its_head_in_reach(tmp_path, capsys):
    run = tmp_path / "t"
    assert main(["train", "--algo", "sac", "--head-action", "--total-steps", "48", "--n-envs", "4", "--batch-size",
                 "16", "--learning-starts", "16", "--net-arch", "16", "16", "--time-limit", "4", "--eval-every", "0",
                 "--no-progress", "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["policy", "info", str(run)]) == 0
    info = capsys.readouterr().out
    assert "head_raise" in info and "anterior_support" in info
    out = tmp_path / "r"
    assert main(["reach", "--policy", str(run), "--grid", "2", "--time", "4", "--no-progress", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    h = np.load(out / "reach.npz")["head_raise"]
    ran = np.isfinite(h)
    assert ran.any() and np.all((h[ran] >= 0) & (h[ran] <= 1))
    assert summary["mean_head_raise"] == pytest.approx(float(h[ran].mean()), rel=1e-5)
    assert list(HEAD_OBS_LAYOUT)[-2:] == ["head_raise", "anterior_support"]


@pytest.mark.parametrize("extra, message", [
    (["--head-raising"], "--head-raising is not supported with --head-action"),
    (["--terrains", "anisotropic,isotropic"], "--head-action is not supported with --terrains"),
])
def test_head_action_refuses_what_it_cannot_combine_with(tmp_path, capsys, extra, message):
    try:
        rc = main(["train", "--algo", "sac", "--head-action", *extra, "--total-steps", "8", "--no-progress",
                   "--out", str(tmp_path / "x")])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]
