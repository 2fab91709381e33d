"""Measure the FPF weight-step schedule for switching (docs/sensing.md, "Sensing fit for switching").

    python scripts/fpf_schedule.py                 # records forces (~1 min), then evaluates the schedules

1. Records the noise-free mid-body lateral contact force while each shipped policy navigates
   each homogeneous ground (16 random targets, 40 periods, no resets).  The sensing is passive,
   so one recording serves every filter setting.
2. Runs the filter offline (snakenav.sensing.run_fpf, the engine's kernel) on it for each
   floor eta_min and sensor seeds 0-4, and prints for each: the best worst-case accuracy of the
   ground recognition after a warm-up and its threshold, and the step response (seconds until
   H1 is on the new ground's side of that threshold for 3 periods) on spliced signals (20 s of
   one ground, then 20 s of the other; median / 95th percentile).
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np

from snakenav.rl.evaluation import sensed_of
from snakenav.rl.navigation import NavigationCore
from snakenav.rl.policies import load_controller, policy_task
from snakenav.sensing import FPFSpec, run_fpf

PAIRS = [(p, g) for p in ("anisotropic", "isotropic") for g in ("anisotropic", "isotropic")]
PER = 100  # filter steps per period


def record(n=16, periods=40):
    out = {}
    for pol in ("anisotropic", "isotropic"):
        ctrl = load_controller(pol)
        for ground in ("anisotropic", "isotropic"):
            task = replace(policy_task(ctrl.meta), friction=ground, remap=pol, time_limit=float(periods))
            core = NavigationCore(n, task, lanes=8)
            core.seed(np.arange(n) + 1000)
            obs = core.reset()
            ctrl.start(n)
            F = []
            for _ in range(periods):
                dec = ctrl.decide(sensed_of(core, obs))
                obs, *_ = core.step(dec.actions, regime=dec.regime)
                F.append(core.last_output.sensed_forces[:, :1].copy())
            out[(pol, ground)] = np.concatenate(F)
    return out


def h_periods(hh):
    T = hh.shape[0] // PER
    return np.abs(hh[: T * PER]).reshape(T, PER, *hh.shape[1:]).mean(axis=1)[:, 0]


def evaluate(F, eta_min, warm=8, seeds=range(5)):
    spec = replace(FPFSpec(), learning_rate_min=eta_min)
    H = {pg: np.stack([h_periods(run_fpf(replace(spec, seed=s), F[pg])[0]) for s in seeds]) for pg in PAIRS}
    best = None
    for h in np.arange(0.15, 0.35, 0.005):
        acc = [(((H[pg][:, warm:] >= h) if pg[1] == "anisotropic" else (H[pg][:, warm:] < h))
                .reshape(len(seeds), -1).mean(axis=1).min()) for pg in PAIRS]
        if best is None or min(acc) > best[0]:
            best = (min(acc), h)
    lags = {}
    for a, b in (("anisotropic", "isotropic"), ("isotropic", "anisotropic")):
        ts = []
        for p in ("anisotropic", "isotropic"):
            sig = np.concatenate([F[(p, a)][:2000], F[(p, b)][2000:]])
            for s in seeds:
                h1 = h_periods(run_fpf(replace(spec, seed=s), sig)[0])[20:]
                ok = (h1 < best[1]) if b == "isotropic" else (h1 >= best[1])
                for j in range(h1.shape[1]):
                    ts.append(1 + next((k for k in range(h1.shape[0] - 2) if ok[k:k + 3, j].all()), 99))
        lags[f"{a[:5]}->{b[:5]}"] = (float(np.median(ts)), float(np.percentile(ts, 95)))
    return best, lags


if __name__ == "__main__":
    floors = [float(v) for v in sys.argv[1:]] or [0.1, 0.2, 0.3, 0.4, 0.5]
    F = record()
    for eta_min in floors:
        (acc, h), lags = evaluate(F, eta_min)
        print(f"eta_min {eta_min:.2f} /s: worst-case accuracy {acc:.3f} at H_s {h:.3f} N; step response "
              + ", ".join(f"{k} {m:.0f} s (p95 {q:.0f} s)" for k, (m, q) in lags.items()) + " (99: > 20 s)")
