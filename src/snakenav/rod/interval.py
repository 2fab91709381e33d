"""One control interval of the engine: ``advance(model, state, control, duration)`` returns the
new state and the interval's outputs (one compiled call, no Python inside the time-step loop);
:class:`Control` holds the interval's inputs per snake, :class:`StepOutput` its outputs."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numba
import numpy as np

from ..extras import require
from ..sensing import N_BASIS
from . import engine
from .backends import check_backend, get_backend
from .bundles import (
    EngineControl,
    EngineOutputs,
    EngineSensing,
    engine_outputs,
    engine_state,
)
from .engine import FAIL_NAMES
from .model import RodModel
from .state import RodState, heading_of

# the paper's lift amplification peaks at 1 + 3 / (0.15 sqrt(2 pi)) = 8.98; the cap of
# LiftAmplificationSpec bounds the envelope whatever the gain
MAX_LIFT_GAIN = 20.0


@dataclass(frozen=True)
class Control:
    """Muscle activation per snake for one control interval, each (B,).

    Vertical (lift) wave: activation ratio ``lift`` = A and phase offset ``phase`` = Phi in
    [0, 1]; the lateral wave defaults to the paper's fixed {A, Phi} = {1, 0}.
    """

    lift: np.ndarray
    phase: np.ndarray
    lateral: np.ndarray | None = None
    lateral_phase: np.ndarray | None = None
    head_raise: np.ndarray | None = None  # head-raising activation in [0, 1] (HeadRaiseSpec); default 0
    lift_gain: np.ndarray | None = None   # lift amplification zeta >= 1 (LiftAmplificationSpec); default 1

    @staticmethod
    def constant(batch: int, lift: float = 0.0, phase: float = 0.0) -> "Control":
        return Control(np.full(batch, float(lift)), np.full(batch, float(phase)))

    def arrays(self, batch: int):
        out = []
        # (name, value, default, lo, hi): amplitudes and phases live in [0, 1], the lift gain in [1, MAX]
        for name, val, default, lo, hi in (
                ("lateral", self.lateral, 1.0, 0.0, 1.0), ("lateral_phase", self.lateral_phase, 0.0, 0.0, 1.0),
                ("lift", self.lift, None, 0.0, 1.0), ("phase", self.phase, None, 0.0, 1.0),
                ("head_raise", self.head_raise, 0.0, 0.0, 1.0), ("lift_gain", self.lift_gain, 1.0, 1.0, MAX_LIFT_GAIN)):
            a = np.full(batch, default) if val is None else np.asarray(val, dtype=np.float64)
            a = np.ascontiguousarray(np.broadcast_to(a, (batch,)), dtype=np.float64)
            if not np.all(np.isfinite(a)):
                bad = int(np.flatnonzero(~np.isfinite(a))[0])
                raise ValueError(f"control {name} of snake {bad} is not finite: {float(a[bad])!r}")
            if a.min() < lo or a.max() > hi:
                bad = int(np.flatnonzero((a < lo) | (a > hi))[0])
                raise ValueError(f"control {name} must be in [{lo:g}, {hi:g}]; snake {bad} has {float(a[bad])!r}")
            out.append(a)
        return out


@dataclass(frozen=True)
class StepOutput:
    """What one control interval produces, per snake (batch axis last).

    x: (3, n+1, B) final node positions; com, com_velocity: (3, B); heading: (B,) angle of
    the tail-to-head vector in the x-y plane [rad]; contact_lateral / contact_vertical:
    (n, B) contact force per element averaged over the interval [N]; com_track: (K, 3, B)
    and mid_forces: (K, 2, B) (net lateral, vertical contact force on the central 20 % of
    the body) sampled K = samples_per_period times per period; finite: (B,) bool;
    fail_time (B,) [s] (NaN while alive); fail_reason: list of str; off_ground: (B,).
    """

    x: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    heading: np.ndarray
    contact_lateral: np.ndarray
    contact_vertical: np.ndarray
    contact_lateral_last: np.ndarray
    contact_vertical_last: np.ndarray
    com_track: np.ndarray
    com_velocity_track: np.ndarray
    mid_forces: np.ndarray
    finite: np.ndarray
    fail_time: np.ndarray
    fail_reason: list
    off_ground: np.ndarray
    sensed_forces: np.ndarray | None = None
    hhat: np.ndarray | None = None
    H: np.ndarray | None = None


def block_width(batch: int, threads: int | None = None, precision: str = "float64") -> int:
    """Snakes per parallel block: enough blocks for every thread, at most ``engine.LANES``
    (``engine.LANES_FLOAT32`` in single precision)."""
    threads = threads or numba.get_num_threads()
    cap = engine.LANES_FLOAT32 if precision == "float32" else engine.LANES
    return int(max(1, min(cap, math.ceil(batch / threads))))


def interval_steps(model: RodModel, duration: float | None) -> tuple[float, int, int]:
    """(duration [s], its time steps, steps per recorded sample) of a control interval of
    ``duration`` (default one period), or a clear error where it is not a whole number of both."""
    spec = model.spec
    duration = spec.period if duration is None else float(duration)
    n_steps = duration / spec.dt
    if not math.isfinite(n_steps) or n_steps < 1 or abs(n_steps - round(n_steps)) > 1e-6 * max(n_steps, 1):
        raise ValueError(f"duration {duration!r} s must be a positive whole number of steps dt = {spec.dt:g} s")
    n_steps = int(round(n_steps))
    sample_every = spec.steps_per_period // spec.samples_per_period
    if n_steps % sample_every:
        raise ValueError(f"duration {duration} s must be a whole number of sampling intervals "
                         f"({sample_every * spec.dt:g} s)")
    return duration, n_steps, sample_every


def advance_resident(model: RodModel, batch, host_state: RodState, control: Control,
                     duration: float | None = None):
    """Advance a :class:`snakenav.rod.cuda_engine.ResidentBatch` (the batch's state on the GPU)
    by ``duration`` (default one period); returns its :class:`~snakenav.rod.cuda_engine.IntervalSummary`.

    ``host_state`` is the host mirror of the batch (only its shape and sensor presence are read
    here).  The full state and outputs stay on the device (``batch.download``, ``batch.outputs``).
    """
    duration, n_steps, sample_every = interval_steps(model, duration)
    B = batch.batch
    if host_state.batch != B:
        raise ValueError(f"host state has {host_state.batch} snakes, the device batch {B}")
    sensing, Ks = _sensing_bundle(model, host_state, n_steps, B, duration)
    ctrl = EngineControl(*control.arrays(B))
    return batch.advance(ctrl, sensing, n_steps // sample_every, Ks, n_steps, sample_every)


_ENGINE_LOADED: set = set()  # the CPU driver's specializations (ground, precision) used in this process


def advance(model: RodModel, state: RodState, control: Control,
            duration: float | None = None, lanes: int | None = None,
            backend: str | None = None) -> tuple[RodState, StepOutput]:
    """Advance every snake of ``state`` by ``duration`` seconds (default: one period T).

    One compiled call; no Python runs inside the time-step loop.  Returns a new state (the
    input is not modified) and the interval's outputs.  ``backend``: "cpu" (the numba CPU
    driver, ``lanes`` snakes per SIMD block) or "cuda" (the numba-cuda driver, one GPU
    thread per snake); None: :func:`get_backend`.
    """
    backend = get_backend() if backend is None else check_backend(backend)
    duration, n_steps, sample_every = interval_steps(model, duration)
    if state.x.shape[1] != model.n_elem + 1:
        raise ValueError(f"state has {state.x.shape[1] - 1} elements, model has {model.n_elem}")
    B = state.batch
    st = state.copy()
    lat, lat_ph, lift, phase, head, gain = control.arrays(B)
    n = model.n_elem
    K = n_steps // sample_every
    sensing, Ks = _sensing_bundle(model, st, n_steps, B, duration)
    out = engine_outputs(K, Ks, n, B)
    ctrl = EngineControl(lat, lat_ph, lift, phase, head, gain)
    if backend == "cuda":
        from .cuda_engine import engine_for  # noqa: PLC0415

        engine_for(model).advance(engine_state(st), ctrl, sensing, out, n_steps, sample_every)
        return st, step_output(model, st, out, duration)
    ground = "mesh" if model.ground.mesh is not None else "plane"  # one compiled specialization each
    kind = (ground, model.precision)  # and one driver per precision
    driver = engine.driver_for(model.precision)
    first = kind not in _ENGINE_LOADED  # not yet in this process: a cache load or a compile
    if first:
        tqdm = require("tqdm", "tqdm")

        what = f"{'meshes' if ground == 'mesh' else 'planes'}" + (", float32" if model.precision == "float32" else "")
        tqdm.write(f"snakenav: loading the compiled engine for {what} (the "
                   "first run after an install or an update compiles it, about half a minute; later runs load it "
                   "from the cache in seconds)", file=sys.stderr)
        t_load = time.perf_counter()
        misses0 = sum(driver.stats.cache_misses.values())
    engine.advance_cpu(model.bundle, model.ground_arrays, engine_state(st), ctrl, sensing, out,
                       n_steps, sample_every, lanes or block_width(B, precision=model.precision))
    if first:
        _ENGINE_LOADED.add(kind)
        took = time.perf_counter() - t_load
        # numba's own count: no guess by time
        compiled = sum(driver.stats.cache_misses.values()) > misses0
        tqdm.write(f"snakenav: engine ready in {took:.1f} s" + (" (compiled and cached)" if compiled else
                                                                 " (from the cache)"), file=sys.stderr)
    return st, step_output(model, st, out, duration)


def _sensing_bundle(model: RodModel, st: RodState, n_steps: int, B: int, duration: float):
    """The engine's sensing bundle for an interval of ``n_steps`` (placeholder arrays when the
    model does not sense) and the number of sensing samples it records."""
    spec = model.spec
    sens = model.sensing
    if sens is None:
        dummy = np.zeros((2, 1, B))
        return EngineSensing(False, 1, 1.0, 0.0, math.inf, 0.0, dummy, dummy, np.zeros((2, N_BASIS, B)),
                             np.zeros((2, B)), np.zeros(B, np.int64), np.zeros(B, np.int64)), 0
    if st.sensors is None:
        raise ValueError("the model senses but the state has no sensor state: build it with init_state")
    sense_every = int(round(sens.update_dt / spec.dt))
    if n_steps % sense_every:
        raise ValueError(f"duration {duration} s must be a whole number of sensing updates "
                         f"({sens.update_dt:g} s)")
    ss = st.sensors
    eta0, tau, eta_min = sens.eta_schedule
    return EngineSensing(True, sense_every, float(sens.sigma_w), float(eta0), float(tau), float(eta_min),
                         ss.theta, ss.omega, ss.r, ss.hhat, ss.seed, ss.count), n_steps // sense_every


def step_output(model: RodModel, st: RodState, out: EngineOutputs, duration: float) -> StepOutput:
    """The :class:`StepOutput` of an interval from the state after it and the engine's outputs."""
    sens = model.sensing
    com, mid, c_last, c_mean, off, sense_samples, H_acc = out
    finite = st.alive.astype(bool)
    mass = model.mass
    com_now = np.einsum("i,cib->cb", mass, st.x) / mass.sum()
    vel_now = np.einsum("i,cib->cb", mass, st.v) / mass.sum()
    out = StepOutput(
        x=st.x.copy(), com=com_now, com_velocity=vel_now, heading=heading_of(st.x[:, -1, :], st.x[:, 0, :]),
        contact_lateral=c_mean[0], contact_vertical=c_mean[1],
        contact_lateral_last=c_last[0], contact_vertical_last=c_last[1],
        com_track=com[:, :3], com_velocity_track=com[:, 3:], mid_forces=mid,
        finite=finite, fail_time=st.fail_time.copy(),
        fail_reason=[FAIL_NAMES[int(c)] for c in st.fail_code], off_ground=off,
        sensed_forces=sense_samples[:, :2] if sens is not None else None,
        hhat=sense_samples[:, 2:] if sens is not None else None,
        H=H_acc / duration if sens is not None else None)
    return out
