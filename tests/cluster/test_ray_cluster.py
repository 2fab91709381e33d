"""``snakenav sweep --ray`` and ``snakenav train --ray --workers 2`` on a two-node Ray cluster
(``ray.cluster_utils.Cluster``, one CPU per node, both on this machine): the sweep's files are the
local sweep's; two PPO iterations with two rollout actors (one per node) train the very weights
a local run trains, and a run resumed on the cluster continues as the same run resumed here."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402
from snakenav.rl.task import TaskSpec  # noqa: E402
from snakenav.rl.train import TrainConfig, resume_train, run_train  # noqa: E402

SWEEP = ["sweep", "--frictions", "isotropic", "--phases", "5", "--time", "2", "--window", "1", "--no-progress"]
# 4 snakes x 8 steps per rollout: 32 steps per PPO iteration
SMALL = dict(algo="ppo", n_envs=4, n_steps=8, batch_size=16, n_epochs=2, checkpoint_every=32, progress=False,
             task=TaskSpec(time_limit=8.0))


@pytest.fixture(scope="module")
def two_nodes():
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    ray.init(address=cluster.address, log_to_driver=False)
    assert len([n for n in ray.nodes() if n["Alive"]]) == 2
    yield cluster
    ray.shutdown()
    cluster.shutdown()


def _params(folder):
    from snakenav.rl.policies import load_trained

    model, _ = load_trained(folder / "policy.zip")
    return model.num_timesteps, {k: v.clone() for k, v in model.policy.state_dict().items()}


def _same_params(a, b) -> bool:
    return a[0] == b[0] and a[1].keys() == b[1].keys() and all(bool((a[1][k] == b[1][k]).all()) for k in a[1])


@pytest.mark.slow
def test_sweep_on_two_nodes_equals_the_local_sweep(two_nodes, tmp_path):
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main([*SWEEP, "--out", str(local)]) == 0
    assert main([*SWEEP, "--ray", "auto", "--out", str(remote)]) == 0  # one ground in two parts, one per node
    assert (remote / "sweep.csv").read_bytes() == (local / "sweep.csv").read_bytes()
    with np.load(local / "tracks.npz") as a, np.load(remote / "tracks.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k
    assert (remote / "pieces" / "isotropic.npz").is_file()


@pytest.mark.slow
def test_ppo_with_two_rollout_actors_trains_the_local_weights_and_resumes(two_nodes, tmp_path):
    local, remote, moved = tmp_path / "local", tmp_path / "ray", tmp_path / "moved"
    run_train(TrainConfig(total_steps=32, out=str(local), **SMALL))
    train = ["train", "--algo", "ppo", "--n-envs", "4", "--n-steps", "8", "--batch-size", "16", "--n-epochs", "2", "--checkpoint-every",
             "32", "--time-limit", "8", "--no-progress", "--ray", "auto", "--workers", "2"]
    assert main([*train, "--total-steps", "32", "--out", str(remote)]) == 0
    first = _params(local)
    assert first[0] == 32 and _same_params(_params(remote), first)  # one PPO iteration, the same weights
    shutil.copytree(remote, moved)  # the cluster's run as it stands, to resume here
    # the second iteration after a resume (a resume starts new episodes): on the cluster, and
    # here from the copy of the run the cluster started, from its checkpoint at 32
    assert main([*train, "--resume", str(remote), "--total-steps", "64"]) == 0
    resume_train(moved, total_steps=64, progress=False)
    second = _params(moved)
    assert second[0] == 64 and _same_params(_params(remote), second)
    assert not _same_params(second, first)  # the comparison can tell two trainings apart
    assert sorted(p.name for p in (remote / "checkpoints").glob("step-*")) == \
        ["step-000000000", "step-000000032", "step-000000064"]


def test_bad_worker_counts_are_usage_errors(tmp_path, capsys):
    for argv, says in ((["--workers", "0", "--ray"], "workers must be an integer >= 1"),
                       (["--workers", "2"], "--workers 2 needs --ray ADDRESS"),
                       (["--workers", "5", "--n-envs", "4", "--batch-size", "16", "--ray"], "workers 5 exceeds n_envs 4")):
        with pytest.raises(SystemExit) as exc:
            main(["train", *argv, "--out", str(tmp_path / "never")])
        assert exc.value.code == 2 and says in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
