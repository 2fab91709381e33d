"""Turning rate and speed of fixed policy actions with the head raised and without (docs/adaptations.md).

    python scripts/head_raise_turning.py                                  # the plane, HeadRaiseSpec defaults
    python scripts/head_raise_turning.py --terrain asphalt.obj
    python scripts/head_raise_turning.py --terrain asphalt.obj --lateral-min 1 --vertical-min 1

One snake per (action, h) pair starts at ``--tail`` along ``--heading`` (default: the origin, +x) and holds the action (a0, a1) of the
shipped anisotropic policy's action space (a0: the lift, a1: the remapped phase) for ``--periods``
periods, with the head-raising input h = 0 or 1 from the fourth period on.  Prints, per pair, the
mean heading change per period (rad; + is a left turn) and the centre of mass's path length per
period (m) from period 6 on: what raising the head does to the gait the policy learnt to steer
with.  Snakes flagged by the engine's guards are marked with ``!``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

A0 = (1.0, 0.0)
A1 = (-1.0, -0.6, -0.2, 0.2, 0.6, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--terrain", default=None, help="mesh terrain (default: the flat plane)")
    ap.add_argument("--periods", type=int, default=20)
    ap.add_argument("--tail", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                    help="start position of the tail [m] (default: the origin)")
    ap.add_argument("--heading", type=float, default=0.0, help="start heading [rad] from +x (default 0)")
    ap.add_argument("--segment", type=float, default=None)
    ap.add_argument("--gain", type=float, default=None)
    ap.add_argument("--lateral-min", type=float, default=None)
    ap.add_argument("--vertical-min", type=float, default=None)
    ap.add_argument("--max-pitch", type=float, default=None)
    args = ap.parse_args()
    if args.periods < 8:
        raise SystemExit(f"--periods must be >= 8 (the rates are measured from period 6), got {args.periods}")

    from snakenav.config import HeadRaiseSpec
    from snakenav.rl.navigation import NavigationCore
    from snakenav.rl.policies import load_controller, policy_snake, policy_task
    from snakenav.rod.model import build_model
    from snakenav.rod.state import heading_of

    opts = {k: getattr(args, k) for k in ("segment", "gain", "lateral_min", "vertical_min", "max_pitch")
            if getattr(args, k) is not None}
    spec = HeadRaiseSpec(**opts)
    ctrl = load_controller("anisotropic")
    task = replace(policy_task(ctrl.meta), terrain=args.terrain, time_limit=float(args.periods), target_half_width=3.0,
                   tail=tuple(args.tail), heading=float(args.heading))
    pairs = [(a0, a1, h) for h in (0.0, 1.0) for a0 in A0 for a1 in A1]
    n = len(pairs)
    core = NavigationCore(n, task, policy_snake(ctrl.meta), lanes=1)
    core.model = build_model(core.snake, core.model.ground, sensing=core.sensing, head_raise=spec)
    core.seed(np.arange(n))
    ahead = np.array([[args.tail[0] + 2.0 * np.cos(args.heading)], [args.tail[1] + 2.0 * np.sin(args.heading)]])
    lim = 0.95 * task.target_half_width * core.L  # the targets only enter the observations, not the fixed actions
    core.reset(targets=np.tile(np.clip(ahead, -lim, lim), (1, n)))
    actions = np.array([[a0, a1] for a0, a1, _ in pairs])
    h = np.array([p[2] for p in pairs])
    heading, com = [], []
    left = np.zeros(n, dtype=bool)  # the centre of mass came within the task's edge margin of a mesh's edge
    for k in range(args.periods):
        core.step(actions, head_raise=h if k >= 3 else np.zeros(n))
        x = core.state.x
        heading.append(heading_of(x[:, -1], x[:, 0]).copy())
        com.append(x[:2].mean(axis=1).copy())
        if core.terrain_box is not None:
            x0, x1, y0, y1 = core.terrain_box
            c = com[-1]
            left |= (c[0] < x0) | (c[0] > x1) | (c[1] < y0) | (c[1] > y1)
    heading = np.unwrap(np.array(heading), axis=0)
    com = np.array(com)
    k0, span = 6, args.periods - 1 - 6
    rate = (heading[-1] - heading[k0]) / span
    path = np.linalg.norm(np.diff(com[k0:], axis=0), axis=1).sum(axis=0) / span
    alive = core.state.alive.astype(bool)
    print(f"{spec}, terrain {args.terrain or 'plane'}, tail {tuple(args.tail)}, heading {args.heading:g}: heading change [rad/period] and centre-of-mass path "
          f"[m/period], periods {k0}-{args.periods - 1}")
    print("| h | a0 | " + " | ".join(f"a1 = {a1:+.1f}" for a1 in A1) + " |")
    print("|---|---|" + "---|" * len(A1))
    for hv in (0.0, 1.0):
        for a0 in A0:
            idx = [i for i, p in enumerate(pairs) if p[0] == a0 and p[2] == hv]
            cells = [f"{rate[i]:+.3f} / {path[i]:.3f}{'' if alive[i] else ' !'}{' e' if left[i] else ''}" for i in idx]
            print(f"| {hv:g} | {a0:+.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
