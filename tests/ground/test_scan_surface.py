"""Raw scans as a contact surface (snakenav.ground.scan) and snakes laid clear of rough ground."""

import json
from pathlib import Path

import numpy as np
import pytest

from snakenav.config import SnakeSpec
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.grid import build_grid
from snakenav.ground.grid_cache import query_points
from snakenav.ground.loading import MeshLoad
from snakenav.ground.mesh import MeshError, mesh_from_arrays
from snakenav.ground.scan import harmonic_fill, top_surface
from snakenav.ground.terrain import surface_heights
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

MARS = Path(__file__).resolve().parents[3] / "shared" / "terrains" / "mars-spirit-navcam.obj"
R = SnakeSpec().radius


def _quad(x0, x1, y0, y1, z):
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _layered_scan():
    """A lower layer z = 0 over [0, 1] x [0, 1] m with a hole [0.1, 0.3] x [0.1, 0.3], and an upper
    layer z = 0.02 m over [0, 1] x [0.6, 0.9] (a second stereo wedge)."""
    parts = []
    for x0, x1, y0, y1 in ((0, 1, 0.3, 1), (0, 1, 0, 0.1), (0, 0.1, 0.1, 0.3), (0.3, 1, 0.1, 0.3)):
        parts.append(_quad(x0, x1, y0, y1, 0.0))
    parts.append(_quad(0.0, 1.0, 0.6, 0.9, 0.02))
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + off)
        off += len(v)
    return mesh_from_arrays(np.concatenate(verts), np.concatenate(faces), source="<layered>")


def test_top_surface_keeps_the_upper_layer_and_fills_the_hole():
    raw = _layered_scan()
    top, rep = top_surface(raw, resolution=0.01)
    g = build_grid(top)
    # upper layer where the wedges overlap, the lower one elsewhere, one height per point
    assert np.allclose(surface_heights(g, [0.5, 0.05, 0.2, 0.9], [0.7, 0.8, 0.5, 0.3]), [0.02, 0.02, 0.0, 0.0],
                       atol=1e-12)
    # the hole is filled from its rim (all at 0): flat
    assert np.allclose(surface_heights(g, [0.2, 0.15], [0.2, 0.25]), 0.0, atol=1e-12)
    assert rep.n_holes == 1 and rep.largest_hole_m2 == pytest.approx(0.19 * 0.19, rel=0.15)
    assert rep.n_filled == rep.nx * rep.ny - rep.n_observed > 0
    assert rep.n_overlap > 0 and rep.max_layer_spread == pytest.approx(0.02)
    # the raw scan: a point in the hole has no surface; the overlap has two layers
    rg = build_grid(raw)
    assert np.isnan(surface_heights(rg, 0.2, 0.2))
    q = query_points(rg, np.array([[0.5, 0.75, 0.01]]), R)  # between the layers: the raw scan's trap
    assert q["status"][0] == 0
    # --no-fill-holes leaves the hole open
    open_top, rep2 = top_surface(raw, resolution=0.01, fill_holes=False)
    assert rep2.n_filled == 0
    assert np.isnan(surface_heights(build_grid(open_top), 0.2, 0.2))


def test_harmonic_fill_reproduces_a_plane_and_refuses_an_empty_grid():
    y, x = np.mgrid[0:40, 0:50] * 0.01
    plane = 0.3 * x - 0.2 * y + 0.05
    z = plane.copy()
    z[10:25, 5:30] = np.nan  # an interior hole
    z[30:, 40:] = np.nan  # and one at the corner (zero slope across the border: not a plane there)
    f = harmonic_fill(z)
    assert np.max(np.abs(f[10:25, 5:30] - plane[10:25, 5:30])) < 1e-9  # harmonic functions are reproduced
    assert np.all(np.isfinite(f)) and np.array_equal(f[np.isfinite(z)], z[np.isfinite(z)])
    with pytest.raises(MeshError, match="no height"):
        harmonic_fill(np.full((3, 3), np.nan))


def test_surface_options_are_checked():
    for kw, word in ((dict(surface="smooth"), "surface"), (dict(surface_resolution=0.0), "surface_resolution"),
                     (dict(fill_holes="yes"), "fill_holes")):
        with pytest.raises(ValueError, match=word):
            MeshLoad(**kw)
    with pytest.raises(MeshError, match="coarser than"):
        top_surface(_layered_scan(), resolution=5.0)


def _bumpy(amplitude=R, wavelength=0.06, size=1.2, dx=0.004):
    n = int(size / dx) + 1
    x = (np.arange(n) - (n - 1) / 2) * dx
    gx, gy = np.meshgrid(x, x)
    z = amplitude * np.sin(2 * np.pi * gx / wavelength) * np.cos(2 * np.pi * gy / (1.3 * wavelength))
    return heightfield_to_mesh(z, x0=x[0], y0=x[0], dx=dx)


@pytest.mark.parametrize("heading", [0.0, 0.7, 1.4])
def test_snakes_start_clear_of_rough_ground(heading):
    """Laid on bumps of R at 6 cm wavelength (slopes up to 43 deg), every node and element centre starts at least
    (almost) R from the surface; laying nodes at h + R, as before, sank element centres ~R/4 deep."""
    ground = Ground(mesh=build_grid(_bumpy()))
    model = build_model(SnakeSpec(), ground)
    st = init_state(model, 1, tail=np.array([[-0.3], [-0.3]]), heading=np.array([heading]))
    x = st.x[:, :, 0]
    pts = np.concatenate([x.T, (0.5 * (x[:, 1:] + x[:, :-1])).T])
    q = query_points(ground.mesh, np.ascontiguousarray(pts), R)
    assert np.all(q["status"] == 0)
    assert q["gap"].min() > -0.1 * R
    # the elements keep their rest length
    lengths = np.linalg.norm(np.diff(x, axis=1), axis=0)
    assert np.allclose(lengths, model.rest_lengths, rtol=0.02)
    # the old placement (nodes at the surface height + R) would have started deep in the bumps
    zs = surface_heights(ground.mesh, x[0], x[1]) + R
    old = np.column_stack([x[0], x[1], zs])
    mid = 0.5 * (old[1:] + old[:-1])
    assert query_points(ground.mesh, np.ascontiguousarray(mid), R)["gap"].min() < -0.15 * R


@pytest.mark.slow
@pytest.mark.parametrize("tail_x", [-0.3, -0.45])
def test_a_start_across_a_step_higher_than_an_element_is_laid_over_it(tail_x):
    """A 5 cm rock edge (5.6 R, three elements high) across the body: the start layout climbs it
    (the horizontal step bisected where the fixed point cannot keep the rest length), each element
    keeping its rest length and clear of the ground, and the snake then crawls unflagged; laid
    along the edge it is straight as before."""
    n = 601
    xs = (np.arange(n) - 300) * 0.002
    z = np.where(xs[None, :] > 0.0, 0.05, 0.0) * np.ones((n, 1))  # a 5 cm rock edge at x = 0
    ground = Ground(mesh=build_grid(heightfield_to_mesh(z, x0=xs[0], y0=xs[0], dx=0.002)))
    model = build_model(SnakeSpec(), ground)
    st = init_state(model, 2, tail=np.array([[-0.3, tail_x], [-0.4, 0.0]]), heading=np.array([np.pi / 2, 0.0]))
    x = st.x[:, :, 1]
    lengths = np.linalg.norm(np.diff(x, axis=1), axis=0)
    assert np.allclose(lengths, model.rest_lengths, rtol=0.02)
    assert x[2, 0] == pytest.approx(R) and x[2, -1] == pytest.approx(0.05 + R)  # tail below, head on top
    assert (np.diff(x[2]) > 0.5 * model.rest_lengths).sum() >= 2  # the elements that climb the wall
    assert np.all(np.isfinite(st.Q)) and np.allclose(np.linalg.norm(st.Q[6:9], axis=0), 1.0)
    pts = np.concatenate([x.T, (0.5 * (x[:, 1:] + x[:, :-1])).T])
    q = query_points(ground.mesh, np.ascontiguousarray(pts), R)
    assert np.all(q["status"] == 0) and q["gap"].min() > -0.1 * R
    assert np.allclose(st.x[2, :, 0], R)  # along the edge: flat and straight
    for _ in range(2):
        st, out = advance(model, st, Control(np.zeros(2), np.zeros(2)))
    assert np.all(out.finite), out.fail_reason


def test_cli_terrain_info_and_simulate_on_the_top_surface(tmp_path, capsys):
    from snakenav.cli import main
    from snakenav.ground.mesh import save_obj

    path = tmp_path / "layered.obj"
    save_obj(_layered_scan(), path)
    assert main(["terrain", "info", str(path), "--surface", "top", "--surface-resolution", "0.02", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scan_surface"]["n_holes"] == 1 and info["scan_surface"]["resolution"] == 0.02
    assert main(["terrain", "info", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scan_surface"] is None
    out = tmp_path / "sim"
    assert main(["simulate", "--terrain", str(path), "--surface", "top", "--tail", "0.05", "0.2", "--time", "1",
                 "--out", str(out), "--no-progress"]) == 0
    z = np.load(out / "trajectories.npz")["nodes"][-1, 2, :, 0]
    assert np.all(z > 0.5 * R) and np.all(z < 3 * R)  # across the filled hole on the lower layer, not through it


@pytest.mark.skipif(not MARS.exists(), reason=f"real Mars terrain not found at {MARS}")
def test_mars_patch_top_surface_has_one_layer_and_no_holes():
    raw = MeshLoad(up_axis="y", translate=(22.0, -42.5, 0.0), crop=(-2.0, 2.0, -2.0, 2.0)).load(MARS)
    top = MeshLoad(up_axis="y", translate=(22.0, -42.5, 0.0), crop=(-2.0, 2.0, -2.0, 2.0), surface="top").load(MARS)
    rep = top.scan
    assert rep.n_overlap > 0 and rep.n_holes > 10  # the scan has both defects
    assert 0.6 < rep.n_observed / (rep.nx * rep.ny) < 0.8
    rg, tg = build_grid(raw), build_grid(top)
    rng = np.random.default_rng(3)
    px, py = rng.uniform(-1.5, 0.5, 400), rng.uniform(-1.5, 1.0, 400)
    zr, zt = surface_heights(rg, px, py), surface_heights(tg, px, py)
    assert np.isnan(zr).any() and np.isfinite(zt).all()  # the holes are gone
    ok = np.isfinite(zr)
    # where the scan has data the top surface is its upper layer, within the resampling error
    assert np.median(np.abs(zt[ok] - zr[ok])) < 2e-3
