"""``snakenav sweep``: the pre-training sensing sweep over the phase and its calibration (:mod:`snakenav.experiments.sweep`)."""

from __future__ import annotations

from ..experiments.sweep import SweepConfig, run_sweep

Config = SweepConfig
HELP = "pre-training sensing sweep over the phase Phi (H1, H2, turning; Figure 2a) and calibration"


def run(config: SweepConfig) -> None:
    run_sweep(config)
