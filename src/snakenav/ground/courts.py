"""The paper's heterogeneous friction courts as named friction-map presets.

A court is data: a base material and regions whose parameters are linear combinations of named
sizes, all in units of the snake length L.  :func:`court` turns one into a
:class:`~snakenav.config.FrictionMap` in metres.  The four courts (Zhang et al., heterogeneous
courts, origin at the centre):

========  =====================  ===============================================  ==================
court     base (elsewhere)       regions                                          sizes (default, L)
========  =====================  ===============================================  ==================
court-I   isotropic              anisotropic disc of radius ``radius`` at (0, 0)  radius = 3
court-II  anisotropic            isotropic disc of radius ``radius`` at (0, 0)    radius = 3
court-III isotropic              anisotropic strip along X, |y| <= half_width     half_width = 1.5
court-IV  anisotropic            two isotropic strips along Y, centred at         centre = 3,
                                 x = -centre and x = +centre, each ``width`` wide width = 2
========  =====================  ===============================================  ==================

The paper gives the sizes of court I (radius 3 L); the strips of courts III and IV are our
choice (documented in docs/terrains.md): a strip as wide as the disc's radius for III, and for
IV two strips of width 2 L whose inner edges lie 2 L from the centre, so that a snake starting
at the origin meets one within a few body lengths in either x direction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from ..config import FrictionClass, FrictionMap, Region
from .plane import friction_map_arrays, material_at

__all__ = ["COURTS", "COURT_LENGTH", "CourtPreset", "court", "court_names", "material_grid",
           "material_names_at"]

COURT_LENGTH = 0.8  # L [m]: the unit of every court size


@dataclass(frozen=True)
class CourtPreset:
    """A court as data.

    base: material where no region lies; regions: tuple of (kind, params, material) with the
    kinds of :class:`~snakenav.config.Region`, each parameter a mapping {size name:
    coefficient} ({} is 0), i.e. its value in L is sum(coefficient * size); later regions win.
    sizes: default size of each name [L]; summary: one line for help texts.
    """

    base: str
    regions: tuple
    sizes: Mapping[str, float]
    summary: str


_preset = CourtPreset


COURTS: Mapping[str, CourtPreset] = {
    "court-I": _preset(
        "isotropic",
        (("disc", ({}, {}, {"radius": 1.0}), "anisotropic"),),
        {"radius": 3.0},
        "anisotropic disc of radius 3 L at the centre, isotropic elsewhere"),
    "court-II": _preset(
        "anisotropic",
        (("disc", ({}, {}, {"radius": 1.0}), "isotropic"),),
        {"radius": 3.0},
        "isotropic disc of radius 3 L at the centre, anisotropic elsewhere"),
    "court-III": _preset(
        "isotropic",
        (("strip_x", ({"half_width": -1.0}, {"half_width": 1.0}), "anisotropic"),),
        {"half_width": 1.5},
        "anisotropic strip along X (|y| <= 1.5 L), isotropic elsewhere"),
    "court-IV": _preset(
        "anisotropic",
        (("strip_y", ({"centre": -1.0, "width": -0.5}, {"centre": -1.0, "width": 0.5}), "isotropic"),
         ("strip_y", ({"centre": 1.0, "width": -0.5}, {"centre": 1.0, "width": 0.5}), "isotropic")),
        {"centre": 3.0, "width": 2.0},
        "isotropic strips along Y (2 L wide, at x = \u00b13 L), anisotropic elsewhere"),
}


def court_names() -> tuple[str, ...]:
    return tuple(COURTS)


def _lookup(name: str) -> str:
    if name in COURTS:
        return name
    for key in COURTS:  # forgive case: court-i, COURT-IV
        if key.lower() == str(name).lower():
            return key
    raise ValueError(f"unknown court {name!r}; choose from {list(COURTS)}")


def court(name: str, length: float = COURT_LENGTH, froude: float = 0.1, period: float = 1.0,
          gravity: float | None = None, **sizes: float) -> FrictionMap:
    """The friction map of court ``name`` (court-I .. court-IV) in metres.

    ``sizes`` override the court's sizes, in units of L (e.g. ``court("court-I", radius=2)``);
    ``length`` is L [m]; the two materials are ``FrictionClass.preset`` at ``froude`` for the
    snake of that length, gait ``period`` and ``gravity`` (the same rule as uniform maps and mesh
    faces, :func:`snakenav.config.friction_scale`).
    """
    key = _lookup(name)
    preset = COURTS[key]
    unknown = set(sizes) - set(preset.sizes)
    if unknown:
        raise ValueError(f"{key} has no size(s) {sorted(unknown)}; its sizes are {sorted(preset.sizes)}")
    values = {**preset.sizes, **{k: float(v) for k, v in sizes.items()}}
    for k, v in values.items():
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{key} size {k} must be a finite number > 0 (in L), got {v!r}")
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be > 0 m, got {length!r}")
    regions = tuple(
        Region(kind, tuple(length * sum(c * values[s] for s, c in p.items()) for p in params), material)
        for kind, params, material in preset.regions)
    extra = {} if gravity is None else {"gravity": float(gravity)}
    materials = tuple(FrictionClass.preset(m, froude=froude, length=length, period=period, **extra)
                      for m in ("anisotropic", "isotropic"))
    return FrictionMap(materials=materials, base=preset.base, regions=regions, name=key)


@njit(cache=True)
def _classes(base, regions, xs, ys, out):
    for k in range(xs.shape[0]):
        out[k] = material_at(base, regions, xs[k], ys[k])


def material_grid(fmap: FrictionMap, x, y) -> np.ndarray:
    """Material index (into ``fmap.materials``) at points (x, y) [m], any broadcastable shapes.

    Uses the engine's compiled lookup (:func:`snakenav.ground.plane.material_at`).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    shape = np.broadcast(x, y).shape
    xs = np.ascontiguousarray(np.broadcast_to(x, shape).ravel())
    ys = np.ascontiguousarray(np.broadcast_to(y, shape).ravel())
    _, base, regions = friction_map_arrays(fmap)
    out = np.empty(xs.shape[0], dtype=np.int64)
    _classes(int(base), regions, xs, ys, out)
    return out.reshape(shape)


def material_names_at(fmap: FrictionMap):
    """A callable f(x, y) -> material names, for assigning mesh faces from a friction map
    (``load_mesh(..., materials=material_names_at(fmap))``)."""
    names = np.array([m.name for m in fmap.materials], dtype=object)

    def names_at(x, y):
        return names[material_grid(fmap, x, y)]

    return names_at
