"""``snakenav demo``: the main job on built-in defaults, with its figures and 3D views
(:mod:`snakenav.experiments.demo`, :mod:`snakenav.viewer`)."""

from __future__ import annotations

from pathlib import Path

from ..experiments.demo import DemoConfig, run_demo
from ..viewer.html import ThreeMissing, find_three
from ..viewer.view import ViewConfig, run_view

Config = DemoConfig
HELP = "the main job on built-in defaults: slithering, steering and sidewinding, with figures"


def _write_view(folder: Path) -> None:
    run_view(ViewConfig(run_folder=str(folder)))


def run(config: DemoConfig) -> None:
    write_view = None
    if config.views:
        try:
            find_three()
            write_view = _write_view
        except ThreeMissing as exc:
            print(f"views skipped: {exc}")
    run_demo(config, write_view=write_view)
