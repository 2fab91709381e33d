"""The rod model: ``build_model(spec, ground) -> RodModel`` turns a
:class:`~snakenav.config.SnakeSpec` (and a ground) into the arrays the compiled loop reads.

The rest of the engine's public side: :mod:`.state` (the batched state, laying snakes on the
ground), :mod:`.interval` (``advance``: one control interval, its controls and outputs),
:mod:`.backends` (the process's default backend), :mod:`.batch` (a batch on its backend).
State is data: frozen dataclasses of NumPy arrays, batch axis last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..config import HeadRaiseSpec, LiftAmplificationSpec, SnakeSpec
from ..extras import require
from ..ground.contact import GROUND_MESH, GROUND_PLANE, EngineGround, Ground  # noqa: F401 -- re-exported
from ..jit import check_precision
from ..sensing import FPFSpec
from .backends import get_precision
from .bundles import (
    EngineModel,
    engine_model,
)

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
    precision: str = "float64"  # the engine's working precision, "float64" or "float32" (docs/engine.md)

    @property
    def n_elem(self) -> int:
        return self.rest_lengths.shape[0]


def build_model(spec: SnakeSpec | None = None, ground: Ground | None = None,
                node_force=None, clamp_tail: bool = False, sensing: FPFSpec | None = None,
                head_raise: HeadRaiseSpec | None = None,
                lift_amplification: LiftAmplificationSpec | None = None,
                precision: str | None = None) -> RodModel:
    """Model arrays for ``spec`` on ``ground``.

    ``node_force`` (3, n+1) [N] adds a constant external force per node and ``clamp_tail``
    holds the tail node and the first element's frame fixed (for validation loads such as
    the cantilever).  ``sensing`` runs two coupled-oscillator FPF groups per snake inside the
    loop on the net lateral and vertical contact force of the central 20 % of the body; its
    ``update_dt`` must be a whole number of time steps.  ``precision``: the engine's working
    precision, "float64" or "float32" (None: the process's, :func:`snakenav.rod.backends.get_precision`).
    """
    precision = get_precision() if precision is None else check_precision(precision)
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
    return replace(model, bundle=engine_model(model, precision), precision=precision)
