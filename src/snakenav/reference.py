"""The same snake built in PyElastica 1.0.0: the test oracle and the ``bench --compare`` baseline.

PyElastica is imported lazily (inside the functions), so ``import snakenav`` never needs it.
The rod matches :func:`snakenav.rod.model.build_model` term by term:

* ``CosseratRod.straight_rod`` along +x from the origin, normal +z (so d1 = +z, d3 = +x,
  d2 = -y as in :func:`snakenav.rod.state.init_state`), resting at z = R; same E, G
  (shear coefficient 27/28 inside PyElastica), density = m / (pi R^2 L);
* ``AnalyticalLinearDamper(damping_constant=spec.damping, time_step=dt)``;
* ``GravityForces`` (registered first, so the contact sees gravity, as in the engine);
* lateral ``MuscleTorques`` with the same B-spline coefficients (head -> tail), wave number
  2 pi / lambda, phase shift -2 pi Phi, direction +z and ramp-up time: PyElastica evaluates
  beta(s) sin(omega t - k s + phase) with s = (n - i) / n for interior node i, the arc
  length from the head, exactly the engine's ``s_head``;
* the vertical (lift) wave as :class:`VerticalMuscleTorques`, a PyElastica forcing written
  here: the engine's torque m_v(s, t) = A beta_v(s) sin(omega t - k_v s - 2 pi Phi) about the
  horizontal binormal z x t at each interior node, + to the element ahead, - to the one
  behind (PyElastica's own ``MuscleTorques`` has a fixed direction, not a body-following one);
* ``RodPlaneContactWithAnisotropicFriction`` with static mu = 0 and kinetic
  [mu_f, mu_b, mu_t], the same k, nu and slip-velocity tolerance (its surface tolerance is
  fixed at 1e-4 m, the engine's default ``surface_tol``).

Known differences of the contact laws (Gazzola et al. 2018, eq. 4.8, in both codes):
PyElastica applies the normal response (force cancellation + penalty + damping) without
clamping it at zero, and scales the kinetic friction by the force-cancellation part alone;
the engine clamps the whole normal force at N >= 0 and scales friction by that N (its
default ``friction_law="total"``), or, with ``Ground(friction_law="cancellation")`` (``simulate
--friction-law cancellation``), by the force-cancellation part as PyElastica does.  The two
laws agree whenever the penalty and damping terms are small against the weight, which is the
regime of a snake lying on flat ground (see tests/reference/test_pyelastica_reference.py).
"""

from __future__ import annotations

import math
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from .config import FrictionClass, SnakeSpec
from .extras import require
from .rod.model import bspline_envelope


def _elastica():
    try:
        elastica = require("elastica")
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the PyElastica reference needs pyelastica==1.0.0 "
                          "(pip install 'snakenav[test]')") from exc
    return elastica


def vertical_muscle_torques(spec: SnakeSpec, lift: float, lift_phase: float):
    """The PyElastica forcing of the engine's vertical wave (see the module docstring), for a
    rod of ``spec`` with activation {A, Phi} = {lift, lift_phase}."""
    ea = _elastica()
    n = spec.n_elem
    s_head = 1.0 - np.arange(1, n) / n
    beta = lift * bspline_envelope(spec.vertical_coeffs, s_head)
    ks = 2.0 * math.pi / spec.vertical_wavelength * s_head
    omega = 2.0 * math.pi / spec.period

    class VerticalMuscleTorques(ea.NoForces):
        """m_v = A beta_v(s) sin(omega t - k s - 2 pi Phi) about z x t at each interior node."""

        def apply_torques(self, system, time: np.float64 = np.float64(0.0)):
            r = min(1.0, time / spec.ramp_time) if spec.ramp_time > 0.0 else 1.0
            m = r * beta * np.sin(omega * time - ks - 2.0 * math.pi * lift_phase)
            t = system.tangents
            ax = t[0, :-1] + t[0, 1:]
            ay = t[1, :-1] + t[1, 1:]
            h = m / (np.sqrt(ax * ax + ay * ay) + 1e-12)
            lab = np.stack([-ay * h, ax * h, np.zeros_like(h)])  # (3, n-1) at the interior nodes
            Q = system.director_collection
            system.external_torques[:, 1:] += np.einsum("ijk,jk->ik", Q[:, :, 1:], lab)
            system.external_torques[:, :-1] -= np.einsum("ijk,jk->ik", Q[:, :, :-1], lab)

    return VerticalMuscleTorques


def build_reference(spec: SnakeSpec, friction: FrictionClass, lateral: float = 1.0,
                    lateral_phase: float = 0.0, lift: float = 0.0, lift_phase: float = 0.0):
    """A finalized PyElastica simulator holding one snake of ``spec`` on a plane at z = 0.

    ``lateral``, ``lateral_phase`` and ``lift``, ``lift_phase`` are the two waves' {A, Phi}
    (the engine's ``Control``).  Returns ``(simulator, rod)``.
    """
    ea = _elastica()
    if spec.rotational_damping is not None:
        raise ValueError("the PyElastica reference supports only rotational_damping = None (its "
                         "AnalyticalLinearDamper(damping_constant) law)")

    class _Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping, ea.Contact):
        pass

    sim = _Sim()
    n = spec.n_elem
    rod = ea.CosseratRod.straight_rod(
        n, np.array([0.0, 0.0, spec.radius]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
        spec.length, spec.radius, spec.density,
        youngs_modulus=spec.youngs_modulus, shear_modulus=spec.G)
    sim.append(rod)
    sim.dampen(rod).using(ea.AnalyticalLinearDamper, damping_constant=spec.damping, time_step=spec.dt)
    # registration order is execution order: gravity before contact, as in the engine
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=np.array([0.0, 0.0, -spec.gravity]))
    if lateral > 0.0:
        sim.add_forcing_to(rod).using(
            ea.MuscleTorques, base_length=spec.length,
            b_coeff=lateral * np.asarray(spec.lateral_coeffs, dtype=np.float64),
            period=spec.period, wave_number=2.0 * math.pi / spec.lateral_wavelength,
            phase_shift=-2.0 * math.pi * lateral_phase, direction=np.array([0.0, 0.0, 1.0]),
            rest_lengths=rod.rest_lengths, ramp_up_time=spec.ramp_time, with_spline=True)
    if lift > 0.0:
        sim.add_forcing_to(rod).using(vertical_muscle_torques(spec, lift, lift_phase))
    plane = ea.Plane(plane_origin=np.array([0.0, 0.0, 0.0]), plane_normal=np.array([0.0, 0.0, 1.0]))
    sim.append(plane)
    sim.detect_contact_between(rod, plane).using(
        ea.RodPlaneContactWithAnisotropicFriction, k=spec.contact_stiffness, nu=spec.contact_damping,
        slip_velocity_tol=spec.slip_velocity_tol, static_mu_array=np.zeros(3),
        kinetic_mu_array=np.array([friction.mu_f, friction.mu_b, friction.mu_t]))
    sim.finalize()
    return sim, rod


def run_reference(spec: SnakeSpec, friction: FrictionClass, duration: float, lateral: float = 1.0,
                  lateral_phase: float = 0.0, samples: int = 0, lift: float = 0.0, lift_phase: float = 0.0):
    """Simulate the PyElastica snake for ``duration`` seconds with position Verlet.

    Returns ``(x, track)``: final node positions (3, n+1) [m] and, when ``samples`` > 0,
    the node positions after each of ``samples`` equal sub-intervals, (samples, 3, n+1).
    """
    _elastica()
    PositionVerlet = require("elastica.timestepper.symplectic_steppers", "PositionVerlet")

    sim, rod = build_reference(spec, friction, lateral, lateral_phase, lift, lift_phase)
    stepper = PositionVerlet()
    dt = np.float64(spec.dt)
    n_steps = int(round(duration / spec.dt))
    chunks = max(samples, 1)
    if n_steps % chunks:
        raise ValueError(f"{n_steps} steps do not split into {chunks} samples")
    per = n_steps // chunks
    time = np.float64(0.0)
    track = []
    for _ in range(chunks):
        for _ in range(per):
            time = stepper.step(sim, time, dt)
        track.append(np.array(rod.position_collection, copy=True))
    return track[-1], (np.stack(track) if samples else None)


def pyelastica_version() -> str:
    try:
        return version("pyelastica")
    except PackageNotFoundError:  # pragma: no cover
        return "not installed"


__all__ = ["build_reference", "run_reference", "vertical_muscle_torques", "pyelastica_version"]
