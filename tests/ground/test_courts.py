"""Friction courts I-IV: coefficients at sample points (reference and compiled lookups), and a
snake lying across court I's disc boundary feels both materials."""

from __future__ import annotations

import numpy as np
import pytest

from snakenav.config import FrictionClass, FrictionMap, SnakeSpec
from snakenav.ground.courts import COURTS, court, material_grid, material_names_at
from snakenav.ground.plane import friction_map_arrays, material_at
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

L = 0.8
ANISO = FrictionClass.preset("anisotropic")
ISO = FrictionClass.preset("isotropic")
A, I = (ANISO.mu_f, ANISO.mu_b, ANISO.mu_t), (ISO.mu_f, ISO.mu_b, ISO.mu_t)

# (x, y) in L -> expected coefficients, on both sides of every boundary
SAMPLES = {
    "court-I": [((0, 0), A), ((2.9, 0), A), ((3.1, 0), I), ((0, -3.1), I), ((2, 2), A),
                ((2.2, 2.2), I), ((-6, 5), I)],
    "court-II": [((0, 0), I), ((2.9, 0), I), ((3.1, 0), A), ((0, -3.1), A), ((2, 2), I),
                 ((2.2, 2.2), A), ((-6, 5), A)],
    "court-III": [((0, 0), A), ((0, 1.4), A), ((5, -1.4), A), ((0, 1.6), I), ((-3, -2), I),
                  ((7, 4), I)],
    "court-IV": [((0, 0), A), ((1.9, 3), A), ((2.1, -3), I), ((3, 0), I), ((-3, 7), I),
                 ((-3.9, 0), I), ((-4.1, 1), A), ((4.1, 0), A), ((-1.9, 0), A), ((6, 6), A)],
}


@pytest.mark.parametrize("name", list(SAMPLES))
def test_court_coefficients_at_sample_points(name):
    fmap = court(name)
    assert fmap.name == name
    class_mu, base, regions = friction_map_arrays(fmap)
    pts = np.array([p for p, _ in SAMPLES[name]], dtype=float) * L
    expected = np.array([mu for _, mu in SAMPLES[name]])
    reference = np.array([fmap.coefficients_at(x, y) for x, y in pts])
    compiled = np.array([class_mu[material_at(base, regions, x, y)] for x, y in pts])
    grid = class_mu[material_grid(fmap, pts[:, 0], pts[:, 1])]
    np.testing.assert_allclose(reference, expected, rtol=1e-12)
    np.testing.assert_array_equal(compiled, reference)
    np.testing.assert_array_equal(grid, reference)


def test_compiled_lookup_agrees_with_reference_on_a_dense_grid():
    xs = np.linspace(-7, 7, 57) * L
    for name in COURTS:
        fmap = court(name)
        names = material_names_at(fmap)(xs[None, :], xs[:, None])
        got = np.array([[fmap.materials[fmap.index(n)] for n in row] for row in names])
        got = np.array([[(m.mu_f, m.mu_b, m.mu_t) for m in row] for row in got])
        ref = np.array([[fmap.coefficients_at(x, y) for x in xs] for y in xs])
        np.testing.assert_array_equal(got, ref, err_msg=name)


def test_sizes_are_parameters():
    assert court("court-I", radius=2).coefficients_at(2.5 * L, 0) == I
    assert court("court-I").coefficients_at(2.5 * L, 0) == A
    assert court("court-III", half_width=0.5).coefficients_at(0, 0.6 * L) == I
    four = court("court-IV", centre=5, width=1)
    assert four.coefficients_at(5.4 * L, 0) == I and four.coefficients_at(3 * L, 0) == A
    metres = court("court-I", length=1.0)  # sizes in units of the given L
    assert metres.regions[0].params[2] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="no size"):
        court("court-I", width=2)
    with pytest.raises(ValueError, match="unknown court"):
        court("court-V")
    with pytest.raises(ValueError, match="> 0"):
        court("court-II", radius=-1)
    assert court("COURT-iv").name == "court-IV"
    assert isinstance(court("court-III"), FrictionMap)


def test_snake_across_the_court_I_boundary_feels_both_materials():
    """A snake with its tail 2 m from the centre lies across the disc's rim (r = 2.4 m): after
    1 s of crawling, the lateral contact force on its elements inside the anisotropic disc is
    several times that on its isotropic part, the reverse on court II, while on uniform
    grounds both parts carry similar forces."""
    spec = SnakeSpec()
    ratios = {}
    for name, fmap in (("court-I", court("court-I")), ("court-II", court("court-II")),
                       ("anisotropic", FrictionMap.uniform("anisotropic")),
                       ("isotropic", FrictionMap.uniform("isotropic"))):
        model = build_model(spec, Ground(friction=fmap))
        state = init_state(model, 1, tail=(2.0, 0.0))
        state, out = advance(model, state, Control.constant(1))
        assert out.finite.all()
        lateral = np.abs(out.contact_lateral[:, 0])
        r = np.hypot(0.5 * (out.x[0, 1:, 0] + out.x[0, :-1, 0]), 0.5 * (out.x[1, 1:, 0] + out.x[1, :-1, 0]))
        inside = r < 3 * L
        assert 3 <= inside.sum() <= spec.n_elem - 3
        ratios[name] = lateral[inside].mean() / lateral[~inside].mean()
    assert ratios["court-I"] > 3.0, ratios
    assert ratios["court-II"] < 1 / 3.0, ratios
    assert 0.4 < ratios["anisotropic"] < 2.5 and 0.4 < ratios["isotropic"] < 2.5, ratios


def test_one_friction_scaling_for_uniform_maps_courts_and_mesh_faces(tmp_path):
    """A snake of another length (0.6 m) gets the same Froude-number friction on a uniform map,
    on a court of that material and on a flat mesh: the same coefficients, the same crawl."""
    import numpy as np

    from snakenav.cli import main
    from snakenav.config import FrictionClass, FrictionMap, SnakeSpec, friction_scale
    from snakenav.experiments.terrain import index_terrain
    from snakenav.ground.courts import court
    from snakenav.ground.mesh import load_mesh
    from snakenav.rl.task import TaskSpec
    from snakenav.rl.worlds import friction_map_of

    spec = SnakeSpec(length=0.6)
    expected = FrictionClass.preset("anisotropic", length=0.6)
    assert abs(expected.mu_f - 0.6 / (9.81 * 0.1)) < 1e-12
    uniform = FrictionMap.uniform("anisotropic", **friction_scale(spec)).materials[0]
    courted = next(m for m in court("court-III", **friction_scale(spec)).materials if m.name == "anisotropic")
    task = next(m for m in friction_map_of(TaskSpec(friction="court-III"), spec).materials if m.name == "anisotropic")
    mesh = tmp_path / "floor.obj"
    mesh.write_text("v -3 -3 0\nv 3 -3 0\nv 3 3 0\nv -3 3 0\nf 1 2 3\nf 1 3 4\n")
    faces = index_terrain(load_mesh(mesh), snake=spec).class_mu[0]
    for m in (uniform, courted, task):
        assert (m.mu_f, m.mu_b, m.mu_t) == (expected.mu_f, expected.mu_b, expected.mu_t)
    assert np.allclose(faces, (expected.mu_f, expected.mu_b, expected.mu_t), rtol=0, atol=1e-15)
    # the same crawl: plane, a court-III strip wide enough to hold the whole run, the flat mesh
    runs = {"plane": [], "court": ["--court", "court-III"], "mesh": ["--terrain", str(mesh)]}
    dx = {}
    for name, extra in runs.items():
        out = tmp_path / name
        assert main(["simulate", "--length", "0.6", "--time", "3", "--out", str(out), "--no-progress", *extra]) == 0
        com = np.load(out / "trajectories.npz")["com"]
        dx[name] = com[-1, 0, 0] - com[0, 0, 0]
    assert dx["plane"] > 0.02
    assert abs(dx["court"] - dx["plane"]) < 1e-9  # the same coefficients everywhere on the strip
    assert abs(dx["mesh"] - dx["plane"]) < 0.05 * dx["plane"]
