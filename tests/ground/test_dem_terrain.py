"""Elevation rasters (GeoTIFF) as terrains (snakenav.ground.dem): the metric frame of projected
and geographic CRSs, windowed reads, bilinear resampling of coarse DEMs, nodata holes, the CLI."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import from_origin  # noqa: E402
from rasterio.windows import Window  # noqa: E402

from snakenav import cli  # noqa: E402
from snakenav.ground import dem  # noqa: E402
from snakenav.ground.grid import build_grid  # noqa: E402
from snakenav.ground.loading import MeshLoad  # noqa: E402
from snakenav.ground.terrain import surface_heights  # noqa: E402
from snakenav.run_folders import InputError, read_csv  # noqa: E402

TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--no-progress"]
PNG = b"\x89PNG\r\n\x1a\n"
NODATA = -9999.0


def _write(path, z, transform, crs, nodata=NODATA, dtype="float32", **kw):
    z = np.asarray(z)
    with rasterio.open(path, "w", driver="GTiff", width=z.shape[1], height=z.shape[0], count=1, dtype=dtype,
                       crs=crs, transform=transform, nodata=nodata, **kw) as dst:
        dst.write(z.astype(dtype), 1)
    return path


def _plane(px, W, H, z0=1500.0, gx=0.02, gy=0.01):
    """z = z0 + gx x + gy y at the pixel centres of a north-up raster centred on the origin."""
    x = px * (np.arange(W) + 0.5 - W / 2)
    y = -px * (np.arange(H) + 0.5 - H / 2)  # row 0 is the north edge
    return z0 + gx * x[None, :] + gy * y[:, None]


@pytest.fixture(scope="module")
def utm30(tmp_path_factory):
    """A 30 m DEM in UTM zone 11N (EPSG:32611), 64 x 48 pixels, a plane of slope (0.02, 0.01),
    with a nodata block of 3 x 4 pixels far from the centre."""
    z = _plane(30.0, 64, 48)
    z[5:8, 6:10] = NODATA
    path = tmp_path_factory.mktemp("dem") / "utm30.tif"
    return _write(path, z, from_origin(500000.0, 4000000.0, 30.0, 30.0), "EPSG:32611")


# --------------------------------------------------------------------------- geodesic reference

def _vincenty(lat1, lon1, lat2, lon2, a=6378137.0, f=1 / 298.257223563):
    """Geodesic distance [m] on the ellipsoid (Vincenty's inverse formula), degrees in."""
    b = a * (1 - f)
    L = math.radians(lon2 - lon1)
    U1, U2 = math.atan((1 - f) * math.tan(math.radians(lat1))), math.atan((1 - f) * math.tan(math.radians(lat2)))
    sU1, cU1, sU2, cU2 = math.sin(U1), math.cos(U1), math.sin(U2), math.cos(U2)
    lam = L
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        ss = math.hypot(cU2 * sl, cU1 * sU2 - sU1 * cU2 * cl)
        cs = sU1 * sU2 + cU1 * cU2 * cl
        sigma = math.atan2(ss, cs)
        sa = cU1 * cU2 * sl / ss
        c2a = 1 - sa * sa
        c2sm = cs - 2 * sU1 * sU2 / c2a if c2a else 0.0
        C = f / 16 * c2a * (4 + f * (4 - 3 * c2a))
        prev, lam = lam, L + (1 - C) * f * sa * (sigma + C * ss * (c2sm + C * cs * (-1 + 2 * c2sm * c2sm)))
        if abs(lam - prev) < 1e-13:
            break
    u2 = c2a * (a * a - b * b) / (b * b)
    A = 1 + u2 / 16384 * (4096 + u2 * (-768 + u2 * (320 - 175 * u2)))
    B = u2 / 1024 * (256 + u2 * (-128 + u2 * (74 - 47 * u2)))
    ds = B * ss * (c2sm + B / 4 * (cs * (-1 + 2 * c2sm ** 2)
                                   - B / 6 * c2sm * (-3 + 4 * ss ** 2) * (-3 + 4 * c2sm ** 2)))
    return b * A * (sigma - ds)


def _geodesic(lat1, lon1, lat2, lon2):
    try:
        from pyproj import Geod  # noqa: PLC0415
    except ImportError:
        return _vincenty(lat1, lon1, lat2, lon2)
    return Geod(ellps="WGS84").inv(lon1, lat1, lon2, lat2)[2]


def test_vincenty_reference_matches_known_distances():
    # one degree of latitude at the equator and of longitude along it on WGS 84
    assert _vincenty(0.0, 0.0, 1.0, 0.0) == pytest.approx(110574.4, abs=0.5)
    assert _vincenty(0.0, 0.0, 0.0, 1.0) == pytest.approx(111319.5, abs=0.5)


@pytest.mark.parametrize("lat0, lon0, W, H, step", [
    (45.0, -117.0, 120, 90, 0.0005),   # ~4.7 km x 5 km of 39 m x 56 m pixels (an SRTM-like 1.8 arc-second grid)
    (60.0, 10.0, 100, 100, 0.01),      # 1 deg x 1 deg at 60 N: the east-west scale drifts by 1.5 % to its edges
])
def test_geographic_info_extent_within_1_percent_of_geodesic_and_relief_of_valid_pixels(
        tmp_path, capsys, lat0, lon0, W, H, step):
    rng = np.random.default_rng(1)
    z = (300.0 + 50.0 * rng.random((H, W))).astype(np.int16)
    z[0, 0], z[H // 2, W // 3] = 200, 420  # the valid extremes
    z[3:9, 4:12] = -32768  # SRTM's nodata
    z[-1, -1] = -32768
    path = _write(tmp_path / "geo.tif", z, from_origin(lon0, lat0 + H * step, step, step), "EPSG:4326",
                  nodata=-32768, dtype="int16")
    assert cli.main(["terrain", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    raster = info["raster"]
    latc, lonc = lat0 + H * step / 2, lon0 + W * step / 2
    ew = _geodesic(latc, lon0, latc, lon0 + W * step)  # along the centre parallel, edge to edge
    ns = _geodesic(lat0, lonc, lat0 + H * step, lonc)  # along the central meridian
    ex, ey = raster["extent_m"]
    assert abs(ex / ew - 1) < 0.01 and abs(ey / ns - 1) < 0.01, (ex, ew, ey, ns)
    assert abs(ex / ew - 1) < 1e-4 and abs(ey / ns - 1) < 1e-4  # the local frame is better than that at its centre
    assert raster["crs"] == "EPSG:4326" and raster["crs_kind"] == "geographic"
    assert "equirectangular" in raster["frame_method"] and "WGS 84" in raster["frame_method"]
    el = raster["elevation"]
    assert el["min_m"] == 200 and el["max_m"] == 420 and el["relief_m"] == 220  # nodata (-32768) excluded
    assert el["valid_fraction"] == pytest.approx(1 - 49 / (W * H))
    assert el["method"].startswith("exact")
    # the edge-to-edge scale drift stated, and larger for the bigger raster nearer the pole
    drift = math.cos(math.radians(lat0 + H * step)) / math.cos(math.radians(latc)) - 1
    assert raster["max_scale_error"] == pytest.approx(abs(drift), rel=0.02)


# --------------------------------------------------------------------------- projected, coarse, windowed

def test_projected_info_reports_extent_and_relief_of_valid_pixels(utm30, capsys):
    assert cli.main(["terrain", "info", str(utm30), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    r = info["raster"]
    assert r["extent_m"] == [64 * 30.0, 48 * 30.0] and r["pixel_size_m"] == [30.0, 30.0]
    assert r["bounds_m"] == [[-960.0, -720.0], [960.0, 720.0]]
    assert "EPSG:32611" in r["frame_method"] and "metre" in r["frame_method"]
    # UTM 11N, 960 m east of its central meridian (117 W) at 36 N: the grid's scale k0 (1 + (E / R)^2 / 2)
    k = 0.9996 * (1 + (960.0 / 6.37e6) ** 2 / 2)
    np.testing.assert_allclose(r["ground_scale"], [1 / k, 1 / k], rtol=2e-5)
    z = _plane(30.0, 64, 48)
    z[5:8, 6:10] = np.nan
    assert r["elevation"]["min_m"] == pytest.approx(np.nanmin(z), abs=1e-3)
    assert r["elevation"]["relief_m"] == pytest.approx(np.nanmax(z) - np.nanmin(z), abs=1e-3)
    # a 30 m DEM of 2 km at 1 cm would be 3e10 samples: no contact mesh, and a note saying how to get one
    assert info["raster_load"] is None and "--crop" in info["mesh_note"] and "n_faces" not in info
    assert cli.main(["terrain", "info", str(utm30)]) == 0
    out = capsys.readouterr().out
    assert "1920 m x 1440 m" in out and "no contact mesh built" in out


def test_coarse_dem_cropped_to_4_m_is_a_smooth_slope_read_from_a_2_by_2_window(utm30, capsys):
    load = MeshLoad(crop=(-2.0, 2.0, -2.0, 2.0))
    with dem.open_raster(utm30) as src:
        frame = dem.raster_frame(src)
    plan = dem.plan_load(frame, load)
    assert plan.window == (31, 23, 2, 2)  # the four pixels around the centre, of 64 x 48
    assert plan.mode == "resampled" and (plan.nx, plan.ny) == (401, 401)
    mesh, report = dem.load_dem(utm30, load)
    assert report.window == (31, 23, 2, 2) and report.n_nodata_read == 0
    lo, hi = mesh.bounds
    np.testing.assert_allclose([lo[0], hi[0], lo[1], hi[1]], [-2, 2, -2, 2], atol=1e-9)
    assert mesh.n_faces == 2 * 400 * 400
    v = mesh.vertices
    np.testing.assert_allclose(v[:, 2], 1500 + 0.02 * v[:, 0] + 0.01 * v[:, 1], atol=2e-4)  # float32 raster
    n = mesh.face_normals()
    expect = np.array([-0.02, -0.01, 1.0]) / math.sqrt(1 + 0.02 ** 2 + 0.01 ** 2)
    assert np.abs(n - expect).max() < 1e-4  # one plane, no steps at the pixel seams
    # terrain info with the crop builds that mesh, and states the window
    assert cli.main(["terrain", "info", str(utm30), "--crop", "-2", "2", "-2", "2", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["n_faces"] == mesh.n_faces and info["raster_load"]["window"] == [31, 23, 2, 2]
    assert info["raster"]["window_elevation"]["relief_m"] == pytest.approx(0.9, abs=1e-3)  # 4 pixel centres


def test_curved_coarse_dem_is_the_bilinear_surface_across_a_pixel_seam(tmp_path):
    """z = 100 + 0.001 (x^2 + y^2) on 30 m pixels, a 4 m crop across the seam x = 15 m (a
    line of pixel centres): the grid is the bilinear interpolant of the pixels (checked against
    scipy's), continuous, with its one change of slope on the seam."""
    from scipy.interpolate import RegularGridInterpolator  # noqa: PLC0415

    px, W = 30.0, 8
    x = px * (np.arange(W) + 0.5 - W / 2)
    z = 100 + 0.001 * (x[None, :] ** 2 + x[::-1, None] ** 2)
    path = _write(tmp_path / "bowl.tif", z, from_origin(0.0, W * px, px, px), "EPSG:32633", dtype="float64")
    mesh, rep = dem.load_dem(path, MeshLoad(crop=(13.0, 17.0, -2.0, 2.0), surface_resolution=0.02))
    assert rep.window[2:] == (3, 2)  # pixel centres at x = -15, 15, 45 and y = -15, 15
    v = mesh.vertices
    ref = RegularGridInterpolator((x[::-1], x), z, method="linear")(np.column_stack([v[:, 1], v[:, 0]]))
    np.testing.assert_allclose(v[:, 2], ref, atol=1e-9)
    zz = v[:, 2].reshape(201, 201)
    assert np.abs(np.diff(zz, axis=1)).max() < 0.06 * 0.02 + 1e-9  # no step: at most the steepest slope x h
    sx = np.diff(zz, axis=1)[100] / 0.02  # the slope along x on y = 0: 0 before the seam, 0.06 after
    np.testing.assert_allclose(sx[:100], 0.0, atol=1e-9)
    np.testing.assert_allclose(sx[100:], 0.06, atol=1e-9)


def test_a_crop_of_a_huge_raster_reads_only_its_window(tmp_path, capsys):
    """A 20000 x 20000 float32 raster (1.6 GB of pixels; sparse on disk) loads a 4 m crop from
    a handful of pixels, and terrain info reports its extent from a decimated read."""
    W = 20000
    path = tmp_path / "huge.tif"
    with rasterio.open(path, "w", driver="GTiff", width=W, height=W, count=1, dtype="float32", crs="EPSG:32611",
                       transform=from_origin(400000.0, 4100000.0, 1.0, 1.0), nodata=NODATA, tiled=True,
                       blockxsize=512, blockysize=512, sparse_ok=True) as dst:
        c = np.arange(W // 2 - 256, W // 2 + 256) + 0.5 - W / 2  # the block's pixel centres [m]
        block = 1500 + 0.02 * c[None, :] - 0.01 * c[:, None]
        dst.write(block.astype("float32"), 1, window=Window(W // 2 - 256, W // 2 - 256, 512, 512))
    assert path.stat().st_size < 20e6
    t = time.perf_counter()
    load = MeshLoad(crop=(-2.0, 2.0, -2.0, 2.0), translate=(0.0, 0.0, -1500.0))
    mesh, report = dem.load_dem(path, load)
    assert time.perf_counter() - t < 10.0
    assert report.window[2:] == (6, 6) and report.window[:2] == (W // 2 - 3, W // 2 - 3)
    v = mesh.vertices
    np.testing.assert_allclose(v[:, 2], 0.02 * v[:, 0] + 0.01 * v[:, 1], atol=2e-4)
    assert cli.main(["terrain", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    r = info["raster"]
    assert r["extent_m"] == [W * 1.0, W * 1.0] and info["raster_load"] is None
    assert r["elevation"]["method"].startswith("from a decimated read")
    assert r["elevation"]["min_m"] is not None and r["elevation"]["valid_fraction"] < 0.01


# --------------------------------------------------------------------------- nodata, fill, translate

@pytest.fixture(scope="module")
def fine(tmp_path_factory):
    """A 2 m x 2 m lidar-like DEM of 5 mm pixels (finer than the 1 cm default: kept at its
    pixels), a plane with a nodata square of 0.2 m x 0.2 m at (0.5, 0.5) m."""
    px, W = 0.005, 400
    z = _plane(px, W, W, z0=10.0)
    x = px * (np.arange(W) + 0.5 - W / 2)
    hole = (np.abs(x[None, :] - 0.5) < 0.1) & (np.abs(x[::-1, None] - 0.5) < 0.1)
    z[hole] = NODATA
    path = tmp_path_factory.mktemp("fine") / "fine.tif"
    return _write(path, z, from_origin(600000.0, 4500000.0 + W * px, px, px), "EPSG:32610",
                  dtype="float64")


def test_nodata_is_a_hole_without_faces_and_fill_holes_fills_it(fine, tmp_path, capsys):
    mesh, report = dem.load_dem(fine)
    assert report.mode == "native" and report.n_holes == 1 and report.n_nodata_read == 40 * 40
    assert report.n_filled == 0
    g = build_grid(mesh)
    assert np.isnan(surface_heights(g, 0.5, 0.5)) and np.isnan(surface_heights(g, 0.45, 0.57))
    assert surface_heights(g, 0.0, 0.0) == pytest.approx(10.0, abs=1e-9)
    assert mesh.n_faces < 2 * 399 * 399
    # a snake laid over the hole is refused with one line naming the point
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--terrain", str(fine), "--tail", "0.1", "0.5", *TINY, "--time", "1",
                  "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "no terrain surface under" in err and "Traceback" not in err
    assert not (tmp_path / "never").exists()
    # --fill-holes: the harmonic fill of a plane is the plane
    filled, rep = dem.load_dem(fine, MeshLoad(fill_holes=True))
    assert rep.n_filled == 40 * 40 and filled.n_faces == 2 * 399 * 399
    gf = build_grid(filled)
    p = np.array([0.5, 0.45, 0.58])
    np.testing.assert_allclose(surface_heights(gf, p, p), 10.0 + 0.03 * p, atol=1e-9)


def test_a_nodata_pixel_of_a_coarse_dem_keeps_its_footprint_when_resampled(tmp_path):
    px, W = 0.1, 10
    z = _plane(px, W, W, z0=0.0)
    z[4, 6] = NODATA  # the pixel over x in [0.1, 0.2], y in [0, 0.1]
    path = _write(tmp_path / "one.tif", z, from_origin(0.0, 1.0, px, px), "EPSG:32633")
    mesh, rep = dem.load_dem(path, MeshLoad(surface_resolution=0.01))
    assert rep.mode == "resampled" and rep.n_holes == 1
    g = build_grid(mesh)
    # the hole: samples whose nearest pixel is nodata (x in [0.1, 0.2)), and the grid cells touching them
    xs = np.array([-0.3, 0.085, 0.115, 0.15, 0.185, 0.205, 0.4])
    h = surface_heights(g, xs, np.full(xs.size, 0.05))
    assert np.isnan(h[2:5]).all() and np.isfinite(h[[0, 1, 5, 6]]).all()
    plane = 0.02 * xs + 0.01 * 0.05
    np.testing.assert_allclose(h[[0, 6]], plane[[0, 6]], atol=1e-6)  # away from it: the plane
    # beside it, the valid neighbours only (within the slope over one pixel)
    np.testing.assert_allclose(h[[1, 5]], plane[[1, 5]], atol=0.02 * px)


def test_translate_moves_the_frame_and_the_crop_is_in_the_final_frame(utm30):
    base, _ = dem.load_dem(utm30, MeshLoad(crop=(-12.0, -8.0, -22.0, -18.0)))
    moved, rep = dem.load_dem(utm30, MeshLoad(crop=(-2.0, 2.0, -2.0, 2.0), translate=(10.0, 20.0, -1500.0)))
    np.testing.assert_allclose(moved.vertices, base.vertices + [10.0, 20.0, -1500.0], atol=1e-9)
    g = build_grid(moved)
    assert surface_heights(g, 0.0, 0.0) == pytest.approx(0.02 * -10 + 0.01 * -20, abs=2e-4)
    # the same crop without translate reads other pixels
    assert rep.window != dem.load_dem(utm30, MeshLoad(crop=(-2.0, 2.0, -2.0, 2.0)))[1].window


def test_simulate_on_a_dem_crop_runs_finite(utm30, tmp_path):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--terrain", str(utm30), "--crop", "-2", "2", "-2", "2", "--time", "5",
                     "--lift", "0", "1", "--phase", "0.25", *TINY, "--out", str(out)]) == 0
    rows = read_csv(out / "summary.csv")
    assert len(rows) == 2 and all(r["finite"] == "True" for r in rows)
    com = np.load(out / "trajectories.npz")["com"]
    assert np.isfinite(com).all()
    # on the raster's elevations (about 1500 m), moving along the slope
    assert 1500.0 < com[0, 2, 0] < 1500.2
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["load"]["crop"] == [-2, 2, -2, 2]


def test_show_draws_a_crop_and_a_whole_raster(utm30, tmp_path):
    crop_png, whole_png = tmp_path / "crop.png", tmp_path / "whole.png"
    assert cli.main(["terrain", "show", str(utm30), "--crop", "-0.5", "0.5", "-0.5", "0.5", "--out", str(crop_png),
                     "--pixels", "64"]) == 0
    assert cli.main(["terrain", "show", str(utm30), "--out", str(whole_png), "--pixels", "64"]) == 0
    for p in (crop_png, whole_png):
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5_000


def test_a_raster_without_crs_is_taken_in_metres_or_refused_without_geotransform(tmp_path, capsys):
    z = _plane(0.5, 20, 20, z0=0.0)
    path = _write(tmp_path / "nocrs.tif", z, from_origin(0.0, 10.0, 0.5, 0.5), None)
    assert cli.main(["terrain", "info", str(path), "--json", "--surface-resolution", "0.25"]) == 0
    info = json.loads(capsys.readouterr().out)
    r = info["raster"]
    assert info["n_faces"] == 2 * 38 * 38  # 0.5 m pixels at 0.25 m over the pixel centres' 9.5 m
    assert r["crs"] is None and "taken as metres" in r["frame_method"] and r["extent_m"] == [10.0, 10.0]
    bare = tmp_path / "bare.tif"
    with rasterio.open(bare, "w", driver="GTiff", width=20, height=20, count=1, dtype="float32") as dst:
        dst.write(z.astype("float32"), 1)
    with pytest.raises(InputError, match="is not georeferenced"):
        dem.load_dem(bare)


@pytest.mark.parametrize("args, message", [
    (["--crop", "1", "1", "-2", "2"], "crop must have xmin < xmax"),
    (["--crop", "5000", "5004", "-2", "2"], "crop 5000 5004 -2 2 m lies outside the raster"),
    (["--crop", "-960", "-950", "-720", "-710", "--surface-resolution", "20"], "less than 2 x 2 samples"),
    (["--crop", "-760", "-740", "500", "550"], "holds only nodata pixels"),
    (["--crop", "-760", "-740", "500", "550", "--fill-holes"], "holds only nodata pixels"),
    (["--crop", "4990", "4994", "-2", "2", "--translate", "-10", "0", "0"], "crop 4990 4994 -2 2 m lies outside"),
    (["--up-axis", "y"], "--up-axis y does not apply to the elevation raster"),
    (["--surface-resolution", "0.05"], "more than 16,000,000; crop it"),
])
def test_bad_crops_and_options_are_one_line_naming_the_value(utm30, tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--terrain", str(utm30), *args, *TINY, "--time", "1", "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "never").exists()


def test_a_file_that_is_no_raster_and_a_missing_rasterio_are_named(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "notes.tif"
    bad.write_text("not a raster\n")
    with pytest.raises(SystemExit) as exc:
        cli.main(["terrain", "info", str(bad)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "notes.tif' is not an elevation raster GDAL can read" in err and "Traceback" not in err
    monkeypatch.setitem(__import__("sys").modules, "rasterio", None)  # as if the geo extra were not installed
    with pytest.raises(InputError, match=r"pip install 'snakenav\[geo\]'"):
        dem.load_dem(bad)
