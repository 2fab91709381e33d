"""A controller on the real Mars scan (issue 13, item 5): several starts, 20 s each.

Loads a patch of the Spirit Navcam mesh in ``../shared/terrains`` (6 m x 6 m crop near the rover,
moved to the origin) either as read (``--surface raw``) or as its upper layer resampled with the
holes filled (``--surface top``, :mod:`snakenav.ground.scan`), picks ``--starts`` seeded random
start poses on observed ground and one target per start 2 L away, and runs ``--policy`` (default
``combined``: the shipped policies, the policy switch, head raising and lift amplification; any
name or file ``snakenav reach --policy`` takes, e.g. ``anisotropic`` or ``navigator``) for
``--time`` seconds.  Writes ``mars.json`` (one row per start and a summary) into ``--out``
and prints the summary: starts refused before the first step (a body that cannot lie straight
across a rock edge: a clear error, no run), run, flagged (a numerical failure of the engine),
unflagged (ran the whole time, reached the target or walked off the crop: ``left_terrain``), and
the unflagged share of the starts run and of all drawn.

A start pose is drawn uniformly (tail position, heading) and kept when the whole body lies on
observed scan (no hole under any node), at least 0.6 L from the patch's edge (an episode ends,
as ``left_terrain``, when the centre of mass comes within 0.5 L of it), and its target lies
inside the same margin.  The same poses are drawn for every ``--surface``.

    python scripts/mars_scan.py --surface top --starts 24 --out runs/mars-top
    python scripts/mars_scan.py --surface top --starts 25 --policy navigator --out runs/mars-navigator
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

MARS = Path(__file__).resolve().parents[1].parent / "shared" / "terrains" / "mars-spirit-navcam.obj"
PATCH = dict(up_axis="y", translate=(22.0, -42.5, 0.0), crop=(-3.0, 3.0, -3.0, 3.0))


def draw_starts(n: int, seed: int, L: float, margin: float = 0.6):
    """``n`` start poses (tail (2, n) [m], heading (n,) [rad]) and targets (2, n) [m] on the raw patch."""
    from snakenav.ground.grid import build_grid
    from snakenav.ground.mesh import load_mesh
    from snakenav.ground.terrain import surface_heights

    raw = load_mesh(MARS, **PATCH)
    grid = build_grid(raw)
    lo, hi = raw.bounds
    rng = np.random.default_rng(seed)
    tails, heads, targets = [], [], []
    s = np.linspace(0.0, L, 51)
    m = margin * L
    tries = 0
    while len(tails) < n:
        tries += 1
        if tries > 100_000:
            raise RuntimeError("could not draw enough start poses on observed ground")
        t0 = np.array([rng.uniform(lo[0] + m, hi[0] - m), rng.uniform(lo[1] + m, hi[1] - m)])
        h0 = rng.uniform(-math.pi, math.pi)
        a = rng.uniform(-math.pi, math.pi)
        pts = t0[:, None] + s * np.array([math.cos(h0), math.sin(h0)])[:, None]
        com = pts.mean(axis=1)
        tgt = com + 2.0 * L * np.array([math.cos(a), math.sin(a)])
        inside = lambda p: lo[0] + m <= p[0] <= hi[0] - m and lo[1] + m <= p[1] <= hi[1] - m  # noqa: E731
        if not (inside(pts[:, -1]) and inside(tgt)):
            continue
        if not np.isfinite(surface_heights(grid, pts[0], pts[1])).all():
            continue
        tails.append(t0)
        heads.append(h0)
        targets.append(tgt)
    return np.array(tails).T, np.array(heads), np.array(targets).T


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--surface", choices=("raw", "top"), default="top")
    ap.add_argument("--surface-resolution", type=float, default=0.01)
    ap.add_argument("--dt", type=float, default=None, help="time step [s] (default: the snake's)")
    ap.add_argument("--contact-stiffness", type=float, default=None, help="[N/m] (default: the snake's)")
    ap.add_argument("--starts", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=20.0)
    ap.add_argument("--policy", default="combined",
                    help="the controller: combined (default) or a policy name or file, as snakenav reach --policy")
    ap.add_argument("--out", default="runs/mars")
    args = ap.parse_args(argv)
    if not MARS.is_file():
        print(f"mars_scan: the Mars scan is not at {MARS}", file=sys.stderr)
        return 2
    from snakenav.ground.loading import MeshLoad
    from snakenav.rl.evaluation import run_targets
    from snakenav.rl.policies import load_controller, policy_task
    from snakenav.rl.task import terrain_options

    ctrl = load_controller(args.policy, seed=args.seed)
    base = policy_task(ctrl.meta)
    from snakenav.config import SnakeSpec

    snake = SnakeSpec()  # the shipped policies' snake
    if args.dt is not None:
        snake = replace(snake, dt=args.dt)
    if args.contact_stiffness is not None:
        snake = replace(snake, contact_stiffness=args.contact_stiffness)
    L = snake.length
    tails, heads, targets = draw_starts(args.starts, args.seed, L)
    load = MeshLoad(surface=args.surface, surface_resolution=args.surface_resolution,
                    **PATCH)
    rows = []
    t_all = time.time()
    for k in range(args.starts):
        task = replace(base, friction="anisotropic", remap=base.remap_regime, time_limit=args.time,
                       tail=tuple(tails[:, k]), heading=float(heads[k]), target_half_width=5.0,
                       **terrain_options(str(MARS), load))
        try:
            r = run_targets(ctrl, task, targets[:, k:k + 1], snake=snake, seeds=np.array([k]))
        except ValueError as exc:  # a start the engine refuses (said, counted)
            rows.append({"start": k, "tail": tails[:, k].tolist(), "heading": float(heads[k]), "refused": str(exc)})
            print(f"start {k}: refused: {exc}", flush=True)
            continue
        from snakenav.rod.engine import FAIL_NAMES

        code = int(r["fail_code"][0])
        row = {"start": k, "tail": tails[:, k].round(4).tolist(), "heading": round(float(heads[k]), 4),
               "target": targets[:, k].round(4).tolist(), "time": float(r["time"][0]),
               "success": bool(r["success"][0]), "failed": bool(r["failed"][0]),
               "fail_reason": FAIL_NAMES.get(code, "") if r["failed"][0] else "",
               "left_terrain": bool(r["left_terrain"][0]), "min_distance_L": float(r["min_distance"][0]),
               "periods_head_raise": float(np.nansum(r["head_raise"][0] > 0)),
               "periods_lift": float(np.nansum(r["lift_gain"][0] > 1.0))}
        rows.append(row)
        print(f"start {k}: {'FLAGGED ' + row['fail_reason'] if row['failed'] else 'ok'} t={row['time']:.1f} s "
              f"reached={row['success']} left={row['left_terrain']} min {row['min_distance_L']:.2f} L", flush=True)
    ran = [r for r in rows if "refused" not in r]
    summary = {"policy": args.policy, "dt": snake.dt, "contact_stiffness": snake.contact_stiffness, "surface": args.surface, "surface_resolution": args.surface_resolution,
               "starts": args.starts, "time_limit": args.time,
               "n_refused": len(rows) - len(ran), "n_run": len(ran), "n_flagged": sum(r["failed"] for r in ran),
               "n_unflagged": sum(not r["failed"] for r in ran), "n_reached": sum(r["success"] for r in ran),
               "n_left_terrain": sum(r["left_terrain"] for r in ran),
               # of the starts the engine accepted (a refused start is a clear error before any step)
               "unflagged_of_run": sum(not r["failed"] for r in ran) / max(len(ran), 1),
               # of all drawn starts, refused ones counted as not run
               "unflagged_of_drawn": sum(not r["failed"] for r in ran) / max(len(rows), 1),
               "wall_s": round(time.time() - t_all, 1)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mars.json").write_text(json.dumps({"summary": summary, "starts": rows}, indent=1))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
