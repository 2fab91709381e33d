"""`snakenav train --policy-ema RATE` (snakenav.rl.averaging): the run's policy is the moving
average of the actor's weights, the training itself is the same as without it, the average
resumes bit for bit, and each evaluation scores the live actor beside it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from safetensors.numpy import load_file  # noqa: E402

from snakenav.rl import averaging  # noqa: E402
from snakenav.rl.checkpoint_files import read_checkpoint_files  # noqa: E402
from snakenav.rl.policies import load_trained  # noqa: E402
from snakenav.rl.task import TaskSpec  # noqa: E402
from snakenav.rl.train import TrainConfig, resume_train, run_train  # noqa: E402
from snakenav.rl.train_monitor import eval_rows  # noqa: E402


def _config(out, total, ema):
    return TrainConfig(algo="sac", policy_ema=ema, n_envs=4, batch_size=16, learning_starts=16, net_arch=(16, 16),
                       buffer_size=1000, checkpoint_every=32, eval_every=48, eval_grid=2, progress=False,
                       task=TaskSpec(time_limit=8.0), total_steps=total, out=str(out), seed=2)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ema")
    plain, straight, resumed = root / "plain", root / "straight", root / "resumed"
    run_train(_config(plain, 96, 0.0))
    run_train(_config(straight, 96, 0.05))
    run_train(_config(resumed, 32, 0.05))
    resume_train(resumed, total_steps=96, progress=False)
    return plain, straight, resumed


def _ckpt(run):
    return run / "checkpoints" / "step-000000096"


def test_the_average_leaves_the_training_as_it_is(runs):
    plain, straight, _ = runs
    for name in ("policy.safetensors", "critic.safetensors"):  # the live actor and the critics
        a, b = load_file(str(_ckpt(plain) / name)), load_file(str(_ckpt(straight) / name))
        assert all(np.array_equal(a[k], b[k]) for k in a), name


def test_the_run_policy_is_the_average_and_resumes_bit_for_bit(runs):
    plain, straight, resumed = runs
    ema = load_file(str(_ckpt(straight) / averaging.EMA_FILE))
    ema_r = load_file(str(_ckpt(resumed) / averaging.EMA_FILE))
    assert all(np.array_equal(ema[k], ema_r[k]) for k in ema)
    live = load_file(str(_ckpt(straight) / "policy.safetensors"))
    assert any(not np.array_equal(ema[k], live[k]) for k in ema)  # 0.05 per step lags the actor
    final = load_trained(straight / "policy.zip")[0].file.tensors
    assert all(np.array_equal(final[k], ema[k]) for k in ema)
    state = read_checkpoint_files(_ckpt(straight), False)["state"]
    assert state["policy_ema"]["rate"] == 0.05 and state["policy_ema"]["updates"] == state["n_updates"] > 0
    assert state["meta"]["learner"]["policy_ema"] == 0.05
    rows = eval_rows(straight)
    assert rows and all("success_live" in r for r in rows)
    assert "success_live" not in eval_rows(plain)[0]


def test_the_average_moves_by_the_rate_per_gradient_step():
    torch = pytest.importorskip("torch")

    class Model:
        pass

    m = Model()
    m.actor = torch.nn.Linear(3, 2)
    m._n_updates = 0
    averaging.attach(m, 0.1)
    start = {k: v.clone() for k, v in m.snakenav_ema.items()}
    with torch.no_grad():
        for p in m.actor.parameters():
            p.add_(1.0)
    m._n_updates = 5
    averaging.update(m)
    for name, p in m.actor.named_parameters():
        expect = p.detach() + (1 - 0.1) ** 5 * (start[name] - p.detach())
        assert torch.allclose(m.snakenav_ema[name], expect, atol=1e-6)
    with averaging.averaged(m):
        assert all(torch.equal(p, m.snakenav_ema[n]) for n, p in m.actor.named_parameters())
    assert all(torch.equal(p.detach(), start[n] + 1.0) for n, p in m.actor.named_parameters())


@pytest.mark.parametrize("argv, match", [
    (["--algo", "ppo", "--policy-ema", "0.01"], "--policy-ema is a SAC/TQC option"),
    (["--algo", "sac", "--policy-ema", "1.5"], "policy_ema must be <= 1"),
])
def test_bad_policy_ema_gets_one_line(tmp_path, capsys, argv, match):
    from snakenav.cli import main

    try:
        rc = main(["train", *argv, "--total-steps", "8", "--no-progress", "--out", str(tmp_path / "x")])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[-1], err
