"""1 000 s of slithering and of sidewinding in the float32 engine: no snake flagged, the frames
orthonormal (to 1e-5), and the forward speed beside a float64 run of the first periods.

    NUMBA_NUM_THREADS=1 python benchmarks/precision_long_run.py [--seconds 1000] [--snakes 4] [--json OUT]

Slithering: the lateral wave alone on anisotropic ground; sidewinding: full lift at Phi = 0.35 on
isotropic ground (the demo's gaits).  The snakes start at rotated headings.  Every 100 s it prints
the most flagged snakes, the largest |Q Q^T - I| over all elements, and the mean centre-of-mass
speed of the last 100 s.  Its numbers are in docs/engine.md ("Precision").
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

GAITS = {"slithering": ("anisotropic", 0.0, 0.0), "sidewinding": ("isotropic", 1.0, 0.35)}


def orthonormality_error(Q: np.ndarray) -> float:
    n, B = Q.shape[1], Q.shape[2]
    R = Q.reshape(3, 3, n, B)
    return float(np.abs(np.einsum("abnk,cbnk->acnk", R, R) - np.eye(3)[:, :, None, None]).max())


def run(gait: str, seconds: int, snakes: int, precision: str, report_every: int = 100) -> dict:
    friction, lift, phase = GAITS[gait]
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform(friction)), precision=precision)
    st = init_state(model, snakes, heading=np.linspace(0.0, 2.0 * np.pi, snakes, endpoint=False))
    control = Control(np.full(snakes, lift), np.full(snakes, phase))
    rows, worst, com_prev, t0 = [], 0.0, None, time.perf_counter()
    for k in range(seconds):  # one period (1 s) per call
        st, out = advance(model, st, control)
        worst = max(worst, orthonormality_error(st.Q))
        if (k + 1) % report_every == 0 or k + 1 == seconds:
            com = out.com[:2]
            speed = None if com_prev is None else float(np.linalg.norm(com - com_prev, axis=0).mean() / report_every)
            com_prev = com
            rows.append({"t": k + 1, "flagged": int(np.count_nonzero(~out.finite)), "orthonormality": worst,
                         "speed_m_per_s": speed, "wall_s": time.perf_counter() - t0})
            print(f"{gait:11s} {precision} t = {k + 1:5d} s  flagged {rows[-1]['flagged']}  |QQ^T - I| max "
                  f"{worst:.2e}  speed {speed if speed is None else f'{speed:.4f}'} m/s", flush=True)
    return {"gait": gait, "precision": precision, "snakes": snakes, "seconds": seconds, "rows": rows,
            "flagged": rows[-1]["flagged"], "orthonormality": worst,
            "fail_reasons": sorted(set(r for r in out.fail_reason if r))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=int, default=1000)
    p.add_argument("--snakes", type=int, default=4)
    p.add_argument("--json", help="write the results here")
    a = p.parse_args()
    results = [run(g, a.seconds, a.snakes, "float32") for g in GAITS]
    # float64 beside it, for the speed of the first 100 s
    results += [run(g, min(a.seconds, 200), a.snakes, "float64") for g in GAITS]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
