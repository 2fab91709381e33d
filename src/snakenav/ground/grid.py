"""Uniform-grid index of a triangle terrain: the faces near each cell of an x-y grid, in the
fixed-capacity tables the compiled contact queries read (:mod:`.grid_query`: the nearest face and
the contact; :mod:`.grid_cache`: the per-element candidate cache the engine uses).


`build_grid` puts every face in each cell of a uniform x-y grid that its bounding box, inflated
by the search radius `margin`, overlaps. Cells have a fixed capacity (a dense (n_cells, capacity)
table, as a GPU wants it); a cell that would overflow raises `GridOverflowError`, faces are never
dropped. Any face within 3D distance `margin` of a point is then in the list of the point's cell
(its horizontal distance is no larger), so the grid query returns exactly what a search over all
faces restricted to that distance returns; `brute_force_query` is that search, the test oracle.


Layout of the `ground` tuple returned by `MeshGround.arrays()`:

    (x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class, class_mu,
     cell_bound, cell_top)

x0, y0 float: lower-left corner of the indexed region [m]; inv_cell float: 1 / cell size [1/m];
nx, ny int: cells along x and y; cutoff float: search radius = margin [m];
cell_count (nx*ny,) int32: faces in each cell, cell id = iy * nx + ix;
cell_faces (nx*ny, capacity) int32: face ids of each cell (in order of cell_bound),
-1 padding;
face_data (F, 18) float64: per face the vertices a, b, c (x, y, z each), the unit outward normal
(3) and the bounding box (xmin, xmax, ymin, ymax, zmin, zmax) [m];
face_class (F,) int32 friction class per face; class_mu (C, 3) float64 (mu_f, mu_b, mu_t) per class;
cell_bound (nx*ny, capacity) float64: per cell entry a lower bound of the distance from any point
of the cell to the face (entries sorted by it, +inf padding): the query stops at the first bound
above its search limit;
cell_top (nx*ny,) float64: the highest z of the faces listed in each cell (-inf where none): a
point more than `margin` above it has no face within `margin` (status 2 at once).

"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass

import numpy as np

from .mesh import SNAKE_RADIUS, TriangleMesh, friction_table

__all__ = ["DEFAULT_MARGIN", "TIE", "TINY", "DEFAULT_SKIN", "SKIN_PER_RADIUS", "GridOverflowError", "MeshGround",
           "GridStats", "MeshArrays", "build_grid", "grid_stats", "placeholder_mesh"]

#: soft penalty contact) still finds its face instead of tunnelling through the surface.
DEFAULT_MARGIN = 2.0 * SNAKE_RADIUS
TIE = 1e-9  # distances closer than this [m] are a tie between faces
TINY = 1e-12  # below this |p - q| [m] the face normal is used
_FACE_DATA_WIDTH = 18
#: Move [m] an element may make before its cached candidate list is rebuilt (the list holds the
#: faces within d_min + 2 skin of where it was built). Exactness does not depend on it, speed does.
SKIN_PER_RADIUS = 0.1
DEFAULT_SKIN = SKIN_PER_RADIUS * SNAKE_RADIUS  # the engine uses SKIN_PER_RADIUS x the snake's radius


#: The `ground` tuple of the mesh queries, field by field (layout in the module docstring).
MeshArrays = namedtuple("MeshArrays", ["x0", "y0", "inv_cell", "nx", "ny", "cutoff", "cell_count",
                                       "cell_faces", "face_data", "face_class", "class_mu", "cell_bound",
                                       "cell_top"])


def placeholder_mesh() -> MeshArrays:
    """Mesh arrays of the engine's types that index nothing (the ground is a plane)."""
    return MeshArrays(0.0, 0.0, 1.0, 1, 1, 0.0, np.zeros(1, np.int32), np.full((1, 1), -1, np.int32),
                      np.zeros((1, _FACE_DATA_WIDTH)), np.zeros(1, np.int32), np.zeros((1, 3)),
                      np.full((1, 1), np.inf), np.full(1, -np.inf))


class GridOverflowError(RuntimeError):
    """A grid cell needs more face slots than the capacity (no face is ever dropped)."""

    def __init__(self, cell, count, capacity, n_overflowing):
        self.cell, self.count, self.capacity, self.n_overflowing = cell, count, capacity, n_overflowing
        super().__init__(
            f"grid cell (ix={cell[0]}, iy={cell[1]}) holds {count} faces but the capacity is "
            f"{capacity} ({n_overflowing} cells overflow); use capacity >= {count}, "
            f"capacity=None (automatic) or a smaller cell_size"
        )


@dataclass(frozen=True, eq=False)
class MeshGround:
    """A terrain indexed for contact. Build with `build_grid`; pass `arrays()` to the kernels.

    x0, y0: lower-left corner of the indexed region [m]; cell_size [m]; nx, ny: cells;
    capacity: face slots per cell; margin: search radius [m]; cell_count (nx*ny,) int32;
    cell_faces (nx*ny, capacity) int32; face_data (F, 18) float64 (see module docstring);
    face_class (F,) int32; class_mu (C, 3) float64 (mu_f, mu_b, mu_t); class_names (C,).
    """

    x0: float
    y0: float
    cell_size: float
    nx: int
    ny: int
    capacity: int
    margin: float
    cell_count: np.ndarray
    cell_faces: np.ndarray
    face_data: np.ndarray
    face_class: np.ndarray
    class_mu: np.ndarray
    class_names: tuple[str, ...]
    cell_bound: np.ndarray | None = None  # (nx*ny, capacity) lower bound of |p - face| in the cell
    cell_top: np.ndarray | None = None  # (nx*ny,) highest z of the faces listed in each cell (-inf: none)

    @property
    def region(self) -> tuple[float, float, float, float]:
        """Indexed region (xmin, xmax, ymin, ymax) [m]; outside it the query returns status 1."""
        return (self.x0, self.x0 + self.nx * self.cell_size,
                self.y0, self.y0 + self.ny * self.cell_size)

    @property
    def n_faces(self) -> int:
        return int(self.face_data.shape[0])

    def arrays(self) -> MeshArrays:
        """The `ground` tuple for `mesh_query` (layout in the module docstring)."""
        return MeshArrays(float(self.x0), float(self.y0), float(1.0 / self.cell_size), int(self.nx),
                int(self.ny), float(self.margin), self.cell_count, self.cell_faces,
                self.face_data, self.face_class, self.class_mu, self.cell_bound, self.cell_top)


@dataclass(frozen=True)
class GridStats:
    """Occupancy of a grid (faces per cell)."""

    nx: int
    ny: int
    n_cells: int
    cell_size: float
    capacity: int
    n_faces: int
    max_faces_per_cell: int
    mean_faces_per_cell: float
    mean_faces_per_nonempty_cell: float
    n_empty_cells: int
    fill_ratio: float  # mean faces per cell / capacity
    memory_bytes: int

    def as_dict(self) -> dict:
        return asdict(self)


def _face_data(mesh: TriangleMesh) -> np.ndarray:
    tri = mesh.triangles()
    n = mesh.face_normals()
    data = np.empty((mesh.n_faces, _FACE_DATA_WIDTH), dtype=np.float64)
    data[:, 0:9] = tri.reshape(-1, 9)
    data[:, 9:12] = n
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    data[:, 12], data[:, 13] = lo[:, 0], hi[:, 0]
    data[:, 14], data[:, 15] = lo[:, 1], hi[:, 1]
    data[:, 16], data[:, 17] = lo[:, 2], hi[:, 2]
    return data


def build_grid(
    mesh: TriangleMesh,
    cell_size: float | None = None,
    capacity: int | None = None,
    margin: float = DEFAULT_MARGIN,
    class_mu=None,
    max_entries: int = 400_000_000,
) -> MeshGround:
    """Index `mesh` in a uniform x-y grid of fixed capacity.

    cell_size [m]: default max(margin, median x-y extent of a face). capacity: face slots per
    cell; None takes the largest count needed; a smaller one raises `GridOverflowError` naming
    the fullest cell. margin [m]: search radius of the query, must exceed the element radius plus
    the largest expected penetration (default 1.5 R). class_mu: (C, 3) (mu_f, mu_b, mu_t) per
    entry of mesh.class_names, default from `friction_table`. max_entries bounds the table size.
    """
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin must be finite and > 0, got {margin}")
    if class_mu is None:
        class_mu = friction_table(mesh.class_names)
    class_mu = np.ascontiguousarray(class_mu, dtype=np.float64)
    if class_mu.shape != (len(mesh.class_names), 3):
        raise ValueError(f"class_mu must have shape ({len(mesh.class_names)}, 3), got {class_mu.shape}")
    if not np.all(np.isfinite(class_mu)) or np.any(class_mu < 0):
        raise ValueError("class_mu must be finite and non-negative")
    data = _face_data(mesh)
    xmin, xmax, ymin, ymax = data[:, 12], data[:, 13], data[:, 14], data[:, 15]
    if cell_size is None:
        extent = np.maximum(xmax - xmin, ymax - ymin)
        cell_size = max(float(margin), float(np.median(extent)))
    cell_size = float(cell_size)
    if not (np.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size must be finite and > 0, got {cell_size}")

    x0 = float(xmin.min()) - margin
    y0 = float(ymin.min()) - margin
    nx = max(1, int(math.ceil((float(xmax.max()) + margin - x0) / cell_size)))
    ny = max(1, int(math.ceil((float(ymax.max()) + margin - y0) / cell_size)))
    # The inflation exceeds margin by a hair so that rounding in locating a point's cell can
    # never hide a face within `margin` of it.
    grow = margin + 1e-6 * cell_size
    ix0 = np.clip(np.floor((xmin - grow - x0) / cell_size).astype(np.int64), 0, nx - 1)
    ix1 = np.clip(np.floor((xmax + grow - x0) / cell_size).astype(np.int64), 0, nx - 1)
    iy0 = np.clip(np.floor((ymin - grow - y0) / cell_size).astype(np.int64), 0, ny - 1)
    iy1 = np.clip(np.floor((ymax + grow - y0) / cell_size).astype(np.int64), 0, ny - 1)
    wx, wy = ix1 - ix0 + 1, iy1 - iy0 + 1
    per_face = wx * wy
    total = int(per_face.sum())
    face = np.repeat(np.arange(mesh.n_faces, dtype=np.int64), per_face)
    local = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(per_face) - per_face, per_face)
    cell = (iy0[face] + local // wx[face]) * nx + (ix0[face] + local % wx[face])
    del local
    # Within a cell, faces are sorted by a lower bound of their distance to any point of the
    # cell (the x-y gap between the cell and the face's bounding box): the query stops at the
    # first face whose bound exceeds its current search limit.  The result does not depend on
    # the order (every skipped face is provably farther than the limit).
    cx0 = x0 + (cell % nx) * cell_size
    cy0 = y0 + (cell // nx) * cell_size
    gx = np.maximum(np.maximum(xmin[face] - (cx0 + cell_size), cx0 - xmax[face]), 0.0)
    gy = np.maximum(np.maximum(ymin[face] - (cy0 + cell_size), cy0 - ymax[face]), 0.0)
    bound = np.sqrt(gx * gx + gy * gy) * (1.0 - 1e-12) - 1e-12  # round down: a true lower bound
    del gx, gy, cx0, cy0
    order = np.lexsort((face, bound, cell))
    cell, face, bound = cell[order], face[order], bound[order]
    del order
    counts = np.bincount(cell, minlength=nx * ny)
    needed = int(counts.max())
    if capacity is None:
        capacity = max(1, needed)
    capacity = int(capacity)
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    if needed > capacity:
        worst = int(np.argmax(counts))
        raise GridOverflowError((worst % nx, worst // nx), needed, capacity,
                                int(np.sum(counts > capacity)))
    if nx * ny * capacity > max_entries:  # checked before allocating the tables
        raise ValueError(
            f"grid table of {nx}x{ny} cells x {capacity} slots exceeds max_entries={max_entries}; "
            f"use a larger cell_size"
        )
    cell_faces = np.full((nx * ny, capacity), -1, dtype=np.int32)
    first = np.cumsum(counts) - counts
    slot = np.arange(total, dtype=np.int64) - first[cell]
    cell_faces[cell, slot] = face
    cell_bound = np.full((nx * ny, capacity), np.inf)
    cell_bound[cell, slot] = bound
    # the highest point of the faces listed in each cell: a point more than the search radius
    # above it has no face within that radius (the queries' shortcut for lifted elements)
    cell_top = np.full(nx * ny, -np.inf)
    np.maximum.at(cell_top, cell, data[face, 17])
    return MeshGround(
        x0=x0, y0=y0, cell_size=cell_size, nx=nx, ny=ny, capacity=capacity, margin=float(margin),
        cell_count=counts.astype(np.int32), cell_faces=cell_faces, face_data=data,
        face_class=np.ascontiguousarray(mesh.face_class, dtype=np.int32), class_mu=class_mu,
        class_names=tuple(mesh.class_names), cell_bound=cell_bound, cell_top=cell_top,
    )


def grid_stats(ground: MeshGround) -> GridStats:
    """Occupancy statistics of `ground`'s grid."""
    c = ground.cell_count
    nonempty = c[c > 0]
    memory = sum(a.nbytes for a in (ground.cell_count, ground.cell_faces, ground.face_data,
                                    ground.face_class, ground.class_mu))
    return GridStats(
        nx=ground.nx, ny=ground.ny, n_cells=int(c.size), cell_size=ground.cell_size,
        capacity=ground.capacity, n_faces=ground.n_faces, max_faces_per_cell=int(c.max()),
        mean_faces_per_cell=float(c.mean()),
        mean_faces_per_nonempty_cell=float(nonempty.mean()) if nonempty.size else 0.0,
        n_empty_cells=int(np.sum(c == 0)), fill_ratio=float(c.mean() / ground.capacity),
        memory_bytes=int(memory),
    )
