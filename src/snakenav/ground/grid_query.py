"""The compiled contact query on a grid-indexed terrain (:mod:`.grid`): the nearest face of a
point and the contact it gives, plus the brute-force search over all faces (the test oracle).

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

"""

from __future__ import annotations

import math

from numba import njit

from .grid import TIE, TINY

__all__ = ["closest_point_on_triangle", "face_distance", "better_tie", "mesh_nearest", "brute_force_nearest",
           "contact_result", "contact_from_nearest", "mesh_query", "brute_force_query", "SLACK",
           "face_distance_call"]

SLACK = 2e-9  # extra distance [m] kept by the bounding-box rejection (> TIE, rounding)
_INF = math.inf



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
def face_distance(face_data, f, px, py, pz):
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


#: `face_distance` as a real call, for the searches that are real calls themselves (cell scans,
#: the tie pass, the plain and brute-force queries): each inlined copy of the triangle distance
#: costs about a second of cold compile, and a real call costs nothing where the caller is not
#: inlined (no reference counting). Only the hot list check (`_cache_nearest`) inlines it.
face_distance_call = njit(face_distance.py_func)


@njit(inline="always")
def better_tie(align, f, best_align, best_f):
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
    limit = cutoff + SLACK
    for k in range(n):
        if cell_bound[cell, k] > limit:
            break  # this face and all after it are farther than the limit
        f = cell_faces[cell, k]
        ex = max(face_data[f, 12] - px, 0.0, px - face_data[f, 13])
        ey = max(face_data[f, 14] - py, 0.0, py - face_data[f, 15])
        ez = max(face_data[f, 16] - pz, 0.0, pz - face_data[f, 17])
        if ex * ex + ey * ey + ez * ez > limit * limit:
            continue
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff:
            if d < d_min:
                d_second = d_min
                d_min = d
                best_f, qx, qy, qz = f, x, y, z
                limit = d_min + SLACK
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
    limit = d_min + TIE + SLACK
    for k in range(n):
        if cell_bound[cell, k] > limit:
            break
        f = cell_faces[cell, k]
        ex = max(face_data[f, 12] - px, 0.0, px - face_data[f, 13])
        ey = max(face_data[f, 14] - py, 0.0, py - face_data[f, 15])
        ez = max(face_data[f, 16] - pz, 0.0, pz - face_data[f, 17])
        if ex * ex + ey * ey + ez * ez > limit * limit:
            continue
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and better_tie(align, f, best_align, best_f):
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
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d < d_min:
            d_min = d
    if d_min == _INF:
        return 2, -1, px, py, pz, _INF
    best_f = -1
    best_d = _INF
    best_align = 0.0
    qx, qy, qz = px, py, pz
    for f in range(face_data.shape[0]):
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and better_tie(align, f, best_align, best_f):
            best_f, best_d, best_align, qx, qy, qz = f, d, align, x, y, z
    return 0, best_f, qx, qy, qz, best_d


@njit(inline="always")
def contact_result(ground, status, f, qx, qy, qz, d, px, py, pz, radius):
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
    return contact_result(ground, status, f, qx, qy, qz, d, px, py, pz, radius)


@njit
def brute_force_query(ground, px, py, pz, radius):
    """`mesh_query` over all faces of `ground` (ignores the cell lists): the test oracle."""
    status, f, qx, qy, qz, d = brute_force_nearest(ground, px, py, pz)
    return contact_result(ground, status, f, qx, qy, qz, d, px, py, pz, radius)
