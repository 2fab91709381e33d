"""The typed argument bundles of the engine drivers, and the one place that builds them.

Both drivers (:mod:`snakenav.rod.engine` on the CPU, :mod:`snakenav.rod.cuda_engine` on a
GPU) take the same six bundles, named tuples of arrays and scalars that numba and numba-cuda
type field by field:

- :class:`EngineModel`: the rod shared by the batch (rest geometry, stiffness, mass, muscle
  envelopes and their wave tables, time step and contact constants);
- :class:`EngineGround`: the ground (plane height, friction classes and map regions, and the
  grid-indexed mesh, :class:`snakenav.ground.grid.MeshArrays`);
- :class:`EngineState`: B snakes' state (batch axis last), updated in place;
- :class:`EngineControl`: each snake's two muscle waves for this control interval;
- :class:`EngineSensing`: the coupled-oscillator FPF state and constants (``on`` false: none);
- :class:`EngineOutputs`: what the interval records.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from ..ground.contact import EngineGround  # noqa: F401 -- one of the bundles, defined with Ground
from ..ground.grid import SKIN_PER_RADIUS

EngineModel = namedtuple("EngineModel", [
    "l0",          # (n,) rest lengths [m]
    "D0",          # (n-1,) rest Voronoi lengths [m]
    "mass",        # (n+1,) node masses [kg]
    "J",           # (3, n) mass second moments rho I l0 [kg m^2]
    "S",           # (3, n) shear/stretch stiffness diagonal [N]
    "Bm",          # (3, n-1) bend/twist stiffness diagonal [N m^2]
    "rot_rate",    # (3, n) rotational dissipation rates [1/s]
    "rot_decay",   # (3, n) exp(-rot_rate dt)
    "node_force",  # (3, n+1) constant external force per node [N]
    "beta_l",      # (n-1,) lateral envelope [N m]
    "beta_v",      # (n-1,) vertical envelope [N m]
    "raise_torque",   # (n-1,) head-raising couple at full activation [N m] (HeadRaiseSpec)
    "raise_lateral",  # (n-1,) 1 - alpha(s) at full activation
    "raise_vertical",  # (n-1,) 1 - the vertical wave's factor at full activation
    "raise_sin_pitch",  # sin of the pitch at which the raising couple has faded out (HeadRaiseSpec.max_pitch)
    "lift_extra",     # (n-1,) extra vertical envelope per unit (zeta - 1) [N m] (LiftAmplificationSpec)
    "lift_cap",       # (n-1,) most vertical envelope the lift gain reaches [N m]
    "sks_l", "cks_l", "sks_v", "cks_v",  # (n-1,) sin, cos of k s of the two waves
    "clamp_tail",  # bool: tail node and first element held fixed
    "dt",          # time step [s]
    "radius",      # [m]
    "gravity",     # [m/s^2]
    "damp_v",      # exp(-nu dt), the translational decay per step
    "k_c", "nu_c",  # contact stiffness [N/m] and damping [N s/m]
    "surf_tol",    # contact band [m]
    "slip_tol",    # friction regularisation velocity [m/s]
    "omega",       # wave angular frequency 2 pi / T [rad/s]
    "ramp",        # activation ramp after a reset [s]
    "deep_tol",    # penetration [m] past which a snake is flagged
    "skin",        # mesh candidate-cache skin [m]
    "inv_total_mass",  # 1 / sum(mass) [1/kg]
    "i_mid0", "i_mid1",  # the sensed mid-body elements i_mid0 .. i_mid1 - 1
    "single",      # bool: the single-precision engine (positions relative to each snake's tail, frames re-orthonormalised)
])

# the model bundle's fields that stay float64 in the single-precision engine: the time step (time
# is kept in float64), the waves' frequency and ramp (their phase omega t), the mesh cache's skin
# (the mesh search runs in float64) and the centre of mass's weight (summed in float64)
FLOAT64_FIELDS = frozenset({"dt", "omega", "ramp", "skin", "inv_total_mass"})

EngineState = namedtuple("EngineState", ["x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code"])

EngineControl = namedtuple("EngineControl", ["lat_amp", "lat_phase", "vert_amp", "vert_phase", "head_raise",
                                             "lift_gain"])

EngineSensing = namedtuple("EngineSensing", [
    "on", "sense_every", "sigma_w", "eta", "eta_tau", "eta_min",
    "theta", "omega", "r", "hhat", "seed", "count",
])

EngineOutputs = namedtuple("EngineOutputs", [
    "com_samples",    # (K, 6, B) centre of mass position and velocity
    "mid_samples",    # (K, 2, B) net lateral, vertical contact force on the central 20 % [N]
    "contact_last",   # (2, n, B) lateral and vertical contact force per element, last step [N]
    "contact_mean",   # (2, n, B) the same averaged over the interval [N]
    "off_ground",     # (B,) element-steps outside the indexed ground
    "sense_samples",  # (Ks, 4, B) sensed lateral, vertical force [N], and the two hhat [N]
    "H_acc",          # (2, B) integral of |hhat| dt over the interval [N s]
])


def engine_outputs(K: int, Ks: int, n: int, B: int) -> EngineOutputs:
    """Zeroed outputs of an interval with K samples and Ks sensing updates, n elements, B snakes."""
    return EngineOutputs(np.zeros((K, 6, B)), np.zeros((K, 2, B)), np.zeros((2, n, B)), np.zeros((2, n, B)),
                         np.zeros(B, dtype=np.int64), np.zeros((Ks, 4, B)), np.zeros((2, B)))


def single_precision(bundle: EngineModel) -> EngineModel:
    """``bundle`` for the single-precision engine: its float arrays and float scalars in float32,
    but for :data:`FLOAT64_FIELDS`."""
    out = {}
    for name, value in bundle._asdict().items():
        if name in FLOAT64_FIELDS or isinstance(value, (bool, int, np.bool_)):
            out[name] = value
        elif isinstance(value, np.ndarray):
            out[name] = np.ascontiguousarray(value, dtype=np.float32) if value.dtype.kind == "f" else value
        else:
            out[name] = np.float32(value)
    return EngineModel(**out)._replace(single=True)


def engine_model(model, precision: str = "float64") -> EngineModel:
    """The :class:`EngineModel` of a :class:`snakenav.rod.model.RodModel` in ``precision``."""
    spec = model.spec
    n = model.n_elem
    k_l = 2.0 * math.pi / spec.lateral_wavelength * model.s_head
    k_v = 2.0 * math.pi / spec.vertical_wavelength * model.s_head
    lim = model.ground.penetration_limit
    bundle = EngineModel(
        l0=model.rest_lengths, D0=model.rest_voronoi, mass=model.mass, J=model.inertia,
        S=model.shear_matrix, Bm=model.bend_matrix, rot_rate=model.rot_rate,
        rot_decay=np.exp(-model.rot_rate * spec.dt), node_force=model.node_force,
        beta_l=model.beta_lateral, beta_v=model.beta_vertical,
        raise_torque=np.ascontiguousarray(model.raise_torque), raise_lateral=np.ascontiguousarray(model.raise_lateral),
        raise_vertical=np.ascontiguousarray(model.raise_vertical),
        raise_sin_pitch=math.sin(math.radians(model.head_raise.max_pitch)),
        lift_extra=np.ascontiguousarray(model.lift_extra), lift_cap=np.ascontiguousarray(model.lift_cap),
        sks_l=np.sin(k_l), cks_l=np.cos(k_l), sks_v=np.sin(k_v), cks_v=np.cos(k_v),
        clamp_tail=bool(model.clamp_tail), dt=float(spec.dt), radius=float(spec.radius),
        gravity=float(spec.gravity), damp_v=math.exp(-spec.damping * spec.dt),
        k_c=float(spec.contact_stiffness), nu_c=float(spec.contact_damping),
        surf_tol=float(spec.surface_tol), slip_tol=float(spec.slip_velocity_tol),
        omega=2.0 * math.pi / spec.period, ramp=float(spec.ramp_time),
        deep_tol=float(spec.radius) if lim is None else min(float(lim), 1e300),
        skin=SKIN_PER_RADIUS * float(spec.radius), inv_total_mass=1.0 / float(model.mass.sum()),
        i_mid0=int(round(0.4 * n)), i_mid1=int(round(0.6 * n)), single=False)
    return single_precision(bundle) if precision == "float32" else bundle


def engine_state(state) -> EngineState:
    return EngineState(state.x, state.v, state.Q, state.w, state.time, state.alive, state.fail_time,
                       state.fail_code)


__all__ = ["EngineModel", "EngineGround", "EngineState", "EngineControl", "EngineSensing", "EngineOutputs",
           "engine_model", "engine_outputs", "engine_state", "single_precision", "FLOAT64_FIELDS"]
