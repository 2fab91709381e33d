"""Evaluate how well a policy reaches targets: the reachability test on an N x N grid.

One snake per target of an N x N grid over the policy's court (the shipped flat policies:
+-3 L), all in one batch; a target counts as reached when the head comes within 0.3 L of it
before the time limit.  ``run_reach`` writes a run folder (``summary.json``, ``targets.csv``,
the heat map and example tracks) that ``snakenav view`` can show.

    python examples/evaluate_reach.py                     # the shipped 'anisotropic' policy, 7 x 7, 40 s
    python examples/evaluate_reach.py --policy isotropic --grid 9
    python examples/evaluate_reach.py --policy example-out/train/policy.zip   # train_sb3.py's policy
    python examples/evaluate_reach.py --tiny              # 2 x 2 near targets, 10 s (SNAKENAV_EXAMPLE_TINY=1)

Writes the run folder --out (default example-out/reach) and prints the success rate.
"""

import argparse
import csv
import json
import os
from pathlib import Path

import snakenav as sn
from snakenav.rl.reach import ReachConfig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="anisotropic",
                    help="a shipped policy (anisotropic, isotropic, court-I ... court-IV), a policy .zip or 'steer'")
    ap.add_argument("--grid", type=int, default=7, help="targets per side of the grid")
    ap.add_argument("--time", type=float, default=40.0, help="time limit per target [s]")
    ap.add_argument("--targets", type=float, nargs=4, default=None, metavar=("XMIN", "XMAX", "YMIN", "YMAX"),
                    help="the square the grid covers [m] (default: the policy's whole court)")
    ap.add_argument("--out", default="example-out/reach", help="run folder to write")
    ap.add_argument("--tiny", action="store_true", default=os.environ.get("SNAKENAV_EXAMPLE_TINY") == "1",
                    help="a few seconds' run: 2 x 2 targets 1-1.5 L ahead of the head, 10 s")
    args = ap.parse_args(argv)
    grid, time, square = (2, 10.0, (1.6, 2.0, -0.4, 0.4)) if args.tiny else (args.grid, args.time, args.targets)

    config = ReachConfig(policy=args.policy, grid=grid, time=time, targets=None if square is None else tuple(square),
                         out=args.out, overwrite=True, progress=False)
    folder = Path(sn.run_reach(config))
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "targets.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        print(f"  target ({float(r['x_L']):+.2f}, {float(r['y_L']):+.2f}) L: "
              f"{'reached' if r['success'] == 'True' else 'missed '}, closest {float(r['min_distance_L']):.2f} L")
    n_ok = sum(r["success"] == "True" for r in rows)
    print(f"policy {args.policy}: {n_ok}/{len(rows)} targets reached in {time:g} s, "
          f"success rate {summary['success_rate']:.3f}; results in {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
