"""``snakenav view``: a self-contained 3D viewer (HTML) of a run folder (:mod:`snakenav.viewer`)."""

from __future__ import annotations

from ..viewer.view import ViewConfig, run_view

Config = ViewConfig
HELP = "write a self-contained 3D viewer (HTML) of a simulate, reach or sweep run folder"


def run(config: ViewConfig) -> None:
    run_view(config)
