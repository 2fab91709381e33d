"""Cold compile and cache load of the CPU engine (not a test; results in docs/bench-engine.md).

The engine is compiled once per specialization (plane grounds, mesh grounds) and cached beside
the sources.  This script copies ``src/`` to a temporary folder (so that nothing is cached),
then runs, each in a fresh Python process with one numba thread:

1. a plane run  (cold: compiles the plane specialization),
2. a mesh run   (cold: compiles the mesh specialization; the plane one is cached by then),
3. a plane run and a mesh run again (cache loads),

and reports for each the wall time of the first engine call and the child process's CPU time
(user + system, from the operating system).  On a shared machine quote the CPU time.

    python benchmarks/compile_time.py [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state
kind = sys.argv[1]
spec = SnakeSpec()
if kind == "mesh":
    from snakenav.ground.generators import heightfield_to_mesh
    from snakenav.ground.grid import build_grid
    mesh = heightfield_to_mesh(np.zeros((41, 41)), x0=-1.0, y0=-1.0, dx=0.05)
    ground = Ground(mesh=build_grid(mesh, margin=2 * spec.radius))
else:
    ground = Ground(friction=FrictionMap.uniform("anisotropic"))
model = build_model(spec, ground)
state = init_state(model, 2)
t0 = time.perf_counter()
advance(model, state, Control.constant(2, lift=0.0, phase=0.0), spec.period / spec.samples_per_period)
print(json.dumps({"first_call_s": time.perf_counter() - t0}))
"""


def _run(src: Path, kind: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_NUM_THREADS="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", CHILD, kind], env=env, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    first = json.loads(res.stdout.strip().splitlines()[-1])["first_call_s"]
    return {"kind": kind, "first_call_s": first, "process_cpu_s": cpu, "process_wall_s": wall}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=1, help="cold rounds (each on a fresh copy)")
    parser.add_argument("--json", metavar="FILE", help="also write the raw results here")
    args = parser.parse_args(argv)
    root = Path(__file__).resolve().parents[1] / "src"
    rows = []
    for r in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="snakenav-compile-") as tmp:
            src = Path(tmp) / "src"
            shutil.copytree(root, src, ignore=shutil.ignore_patterns("__pycache__"))
            for label, kind in (("cold", "plane"), ("cold", "mesh"), ("cache", "plane"), ("cache", "mesh")):
                row = {"round": r, "what": label, **_run(src, kind)}
                rows.append(row)
                print(f"round {r}: {label:5s} {kind:5s}  first engine call {row['first_call_s']:6.1f} s, "
                      f"process CPU {row['process_cpu_s']:6.1f} s, wall {row['process_wall_s']:6.1f} s", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
