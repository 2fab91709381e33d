"""``snakenav terrain generate|show|info``: terrains and friction courts (:mod:`snakenav.experiments.terrain`)."""

from __future__ import annotations

from ..experiments.terrain import GenerateConfig, InfoConfig, ShowConfig, run_generate, run_info, run_show
from . import Subcommand

SUBCOMMANDS = {
    "generate": Subcommand(GenerateConfig, run_generate,
                           "write a seeded generated terrain (asphalt, gravel-sand, mars) as OBJ",
                           GenerateConfig.__doc__ or ""),
    "show": Subcommand(ShowConfig, run_show,
                       "draw a court's friction map or a mesh's elevation map (Z in units of R)",
                       ShowConfig.__doc__ or ""),
    "info": Subcommand(InfoConfig, run_info,
                       "counts, bounds, degenerate faces and grid occupancy of a mesh; an elevation raster's "
                       "extent, CRS and relief (--json)",
                       InfoConfig.__doc__ or ""),
}
HELP = "terrains and friction courts: generate, show, info"
