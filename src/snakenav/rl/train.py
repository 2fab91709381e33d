"""``snakenav train``: PPO, SAC or TQC (Stable-Baselines3, sb3-contrib) on the batched navigation VecEnv, resumable.

    snakenav train --algo sac --friction isotropic --total-steps 50000 --out runs/iso
    snakenav train --algo ppo --friction anisotropic --out runs/aniso   # the paper's learner
    snakenav train --resume runs/iso                                   # continue after a kill

PPO's defaults follow the paper: 64 parallel snakes, a rollout batch of 16384 steps (64 envs x
256 steps), 10 M steps in total.  SAC and TQC (:mod:`snakenav.rl.learners`) collect from 16
snakes per engine call into a replay buffer.  Every hyper-parameter is an option.  The run
folder holds

* ``config.json``: the full config, version, commit;
* ``tb/``: TensorBoard logs and ``progress-<first step>.csv`` (SB3's logger, one file per
  training segment);
* ``wall_time.jsonl``: steps and wall time of every training segment;
* ``checkpoints/step-XXXXXXXXX/``: every ``--checkpoint-every`` steps the weights, the
  optimiser states, the replay buffer (SAC, TQC), the reward-normalisation statistics, the
  RNG states of Python, NumPy, PyTorch, every env slot and the action space, all without
  pickle (:mod:`snakenav.rl.checkpoint_files`), and ``checkpoint.json`` (the step counter;
  written last, so a checkpoint without it is incomplete and skipped); ``checkpoints/latest``
  names the newest complete one;
* ``eval.csv`` and ``best/``: every ``--eval-every`` steps the reach success with mean actions
  on a fixed held-out grid of targets, and the best policy so far (:mod:`snakenav.rl.train_monitor`);
* ``policy.zip``: the final policy in snakenav's policy format (:mod:`snakenav.rl.policy_format`);
  ``snakenav reach --policy RUN`` takes ``best/policy.zip`` when there is one.

``--resume RUN`` reloads the newest complete checkpoint and continues to the configured total:
the step counter and the model continue from it, so at most one checkpoint interval of
steps is redone after a kill.  A checkpoint ends the episodes in flight (every slot starts a
new one), so the resumed run trains exactly as the run that wrote the checkpoint went on.
``--eval-every`` given with ``--resume`` evaluates on that schedule from there on, and
``--terrains`` given with it draws a ``--terrains`` run's worlds from the new mix from there on
(a curriculum stage: the weights, seeds and kinds may change; the replay buffer, the critics
and the generators go on).  Both are recorded per segment in ``wall_time.jsonl``, and a resume
without them continues as the last segment did.

``--ray ADDRESS --workers K`` collects the rollouts in K Ray actors, each stepping a shard of
the ``n_envs`` snakes (:mod:`snakenav.rl.ray_env`), while the learner stays in this process;
slot i is seeded ``seed + i`` in any shard, so the run is the local one, and a run resumes
with any ``--ray`` / ``--workers`` (those of the resuming command; none: locally).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from ..calibration import load_calibration
from ..cluster import RaySpec, cluster_session
from ..config import HeadRaiseSpec, RunOptions, SnakeSpec
from ..control import SWITCH_WARMUP
from ..extras import require
from ..rod.backends import get_precision, set_precision
from ..run_folders import (
    CONFIG_NAME,
    check_budget,
    create_run_folder,
    finish_run,
    lock_run_folder,
    out_path,
    read_config,
    run_started,
    write_config,
)
from ..sensing import FPFSpec
from ..validation import check_choice, check_int, check_range, opt
from . import averaging, learners, worlds
from .checkpoint_files import FINAL_MODEL, CheckpointError, apply_checkpoint, is_legacy, legacy_refusal
from .policies import PolicyError, load_trained, policy_meta, resolve_policy_path
from .policy_format import library_versions
from .task import TaskSpec
from .terrain_mix import DEFAULT_GROUP_SIZE, DEFAULT_ROTATE_EPISODES
from .train_monitor import (
    checkpoints,
    latest_checkpoint,
    log_segment,
    monitor,
    read_checkpoint,
    save_checkpoint,
    segment_totals,
    set_rng_states,
    write_model_policy,
)

PAPER_TOTAL_STEPS = 10_000_000
DEFAULT_EVAL_EVERY = 4000  # steps between evaluations while training
OFF_POLICY_TOTAL_STEPS = 50_000  # SAC, TQC: the budget of the shipped policies (docs/results/learning.md)
RESUME_OPTIONS = ("resume", "total_steps", "eval_every", "terrains", "ray", "workers", "progress")  # what --resume takes


@dataclass(frozen=True)
class TrainConfig(RunOptions):
    """One training run on the navigation task.  Options left at None take the learner's own
    default (:data:`snakenav.rl.learners.DEFAULTS`); an option of another learner is refused."""

    algo: str = field(default="sac", metadata=opt(
        "the learner: sac (the default, chosen by the learning curves), tqc (off-policy, replay buffer) or ppo "
        "(the paper's; docs/learning.md)", choices=learners.ALGORITHMS))
    total_steps: int | None = field(default=None, metadata=opt(
        "total environment steps (periods); default 50 000 (SAC, TQC: the shipped policies' budget) or 10 M "
        "(PPO: the paper's), or the resumed run's own total", metavar="N"))
    n_envs: int | None = field(default=None, metadata=opt(
        "parallel snakes (one engine batch); default 64 (PPO), 16 (SAC, TQC)", metavar="B"))
    batch_size: int | None = field(default=None, metadata=opt(
        "minibatch size; default 4096 (PPO), 256 (SAC, TQC)", metavar="M"))
    learning_rate: float = field(default=3e-4, metadata=opt("Adam learning rate", metavar="LR"))
    gamma: float = field(default=0.99, metadata=opt("discount factor", metavar="G"))
    net_arch: tuple[int, ...] | None = field(default=None, metadata=opt(
        "hidden layer sizes of the policy and value (or Q) networks; default 64 64 (PPO), 256 256 (SAC, TQC)",
        metavar="H"))
    normalize_reward: bool | None = field(default=None, metadata=opt(
        "scale rewards by a running return std (SB3 VecNormalize, observations untouched); default on for PPO, "
        "off for SAC and TQC"))
    # PPO
    n_steps: int = field(default=256, metadata=opt("PPO: steps per env per rollout; rollout batch = n_envs x "
                                                    "n_steps", metavar="K"))
    n_epochs: int = field(default=10, metadata=opt("PPO: epochs per rollout", metavar="E"))
    gae_lambda: float = field(default=0.95, metadata=opt("PPO: GAE lambda", metavar="L"))
    clip_range: float = field(default=0.2, metadata=opt("PPO: clip range", metavar="C"))
    ent_coef: float = field(default=0.0, metadata=opt("PPO: entropy bonus coefficient", metavar="C"))
    vf_coef: float = field(default=0.5, metadata=opt("PPO: value-loss coefficient", metavar="C"))
    max_grad_norm: float = field(default=0.5, metadata=opt("PPO: gradient clipping norm", metavar="N"))
    target_kl: float | None = field(default=None, metadata=opt("PPO: stop an update's epochs above this KL",
                                                                metavar="KL"))
    log_std_init: float = field(default=-0.5, metadata=opt("PPO: initial log std of the Gaussian policy",
                                                            metavar="S"))
    # SAC, TQC
    buffer_size: int | None = field(default=None, metadata=opt(
        "SAC/TQC: replay buffer size in transitions (default 1 M)", metavar="N"))
    learning_starts: int | None = field(default=None, metadata=opt(
        "SAC/TQC: transitions of uniformly random actions before learning (default 1000)", metavar="N"))
    tau: float | None = field(default=None, metadata=opt("SAC/TQC: target network rate (default 0.005)",
                                                          metavar="T"))
    train_freq: int | None = field(default=None, metadata=opt(
        "SAC/TQC: steps of all n_envs snakes collected between updates (default 1)", metavar="K"))
    gradient_steps: int | None = field(default=None, metadata=opt(
        "SAC/TQC: gradient steps after each collection (default 4: with 16 snakes, 0.25 updates per "
        "transition)", metavar="G"))
    ent_coef_init: float | None = field(default=None, metadata=opt(
        "SAC/TQC: initial entropy coefficient, then learnt (default 0.05, ours; SB3's is 1.0)", metavar="A"))
    ent_coef_floor: float | None = field(default=None, metadata=opt(
        "SAC/TQC: keep the learnt entropy coefficient at or above this", metavar="A"))
    target_entropy: float | None = field(default=None, metadata=opt(
        "SAC/TQC: the entropy the coefficient is tuned towards (default -actions = -2)", metavar="H"))
    n_critics: int | None = field(default=None, metadata=opt("SAC/TQC: critic networks (default 2)",
                                                              metavar="N"))
    policy_ema: float | None = field(default=None, metadata=opt(
        "SAC/TQC: evaluate and keep the moving average of the actor's weights, updated with this rate per "
        "gradient step (0: the actor itself, the default; docs/learning.md)", metavar="RATE"))
    n_quantiles: int | None = field(default=None, metadata=opt("TQC: quantiles per critic (default 25)",
                                                                metavar="N"))
    top_quantiles_to_drop: int | None = field(default=None, metadata=opt(
        "TQC: largest quantiles per critic left out of the target (default 2)", metavar="N"))
    keep_replay: int = field(default=2, metadata=opt(
        "SAC/TQC: the newest checkpoints that keep the replay buffer (a resume needs one)", metavar="K"))
    # evaluation while training
    eval_every: int | None = field(default=None, metadata=opt(
        "steps between evaluations on the held-out target grid (eval.csv, best/); 0: none; default 4000, or "
        "the resumed run's own (given with --resume: the new schedule from there on)", metavar="N"))
    eval_grid: int = field(default=7, metadata=opt(
        "the evaluation's targets: an N x N grid over the task's target square, mean actions", metavar="N"))
    stop_at_plateau: int | None = field(default=None, metadata=opt(
        "end the run after K evaluations in a row without a new best success", metavar="K"))
    seed: int = field(default=0, metadata=opt("seed of the env slots, the networks and the learner", metavar="S"))
    checkpoint_every: int = field(default=200_000, metadata=opt("steps between checkpoints", metavar="N"))
    torch_threads: int = field(default=1, metadata=opt("PyTorch threads (the engine uses numba's)", metavar="N"))
    resume: str | None = field(default=None, metadata=opt(
        "continue the run in this folder from its newest complete checkpoint, with its own options; given with "
        "it, --total-steps may extend it, --eval-every and --terrains set the evaluations and the worlds from "
        "there on, --ray and --workers where it collects (any other option must have the run's own value)",
        metavar="RUN"))
    workers: int = field(default=1, metadata=opt(
        "with --ray: Ray actors that step the n_envs snakes in shards (rollouts in parallel; the learner stays "
        "here)", metavar="K"))
    head_raising: bool = field(default=False, metadata=opt(
        "train with the head-raising reflex in the loop: h = 1 (the engine's head-raising input) in every "
        "period whose H1 from the period before is below the calibration's H_r, after the 8-period warm-up, the "
        "rule of 'reach --policy head-raising' (Figure 4c)"))
    head_action: bool = field(default=False, metadata=opt(
        "the learned head raising: a third action a2 sets the engine's head-raising input h = (a2 + 1) / 2 in "
        "every period (the HeadRaiseSpec defaults), and h and the anterior segment's ground support of the last "
        "period join the observation (docs/adaptations.md)"))
    init_policy: str | None = field(default=None, metadata=opt(
        "start from this policy's weights instead of random ones (a fine-tuning): a shipped name, a policy "
        ".zip or a training run folder of the same learner; its --net-arch must match (a PPO policy's log std "
        "replaces --log-std-init)", metavar="POLICY"))
    terrains: str | None = field(default=None, metadata=opt(
        "train across worlds: a weighted mix KIND[:ARG][=WEIGHT],... of anisotropic, isotropic, courts[:SEEDS] "
        "(random layouts), asphalt[:SEEDS], gravel-sand[:SEEDS], mars[:SEEDS] and mesh:FILE, e.g. "
        "'anisotropic,isotropic,courts,asphalt=2,gravel-sand=2' (seeds 0-99 are held out for evaluation; "
        "docs/navigator.md); replaces --friction and --terrain; with --resume: the run's worlds from there on "
        "(a curriculum stage)", metavar="SPEC"))
    group_size: int | None = field(default=None, metadata=opt(
        "--terrains: snakes per world at a time (one engine call each; default 8 or n_envs)", metavar="M"))
    rotate_episodes: float = field(default=DEFAULT_ROTATE_EPISODES, metadata=opt(
        "--terrains: a group draws a new world after this many of its world's time limits", metavar="K"))
    task: TaskSpec = field(default_factory=TaskSpec)
    snake: SnakeSpec = field(default_factory=SnakeSpec)
    ray: RaySpec = field(default_factory=RaySpec)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_given", self._options_given())  # before the learner's defaults fill in
        check_choice("algo", self.algo, learners.ALGORITHMS)
        self._check_learner_options()
        for name, value in learners.DEFAULTS[self.algo].items():  # the learner's defaults for what was not given
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        if self.task.on_success is None:  # the learner's episode end (docs/learning.md)
            object.__setattr__(self, "task", replace(self.task, on_success=learners.ON_SUCCESS[self.algo]))
        if self.total_steps is not None:
            check_int("total_steps", self.total_steps, 1)
        check_int("n_envs", self.n_envs, 1)
        check_int("batch_size", self.batch_size, 2)
        check_int("checkpoint_every", self.checkpoint_every, 1)
        check_int("torch_threads", self.torch_threads, 1)
        check_int("seed", self.seed, 0)
        if self.eval_every is not None:
            check_int("eval_every", self.eval_every, 0)
        check_int("eval_grid", self.eval_grid, 1, 101)
        if self.stop_at_plateau is not None:
            check_int("stop_at_plateau", self.stop_at_plateau, 1)
            if self.evaluation_interval == 0:
                raise ValueError("--stop-at-plateau needs evaluations: give --eval-every above 0")
        check_range("learning_rate", self.learning_rate, 0.0, lo_open=True)
        check_range("gamma", self.gamma, 0.0, 1.0)
        if not self.net_arch or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.net_arch):
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        if self.algo == "ppo":
            self._check_ppo()
        else:
            self._check_off_policy()
        check_int("workers", self.workers, 1)
        if self.workers > 1 and not self.ray.enabled:
            raise ValueError(f"--workers {self.workers} needs --ray ADDRESS (the workers are Ray actors)")
        if self.workers > self.n_envs:
            raise ValueError(f"workers {self.workers} exceeds n_envs {self.n_envs}: every worker needs a snake")
        if self.terrains is not None:
            self._check_terrains()
        if self.head_action:
            for name, bad in (("head_raising", self.head_raising), ("workers", self.workers > 1),
                              ("init_policy", bool(self.init_policy))):
                if bad:
                    raise ValueError(f"--{name.replace('_', '-')} is not supported with --head-action")

    def given_options(self) -> list[tuple[str, tuple[str, ...], Any]]:
        """The options this config was made with away from their defaults, other than those --resume
        takes: (name on the command line, attribute path, value); the task's and the snake's options
        are flat there."""
        return list(self._given)

    def _options_given(self) -> list[tuple[str, tuple[str, ...], Any]]:
        out = []
        for f in fields(self):
            if f.name in RESUME_OPTIONS:
                continue
            default = f.default_factory() if f.default is MISSING else f.default
            value = getattr(self, f.name)
            if value == default:
                continue
            if is_dataclass(value):
                out += [(g.name, (f.name, g.name), getattr(value, g.name)) for g in fields(value)
                        if getattr(value, g.name) != getattr(default, g.name)]
            else:
                out.append((f.name, (f.name,), value))
        return out

    def _check_terrains(self) -> None:
        from .terrain_mix import parse_terrains  # noqa: PLC0415

        parse_terrains(self.terrains)  # TerrainSpecError (a ValueError) names the bad item
        task = TaskSpec()
        moved = [n for n in ("friction", "terrain", "tail", "heading", "targets", "target_half_width", "time_limit",
                             "remap") if getattr(self.task, n) != getattr(task, n)]
        if moved:
            raise ValueError(f"--terrains sets each world's ground, start, targets and time limit; "
                             f"--{moved[0].replace('_', '-')} cannot be given with it")
        for name, bad in (("head_raising", self.head_raising), ("workers", self.workers > 1),
                          ("init_policy", bool(self.init_policy)), ("head_action", self.head_action)):
            if bad:
                raise ValueError(f"--{name.replace('_', '-')} is not supported with --terrains")
        m = self.group_size if self.group_size is not None else min(DEFAULT_GROUP_SIZE, self.n_envs)
        check_int("group_size", m, 1)
        if self.n_envs % m:
            raise ValueError(f"--group-size {m} must divide --n-envs {self.n_envs}")
        check_range("rotate_episodes", self.rotate_episodes, 0.0, lo_open=True)

    def _check_learner_options(self) -> None:
        """Refuse an option of another learner (one given away from its default)."""
        defaults = {f.name: f.default for f in fields(self)}
        if self.algo != "ppo":
            given = [n for n in learners.PPO_ONLY if getattr(self, n) != defaults[n]]
            if given:
                raise ValueError(f"--{given[0].replace('_', '-')} is a PPO option; --algo {self.algo} does not use it")
        theirs = (learners.OFF_POLICY_ONLY + learners.TQC_ONLY if self.algo == "ppo"
                  else learners.TQC_ONLY if self.algo == "sac" else ())
        given = [n for n in theirs if getattr(self, n) is not None and n not in learners.DEFAULTS[self.algo]]
        if given:
            owner = "TQC" if given[0] in learners.TQC_ONLY else "SAC/TQC"
            raise ValueError(f"--{given[0].replace('_', '-')} is a {owner} option; --algo {self.algo} does not use it")

    def _check_ppo(self) -> None:
        check_int("n_steps", self.n_steps, 2)
        check_int("n_epochs", self.n_epochs, 1)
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
        if self.batch_size > self.n_envs * self.n_steps:
            raise ValueError(f"batch_size {self.batch_size} exceeds the rollout batch n_envs x n_steps = "
                             f"{self.n_envs * self.n_steps}")

    def _check_off_policy(self) -> None:
        check_int("buffer_size", self.buffer_size, self.n_envs)
        check_int("learning_starts", self.learning_starts, 0)
        check_range("tau", self.tau, 0.0, 1.0, lo_open=True)
        check_int("train_freq", self.train_freq, 1)
        check_int("gradient_steps", self.gradient_steps, 1)
        check_int("n_critics", self.n_critics, 1, 10)
        check_int("keep_replay", self.keep_replay, 1)
        for name in ("ent_coef_init", "ent_coef_floor"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), 0.0, 10.0, lo_open=True)
        if self.target_entropy is not None:
            check_range("target_entropy", self.target_entropy, -100.0, 100.0)
        if self.algo == "tqc":
            check_int("n_quantiles", self.n_quantiles, 2, 1000)
            check_int("top_quantiles_to_drop", self.top_quantiles_to_drop, 0, self.n_quantiles - 1)
        if self.normalize_reward:
            raise ValueError(f"--normalize-reward is not supported with --algo {self.algo} (the replay buffer holds "
                             f"raw rewards; scale them with the task's weights instead)")
        if self.init_policy:
            raise ValueError(f"--init-policy starts a PPO run from a PPO policy; --algo {self.algo} trains from "
                             f"scratch")
        check_range("policy_ema", self.policy_ema, 0.0, 1.0)

    @property
    def evaluation_interval(self) -> int:
        """Steps between evaluations (``eval_every``, default 4000; 0: none)."""
        return DEFAULT_EVAL_EVERY if self.eval_every is None else int(self.eval_every)

    @property
    def steps(self) -> int:
        if self.total_steps is not None:
            return int(self.total_steps)
        return PAPER_TOTAL_STEPS if self.algo == "ppo" else OFF_POLICY_TOTAL_STEPS

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        data = dict(data)
        data.setdefault("algo", "ppo")  # recorded before the other learners: PPO, the default then
        if data.pop("her", False):  # the relabelling option was measured without a gain and removed
            raise ValueError("the run was trained with --her (hindsight relabelling), which snakenav no longer has; "
                             "its replay buffer holds relabelled transitions, so it cannot go on without it")
        data["task"] = TaskSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["task"].items()})
        data["snake"] = SnakeSpec.from_dict(data["snake"])
        data["net_arch"] = tuple(data["net_arch"])
        data["ray"] = RaySpec(**data.get("ray", {}))  # runs from before --ray ran locally
        if data["task"].on_success is None:
            data["task"] = replace(data["task"], on_success="end")  # recorded before the option: the paper's rule
        if data.get("algo", "ppo") in learners.OFF_POLICY and data.get("ent_coef_init") is None:
            data["ent_coef_init"] = 1.0  # recorded before the default of 0.05: those runs started at SB3's 1.0
        return cls(**data)


def _make_venv(config: TrainConfig, cluster=None):
    """The env slots: one SnakeVecEnv here, or ``config.workers`` Ray actors on ``cluster``."""
    if config.terrains is not None:
        from .mix_env import MixVecEnv  # noqa: PLC0415
        from .terrain_mix import TerrainMix  # noqa: PLC0415

        mix = TerrainMix(config.terrains, config.snake, base=config.task)
        return MixVecEnv(config.n_envs, mix, seed=config.seed, group_size=config.group_size,
                         rotate_episodes=config.rotate_episodes)
    if cluster is None:
        from .env import SnakeVecEnv  # noqa: PLC0415

        return SnakeVecEnv(config.n_envs, task=config.task, snake=config.snake, seed=config.seed,
                           head_raising=config.head_raising, head_action=config.head_action)
    from .ray_env import RayVecEnv  # noqa: PLC0415

    return RayVecEnv(cluster, config.n_envs, config.workers, task=config.task, snake=config.snake, seed=config.seed,
                     head_raising=config.head_raising)


def _build(config: TrainConfig, folder: Path, cluster=None):
    torch = require("torch")

    torch.set_num_threads(config.torch_threads)
    venv = _make_venv(config, cluster)
    model, vec = _model_for(config, venv)
    extra = {"snake": config.snake.to_dict(), "sensing": asdict(venv.sensing), "trained_with": "snakenav train",
             "learner": learners.settings(config)}
    if config.head_raising:
        extra["head_raising"] = head_raising_meta(config)
    if config.init_policy:
        extra["init_policy"] = init_from(model, config)
    if config.terrains is not None:
        extra["terrains"] = {"spec": config.terrains, "worlds": venv.mix.describe(),
                             "group_size": venv.group_size, "rotate_episodes": config.rotate_episodes,
                             "evaluation_seed_range": "0-99 held out"}
    # a navigator acts with the anisotropic phase remap on every ground (snakenav.rl.terrain_mix)
    task = config.task if config.terrains is None else replace(config.task, remap="anisotropic")
    if config.head_action:
        extra["head_action"] = {"kind": "learned head raising", "head_raise": asdict(HeadRaiseSpec())}
    model.snakenav_meta = policy_meta(task.to_dict(), extra, head_action=config.head_action)
    model.set_logger(_logger(folder, 0))
    _log_settings(model, config)
    return model, vec, venv


def _model_for(config: TrainConfig, venv):
    """A fresh model of ``config`` (and its reward VecNormalize, or None) on ``venv``."""
    VecNormalize = require("stable_baselines3.common.vec_env", "VecNormalize")

    env, vec = venv, None
    if config.normalize_reward:
        vec = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=config.gamma)
        env = vec
    model = learners.build_model(config, env)
    averaging.attach(model, config.policy_ema or 0.0)
    return model, vec


def _log_settings(model, config: TrainConfig) -> None:
    """The learner's settings as TensorBoard hyper-parameters (the model card has them too)."""
    HParam = require("stable_baselines3.common.logger", "HParam")

    hp = {k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in learners.settings(config).items()}
    model.logger.record("hparams", HParam(hp, {"eval/success_rate": 0.0}), exclude=("stdout", "log", "json", "csv"))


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


def _provenance(folder: Path, config: TrainConfig):
    """The provenance a policy of this run records: the learner and its settings, the run's
    command line and commit, the library versions."""
    try:  # as written: its paths relative to the run folder (read_config would make them open from here)
        recorded = json.loads((folder / CONFIG_NAME).read_text())
    except (OSError, ValueError):
        recorded = {}
    base = {"algorithm": config.algo, "settings": learners.settings(config), **library_versions(),
            "training": {k: recorded.get(k) for k in ("argv", "git_commit", "created_utc") if k in recorded}}

    def provenance() -> dict[str, Any]:  # the wall time so far, at the moment a policy is written
        return {**base, "wall_s": float(segment_totals(folder)[1])}

    return provenance


def _learn(config: TrainConfig, folder: Path, model, vec, venv) -> Path:
    start = int(model.num_timesteps)
    remaining = config.steps - start
    provenance = _provenance(folder, config)
    try:
        if remaining > 0:
            cb = monitor(folder, config, vec, venv, provenance)
            t0 = time.perf_counter()
            model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=False, progress_bar=False)
            log_segment(folder, start, int(model.num_timesteps), time.perf_counter() - t0, final=True,
                        eval_every=config.evaluation_interval, terrains=config.terrains)
    finally:  # SB3 never closes its logger: the TensorBoard writer's thread would outlive the run
        model.logger.close()
    save_checkpoint(folder, model, vec, venv, config.keep_replay)
    with averaging.averaged(model):  # --policy-ema: the run's policy is the average
        write_model_policy(folder / FINAL_MODEL, model, provenance())
    finish_run(folder, "train")
    return folder


def run_train(config: TrainConfig, argv=None) -> Path:
    """Train (or resume) and return the run folder; ``argv`` (the command line) is recorded."""

    if config.resume:
        return resume_train(config.resume, total_steps=config.total_steps, progress=config.progress,
                            ray=config.ray, workers=config.workers, eval_every=config.eval_every,
                            terrains=config.terrains, given=config.given_options())
    preflight(config)
    out = out_path(config.out, f"runs/train-{config.task.friction}-%Y%m%d-%H%M%S")
    with cluster_session(config.ray, "train") as cluster:  # before any file: an unreachable cluster writes nothing
        folder = create_run_folder(out, overwrite=config.overwrite, command="train")
        write_config(folder, "train", config.to_dict(), extra={"argv": list(argv) if argv is not None else None})
        model, vec, venv = _build(config, folder, cluster)
        try:
            save_checkpoint(folder, model, vec, venv, config.keep_replay)  # step 0: a kill leaves something to resume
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
                 workers: int = 1, eval_every: int | None = None, terrains: str | None = None,
                 given: list[tuple[str, tuple[str, ...], Any]] = ()) -> Path:
    """Continue the run in ``run`` from its newest intact checkpoint (a damaged one is skipped with a warning).

    ``ray``, ``workers``: where this segment collects its rollouts (default: here, in one
    process), whatever the run used before; the rollouts do not depend on it.  ``eval_every``:
    evaluate every so many steps from here on instead of the run's own schedule (the
    evaluations draw nothing from the training's generators, so the training is the same).
    ``terrains``: a run trained across worlds draws them from this mix from here on (a
    curriculum stage; the policy's metadata keeps the history).  The segment's lines in
    ``wall_time.jsonl`` record both; given as None, the last segment's go on.  ``given``: the
    other options of the resuming command (:meth:`TrainConfig.given_options`); one that differs
    from the run's own is refused (CheckpointError), as the run goes on with its config.json."""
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
    _check_given(folder, config, given)
    recorded = data.get("engine_precision", "float64")
    if recorded != get_precision():  # a run trains on in the precision it started with
        print(f"snakenav train: resuming {str(folder)!r} in {recorded}, the precision it was started with",
              file=sys.stderr)
        set_precision(recorded)
    config = _segment_settings(folder, config, eval_every, terrains)
    config = replace(config, resume=None, progress=progress, ray=ray or RaySpec(), workers=workers,
                     total_steps=total_steps if total_steps is not None else config.total_steps)
    with cluster_session(config.ray, "train") as cluster:  # before the lock: an unreachable cluster changes nothing
        return _resume(folder, config, cluster)


def _check_given(folder: Path, config: TrainConfig, given) -> None:
    """Refuse an option of the resuming command that differs from the run's own (the same value is
    fine: the command that started the run may be given again with --resume)."""
    for name, path, value in given:
        if path == ("out",):
            same = Path(value).resolve() == folder.resolve()
            theirs = str(folder)
        elif path == ("overwrite",):
            raise CheckpointError(f"--resume {str(folder)!r}: --overwrite cannot be given with it (a resume keeps the "
                                  f"run folder)")
        else:
            theirs = config
            for part in path:
                theirs = getattr(theirs, part)
            same = theirs == value
        if not same:
            changed = [f"--{o.replace('_', '-')}" for o in RESUME_OPTIONS if o not in ("resume", "progress")]
            raise CheckpointError(f"--resume {str(folder)!r}: --{name.replace('_', '-')} {_shown(value)} differs from the "
                                  f"run's {_shown(theirs)}; the run goes on with its own options ({CONFIG_NAME}), and "
                                  f"--resume changes only {', '.join(changed[:-1])} and {changed[-1]}")


def _shown(value: Any) -> str:
    return " ".join(map(str, value)) if isinstance(value, (tuple, list)) else str(value)


def _segment_settings(folder: Path, config: TrainConfig, eval_every: int | None, terrains: str | None) -> TrainConfig:
    """``config`` with the evaluation schedule and the worlds' mix the resumed segment trains with:
    those given, else the last segment's (``wall_time.jsonl``), else the run's own."""
    segments = segment_totals(folder)[2]
    last = segments[-1] if segments else {}
    if eval_every is not None:
        check_int("eval_every", eval_every, 0)
        if eval_every != last.get("eval_every", config.evaluation_interval):
            print(f"snakenav train: evaluating every {eval_every} steps from here on (the last segment's schedule: "
                  f"{last.get('eval_every', config.evaluation_interval)})", file=sys.stderr)
    elif "eval_every" in last:
        eval_every = int(last["eval_every"])
    if eval_every is not None and eval_every != config.evaluation_interval:
        config = replace(config, eval_every=eval_every)
    if terrains is not None and config.terrains is None:
        raise CheckpointError(f"--resume {str(folder)!r} --terrains {terrains!r}: the run trains on one task "
                              f"(--friction {config.task.friction}); only a run trained with --terrains can "
                              f"change its worlds")
    current = last.get("terrains", config.terrains)
    if terrains is not None and terrains != current:
        print(f"snakenav train: drawing the worlds from --terrains {terrains} from here on (the last segment's: "
              f"{current})", file=sys.stderr)
    mix = terrains if terrains is not None else current
    return config if mix == config.terrains else replace(config, terrains=mix)  # replace() checks the spec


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
            save_checkpoint(folder, model, vec, venv, config.keep_replay)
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
    set_rng_states(model, venv, saved["rng"])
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
    mix = meta.get("terrains")
    if mix and config.terrains != mix.get("spec"):  # a curriculum stage: the mix from now on, and the history
        history = meta.setdefault("terrains_history", [{"from_step": 0, "spec": mix["spec"]}])
        history.append({"from_step": int(model.num_timesteps), "spec": config.terrains})
        meta["terrains"] = {**mix, "spec": config.terrains, "worlds": venv.mix.describe()}
    model.snakenav_meta = meta
    model.set_logger(_logger(folder, int(model.num_timesteps)))
    print(f"snakenav train: resuming {str(folder)!r} from {ckpt.name} ({saved['num_timesteps']} steps) "
          f"to {config.steps}", file=sys.stderr)
    return _learn(config, folder, model, vec, venv)


def _load_checkpoint(ckpt: Path, config: TrainConfig, venv):
    """(model, VecNormalize or None, saved info) of one checkpoint (CheckpointError naming the
    damaged file): a model built from the run's config, with the checkpoint's state put in."""
    saved = read_checkpoint(ckpt, config.normalize_reward)
    model, vec = _model_for(config, venv)
    apply_checkpoint(model, vec, saved)
    model.snakenav_meta = dict(saved["state"].get("meta") or {})
    return model, vec, saved


__all__ = ["TrainConfig", "run_train", "resume_train", "save_checkpoint", "latest_checkpoint", "CheckpointError",
           "segment_totals"]
