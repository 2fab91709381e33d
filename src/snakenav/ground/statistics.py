"""Elevation statistics of a terrain in units of the snake's radius R (``snakenav terrain info``).

The paper describes its terrains by their features in units of R (its Figures 4b and 5b): the
asphalt is "predominantly flat but features irregularities such as bumps and cracks"; the
complex terrain has "elevation changes exceeding 30 R and steep cliffs at the basin's boundary
rising over 15 R".  :func:`elevation_statistics` measures those numbers on any grid-indexed
mesh, so that a generated (or scanned) terrain can be put beside the paper's description:

* the height range and percentiles relative to the median surface, and the fraction of the
  area within +-R and +-R/2 of it (how flat "mostly flat" is);
* bumps: connected regions higher than ``bump_level`` above the median (count, density, peak
  heights and equivalent diameters 2 sqrt(area / pi));
* cracks: connected regions deeper than ``crack_level`` below the median (count, depths,
  widths 2 area / perimeter and lengths perimeter / 2, the sizes of a long thin strip);
* where the faces carry several friction classes, per class the height range, and along each
  boundary between two classes the step across it: at every boundary pixel of the lower class,
  the highest point of the higher class minus the lowest point of the lower class within
  ``cliff_reach`` (median and 10th percentile over the boundary): the basin's rim cliffs.

All sizes are measured on a raster of the top surface with a pixel of at most R / 2.
"""

from __future__ import annotations

import math
from itertools import combinations
from typing import Any

import numpy as np

from ..extras import require
from .rasters import elevation_raster


def _regions(mask: np.ndarray, min_pixels: int):
    ndimage = require("scipy", "ndimage")

    labels, n = ndimage.label(mask)
    if n == 0:
        return labels, np.zeros(0, dtype=np.int64)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    keep = np.flatnonzero(sizes >= min_pixels) + 1
    return labels, keep


def _perimeter(region: np.ndarray, dx: float) -> float:
    """Length of the boundary of a pixel region [m] (edges between inside and outside pixels)."""
    p = np.pad(region, 1)
    edges = np.count_nonzero(p[1:, :] != p[:-1, :]) + np.count_nonzero(p[:, 1:] != p[:, :-1])
    return float(edges) * dx * (math.pi / 4.0)  # a staircase over-counts a smooth curve by 4 / pi


def _summary(values) -> dict[str, float] | None:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return None
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def elevation_statistics(ground, radius: float, pixels: int | None = None, bump_level: float = 0.25,
                         crack_level: float = 0.2, min_feature: float = 1.0,
                         cliff_reach: float = 8.0) -> dict[str, Any]:
    """The statistics of the module docstring for a :class:`~snakenav.ground.grid.MeshGround`.

    radius: the unit R [m]; pixels: raster side (default: a pixel of at most R / 2, at most
    2000); bump_level, crack_level: feature thresholds above / below the median [R];
    min_feature: smallest feature kept, as the side of a square [R]; cliff_reach: how far
    on either side of a class boundary the step is measured [R] (default 8: a cliff 16 R wide).  Sizes are in R, areas in m^2.
    """
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0 m, got {radius!r}")
    fd = ground.face_data
    xlim = (float(fd[:, 12].min()), float(fd[:, 13].max()))
    ylim = (float(fd[:, 14].min()), float(fd[:, 15].max()))
    side = max(xlim[1] - xlim[0], ylim[1] - ylim[0])
    if pixels is None:
        pixels = int(min(2000, max(64, math.ceil(side / (0.5 * radius)))))
    xs, ys, z, cls = elevation_raster(ground, xlim, ylim, pixels)
    dx = float(xs[1] - xs[0]) if xs.size > 1 else side
    ok = np.isfinite(z)
    if not ok.any():
        raise ValueError("the terrain has no upward-facing surface to measure")
    R = float(radius)
    med = float(np.median(z[ok]))
    rel = np.where(ok, (z - med) / R, np.nan)
    vals = rel[ok]
    min_pixels = max(1, int(round((min_feature * R / dx) ** 2)))
    out: dict[str, Any] = {
        "unit_m": R, "pixel_R": dx / R, "area_m2": float(ok.sum() * dx * dx),
        "height_range_R": float(vals.max() - vals.min()),
        "percentiles_R": {str(q): float(np.percentile(vals, q)) for q in (1, 5, 50, 95, 99)},
        "fraction_within_1R": float(np.mean(np.abs(vals) <= 1.0)),
        "fraction_within_half_R": float(np.mean(np.abs(vals) <= 0.5)),
    }
    labels, keep = _regions(ok & (rel > bump_level), min_pixels)
    heights, diam = [], []
    for k in keep:
        m = labels == k
        heights.append(float(rel[m].max()))
        diam.append(2.0 * math.sqrt(m.sum() * dx * dx / math.pi) / R)
    out["bumps"] = {"level_R": bump_level, "count": len(keep), "per_m2": len(keep) / out["area_m2"],
                    "area_fraction": float(np.isin(labels, keep).sum() / ok.sum()),
                    "height_R": _summary(heights), "diameter_R": _summary(diam)}
    labels, keep = _regions(ok & (rel < -crack_level), min_pixels)
    depth, width, length = [], [], []
    for k in keep:
        m = labels == k
        area = m.sum() * dx * dx
        per = _perimeter(m, dx)
        depth.append(float(-rel[m].min()))
        width.append(2.0 * area / per / R)
        length.append(per / 2.0 / R)
    out["cracks"] = {"level_R": crack_level, "count": len(keep),
                     "area_fraction": float(np.isin(labels, keep).sum() / ok.sum()),
                     "depth_R": _summary(depth), "width_R": _summary(width), "length_R": _summary(length)}
    names = ground.class_names  # the raster's class indices index these
    present = [int(c) for c in np.unique(cls[cls >= 0])]
    if len(present) > 1:
        ndimage = require("scipy", "ndimage")

        per_class = {}
        for c in present:
            v = rel[(cls == c) & ok]
            per_class[names[c]] = {"height_range_R": float(v.max() - v.min()), "median_R": float(np.median(v)),
                                   "area_fraction": float(v.size / ok.sum())}
        out["classes"] = per_class
        reach = max(1, int(round(cliff_reach * R / dx)))
        cliffs = {}
        size = 2 * reach + 1
        for a, b in combinations(present, 2):
            ia, ib = (cls == a) & ok, (cls == b) & ok
            # at the lower class's pixels next to the other class: the highest point of the higher
            # class minus the lowest of the lower class within `reach` (the cliff a snake below faces)
            lower_a = float(np.median(z[ia])) < float(np.median(z[ib]))
            lo_m, hi_m = (ia, ib) if lower_a else (ib, ia)
            top = ndimage.maximum_filter(np.where(hi_m, z, -np.inf), size=size, mode="constant", cval=-np.inf)
            bottom = ndimage.minimum_filter(np.where(lo_m, z, np.inf), size=size, mode="constant", cval=np.inf)
            edge = lo_m & ndimage.binary_dilation(hi_m)
            rise = (top[edge] - bottom[edge]) / R
            rise = rise[np.isfinite(rise)]
            if rise.size:
                cliffs[f"{names[a]}/{names[b]}"] = {
                    "from": names[a] if lower_a else names[b], "reach_R": cliff_reach,
                    "rise_median_R": float(np.median(rise)), "rise_p10_R": float(np.percentile(rise, 10)),
                    "rise_max_R": float(rise.max()), "boundary_pixels": int(rise.size)}
        out["boundaries"] = cliffs
    return out


__all__ = ["elevation_statistics"]
