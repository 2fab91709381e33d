"""The type of a nested command (``snakenav terrain generate`` ...), in a neutral module: the
experiment modules declare their commands with it without importing the CLI."""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class Subcommand:
    """One entry of a module's own ``SUBCOMMANDS``: its config class, runner, help and description."""

    Config: type
    run: Any
    HELP: str
    description: str = ""


__all__ = ["Subcommand"]
