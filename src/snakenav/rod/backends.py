"""The engine backends ("cpu": the numba CPU driver, "cuda": the numba-cuda driver) and the
process's default one: ``$SNAKENAV_BACKEND`` (read here, once) or :func:`set_backend`.  A batch
can also name its backend (:func:`snakenav.rod.batch.engine_batch`)."""

from __future__ import annotations

import os

from ..jit import PRECISIONS, check_precision, cuda_module

BACKENDS = ("cpu", "cuda")
_backend = [os.environ.get("SNAKENAV_BACKEND", "cpu") or "cpu"]


def check_backend(name: str) -> str:
    """``name`` if it is an engine backend, else a clear error."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    return name


def set_backend(name: str) -> None:
    """Choose the engine backend of this process: "cpu" or "cuda" (checked to be usable now)."""
    check_backend(name)
    if name == "cuda":
        cuda_module()  # a clear error where CUDA cannot run
    _backend[0] = name
    os.environ["SNAKENAV_BACKEND"] = name  # worker processes inherit it


def get_backend() -> str:
    """The engine backend of this process (``set_backend``; default "cpu", or $SNAKENAV_BACKEND)."""
    return check_backend(_backend[0])


# the engine's working precision of this process: "float64" (the default) or "float32"
_precision = [os.environ.get("SNAKENAV_PRECISION", "float64") or "float64"]


def set_precision(name: str) -> None:
    """Choose the engine precision of this process ("float64" or "float32"): the models built
    afterwards without a ``precision`` (:func:`snakenav.rod.model.build_model`) take it."""
    check_precision(name)
    _precision[0] = name
    os.environ["SNAKENAV_PRECISION"] = name  # worker processes inherit it


def get_precision() -> str:
    """The engine precision of this process (``set_precision``; default "float64", or $SNAKENAV_PRECISION)."""
    p = _precision[0]
    if p not in PRECISIONS:
        raise ValueError(f"SNAKENAV_PRECISION must be one of {', '.join(PRECISIONS)}, got {p!r}")
    return p
