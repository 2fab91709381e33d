"""The ``snakenav`` entry point (``snakenav COMMAND [options]``, ``python -m snakenav``): the
commands, their registry and the runner live in :mod:`snakenav.commands`."""

from __future__ import annotations

import sys

from .commands import (
    ENGINE_COMMANDS,
    RESUME_HINTS,
    SUBCOMMANDS,
    Subcommand,
    add_config_options,
    build_parser,
    config_from_options,
    main,
)

__all__ = ["main", "build_parser", "config_from_options", "add_config_options", "SUBCOMMANDS", "ENGINE_COMMANDS",
           "RESUME_HINTS", "Subcommand"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
