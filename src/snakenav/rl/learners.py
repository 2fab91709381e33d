"""The learners of ``snakenav train``: Stable-Baselines3's PPO and SAC, and sb3-contrib's TQC.

:func:`build_model` makes a fresh model of a :class:`~snakenav.rl.train.TrainConfig` on a
VecEnv.  PPO collects rollouts of ``n_envs x n_steps`` periods and takes ``n_epochs`` passes
over them; SAC and TQC collect ``train_freq`` steps of all ``n_envs`` snakes (one engine
call per step), store them in a replay buffer and take ``gradient_steps`` updates of
``batch_size`` transitions after each collection (the update ratio is ``gradient_steps /
(train_freq x n_envs)`` updates per transition).  TQC (Kuznetsov et al. 2020) is SAC with
``n_critics`` distributional critics of ``n_quantiles`` quantiles each, of which the
``top_quantiles_to_drop`` largest per critic are left out of the target: the truncation
curbs the over-estimation that makes SAC's values and then its policy drift.

Episodes that end at the time limit are truncated, not terminated: the env reports
``TimeLimit.truncated`` and the replay buffer bootstraps those transitions
(``handle_timeout_termination``).
"""

from __future__ import annotations

import math
from typing import Any

from ..extras import require

ALGORITHMS = ("ppo", "sac", "tqc")
OFF_POLICY = ("sac", "tqc")
# the settings each learner reads from TrainConfig, for the model card and TensorBoard
SHARED = ("n_envs", "batch_size", "learning_rate", "gamma", "net_arch", "normalize_reward", "seed")
PPO_ONLY = ("n_steps", "n_epochs", "gae_lambda", "clip_range", "vf_coef", "max_grad_norm", "target_kl",
            "log_std_init", "ent_coef")
OFF_POLICY_ONLY = ("buffer_size", "learning_starts", "tau", "train_freq", "gradient_steps", "ent_coef_init",
                   "ent_coef_floor", "target_entropy", "n_critics", "policy_ema")
TQC_ONLY = ("n_quantiles", "top_quantiles_to_drop")
# defaults that differ by learner (None in TrainConfig: the learner's own); the entropy coefficient
# starts at 0.05, not SB3's 1.0: on both flat grounds SAC then reached the held-out grid's peak
# in 6000-8000 steps instead of 12 000-18 000 (docs/results/learning.md)
DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"n_envs": 64, "batch_size": 4096, "net_arch": (64, 64), "normalize_reward": True},
    "sac": {"n_envs": 16, "batch_size": 256, "net_arch": (256, 256), "normalize_reward": False,
            "buffer_size": 1_000_000, "learning_starts": 1000, "tau": 0.005, "train_freq": 1, "gradient_steps": 4,
            "n_critics": 2, "ent_coef_init": 0.05, "policy_ema": 0.0},
    "tqc": {"n_envs": 16, "batch_size": 256, "net_arch": (256, 256), "normalize_reward": False,
            "buffer_size": 1_000_000, "learning_starts": 1000, "tau": 0.005, "train_freq": 1, "gradient_steps": 4,
            "n_critics": 2, "ent_coef_init": 0.05, "n_quantiles": 25, "top_quantiles_to_drop": 2, "policy_ema": 0.0},
}

# how an episode ends at a reached target (TaskSpec.on_success), by learner: PPO keeps the paper's
# end; the off-policy learners go on toward a new target, because a success that ends the episode
# is the one transition their bootstrapped values do not inflate, and with it every SAC and TQC run
# on isotropic ground collapsed after its peak; with "retarget" none did (docs/results/learning.md)
ON_SUCCESS = {"ppo": "end", "sac": "retarget", "tqc": "retarget"}


def settings(config) -> dict[str, Any]:
    """The learner's settings of ``config`` (those it reads, resolved), for the model card and TensorBoard."""
    names = SHARED + (PPO_ONLY if config.algo == "ppo" else OFF_POLICY_ONLY) + (
        TQC_ONLY if config.algo == "tqc" else ())
    out = {"algo": config.algo}
    for name in names:
        value = getattr(config, name)
        out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _ent_coef(config) -> str:
    """SB3's ent_coef argument: learnt (towards ``target_entropy``) from ``ent_coef_init``."""
    return f"auto_{config.ent_coef_init:g}"


def build_model(config, env):
    """A fresh Stable-Baselines3 model of ``config`` (its ``algo``) on ``env`` (a VecEnv, or its VecNormalize)."""
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch)}
    common = {"learning_rate": config.learning_rate, "batch_size": config.batch_size, "gamma": config.gamma,
              "seed": config.seed, "device": "cpu", "verbose": 0}
    if config.algo == "ppo":
        PPO = require("stable_baselines3", "PPO")

        policy_kwargs["log_std_init"] = config.log_std_init
        return PPO("MlpPolicy", env, n_steps=config.n_steps, n_epochs=config.n_epochs, gae_lambda=config.gae_lambda,
                   clip_range=config.clip_range, ent_coef=config.ent_coef, vf_coef=config.vf_coef,
                   max_grad_norm=config.max_grad_norm, target_kl=config.target_kl, policy_kwargs=policy_kwargs,
                   **common)
    off = {"buffer_size": config.buffer_size, "learning_starts": config.learning_starts, "tau": config.tau,
           "train_freq": (config.train_freq, "step"), "gradient_steps": config.gradient_steps,
           "ent_coef": _ent_coef(config),
           "target_entropy": "auto" if config.target_entropy is None else float(config.target_entropy),
           "replay_buffer_kwargs": {"handle_timeout_termination": True}}
    policy_kwargs["n_critics"] = config.n_critics
    if config.algo == "sac":
        SAC = require("stable_baselines3", "SAC")

        return SAC("MlpPolicy", env, policy_kwargs=policy_kwargs, **off, **common)
    TQC = require("sb3_contrib", "TQC")

    policy_kwargs["n_quantiles"] = config.n_quantiles
    return TQC("MlpPolicy", env, top_quantiles_to_drop_per_net=config.top_quantiles_to_drop,
               policy_kwargs=policy_kwargs, **off, **common)


def floor_entropy(model, floor: float | None) -> None:
    """Keep a learnt entropy coefficient at or above ``floor`` (SAC, TQC; after each update)."""
    if floor is None or getattr(model, "log_ent_coef", None) is None:
        return
    torch = require("torch")

    with torch.no_grad():
        model.log_ent_coef.clamp_(min=math.log(floor))


__all__ = ["ALGORITHMS", "OFF_POLICY", "DEFAULTS", "build_model", "settings", "floor_entropy"]
