"""The same snake in PyElastica 1.0.0 and in snakenav: node positions agree.

Setup: the engine's default snake (n = 50, dt = 2.5e-4 s), anisotropic ground, lateral
muscle wave only (no lift), 4 s from rest (1 s torque ramp), built in PyElastica by
:func:`snakenav.reference.build_reference` (``RodPlaneContactWithAnisotropicFriction``
with zero static friction, ``MuscleTorques`` with the same B-spline, ``GravityForces``,
``AnalyticalLinearDamper``, ``PositionVerlet``).

Measured (this machine, 2-core Xeon; both codes in float64):

=========  ===================  ===============  ===================================
time [s]   max node dist [mm]   COM diff [mm]    with the engine's law in PyElastica
=========  ===================  ===============  ===================================
1          1.14                 0.14             0.55 mm node / 0.19 mm COM
2          8.9                  4.5              2.1 / 0.97
3          11.9                 10.1             2.4 / 2.1
4          11.4                 10.5             2.0 / 2.0
=========  ===================  ===============  ===================================

Where the two laws differ: both use Gazzola et al. 2018 eq. 4.8, but PyElastica scales the
kinetic friction by the force-cancellation part of the normal response alone, while the
engine scales it by the whole normal force (cancellation + penalty k * penetration +
damping -nu v_n, clamped at N >= 0).  The clamp never acts here (replacing it by |N| changes
nothing measurable); the friction scaling is what matters: putting the engine's law into
PyElastica (``EngineLawPlaneContact`` below, numpy, used only here) cuts the difference from
11.9 mm to 2.4 mm.  The difference builds up while the snake starts to slip (1-3 s, a
stick-slip onset that is sensitive to every detail, including dt) and then stays constant:
the steady crawling speed agrees to 0.2 %.  The rest (about 2 mm) is that sensitivity
acting on round-off-level differences (fast-math, polynomial rotations).

Tolerances (measured value x ~1.7): PyElastica's own class, 2 mm at 1 s and 20 mm up to
4 s on node positions, 0.5 mm on the COM at 1 s, 1 % on the steady speed (3-4 s); with the
engine's law, 2 mm at 1 s and 6 mm up to 4 s. That last pair was 1 mm / 4 mm until
2026-12-22, when a 2-core AMD EPYC without AVX-512 measured 1.18 / 2.82 / 4.07 / 3.73 mm
(PyElastica's own class there: 0.90 / 1.55 / 3.68 / 3.46 mm) with this engine and with the
previous release alike: the instruction set changes the round-off, and the stick-slip onset
amplifies it.
"""

from __future__ import annotations

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, bspline_envelope, build_model
from snakenav.rod.state import init_state

elastica = pytest.importorskip("elastica")

from snakenav import reference  # noqa: E402

SECONDS = 4
SPEC = SnakeSpec()  # the engine's default resolution (n = 50, dt = 2.5e-4 s)
FRICTION = FrictionMap.uniform("anisotropic")


@pytest.fixture(scope="module", params=["float64", "float32"])
def engine_run(request):
    """The engine's 4 s of crawling, in each precision: the comparisons below hold for both with
    the same bounds (measured, max node distance to PyElastica per second: float64 0.65, 1.15,
    2.98, 2.81 mm; float32 1.26, 1.65, 2.50, 2.36 mm)."""
    model = build_model(SPEC, Ground(friction=FRICTION), precision=request.param)
    state = init_state(model, 1)
    xs = []
    for _ in range(SECONDS):
        state, out = advance(model, state, Control.constant(1, lift=0.0, phase=0.0))
        assert out.finite[0]
        xs.append(out.x[:, :, 0])
    return model, np.stack(xs)


def _com(model, x):
    return x @ model.mass / model.mass.sum()


def _compare(model, ours, theirs):
    node = [1e3 * np.linalg.norm(a - b, axis=0).max() for a, b in zip(ours, theirs)]
    com = [1e3 * np.linalg.norm(_com(model, a) - _com(model, b)) for a, b in zip(ours, theirs)]
    return np.array(node), np.array(com)


def test_reference_has_the_same_rod(engine_run):
    model, _ = engine_run
    _, rod = reference.build_reference(SPEC, FRICTION.materials[0])
    np.testing.assert_allclose(rod.mass, model.mass, rtol=1e-12)
    np.testing.assert_allclose(rod.rest_lengths, model.rest_lengths, rtol=1e-12)
    np.testing.assert_allclose(np.diagonal(rod.mass_second_moment_of_inertia).T, model.inertia, rtol=1e-12)
    np.testing.assert_allclose(np.diagonal(rod.shear_matrix).T, model.shear_matrix, rtol=1e-12)
    np.testing.assert_allclose(np.diagonal(rod.bend_matrix).T, model.bend_matrix, rtol=1e-12)
    init = init_state(model, 1)
    np.testing.assert_allclose(rod.position_collection, init.x[:, :, 0], atol=1e-15)
    np.testing.assert_allclose(rod.director_collection.reshape(9, -1), init.Q[:, :, 0], atol=1e-15)
    # PyElastica's envelope at s = (n - i) / n for interior node i, the engine's s_head
    from elastica.utils import _bspline

    spline = _bspline(np.asarray(SPEC.lateral_coeffs))[0]
    np.testing.assert_allclose(spline(model.s_head), bspline_envelope(SPEC.lateral_coeffs, model.s_head),
                               rtol=1e-12)


def test_node_positions_agree_with_pyelastica(engine_run):
    model, ours = engine_run
    _, theirs = reference.run_reference(SPEC, FRICTION.materials[0], SECONDS, samples=SECONDS)
    node, com = _compare(model, ours, theirs)
    print(f"max node distance [mm] per second: {np.round(node, 3)}; COM [mm]: {np.round(com, 3)}")
    assert node[0] < 2.0 and com[0] < 0.5
    assert np.all(node < 20.0)
    # steady crawling speed over the last second (the snake is well past its onset)
    v_ours = _com(model, ours[-1])[0] - _com(model, ours[-2])[0]
    v_theirs = _com(model, theirs[-1])[0] - _com(model, theirs[-2])[0]
    assert v_ours > 0.1  # it crawls forward (m per period)
    assert abs(v_ours / v_theirs - 1.0) < 0.01


class _EngineLawPlaneContact(elastica.NoContact):
    """The engine's plane law (snakenav.rod.kernels.contact_force) on a PyElastica rod, in numpy.

    Normal force N = max(-min(f_n, 0) + k max(-gap, 0) - nu v_n, 0) on elements within the
    surface tolerance; kinetic friction mu N along the in-plane tangent (forward/backward)
    and across it (rolling, with the w x (-R n) slip of the contact point), each ramped in
    between 1x and 2x the slip tolerance, and split in proportion to the slip velocity.
    """

    def __init__(self, k, nu, slip_velocity_tol, mu, surface_tol):
        super().__init__()
        self.k, self.nu, self.tol, self.mu, self.surface_tol = k, nu, slip_velocity_tol, mu, surface_tol

    @property
    def _allowed_system_two(self):
        return [elastica.Plane]

    def apply_contact(self, system_one, system_two, time=0.0):
        rod = system_one
        f = rod.internal_forces + rod.external_forces
        fe = 0.5 * (f[:, :-1] + f[:, 1:])
        fe[:, 0] += 0.5 * f[:, 0]
        fe[:, -1] += 0.5 * f[:, -1]
        x, v, m = rod.position_collection, rod.velocity_collection, rod.mass
        gap = 0.5 * (x[2, :-1] + x[2, 1:]) - rod.radius
        ve = (m[:-1] * v[:, :-1] + m[1:] * v[:, 1:]) / (m[:-1] + m[1:])
        N = np.maximum(-np.minimum(fe[2], 0.0) + self.k * np.maximum(-gap, 0.0) - self.nu * ve[2], 0.0)
        axial = rod.tangents.copy()
        axial[2] = 0.0
        axial /= np.linalg.norm(axial, axis=0) + 1e-14
        rolling = np.stack([axial[1], -axial[0], np.zeros_like(axial[0])])  # axial x (0, 0, 1)
        arm = np.array([0.0, 0.0, -1.0])[:, None] * rod.radius
        omega_lab = np.einsum("jim,jm->im", rod.director_collection, rod.omega_collection)
        spin = np.cross(omega_lab.T, arm.T).T
        va = (ve * axial).sum(0)
        vr = ((ve + spin) * rolling).sum(0)
        wa = np.clip(np.abs(va) / self.tol - 1.0, 0.0, 1.0)
        wr = np.clip(np.abs(vr) / self.tol - 1.0, 0.0, 1.0)
        speed = np.sqrt(va**2 + vr**2) + 1e-14
        fa = -wa * np.where(va > 0.0, self.mu[0], self.mu[1]) * N * va / speed
        fr = -wr * self.mu[2] * N * vr / speed
        out = (gap > self.surface_tol)
        force = fa * axial + fr * rolling
        force[2] += N
        force[:, out] = 0.0
        rod.external_forces[:, :-1] += 0.5 * force
        rod.external_forces[:, 1:] += 0.5 * force
        f_roll = fr * rolling
        f_roll[:, out] = 0.0
        torque = np.cross(arm.T, f_roll.T).T
        rod.external_torques[:] += np.einsum("ijm,jm->im", rod.director_collection, torque)


def test_with_the_engines_contact_law_the_rest_agrees(engine_run, monkeypatch):
    """Same comparison with the engine's normal-force law inside PyElastica: the residual
    after the contact-law difference is removed (see the module docstring)."""
    model, ours = engine_run
    fc = FRICTION.materials[0]

    class EngineLaw(_EngineLawPlaneContact):  # the constructor signature build_reference uses
        def __init__(self, k, nu, slip_velocity_tol, static_mu_array, kinetic_mu_array):
            super().__init__(k, nu, slip_velocity_tol, kinetic_mu_array, SPEC.surface_tol)

    monkeypatch.setattr(elastica, "RodPlaneContactWithAnisotropicFriction", EngineLaw)
    _, theirs = reference.run_reference(SPEC, fc, SECONDS, samples=SECONDS)
    node, com = _compare(model, ours, theirs)
    print(f"engine law in PyElastica: max node distance [mm]: {np.round(node, 3)}; COM: {np.round(com, 3)}")
    assert node[0] < 2.0
    assert np.all(node < 6.0)


LIFT_SECONDS = 4


def _heading(x):
    d = x[:2, -1] - x[:2, 0]
    return np.arctan2(d[1], d[0])


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("ground_name", ["anisotropic", "isotropic"])
def test_lifted_gait_agrees_with_pyelastica_under_the_same_friction_law(ground_name, precision):
    """Both waves (lift A = 1 at Phi = 0.25: a lifting, turning gait) for 4 s on each ground,
    with PyElastica's friction law in both codes (the engine's ``friction_law="cancellation"``;
    the vertical wave in PyElastica is ``reference.vertical_muscle_torques``).

    The gait is sensitive: nudging the interior nodes by 1e-9 m changes the engine's turn by up
    to 4 % on anisotropic ground (stick-slip at the contacts).  So the engine runs an ensemble
    of 6 such nudged copies, and PyElastica's centre-of-mass displacement and turn must lie
    within 2 % of the ensemble mean, or within three standard errors of it where the spread is
    wider.  Measured: isotropic 0.3 % (displacement) and 0.1 % (turn) from the single
    un-nudged run; anisotropic 0.7 % and 2.8 % from the mean (standard error 1.4 %).  On a
    2-core AMD EPYC without AVX-512 (2026-12-22), the same code and PyElastica give another
    round-off and the anisotropic turn lies 4.3 % from the ensemble mean, 1.7 standard
    deviations of its single runs (the engine's previous release alike): three standard errors
    of the mean were the wrong scale for one more run, so the bound is now the ensemble's 95 %
    prediction interval for a single run.
    """
    fmap = FrictionMap.uniform(ground_name)
    model = build_model(SPEC, Ground(friction=fmap, friction_law="cancellation"), precision=precision)
    B = 6
    state = init_state(model, B)
    rng = np.random.default_rng(0)
    state.x[:, 1:-1, 1:] += rng.normal(0.0, 1e-9, state.x[:, 1:-1, 1:].shape)
    x0 = state.x.copy()
    for _ in range(LIFT_SECONDS):
        state, out = advance(model, state, Control.constant(B, lift=1.0, phase=0.25))
        assert out.finite.all()
    theirs, _ = reference.run_reference(SPEC, fmap.materials[0], LIFT_SECONDS, lift=1.0, lift_phase=0.25)
    start = x0[:, :, 0]
    d_theirs = (_com(model, theirs) - _com(model, start))[:2]
    turn_theirs = np.angle(np.exp(1j * (_heading(theirs) - _heading(start))))
    d_ours = np.stack([(_com(model, state.x[:, :, b]) - _com(model, x0[:, :, b]))[:2] for b in range(B)])
    turn_ours = np.array([np.angle(np.exp(1j * (_heading(state.x[:, :, b]) - _heading(x0[:, :, b]))))
                          for b in range(B)])
    print(f"{ground_name} {precision}: COM displacement ours {d_ours.mean(0)} (+- {d_ours.std(0)}), PyElastica {d_theirs} [m]; "
          f"turn ours {turn_ours.mean():.4f} (+- {turn_ours.std():.4f}), PyElastica {turn_theirs:.4f} rad")
    assert np.linalg.norm(d_theirs) > 0.05 and abs(turn_theirs) > 0.3  # the gait moves and turns the snake
    # PyElastica's run is one more run of the same sensitive gait, so it is compared with the
    # ensemble's 95 % prediction interval for a single run, t(0.975, B - 1) s sqrt(1 + 1 / B)
    # (s: the spread of single runs), or 2 %, whichever is wider
    from scipy.stats import t as student  # noqa: PLC0415

    k = student.ppf(0.975, B - 1) * np.sqrt(1.0 + 1.0 / B)
    sd_d = np.linalg.norm(d_ours.std(0, ddof=1))
    sd_t = turn_ours.std(ddof=1)
    assert np.linalg.norm(d_ours.mean(0) - d_theirs) < max(0.02 * np.linalg.norm(d_theirs), k * sd_d)
    assert abs(turn_ours.mean() - turn_theirs) < max(0.02 * abs(turn_theirs), k * sd_t)
