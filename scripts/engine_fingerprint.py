"""Engine results for fixed cases, to compare two versions of the engine bit for bit.

    python scripts/engine_fingerprint.py OUT.npz [--quick]     # run the cases with this checkout
    python scripts/engine_fingerprint.py --compare A.npz B.npz  # which arrays differ, by how much

To fingerprint another version, run the first form with that version's sources first on the
path (e.g. ``git archive REV src | tar -x -C /tmp/rev`` and ``PYTHONPATH=/tmp/rev/src``; a
fresh copy compiles the engine once, about half a minute per kind of ground).  Cases: crawling
on anisotropic ground (7 and 40 snakes, and the 40 at block width 5), the isotropic plane,
court IV with sensing, head raising and lift amplification, and a bumpy asphalt mesh; random
lifts and phases for each period.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def fingerprint(quick: bool = False) -> dict[str, np.ndarray]:
    from snakenav.config import FrictionMap, HeadRaiseSpec, LiftAmplificationSpec, SnakeSpec  # noqa: PLC0415
    from snakenav.ground.contact import Ground  # noqa: PLC0415
    from snakenav.ground.generators import asphalt  # noqa: PLC0415
    from snakenav.ground.loading import index_terrain, make_ground  # noqa: PLC0415
    from snakenav.rod.interval import Control, advance  # noqa: PLC0415
    from snakenav.rod.model import build_model  # noqa: PLC0415
    from snakenav.rod.state import init_state  # noqa: PLC0415
    from snakenav.sensing import FPFSpec  # noqa: PLC0415

    out: dict[str, np.ndarray] = {}

    def run(name, ground, B, periods=2, sensing=None, adaptations=False, lanes=None):
        model = build_model(SnakeSpec(), ground, sensing=sensing,
                            head_raise=HeadRaiseSpec() if adaptations else None,
                            lift_amplification=LiftAmplificationSpec() if adaptations else None)
        st = init_state(model, B, seeds=np.arange(B))
        r = np.random.default_rng(7)
        for _ in range(periods):
            c = Control(lift=r.uniform(0, 1, B), phase=r.uniform(0, 1, B),
                        head_raise=r.uniform(0, 1, B) if adaptations else None,
                        lift_gain=r.uniform(1, 3, B) if adaptations else None)
            st, o = advance(model, st, c, lanes=lanes)
        for k in ("x", "v", "Q", "w", "alive"):
            out[f"{name}.{k}"] = getattr(st, k)
        for k, v in vars(o).items():
            if isinstance(v, np.ndarray) and v.dtype.kind == "f":
                out[f"{name}.out.{k}"] = v

    run("aniso7", Ground(FrictionMap.uniform("anisotropic")), 7)
    if not quick:
        run("aniso40", Ground(FrictionMap.uniform("anisotropic")), 40)
        run("aniso40_lanes5", Ground(FrictionMap.uniform("anisotropic")), 40, lanes=5)
        run("iso13", Ground(FrictionMap.uniform("isotropic")), 13)
        run("courtIV", make_ground(court="court-IV"), 11, sensing=FPFSpec(), adaptations=True)
        mesh = asphalt(seed=0, size=2.0)
        run("asphalt", Ground(FrictionMap.uniform("anisotropic"), mesh=index_terrain(mesh)), 6, periods=1,
            adaptations=True)
    return out


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    common = [k for k in a.files if k in b.files]
    bad = [k for k in common if not np.array_equal(a[k], b[k], equal_nan=True)]
    for k in bad:
        print(f"differs: {k}  (largest difference {float(np.nanmax(np.abs(a[k] - b[k]))):.3g})")
    print(f"{len(common) - len(bad)} of {len(common)} arrays bit for bit equal"
          + (f"; {len(set(a.files) ^ set(b.files))} arrays in one file only (a --quick fingerprint?)"
             if set(a.files) != set(b.files) else ""))
    return 1 if bad else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", help="write the fingerprint here (.npz)")
    parser.add_argument("--quick", action="store_true", help="the first case only")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two fingerprints")
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    if not args.out:
        parser.error("give OUT.npz or --compare A B")
    arrays = fingerprint(args.quick)
    np.savez(args.out, **arrays)
    print(f"{len(arrays)} arrays -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
