"""``snakenav sensing-check``: ground recognition while navigating, and the court I step response (:mod:`snakenav.experiments.sensing_check`)."""

from __future__ import annotations

from ..experiments.sensing_check import SensingCheckConfig, run_check

Config = SensingCheckConfig
HELP = "accuracy of ground recognition (H1 vs H_s) while navigating, and the court I H1 step response"


def run(config: SensingCheckConfig) -> None:
    run_check(config)
