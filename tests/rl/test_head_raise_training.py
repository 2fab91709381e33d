"""Training with the head-raising reflex in the loop (`snakenav train --head-raising`), starting
from another policy's weights (`--init-policy`), and running such a policy with the reflex
(`snakenav reach --policy head-raising:POLICY`)."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.calibration import load_calibration  # noqa: E402
from snakenav.cli import main  # noqa: E402
from snakenav.control import SWITCH_WARMUP, head_raise_rule  # noqa: E402
from snakenav.rl.env import SnakeVecEnv  # noqa: E402
from snakenav.rl.policies import PolicyError, head_raising_inner, load_trained, shipped_policy_path  # noqa: E402
from snakenav.rl.policy_format import read_policy  # noqa: E402
from snakenav.rl.task import TaskSpec  # noqa: E402
from snakenav.rl.train import TrainConfig, _build, _make_venv  # noqa: E402
from snakenav.run_folders import read_config  # noqa: E402

SMALL = dict(algo="ppo", n_envs=4, n_steps=8, batch_size=16, n_epochs=2, checkpoint_every=32, progress=False)


def _digest(path) -> str:
    return read_policy(path).digest()


@pytest.mark.parametrize("H_r", [None, 100.0])
def test_the_training_env_raises_the_head_by_the_rule_of_the_controller(H_r):
    """Every period the env sets h from the H1 and episode step of the period before, as
    `reach --policy head-raising` does; with H_r = 100 N (always below) the head is up after the
    warm-up and never in it, and the episode step restarts with each episode."""
    cal = load_calibration()
    if H_r is not None:
        cal = dataclasses.replace(cal, H_r=H_r)
    threshold = cal.H_r
    env = SnakeVecEnv(3, task=TaskSpec(time_limit=30.0), calibration=cal, seed=4,
                      lanes=1, head_raising=True)
    assert env.head_raise_threshold == threshold
    env.reset()
    actions = np.array([[-1.0, 0.3], [-1.0, -0.3], [-1.0, 0.0]])  # A = 0: a raised head is not a wave's crest
    seen = []
    for _ in range(SWITCH_WARMUP + 6):
        H1, steps = env.core.H[0].copy(), env.core.steps.copy()
        env.step_async(actions)
        _, _, done, infos = env.step_wait()
        h = np.array([info["head_raise"] for info in infos])
        assert np.array_equal(h, head_raise_rule(H1, steps, threshold))
        seen.append((steps, h))
        if H_r is not None:
            assert np.array_equal(h, (steps >= SWITCH_WARMUP).astype(float))
            up = ~done & (steps >= SWITCH_WARMUP + 1)  # raised for a whole period before this one's end
            assert np.all(env.core.state.x[2, -1][up] > 2 * env.core.snake.radius)
    steps_all = np.concatenate([s for s, _ in seen])
    assert steps_all.max() >= SWITCH_WARMUP  # the warm-up was left
    plain = SnakeVecEnv(1, task=TaskSpec(time_limit=6.0), calibration=cal, seed=0, lanes=1)
    plain.reset()
    plain.step_async(actions[:1])
    assert "head_raise" not in plain.step_wait()[3][0] and plain.head_raise_threshold is None


def test_init_policy_copies_the_weights_and_refuses_another_network(tmp_path):
    config = TrainConfig(total_steps=16, init_policy="anisotropic-ppo", out=str(tmp_path / "a"), **SMALL)
    (tmp_path / "a").mkdir()
    model, _, venv = _build(config, tmp_path / "a")
    source, _ = load_trained(shipped_policy_path("anisotropic-ppo"))
    want = source.policy.state_dict()
    got = model.policy.state_dict()
    assert set(got) == set(want) and all(np.array_equal(got[k].numpy(), want[k].numpy()) for k in want)
    meta = model.snakenav_meta["init_policy"]
    assert meta["weights_sha256_16"] == _digest(shipped_policy_path("anisotropic-ppo")) and meta["task"]["friction"] == "anisotropic"
    fresh, _, _ = _build(dataclasses.replace(config, init_policy=None), tmp_path / "a")
    assert not np.array_equal(fresh.policy.state_dict()["mlp_extractor.policy_net.0.weight"].numpy(),
                              want["mlp_extractor.policy_net.0.weight"].numpy())
    with pytest.raises(PolicyError, match=r"layer 'mlp_extractor.policy_net.0.weight'.*\(64, 6\) there.*\(32, 6\)"):
        _build(dataclasses.replace(config, net_arch=(32,)), tmp_path / "a")
    with pytest.raises(PolicyError, match="no policy 'nonesuch'"):
        _build(dataclasses.replace(config, init_policy="nonesuch"), tmp_path / "a")


def test_fine_tuning_with_head_raising_end_to_end_and_reach_with_the_reflex(tmp_path):
    run = tmp_path / "ft"
    assert main(["train", "--algo", "ppo", "--friction", "anisotropic", "--n-envs", "4", "--n-steps", "8", "--batch-size", "16",
                 "--n-epochs", "1", "--total-steps", "32", "--time-limit", "8", "--head-raising",
                 "--init-policy", "anisotropic-ppo", "--out", str(run), "--no-progress"]) == 0
    meta = load_trained(run / "policy.zip")[1]
    assert meta["head_raising"] == {"kind": "head-raising", "threshold_H_r_N": load_calibration().H_r,
                                    "warmup_periods": SWITCH_WARMUP}
    assert meta["init_policy"]["source"] == "anisotropic-ppo"
    config = TrainConfig.from_dict(json.loads((run / "config.json").read_text())["config"])
    assert config.head_raising and config.init_policy == "anisotropic-ppo"  # a resumed run keeps the reflex
    assert _make_venv(config).head_raising
    # the TensorBoard log records the share of periods with the head raised
    header = (run / "tb" / "progress-000000000.csv").read_text().splitlines()[0]
    assert "rollout/head_raised_fraction" in header.split(",")

    out = tmp_path / "reach"
    assert main(["reach", "--policy", f"head-raising:{run}", "--grid", "2", "--time", "4", "--half-width", "2",
                 "--warmup", "1", "--out", str(out), "--no-progress"]) == 0
    stored = json.loads((out / "config.json").read_text())["config"]
    record = read_config(out)["config"]  # the paths as they open: stored relative to the run folder
    assert stored["switch"]["inner"] == os.path.relpath(run, out)
    assert record["switch"]["kind"] == "head-raising" and record["switch"]["inner"] == str(run)
    assert record["policy_sha256"] == _digest(run / "policy.zip")
    data = np.load(out / "reach.npz")
    got, prev = data["head_raise"][:, 1:], data["H1"][:, :-1]
    valid = np.isfinite(got)
    assert np.array_equal(got[valid], (prev < record["switch"]["threshold_H_r_N"]).astype(float)[valid])


def test_head_raising_policy_names(tmp_path, capsys):
    assert head_raising_inner("head-raising") == "anisotropic"
    assert head_raising_inner("head-raising:runs/x") == "runs/x"
    assert head_raising_inner("anisotropic") is None and head_raising_inner("switch") is None
    with pytest.raises(PolicyError, match="needs a policy after the colon"):
        head_raising_inner("head-raising:")
    with pytest.raises(SystemExit):
        main(["reach", "--policy", "head-raising:nonesuch", "--grid", "2", "--out", str(tmp_path / "r"),
              "--no-progress"])
    assert "no policy 'nonesuch'" in capsys.readouterr().err and not (tmp_path / "r").exists()
