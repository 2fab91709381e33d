"""Write the 3D viewer of a run: a self-contained HTML page of the snakes' bodies moving over
the ground, to open in any browser (no server, nothing fetched).

The run is a ``snakenav simulate`` run folder on court I (an anisotropic disc in isotropic
ground) with whole bodies recorded (``--record-bodies``); the page is then written from the
folder with the viewer's two steps, ``load_scene`` (bodies, ground raster, statuses) and
``write_view`` (three.js inlined: install it once with ``make viewer-deps``).  The same as
``snakenav simulate ... && snakenav view FOLDER``.

    python examples/write_viewer.py                  # 3 snakes, 20 s, bodies at 10 frames/s
    python examples/write_viewer.py --tiny           # 2 snakes, 3 s (or SNAKENAV_EXAMPLE_TINY=1)

Writes the run folder --out (default example-out/viewer) with ``view.html`` inside; exit
status 2 (one line saying how to install it) when three.js is missing.
"""

import argparse
import os
import sys
from pathlib import Path

from snakenav.cli import main as snakenav
from snakenav.viewer.html import ThreeMissing, find_three, write_view
from snakenav.viewer.scene import load_scene


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--court", default="court-I", help="court (or a friction preset with --friction)")
    ap.add_argument("--phase", type=float, nargs="+", default=[0.2, 0.45, 0.7], help="lift phase of each snake")
    ap.add_argument("--time", type=int, default=20, help="simulated time [s]")
    ap.add_argument("--hz", type=int, default=10, help="body frames per second (1, 2, 4, 5, 10 or 20)")
    ap.add_argument("--three", default=None, help="three.js package folder (default: where snakenav view looks)")
    ap.add_argument("--out", default="example-out/viewer", help="run folder to write")
    ap.add_argument("--tiny", action="store_true", default=os.environ.get("SNAKENAV_EXAMPLE_TINY") == "1",
                    help="a few seconds' run: 2 snakes, 3 s")
    args = ap.parse_args(argv)
    phases, seconds = (args.phase[:2], 3) if args.tiny else (args.phase, args.time)
    try:
        find_three(args.three)  # before simulating: a missing three.js is one clear line
    except ThreeMissing as exc:
        print(f"write_viewer: {exc}", file=sys.stderr)
        return 2

    folder = Path(args.out)
    status = snakenav(["simulate", "--court", args.court, "--tail", "1.5", "-0.6", "--lift", "1",
              "--phase", *map(str, phases), "--time", str(seconds), "--record-bodies", str(args.hz),
              "--out", str(folder), "--overwrite", "--no-progress"])
    if status:  # 3: every snake was flagged by the engine's guards
        return status
    scene = load_scene(folder)  # a simulate, reach or sweep run folder
    page = write_view(scene, folder / "view.html", three=args.three, view="3d")
    print(f"{scene.n_snakes} snakes, {len(scene.time)} frames over {scene.time[-1]:g} s "
          f"({', '.join(scene.outcome)}); wrote {page} ({page.stat().st_size / 1e6:.2f} MB): open it in a browser")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
