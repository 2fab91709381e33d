"""Cost of each operator sweep of the CPU driver, one block of W snakes on one thread (not a
test; results in docs/bench-engine.md, "SIMD across snakes").

Each sweep runs ``--steps`` times in a compiled loop on realistic block arrays
(:func:`snakenav.bench.sweep_block`); the figure is nanoseconds per element (or node) and step,
the median of ``--repeat`` runs.  ``--scalar`` also times the same sources compiled as ordinary
numba code (no noalias promise, so LLVM keeps whatever loops it cannot prove alias-free scalar),
so that the SIMD gain of each sweep is measured in one run.  The total counts the drift twice
(the driver calls it twice per step).

    NUMBA_NUM_THREADS=1 python benchmarks/sweep_costs.py [--lanes 32] [--steps 2000] [--scalar]
"""

from __future__ import annotations

import argparse
import time

from numba import njit

from snakenav.bench import SWEEPS, cpu_model, scalar_sweep, sweep_block, sweep_call
from snakenav.rod import engine as E


@njit
def _repeat(k, fn, *args):
    """``fn(*args)`` k times in compiled code (the driver calls the sweeps from compiled code,
    so Python's call overhead, the unboxing of 20 arrays, is left out)."""
    for _ in range(k):
        fn(*args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lanes", type=int, default=32, help="snakes in the block (W)")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scalar", action="store_true", help="also time the sweeps' plain numba builds")
    args = parser.parse_args()
    W = args.lanes
    M, G, n, A = sweep_block(W)
    builds = {"simd": {name: getattr(E, name) for name in SWEEPS}}
    if args.scalar:
        builds["scalar"] = {name: scalar_sweep(name) for name in SWEEPS}
    print(f"{cpu_model()}, one thread, W = {W} snakes, n = {n} elements; ns per element-step")
    totals = {}
    for kind, fns in builds.items():
        totals[kind] = 0.0
        for name in SWEEPS:
            call = sweep_call(name, M, G, n, W)
            B = {k: v.copy() for k, v in A.items()}
            def repeat(k, fn=fns[name]):
                return lambda *a: _repeat(k, fn, *a)
            call(repeat(1), B)  # compiles the sweep and its timing loop
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                call(repeat(args.steps), B)
                times.append((time.perf_counter() - t) / args.steps)
            ns = sorted(times)[len(times) // 2] / (n * W) * 1e9
            totals[kind] += ns * (2 if name == "_drift" else 1)
            print(f"  {kind:6s} {name:22s} {ns:7.2f}")
        print(f"  {kind:6s} {'total':22s} {totals[kind]:7.2f}  ({1e9 / totals[kind] / n:.3g} rod-steps/s per thread)")


if __name__ == "__main__":
    main()
