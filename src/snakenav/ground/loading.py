"""Mesh terrains into the engine: reading a file (:class:`MeshLoad`), indexing it for contact
(:func:`index_terrain`) and building a :class:`~snakenav.ground.contact.Ground` from the
options every command shares (:func:`make_ground`: plane, court or mesh)."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..config import FRICTION_PRESETS, FrictionClass, FrictionMap, SnakeSpec, friction_scale
from ..run_folders import InputError, check_budget
from ..validation import check_positive, check_real, opt
from .contact import Ground
from .courts import court as make_court
from .courts import material_names_at
from .grid import GridOverflowError, build_grid
from .mesh import MeshError, friction_table, load_mesh, mesh_from_arrays
from .scan import SURFACES, top_surface

UP_AXES = ("z", "y", "x", "-z", "-y", "-x")
# measured peak memory of loading and indexing a mesh, per byte of its file (8 M triangles,
# OBJ: 8.5 GB peak); used for the refusal estimate
MESH_PEAK_BYTES_PER_FILE_BYTE = 30.0


@dataclass(frozen=True)
class MeshLoad:
    """How a mesh file is read into the engine frame: x = R(up_axis) (scale x_file) + translate,
    then the faces whose centroid lies outside ``crop`` are dropped. An elevation raster
    (``.tif`` and the other :data:`snakenav.ground.dem.RASTER_SUFFIXES`) is read by
    :func:`snakenav.ground.dem.load_dem`: metres about its centre from its CRS, ``scale`` on
    the elevations only, ``crop`` read as a window, resampled at ``surface_resolution``."""

    up_axis: str = field(default="z", metadata=opt(
        "the file's up axis, turned to +z (Y-up files are common)", choices=UP_AXES))
    scale: float = field(default=1.0, metadata=opt(
        "file units to metres (an elevation raster: its elevations only; the CRS gives x and y)", metavar="S"))
    translate: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata=opt(
        "translation after scaling and turning [m]", metavar="D"))
    crop: tuple[float, ...] | None = field(default=None, metadata=opt(
        "keep faces with centroid in XMIN XMAX YMIN YMAX [m] (final frame)", metavar="C"))
    surface: str = field(default="raw", metadata=opt(
        "raw: the faces as read; top: for raw scans, the upper layer resampled on a grid, holes filled "
        "(snakenav.ground.scan)", choices=("raw", "top")))
    surface_resolution: float = field(default=0.01, metadata=opt(
        "--surface top, and an elevation raster coarser than it: grid spacing of the resampled surface [m]",
        metavar="M"))
    fill_holes: bool | None = field(default=None, metadata=opt(
        "fill holes by harmonic interpolation: a scan's (--surface top) and an elevation raster's nodata pixels "
        "(default: a scan's filled, a raster's left open; --fill-holes / --no-fill-holes)"))

    def __post_init__(self) -> None:
        if self.up_axis not in UP_AXES:
            raise ValueError(f"up_axis must be one of {UP_AXES}, got {self.up_axis!r}")
        check_positive("scale", self.scale)
        if not isinstance(self.translate, tuple) or len(self.translate) != 3:
            raise ValueError(f"translate needs 3 values (dx dy dz) [m], got {self.translate!r}")
        for v in self.translate:
            check_real("translate", v)
        if self.crop is not None:
            if not isinstance(self.crop, tuple) or len(self.crop) != 4:
                raise ValueError(f"crop needs 4 values (xmin xmax ymin ymax) [m], got {self.crop!r}")
            for v in self.crop:
                check_real("crop", v)
            if not (self.crop[0] < self.crop[1] and self.crop[2] < self.crop[3]):
                raise ValueError(f"crop must have xmin < xmax and ymin < ymax, got {self.crop}")
        if self.surface not in SURFACES:
            raise ValueError(f"surface must be one of {SURFACES}, got {self.surface!r}")
        check_positive("surface_resolution", self.surface_resolution)
        if self.fill_holes is not None and not isinstance(self.fill_holes, bool):
            raise ValueError(f"fill_holes must be true or false, got {self.fill_holes!r}")

    def load(self, path, materials=None, default_class: str = "anisotropic"):
        """The validated :class:`~snakenav.ground.mesh.TriangleMesh` of ``path``.

        Raises :class:`~snakenav.run_folders.InputError` (one clear line) for a missing, unreadable
        or unusable file.
        """
        try:
            size = Path(path).stat().st_size
        except FileNotFoundError:
            raise InputError(f"terrain file {str(path)!r} not found") from None
        except OSError as exc:
            raise InputError(f"cannot read terrain file {str(path)!r}: {exc.strerror or exc}") from None
        if Path(path).is_dir():
            raise InputError(f"terrain file {str(path)!r} is a folder, not a mesh file")
        from .dem import is_raster  # noqa: PLC0415

        if is_raster(path):  # an elevation raster (snakenav.ground.dem): read through rasterio, windowed
            from .dem import load_dem  # noqa: PLC0415

            try:
                return load_dem(path, self, materials=materials, default_class=default_class)[0]
            except InputError:
                raise
            except MemoryError:
                raise InputError(f"terrain file {str(path)!r} does not fit in memory; crop it (--crop)") from None
        if str(path).lower().endswith(".npz"):  # a generated terrain from the terrain cache
            return self._load_cached(path, materials, default_class)
        peak = MESH_PEAK_BYTES_PER_FILE_BYTE * size
        check_budget(f"loading and indexing {str(path)!r} ({size / 2 ** 20:.3g} MiB)", memory_bytes=peak)
        if peak > 2 ** 30:
            print(f"snakenav: loading {str(path)!r} ({size / 2 ** 20:.3g} MiB) will take about "
                  f"{peak / 2 ** 30:.3g} GiB of memory at its peak", file=sys.stderr)
        try:
            mesh = load_mesh(path, scale=self.scale, up_axis=self.up_axis, translate=self.translate,
                             crop=self.crop, materials=materials, default_class=default_class)
            if self.surface == "top":
                mesh, report = top_surface(mesh, self.surface_resolution, fill_holes=self.fill_holes is not False,
                                           default_class=default_class)
                mesh = replace(mesh, scan=report)
            return mesh
        except FileNotFoundError:
            raise InputError(f"terrain file {str(path)!r} not found") from None
        except MemoryError:
            raise InputError(f"terrain file {str(path)!r} does not fit in memory") from None
        except Exception as exc:  # noqa: BLE001 -- any reader failure (trimesh, a missing codec) is the file's
            raise InputError(f"cannot use terrain file {str(path)!r}: {type(exc).__name__}: "
                             f"{' '.join(str(exc).split())}") from None


    def _load_cached(self, path, materials, default_class: str):
        """A terrain cache file (:mod:`snakenav.ground.terrain_cache`), validated and transformed
        like any mesh file."""
        from .terrain_cache import read_cache_file  # noqa: PLC0415

        if self.surface == "top":
            raise InputError(f"terrain file {str(path)!r} is a generated height field: --surface top is for raw scans")
        try:
            v, f, cls, names, record = read_cache_file(path)
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot use terrain file {str(path)!r}: {exc}") from None
        return mesh_from_arrays(v, f, face_material=cls, material_names=names, scale=self.scale, up_axis=self.up_axis,
                                translate=self.translate, crop=self.crop, materials=materials,
                                default_class=default_class,
                                source=f"{record.get('generator')}(seed={record.get('seed')}) {path}")


def index_terrain(mesh, radius: float | None = None, snake=None):
    """The grid-indexed contact ground of ``mesh`` (an overflow becomes an InputError).

    ``snake`` (a SnakeSpec): its radius sets the search margin (2 R, so that an element sinking
    up to its radius still finds its face) and its length, period and gravity the face friction
    (mu_f = L / (T^2 g Fr), as on uniform maps and courts); ``radius`` [m] overrides the margin's.
    Default: the default snake.
    """
    spec = snake if snake is not None else SnakeSpec()
    r = spec.radius if radius is None else float(radius)
    scale = friction_scale(spec)
    table = {}
    for c in mesh.class_names:
        if c in FRICTION_PRESETS:
            m = FrictionClass.preset(c, **scale)
            table[c] = (m.mu_f, m.mu_b, m.mu_t)
    try:
        class_mu = friction_table(mesh.class_names, table) if len(table) == len(mesh.class_names) else None
        return build_grid(mesh, margin=2.0 * r, class_mu=class_mu)
    except (GridOverflowError, MeshError, ValueError) as exc:
        raise InputError(f"cannot index terrain {mesh.report.source!r}: {exc}") from None


def make_ground(friction: str = "anisotropic", court: str | None = None, terrain=None, load: MeshLoad | None = None,
                snake=None, penetration_limit: float | None = None, friction_law: str = "total",
                lateral_sensing: str = "total"):
    """The :class:`~snakenav.ground.contact.Ground` of the shared ground options: the plane of
    material ``friction``, or court ``court``, or the mesh file ``terrain`` read with ``load``
    (faces without a material of their own get ``friction``; on a court, the court's materials);
    friction scaled for ``snake`` (:func:`snakenav.config.friction_scale`); ``friction_law``: how
    kinetic friction scales with the contact (:data:`snakenav.ground.contact.FRICTION_LAWS`);
    ``lateral_sensing``: what the sensed lateral force is (:data:`~snakenav.ground.contact.LATERAL_SENSING`)."""
    spec = snake if snake is not None else SnakeSpec()
    scale = friction_scale(spec)
    fmap = make_court(court, **scale) if court else None
    if terrain is None:
        return Ground(friction=fmap or FrictionMap.uniform(friction, **scale), penetration_limit=penetration_limit,
                      friction_law=friction_law, lateral_sensing=lateral_sensing)
    mesh = (load or MeshLoad()).load(terrain, default_class=friction,
                                     materials=material_names_at(fmap) if fmap else None)
    return Ground(friction=FrictionMap.uniform(friction, **scale), mesh=index_terrain(mesh, snake=spec),
                  penetration_limit=penetration_limit, friction_law=friction_law, lateral_sensing=lateral_sensing)


__all__ = ["MeshLoad", "index_terrain", "make_ground", "UP_AXES", "MESH_PEAK_BYTES_PER_FILE_BYTE"]
