"""Raw terrain scans as a contact surface: the upper layer, resampled, with its holes filled.

A stereo or lidar scan is not a terrain surface as the contact needs it: it has data holes (the
stereo shadow behind rocks, the rover's own footprint), and overlapping wedges from different
image pairs that put two or three layers a few millimetres to centimetres apart over the same
ground. A snake crawling into a hole falls through it; an element between two layers gets
contact normals from both sides and is flagged. :func:`top_surface` turns such a scan into a
height field that the contact handles:

- **upper layer**: the surface height at each sample of a regular grid of spacing
  ``resolution`` is the highest face above that point (where layers overlap, the top one, which
  is what a body lying on the ground touches); vertical faces give no height;
- **holes**: samples with no face above them are filled with the harmonic (Laplace)
  interpolation of the observed heights around them (the smoothest surface that meets the
  observed ground at the hole's rim; zero-slope at the patch's border), so a snake crosses a
  hole on a plausible ground instead of falling through; ``fill_holes=False`` leaves them out
  (holes in the mesh, as in the scan);
- **friction class**: each grid cell takes the class of the top face at its centre (filled
  cells: ``default_class``).

The result is an ordinary :class:`~snakenav.ground.mesh.TriangleMesh` (two triangles per grid
cell), so everything downstream is unchanged. What was done is returned as a
:class:`ScanSurfaceReport` (``snakenav terrain info --surface top`` prints it).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from ..extras import require
from .generators import heightfield_to_mesh
from .mesh import MeshError, TriangleMesh

SURFACES = ("raw", "top")
# largest height field top_surface builds (samples); 4 m x 4 m at 5 mm is 641 k
MAX_SAMPLES = 16_000_000


@dataclass(frozen=True)
class ScanSurfaceReport:
    """What :func:`top_surface` did. Counts are grid samples unless said otherwise."""

    resolution: float  # grid spacing [m]
    nx: int
    ny: int
    n_observed: int  # samples with a face above or below them
    n_filled: int  # samples in holes, filled by harmonic interpolation (0 with fill_holes=False)
    n_holes: int  # connected hole regions (4-neighbour)
    largest_hole_m2: float  # area of the largest hole region [m^2]
    n_overlap: int  # samples with two or more layers more than `layer_gap` apart
    layer_gap: float  # [m]
    max_layer_spread: float  # largest height difference between the top and the lowest layer at one sample [m]
    n_faces_in: int  # faces of the scan
    n_faces: int  # faces of the resampled surface

    def as_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        n = self.nx * self.ny
        return (f"top surface resampled at {self.resolution * 1e3:.3g} mm ({self.nx} x {self.ny} samples, "
                f"{self.n_faces_in} faces in, {self.n_faces} out): {100.0 * self.n_observed / n:.1f} % observed, "
                f"{100.0 * self.n_filled / n:.1f} % filled in {self.n_holes} hole(s) (largest "
                f"{self.largest_hole_m2:.3g} m^2), {100.0 * self.n_overlap / n:.1f} % under overlapping layers "
                f"(more than {self.layer_gap * 1e3:.3g} mm apart; largest spread {self.max_layer_spread * 1e3:.3g} mm)")


def _check_resolution(resolution) -> float:
    if isinstance(resolution, bool) or not isinstance(resolution, (int, float)) or not math.isfinite(resolution) \
            or resolution <= 0:
        raise ValueError(f"surface resolution must be a finite number > 0 [m], got {resolution!r}")
    return float(resolution)


@njit(cache=True)
def _raster(tri, x0, y0, h, nx, ny, top, bottom, face):
    for f in range(tri.shape[0]):
        ax, ay, az = tri[f, 0, 0], tri[f, 0, 1], tri[f, 0, 2]
        bx, by, bz = tri[f, 1, 0], tri[f, 1, 1], tri[f, 1, 2]
        cx, cy, cz = tri[f, 2, 0], tri[f, 2, 1], tri[f, 2, 2]
        det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
        if abs(det) < 1e-18:
            continue  # vertical (or degenerate) in plan view: no height
        i0 = max(0, int(math.ceil((min(ax, bx, cx) - x0) / h - 1e-9)))
        i1 = min(nx - 1, int(math.floor((max(ax, bx, cx) - x0) / h + 1e-9)))
        j0 = max(0, int(math.ceil((min(ay, by, cy) - y0) / h - 1e-9)))
        j1 = min(ny - 1, int(math.floor((max(ay, by, cy) - y0) / h + 1e-9)))
        for j in range(j0, j1 + 1):
            y = y0 + j * h
            for i in range(i0, i1 + 1):
                x = x0 + i * h
                l1 = ((by - cy) * (x - cx) + (cx - bx) * (y - cy)) / det
                l2 = ((cy - ay) * (x - cx) + (ax - cx) * (y - cy)) / det
                l3 = 1.0 - l1 - l2
                if l1 >= -1e-9 and l2 >= -1e-9 and l3 >= -1e-9:
                    z = l1 * az + l2 * bz + l3 * cz
                    if not (z <= top[j, i]):  # NaN or lower
                        top[j, i] = z
                        face[j, i] = f
                    if not (z >= bottom[j, i]):
                        bottom[j, i] = z


def _layers(mesh: TriangleMesh, xs: np.ndarray, ys: np.ndarray):
    """Top and bottom face height over each grid sample (NaN: none), and the top face's index."""
    nx, ny = xs.size, ys.size
    top = np.full((ny, nx), np.nan)
    bottom = np.full((ny, nx), np.nan)
    face = np.full((ny, nx), -1, dtype=np.int64)
    _raster(np.ascontiguousarray(mesh.triangles()), float(xs[0]), float(ys[0]), float(xs[1] - xs[0]), nx, ny,
            top, bottom, face)
    return top, bottom, face


def harmonic_fill(z: np.ndarray) -> np.ndarray:
    """``z`` (ny, nx) with its NaN samples replaced by the harmonic interpolation of the others:
    each filled sample is the mean of its 4-neighbours (fewer at the border: zero normal slope
    there), the finite samples fixed. Raises MeshError when no sample is finite."""
    coo_matrix = require("scipy.sparse", "coo_matrix")
    spsolve = require("scipy.sparse.linalg", "spsolve")

    z = np.array(z, dtype=np.float64)
    unknown = ~np.isfinite(z)
    if not unknown.any():
        return z
    if unknown.all():
        raise MeshError("the scan has no height anywhere on the grid: nothing to fill holes from")
    ny, nx = z.shape
    idx = np.full(z.shape, -1, dtype=np.int64)
    idx[unknown] = np.arange(int(unknown.sum()))
    rows, cols, vals = [], [], []
    rhs = np.zeros(int(unknown.sum()))
    deg = np.zeros(int(unknown.sum()))
    uj, ui = np.nonzero(unknown)
    me = idx[uj, ui]
    for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        j, i = uj + dj, ui + di
        inside = (j >= 0) & (j < ny) & (i >= 0) & (i < nx)
        deg[inside] += 1.0  # the border: fewer neighbours, zero normal slope
        jj, ii, m = j[inside], i[inside], me[inside]
        nb = idx[jj, ii]
        free = nb >= 0
        rows.append(m[free])
        cols.append(nb[free])
        vals.append(-np.ones(int(free.sum())))
        np.add.at(rhs, m[~free], z[jj[~free], ii[~free]])
    n = rhs.size
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(deg)
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    z[unknown] = spsolve(A, rhs)
    return z


def _hole_regions(unknown: np.ndarray) -> tuple[int, int]:
    """(number of 4-connected regions of ``unknown``, samples in the largest)."""
    label = require("scipy.ndimage", "label")

    lab, n = label(unknown)
    if n == 0:
        return 0, 0
    return int(n), int(np.bincount(lab.ravel())[1:].max())


def top_surface(mesh: TriangleMesh, resolution: float = 0.01, fill_holes: bool = True,
                default_class: str = "anisotropic", layer_gap: float = 0.005) -> tuple[TriangleMesh, ScanSurfaceReport]:
    """The upper layer of ``mesh`` resampled on a regular grid of spacing ``resolution`` [m] over
    its footprint, holes filled (``fill_holes``) by harmonic interpolation (module docstring).

    ``layer_gap`` [m]: two heights over one sample further apart than this count as overlapping
    layers in the report (a vertical wall's rim is not one: walls give no height).
    Returns the surface and a :class:`ScanSurfaceReport`.
    """
    h = _check_resolution(resolution)
    lo, hi = mesh.bounds
    nx = int(math.floor((hi[0] - lo[0]) / h + 1e-9)) + 1
    ny = int(math.floor((hi[1] - lo[1]) / h + 1e-9)) + 1
    if nx < 2 or ny < 2:
        raise MeshError(f"surface resolution {h:g} m is coarser than the terrain's footprint "
                        f"({hi[0] - lo[0]:.3g} m x {hi[1] - lo[1]:.3g} m)")
    if nx * ny > MAX_SAMPLES:
        raise MeshError(f"surface resolution {h:g} m gives {nx} x {ny} samples over the terrain's footprint "
                        f"({hi[0] - lo[0]:.3g} m x {hi[1] - lo[1]:.3g} m), more than {MAX_SAMPLES:,}; crop the "
                        f"scan or choose a coarser resolution")
    xs = lo[0] + h * np.arange(nx)
    ys = lo[1] + h * np.arange(ny)
    top, bottom, face = _layers(mesh, xs, ys)
    observed = np.isfinite(top)
    if not observed.any():
        raise MeshError(f"the terrain has no face that is not vertical: no surface to resample ({mesh.report.source})")
    spread = np.where(observed, top - bottom, 0.0)
    unknown = ~observed
    n_holes, largest = _hole_regions(unknown)
    z = harmonic_fill(top) if fill_holes else top
    # friction class per grid cell: the top face at the cell's centre (the corner sample's face
    # nearest to it, of the four); filled cells: the default class
    names = list(mesh.class_names)
    default = default_class
    if default not in names:
        names.append(default)
    fcls = np.where(face >= 0, mesh.face_class[np.maximum(face, 0)], names.index(default))
    cell = fcls[:-1, :-1].copy()
    for c in (fcls[1:, 1:], fcls[:-1, 1:], fcls[1:, :-1]):  # any observed corner beats a filled one
        take = (face[:-1, :-1] < 0) & (c != names.index(default))
        cell[take] = c[take]
    out = heightfield_to_mesh(z, x0=float(xs[0]), y0=float(ys[0]), dx=h, class_map=cell, class_names=names,
                              source=f"{mesh.report.source} (top surface, {h * 1e3:.3g} mm)")
    report = ScanSurfaceReport(
        resolution=h, nx=nx, ny=ny, n_observed=int(observed.sum()), n_filled=int(unknown.sum()) if fill_holes else 0,
        n_holes=n_holes, largest_hole_m2=largest * h * h, n_overlap=int((spread > layer_gap).sum()),
        layer_gap=float(layer_gap), max_layer_spread=float(spread.max()), n_faces_in=mesh.n_faces,
        n_faces=out.n_faces)
    return out, report


__all__ = ["SURFACES", "ScanSurfaceReport", "top_surface", "harmonic_fill"]
