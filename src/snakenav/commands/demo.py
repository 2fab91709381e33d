"""``snakenav demo``: the main job on built-in defaults, with its figures (:mod:`snakenav.experiments.demo`)."""

from __future__ import annotations

from ..experiments.demo import DemoConfig, run_demo

Config = DemoConfig
HELP = "the main job on built-in defaults: slithering, steering and sidewinding, with figures"


def run(config: DemoConfig) -> None:
    run_demo(config)
