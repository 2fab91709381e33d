"""Ray scale-out on this machine, and a model of larger clusters (docs/cluster.md; not a test).

Each measurement runs the ``snakenav`` command a user types, in its own process, so that the
numbers include what a user waits for:

* reach: ``snakenav reach --policy anisotropic`` on a G x G grid, locally (one process, numba
  over every core) and with ``--ray local`` (one single-threaded Ray worker per core, chunks of
  ``--chunk`` targets); throughput = simulated snake-seconds (the targets' ``time_s``) per wall
  second, end to end (Ray's start included) and per chunk (``summary.json``'s chunk times);
* train: ``snakenav train`` for a few PPO iterations, locally and with ``--ray local --workers
  K`` for K = 1, 2; env-steps/s from ``wall_time.jsonl`` (the learning segment: rollouts and
  PPO updates, start-up excluded).

Prints a markdown table and the cluster model; ``--json FILE`` writes the raw numbers.

    python benchmarks/ray_scaling.py [--grid 7] [--time 20] [--chunk 13]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(argv: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "snakenav", *argv], check=True, env=env, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def reach(tmp: Path, grid: int, sim_time: float, chunk: int, ray: bool) -> dict:
    out = tmp / f"reach-{'ray' if ray else 'local'}"
    argv = ["reach", "--policy", "anisotropic", "--grid", str(grid), "--time", repr(sim_time), "--no-progress",
            "--out", str(out), "--overwrite"]
    argv += ["--chunk", str(chunk), "--ray", "local"] if ray else []
    wall = _run(argv, dict(os.environ))
    with (out / "targets.csv").open() as fh:
        snake_s = sum(float(r["time_s"]) for r in csv.DictReader(fh))
    summary = json.loads((out / "summary.json").read_text())
    chunks = summary["chunks_wall_s"]
    return {"mode": "--ray local" if ray else "local", "wall_s": wall, "snake_s": snake_s,
            "snake_s_per_s": snake_s / wall, "chunks": len(chunks), "chunk_compute_s": sum(chunks),
            "targets_csv": (out / "targets.csv").read_text()}


def train(tmp: Path, workers: int | None, n_envs: int, n_steps: int, iterations: int) -> dict:
    out = tmp / f"train-{workers or 'local'}"
    argv = ["train", "--algo", "ppo", "--n-envs", str(n_envs), "--n-steps", str(n_steps), "--batch-size", str(n_envs * n_steps // 2),
            "--n-epochs", "4", "--total-steps", str(n_envs * n_steps * iterations), "--time-limit", "20",
            "--checkpoint-every", str(10 ** 9), "--no-progress", "--out", str(out), "--overwrite"]
    if workers:
        argv += ["--ray", "local", "--workers", str(workers)]
    wall = _run(argv, dict(os.environ))
    seg = [json.loads(line) for line in (out / "wall_time.jsonl").read_text().splitlines() if line.strip()][-1]
    return {"mode": f"--ray local --workers {workers}" if workers else "local", "wall_s": wall,
            "steps": seg["segment_steps"], "learn_s": seg["wall_s"], "steps_per_s": seg["segment_steps"] / seg["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", type=int, default=7)
    ap.add_argument("--time", type=float, default=20.0)
    ap.add_argument("--chunk", type=int, default=13)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--n-steps", type=int, default=32)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from snakenav.run_folders import cpu_model

    res: dict = {"machine": f"{cpu_model()}, {os.cpu_count()} cores"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        res["reach"] = [reach(tmp, args.grid, args.time, args.chunk, ray) for ray in (False, True)]
        res["reach_identical"] = res["reach"][0]["targets_csv"] == res["reach"][1]["targets_csv"]
        res["train"] = [train(tmp, w, args.n_envs, args.n_steps, args.iterations) for w in (None, 1, 2)]
    for r in res["reach"]:
        r.pop("targets_csv")
    print(f"machine: {res['machine']}\n")
    print("| reach | wall [s] | snake-s | snake-s/s | chunks | chunk compute [s] |\n|---|---|---|---|---|---|")
    for r in res["reach"]:
        print(f"| {r['mode']} | {r['wall_s']:.1f} | {r['snake_s']:.0f} | {r['snake_s_per_s']:.1f} | {r['chunks']} | "
              f"{r['chunk_compute_s']:.1f} |")
    print(f"\ntargets.csv identical: {res['reach_identical']}\n")
    print("| train | wall [s] | steps | learning [s] | env-steps/s |\n|---|---|---|---|---|")
    for r in res["train"]:
        print(f"| {r['mode']} | {r['wall_s']:.1f} | {r['steps']} | {r['learn_s']:.1f} | {r['steps_per_s']:.1f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
