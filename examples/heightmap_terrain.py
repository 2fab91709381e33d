"""A custom terrain from a height map: NumPy heights -> triangle mesh -> grid-indexed ground -> snakes.

Random bumps 2 cm (about 2 R) high, on anisotropic ground with a sandy (isotropic) strip, are
triangulated (two triangles and one friction class per grid cell) and indexed in the contact
grid the engine queries; two snakes (lift A = 0 and 1) crawl over them.  The mesh is also written
as an OBJ, which ``snakenav simulate --terrain terrain.obj`` and ``sn.load_mesh`` read.  A snake
that crawls off the mesh is flagged (finite False): give a longer --time a larger --size.

    python examples/heightmap_terrain.py              # 5 m x 5 m at 1 cm, 10 s
    python examples/heightmap_terrain.py --tiny       # 2 m x 2 m, 3 s (or SNAKENAV_EXAMPLE_TINY=1)

Writes into --out (default example-out/terrain): ``terrain.obj`` (+ ``.mtl``), ``terrain.png``
(elevation, the strip's edges, tracks and final bodies) and ``tracks.npz`` (``com`` (K, 3, 2) [m]).
"""

import argparse
import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import snakenav as sn
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.mesh import save_obj

DX = 0.01  # grid spacing [m]
STRIP = (0.15, 0.45)  # x range [m] of the sandy strip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=float, default=5.0, help="side of the square terrain [m]")
    ap.add_argument("--time", type=int, default=10, help="simulated time [s] (whole periods)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the bumps")
    ap.add_argument("--out", default="example-out/terrain", help="output folder")
    ap.add_argument("--tiny", action="store_true", default=os.environ.get("SNAKENAV_EXAMPLE_TINY") == "1",
                    help="a few seconds' run: a 2 m terrain, 3 s")
    args = ap.parse_args(argv)
    size, periods = (2.0, 3) if args.tiny else (args.size, args.time)
    (out := Path(args.out)).mkdir(parents=True, exist_ok=True)

    xs = -size / 2 + DX * np.arange(round(size / DX) + 1)
    X, Y = np.meshgrid(xs, xs)  # z[j, i] is the height at (xs[i], xs[j])
    rng = np.random.default_rng(args.seed)
    bumps = rng.uniform([-size / 2, -size / 2, 0.05], [size / 2, size / 2, 0.15], (int(4 * size**2), 3))
    z = sum(0.02 * np.exp(-((X - cx) ** 2 + (Y - cy) ** 2) / (2 * w * w)) for cx, cy, w in bumps)  # [m]
    cell_x = X[:-1, :-1] + DX / 2
    sand = ((cell_x > STRIP[0]) & (cell_x < STRIP[1])).astype(int)  # class index of each grid cell
    mesh = heightfield_to_mesh(z, x0=xs[0], y0=xs[0], dx=DX, class_map=sand,
                               class_names=["anisotropic", "isotropic"], source="height map")
    save_obj(mesh, out / "terrain.obj", mtllib=True, comment="examples/heightmap_terrain.py")
    spec = sn.SnakeSpec()
    grid = sn.build_grid(mesh, margin=2 * spec.radius)  # search radius: an element may sink to its radius
    model = sn.build_model(spec, sn.Ground(mesh=grid))
    print(f"terrain: {mesh.n_faces} triangles, classes {mesh.class_names}, {grid.nx} x {grid.ny} cells")

    lift = np.array([0.0, 1.0])
    state = sn.init_state(model, batch=2, tail=(-0.6, 0.0))  # straight along +x, resting on the surface
    com, off = [], 0
    for _ in range(periods):
        state, step = sn.advance(model, state, sn.Control(lift=lift, phase=np.full(2, 0.3)))
        com.append(step.com_track)
        off += int(step.off_ground.sum())  # element-steps outside the indexed region
    com = np.concatenate(com)
    np.savez(out / "tracks.npz", com=com, lift=lift)
    L = spec.length
    fig = Figure(figsize=(7, 6))
    ax = fig.subplots()
    im = ax.imshow(z / spec.radius, origin="lower", extent=np.array([xs[0], xs[-1]] * 2) / L, cmap="terrain")
    fig.colorbar(im, label="elevation [R]")
    ax.vlines(np.array(STRIP) / L, xs[0] / L, xs[-1] / L, color="k", ls="--", lw=1)
    for b in range(2):
        ax.plot(com[:, 0, b] / L, com[:, 1, b] / L, lw=1, color="rc"[b], label=f"lift A = {lift[b]:g}")
        ax.plot(step.x[0, :, b] / L, step.x[1, :, b] / L, lw=3, color="rc"[b])  # the body at the end
        print(f"lift A = {lift[b]:g}: moved {np.linalg.norm(com[-1, :2, b] - com[0, :2, b]) / L:.2f} L, "
              f"finite {bool(step.finite[b])}")
    ax.set(xlabel="x [L]", ylabel="y [L]", title=f"snakes on a height map ({periods} s); dashed: sandy strip")
    ax.legend()
    fig.savefig(out / "terrain.png", dpi=110, bbox_inches="tight")
    print(f"off-terrain element-steps: {off}; wrote {out / 'terrain.png'}, {out / 'terrain.obj'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
