"""Elevation rasters (GeoTIFF DEMs and what GDAL reads) as terrains, through rasterio.

A digital elevation model (USGS 3DEP, SRTM, Copernicus DEM, a HiRISE or CTX DTM) is a grid of
elevations with a geotransform (pixel size and origin), a coordinate reference system (CRS) and
a nodata value. :func:`load_dem` turns it into a :class:`~snakenav.ground.mesh.TriangleMesh`
(two triangles per grid cell, :func:`~snakenav.ground.generators.heightfield_to_mesh`), read
with the options of :class:`~snakenav.ground.loading.MeshLoad`:

- **frame**: metres, origin at the raster's centre (the middle of its outer edges), x east
  (along the columns), y north (against the rows), z the elevation. A projected CRS: its linear
  unit to metres (the projection's own scale factor is not corrected). A geographic CRS
  (degrees): a local equirectangular projection about the centre on the CRS's ellipsoid,
  x = N(lat_c) cos(lat_c) (lon - lon_c), y = M(lat_c) (lat - lat_c) with N and M the
  prime-vertical and meridional radii of curvature at the centre latitude; its east-west scale
  drifts by about tan(lat_c) dlat away from the centre latitude, which :class:`RasterFrame`
  reports. No CRS: the geotransform's units are taken as metres (said so in the method); no CRS
  and no geotransform: refused. ``translate`` moves the frame, ``crop`` (final frame) selects a
  window, ``scale`` multiplies the elevations (their unit tag, GDAL's band scale and offset are
  applied first; horizontal units come from the CRS).
- **windowed read**: only the pixels the crop needs (plus one around it for interpolation) are
  read (:meth:`RasterFrame.window`), so a crop of a raster of any size reads a few pixels.
- **resampling**: a raster coarser than ``surface_resolution`` (default 1 cm, about the snake's
  radius) is resampled bilinearly on a grid of that spacing inside the crop; a finer one keeps
  its pixels (their centres are the vertices).
- **nodata**: pixels without a valid elevation (the nodata value, a mask, NaN) are holes: no
  faces there, so a snake cannot start on them; ``fill_holes=True`` fills them by harmonic
  interpolation of the valid pixels read (:func:`snakenav.ground.scan.harmonic_fill`) before
  resampling.

:func:`raster_summary` reports a whole raster (extent, pixel size, CRS and frame, relief of the
valid pixels, exact block by block or from a decimated read of a large raster) without building
a contact grid. rasterio is the ``geo`` extra: ``pip install 'snakenav[geo]'``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass

import numpy as np

from ..extras import require
from ..run_folders import InputError, check_budget
from .generators import heightfield_to_mesh
from .loading import MeshLoad
from .mesh import MeshError
from .scan import harmonic_fill

#: file suffixes read as elevation rasters (through GDAL) rather than as meshes
RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".img", ".hgt", ".asc")
GEO_EXTRA = "pip install 'snakenav[geo]'"
#: semi-major axis [m] and flattening of WGS 84, used where a geographic CRS names no ellipsoid
WGS84 = (6378137.0, 1.0 / 298.257223563)
#: largest contact grid (samples) a raster gives; 4 m x 4 m at 1 cm is 160 k
MAX_SAMPLES = 16_000_000
#: rasters (or windows) of at most this many pixels get exact statistics, read block by block;
#: larger ones a decimated read of at most STATS_PIXELS pixels (GDAL uses the file's overviews)
EXACT_STATS_PIXELS = 2 ** 25
STATS_PIXELS = 2 ** 22
#: GDAL's block cache while reading [MB] (its default, 5 % of RAM, fills up during a decimated
#: read of a large raster)
GDAL_CACHE_MB = 128
#: measured peak memory of loading and indexing a raster's mesh, per grid sample (the
#: heightfield, its mesh, the validation and the contact grid): a 12 m crop at 1 cm, 1.44 M
#: samples, peaked at 3.4 GB resident; used for the refusal estimate
PEAK_BYTES_PER_SAMPLE = 2400.0
_UNITS = {"": 1.0, "m": 1.0, "metre": 1.0, "meter": 1.0, "metres": 1.0, "meters": 1.0,
          "cm": 0.01, "mm": 0.001, "km": 1000.0, "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
          "international foot": 0.3048, "us survey foot": 1200.0 / 3937.0, "ftus": 1200.0 / 3937.0,
          "us-ft": 1200.0 / 3937.0}


def is_raster(path) -> bool:
    """Whether ``path`` is read as an elevation raster (by its suffix, :data:`RASTER_SUFFIXES`)."""
    return os.path.splitext(os.fspath(path))[1].lower() in RASTER_SUFFIXES


def rasterio_module():
    """The rasterio module, or an InputError naming the extra that installs it."""
    try:
        rasterio = require("rasterio")
    except ImportError:
        raise InputError(f"elevation rasters need rasterio, which is not installed: {GEO_EXTRA}") from None
    return rasterio


@contextmanager
def open_raster(path):
    """The rasterio dataset of ``path`` (read-only); InputError (one line) if GDAL cannot read it."""
    rasterio = rasterio_module()
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"terrain file {path!r} not found")
    with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # NotGeoreferencedWarning: handled by RasterFrame
                src = rasterio.open(path)
        except rasterio.errors.RasterioIOError as exc:
            raise InputError(f"{path!r} is not an elevation raster GDAL can read: "
                             f"{' '.join(str(exc).split())}") from None
        try:
            if src.count < 1:
                raise InputError(f"{path!r} has no raster band")
            yield src
        finally:
            src.close()


def _ellipsoid(crs) -> tuple[float, float, str]:
    """(semi-major axis [m], flattening, name) of a geographic CRS (WGS 84 where it names none)."""
    try:
        pj = crs.to_dict(projjson=True)
    except Exception:  # noqa: BLE001 -- an odd CRS: the fallback below says what is assumed
        pj = {}
    datum = pj.get("datum") or pj.get("datum_ensemble") or {}
    ell = datum.get("ellipsoid") or {}
    if "radius" in ell:
        return float(ell["radius"]), 0.0, str(ell.get("name", "sphere"))
    if "semi_major_axis" in ell:
        a = float(ell["semi_major_axis"])
        if "inverse_flattening" in ell and float(ell["inverse_flattening"]) > 0:
            return a, 1.0 / float(ell["inverse_flattening"]), str(ell.get("name", "ellipsoid"))
        if "semi_minor_axis" in ell:
            return a, 1.0 - float(ell["semi_minor_axis"]) / a, str(ell.get("name", "ellipsoid"))
        return a, 0.0, str(ell.get("name", "sphere"))
    return WGS84[0], WGS84[1], "WGS 84 (assumed: the CRS names no ellipsoid)"


def radii_of_curvature(lat: float, a: float, f: float) -> tuple[float, float]:
    """(meridional M, prime-vertical N) radii of curvature [m] at geodetic latitude ``lat`` [rad]
    of the ellipsoid with semi-major axis ``a`` [m] and flattening ``f``."""
    e2 = f * (2.0 - f)
    w = 1.0 - e2 * math.sin(lat) ** 2
    return a * (1.0 - e2) / w ** 1.5, a / math.sqrt(w)


def projection_scale(crs, x: float, y: float, factor: float) -> tuple[float, float] | None:
    """(east, north) ground distance on the ellipsoid per metre of a projected CRS's grid at
    (x, y) (CRS units; ``factor`` metres per unit), from its inverse projection through PROJ
    (rasterio.warp): 0.9996 at a UTM zone's central meridian, 1/cos(lat) far off 1 for Web
    Mercator. None where PROJ cannot say."""
    CRS = require("rasterio.crs", "CRS")
    transform = require("rasterio.warp", "transform")

    try:
        base = CRS.from_user_input(json.dumps(crs.to_dict(projjson=True)["base_crs"]))
        a, f, _ = _ellipsoid(base)
        rad = base.units_factor[1] if base.units_factor else math.pi / 180.0
        d = 1.0 / factor  # one metre of the grid, in CRS units
        lon, lat = transform(crs, base, [x - d / 2, x + d / 2, x, x], [y, y, y - d / 2, y + d / 2])
        out = []
        for i, j in ((0, 1), (2, 3)):
            M, N = radii_of_curvature(0.5 * (lat[i] + lat[j]) * rad, a, f)
            out.append(math.hypot(N * math.cos(0.5 * (lat[i] + lat[j]) * rad) * (lon[j] - lon[i]) * rad,
                                  M * (lat[j] - lat[i]) * rad))
        return (out[0], out[1]) if all(math.isfinite(v) and v > 0 for v in out) else None
    except Exception:  # noqa: BLE001 -- an engineering or odd CRS: no ellipsoid to measure on
        return None


@dataclass(frozen=True)
class RasterFrame:
    """How a raster's pixels map to the local metric frame (before ``translate``).

    Pixel (row r, column c) has its centre at x = px (c + 1/2 - width/2), y = py (r + 1/2 -
    height/2) [m]: px, py are the signed metres per column and per row (py < 0 for the usual
    north-up raster), so the origin is the raster's centre.
    """

    source: str
    width: int  # pixels (columns)
    height: int  # pixels (rows)
    bands: int
    dtype: str
    crs: str | None  # e.g. "EPSG:4326"; None: no CRS
    crs_kind: str  # "projected", "geographic" or "none"
    method: str  # how CRS units become metres, in words
    px: float  # signed metres per column
    py: float  # signed metres per row
    centre_crs: tuple[float, float]  # the raster's centre in CRS units (lon, lat for a geographic CRS)
    max_scale_error: float  # largest relative scale error of the frame over the raster (geographic)
    # (east, north) metres on the ellipsoid per metre of the frame at the centre (projected CRS; not corrected)
    ground_scale: tuple[float, float] | None
    nodata: float | None
    z_factor: float  # raster value -> metres before MeshLoad.scale (unit tag), with band_scale/offset
    z_unit: str  # the band's unit tag as read
    band_scale: float
    band_offset: float

    @property
    def pixel_size(self) -> tuple[float, float]:
        """(|px|, |py|) [m]."""
        return abs(self.px), abs(self.py)

    @property
    def extent(self) -> tuple[float, float]:
        """(width, height) of the raster's outer edges [m]."""
        return self.width * abs(self.px), self.height * abs(self.py)

    def col_x(self, cols) -> np.ndarray:
        return self.px * (np.asarray(cols, dtype=np.float64) + 0.5 - 0.5 * self.width)

    def row_y(self, rows) -> np.ndarray:
        return self.py * (np.asarray(rows, dtype=np.float64) + 0.5 - 0.5 * self.height)

    def col_of(self, x) -> np.ndarray:
        """Continuous column index of local x [m] (integers at pixel centres)."""
        return np.asarray(x, dtype=np.float64) / self.px + 0.5 * self.width - 0.5

    def row_of(self, y) -> np.ndarray:
        return np.asarray(y, dtype=np.float64) / self.py + 0.5 * self.height - 0.5

    def centre_hull(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] spanned by the pixel centres (where bilinear
        interpolation has neighbours on both sides)."""
        xs = self.col_x([0, self.width - 1])
        ys = self.row_y([0, self.height - 1])
        return float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())

    def window(self, crop, offset=(0.0, 0.0)) -> tuple[int, int, int, int]:
        """(col_off, row_off, width, height) of the pixels needed over ``crop`` = (xmin, xmax,
        ymin, ymax) [m] in this frame: every pixel centre inside it and one more on each side,
        clipped to the raster; the whole raster for None. InputError where the crop misses it
        (its message adds ``offset``, the translation, to the values it shows)."""
        if crop is None:
            return 0, 0, self.width, self.height
        x0, x1, y0, y1 = (float(v) for v in crop)
        hx, hy = 0.5 * self.extent[0], 0.5 * self.extent[1]
        if x1 <= -hx or x0 >= hx or y1 <= -hy or y0 >= hy:
            tx, ty = (float(v) for v in offset)
            raise InputError(f"crop {x0 + tx:g} {x1 + tx:g} {y0 + ty:g} {y1 + ty:g} m lies outside the raster "
                             f"{self.source!r}, which spans x {tx - hx:.6g} .. {tx + hx:.6g}, y {ty - hy:.6g} .. "
                             f"{ty + hy:.6g} m")
        ca, cb = sorted(self.col_of([x0, x1]).tolist())
        ra, rb = sorted(self.row_of([y0, y1]).tolist())
        c0 = max(0, int(math.floor(ca + 1e-9)))
        c1 = min(self.width - 1, int(math.ceil(cb - 1e-9)))
        r0 = max(0, int(math.floor(ra + 1e-9)))
        r1 = min(self.height - 1, int(math.ceil(rb - 1e-9)))
        return c0, r0, c1 - c0 + 1, r1 - r0 + 1

    def as_dict(self) -> dict:
        return asdict(self)


def raster_frame(src, source: str | None = None) -> RasterFrame:
    """The :class:`RasterFrame` of an open rasterio dataset; InputError (one line) for a
    raster that cannot be placed (no georeferencing, a rotated geotransform, bad latitudes)."""
    source = source or str(src.name)
    t = src.transform
    a, b, c, d, e, f = t.a, t.b, t.c, t.d, t.e, t.f
    W, H = int(src.width), int(src.height)
    if W < 2 or H < 2:
        raise InputError(f"raster {source!r} has {W} x {H} pixels; an elevation raster needs at least 2 x 2")
    if abs(b) > 1e-12 * abs(a) or abs(d) > 1e-12 * abs(e):
        raise InputError(f"raster {source!r} has a rotated or sheared geotransform ({a:g}, {b:g}, {c:g}, {d:g}, "
                         f"{e:g}, {f:g}); warp it to a north-up grid first (gdalwarp)")
    if not (math.isfinite(a) and math.isfinite(e) and a != 0 and e != 0):
        raise InputError(f"raster {source!r} has a degenerate pixel size ({a:g}, {e:g}) in its geotransform")
    crs = src.crs
    cx, cy = c + a * W / 2.0, f + e * H / 2.0
    scale_error, ground = 0.0, None
    if crs is None:
        if t.is_identity:
            raise InputError(f"raster {source!r} is not georeferenced (no CRS and no geotransform): its pixel "
                             f"size is unknown; give it a CRS and geotransform (gdal_edit.py -a_srs -a_ullr) or "
                             f"load it as an NPZ heightmap (snakenav.ground.generators.heightmap_to_mesh)")
        kind, crs_name = "none", None
        mx = my = 1.0
        method = ("no CRS: the geotransform's units are taken as metres, coordinates offset to the raster's "
                  "centre")
    elif crs.is_geographic:
        kind, crs_name = "geographic", crs.to_string()
        unit, rad = crs.units_factor if crs.units_factor else ("degree", math.pi / 180.0)
        lat0, lat1 = sorted((f * rad, (f + e * H) * rad))
        if lat0 < -math.pi / 2 - 1e-9 or lat1 > math.pi / 2 + 1e-9:
            raise InputError(f"raster {source!r} (geographic CRS {crs_name}) spans latitudes "
                             f"{math.degrees(lat0):.6g} .. {math.degrees(lat1):.6g} deg, outside -90 .. 90")
        if abs(a * W * rad) > 2 * math.pi + 1e-9:
            raise InputError(f"raster {source!r} (geographic CRS {crs_name}) spans more than 360 deg of longitude")
        latc = cy * rad
        if abs(latc) > math.radians(89.0):
            raise InputError(f"raster {source!r} is centred at latitude {math.degrees(latc):.6g} deg: too near "
                             f"the pole for a local frame in longitude and latitude; reproject it (gdalwarp "
                             f"-t_srs to a polar stereographic CRS)")
        sa, sf, sname = _ellipsoid(crs)
        M, N = radii_of_curvature(latc, sa, sf)
        mx, my = N * math.cos(latc) * rad, M * rad
        for lat in (max(lat0, -math.radians(89.9)), min(lat1, math.radians(89.9))):
            Me, Ne = radii_of_curvature(lat, sa, sf)
            scale_error = max(scale_error, abs(Ne * math.cos(lat) / (N * math.cos(latc)) - 1.0), abs(Me / M - 1.0))
        method = (f"geographic CRS {crs_name} ({unit}) on the ellipsoid {sname} (a = {sa:.10g} m, "
                  f"1/f = {1.0 / sf if sf > 0 else math.inf:.12g}): local equirectangular projection about the "
                  f"raster's centre (lat {math.degrees(latc):.6f}, lon {cx * rad * 180 / math.pi:.6f} deg), "
                  f"x = N cos(lat_c) (lon - lon_c), y = M (lat - lat_c) with the prime-vertical and meridional "
                  f"radii N = {N:.1f} m, M = {M:.1f} m at lat_c; the east-west scale is off by up to "
                  f"{100 * scale_error:.3g} % at the raster's north and south edges")
    else:
        kind, crs_name = "projected", crs.to_string()
        try:
            unit, factor = crs.linear_units_factor
        except Exception as exc:  # noqa: BLE001 -- rasterio: CRSError for a CRS without a linear unit
            raise InputError(f"raster {source!r}: the linear unit of its CRS {crs_name} is unknown ({exc})") from None
        if not (math.isfinite(factor) and factor > 0):
            raise InputError(f"raster {source!r}: its CRS {crs_name} has the linear unit {unit!r} of {factor!r} m")
        mx = my = float(factor)
        ground = projection_scale(crs, cx, cy, mx)
        at = ("" if ground is None else f"; at the centre one metre of the grid is {ground[0]:.6g} m (east), "
              f"{ground[1]:.6g} m (north) on the ellipsoid")
        method = (f"projected CRS {crs_name}, linear unit {unit} ({factor:.12g} m): coordinates offset to the "
                  f"raster's centre and scaled to metres (the projection's own scale factor is not corrected{at})")
    z_unit = (src.units[0] or "") if src.units else ""
    z_factor = _UNITS.get(z_unit.strip().lower())
    if z_factor is None:
        z_factor = 1.0
        z_unit = f"{z_unit} (unknown: taken as metres)"
    band_scale = float(src.scales[0]) if src.scales and src.scales[0] is not None else 1.0
    band_offset = float(src.offsets[0]) if src.offsets and src.offsets[0] is not None else 0.0
    return RasterFrame(
        source=source, width=W, height=H, bands=int(src.count), dtype=str(src.dtypes[0]), crs=crs_name,
        crs_kind=kind, method=method, px=float(a * mx), py=float(e * my), centre_crs=(float(cx), float(cy)),
        max_scale_error=float(scale_error), ground_scale=ground,
        nodata=None if src.nodata is None else float(src.nodata),
        z_factor=float(z_factor), z_unit=z_unit, band_scale=band_scale, band_offset=band_offset)


def _read_window(src, frame: RasterFrame, window, scale: float = 1.0, out_shape=None) -> np.ndarray:
    """Elevations [m] (times ``scale``) of band 1 over ``window`` = (col_off, row_off, width,
    height), NaN where there is no valid value; ``out_shape``: a decimated read."""
    Window = require("rasterio.windows", "Window")

    col_off, row_off, w, h = window
    kw = {} if out_shape is None else {"out_shape": out_shape}
    try:
        band = src.read(1, window=Window(col_off, row_off, w, h), masked=True, **kw)
    except MemoryError:
        raise InputError(f"the window of {w} x {h} pixels of {frame.source!r} does not fit in memory; crop it "
                         f"(--crop)") from None
    except Exception as exc:  # noqa: BLE001 -- a GDAL read error (corrupt block, missing codec) is the file's
        raise InputError(f"cannot read raster {frame.source!r}: {type(exc).__name__}: {' '.join(str(exc).split())}") \
            from None
    z = np.ma.filled(band.astype(np.float64), np.nan)
    z[~np.isfinite(z)] = np.nan
    return (z * frame.band_scale + frame.band_offset) * (frame.z_factor * scale)


def _stats(src, frame: RasterFrame, window, scale: float = 1.0) -> dict:
    """Elevation range [m] of the valid pixels of ``window`` (exact, block by block, up to
    EXACT_STATS_PIXELS pixels; otherwise from a decimated read)."""
    col_off, row_off, w, h = window
    zmin, zmax, n_valid, n_read = math.inf, -math.inf, 0, 0
    if w * h <= EXACT_STATS_PIXELS:
        rows = max(1, STATS_PIXELS // w)
        for r in range(row_off, row_off + h, rows):
            z = _read_window(src, frame, (col_off, r, w, min(rows, row_off + h - r)), scale)
            ok = np.isfinite(z)
            n_read += z.size
            if ok.any():
                n_valid += int(ok.sum())
                zmin, zmax = min(zmin, float(z[ok].min())), max(zmax, float(z[ok].max()))
        how = "exact (every pixel, read block by block)"
    else:
        k = math.ceil(math.sqrt(w * h / STATS_PIXELS))
        shape = (max(1, h // k), max(1, w // k))
        z = _read_window(src, frame, window, scale, out_shape=shape)
        ok = np.isfinite(z)
        n_read, n_valid = z.size, int(ok.sum())
        if n_valid:
            zmin, zmax = float(z[ok].min()), float(z[ok].max())
        how = (f"from a decimated read of {shape[1]} x {shape[0]} pixels (1 in {k} each way, nearest; the file's "
               f"overviews where it has them): the extremes of single pixels may be missed")
    if n_valid == 0:
        return {"min_m": None, "max_m": None, "relief_m": None, "valid_fraction": 0.0, "method": how}
    return {"min_m": zmin, "max_m": zmax, "relief_m": zmax - zmin, "valid_fraction": n_valid / n_read, "method": how}


@dataclass(frozen=True)
class DemPlan:
    """Which pixels a load reads and the grid it builds (local frame, before ``translate``)."""

    window: tuple[int, int, int, int]  # (col_off, row_off, width, height) of the pixels read
    mode: str  # "resampled" (bilinear, spacing `spacing`) or "native" (the pixel centres)
    spacing: tuple[float, float]  # grid spacing (dx, dy) [m]
    x0: float  # first sample, local frame [m]
    y0: float
    nx: int
    ny: int

    @property
    def n_samples(self) -> int:
        return self.nx * self.ny


def plan_load(frame: RasterFrame, load) -> DemPlan:
    """The :class:`DemPlan` of reading ``frame``'s raster with the MeshLoad ``load`` (its crop in
    the final frame, its surface_resolution); InputError for a crop that leaves no grid."""
    tx, ty = float(load.translate[0]), float(load.translate[1])
    crop = None if load.crop is None else (load.crop[0] - tx, load.crop[1] - tx, load.crop[2] - ty, load.crop[3] - ty)
    shown = "the whole raster" if load.crop is None else "crop " + " ".join(f"{v:g}" for v in load.crop) + " m"
    window = frame.window(crop, offset=(tx, ty))
    col_off, row_off, w, h = window
    h_res = float(load.surface_resolution)
    hx0, hx1, hy0, hy1 = frame.centre_hull()
    if crop is None:
        crop = (-math.inf, math.inf, -math.inf, math.inf)
    if max(frame.pixel_size) > h_res * (1.0 + 1e-9):
        x0, x1 = max(crop[0], hx0), min(crop[1], hx1)
        y0, y1 = max(crop[2], hy0), min(crop[3], hy1)
        nx = int(math.floor((x1 - x0) / h_res + 1e-9)) + 1 if x1 >= x0 else 0
        ny = int(math.floor((y1 - y0) / h_res + 1e-9)) + 1 if y1 >= y0 else 0
        if nx < 2 or ny < 2:
            raise InputError(f"{shown} leaves less than 2 x 2 samples of --surface-resolution {h_res:g} m inside "
                             f"the pixel centres of {frame.source!r} (x {hx0 + tx:.6g} .. {hx1 + tx:.6g}, "
                             f"y {hy0 + ty:.6g} .. {hy1 + ty:.6g} m)")
        plan = DemPlan(window, "resampled", (h_res, h_res), x0, y0, nx, ny)
    else:
        xs = np.sort(frame.col_x(np.arange(col_off, col_off + w)))
        ys = np.sort(frame.row_y(np.arange(row_off, row_off + h)))
        xs = xs[(xs >= crop[0] - 1e-9) & (xs <= crop[1] + 1e-9)]
        ys = ys[(ys >= crop[2] - 1e-9) & (ys <= crop[3] + 1e-9)]
        if xs.size < 2 or ys.size < 2:
            raise InputError(f"{shown} holds {xs.size} x {ys.size} pixel centres of {frame.source!r} (pixels "
                             f"{frame.pixel_size[0]:.4g} m x {frame.pixel_size[1]:.4g} m); a terrain needs at least "
                             f"2 x 2")
        plan = DemPlan(window, "native", frame.pixel_size, float(xs[0]), float(ys[0]), int(xs.size), int(ys.size))
    if plan.n_samples > MAX_SAMPLES:
        raise InputError(f"{shown} of {frame.source!r} gives {plan.nx} x {plan.ny} grid samples "
                         f"({plan.mode} at {plan.spacing[0]:.4g} m), more than {MAX_SAMPLES:,}; crop it (--crop "
                         f"XMIN XMAX YMIN YMAX) or choose a coarser --surface-resolution")
    return plan


def bilinear(z: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``z`` (rows, cols) at continuous column indices ``u`` (nx,)
    and row indices ``v`` (ny,) (integers: pixel centres); returns (ny, nx). NaN pixels: a
    sample whose nearest pixel is NaN is NaN, others weigh only their valid neighbours (so a
    hole keeps its pixels' footprint)."""
    rows, cols = z.shape
    i0 = np.clip(np.floor(u).astype(np.int64), 0, max(cols - 2, 0))
    j0 = np.clip(np.floor(v).astype(np.int64), 0, max(rows - 2, 0))
    fu = np.clip(u - i0, 0.0, 1.0)
    fv = np.clip(v - j0, 0.0, 1.0)
    i1 = np.minimum(i0 + 1, cols - 1)
    j1 = np.minimum(j0 + 1, rows - 1)
    out = np.empty((v.size, u.size))
    valid = np.isfinite(z)
    zz = np.where(valid, z, 0.0)
    ww = valid.astype(np.float64)
    near_i = np.where(fu >= 0.5, i1, i0)
    step = max(1, 2 ** 20 // max(u.size, 1))
    for s in range(0, v.size, step):
        sl = slice(s, s + step)
        a, b, gv = j0[sl, None], j1[sl, None], fv[sl, None]
        num = ((1 - gv) * ((1 - fu) * zz[a, i0] + fu * zz[a, i1]) + gv * ((1 - fu) * zz[b, i0] + fu * zz[b, i1]))
        den = ((1 - gv) * ((1 - fu) * ww[a, i0] + fu * ww[a, i1]) + gv * ((1 - fu) * ww[b, i0] + fu * ww[b, i1]))
        near_j = np.where(gv >= 0.5, b, a)
        ok = valid[near_j, near_i] & (den > 0)
        out[sl] = np.where(ok, num / np.where(den > 0, den, 1.0), np.nan)
    return out


@dataclass(frozen=True)
class DemReport:
    """What :func:`load_dem` read and built."""

    source: str
    crs: str | None
    method: str  # the frame (RasterFrame.method)
    pixel_size_m: tuple[float, float]
    window: tuple[int, int, int, int]  # (col_off, row_off, width, height) of the pixels read
    raster_shape: tuple[int, int]  # (width, height) of the whole raster [pixels]
    mode: str  # "resampled" (bilinear) or "native"
    spacing_m: tuple[float, float]
    nx: int
    ny: int
    n_nodata_read: int  # pixels read without a valid elevation
    n_holes: int  # connected nodata regions among the pixels read (4-neighbour)
    n_filled: int  # pixels filled by harmonic interpolation (0 without fill_holes)
    n_faces: int

    def as_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        c, r, w, h = self.window
        fill = f", {self.n_filled} filled" if self.n_filled else ", left as holes" if self.n_nodata_read else ""
        how = (f"resampled bilinearly at {self.spacing_m[0] * 1e3:.3g} mm" if self.mode == "resampled"
               else f"at its pixels ({self.spacing_m[0]:.4g} m x {self.spacing_m[1]:.4g} m)")
        return (f"window of {w} x {h} pixels (columns {c}..{c + w - 1}, rows {r}..{r + h - 1}) of "
                f"{self.raster_shape[0]} x {self.raster_shape[1]}, {how} ({self.nx} x {self.ny} samples, "
                f"{self.n_faces} faces); {self.n_nodata_read} nodata pixels in {self.n_holes} hole(s){fill}")


def load_dem(path, load=None, materials=None, default_class: str = "anisotropic"):
    """The terrain of elevation raster ``path`` read with ``load`` (a
    :class:`~snakenav.ground.loading.MeshLoad`; module docstring), as (TriangleMesh,
    :class:`DemReport`). ``materials``: a callable f(x, y) -> class names evaluated at the grid
    cells' centres (a court); otherwise every face gets ``default_class``. InputError (one
    line) for a raster, crop or window that gives no terrain."""
    label = require("scipy.ndimage", "label")

    load = load or MeshLoad()
    path = os.fspath(path)
    if load.up_axis != "z":
        raise InputError(f"--up-axis {load.up_axis} does not apply to the elevation raster {path!r} (its up axis "
                         f"is the elevation)")
    with open_raster(path) as src:
        frame = raster_frame(src, path)
        plan = plan_load(frame, load)
        col_off, row_off, w, h = plan.window
        check_budget(f"reading {w} x {h} pixels of the raster {path!r}", memory_bytes=40.0 * w * h)
        z = _read_window(src, frame, plan.window, float(load.scale))
    shown = "the whole raster" if load.crop is None else "the crop " + " ".join(f"{v:g}" for v in load.crop) + " m"
    nodata = ~np.isfinite(z)
    if nodata.all():
        raise InputError(f"{shown} of {path!r} holds only nodata pixels (window of {w} x {h} pixels at columns "
                         f"{col_off}.., rows {row_off}..): no elevation to build a terrain from")
    check_budget(f"loading the raster {path!r} ({plan.nx} x {plan.ny} samples)",
                 memory_bytes=PEAK_BYTES_PER_SAMPLE * plan.n_samples + 40.0 * w * h)
    if PEAK_BYTES_PER_SAMPLE * plan.n_samples > 2 ** 30:
        print(f"snakenav: the raster {path!r} gives {plan.nx} x {plan.ny} grid samples "
              f"({2 * plan.n_samples:,} faces); loading and indexing them takes about "
              f"{PEAK_BYTES_PER_SAMPLE * plan.n_samples / 2 ** 30:.3g} GiB", file=sys.stderr)
    n_holes = int(label(nodata)[1]) if nodata.any() else 0
    fill = bool(load.fill_holes)  # None (the default): a raster's holes stay open
    if fill and nodata.any():
        z = harmonic_fill(z)
    tx, ty, tz = (float(v) for v in load.translate)
    if plan.mode == "resampled":
        xs = plan.x0 + plan.spacing[0] * np.arange(plan.nx)
        ys = plan.y0 + plan.spacing[1] * np.arange(plan.ny)
        grid = bilinear(z, frame.col_of(xs) - col_off, frame.row_of(ys) - row_off)
    else:
        cols = np.rint(frame.col_of(plan.x0 + plan.spacing[0] * np.arange(plan.nx))).astype(np.int64) - col_off
        rows = np.rint(frame.row_of(plan.y0 + plan.spacing[1] * np.arange(plan.ny))).astype(np.int64) - row_off
        grid = z[np.ix_(rows, cols)]
    if not np.isfinite(grid).any():
        raise InputError(f"{shown} of {path!r} has no valid elevation inside it (only nodata pixels under its grid)")
    grid = grid + tz
    gx0, gy0 = plan.x0 + tx, plan.y0 + ty
    class_map = None
    if callable(materials):
        cx = gx0 + plan.spacing[0] * (np.arange(plan.nx - 1) + 0.5)
        cy = gy0 + plan.spacing[1] * (np.arange(plan.ny - 1) + 0.5)
        gx, gy = np.meshgrid(cx, cy)
        class_map = np.asarray(materials(gx.ravel(), gy.ravel()), dtype=object).reshape(gx.shape)
    how = (f"bilinear at {plan.spacing[0] * 1e3:.3g} mm" if plan.mode == "resampled" else "native pixels")
    source = f"{path} (raster window {w} x {h} px at column {col_off}, row {row_off}; {how})"
    try:
        mesh = heightfield_to_mesh(grid, x0=gx0, y0=gy0, dx=plan.spacing[0], dy=plan.spacing[1],
                                   face_class=default_class, class_map=class_map, source=source)
    except MeshError as exc:
        raise InputError(f"cannot build a terrain from {shown} of {path!r}: {exc}") from None
    report = DemReport(
        source=path, crs=frame.crs, method=frame.method, pixel_size_m=frame.pixel_size, window=plan.window,
        raster_shape=(frame.width, frame.height), mode=plan.mode, spacing_m=plan.spacing, nx=plan.nx, ny=plan.ny,
        n_nodata_read=int(nodata.sum()), n_holes=n_holes, n_filled=int(nodata.sum()) if fill else 0,
        n_faces=mesh.n_faces)
    return mesh, report


def raster_summary(path, load=None) -> dict:
    """A raster's extent and relief without building a contact grid: size [pixels], pixel size
    and extent [m], bounds in the final frame, CRS and the frame's method, the elevation range of
    the valid pixels (nodata excluded) of the whole raster and, with a crop, of its window; and
    the grid a load would build (``plan``: None where it cannot, with ``plan_error``)."""
    load = load or MeshLoad()
    path = os.fspath(path)
    with open_raster(path) as src:
        frame = raster_frame(src, path)
        tx, ty = float(load.translate[0]), float(load.translate[1])
        ex, ey = frame.extent
        out = {
            "source": path, "driver": str(src.driver), "width_px": frame.width, "height_px": frame.height,
            "bands": frame.bands, "dtype": frame.dtype, "nodata": frame.nodata, "crs": frame.crs,
            "crs_kind": frame.crs_kind, "frame_method": frame.method, "max_scale_error": frame.max_scale_error,
            "ground_scale": None if frame.ground_scale is None else list(frame.ground_scale),
            "centre_crs": list(frame.centre_crs), "pixel_size_m": list(frame.pixel_size), "extent_m": [ex, ey],
            "bounds_m": [[-ex / 2 + tx, -ey / 2 + ty], [ex / 2 + tx, ey / 2 + ty]],
            "elevation_unit": frame.z_unit, "elevation_factor": frame.z_factor * float(load.scale),
            "overviews": list(src.overviews(1)),
        }
        whole = _stats(src, frame, (0, 0, frame.width, frame.height), float(load.scale))
        out["elevation"] = whole
        try:
            plan = plan_load(frame, load)
        except InputError as exc:
            if load.crop is not None:
                raise
            out["plan"], out["plan_error"] = None, str(exc)
        else:
            out["plan"] = {"window": list(plan.window), "mode": plan.mode, "spacing_m": list(plan.spacing),
                           "nx": plan.nx, "ny": plan.ny, "n_samples": plan.n_samples}
            out["plan_error"] = None
            if load.crop is not None:
                out["window_elevation"] = _stats(src, frame, plan.window, float(load.scale))
    return out


def decimated_view(path, load=None, pixels: int = 500, default_class: str = "anisotropic"):
    """(xs (nx,), ys (ny,), z (ny, nx) [m] (NaN: nodata), classes (ny, nx), names) of the raster
    (its crop's window) read decimated to at most ``pixels`` along its longer side, in the final
    frame with x and y increasing, for a figure of a raster too large to build as a mesh."""
    load = load or MeshLoad()
    with open_raster(path) as src:
        frame = raster_frame(src, os.fspath(path))
        plan = plan_load(frame, load) if load.crop is not None else None
        window = plan.window if plan else (0, 0, frame.width, frame.height)
        col_off, row_off, w, h = window
        k = max(1, math.ceil(max(w, h) / pixels))
        shape = (max(2, h // k), max(2, w // k))
        z = _read_window(src, frame, window, float(load.scale), out_shape=shape)
    cols = col_off + (np.arange(shape[1]) + 0.5) * (w / shape[1]) - 0.5
    rows = row_off + (np.arange(shape[0]) + 0.5) * (h / shape[0]) - 0.5
    xs, ys = frame.col_x(cols) + load.translate[0], frame.row_y(rows) + load.translate[1]
    if xs[0] > xs[-1]:
        xs, z = xs[::-1], z[:, ::-1]
    if ys[0] > ys[-1]:
        ys, z = ys[::-1], z[::-1]
    z = z + load.translate[2]
    cls = np.where(np.isfinite(z), 0, -1)
    return xs, ys, z, cls, (default_class,), k


__all__ = ["RASTER_SUFFIXES", "GEO_EXTRA", "MAX_SAMPLES", "RasterFrame", "DemPlan", "DemReport", "is_raster",
           "rasterio_module", "open_raster", "raster_frame", "plan_load", "bilinear", "load_dem", "raster_summary",
           "decimated_view", "radii_of_curvature", "projection_scale"]
