"""Rasters of grounds for figures: friction-map materials and terrain elevation on pixel grids.

Both use the engine's own compiled lookups (the friction map's ``material_at`` and the mesh
grid's nearest-face search), so a figure shows what the snakes feel.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .courts import material_grid
from .grid_query import mesh_nearest
from .terrain import surface_heights

__all__ = ["pixel_axes", "court_raster", "elevation_raster", "classes_at"]


def pixel_axes(xlim, ylim, pixels: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres (xs (nx,), ys (ny,)) [m] of square pixels covering the box, ``pixels``
    along its longer side."""
    w, h = xlim[1] - xlim[0], ylim[1] - ylim[0]
    step = max(w, h) / max(int(pixels), 2)
    nx, ny = max(2, int(round(w / step)) + 1), max(2, int(round(h / step)) + 1)
    return np.linspace(xlim[0], xlim[1], nx), np.linspace(ylim[0], ylim[1], ny)


def court_raster(fmap, xlim, ylim, pixels: int = 400):
    """(xs (nx,), ys (ny,), material index (ny, nx) into fmap.materials) over the box [m]."""
    xs, ys = pixel_axes(xlim, ylim, pixels)
    return xs, ys, material_grid(fmap, xs[None, :], ys[:, None])


@njit(cache=True)
def _faces_near(ground, pts, out):
    for i in range(pts.shape[0]):
        out[i] = mesh_nearest(ground, pts[i, 0], pts[i, 1], pts[i, 2])[1]


def elevation_raster(ground, xlim=None, ylim=None, pixels: int = 400):
    """(xs, ys, z (ny, nx) [m] (NaN: no surface), class index (ny, nx) (-1: none)) of a
    grid-indexed terrain (:class:`~snakenav.ground.grid.MeshGround`) over the box [m]
    (default: the mesh's footprint)."""
    fd = ground.face_data
    xlim = xlim or (float(fd[:, 12].min()), float(fd[:, 13].max()))
    ylim = ylim or (float(fd[:, 14].min()), float(fd[:, 15].max()))
    xs, ys = pixel_axes(xlim, ylim, pixels)
    gx, gy = np.meshgrid(xs, ys)
    z = surface_heights(ground, gx, gy)
    return xs, ys, z, _top_classes(ground, gx, gy, z)


def _top_classes(ground, x, y, z) -> np.ndarray:
    """Class index (-1: none) of the face just under each surface point (x, y, z) (z NaN: no surface)."""
    cls = np.full(z.shape, -1, dtype=np.int64)
    ok = np.isfinite(z)
    if ok.any():
        pts = np.ascontiguousarray(np.column_stack([x[ok], y[ok], z[ok] + 1e-6]))
        face = np.empty(len(pts), dtype=np.int64)
        _faces_near(ground.arrays(), pts, face)
        cls[ok] = np.where(face >= 0, ground.face_class[np.maximum(face, 0)], -1)
    return cls


def classes_at(ground, x, y) -> np.ndarray:
    """Friction class index (-1: no surface) of the top face under each point (x, y) [m] of a
    grid-indexed terrain."""
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    return _top_classes(ground, x, y, surface_heights(ground, x, y))
