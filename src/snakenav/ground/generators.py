"""Terrain generators (seeded) and heightmap import; every output is a `TriangleMesh`.

All lengths are in metres; R = 0.009 m and L = 0.8 m are the snake's radius and length. Each
generator builds a height field z(x, y) on a regular grid centred on the origin and triangulates
it with `heightfield_to_mesh` (two triangles per grid cell, facing +z), with one friction class
per grid cell. Randomness comes only from `numpy.random.default_rng(seed)`, so a seed gives the
same mesh on every machine.
"""

from __future__ import annotations

import os

import numpy as np

from ..extras import require
from .mesh import SNAKE_LENGTH as L
from .mesh import SNAKE_RADIUS as R
from .mesh import MeshError, TriangleMesh, mesh_from_arrays

__all__ = ["heightfield_to_mesh", "asphalt", "gravel_sand", "mars", "heightmap_to_mesh"]


def heightfield_to_mesh(
    z,
    x0: float = 0.0,
    y0: float = 0.0,
    dx: float = 1.0,
    dy: float | None = None,
    face_class: str = "anisotropic",
    class_map=None,
    class_names=None,
    source: str = "<heightfield>",
) -> TriangleMesh:
    """Triangulate a height field: vertex (i, j) at (x0 + i dx, y0 + j dy, z[j, i]).

    z: (ny, nx) heights [m]; NaN marks missing samples (grid cells touching one are left out, a
    hole). dx, dy: spacing [m] (dy defaults to dx). Each grid cell becomes two triangles wound
    counter-clockwise seen from above. Friction class per grid cell: `class_map` (ny-1, nx-1) of
    class names, or of ints indexing `class_names`; otherwise `face_class` everywhere.
    """
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
        raise MeshError(f"height field must be 2-D with at least 2x2 samples, got shape {z.shape}")
    dy = dx if dy is None else dy
    if not (dx > 0 and dy > 0):
        raise MeshError(f"grid spacing must be > 0, got dx={dx}, dy={dy}")
    ny, nx = z.shape
    xs = x0 + dx * np.arange(nx)
    ys = y0 + dy * np.arange(ny)
    gx, gy = np.meshgrid(xs, ys)
    valid = np.isfinite(z)
    vid = np.full(z.shape, -1, dtype=np.int64)
    vid[valid] = np.arange(int(valid.sum()))
    vertices = np.column_stack([gx[valid], gy[valid], z[valid]])
    v00, v10 = vid[:-1, :-1], vid[:-1, 1:]
    v01, v11 = vid[1:, :-1], vid[1:, 1:]
    keep = (v00 >= 0) & (v10 >= 0) & (v01 >= 0) & (v11 >= 0)
    if class_map is None:
        cls = np.full(keep.shape, face_class, dtype=object)
    else:
        cm = np.asarray(class_map)
        if cm.shape != keep.shape:
            raise MeshError(f"class_map must have shape {keep.shape}, got {cm.shape}")
        if cm.dtype.kind in "iu":
            if class_names is None:
                raise MeshError("an integer class_map needs class_names")
            cls = np.asarray(class_names, dtype=object)[cm]
        else:
            cls = cm.astype(object)
    tri_a = np.column_stack([v00[keep], v10[keep], v11[keep]])
    tri_b = np.column_stack([v00[keep], v11[keep], v01[keep]])
    faces = np.stack([tri_a, tri_b], axis=1).reshape(-1, 3)  # the two triangles of a cell adjacent
    names = np.repeat(cls[keep], 2)
    if len(faces) == 0:
        raise MeshError("height field has no complete grid cell (all touch a missing sample)")
    material_names = tuple(dict.fromkeys(names.tolist()))
    index = {c: i for i, c in enumerate(material_names)}
    return mesh_from_arrays(
        vertices, faces, face_material=np.array([index[c] for c in names.tolist()]),
        material_names=material_names, source=source,
    )


def _grid(size: float, resolution: float):
    n = int(round(size / resolution)) + 1
    if n < 3:
        raise ValueError(f"size/resolution gives {n} samples per side; need at least 3")
    x = (np.arange(n) - (n - 1) / 2) * resolution
    return x, n


def _spectral_noise(rng, n: int, dx: float, hurst: float, wavelength_max: float) -> np.ndarray:
    """Zero-mean, unit-rms Gaussian random field with power spectrum ~ k^-(2 H + 2) (fractal)."""
    kx = np.fft.fftfreq(n, d=dx)
    ky = np.fft.rfftfreq(n, d=dx)
    k = np.sqrt(kx[:, None] ** 2 + ky[None, :] ** 2)
    k0 = 1.0 / wavelength_max
    amp = (k**2 + k0**2) ** (-(hurst + 1.0) / 2.0)
    amp[0, 0] = 0.0
    spec = amp * (rng.standard_normal(k.shape) + 1j * rng.standard_normal(k.shape))
    field = np.fft.irfft2(spec, s=(n, n))
    field -= field.mean()
    return field / field.std()


def _add_bumps(z, x, rng, count, height, width):
    """Add `count` Gaussian bumps with heights in `height` and 1-sigma widths in `width` [m]."""
    dx = x[1] - x[0]
    for _ in range(count):
        cx, cy = rng.uniform(x[0], x[-1], 2)
        h = rng.uniform(*height)
        s = rng.uniform(*width)
        i0 = max(0, int((cx - 3 * s - x[0]) / dx))
        i1 = min(len(x), int((cx + 3 * s - x[0]) / dx) + 2)
        j0 = max(0, int((cy - 3 * s - x[0]) / dx))
        j1 = min(len(x), int((cy + 3 * s - x[0]) / dx) + 2)
        gx, gy = np.meshgrid(x[i0:i1], x[j0:j1])
        z[j0:j1, i0:i1] += h * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * s * s))


def asphalt(
    seed: int,
    size: float = 10 * L,
    resolution: float = R,
    bump_density: float = 20.0,
    bump_height=(1.0 * R, 3.0 * R),
    bump_width=(2 * R, 5 * R),
    n_cracks: int = 30,
    crack_depth: float = 1.5 * R,
    crack_width: float = 3.0 * R,
    crack_length=(1.0 * L, 3.0 * L),
    roughness: float = 0.05 * R,
) -> TriangleMesh:
    """Mostly flat anisotropic ground with bumps and cracks at the scale of the snake's radius.

    size: side of the square centred on the origin [m] (default 10 L: the paper's targets within
    +-3 L and 2 L of room for the snakes' detours); resolution: grid spacing
    [m] (default R). bump_density: Gaussian bumps per m^2, heights uniform in bump_height, 1-sigma
    widths uniform in bump_width [m]. n_cracks grooves along smooth random paths of length in
    crack_length, depth crack_depth and full width crack_width (cos^2 profile) [m]. roughness: rms
    of a fine random texture [m]. All faces are class "anisotropic". With the defaults about
    90 % of the area lies within +-R of the median height, bumps rise 1-3 R and cracks are
    1.5 R deep: on it the shipped anisotropic policy reaches 21.8 % of the paper's Figure 4
    targets (the paper's asphalt: 20.8 %). A milder asphalt (bumps 0.3-1.2 R, 6 cracks R/2 deep
    and 1.5 R wide, 99 % within +-R; the one of docs/report/report.md), on which that policy
    reaches 75 %, is ``bump_height=(0.3 R, 1.2 R), n_cracks=6, crack_depth=R/2,
    crack_width=1.5 R`` (docs/adaptations.md).
    """
    rng = np.random.default_rng(seed)
    x, n = _grid(size, resolution)
    z = roughness * rng.standard_normal((n, n))
    _add_bumps(z, x, rng, int(round(bump_density * size * size)), bump_height, bump_width)
    gx, gy = np.meshgrid(x, x)
    half = crack_width / 2
    for _ in range(n_cracks):
        length = rng.uniform(*crack_length)
        steps = max(2, int(length / (2 * resolution)))
        heading = rng.uniform(0, 2 * np.pi) + np.cumsum(rng.normal(0, 0.05, steps))
        pts = np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]) * length / steps, axis=0)
        pts += rng.uniform(x[0], x[-1], 2) - pts[0]
        depth = np.zeros_like(z)
        for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
            i0 = max(0, int((min(ax, bx) - half - x[0]) / resolution))
            i1 = min(n, int((max(ax, bx) + half - x[0]) / resolution) + 2)
            j0 = max(0, int((min(ay, by) - half - x[0]) / resolution))
            j1 = min(n, int((max(ay, by) + half - x[0]) / resolution) + 2)
            if i0 >= i1 or j0 >= j1:
                continue
            px, py = gx[j0:j1, i0:i1], gy[j0:j1, i0:i1]
            ex, ey = bx - ax, by - ay
            t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
            dist = np.hypot(px - ax - t * ex, py - ay - t * ey)
            prof = np.where(dist < half, crack_depth * np.cos(np.pi * dist / crack_width) ** 2, 0.0)
            depth[j0:j1, i0:i1] = np.maximum(depth[j0:j1, i0:i1], prof)
        z -= depth
    return heightfield_to_mesh(z, x[0], x[0], resolution, face_class="anisotropic",
                               source=f"asphalt(seed={seed})")


def gravel_sand(
    seed: int,
    size: float = 14 * L,
    resolution: float = 1.5 * R,
    basin_radius: float = 3 * L,
    cliff_height: float = 20 * R,
    cliff_width=(3 * R, 12 * R),
    relief: float = 31 * R,
    hill_wavelength: float = 8 * L,
    gravel_roughness: float = 0.3 * R,
    sand_ripple: float = 0.2 * R,
) -> TriangleMesh:
    """Anisotropic gravel ground with an isotropic sandy basin at the centre, cliffs at its rim.

    size: side of the square centred on the origin [m] (default 14 L: the paper's start
    (1 L, -3.75 L) and targets with room for the snakes' detours; at 10 L four snakes in five
    started there left the terrain); resolution [m]. The basin is the disc of radius basin_radius
    (rim radius varies by +-5 % with angle) around the origin; its floor (class "isotropic",
    ripples of amplitude sand_ripple) lies cliff_height below the lowest point of the gravel
    surface along the rim, and the ground rises from floor to gravel across the cliff's width (a
    smoothstep), so every rim cliff rises at least cliff_height - sand_ripple (default 19.8 R >
    15 R). cliff_width: the width [m], or (narrowest, widest) varying smoothly with the angle
    around the rim (default 3 R .. 12 R: steep cliffs and smoother ones, as the paper's
    failed target (-3 L, 0) "due to a relatively smoother cliff" implies). With the default
    radius of 3 L the rim crosses the paper's Figure 5e target square (x 2.125 .. 4.125 L,
    |y| <= 1 L) and passes near (-3 L, 0), and the start (1 L, -3.75 L) lies on the gravel
    (the paper's layout). The gravel surface (class "anisotropic") is a smooth fractal field
    of hills (largest wavelength hill_wavelength) plus pebble-scale roughness in
    [0, gravel_roughness]; the hill amplitude is solved for so that the highest gravel point lies
    at least `relief` above the basin floor, so the total relief is at least `relief` (default
    31 R > 30 R). The defaults keep the gravel's slopes gentle (median 3 deg, 90th percentile
    5.5 deg at 14 L): with kinetic friction only, a slope makes the slipping body drift
    downhill, and with hills of 4 L and 36 R (median 6 deg, 90th percentile 11 deg) every snake
    started at the paper's pose drifted down the same valley whatever its target.
    """
    if cliff_height >= relief:
        raise ValueError("relief must exceed cliff_height")
    widths = np.atleast_1d(np.asarray(cliff_width, dtype=np.float64))
    if widths.size not in (1, 2) or not np.all(np.isfinite(widths)) or widths.min() <= 0:
        raise ValueError(f"cliff_width must be a width > 0 m or (narrowest, widest), got {cliff_width!r}")
    w_lo, w_hi = float(widths.min()), float(widths.max())
    rng = np.random.default_rng(seed)
    x, n = _grid(size, resolution)
    gx, gy = np.meshgrid(x, x)
    hills = _spectral_noise(rng, n, resolution, hurst=0.9, wavelength_max=hill_wavelength)
    pebbles = gravel_roughness * rng.random((n, n))
    r = np.hypot(gx, gy)
    theta = np.arctan2(gy, gx)
    phases = rng.uniform(0, 2 * np.pi, 3)
    rim = basin_radius * (1 + 0.05 / 3 * sum(np.sin((k + 2) * theta + phases[k]) for k in range(3)))
    phase_w = rng.uniform(0, 2 * np.pi)
    width = w_lo + (w_hi - w_lo) * 0.5 * (1 + np.sin(theta + phase_w))  # one steep and one smooth side
    s = np.clip((r - rim) / width + 0.5, 0.0, 1.0)
    step = s * s * (3 - 2 * s)  # 0 on the floor, 1 on the gravel
    on_rim = np.abs(r - rim) <= width  # samples around the rim
    m = hills[on_rim].min()  # lowest normalised hill height at the rim
    top = hills[r >= rim + width / 2].max()  # highest one on the gravel
    # floor = amp m - cliff_height and max(z) >= amp top: choose amp so that max - floor = relief
    amp = (relief - cliff_height) / max(top - m, 1e-3)
    gravel = amp * hills + pebbles
    floor = amp * m - cliff_height
    sand = floor + sand_ripple * 0.5 * (1 + np.sin(2 * np.pi * gx / (6 * R) + 0.3 * np.sin(gy / L)))
    z = step * gravel + (1 - step) * sand
    z -= floor  # basin floor at z = 0
    cell_r = 0.25 * (r[:-1, :-1] + r[1:, :-1] + r[:-1, 1:] + r[1:, 1:])
    cell_rim = 0.25 * (rim[:-1, :-1] + rim[1:, :-1] + rim[:-1, 1:] + rim[1:, 1:])
    class_map = np.where(cell_r < cell_rim, "isotropic", "anisotropic")
    return heightfield_to_mesh(z, x[0], x[0], resolution, class_map=class_map,
                               source=f"gravel_sand(seed={seed})")


def mars(
    seed: int,
    size: float = 8 * L,
    resolution: float = 1.5 * R,
    rms_height: float = 4 * R,
    hurst: float = 0.8,
    wavelength_max: float = 2 * L,
    rock_density: float = 3.0,
    rock_diameter=(3 * R, 20 * R),
    face_class: str = "anisotropic",
) -> TriangleMesh:
    """A rough Mars-like field: fractal (spectral) relief with rocks.

    size [m], resolution [m]; the relief is a Gaussian random field with spectrum
    ~ k^-(2 hurst + 2) up to wavelength_max, scaled to rms_height [m]. Rocks: rock_density per
    m^2, diameters with a power-law (~D^-2.5) distribution in rock_diameter [m], each a half
    ellipsoid of height 0.4-0.6 of its diameter, merged by taking the maximum with the ground.
    All faces are `face_class`.
    """
    rng = np.random.default_rng(seed)
    x, n = _grid(size, resolution)
    z = rms_height * _spectral_noise(rng, n, resolution, hurst, wavelength_max)
    gx, gy = np.meshgrid(x, x)
    dmin, dmax = rock_diameter
    a = -1.5  # pdf ~ D^-2.5 => cdf inversion with exponent a = 1 - 2.5
    for _ in range(int(round(rock_density * size * size))):
        u = rng.random()
        d = (dmin**a + u * (dmax**a - dmin**a)) ** (1 / a)
        cx, cy = rng.uniform(x[0], x[-1], 2)
        h = d * rng.uniform(0.4, 0.6)
        rad = d / 2
        i0 = max(0, int((cx - rad - x[0]) / resolution))
        i1 = min(n, int((cx + rad - x[0]) / resolution) + 2)
        j0 = max(0, int((cy - rad - x[0]) / resolution))
        j1 = min(n, int((cy + rad - x[0]) / resolution) + 2)
        px, py = gx[j0:j1, i0:i1], gy[j0:j1, i0:i1]
        q = 1 - ((px - cx) ** 2 + (py - cy) ** 2) / rad**2
        base = z[j0:j1, i0:i1]
        rock = np.where(q > 0, base.min() + h * np.sqrt(np.clip(q, 0, None)), -np.inf)
        z[j0:j1, i0:i1] = np.maximum(base, rock)
    return heightfield_to_mesh(z, x[0], x[0], resolution, face_class=face_class,
                               source=f"mars(seed={seed})")


def heightmap_to_mesh(
    path,
    dx: float | None = None,
    height_scale: float = 1.0,
    x0: float | None = None,
    y0: float | None = None,
    face_class: str = "anisotropic",
    nodata: float | None = None,
) -> TriangleMesh:
    """Import an elevation raster as a mesh: a grayscale PNG or an NPZ file.

    PNG (8 or 16 bit grayscale): z = height_scale * value / max_value [m]; image row 0 is the
    north (largest y) edge. NPZ: array `z` (ny, nx) [m] with row j at y = y0 + j dy, optional
    scalars `dx`, `dy`, `x0`, `y0` [m]; NaN (or `nodata`) marks holes. dx [m] overrides the
    file's spacing (required for PNG). nodata: raw raster value marking holes. x0, y0 default to centring the raster on the origin.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    dy = None
    if ext == ".png":
        Image = require("PIL", "Image")

        with Image.open(path) as img:
            raw = np.array(img)
        if raw.ndim == 3:
            if raw.shape[2] in (3, 4) and np.all(raw[..., 0:1] == raw[..., 0:3]):
                raw = raw[..., 0]
            else:
                raise MeshError(f"{path}: heightmap PNG must be grayscale, got shape {raw.shape}")
        top = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(raw.dtype)
        if top is None:
            top = float(np.max(raw)) or 1.0  # e.g. 32-bit integer PNG: scale to its maximum
        raw = raw.astype(np.float64)[::-1]
        if nodata is not None:
            raw[raw == nodata] = np.nan
        z = height_scale * raw / top
        if dx is None:
            raise MeshError("a PNG heightmap needs the grid spacing dx [m]")
    elif ext == ".npz":
        with np.load(path) as data:
            if "z" not in data:
                raise MeshError(f"{path}: NPZ heightmap needs an array 'z'")
            z = np.array(data["z"], dtype=np.float64)
            if nodata is not None:
                z[z == nodata] = np.nan
            z = z * height_scale
            meta = {k: float(data[k]) for k in ("dx", "dy", "x0", "y0") if k in data}
        dx = meta.get("dx") if dx is None else dx
        dy = meta.get("dy")
        x0 = meta.get("x0") if x0 is None else x0
        y0 = meta.get("y0") if y0 is None else y0
        if dx is None:
            raise MeshError(f"{path}: no spacing: pass dx or store 'dx' in the NPZ")
    else:
        raise MeshError(f"unsupported heightmap format {ext!r} (use .png or .npz): {path}")
    dy = dx if dy is None else dy
    ny, nx = z.shape
    x0 = -(nx - 1) * dx / 2 if x0 is None else x0
    y0 = -(ny - 1) * dy / 2 if y0 is None else y0
    return heightfield_to_mesh(z, x0, y0, dx, dy, face_class=face_class, source=path)
