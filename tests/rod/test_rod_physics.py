"""Analytical validation of the rod engine (no actuation): statics, energy, time-step order."""

import math

import numpy as np
import pytest

from snakenav.config import SnakeSpec
from snakenav.rod.energy import energies
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

ZERO6 = (0.0,) * 6
NO_GROUND = Ground(height=-100.0)  # a plane far below: no contact
# every validation runs in both engine precisions; the tolerances that differ are stated per test
PRECISIONS = pytest.mark.parametrize("precision", ["float64", "float32"])


def free_state(model, batch=1):
    """Straight rods in the air, 100 m above NO_GROUND (init_state rests them on the ground)."""
    state = init_state(model, batch)
    state.x[2] += 100.0
    return state


def test_rod(n_elem=20, dt=1e-4, damping=0.0, length=0.3, radius=0.01, **kw):
    """A short, stiff, unactuated rod (rho = 1000, E = 1e6) for validation loads."""
    mass = 1000.0 * math.pi * radius**2 * length
    return SnakeSpec(length=length, radius=radius, mass=mass, n_elem=n_elem, dt=dt, damping=damping,
                     gravity=0.0, ramp_time=0.0, lateral_coeffs=ZERO6, vertical_coeffs=ZERO6, **kw)


test_rod.__test__ = False  # a helper, not a test


def tip_under_end_load(force, seconds=4.0, damping=8.0, precision="float64"):
    # strong translational damping to reach the static state quickly; the rotational rate
    # must stay moderate or it freezes the element frames (it scales with m_e / J = 4 / R^2)
    spec = test_rod(damping=damping, rotational_damping=20.0)
    nf = np.zeros((3, spec.n_elem + 1))
    nf[:, -1] = force
    model = build_model(spec, NO_GROUND, node_force=nf, clamp_tail=True, precision=precision)
    state = free_state(model)
    state, _ = advance(model, state, Control.constant(1), duration=seconds)
    return spec, state.x[:, -1, 0] - free_state(model).x[:, -1, 0], state


# per precision: (relative error of the stretch, off-axis tip motion [m], residual speed [m/s]);
# float32 evaluates the strain e - 1 = 3e-4 to ~2e-4 of itself, and its force rounding keeps the
# nodes moving at ~2e-5 m/s (measured 2.2e-5; float64 3e-8)
AXIAL_TOL = {"float64": (1e-3, 1e-9, 1e-6), "float32": (2e-3, 1e-7, 1e-4)}


@PRECISIONS
def test_axial_stretch_matches_FL_over_EA(precision):
    """Strain 3e-4: the model's finite-strain law n = EA (e - 1) with force n / e differs
    from F L / (E A) by a factor 1 / (1 - F / EA) = 1.0003 here."""
    F = 0.1
    rel, off_axis, speed = AXIAL_TOL[precision]
    spec, dtip, state = tip_under_end_load((F, 0.0, 0.0), seconds=3.0, precision=precision)
    A = math.pi * spec.radius**2
    expected = F * spec.length / (spec.youngs_modulus * A)
    print(f"{precision}: stretch {dtip[0] / expected - 1.0:.2e} rel, off-axis {abs(dtip[1]):.2e} {abs(dtip[2]):.2e} m, "
          f"speed {np.abs(state.v).max():.2e} m/s")
    assert dtip[0] == pytest.approx(expected, rel=rel)
    assert abs(dtip[1]) < off_axis and abs(dtip[2]) < off_axis
    assert np.abs(state.v).max() < speed  # settled


# (relative tip error, residual speed [m/s]); float32 measured: the same tip, 1.7e-5 m/s
CANTILEVER_TOL = {"float64": (1e-2, 1e-5), "float32": (1e-2, 1e-4)}


@PRECISIONS
def test_cantilever_tip_matches_FL3_over_3EI(precision):
    """Small deflection (tip moves ~1 % of L): Euler-Bernoulli within 1 % (shear adds ~0.1 %).

    The discrete clamp fixes node 0 and the frame of element 0, whose first curvature lives
    at node 1: the beam is clamped at the middle of element 0, so the bending length is
    L - l0/2 (without this, the discrete tip is 3/(2n) = 7.5 % stiffer at n = 20).
    """
    F = 2.6e-3
    rel, speed = CANTILEVER_TOL[precision]
    spec, dtip, state = tip_under_end_load((0.0, F, 0.0), seconds=6.0, precision=precision)
    I = math.pi * spec.radius**4 / 4.0
    bending_length = spec.length * (1.0 - 0.5 / spec.n_elem)
    expected = F * bending_length**3 / (3.0 * spec.youngs_modulus * I)
    assert 0.005 < expected / spec.length < 0.02
    print(f"{precision}: tip {dtip[1] / expected - 1.0:.2e} rel, speed {np.abs(state.v).max():.2e} m/s")
    assert dtip[1] == pytest.approx(expected, rel=rel)
    assert np.abs(state.v).max() < speed


def _free_vibration(spec, duration, precision="float64"):
    model = build_model(spec, NO_GROUND, precision=precision)
    state = free_state(model)
    s = np.linspace(0.0, 1.0, spec.n_elem + 1)
    v = state.v.copy()
    v[1, :, 0] = 0.2 * np.cos(2 * math.pi * s)  # a bending-like velocity field, zero momentum
    v[2, :, 0] = 0.1 * np.cos(3 * math.pi * s)
    state = type(state)(state.x, v, state.Q, state.w, state.time, state.alive, state.fail_time,
                        state.fail_code)
    return model, state


ENERGY_TOL = {"float64": 1e-3, "float32": 1e-3}  # most relative drift of the total energy (both: 3.7e-4)


@PRECISIONS
def test_energy_conserved_without_damping_over_many_periods(precision):
    """Undamped free vibration (~6 Hz bending) for 3 s: total energy stays within 0.1 %."""
    spec = test_rod(dt=1e-4)
    model, state = _free_vibration(spec, 3.0, precision)
    e0 = energies(model, state)["total"][0]
    history = []
    for _ in range(60):
        state, _ = advance(model, state, Control.constant(1), duration=0.05)
        history.append(energies(model, state)["total"][0])
    history = np.array(history)
    assert e0 > 0
    print(f"{precision}: energy drift {np.abs(history - e0).max() / e0:.2e}")
    assert np.abs(history - e0).max() / e0 < ENERGY_TOL[precision]
    # energy really moved between kinetic and elastic forms (the test is not trivially static)
    last = energies(model, state)
    assert last["bend"][0] > 0.05 * e0


def _bent_state(model, angle=0.6):
    """A rod bent into a planar arc (total turning ``angle``), frames along the chords: no shear."""
    state = free_state(model)
    n = model.n_elem
    l0 = model.rest_lengths[0]
    phi = np.concatenate([[0.0], np.cumsum(np.full(n, angle / n))])  # chord directions
    dirs = 0.5 * (phi[1:] + phi[:-1])
    x = state.x.copy()
    x[0, :, 0] = np.concatenate([[0.0], np.cumsum(l0 * np.cos(dirs))])
    x[1, :, 0] = np.concatenate([[0.0], np.cumsum(l0 * np.sin(dirs))])
    Q = state.Q.copy()
    Q[3, :, 0], Q[4, :, 0] = np.sin(dirs), -np.cos(dirs)
    Q[6, :, 0], Q[7, :, 0] = np.cos(dirs), np.sin(dirs)
    return type(state)(x, state.v, Q, state.w, state.time, state.alive, state.fail_time, state.fail_code)


# the time steps whose errors (against a float64 reference at 3.125e-6) must fall as dt^2: in
# float32 the round-off leaves an error floor of ~8e-7 m after 0.1 s (measured: 7.7e-7 at
# dt = 5e-5, where float64 has 1.6e-7), so its ladder starts at 2e-4 (order 2.04 measured) and the
# floor is checked at 5e-5
CONVERGENCE_DTS = {"float64": (1e-4, 5e-5, 2.5e-5), "float32": (2e-4, 1e-4)}
FLOAT32_FLOOR = 1.5e-6


@PRECISIONS
def test_second_order_convergence_in_dt(precision):
    """A bent rod released in free space: node positions after 0.1 s converge as dt^2.

    Errors against a dt = 3.125e-6 reference; each halving of dt divides them by ~4.
    E = 1e5 keeps the fastest (shear-rotation) mode at w dt << 1.  At E = 1e6 the measured
    order drops to ~1.7: the velocity-dependent couples (Lagrangian transport, unsteady
    dilatation) are evaluated with the pre-kick angular velocity, as in Gazzola et al. 2018
    and PyElastica, which is first order in those (small) terms.
    """
    def run(dt, prec):
        spec = test_rod(dt=dt, youngs_modulus=1e5)
        model = build_model(spec, NO_GROUND, precision=prec)
        state, _ = advance(model, _bent_state(model), Control.constant(1), duration=0.1)
        return state.x[..., 0]

    ref = run(3.125e-6, "float64")
    dts = CONVERGENCE_DTS[precision]
    errs = [np.abs(run(dt, precision) - ref).max() for dt in dts]
    orders = [math.log2(errs[k] / errs[k + 1]) for k in range(len(dts) - 1)]
    print(f"{precision}: errors {errs}, orders {orders}")
    assert errs[0] > 1e-9  # the motion is resolved, not trivially exact
    assert all(1.8 < p < 2.3 for p in orders), (errs, orders)
    if precision == "float32":
        assert np.abs(run(5e-5, precision) - ref).max() < FLOAT32_FLOOR


# per precision: (most drift of the centre of mass [m], residual speed [m/s]); in float32 the
# forces' round-off keeps a resting snake jittering below the friction's slip band (measured on
# the snake at heading 1 rad: 0.65 mm of drift in 3 s, nodes up to 2.2e-3 m/s; docs/engine.md)
DROPPED_TOL = {"float64": (1e-4, 1e-3), "float32": (2e-3, 5e-3)}


@PRECISIONS
def test_dropped_rod_settles_without_drift(precision):
    spec = SnakeSpec(lateral_coeffs=ZERO6, vertical_coeffs=ZERO6)
    model = build_model(spec, precision=precision)
    state = init_state(model, 2, heading=(0.0, 1.0))
    x = state.x.copy()
    x[2] += 0.005  # dropped from 5 mm
    state = type(state)(x, state.v, state.Q, state.w, state.time, state.alive, state.fail_time,
                        state.fail_code)
    com0 = np.einsum("i,cib->cb", model.mass, x) / model.mass.sum()
    for _ in range(3):
        state, out = advance(model, state, Control.constant(2))
    assert out.finite.all()
    z = state.x[2]
    drift, speed = DROPPED_TOL[precision]
    print(f"{precision}: drift {np.abs(out.com[:2] - com0[:2]).max():.2e} m, speed {np.abs(state.v).max():.2e} m/s")
    assert np.all(z > spec.radius - 1e-3) and np.all(z < spec.radius + 1e-4)
    assert np.abs(out.com[:2] - com0[:2]).max() < drift
    assert np.abs(state.v).max() < speed


def _unchecked_spec(**kw):
    """A SnakeSpec with a dt beyond the bound, for showing that the bound is real."""
    dt = kw.pop("dt")
    spec = SnakeSpec(**kw)
    object.__setattr__(spec, "dt", dt)
    return spec


def test_stability_bound_is_real():
    """dt 30 % above the bound is refused and really blows up; 5 % below it runs stably."""
    bound = SnakeSpec(n_elem=30).stable_dt()
    above = 1.0 / math.floor(1.0 / (1.3 * bound))
    with pytest.raises(ValueError, match=r"dt = .* exceeds the stability bound .* n_elem = 30"):
        SnakeSpec(n_elem=30, dt=above, samples_per_period=1)
    results = {}
    for name, dt in (("above", above), ("below", 1.0 / math.ceil(1.0 / (0.95 * bound)))):
        model = build_model(_unchecked_spec(n_elem=30, dt=dt, samples_per_period=1))
        state = init_state(model, 1)
        for _ in range(4):
            state, out = advance(model, state, Control.constant(1, 1.0, 0.25))
        results[name] = bool(out.finite[0])
    assert results == {"above": False, "below": True}
