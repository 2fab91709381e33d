"""Cost of mesh contact in the engine (not a test; results in docs/terrains.md).

(a) Scaling with the number of triangles: flat meshes of ~1e3, 1e4, 1e5, 1e6 triangles with
    the same triangle size (edge ``--edge``, default 7 cm), so the footprint grows with the
    count; B snakes crawl for ``--sim-time`` s at the default resolution on each mesh and on the
    analytic plane.  Contact cost per element-step = (t_mesh - t_plane) / (B n_elem n_steps):
    the grid index should make it independent of the mesh size (issue 5: at most 2x growth
    from 1e3 to 1e6 triangles).
(b) Engine speed on the generated asphalt terrain (``asphalt(seed=0)``: 10 L x 10 L at spacing R,
    ~1.6e6 triangles) against the analytic plane at the same batch size (issue 5: at least 1/3).
(c) The same with lifted gaits (issue 13: at least 1/3 of the plane's speed with the same gait):
    A = 1 at Phi = 0.25, and A = 1 with lift amplification zeta = 9 (the window's centre), where
    elements more than 2 R above the ground used to search their cell every step.

Every timing is the median of ``--repeat`` runs after a warm-up call (compilation excluded),
the plane being timed again, interleaved with the mesh, for every row (the machine is shared,
so its load drifts).  Each run starts from the same state, reached by ``--settle`` seconds of
the same gait from rest (default 2 s: past the 1 s torque ramp, so a lifted gait is timed
lifted; ``--settle 0`` times the first seconds from rest, the protocol of the tables before
2026-12-22, in which the whole timed second lay inside the ramp).

    python benchmarks/terrain_contact.py [--snakes 16] [--sim-time 1] [--repeat 3] [--settle 2]
"""

from __future__ import annotations

import argparse
import json
import time
from datetime import date

import numba
import numpy as np

from snakenav.bench import cpu_model
from snakenav.config import FrictionMap, SnakeSpec
from snakenav.ground.generators import asphalt, heightfield_to_mesh
from snakenav.ground.grid import build_grid, grid_stats
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state


def flat_mesh(n_triangles: int, edge: float):
    """A flat square mesh z = 0 centred on the origin with ~n_triangles of side ``edge``."""
    cells = max(2, int(round(np.sqrt(n_triangles / 2))))
    side = cells * edge
    z = np.zeros((cells + 1, cells + 1))
    return heightfield_to_mesh(z, x0=-side / 2, y0=-side / 2, dx=edge)


def _runner(ground: Ground, spec: SnakeSpec, snakes: int, sim_time: float, lift: float = 0.0, phase: float = 0.0,
            lift_gain: float = 1.0, settle: float = 0.0):
    """A function timing one run of ``sim_time`` s of ``snakes`` snakes around the origin, from
    the state after ``settle`` s of the same gait from rest (not timed)."""
    model = build_model(spec, ground)
    heading = np.linspace(0.0, 2 * np.pi, snakes, endpoint=False)
    start = init_state(model, snakes, tail=(-0.4 * np.cos(heading), -0.4 * np.sin(heading)),
                       heading=heading)
    ctl = Control(np.full(snakes, lift), np.full(snakes, phase), lift_gain=np.full(snakes, lift_gain))
    advance(model, start, ctl, spec.period / spec.samples_per_period)  # warm-up (compilation)
    if settle > 0:
        start, _ = advance(model, start, ctl, settle)

    def run():
        t0 = time.perf_counter()
        _, out = advance(model, start, ctl, sim_time)
        return time.perf_counter() - t0, out

    return run


def time_against_plane(ground: Ground, spec: SnakeSpec, snakes: int, sim_time: float,
                       repeat: int, settle: float = 0.0, **gait) -> tuple[dict, float]:
    """(mesh result, plane wall [s]): medians of ``repeat`` interleaved runs of each (``gait``:
    lift, phase, lift_gain of every snake), each from its ground's state after ``settle`` s."""
    mesh_run = _runner(ground, spec, snakes, sim_time, settle=settle, **gait)
    plane_run = _runner(Ground(FrictionMap.uniform("anisotropic")), spec, snakes, sim_time, settle=settle, **gait)
    walls, plane_walls = [], []
    for _ in range(repeat):
        w, out = mesh_run()
        walls.append(w)
        plane_walls.append(plane_run()[0])
    return ({"wall_s": float(np.median(walls)), "finite": int(out.finite.sum()),
             "off_ground": int(out.off_ground.sum())}, float(np.median(plane_walls)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--snakes", type=int, default=16)
    parser.add_argument("--sim-time", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--settle", type=float, default=2.0,
                        help="seconds of the gait from rest before the timed runs start (not timed)")
    parser.add_argument("--edge", type=float, default=0.07, help="triangle leg of the flat meshes [m]")
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e3, 1e4, 1e5, 1e6])
    parser.add_argument("--json", metavar="FILE", help="also write the raw results here")
    parser.add_argument("--parts", nargs="+", choices=("a", "b", "c"), default=["a", "b", "c"])
    args = parser.parse_args(argv)

    spec = SnakeSpec()
    B, n = args.snakes, spec.n_elem
    steps = int(round(args.sim_time / spec.dt))
    elem_steps = B * n * steps
    print(f"# terrain contact benchmark, {date.today()}, {cpu_model()}, {numba.get_num_threads()} threads")
    print(f"# B = {B} snakes, n_elem = {n}, dt = {spec.dt:g} s, {args.sim_time:g} s simulated "
          f"({steps} steps) after {args.settle:g} s of settling, median of {args.repeat}\n")
    results = {"snakes": B, "n_elem": n, "dt": spec.dt, "sim_time": args.sim_time, "settle": args.settle,
               "cpu": cpu_model(), "threads": numba.get_num_threads(), "date": str(date.today()),
               "flat": [], "asphalt": None}

    if "a" in args.parts:
        _flat_part(args, spec, B, elem_steps, results)
    if "b" in args.parts or "c" in args.parts:
        _asphalt_part(args, spec, B, steps, results)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1)
    return 0


def _flat_part(args, spec, B, elem_steps, results) -> None:
    print("(a) flat meshes, triangle leg %.3g m\n" % args.edge)
    print("| triangles | footprint [m] | max faces/cell | build grid [s] | wall [s] | plane wall [s] "
          "| contact ns / element-step | finite | off-ground element-steps |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for size in args.sizes:
        mesh = flat_mesh(int(size), args.edge)
        t0 = time.perf_counter()
        grid = build_grid(mesh)
        t_build = time.perf_counter() - t0
        res, t_plane = time_against_plane(Ground(mesh=grid), spec, B, args.sim_time, args.repeat, args.settle)
        per = 1e9 * (res["wall_s"] - t_plane) / elem_steps
        side = mesh.bounds[1, 0] - mesh.bounds[0, 0]
        st = grid_stats(grid)
        row = {"triangles": mesh.n_faces, "side_m": side, "build_s": t_build,
               "max_faces_per_cell": st.max_faces_per_cell, **res, "plane_wall_s": t_plane, "contact_ns_per_element_step": per}
        results["flat"].append(row)
        print(f"| {mesh.n_faces:,} | {side:.3g} | {st.max_faces_per_cell} | {t_build:.2f} | "
              f"{res['wall_s']:.3f} | {t_plane:.3f} | {per:.1f} | {res['finite']}/{B} | {res['off_ground']} |")
        del mesh, grid
    first, last = results["flat"][0], results["flat"][-1]
    growth = last["contact_ns_per_element_step"] / first["contact_ns_per_element_step"]
    results["flat_growth"] = growth
    print(f"\ncontact cost growth {first['triangles']:,} -> {last['triangles']:,} triangles: "
          f"{growth:.2f}x (target <= 2x)\n")


def _asphalt_part(args, spec, B, steps, results) -> None:
    mesh = asphalt(0)
    t0 = time.perf_counter()
    grid = build_grid(mesh)
    t_build = time.perf_counter() - t0
    if "c" in args.parts:
        print("(c) lifted gaits on asphalt(seed=0) vs the same gait on the analytic plane\n")
        print("| gait | wall [s] | plane wall [s] | speed / plane | finite |")
        print("|---|---:|---:|---:|---:|")
        results["lifted"] = []
        for name, gait in (("A = 1, Phi = 0.25", dict(lift=1.0, phase=0.25)),
                           ("A = 1, Phi = 0.25, zeta = 9", dict(lift=1.0, phase=0.25, lift_gain=9.0))):
            res, t_plane = time_against_plane(Ground(mesh=grid), spec, B, args.sim_time, args.repeat, args.settle, **gait)
            ratio = t_plane / res["wall_s"]
            results["lifted"].append({"gait": name, **res, "plane_wall_s": t_plane, "speed_ratio": ratio})
            print(f"| {name} | {res['wall_s']:.3f} | {t_plane:.3f} | {ratio:.2f} | {res['finite']}/{B} |")
        print("\n(target speed ratio >= 1/3)\n")
    if "b" not in args.parts:
        return
    print("(b) generated asphalt terrain asphalt(seed=0) (defaults) vs the analytic plane\n")
    res, t_plane = time_against_plane(Ground(mesh=grid), spec, B, args.sim_time, args.repeat, args.settle)
    ratio = t_plane / res["wall_s"]
    st = grid_stats(grid)
    results["asphalt"] = {"triangles": mesh.n_faces, "build_s": t_build, **res, "plane_wall_s": t_plane,
                          "speed_ratio": ratio, "max_faces_per_cell": st.max_faces_per_cell,
                          "mean_faces_per_cell": st.mean_faces_per_cell}
    print("| ground | triangles | wall [s] | rod-steps/s | speed / plane | finite |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| analytic plane | - | {t_plane:.3f} | {B * steps / t_plane:.3g} | 1 | {B}/{B} |")
    print(f"| asphalt(seed=0) | {mesh.n_faces:,} | {res['wall_s']:.3f} | {B * steps / res['wall_s']:.3g} | "
          f"{ratio:.2f} | {res['finite']}/{B} |")
    print(f"\n(grid built in {t_build:.2f} s, {st.mean_faces_per_cell:.3g} faces per cell on average, "
          f"max {st.max_faces_per_cell}; target speed ratio >= 1/3)")


if __name__ == "__main__":
    raise SystemExit(main())
