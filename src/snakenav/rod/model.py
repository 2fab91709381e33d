"""Model builder, batched state and the public ``advance`` of the rod engine.

``build_model(spec, ground) -> RodModel`` turns a :class:`~snakenav.config.SnakeSpec` into
the arrays the compiled loop reads; ``init_state(model, batch)`` places B straight snakes;
``advance(model, state, control, duration)`` returns the new state and the outputs of that
control interval.  State is data: frozen dataclasses of NumPy arrays, batch axis last.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numba
import numpy as np

from ..config import HeadRaiseSpec, LiftAmplificationSpec, SnakeSpec
from ..extras import require
from ..ground.contact import GROUND_MESH, GROUND_PLANE, EngineGround, Ground  # noqa: F401 -- re-exported
from ..jit import cuda_module
from ..sensing import N_BASIS, FPFSpec, fpf_init, sensor_key
from . import engine
from .bundles import (
    EngineControl,
    EngineModel,
    EngineOutputs,
    EngineSensing,
    engine_model,
    engine_outputs,
    engine_state,
)
from .engine import FAIL_NAMES

SHEAR_COEFFICIENT = 27.0 / 28.0  # Timoshenko shear correction for a circular section (Kaneko 1975)


def bspline_envelope(coeffs, s):
    """Cubic B-spline envelope beta(s), s in [0, 1] measured from the head.

    Clamped knots at linspace(0, 1, len(coeffs) - 2): the construction of PyElastica 1.0
    (``elastica.utils._bspline``), so that envelopes given as control coefficients mean the
    same thing in both codes.
    """
    c = np.asarray(coeffs, dtype=np.float64)
    deg = 3
    pts = np.linspace(0.0, 1.0, c.shape[0] - 2)
    knots = np.concatenate([np.full(deg, pts[0]), pts, np.full(deg, pts[-1])])
    BSpline = require("scipy.interpolate", "BSpline")  # scipy: slow to import, needed only here
    return BSpline(knots, c, deg, extrapolate=False)(np.asarray(s, dtype=np.float64))


@dataclass(frozen=True)
class RodModel:
    """Everything the compiled loop needs that is shared by the batch (n elements)."""

    spec: SnakeSpec
    ground: Ground
    rest_lengths: np.ndarray      # (n,) [m]
    rest_voronoi: np.ndarray      # (n-1,) [m]
    mass: np.ndarray              # (n+1,) node masses [kg]
    inertia: np.ndarray           # (3, n) mass second moments rho I l0 [kg m^2]
    shear_matrix: np.ndarray      # (3, n) diagonal of S [N]
    bend_matrix: np.ndarray       # (3, n-1) diagonal of B [N m^2]
    rot_rate: np.ndarray          # (3, n) rotational dissipation rates [1/s]
    s_head: np.ndarray            # (n-1,) arc length of interior nodes from the head / L
    beta_lateral: np.ndarray      # (n-1,) [N m]
    beta_vertical: np.ndarray     # (n-1,) [N m]
    ground_arrays: EngineGround   # the engine's ground bundle
    node_force: np.ndarray        # (3, n+1) constant external force per node [N]
    clamp_tail: bool              # tail node and first element held fixed
    sensing: FPFSpec | None = None  # coupled-oscillator sensing of mid-body contact forces
    head_raise: HeadRaiseSpec = HeadRaiseSpec()  # the head-raising input's profiles
    raise_torque: np.ndarray | None = None   # (n-1,) raising couple at full activation [N m]
    raise_lateral: np.ndarray | None = None  # (n-1,) 1 - alpha(s) at full activation
    lift_amplification: LiftAmplificationSpec = LiftAmplificationSpec()
    lift_extra: np.ndarray | None = None  # (n-1,) extra vertical envelope per unit (zeta - 1) [N m]
    lift_cap: np.ndarray | None = None    # (n-1,) most vertical envelope the gain reaches [N m]
    raise_vertical: np.ndarray | None = None  # (n-1,) 1 - the vertical wave's factor at full head raising
    bundle: EngineModel | None = None  # the engine's model bundle (set by build_model)

    @property
    def n_elem(self) -> int:
        return self.rest_lengths.shape[0]


def build_model(spec: SnakeSpec | None = None, ground: Ground | None = None,
                node_force=None, clamp_tail: bool = False, sensing: FPFSpec | None = None,
                head_raise: HeadRaiseSpec | None = None,
                lift_amplification: LiftAmplificationSpec | None = None) -> RodModel:
    """Model arrays for ``spec`` on ``ground``.

    ``node_force`` (3, n+1) [N] adds a constant external force per node and ``clamp_tail``
    holds the tail node and the first element's frame fixed (for validation loads such as
    the cantilever).  ``sensing`` runs two coupled-oscillator FPF groups per snake inside the
    loop on the net lateral and vertical contact force of the central 20 % of the body; its
    ``update_dt`` must be a whole number of time steps.
    """
    spec = spec or SnakeSpec()
    if sensing is not None:
        k = sensing.update_dt / spec.dt
        if abs(k - round(k)) > 1e-9 * k or round(k) < 1:
            raise ValueError(f"sensing update_dt = {sensing.update_dt:g} s is not a whole number of time "
                             f"steps dt = {spec.dt:g} s")
        steps = spec.steps_per_period
        if steps % round(k):
            raise ValueError(f"sensing update_dt = {sensing.update_dt:g} s must divide the period "
                             f"{spec.period:g} s")
    ground = ground or Ground()
    n = spec.n_elem
    rho = spec.density
    l0 = np.full(n, spec.length / n)
    D0 = 0.5 * (l0[1:] + l0[:-1])
    A = math.pi * spec.radius**2
    I1 = A * A / (4.0 * math.pi)
    I = np.array([I1, I1, 2.0 * I1])
    mass = np.zeros(n + 1)
    mass[:-1] += 0.5 * rho * A * l0
    mass[1:] += 0.5 * rho * A * l0
    J = rho * l0[None, :] * I[:, None]
    G = spec.G
    S = np.empty((3, n))
    S[0] = S[1] = SHEAR_COEFFICIENT * G * A
    S[2] = spec.youngs_modulus * A
    Bm = np.empty((3, n - 1))
    Bm[0] = Bm[1] = spec.youngs_modulus * I1
    Bm[2] = G * I[2]
    # Rayleigh dissipation with equal translational and rotational coefficients per unit
    # length: dv/dt = -nu v, dw/dt = -nu (m_e / J) w (Gazzola et al. 2018; PyElastica's
    # AnalyticalLinearDamper with a damping constant)
    m_e = rho * A * l0
    if spec.rotational_damping is None:
        rot_rate = spec.damping * m_e[None, :] / J
    else:
        rot_rate = np.full((3, n), float(spec.rotational_damping))
    s_head = 1.0 - np.arange(1, n) / n
    beta_l = bspline_envelope(spec.lateral_coeffs, s_head)
    beta_v = bspline_envelope(spec.vertical_coeffs, s_head)
    nf = np.zeros((3, n + 1)) if node_force is None else np.ascontiguousarray(node_force, dtype=np.float64)
    if nf.shape != (3, n + 1) or not np.all(np.isfinite(nf)):
        raise ValueError(f"node_force must be a finite (3, {n + 1}) array, got shape {nf.shape}")
    hr = head_raise or HeadRaiseSpec()
    raise_torque, raise_lateral, raise_vertical = hr.profiles(s_head, spec.length,
                                                              mass.sum() * spec.gravity / spec.length)
    la = lift_amplification or LiftAmplificationSpec()
    lift_extra, lift_cap = la.profiles(beta_v)
    model = RodModel(spec, ground, l0, D0, mass, J, S, Bm, rot_rate, s_head, beta_l, beta_v,
                     ground.arrays(), nf, bool(clamp_tail), sensing, hr, raise_torque, raise_lateral,
                     la, lift_extra, lift_cap, raise_vertical)
    return replace(model, bundle=engine_model(model))


@dataclass(frozen=True)
class SensorState:
    """FPF sensing state of B snakes (batch axis last), two groups: lateral (0), vertical (1).

    theta, omega: (2, N, B) oscillator phases [rad] and frequencies [rad/s]; r: (2, M, B)
    observation weights [N]; hhat: (2, B) group estimates [N]; seed: (B,) per-snake noise
    seed; count: (B,) FPF updates done (the noise counter).
    """

    theta: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    hhat: np.ndarray
    seed: np.ndarray
    count: np.ndarray

    def map(self, fn) -> "SensorState":
        return SensorState(*(fn(a) for a in (self.theta, self.omega, self.r, self.hhat, self.seed,
                                             self.count)))

    @staticmethod
    def stack(parts) -> "SensorState":
        names = ("theta", "omega", "r", "hhat", "seed", "count")
        return SensorState(*(np.ascontiguousarray(np.concatenate([getattr(p, k) for p in parts], axis=-1))
                             for k in names))

    @staticmethod
    def init(spec: FPFSpec, seeds) -> "SensorState":
        """The two groups' initial state of :func:`snakenav.sensing.fpf_init` (phases and
        frequencies drawn per snake from ``default_rng([spec.seed, seed_b])``, so a snake's
        sensors do not depend on its batch) and the noise keys ``sensor_key(spec.seed, seed_b)``:
        the offline filter's convention, so both give the same numbers for the same seeds."""
        seeds = np.asarray(seeds, dtype=np.int64)
        B = seeds.shape[0]
        st = fpf_init(spec, 2, B, seeds)
        return SensorState(st.theta, st.omega, st.r, st.hhat, sensor_key(spec.seed, seeds).astype(np.int64),
                           np.zeros(B, np.int64))


@dataclass(frozen=True)
class RodState:
    """A batch of B rods.

    x, v: (3, n+1, B) node positions [m] and velocities [m/s]; Q: (9, n, B) directors
    (rows d1, d2, d3 flattened row-major); w: (3, n, B) angular velocities in the local
    frame [rad/s]; time: (B,) time since the snake's reset [s]; alive: (B,) 1 until a
    blow-up freezes the snake; fail_time (B,) [s] and fail_code (B,) say when and why.
    """

    x: np.ndarray
    v: np.ndarray
    Q: np.ndarray
    w: np.ndarray
    time: np.ndarray
    alive: np.ndarray
    fail_time: np.ndarray
    fail_code: np.ndarray
    sensors: SensorState | None = None

    @property
    def batch(self) -> int:
        return self.x.shape[2]

    def _map(self, fn) -> "RodState":
        arrays = (fn(a) for a in (self.x, self.v, self.Q, self.w, self.time, self.alive,
                                  self.fail_time, self.fail_code))
        return RodState(*arrays, sensors=None if self.sensors is None else self.sensors.map(fn))

    def copy(self) -> "RodState":
        return self._map(lambda a: np.array(a, copy=True))

    def select(self, idx) -> "RodState":
        """The snakes ``idx`` as a new batch."""
        idx = np.atleast_1d(np.asarray(idx))
        return self._map(lambda a: np.ascontiguousarray(a[..., idx]))

    @staticmethod
    def stack(states) -> "RodState":
        names = ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code")
        cat = lambda arrays: np.ascontiguousarray(np.concatenate(arrays, axis=-1))  # noqa: E731
        sensors = None
        if states[0].sensors is not None:
            sensors = SensorState.stack([s.sensors for s in states])
        return RodState(*(cat([getattr(s, k) for s in states]) for k in names), sensors=sensors)


def init_state(model: RodModel, batch: int, tail=(0.0, 0.0), heading=0.0, seeds=None) -> RodState:
    """B straight snakes resting on the ground, tail at ``tail``, pointing along ``heading``.

    ``tail`` (2,) or (2, B) [m], ``heading`` scalar or (B,) [rad] from +x; ``seeds`` (B,) ints
    seed each snake's sensors (default 0..B-1) when the model senses.
    """
    if not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be a positive int, got {batch!r}")
    n = model.n_elem
    tail = np.broadcast_to(np.asarray(tail, dtype=np.float64).reshape(2, -1), (2, batch))
    heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), (batch,))
    if not (np.all(np.isfinite(tail)) and np.all(np.isfinite(heading))):
        raise ValueError("tail and heading must be finite")
    ch, sh = np.cos(heading), np.sin(heading)
    x = np.empty((3, n + 1, batch))
    x[0, 0], x[1, 0] = tail[0], tail[1]
    R = model.spec.radius
    rest = model.ground.rest_height  # a sphere of radius R resting on the ground (h + R on a plane)
    mesh = model.ground.mesh is not None
    x[2, 0] = rest(x[0, 0], x[1, 0], R)
    # lay the rod on the surface node by node: the horizontal step d is solved so that each
    # element keeps its rest length over uneven ground (fixed point, a few iterations); on a mesh
    # the element's centre is kept clear of the ground too (a rock between two nodes): the new
    # node rises to 2 rest(centre) - z_i where that is higher than its own resting height
    def next_node(i, d, sel):
        xn, yn = x[0, i, sel] + d * ch[sel], x[1, i, sel] + d * sh[sel]
        zn = rest(xn, yn, R)
        if mesh:
            zn = np.maximum(zn, 2.0 * rest(0.5 * (x[0, i, sel] + xn), 0.5 * (x[1, i, sel] + yn), R) - x[2, i, sel])
        return xn, yn, zn

    every = np.arange(batch)
    for i in range(n):
        l0 = model.rest_lengths[i]
        d = np.full(batch, l0)
        for _ in range(6):
            xn, yn, zn = next_node(i, d, every)
            d = np.sqrt(np.maximum(l0**2 - (zn - x[2, i]) ** 2, (0.2 * l0) ** 2))
        if mesh:
            # where the fixed point failed (a step higher than the element's horizontal reach, e.g.
            # a rock wall: it oscillates between the foot and the top), bisect for the horizontal
            # step whose chord has the rest length: the element climbs the step, steeply if need be
            chord = np.sqrt((xn - x[0, i]) ** 2 + (yn - x[1, i]) ** 2 + (zn - x[2, i]) ** 2)
            bad = np.flatnonzero(np.abs(chord / l0 - 1.0) > MAX_START_STRAIN)
            if bad.size:
                lo, hi = np.zeros(bad.size), np.full(bad.size, l0)
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    _, _, zm = next_node(i, mid, bad)
                    longer = np.hypot(mid, zm - x[2, i, bad]) >= l0
                    hi = np.where(longer, mid, hi)
                    lo = np.where(longer, lo, mid)
                xb, yb, zb = next_node(i, hi, bad)
                xn, yn, zn = xn.copy(), yn.copy(), zn.copy()
                xn[bad], yn[bad], zn[bad] = xb, yb, zb
        x[0, i + 1], x[1, i + 1], x[2, i + 1] = xn, yn, zn
    if mesh:
        strain = np.linalg.norm(np.diff(x, axis=1), axis=0) / model.rest_lengths[:, None]  # (n, B)
        bad = np.abs(strain - 1.0) > MAX_START_STRAIN
        if bad.any():
            i, b = (int(v[0]) for v in np.nonzero(bad.T)[::-1])
            raise ValueError(
                f"start pose of snake {b} (tail {tail[0, b]:.3f} {tail[1, b]:.3f} m, heading {heading[b]:.3f} rad): "
                f"the ground under it is too rough to lay the body straight (element {i} at "
                f"{100.0 * strain[i, b]:.0f} % of its rest length, e.g. across a rock edge); move the start")
    # frames along the chords: d3 = tangent, d1 = the up direction made normal to it
    t = np.diff(x, axis=1)
    t /= np.linalg.norm(t, axis=0, keepdims=True)
    up = np.zeros_like(t)
    up[2] = 1.0
    d1 = up - (t * up).sum(axis=0, keepdims=True) * t
    steep = np.linalg.norm(d1, axis=0) < 0.1  # an element climbing a step almost vertically
    if steep.any():  # its d1: the backward horizontal direction made normal to it
        back = -np.stack([np.broadcast_to(ch, (n, batch)), np.broadcast_to(sh, (n, batch)), np.zeros((n, batch))])
        d1b = back - (t * back).sum(axis=0, keepdims=True) * t
        d1 = np.where(steep[None], d1b, d1)
    d1 /= np.linalg.norm(d1, axis=0, keepdims=True)
    d2 = np.cross(t, d1, axis=0)
    Q = np.concatenate([d1, d2, t], axis=0)  # rows d1, d2, d3 flattened row-major
    sensors = None
    if model.sensing is not None:
        seeds = np.arange(batch) if seeds is None else np.broadcast_to(np.asarray(seeds), (batch,))
        sensors = SensorState.init(model.sensing, seeds)
    return RodState(
        x=x, v=np.zeros_like(x), Q=Q, w=np.zeros((3, n, batch)),
        time=np.zeros(batch), alive=np.ones(batch, dtype=np.int64),
        fail_time=np.full(batch, np.nan), fail_code=np.zeros(batch, dtype=np.int64), sensors=sensors)


# the paper's lift amplification peaks at 1 + 3 / (0.15 sqrt(2 pi)) = 8.98; the cap of
# LiftAmplificationSpec bounds the envelope whatever the gain
MAX_LIFT_GAIN = 20.0


# init_state on a mesh lays each element by a fixed point and, where that leaves its chord more
# than this far from the rest length (a step higher than the element's horizontal reach, e.g. a
# rock wall), by bisection of the horizontal step, so that the element climbs the step; a pose
# that still strains an element by more than this is refused (a spring-loaded kink blew up within
# 0.05 s).  The fixed point alone would refuse 28 % of the start poses drawn on the Mars scan;
# laid over their rock edges they run like the others (docs/terrains.md)
MAX_START_STRAIN = 0.1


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


BACKENDS = ("cpu", "cuda")
_backend = [os.environ.get("SNAKENAV_BACKEND", "cpu") or "cpu"]


def check_backend(name: str) -> str:
    """``name`` if it is an engine backend, else a clear error."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    return name


def set_backend(name: str) -> None:
    """Choose the engine backend of this process: "cpu" or "cuda" (checked to be usable now)."""
    check_backend(name)
    if name == "cuda":
        cuda_module()  # a clear error where CUDA cannot run
    _backend[0] = name
    os.environ["SNAKENAV_BACKEND"] = name  # worker processes inherit it


def get_backend() -> str:
    """The engine backend of this process (``set_backend``; default "cpu", or $SNAKENAV_BACKEND)."""
    return check_backend(_backend[0])


def block_width(batch: int, threads: int | None = None) -> int:
    """Snakes per parallel block: enough blocks for every thread, at most ``engine.LANES``."""
    threads = threads or numba.get_num_threads()
    return int(max(1, min(engine.LANES, math.ceil(batch / threads))))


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


_ENGINE_LOADED: set[str] = set()  # the CPU driver's specializations ("plane", "mesh") used in this process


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
    kind = "mesh" if model.ground.mesh is not None else "plane"  # one compiled specialization each
    first = kind not in _ENGINE_LOADED  # not yet in this process: a cache load or a compile
    if first:
        tqdm = require("tqdm", "tqdm")

        tqdm.write(f"snakenav: loading the compiled engine for {'meshes' if kind == 'mesh' else 'planes'} (the "
                   "first run after an install or an update compiles it, about half a minute; later runs load it "
                   "from the cache in seconds)", file=sys.stderr)
        t_load = time.perf_counter()
        misses0 = sum(engine.advance_blocks.stats.cache_misses.values())
    engine.advance_cpu(model.bundle, model.ground_arrays, engine_state(st), ctrl, sensing, out,
                       n_steps, sample_every, lanes or block_width(B))
    if first:
        _ENGINE_LOADED.add(kind)
        took = time.perf_counter() - t_load
        # numba's own count: no guess by time
        compiled = sum(engine.advance_blocks.stats.cache_misses.values()) > misses0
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


def heading_of(head, tail) -> np.ndarray:
    """Heading [rad] from +x of the tail-to-head chord, from head and tail positions (x, y, ...)."""
    return np.arctan2(head[1] - tail[1], head[0] - tail[0])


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


__all__ = ["set_backend", "get_backend", "BACKENDS", "Ground", "RodModel", "RodState", "SensorState", "Control", "StepOutput", "build_model", "init_state",
           "advance", "advance_resident", "interval_steps", "heading_of", "bspline_envelope", "engine"]
