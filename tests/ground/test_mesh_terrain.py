"""Mesh terrains: loading and validation, grid-indexed contact against brute force, generators."""

from pathlib import Path

import numpy as np
import pytest

from snakenav.ground.generators import asphalt, gravel_sand, heightfield_to_mesh, heightmap_to_mesh, mars
from snakenav.ground.grid import DEFAULT_MARGIN, GridOverflowError, build_grid, grid_stats
from snakenav.ground.grid_cache import CACHE_SLOTS, query_points
from snakenav.ground.grid_query import closest_point_on_triangle
from snakenav.ground.mesh import (
    FRICTION_CLASSES,
    MU_F,
    MeshError,
    load_mesh,
    mesh_from_arrays,
    save_obj,
)
from snakenav.ground.terrain import surface_heights

R = 0.009
L = 0.8
MARS = Path(__file__).resolve().parents[3] / "shared" / "terrains" / "mars-spirit-navcam.obj"


def grid_mesh(n=12, h=0.02, seed=0, amp=0.01, jitter=0.3, classes=False):
    """A random height-field mesh with jittered vertices and faces in random order."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    x = x + jitter * h * rng.uniform(-0.5, 0.5, x.shape)
    y = y + jitter * h * rng.uniform(-0.5, 0.5, y.shape)
    z = amp * rng.standard_normal(x.shape)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(n * n).reshape(n, n)
    f = np.concatenate([
        np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
        np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()]),
    ])
    f = f[rng.permutation(len(f))]
    if classes:
        return mesh_from_arrays(v, f, materials=lambda x, y: np.where(x < n * h / 2, "isotropic", "anisotropic"))
    return mesh_from_arrays(v, f)


def probe_points(mesh, rng, n_random=1500):
    """Random points plus points near vertices, near edges and below the surface."""
    lo, hi = mesh.bounds
    pts = [np.column_stack([rng.uniform(lo[0] - 0.02, hi[0] + 0.02, n_random),
                            rng.uniform(lo[1] - 0.02, hi[1] + 0.02, n_random),
                            rng.uniform(lo[2] - 0.02, hi[2] + 0.02, n_random)])]
    v = mesh.vertices[rng.integers(0, mesh.n_vertices, 400)]
    pts.append(v + rng.normal(0, 1e-3, v.shape))
    pts.append(v + rng.normal(0, 1e-10, v.shape))  # within ties of a vertex
    tri = mesh.triangles()[rng.integers(0, mesh.n_faces, 400)]
    t = rng.random((400, 1))
    e = tri[:, 0] + t * (tri[:, 1] - tri[:, 0])  # points on edges
    pts.append(e + rng.normal(0, 2e-3, e.shape))
    pts.append(e + np.array([0, 0, -0.5 * R]))  # just below an edge
    w = rng.dirichlet(np.ones(3), 400)[:, :, None]
    inside = (w * tri).sum(axis=1)
    pts.append(inside - np.array([0, 0, R]) * rng.random((400, 1)))  # sunk below the surface
    pts.append(inside + np.array([0, 0, 1]) * rng.uniform(0, 2 * R, (400, 1)))
    return np.concatenate(pts)


def _step_mesh(second_step: bool):
    """A 14 x 14 grid with a 8 R step at x ~ 0.09 m made of nearly vertical faces (a wall), and,
    with ``second_step``, a further 4 R step along y."""
    n, h = 14, 0.015
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    z = np.where(x > 6.5 * h, 8 * R, 0.0)
    if second_step:
        z = z + np.where(y > 9.5 * h, 4 * R, 0.0)
    x = x + np.where(x > 6.5 * h, -0.99 * h, 0.0)  # nearly vertical faces at the step
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i = np.arange(n * n).reshape(n, n)
    f = np.concatenate([
        np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
        np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()]),
    ])
    return mesh_from_arrays(v, f)


def assert_same_queries(a, b):
    np.testing.assert_array_equal(a["status"], b["status"])
    np.testing.assert_array_equal(a["face"], b["face"])
    ok = a["status"] == 0
    for key in ("closest", "normal", "gap", "mu"):
        np.testing.assert_allclose(a[key][ok], b[key][ok], rtol=0, atol=1e-12, err_msg=key)
    np.testing.assert_array_equal(a["gap"][ok] < 0, b["gap"][ok] < 0)  # same contact set


# ----------------------------------------------------------------------------- closest point


def test_closest_point_on_triangle_matches_dense_sampling():
    rng = np.random.default_rng(3)
    k = 120
    u, v = np.meshgrid(np.linspace(0, 1, k + 1), np.linspace(0, 1, k + 1))
    keep = u + v <= 1 + 1e-12
    bary = np.column_stack([1 - u[keep] - v[keep], u[keep], v[keep]])
    for trial in range(40):
        tri = rng.normal(size=(3, 3))
        if trial % 4 == 0:  # thin, obtuse triangles
            tri[2] = tri[0] + 0.5 * (tri[1] - tri[0]) + 0.05 * rng.normal(size=3)
        samples = bary @ tri
        centre = tri.mean(axis=0)
        for p in centre + 1.5 * rng.normal(size=(10, 3)):
            q = np.array(closest_point_on_triangle(*p, *tri.ravel()))
            d = np.linalg.norm(p - q)
            dense = np.linalg.norm(samples - p, axis=1).min()
            spacing = np.linalg.norm(tri[1] - tri[0]) / k + np.linalg.norm(tri[2] - tri[0]) / k
            assert d <= dense + 1e-12  # no sample is closer than q
            assert dense <= d + spacing  # and q is (near) a sample: it lies on the triangle
            # q is in the triangle: its barycentric coordinates are non-negative
            m = np.column_stack([tri[1] - tri[0], tri[2] - tri[0]])
            st = np.linalg.lstsq(m, q - tri[0], rcond=None)[0]
            assert st.min() >= -1e-9 and st.sum() <= 1 + 1e-9


def test_closest_point_is_not_the_infinite_plane():
    # p far beyond edge bc of a flat triangle: the answer is on the edge, not the plane's foot.
    q = closest_point_on_triangle(2.0, 2.0, 1.0, 0, 0, 0, 1, 0, 0, 0, 1, 0)
    np.testing.assert_allclose(q, (0.5, 0.5, 0.0), atol=1e-15)


# ----------------------------------------------------------------------------- grid vs brute


@pytest.mark.parametrize("seed,cell_size", [(0, None), (1, 0.007), (2, 0.05)])
def test_grid_query_equals_brute_force(seed, cell_size):
    mesh = grid_mesh(seed=seed, classes=True)
    # search radius 1.5 R: the probe box then exercises all three statuses
    ground = build_grid(mesh, cell_size=cell_size, margin=1.5 * R)
    pts = probe_points(mesh, np.random.default_rng(seed + 10))
    a = query_points(ground, pts, R, "grid")
    b = query_points(ground, pts, R, "brute")
    assert_same_queries(a, b)
    counts = np.bincount(a["status"], minlength=3)
    assert counts.min() > 20  # all three statuses exercised
    assert np.sum(a["gap"][a["status"] == 0] < 0) > 200  # many contacts
    ok = a["status"] == 0
    assert np.all(np.abs(np.linalg.norm(a["normal"][ok], axis=1) - 1) < 1e-12)
    assert set(map(tuple, a["mu"][ok])) == {tuple(FRICTION_CLASSES[c]) for c in mesh.class_names}


def test_grid_query_equals_brute_force_on_cliffs_and_walls():
    # A step with near-vertical cliffs and a vertical wall: edges with very different normals.
    mesh = _step_mesh(second_step=True)
    ground = build_grid(mesh, cell_size=0.02)
    pts = probe_points(mesh, np.random.default_rng(5))
    assert_same_queries(query_points(ground, pts, R, "grid"), query_points(ground, pts, R, "brute"))


def test_sunk_element_normal_points_out_of_the_terrain():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    mesh = mesh_from_arrays(v, [[0, 1, 2], [0, 2, 3]])
    ground = build_grid(mesh, margin=3 * R)
    r = query_points(ground, [[0.3, 0.6, -0.5 * R], [0.5, 0.5, -0.5 * R], [0.4, 0.2, 0.3 * R]], R)
    np.testing.assert_array_equal(r["status"], 0)
    np.testing.assert_allclose(r["normal"], [[0, 0, 1]] * 3, atol=1e-12)
    np.testing.assert_allclose(r["gap"], [-1.5 * R, -1.5 * R, -0.7 * R], atol=1e-12)
    np.testing.assert_allclose(r["mu"], [FRICTION_CLASSES["anisotropic"]] * 3)


def test_sign_at_a_sharp_ridge_uses_the_nearest_faces_side():
    # Roof ridge along y at x = 0: steep faces; a point just above the ridge, off to one side,
    # is nearest to the ridge edge shared by both faces; it is outside (gap > -radius).
    s = 5.0  # slope: faces nearly vertical
    v = np.array([[-1, 0, -s], [0, 0, 0], [1, 0, -s], [-1, 1, -s], [0, 1, 0], [1, 1, -s]], float)
    f = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]]
    mesh = mesh_from_arrays(v, f)
    assert np.all(mesh.face_normals()[:, 2] > 0)
    ground = build_grid(mesh, margin=0.1)
    p = [[0.001, 0.5, 0.002], [-0.001, 0.5, 0.002], [0.0, 0.5, -0.01]]
    r = query_points(ground, p, 0.0, "grid")
    assert r["gap"][0] > 0 and r["gap"][1] > 0  # above the ridge: outside
    assert r["gap"][2] < 0 and r["normal"][2, 2] > 0  # below the ridge: inside, normal up
    assert_same_queries(r, query_points(ground, p, 0.0, "brute"))


def test_status_outside_region_and_no_face_in_range():
    mesh = grid_mesh()
    ground = build_grid(mesh)
    x0, x1, y0, y1 = ground.region
    p = [[x0 - 0.01, 0.1, 0.0], [0.1, y1 + 1e-6, 0.0], [np.nan, 0.1, 0.0], [0.1, 0.1, np.inf],
         [0.1, 0.1, 1.0], [0.1, 0.1, -1.0]]
    r = query_points(ground, p, R)
    np.testing.assert_array_equal(r["status"], [1, 1, 1, 1, 2, 2])
    assert np.all(np.isinf(r["gap"])) and np.all(r["mu"] == 0)


def test_custom_friction_table_reaches_the_query():
    mesh = grid_mesh(classes=True)
    mu = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    ground = build_grid(mesh, class_mu=mu)
    pts = mesh.face_centroids() + np.array([0, 0, 0.5 * R])
    r = query_points(ground, pts, R)
    np.testing.assert_array_equal(r["status"], 0)
    np.testing.assert_array_equal(r["mu"], mu[mesh.face_class[r["face"]]])
    with pytest.raises(ValueError, match="class_mu must have shape"):
        build_grid(mesh, class_mu=mu[:1])


def test_undersized_capacity_raises_overflow():
    mesh = grid_mesh()
    ground = build_grid(mesh)
    needed = grid_stats(ground).max_faces_per_cell
    assert ground.capacity == needed
    with pytest.raises(GridOverflowError, match=rf"holds {needed} faces but the capacity is {needed - 1}") as err:
        build_grid(mesh, capacity=needed - 1)
    assert err.value.count == needed and err.value.capacity == needed - 1
    ix, iy = err.value.cell
    assert ground.cell_count[iy * ground.nx + ix] == needed
    assert build_grid(mesh, capacity=needed).capacity == needed


def test_every_face_within_margin_is_listed_in_the_cell():
    mesh = grid_mesh(seed=4)
    ground = build_grid(mesh, cell_size=0.011)
    tri = mesh.triangles()
    rng = np.random.default_rng(0)
    for p in rng.uniform(0, 0.2, (30, 3)) * [1, 1, 0.0]:
        ix = int((p[0] - ground.x0) / ground.cell_size)
        iy = int((p[1] - ground.y0) / ground.cell_size)
        cell = iy * ground.nx + ix
        listed = set(ground.cell_faces[cell, : ground.cell_count[cell]].tolist())
        d = [np.linalg.norm(p - np.array(closest_point_on_triangle(*p, *t.ravel()))) for t in tri]
        assert {i for i, di in enumerate(d) if di <= ground.margin} <= listed


def test_grid_stats():
    st = grid_stats(build_grid(grid_mesh()))
    assert st.n_cells == st.nx * st.ny and st.max_faces_per_cell <= st.capacity
    assert 0 < st.mean_faces_per_cell <= st.max_faces_per_cell and st.n_empty_cells >= 0
    assert DEFAULT_MARGIN > R


# ----------------------------------------------------------------------------- bad meshes


def square():
    return np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)


def test_non_finite_coordinates_are_refused():
    v = np.vstack([square(), [[2, 0, np.nan], [3, np.inf, 0]]])
    with pytest.raises(MeshError, match="2 vertices have non-finite coordinates.*first at vertex index 4"):
        mesh_from_arrays(v, [[0, 1, 2]])


def test_empty_mesh_is_refused(tmp_path):
    with pytest.raises(MeshError, match="empty mesh"):
        mesh_from_arrays(np.zeros((0, 3)), np.zeros((0, 3), int))
    with pytest.raises(MeshError, match="empty mesh.*4 vertices, 0 faces"):
        mesh_from_arrays(square(), np.zeros((0, 3), int))
    p = tmp_path / "empty.obj"
    p.write_text("# nothing\nv 0 0 0\n")
    with pytest.raises(MeshError, match="empty mesh"):
        load_mesh(p)
    with pytest.raises(MeshError, match="no face left"):
        mesh_from_arrays(square(), [[0, 1, 2]], crop=(5, 6, 5, 6))


def test_polygons_are_triangulated_and_counted(tmp_path):
    p = tmp_path / "poly.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 2 0.5 0\nv 1 1 0\nv 0 1 0\nv 2 -1 0\nv 3 0 0\n"
                 "f 1 2 3 4 5\nf 3/1/1 2/2/2 6/3/3\nf 3 6 7\n")
    m = load_mesh(p)
    assert m.report.n_polygons_triangulated == 1
    assert m.report.n_triangles_from_polygons == 3
    assert m.n_faces == 5
    np.testing.assert_allclose(m.face_normals()[:, 2], 1.0)
    area = 0.5 * np.linalg.norm(np.cross(*(m.triangles()[:, 1:] - m.triangles()[:, :1]).transpose(1, 0, 2)), axis=1)
    assert area[:3].sum() == pytest.approx(1.5)  # the pentagon's area


def test_degenerate_faces_are_dropped_and_counted():
    v = np.vstack([square(), [[2, 2, 0], [0.5, 0.5, 0]]])
    f = [[0, 1, 2], [0, 2, 3], [0, 0, 1], [0, 2, 4], [1, 1, 1], [0, 5, 2]]  # 2 repeats, 2 collinear
    m = mesh_from_arrays(v, f)
    assert m.report.n_degenerate == 4
    assert m.n_faces == 2 and m.report.n_unused_vertices == 2


def test_inverted_faces_are_flipped_and_counted():
    mesh = grid_mesh(n=10, amp=0.002)
    rng = np.random.default_rng(1)
    bad = rng.choice(mesh.n_faces, 17, replace=False)
    f = mesh.faces.copy()
    f[bad] = f[bad][:, ::-1]
    m = mesh_from_arrays(mesh.vertices, f)
    assert m.report.n_flipped == 17
    assert np.all(m.face_normals()[:, 2] > 0)
    np.testing.assert_array_equal(m.faces, mesh.faces)
    # a whole mesh upside down: every face flipped
    assert mesh_from_arrays(mesh.vertices, mesh.faces[:, ::-1]).report.n_flipped == mesh.n_faces


def test_vertical_wall_takes_the_winding_of_its_neighbours():
    # ground at z=0 (x<1), vertical wall at x=1 from z=0 to 1, upper ground at z=1 (x>1)
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                  [1, 0, 1], [1, 1, 1], [2, 0, 1], [2, 1, 1]], float)
    wall_wrong = [[1, 5, 4], [1, 2, 5]]  # wound so that its normal points into the cliff (+x)
    f = [[0, 1, 2], [0, 2, 3]] + wall_wrong + [[4, 6, 7], [4, 7, 5]]
    m = mesh_from_arrays(v, f)
    n = m.face_normals()
    assert m.report.n_vertical == 2 and m.report.n_flipped == 2
    np.testing.assert_allclose(n[2:4], [[-1, 0, 0]] * 2, atol=1e-12)  # out of the cliff
    ground = build_grid(m, margin=0.5)
    r = query_points(ground, [[0.9, 0.5, 0.5], [1.1, 0.5, 0.5]], 0.0)
    assert r["gap"][0] > 0 and r["gap"][1] < 0  # in front of the wall / inside the cliff


def test_non_orientable_mesh_is_refused():
    # A Moebius strip: no consistent winding exists.
    k = 24
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ring = []
    for s in (-0.2, 0.2):
        ring.append(np.column_stack([(1 + s * np.cos(t / 2)) * np.cos(t), (1 + s * np.cos(t / 2)) * np.sin(t),
                                     s * np.sin(t / 2)]))
    v = np.vstack(ring)
    f = []
    for i in range(k):
        j = (i + 1) % k
        a, b, c, d = i, j, k + i, k + j
        if j == 0:
            b, d = k + 0, 0  # the half twist joins the two rims
        f += [[a, b, d], [a, d, c]]
    with pytest.raises(MeshError, match="not consistently orientable"):
        mesh_from_arrays(v, f)


def test_face_index_out_of_range_is_refused():
    with pytest.raises(MeshError, match="outside 0..3"):
        mesh_from_arrays(square(), [[0, 1, 7]])


# ----------------------------------------------------------------------------- files


def test_obj_round_trip_with_materials(tmp_path):
    z = np.random.default_rng(0).normal(0, R, (9, 11))
    cm = np.where(np.arange(10)[None, :] < 4, "isotropic", "anisotropic").repeat(8, axis=0)
    mesh = heightfield_to_mesh(z, 0.1, -0.2, 0.013, 0.017, class_map=cm)
    assert mesh.class_names == ("anisotropic", "isotropic")
    for mtllib in (False, True):
        path = tmp_path / f"t{mtllib}.obj"
        save_obj(mesh, path, mtllib=mtllib)
        back = load_mesh(path)
        np.testing.assert_array_equal(back.vertices, mesh.vertices)
        np.testing.assert_array_equal(back.faces, mesh.faces)
        np.testing.assert_array_equal(back.face_class, mesh.face_class)
        assert back.class_names == mesh.class_names
        assert back.report.n_flipped == 0 and back.report.n_degenerate == 0
    assert (tmp_path / "tTrue.mtl").read_text().count("newmtl") == 2


def test_obj_material_mapping_and_friction_map(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
                 "usemtl Rock.001\nf 1 2 3\nusemtl Sand\nf 1 3 4\nusemtl Rock.001\nf 2 5 6\n")
    m = load_mesh(p, materials={"Rock.001": "anisotropic", "Sand": "isotropic"})
    assert m.report.material_names == ("Rock.001", "Sand")
    assert list(m.face_classes()) == ["anisotropic", "isotropic", "anisotropic"]
    with pytest.raises(MeshError, match="material 'Sand' has no friction class"):
        load_mesh(p, materials={"Rock.001": "anisotropic"})
    m = load_mesh(p, materials=lambda x, y: np.where(x > 1, "isotropic", "anisotropic"))
    assert list(m.face_classes()) == ["anisotropic", "anisotropic", "isotropic"]
    with pytest.raises(MeshError, match="not in the friction table"):
        build_grid(load_mesh(p))  # names 'Rock.001', 'Sand' are no friction class


def test_y_up_file_is_reoriented(tmp_path):
    p = tmp_path / "yup.obj"
    # a plane at height y = 0.25 in a Y-up file, wound to face +y
    p.write_text("v 0 0.25 0\nv 0 0.25 -1\nv 1 0.25 -1\nv 1 0.25 0\nf 1 4 3\nf 1 3 2\n")
    m = load_mesh(p, up_axis="y", scale=2.0, translate=(0, 0, 1.0))
    np.testing.assert_allclose(m.vertices[:, 2], 1.5)
    np.testing.assert_allclose(m.face_normals(), [[0, 0, 1]] * 2, atol=1e-15)
    assert m.report.n_flipped == 0
    np.testing.assert_allclose(m.bounds[:, :2], [[0, 0], [2, 2]])
    z_up = load_mesh(p)  # read as Z-up the same file is a vertical wall
    assert np.allclose(z_up.face_normals()[:, 2], 0)


def test_ply_and_stl_load_through_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    mesh = grid_mesh(n=6)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    for ext in ("ply", "stl"):
        path = tmp_path / f"m.{ext}"
        tm.export(path)
        m = load_mesh(path)
        assert m.n_faces == mesh.n_faces
        np.testing.assert_allclose(np.sort(m.triangles().reshape(-1, 9), axis=0),
                                   np.sort(mesh.triangles().reshape(-1, 9), axis=0), atol=1e-6)
    p = tmp_path / "q.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                 "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                 "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    m = load_mesh(p)
    assert m.report.n_polygons_triangulated == 1 and m.n_faces == 2


@pytest.mark.skipif(not MARS.exists(), reason=f"real terrain {MARS} not available")
def test_real_mars_mesh_loads_crops_and_queries():
    full = load_mesh(MARS, up_axis="y")  # PROVENANCE: metres, Y up
    rep = full.report
    assert rep.n_faces_in == 41104 and rep.n_degenerate >= 1
    assert rep.n_faces == rep.n_faces_in - rep.n_degenerate
    assert np.median(full.face_normals()[:, 2]) > 0.7  # reoriented: the ground faces up
    assert 3.0 < np.ptp(full.vertices[:, 2]) < 6.0  # about 4.3 m relief along the new z
    crop = (-23.0, -21.5, 41.5, 43.0)  # a 1.5 m x 1.5 m patch of the dense area near the rover
    patch = load_mesh(MARS, up_axis="y", crop=crop)
    assert 5000 < patch.n_faces < rep.n_faces and patch.report.n_cropped > 0
    c = patch.face_centroids()
    assert c[:, 0].min() >= crop[0] and c[:, 0].max() <= crop[1]
    ground = build_grid(patch)
    assert grid_stats(ground).max_faces_per_cell == ground.capacity
    rng = np.random.default_rng(0)
    v = patch.vertices[rng.integers(0, patch.n_vertices, 3000)]
    pts = v + np.column_stack([rng.normal(0, 0.005, (3000, 2)), rng.uniform(-0.5 * R, 1.2 * R, 3000)])
    r = query_points(ground, pts, R)
    assert np.mean(r["status"] == 0) > 0.95
    ok = r["status"] == 0
    assert np.all(np.isfinite(r["normal"][ok])) and np.all(np.isfinite(r["gap"][ok]))
    assert np.median(r["normal"][ok][:, 2]) > 0.5
    sub = slice(0, 300)
    assert_same_queries({k: a[sub] for k, a in r.items()},
                        query_points(ground, pts[sub], R, "brute"))


# ----------------------------------------------------------------------------- generators


def heights_on_grid(mesh):
    """(z (ny, nx), x, y) of a hole-free generated height-field mesh."""
    v = mesh.vertices
    x, y = np.unique(v[:, 0]), np.unique(v[:, 1])
    z = np.full((len(y), len(x)), np.nan)
    z[np.searchsorted(y, v[:, 1]), np.searchsorted(x, v[:, 0])] = v[:, 2]
    assert np.all(np.isfinite(z))
    return z, x, y


@pytest.mark.parametrize("gen,kw", [(asphalt, dict(size=1.0)), (gravel_sand, dict(size=5 * L, resolution=3 * R)),
                                    (mars, dict(size=1.0))])
def test_generators_are_deterministic(gen, kw):
    a, b, c = gen(7, **kw), gen(7, **kw), gen(8, **kw)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_class, b.face_class)
    assert not np.array_equal(a.vertices, c.vertices)
    assert a.report.n_flipped == 0 and a.report.n_degenerate == 0
    assert np.all(a.face_normals()[:, 2] > 0)


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_asphalt_is_mostly_flat_with_bumps_and_cracks(seed):
    m = asphalt(seed, size=2.0, n_cracks=3)  # the default's crack density (30 on 64 m^2) on 4 m^2
    z, x, _ = heights_on_grid(m)
    med = np.median(z)
    assert np.mean(np.abs(z - med) <= R) >= 0.88
    assert z.max() > med + 2.0 * R  # bumps of 1-3 R
    assert med - 2.0 * R < z.min() < med - 1.2 * R  # cracks 1.5 R deep
    cracked = z < med - 0.25 * R
    assert 0.001 < cracked.mean() < 0.05  # narrow grooves
    assert m.class_names == ("anisotropic",)
    assert x[1] - x[0] == pytest.approx(R)


def test_gravel_sand_has_basin_cliffs_and_relief():
    basin = 2 * L
    m = gravel_sand(11, size=5 * L, resolution=1.5 * R, basin_radius=basin)
    z, x, y = heights_on_grid(m)
    assert np.ptp(z) > 30 * R
    dx = x[1] - x[0]
    steep = []
    for theta in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        r = np.arange(0.85 * basin, 1.15 * basin, dx)
        i = np.round((r * np.cos(theta) - x[0]) / dx).astype(int)
        j = np.round((r * np.sin(theta) - y[0]) / dx).astype(int)
        prof = z[j, i]
        run = int(np.ceil(13 * R / dx))  # rise within a horizontal run of 13 R (the widest cliff: 12 R)
        rise = (prof[run:] - prof[:-run]).max()
        assert rise > 15 * R, (theta, rise / R)
        run = int(np.ceil(4.5 * R / dx))
        steep.append((prof[run:] - prof[:-run]).max() / R)
    # the cliffs' width varies around the rim (3 R .. 12 R): steep on one side, smoother on the other
    assert max(steep) > 15 and min(steep) < 0.6 * max(steep), steep
    cls = m.face_classes()
    c = m.face_centroids()
    rc = np.hypot(c[:, 0], c[:, 1])
    assert np.all(cls[rc < 0.9 * basin] == "isotropic")
    assert np.all(cls[rc > 1.1 * basin] == "anisotropic")


def test_mars_is_rough_with_rocks():
    m = mars(2, size=1.5)
    z, _, _ = heights_on_grid(m)
    assert z.std() > R
    slope = np.abs(np.diff(z, axis=1)).max() / (1.5 * R)
    assert slope > 1.0  # rock flanks are steep
    assert np.all(np.isfinite(z))


def test_heightmap_import_png_and_npz(tmp_path):
    from PIL import Image

    raw = (np.arange(20)[None, :] * 1000 + np.arange(15)[:, None] * 7).astype(np.uint16)
    Image.fromarray(raw).save(tmp_path / "h.png")
    m = heightmap_to_mesh(tmp_path / "h.png", dx=0.01, height_scale=0.5)
    z, x, y = heights_on_grid(m)
    np.testing.assert_allclose(z, 0.5 * raw[::-1] / 65535.0)  # row 0 is north
    assert x[0] == pytest.approx(-0.095) and m.n_faces == 2 * 19 * 14
    with pytest.raises(MeshError, match="needs the grid spacing"):
        heightmap_to_mesh(tmp_path / "h.png")

    zz = np.random.default_rng(0).normal(size=(6, 8))
    zz[2, 3] = np.nan  # a hole: the four cells touching it are left out
    np.savez(tmp_path / "h.npz", z=zz, dx=0.02, x0=1.0, y0=2.0)
    m = heightmap_to_mesh(tmp_path / "h.npz")
    assert m.n_faces == 2 * (5 * 7 - 4)
    assert m.bounds[0, 0] == pytest.approx(1.0) and m.bounds[0, 1] == pytest.approx(2.0)
    assert m.bounds[1, 0] == pytest.approx(1.14)


def test_default_friction_classes():
    assert MU_F == pytest.approx(0.8 / (9.81 * 0.1))
    assert FRICTION_CLASSES["anisotropic"] == pytest.approx((MU_F, 1.5 * MU_F, 10 * MU_F))
    assert FRICTION_CLASSES["isotropic"] == pytest.approx((MU_F, 1.5 * MU_F, MU_F))


# ----------------------------------------------------------------------------- candidate cache


def random_path(ground, rng, n, step):
    """An element's successive positions: a random walk with steps of ~`step` [m] in x-y,
    wrapping over the indexed region (so it also leaves it), at a height above the surface that
    wanders between 1 R below it and 2 R above it (beyond the search radius: status 2)."""
    x0, x1, y0, y1 = ground.region
    xy = rng.uniform([x0, y0], [x1, y1]) + np.cumsum(rng.normal(0.0, step / np.sqrt(2), (n, 2)), axis=0)
    xy = np.array([x0 - 0.01, y0 - 0.01]) + np.mod(xy - [x0 - 0.01, y0 - 0.01], [x1 - x0 + 0.02, y1 - y0 + 0.02])
    h = 0.5 * R + np.cumsum(rng.normal(0.0, 0.3 * step, n))
    h = -R + np.abs(np.mod(h + R, 6 * R) - 3 * R)  # reflected into [-R, 2 R]
    z = surface_heights(ground, xy[:, 0], xy[:, 1])
    z = np.where(np.isfinite(z), z, 0.0) + h
    return np.column_stack([xy, z])


def assert_identical(a, b):
    """Bit-identical query results (the cache must not change a single bit)."""
    for key in ("status", "face", "closest", "normal", "gap", "mu"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.slow
@pytest.mark.parametrize("seed,skin", [(0, 2e-4), (1, 5e-4), (2, 2e-3), (3, 0.0)])
def test_cached_query_is_identical_to_the_grid_along_paths(seed, skin):
    """An element's path through the candidate cache gives bit for bit the grid query's (and
    the brute force's) answers, while the cached lists answer most queries."""
    mesh = grid_mesh(seed=seed, classes=True)
    ground = build_grid(mesh, margin=1.5 * R)
    rng = np.random.default_rng(seed + 20)
    paths = [random_path(ground, rng, 1500, s) for s in (2e-5, 1e-4, 5e-4, 3e-3)]
    for pts in paths:
        c = query_points(ground, pts, R, "cached", skin=skin)
        assert_identical(c, query_points(ground, pts, R, "grid"))
    pts = np.concatenate(paths)
    c = query_points(ground, pts, R, "cached", skin=skin)
    b = query_points(ground, pts, R, "brute")
    assert_identical(c, b)
    assert np.bincount(c["status"], minlength=3).min() > 10  # all three statuses on the paths
    if skin > 0:
        slow = c["reused"][:1500]  # the slowest path: the cache answers most queries
        assert slow.mean() > 0.5 and not slow.all()
        assert not c["reused"][4500:].all()  # the fast path rebuilds its lists
    else:  # points high above their cell are answered at once; with no skin, a list still serves
        # moves where the faces it left out are farther than the move (an empty list above the margin)
        high = _above_cell_top(ground, pts)
        assert c["reused"][high].all() and (c["status"][high] == 2).all()
        assert c["reused"][(c["status"] == 2) & ~high].any()


def _above_cell_top(ground, pts):
    """Points inside the region more than the search radius above every face listed in their cell."""
    x0, x1, y0, y1 = ground.region
    inside = (pts[:, 0] >= x0) & (pts[:, 0] < x1) & (pts[:, 1] >= y0) & (pts[:, 1] < y1)
    ix = np.clip(((pts[:, 0] - x0) / ground.cell_size).astype(int), 0, ground.nx - 1)
    iy = np.clip(((pts[:, 1] - y0) / ground.cell_size).astype(int), 0, ground.ny - 1)
    return inside & (pts[:, 2] - ground.cell_top[iy * ground.nx + ix] > ground.margin + 1e-9)


def test_cell_top_bounds_the_listed_faces_and_answers_high_points_at_once():
    """cell_top is the highest vertex of each cell's listed faces; a point more than the search
    radius above it gets status 2 without a search, as the brute force says, and a point just
    below that height is still searched (and gets the brute force's answer)."""
    mesh = grid_mesh(seed=4, classes=True)
    ground = build_grid(mesh, margin=1.5 * R)
    for c in range(ground.nx * ground.ny):
        faces = ground.cell_faces[c, :ground.cell_count[c]]
        top = mesh.vertices[mesh.faces[faces]][..., 2].max() if faces.size else -np.inf
        assert ground.cell_top[c] == top
    rng = np.random.default_rng(5)
    x0, x1, y0, y1 = ground.region
    xy = rng.uniform([x0, y0], [x1, y1], (400, 2))
    ix = ((xy[:, 0] - x0) / ground.cell_size).astype(int)
    iy = ((xy[:, 1] - y0) / ground.cell_size).astype(int)
    top = ground.cell_top[iy * ground.nx + ix]
    keep = np.isfinite(top)
    xy, top = xy[keep], top[keep]
    for dz, shortcut in ((ground.margin * 1.001 + 1e-9, True), (ground.margin * 0.999, False)):
        pts = np.column_stack([xy, top + dz])
        c = query_points(ground, pts, R, "cached", skin=5e-4)
        assert_identical(c, query_points(ground, pts, R, "brute"))
        if shortcut:
            assert (c["status"] == 2).all() and c["reused"].all()
        else:
            assert not c["reused"][0]  # the first query of the path has no list: it searched


def test_cached_query_sees_a_face_that_was_not_in_the_list():
    """An element gliding at constant height towards a cliff: the wall face starts far outside
    its candidate list and becomes the nearest face mid-way; the cache must hand over to it
    at exactly the step the brute force does (a cache that trusted its list would not)."""
    mesh = _step_mesh(second_step=False)
    ground = build_grid(mesh, cell_size=0.02, margin=2 * R)
    skin = 1e-3
    t = np.linspace(0.0, 1.0, 4001)
    pts = np.column_stack([0.05 + 0.035 * t, np.full_like(t, 0.1), np.full_like(t, 1.2 * R)])
    c = query_points(ground, pts, R, "cached", skin=skin)
    b = query_points(ground, pts, R, "brute")
    assert_identical(c, b)
    on_floor = np.abs(c["normal"][:, 2] - 1) < 1e-9
    assert on_floor[0] and not on_floor[-1]  # the nearest face changed from floor to wall
    switch = np.flatnonzero(~on_floor)[0]
    assert c["reused"][switch - 20:switch].any()  # the steps just before were answered by lists
    assert c["reused"].mean() > 0.8


def test_cached_query_keeps_an_empty_list_above_the_margin_and_hands_over_on_descent():
    """An element 2.5 R above a floor, 2.8 R from a wall whose top is in its cell's list (so the
    cell-top shortcut does not apply): no face within the margin, and its empty list keeps
    answering while it glides (it searched its cell at every step before); then it descends
    into the margin, where the floor must take over at exactly the brute force's step."""
    mesh = _step_mesh(second_step=False)
    ground = build_grid(mesh, cell_size=0.02, margin=2 * R)
    t = np.linspace(0.0, 1.0, 2001)
    glide = np.column_stack([np.full_like(t, 0.065), 0.03 + 0.14 * t, np.full_like(t, 2.5 * R)])
    assert not _above_cell_top(ground, glide).any()
    descend = np.column_stack([np.full_like(t, 0.065), np.full_like(t, 0.17), (2.5 - 2.0 * t) * R])
    pts = np.concatenate([glide, descend])
    c = query_points(ground, pts, R, "cached", skin=1e-3)
    assert_identical(c, query_points(ground, pts, R, "brute"))
    assert (c["status"][:2001] == 2).all() and c["reused"][1:2001].mean() > 0.9
    on_floor = (c["status"] == 0) & (np.abs(c["normal"][:, 2] - 1) < 1e-9)
    first = np.flatnonzero(on_floor)[0]
    assert 2001 < first and on_floor[first:].all()
    assert c["reused"][2001:first].mean() > 0.5  # the descent is answered by lists until the floor is near


def test_cached_query_drops_the_part_of_a_tie_set_a_new_minimum_leaves_behind():
    """Three stacked horizontal faces under p at depths h + 1.5 TIE, h + 0.6 TIE and h, listed
    in that order (as after a move that reordered them): the first two tie, the third is a new
    minimum that ties with the second only. The answer is the tie rule over {second, third}
    (the lower id, 1), as the grid query says; keeping the whole set would give face 0."""
    from snakenav.ground.grid import TIE
    from snakenav.ground.grid_cache import cached_nearest_hot, new_cache
    from snakenav.ground.grid_query import mesh_nearest

    h = 0.005
    tri = np.array([[-0.01, -0.01], [0.02, -0.01], [-0.01, 0.02]])
    depths = [h + 1.5 * TIE, h + 0.6 * TIE, h]
    v = np.vstack([np.column_stack([tri, np.full(3, -dep)]) for dep in depths])
    mesh = mesh_from_arrays(v, np.arange(9).reshape(3, 3))
    ground = build_grid(mesh, margin=2 * R)
    g = ground.arrays()
    p = (0.0, 0.0, 0.0)
    st, f, *_ = mesh_nearest(g, *p)
    assert (st, f) == (0, 1)
    cf, cd = new_cache(1)
    K = CACHE_SLOTS
    cf[0, 0], cf[0, 1:4] = 3, [0, 1, 2]  # listed in that order; distance bounds 0 (valid, no skip)
    cf[0, K + 1] = int((p[1] - g.y0) * g.inv_cell) * g.nx + int((p[0] - g.x0) * g.inv_cell)
    cd[0, K:K + 3], cd[0, K + 3] = p, np.inf  # no other face anywhere
    ok, st, f, qx, qy, qz, d = cached_nearest_hot(g.x0, g.y0, g.inv_cell, g.nx, g.ny, g.cutoff, g.face_data,
                                                  g.cell_top, cf, cd, 0, *p)
    assert ok and (st, f) == (0, 1) and d == mesh_nearest(g, *p)[5]


def test_cached_query_with_more_faces_near_a_point_than_list_slots():
    """A fan of 40 thin triangles around one vertex: more faces tie near it than the cache
    holds (CACHE_SLOTS), so lists overflow; answers stay those of the grid and brute force."""
    k = 40
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    v = np.vstack([[0.0, 0.0, 0.0], np.column_stack([0.02 * np.cos(ang), 0.02 * np.sin(ang),
                                                      0.002 * np.sin(3 * ang)])])
    f = np.column_stack([np.zeros(k, int), 1 + np.arange(k), 1 + (np.arange(k) + 1) % k])
    mesh = mesh_from_arrays(v, f)
    assert CACHE_SLOTS < k
    ground = build_grid(mesh, margin=2 * R)
    rng = np.random.default_rng(1)
    path = np.cumsum(rng.normal(0, 2e-5, (3000, 3)), axis=0) + [0.0, 0.0, 0.5 * R]
    path = np.concatenate([path, rng.normal(0, 1e-10, (200, 3)), path[:, :] * [50, 50, 1]])
    c = query_points(ground, path, R, "cached", skin=5e-4)
    assert_identical(c, query_points(ground, path, R, "grid"))
    assert_identical(c, query_points(ground, path, R, "brute"))


def test_elevation_statistics_measure_the_generators_features():
    """`terrain info`'s elevation statistics recover what the generators put in (units of R)."""
    from snakenav.ground.grid import build_grid
    from snakenav.ground.statistics import elevation_statistics

    def build_mesh_ground(mesh):
        return build_grid(mesh)

    st = elevation_statistics(build_mesh_ground(asphalt(3, size=2.0, n_cracks=3)), R)
    assert st["fraction_within_1R"] >= 0.88  # "predominantly flat"
    assert 3.0 < st["height_range_R"] < 8.0
    b, c = st["bumps"], st["cracks"]
    assert b["count"] >= 10 and 2.0 <= b["height_R"]["max"] <= 5.0  # bumps of 1..3 R (overlaps add up)
    assert 2.0 <= b["diameter_R"]["median"] <= 20.0
    assert c["count"] >= 1 and 1.2 <= c["depth_R"]["max"] <= 2.0  # cracks 1.5 R deep
    assert c["width_R"]["median"] < 4.0 and c["length_R"]["max"] > 30.0  # narrow and long (1-3 L = 89-267 R)
    assert "boundaries" not in st  # one material
    gs = elevation_statistics(build_mesh_ground(gravel_sand(11, size=5 * L, resolution=2 * R, basin_radius=1.5 * L)),
                              R)
    assert gs["height_range_R"] > 30.0
    rim = gs["boundaries"]["anisotropic/isotropic"]
    assert rim["from"] == "isotropic" and rim["rise_median_R"] > 15.0  # cliffs above 15 R, climbed from the sand
    with pytest.raises(ValueError, match="radius"):
        elevation_statistics(build_mesh_ground(asphalt(3, size=0.5)), -1.0)
