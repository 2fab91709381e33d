"""``snakenav train``: a target-reaching policy (PPO, SAC or TQC) on the batched navigation env, resumable
(:mod:`snakenav.rl.train`)."""

from __future__ import annotations

import sys

from ..rl.checkpoint_files import CheckpointError
from ..rl.train import TrainConfig, run_train
from ..run_folders import InputError

Config = TrainConfig
HELP = "train a target-reaching policy (PPO, SAC or TQC) on the batched navigation env (resumable)"


def run(config: TrainConfig) -> None:
    try:
        folder = run_train(config, argv=sys.argv[1:])
    except CheckpointError as exc:
        raise InputError(str(exc)) from exc
    print(f"snakenav train: wrote {folder}")
