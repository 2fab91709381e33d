"""Stability of the two adaptation inputs under the shipped policies' own gaits (docs/parameters.md).

    python scripts/adaptation_stability.py head-raise --pattern random                 # the defaults
    python scripts/adaptation_stability.py head-raise --segment 0.2 --gain 1.5 --vertical-min 1
    python scripts/adaptation_stability.py lift --zeta 9 --pattern on
    python scripts/adaptation_stability.py head-raise --terrain asphalt.obj --pattern random

B snakes (default 8) start at the origin with targets on a circle of 2.5 L and are driven by the
shipped anisotropic (head raising) or isotropic (lift amplification) policy for 20 periods; from
the fourth period on the input is switched ``on`` in every period, ``alt``-ernately on and off,
or on at ``random`` in 30 % of the periods.  Prints the snakes flagged by the engine's blow-up
guards and how high the head (or the body) was at the end of each period.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", choices=("head-raise", "lift"))
    ap.add_argument("--pattern", choices=("on", "alt", "random"), default="random")
    ap.add_argument("--terrain", default=None, help="mesh terrain (default: the flat plane)")
    ap.add_argument("--snakes", type=int, default=8)
    ap.add_argument("--periods", type=int, default=20)
    ap.add_argument("--segment", type=float, default=None)
    ap.add_argument("--gain", type=float, default=None)
    ap.add_argument("--lateral-min", type=float, default=None)
    ap.add_argument("--vertical-min", type=float, default=None)
    ap.add_argument("--max-pitch", type=float, default=None)
    ap.add_argument("--zeta", type=float, default=9.0, help="lift gain when on (lift)")
    args = ap.parse_args()

    from snakenav.config import HeadRaiseSpec
    from snakenav.rl.evaluation import sensed_of
    from snakenav.rl.navigation import NavigationCore
    from snakenav.rl.policies import load_controller, policy_snake, policy_task
    from snakenav.rod.model import build_model

    policy = "anisotropic" if args.input == "head-raise" else "isotropic"
    ctrl = load_controller(policy)
    task = replace(policy_task(ctrl.meta), terrain=args.terrain, time_limit=float(args.periods), target_half_width=3.0)
    n = args.snakes
    core = NavigationCore(n, task, policy_snake(ctrl.meta), lanes=1)
    opts = {k: getattr(args, k) for k in ("segment", "gain", "lateral_min", "vertical_min", "max_pitch")
            if getattr(args, k) is not None}
    spec = HeadRaiseSpec(**opts)
    core.model = build_model(core.snake, core.model.ground, sensing=core.sensing, head_raise=spec)
    core.seed(np.arange(n))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    obs = core.reset(targets=2.5 * core.L * np.stack([np.cos(ang), np.sin(ang)]))
    ctrl.start(n)
    rng = np.random.default_rng(0)
    R = core.snake.radius
    heights = []
    for k in range(args.periods):
        d = ctrl.decide(sensed_of(core, obs))
        on = {"on": np.ones(n, bool), "alt": np.full(n, k % 2 == 1), "random": rng.random(n) < 0.3}[args.pattern]
        on &= k >= 3
        kw = {"head_raise": on.astype(float)} if args.input == "head-raise" else \
            {"lift_gain": np.where(on, args.zeta, 1.0)}
        obs, _, _, _, _ = core.step(d.actions, regime=d.regime, **kw)
        if k >= 4:
            z = core.state.x[2, -1] if args.input == "head-raise" else core.state.x[2].mean(axis=0)
            heights.append(np.where(core.state.alive.astype(bool), z, np.nan))
    h = np.array(heights) / R
    flagged = int((~core.state.alive.astype(bool)).sum())
    what = "head" if args.input == "head-raise" else "mean body"
    print(f"{args.input} {spec if args.input == 'head-raise' else f'zeta={args.zeta:g}'} pattern={args.pattern} "
          f"terrain={args.terrain or 'plane'}: {flagged} of {n} snakes flagged in {args.periods} periods; "
          f"{what} height at period ends: mean {np.nanmean(h):.2f} R, above 2 R in "
          f"{100 * np.nanmean(h > 2):.0f} % of the periods")


if __name__ == "__main__":
    main()
