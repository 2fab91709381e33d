"""``snakenav simulate``: open-loop gaits as one batch, into a run folder (:mod:`snakenav.experiments.simulate`)."""

from __future__ import annotations

from ..experiments.simulate import SimulateConfig, run_simulate

Config = SimulateConfig
HELP = "run open-loop gaits (a grid of lifts x phases as one batch) and write a run folder"


def run(config: SimulateConfig) -> None:
    run_simulate(config)
