"""The ``snakenav`` commands: one module per command, each holding its ``Config`` (the typed
config the CLI builds its options from), ``run(config)`` and ``HELP`` (nested commands such as
``snakenav terrain generate``: ``SUBCOMMANDS``, name -> :class:`Subcommand`), and nothing else.

The library (config, run folders, sensing, ground, rod, control, rl, experiments, plots,
viewer) never imports this package; :mod:`snakenav.cli` builds the parser from it, and the
import contract in ``pyproject.toml`` (``[tool.importlinter]``) is checked by the test suite.
"""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class Subcommand:
    """One entry of a command module's ``SUBCOMMANDS``: its config class, runner, help and description."""

    Config: type
    run: Any
    HELP: str
    description: str = ""


__all__ = ["Subcommand"]
