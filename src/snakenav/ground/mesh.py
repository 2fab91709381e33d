"""Triangle-mesh terrains: loading, validation, transformation, OBJ export.

A terrain is a `TriangleMesh`: vertices (V, 3) [m] in the engine frame (Z up), triangular faces
(F, 3) wound counter-clockwise seen from their outward side, and one friction class per face.
Friction classes are names ("anisotropic", "isotropic", ...) looked up in a table of coefficients
(mu_f, mu_b, mu_t) by `friction_table`; the table is a parameter, `FRICTION_CLASSES` is its
default.

Every loader goes through the same validation (`mesh_from_arrays`), whose outcome is either a
`MeshError` (the mesh cannot be used) or counts in a `MeshReport`:

- non-finite vertex coordinates and face indices out of range: refused;
- empty meshes (no vertex or no face, also after cropping and dropping degenerate faces): refused;
- polygons with more than three vertices: fan-triangulated, counted;
- degenerate faces (a repeated vertex index, or zero area: 2 * area <= degenerate_tol * longest
  edge^2): dropped, counted;
- orientation: faces joined by manifold edges (edges shared by exactly two faces) must wind
  consistently, i.e. traverse their shared edge in opposite directions. Each edge-connected
  component is oriented breadth first from one face, then reversed as a whole when its
  area-weighted normal points down, so a height-field terrain ends with every face facing +z
  (each inverted face flipped and counted) and vertical walls take the winding of the ground they
  join. A component whose windings cannot be made to agree (a non-orientable surface) is refused,
  naming the number of conflicting edges and one pair of faces. Faces that still face down after
  this are real overhangs of a consistently oriented surface (stereo terrain has them); they are
  kept, since their outward side is the air side, and counted (`n_overhang`). Edges shared by
  more than two faces are counted as non-manifold and do not join faces.
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from numba import njit

from ..extras import require
from ..run_folders import atomic_write_text

__all__ = [
    "SNAKE_LENGTH",
    "SNAKE_RADIUS",
    "GRAVITY",
    "FROUDE",
    "MU_F",
    "FRICTION_CLASSES",
    "MeshError",
    "MeshReport",
    "TriangleMesh",
    "friction_table",
    "canonical_class_names",
    "mesh_from_arrays",
    "load_mesh",
    "save_obj",
    "up_axis_rotation",
]

SNAKE_LENGTH = 0.8  # L [m]
SNAKE_RADIUS = 0.009  # R [m]
GRAVITY = 9.81  # g [m/s^2]
FROUDE = 0.1  # Fr = (L / T^2) / (g mu_f), paper
GAIT_PERIOD = 1.0  # T [s]
MU_F = SNAKE_LENGTH / (GAIT_PERIOD**2 * GRAVITY * FROUDE)  # forward friction, ~0.815

#: Default friction classes: name -> (mu_f, mu_b, mu_t) = (forward, backward, transverse).
FRICTION_CLASSES: Mapping[str, tuple[float, float, float]] = {
    "anisotropic": (MU_F, 1.5 * MU_F, 10.0 * MU_F),
    "isotropic": (MU_F, 1.5 * MU_F, MU_F),
}


class MeshError(ValueError):
    """A mesh that cannot be used as a terrain (the message says why and where)."""


@dataclass(frozen=True)
class MeshReport:
    """What validation found and did. Counts refer to the input unless said otherwise."""

    source: str = "<arrays>"
    n_vertices_in: int = 0
    n_faces_in: int = 0  # polygons as read (before triangulation)
    n_polygons_triangulated: int = 0  # input polygons with more than 3 vertices
    n_triangles_from_polygons: int = 0  # triangles those polygons became
    n_degenerate: int = 0  # faces dropped: repeated vertex or zero area
    n_flipped: int = 0  # faces whose winding was reversed (to agree with neighbours, to face up)
    n_vertical: int = 0  # near-vertical faces (|n_z| <= vertical_tol), walls
    n_overhang: int = 0  # faces still facing down after orientation (real overhangs), kept
    n_nonmanifold_edges: int = 0  # edges shared by more than two faces (not checked)
    n_cropped: int = 0  # faces removed by the crop rectangle
    n_unused_vertices: int = 0  # vertices removed because no kept face uses them
    material_names: tuple[str, ...] = ()  # source material names (OBJ usemtl), in order of first use
    n_vertices: int = 0  # final
    n_faces: int = 0  # final

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """A validated terrain mesh in the engine frame (Z up).

    vertices: (V, 3) float64 [m]; faces: (F, 3) int64 vertex indices, counter-clockwise seen from
    above (outward normal with n_z >= 0 up to walls); face_class: (F,) int32 index into
    class_names; class_names: friction class names (look them up with `friction_table`);
    report: the `MeshReport` of validation.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_class: np.ndarray
    class_names: tuple[str, ...]
    report: MeshReport = field(default_factory=MeshReport)
    # what snakenav.ground.scan.top_surface did, when the mesh is a resampled scan surface
    scan: object | None = None

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) [[xmin, ymin, zmin], [xmax, ymax, zmax]] [m]."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def triangles(self) -> np.ndarray:
        """(F, 3, 3) vertex coordinates of each face [m]."""
        return self.vertices[self.faces]

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit outward normals."""
        return _unit_normals(self.triangles())

    def face_centroids(self) -> np.ndarray:
        """(F, 3) centroids [m]."""
        return self.triangles().mean(axis=1)

    def face_classes(self) -> np.ndarray:
        """(F,) friction class name of each face."""
        return np.asarray(self.class_names, dtype=object)[self.face_class]


def friction_table(
    class_names: Sequence[str], table: Mapping[str, Sequence[float]] | None = None
) -> np.ndarray:
    """(C, 3) friction coefficients (mu_f, mu_b, mu_t) of `class_names` from `table`.

    `table` maps a class name to (mu_f, mu_b, mu_t); default `FRICTION_CLASSES`.
    """
    table = FRICTION_CLASSES if table is None else table
    missing = [c for c in class_names if c not in table]
    if missing:
        raise MeshError(f"friction classes {missing} are not in the friction table {sorted(table)}")
    mu = np.array([tuple(table[c]) for c in class_names], dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(mu)) or np.any(mu < 0):
        raise MeshError("friction coefficients must be finite and non-negative")
    return mu


def canonical_class_names(names) -> tuple[str, ...]:
    """Sorted unique class names: the default table's order first, then alphabetical."""
    order = {c: i for i, c in enumerate(FRICTION_CLASSES)}
    return tuple(sorted(set(names), key=lambda c: (order.get(c, len(order)), c)))


def up_axis_rotation(up_axis: str) -> np.ndarray:
    """(3, 3) proper rotation taking the file's `up_axis` ('x','y','z','-x','-y','-z') to +z.

    'y' maps (x, y, z) -> (x, -z, y), the usual conversion of Y-up files (a +90 deg turn about X).
    """
    rotations = {
        "z": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "y": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        "x": [[0, 0, -1], [0, 1, 0], [1, 0, 0]],
        "-z": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
        "-y": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
        "-x": [[0, 0, 1], [0, 1, 0], [-1, 0, 0]],
    }
    key = up_axis.strip().lower().lstrip("+")
    if key not in rotations:
        raise MeshError(f"up_axis must be one of {sorted(rotations)}, got {up_axis!r}")
    return np.array(rotations[key], dtype=np.float64)


def _unit_normals(tri: np.ndarray) -> np.ndarray:
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def _triangulate(polygons) -> tuple[np.ndarray, np.ndarray, int]:
    """Fan-triangulate polygons. Returns (T, 3) triangles, (T,) source polygon index, #polygons>3."""
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
        k = polygons.shape[1]
        if k < 3:
            raise MeshError(f"faces must have at least 3 vertices, got {k}")
        if k == 3:
            return polygons.astype(np.int64), np.arange(len(polygons)), 0
        polygons = list(polygons)
    tris, src, n_poly = [], [], 0
    for i, poly in enumerate(polygons):
        poly = np.asarray(poly, dtype=np.int64).ravel()
        if len(poly) < 3:
            raise MeshError(f"face {i} has {len(poly)} vertices; a face needs at least 3")
        if len(poly) > 3:
            n_poly += 1
        for j in range(1, len(poly) - 1):
            tris.append((poly[0], poly[j], poly[j + 1]))
            src.append(i)
    return np.array(tris, dtype=np.int64).reshape(-1, 3), np.array(src, dtype=np.int64), n_poly


@njit(cache=True)
def _orient_components(n_faces, adj_start, adj_face, adj_same):
    """Breadth-first consistent orientation of the faces connected through manifold edges.

    adj_*: CSR adjacency (neighbour face, True when the shared edge is traversed in the same
    direction by both faces, i.e. their windings disagree). Returns (flip relative to the
    component's seed, component id, number of conflicting edges, one conflicting face pair).
    """
    flip = np.zeros(n_faces, dtype=np.bool_)
    comp = np.full(n_faces, -1, dtype=np.int64)
    queue = np.empty(n_faces, dtype=np.int64)
    n_conflicts = 0
    bad_i = -1
    bad_j = -1
    n_comp = 0
    for seed in range(n_faces):
        if comp[seed] >= 0:
            continue
        comp[seed] = n_comp
        head = 0
        tail = 1
        queue[0] = seed
        while head < tail:
            i = queue[head]
            head += 1
            for k in range(adj_start[i], adj_start[i + 1]):
                j = adj_face[k]
                want = flip[i] ^ adj_same[k]
                if comp[j] < 0:
                    comp[j] = n_comp
                    flip[j] = want
                    queue[tail] = j
                    tail += 1
                elif flip[j] != want and i < j:
                    n_conflicts += 1
                    if bad_i < 0:
                        bad_i = i
                        bad_j = j
        n_comp += 1
    return flip, comp, n_conflicts, bad_i, bad_j


def _orient_up(faces, vertices, vertical_tol):
    """Orient each edge-connected component consistently, then make it face up (+z) on average.

    Returns (faces, n_flipped, n_vertical, n_overhang, n_nonmanifold_edges); raises MeshError
    when a component cannot be oriented consistently (non-orientable surface).
    """
    n = len(faces)
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    key = np.minimum(a, b) * (int(vertices.shape[0]) + 1) + np.maximum(a, b)
    forward = a < b
    owner = np.repeat(np.arange(n), 3)
    order = np.argsort(key, kind="stable")
    key, forward, owner = key[order], forward[order], owner[order]
    _, start, count = np.unique(key, return_index=True, return_counts=True)
    n_nonmanifold = int(np.sum(count > 2))
    pair = start[count == 2]
    f0, f1 = owner[pair], owner[pair + 1]
    same = forward[pair] == forward[pair + 1]
    src = np.concatenate([f0, f1])
    dst = np.concatenate([f1, f0])
    flag = np.concatenate([same, same])
    o = np.argsort(src, kind="stable")
    adj_start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=adj_start[1:])
    flip, comp, n_conflicts, bi, bj = _orient_components(n, adj_start, dst[o], flag[o])
    if n_conflicts:
        raise MeshError(
            f"mesh is not consistently orientable: {n_conflicts} edges join faces whose windings "
            f"cannot be made to agree (a non-orientable surface), e.g. faces {bi} and {bj} "
            f"(after triangulation and dropping degenerate faces)"
        )
    normal = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                      vertices[faces[:, 2]] - vertices[faces[:, 0]])
    signed_nz = np.where(flip, -normal[:, 2], normal[:, 2])  # area-weighted n_z after the BFS
    comp_flip = np.bincount(comp, weights=signed_nz) < 0
    flip = flip ^ comp_flip[comp]
    faces = faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    nz = _unit_normals(vertices[faces])[:, 2]
    return (faces, int(flip.sum()), int(np.sum(np.abs(nz) <= vertical_tol)),
            int(np.sum(nz < -vertical_tol)), n_nonmanifold)


def _face_classes_from(
    materials, default_class, face_material, material_names, centroids
) -> np.ndarray:
    """(F,) class name per face from a name mapping, a callable over (x, y), or source names."""
    n = len(centroids)
    if callable(materials):
        names = np.asarray(materials(centroids[:, 0].copy(), centroids[:, 1].copy()), dtype=object)
        if names.shape == ():
            names = np.full(n, names.item(), dtype=object)
        if names.shape != (n,):
            raise MeshError(f"friction map returned shape {names.shape}, expected ({n},)")
        return names
    out = np.full(n, default_class, dtype=object)
    if face_material is None or not material_names:
        return out
    lut = []
    for name in material_names:
        if materials is not None and name in materials:
            lut.append(materials[name])
        elif materials is not None:
            raise MeshError(
                f"material {name!r} has no friction class in `materials` (known: {sorted(materials)})"
            )
        else:
            lut.append(name)  # without a mapping a material name is its class name (save_obj)
    lut = np.array(lut + [default_class], dtype=object)  # -1 (no usemtl) -> default
    return lut[np.where(face_material < 0, len(lut) - 1, face_material)]


def mesh_from_arrays(
    vertices,
    faces,
    *,
    face_material=None,
    material_names: Sequence[str] = (),
    scale: float = 1.0,
    up_axis: str = "z",
    translate=(0.0, 0.0, 0.0),
    crop=None,
    materials: Mapping[str, str] | Callable | None = None,
    default_class: str = "anisotropic",
    degenerate_tol: float = 1e-10,
    vertical_tol: float = 1e-6,
    source: str = "<arrays>",
) -> TriangleMesh:
    """Validate and transform a polygon mesh into a `TriangleMesh` (see the module docstring).

    vertices: (V, 3) in file units and axes; faces: (F, 3) ints or a sequence of polygons (vertex
    index sequences, 0-based); face_material: optional (F,) index into material_names per input
    polygon (-1: none). The transform is x_final = R(up_axis) (scale * x) + translate; crop is
    (xmin, xmax, ymin, ymax) [m] in the final frame and keeps the faces whose centroid lies inside.
    materials: a mapping source material name -> friction class name (a source name missing from
    it is an error), or a callable f(x, y) -> (F,) class names evaluated at face centroids [m]
    (final frame); without it each source material name is taken as the friction class name (as
    `save_obj` writes them). Faces without a material get `default_class`. Class names are only
    checked against a friction table by `friction_table` (called by `build_grid`).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or (v.size and v.shape[1] != 3):
        raise MeshError(f"vertices must have shape (V, 3), got {v.shape}")
    n_faces_in = len(faces)
    if len(v) == 0 or n_faces_in == 0:
        raise MeshError(f"empty mesh ({source}): {len(v)} vertices, {n_faces_in} faces")
    finite = np.isfinite(v).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise MeshError(
            f"{len(bad)} vertices have non-finite coordinates ({source}), first at vertex index "
            f"{bad[0]}: {v[bad[0]].tolist()}"
        )
    if not (np.isfinite(scale) and scale > 0):
        raise MeshError(f"scale must be finite and > 0, got {scale}")
    tri, src, n_poly = _triangulate(faces)
    per_polygon = np.bincount(src, minlength=n_faces_in)
    if tri.size and (tri.min() < 0 or tri.max() >= len(v)):
        i = int(np.flatnonzero((tri < 0).any(axis=1) | (tri >= len(v)).any(axis=1))[0])
        raise MeshError(
            f"face {int(src[i])} references vertex {tri[i].tolist()} outside 0..{len(v) - 1} ({source})"
        )
    fmat = None
    if face_material is not None:
        fmat = np.asarray(face_material, dtype=np.int64)
        if fmat.shape != (n_faces_in,):
            raise MeshError(f"face_material has shape {fmat.shape}, expected ({n_faces_in},)")
        fmat = fmat[src]

    v = (scale * v) @ up_axis_rotation(up_axis).T + np.asarray(translate, dtype=np.float64)

    # Degenerate faces: a repeated index, or zero area relative to the longest edge.
    p = v[tri]
    e = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]], axis=1)
    longest2 = (e**2).sum(axis=2).max(axis=1)
    area2 = np.linalg.norm(np.cross(e[:, 0], -e[:, 2]), axis=1)
    repeated = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
    degenerate = repeated | (area2 <= degenerate_tol * longest2)
    keep = ~degenerate

    n_cropped = 0
    if crop is not None:
        xmin, xmax, ymin, ymax = (float(c) for c in crop)
        if not (xmin < xmax and ymin < ymax):
            raise MeshError(f"crop must be (xmin, xmax, ymin, ymax) with min < max, got {crop}")
        c = p.mean(axis=1)
        inside = (c[:, 0] >= xmin) & (c[:, 0] <= xmax) & (c[:, 1] >= ymin) & (c[:, 1] <= ymax)
        n_cropped = int(np.sum(keep & ~inside))
        keep &= inside
    tri = tri[keep]
    if fmat is not None:
        fmat = fmat[keep]
    if len(tri) == 0:
        raise MeshError(
            f"empty mesh ({source}): no face left after dropping {int(degenerate.sum())} degenerate "
            f"and {n_cropped} cropped faces"
        )

    used = np.zeros(len(v), dtype=bool)
    used[tri] = True
    remap = np.cumsum(used) - 1
    v, tri = v[used], remap[tri]

    tri, n_flipped, n_vertical, n_overhang, n_nonmanifold = _orient_up(tri, v, vertical_tol)

    names = _face_classes_from(materials, default_class, fmat, tuple(material_names), tri_centroids(v, tri))
    class_names = canonical_class_names(names.tolist())
    index = {c: i for i, c in enumerate(class_names)}
    face_class = np.array([index[c] for c in names.tolist()], dtype=np.int32)

    report = MeshReport(
        source=source,
        n_vertices_in=int(len(used)),
        n_faces_in=int(n_faces_in),
        n_polygons_triangulated=int(n_poly),
        n_triangles_from_polygons=int(per_polygon[per_polygon > 1].sum()),
        n_degenerate=int(degenerate.sum()),
        n_flipped=n_flipped,
        n_vertical=n_vertical,
        n_overhang=n_overhang,
        n_nonmanifold_edges=n_nonmanifold,
        n_cropped=n_cropped,
        n_unused_vertices=int(np.sum(~used)),
        material_names=tuple(material_names),
        n_vertices=int(len(v)),
        n_faces=int(len(tri)),
    )
    return TriangleMesh(
        vertices=np.ascontiguousarray(v),
        faces=np.ascontiguousarray(tri, dtype=np.int64),
        face_class=face_class,
        class_names=class_names,
        report=report,
    )


def tri_centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) face centroids [m]."""
    return vertices[faces].mean(axis=1)


def _read_obj(path: str):
    """Minimal OBJ reader keeping polygon structure and `usemtl` groups in file order.

    trimesh splits an OBJ into one geometry per material, reorders faces and triangulates
    silently, so neither the per-face material in file order nor the number of polygons could be
    reported; the OBJ subset a terrain needs (v, f, usemtl) is read here instead.

    A truncated file (one cut while being written) is refused: a last `v` or `f` line without its
    newline (a number may have been cut), a face of fewer than 3 vertices, a face referring to a
    vertex the file does not have.
    """
    verts, polys, mats = [], [], []
    names: list[str] = []
    current = -1
    line, lineno = "", 0
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            tag = parts[0]
            try:
                if tag == "v":
                    verts.append((float(parts[1]), float(parts[2]), float(parts[3])))
                elif tag == "f":
                    idx = []
                    for tok in parts[1:]:
                        i = int(tok.split("/")[0])
                        idx.append(i - 1 if i > 0 else len(verts) + i)
                    if len(idx) < 3:
                        raise MeshError(f"{path}:{lineno}: face {line.strip()!r} has {len(idx)} "
                                        f"{'vertex' if len(idx) == 1 else 'vertices'}, a face needs at least 3 "
                                        f"(a truncated or damaged file?)")
                    polys.append(idx)
                    mats.append(current)
                elif tag == "usemtl":
                    name = " ".join(parts[1:])
                    if name not in names:
                        names.append(name)
                    current = names.index(name)
            except MeshError:
                raise
            except (ValueError, IndexError) as exc:
                raise MeshError(f"{path}:{lineno}: cannot parse {line.strip()!r} ({exc})") from None
    if not line.endswith("\n") and line.split()[:1] in (["v"], ["f"]):
        raise MeshError(f"{path}:{lineno}: the file ends inside the line {line.strip()!r}, without its newline: "
                        f"it looks truncated (cut while being written); if it is complete, end it with a newline")
    if polys and all(len(q) == 3 for q in polys):
        polys = np.array(polys, dtype=np.int64)
    n = len(verts)
    if isinstance(polys, np.ndarray):
        out = np.flatnonzero((polys < 0).any(axis=1) | (polys >= n).any(axis=1))
        bad = int(out[0]) if out.size else None
    else:
        bad = next((k for k, q in enumerate(polys) if min(q) < 0 or max(q) >= n), None)
    if bad is not None:
        where, text = _nth_face_line(path, bad)
        raise MeshError(f"{path}:{where}: face {text!r} refers to a vertex the file does not have (it has {n} "
                        f"vertices): a truncated or damaged file")
    return np.array(verts, dtype=np.float64).reshape(-1, 3), polys, np.array(mats), names


def _nth_face_line(path: str, k: int) -> tuple[int, str]:
    """(line number, text) of the ``k``-th (0-based) face line of the OBJ file ``path``."""
    seen = -1
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.split()[:1] == ["f"]:
                seen += 1
                if seen == k:
                    return lineno, line.strip()
    return 0, ""


def _read_trimesh(path: str):
    """PLY/STL through trimesh without processing; PLY polygons are taken from the raw data."""
    trimesh = require("trimesh")

    ext = os.path.splitext(path)[1].lower().lstrip(".")
    with open(path, "rb") as fh:
        data = fh.read()
    binary_stl = len(data) >= 84 and len(data) == 84 + 50 * int.from_bytes(data[80:84], "little")
    if ext == "stl" and data[:5].lower() == b"solid" and not binary_stl:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            # an ASCII STL with non-UTF-8 bytes (a Latin-1 solid name): trimesh would call on the
            # optional charset_normalizer; only numbers and keywords matter, so re-encode as UTF-8
            data = data.decode("latin-1").encode("utf-8")
    loaded = trimesh.load(io.BytesIO(data), file_type=ext, process=False, force="mesh")
    v = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    raw = loaded.metadata.get("_ply_raw") if isinstance(loaded.metadata, dict) else None
    if raw is not None and "face" in raw:
        # trimesh triangulates PLY polygons silently (and appends them); take the raw polygons
        # so that they are counted, and the raw vertices so that non-finite ones are reported.
        data = raw["face"].get("data")
        names = data.dtype.names if isinstance(data, np.ndarray) else tuple(data or ())
        key = next((k for k in ("vertex_indices", "vertex_index") if k in (names or ())), None)
        if key is not None:
            col = np.asarray(data[key])
            if col.dtype.names:  # binary PLY with fixed-length lists: (count, indices)
                col = col[col.dtype.names[-1]]
            if col.dtype == object:
                polys = [np.asarray(q, dtype=np.int64).ravel() for q in col]
                faces = np.stack(polys) if polys and all(len(q) == 3 for q in polys) else polys
            else:
                faces = col.reshape(len(col), -1).astype(np.int64)
        rv = raw.get("vertex", {}).get("data")
        vnames = rv.dtype.names if isinstance(rv, np.ndarray) else tuple(rv or ())
        if vnames and all(k in vnames for k in "xyz"):
            v = np.column_stack([np.asarray(rv[k], dtype=np.float64).ravel() for k in "xyz"])
    return v, faces


def load_mesh(
    path,
    scale: float = 1.0,
    up_axis: str = "z",
    translate=(0.0, 0.0, 0.0),
    crop=None,
    materials: Mapping[str, str] | Callable | None = None,
    default_class: str = "anisotropic",
    *,
    degenerate_tol: float = 1e-10,
    vertical_tol: float = 1e-6,
) -> TriangleMesh:
    """Load an OBJ, PLY or STL terrain and validate it (see `mesh_from_arrays` for the options).

    OBJ `usemtl` groups give each face its source material; `materials` maps those names to
    friction classes (or is a callable friction map over face centroids (x, y) [m]).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        v, polys, mats, names = _read_obj(path)
        fmat = mats if names else None
    elif ext in (".ply", ".stl"):
        v, polys = _read_trimesh(path)
        fmat, names = None, []
    else:
        raise MeshError(f"unsupported mesh format {ext!r} (use .obj, .ply or .stl): {path}")
    return mesh_from_arrays(
        v, polys, face_material=fmat, material_names=names, scale=scale, up_axis=up_axis,
        translate=translate, crop=crop, materials=materials, default_class=default_class,
        degenerate_tol=degenerate_tol, vertical_tol=vertical_tol,
        source=path,
    )


def save_obj(mesh: TriangleMesh, path, mtllib: bool = False, comment: str | None = None) -> None:
    """Write `mesh` as OBJ, one `usemtl <class name>` each time the class changes (face order kept).

    Coordinates are written with 17 significant digits, so `load_mesh(path)` reads the same
    vertices, faces and classes back. With mtllib=True a companion .mtl file is written;
    `comment` (one line, e.g. the command that made the mesh) goes in the header. Both files are
    written atomically (a temporary file, then a rename): a failed write (a full disk) leaves no
    partial file.
    """
    path = os.fspath(path)
    lines = ["# snakenav terrain: Z up, metres; usemtl names are friction classes"]
    if comment:
        lines.append("# " + " ".join(str(comment).split()))
    new_mtl = None
    if mtllib:
        mtl = os.path.splitext(path)[0] + ".mtl"
        lines.append(f"mtllib {os.path.basename(mtl)}")
        colours = [(0.35, 0.35, 0.38), (0.85, 0.75, 0.5), (0.5, 0.3, 0.2), (0.3, 0.5, 0.3)]
        entries = []
        for i, name in enumerate(mesh.class_names):
            r, g, b = colours[i % len(colours)]
            entries.append(f"newmtl {name}\nKd {r} {g} {b}\n\n")
        new_mtl = None if os.path.exists(mtl) else mtl
        atomic_write_text(mtl, "".join(entries))
    lines.extend(f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in mesh.vertices.tolist())
    current = -1
    for (a, b, c), k in zip((mesh.faces + 1).tolist(), mesh.face_class.tolist()):
        if k != current:
            lines.append(f"usemtl {mesh.class_names[k]}")
            current = k
        lines.append(f"f {a} {b} {c}")
    try:
        atomic_write_text(path, "\n".join(lines) + "\n")
    except BaseException:
        if new_mtl is not None:  # the .mtl written for an OBJ that could not be written
            with contextlib.suppress(OSError):
                os.remove(new_mtl)
        raise
