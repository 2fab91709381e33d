"""Uniform-grid index of a triangle terrain and the compiled contact query.

`build_grid` puts every face in each cell of a uniform x-y grid that its bounding box, inflated
by the search radius `margin`, overlaps. Cells have a fixed capacity (a dense (n_cells, capacity)
table, as a GPU wants it); a cell that would overflow raises `GridOverflowError`, faces are never
dropped. Any face within 3D distance `margin` of a point is then in the list of the point's cell
(its horizontal distance is no larger), so the grid query returns exactly what a search over all
faces restricted to that distance returns; `brute_force_query` is that search, the test oracle.

`mesh_query(ground, px, py, pz, radius) -> (nx, ny, nz, gap, mu_f, mu_b, mu_t, status)` is one
scalar njit function (no allocation, arrays and scalars only) so that the same source can be
compiled by numba-cuda. Its semantics:

- nearest point q over the faces within distance `margin` of p (exact closest point on each
  triangle, `closest_point_on_triangle`); faces whose distances are within `TIE` (1e-9 m) of the
  minimum (e.g. the two faces of an edge nearest to p) are told apart by |(p - q) . n_face| /
  |p - q|, the face most aligned with p - q winning (at an edge this gives the sign of the edge
  pseudo-normal n_1 + n_2), then the lowest face id. This rule does not depend on the order in
  which faces are visited, so grid and brute force agree exactly;
- the outward side is the side the nearest face's normal points to. With d = |p - q|:
  normal = (p - q)/d if p is on the outward side, (q - p)/d if behind the face (an element centre
  that sank below the surface: the normal still points out of the terrain); signed distance
  s = +d or -d; when d <= TINY the face normal and s = (p - q) . n_face are used.
  gap = s - radius (negative: penetration);
- (mu_f, mu_b, mu_t) from the nearest face's friction class;
- status 0: contact data valid; 1: (px, py) outside the indexed region (or not finite);
  2: no face within `margin`. For status 1 and 2 the normal is (0, 0, 1), gap = +inf, mu = 0.
  Elements that sink deeper than `margin` are therefore lost: choose margin > radius + the
  largest penetration expected.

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

Per-element candidate cache (`cached_nearest_hot` / `cached_nearest_rebuild`, used by the
engine): an element moves far less than a triangle per time step, so each element keeps the
faces near its position p0 at its last full search, sorted by their distance d_g(p0), the unit
gradient of each of those distances at p0, and lb, a value such that every face of p0's cell
that is not listed has d_g(p0) >= lb. After a move by delta = |p - p0|, d_g(p) >= d_g(p0) -
delta (triangle inequality) for every face, and for a listed face d_g(p) >= d_g(p0) + g . (p -
p0) (the distance to a triangle, a convex set, is a convex function of p). Faces not in the
cell's list are farther than the margin from every point of the cell, so while p stays in p0's
cell they never matter. The list therefore contains every face that can be the nearest or tie
with it as long as lb - delta > min(d_min(p) + TIE, margin); the query then evaluates the
listed faces whose bounds do not exceed that threshold (in order of d_g(p0), stopping at the
first whose d_g(p0) - delta does), keeps the tie set as it goes, and applies exactly the rules
above. The condition is checked on every call; when it fails, the cell is searched again (the
search limit seeded by the previous nearest face), the list rebuilt with the faces within
d_min + 2 `skin` and lb the smallest bound of the faces left out (those up to 2 skin beyond the
list are ruled out one by one), so that it typically serves a move of up to 2 skin along the
surface, and an element high above the ground (empty list) serves moves up to its height above
the margin. The result is identical to `mesh_query`'s, not an approximation.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from .mesh import SNAKE_RADIUS, TriangleMesh, friction_table

__all__ = [
    "DEFAULT_MARGIN",
    "TIE",
    "TINY",
    "GridOverflowError",
    "MeshGround",
    "GridStats",
    "build_grid",
    "grid_stats",
    "closest_point_on_triangle",
    "mesh_nearest",
    "brute_force_nearest",
    "mesh_query",
    "brute_force_query",
    "query_points",
    "CACHE_SLOTS",
    "CACHE_F_WIDTH",
    "CACHE_D_WIDTH",
    "DEFAULT_SKIN",
    "SKIN_PER_RADIUS",
    "MeshArrays",
    "placeholder_mesh",
    "new_cache",
    "cached_nearest_hot",
    "cached_nearest_rebuild",
    "contact_from_nearest",
]

#: Default search radius [m]: 2 R, so that an element sinking up to R (a hard landing on the
#: soft penalty contact) still finds its face instead of tunnelling through the surface.
DEFAULT_MARGIN = 2.0 * SNAKE_RADIUS
TIE = 1e-9  # distances closer than this [m] are a tie between faces
TINY = 1e-12  # below this |p - q| [m] the face normal is used
_SLACK = 2e-9  # extra distance [m] kept by the bounding-box rejection (> TIE, rounding)
_INF = math.inf
_FACE_DATA_WIDTH = 18
#: Faces kept per element by the candidate cache (`cached_nearest_hot`).
CACHE_SLOTS = 16
#: Columns of the cache arrays (`new_cache`): cf the count, the face ids and p0's cell; cd the
#: distances at p0, p0, lb and the unit gradient of each listed face's distance at p0.
CACHE_F_WIDTH = CACHE_SLOTS + 2
CACHE_D_WIDTH = 4 * CACHE_SLOTS + 4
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
_PAD = 1e-11  # [m] covers rounding in the cache's distance bounds (<< TIE)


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


# --------------------------------------------------------------------------- compiled kernels


@njit(inline="always")
def closest_point_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point (qx, qy, qz) of triangle abc to p (Ericson, Real-Time Collision Detection,
    sec. 5.1.5: classify p into the Voronoi regions of the vertices, edges and face)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az  # vertex a
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz  # vertex b
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)  # edge ab
        return ax + t * abx, ay + t * aby, az + t * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz  # vertex c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)  # edge ac
        return ax + t * acx, ay + t * acy, az + t * acz
    va = d3 * d6 - d5 * d4
    e43 = d4 - d3
    e56 = d5 - d6
    if va <= 0.0 and e43 >= 0.0 and e56 >= 0.0:
        t = e43 / (e43 + e56)  # edge bc
        return bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
    denom = va + vb + vc
    if denom <= 0.0:  # degenerate triangle (validated meshes have none)
        return ax, ay, az
    v = vb / denom  # interior, barycentric (1 - v - w, v, w)
    w = vc / denom
    return ax + v * abx + w * acx, ay + v * aby + w * acy, az + v * abz + w * acz


@njit(inline="always")
def _face_distance(face_data, f, px, py, pz):
    """(d, align, qx, qy, qz): distance from p to face f, |(p - q) . n_f| / d, closest point q."""
    x, y, z = closest_point_on_triangle(
        px, py, pz, face_data[f, 0], face_data[f, 1], face_data[f, 2], face_data[f, 3],
        face_data[f, 4], face_data[f, 5], face_data[f, 6], face_data[f, 7], face_data[f, 8])
    dx, dy, dz = px - x, py - y, pz - z
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d > TINY:
        align = abs(dx * face_data[f, 9] + dy * face_data[f, 10] + dz * face_data[f, 11]) / d
    else:
        align = 1.0
    return d, align, x, y, z


#: `_face_distance` as a real call, for the searches that are real calls themselves (cell scans,
#: the tie pass, the plain and brute-force queries): each inlined copy of the triangle distance
#: costs about a second of cold compile, and a real call costs nothing where the caller is not
#: inlined (no reference counting). Only the hot list check (`_cache_nearest`) inlines it.
_face_distance_call = njit(_face_distance.py_func)


@njit(inline="always")
def _better_tie(align, f, best_align, best_f):
    """Among faces within TIE of the minimum distance: most aligned with p - q, then lowest id."""
    return best_f < 0 or align > best_align or (align == best_align and f < best_f)


@njit
def mesh_nearest(ground, px, py, pz):
    """(status, face, qx, qy, qz, d): nearest face within the search radius via the grid.

    The result is defined independently of the order of the faces (so the cell lists may be
    ordered for speed): d_min = the smallest distance <= cutoff; among the faces with
    d <= d_min + TIE the one most aligned with p - q wins, then the lowest face id.
    """
    (x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
     class_mu, cell_bound, cell_top) = ground
    fx = (px - x0) * inv_cell
    fy = (py - y0) * inv_cell
    if not (fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny and math.isfinite(pz)):
        return 1, -1, px, py, pz, _INF
    cell = int(fy) * nx + int(fx)
    n = cell_count[cell]
    # Pass 1: the minimum distance, rejecting faces whose bounding box is already too far. The
    # slack (> TIE) keeps every rejected face out of the tie window of the final minimum.
    d_min = _INF
    d_second = _INF
    best_f = -1
    qx, qy, qz = px, py, pz
    limit = cutoff + _SLACK
    for k in range(n):
        if cell_bound[cell, k] > limit:
            break  # this face and all after it are farther than the limit
        f = cell_faces[cell, k]
        ex = max(face_data[f, 12] - px, 0.0, px - face_data[f, 13])
        ey = max(face_data[f, 14] - py, 0.0, py - face_data[f, 15])
        ez = max(face_data[f, 16] - pz, 0.0, pz - face_data[f, 17])
        if ex * ex + ey * ey + ez * ez > limit * limit:
            continue
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff:
            if d < d_min:
                d_second = d_min
                d_min = d
                best_f, qx, qy, qz = f, x, y, z
                limit = d_min + _SLACK
            elif d < d_second:
                d_second = d
    if d_min == _INF:
        return 2, -1, px, py, pz, _INF
    if d_second > d_min + TIE:  # a single face in the tie window: it is the answer
        return 0, best_f, qx, qy, qz, d_min
    # Pass 2: the faces tied with the minimum.
    best_f = -1
    best_d = _INF
    best_align = 0.0
    qx, qy, qz = px, py, pz
    limit = d_min + TIE + _SLACK
    for k in range(n):
        if cell_bound[cell, k] > limit:
            break
        f = cell_faces[cell, k]
        ex = max(face_data[f, 12] - px, 0.0, px - face_data[f, 13])
        ey = max(face_data[f, 14] - py, 0.0, py - face_data[f, 15])
        ez = max(face_data[f, 16] - pz, 0.0, pz - face_data[f, 17])
        if ex * ex + ey * ey + ez * ez > limit * limit:
            continue
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and _better_tie(align, f, best_align, best_f):
            best_f, best_d, best_align, qx, qy, qz = f, d, align, x, y, z
    return 0, best_f, qx, qy, qz, best_d


@njit
def brute_force_nearest(ground, px, py, pz):
    """(status, face, qx, qy, qz, d) as defined in `mesh_nearest`, over all faces (no grid)."""
    (x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
     class_mu, cell_bound, cell_top) = ground
    fx = (px - x0) * inv_cell
    fy = (py - y0) * inv_cell
    if not (fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny and math.isfinite(pz)):
        return 1, -1, px, py, pz, _INF
    d_min = _INF
    for f in range(face_data.shape[0]):
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d < d_min:
            d_min = d
    if d_min == _INF:
        return 2, -1, px, py, pz, _INF
    best_f = -1
    best_d = _INF
    best_align = 0.0
    qx, qy, qz = px, py, pz
    for f in range(face_data.shape[0]):
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and _better_tie(align, f, best_align, best_f):
            best_f, best_d, best_align, qx, qy, qz = f, d, align, x, y, z
    return 0, best_f, qx, qy, qz, best_d


@njit(inline="always")
def _contact(ground, status, f, qx, qy, qz, d, px, py, pz, radius):
    """Normal, gap and friction of the nearest face f (see the module docstring)."""
    return contact_from_nearest(ground[8], ground[9], ground[10], status, f, qx, qy, qz, d,
                                px, py, pz, radius)


@njit(inline="always")
def contact_from_nearest(face_data, face_class, class_mu, status, f, qx, qy, qz, d, px, py, pz,
                         radius):
    """`mesh_query`'s result (nx, ny, nz, gap, mu_f, mu_b, mu_t, status) from `mesh_nearest`'s
    (status, f, qx, qy, qz, d); the arrays are the `ground` entries 8-10."""
    if status != 0:
        return 0.0, 0.0, 1.0, _INF, 0.0, 0.0, 0.0, status
    fnx = face_data[f, 9]
    fny = face_data[f, 10]
    fnz = face_data[f, 11]
    dx, dy, dz = px - qx, py - qy, pz - qz
    s = dx * fnx + dy * fny + dz * fnz
    if d > TINY:
        if s < -1e-9 * d:  # behind the face: inside the terrain
            nx, ny, nz, sd = -dx / d, -dy / d, -dz / d, -d
        else:
            nx, ny, nz, sd = dx / d, dy / d, dz / d, d
    else:
        nx, ny, nz, sd = fnx, fny, fnz, s
    c = face_class[f]
    return nx, ny, nz, sd - radius, class_mu[c, 0], class_mu[c, 1], class_mu[c, 2], 0


@njit
def mesh_query(ground, px, py, pz, radius):
    """(nx, ny, nz, gap, mu_f, mu_b, mu_t, status) of an element of `radius` [m] centred at p.

    Uses the grid; semantics and the `ground` layout are in the module docstring.
    """
    status, f, qx, qy, qz, d = mesh_nearest(ground, px, py, pz)
    return _contact(ground, status, f, qx, qy, qz, d, px, py, pz, radius)


@njit
def brute_force_query(ground, px, py, pz, radius):
    """`mesh_query` over all faces of `ground` (ignores the cell lists): the test oracle."""
    status, f, qx, qy, qz, d = brute_force_nearest(ground, px, py, pz)
    return _contact(ground, status, f, qx, qy, qz, d, px, py, pz, radius)


# --------------------------------------------------------------------------- candidate cache
#
# Speed note: numba turns a tuple of arrays passed into an inlined function that also contains
# a real call into reference-count traffic on every call (~3x the cost of the cached query
# itself, measured). The hot path `cached_nearest_hot` therefore takes the arrays one by one
# and the cold path `cached_nearest_rebuild` is a real call taking the `ground` tuple: unpack
# the tuple once outside the loop, as `_query_many_cached` and the engine do.
#
# Compile-time note: numba's inline="always" works on its own IR, and nested inlining grows
# its cost faster than the code: with every search function inlined into the engine's mesh
# query (four levels deep, each holding copies of `closest_point_on_triangle`) the mesh path
# took about half of the engine's cold compile. The searches that scan a cell
# (`mesh_nearest`, `brute_force_nearest`, `_cache_scan`) and the rare tie pass (`_cache_ties`)
# are therefore real calls; the list check `_cache_nearest` is inlined with one copy of the
# face distance (as a real call inside inlined code it made numba count references of the
# arrays passed in, ~15 % of a query); the searches that are real calls share one real-call
# face distance (`_face_distance_call`), so the mesh engine's cold compile stays below 30 s
# (docs/bench-engine.md). The engine makes the rebuild's real call from its own loop for the
# same reason (`operators.query_mesh`).


def new_cache(n_items: int) -> tuple[np.ndarray, np.ndarray]:
    """Empty candidate caches for `n_items` elements: (cf, cd).

    cf (n_items, CACHE_F_WIDTH) int32: column 0 the number of listed faces (-1: no list),
    then the K = CACHE_SLOTS face ids in order of distance, then the grid cell of p0;
    cd (n_items, CACHE_D_WIDTH) float64: the listed faces' distances to p0, then p0 (3), lb
    (every face of p0's cell that is not listed is at least lb from p0) and, for listed face k,
    the unit gradient of its distance at p0 in columns K + 4 + 3k .. K + 6 + 3k (zero where p0
    lies on the face).
    """
    cf = np.zeros((n_items, CACHE_F_WIDTH), dtype=np.int32)
    cf[:, 0] = -1
    return cf, np.zeros((n_items, CACHE_D_WIDTH))


@njit
def _cache_scan(inv_cell, cutoff, cell_count, cell_faces, face_data, cell_bound, cell,
                px, py, pz, skin, seed, cf, cd, idx):
    """Rebuild element idx's list at p: every face of p's cell with d <= L (+ SLACK), sorted by
    d, where L = min(d_min + 2 skin + TIE + 2 PAD, margin) (`seed`, an upper bound of d_min,
    lowers L from the start). Stores p0 = p, its cell and lb (see the comment at its computation)."""
    K = CACHE_SLOTS
    grow = 2.0 * skin + TIE + 2.0 * _PAD
    reach = 2.0 * skin  # faces up to this much beyond L are ruled out one by one (for lb)
    L = cutoff
    if seed <= cutoff and seed + grow < L:
        L = seed + grow
    m = 0
    evicted = _INF  # the smallest distance of a face dropped from a full list
    rejected = _INF  # the smallest distance bound of the cell's faces left out below
    box2 = _INF  # the smallest squared bounding-box distance of a face left out by its box
    n = cell_count[cell]
    for k in range(n):
        lim = L + _SLACK  # the same slack as `mesh_nearest`: rounding never hides a face
        if cell_bound[cell, k] > lim + reach:  # bounds reach beyond the list: lb serves moves
            rejected = min(rejected, cell_bound[cell, k])  # this entry and all after it (sorted)
            break
        f = cell_faces[cell, k]
        ex = max(face_data[f, 12] - px, 0.0, px - face_data[f, 13])
        ey = max(face_data[f, 14] - py, 0.0, py - face_data[f, 15])
        ez = max(face_data[f, 16] - pz, 0.0, pz - face_data[f, 17])
        e2 = ex * ex + ey * ey + ez * ez
        if e2 > lim * lim:
            box2 = min(box2, e2)
            continue
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d > lim:
            rejected = min(rejected, d)
            continue
        if m == K:  # full: keep the K nearest, remember the nearest one dropped
            if d >= cd[idx, K - 1]:
                evicted = min(evicted, d)
                continue
            evicted = min(evicted, cd[idx, K - 1])
            m -= 1
        j = m
        while j > 0 and cd[idx, j - 1] > d:
            cd[idx, j] = cd[idx, j - 1]
            cf[idx, j + 1] = cf[idx, j]
            for c in range(3):
                cd[idx, K + 4 + 3 * j + c] = cd[idx, K + 1 + 3 * j + c]
            j -= 1
        cd[idx, j] = d
        cf[idx, j + 1] = f
        # the distance to a triangle (a convex set) is a convex function of p, so
        # d_f(p) >= d_f(p0) + g . (p - p0) with g = (p0 - q) / d_f(p0) (0 where p0 is on the face)
        inv = 1.0 / d if d > TINY else 0.0
        cd[idx, K + 4 + 3 * j] = (px - x) * inv
        cd[idx, K + 5 + 3 * j] = (py - y) * inv
        cd[idx, K + 6 + 3 * j] = (pz - z) * inv
        m += 1
        if d <= cutoff and d + grow < L:
            L = d + grow
    # lb: every face of the cell that is not listed was left out by its distance, by its box's
    # distance (<= its distance), by the cell bound (entries sorted) or dropped from a full list
    # (`evicted`); rounding in these bounds is covered by PAD where lb is used. Faces not in the
    # cell's list are farther than margin + 1e-6 cell size from every point of the cell (the
    # grid's inflation in build_grid): `cached_nearest_hot` adds that bound, with no move
    # subtracted while the element stays in the cell. An element high above the ground (no
    # face within the margin) therefore keeps its empty list while it moves less than its
    # height above the margin; before, lb was capped at the margin and it searched every step.
    cf[idx, 0] = m
    cf[idx, K + 1] = cell
    cd[idx, K] = px
    cd[idx, K + 1] = py
    cd[idx, K + 2] = pz
    cd[idx, K + 3] = min(rejected, math.sqrt(box2), evicted)


@njit(inline="always")
def _moved_bound(cd, idx, K, k, ddx, ddy, ddz):
    """A lower bound (less the rounding pad) of listed face k's distance at p0 + (ddx, ddy, ddz):
    d_g(p0) + g . (p - p0), the tangent of the convex distance function at p0. Tighter than
    d_g(p0) - |p - p0| (the bound the list's order gives) when the element slides along the
    surface, which is how elements move."""
    c = K + 4 + 3 * k
    return cd[idx, k] + cd[idx, c] * ddx + cd[idx, c + 1] * ddy + cd[idx, c + 2] * ddz - _PAD


@njit(inline="always")  # inlined into the hot path: the call cost ~15 % of a query (asphalt, crawling)
def _cache_nearest(cutoff, face_data, cf, cd, idx, px, py, pz, delta, lb):
    """(ok, status, face, qx, qy, qz, d) from element idx's list for a point p at most `delta`
    from the list's p0, every face not listed being at least `lb` from p; ok False when the
    list cannot prove the answer (then no result)."""
    K = CACHE_SLOTS
    m = cf[idx, 0]
    ddx = px - cd[idx, K]
    ddy = py - cd[idx, K + 1]
    ddz = pz - cd[idx, K + 2]
    # Pass 1 evaluates the faces the move may have brought within the threshold and keeps the
    # tie set {d <= d_min + TIE} as it goes (its winner by `_better_tie`, whose order does not
    # depend on the faces' order, and its largest d): the answer of `mesh_nearest` without a
    # second pass, unless a new minimum leaves part of the set behind (then pass 2, as there).
    d_min = _INF
    best_f = -1
    best_d = _INF
    best_align = 0.0
    tie_hi = -_INF
    redo = False
    qx, qy, qz = px, py, pz
    thr = cutoff  # a face can matter only if d_g(p) <= min(d_min + TIE, margin)
    n_eval = m
    for k in range(m):
        if cd[idx, k] - delta - _PAD > thr:
            n_eval = k  # this face and all after it: d_g(p) >= d_g(p0) - delta > thr
            break
        if _moved_bound(cd, idx, K, k, ddx, ddy, ddz) > thr:
            continue  # d_g(p) > thr by convexity: no need to evaluate it
        f = cf[idx, k + 1]
        d, align, x, y, z = _face_distance(face_data, f, px, py, pz)
        if d > cutoff:
            continue
        if d < d_min:
            if not (tie_hi <= d + TIE):  # some of the set leaves it
                if d_min > d + TIE:  # all of it: the new face alone
                    best_f = -1
                    tie_hi = -_INF
                else:
                    redo = True
            d_min = d
            thr = min(d_min + TIE, cutoff)
        elif not (d <= d_min + TIE):
            continue
        tie_hi = max(tie_hi, d)
        if _better_tie(align, f, best_align, best_f):
            best_f, best_d, best_align, qx, qy, qz = f, d, align, x, y, z
    if not (lb - _PAD > thr):
        return False, 2, -1, px, py, pz, _INF  # an unlisted face might be within thr
    if d_min == _INF:
        return True, 2, -1, px, py, pz, _INF
    if not redo:
        return True, 0, best_f, qx, qy, qz, best_d
    return _cache_ties(cutoff, face_data, cf, cd, idx, px, py, pz, delta, thr, d_min, n_eval)


@njit
def _cache_ties(cutoff, face_data, cf, cd, idx, px, py, pz, delta, thr, d_min, n_eval):
    """Pass 2 of `_cache_nearest` (rare): the faces tied with the final minimum d_min, the rule
    of `mesh_nearest`. A real call: inlined, its copy of the face distance slowed compiling."""
    K = CACHE_SLOTS
    ddx = px - cd[idx, K]
    ddy = py - cd[idx, K + 1]
    ddz = pz - cd[idx, K + 2]
    best_f = -1
    best_d = _INF
    best_align = 0.0
    qx, qy, qz = px, py, pz
    for k in range(n_eval):
        if cd[idx, k] - delta - _PAD > thr:
            break
        if _moved_bound(cd, idx, K, k, ddx, ddy, ddz) > thr:
            continue
        f = cf[idx, k + 1]
        d, align, x, y, z = _face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and _better_tie(align, f, best_align, best_f):
            best_f, best_d, best_align, qx, qy, qz = f, d, align, x, y, z
    return True, 0, best_f, qx, qy, qz, best_d


#: `_cache_nearest` as a real call, for the rebuild (itself a real call, so no reference
#: counting; rare): one inlined copy fewer of the triangle distance to compile.
_cache_nearest_call = njit(_cache_nearest.py_func)


@njit(inline="always")
def cached_nearest_hot(x0, y0, inv_cell, nx, ny, cutoff, face_data, cell_top, cf, cd, idx, px, py, pz):
    """The hot path of the cached `mesh_nearest`: (ok, status, face, qx, qy, qz, d).

    x0 .. cutoff and face_data are the entries 0-5 and 8 of the `ground` tuple; cf, cd from
    `new_cache`, idx the element's row. ok True: the answer of `mesh_nearest(ground, p)`,
    exactly (outside the region, status 1); ok False: the element's list cannot prove it (no
    list, or lb - delta too small, whatever the move delta), call `cached_nearest_rebuild`.
    """
    fx = (px - x0) * inv_cell
    fy = (py - y0) * inv_cell
    if not (fx >= 0.0 and fx < nx and fy >= 0.0 and fy < ny and math.isfinite(pz)):
        return True, 1, -1, px, py, pz, _INF
    cell = int(fy) * nx + int(fx)
    if pz - cell_top[cell] > cutoff + _SLACK:
        # above every face of its cell by more than the search radius: no face within it (a
        # lifted element; before this test it searched its cell at every step)
        return True, 2, -1, px, py, pz, _INF
    if cf[idx, 0] < 0:
        return False, 2, -1, px, py, pz, _INF
    K = CACHE_SLOTS
    ddx = px - cd[idx, K]
    ddy = py - cd[idx, K + 1]
    ddz = pz - cd[idx, K + 2]
    delta = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz) * (1.0 + 1e-12)  # rounded up
    lb = cd[idx, K + 3] - delta  # the faces of p0's cell that are not listed
    if cell != cf[idx, K + 1]:  # faces outside p0's cell's list: beyond the margin of p0
        lb = min(lb, cutoff + 0.5e-6 / inv_cell - delta)
    return _cache_nearest(cutoff, face_data, cf, cd, idx, px, py, pz, delta, lb)


@njit
def cached_nearest_rebuild(ground, cf, cd, idx, skin, px, py, pz):
    """The cold path of the cached `mesh_nearest` (a real call): search p's cell again, rebuild
    element idx's list at p and answer from it, or by `mesh_nearest` when more than
    CACHE_SLOTS faces are near p. Returns (status, face, qx, qy, qz, d); p inside the region."""
    (x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
     class_mu, cell_bound, cell_top) = ground
    seed = _INF
    if cf[idx, 0] > 0:  # the previous nearest face bounds d_min from above: a tighter search
        seed = _face_distance_call(face_data, cf[idx, 1], px, py, pz)[0]
    cell = int((py - y0) * inv_cell) * nx + int((px - x0) * inv_cell)
    _cache_scan(inv_cell, cutoff, cell_count, cell_faces, face_data, cell_bound, cell,
                px, py, pz, skin, seed, cf, cd, idx)
    ok, st, f, qx, qy, qz, d = _cache_nearest_call(cutoff, face_data, cf, cd, idx, px, py, pz, 0.0,
                                                   cd[idx, CACHE_SLOTS + 3])
    if ok:
        return st, f, qx, qy, qz, d
    cf[idx, 0] = -1  # too many faces near p for the list: the plain search
    return mesh_nearest(ground, px, py, pz)


@njit
def _query_many(ground, points, radius, brute, out, face, status):
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        if brute:
            st, f, qx, qy, qz, d = brute_force_nearest(ground, px, py, pz)
        else:
            st, f, qx, qy, qz, d = mesh_nearest(ground, px, py, pz)
        r = _contact(ground, st, f, qx, qy, qz, d, px, py, pz, radius)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = r[0], r[1], r[2], r[3]
        out[i, 4], out[i, 5], out[i, 6] = r[4], r[5], r[6]
        out[i, 7], out[i, 8], out[i, 9] = qx, qy, qz
        face[i] = f
        status[i] = r[7]


@njit
def _query_many_cached(ground, points, radius, skin, out, face, status, reused):
    (x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
     class_mu, cell_bound, cell_top) = ground
    cf = np.zeros((1, CACHE_F_WIDTH), np.int32)
    cd = np.zeros((1, CACHE_D_WIDTH))
    cf[0, 0] = -1
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        ok, st, f, qx, qy, qz, d = cached_nearest_hot(x0, y0, inv_cell, nx, ny, cutoff, face_data,
                                                      cell_top, cf, cd, 0, px, py, pz)
        reused[i] = ok and st != 1
        if not ok:
            st, f, qx, qy, qz, d = cached_nearest_rebuild(ground, cf, cd, 0, skin, px, py, pz)
        r = contact_from_nearest(face_data, face_class, class_mu, st, f, qx, qy, qz, d,
                                 px, py, pz, radius)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = r[0], r[1], r[2], r[3]
        out[i, 4], out[i, 5], out[i, 6] = r[4], r[5], r[6]
        out[i, 7], out[i, 8], out[i, 9] = qx, qy, qz
        face[i] = f
        status[i] = r[7]


def query_points(ground: MeshGround, points, radius: float, method: str = "grid",
                 skin: float = DEFAULT_SKIN) -> dict:
    """Query many points (N, 3) [m]; method 'grid' (mesh_query), 'brute' (brute_force_query) or
    'cached' (the candidate cache: the points are one element's successive positions, through one
    candidate cache with the given `skin` [m]).

    Returns a dict of arrays: normal (N, 3), gap (N,), mu (N, 3) = (mu_f, mu_b, mu_t),
    status (N,), face (N,) nearest face id (-1 if none), closest (N, 3) nearest point q; with
    'cached' also reused (N,) bool: the cached list answered (no search of the cell).
    """
    if method not in ("grid", "brute", "cached"):
        raise ValueError(f"method must be 'grid', 'brute' or 'cached', got {method!r}")
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.empty((len(pts), 10))
    face = np.empty(len(pts), dtype=np.int64)
    status = np.empty(len(pts), dtype=np.int64)
    res = {}
    if method == "cached":
        if not (np.isfinite(skin) and skin >= 0):
            raise ValueError(f"skin must be finite and >= 0, got {skin}")
        reused = np.zeros(len(pts), dtype=np.bool_)
        _query_many_cached(ground.arrays(), pts, float(radius), float(skin), out, face, status, reused)
        res["reused"] = reused
    else:
        _query_many(ground.arrays(), pts, float(radius), method == "brute", out, face, status)
    res.update({"normal": out[:, 0:3], "gap": out[:, 3], "mu": out[:, 4:7], "status": status,
                "face": face, "closest": out[:, 7:10]})
    return res
