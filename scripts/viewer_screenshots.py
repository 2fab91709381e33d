"""The README's viewer pictures and the page budget, made by the browser test's code path.

    python scripts/viewer_screenshots.py --out docs/img

runs two small simulations into a temporary folder (or ``--runs DIR``), writes their
``view.html`` with ``snakenav view`` and opens each in headless Chromium through
:func:`snakenav.viewer.browser.inspect_view` (the helper ``tests/viewer/test_viewer_browser.py``
checks pages with), scrubbed to the last frame:

* ``viewer-court-I.png``: 3 snakes (A = 1, Phi = 0.2, 0.45, 0.7), 20 s at 20 frames/s, on
  court I, starting near the edge of its anisotropic disc.  This is also the budget run of
  issue 16: it prints the page's size and its load time (best of 3);
* ``viewer-terrain.png``: 2 snakes, 10 s, on a generated gravel-sand terrain (seed 3).

The bodies are drawn at twice their radius (the page's radius menu) so that they show at this
size.  It fails (exit 1) if the page logs an error or draws fewer snakes than the run has.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path


def make_runs(root: Path) -> dict[str, Path]:
    from snakenav.cli import main  # noqa: PLC0415

    court = root / "court-I"
    main(["simulate", "--court", "court-I", "--tail", "1.5", "-0.6", "--lift", "1", "--phase", "0.2", "0.45", "0.7",
          "--time", "20", "--record-bodies", "20", "--no-progress", "--out", str(court), "--overwrite"])
    terrain = root / "gravel-sand.obj"
    main(["terrain", "generate", "gravel-sand", "--seed", "3", "--size", "3", "--out", str(terrain), "--overwrite"])
    mesh = root / "terrain"
    main(["simulate", "--terrain", str(terrain), "--tail", "-0.5", "-0.2", "--lift", "1", "--phase", "0.2", "0.7",
          "--time", "10", "--record-bodies", "10", "--no-progress", "--out", str(mesh), "--overwrite"])
    for folder in (court, mesh):
        main(["view", str(folder)])
    return {"viewer-court-I.png": court, "viewer-terrain.png": mesh}


def main(argv=None) -> int:
    from snakenav.viewer.browser import HeadlessChromium, inspect_view  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog="python scripts/viewer_screenshots.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/img", help="folder of the PNGs (default: docs/img)")
    ap.add_argument("--runs", default=None, help="folder of the runs (default: a temporary one)")
    ap.add_argument("--width", type=int, default=1200)
    ap.add_argument("--height", type=int, default=720)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="snakenav-shots-") as tmp:
        root = Path(args.runs) if args.runs else Path(tmp)
        runs = make_runs(root)
        report = {}
        with HeadlessChromium(width=args.width, height=args.height) as browser:
            for name, folder in runs.items():
                page = folder / "view.html"
                r = inspect_view(browser, page, radius="2", screenshot=out / name)
                if r["errors"] or r["drawn"] != r["n_snakes"]:
                    print(f"{page}: errors {r['errors']}, drew {r['drawn']} of {r['n_snakes']} snakes", file=sys.stderr)
                    return 1
                loads = [r["load_s"]] + [browser.open(page) for _ in range(2)]
                report[name] = {"run": folder.name, "snakes": r["n_snakes"], "frames": r["frames"],
                                "page_MB": round(page.stat().st_size / 1e6, 3),
                                "load_s_best_of_3": round(min(loads), 3), "load_s": [round(v, 3) for v in loads],
                                "png": name}  # names, not paths: the report lies beside the PNGs
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
