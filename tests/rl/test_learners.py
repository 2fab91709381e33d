"""`snakenav train --algo ppo|sac|tqc`: each learner end to end at tiny size, bit-for-bit resume
(replay buffer included), evaluation while training (eval.csv, best/, --stop-at-plateau), the
squashed-Gaussian policy format, and the one-line refusals of bad learner options."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from safetensors.numpy import load_file  # noqa: E402

from snakenav.cli import main  # noqa: E402
from snakenav.rl.checkpoint_files import read_checkpoint_files  # noqa: E402
from snakenav.rl.policies import load_controller, load_trained, resolve_policy_path  # noqa: E402
from snakenav.rl.task import TaskSpec  # noqa: E402
from snakenav.rl.train import TrainConfig, resume_train, run_train  # noqa: E402
from snakenav.rl.train_monitor import eval_rows  # noqa: E402


def config(algo: str, out, total: int, seed: int = 0, **kw) -> TrainConfig:
    small = dict(n_envs=4, batch_size=16, checkpoint_every=32, eval_every=32, eval_grid=2, progress=False,
                 task=TaskSpec(time_limit=8.0), total_steps=total, out=str(out), seed=seed)
    if algo == "ppo":
        small.update(n_steps=8, n_epochs=1)
    else:
        small.update(learning_starts=16, net_arch=(16, 16), buffer_size=1000)
    small.update(kw)
    return TrainConfig(algo=algo, **small)


def _tensors(ckpt, name):
    return load_file(str(ckpt / name))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Per learner: a run of 96 steps straight, and one stopped at 32 and resumed to 96."""
    root = tmp_path_factory.mktemp("learners")
    out = {}
    for algo in ("ppo", "sac", "tqc"):
        straight, resumed = root / f"{algo}-straight", root / f"{algo}-resumed"
        run_train(config(algo, straight, 96))
        run_train(config(algo, resumed, 32))
        resume_train(resumed, total_steps=96, progress=False)
        out[algo] = (straight, resumed)
    return out


@pytest.mark.parametrize("algo", ["ppo", "sac", "tqc"])
def test_each_learner_resumes_bit_for_bit_replay_buffer_included(runs, algo):
    straight, resumed = runs[algo]
    a, b = straight / "checkpoints" / "step-000000096", resumed / "checkpoints" / "step-000000096"
    names = ["policy.safetensors"] + (["critic.safetensors"] if algo != "ppo" else [])
    for name in names:
        ta, tb = _tensors(a, name), _tensors(b, name)
        assert set(ta) == set(tb)
        assert all(np.array_equal(ta[k], tb[k]) for k in ta), name
    sa, sb = read_checkpoint_files(a, algo == "ppo"), read_checkpoint_files(b, algo == "ppo")
    assert sa["algorithm"] == algo and sa["state"]["n_updates"] == sb["state"]["n_updates"] > 0
    if algo != "ppo":
        assert sa["replay"]["observations"].shape[0] == 96 // 4
        assert all(np.array_equal(sa["replay"][k], sb["replay"][k]) for k in sa["replay"])
    # the final policies too; and the held-out evaluations agree row for row
    pa, pb = load_trained(straight / "policy.zip")[0], load_trained(resumed / "policy.zip")[0]
    assert all(np.array_equal(pa.file.tensors[k], pb.file.tensors[k]) for k in pa.file.tensors)
    keys = ("step", "success_rate", "n_success", "n_failed")
    assert [[r[k] for k in keys] for r in eval_rows(straight)] == [[r[k] for k in keys] for r in eval_rows(resumed)]


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_another_seed_trains_other_weights(runs, tmp_path, algo):
    """The bit-for-bit agreement above is not that of a run that ignores its inputs."""
    other = tmp_path / "other"
    run_train(config(algo, other, 32, seed=5))
    base = _tensors(runs[algo][1] / "checkpoints" / "step-000000032", "policy.safetensors")
    new = _tensors(other / "checkpoints" / "step-000000032", "policy.safetensors")
    assert any(not np.array_equal(base[k], new[k]) for k in base)


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_off_policy_checkpoints_keep_the_replay_buffer_in_the_newest_only(runs, algo):
    straight = runs[algo][0]
    kept = sorted(p.parent.name for p in (straight / "checkpoints").glob("step-*/replay.npz"))
    assert kept == ["step-000000064", "step-000000096"]
    assert {p.name for p in (straight / "checkpoints" / "step-000000096").iterdir()} == {
        "policy.safetensors", "critic.safetensors", "replay.npz", "optimizer.pt", "rng.json", "state.json",
        "checkpoint.json"}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_best_is_the_best_evaluation_and_reach_takes_it(runs, algo):
    straight = runs[algo][0]
    rows = eval_rows(straight)
    assert [r["step"] for r in rows] == [32, 64, 96]
    best = json.loads((straight / "best" / "eval.json").read_text())
    top = max(r["success_rate"] for r in rows)
    newest_top = [r for r in rows if r["success_rate"] == top][-1]  # of equal evaluations, the newest
    assert best["step"] == newest_top["step"] and best["success_rate"] == top
    assert sum(r["best"] for r in rows) >= 1 and rows[0]["best"] == 1
    # the best policy is the network of the checkpoint taken right after that evaluation
    ckpt = _tensors(straight / "checkpoints" / f"step-{best['step']:09d}", "policy.safetensors")
    pol = load_trained(straight / "best" / "policy.zip")[0].file.tensors
    assert all(np.array_equal(ckpt[k], pol[k]) for k in pol)
    assert resolve_policy_path(str(straight)) == straight / "best" / "policy.zip"


def test_stop_at_plateau_ends_the_run(tmp_path, capsys):
    out = tmp_path / "plateau"
    # success stays 0 at this size: the first evaluation is the best, the next K beat nothing
    run_train(config("sac", out, 100_000, eval_every=16, checkpoint_every=1000, stop_at_plateau=2))
    rows = eval_rows(out)
    assert [r["step"] for r in rows] == [16, 32, 48]
    assert "--stop-at-plateau 2" in capsys.readouterr().err
    assert load_trained(out / "policy.zip")[0].num_timesteps < 100


def test_squashed_policy_acts_as_the_sac_actor(runs):
    """The policy file of a SAC run acts as SB3's own actor: mean action tanh(mu), bit for bit."""
    import torch

    from snakenav.control import Sensed

    policy, meta = load_trained(runs["sac"][0] / "policy.zip")
    assert policy.squashed and policy.card["architecture"]["kind"] == "squashed-gaussian-actor-mlp"
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (20, 6)).astype(np.float32)
    with torch.no_grad():
        mu, _, _ = policy.policy.get_action_dist_params(torch.as_tensor(obs))
    mean, _ = policy.predict(obs, deterministic=True)
    assert np.allclose(mean, np.tanh(mu.numpy()), atol=1e-6)
    ctrl = load_controller(str(runs["sac"][0] / "policy.zip"))
    ctrl.start(20)
    dec = ctrl.decide(Sensed(obs=obs, H=np.zeros((2, 20)), time=np.zeros(20), step=np.zeros(20, np.int64),
                             keys=np.arange(20)))
    assert np.allclose(dec.actions, np.tanh(mu.numpy()), atol=1e-6)
    assert np.all(np.abs(dec.actions) < 1.0)


@pytest.mark.parametrize("argv, match", [
    (["--algo", "ddpg"], "algo"),
    (["--algo", "sac", "--n-epochs", "3"], "--n-epochs is a PPO option"),
    (["--algo", "sac", "--n-quantiles", "10"], "--n-quantiles is a TQC option"),
    (["--algo", "ppo", "--buffer-size", "1000"], "--buffer-size is a SAC/TQC option"),
    (["--algo", "tqc", "--top-quantiles-to-drop", "30"], "top_quantiles_to_drop"),
    (["--algo", "sac", "--stop-at-plateau", "2", "--eval-every", "0"], "--stop-at-plateau needs evaluations"),
])
def test_bad_learner_options_get_one_line(tmp_path, capsys, argv, match):
    try:
        rc = main(["train", *argv, "--total-steps", "8", "--no-progress", "--out", str(tmp_path / "x")])
    except SystemExit as exc:  # argparse refuses a choice outside the list itself
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[-1], err
    assert not (tmp_path / "x").exists()


def test_ship_takes_best_unless_told_final(runs, tmp_path):
    from snakenav.rl.ship import ship

    run = runs["sac"][0]
    best = ship(run, "best", dest=tmp_path)
    final = ship(run, "final", dest=tmp_path, final=True)
    assert best.read_bytes() == (run / "best" / "policy.zip").read_bytes()
    assert final.read_bytes() == (run / "policy.zip").read_bytes()
    card = (tmp_path / "best.md").read_text()
    assert "SAC (Stable-Baselines3)" in card and "the best of the run's 3 evaluations" in card
    assert "| gradient_steps |" in card and "| n_epochs |" not in card
    assert "the run's last" in (tmp_path / "final.md").read_text()


def test_a_run_records_its_engine_precision(runs, monkeypatch, tmp_path):
    from snakenav.run_folders import write_config

    assert json.loads((runs["ppo"][0] / "config.json").read_text())["engine_precision"] == "float64"
    monkeypatch.setenv("SNAKENAV_PRECISION", "float32")
    write_config(tmp_path, "train", {})
    assert json.loads((tmp_path / "config.json").read_text())["engine_precision"] == "float32"


def test_a_run_recorded_with_the_removed_her_option_resumes_only_without_it(runs):
    """Runs recorded while --her existed carry ``"her": false`` and resume; one trained with it is
    refused in one line naming the option (its replay buffer holds relabelled transitions)."""
    data = json.loads((runs["sac"][0] / "config.json").read_text())
    assert TrainConfig.from_dict({**data["config"], "her": False}) == TrainConfig.from_dict(data["config"])
    with pytest.raises(ValueError, match="--her"):
        TrainConfig.from_dict({**data["config"], "her": True})


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_on_success_retarget_goes_on_toward_a_new_target(seed):
    """--on-success retarget: a slot that reaches its target is not done; it gets a new target
    (its zone bonuses re-armed), counts the target, and its episode ends at the time limit only."""
    from snakenav.rl.env import SnakeVecEnv

    task = TaskSpec(time_limit=4.0, on_success="retarget")
    env = SnakeVecEnv(3, task=task, seed=seed)
    env.reset()
    core = env.core
    core.target[:, 1] = core.head[:, 1] + [0.05 * core.L, 0.0]  # slot 1 arrives on the next step
    core.dist[1] = np.hypot(*(core.target[:, 1] - core.head[:, 1]))
    old = core.target[:, 1].copy()
    obs, reward, done, infos = env.step(np.zeros((3, 2)))
    assert infos[1]["success"] and not done[1] and infos[1]["targets_reached"] == 1
    assert not np.allclose(core.target[:, 1], old)
    assert np.hypot(*(core.target[:, 1] - core.head[:, 1])) >= task.success_radius * core.L
    assert obs[1, 0] == pytest.approx(2.0 * core.dist[1] / (task.distance_max * core.L) - 1.0, abs=1e-6)
    assert not core.zones[:, 1].all()  # the innermost zone re-armed for the new target
    for _ in range(3):
        obs, reward, done, infos = env.step(np.zeros((3, 2)))
    assert done.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert infos[1]["episode"]["success"] and infos[1]["episode"]["targets_reached"] >= 1
    # with the paper's rule the same arrival ends the episode
    env = SnakeVecEnv(3, task=TaskSpec(time_limit=4.0), seed=seed)
    env.reset()
    env.core.target[:, 1] = env.core.head[:, 1] + [0.05 * env.core.L, 0.0]
    env.core.dist[1] = np.hypot(*(env.core.target[:, 1] - env.core.head[:, 1]))
    _, _, done, infos = env.step(np.zeros((3, 2)))
    assert done[1] and not infos[1]["TimeLimit.truncated"]
