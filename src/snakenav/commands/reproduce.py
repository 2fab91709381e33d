"""``snakenav reproduce``: the paper's experiments as resumable stages, and a report
(:mod:`snakenav.experiments.reproduce`)."""

from __future__ import annotations

from ..experiments.reproduce import ReproduceConfig, reproduce
from . import main

Config = ReproduceConfig
HELP = "rerun the paper's experiments as resumable stages and write report.md / report.html beside the paper's numbers"


def run(config: ReproduceConfig) -> None:
    root = reproduce(config, run_command=main)  # each stage runs as the command a user would type
    print(f"snakenav reproduce: wrote {root / 'report.md'} and {root / 'report.html'}"
          + (f"; published them with the figures in {config.publish}" if config.publish else ""))
