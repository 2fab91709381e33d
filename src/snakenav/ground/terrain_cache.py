"""Generated terrains, generated once and kept on disk: the cache of ``snakenav train --terrains``.

A generated terrain is a pure function of its generator, seed and parameters, so each one is
stored under a key made of exactly those (``<generator>-seed<S>-<hash>.npz``, the hash of the
parameters with the generator's defaults filled in).  A later request with the same generator,
seed and parameters loads the file (seconds instead of the generation); a request with any
parameter changed gets another key and is generated anew.  Each file also records the
parameters it was made with, and a file whose record does not match its key (written by another
version, truncated, edited) is rebuilt, never trusted.

The cache lives in ``$SNAKENAV_TERRAIN_CACHE``, or ``~/.cache/snakenav/terrains``.  Files are
written to a temporary name and renamed, so a killed run leaves no half file.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..run_folders import atomic_file
from . import generators
from .mesh import MeshReport, TriangleMesh

CACHE_FORMAT = "snakenav-terrain-cache-1"
CACHE_ENV = "SNAKENAV_TERRAIN_CACHE"

GENERATORS: dict[str, Callable[..., TriangleMesh]] = {
    "asphalt": generators.asphalt,
    "gravel-sand": generators.gravel_sand,
    "mars": generators.mars,
}


def cache_dir() -> Path:
    """The cache folder: ``$SNAKENAV_TERRAIN_CACHE`` or ``~/.cache/snakenav/terrains``."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "snakenav" / "terrains"


def _plain(value: Any) -> Any:
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer, int)) and not isinstance(value, bool):
        return int(value)
    return value


def resolved_params(generator: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
    """The generator's keyword arguments (all but the seed) with its defaults filled in:
    what a cached terrain depends on.  ValueError for an unknown generator or parameter."""
    if generator not in GENERATORS:
        raise ValueError(f"unknown terrain generator {generator!r}; choose from {sorted(GENERATORS)}")
    sig = inspect.signature(GENERATORS[generator]).parameters
    known = {k: p.default for k, p in sig.items() if k != "seed"}
    unknown = sorted(set(params or {}) - set(known))
    if unknown:
        raise ValueError(f"the {generator} generator has no parameter {unknown[0]!r}; its parameters: "
                         f"{', '.join(known)}")
    return {k: _plain((params or {}).get(k, v)) for k, v in known.items()}


def _record(generator: str, seed: int, params: dict[str, Any] | None) -> dict[str, Any]:
    return {"format": CACHE_FORMAT, "generator": generator, "seed": int(seed),
            "params": resolved_params(generator, params)}


def cache_key(generator: str, seed: int, params: dict[str, Any] | None = None) -> str:
    """The file stem of a generated terrain: generator, seed and a hash of its parameters."""
    digest = hashlib.sha256(json.dumps(_record(generator, seed, params), sort_keys=True).encode()).hexdigest()[:16]
    return f"{generator}-seed{int(seed)}-{digest}"


def _path(generator: str, seed: int, params: dict[str, Any] | None, folder: Path | None) -> Path:
    return (Path(folder) if folder is not None else cache_dir()) / f"{cache_key(generator, seed, params)}.npz"


def _holds(path: Path, record: dict[str, Any]) -> bool:
    """Whether cache file ``path`` records ``record`` (its other members are not read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["record"])) == record
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def _read(path: Path, record: dict[str, Any]) -> TriangleMesh | None:
    """The mesh of cache file ``path`` if it holds ``record``'s terrain, else None (rebuild it)."""
    try:
        vertices, faces, face_class, names, held = read_cache_file(path)
    except (OSError, ValueError):
        return None
    if held != record:
        return None
    return TriangleMesh(vertices=vertices, faces=faces, face_class=face_class.astype(np.int32), class_names=names,
                        report=MeshReport(source=f"{record['generator']}(seed={record['seed']}) [cache]",
                                          n_vertices_in=int(vertices.shape[0]), n_faces_in=int(faces.shape[0])))


def read_cache_file(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...], dict[str, Any]]:
    """(vertices, faces, face_class, class_names, record) of a terrain cache file, for
    ``--terrain FILE.npz``; ValueError where ``path`` is not one."""
    try:
        with np.load(path, allow_pickle=False) as data:
            record = json.loads(str(data["record"]))
            if not isinstance(record, dict) or record.get("format") != CACHE_FORMAT:
                raise ValueError(f"not a {CACHE_FORMAT} file")
            return (np.array(data["vertices"], dtype=np.float64), np.array(data["faces"], dtype=np.int64),
                    np.array(data["face_class"], dtype=np.int64), tuple(str(n) for n in data["class_names"]), record)
    except KeyError as exc:
        raise ValueError(f"not a snakenav terrain cache file (no {exc})") from None
    except (json.JSONDecodeError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"not a snakenav terrain cache file ({exc})") from None


def cache_path(generator: str, seed: int, params: dict[str, Any] | None = None, folder: Path | None = None) -> Path:
    """The cache file of a generated terrain (made by :func:`cached_terrain` if it is missing or
    holds another record), usable wherever a terrain file is (``--terrain FILE.npz``)."""
    path = _path(generator, seed, params, folder)
    if not (path.is_file() and _holds(path, _record(generator, seed, params))):
        cached_terrain(generator, seed, params, folder)
    return path


def cached_terrain(generator: str, seed: int, params: dict[str, Any] | None = None,
                   folder: Path | None = None) -> tuple[TriangleMesh, bool]:
    """The terrain of ``generator`` (``asphalt``, ``gravel-sand``, ``mars``) at ``seed`` with ``params``
    (the generator's keyword arguments; its defaults elsewhere), from the cache or generated
    into it.  Returns (mesh, from_cache)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"a terrain seed must be an integer >= 0, got {seed!r}")
    record = _record(generator, seed, params)
    path = _path(generator, seed, params, folder)
    if path.is_file():
        mesh = _read(path, record)
        if mesh is not None:
            return mesh, True
    mesh = GENERATORS[generator](int(seed), **{k: tuple(v) if isinstance(v, list) else v
                                              for k, v in record["params"].items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as fh:
        np.savez(fh, vertices=mesh.vertices, faces=mesh.faces, face_class=mesh.face_class,
                 class_names=np.array(mesh.class_names, dtype=str), record=np.array(json.dumps(record, sort_keys=True)))
    return mesh, False


__all__ = ["CACHE_ENV", "CACHE_FORMAT", "GENERATORS", "cache_dir", "cache_key", "cache_path", "cached_terrain",
           "read_cache_file",
           "resolved_params"]
