"""``snakenav terrain``: generate, show and inspect terrains and friction courts.

* ``snakenav terrain generate NAME --seed S --out FILE.obj``: a seeded generated terrain
  (asphalt, gravel-sand, mars) as OBJ with one ``usemtl`` group per friction class;
* ``snakenav terrain show TARGET [--out PNG]``: a court (court-I .. court-IV) as its friction
  map, or a mesh file as an elevation map (Z in units of R = 0.009 m, material regions
  outlined), optionally with the centre-of-mass tracks of a ``snakenav simulate`` run;
* ``snakenav terrain info FILE [--json]``: counts, bounds, degenerate faces, grid occupancy.

Mesh files are read with the load options ``--up-axis --scale --translate --crop``
(:class:`MeshLoad`), as ``snakenav simulate --terrain`` reads them. An elevation raster
(GeoTIFF, :mod:`snakenav.ground.dem`) is read the same way; ``info`` reports the raster itself
(extent, CRS, relief of its valid pixels) and, where the window gives a grid of at most
:data:`INSPECT_SAMPLES` samples, the mesh too; ``show`` draws the mesh there, the raster read
decimated otherwise.
"""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import plots
from ..config import output_options
from ..ground import generators, rasters
from ..ground.courts import COURTS, court, court_names
from ..ground.dem import (
    DemReport,
    decimated_view,
    is_raster,
    load_dem,
    open_raster,
    plan_load,
    raster_frame,
    raster_summary,
)
from ..ground.grid import grid_stats
from ..ground.loading import MeshLoad, index_terrain  # noqa: F401 -- MeshLoad, index_terrain: re-exported
from ..ground.mesh import save_obj
from ..ground.scan import ScanSurfaceReport
from ..ground.statistics import elevation_statistics
from ..run_folders import InputError, check_budget, check_out_path
from ..validation import check_positive, opt
from .simulate import TRAJECTORIES

R = 0.009  # snake radius [m]: the unit of elevation maps
L = 0.8  # snake length [m]: the unit of horizontal axes
GENERATOR_NAMES = ("asphalt", "gravel-sand", "mars")
ALL_COURTS = "courts"  # `terrain show courts`: the four courts in one figure

# measured peak memory of generating a terrain per grid cell; used for the refusal estimate
GENERATE_BYTES_PER_CELL = 600.0
# upper bounds of the generators' --param values, in the snake's units: (bound, its text). Heights
# past 10 L are cliffs no gait meets (and, far past, faces degenerate into holes); lengths past
# 1000 L are larger than any terrain the limits let a run load; a density past one feature per
# R^2 overlaps every feature; counts past 1e4 (cracks) cross every cell of the default terrains
HEIGHT_PARAMS = frozenset({"bump_height", "crack_depth", "roughness", "cliff_height", "relief", "gravel_roughness",
                           "sand_ripple", "rms_height"})
DENSITY_PARAMS = frozenset({"bump_density", "rock_density"})
PARAM_BOUNDS = {"height": (10 * L, "10 L"), "length": (1000 * L, "1000 L"), "density": (1 / R ** 2, "1 / R^2"),
                "count": (10_000, "1e4"), "hurst": (1.0, "1")}


def _param_bound(key: str, default) -> tuple[float, str, str]:
    """(upper bound, its text, unit) of generator parameter ``key`` (default value ``default``)."""
    if key == "hurst":
        return (*PARAM_BOUNDS["hurst"], "")
    if isinstance(default, int) and not isinstance(default, bool):
        return (*PARAM_BOUNDS["count"], "")
    if key in DENSITY_PARAMS:
        return (*PARAM_BOUNDS["density"], " per m^2")
    return (*PARAM_BOUNDS["height" if key in HEIGHT_PARAMS else "length"], " m")
# `terrain info` / `show` on an elevation raster build its mesh only up to this many grid samples
INSPECT_SAMPLES = 1_000_000


def _read_tracks(run_folder):
    """Centre-of-mass tracks (K, 3, B) [m] of a ``snakenav simulate`` run folder."""
    path = Path(run_folder) / TRAJECTORIES
    if not path.is_file():
        raise InputError(f"{str(run_folder)!r} is not a simulate run folder (no {TRAJECTORIES})")
    with np.load(path) as data:
        return np.array(data["com"])


# --------------------------------------------------------------------------- generate

GenerateOutput = output_options("GenerateOutput",
    "output OBJ file (default: NAME-seedS.obj); a .mtl with colours is written next to it", metavar="FILE",
    overwrite="replace an existing output file")


@dataclass(frozen=True)
class GenerateConfig(GenerateOutput):
    """``snakenav terrain generate NAME``: a seeded terrain written as OBJ with material groups."""

    name: str = field(default="asphalt", metadata=opt(
        "generator: asphalt (mostly flat, anisotropic, bumps of 1-3 R and cracks 1.5 R deep), "
        "gravel-sand (gravel with a sandy basin and rim cliffs), mars (rough field with rocks)",
        choices=GENERATOR_NAMES, positional=True, metavar="NAME"))
    seed: int = field(default=0, metadata=opt("random seed"))
    size: float | None = field(default=None, metadata=opt(
        "side of the square terrain centred on the origin [m] (default: the generator's: "
        "asphalt 10 L, gravel-sand 14 L, mars 8 L)", metavar="M"))
    resolution: float | None = field(default=None, metadata=opt(
        "grid spacing [m] (default: the generator's: asphalt R, gravel-sand and mars 1.5 R)",
        metavar="M"))
    param: tuple[str, ...] = field(default=(), metadata=opt(
        "generator parameters NAME=VALUE (a pair: NAME=LO,HI), lengths in m or with the suffix R or L "
        "(the snake's radius and length), e.g. asphalt bump_height=1R,3R crack_depth=1.5R n_cracks=20; "
        "the names are the generator function's (snakenav.ground.generators) (default: none, the generator's "
        "defaults)", metavar="NAME=VALUE"))

    def __post_init__(self) -> None:
        if self.name not in GENERATOR_NAMES:
            raise ValueError(f"unknown terrain generator {self.name!r}; choose from {list(GENERATOR_NAMES)}")
        generator_params(self.name, self.param)  # names the first bad one
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {self.seed!r}")
        for name in ("size", "resolution"):
            if getattr(self, name) is not None:
                check_positive(name, getattr(self, name))
        if self.size is not None and self.resolution is not None and self.size < 2 * self.resolution:
            raise ValueError(f"size {self.size:g} m must be at least 2 x resolution {self.resolution:g} m")

    @property
    def path(self) -> Path:
        return Path(self.out or f"{self.name}-seed{self.seed}.obj")


def _generator(name: str):
    return {"asphalt": generators.asphalt, "gravel-sand": generators.gravel_sand, "mars": generators.mars}[name]


def _length(text: str, where: str) -> float:
    """A number, or a number with the suffix R or L (times the snake's radius or length)."""
    unit = {"R": R, "L": L}.get(text[-1:].upper(), 1.0) if text else 1.0
    body = text[:-1] if unit != 1.0 else text
    try:
        value = float(body) * unit
    except ValueError:
        raise ValueError(f"{where}: {text!r} is not a number (optionally with the suffix R or L)") from None
    if not np.isfinite(value):
        raise ValueError(f"{where}: {text!r} is not finite")
    return value


def generator_params(name: str, params) -> dict[str, Any]:
    """``--param NAME=VALUE`` items as keyword arguments of generator ``name``: the names are its
    function's parameters (not seed, size, resolution: their own options), a value has the
    default's form (one number, a LO,HI pair, an integer count). ValueError names the bad item."""
    sig = inspect.signature(_generator(name)).parameters
    known = [k for k in sig if k not in ("seed", "size", "resolution")]
    out: dict[str, Any] = {}
    for item in params:
        key, eq, text = str(item).partition("=")
        key = key.strip().replace("-", "_")
        if not eq or not key or not text.strip():
            raise ValueError(f"--param {item!r}: give NAME=VALUE (the {name} generator's names: {', '.join(known)})")
        if key not in known:
            raise ValueError(f"--param {item!r}: the {name} generator has no parameter {key!r}; "
                             f"its parameters: {', '.join(known)}")
        default = sig[key].default
        parts = [t.strip() for t in text.split(",")]
        if isinstance(default, bool) or not isinstance(default, (int, float, tuple)):
            raise ValueError(f"--param {item!r}: {key} cannot be set from the command line")
        if isinstance(default, tuple):
            if len(parts) != len(default):
                raise ValueError(f"--param {item!r}: {key} takes {len(default)} values LO,HI")
            value = tuple(_length(t, f"--param {item!r}") for t in parts)
            if value[0] > value[1]:
                raise ValueError(f"--param {item!r}: {key} needs LO <= HI")
        elif len(parts) != 1:
            raise ValueError(f"--param {item!r}: {key} takes one value")
        elif isinstance(default, int):
            try:
                value = int(parts[0])
            except ValueError:
                raise ValueError(f"--param {item!r}: {key} is a count, give an integer") from None
        else:
            value = _length(parts[0], f"--param {item!r}")
        if (min(value) if isinstance(value, tuple) else value) < 0:
            raise ValueError(f"--param {item!r}: {key} must be >= 0")
        bound, text, unit = _param_bound(key, default)
        if (max(value) if isinstance(value, tuple) else value) > bound:
            raise ValueError(f"--param {item!r}: {key} must be <= {text} ({bound:g}{unit}), got "
                             f"{max(value) if isinstance(value, tuple) else value:g}{unit}")
        out[key] = value
    return out


def generate_terrain(name: str, seed: int, size: float | None = None, resolution: float | None = None,
                     params: dict[str, Any] | None = None):
    """The :class:`TriangleMesh` of generator ``name`` (generator defaults where None), with
    ``params`` (keyword arguments of the generator, :func:`generator_params`) on top."""
    fn = _generator(name)
    kw = {k: v for k, v in (("size", size), ("resolution", resolution)) if v is not None}
    kw.update(params or {})
    if name == "gravel-sand" and size is not None:
        # the sandy basin and the hills scale with a small court so that it keeps its rim
        kw.setdefault("basin_radius", min(3 * L, 0.3 * size))
        kw.setdefault("hill_wavelength", min(8 * L, 0.6 * size))
    return fn(seed, **kw)


def generator_cells(name: str, size: float | None, resolution: float | None) -> float:
    """Grid cells (size / resolution)^2 of a generator run, its defaults where None."""
    params = inspect.signature(_generator(name)).parameters
    size = size if size is not None else params["size"].default
    resolution = resolution if resolution is not None else params["resolution"].default
    n = float(size) / float(resolution) + 1.0
    return n * n  # inf past the float range (``**`` raises), which the budget check refuses


def run_generate(config: GenerateConfig) -> Path:
    path = check_out_path(config.path)
    if path.suffix.lower() != ".obj":
        raise InputError(f"--out must end in .obj, got {str(path)!r}")
    cells = generator_cells(config.name, config.size, config.resolution)
    check_budget(f"terrain generate {config.name} ({cells:.3g} grid cells)", memory_bytes=GENERATE_BYTES_PER_CELL * cells)
    if path.exists() and not config.overwrite:
        raise InputError(f"{str(path)!r} exists; pass --overwrite to replace it")
    try:
        mesh = generate_terrain(config.name, config.seed, config.size, config.resolution,
                                generator_params(config.name, config.param))
    except ValueError as exc:
        raise InputError(f"cannot generate {config.name}: {exc}") from None
    if mesh.report.n_degenerate:  # a height field so steep that cells collapsed: holes in the ground
        raise InputError(f"cannot generate {config.name}: {mesh.report.n_degenerate} of its faces are degenerate "
                         f"(steps far steeper than the grid resolves) and would leave holes; lower the heights "
                         f"or refine --resolution")
    path.parent.mkdir(parents=True, exist_ok=True)
    made = [f"snakenav terrain generate {config.name} --seed {config.seed}"]
    made += [f"--{k} {getattr(config, k):g}" for k in ("size", "resolution") if getattr(config, k) is not None]
    made += ["--param " + " ".join(config.param)] if config.param else []
    save_obj(mesh, path, mtllib=True, comment="made by: " + " ".join(made))
    lo, hi = mesh.bounds
    print(f"{path}: {config.name} seed {config.seed}, {mesh.n_faces} faces, "
          f"{(hi[0] - lo[0]) / L:.3g} L x {(hi[1] - lo[1]) / L:.3g} L, relief {(hi[2] - lo[2]) / R:.3g} R, "
          f"classes {', '.join(mesh.class_names)}")
    return path


# --------------------------------------------------------------------------- show

ShowOutput = output_options("ShowOutput",
    "output PNG (default: the target's name with .png, in the current folder)", metavar="PNG")


@dataclass(frozen=True)
class ShowConfig(ShowOutput):
    """``snakenav terrain show TARGET``: a court's friction map or a mesh's elevation map (PNG)."""

    target: str = field(default="court-I", metadata=opt(
        f"a court ({', '.join(COURTS)}), 'courts' (all four in one figure), a mesh file "
        "(.obj, .ply, .stl) or an elevation raster (.tif)", positional=True,
        metavar="TARGET"))
    extent: float = field(default=6.0, metadata=opt(
        "half-width of the court view [L]", metavar="L"))
    track: str | None = field(default=None, metadata=opt(
        "draw the centre-of-mass tracks of this snakenav simulate run folder", metavar="DIR"))
    pixels: int = field(default=500, metadata=opt("raster size along the longer side", metavar="N"))
    load: MeshLoad = field(default_factory=MeshLoad)

    def __post_init__(self) -> None:
        check_positive("extent", self.extent)
        if not isinstance(self.pixels, int) or not 16 <= self.pixels <= 4000:
            raise ValueError(f"pixels must be an int in [16, 4000], got {self.pixels!r}")

    @property
    def is_court(self) -> bool:
        return self.target.lower() in {c.lower() for c in COURTS} | {ALL_COURTS}

    @property
    def path(self) -> Path:
        if self.out:
            return Path(self.out)
        return Path((self.target if self.is_court else Path(self.target).stem) + ".png")


def run_show(config: ShowConfig) -> Path:
    tracks = _read_tracks(config.track) if config.track else None
    path = check_out_path(config.path)
    panels = len(COURTS) if config.is_court and config.target.lower() == ALL_COURTS else 1
    check_budget(f"terrain show with {config.pixels} x {config.pixels} px", memory_bytes=60.0 * panels * float(config.pixels) ** 2)
    if config.is_court:
        names = list(COURTS) if config.target.lower() == ALL_COURTS else [config.target]
        half = config.extent * L
        panels = []
        for name in names:
            fmap = court(name)
            xs, ys, cls = rasters.court_raster(fmap, (-half, half), (-half, half), config.pixels)
            panels.append((f"{fmap.name}: {COURTS[fmap.name].summary}", xs, ys, cls))
        plots.court_figure(panels, [m.name for m in fmap.materials], L, path, tracks=tracks)
    elif _raster_too_large(config.target, config.load):
        xs, ys, z, cls, names, k = decimated_view(config.target, config.load, pixels=config.pixels)
        plots.elevation_figure(xs, ys, z, cls, names, L, R, path, tracks=tracks,
                               title=f"{Path(config.target).name}: elevation raster (1 pixel in {k})")
    else:
        mesh = config.load.load(config.target)
        ground = index_terrain(mesh)
        xs, ys, z, cls = rasters.elevation_raster(ground, pixels=config.pixels)
        plots.elevation_figure(xs, ys, z, cls, ground.class_names, L, R, path,
                               title=f"{Path(config.target).name}: elevation", tracks=tracks)
    print(path)
    return path


# --------------------------------------------------------------------------- info

@dataclass(frozen=True)
class InfoConfig:
    """``snakenav terrain info FILE``: what loading, validating and indexing a mesh gives."""

    file: str = field(default="", metadata=opt("mesh file (.obj, .ply, .stl) or elevation raster (.tif)",
                                                positional=True, metavar="FILE"))
    json: bool = field(default=False, metadata=opt("print one JSON object instead of a table"))
    load: MeshLoad = field(default_factory=MeshLoad)


def terrain_info(mesh, ground) -> dict[str, Any]:
    """Counts, bounds [m], relief [R], validation report and grid occupancy of a terrain."""
    lo, hi = mesh.bounds
    counts = np.bincount(mesh.face_class, minlength=len(mesh.class_names))
    return {
        "source": mesh.report.source,
        "n_vertices": mesh.n_vertices, "n_faces": mesh.n_faces,
        "n_degenerate": mesh.report.n_degenerate,
        "bounds": [lo.tolist(), hi.tolist()],
        "size_L": [float((hi[0] - lo[0]) / L), float((hi[1] - lo[1]) / L)],
        "relief_R": float((hi[2] - lo[2]) / R),
        "classes": {n: int(c) for n, c in zip(mesh.class_names, counts)},
        "report": mesh.report.as_dict(),
        "grid": grid_stats(ground).as_dict(),
        "indexed_region": list(ground.region),
        "elevation": elevation_statistics(ground, R),
        "scan_surface": mesh.scan.as_dict() if mesh.scan is not None else None,
    }


def _raster_too_large(path, load) -> bool:
    """Whether ``path`` is an elevation raster whose window (the crop's, or the whole raster)
    gives more than INSPECT_SAMPLES grid samples, or none (a figure then reads it decimated)."""
    if not is_raster(path):
        return False
    with open_raster(path) as src:
        frame = raster_frame(src, str(path))
    try:
        return plan_load(frame, load).n_samples > INSPECT_SAMPLES
    except InputError:
        if load.crop is not None:
            raise
        return True


def _raster_info(config: InfoConfig) -> dict[str, Any]:
    """``terrain info`` on an elevation raster: the raster (:func:`snakenav.ground.dem.raster_summary`)
    and, where its window gives at most INSPECT_SAMPLES grid samples, the mesh's info as for a mesh file."""
    raster = raster_summary(config.file, config.load)
    plan = raster["plan"]
    if plan is not None and plan["n_samples"] <= INSPECT_SAMPLES:
        mesh, report = load_dem(config.file, config.load)
        info = terrain_info(mesh, index_terrain(mesh))
        info["raster"], info["raster_load"], info["mesh_note"] = raster, report.as_dict(), None
        return info
    why = raster["plan_error"] or (f"its window gives {plan['nx']} x {plan['ny']} grid samples, more than the "
                                   f"{INSPECT_SAMPLES:,} that terrain info builds; give a smaller --crop XMIN XMAX "
                                   f"YMIN YMAX (or a coarser --surface-resolution) to inspect one")
    return {"source": config.file, "raster": raster, "raster_load": None, "mesh_note": f"no contact mesh built: {why}"}


def _raster_rows(raster: dict[str, Any]) -> list[tuple[str, str]]:
    el = raster["elevation"]
    (bx0, by0), (bx1, by1) = raster["bounds_m"]

    def relief(e):
        if e["relief_m"] is None:
            return "no valid pixel"
        return (f"{e['min_m']:.6g} .. {e['max_m']:.6g} m, relief {e['relief_m']:.4g} m ({e['relief_m'] / R:.4g} R); "
                f"{100 * e['valid_fraction']:.2f} % of the pixels valid; {e['method']}")

    rows = [
        ("raster", f"{raster['width_px']} x {raster['height_px']} pixels, {raster['bands']} band(s) "
                   f"({raster['dtype']}, nodata {raster['nodata']}), {raster['driver']}"),
        ("CRS", raster["crs"] or "none"),
        ("frame (metres)", raster["frame_method"]),
        ("pixel size", f"{raster['pixel_size_m'][0]:.6g} m x {raster['pixel_size_m'][1]:.6g} m"),
        ("extent", f"{raster['extent_m'][0]:.6g} m x {raster['extent_m'][1]:.6g} m; x {bx0:.6g} .. {bx1:.6g}, "
                   f"y {by0:.6g} .. {by1:.6g} m"),
        ("elevation (whole raster)", relief(el)),
    ]
    if raster.get("window_elevation"):
        rows.append(("elevation (crop's window)", relief(raster["window_elevation"])))
    return rows


def run_info(config: InfoConfig) -> dict[str, Any]:
    if is_raster(config.file):
        info = _raster_info(config)
        if config.json:
            print(json.dumps(info))
            return info
        rows = _raster_rows(info["raster"])
        if info["raster_load"] is None:
            rows.append(("contact mesh", info["mesh_note"]))
            width = max(len(k) for k, _ in rows)
            print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))
            return info
    else:
        rows = []
        mesh = config.load.load(config.file)
        info = terrain_info(mesh, index_terrain(mesh))
        if config.json:
            print(json.dumps(info))
            return info
    rep, grid = info["report"], info["grid"]
    (x0, y0, z0), (x1, y1, z1) = info["bounds"]
    rows += [
        ("file", info["source"]),
        ("vertices / faces", f"{info['n_vertices']} / {info['n_faces']}"),
        ("bounds x, y, z [m]", f"[{x0:.4g}, {x1:.4g}] x [{y0:.4g}, {y1:.4g}] x [{z0:.4g}, {z1:.4g}]"),
        ("size / relief", f"{info['size_L'][0]:.3g} L x {info['size_L'][1]:.3g} L, {info['relief_R']:.3g} R"),
        ("friction classes", ", ".join(f"{k} {v}" for k, v in info["classes"].items())),
        ("degenerate (dropped)", rep["n_degenerate"]),
        ("triangulated polygons", f"{rep['n_polygons_triangulated']} -> {rep['n_triangles_from_polygons']} triangles"),
        ("flipped / vertical / overhang", f"{rep['n_flipped']} / {rep['n_vertical']} / {rep['n_overhang']}"),
        ("non-manifold edges", rep["n_nonmanifold_edges"]),
        ("cropped faces", rep["n_cropped"]),
        ("grid", f"{grid['nx']} x {grid['ny']} cells of {grid['cell_size']:.4g} m, capacity {grid['capacity']}"),
        ("faces per cell", f"max {grid['max_faces_per_cell']}, mean {grid['mean_faces_per_cell']:.3g} "
                           f"({grid['mean_faces_per_nonempty_cell']:.3g} over non-empty), "
                           f"{grid['n_empty_cells']} empty cells"),
        ("grid memory", f"{grid['memory_bytes'] / 2**20:.3g} MiB"),
    ]
    rows += _elevation_rows(info["elevation"])
    if info.get("scan_surface") is not None:
        rows.append(("scan surface (--surface top)", ScanSurfaceReport(**info["scan_surface"]).describe()))
    if info.get("raster_load") is not None:
        rows.append(("raster read", DemReport(**info["raster_load"]).describe()))
    width = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{width}}  {v}" for k, v in rows))
    return info


def _elevation_rows(el: dict[str, Any]) -> list[tuple[str, str]]:
    """The table rows of :func:`snakenav.ground.statistics.elevation_statistics` (units of R)."""
    def rng(d):
        return "-" if d is None else f"{d['min']:.2g} .. {d['max']:.2g} (median {d['median']:.2g})"

    p = el["percentiles_R"]
    b, c = el["bumps"], el["cracks"]
    rows = [
        ("elevation range", f"{el['height_range_R']:.3g} R; 1-99 % of the area within {p['1']:+.2g} .. "
                            f"{p['99']:+.2g} R of the median"),
        ("flat area", f"{100 * el['fraction_within_1R']:.1f} % within +-R of the median, "
                      f"{100 * el['fraction_within_half_R']:.1f} % within +-R/2"),
        (f"bumps (> {b['level_R']:g} R)", f"{b['count']} ({b['per_m2']:.2g} per m^2, {100 * b['area_fraction']:.2g} % "
                                          f"of the area); height {rng(b['height_R'])} R, diameter "
                                          f"{rng(b['diameter_R'])} R"),
        (f"cracks (< -{c['level_R']:g} R)", f"{c['count']}; depth {rng(c['depth_R'])} R, width {rng(c['width_R'])} R, "
                                            f"length {rng(c['length_R'])} R"),
    ]
    for name, d in el.get("classes", {}).items():
        rows.append((f"class {name}", f"{100 * d['area_fraction']:.1f} % of the area, elevation range "
                                      f"{d['height_range_R']:.3g} R"))
    for name, d in el.get("boundaries", {}).items():
        rows.append((f"boundary {name}", f"step up from the {d['from']} side within {d['reach_R']:g} R of it: "
                                         f"median {d['rise_median_R']:.3g} R, 10th percentile {d['rise_p10_R']:.3g} R"))
    return rows


__all__ = ["MeshLoad", "GenerateConfig", "ShowConfig", "InfoConfig", "generate_terrain",
           "index_terrain", "terrain_info", "run_generate",
           "run_show", "run_info", "court_names"]
