"""The reachability test in memory (snakenav.rl.evaluation.evaluate): the result `snakenav reach`
writes for the same inputs, from a loaded policy and from a Stable-Baselines3 model, and its
refusals of bad targets."""

import math
from dataclasses import replace

import numpy as np
import pytest

import snakenav as sn
from snakenav.rl.evaluation import ReachResult, evaluate, target_grid
from snakenav.rl.policies import SteerController, policy_task
from snakenav.rl.reach import ReachConfig, run_reach
from snakenav.rl.task import TaskSpec
from snakenav.run_folders import read_config

WALL = ("wall_time_s", "chunks_wall_s")  # compute times: the only numbers that differ between two runs


def assert_same_result(got: ReachResult, want: ReachResult, skip=WALL) -> None:
    assert np.array_equal(got.targets, want.targets)
    assert sorted(got.arrays) == sorted(want.arrays)
    for k, a in got.arrays.items():
        b = want.arrays[k]
        assert a.dtype == b.dtype and a.shape == b.shape, k
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert got.rows == want.rows
    assert {k: v for k, v in got.summary.items() if k not in skip} == \
        {k: v for k, v in want.summary.items() if k not in skip}
    assert list(got.summary) == list(want.summary)  # the same keys in the same order


def test_evaluate_in_memory_equals_the_reach_run_folder_read_back(tmp_path):
    """evaluate of a policy over an N x N grid gives what `snakenav reach --grid N` writes, read back
    with ReachResult.load: every array, row and summary number but the compute times."""
    pytest.importorskip("torch")
    from snakenav.rl.policies import load_controller

    config = ReachConfig(policy="isotropic-ppo", grid=2, time=3.0, chunk=3, out=str(tmp_path / "r"), progress=False)
    folder = run_reach(config)
    on_disk = ReachResult.load(folder)
    controller = load_controller("isotropic-ppo")  # its own mode: sampled actions, seeded by each target's index
    task = task_of(folder)
    in_memory = evaluate(controller, task, 2, batch=3)
    assert in_memory.summary["actions"] == "sampled" and in_memory.summary["n_targets"] == 4
    assert_same_result(in_memory, on_disk)
    assert math.isclose(in_memory.summary["wall_time_s"], sum(in_memory.summary["chunks_wall_s"]))

    # the same targets as an array (no grid recorded), with the time limit given here
    other = evaluate(load_controller("isotropic-ppo"), replace(task, time_limit=40.0),
                     target_grid(2, square=task.target_square(0.8)), time_limit=3.0, batch=3)
    assert other.summary["grid"] is None and other.summary["time_limit"] == 3.0
    assert_same_result(other, on_disk, skip=WALL + ("grid",))


def task_of(folder) -> TaskSpec:
    """The task a reach run folder recorded (the policy's own, with the command's time limit)."""
    return policy_task({"task": read_config(folder)["config"]["task"]})


def test_evaluate_takes_a_stable_baselines3_model_as_training_holds_it():
    """A PPO model (predict and policy, as SB3 hands it to a training callback) is evaluated on the task
    it trains on: the mean action by default, actions sampled from its Gaussian with deterministic=False."""
    PPO = pytest.importorskip("stable_baselines3").PPO
    from snakenav.rl.env import SnakeVecEnv

    task = TaskSpec(time_limit=2.0)
    venv = SnakeVecEnv(2, task=task, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, seed=0)
    targets = np.array([[1.2, 1.0], [0.0, 0.4]])
    mean = evaluate(model, task, targets)
    assert mean.summary["policy"] == "PPO" and mean.summary["actions"] == "mean"
    assert mean.arrays["actions"].shape == (2, 2, 2) and np.isfinite(mean.arrays["actions"]).all()
    assert np.array_equal(mean.arrays["actions"], evaluate(model, task, targets).arrays["actions"])
    sampled = evaluate(model, task, targets, deterministic=False, seed=1)
    assert sampled.summary["actions"] == "sampled"
    assert not np.array_equal(sampled.arrays["actions"], mean.arrays["actions"])
    assert sn.evaluate is evaluate and sn.ReachResult is ReachResult


@pytest.mark.parametrize("targets, message", [
    (np.zeros((2, 0)), r"targets holds no target \(shape \(2, 0\)\)"),
    (np.array([[0.5, np.nan], [0.0, 0.1]]), r"target 1 is not finite: \(nan, 0.1\) m"),
    (np.array([[0.5, 0.6], [np.inf, 0.1]]), r"target 0 is not finite: \(0.5, inf\) m"),
    (np.zeros((3, 2)), r"shape \(2, M\).*got shape \(3, 2\)"),
    (0, r"a grid needs N >= 1 targets per side, got 0"),
    ("far", r"an int N \(an N x N grid\) or an array \(2, M\).*got str"),
])
def test_evaluate_refuses_bad_targets_in_one_line(targets, message):
    with pytest.raises(ValueError, match=message):
        evaluate(SteerController(), TaskSpec(time_limit=2.0), targets)


def test_evaluate_refuses_a_bad_batch_or_controller():
    with pytest.raises(ValueError, match=r"batch must be an int >= 1, got 0"):
        evaluate(SteerController(), TaskSpec(), 2, batch=0)
    with pytest.raises(TypeError, match=r"controller must be .* got str"):
        evaluate("anisotropic", TaskSpec(), 2)
    with pytest.raises(ValueError, match=r"outside the court"):
        evaluate(SteerController(), TaskSpec(time_limit=2.0), np.array([[9.0], [0.0]]))
