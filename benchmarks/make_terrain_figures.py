"""Make the terrain figures of docs/terrains.md with the snakenav commands themselves.

Each step is one ``snakenav`` command, printed before it runs; the terrains and run folders
go to ``--work`` (default ``runs/terrain-figures``), the figures to ``docs/img``:

* docs/img/courts.png: ``snakenav terrain show courts``;
* docs/img/asphalt.png and docs/img/gravel_sand.png: a moderate-size generated terrain, a
  short ``snakenav simulate --terrain`` run of two snakes on it, and its elevation map with the
  snakes' centre-of-mass tracks (``snakenav terrain show FILE --track RUN``).

    python benchmarks/make_terrain_figures.py [--work DIR] [--time 12]
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

IMG = Path("docs/img")


def snakenav(*args: str) -> None:
    print("$ snakenav " + " ".join(shlex.quote(a) for a in args), flush=True)
    subprocess.run([sys.executable, "-m", "snakenav.cli", *args], check=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", default="runs/terrain-figures", help="folder for terrains and runs")
    parser.add_argument("--time", default="12", help="simulated time of each run [s]")
    args = parser.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    IMG.mkdir(parents=True, exist_ok=True)

    snakenav("terrain", "show", "courts", "--out", str(IMG / "courts.png"), "--pixels", "300")

    # name, generator options, start of the tails [m], output figure
    cases = [
        ("asphalt", ["--seed", "0", "--size", "3.2"], ["-1.2", "-0.3"], "asphalt.png"),
        ("gravel-sand", ["--seed", "0", "--size", "4"], ["-1.8", "0.1"], "gravel_sand.png"),
    ]
    for name, gen, tail, png in cases:
        obj = work / f"{name}.obj"
        run = work / f"{name}-run"
        snakenav("terrain", "generate", name, *gen, "--out", str(obj), "--overwrite")
        snakenav("terrain", "info", str(obj))
        snakenav("simulate", "--terrain", str(obj), "--tail", *tail, "--lift", "0", "1",
                 "--phase", "0.25", "--time", args.time, "--out", str(run), "--overwrite",
                 "--no-progress")
        snakenav("terrain", "show", str(obj), "--track", str(run), "--out", str(IMG / png))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
