"""What H1 reads on rough ground, with each lateral sensing (`--lateral-sensing total|friction`).

    python benchmarks/h1_on_terrain.py --grid 5 --out runs/h1-terrain.json

Runs a policy (default: the shipped anisotropic one, mean actions) on the paper's reach protocol
(tail at the origin, an N x N grid over +-3 L, 60 s) on the anisotropic plane and on generated
asphalt (seed 1, the paper's experiments' terrain, from the terrain cache), once with each
lateral sensing, and reports per run the median, quartiles and 10th percentile of H1 over the
periods after the 8-period warm-up, the share of periods below the calibration's H_r (the
head-raising trigger) and the reach success.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from snakenav.calibration import load_calibration
from snakenav.control import SWITCH_WARMUP
from snakenav.ground.terrain_cache import cache_path
from snakenav.rl.evaluation import evaluate
from snakenav.rl.policies import load_controller, policy_task


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="anisotropic")
    ap.add_argument("--grid", type=int, default=5)
    ap.add_argument("--time", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1, help="the asphalt's seed (0-99: held out of training)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    ctl = load_controller(args.policy, actions="mean")
    base = replace(policy_task(ctl.meta), friction="anisotropic", remap="anisotropic", tail=(0.0, 0.0), heading=0.0,
                   targets=None, target_half_width=3.0, time_limit=args.time)
    H_r = float(load_calibration().H_r)
    asphalt = str(cache_path("asphalt", args.seed))
    rows = []
    for ground, terrain in (("plane", None), (f"asphalt seed {args.seed}", asphalt)):
        for sensing in ("total", "friction"):
            task = replace(base, terrain=terrain, lateral_sensing=sensing)
            res = evaluate(ctl, task, args.grid)
            h1 = res.arrays["H1"][:, SWITCH_WARMUP:]
            h1 = h1[np.isfinite(h1)]
            q10, q25, q50, q75 = np.percentile(h1, [10, 25, 50, 75])
            rows.append({"ground": ground, "lateral_sensing": sensing, "success_rate": res.success_rate,
                         "n_targets": int(res.summary["n_targets"]), "n_periods": int(h1.size),
                         "H1_median_N": float(q50), "H1_q25_N": float(q25), "H1_q75_N": float(q75),
                         "H1_q10_N": float(q10), "share_below_H_r": float(np.mean(h1 < H_r)), "H_r_N": H_r})
            r = rows[-1]
            print(f"{ground:18s} {sensing:8s} success {100 * r['success_rate']:5.1f} %  H1 median {q50:.3f} N "
                  f"(IQR {q25:.3f}-{q75:.3f}, p10 {q10:.3f})  below H_r {100 * r['share_below_H_r']:.1f} %",
                  file=sys.stderr)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"policy": args.policy, "grid": args.grid, "time_s": args.time,
                                        "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
