"""Simulate a few snakes on flat ground and plot their bodies and centre-of-mass tracks.

Each snake runs the two-wave gait with full lift (A = 1) at its own lift phase Phi, which
steers it: on anisotropic ground (mu_t / mu_f = 10) the snakes slither along arcs of different
curvature.  One ``sn.advance`` call moves the whole batch through one gait period.

    python examples/simulate_and_plot.py                       # 3 snakes, 20 s
    python examples/simulate_and_plot.py --phase 0.3 --time 40 --friction isotropic
    python examples/simulate_and_plot.py --tiny                # 2 snakes, 3 s (or SNAKENAV_EXAMPLE_TINY=1)

Writes into --out (default example-out/simulate): ``simulate.png`` (top view: the bodies every
few periods, the centre-of-mass tracks) and ``tracks.npz`` (``com`` (K, 3, B) [m], ``time`` (K,)
[s], ``bodies`` (periods, 3, n+1, B) [m], ``phase`` (B,)).
"""

import argparse
import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import snakenav as sn


def simulate(phases, periods: int, friction: str):
    """Centre-of-mass track, body at every period end, and the time of each track sample."""
    spec = sn.SnakeSpec()
    model = sn.build_model(spec, sn.Ground(friction=sn.FrictionMap.uniform(friction)))
    state = sn.init_state(model, batch=len(phases))  # straight along +x, tail at the origin
    control = sn.Control(lift=np.ones(len(phases)), phase=np.asarray(phases, dtype=float))
    com, bodies = [], []
    for _ in range(periods):
        state, out = sn.advance(model, state, control)  # one gait period T
        com.append(out.com_track)                       # (samples_per_period, 3, B)
        bodies.append(out.x)                            # (3, n+1, B) at the period's end
        if not out.finite.all():
            raise SystemExit(f"snakes {np.flatnonzero(~out.finite)} failed: {out.fail_reason}")
    com = np.concatenate(com)
    time = spec.period * np.arange(1, com.shape[0] + 1) / spec.samples_per_period
    return com, np.stack(bodies), time, spec


def plot(com, bodies, phases, spec, path: Path) -> None:
    L = spec.length
    fig = Figure(figsize=(7, 6))
    ax = fig.subplots()
    every = max(1, len(bodies) // 5)
    for b, phi in enumerate(phases):
        line, = ax.plot(com[:, 0, b] / L, com[:, 1, b] / L, lw=1.5, label=f"Phi = {phi:g}")
        for k in range(every - 1, len(bodies), every):  # the body every few periods, darker later
            alpha = 0.25 + 0.75 * (k + 1) / len(bodies)
            ax.plot(bodies[k, 0, :, b] / L, bodies[k, 1, :, b] / L, color=line.get_color(), lw=3, alpha=alpha)
        ax.plot(bodies[-1, 0, -1, b] / L, bodies[-1, 1, -1, b] / L, "o", color=line.get_color())  # the head
    ax.set_aspect("equal", adjustable="datalim")  # lengths true to scale, the axes box kept
    ax.set(xlabel="x [L]", ylabel="y [L]",
           title=f"{len(phases)} snakes, A = 1, {len(bodies) * spec.period:g} s: bodies and centre-of-mass tracks")
    ax.legend()
    fig.savefig(path, dpi=120, bbox_inches="tight")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phase", type=float, nargs="+", default=[0.2, 0.45, 0.7], help="lift phase of each snake")
    ap.add_argument("--time", type=int, default=20, help="simulated time [s] (whole periods)")
    ap.add_argument("--friction", default="anisotropic", choices=("anisotropic", "isotropic"))
    ap.add_argument("--out", default="example-out/simulate", help="output folder")
    ap.add_argument("--tiny", action="store_true", default=os.environ.get("SNAKENAV_EXAMPLE_TINY") == "1",
                    help="a few seconds' run: 2 snakes, 3 s")
    args = ap.parse_args(argv)
    phases, periods = (args.phase[:2], 3) if args.tiny else (args.phase, args.time)
    (out := Path(args.out)).mkdir(parents=True, exist_ok=True)
    com, bodies, time, spec = simulate(phases, periods, args.friction)
    plot(com, bodies, phases, spec, out / "simulate.png")
    np.savez(out / "tracks.npz", com=com, time=time, bodies=bodies, phase=np.asarray(phases))
    for b, phi in enumerate(phases):
        moved = np.linalg.norm(com[-1, :2, b] - com[0, :2, b]) / spec.length
        print(f"Phi = {phi:g}: centre of mass moved {moved:.2f} L in {time[-1]:g} s")
    print(f"wrote {out / 'simulate.png'} and {out / 'tracks.npz'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
