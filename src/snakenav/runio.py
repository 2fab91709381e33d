"""Run folders: one folder per command run, with its config, version and git commit.

A run folder holds ``config.json`` (the command's full typed config, the snakenav version
and the git commit of the source tree) next to the results (``.npz`` arrays, ``.csv``
tables, figures).  Folders are never silently overwritten.
"""

from __future__ import annotations

import csv
import json
import math
import platform
import shutil
import subprocess
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

CONFIG_NAME = "config.json"


class RunFolderExists(FileExistsError):
    """The run folder exists and is not empty, and overwriting was not asked for."""


class InputError(ValueError):
    """An input file (terrain, heightmap) cannot be read or used; the message says why.

    The CLI reports it as a usage error (exit status 2).
    """


def package_version(name: str = "snakenav") -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def git_commit(where: str | Path | None = None) -> str:
    """``git rev-parse HEAD`` of the repository holding ``where`` (default: this package).

    A ``+dirty`` suffix marks uncommitted changes to tracked files; ``unknown`` when git or
    the repository is not available (an installed wheel).
    """
    where = Path(where) if where is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "") if head else "unknown"


def provenance() -> dict[str, Any]:
    """Version, commit, time and library versions recorded with every run."""
    return {
        "snakenav_version": package_version(),
        "git_commit": git_commit(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "numpy": package_version("numpy"),
        "numba": package_version("numba"),
    }


def create_run_folder(path: str | Path, overwrite: bool = False) -> Path:
    """Create the run folder ``path`` and return it.

    An existing empty folder is used as is.  A non-empty one is refused unless
    ``overwrite``; even then only a previous run folder (one holding ``config.json``) is
    cleared, so that ``--out ~ --overwrite`` cannot delete an unrelated folder.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunFolderExists(f"run folder {str(path)!r} exists and is not a folder")
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise RunFolderExists(
                f"run folder {str(path)!r} exists and is not empty; pass --overwrite to replace it "
                f"or choose another --out")
        if not (path / CONFIG_NAME).is_file():
            raise RunFolderExists(
                f"refusing to overwrite {str(path)!r}: it is not a snakenav run folder (no {CONFIG_NAME})")
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no NaN/inf
    if isinstance(value, Path):
        return str(value)
    return value


def write_config(folder: str | Path, command: str, config: Mapping[str, Any],
                 extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``config.json``: the command, its full config and the provenance."""
    data = {"command": command, "config": dict(config), **provenance()}
    if extra:
        data.update(extra)
    out = Path(folder) / CONFIG_NAME
    out.write_text(json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n")
    return out


def read_config(folder: str | Path) -> dict[str, Any]:
    return json.loads((Path(folder) / CONFIG_NAME).read_text())


def write_npz(folder: str | Path, name: str, **arrays: Any) -> Path:
    """Compressed ``name`` (.npz) of the given arrays."""
    out = Path(folder) / name
    np.savez_compressed(out, **{k: np.asarray(v) for k, v in arrays.items()})
    return out


def write_csv(folder: str | Path, name: str, rows: Iterable[Mapping[str, Any]],
              columns: list[str] | None = None) -> Path:
    """A CSV table, one row per mapping; columns default to the first row's keys."""
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    out = Path(folder) / name
    with out.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="raise")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _format_cell(row[k]) for k in columns})
    return out


def read_csv(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def _format_cell(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


__all__ = ["RunFolderExists", "create_run_folder", "write_config", "read_config", "write_npz",
           "write_csv", "read_csv", "git_commit", "package_version", "provenance"]
