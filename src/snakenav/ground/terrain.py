"""Heights under points of a grid-indexed triangle terrain (for placing snakes on it)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _heights(ground, xs, ys, out):
    x0, y0, inv_cell, nx, ny = ground[0], ground[1], ground[2], ground[3], ground[4]
    cell_count, cell_faces, face_data = ground[6], ground[7], ground[8]
    for k in range(xs.shape[0]):
        x = xs[k]
        y = ys[k]
        ix = int(math.floor((x - x0) * inv_cell))
        iy = int(math.floor((y - y0) * inv_cell))
        best = -math.inf
        if 0 <= ix < nx and 0 <= iy < ny:
            c = iy * nx + ix
            for m in range(cell_count[c]):
                f = cell_faces[c, m]
                ax, ay, az = face_data[f, 0], face_data[f, 1], face_data[f, 2]
                bx, by, bz = face_data[f, 3], face_data[f, 4], face_data[f, 5]
                cx, cy, cz = face_data[f, 6], face_data[f, 7], face_data[f, 8]
                det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
                if abs(det) < 1e-300:
                    continue  # vertical face: no height
                l1 = ((by - cy) * (x - cx) + (cx - bx) * (y - cy)) / det
                l2 = ((cy - ay) * (x - cx) + (ax - cx) * (y - cy)) / det
                l3 = 1.0 - l1 - l2
                eps = -1e-12
                if l1 >= eps and l2 >= eps and l3 >= eps:
                    z = l1 * az + l2 * bz + l3 * cz
                    if z > best:
                        best = z
        out[k] = best if best > -math.inf else math.nan


def surface_heights(mesh_ground, x, y) -> np.ndarray:
    """Highest terrain surface above or below each (x, y) [m]; NaN where there is none."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    shape = np.broadcast(x, y).shape
    xs = np.ascontiguousarray(np.broadcast_to(x, shape).ravel())
    ys = np.ascontiguousarray(np.broadcast_to(y, shape).ravel())
    out = np.empty(xs.shape[0])
    _heights(mesh_ground.arrays(), xs, ys, out)
    return out.reshape(shape)
