"""Ahead-of-time compilation of the CPU engine into numba's on-disk cache (``snakenav compile``).

The CPU driver has one compiled specialization per ground kind (planes, friction courts
included, and meshes) and per precision (float64, float32), each compiled on first use and
cached (see :func:`snakenav.rod.engine.advance_cpu`).  A cold compile takes 20-30 s per
specialization; processes that start together on a fresh install (test workers, Ray workers, a
sweep's processes) would each compile the same one before any has written it to the cache.
:func:`precompile` compiles them once, ``jobs`` at a time in separate processes, so that every
later process loads them in seconds.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

from ..validation import check_choice, check_int

GROUNDS = ("plane", "mesh")
PRECISIONS = ("float64", "float32")
KINDS = tuple((g, p) for p in PRECISIONS for g in GROUNDS)


def compile_kind(ground: str, precision: str) -> dict:
    """Compile (or load from the cache) the engine's specialization for ``ground`` ("plane" or
    "mesh") in ``precision``, by advancing two tiny sensing snakes for 50 ms on it.  The plane
    is friction court I, so that the court classifier compiles with it.  Returns ``{"ground",
    "precision", "seconds", "compiled"}``; ``compiled`` is numba's own count of cache misses."""
    check_choice("ground", ground, GROUNDS)
    check_choice("precision", precision, PRECISIONS)
    import numpy as np  # noqa: PLC0415

    from ..config import FrictionMap, SnakeSpec  # noqa: PLC0415
    from ..ground.courts import court  # noqa: PLC0415
    from ..sensing import FPFSpec  # noqa: PLC0415
    from . import engine  # noqa: PLC0415
    from .interval import Control, advance  # noqa: PLC0415
    from .model import Ground, build_model  # noqa: PLC0415
    from .state import init_state  # noqa: PLC0415

    spec = SnakeSpec(n_elem=8)
    if ground == "mesh":
        from ..ground.generators import heightfield_to_mesh  # noqa: PLC0415
        from ..ground.grid import build_grid  # noqa: PLC0415

        where = Ground(mesh=build_grid(heightfield_to_mesh(np.zeros((9, 9)), x0=-0.8, y0=-0.8, dx=0.2),
                                       margin=2 * spec.radius), friction=FrictionMap.uniform("anisotropic"))
    else:
        where = Ground(friction=court("court-I"))
    driver = engine.driver_for(precision)
    misses = sum(driver.stats.cache_misses.values())
    t0 = time.perf_counter()
    model = build_model(spec, where, sensing=FPFSpec(), precision=precision)
    advance(model, init_state(model, 2), Control.constant(2, lift=0.0, phase=0.0), 0.05)
    return {"ground": ground, "precision": precision, "seconds": round(time.perf_counter() - t0, 1),
            "compiled": sum(driver.stats.cache_misses.values()) > misses}


def _compile_quietly(ground: str, precision: str) -> dict:
    """:func:`compile_kind` in a worker process, without the engine's loading messages."""
    import contextlib  # noqa: PLC0415
    import io  # noqa: PLC0415

    with contextlib.redirect_stderr(io.StringIO()):
        return compile_kind(ground, precision)


def precompile(kinds=KINDS, jobs: int = 1, report=None) -> list[dict]:
    """Compile each (ground, precision) of ``kinds`` into the cache, ``jobs`` at a time, each in
    its own fresh process (a process that has loaded a specialization cannot tell a compile from
    a load).  ``report(result)`` is called as each finishes; returns the results in ``kinds``'
    order."""
    check_int("jobs", jobs, lo=1)
    kinds = list(kinds)
    for g, p in kinds:
        if g not in GROUNDS or p not in PRECISIONS:
            raise ValueError(f"unknown engine kind {(g, p)!r}: grounds {GROUNDS}, precisions {PRECISIONS}")
    results: dict[tuple[str, str], dict] = {}
    ctx = multiprocessing.get_context("spawn")  # no inherited numba state: each kind from the cache or compiled
    with ProcessPoolExecutor(max_workers=min(jobs, len(kinds)) or 1, mp_context=ctx) as pool:
        futures = {pool.submit(_compile_quietly, g, p): (g, p) for g, p in kinds}
        for fut in futures:
            res = fut.result()
            results[futures[fut]] = res
            if report is not None:
                report(res)
    return [results[k] for k in kinds]
