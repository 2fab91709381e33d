"""The float32 engine's gait statistics against float64's ensemble spread (the convergence
study's metrics and method, docs/convergence.md): forward speed (anisotropic, no lift) and the
turning rates at Phi = 0.2 and 0.7 (anisotropic, A = 1), each over the last 10 s of 15 s, from
rotated starts (headings 0, 0.01, ...: physically identical runs that differ by round-off).

    NUMBA_NUM_THREADS=1 python benchmarks/precision_statistics.py [--headings 16] [--json OUT]

Prints per metric the mean and standard deviation of each precision's ensemble and the
difference of the means in float64 standard deviations and standard errors.  Its numbers are in
docs/engine.md ("Precision").
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

L = 0.8
SECONDS, LAST = 15, 10


def metrics(precision: str, headings: int) -> dict[str, np.ndarray]:
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")), precision=precision)
    h0 = 0.01 * np.arange(headings)
    # three gaits in one batch: no lift, lift at Phi = 0.2, lift at Phi = 0.7
    heading = np.concatenate([h0, h0, h0])
    B = heading.size
    lift = np.repeat([0.0, 1.0, 1.0], headings)
    phase = np.repeat([0.0, 0.2, 0.7], headings)
    st = init_state(model, B, heading=heading)
    coms, heads = [], []
    for _ in range(SECONDS):
        st, out = advance(model, st, Control(lift, phase))
        coms.append(out.com[:2].copy())
        heads.append(out.heading.copy())
    assert out.finite.all(), out.fail_reason
    com, hd = np.array(coms), np.unwrap(np.array(heads), axis=0)
    k0 = SECONDS - LAST - 1
    d = com[-1] - com[k0]
    fwd = (d[0] * np.cos(heading) + d[1] * np.sin(heading)) / LAST / L  # along the initial heading, L/s
    turn = (hd[-1] - hd[k0]) / LAST
    s = slice(0, headings)
    return {"fwd [L/s]": fwd[s], "turn Phi=0.2 [rad/s]": turn[headings:2 * headings],
            "turn Phi=0.7 [rad/s]": turn[2 * headings:]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--headings", type=int, default=16)
    p.add_argument("--json", help="write the results here")
    a = p.parse_args()
    m64, m32 = metrics("float64", a.headings), metrics("float32", a.headings)
    out = {}
    print(f"{'metric':22s} {'float64 mean':>13s} {'sd':>9s} {'float32 mean':>13s} {'sd':>9s} {'diff/sd64':>9s} "
          f"{'diff/se':>8s}")
    for k in m64:
        a64, a32 = m64[k], m32[k]
        diff = a32.mean() - a64.mean()
        sd = a64.std(ddof=1)
        se = np.sqrt(a64.var(ddof=1) / a64.size + a32.var(ddof=1) / a32.size)
        out[k] = {"float64": [float(a64.mean()), float(sd)], "float32": [float(a32.mean()), float(a32.std(ddof=1))],
                  "diff_over_sd64": float(diff / sd), "diff_over_se": float(diff / se)}
        print(f"{k:22s} {a64.mean():13.5f} {sd:9.5f} {a32.mean():13.5f} {a32.std(ddof=1):9.5f} {diff / sd:9.2f} "
              f"{diff / se:8.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
