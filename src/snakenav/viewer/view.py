"""``snakenav view``: one self-contained HTML file showing a run in 3D, in any browser.

    snakenav view runs/steer                      # writes runs/steer/view.html
    snakenav view runs/reach-aniso --out reach.html

The page shows the ground (the friction map's materials, or the mesh terrain shaded by
elevation and coloured by material), the snakes' bodies as tubes of their radius animated over
time (play, pause, scrub, speed), the head tracks, the targets and success circles of a
reachability test, the time and each snake's status, a selector of the snakes shown, and a
camera that orbits (drag), pans (right drag), zooms (wheel) and can follow the snakes.  It works
for the run folders of ``simulate``, ``reach`` and ``sweep``; the runs record whole bodies with
``--record-bodies HZ`` (docs/viewer.md).  three.js is inlined into the file: nothing is fetched
when it opens (install it once with ``make viewer-deps``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..config import output_options
from ..run_folders import check_budget, check_out_path
from ..validation import opt
from .html import find_three, write_view
from .scene import load_scene

ViewOutput = output_options("ViewOutput", "HTML file to write (default: RUN_FOLDER/view.html)", metavar="FILE")


@dataclass(frozen=True)
class ViewConfig(ViewOutput):
    """One ``snakenav view`` call."""

    run_folder: str = field(default="", metadata=opt("run folder of simulate, reach or sweep", positional=True,
                                                      metavar="RUN_FOLDER"))
    three: str | None = field(default=None, metadata=opt(
        "three.js package folder (default: $SNAKENAV_THREE, .viewer-deps/ of the checkout, ~/.cache/snakenav)",
        metavar="DIR"))
    pixels: int = field(default=256, metadata=opt("ground raster size along its longer side", metavar="N"))
    view: str = field(default="3d", metadata=opt("initial camera", choices=("3d", "top")))

    def __post_init__(self) -> None:
        if not isinstance(self.run_folder, str) or not self.run_folder:
            raise ValueError(f"run_folder must be a folder name, got {self.run_folder!r}")
        if isinstance(self.pixels, bool) or not isinstance(self.pixels, int) or not 8 <= self.pixels <= 2048:
            raise ValueError(f"pixels must be an int in [8, 2048], got {self.pixels!r}")
        if self.view not in ("3d", "top"):
            raise ValueError(f"view must be '3d' or 'top', got {self.view!r}")


def run_view(config: ViewConfig) -> Path:
    find_three(config.three)  # before any work: a missing three.js is one clear line
    check_budget(f"view with a {config.pixels} px ground raster", memory_bytes=200.0 * float(config.pixels) ** 2)
    scene = load_scene(config.run_folder, pixels=config.pixels)
    out = check_out_path(config.out) if config.out is not None else Path(config.run_folder) / "view.html"
    write_view(scene, out, config.three, config.view)
    size = out.stat().st_size / 1e6
    print(f"snakenav view: {scene.n_snakes} snake(s), {scene.x.shape[0]} frames "
          f"({scene.time[-1]:g} s); wrote {out} ({size:.2f} MB)")
    if scene.note:
        print(f"snakenav view: {scene.note}", file=sys.stderr)
    return out


__all__ = ["ViewConfig", "run_view"]
