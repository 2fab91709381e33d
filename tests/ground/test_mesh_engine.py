"""The mesh ground inside the engine: flat mesh == analytic plane, and a real Mars patch."""

from pathlib import Path

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.grid import build_grid
from snakenav.ground.grid_cache import query_points
from snakenav.ground.loading import MeshLoad
from snakenav.ground.mesh import load_mesh
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

MARS = Path(__file__).resolve().parents[3] / "shared" / "terrains" / "mars-spirit-navcam.obj"
L = 0.8


def flat_mesh_ground(size=4.0, h=0.02):
    n = int(round(size / h)) + 1
    z = np.zeros((n, n))
    mesh = heightfield_to_mesh(z, x0=-size / 2, y0=-size / 2, dx=h, face_class="anisotropic")
    return Ground(mesh=build_grid(mesh))


def test_flat_mesh_reproduces_the_analytic_plane():
    """Same gaits on z = 0 as a plane and as a triangle mesh (edge 2 cm) for 5 s.

    Both give normal +z (to 1e-14) and the same gap, but frictional crawling is extremely
    sensitive: moving the plane run's nodes by 1e-14 m changes its nodes by ~1 mm after 1 s.
    So the mesh run must stay as close to the plane run as that perturbed plane run does
    (within 5x, or 2 mm), for the centre of mass and the heading.
    """
    spec = SnakeSpec()
    plane = build_model(spec, Ground(FrictionMap.uniform("anisotropic")))
    mesh = build_model(spec, flat_mesh_ground())
    ctl = Control(np.array([0.0, 1.0]), np.array([0.0, 0.2]))
    sp, sm = init_state(plane, 2, tail=(-0.5, 0.1)), init_state(mesh, 2, tail=(-0.5, 0.1))
    sq = sp.copy()
    sq.x[2] += 1e-14
    for _ in range(5):
        sp, op = advance(plane, sp, ctl)
        sq, oq = advance(plane, sq, ctl)
        sm, om = advance(mesh, sm, ctl)
    assert om.finite.all() and (om.off_ground == 0).all()
    travelled = np.linalg.norm(op.com[:2] - np.array([[-0.1], [0.1]]), axis=0)
    assert np.all(travelled > 0.3)
    d_mesh = np.linalg.norm(om.com - op.com, axis=0)
    d_pert = np.linalg.norm(oq.com - op.com, axis=0)
    assert np.all(d_mesh < np.maximum(5 * d_pert, 2e-3)), (d_mesh, d_pert)
    dh = np.abs(np.angle(np.exp(1j * (om.heading - op.heading))))
    assert np.all(dh < 0.05), dh


def test_elements_leaving_the_terrain_are_flagged_not_crashed():
    ground = flat_mesh_ground(size=1.2)
    model = build_model(SnakeSpec(), ground)
    state = init_state(model, 1, tail=(-0.55, 0.0))
    for _ in range(6):
        state, out = advance(model, state, Control.constant(1))
    assert out.off_ground[0] > 0  # the head slithered off the 1.2 m patch (after ~5 s)
    assert np.all(np.isfinite(state.x))


@pytest.mark.slow
@pytest.mark.skipif(not MARS.exists(), reason=f"real Mars terrain not found at {MARS}")
def test_on_the_raw_mars_scan_every_failure_is_flagged_per_snake():
    """MER Spirit Navcam mesh (Y-up, metres): reoriented to Z-up, a 4 m x 4 m patch cropped and
    indexed as read; snakes whose elements get caught in the scan's defects are flagged (deep
    penetration) and frozen, each with its reason, none pushed through."""
    # the dense area near the rover, (-24..-20, 40.5..44.5) m, moved to the origin
    patch = load_mesh(MARS, up_axis="y", translate=(22.0, -42.5, 0.0), crop=(-2.0, 2.0, -2.0, 2.0))
    assert patch.report.n_cropped > 0
    grid = build_grid(patch)
    # Under the default penetration limit (R: an element's centreline reached the surface) the
    # raw scan flags every one of these starts within 20 s as "deep penetration" (overlapping
    # stereo layers and rocks sharper than an element: contact is queried at element centres);
    # each is reported per snake and frozen, none is pushed through.
    flagged = build_model(SnakeSpec(), Ground(mesh=grid))
    st = init_state(flagged, 4, tail=np.array([[-1.6, -1.2], [-1.7, -0.8], [-1.5, -1.5], [-1.2, -1.3]]).T,
                    heading=np.zeros(4))
    for _ in range(20):
        st, o = advance(flagged, st, Control(np.ones(4), np.array([0.7, 0.2, 0.7, 0.2])))
    assert all(bool(r) != f for r, f in zip(o.fail_reason, o.finite)), o.fail_reason
    assert (~o.finite).sum() >= 1, "the raw scan's defects catch these starts (all four, measured)"
    # none at the start: the snakes start resting on the scan (each node at a resting sphere's height)
    assert np.all(st.fail_time[~o.finite] > 0.05), (st.fail_time, o.fail_reason)


@pytest.mark.slow
@pytest.mark.skipif(not MARS.exists(), reason=f"real Mars terrain not found at {MARS}")
def test_on_the_top_surface_of_the_mars_scan_snakes_run_20_s_unflagged():
    """The same scan through ``--surface top`` (its upper layer resampled at 1 cm, the holes
    filled, snakenav.ground.scan), with the contact's backstop (kernels.BACKSTOP_ONSET): from 12
    seeded starts (two seeds) on the densely observed part near the rover, in a 6 m crop, snakes
    steering in circles with the full lifted gait run 20 s under the default penetration limit
    R.  Measured 11 of 12 with the backstop gain of 19 k (60 k since), the same compiled in the process and loaded from numba's cache and
    with 1 or 2 threads (the motion on this ground is chaotic, docs/terrains.md); on the raw
    scan all four starts of the test above are flagged."""
    top = MeshLoad(up_axis="y", translate=(22.0, -42.5, 0.0), crop=(-3.0, 3.0, -3.0, 3.0), surface="top").load(MARS)
    ground = Ground(mesh=build_grid(top))
    model = build_model(SnakeSpec(), ground)
    tails, heads = [], []
    for seed in (5, 6):
        rng = np.random.default_rng(seed)
        k = 0
        while k < 6:  # poses whose straight layout fits the ground (init_state refuses the others)
            t = np.array([rng.uniform(-1.6, -0.2), rng.uniform(-1.6, 0.6)])
            h = rng.uniform(0.0, 2.0 * np.pi)
            try:
                init_state(model, 1, tail=t[:, None], heading=np.array([h]))
            except ValueError as exc:
                assert "too rough to lay the body" in str(exc)
                continue
            tails.append(t)
            heads.append(h)
            k += 1
    B = len(tails)
    state = init_state(model, B, tail=np.array(tails).T, heading=np.array(heads))
    start = state.x[:2].mean(axis=1)
    for _ in range(20):
        state, out = advance(model, state, Control(np.ones(B), np.resize([0.7, 0.2], B)))
    ok = out.finite
    assert ok.sum() >= 9, out.fail_reason
    assert all(bool(r) != f for r, f in zip(out.fail_reason, ok))
    # they crawled, on the surface: element centres within 0.5 R of resting contact (median)
    assert np.all(np.linalg.norm(state.x[:2].mean(axis=1) - start, axis=0)[ok] > 0.25 * L)
    R = model.spec.radius
    centres = 0.5 * (state.x[:, 1:, :] + state.x[:, :-1, :])[:, :, ok].reshape(3, -1).T
    q = query_points(ground.mesh, centres, R)
    found = q["status"] == 0
    assert found.mean() > 0.5
    assert np.all(q["gap"][found] > -R)
    assert abs(np.median(q["gap"][found])) < 0.5 * R


def test_a_thick_snake_rests_on_a_flat_mesh_as_on_the_plane(tmp_path):
    """The mesh search margin follows the snake's radius (2 R): a snake of radius 0.025 m, more
    than the default snake's 2 R = 0.018 m, rests on a flat mesh at its radius, as on the plane,
    instead of sinking until its elements come within a fixed margin of the surface."""
    from snakenav.cli import main

    mesh = tmp_path / "floor.obj"
    mesh.write_text("v -2 -2 0\nv 3 -2 0\nv 3 2 0\nv -2 2 0\nf 1 2 3\nf 1 3 4\n")
    z = {}
    for name, extra in (("plane", []), ("mesh", ["--terrain", str(mesh)])):
        out = tmp_path / name
        assert main(["simulate", "--radius", "0.025", "--dt", "5e-5", "--time", "2", "--out", str(out),
                     "--no-progress", *extra]) == 0
        z[name] = np.load(out / "trajectories.npz")["nodes"][-1, 2, :, 0]
    assert abs(z["plane"].mean() - 0.025) < 1e-4
    assert np.max(np.abs(z["mesh"] - z["plane"])) < 1e-4
