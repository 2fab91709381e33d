"""Coupled-oscillator feedback particle filter (FPF) for contact-force sensing.

Each snake carries ``G`` independent groups (G = 2 for the snake: net lateral and net vertical
contact force on the central 20 % of the body) of ``N`` phase oscillators ``theta_i``. A group
estimates its scalar force signal ``y(t)`` from the noisy measurement increment
``dZ = y dt + sigma_w dW`` (Yang, Mehta & Meyn 2013; Tilton et al. 2013):

    d theta_i = omega_i dt + K(theta_i)/sigma_w^2 o (dZ - (h(theta_i) + hhat)/2 dt)   (Stratonovich)

with the observation model ``h(theta) = r . phi(theta)`` on a Fourier basis ``phi`` whose
weights ``r`` are learned online (Wang, Taghvaei & Mehta 2020), ``hhat = <h>`` the group mean
and ``K`` the Galerkin gain on {cos theta, sin theta}. The paper's sensory output is the cycle
average ``H = (1/T) int |hhat| dt`` (`cycle_average`).

Layout: every state array has the snake (batch) axis LAST and is C-contiguous, so one lane
(group g of snake b) is ``theta[g, :, b]`` and a GPU thread per snake reads coalesced memory.

Kernels (`gaussian`, `fpf_update_lane`) are scalar numba functions that allocate nothing and
touch no Python objects, so the same source can be compiled by numba-cuda; the rod engine calls
`fpf_update_lane` from inside its own compiled loop every ``update_dt`` of simulated time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .validation import check_real

__all__ = [
    "BASIS_HARMONICS",
    "BASIS_IS_COSINE",
    "N_BASIS",
    "GAIN_RIDGE",
    "FPFSpec",
    "FPFState",
    "fpf_init",
    "gaussian",
    "basis_function",
    "fpf_update_lane",
    "learning_rate_at",
    "fpf_update_batch",
    "run_fpf",
    "order_parameter",
    "cycle_average",
]

# Fourier basis of the observation model, phi_m(theta) = cos(k_m theta) if BASIS_IS_COSINE[m]
# else sin(k_m theta), with k_m = BASIS_HARMONICS[m]. The lab's fork uses
# phi = [sin theta, sin 2 theta, cos 2 theta]: the fundamental needs only sin theta because
# the oscillator phase itself absorbs the fundamental's phase. We add the constant mode
# (harmonic 0, cosine = 1): contact forces have large means (the vertical force carries the
# weight of the mid-body, ~0.4 N) and without it the filter tracks y - <y> at best, and fails
# to track the oscillation when the mean is large (RMS error 0.44 N at a mean of 1 N; 0.04 N
# with the constant mode).  The third harmonic lets H1 follow the lateral contact force's
# waveform (it lifts the anisotropic/isotropic H1 separation of the sweep, docs/sensing.md).
# The kernels are general in M_h: edit both tuples together.
# They are compile-time constants of the kernels.
BASIS_HARMONICS = (0, 1, 2, 2, 3, 3)
BASIS_IS_COSINE = (1, 0, 0, 1, 0, 1)
N_BASIS = len(BASIS_HARMONICS)

# Tikhonov term added to the diagonal of the 2x2 Galerkin matrix A. trace(A) = 1 always, so
# det(A + lambda I) >= lambda: this bounds the gain when all phases coincide (A singular) and
# changes c by a relative O(lambda / det A) otherwise (det A = 1/4 for uniform phases).
GAIN_RIDGE = 1e-9

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class FPFSpec:
    """Parameters of one coupled-oscillator FPF (shared by all groups and snakes).

    n_oscillators: N oscillators per group (>= 1).
    omega_spread: omega_i = omega0 (1 + omega_spread U[-1, 1]), omega0 = 2 pi / period [-].
    period: nominal signal period T [s].
    sigma_w: measurement-noise intensity, dZ = y dt + sigma_w dW [N s^0.5] (> 0).
    learning_rate: initial eta0 of the weight step r <- r + eta(t) (dZ - hhat dt) <phi> [1/s] (>= 0).
    learning_time: tau of the decreasing step eta(t) = max(learning_rate_min, eta0 tau / (tau + t)),
        t the time since the filter started [s] (> 0; None: constant eta = eta0). See
        `learning_rate_at`.
    learning_rate_min: floor of eta(t) [1/s] (>= 0; capped at learning_rate): it sets the filter's
        memory, about 2 / learning_rate_min, on a signal that changes (a new ground) at long times.
    update_dt: filter step used by the engine [s] (> 0).
    seed: initial phases/frequencies (numpy default_rng) and measurement noise (`gaussian`).
    """

    n_oscillators: int = 100
    omega_spread: float = 0.01
    period: float = 1.0
    sigma_w: float = 0.1
    learning_rate: float = 1.0
    learning_time: float | None = 5.0
    learning_rate_min: float = 0.4
    update_dt: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        n = self.n_oscillators
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise ValueError(f"n_oscillators must be an integer, got {n!r}")
        if n < 1:
            raise ValueError(f"n_oscillators must be >= 1, got {n!r}")
        spread = check_real("omega_spread", self.omega_spread)
        if spread < 0.0 or spread >= 1.0:
            raise ValueError(f"omega_spread must be in [0, 1), got {self.omega_spread!r}")
        for name in ("period", "sigma_w", "update_dt"):
            value = getattr(self, name)
            if check_real(name, value) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if check_real("learning_rate", self.learning_rate) < 0.0:
            raise ValueError(f"learning_rate must be >= 0, got {self.learning_rate!r}")
        if self.learning_time is not None and check_real("learning_time", self.learning_time) <= 0.0:
            raise ValueError(f"learning_time must be > 0 or None, got {self.learning_time!r}")
        if check_real("learning_rate_min", self.learning_rate_min) < 0.0:
            raise ValueError(f"learning_rate_min must be >= 0, got {self.learning_rate_min!r}")
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {s!r}")
        if not 0 <= s < 2**63:
            raise ValueError(f"seed must be in [0, 2**63), got {s!r}")

    @property
    def omega0(self) -> float:
        """Nominal angular frequency 2 pi / period [rad/s]."""
        return _TWO_PI / self.period

    @property
    def eta_schedule(self) -> tuple[float, float, float]:
        """(eta0, tau, eta_min) for the kernels; tau = inf for a constant rate [1/s, s, 1/s]."""
        tau = math.inf if self.learning_time is None else float(self.learning_time)
        return float(self.learning_rate), tau, min(float(self.learning_rate_min), float(self.learning_rate))


@dataclass(frozen=True)
class FPFState:
    """FPF state of G groups x B snakes (arrays are updated in place by the kernels).

    theta: (G, N, B) oscillator phases in [0, 2 pi) [rad].
    omega: (G, N, B) intrinsic angular frequencies [rad/s].
    r: (G, M_h, B) observation-model weights [N] (units of the signal).
    hhat: (G, B) group-mean estimate <r . phi(theta)> [N]; written by each update.
    """

    theta: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    hhat: np.ndarray

    @property
    def n_groups(self) -> int:
        return self.theta.shape[0]

    @property
    def batch(self) -> int:
        return self.theta.shape[2]


#: The noise key of snake b's sensors: sensor seed + spec seed x KEY_STRIDE (sensor_key).
KEY_STRIDE = 1_000_003


def sensor_key(spec_seed, sensor_seed):
    """The noise key of a snake's sensors (the ``seed`` of :func:`gaussian`), one convention
    for the engine and the offline filter: ``sensor_seed + spec_seed * KEY_STRIDE`` (int64);
    group g's noise at update n is ``gaussian(key, g, n)``."""
    return np.asarray(sensor_seed, dtype=np.int64) + np.int64(spec_seed) * np.int64(KEY_STRIDE)


def fpf_init(spec: FPFSpec, n_groups: int, batch: int, seeds=None) -> FPFState:
    """Initial state: theta ~ U[0, 2 pi), omega_i = omega0 (1 + spread U[-1, 1]), r = 0.

    Snake b's phases and then frequencies are drawn from ``default_rng([spec.seed, seeds[b]])``
    (default seeds: 0 .. batch-1), so a snake's sensors do not depend on its batch, and the
    engine's sensors (snakenav.rod.state.SensorState.init, two groups) start in the same state
    as this filter's for the same seeds.  hhat = 0 (consistent with r = 0).
    """
    for name, value in (("n_groups", n_groups), ("batch", batch)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    seeds = np.arange(batch) if seeds is None else np.broadcast_to(np.asarray(seeds, dtype=np.int64), (batch,))
    N = spec.n_oscillators
    theta = np.empty((n_groups, N, batch))
    omega = np.empty((n_groups, N, batch))
    for b, sd in enumerate(seeds):
        rng = np.random.default_rng([spec.seed, int(sd)])
        theta[..., b] = rng.uniform(0.0, _TWO_PI, size=(n_groups, N))
        omega[..., b] = spec.omega0 * (1.0 + spec.omega_spread * rng.uniform(-1.0, 1.0, size=(n_groups, N)))
    r = np.zeros((n_groups, N_BASIS, batch))
    hhat = np.zeros((n_groups, batch))
    return FPFState(theta, omega, r, hhat)


# --------------------------------------------------------------------------------------------
# Counter-based Gaussian numbers: N(0, 1) as a pure function of (seed, stream, counter), so a
# parallel loop gives the same numbers whatever the thread schedule (cf. Philox / Random123).
# --------------------------------------------------------------------------------------------

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_SECOND = np.uint64(0xD1B54A32D192ED03)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV_2_53 = 1.0 / 9007199254740992.0


@numba.njit(inline="always")
def _splitmix64(x):
    """splitmix64 step (Steele, Lea & Flood 2014): a bijective 64-bit mix of x + golden gamma."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@numba.njit(inline="always")
def gaussian(seed, stream, counter):
    """Standard normal float64 that depends only on the integers (seed, stream, counter).

    key = mix(mix(mix(seed) ^ stream) ^ counter); two 53-bit uniforms u1 in (0, 1], u2 in
    [0, 1) from mix(key) and mix(key ^ c); Box-Muller z = sqrt(-2 ln u1) cos(2 pi u2).
    Integers are reinterpreted as uint64 (two's complement).
    """
    key = _splitmix64(np.uint64(seed))
    key = _splitmix64(key ^ np.uint64(stream))
    key = _splitmix64(key ^ np.uint64(counter))
    x1 = _splitmix64(key)
    x2 = _splitmix64(key ^ _SECOND)
    u1 = (np.float64(x1 >> _S11) + 1.0) * _INV_2_53
    u2 = np.float64(x2 >> _S11) * _INV_2_53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


# --------------------------------------------------------------------------------------------
# FPF kernels
# --------------------------------------------------------------------------------------------


@numba.njit(inline="always")
def basis_function(m, theta):
    """phi_m(theta) of the module basis (BASIS_HARMONICS, BASIS_IS_COSINE) [-]."""
    k = BASIS_HARMONICS[m]
    if BASIS_IS_COSINE[m] != 0:
        return math.cos(k * theta)
    return math.sin(k * theta)


@numba.njit(inline="always")
def learning_rate_at(eta0, tau, eta_min, n, dt):
    """Weight step size eta after n filter steps of dt [s]: max(eta_min, eta0 tau / (tau + n dt)) [1/s].

    A decreasing (Robbins-Monro) step: r becomes a running average over all the data seen so far
    (about t of memory at time t), so the measurement noise in r falls like 1/sqrt(t) instead of
    staying at sigma_w sqrt(eta0 / 2) as with a constant step; eta_min bounds the memory (about
    2 / eta_min) so that r still follows a signal that changes (a new ground). tau = inf: eta0.
    """
    if not (tau < math.inf):
        return eta0
    e = eta0 * tau / (tau + n * dt)
    return e if e > eta_min else eta_min


@numba.njit(inline="always", fastmath=False)
def fpf_update_lane(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta):
    """One FPF step of group g of snake b, in place on theta[g, :, b] and r[g, :, b].

    theta, omega: (G, N, B) [rad], [rad/s]; r: (G, M_h, B) [N]; hhat: (G, B) [N], output only
    (recomputed here from theta and r, never read). dZ = y dt + sigma_w dW over this step
    [N s]; dt [s]; sigma_w [N s^0.5]; eta [1/s]. Returns the new hhat[g, b] (also stored).

    Explicit (Ito) Euler step of the Stratonovich FPF, all terms from theta^n, r^n:
      h_i = r . phi(theta_i), hhat = <h_i>;
      Galerkin gain K = psi', psi = c1 cos + c2 sin:  A c = b with
        A = [[<sin^2>, -<sin cos>], [-<sin cos>, <cos^2>]] + GAIN_RIDGE I,
        b = [<(h - hhat) cos>, <(h - hhat) sin>];
      K_i = -c1 sin theta_i + c2 cos theta_i, K'_i = -c1 cos theta_i - c2 sin theta_i;
      theta_i += omega_i dt + [K_i (dZ - (h_i + hhat) dt / 2) + K_i K'_i dt / 2] / sigma_w^2
        (the K K'/2 term is the Wong-Zakai correction of the Stratonovich product), wrapped
        to [0, 2 pi).
    Then the weights (gradient step on (y - hhat)^2 / 2, Wang, Taghvaei & Mehta 2020):
      r += eta (dZ - hhat^n dt) <phi(theta^{n+1})>,
    using the phases AFTER the phase update (a Lie splitting; this lets the average of phi be
    accumulated straight into r without a scratch array). Returned hhat = r^{n+1} .
    <phi(theta^{n+1})>, the estimate of y at the END of the step. From r = 0 and uniform phases
    the ensemble needs about 10 periods to synchronise at the default constants.
    """
    n = theta.shape[1]
    m_h = r.shape[1]
    inv_n = 1.0 / n
    # Pass 1: ensemble moments at theta^n.
    s_h = 0.0
    s_hc = 0.0
    s_hs = 0.0
    s_c = 0.0
    s_s = 0.0
    s_ss = 0.0
    s_cc = 0.0
    s_sc = 0.0
    for i in range(n):
        th = theta[g, i, b]
        sn = math.sin(th)
        cs = math.cos(th)
        h = 0.0
        for m in range(m_h):
            h += r[g, m, b] * basis_function(m, th)
        s_h += h
        s_hc += h * cs
        s_hs += h * sn
        s_c += cs
        s_s += sn
        s_ss += sn * sn
        s_cc += cs * cs
        s_sc += sn * cs
    h_mean = s_h * inv_n
    b1 = (s_hc - h_mean * s_c) * inv_n  # <(h - hhat) cos>
    b2 = (s_hs - h_mean * s_s) * inv_n  # <(h - hhat) sin>
    a11 = s_ss * inv_n + GAIN_RIDGE
    a22 = s_cc * inv_n + GAIN_RIDGE
    a12 = -s_sc * inv_n
    det = a11 * a22 - a12 * a12
    c1 = (a22 * b1 - a12 * b2) / det
    c2 = (a11 * b2 - a12 * b1) / det
    # Pass 2: phase update (uses r^n).
    inv_var = 1.0 / (sigma_w * sigma_w)
    for i in range(n):
        th = theta[g, i, b]
        sn = math.sin(th)
        cs = math.cos(th)
        h = 0.0
        for m in range(m_h):
            h += r[g, m, b] * basis_function(m, th)
        k = -c1 * sn + c2 * cs
        dk = -c1 * cs - c2 * sn
        th = th + omega[g, i, b] * dt + (k * (dZ - 0.5 * (h + h_mean) * dt) + 0.5 * k * dk * dt) * inv_var
        th = th - _TWO_PI * math.floor(th / _TWO_PI)
        if th >= _TWO_PI:  # rounding of a tiny negative angle
            th -= _TWO_PI
        theta[g, i, b] = th
    # Pass 3: weight update with <phi(theta^{n+1})>, and the new group mean.
    innovation = eta * (dZ - h_mean * dt)
    h_new = 0.0
    for m in range(m_h):
        acc = 0.0
        for i in range(n):
            acc += basis_function(m, theta[g, i, b])
        acc *= inv_n
        r_m = r[g, m, b] + innovation * acc
        r[g, m, b] = r_m
        h_new += r_m * acc
    hhat[g, b] = h_new
    return h_new


@numba.njit(inline="always")
def _noisy_lane(theta, omega, r, hhat, g, b, y, dt, sigma_w, eta, seed, counter, noise_scale):
    """Lane update with dZ = y dt + noise_scale sigma_w sqrt(dt) xi, xi = gaussian(key, g, counter),
    key = b + seed KEY_STRIDE (sensor_key: the engine's convention for sensor seeds 0 .. B-1)."""
    xi = gaussian(np.int64(b) + np.int64(seed) * np.int64(KEY_STRIDE), g, counter)
    dZ = y * dt + noise_scale * sigma_w * math.sqrt(dt) * xi
    return fpf_update_lane(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta)


@numba.njit(parallel=True)
def fpf_update_batch(theta, omega, r, hhat, y, dt, sigma_w, eta, seed, counter, tau=math.inf, eta_min=0.0):
    """One FPF step for every group g and snake b (prange over b), in place.

    y: (G, B) current signal [N]. Measurement dZ = y dt + sigma_w sqrt(dt) xi with
    xi = gaussian(sensor_key(seed, b), g, counter): the stream depends on (b, g) only, so a
    snake's noise does not change with the batch size; the caller must pass a new counter
    (e.g. the update index) at every call. Results do not depend on the thread count.
    The weight step is learning_rate_at(eta, tau, eta_min, counter, dt) (constant eta by default).
    """
    n_groups = theta.shape[0]
    batch = theta.shape[2]
    e = learning_rate_at(eta, tau, eta_min, counter, dt)
    for b in numba.prange(batch):
        for g in range(n_groups):
            _noisy_lane(theta, omega, r, hhat, g, b, y[g, b], dt, sigma_w, e, seed, counter, 1.0)


@numba.njit(parallel=True)
def _run_kernel(theta, omega, r, hhat, signal, dt, sigma_w, eta, tau, eta_min, seed, counter0, noise_scale, out):
    n_steps = signal.shape[0]
    n_groups = theta.shape[0]
    batch = theta.shape[2]
    for b in numba.prange(batch):
        for t in range(n_steps):
            e = learning_rate_at(eta, tau, eta_min, counter0 + t, dt)
            for g in range(n_groups):
                out[t, g, b] = _noisy_lane(theta, omega, r, hhat, g, b, signal[t, g, b], dt,
                                           sigma_w, e, seed, counter0 + t, noise_scale)


def run_fpf(spec: FPFSpec, signal, dt: float | None = None, *, noise: bool = True,
            state: FPFState | None = None, counter0: int = 0):
    """Run the FPF offline on a sampled signal.

    signal: (T_steps, G, B) force samples [N], one per filter step of dt [s] (default
    spec.update_dt). noise=True adds the measurement noise sigma_w dW (gaussian(sensor_key(
    spec.seed, b), g, counter0 + step)), exactly as `fpf_update_batch` and the engine; noise=False feeds
    dZ = y dt. state: start from a copy of this state instead of fpf_init(spec, G, B).
    The weight step follows spec's schedule (`learning_rate_at`) with n = counter0 + step, so
    counter0 is also the number of steps the given state has already done.
    Returns (hhat_history (T_steps, G, B) [N], final FPFState); hhat_history[n] is the
    estimate after assimilating sample n, i.e. of y at t_{n+1} = (n + 1) dt.
    """
    signal = np.ascontiguousarray(signal, dtype=np.float64)
    if signal.ndim != 3:
        raise ValueError(f"signal must have shape (T_steps, G, B), got {signal.shape}")
    if not np.all(np.isfinite(signal)):
        raise ValueError("signal must be finite")
    dt = spec.update_dt if dt is None else check_real("dt", dt)
    if dt <= 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    n_steps, n_groups, batch = signal.shape
    if state is None:
        state = fpf_init(spec, n_groups, batch)
    else:
        if state.theta.shape != (n_groups, spec.n_oscillators, batch):
            raise ValueError(f"state shape {state.theta.shape} does not match signal {signal.shape}")
        state = FPFState(state.theta.copy(), state.omega.copy(), state.r.copy(), state.hhat.copy())
    out = np.empty((n_steps, n_groups, batch))
    if n_steps == 0:
        return out, state
    eta0, tau, eta_min = spec.eta_schedule
    _run_kernel(state.theta, state.omega, state.r, state.hhat, signal, dt, spec.sigma_w,
                eta0, tau, eta_min, spec.seed, counter0, 1.0 if noise else 0.0, out)
    return out, state


def order_parameter(theta) -> np.ndarray:
    """Kuramoto order parameter |<exp(i theta)>| over oscillators: (G, N, B) -> (G, B) in [0, 1]."""
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim != 3:
        raise ValueError(f"theta must have shape (G, N, B), got {theta.shape}")
    return np.hypot(np.cos(theta).mean(axis=1), np.sin(theta).mean(axis=1))


def cycle_average(hhat_history, dt: float, period: float) -> np.ndarray:
    """H = (1/T) int_{t_end - T}^{t_end} |hhat| dt over the last period (rectangle rule).

    hhat_history: (T_steps, ...) samples every dt [s]; period T [s], must be a whole number of
    steps (to 1e-9 relative). Returns (...) [units of hhat].
    """
    h = np.asarray(hhat_history, dtype=np.float64)
    dt = check_real("dt", dt)
    period = check_real("period", period)
    if dt <= 0.0 or period <= 0.0:
        raise ValueError(f"dt and period must be > 0, got dt={dt!r}, period={period!r}")
    n = int(round(period / dt))
    if n < 1 or abs(n * dt - period) > 1e-9 * period:
        raise ValueError(f"period {period!r} is not a whole number of steps dt={dt!r}")
    if h.shape[0] < n:
        raise ValueError(f"history has {h.shape[0]} samples, fewer than one period ({n})")
    return np.abs(h[-n:]).sum(axis=0) * dt / period
