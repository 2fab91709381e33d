"""``snakenav train``: PPO (Stable-Baselines3) on the batched navigation VecEnv, resumable.

    snakenav train --friction anisotropic --out runs/aniso            # the paper's defaults
    snakenav train --resume runs/aniso                                 # continue after a kill

Defaults follow the paper: 64 parallel snakes, a rollout batch of 16384 steps (64 envs x 256
steps), 10 M steps in total; every PPO hyper-parameter is an option.  The run folder holds

* ``config.json``: the full config, version, commit;
* ``tb/``: TensorBoard logs and ``progress-<first step>.csv`` (SB3's logger, one file per
  training segment);
* ``wall_time.jsonl``: steps and wall time of every training segment;
* ``checkpoints/step-XXXXXXXXX/``: every ``--checkpoint-every`` steps the weights, the
  optimiser state, the reward-normalisation statistics, the RNG states of Python, NumPy,
  PyTorch and every env slot, all without pickle (:mod:`snakenav.rl.checkpoint_files`), and
  ``checkpoint.json`` (the step counter; written last, so a checkpoint without it is
  incomplete and skipped); ``checkpoints/latest`` names the newest complete one;
* ``policy.zip``: the final policy in snakenav's policy format (:mod:`snakenav.rl.policy_format`;
  also loadable by ``snakenav reach --policy RUN``).

``--resume RUN`` reloads the newest complete checkpoint and continues to the configured total:
the step counter and the model continue from it, so at most one checkpoint interval of
steps is redone after a kill.  Episodes in flight at the kill restart (new targets).

``--ray ADDRESS --workers K`` collects the rollouts in K Ray actors, each stepping a shard of
the ``n_envs`` snakes (:mod:`snakenav.rl.ray_env`), while the learner stays in this process;
slot i is seeded ``seed + i`` in any shard, so the run is the local one, and a run resumes
with any ``--ray`` / ``--workers`` (those of the resuming command; none: locally).
"""

from __future__ import annotations

import json
import os
import random
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import load_calibration
from ..cluster import RaySpec, cluster_session
from ..config import RunOptions, SnakeSpec
from ..control import SWITCH_WARMUP
from ..extras import require
from ..run_folders import (
    CONFIG_NAME,
    atomic_write_text,
    check_budget,
    create_run_folder,
    finish_run,
    lock_run_folder,
    out_path,
    read_config,
    run_started,
    temporary_path,
    write_config,
)
from ..sensing import FPFSpec
from ..validation import check_int, check_range, opt
from . import worlds
from .checkpoint_files import (
    CHECKPOINTS,
    CKPT_JSON,
    FINAL_MODEL,
    LATEST,
    CheckpointError,
    apply_checkpoint,
    is_legacy,
    legacy_refusal,
    read_checkpoint_files,
    write_checkpoint_files,
)
from .policies import PolicyError, load_trained, policy_meta, resolve_policy_path
from .policy_format import card_from_sb3, library_versions, write_policy
from .task import TaskSpec

PAPER_TOTAL_STEPS = 10_000_000


@dataclass(frozen=True)
class TrainConfig(RunOptions):
    """One PPO training run on the navigation task."""

    total_steps: int | None = field(default=None, metadata=opt(
        "total environment steps (periods); default 10 M (the paper), or the resumed run's own total", metavar="N"))
    n_envs: int = field(default=64, metadata=opt("parallel snakes (one engine batch)", metavar="B"))
    n_steps: int = field(default=256, metadata=opt("steps per env per rollout; rollout batch = n_envs x n_steps",
                                                    metavar="K"))
    batch_size: int = field(default=4096, metadata=opt("PPO minibatch size", metavar="M"))
    n_epochs: int = field(default=10, metadata=opt("PPO epochs per rollout", metavar="E"))
    learning_rate: float = field(default=3e-4, metadata=opt("Adam learning rate", metavar="LR"))
    gamma: float = field(default=0.99, metadata=opt("discount factor", metavar="G"))
    gae_lambda: float = field(default=0.95, metadata=opt("GAE lambda", metavar="L"))
    clip_range: float = field(default=0.2, metadata=opt("PPO clip range", metavar="C"))
    ent_coef: float = field(default=0.0, metadata=opt("entropy bonus coefficient", metavar="C"))
    vf_coef: float = field(default=0.5, metadata=opt("value-loss coefficient", metavar="C"))
    max_grad_norm: float = field(default=0.5, metadata=opt("gradient clipping norm", metavar="N"))
    target_kl: float | None = field(default=None, metadata=opt("stop an update's epochs above this KL",
                                                                metavar="KL"))
    net_arch: tuple[int, ...] = field(default=(64, 64), metadata=opt("hidden layer sizes of policy and value "
                                                                      "networks", metavar="H"))
    log_std_init: float = field(default=-0.5, metadata=opt("initial log std of the Gaussian policy", metavar="S"))
    normalize_reward: bool = field(default=True, metadata=opt("scale rewards by a running return std "
                                                               "(SB3 VecNormalize, observations untouched)"))
    seed: int = field(default=0, metadata=opt("seed of the env slots, the policy and PPO", metavar="S"))
    checkpoint_every: int = field(default=200_000, metadata=opt("steps between checkpoints", metavar="N"))
    torch_threads: int = field(default=1, metadata=opt("PyTorch threads (the engine uses numba's)", metavar="N"))
    resume: str | None = field(default=None, metadata=opt(
        "continue the run in this folder from its newest complete checkpoint (other options are ignored "
        "except --total-steps, which may extend it)", metavar="RUN"))
    workers: int = field(default=1, metadata=opt(
        "with --ray: Ray actors that step the n_envs snakes in shards (rollouts in parallel; the learner stays "
        "here)", metavar="K"))
    head_raising: bool = field(default=False, metadata=opt(
        "train with the head-raising reflex in the loop: h = 1 (the engine's head-raising input) in every "
        "period whose H1 from the period before is below the calibration's H_r, after the 8-period warm-up, the "
        "rule of 'reach --policy head-raising' (Figure 4c)"))
    init_policy: str | None = field(default=None, metadata=opt(
        "start from this PPO policy's weights instead of random ones (a fine-tuning): a shipped name, a policy "
        ".zip or a training run folder; its --net-arch must match (its log std replaces --log-std-init)",
        metavar="POLICY"))
    task: TaskSpec = field(default_factory=TaskSpec)
    snake: SnakeSpec = field(default_factory=SnakeSpec)
    ray: RaySpec = field(default_factory=RaySpec)

    def __post_init__(self) -> None:
        if self.total_steps is not None:
            check_int("total_steps", self.total_steps, 1)
        check_int("n_envs", self.n_envs, 1)
        check_int("n_steps", self.n_steps, 2)
        check_int("batch_size", self.batch_size, 2)
        check_int("n_epochs", self.n_epochs, 1)
        check_int("checkpoint_every", self.checkpoint_every, 1)
        check_int("torch_threads", self.torch_threads, 1)
        check_int("seed", self.seed, 0)
        check_range("learning_rate", self.learning_rate, 0.0, lo_open=True)
        check_range("gamma", self.gamma, 0.0, 1.0)
        check_range("gae_lambda", self.gae_lambda, 0.0, 1.0)
        # PPO clips the probability ratio to [1 - c, 1 + c]: past 1 the lower bound is no bound
        check_range("clip_range", self.clip_range, 0.0, 1.0, lo_open=True)
        check_range("ent_coef", self.ent_coef, 0.0)
        check_range("vf_coef", self.vf_coef, 0.0)
        check_range("max_grad_norm", self.max_grad_norm, 0.0, lo_open=True)
        check_range("log_std_init", self.log_std_init)
        if self.target_kl is not None:
            # nats; PPO's updates stay far below 1 (SB3 stops at 1.5 x this)
            check_range("target_kl", self.target_kl, 0.0, 10.0, lo_open=True)
        if not self.net_arch or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.net_arch):
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        check_int("workers", self.workers, 1)
        if self.workers > 1 and not self.ray.enabled:
            raise ValueError(f"--workers {self.workers} needs --ray ADDRESS (the workers are Ray actors)")
        if self.workers > self.n_envs:
            raise ValueError(f"workers {self.workers} exceeds n_envs {self.n_envs}: every worker needs a snake")
        if self.batch_size > self.n_envs * self.n_steps:
            raise ValueError(f"batch_size {self.batch_size} exceeds the rollout batch n_envs x n_steps = "
                             f"{self.n_envs * self.n_steps}")

    @property
    def steps(self) -> int:
        return PAPER_TOTAL_STEPS if self.total_steps is None else int(self.total_steps)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        data = dict(data)
        data["task"] = TaskSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["task"].items()})
        data["snake"] = SnakeSpec.from_dict(data["snake"])
        data["net_arch"] = tuple(data["net_arch"])
        data["ray"] = RaySpec(**data.get("ray", {}))  # runs from before --ray ran locally
        return cls(**data)


# ---- checkpoints -----------------------------------------------------------------------------
def _rng_states(venv) -> dict[str, Any]:
    torch = require("torch")

    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "slots": venv.slot_rng_states()}


def _set_rng_states(venv, states: dict[str, Any]) -> None:
    torch = require("torch")

    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if len(states["slots"]) != venv.num_envs:
        raise CheckpointError(f"checkpoint has {len(states['slots'])} env slots, the run has {venv.num_envs}")
    venv.set_slot_rng_states(states["slots"])


def save_checkpoint(folder: Path, model, vec, venv) -> Path:
    """Write ``checkpoints/step-N/`` atomically (``run_folders.temporary_path``, then rename).  A process
    killed while writing leaves the temporary folder (never read: resuming looks for complete
    checkpoints only); the resume, taking the run folder's lock, removes it."""
    root = folder / CHECKPOINTS
    root.mkdir(exist_ok=True)
    steps = int(model.num_timesteps)
    final = root / f"step-{steps:09d}"
    tmp = temporary_path(final)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        write_checkpoint_files(tmp, model, vec, _rng_states(venv), getattr(model, "snakenav_meta", {}) or {})
        (tmp / CKPT_JSON).write_text(json.dumps({"num_timesteps": steps, "time_utc": time.time()}) + "\n")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    atomic_write_text(root / LATEST, final.name + "\n")
    return final


def checkpoints(folder: str | Path) -> list[Path]:
    """The complete checkpoints of a run folder, newest first (CheckpointError if there is none)."""
    root = Path(folder) / CHECKPOINTS
    if not root.is_dir():
        raise CheckpointError(f"{str(folder)!r} has no {CHECKPOINTS}/ folder: nothing to resume")
    done = sorted((p for p in root.glob("step-*") if (p / CKPT_JSON).is_file()), reverse=True)
    if not done:
        raise CheckpointError(f"{str(root)!r} holds no complete checkpoint (none has {CKPT_JSON})")
    return done


def latest_checkpoint(folder: str | Path) -> Path:
    """The newest complete checkpoint of a run folder (CheckpointError if there is none)."""
    return checkpoints(folder)[0]


def _read_checkpoint(ckpt: Path, normalized: bool) -> dict[str, Any]:
    try:
        info = json.loads((ckpt / CKPT_JSON).read_text())
        steps = int(info["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} is corrupt: {CKPT_JSON} unreadable ({exc})") from exc
    saved = read_checkpoint_files(ckpt, normalized)
    if saved["num_timesteps"] != steps:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} is inconsistent: its state is at step "
                              f"{saved['num_timesteps']}, {CKPT_JSON} says {steps}")
    return saved


# ---- training --------------------------------------------------------------------------------
class _Progress:
    """SB3 callback: tqdm bar with steps/s and mean episode return; checkpoints on schedule."""

    def __new__(cls, *args, **kwargs):
        BaseCallback = require("stable_baselines3.common.callbacks", "BaseCallback")

        class Callback(BaseCallback):
            def __init__(self, folder, total, every, vec, venv, show):
                super().__init__()
                self.folder, self.total, self.every, self.vec, self.venv = folder, total, every, vec, venv
                self.show, self.bar, self.t0, self.s0 = show, None, 0.0, 0
                self.next_ckpt = 0
                self.raised = self.stepped = 0  # --head-raising: periods with the head raised, periods, per rollout

            def _on_training_start(self):
                tqdm = require("tqdm", "tqdm")

                n = self.model.num_timesteps
                self.t0, self.s0 = time.perf_counter(), n
                self.next_ckpt = (n // self.every + 1) * self.every
                self.bar = tqdm(total=self.total, initial=n, unit="step", disable=not self.show, file=sys.stderr,
                                dynamic_ncols=True, desc="train")

            def _on_step(self):
                n = self.model.num_timesteps
                h = [info["head_raise"] for info in self.locals.get("infos") or () if "head_raise" in info]
                self.stepped += len(h)
                self.raised += sum(1 for v in h if v > 0.0)
                if self.bar is not None:
                    self.bar.update(n - self.bar.n)
                    buf = self.model.ep_info_buffer
                    rate = (n - self.s0) / max(time.perf_counter() - self.t0, 1e-9)
                    post = {"steps/s": f"{rate:.0f}"}
                    if buf:
                        post["return"] = f"{np.mean([e['r'] for e in buf]):.2f}"
                        post["success"] = f"{np.mean([e.get('success', 0) for e in buf]):.2f}"
                    self.bar.set_postfix(post, refresh=False)
                return True

            def _on_rollout_start(self):
                # called after the previous rollout was trained on: the weights, optimiser and
                # counter of a checkpoint taken here agree (no half-collected rollout inside)
                n = self.model.num_timesteps
                if n >= self.next_ckpt:
                    save_checkpoint(self.folder, self.model, self.vec, self.venv)
                    _log_segment(self.folder, self.s0, n, time.perf_counter() - self.t0, final=False)
                    self.next_ckpt = (n // self.every + 1) * self.every

            def _on_rollout_end(self):
                buf = self.model.ep_info_buffer
                if buf:
                    self.logger.record("rollout/success_rate", float(np.mean([e.get("success", 0) for e in buf])))
                if self.stepped:  # --head-raising: the share of this rollout's periods with the head raised
                    self.logger.record("rollout/head_raised_fraction", self.raised / self.stepped)
                self.raised = self.stepped = 0

            def _on_training_end(self):
                if self.bar is not None:
                    self.bar.close()

        return Callback(*args, **kwargs)


def _make_venv(config: TrainConfig, cluster=None):
    """The env slots: one SnakeVecEnv here, or ``config.workers`` Ray actors on ``cluster``."""
    if cluster is None:
        from .env import SnakeVecEnv  # noqa: PLC0415

        return SnakeVecEnv(config.n_envs, task=config.task, snake=config.snake, seed=config.seed,
                           head_raising=config.head_raising)
    from .ray_env import RayVecEnv  # noqa: PLC0415

    return RayVecEnv(cluster, config.n_envs, config.workers, task=config.task, snake=config.snake, seed=config.seed,
                     head_raising=config.head_raising)


def _build(config: TrainConfig, folder: Path, cluster=None):
    torch = require("torch")

    torch.set_num_threads(config.torch_threads)
    venv = _make_venv(config, cluster)
    model, vec = _model_for(config, venv)
    extra = {"snake": config.snake.to_dict(), "sensing": asdict(venv.sensing), "trained_with": "snakenav train"}
    if config.head_raising:
        extra["head_raising"] = head_raising_meta(config)
    if config.init_policy:
        extra["init_policy"] = init_from(model, config)
    model.snakenav_meta = policy_meta(config.task.to_dict(), extra)
    model.set_logger(_logger(folder, 0))
    return model, vec, venv


def _model_for(config: TrainConfig, venv):
    """A fresh PPO model (and its reward VecNormalize, or None) of ``config`` on ``venv``."""
    PPO = require("stable_baselines3", "PPO")
    VecNormalize = require("stable_baselines3.common.vec_env", "VecNormalize")

    env = venv
    vec = None
    if config.normalize_reward:
        vec = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=config.gamma)
        env = vec
    model = PPO(
        "MlpPolicy", env, learning_rate=config.learning_rate, n_steps=config.n_steps,
        batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm, target_kl=config.target_kl,
        policy_kwargs={"net_arch": list(config.net_arch), "log_std_init": config.log_std_init},
        seed=config.seed, device="cpu", verbose=0)
    return model, vec


def head_raising_meta(config: TrainConfig) -> dict[str, Any]:
    """What the policy card records of the head-raising reflex trained with: H_r, the warm-up."""
    cal = load_calibration(snake=config.snake, sensing=FPFSpec())
    return {"kind": "head-raising", "threshold_H_r_N": float(cal.H_r), "warmup_periods": SWITCH_WARMUP}


def init_from(model, config: TrainConfig) -> dict[str, Any]:
    """Copy the weights (and the log std) of ``config.init_policy`` into ``model``'s policy;
    a :class:`~snakenav.rl.policies.PolicyError` names the first layer whose shape differs."""
    path = resolve_policy_path(config.init_policy)
    source, meta = load_trained(path)
    have, want = model.policy.state_dict(), source.policy.state_dict()
    for key in [*want, *(k for k in have if k not in want)]:  # the network's order: the first layer that differs
        if key not in have or key not in want or tuple(have[key].shape) != tuple(want[key].shape):
            shape = lambda d: tuple(d[key].shape) if key in d else "absent"  # noqa: E731
            raise PolicyError(f"--init-policy {config.init_policy!r} has another network: layer {key!r} is "
                              f"{shape(want)} there and {shape(have)} with --net-arch "
                              f"{' '.join(map(str, config.net_arch))}; give its --net-arch")
    model.policy.load_state_dict(want)
    return {"source": str(config.init_policy), "path": str(path),
            "weights_sha256_16": source.file.digest(),
            "task": dict((meta or {}).get("task", {}))}


def _logger(folder: Path, start: int):
    """SB3 logger: TensorBoard events in tb/ and one progress CSV per (resumed) segment."""
    Logger = require("stable_baselines3.common.logger", "Logger")
    make_output_format = require("stable_baselines3.common.logger", "make_output_format")

    tb = str(folder / "tb")
    return Logger(tb, [make_output_format("tensorboard", tb), make_output_format("csv", tb, f"-{start:09d}")])


def _log_segment(folder: Path, start: int, steps_done: int, wall: float, final: bool) -> None:
    """Append the progress of the current training segment to ``wall_time.jsonl``.

    One line per checkpoint and one at the segment's end; a segment's wall time is that of
    its last line (a killed segment keeps the line of its last checkpoint).
    """
    with (folder / "wall_time.jsonl").open("a") as fh:
        fh.write(json.dumps({"segment_start": int(start), "steps_done": int(steps_done),
                             "segment_steps": int(steps_done - start), "wall_s": float(wall),
                             "final": bool(final)}) + "\n")


def segment_totals(folder: str | Path) -> tuple[int, float, list[dict[str, Any]]]:
    """(steps trained, wall seconds, last line per segment) from ``wall_time.jsonl``."""
    path = Path(folder) / "wall_time.jsonl"
    if not path.is_file():
        return 0, 0.0, []
    last: dict[int, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
            last[int(d.get("segment_start", d["steps_done"] - d["segment_steps"]))] = d
        except (ValueError, KeyError, TypeError):  # blank, or the line a kill cut while it was appended
            continue
    segs = [last[k] for k in sorted(last)]
    return (segs[-1]["steps_done"] if segs else 0), float(sum(d["wall_s"] for d in segs)), segs


def _learn(config: TrainConfig, folder: Path, model, vec, venv) -> Path:
    start = int(model.num_timesteps)
    remaining = config.steps - start
    try:
        if remaining > 0:
            cb = _Progress(folder, config.steps, config.checkpoint_every, vec, venv, config.progress)
            t0 = time.perf_counter()
            model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=False, progress_bar=False)
            _log_segment(folder, start, int(model.num_timesteps), time.perf_counter() - t0, final=True)
    finally:  # SB3 never closes its logger: the TensorBoard writer's thread would outlive the run
        model.logger.close()
    save_checkpoint(folder, model, vec, venv)
    save_final_policy(folder, model)
    finish_run(folder, "train")
    return folder


def save_final_policy(folder: Path, model) -> Path:
    """``folder/policy.zip``: the trained policy in snakenav's policy format, with its training
    provenance (algorithm, steps, the run's config and command line, library versions)."""
    try:
        recorded = read_config(folder)
    except (OSError, ValueError):
        recorded = {}
    prov = {"algorithm": "ppo", **library_versions(),
            "training": {k: recorded.get(k) for k in ("argv", "git_commit", "created_utc") if k in recorded}}
    card, tensors = card_from_sb3(model, getattr(model, "snakenav_meta", {}) or {}, prov)
    return write_policy(folder / FINAL_MODEL, card, tensors)


def run_train(config: TrainConfig, argv=None) -> Path:
    """Train (or resume) and return the run folder; ``argv`` (the command line) is recorded."""

    if config.resume:
        return resume_train(config.resume, total_steps=config.total_steps, progress=config.progress,
                            ray=config.ray, workers=config.workers)
    preflight(config)
    out = out_path(config.out, f"runs/train-{config.task.friction}-%Y%m%d-%H%M%S")
    with cluster_session(config.ray, "train") as cluster:  # before any file: an unreachable cluster writes nothing
        folder = create_run_folder(out, overwrite=config.overwrite, command="train")
        write_config(folder, "train", config.to_dict(), extra={"argv": list(argv) if argv is not None else None})
        model, vec, venv = _build(config, folder, cluster)
        try:
            save_checkpoint(folder, model, vec, venv)  # step 0: a kill at any time leaves something to resume
            run_started(folder)
            return _learn(config, folder, model, vec, venv)
        finally:
            venv.close()


def preflight(config: TrainConfig, done: int = 0) -> None:
    """Refuse (ValueError) a training the task cannot run or past the limits, before any file is written."""
    worlds.preflight(config.task, config.snake, FPFSpec(), command="train")
    spec = config.snake
    remaining = max(config.steps - done, 0)
    check_budget(f"training of {remaining} steps ({config.n_envs} envs)",
                 memory_bytes=8.0 * config.n_envs * config.n_steps * 64 + 4.0e8,
                 element_steps=float(remaining) * spec.period / spec.dt * spec.n_elem)


def resume_train(run: str | Path, total_steps: int | None = None, progress: bool = True, ray: RaySpec | None = None,
                 workers: int = 1) -> Path:
    """Continue the run in ``run`` from its newest intact checkpoint (a damaged one is skipped with a warning).

    ``ray``, ``workers``: where this segment collects its rollouts (default: here, in one
    process), whatever the run used before; the rollouts do not depend on it."""
    folder = Path(run)
    if not folder.is_dir():
        raise CheckpointError(f"--resume {str(folder)!r}: not a training run folder "
                              f"({'it does not exist' if not folder.exists() else 'it is a file'})")
    try:
        data = read_config(folder)
    except FileNotFoundError:
        raise CheckpointError(f"--resume {str(folder)!r}: not a training run folder (no {CONFIG_NAME})") from None
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"--resume {str(folder)!r}: {CONFIG_NAME} is unreadable ({exc})") from None
    if not isinstance(data, dict) or data.get("command") != "train":
        what = data.get("command") if isinstance(data, dict) else None
        raise CheckpointError(f"--resume {str(folder)!r}: it holds a {what!r} run, not a `snakenav train` run")
    try:
        config = TrainConfig.from_dict(data["config"])
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"--resume {str(folder)!r}: its {CONFIG_NAME} is corrupt or from another version "
                              f"({type(exc).__name__}: {exc})") from exc
    config = replace(config, resume=None, progress=progress, ray=ray or RaySpec(), workers=workers,
                     total_steps=total_steps if total_steps is not None else config.total_steps)
    with cluster_session(config.ray, "train") as cluster:  # before the lock: an unreachable cluster changes nothing
        return _resume(folder, config, cluster)


def _resume(folder: Path, config: TrainConfig, cluster=None) -> Path:
    lock_run_folder(folder)
    try:
        newest = checkpoints(folder)[0]
    except CheckpointError:  # killed before its first checkpoint: start it again from its config
        print(f"snakenav train: {str(folder)!r} has no checkpoint yet; starting the run again from its config",
              file=sys.stderr)
        preflight(config)
        model, vec, venv = _build(config, folder, cluster)
        try:
            save_checkpoint(folder, model, vec, venv)
            run_started(folder)
            return _learn(config, folder, model, vec, venv)
        finally:
            venv.close()
    if is_legacy(newest):  # before the env is built: refused in a moment
        raise CheckpointError(legacy_refusal(newest, folder))
    torch = require("torch")

    torch.set_num_threads(config.torch_threads)
    venv = _make_venv(config, cluster)
    try:
        return _resume_from_checkpoints(folder, config, venv)
    finally:
        venv.close()


def _resume_from_checkpoints(folder: Path, config: TrainConfig, venv) -> Path:
    ckpt = model = vec = saved = None
    found = checkpoints(folder)
    if is_legacy(found[0]):
        raise CheckpointError(legacy_refusal(found[0], folder))
    for candidate in found:
        if is_legacy(candidate):
            break
        try:
            model, vec, saved = _load_checkpoint(candidate, config, venv)
        except CheckpointError as exc:
            print(f"snakenav train: warning: {exc}; trying the previous checkpoint", file=sys.stderr)
            continue
        ckpt = candidate
        break
    if ckpt is None:
        raise CheckpointError(f"--resume {str(folder)!r}: no intact checkpoint left to resume from")
    done = int(model.num_timesteps)
    if config.steps < done or (config.steps == done and (folder / FINAL_MODEL).is_file()):
        raise CheckpointError(f"--resume {str(folder)!r} --total-steps {config.steps}: the run has already "
                              f"trained {done} steps; give --total-steps above {done} to continue it")
    # config.steps == done without policy.zip (killed after its last checkpoint): _learn writes it
    preflight(config, done)
    _set_rng_states(venv, saved["rng"])
    run_started(folder)
    # the restored slot generators continue: drop the seeds the model's construction handed the
    # env, and make learn() start fresh episodes (the killed process's last observation is gone)
    venv._pending_seed = None
    venv._reset_seeds()
    model._last_obs = None
    meta = dict(getattr(model, "snakenav_meta", {}) or {})
    if meta.get("sensing") != asdict(venv.sensing):  # record the sensing the policy trains with from now on
        meta.setdefault("sensing_history", []).append({"from_step": int(model.num_timesteps),
                                                       "sensing": asdict(venv.sensing)})
        meta["sensing"] = asdict(venv.sensing)
    model.snakenav_meta = meta
    model.set_logger(_logger(folder, int(model.num_timesteps)))
    print(f"snakenav train: resuming {str(folder)!r} from {ckpt.name} ({saved['num_timesteps']} steps) "
          f"to {config.steps}", file=sys.stderr)
    return _learn(config, folder, model, vec, venv)


def _load_checkpoint(ckpt: Path, config: TrainConfig, venv):
    """(model, VecNormalize or None, saved info) of one checkpoint (CheckpointError naming the
    damaged file): a model built from the run's config, with the checkpoint's state put in."""
    saved = _read_checkpoint(ckpt, config.normalize_reward)
    model, vec = _model_for(config, venv)
    apply_checkpoint(model, vec, saved)
    model.snakenav_meta = dict(saved["state"].get("meta") or {})
    return model, vec, saved


__all__ = ["TrainConfig", "run_train", "resume_train", "save_checkpoint", "latest_checkpoint", "CheckpointError"]
