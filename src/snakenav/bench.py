"""``snakenav bench``: rod-steps per second of the compiled engine (and of PyElastica).

A rod-step is one time step of one snake: ``rod_steps_per_s = B * n_steps / wall``.  The
timed run excludes compilation: a first, short call loads the compiled kernel from numba's
disk cache or compiles it, and its wall time is reported as ``compile_s`` together with
``compile_kind`` (``cache-load`` or ``compiled``, from numba's dispatcher statistics).
The snakes crawl on anisotropic ground with the lateral wave only (no lift), the problem
that ``--compare pyelastica`` also gives PyElastica 1.0.0.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from numba import njit as numba_njit

from .config import DEFAULT_DT, DEFAULT_N_ELEM, FrictionMap, SnakeSpec
from .extras import require
from .jit import FASTMATH, check_precision, cuda_module, simulator_enabled
from .reference import build_reference, pyelastica_version
from .rod import engine
from .rod.backends import get_backend
from .rod.interval import Control, advance
from .rod.model import Ground, build_model
from .rod.state import init_state
from .run_folders import cpu_model
from .validation import opt

MAX_STEPS = 1e15  # time steps of one benchmark at most (the compute limit refuses far fewer)

COMPARE_CHOICES = ("pyelastica",)
PRECISION_CHOICES = ("float64", "float32", "both")
PYELASTICA_MAX_TIME = 0.5  # s of simulated time given to PyElastica (it runs ~2e4 rod-steps/s)


@dataclass(frozen=True)
class BenchConfig:
    """One ``snakenav bench`` run."""

    snakes: int = field(default=64, metadata=opt("batch size B", metavar="B"))
    n_elem: int = field(default=DEFAULT_N_ELEM, metadata=opt("elements per snake", metavar="N"))
    dt: float = field(default=DEFAULT_DT, metadata=opt("time step [s]", metavar="DT"))
    sim_time: float = field(default=1.0, metadata=opt("simulated time of the timed run [s]", metavar="S"))
    compare: str | None = field(default=None, metadata=opt(
        "also time one snake of the same parameters in this reference", choices=COMPARE_CHOICES))
    precision: str = field(default="float64", metadata=opt(
        "the engine's working precision; both: float64 then float32 in the same run, with their ratio",
        choices=PRECISION_CHOICES))
    json: bool = field(default=False, metadata=opt("print one JSON object instead of a table"))

    def __post_init__(self) -> None:
        if not isinstance(self.snakes, int) or isinstance(self.snakes, bool) or self.snakes < 1:
            raise ValueError(f"snakes must be an int >= 1, got {self.snakes!r}")
        if not isinstance(self.sim_time, (int, float)) or not math.isfinite(self.sim_time) or self.sim_time <= 0:
            raise ValueError(f"sim_time must be a finite number > 0 s, got {self.sim_time!r}")
        if self.compare is not None and self.compare not in COMPARE_CHOICES:
            raise ValueError(f"compare must be one of {COMPARE_CHOICES}, got {self.compare!r}")
        if self.precision not in PRECISION_CHOICES:
            raise ValueError(f"precision must be one of {', '.join(PRECISION_CHOICES)}, got {self.precision!r}")
        bench_spec(self.n_elem, self.dt, self.sim_time)  # validates n_elem, dt and sim_time


def bench_spec(n_elem: int, dt: float, sim_time: float) -> SnakeSpec:
    """The default snake at (n_elem, dt), sampled so that ``sim_time`` is a whole number of samples."""
    spec = SnakeSpec(n_elem=n_elem, dt=dt)
    n_steps = sim_time / dt
    if not n_steps <= MAX_STEPS:
        raise ValueError(f"sim_time = {sim_time:g} s is {n_steps:.3g} steps of dt = {dt:g} s, more than the "
                         f"{MAX_STEPS:.0e} a benchmark can count")
    if abs(n_steps - round(n_steps)) > 1e-6 * max(n_steps, 1.0) or round(n_steps) < 1:
        raise ValueError(f"sim_time = {sim_time:g} s must be a whole number (>= 1) of steps dt = {dt:g} s")
    sample_every = spec.steps_per_period // spec.samples_per_period
    if round(n_steps) % sample_every:
        g = math.gcd(spec.steps_per_period, int(round(n_steps)))
        spec = spec.replace(samples_per_period=spec.steps_per_period // g)
    return spec


def _time_pyelastica(spec: SnakeSpec, friction, sim_time: float) -> dict[str, Any]:
    """Rod-steps/s of one PyElastica snake, after a warm-up that compiles its kernels."""
    PositionVerlet = require("elastica.timestepper.symplectic_steppers", "PositionVerlet")

    dt = np.float64(spec.dt)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # keep stdout for the one JSON object
        sim, rod = build_reference(spec, friction)
        stepper = PositionVerlet()
        t = np.float64(0.0)
        for _ in range(20):
            t = stepper.step(sim, t, dt)
        warm = time.perf_counter() - t0
        n_steps = max(1, int(round(min(sim_time, PYELASTICA_MAX_TIME) / spec.dt)))
        t1 = time.perf_counter()
        for _ in range(n_steps):
            t = stepper.step(sim, t, dt)
        wall = time.perf_counter() - t1
    finite = bool(np.all(np.isfinite(rod.position_collection)))
    return {"pyelastica_version": pyelastica_version(), "pyelastica_warmup_s": warm,
            "pyelastica_sim_time": n_steps * spec.dt, "pyelastica_steps": n_steps,
            "pyelastica_wall_s": wall, "pyelastica_rod_steps_per_s": n_steps / wall,
            "pyelastica_finite": finite}


def run_bench(snakes: int, n_elem: int, dt: float, sim_time: float, compare: str | None = None,
              precision: str = "float64") -> dict:
    """Time ``snakes`` snakes for ``sim_time`` s at (n_elem, dt) in ``precision`` ("float64",
    "float32"); returns the JSON-able result.

    Keys: the parameters, ``backend``, ``device``, ``threads``, ``compile_s`` (wall time of
    the first, short call: compilation or cache load plus a few steps), ``compile_kind``,
    ``wall_s``, ``n_steps``, ``rod_steps_per_s``, ``env_steps_per_s`` (control intervals of
    one period per second, all snakes), ``us_per_step`` (wall time of one batched step),
    ``finite`` (snakes still finite); with ``compare="pyelastica"`` also
    ``pyelastica_rod_steps_per_s`` and ``ratio`` (ours / PyElastica's).
    """
    BenchConfig(snakes=snakes, n_elem=n_elem, dt=dt, sim_time=sim_time, compare=compare, precision=precision)
    check_precision(precision)
    spec = bench_spec(n_elem, dt, sim_time)
    friction = FrictionMap.uniform("anisotropic")
    model = build_model(spec, Ground(friction=friction), precision=precision)
    state = init_state(model, snakes)
    control = Control.constant(snakes, lift=0.0, phase=0.0)
    warm_duration = (spec.steps_per_period // spec.samples_per_period) * spec.dt
    kernel = engine.driver_for(precision)
    hits0, misses0 = _cache_counts(kernel)
    t0 = time.perf_counter()
    state, _ = advance(model, state, control, warm_duration)
    compile_s = time.perf_counter() - t0
    hits1, misses1 = _cache_counts(kernel)
    if misses1 > misses0:
        kind = "compiled"
    elif hits1 > hits0:
        kind = "cache-load"
    else:
        kind = "in-memory"  # already compiled in this process
    n_steps = int(round(sim_time / spec.dt))
    t1 = time.perf_counter()
    state, out = advance(model, state, control, n_steps * spec.dt)
    wall = time.perf_counter() - t1
    rod_steps = snakes * n_steps / wall
    backend = get_backend()
    if backend == "cuda":
        cuda = cuda_module()
        device = "numba CUDA simulator" if simulator_enabled() else cuda.get_current_device().name
        device = device.decode() if isinstance(device, bytes) else str(device)
        kind = "compiled (CUDA: numba-cuda compiles per process)"
    else:
        device = f"{cpu_model()}, {numba.get_num_threads()} threads"
    result: dict[str, Any] = {
        "snakes": snakes, "n_elem": n_elem, "dt": dt, "sim_time": sim_time, "precision": precision,
        "backend": "numba-cuda" if backend == "cuda" else "numba-cpu",
        "device": device,
        "threads": numba.get_num_threads(), "cpu_count": os.cpu_count(),
        "compile_s": compile_s, "compile_kind": kind, "warmup_sim_time": warm_duration,
        "n_steps": n_steps, "wall_s": wall, "rod_steps_per_s": rod_steps,
        "env_steps_per_s": rod_steps / spec.steps_per_period,
        "us_per_step": 1e6 * wall / n_steps,
        "finite": int(np.count_nonzero(out.finite)),
    }
    if compare == "pyelastica":
        ref = _time_pyelastica(spec, friction.materials[0], sim_time)
        result.update(ref)
        result["ratio"] = rod_steps / ref["pyelastica_rod_steps_per_s"]
    return result


def _cache_counts(dispatcher) -> tuple[int, int]:
    try:
        stats = dispatcher.stats
        return sum(stats.cache_hits.values()), sum(stats.cache_misses.values())
    except AttributeError:  # pragma: no cover - numba internals changed
        return 0, 0


def run_bench_both(snakes: int, n_elem: int, dt: float, sim_time: float, compare: str | None = None) -> dict:
    """:func:`run_bench` in float64, then in float32, in one process: {"float64": result,
    "float32": result, "float32_over_float64": the ratio of their rod-steps/s}."""
    r64 = run_bench(snakes, n_elem, dt, sim_time, compare, "float64")
    r32 = run_bench(snakes, n_elem, dt, sim_time, compare, "float32")
    return {"float64": r64, "float32": r32, "float32_over_float64": r32["rod_steps_per_s"] / r64["rod_steps_per_s"]}


def format_table(result: dict) -> str:
    if "float32_over_float64" in result:
        return "\n\n".join([format_table(result["float64"]), format_table(result["float32"]),
                             f"float32 / float64 rod-steps/s  {result['float32_over_float64']:.3g}"])
    rows = [("snakes B", result["snakes"]), ("n_elem", result["n_elem"]), ("dt [s]", result["dt"]),
            ("precision", result.get("precision", "float64")),
            ("simulated time [s]", result["sim_time"]), ("backend", result["backend"]),
            ("device", result["device"]),
            ("compile (first call) [s]", f"{result['compile_s']:.2f} ({result['compile_kind']})"),
            ("wall [s]", f"{result['wall_s']:.3f}"), ("rod-steps/s", f"{result['rod_steps_per_s']:.4g}"),
            ("env-steps/s", f"{result['env_steps_per_s']:.4g}"),
            ("finite snakes", f"{result['finite']}/{result['snakes']}")]
    if "ratio" in result:
        rows += [("PyElastica rod-steps/s", f"{result['pyelastica_rod_steps_per_s']:.4g}"),
                 ("ratio (ours / PyElastica)", f"{result['ratio']:.3g}")]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


# ---- the CPU driver's operator sweeps one at a time (benchmarks/sweep_costs.py, tests/rod/test_engine_simd.py)
SWEEPS = ("_drift", "_sweep_internal", "_sweep_bend", "_sweep_muscles", "_sweep_node_forces", "_sweep_uniform_plane",
          "_sweep_contact", "_sweep_kick")


def sweep_block(W: int, seed: int = 0, sim_time: float = 0.5):
    """(engine model bundle, ground arrays, n_elem, the block's arrays by name) for calling the
    element sweeps of :mod:`snakenav.rod.engine` on one block of ``W`` snakes outside the driver:
    the state after ``sim_time`` s of lifted crawling on anisotropic ground at random phases,
    the workspaces random (contact normals up, gaps around the contact band)."""
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")))
    rng = np.random.default_rng(seed)
    st = init_state(model, W, heading=rng.uniform(0.0, 2.0 * math.pi, W))
    st, _ = advance(model, st, Control(rng.uniform(0, 1, W), rng.uniform(0, 1, W)), sim_time)
    n = model.n_elem
    A = {"xl": st.x.copy(), "vl": st.v.copy(), "Ql": st.Q.copy(), "wl": st.w.copy()}
    for name, shape in (("e", (n, W)), ("tan", (3, n, W)), ("ff", (3, n, W)), ("tq", (3, n, W)), ("F", (3, n + 1, W)),
                        ("cF", (3, n, W)), ("qn", (3, n, W)), ("qg", (n, W)), ("qmu", (3, n, W)), ("kap", (3, n, W)),
                        ("vrs", (n, W)), ("cll", (2, n, W)), ("cml", (2, n, W)), ("wave", (4, W)), ("maxrot", (W,)),
                        ("nc", (6, n, W))):
        A[name] = rng.standard_normal(shape)
    A["qn"][2] = np.abs(A["qn"][2]) + 0.5
    A["qg"] *= 2.0 * model.spec.radius
    A["deep"] = np.full(W, -np.inf)
    A["hz"] = np.full(W, float(model.ground_arrays.height))
    A["hrl"], A["gnl"] = rng.uniform(0, 1, W), rng.uniform(1, 3, W)
    return model.bundle, model.ground_arrays, n, A


def scalar_sweep(name: str):
    """Sweep ``name`` (one of :data:`SWEEPS`) compiled from the same source as ordinary numba
    code, without :func:`snakenav.jit.sweep`'s noalias promise: LLVM keeps scalar whatever
    loop it cannot prove alias-free (the reference of the SIMD build)."""
    if name not in SWEEPS:
        raise ValueError(f"unknown sweep {name!r}; one of {', '.join(SWEEPS)}")
    return numba_njit(fastmath=set(FASTMATH), error_model="numpy")(getattr(engine, name).py_func)


def sweep_call(name: str, M, G, n: int, W: int):
    """``call(fn, A)``: sweep ``name`` (one of :data:`SWEEPS`) as the driver calls it, on the
    block arrays ``A`` of :func:`sweep_block`, with ``fn`` the compiled sweep (or another build
    of its source)."""
    cm, base, law = G.class_mu, G.base, G.friction_law
    calls = {
        "_drift": lambda f, A: f(A["xl"], A["vl"], A["Ql"], A["wl"], M.dt, n, W),
        "_sweep_internal": lambda f, A: f(A["xl"], A["vl"], A["Ql"], A["wl"], M.l0, M.S, M.J, A["e"], A["tan"],
                                          A["ff"], A["tq"], n, W),
        "_sweep_bend": lambda f, A: f(A["Ql"], A["kap"], A["vrs"], A["e"], M.l0, M.D0, M.Bm, A["tq"], A["nc"],
                                      A["maxrot"], n, W),
        "_sweep_muscles": lambda f, A: f(A["wave"], M.beta_l, M.beta_v, M.sks_l, M.cks_l, M.sks_v, M.cks_v,
                                         A["hrl"], M.raise_torque, M.raise_lateral, M.raise_vertical,
                                         M.raise_sin_pitch, A["gnl"], M.lift_extra, M.lift_cap, A["tan"], A["Ql"],
                                         A["tq"], A["nc"], n, W),
        "_sweep_node_forces": lambda f, A: f(A["ff"], M.mass, M.gravity, M.node_force, A["F"], n, W),
        "_sweep_uniform_plane": lambda f, A: f(A["xl"], A["hz"], M.radius, cm[base, 0], cm[base, 1], cm[base, 2],
                                               A["qn"], A["qg"], A["qmu"], n, W),
        "_sweep_contact": lambda f, A: f(A["F"], A["vl"], A["Ql"], A["wl"], A["tan"], A["qn"], A["qg"], A["qmu"],
                                         M.mass, M.radius, M.k_c, M.nu_c, M.surf_tol, M.slip_tol, law, M.deep_tol,
                                         A["cF"], A["tq"], A["cll"], A["cml"], A["deep"], n, W),
        "_sweep_kick": lambda f, A: f(A["cF"], A["F"], A["vl"], A["wl"], A["tq"], M.mass, M.J, A["e"], M.dt,
                                      M.damp_v, M.rot_rate, M.rot_decay, n, W),
    }
    if name not in calls:
        raise ValueError(f"unknown sweep {name!r}; one of {', '.join(SWEEPS)}")
    return calls[name]


__all__ = ["BenchConfig", "run_bench", "run_bench_both", "bench_spec", "cpu_model", "format_table", "SWEEPS", "sweep_block", "sweep_call",
           "scalar_sweep"]
