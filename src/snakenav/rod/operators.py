"""The operators of one time step, each a small function of one element, node or snake.

Written once, compiled twice: every function here is a :func:`snakenav.jit.kernel`
(numba, inlined into the CPU driver's loops over a block of snakes, where the innermost loop
over the snakes ``j`` vectorises) and becomes a numba-cuda device function through
:func:`snakenav.jit.to_cuda` for the CUDA driver (one thread per snake, ``j`` = the
snake's index in the batch).  Arrays are indexed [component, element or node, snake] (the
batch axis last, contiguous); an operator reads and writes entry ``j`` of its arrays only,
so the two drivers differ only in which arrays they pass: block-local copies of ``W`` snakes
on the CPU, the whole batch on the GPU.

Equations: Gazzola, Dudte, McCormick & Mahadevan 2018, "Forward and inverse problems in
the mechanics of soft filaments" (R. Soc. open sci. 5: 171628), section 2 (model) and 3
(discretisation); numbers below refer to that paper.  The order in which the drivers call the
operators is in :mod:`snakenav.rod.engine` and docs/engine.md.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..ground.grid_cache import cached_nearest_hot, cached_nearest_rebuild
from ..ground.grid_query import contact_from_nearest
from ..ground.plane import plane_query
from ..jit import keep_float64, kernel
from ..sensing import fpf_update_lane, gaussian, learning_rate_at
from .kernels import (
    contact_force,
    cross,
    exp_small,
    fmax,
    fmin,
    matTvec,
    matvec,
    relative_rotation_vector,
    rotate_frame,
)

# failure codes reported per snake
FAIL_NONE = 0
FAIL_NONFINITE = 1
FAIL_VELOCITY = 2
FAIL_STRETCH = 3
FAIL_ROTATION = 4
FAIL_PENETRATION = 5

MAX_SPEED = 50.0  # m/s, absurd for a 0.8 m snake
# m from the origin: a bound on a finite state, far beyond any terrain (georeferenced scans in UTM
# coordinates lie within 1e7 m; float64 keeps 1e-9 m resolution there)
MAX_DIST = 1.0e8

# the working precision of everything but the node positions; the single-precision engine is this
# source with REAL = np.float32 (snakenav.jit.to_float32).  The positions stay float64 in both: in
# float32 the kinematic step x += dt v adds ~1e-7 m to ~1 m, and its rounding (3e-8 m per node per
# step, a random forcing of the stiff stretch modes) heated a resting snake to ~4 mm/s
# (docs/engine.md).  The operators take the chords in float64 and convert them; they convert the
# frames' entries where they read them (REAL(...): a no-op in float64, and where the frames are
# already in the working precision)
REAL = np.float64


# ---- 1./7. kinematics --------------------------------------------------------------------

@kernel
def drift_node(i, j, x, v, h):
    """Node i: x += h v (the kinematic half step of position Verlet, section 3.4)."""
    x[0, i, j] += h * v[0, i, j]
    x[1, i, j] += h * v[1, i, j]
    x[2, i, j] += h * v[2, i, j]


@kernel
def drift_element(i, j, Q, w, h):
    """Element i: Q <- exp(-h [w]x) Q, w in the local frame (eq. 3.13)."""
    (Q[0, i, j], Q[1, i, j], Q[2, i, j], Q[3, i, j], Q[4, i, j], Q[5, i, j],
     Q[6, i, j], Q[7, i, j], Q[8, i, j]) = rotate_frame(
        Q[0, i, j], Q[1, i, j], Q[2, i, j], Q[3, i, j], Q[4, i, j], Q[5, i, j],
        Q[6, i, j], Q[7, i, j], Q[8, i, j], h * w[0, i, j], h * w[1, i, j], h * w[2, i, j])


@kernel
def orthonormalise_frame(i, j, Q):
    """Element i: Q <- 1.5 Q - 0.5 Q Q^T Q, one Newton step towards the nearest rotation (the
    polar factor; the error e = Q Q^T - I becomes O(e^2)).  The single-precision engine applies it
    at every sample: the rotations' rounding (~6e-8 per step in float32) would otherwise let the
    frames drift from orthonormal over 10^6 steps."""
    a0 = Q[0, i, j]; a1 = Q[1, i, j]; a2 = Q[2, i, j]  # noqa: E702
    b0 = Q[3, i, j]; b1 = Q[4, i, j]; b2 = Q[5, i, j]  # noqa: E702
    c0 = Q[6, i, j]; c1 = Q[7, i, j]; c2 = Q[8, i, j]  # noqa: E702
    # the symmetric Gram matrix G = Q Q^T (rows' dot products)
    gaa = a0 * a0 + a1 * a1 + a2 * a2
    gbb = b0 * b0 + b1 * b1 + b2 * b2
    gcc = c0 * c0 + c1 * c1 + c2 * c2
    gab = a0 * b0 + a1 * b1 + a2 * b2
    gac = a0 * c0 + a1 * c1 + a2 * c2
    gbc = b0 * c0 + b1 * c1 + b2 * c2
    # Q <- (1.5 I - 0.5 G) Q
    haa = 1.5 - 0.5 * gaa
    hbb = 1.5 - 0.5 * gbb
    hcc = 1.5 - 0.5 * gcc
    hab = -0.5 * gab
    hac = -0.5 * gac
    hbc = -0.5 * gbc
    Q[0, i, j] = haa * a0 + hab * b0 + hac * c0
    Q[1, i, j] = haa * a1 + hab * b1 + hac * c1
    Q[2, i, j] = haa * a2 + hab * b2 + hac * c2
    Q[3, i, j] = hab * a0 + hbb * b0 + hbc * c0
    Q[4, i, j] = hab * a1 + hbb * b1 + hbc * c1
    Q[5, i, j] = hab * a2 + hbb * b2 + hbc * c2
    Q[6, i, j] = hac * a0 + hbc * b0 + hcc * c0
    Q[7, i, j] = hac * a1 + hbc * b1 + hcc * c1
    Q[8, i, j] = hac * a2 + hbc * b2 + hcc * c2


# ---- muscles ------------------------------------------------------------------------------

@keep_float64
@kernel
def muscle_waves(t, ramp, omega, lat_amp, lat_phase, vert_amp, vert_phase):
    """sin and cos of the two travelling waves' temporal phases at time t, times their amplitudes
    (float64 in the single-precision engine too: omega t reaches 1e4 rad in an hour).

    Lateral and vertical phase omega t - 2 pi Phi, amplitude A, both ramped up linearly over
    ``ramp`` seconds after a reset.  Returns (A_l sin, A_l cos, A_v sin, A_v cos).
    """
    r = fmin(1.0, t / ramp) if ramp > 0.0 else 1.0
    pl = omega * t - 2.0 * math.pi * lat_phase
    pv = omega * t - 2.0 * math.pi * vert_phase
    return (r * lat_amp * math.sin(pl), r * lat_amp * math.cos(pl),
            r * vert_amp * math.sin(pv), r * vert_amp * math.cos(pv))


@kernel
def muscle_couples(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hraise, raise_torque, raise_lateral,
                   raise_vertical, raise_sin_pitch, gain, lift_extra, lift_cap, tan, Q):
    """Muscle couple at the node between elements i and i+1 (lab frame, then local), as
    (a0, a1, a2, b0, b1, b2): a in element i+1's frame (added to its couple), b in element i's
    (subtracted from its couple); :func:`muscle_torque` adds them.

    m(s, t) = beta(s) sin(omega t - k s - 2 pi Phi) from sin(a - b) = sin a cos b - cos a sin b
    with the spatial part k s precomputed (sks, cks); lateral about +z, vertical about the
    horizontal binormal z x t; + to element i+1, - to element i.  Head raising at activation
    h = hraise[j] (snakenav.config.HeadRaiseSpec): the lateral couple times 1 - h raise_lateral,
    the vertical wave's couple times 1 - h raise_vertical, and a couple -h raise_torque f about z x t (negative: it turns the head-side element up),
    f = clip(1 - sin(pitch) / raise_sin_pitch, 0, 1) with sin(pitch) the upward slope of the
    mean tangent at the node (towards the head): the couple fades out as the node's pitch
    approaches the largest pitch, so the segment settles raised instead of being turned past
    vertical (a constant couple flips it over: docs/parameters.md).
    Lift amplification at gain zeta = gain[j] (snakenav.config.LiftAmplificationSpec): the
    vertical envelope beta_v + (zeta - 1) lift_extra, at most lift_cap.
    """
    h = hraise[j]
    env = fmin(beta_v[i] + (gain[j] - 1.0) * lift_extra[i], lift_cap[i])
    m_l = beta_l[i] * (wave[0, j] * cks_l[i] - wave[1, j] * sks_l[i]) * (1.0 - h * raise_lateral[i])
    ax = tan[0, i, j] + tan[0, i + 1, j]
    ay = tan[1, i, j] + tan[1, i + 1, j]
    az = tan[2, i, j] + tan[2, i + 1, j]
    up = az / (math.sqrt(ax * ax + ay * ay + az * az) + 1e-12)  # sin(pitch) of the mean tangent
    f = fmin(fmax(1.0 - up / raise_sin_pitch, 0.0), 1.0)
    m_v = (env * (1.0 - h * raise_vertical[i]) * (wave[2, j] * cks_v[i] - wave[3, j] * sks_v[i])
           - h * raise_torque[i] * f)
    hinv = m_v / (math.sqrt(ax * ax + ay * ay) + 1e-12)
    mx = -ay * hinv
    my = ax * hinv
    mz = m_l
    a0, a1, a2 = matvec(REAL(Q[0, i + 1, j]), REAL(Q[1, i + 1, j]), REAL(Q[2, i + 1, j]), REAL(Q[3, i + 1, j]),
                        REAL(Q[4, i + 1, j]), REAL(Q[5, i + 1, j]), REAL(Q[6, i + 1, j]), REAL(Q[7, i + 1, j]),
                        REAL(Q[8, i + 1, j]), mx, my, mz)
    b0, b1, b2 = matvec(REAL(Q[0, i, j]), REAL(Q[1, i, j]), REAL(Q[2, i, j]), REAL(Q[3, i, j]), REAL(Q[4, i, j]),
                        REAL(Q[5, i, j]), REAL(Q[6, i, j]), REAL(Q[7, i, j]), REAL(Q[8, i, j]), mx, my, mz)
    return a0, a1, a2, b0, b1, b2


@kernel
def muscle_torque(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hraise, raise_torque, raise_lateral,
                  raise_vertical, raise_sin_pitch, gain, lift_extra, lift_cap, tan, Q, tq):
    """The muscle couple at node i (:func:`muscle_couples`): + to element i+1, - to element i."""
    a0, a1, a2, b0, b1, b2 = muscle_couples(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hraise,
                                            raise_torque, raise_lateral, raise_vertical, raise_sin_pitch, gain,
                                            lift_extra, lift_cap, tan, Q)
    tq[0, i + 1, j] += a0
    tq[1, i + 1, j] += a1
    tq[2, i + 1, j] += a2
    tq[0, i, j] -= b0
    tq[1, i, j] -= b1
    tq[2, i, j] -= b2


@kernel
def muscle_store(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hraise, raise_torque, raise_lateral,
                 raise_vertical, raise_sin_pitch, gain, lift_extra, lift_cap, tan, Q, nc):
    """The muscle couple at node i into nc[:, i] (rows 0-2: on element i, rows 3-5: on element
    i+1) for :func:`node_couples_to_element`."""
    a0, a1, a2, b0, b1, b2 = muscle_couples(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hraise,
                                            raise_torque, raise_lateral, raise_vertical, raise_sin_pitch, gain,
                                            lift_extra, lift_cap, tan, Q)
    nc[0, i, j] = -b0
    nc[1, i, j] = -b1
    nc[2, i, j] = -b2
    nc[3, i, j] = a0
    nc[4, i, j] = a1
    nc[5, i, j] = a2


@kernel
def node_couples_to_element(k, j, n, nc, tq):
    """Element k: tq[:, k] += the couples of its two Voronoi nodes stored in nc (node k - 1's
    rows 3-5, then node k's rows 0-2; the order in which adding them node by node does it).

    The CPU driver's sweeps store each node's couples and add them element by element: a loop
    over snakes that writes two rows (elements i and i+1) of one array ran as scalar code (the
    vectoriser's run-time overlap checks failed), about 5x slower than one that writes one row."""
    for c in range(3):
        if k >= 1:
            tq[c, k, j] += nc[3 + c, k - 1, j]
        if k <= n - 2:
            tq[c, k, j] += nc[c, k, j]


# ---- 2./3. internal forces and torques ----------------------------------------------------

@kernel
def element_internal(i, j, x, v, Q, w, l0, S, J, e, tan, ff, tq):
    """Element i: stretch e, tangent, internal force and the element's couples.

    Shear/stretch n = S sigma with sigma = e Q t - d3 (eq. 2.10-2.11, 3.6), lab-frame force
    Q^T n / e; couples (Q t x n) l0 (shear couple, eq. 3.9), Lagrangian transport
    (J w / e) x w and unsteady dilatation (J w / e) (de/dt) / e (eq. 3.10).  Writes e[i],
    tan[:, i], ff[:, i] and sets tq[:, i] (the bend/twist and external couples add to it).
    """
    inv_l0 = 1.0 / l0[i]
    dx = REAL(x[0, i + 1, j] - x[0, i, j])  # the chord in float64, then in the working precision
    dy = REAL(x[1, i + 1, j] - x[1, i, j])
    dz = REAL(x[2, i + 1, j] - x[2, i, j])
    ln = math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-14
    inv_ln = 1.0 / ln
    ei = ln * inv_l0
    e[i, j] = ei
    tx = dx * inv_ln
    ty = dy * inv_ln
    tz = dz * inv_ln
    tan[0, i, j] = tx
    tan[1, i, j] = ty
    tan[2, i, j] = tz
    q00 = REAL(Q[0, i, j]); q01 = REAL(Q[1, i, j]); q02 = REAL(Q[2, i, j])  # noqa: E702
    q10 = REAL(Q[3, i, j]); q11 = REAL(Q[4, i, j]); q12 = REAL(Q[5, i, j])  # noqa: E702
    q20 = REAL(Q[6, i, j]); q21 = REAL(Q[7, i, j]); q22 = REAL(Q[8, i, j])  # noqa: E702
    # local tangent Q t and shear strain sigma = e Q t - (0, 0, 1)
    lx, ly, lz = matvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, tx, ty, tz)
    n1 = S[0, i] * (ei * lx)
    n2 = S[1, i] * (ei * ly)
    n3 = S[2, i] * (ei * lz - 1.0)
    gx, gy, gz = matTvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, n1, n2, n3)
    inv_e = 1.0 / ei
    ff[0, i, j] = gx * inv_e
    ff[1, i, j] = gy * inv_e
    ff[2, i, j] = gz * inv_e
    sx, sy, sz = cross(lx, ly, lz, n1, n2, n3)
    # dilatation rate de/dt = (dx . dv) / (l l0)
    dvx = v[0, i + 1, j] - v[0, i, j]
    dvy = v[1, i + 1, j] - v[1, i, j]
    dvz = v[2, i + 1, j] - v[2, i, j]
    edot = (dx * dvx + dy * dvy + dz * dvz) * inv_ln * inv_l0
    w0 = w[0, i, j]; w1 = w[1, i, j]; w2 = w[2, i, j]  # noqa: E702
    j0 = J[0, i] * w0 * inv_e
    j1 = J[1, i] * w1 * inv_e
    j2 = J[2, i] * w2 * inv_e
    lt0, lt1, lt2 = cross(j0, j1, j2, w0, w1, w2)
    ud = edot * inv_e
    tq[0, i, j] = sx * l0[i] + lt0 + j0 * ud
    tq[1, i, j] = sy * l0[i] + lt1 + j1 * ud
    tq[2, i, j] = sz * l0[i] + lt2 + j2 * ud


@kernel
def voronoi_curvature(i, j, Q, kap, vrs):
    """Voronoi node i (between elements i and i+1): kappa D0 = log(Q_{i+1} Q_i^T) (eq. 3.5),
    and 1 - cos of the relative rotation (vrs, the large-angle check)."""
    k0, k1, k2, vers = relative_rotation_vector(
        Q[0, i, j], Q[1, i, j], Q[2, i, j], Q[3, i, j], Q[4, i, j], Q[5, i, j],
        Q[6, i, j], Q[7, i, j], Q[8, i, j],
        Q[0, i + 1, j], Q[1, i + 1, j], Q[2, i + 1, j], Q[3, i + 1, j], Q[4, i + 1, j],
        Q[5, i + 1, j], Q[6, i + 1, j], Q[7, i + 1, j], Q[8, i + 1, j])
    kap[0, i, j] = k0
    kap[1, i, j] = k1
    kap[2, i, j] = k2
    vrs[i, j] = vers


@kernel
def bend_twist_couples(i, j, kap, e, l0, D0, Bm):
    """Bend/twist couple tau = B kappa at Voronoi node i (eq. 2.12, 3.7-3.8), as (p0, p1, p2,
    m0, m1, m2): p on element i, m on element i+1.

    Delta(tau / eps^3) (+ to element i, - to element i+1) and the curvature transport
    A[(kappa x tau) D0 / eps^3] (half to each neighbour), eps the Voronoi dilatation.
    """
    inv_D0 = 1.0 / D0[i]
    k0 = kap[0, i, j] * inv_D0
    k1 = kap[1, i, j] * inv_D0
    k2 = kap[2, i, j] * inv_D0
    c0 = Bm[0, i] * inv_D0 * kap[0, i, j]
    c1 = Bm[1, i] * inv_D0 * kap[1, i, j]
    c2 = Bm[2, i] * inv_D0 * kap[2, i, j]
    eps = e[i, j] * (0.5 * l0[i] * inv_D0) + e[i + 1, j] * (0.5 * l0[i + 1] * inv_D0)
    inv_eps3 = 1.0 / (eps * eps * eps)
    x0, x1, x2 = cross(k0, k1, k2, c0, c1, c2)
    hq = 0.5 * D0[i] * inv_eps3
    return (c0 * inv_eps3 + hq * x0, c1 * inv_eps3 + hq * x1, c2 * inv_eps3 + hq * x2,
            -c0 * inv_eps3 + hq * x0, -c1 * inv_eps3 + hq * x1, -c2 * inv_eps3 + hq * x2)


@kernel
def voronoi_bend_twist(i, j, kap, e, l0, D0, Bm, tq):
    """The bend/twist couple at Voronoi node i (:func:`bend_twist_couples`) added to elements i and i+1."""
    p0, p1, p2, m0, m1, m2 = bend_twist_couples(i, j, kap, e, l0, D0, Bm)
    tq[0, i, j] += p0
    tq[1, i, j] += p1
    tq[2, i, j] += p2
    tq[0, i + 1, j] += m0
    tq[1, i + 1, j] += m1
    tq[2, i + 1, j] += m2


@kernel
def bend_twist_store(i, j, kap, e, l0, D0, Bm, nc):
    """The bend/twist couple at Voronoi node i into nc[:, i] (:func:`node_couples_to_element`)."""
    (nc[0, i, j], nc[1, i, j], nc[2, i, j], nc[3, i, j], nc[4, i, j], nc[5, i, j]) = bend_twist_couples(
        i, j, kap, e, l0, D0, Bm)


@kernel
def node_forces(i, j, n, ff, mass, gravity, node_force, F):
    """Node i: internal force Delta(Q^T n / e) (eq. 3.11) + gravity + the constant node load."""
    fx0 = node_force[0, i]
    fy0 = node_force[1, i]
    fz0 = node_force[2, i] - mass[i] * gravity
    if i == 0:
        F[0, i, j] = ff[0, 0, j] + fx0
        F[1, i, j] = ff[1, 0, j] + fy0
        F[2, i, j] = ff[2, 0, j] + fz0
    elif i == n:
        F[0, i, j] = -ff[0, n - 1, j] + fx0
        F[1, i, j] = -ff[1, n - 1, j] + fy0
        F[2, i, j] = -ff[2, n - 1, j] + fz0
    else:
        F[0, i, j] = (ff[0, i, j] - ff[0, i - 1, j]) + fx0
        F[1, i, j] = (ff[1, i, j] - ff[1, i - 1, j]) + fy0
        F[2, i, j] = (ff[2, i, j] - ff[2, i - 1, j]) + fz0


# ---- 4. ground --------------------------------------------------------------------------------

@kernel
def store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status):
    """Element i of snake j: contact normal, gap and friction coefficients of one ground query
    (no contact, gap = 1e30, where the query found no ground: status != 0)."""
    if status != 0:
        gap = 1e30
    qn[0, i, j] = nx
    qn[1, i, j] = ny
    qn[2, i, j] = nz
    qg[i, j] = gap
    qmu[0, i, j] = mf
    qmu[1, i, j] = mb
    qmu[2, i, j] = mt


@kernel
def query_uniform_plane(i, j, x, hz, radius, mf, mb, mt, qn, qg, qmu):
    """Element i over the plane of one material (the fast path: no lookup) at height hz[j] above
    the snake's origin (x is relative to it; the plane's own height in the float64 engine)."""
    qn[0, i, j] = 0.0
    qn[1, i, j] = 0.0
    qn[2, i, j] = 1.0
    qg[i, j] = 0.5 * (x[2, i, j] + x[2, i + 1, j]) - hz[j] - radius
    qmu[0, i, j] = mf
    qmu[1, i, j] = mb
    qmu[2, i, j] = mt


@kernel
def query_plane_map(i, j, x, org, height, class_mu, base, regions, radius, qn, qg, qmu):
    """Element i over the plane with a friction map (snakenav.ground.plane.plane_query), at the
    element's centre org[:, j] + p (float64: the map is queried in absolute coordinates)."""
    px = org[0, j] + 0.5 * (x[0, i, j] + x[0, i + 1, j])
    py = org[1, j] + 0.5 * (x[1, i, j] + x[1, i + 1, j])
    pz = org[2, j] + 0.5 * (x[2, i, j] + x[2, i + 1, j])
    nx, ny, nz, gap, mf, mb, mt, status = plane_query(height, class_mu, base, regions, px, py, pz, radius)
    store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status)


@kernel
def mesh_query_hot(i, j, row, x, org, mesh, cache_f, cache_d):
    """First part of :func:`query_mesh`: element i's centre p = org[:, j] + its centre relative to
    the snake's origin (absolute, float64: the mesh search runs in float64 in both precisions) and
    the answer of its candidate cache (row ``row``), (ok, status, face, qx, qy, qz, d, px, py, pz);
    ok False: the list cannot prove the answer, call ``cached_nearest_rebuild``."""
    px = org[0, j] + 0.5 * (x[0, i, j] + x[0, i + 1, j])
    py = org[1, j] + 0.5 * (x[1, i, j] + x[1, i + 1, j])
    pz = org[2, j] + 0.5 * (x[2, i, j] + x[2, i + 1, j])
    ok, st, f, qx, qy, qz, d = cached_nearest_hot(mesh.x0, mesh.y0, mesh.inv_cell, mesh.nx, mesh.ny,
                                                  mesh.cutoff, mesh.face_data, mesh.cell_top, cache_f, cache_d,
                                                  row, px, py, pz)
    return ok, st, f, qx, qy, qz, d, px, py, pz


@kernel
def mesh_query_store(i, j, mesh, st, f, qx, qy, qz, d, px, py, pz, radius, qn, qg, qmu):
    """Last part of :func:`query_mesh`: the contact normal, gap and friction of element i from
    its nearest face.  Returns 1 when the element is outside the mesh's indexed region, else 0."""
    nx, ny, nz, gap, mf, mb, mt, status = contact_from_nearest(
        mesh.face_data, mesh.face_class, mesh.class_mu, st, f, qx, qy, qz, d, px, py, pz, radius)
    store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status)
    return 1 if status == 1 else 0


@kernel
def query_mesh(i, j, row, x, org, mesh, cache_f, cache_d, skin, radius, qn, qg, qmu):
    """Element i over a grid-indexed triangle mesh (snakenav.ground.grid), through the element's
    candidate cache in row ``row`` of cache_f / cache_d (the same answer as the plain grid
    query).  Returns 1 when the element is outside the mesh's indexed region, else 0.

    :func:`mesh_query_hot`, the cache rebuild where the list cannot answer, then
    :func:`mesh_query_store`.  The CPU driver calls the three itself: numba inlines a kernel at
    its own IR level, and inlined code holding a real call (the rebuild) made it count
    references of every array passed in, ~60 ns per element-step, a quarter of the query."""
    ok, st, f, qx, qy, qz, d, px, py, pz = mesh_query_hot(i, j, row, x, org, mesh, cache_f, cache_d)
    if not ok:
        st, f, qx, qy, qz, d = cached_nearest_rebuild(mesh, cache_f, cache_d, row, skin, px, py, pz)
    return mesh_query_store(i, j, mesh, st, f, qx, qy, qz, d, px, py, pz, radius, qn, qg, qmu)


@kernel
def element_contact(i, j, n, F, v, Q, w, tan, qn, qg, qmu, mass, radius, k_c, nu_c, surf_tol,
                    slip_tol, law, deep_tol, cF, tq, cll, cml):
    """Ground reaction and friction on element i (kernels.contact_force, eq. 4.8 and
    PyElastica's anisotropic Coulomb friction), from the element's share of the nodal forces.

    ``law``: the contact code, the friction law (0 "total", 1 "cancellation",
    kernels.contact_force) plus 2 for the friction-only lateral sensing (ground.contact.LATERAL_SENSING).
    Stores the contact force in cF[:, i], adds its rolling-friction couple to tq[:, i] and
    records the lateral (along z x t) and vertical contact force (cll: this step, cml: summed);
    the lateral one is that of the whole contact force, or of its friction part alone (the
    force less the normal reaction N n) with the friction-only sensing.
    Returns 1 when the element is deeper than ``deep_tol`` (deep penetration), else 0.
    """
    mi = mass[i]
    mj = mass[i + 1]
    inv_m = 1.0 / (mi + mj)
    hl = 1.0 if i == 0 else 0.5
    hr = 1.0 if i == n - 1 else 0.5
    # total force on the element (nodal forces shared half/half, ends whole)
    fx = hl * F[0, i, j] + hr * F[0, i + 1, j]
    fy = hl * F[1, i, j] + hr * F[1, i + 1, j]
    fz = hl * F[2, i, j] + hr * F[2, i + 1, j]
    vx = (mi * v[0, i, j] + mj * v[0, i + 1, j]) * inv_m
    vy = (mi * v[1, i, j] + mj * v[1, i + 1, j]) * inv_m
    vz = (mi * v[2, i, j] + mj * v[2, i + 1, j]) * inv_m
    q00 = REAL(Q[0, i, j]); q01 = REAL(Q[1, i, j]); q02 = REAL(Q[2, i, j])  # noqa: E702
    q10 = REAL(Q[3, i, j]); q11 = REAL(Q[4, i, j]); q12 = REAL(Q[5, i, j])  # noqa: E702
    q20 = REAL(Q[6, i, j]); q21 = REAL(Q[7, i, j]); q22 = REAL(Q[8, i, j])  # noqa: E702
    ox, oy, oz = matTvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, w[0, i, j], w[1, i, j], w[2, i, j])
    tx = tan[0, i, j]
    ty = tan[1, i, j]
    tz = tan[2, i, j]
    Fx, Fy, Fz, Tx, Ty, Tz, Nn, fa, fr = contact_force(
        fx, fy, fz, vx, vy, vz, ox, oy, oz, tx, ty, tz,
        qn[0, i, j], qn[1, i, j], qn[2, i, j], qg[i, j], radius,
        qmu[0, i, j], qmu[1, i, j], qmu[2, i, j], k_c, nu_c, surf_tol, slip_tol, law % 2)
    cF[0, i, j] = Fx
    cF[1, i, j] = Fy
    cF[2, i, j] = Fz
    a0, a1, a2 = matvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, Tx, Ty, Tz)
    tq[0, i, j] += a0
    tq[1, i, j] += a1
    tq[2, i, j] += a2
    hinv = 1.0 / (math.sqrt(tx * tx + ty * ty) + 1e-12)
    if law >= 2:  # the friction force alone: the contact force less the normal reaction
        flat = (-ty * (Fx - Nn * qn[0, i, j]) + tx * (Fy - Nn * qn[1, i, j])) * hinv
    else:
        flat = (-ty * Fx + tx * Fy) * hinv
    cll[0, i, j] = flat
    cll[1, i, j] = Fz
    cml[0, i, j] += flat
    cml[1, i, j] += Fz
    return 1 if qg[i, j] < -deep_tol else 0


@kernel
def node_contact(i, j, n, cF, F):
    """Node i: half of each neighbouring element's contact force (the ends: half of one)."""
    for c in range(3):
        if i == 0:
            F[c, 0, j] += 0.5 * cF[c, 0, j]
        elif i == n:
            F[c, n, j] += 0.5 * cF[c, n - 1, j]
        else:
            F[c, i, j] += 0.5 * (cF[c, i - 1, j] + cF[c, i, j])


# ---- 5./6. dynamics and dissipation ---------------------------------------------------------

@kernel
def kick_node(c, i, j, v, F, mass, dt, damp_v):
    """Component c of node i: v += dt F / m (eq. 3.12), then the exact Rayleigh decay exp(-nu dt)."""
    v[c, i, j] = (v[c, i, j] + (dt / mass[i]) * F[c, i, j]) * damp_v


@kernel
def kick_element(c, i, j, w, tq, J, e, dt, rot_rate, rot_decay):
    """Component c of element i: w += dt e J^-1 C (eq. 3.14), then the decay exp(-r dt e)
    = exp(-r dt) exp(-r dt (e - 1)) (the second factor ~ 1, a short series)."""
    ei = e[i, j]
    w[c, i, j] = ((w[c, i, j] + (dt / J[c, i]) * ei * tq[c, i, j]) * rot_decay[c, i]
                  * exp_small(-rot_rate[c, i] * dt * (ei - 1.0)))


# ---- sensing --------------------------------------------------------------------------------

@keep_float64
@kernel
def sense_update(j, b, ks, alive, sacc, sense_every, hdt, sigma_w, eta, eta_tau, eta_min,
                 theta, omega, r, hhat, seed, count, H_acc, sense_samples):
    """The two FPF groups of snake b (snakenav.sensing.fpf_update_lane) on the mean mid-body
    lateral and vertical contact force of the last sensing interval (sacc[:, j] summed over its
    ``sense_every`` steps): dZ = F hdt + sigma_w sqrt(hdt) xi, xi = gaussian(seed, group, count).
    Accumulates |hhat| hdt into H_acc and records sample ks; resets sacc[:, j]."""
    if alive == 0:
        sacc[0, j] = 0.0
        sacc[1, j] = 0.0
        return
    fl = sacc[0, j] / sense_every  # mean force over the interval [N]
    fv = sacc[1, j] / sense_every
    sacc[0, j] = 0.0
    sacc[1, j] = 0.0
    sq = sigma_w * math.sqrt(hdt)
    c = count[b]
    eta_c = learning_rate_at(eta, eta_tau, eta_min, c, hdt)
    sense_samples[ks, 0, b] = fl
    sense_samples[ks, 1, b] = fv
    # one call site with the group g a loop variable: a literal group number (0, 1) at two call
    # sites would make numba compile fpf_lane once for each
    for g in range(2):
        dZ = (fl if g == 0 else fv) * hdt + sq * gaussian(seed[b], g, c)
        h = fpf_lane(theta, omega, r, hhat, g, b, dZ, hdt, sigma_w, eta_c)
        H_acc[g, b] += abs(h) * hdt
        sense_samples[ks, 2 + g, b] = h
    count[b] = c + 1


def _fpf_lane(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta):
    """A real call into the FPF lane update on the CPU (scalar code: inlining it only slows
    compiling); inlined by the GPU compiler like every device function."""
    return fpf_update_lane(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta)


fpf_lane = keep_float64(njit(cache=True)(_fpf_lane))


# ---- failure checks and samples --------------------------------------------------------------

@kernel
def failure_code(j, n, x, v, e, w, maxrot, deep, dt):
    """Why snake j must be frozen, or FAIL_NONE: > 120 deg between neighbouring elements
    (1 - cos > 1.5) or a NaN curvature, a non-finite or far-away state, a node faster than
    MAX_SPEED, deep penetration, a stretch outside [0.5, 2], or > 1 rad rotation per step."""
    code = FAIL_NONE
    if maxrot > 1.5 or not (maxrot == maxrot):
        code = FAIL_ROTATION
    for i in range(n + 1):
        for c in range(3):
            if not (abs(x[c, i, j]) < MAX_DIST and abs(v[c, i, j]) < 1e30):
                code = FAIL_NONFINITE
        sp = v[0, i, j] ** 2 + v[1, i, j] ** 2 + v[2, i, j] ** 2
        if code == FAIL_NONE and not sp < MAX_SPEED * MAX_SPEED:
            code = FAIL_VELOCITY
    if code == FAIL_NONE and deep != 0:
        code = FAIL_PENETRATION
    for i in range(n):
        if code == FAIL_NONE and not (0.5 < e[i, j] < 2.0):
            code = FAIL_STRETCH
        ww = w[0, i, j] ** 2 + w[1, i, j] ** 2 + w[2, i, j] ** 2
        if code == FAIL_NONE and not ww * dt * dt < 1.0:  # > 1 rad per step
            code = FAIL_ROTATION
    return code


@kernel
def keep_snapshot(j, n, x, v, Q, w, snap_x, snap_v, snap_Q, snap_w):
    """Snake j's state is good: remember it."""
    for c in range(3):
        for i in range(n + 1):
            snap_x[c, i, j] = x[c, i, j]
            snap_v[c, i, j] = v[c, i, j]
        for i in range(n):
            snap_w[c, i, j] = w[c, i, j]
    for c in range(9):
        for i in range(n):
            snap_Q[c, i, j] = Q[c, i, j]


@kernel
def restore_snapshot(j, n, x, v, Q, w, snap_x, snap_Q):
    """Snake j is frozen: back to its last good configuration, at rest (the lane keeps
    computing values that are thrown away here, so a CPU block stays vectorised)."""
    for c in range(3):
        for i in range(n + 1):
            x[c, i, j] = snap_x[c, i, j]
            v[c, i, j] = 0.0
        for i in range(n):
            w[c, i, j] = 0.0
    for c in range(9):
        for i in range(n):
            Q[c, i, j] = snap_Q[c, i, j]


@keep_float64
@kernel
def record_sample(j, b, k, n, x, org, v, mass, inv_total_mass, cll, i_mid0, i_mid1, com_samples, mid_samples):
    """Sample k of snake b: centre of mass (org[:, j] + that of x, relative to the snake's
    origin), its velocity, and the net lateral and vertical contact force on the central 20 % of
    the body (elements i_mid0 .. i_mid1 - 1); summed in float64 in both precisions."""
    cx = 0.0; cy = 0.0; cz = 0.0; ux = 0.0; uy = 0.0; uz = 0.0  # noqa: E702
    for i in range(n + 1):
        mi = mass[i]
        cx += mi * x[0, i, j]; cy += mi * x[1, i, j]; cz += mi * x[2, i, j]  # noqa: E702
        ux += mi * v[0, i, j]; uy += mi * v[1, i, j]; uz += mi * v[2, i, j]  # noqa: E702
    com_samples[k, 0, b] = org[0, j] + cx * inv_total_mass
    com_samples[k, 1, b] = org[1, j] + cy * inv_total_mass
    com_samples[k, 2, b] = org[2, j] + cz * inv_total_mass
    com_samples[k, 3, b] = ux * inv_total_mass
    com_samples[k, 4, b] = uy * inv_total_mass
    com_samples[k, 5, b] = uz * inv_total_mass
    fl = 0.0
    fv = 0.0
    for i in range(i_mid0, i_mid1):
        fl += cll[0, i, j]
        fv += cll[1, i, j]
    mid_samples[k, 0, b] = fl
    mid_samples[k, 1, b] = fv
