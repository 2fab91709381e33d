"""Engine throughput against batch size, with PyElastica 1.0.0 as the baseline (not a test).

Runs :func:`snakenav.bench.run_bench` for B = 1, 8, 64, 256, 1024 snakes at 50 elements and
dt = 1e-4 s, and at the default resolution (``snakenav.config.DEFAULT_N_ELEM``,
``DEFAULT_DT``), each in its own process so that ``compile_s`` is the honest first-call
time of a fresh process (a numba cache load once the kernel is cached, a compilation when
it is not).  PyElastica runs one snake of the same parameters in the same process.
Prints a markdown table; ``--json FILE`` also writes the raw results.

    python benchmarks/engine_scaling.py [--sim-time 1.0] [--batches 1 8 64 256 1024]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from snakenav.config import DEFAULT_DT, DEFAULT_N_ELEM


def bench_in_subprocess(snakes: int, n_elem: int, dt: float, sim_time: float, compare: bool) -> dict:
    cmd = [sys.executable, "-m", "snakenav.cli", "bench", "--snakes", str(snakes), "--n-elem", str(n_elem),
           "--dt", repr(dt), "--sim-time", repr(sim_time), "--json"]
    if compare:
        cmd += ["--compare", "pyelastica"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim-time", type=float, default=1.0, help="simulated time per run [s]")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64, 256, 1024])
    parser.add_argument("--no-compare", action="store_true", help="skip PyElastica")
    parser.add_argument("--json", metavar="FILE", help="also write the raw results here")
    args = parser.parse_args(argv)

    settings = [(50, 1e-4)]
    if (DEFAULT_N_ELEM, DEFAULT_DT) != (50, 1e-4):
        settings.append((DEFAULT_N_ELEM, DEFAULT_DT))
    results = []
    for n_elem, dt in settings:
        for b in args.batches:
            r = bench_in_subprocess(b, n_elem, dt, args.sim_time, compare=not args.no_compare)
            results.append(r)
            print(f"done: B = {b}, n = {n_elem}, dt = {dt:g}: {r['rod_steps_per_s']:.3g} rod-steps/s",
                  file=sys.stderr)

    print(f"\nMachine: {results[0]['device']}; simulated time {args.sim_time:g} s per run "
          f"(PyElastica: {results[0].get('pyelastica_sim_time', float('nan')):g} s, one snake)\n")
    print("| n_elem | dt [s] | B | rod-steps/s | env-steps/s | us per batched step | first call [s] "
          "| PyElastica rod-steps/s | ratio |")
    print("|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in results:
        pe = r.get("pyelastica_rod_steps_per_s")
        print(f"| {r['n_elem']} | {r['dt']:g} | {r['snakes']} | {r['rod_steps_per_s']:.3g} "
              f"| {r['env_steps_per_s']:.3g} | {r['us_per_step']:.1f} "
              f"| {r['compile_s']:.2f} ({r['compile_kind']}) "
              f"| {pe:.3g} | {r['ratio']:.1f} |" if pe else
              f"| {r['n_elem']} | {r['dt']:g} | {r['snakes']} | {r['rod_steps_per_s']:.3g} "
              f"| {r['env_steps_per_s']:.3g} | {r['us_per_step']:.1f} "
              f"| {r['compile_s']:.2f} ({r['compile_kind']}) | - | - |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
