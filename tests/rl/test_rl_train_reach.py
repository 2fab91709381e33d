"""`snakenav train` (PPO smoke run, kill and resume, corrupt checkpoints) and `snakenav reach`."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402
from snakenav.rl.checkpoint_files import checkpoint_policy  # noqa: E402
from snakenav.rl.evaluation import target_grid  # noqa: E402
from snakenav.rl.policies import PolicyError, SteerController, load_controller, load_trained  # noqa: E402
from snakenav.rl.reach import ReachConfig, run_reach  # noqa: E402
from snakenav.rl.train import CheckpointError, TrainConfig, latest_checkpoint, resume_train, run_train  # noqa: E402
from snakenav.run_folders import RunFolderExists  # noqa: E402

SMALL = dict(algo="ppo", n_envs=4, n_steps=8, batch_size=16, n_epochs=2, checkpoint_every=32, progress=False)


def _params(pf):
    """The weights of a PolicyFile (a policy or a checkpoint's)."""
    return dict(pf.tensors)


def _steps(path):
    return load_trained(path)[0].num_timesteps


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A PPO run of a few hundred steps."""
    from snakenav.rl.task import TaskSpec

    out = tmp_path_factory.mktemp("train") / "run"
    run_train(TrainConfig(total_steps=256, out=str(out), task=TaskSpec(time_limit=8.0), **SMALL))
    return out


@pytest.mark.slow
def test_ppo_smoke_run_writes_a_complete_run_folder(smoke_run):
    assert (smoke_run / "policy.zip").is_file() and (smoke_run / "config.json").is_file()
    steps = sorted(p.name for p in (smoke_run / "checkpoints").glob("step-*"))
    assert steps[0] == "step-000000000" and steps[-1] == "step-000000256" and len(steps) >= 5
    ckpt = latest_checkpoint(smoke_run)
    assert {p.name for p in ckpt.iterdir()} == {"policy.safetensors", "optimizer.pt", "vecnormalize.npz", "rng.json",
                                                "state.json", "checkpoint.json"}
    assert list((smoke_run / "tb").glob("events.out.tfevents.*"))
    assert (smoke_run / "tb" / "progress-000000000.csv").is_file()
    model, meta = load_trained(smoke_run / "policy.zip")
    assert model.num_timesteps == 256
    assert meta["obs_layout"][0] == "distance"
    # the final policy is the last checkpoint's network
    assert all(np.array_equal(model.file.tensors[k], v) for k, v in checkpoint_policy(ckpt).tensors.items())


def test_existing_run_folder_is_not_overwritten(smoke_run):
    with pytest.raises(RunFolderExists, match="--overwrite"):
        run_train(TrainConfig(total_steps=8, out=str(smoke_run), **SMALL))


@pytest.mark.slow
def test_kill_and_resume_continues_step_counter_and_model(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "snakenav.cli", "train", "--algo", "ppo", "--n-envs", "4", "--n-steps", "8", "--batch-size", "16",
           "--n-epochs", "2", "--checkpoint-every", "20", "--total-steps", "100000", "--time-limit", "8",
           "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.time() + 600
        while time.time() < deadline and not (out / "checkpoints" / "step-000000064" / "checkpoint.json").is_file():
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    ckpt = latest_checkpoint(out)
    saved = int(json.loads((ckpt / "checkpoint.json").read_text())["num_timesteps"])
    assert saved >= 64
    before = _params(checkpoint_policy(ckpt))
    # resuming to the checkpoint's own count trains nothing: the model must be the checkpoint's
    resume_train(out, total_steps=saved, progress=False)
    same = _params(load_trained(out / "policy.zip")[0].file)
    assert all(np.array_equal(before[k], same[k]) for k in before)
    # resuming further continues the counter from the checkpoint
    resume_train(out, total_steps=saved + 32, progress=False)
    assert _steps(out / "policy.zip") == saved + 32
    assert latest_checkpoint(out).name == f"step-{saved + 32:09d}"
    segments = [json.loads(x) for x in (out / "wall_time.jsonl").read_text().splitlines()]
    assert segments[-1]["steps_done"] == saved + 32 and segments[-1]["segment_steps"] == 32


def test_corrupt_checkpoints_fall_back_to_an_intact_one_and_foreign_folders_are_refused(smoke_run, tmp_path, capsys):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(smoke_run, run)
    newest, previous = sorted((run / "checkpoints").glob("step-*"), reverse=True)[:2]
    steps = int(json.loads((previous / "checkpoint.json").read_text())["num_timesteps"])
    (newest / "policy.safetensors").write_bytes(b"not safetensors")
    (run / "policy.zip").unlink()
    # the damaged newest checkpoint is skipped with a warning; training goes on from the previous one
    resume_train(run, total_steps=steps + 32, progress=False)
    assert "corrupt: policy.safetensors" in capsys.readouterr().err
    assert _steps(run / "policy.zip") == steps + 32
    for ckpt in (run / "checkpoints").glob("step-*"):
        (ckpt / "checkpoint.json").write_text("{")
    with pytest.raises(CheckpointError, match="no intact checkpoint"):
        resume_train(run, total_steps=steps + 64, progress=False)
    assert "corrupt: checkpoint.json" in capsys.readouterr().err
    with pytest.raises(CheckpointError, match="not a training run folder"):
        resume_train(tmp_path / "nothing", progress=False)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--resume", str(tmp_path / "nothing")])
    assert exc.value.code == 2


@pytest.mark.parametrize("argv, said", [
    (["--algo", "tqc"], "--algo tqc differs from the run's ppo"),
    (["--torch-threads", "2"], "--torch-threads 2 differs from the run's 1"),
    (["--friction", "isotropic"], "--friction isotropic differs from the run's anisotropic"),
    (["--seed", "3"], "--seed 3 differs from the run's 0"),
    (["--tail", "1", "1"], "--tail 1.0 1.0 differs from the run's 0.0 0.0"),
    (["--out", "elsewhere"], "--out elsewhere differs from the run's"),
])
def test_resume_refuses_an_option_that_differs_from_the_run(smoke_run, capsys, argv, said):
    """--resume goes on with the run's own options: one given with another value is one error line
    (it used to be ignored without a word); the run's own values may be given again."""
    with pytest.raises(SystemExit) as exc:
        main(["train", "--resume", str(smoke_run), "--total-steps", "512", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1, err
    assert said in err[0] and "--resume changes only --total-steps, --eval-every, --terrains" in err[0], err
    # the command that started the run, given again with --resume, passes that check (and meets the next one)
    with pytest.raises(SystemExit):
        main(["train", "--resume", str(smoke_run), "--algo", "ppo", "--n-envs", "4", "--n-steps", "8", "--batch-size", "16",
              "--n-epochs", "2", "--seed", "0",
              "--out", str(smoke_run), "--total-steps", "128", "--no-progress"])
    assert "already trained 256 steps" in capsys.readouterr().err


def test_resume_to_fewer_steps_than_trained_is_refused(smoke_run, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--resume", str(smoke_run), "--total-steps", "128", "--no-progress"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "already trained 256 steps" in err and "--total-steps above 256" in err


def test_policy_for_another_observation_layout_is_refused(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    other = PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=8, batch_size=8, device="cpu")
    other.save(tmp_path / "pendulum.zip")
    # an SB3 zip is refused before anything in it is read, naming the import command
    with pytest.raises(PolicyError, match=r"Stable-Baselines3 zip.*snakenav policy import .*--trust"):
        load_controller(str(tmp_path / "pendulum.zip"))
    assert main(["policy", "import", str(tmp_path / "pendulum.zip"), "--trust", "--out",
                 str(tmp_path / "pendulum-policy.zip")]) == 0
    with pytest.raises(PolicyError, match=r"observations of shape \(3,\)"):
        load_controller(str(tmp_path / "pendulum-policy.zip"))
    (tmp_path / "broken.zip").write_bytes(b"PK\x03\x04 garbage")
    with pytest.raises(PolicyError):
        load_controller(str(tmp_path / "broken.zip"))
    with pytest.raises(PolicyError, match="no policy 'nonesuch'"):
        load_controller("nonesuch")


def test_reach_3x3_end_to_end_and_resume(smoke_run, tmp_path):
    out = tmp_path / "reach"
    assert main(["reach", "--policy", str(smoke_run), "--grid", "3", "--time", "6", "--out", str(out),
                 "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_targets"] == 9 and summary["grid"] == 3 and summary["time_limit"] == 6.0
    assert 0.0 <= summary["success_rate"] <= 1.0
    rows = (out / "targets.csv").read_text().splitlines()
    assert len(rows) == 10 and rows[0].startswith("index,x,y")
    for name in ("heatmap.png", "actions.png", "trajectories.png", "reach.npz"):
        assert (out / name).stat().st_size > 0
    # the same command again resumes from the saved chunk: same results, nothing rerun
    first = (out / "targets.csv").read_text()
    assert main(["reach", "--policy", str(smoke_run), "--grid", "3", "--time", "6", "--out", str(out),
                 "--no-progress"]) == 0
    assert json.loads((out / "summary.json").read_text())["resumed"] is True
    assert (out / "targets.csv").read_text() == first
    # other options into the same folder are refused
    with pytest.raises(SystemExit):
        main(["reach", "--policy", "steer", "--grid", "3", "--time", "6", "--out", str(out), "--no-progress"])


class _SensingSteer(SteerController):
    """A controller whose actions depend on the sensed H1, H2 (observation entries 4, 5); it has
    no ``name``, so reach names it by its class."""

    def __init__(self):
        super().__init__()
        del self.name

    def act(self, obs):
        a = super().act(obs)
        a[:, 0] = np.clip(0.6 + 0.5 * (obs[:, 4] - obs[:, 5]), -1.0, 1.0)
        return a


@pytest.mark.slow
def test_reach_chunks_and_early_exits_agree_with_one_batch(tmp_path):
    """Chunking the targets and dropping finished snakes from the batch do not change results,
    bit for bit, even for a controller that reads the sensors: each target's sensor noise is
    seeded by its global index, and every snake runs in a full SIMD block of fixed width."""
    runs = {}
    for chunk in (25, 4):
        folder = run_reach(ReachConfig(policy="x", grid=5, time=8.0, success_radius=1.0, chunk=chunk, out=str(tmp_path / f"c{chunk}"),
                                       progress=False), controller=_SensingSteer())
        runs[chunk] = np.load(folder / "reach.npz")
    ref = runs[25]
    assert ref["success"].any() and not ref["success"].all()  # some snakes leave the batch early
    assert np.isfinite(ref["time"]).all() and ref["time"].min() < 8.0
    for chunk in (4,):
        assert np.array_equal(runs[chunk]["final_distance"], ref["final_distance"])
        assert np.array_equal(runs[chunk]["success"], ref["success"])
    summary = json.loads((tmp_path / "c25" / "summary.json").read_text())
    assert summary["policy"].endswith("_SensingSteer")
    assert target_grid(2, 1.0).shape == (2, 4)


def test_ship_writes_policy_and_model_card(smoke_run, tmp_path):
    from snakenav.rl.ship import ship

    out = tmp_path / "reach"
    run_reach(ReachConfig(policy=str(smoke_run), grid=2, time=3.0, out=str(out), progress=False))
    path = ship(smoke_run, "tiny", [out], dest=tmp_path / "policies")
    card = (tmp_path / "policies" / "tiny.md").read_text()
    assert path.is_file() and "steps trained: **256**" in card and "| reach | anisotropic | mean | 2 x 2 | 3 s |" in card
    ctl = load_controller(str(path))
    assert ctl.act(np.zeros((3, 6), np.float32)).shape == (3, 2)


def test_a_model_card_reads_the_total_the_training_command_asked_for():
    from snakenav.rl.ship import _total_steps_asked

    assert _total_steps_asked(["train", "--total-steps", "100000", "--seed", "0"]) == 100_000
    assert _total_steps_asked(["train", "--total-steps=5000"]) == 5000
    assert _total_steps_asked(["train", "--seed", "0"]) is None


def test_a_model_card_names_the_terrain_a_reach_ran_on(tmp_path):
    from snakenav.rl.ship import _reach_ground

    (tmp_path / "config.json").write_text(json.dumps({"command": "reach", "config": {"terrain": "/t/asphalt-seed1.npz"}}))
    assert _reach_ground(tmp_path, {"friction": "anisotropic"}) == "asphalt-seed1.npz (anisotropic)"
    (tmp_path / "config.json").write_text(json.dumps({"command": "reach", "config": {"terrain": None}}))
    assert _reach_ground(tmp_path, {"friction": "court-II"}) == "court-II"


def test_reach_with_sampled_actions_is_seeded(smoke_run, tmp_path):
    res = []
    for name in ("a", "b"):
        folder = run_reach(ReachConfig(policy=str(smoke_run), grid=2, time=3.0, actions="sampled", seed=5,
                                       out=str(tmp_path / name), progress=False))
        res.append(np.load(folder / "reach.npz")["actions"])
        assert json.loads((folder / "summary.json").read_text())["actions"] == "sampled"
    assert np.array_equal(res[0], res[1])
    mean = run_reach(ReachConfig(policy=str(smoke_run), grid=2, time=3.0, out=str(tmp_path / "m"), progress=False))
    assert not np.array_equal(np.load(mean / "reach.npz")["actions"], res[0])


def test_shipped_action_mode_is_the_reach_default(smoke_run, tmp_path):
    from snakenav.rl.ship import ship

    path = ship(smoke_run, "noisy", [], dest=tmp_path / "policies", actions="sampled")
    assert "actions by default: **sampled**" in (tmp_path / "policies" / "noisy.md").read_text()
    assert load_controller(str(path)).actions == "sampled"
    assert load_controller(str(path), actions="mean").actions == "mean"
    assert load_controller(str(smoke_run)).actions == "mean"  # no record: the mean
    auto = run_reach(ReachConfig(policy=str(path), grid=2, time=2.0, out=str(tmp_path / "auto"), progress=False))
    assert json.loads((auto / "summary.json").read_text())["actions"] == "sampled"
    mean = run_reach(ReachConfig(policy=str(path), grid=2, time=2.0, actions="mean", out=str(tmp_path / "mean"),
                                 progress=False))
    assert json.loads((mean / "summary.json").read_text())["actions"] == "mean"
    with pytest.raises(ValueError, match="'noisy'"):
        ReachConfig(actions="noisy")
    with pytest.raises(ValueError, match="'random'"):
        load_controller(str(path), actions="random")


def test_segment_totals_skip_a_line_cut_by_a_kill(smoke_run, tmp_path):
    import shutil

    from snakenav.rl.train import segment_totals

    run = tmp_path / "cut"
    shutil.copytree(smoke_run, run)
    whole = segment_totals(run)
    with (run / "wall_time.jsonl").open("a") as fh:
        fh.write('{"segment_start": 256, "steps_do')  # a kill while the line was appended
    assert segment_totals(run) == whole and whole[0] == 256


def test_a_reach_run_folder_reads_back_as_a_result_object(smoke_run, tmp_path):
    from snakenav.rl.evaluation import ReachResult
    from snakenav.run_folders import InputError

    folder = run_reach(ReachConfig(policy="steer", grid=2, time=3.0, out=str(tmp_path / "r"), progress=False))
    res = ReachResult.load(folder)
    summary = json.loads((folder / "summary.json").read_text())
    assert res.summary == summary and res.success_rate == summary["success_rate"]
    assert res.targets.shape == (2, 4) and len(res.rows) == 4
    assert np.array_equal(res.arrays["success"], np.array([r["success"] for r in res.rows]))
    with pytest.raises(InputError, match="not a finished `snakenav reach` run folder"):
        ReachResult.load(tmp_path / "nothing")


def test_a_shipped_model_card_carries_no_date(smoke_run, tmp_path):
    import re

    from snakenav.rl.ship import ship

    ship(smoke_run, "dated", [], dest=tmp_path / "policies")
    card = (tmp_path / "policies" / "dated.md").read_text()
    assert "at commit" in card and not re.search(r"20[0-9]{2}-[0-9]{2}-[0-9]{2}", card)
