"""Tests of the coupled-oscillator FPF (snakenav.sensing).

Signals are in N, times in s. The test signal is y(t) = a0 + a1 sin(2 pi t/T) + a2 sin(4 pi t/T + 0.3)
with (a0, a1, a2) = (0.3, 0.5, 0.25) N, T = 1 s; the zero-mean part has RMS 0.395 N. The basis
[1, sin, sin 2, cos 2, sin 3, cos 3] (the lab's plus a constant mode and a third harmonic) represents the mean, so hhat is compared
with y itself.
hhat_history[n] is the estimate after assimilating sample n, i.e. of y at t_{n+1} = (n+1) dt.
"""

import math
import re
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

try:
    from snakenav import sensing
except ImportError:  # package not installed: run from the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src"))
    from snakenav import sensing

from snakenav.sensing import (
    FPFSpec,
    cycle_average,
    fpf_init,
    fpf_update_batch,
    fpf_update_lane,
    gaussian,
    order_parameter,
    run_fpf,
)

PERIOD = 1.0
A0, A1, A2 = 0.3, 0.5, 0.25
SIGNAL_RMS = math.sqrt(A1**2 / 2 + A2**2 / 2)


def periodic_signal(n_steps, dt, n_groups, batch):
    """(samples (n_steps, G, B) at t_n, target y (n_steps,) at t_{n+1})."""
    t = np.arange(n_steps + 1) * dt
    y = A0 + A1 * np.sin(2 * np.pi * t / PERIOD) + A2 * np.sin(4 * np.pi * t / PERIOD + 0.3)
    samples = np.ascontiguousarray(np.broadcast_to(y[:-1, None, None], (n_steps, n_groups, batch)))
    return samples, y[1:]


def rms_error(hhat, target, n_last):
    return np.sqrt(((hhat[-n_last:] - target[-n_last:, None, None]) ** 2).mean(axis=0))


@pytest.fixture(scope="module")
def clean_run():
    spec = FPFSpec(seed=0)
    n_steps = int(round(20 * PERIOD / spec.update_dt))
    samples, target = periodic_signal(n_steps, spec.update_dt, 2, 8)
    hhat, state = run_fpf(spec, samples, noise=False)
    return spec, hhat, state, target


@pytest.mark.slow
def test_tracks_clean_signal(clean_run):
    """Noise-free dZ = y dt, default FPFSpec (filter step 0.01 s since the sensing fix), 2 groups x 8
    snakes. After 20 T the RMS error over the last period is below 0.10 N for every lane and
    0.06 N on average (measured over seeds 0-4: max 0.061, median 0.034 N; ~10 T are needed to
    synchronise from r = 0; measured at the former defaults, dt = 0.05 s and constant eta)."""
    spec, hhat, _, target = clean_run
    per = int(round(PERIOD / spec.update_dt))
    err = rms_error(hhat, target, per)
    assert err.max() < 0.10, err
    assert err.mean() < 0.06, err
    # Before synchronisation (first period) the estimate is still poor: the test can fail.
    assert rms_error(hhat[:per], target[:per], per).mean() > 0.3


def test_tracks_noisy_signal():
    """Default measurement noise sigma_w = 0.1 N s^0.5 (per-sample std 1 N at dt = 0.01 s, more
    than twice the signal), 16 snakes, 20 T. RMS error over the last 5 T: mean over lanes below
    0.30 N and every lane below 0.60 N (measured over seeds 0-4: median 0.22, max 0.47 N);
    hhat = 0 would score 0.395 N; the measured values are from the former dt = 0.05 s, constant eta)."""
    spec = FPFSpec(seed=3)
    n_steps = int(round(20 * PERIOD / spec.update_dt))
    samples, target = periodic_signal(n_steps, spec.update_dt, 2, 16)
    hhat, state = run_fpf(spec, samples, noise=True)
    err = rms_error(hhat, target, 5 * int(round(PERIOD / spec.update_dt)))
    assert err.mean() < 0.30, err
    assert err.max() < 0.60, err
    assert order_parameter(state.theta).min() > 0.9


def test_oscillators_synchronise(clean_run):
    """Kuramoto order parameter: about 1/sqrt(N) at start (below 0.35), above 0.9 for every lane
    after 20 T on the clean signal (measured min 0.975)."""
    spec, _, state, _ = clean_run
    start = order_parameter(fpf_init(spec, 2, 8).theta)
    assert start.max() < 0.35
    assert order_parameter(state.theta).min() > 0.9
    assert np.all((state.theta >= 0.0) & (state.theta < 2 * np.pi))


def test_cycle_average_of_tracked_signal(clean_run):
    """H = (1/T) int |hhat| dt over the last period is close to that of the target."""
    spec, hhat, _, target = clean_run
    h = cycle_average(hhat, spec.update_dt, PERIOD)
    expected = np.abs(target[-int(round(PERIOD / spec.update_dt)):]).mean()
    assert h.shape == (2, 8)
    np.testing.assert_allclose(h, expected, rtol=0.15)


# ---------------------------------------------------------------------------- determinism


def test_same_seed_is_bit_identical_different_seed_differs():
    spec = FPFSpec(seed=11, n_oscillators=20)
    samples, _ = periodic_signal(60, spec.update_dt, 2, 3)
    h1, s1 = run_fpf(spec, samples)
    h2, s2 = run_fpf(spec, samples)
    assert np.array_equal(h1, h2)
    assert np.array_equal(s1.theta, s2.theta) and np.array_equal(s1.r, s2.r)
    h3, _ = run_fpf(FPFSpec(seed=12, n_oscillators=20), samples)
    assert not np.allclose(h1, h3)


def test_init_is_seeded_and_in_range():
    spec = FPFSpec(seed=5)
    a, b = fpf_init(spec, 2, 4), fpf_init(spec, 2, 4)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.omega, b.omega)
    assert not np.array_equal(a.theta, fpf_init(FPFSpec(seed=6), 2, 4).theta)
    assert a.theta.shape == (2, 100, 4) and a.r.shape == (2, sensing.N_BASIS, 4)
    assert a.hhat.shape == (2, 4) and a.theta.flags.c_contiguous
    assert np.all((a.theta >= 0) & (a.theta < 2 * np.pi))
    omega0 = 2 * np.pi / spec.period
    assert np.all(np.abs(a.omega / omega0 - 1.0) <= spec.omega_spread)
    assert np.std(a.omega) > 0.3 * spec.omega_spread * omega0


def _batch_steps(spec, batch, n_steps, threads):
    state = fpf_init(spec, 2, batch)
    samples, _ = periodic_signal(n_steps, spec.update_dt, 2, batch)
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        eta0, tau, eta_min = spec.eta_schedule
        for n in range(n_steps):
            fpf_update_batch(state.theta, state.omega, state.r, state.hhat, samples[n],
                             spec.update_dt, spec.sigma_w, eta0, spec.seed, n, tau, eta_min)
    finally:
        numba.set_num_threads(old)
    return state


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_batch_does_not_depend_on_thread_count():
    spec = FPFSpec(seed=7, n_oscillators=30)
    one = _batch_steps(spec, 7, 40, 1)
    two = _batch_steps(spec, 7, 40, 2)
    for name in ("theta", "r", "hhat"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert np.any(one.r != 0.0)


def test_batch_matches_run_fpf_and_snake_is_independent_of_batch():
    """fpf_update_batch with counter = step equals run_fpf (noise on); snake b's noise key is
    sensor_key(seed, b) (stream g), so a lone snake with the same initial state gives the same result."""
    spec = FPFSpec(seed=9, n_oscillators=25)
    stepped = _batch_steps(spec, 3, 30, numba.get_num_threads())
    samples, _ = periodic_signal(30, spec.update_dt, 2, 3)
    hhat, ran = run_fpf(spec, samples)
    assert np.array_equal(stepped.theta, ran.theta) and np.array_equal(stepped.hhat, hhat[-1])
    full = fpf_init(spec, 2, 3)
    lone = sensing.FPFState(*(np.ascontiguousarray(a[..., :1]) for a in
                              (full.theta, full.omega, full.r, full.hhat)))
    _, lone_end = run_fpf(spec, samples[:, :, :1], state=lone)
    assert np.array_equal(lone_end.theta[..., 0], ran.theta[..., 0])


@pytest.mark.slow
def test_batch_noise_stream_layout():
    """One fpf_update_batch step equals fpf_update_lane with dZ = y dt + sigma_w sqrt(dt) xi,
    xi = gaussian(sensor_key(seed, b), g, counter), for every lane (the documented layout, the
    engine's)."""
    spec = FPFSpec(seed=4, n_oscillators=15)
    batched, single = fpf_init(spec, 2, 3), fpf_init(spec, 2, 3)
    for st in (batched, single):
        st.r[...] = 0.3
    y = np.array([[0.1, -0.2, 0.4], [0.5, 0.0, -0.3]])
    dt, counter = spec.update_dt, 17
    fpf_update_batch(batched.theta, batched.omega, batched.r, batched.hhat, y, dt, spec.sigma_w,
                     spec.learning_rate, spec.seed, counter)
    for g in range(2):
        for b in range(3):
            dZ = y[g, b] * dt + spec.sigma_w * math.sqrt(dt) * gaussian(int(sensing.sensor_key(spec.seed, b)), g,
                                                                        counter)
            _lane_steps(single.theta, single.omega, single.r, single.hhat, g, b, np.array([dZ]),
                        dt, spec.sigma_w, spec.learning_rate)
    assert np.array_equal(batched.theta, single.theta)
    assert np.array_equal(batched.r, single.r) and np.array_equal(batched.hhat, single.hhat)


# ---------------------------------------------------------------------------- gaussian


@numba.njit
def _draws(seed, stream, counter0, n):
    out = np.empty(n)
    for k in range(n):
        out[k] = gaussian(seed, stream, counter0 + k)
    return out


def test_gaussian_moments_and_independence():
    from scipy import stats

    n = 200_000
    z = _draws(1234, 0, 0, n)
    tol = 5.0 / math.sqrt(n)
    assert abs(z.mean()) < tol
    assert abs(z.var() - 1.0) < 5.0 * math.sqrt(2.0 / n)
    assert abs(stats.skew(z)) < 5.0 * math.sqrt(6.0 / n)
    assert abs(stats.kurtosis(z)) < 5.0 * math.sqrt(24.0 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-4
    # Lag-1 correlation along the counter and correlation across streams and seeds.
    assert abs(np.corrcoef(z[:-1], z[1:])[0, 1]) < tol
    assert abs(np.corrcoef(z, _draws(1234, 1, 0, n))[0, 1]) < tol
    assert abs(np.corrcoef(z, _draws(1235, 0, 0, n))[0, 1]) < tol
    assert abs(np.corrcoef(z[1:], _draws(1234, 0, 1, n - 1))[0, 1]) > 0.999  # same (s, c)


def test_gaussian_is_deterministic():
    a = _draws(42, 3, 10, 100)
    assert np.array_equal(a, _draws(42, 3, 10, 100))
    assert np.array_equal(a[5:], _draws(42, 3, 15, 95))
    assert a[0] == gaussian(42, 3, 10)  # also callable from Python, same value
    assert np.all(np.isfinite(_draws(0, 0, 0, 10_000)))


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize("field, value", [
    ("n_oscillators", 0), ("n_oscillators", -3), ("n_oscillators", 2.5),
    ("sigma_w", 0.0), ("sigma_w", -0.2), ("sigma_w", float("nan")), ("sigma_w", float("inf")),
    ("period", float("nan")), ("period", 0.0), ("update_dt", float("inf")), ("update_dt", -1.0),
    ("omega_spread", float("nan")), ("omega_spread", -0.1),
    ("learning_rate", float("nan")), ("learning_rate", float("-inf")), ("seed", -1),
    ("learning_time", 0.0), ("learning_time", float("nan")), ("learning_rate_min", -0.1),
    ("learning_rate_min", float("inf")),
])
def test_spec_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=re.escape(field)) as info:
        FPFSpec(**{field: value})
    assert repr(value) in str(info.value)


def test_spec_defaults_are_the_labs_but_sigma_w_step_and_schedule():
    """The lab's N, omega spread and initial eta = 1/s; sigma_w = 0.1 (lab 0.2); filter step 0.01 s
    (lab 0.05 s: at sigma_w = 0.1 one 0.05 s step kicks the phases by up to ~0.5 rad); eta decreasing
    as eta0 tau / (tau + t), tau = 5 s, floored at 0.4/s (a constant eta = 1/s keeps the weights
    noisy, ~sigma_w sqrt(eta / 2) each, and biases H upward; the floor lets H1 follow a change of
    ground within seconds). docs/sensing.md has the measurements."""
    spec = FPFSpec()
    assert (spec.n_oscillators, spec.omega_spread, spec.period, spec.sigma_w, spec.learning_rate,
            spec.learning_time, spec.learning_rate_min, spec.update_dt) == (100, 0.01, 1.0, 0.1, 1.0, 5.0, 0.4, 0.01)
    assert spec.eta_schedule == (1.0, 5.0, 0.4)
    assert FPFSpec(learning_time=None).eta_schedule == (1.0, math.inf, 0.4)
    assert FPFSpec(learning_rate=0.05).eta_schedule == (0.05, 5.0, 0.05)  # floor capped at eta0
    with pytest.raises(Exception):
        spec.sigma_w = 1.0  # frozen


def test_helpers_reject_bad_inputs():
    with pytest.raises(ValueError, match="signal"):
        run_fpf(FPFSpec(), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="finite"):
        run_fpf(FPFSpec(), np.full((5, 2, 1), np.nan))
    with pytest.raises(ValueError, match="whole number"):
        cycle_average(np.zeros((50, 2, 1)), 0.03, 1.0)
    with pytest.raises(ValueError, match="batch"):
        fpf_init(FPFSpec(), 2, 0)


# ---------------------------------------------------------------------------- oracle


def reference_step(theta, omega, r, dZ, dt, sigma_w, eta, ridge):
    """Slow NumPy FPF step of one lane, written from the equations (not from the kernel)."""
    phi = np.stack([np.ones_like(theta), np.sin(theta), np.sin(2 * theta), np.cos(2 * theta),
                    np.sin(3 * theta), np.cos(3 * theta)])  # (6, N)
    h = r @ phi
    hhat = h.mean()
    s, c = np.sin(theta), np.cos(theta)
    A = np.array([[np.mean(s * s), -np.mean(s * c)], [-np.mean(s * c), np.mean(c * c)]])
    rhs = np.array([np.mean((h - hhat) * c), np.mean((h - hhat) * s)])
    c1, c2 = np.linalg.solve(A + ridge * np.eye(2), rhs)
    K = -c1 * s + c2 * c
    dK = -c1 * c - c2 * s
    new_theta = np.mod(theta + omega * dt
                       + (K * (dZ - 0.5 * (h + hhat) * dt) + 0.5 * K * dK * dt) / sigma_w**2,
                       2 * np.pi)
    phi_new = np.stack([np.ones_like(new_theta), np.sin(new_theta), np.sin(2 * new_theta),
                        np.cos(2 * new_theta), np.sin(3 * new_theta), np.cos(3 * new_theta)])
    new_r = r + eta * (dZ - hhat * dt) * phi_new.mean(axis=1)
    return new_theta, new_r, new_r @ phi_new.mean(axis=1)


@numba.njit
def _lane_steps(theta, omega, r, hhat, g, b, dZs, dt, sigma_w, eta):
    out = np.empty(dZs.size)
    for k in range(dZs.size):
        out[k] = fpf_update_lane(theta, omega, r, hhat, g, b, dZs[k], dt, sigma_w, eta)
    return out


def test_lane_matches_numpy_reference():
    spec = FPFSpec(seed=21, n_oscillators=40)
    state = fpf_init(spec, 2, 3)
    rng = np.random.default_rng(0)
    state.r[...] = rng.normal(0.0, 0.5, size=state.r.shape)
    before = {k: getattr(state, k).copy() for k in ("theta", "r")}
    g, b, dt, sigma_w, eta = 1, 2, 0.05, 0.2, 1.3
    dZs = rng.normal(0.0, 0.3, size=6) * dt + sigma_w * math.sqrt(dt) * rng.normal(size=6)
    got = _lane_steps(state.theta, state.omega, state.r, state.hhat, g, b, dZs, dt, sigma_w, eta)

    theta, r = before["theta"][g, :, b].copy(), before["r"][g, :, b].copy()
    for k, dZ in enumerate(dZs):
        theta, r, hhat = reference_step(theta, state.omega[g, :, b], r, dZ, dt, sigma_w, eta,
                                        sensing.GAIN_RIDGE)
        assert abs(got[k] - hhat) < 1e-12
    np.testing.assert_allclose(state.theta[g, :, b], theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(state.r[g, :, b], r, rtol=0, atol=1e-12)
    assert state.hhat[g, b] == got[-1]
    assert np.max(np.abs(state.theta[g, :, b] - before["theta"][g, :, b])) > 1e-3
    # Other lanes are untouched.
    mask = np.ones(state.theta.shape, bool)
    mask[g, :, b] = False
    assert np.array_equal(state.theta[mask], before["theta"][mask])


def test_gain_is_finite_when_all_phases_coincide():
    """All phases equal makes the Galerkin matrix singular; the ridge keeps the step finite.
    Phases drifting below 0 are wrapped into [0, 2 pi)."""
    spec = FPFSpec(n_oscillators=10)
    state = fpf_init(spec, 1, 1)
    state.theta[...] = 0.01
    state.omega[...] = -2.0  # drifts below 0: must wrap to just under 2 pi
    state.r[...] = np.array([0.1, 0.5, 0.2, -0.1, 0.05, 0.02])[None, :, None]
    got = _lane_steps(state.theta, state.omega, state.r, state.hhat, 0, 0,
                      np.full(3, 0.02), 0.05, 0.2, 1.0)
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(state.theta))
    assert np.all((state.theta > 5.0) & (state.theta < 2 * np.pi))


# ---------------------------------------------------------------------------- helpers


def test_order_parameter_limits():
    same = np.full((2, 50, 3), 0.7)
    np.testing.assert_allclose(order_parameter(same), 1.0)
    spaced = np.broadcast_to(np.linspace(0, 2 * np.pi, 50, endpoint=False)[None, :, None], (2, 50, 3))
    np.testing.assert_allclose(order_parameter(spaced), 0.0, atol=1e-12)
    assert order_parameter(same).shape == (2, 3)


def test_cycle_average_uses_last_period():
    dt, period = 0.01, 1.0
    t = np.arange(300) * dt
    h = np.sin(2 * np.pi * t / period)
    h[:200] *= 5.0  # earlier cycles must not count
    got = cycle_average(h[:, None, None] * np.array([1.0, -2.0])[None, :, None], dt, period)
    np.testing.assert_allclose(got[:, 0], [2 / np.pi, 4 / np.pi], rtol=1e-3)


def test_learning_rate_schedule():
    """eta(t) = max(eta_min, eta0 tau / (tau + t)); run_fpf follows it (a constant eta differs)."""
    f = sensing.learning_rate_at.py_func
    assert f(1.0, 5.0, 0.1, 0, 0.01) == 1.0
    assert f(1.0, 5.0, 0.1, 500, 0.01) == pytest.approx(5.0 / 10.0)
    assert f(1.0, 5.0, 0.1, 10**6, 0.01) == 0.1
    assert f(1.0, math.inf, 0.1, 10**6, 0.01) == 1.0
    samples, _ = periodic_signal(300, 0.01, 1, 2)
    a, _ = run_fpf(FPFSpec(n_oscillators=20), samples)
    b, _ = run_fpf(FPFSpec(n_oscillators=20, learning_time=None), samples)
    assert np.array_equal(a[:1], b[:1]) and not np.allclose(a[-1], b[-1])


def test_the_engines_filter_equals_the_offline_filter_for_the_same_seeds():
    """One convention for state and noise: the engine's in-loop FPF (sensor seeds 0 .. B-1)
    and run_fpf on the forces the engine sensed give the same estimates and phases (to the
    rounding of the measurement's multiply-add, which the engine may fuse)."""
    from snakenav.config import SnakeSpec
    from snakenav.rod.interval import Control, advance
    from snakenav.rod.model import Ground, build_model
    from snakenav.rod.state import init_state

    for seed in (0, 3):
        spec = FPFSpec(seed=seed)
        model = build_model(SnakeSpec(n_elem=20), Ground(), sensing=spec)
        state = init_state(model, 3, heading=np.array([0.0, 1.0, 2.0]))
        start = fpf_init(spec, 2, 3)
        assert np.array_equal(state.sensors.theta, start.theta) and np.array_equal(state.sensors.omega, start.omega)
        end, out = advance(model, state, Control(np.array([0.0, 0.5, 1.0]), np.array([0.1, 0.4, 0.8])), duration=2.0)
        signal = np.ascontiguousarray(out.sensed_forces)  # (updates, 2, B): the mean forces the filter saw
        hhat, offline = run_fpf(spec, signal)
        np.testing.assert_allclose(hhat, out.hhat, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(offline.theta, end.sensors.theta, rtol=0, atol=1e-8)
        assert np.abs(out.hhat).max() > 0.01  # the filter really tracked a signal
