"""The per-element candidate cache of the contact query (:mod:`.grid_query`), and queries of many
points at once.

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

import numpy as np
from numba import njit

from .grid import DEFAULT_SKIN, TIE, TINY, MeshGround
from .grid_query import (
    SLACK,
    better_tie,
    brute_force_nearest,
    contact_from_nearest,
    contact_result,
    face_distance,
    face_distance_call,
    mesh_nearest,
)

__all__ = ["CACHE_SLOTS", "CACHE_F_WIDTH", "CACHE_D_WIDTH", "new_cache", "cached_nearest_hot",
           "cached_nearest_rebuild", "query_points"]

#: Faces kept per element by the candidate cache (`cached_nearest_hot`).
CACHE_SLOTS = 16
#: Columns of the cache arrays (`new_cache`): cf the count, the face ids and p0's cell; cd the
#: distances at p0, p0, lb and the unit gradient of each listed face's distance at p0.
CACHE_F_WIDTH = CACHE_SLOTS + 2
CACHE_D_WIDTH = 4 * CACHE_SLOTS + 4
_INF = math.inf
_PAD = 1e-11  # [m] covers rounding in the cache's distance bounds (<< TIE)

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
# face distance (`face_distance_call`), so the mesh engine's cold compile stays below 30 s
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
        lim = L + SLACK  # the same slack as `mesh_nearest`: rounding never hides a face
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
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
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
    # tie set {d <= d_min + TIE} as it goes (its winner by `better_tie`, whose order does not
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
        d, align, x, y, z = face_distance(face_data, f, px, py, pz)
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
        if better_tie(align, f, best_align, best_f):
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
        d, align, x, y, z = face_distance_call(face_data, f, px, py, pz)
        if d <= cutoff and d <= d_min + TIE and better_tie(align, f, best_align, best_f):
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
    if pz - cell_top[cell] > cutoff + SLACK:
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
        seed = face_distance_call(face_data, cf[idx, 1], px, py, pz)[0]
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
        r = contact_result(ground, st, f, qx, qy, qz, d, px, py, pz, radius)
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
