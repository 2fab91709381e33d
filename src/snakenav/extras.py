"""Optional and heavy dependencies, imported where they are first needed, through one helper
that names what to install when one is missing.

    PPO = require("stable_baselines3", "PPO")     # instead of a function-local import
    plt = require("matplotlib.pyplot")

Everything else snakenav imports at the top of its modules; these stay out of the start-up of
every command (``snakenav --help`` would otherwise pay PyTorch's two seconds) and out of an
install without their extra.
"""

from __future__ import annotations

import importlib
from typing import Any

# top-level package -> the extra of pyproject.toml that installs it (None: a core dependency,
# imported late only because it is slow to import)
EXTRAS: dict[str, str | None] = {
    "torch": "rl", "stable_baselines3": "rl", "sb3_contrib": "rl", "gymnasium": "rl", "safetensors": "rl",
    "tensorboard": "rl", "ray": "ray", "optuna": "tune", "sklearn": "tune", "numba_cuda": "cuda", "rasterio": "geo", "imageio_ffmpeg": "viz",
    "elastica": "test", "websocket": "test", "matplotlib": None, "scipy": None, "trimesh": None, "tqdm": None,
    "PIL": None,
}


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def install_hint(package: str) -> str:
    extra = EXTRAS.get(package)
    return f"pip install 'snakenav[{extra}]'" if extra else f"pip install {package}"


def require(module: str, name: str | None = None) -> Any:
    """The module ``module`` (or its attribute or submodule ``name``), imported now; a missing
    package is a :class:`MissingExtra` naming its install command."""
    root = module.split(".")[0]
    if root not in EXTRAS:
        raise ValueError(f"{root!r} is not an optional dependency of snakenav ({sorted(EXTRAS)})")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] != root:
            raise
        raise MissingExtra(f"{module} is needed here and is not installed: {install_hint(root)}") from None
    if name is None:
        return mod
    try:
        return getattr(mod, name)
    except AttributeError:
        return importlib.import_module(f"{module}.{name}")


__all__ = ["require", "MissingExtra", "EXTRAS", "install_hint"]
