"""The single-precision engine (``precision="float32"``): its options, its bounds that float64
does not need (far from the origin, frames), and its refusals."""

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.loading import index_terrain
from snakenav.rod import backends
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

FAR = 1.0e6  # m: UTM-like coordinates, where float32 itself resolves only 6 cm


def _bumpy_mesh(x0, y0):
    i, j = np.meshgrid(np.arange(25), np.arange(25))
    z = 0.01 * np.sin(0.7 * i) * np.cos(0.5 * j)  # 1 cm bumps, 0.1 m cells
    return index_terrain(heightfield_to_mesh(z, x0=x0, y0=y0, dx=0.1), snake=SnakeSpec())


def _crawl_on(offset, precision, seconds=0.5):
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic"), mesh=_bumpy_mesh(offset - 1.2, -1.2)),
                        precision=precision)
    B = 3
    st = init_state(model, B, tail=(offset - 0.4, 0.0), heading=np.array([0.0, 0.3, -0.5]))
    x0 = st.x.copy()
    st, out = advance(model, st, Control(np.full(B, 0.5), np.full(B, 0.25)), seconds)
    assert out.finite.all()
    return st.x - x0, out


def test_a_mesh_at_a_million_metres_runs_in_float32_as_at_the_origin():
    """The same bumpy mesh and snakes at x = 0 and x = 1e6 m: the float32 engine moves them alike
    (positions are float64, relative to each snake's tail; the mesh search is float64), within
    three times the spread that float64 rounding differences alone give after 0.5 s of this chaotic
    crawl (measured: 0.54 mm in float32, 1.27 mm in float64; float32 quantised to its own 6 cm here
    would not run)."""
    near, out_near = _crawl_on(0.0, "float32")
    far, out_far = _crawl_on(FAR, "float32")
    moved = np.abs(near).max()
    assert moved > 0.01  # the snakes really move over the bumps
    diff = np.abs(far - near).max()
    # the scale of a rounding difference: float64 at the origin against float64 far away
    f64_near, _ = _crawl_on(0.0, "float64")
    f64_far, _ = _crawl_on(FAR, "float64")
    scale = np.abs(f64_far - f64_near).max()
    print(f"moved {moved:.3g} m; float32 far - near {diff:.3g} m; float64 far - near {scale:.3g} m")
    assert diff < max(1e-4, 3.0 * scale)
    np.testing.assert_allclose(out_far.com[0] - FAR, out_near.com[0], atol=max(1e-4, 3.0 * scale))
    np.testing.assert_array_equal(out_far.off_ground, out_near.off_ground)


def test_frames_stay_orthonormal_in_float32():
    """A lifted gait for 5 s in float32: the frames (float32, re-orthonormalised at every sample)
    stay orthonormal to 1e-5 (benchmarks/precision_long_run.py runs 1 000 s)."""
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")), precision="float32")
    st = init_state(model, 2, heading=(0.0, 1.0))
    for _ in range(5):
        st, out = advance(model, st, Control(np.full(2, 1.0), np.array([0.2, 0.7])))
    assert out.finite.all()
    Q = st.Q.reshape(3, 3, model.n_elem, 2)
    err = np.abs(np.einsum("abnk,cbnk->acnk", Q, Q) - np.eye(3)[:, :, None, None]).max()
    assert err < 1e-5, err


def test_bad_precision_is_refused_in_one_line(monkeypatch):
    with pytest.raises(ValueError, match="precision must be one of float64, float32, got 'float16'"):
        build_model(SnakeSpec(), precision="float16")
    with pytest.raises(ValueError, match="got 'half'"):
        backends.set_precision("half")
    monkeypatch.setattr(backends, "_precision", ["float16"])
    with pytest.raises(ValueError, match="SNAKENAV_PRECISION must be one of float64, float32, got 'float16'"):
        build_model(SnakeSpec())


def test_the_process_precision_is_the_models_default(monkeypatch):
    monkeypatch.setattr(backends, "_precision", ["float64"])
    monkeypatch.setenv("SNAKENAV_PRECISION", "float64")
    backends.set_precision("float32")
    model = build_model(SnakeSpec())
    assert model.precision == "float32" and model.bundle.l0.dtype == np.float32 and model.bundle.single
    assert isinstance(model.bundle.dt, float)  # time stays float64
    assert build_model(SnakeSpec(), precision="float64").bundle.l0.dtype == np.float64


def test_the_cli_refuses_a_bad_precision(capsys):
    from snakenav.commands import main  # noqa: PLC0415

    with pytest.raises(SystemExit):
        main(["simulate", "--precision", "float16"])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "float16" in err[0] and "--precision" in err[0]
