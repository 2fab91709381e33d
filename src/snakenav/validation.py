"""Checks of config values and the CLI metadata of config fields, in one place.

Every check raises :class:`InvalidValue` (a ``ValueError``; for a value of the wrong type also a
``TypeError``) whose message names the field and the value, and returns the value converted
(``float`` or ``int``), so a ``__post_init__`` reads as a list of checks.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np


class InvalidValue(ValueError):
    """A config value outside its domain; the message names the field and the value."""


class InvalidType(InvalidValue, TypeError):
    """A config value of the wrong type (a string or a bool where a number belongs)."""


def opt(help: str, **kw: Any) -> dict[str, Any]:
    """The ``metadata`` of a config field: its ``--help`` text and argparse settings (``metavar``,
    ``choices``, ``positional``, ``option``; see :mod:`snakenav.cli`)."""
    return {"help": help, **kw}


def _is_number(value: Any) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def check_real(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite real number."""
    if not _is_number(value):
        raise InvalidType(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise InvalidValue(f"{name} must be a finite number, got {value!r}")
    return float(value)


def check_range(name: str, value: Any, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """``value`` as a float if it is finite and within [lo, hi] (``lo_open`` / ``hi_open``: the
    bound itself is excluded)."""
    v = check_real(name, value)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise InvalidValue(f"{name} must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise InvalidValue(f"{name} must be {'<' if hi_open else '<='} {hi:g}, got {value!r}")
    return v


def check_positive(name: str, value: Any) -> float:
    """``value`` as a float if it is a finite number > 0."""
    return check_range(name, value, lo=0.0, lo_open=True)


def check_int(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool) within [lo, hi]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidType(f"{name} must be an integer{f' >= {lo}' if lo is not None else ''}, got {value!r}")
    if lo is not None and value < lo:
        raise InvalidValue(f"{name} must be an integer >= {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise InvalidValue(f"{name} must be an integer <= {hi}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, choices: Iterable[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise InvalidValue(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


__all__ = ["InvalidValue", "InvalidType", "opt", "check_real", "check_range", "check_positive", "check_int",
           "check_choice"]
