"""The batched, compiled time-step loop: one call advances B snakes by many steps.

Operator order of one position-Verlet step (Gazzola et al. 2018, section 3), as PyElastica
does it:

1. kinematic half step   x += dt/2 v,  Q <- exp(-dt/2 [w]x) Q
2. internal forces       shear/stretch (eq. 2.10-2.11 of the paper: n = S (sigma - sigma0))
3. internal torques      bend/twist (tau = B kappa), shear couple, Lagrangian transport,
                         unsteady dilatation
4. external loads        gravity, two-wave muscle torques, ground contact and friction
5. dynamic step          v += dt F/m,  w += dt e J^-1 (C)
6. dissipation           exact exponential decay of v and w (Rayleigh damping)
7. kinematic half step

The loop runs in parallel over blocks of snakes (``prange``); inside a block every
operator is an outer loop over nodes/elements and an inner loop over the block's snakes,
which are contiguous in memory (batch axis last) so the inner loop vectorises.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..ground.grid import (CACHE_SLOTS, DEFAULT_SKIN, cached_nearest_hot, cached_nearest_rebuild,
                           contact_from_nearest)
from ..ground.plane import plane_query
from ..sensing import fpf_update_lane, gaussian, learning_rate_at
from .kernels import (contact_force, cross, exp_small, matTvec, matvec, relative_rotation_vector,
                      rotate_frame)

_fm = {"contract", "reassoc", "nsz", "arcp"}

# failure codes reported per snake
FAIL_NONE = 0
FAIL_NONFINITE = 1
FAIL_VELOCITY = 2
FAIL_STRETCH = 3
FAIL_ROTATION = 4
FAIL_PENETRATION = 5
FAIL_NAMES = {FAIL_NONE: "", FAIL_NONFINITE: "non-finite state", FAIL_VELOCITY: "node speed above limit",
              FAIL_STRETCH: "element stretch outside [0.5, 2]", FAIL_ROTATION: "rotation above 1 rad per step or 120 deg between elements",
              FAIL_PENETRATION: "deep penetration: an element's centreline reached the ground surface (penetration above R), "
                                "e.g. a body behind a one-sided wall or under an overlapping layer"}

MAX_SPEED = 50.0  # m/s, absurd for a 0.8 m snake
# m from the origin: a bound on a finite state, far beyond any terrain (georeferenced scans in UTM
# coordinates lie within 1e7 m; float64 keeps 1e-9 m resolution there)
MAX_DIST = 1.0e8


@njit(inline="always")
def _store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status):
    """Element i of lane j: contact normal, gap and friction coefficients of one ground query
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


@njit(cache=True, error_model="numpy")
def _mesh_query_block(m0, m1, m2, m3, m4, m5, m6, m7, m8, m9, m10, m11, cache_f, cache_d, skin,
                      xl, n, W, radius, qn, qg, qmu, offl):
    """Mesh contact data of every element of a block: one real call per step (not inlined: the
    grid search is scalar code and would only slow compiling).

    (The mesh tuple arrives unpacked: numba's parallel loops cannot take nested tuples.)  Each
    element (i, j) keeps its candidate cache in row i * W + j of cache_f / cache_d
    (`snakenav.ground.grid.cached_nearest_hot`: the same result as the plain grid query).
    """
    ground = (m0, m1, m2, m3, m4, m5, m6, m7, m8, m9, m10, m11)
    for i in range(n):
        for j in range(W):
            px = 0.5 * (xl[0, i, j] + xl[0, i + 1, j])
            py = 0.5 * (xl[1, i, j] + xl[1, i + 1, j])
            pz = 0.5 * (xl[2, i, j] + xl[2, i + 1, j])
            # the arrays go one by one into the hot path (see the speed note in grid.py)
            ok, st, f, qx, qy, qz, d = cached_nearest_hot(m0, m1, m2, m3, m4, m5, m8, cache_f,
                                                          cache_d, i * W + j, px, py, pz)
            if not ok:
                st, f, qx, qy, qz, d = cached_nearest_rebuild(ground, cache_f, cache_d, i * W + j,
                                                              skin, px, py, pz)
            nx, ny, nz, gap, mf, mb, mt, status = contact_from_nearest(
                m8, m9, m10, st, f, qx, qy, qz, d, px, py, pz, radius)
            if status == 1:  # outside the terrain's indexed region
                offl[j] += 1
            _store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status)


@njit(cache=True)
def _fpf_lane_call(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta):
    """A real call into the FPF lane update (scalar code; inlining it only slows compiling)."""
    return fpf_update_lane(theta, omega, r, hhat, g, b, dZ, dt, sigma_w, eta)


LANES = 32  # most snakes per block: the inner loops over them run in SIMD registers


@njit(inline="always")
def _copy_lanes(dst, d0, src, s0, W):
    """dst[c, i, d0 + j] = src[c, i, s0 + j] for W lanes: a block's state in or out."""
    for c in range(src.shape[0]):
        for i in range(src.shape[1]):
            for j in range(W):
                dst[c, i, d0 + j] = src[c, i, s0 + j]


@njit(inline="always", fastmath=_fm, error_model="numpy")
def _drift(xl, vl, Ql, wl, h, n, W):
    """Kinematic step of length h: x += h v, Q <- exp(-h [w]x) Q (block-local arrays)."""
    for c in range(3):
        for i in range(n + 1):
            for j in range(W):
                xl[c, i, j] += h * vl[c, i, j]
    for i in range(n):
        for j in range(W):
            (Ql[0, i, j], Ql[1, i, j], Ql[2, i, j], Ql[3, i, j], Ql[4, i, j], Ql[5, i, j],
             Ql[6, i, j], Ql[7, i, j], Ql[8, i, j]) = rotate_frame(
                Ql[0, i, j], Ql[1, i, j], Ql[2, i, j], Ql[3, i, j], Ql[4, i, j], Ql[5, i, j],
                Ql[6, i, j], Ql[7, i, j], Ql[8, i, j],
                h * wl[0, i, j], h * wl[1, i, j], h * wl[2, i, j])


@njit(parallel=True, fastmath=_fm, error_model="numpy", cache=True)
def advance_kernel(
    # model (shared by the batch)
    l0, D0, mass, J, S, Bm, rot_rate, rot_decay, node_force, clamp_tail, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, scal,
    ground,
    # state (batch axis last), updated in place
    x, v, Q, w, time, alive, fail_time, fail_code,
    # controls (B,)
    lat_amp, lat_phase, vert_amp, vert_phase,
    # run
    n_steps, sample_every, lanes,
    # outputs
    com_samples, mid_samples, contact_last, contact_mean, off_ground,
    # sensing (coupled-oscillator FPF, snakenav.sensing), updated in place
    fpf_on, sense_every, sigma_w, eta, eta_tau, eta_min, fpf_theta, fpf_omega, fpf_r, fpf_hhat, fpf_seed, fpf_count,
    sense_samples, H_acc,
):
    """Advance every snake by ``n_steps`` steps of ``scal[0]`` seconds (see module docstring).

    Shapes (n elements, B snakes, K = n_steps // sample_every samples):
    x, v (3, n+1, B) [m, m/s]; Q (9, n, B) row-major directors; w (3, n, B) local angular
    velocity [rad/s]; time, fail_time (B,) [s]; alive, fail_code (B,) int;
    com_samples (K, 6, B) centre of mass position and velocity; mid_samples (K, 2, B) net
    lateral and vertical contact force on the central 20 % of the body [N];
    contact_last / contact_mean (2, n, B) lateral and vertical contact force per element at
    the last step / averaged over the call; off_ground (B,) element-steps outside the ground.
    """
    dt, radius, gravity, damp_v, k_c, nu_c, surf_tol, slip_tol, omega, ramp, inv_wl_l, inv_wl_v, deep_tol = (
        scal[0], scal[1], scal[2], scal[3], scal[4], scal[5], scal[6], scal[7], scal[8], scal[9],
        scal[10], scal[11], scal[12])
    n = l0.shape[0]
    B = x.shape[2]
    i_mid0 = int(round(0.4 * n))
    i_mid1 = int(round(0.6 * n))
    total_mass = 0.0
    for i in range(n + 1):
        total_mass += mass[i]
    half = 0.5 * dt
    n_blocks = (B + lanes - 1) // lanes
    kind, height, class_mu, base, regions, mesh = ground
    m0, m1, m2, m3, m4, m5, m6, m7, m8, m9, m10, m11 = mesh
    uniform_plane = kind == 0 and regions.shape[0] == 0
    for blk in prange(n_blocks):
        # a runtime block width keeps LLVM from unrolling the lane loops into scalar code
        b0 = blk * lanes
        W = min(B, b0 + lanes) - b0
        # per-block workspace, allocated once per call
        e = np.empty((n, W))
        tan = np.empty((3, n, W))
        ff = np.empty((3, n, W))
        tq = np.empty((3, n, W))
        F = np.empty((3, n + 1, W))
        cF = np.empty((3, n, W))
        qn = np.empty((3, n, W))
        qg = np.empty((n, W))
        qmu = np.empty((3, n, W))
        wave = np.empty((4, W))
        maxrot = np.zeros(W)
        deep = np.zeros(W, dtype=np.int64)  # an element penetrated deeper than R since the last check
        sacc = np.zeros((2, W))
        kap = np.empty((3, n, W))
        vrs = np.empty((n, W))
        snap_x = np.empty((3, n + 1, W))
        snap_v = np.empty((3, n + 1, W))
        snap_Q = np.empty((9, n, W))
        snap_w = np.empty((3, n, W))
        snap_t = np.empty(W)
        # block-local copies of the state: LLVM vectorises the inner loops over j only on
        # arrays private to the block (with the global arrays it cannot rule out aliasing)
        xl = np.empty((3, n + 1, W))
        vl = np.empty((3, n + 1, W))
        Ql = np.empty((9, n, W))
        wl = np.empty((3, n, W))
        tl = np.empty(W)
        al = np.empty(W, dtype=np.int64)
        fcl = np.empty(W, dtype=np.int64)
        ftl = np.empty(W)
        offl = np.zeros(W, dtype=np.int64)
        la = np.empty(W)
        lp = np.empty(W)
        va_ = np.empty(W)
        vp = np.empty(W)
        cll = np.zeros((2, n, W))
        cml = np.zeros((2, n, W))
        # mesh contact: per-element candidate caches (rows i * W + j), empty at the start
        n_cache = n * W if kind == 1 else 1
        cache_f = np.zeros((n_cache, CACHE_SLOTS + 1), dtype=np.int32)
        cache_d = np.zeros((n_cache, CACHE_SLOTS + 4))
        for r in range(n_cache):
            cache_f[r, 0] = -1
        for j in range(W):
            b = b0 + j
            tl[j] = time[b]
            al[j] = alive[b]
            fcl[j] = fail_code[b]
            ftl[j] = fail_time[b]
            la[j] = lat_amp[b]
            lp[j] = lat_phase[b]
            va_[j] = vert_amp[b]
            vp[j] = vert_phase[b]
        _copy_lanes(xl, 0, x, b0, W)
        _copy_lanes(vl, 0, v, b0, W)
        _copy_lanes(wl, 0, w, b0, W)
        _copy_lanes(Ql, 0, Q, b0, W)
        snap_x[:] = xl
        snap_v[:] = vl
        snap_Q[:] = Ql
        snap_w[:] = wl
        snap_t[:] = tl
        sample = 0
        for step in range(n_steps):
            # ---- 1. kinematic half step (fused with the previous step's second half) ---------
            if step % sample_every == 0:
                _drift(xl, vl, Ql, wl, half, n, W)
            # muscle wave phases at t + dt/2: sin/cos of (omega t - 2 pi Phi), ramped
            for j in range(W):
                th = tl[j] + half
                r = min(1.0, th / ramp) if ramp > 0.0 else 1.0
                pl = omega * th - 2.0 * math.pi * lp[j]
                pv = omega * th - 2.0 * math.pi * vp[j]
                wave[0, j] = r * la[j] * math.sin(pl)
                wave[1, j] = r * la[j] * math.cos(pl)
                wave[2, j] = r * va_[j] * math.sin(pv)
                wave[3, j] = r * va_[j] * math.cos(pv)
            # ---- 2./3. element pass: stretch, shear, element torques ----------------------
            for i in range(n):
                inv_l0 = 1.0 / l0[i]
                for j in range(W):
                    dx = xl[0, i + 1, j] - xl[0, i, j]
                    dy = xl[1, i + 1, j] - xl[1, i, j]
                    dz = xl[2, i + 1, j] - xl[2, i, j]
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
                    q00 = Ql[0, i, j]; q01 = Ql[1, i, j]; q02 = Ql[2, i, j]
                    q10 = Ql[3, i, j]; q11 = Ql[4, i, j]; q12 = Ql[5, i, j]
                    q20 = Ql[6, i, j]; q21 = Ql[7, i, j]; q22 = Ql[8, i, j]
                    # local tangent Q t and shear strain sigma = e Q t - (0, 0, 1)
                    lx, ly, lz = matvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, tx, ty, tz)
                    n1 = S[0, i] * (ei * lx)
                    n2 = S[1, i] * (ei * ly)
                    n3 = S[2, i] * (ei * lz - 1.0)
                    # lab-frame internal force of the element, Q^T n / e
                    gx, gy, gz = matTvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, n1, n2, n3)
                    inv_e = 1.0 / ei
                    ff[0, i, j] = gx * inv_e
                    ff[1, i, j] = gy * inv_e
                    ff[2, i, j] = gz * inv_e
                    # shear/stretch couple (Q t x n) l0
                    sx, sy, sz = cross(lx, ly, lz, n1, n2, n3)
                    # dilatation rate de/dt = (dx . dv) / (l l0)
                    dvx = vl[0, i + 1, j] - vl[0, i, j]
                    dvy = vl[1, i + 1, j] - vl[1, i, j]
                    dvz = vl[2, i + 1, j] - vl[2, i, j]
                    edot = (dx * dvx + dy * dvy + dz * dvz) * inv_ln * inv_l0
                    w0 = wl[0, i, j]; w1 = wl[1, i, j]; w2 = wl[2, i, j]
                    j0 = J[0, i] * w0 * inv_e
                    j1 = J[1, i] * w1 * inv_e
                    j2 = J[2, i] * w2 * inv_e
                    # Lagrangian transport (J w / e) x w and unsteady dilatation (J w / e) de/dt / e
                    lt0, lt1, lt2 = cross(j0, j1, j2, w0, w1, w2)
                    ud = edot * inv_e
                    tq[0, i, j] = sx * l0[i] + lt0 + j0 * ud
                    tq[1, i, j] = sy * l0[i] + lt1 + j1 * ud
                    tq[2, i, j] = sz * l0[i] + lt2 + j2 * ud
            # ---- voronoi pass: curvature, then bend/twist couples and muscle torques ----------
            # (two loops: each stays small enough for LLVM to vectorise it across snakes)
            for i in range(n - 1):
                for j in range(W):
                    k0, k1, k2, vers = relative_rotation_vector(
                        Ql[0, i, j], Ql[1, i, j], Ql[2, i, j], Ql[3, i, j], Ql[4, i, j], Ql[5, i, j],
                        Ql[6, i, j], Ql[7, i, j], Ql[8, i, j],
                        Ql[0, i + 1, j], Ql[1, i + 1, j], Ql[2, i + 1, j], Ql[3, i + 1, j], Ql[4, i + 1, j],
                        Ql[5, i + 1, j], Ql[6, i + 1, j], Ql[7, i + 1, j], Ql[8, i + 1, j])
                    kap[0, i, j] = k0
                    kap[1, i, j] = k1
                    kap[2, i, j] = k2
                    vrs[i, j] = vers
            for i in range(n - 1):
                inv_D0 = 1.0 / D0[i]
                b0_ = Bm[0, i] * inv_D0
                b1_ = Bm[1, i] * inv_D0
                b2_ = Bm[2, i] * inv_D0
                la_ = 0.5 * l0[i] * inv_D0
                lb_ = 0.5 * l0[i + 1] * inv_D0
                hd = 0.5 * D0[i]
                for j in range(W):
                    # kappa = log(Q_{i+1} Q_i^T) / D0, tau = B kappa
                    k0 = kap[0, i, j] * inv_D0
                    k1 = kap[1, i, j] * inv_D0
                    k2 = kap[2, i, j] * inv_D0
                    c0 = b0_ * kap[0, i, j]
                    c1 = b1_ * kap[1, i, j]
                    c2 = b2_ * kap[2, i, j]
                    eps = e[i, j] * la_ + e[i + 1, j] * lb_
                    inv_eps3 = 1.0 / (eps * eps * eps)
                    # Delta(tau / eps^3): + to element i, - to element i+1;
                    # A[(kappa x tau) D0 / eps^3]: half to each neighbour
                    x0, x1, x2 = cross(k0, k1, k2, c0, c1, c2)
                    hq = hd * inv_eps3
                    tq[0, i, j] += c0 * inv_eps3 + hq * x0
                    tq[1, i, j] += c1 * inv_eps3 + hq * x1
                    tq[2, i, j] += c2 * inv_eps3 + hq * x2
                    tq[0, i + 1, j] += -c0 * inv_eps3 + hq * x0
                    tq[1, i + 1, j] += -c1 * inv_eps3 + hq * x1
                    tq[2, i + 1, j] += -c2 * inv_eps3 + hq * x2
            for i in range(n - 1):
                for j in range(W):
                    maxrot[j] = max(maxrot[j], vrs[i, j])
            for i in range(n - 1):
                for j in range(W):
                    # muscle torques (lab frame) at the node between elements i and i+1:
                    # lateral about +z, vertical about the horizontal binormal z x t
                    m_l = beta_l[i] * (wave[0, j] * cks_l[i] - wave[1, j] * sks_l[i])
                    m_v = beta_v[i] * (wave[2, j] * cks_v[i] - wave[3, j] * sks_v[i])
                    ax = tan[0, i, j] + tan[0, i + 1, j]
                    ay = tan[1, i, j] + tan[1, i + 1, j]
                    hinv = m_v / (math.sqrt(ax * ax + ay * ay) + 1e-12)
                    mx = -ay * hinv
                    my = ax * hinv
                    mz = m_l
                    a0, a1, a2 = matvec(Ql[0, i + 1, j], Ql[1, i + 1, j], Ql[2, i + 1, j], Ql[3, i + 1, j],
                                        Ql[4, i + 1, j], Ql[5, i + 1, j], Ql[6, i + 1, j], Ql[7, i + 1, j],
                                        Ql[8, i + 1, j], mx, my, mz)
                    tq[0, i + 1, j] += a0
                    tq[1, i + 1, j] += a1
                    tq[2, i + 1, j] += a2
                    a0, a1, a2 = matvec(Ql[0, i, j], Ql[1, i, j], Ql[2, i, j], Ql[3, i, j], Ql[4, i, j],
                                        Ql[5, i, j], Ql[6, i, j], Ql[7, i, j], Ql[8, i, j], mx, my, mz)
                    tq[0, i, j] -= a0
                    tq[1, i, j] -= a1
                    tq[2, i, j] -= a2
            # ---- nodal forces: internal (difference of element forces) + gravity ----------
            for c in range(3):
                for j in range(W):
                    F[c, 0, j] = ff[c, 0, j]
                    F[c, n, j] = -ff[c, n - 1, j]
                for i in range(1, n):
                    for j in range(W):
                        F[c, i, j] = ff[c, i, j] - ff[c, i - 1, j]
            for i in range(n + 1):
                mg = mass[i] * gravity
                fx0 = node_force[0, i]
                fy0 = node_force[1, i]
                fz0 = node_force[2, i] - mg
                for j in range(W):
                    F[0, i, j] += fx0
                    F[1, i, j] += fy0
                    F[2, i, j] += fz0
            # ---- ground query, then contact forces (vectorised) ---------------------------
            if uniform_plane:
                mf0 = class_mu[base, 0]
                mb0 = class_mu[base, 1]
                mt0 = class_mu[base, 2]
                for i in range(n):
                    for j in range(W):
                        qn[0, i, j] = 0.0
                        qn[1, i, j] = 0.0
                        qn[2, i, j] = 1.0
                        qg[i, j] = 0.5 * (xl[2, i, j] + xl[2, i + 1, j]) - height - radius
                        qmu[0, i, j] = mf0
                        qmu[1, i, j] = mb0
                        qmu[2, i, j] = mt0
            elif kind == 1:
                _mesh_query_block(m0, m1, m2, m3, m4, m5, m6, m7, m8, m9, m10, m11, cache_f, cache_d,
                                  DEFAULT_SKIN, xl, n, W, radius, qn, qg, qmu, offl)
            else:  # plane with a friction map
                for i in range(n):
                    for j in range(W):
                        px = 0.5 * (xl[0, i, j] + xl[0, i + 1, j])
                        py = 0.5 * (xl[1, i, j] + xl[1, i + 1, j])
                        pz = 0.5 * (xl[2, i, j] + xl[2, i + 1, j])
                        nx, ny, nz, gap, mf, mb, mt, status = plane_query(
                            height, class_mu, base, regions, px, py, pz, radius)
                        _store_query(qn, qg, qmu, i, j, nx, ny, nz, gap, mf, mb, mt, status)
            for i in range(n):
                mi = mass[i]
                mj = mass[i + 1]
                inv_m = 1.0 / (mi + mj)
                hl = 1.0 if i == 0 else 0.5
                hr = 1.0 if i == n - 1 else 0.5
                for j in range(W):
                    # total force on the element (nodal forces shared half/half, ends whole)
                    fx = hl * F[0, i, j] + hr * F[0, i + 1, j]
                    fy = hl * F[1, i, j] + hr * F[1, i + 1, j]
                    fz = hl * F[2, i, j] + hr * F[2, i + 1, j]
                    vx = (mi * vl[0, i, j] + mj * vl[0, i + 1, j]) * inv_m
                    vy = (mi * vl[1, i, j] + mj * vl[1, i + 1, j]) * inv_m
                    vz = (mi * vl[2, i, j] + mj * vl[2, i + 1, j]) * inv_m
                    q00 = Ql[0, i, j]; q01 = Ql[1, i, j]; q02 = Ql[2, i, j]
                    q10 = Ql[3, i, j]; q11 = Ql[4, i, j]; q12 = Ql[5, i, j]
                    q20 = Ql[6, i, j]; q21 = Ql[7, i, j]; q22 = Ql[8, i, j]
                    ox, oy, oz = matTvec(q00, q01, q02, q10, q11, q12, q20, q21, q22,
                                         wl[0, i, j], wl[1, i, j], wl[2, i, j])
                    tx = tan[0, i, j]
                    ty = tan[1, i, j]
                    tz = tan[2, i, j]
                    Fx, Fy, Fz, Tx, Ty, Tz, Nn, fa, fr = contact_force(
                        fx, fy, fz, vx, vy, vz, ox, oy, oz, tx, ty, tz,
                        qn[0, i, j], qn[1, i, j], qn[2, i, j], qg[i, j], radius,
                        qmu[0, i, j], qmu[1, i, j], qmu[2, i, j], k_c, nu_c, surf_tol, slip_tol)
                    cF[0, i, j] = Fx
                    cF[1, i, j] = Fy
                    cF[2, i, j] = Fz
                    if qg[i, j] < -deep_tol:  # deeper than the limit (default R: the centreline reached the surface)
                        deep[j] = 1
                    a0, a1, a2 = matvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, Tx, Ty, Tz)
                    tq[0, i, j] += a0
                    tq[1, i, j] += a1
                    tq[2, i, j] += a2
                    # lateral: along the horizontal normal z x t of the body; vertical: along z
                    hinv = 1.0 / (math.sqrt(tx * tx + ty * ty) + 1e-12)
                    flat = (-ty * Fx + tx * Fy) * hinv
                    cll[0, i, j] = flat
                    cll[1, i, j] = Fz
                    cml[0, i, j] += flat
                    cml[1, i, j] += Fz
            if fpf_on:
                # dZ = int F dt: the mid-body forces are integrated over every sensing interval
                for i in range(i_mid0, i_mid1):
                    for j in range(W):
                        sacc[0, j] += cll[0, i, j]
                        sacc[1, j] += cll[1, i, j]
            for c in range(3):
                for j in range(W):
                    F[c, 0, j] += 0.5 * cF[c, 0, j]
                    F[c, n, j] += 0.5 * cF[c, n - 1, j]
                for i in range(1, n):
                    for j in range(W):
                        F[c, i, j] += 0.5 * (cF[c, i - 1, j] + cF[c, i, j])
            # ---- 5./6. dynamic step and dissipation ---------------------------------------
            for c in range(3):
                for i in range(n + 1):
                    s = dt / mass[i]
                    for j in range(W):
                        vl[c, i, j] = (vl[c, i, j] + s * F[c, i, j]) * damp_v
                for i in range(n):
                    s = dt / J[c, i]
                    rr = -rot_rate[c, i] * dt
                    decay = rot_decay[c, i]
                    for j in range(W):
                        ei = e[i, j]
                        # exp(-r dt e) = exp(-r dt) exp(-r dt (e - 1)); the second factor is ~ 1
                        wl[c, i, j] = (wl[c, i, j] + s * ei * tq[c, i, j]) * decay * exp_small(rr * (ei - 1.0))
            if clamp_tail:
                # tail clamped (node 0 fixed, element 0 keeps its frame), as PyElastica's OneEndFixedBC
                for c in range(3):
                    for j in range(W):
                        vl[c, 0, j] = 0.0
                        wl[c, 0, j] = 0.0
            # ---- 7. kinematic half step; a full step when the next step's half follows at once
            if (step + 1) % sample_every == 0:
                _drift(xl, vl, Ql, wl, half, n, W)
            else:
                _drift(xl, vl, Ql, wl, dt, n, W)
            for j in range(W):
                tl[j] += dt
            # ---- sensing: FPF update from the net mid-body contact forces -----------------
            if fpf_on and (step + 1) % sense_every == 0:
                ks = (step + 1) // sense_every - 1
                hdt = sense_every * dt
                sq = sigma_w * math.sqrt(hdt)
                for j in range(W):
                    b = b0 + j
                    if al[j] == 0:
                        sacc[0, j] = 0.0
                        sacc[1, j] = 0.0
                        continue
                    fl = sacc[0, j] / sense_every  # mean force over the interval [N]
                    fv = sacc[1, j] / sense_every
                    sacc[0, j] = 0.0
                    sacc[1, j] = 0.0
                    c = fpf_count[b]
                    # weight step after c updates: eta0 tau / (tau + c hdt), floored (sensing.learning_rate_at)
                    eta_c = learning_rate_at(eta, eta_tau, eta_min, c, hdt)
                    h1 = _fpf_lane_call(fpf_theta, fpf_omega, fpf_r, fpf_hhat, 0, b,
                                        fl * hdt + sq * gaussian(fpf_seed[b], 0, c), hdt, sigma_w, eta_c)
                    h2 = _fpf_lane_call(fpf_theta, fpf_omega, fpf_r, fpf_hhat, 1, b,
                                        fv * hdt + sq * gaussian(fpf_seed[b], 1, c), hdt, sigma_w, eta_c)
                    fpf_count[b] = c + 1
                    H_acc[0, b] += abs(h1) * hdt
                    H_acc[1, b] += abs(h2) * hdt
                    sense_samples[ks, 0, b] = fl
                    sense_samples[ks, 1, b] = fv
                    sense_samples[ks, 2, b] = h1
                    sense_samples[ks, 3, b] = h2
            # ---- samples and blow-up check ------------------------------------------------
            if (step + 1) % sample_every == 0:
                for j in range(W):
                    if al[j] != 0:
                        code = FAIL_NONE
                        # > 120 deg between neighbouring elements (1 - cos > 1.5): the curvature
                        # logarithm and the rod model are past their range
                        if maxrot[j] > 1.5 or not (maxrot[j] == maxrot[j]):
                            code = FAIL_ROTATION
                        for i in range(n + 1):
                            for c in range(3):
                                if not (abs(xl[c, i, j]) < MAX_DIST and abs(vl[c, i, j]) < 1e30):
                                    code = FAIL_NONFINITE
                            sp = vl[0, i, j] ** 2 + vl[1, i, j] ** 2 + vl[2, i, j] ** 2
                            if code == FAIL_NONE and not sp < MAX_SPEED * MAX_SPEED:
                                code = FAIL_VELOCITY
                        if code == FAIL_NONE and deep[j] != 0:
                            code = FAIL_PENETRATION
                        for i in range(n):
                            if code == FAIL_NONE and not (0.5 < e[i, j] < 2.0):
                                code = FAIL_STRETCH
                            ww = wl[0, i, j] ** 2 + wl[1, i, j] ** 2 + wl[2, i, j] ** 2
                            if code == FAIL_NONE and not ww * dt * dt < 1.0:  # > 1 rad per step
                                code = FAIL_ROTATION
                        if code != FAIL_NONE:
                            al[j] = 0
                            fcl[j] = code
                            ftl[j] = tl[j]
                    maxrot[j] = 0.0
                    deep[j] = 0
                    if al[j] != 0:
                        snap_t[j] = tl[j]
                        for c in range(3):
                            for i in range(n + 1):
                                snap_x[c, i, j] = xl[c, i, j]
                                snap_v[c, i, j] = vl[c, i, j]
                            for i in range(n):
                                snap_w[c, i, j] = wl[c, i, j]
                        for c in range(9):
                            for i in range(n):
                                snap_Q[c, i, j] = Ql[c, i, j]
                    else:
                        # frozen: restore the last good state (the lane keeps computing garbage
                        # that is thrown away here, so the rest of the block stays vectorised)
                        tl[j] = snap_t[j]
                        for c in range(3):
                            for i in range(n + 1):
                                xl[c, i, j] = snap_x[c, i, j]
                                vl[c, i, j] = 0.0
                            for i in range(n):
                                wl[c, i, j] = 0.0
                        for c in range(9):
                            for i in range(n):
                                Ql[c, i, j] = snap_Q[c, i, j]
                    # centre of mass and its velocity
                    cx = 0.0; cy = 0.0; cz = 0.0; ux = 0.0; uy = 0.0; uz = 0.0
                    for i in range(n + 1):
                        mi = mass[i]
                        cx += mi * xl[0, i, j]; cy += mi * xl[1, i, j]; cz += mi * xl[2, i, j]
                        ux += mi * vl[0, i, j]; uy += mi * vl[1, i, j]; uz += mi * vl[2, i, j]
                    inv_M = 1.0 / total_mass
                    com_samples[sample, 0, b0 + j] = cx * inv_M
                    com_samples[sample, 1, b0 + j] = cy * inv_M
                    com_samples[sample, 2, b0 + j] = cz * inv_M
                    com_samples[sample, 3, b0 + j] = ux * inv_M
                    com_samples[sample, 4, b0 + j] = uy * inv_M
                    com_samples[sample, 5, b0 + j] = uz * inv_M
                    fl = 0.0
                    fv = 0.0
                    for i in range(i_mid0, i_mid1):
                        fl += cll[0, i, j]
                        fv += cll[1, i, j]
                    mid_samples[sample, 0, b0 + j] = fl
                    mid_samples[sample, 1, b0 + j] = fv
                sample += 1
        inv_steps = 1.0 / max(n_steps, 1)
        for j in range(W):
            b = b0 + j
            time[b] = tl[j]
            alive[b] = al[j]
            fail_code[b] = fcl[j]
            fail_time[b] = ftl[j]
            off_ground[b] = offl[j]
        _copy_lanes(x, b0, xl, 0, W)
        _copy_lanes(v, b0, vl, 0, W)
        _copy_lanes(w, b0, wl, 0, W)
        _copy_lanes(Q, b0, Ql, 0, W)
        for c in range(2):
            for i in range(n):
                for j in range(W):
                    contact_last[c, i, b0 + j] = cll[c, i, j]
                    contact_mean[c, i, b0 + j] = cml[c, i, j] * inv_steps
