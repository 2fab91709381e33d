"""The CPU driver: one compiled call advances B snakes by many time steps.

Operator order of one position-Verlet step (Gazzola et al. 2018, section 3), as PyElastica
does it; each operator is a function of :mod:`snakenav.rod.operators`, shared with the CUDA
driver (:mod:`snakenav.rod.cuda_engine`):

1. kinematic half step   ``drift_node``, ``drift_element``: x += dt/2 v, Q <- exp(-dt/2 [w]x) Q
   (fused with the previous step's second half between samples)
2. internal forces       ``element_internal``: stretch/shear n = S (sigma - sigma0) and the
                         element couples (shear couple, Lagrangian transport, dilatation)
3. internal torques      ``voronoi_curvature``, ``voronoi_bend_twist``: tau = B kappa;
                         ``muscle_waves``, ``muscle_torque``: the two travelling waves
4. external loads        ``node_forces``: internal + gravity; ``query_*``: the ground under
                         each element; ``element_contact``, ``node_contact``: contact, friction
5. dynamic step          ``kick_node``: v += dt F/m; ``kick_element``: w += dt e J^-1 C
6. dissipation           (in the kicks) exact exponential decay of v and w
7. kinematic half step
8. sensing               ``sense_update`` every ``sense_every`` steps: the FPF on the mean
                         mid-body contact forces
9. checks and samples    ``failure_code``, ``keep_snapshot`` / ``restore_snapshot``,
                         ``record_sample`` every ``sample_every`` steps

The batch runs in parallel over blocks of at most ``LANES`` snakes: :func:`advance_cpu` hands
each block to a thread, and the block's whole control interval is one compiled call
(:func:`advance_blocks`, which releases the GIL).  Inside a block every operator runs in an
outer loop over nodes/elements and an inner loop over the block's snakes, contiguous in memory
(batch axis last), so the inner loop vectorises.  Each such sweep (``_sweep_*``, ``_drift``) is
its own compiled function, called once per step: numba's compile passes grow faster than
linearly with a function's size, and the driver with every sweep inlined took about twice the
CPU time to compile (223 s against 82-122 s) for the same results bit for bit and a speed
within the run-to-run spread; numba's ``prange`` over the blocks cost a further ~40 s of
compile (102 s against 63 s of CPU, docs/bench-engine.md), again for the same results bit for
bit.
The block's state and workspace are block-local arrays, allocated once per call (once per
control interval): with views of shared arrays LLVM cannot rule out aliasing and does not
vectorise.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numba import njit

from ..ground.contact import GROUND_MESH
from ..ground.grid import MeshArrays
from ..ground.grid_cache import CACHE_D_WIDTH, CACHE_F_WIDTH, cached_nearest_rebuild
from ..jit import FASTMATH, sweep, to_float32
from .kernels import fmax
from .operators import (
    FAIL_NONE,
    FAIL_NONFINITE,
    FAIL_PENETRATION,
    FAIL_ROTATION,
    FAIL_STRETCH,
    FAIL_VELOCITY,
    MAX_DIST,
    MAX_SPEED,
    bend_twist_store,
    drift_element,
    drift_node,
    element_contact,
    element_internal,
    failure_code,
    keep_snapshot,
    kick_element,
    kick_node,
    mesh_query_hot,
    mesh_query_store,
    muscle_store,
    muscle_waves,
    node_contact,
    node_couples_to_element,
    node_forces,
    orthonormalise_frame,
    query_plane_map,
    query_uniform_plane,
    record_sample,
    restore_snapshot,
    sense_update,
    voronoi_curvature,
)

_fm = set(FASTMATH)

FAIL_NAMES = {FAIL_NONE: "", FAIL_NONFINITE: "non-finite state", FAIL_VELOCITY: "node speed above limit",
              FAIL_STRETCH: "element stretch outside [0.5, 2]", FAIL_ROTATION: "rotation above 1 rad per step or 120 deg between elements",
              FAIL_PENETRATION: "deep penetration: an element's centreline reached the ground surface (penetration above R), "
                                "e.g. a body behind a one-sided wall, under an overlapping layer or dropped over the terrain's edge"}

LANES = 32  # most snakes per block: the inner loops over them run in SIMD registers
LANES_FLOAT32 = 64  # the same bytes per row in single precision (measured: 10 % more rod-steps/s than 32)

# the working dtype of the block's state and workspace; the single-precision driver
# (advance_blocks_float32, jit.to_float32) is this module's source with REAL = np.float32
REAL = np.float64


@njit(cache=True, error_model="numpy")
def _mesh_query_block(x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
                      class_mu, cell_bound, cell_top, cache_f, cache_d, skin, xl, org, n, W, radius, qn, qg, qmu,
                      offl):
    """``operators.query_mesh`` for every element of a block: one real call per step (not inlined: the
    grid search is scalar code and would only slow compiling).  The mesh arrives field by field
    (numba's parallel loops cannot capture a tuple of arrays) and is named again here.  Element
    (i, j) keeps its candidate cache in row i * W + j of cache_f / cache_d."""
    mesh = MeshArrays(x0, y0, inv_cell, nx, ny, cutoff, cell_count, cell_faces, face_data, face_class,
                      class_mu, cell_bound, cell_top)
    for i in range(n):  # operators.query_mesh, with the rebuild's real call here (its docstring)
        for j in range(W):
            row = i * W + j
            ok, st, f, qx, qy, qz, d, px, py, pz = mesh_query_hot(i, j, row, xl, org, mesh, cache_f, cache_d)
            if not ok:
                st, f, qx, qy, qz, d = cached_nearest_rebuild(mesh, cache_f, cache_d, row, skin, px, py, pz)
            offl[j] += mesh_query_store(i, j, mesh, st, f, qx, qy, qz, d, px, py, pz, radius, qn, qg, qmu)


@njit(cache=True, error_model="numpy")
def _mesh_query(mesh, cache_f, cache_d, skin, xl, org, n, W, radius, qn, qg, qmu, offl):
    """The mesh query of a block, or nothing where ``mesh`` is None (a plane: the CPU driver
    passes the plane grounds' bundle with ``mesh=None``).  numba prunes the branch on the
    argument's None type at compile time, so a plane run never compiles the mesh search (about
    a third of the engine's cold compile) and a mesh run compiles its own specialization."""
    if mesh is None:
        return
    _mesh_query_block(mesh.x0, mesh.y0, mesh.inv_cell, mesh.nx, mesh.ny, mesh.cutoff, mesh.cell_count,
                      mesh.cell_faces, mesh.face_data, mesh.face_class, mesh.class_mu, mesh.cell_bound,
                      mesh.cell_top, cache_f, cache_d, skin, xl, org, n, W, radius, qn, qg, qmu, offl)


@njit(cache=True)
def _copy_lanes(dst, d0, src, s0, W):
    """dst[c, i, d0 + j] = src[c, i, s0 + j] for W lanes: a block's state in or out."""
    for c in range(src.shape[0]):
        for i in range(src.shape[1]):
            for j in range(W):
                dst[c, i, d0 + j] = src[c, i, s0 + j]


@njit(cache=True)
def _copy_in_relative(dst, src, s0, org, W):
    """dst[c, i, j] = src[c, i, s0 + j] - org[c, j]: a block's positions in, relative to each
    snake's origin (the single-precision driver)."""
    for c in range(src.shape[0]):
        for i in range(src.shape[1]):
            for j in range(W):
                dst[c, i, j] = src[c, i, s0 + j] - org[c, j]


@njit(cache=True)
def _copy_out_absolute(dst, d0, src, org, W):
    """dst[c, i, d0 + j] = org[c, j] + src[c, i, j], in float64: a block's positions out."""
    for c in range(src.shape[0]):
        for i in range(src.shape[1]):
            for j in range(W):
                dst[c, i, d0 + j] = org[c, j] + np.float64(src[c, i, j])


@sweep
def _sweep_orthonormalise(Ql, n, W):
    for i in range(n):
        for j in range(W):
            orthonormalise_frame(i, j, Ql)


@sweep
def _drift(xl, vl, Ql, wl, h, n, W):
    """Kinematic step of length h for a block (operators drift_node, drift_element)."""
    for i in range(n + 1):
        for j in range(W):
            drift_node(i, j, xl, vl, h)
    for i in range(n):
        for j in range(W):
            drift_element(i, j, Ql, wl, h)


# ---- the block's operator sweeps, each its own compiled function (a real call, not inlined into
# the driver: numba's compile passes grow faster than linearly with a function's size; docs/
# engine.md, "Compile time"), each a loop over elements or nodes with an inner loop over the
# block's snakes that LLVM vectorises
@sweep
def _sweep_waves(wave, tl, half, ramp, omega, la, lp, va_, vp, W):
    for j in range(W):
        (wave[0, j], wave[1, j], wave[2, j], wave[3, j]) = muscle_waves(
            tl[j] + half, ramp, omega, la[j], lp[j], va_[j], vp[j])


@sweep
def _sweep_internal(xl, vl, Ql, wl, l0, S, J, e, tan, ff, tq, n, W):
    for i in range(n):
        for j in range(W):
            element_internal(i, j, xl, vl, Ql, wl, l0, S, J, e, tan, ff, tq)


@sweep
def _sweep_bend(Ql, kap, vrs, e, l0, D0, Bm, tq, nc, maxrot, n, W):
    # separate loops: each stays small enough for LLVM to vectorise it across snakes; each node's
    # couples are stored, then added element by element (operators.node_couples_to_element)
    for i in range(n - 1):
        for j in range(W):
            voronoi_curvature(i, j, Ql, kap, vrs)
    for i in range(n - 1):
        for j in range(W):
            bend_twist_store(i, j, kap, e, l0, D0, Bm, nc)
    for i in range(n):
        for j in range(W):
            node_couples_to_element(i, j, n, nc, tq)
    for i in range(n - 1):
        for j in range(W):
            maxrot[j] = fmax(maxrot[j], vrs[i, j])


@sweep
def _sweep_muscles(wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hrl, raise_torque, raise_lateral,
                   raise_vertical, raise_sin_pitch, gnl, lift_extra, lift_cap, tan, Ql, tq, nc, n, W):
    for i in range(n - 1):
        for j in range(W):
            muscle_store(i, j, wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hrl, raise_torque,
                         raise_lateral, raise_vertical, raise_sin_pitch, gnl, lift_extra, lift_cap, tan, Ql, nc)
    for i in range(n):
        for j in range(W):
            node_couples_to_element(i, j, n, nc, tq)


@sweep
def _sweep_node_forces(ff, mass, gravity, node_force, F, n, W):
    for i in range(n + 1):
        for j in range(W):
            node_forces(i, j, n, ff, mass, gravity, node_force, F)


@sweep
def _sweep_uniform_plane(xl, hz, radius, mf0, mb0, mt0, qn, qg, qmu, n, W):
    for i in range(n):
        for j in range(W):
            query_uniform_plane(i, j, xl, hz, radius, mf0, mb0, mt0, qn, qg, qmu)


@sweep
def _sweep_plane_map(xl, org, height, class_mu, base, regions, radius, qn, qg, qmu, n, W):
    for i in range(n):
        for j in range(W):
            query_plane_map(i, j, xl, org, height, class_mu, base, regions, radius, qn, qg, qmu)


@sweep
def _sweep_contact(F, vl, Ql, wl, tan, qn, qg, qmu, mass, radius, k_c, nu_c, surf_tol, slip_tol, law,
                   deep_tol, cF, tq, cll, cml, deep, n, W):
    for i in range(n):
        for j in range(W):
            element_contact(i, j, n, F, vl, Ql, wl, tan, qn, qg, qmu, mass, radius, k_c, nu_c,
                            surf_tol, slip_tol, law, deep_tol, cF, tq, cll, cml)
    # the deepest penetration since the last check, in its own loop: element_contact's flag (an
    # int64) stored conditionally made the vectoriser take 8 snakes per register in float32, not 16
    for i in range(n):
        for j in range(W):
            deep[j] = fmax(deep[j], -qg[i, j])


@sweep
def _sweep_kick(cF, F, vl, wl, tq, mass, J, e, dt, damp_v, rot_rate, rot_decay, n, W):
    for i in range(n + 1):
        for j in range(W):
            node_contact(i, j, n, cF, F)
    for c in range(3):
        for i in range(n + 1):
            for j in range(W):
                kick_node(c, i, j, vl, F, mass, dt, damp_v)
        for i in range(n):
            for j in range(W):
                kick_element(c, i, j, wl, tq, J, e, dt, rot_rate, rot_decay)


@njit(fastmath=_fm, error_model="numpy", cache=True)
def _sweep_sense(b0, ks, al, sacc, sense_every, hdt, sigma_w, eta, eta_tau, eta_min, fpf_theta, fpf_omega, fpf_r,
                 fpf_hhat, fpf_seed, fpf_count, H_acc, sense_samples, W):
    for j in range(W):
        sense_update(j, b0 + j, ks, al[j], sacc, sense_every, hdt, sigma_w, eta, eta_tau, eta_min,
                     fpf_theta, fpf_omega, fpf_r, fpf_hhat, fpf_seed, fpf_count, H_acc, sense_samples)


@njit(fastmath=_fm, error_model="numpy", cache=True)
def _sweep_check(b0, sample, n, xl, org, vl, Ql, wl, e, maxrot, deep, deep_tol, dt, al, fcl, ftl, tl, snap_t, snap_x, snap_v,
                 snap_Q, snap_w, mass, inv_total_mass, cll, i_mid0, i_mid1, com_samples, mid_samples, W):
    for j in range(W):
        if al[j] != 0:
            code = failure_code(j, n, xl, vl, e, wl, maxrot[j], 1 if deep[j] > deep_tol else 0, dt)
            if code != FAIL_NONE:
                al[j] = 0
                fcl[j] = code
                ftl[j] = tl[j]
        maxrot[j] = 0.0
        deep[j] = -np.inf
        if al[j] != 0:
            snap_t[j] = tl[j]
            keep_snapshot(j, n, xl, vl, Ql, wl, snap_x, snap_v, snap_Q, snap_w)
        else:
            tl[j] = snap_t[j]
            restore_snapshot(j, n, xl, vl, Ql, wl, snap_x, snap_Q)
        record_sample(j, b0 + j, sample, n, xl, org, vl, mass, inv_total_mass, cll, i_mid0, i_mid1,
                      com_samples, mid_samples)


@njit(nogil=True, fastmath=_fm, error_model="numpy", cache=True)
def advance_blocks(model, ground, state, control, sensing, out, n_steps, sample_every, lanes, blk_first, blk_last):
    """Advance the snakes of blocks ``blk_first`` .. ``blk_last - 1`` (``lanes`` snakes each) by
    ``n_steps`` steps of ``model.dt`` (module docstring); without the GIL, so that threads run
    blocks side by side (:func:`advance_cpu`).

    model, ground, state, control, sensing, out: the bundles of :mod:`snakenav.rod.bundles`;
    state, sensing's filter state and out are updated in place (each block writes its own
    snakes' columns only).  ``sample_every``: steps between samples (and blow-up checks).
    """
    l0 = model.l0
    D0 = model.D0
    mass = model.mass
    J = model.J
    S = model.S
    Bm = model.Bm
    rot_rate = model.rot_rate
    rot_decay = model.rot_decay
    node_force = model.node_force
    beta_l = model.beta_l
    beta_v = model.beta_v
    raise_torque = model.raise_torque
    raise_lateral = model.raise_lateral
    raise_sin_pitch = model.raise_sin_pitch
    raise_vertical = model.raise_vertical
    lift_extra = model.lift_extra
    lift_cap = model.lift_cap
    sks_l = model.sks_l
    cks_l = model.cks_l
    sks_v = model.sks_v
    cks_v = model.cks_v
    clamp_tail = model.clamp_tail
    dt = model.dt
    radius = model.radius
    gravity = model.gravity
    damp_v = model.damp_v
    k_c = model.k_c
    nu_c = model.nu_c
    surf_tol = model.surf_tol
    slip_tol = model.slip_tol
    omega = model.omega
    ramp = model.ramp
    deep_tol = model.deep_tol
    skin = model.skin
    inv_total_mass = model.inv_total_mass
    i_mid0 = model.i_mid0
    i_mid1 = model.i_mid1
    single = model.single
    kind = ground.kind
    height = ground.height
    class_mu = ground.class_mu
    base = ground.base
    regions = ground.regions
    law = ground.friction_law
    mesh = ground.mesh  # None on a plane (advance_cpu): the mesh query is then not compiled
    x = state.x
    v = state.v
    Q = state.Q
    w = state.w
    time = state.time
    alive = state.alive
    fail_time = state.fail_time
    fail_code = state.fail_code
    lat_amp = control.lat_amp
    lat_phase = control.lat_phase
    vert_amp = control.vert_amp
    vert_phase = control.vert_phase
    head_raise = control.head_raise
    lift_gain = control.lift_gain
    fpf_on = sensing.on
    sense_every = sensing.sense_every
    sigma_w = sensing.sigma_w
    eta = sensing.eta
    eta_tau = sensing.eta_tau
    eta_min = sensing.eta_min
    fpf_theta = sensing.theta
    fpf_omega = sensing.omega
    fpf_r = sensing.r
    fpf_hhat = sensing.hhat
    fpf_seed = sensing.seed
    fpf_count = sensing.count
    com_samples = out.com_samples
    mid_samples = out.mid_samples
    contact_last = out.contact_last
    contact_mean = out.contact_mean
    off_ground = out.off_ground
    sense_samples = out.sense_samples
    H_acc = out.H_acc

    n = l0.shape[0]
    B = x.shape[2]
    half = 0.5 * dt
    hr = REAL(half)  # the kinematic steps in the working precision (time, the waves' phase: float64)
    dtr = REAL(dt)
    hdt = sense_every * dt
    uniform_plane = kind == 0 and regions.shape[0] == 0
    for blk in range(blk_first, blk_last):
        # a runtime block width keeps LLVM from unrolling the lane loops into scalar code
        b0 = blk * lanes
        W = min(B, b0 + lanes) - b0
        # block-local workspace (see the module docstring)
        e = np.empty((n, W), dtype=REAL)
        tan = np.empty((3, n, W), dtype=REAL)
        ff = np.empty((3, n, W), dtype=REAL)
        tq = np.empty((3, n, W), dtype=REAL)
        F = np.empty((3, n + 1, W), dtype=REAL)
        cF = np.empty((3, n, W), dtype=REAL)
        qn = np.empty((3, n, W), dtype=REAL)
        qg = np.empty((n, W), dtype=REAL)
        qmu = np.empty((3, n, W), dtype=REAL)
        wave = np.empty((4, W), dtype=REAL)
        maxrot = np.zeros(W, dtype=REAL)
        # the deepest penetration of an element since the last check (deeper than deep_tol: flagged)
        deep = np.empty(W, dtype=REAL)
        for j in range(W):
            deep[j] = -np.inf
        sacc = np.zeros((2, W))
        kap = np.empty((3, n, W), dtype=REAL)
        nc = np.empty((6, n, W), dtype=REAL)  # each Voronoi node's couples on its two elements
        vrs = np.empty((n, W), dtype=REAL)
        snap_x = np.empty((3, n + 1, W))  # positions: float64 in both precisions (operators.REAL)
        snap_v = np.empty((3, n + 1, W), dtype=REAL)
        snap_Q = np.empty((9, n, W), dtype=REAL)
        snap_w = np.empty((3, n, W), dtype=REAL)
        snap_t = np.empty(W)
        xl = np.empty((3, n + 1, W))
        vl = np.empty((3, n + 1, W), dtype=REAL)
        Ql = np.empty((9, n, W), dtype=REAL)
        wl = np.empty((3, n, W), dtype=REAL)
        tl = np.empty(W)
        al = np.empty(W, dtype=np.int64)
        fcl = np.empty(W, dtype=np.int64)
        ftl = np.empty(W)
        offl = np.zeros(W, dtype=np.int64)
        la = np.empty(W)
        lp = np.empty(W)
        va_ = np.empty(W)
        vp = np.empty(W)
        hrl = np.empty(W, dtype=REAL)
        gnl = np.empty(W, dtype=REAL)
        cll = np.zeros((2, n, W), dtype=REAL)
        cml = np.zeros((2, n, W), dtype=REAL)
        # each snake's origin: its tail node at the start of the interval in the single-precision
        # driver (positions are kept relative to it, docs/engine.md), zero in float64
        org = np.zeros((3, W))
        hz = np.empty(W, dtype=REAL)  # the uniform plane's height above each snake's origin
        # mesh contact: per-element candidate caches (rows i * W + j), empty at the start
        n_cache = n * W if kind == 1 else 1
        cache_f = np.zeros((n_cache, CACHE_F_WIDTH), dtype=np.int32)
        cache_d = np.zeros((n_cache, CACHE_D_WIDTH))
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
            hrl[j] = head_raise[b]
            gnl[j] = lift_gain[b]
        if single:
            for c in range(3):
                for j in range(W):
                    org[c, j] = x[c, 0, b0 + j]
            _copy_in_relative(xl, x, b0, org, W)
        else:
            _copy_lanes(xl, 0, x, b0, W)
        for j in range(W):
            hz[j] = height - org[2, j]
        _copy_lanes(vl, 0, v, b0, W)
        _copy_lanes(wl, 0, w, b0, W)
        _copy_lanes(Ql, 0, Q, b0, W)
        # copies by calls, not slice assignments: numba compiles each `a[:] = b` into an
        # overlap check, a temporary and a broadcast loop (1 500-3 000 lines of LLVM IR apiece)
        _copy_lanes(snap_x, 0, xl, 0, W)
        _copy_lanes(snap_v, 0, vl, 0, W)
        _copy_lanes(snap_Q, 0, Ql, 0, W)
        _copy_lanes(snap_w, 0, wl, 0, W)
        for j in range(W):
            snap_t[j] = tl[j]
        for step in range(n_steps):
            # 1. kinematic half step (fused with the previous step's second half)
            if step % sample_every == 0:
                _drift(xl, vl, Ql, wl, hr, n, W)
            _sweep_waves(wave, tl, half, ramp, omega, la, lp, va_, vp, W)
            # 2. internal forces and the element couples
            _sweep_internal(xl, vl, Ql, wl, l0, S, J, e, tan, ff, tq, n, W)
            # 3. curvature, bend/twist couples, muscle torques
            _sweep_bend(Ql, kap, vrs, e, l0, D0, Bm, tq, nc, maxrot, n, W)
            _sweep_muscles(wave, beta_l, beta_v, sks_l, cks_l, sks_v, cks_v, hrl, raise_torque, raise_lateral,
                           raise_vertical, raise_sin_pitch, gnl, lift_extra, lift_cap, tan, Ql, tq, nc, n, W)
            # 4. nodal forces, the ground under each element, contact and friction
            _sweep_node_forces(ff, mass, gravity, node_force, F, n, W)
            if uniform_plane:
                _sweep_uniform_plane(xl, hz, radius, class_mu[base, 0], class_mu[base, 1], class_mu[base, 2],
                                     qn, qg, qmu, n, W)
            elif kind == 1:
                _mesh_query(mesh, cache_f, cache_d, skin, xl, org, n, W, radius, qn, qg, qmu, offl)
            else:
                _sweep_plane_map(xl, org, height, class_mu, base, regions, radius, qn, qg, qmu, n, W)
            _sweep_contact(F, vl, Ql, wl, tan, qn, qg, qmu, mass, radius, k_c, nu_c, surf_tol, slip_tol, law,
                           deep_tol, cF, tq, cll, cml, deep, n, W)
            if fpf_on:
                # dZ = int F dt: the mid-body forces are integrated over every sensing interval
                for i in range(i_mid0, i_mid1):
                    for j in range(W):
                        sacc[0, j] += cll[0, i, j]
                        sacc[1, j] += cll[1, i, j]
            # 5./6. dynamic step and dissipation
            _sweep_kick(cF, F, vl, wl, tq, mass, J, e, dtr, damp_v, rot_rate, rot_decay, n, W)
            if clamp_tail:
                # tail clamped (node 0 fixed, element 0 keeps its frame), as PyElastica's OneEndFixedBC
                for c in range(3):
                    for j in range(W):
                        vl[c, 0, j] = 0.0
                        wl[c, 0, j] = 0.0
            # 7. kinematic half step; a full step when the next step's half follows at once
            if (step + 1) % sample_every == 0:
                _drift(xl, vl, Ql, wl, hr, n, W)
            else:
                _drift(xl, vl, Ql, wl, dtr, n, W)
            for j in range(W):
                tl[j] += dt
            # 8. sensing: the FPF on the mean mid-body contact forces of the interval
            if fpf_on and (step + 1) % sense_every == 0:
                ks = (step + 1) // sense_every - 1
                _sweep_sense(b0, ks, al, sacc, sense_every, hdt, sigma_w, eta, eta_tau, eta_min, fpf_theta,
                             fpf_omega, fpf_r, fpf_hhat, fpf_seed, fpf_count, H_acc, sense_samples, W)
            # 9. blow-up check, snapshots and samples
            if (step + 1) % sample_every == 0:
                if single:
                    _sweep_orthonormalise(Ql, n, W)
                # the sample's index from the loop variable (a counter starting at the literal 0
                # made numba compile _sweep_check a second time, for that literal)
                _sweep_check(b0, (step + 1) // sample_every - 1, n, xl, org, vl, Ql, wl, e, maxrot, deep, deep_tol,
                             dtr, al, fcl, ftl, tl, snap_t, snap_x, snap_v, snap_Q, snap_w, mass, inv_total_mass,
                             cll, i_mid0, i_mid1, com_samples, mid_samples, W)
        inv_steps = 1.0 / max(n_steps, 1)
        for j in range(W):
            b = b0 + j
            time[b] = tl[j]
            alive[b] = al[j]
            fail_code[b] = fcl[j]
            fail_time[b] = ftl[j]
            off_ground[b] = offl[j]
        if single:
            _copy_out_absolute(x, b0, xl, org, W)
        else:
            _copy_lanes(x, b0, xl, 0, W)
        _copy_lanes(v, b0, vl, 0, W)
        _copy_lanes(w, b0, wl, 0, W)
        _copy_lanes(Q, b0, Ql, 0, W)
        for c in range(2):
            for i in range(n):
                for j in range(W):
                    contact_last[c, i, b0 + j] = cll[c, i, j]
                    contact_mean[c, i, b0 + j] = cml[c, i, j] * inv_steps


_pools: dict = {}
# a forked child inherits the pools but not their threads: it makes its own
os.register_at_fork(after_in_child=_pools.clear)


def _pool(threads: int) -> ThreadPoolExecutor:
    pool = _pools.get(threads)
    if pool is None:
        pool = _pools[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="snakenav-engine")
    return pool


def advance_cpu(model, ground, state, control, sensing, out, n_steps, sample_every, lanes):
    """Advance every snake by ``n_steps`` steps of ``model.dt``: the batch's blocks of ``lanes``
    snakes, each a whole control interval inside one compiled call (:func:`advance_blocks`), run
    in parallel on ``numba.get_num_threads()`` threads.

    Plane grounds reach the compiled call with ``mesh=None``: numba compiles one specialization
    for planes (without the mesh search) and one for meshes, each on first use and cached.

    The threads are Python's, the work is not: the compiled call releases the GIL, so a block
    costs one call per control interval and nothing per step.  (numba's ``prange`` over the
    blocks did the same inside one compiled function, but its parallel-loop lowering alone took
    about 45 s of the engine's cold compile.)  A snake's result does not depend on the thread
    that runs it or on the order of the blocks: each block reads and writes its own snakes only.
    """
    B = state.x.shape[2]
    lanes = int(lanes)
    kernel = advance_blocks_float32 if model.single else advance_blocks
    n_blocks = (B + lanes - 1) // lanes
    if ground.kind != GROUND_MESH:
        ground = ground._replace(mesh=None)  # its own compiled specialization, without the mesh search
    threads = min(numba.get_num_threads(), n_blocks)
    args = (model, ground, state, control, sensing, out, int(n_steps), int(sample_every), lanes)
    if threads <= 1:
        kernel(*args, 0, n_blocks)
        return
    futures = [_pool(threads).submit(kernel, *args, blk, blk + 1) for blk in range(n_blocks)]
    for f in futures:
        f.result()  # re-raises an error of any block


advance_kernel = advance_blocks  # the compiled function (its dispatcher: signatures, cache statistics)
# the single-precision driver: the same source, its float constants and REAL in float32 (jit.to_float32)
advance_blocks_float32 = to_float32(advance_blocks)


def driver_for(precision: str):
    """The compiled CPU driver of ``precision`` ("float64" or "float32")."""
    return advance_blocks_float32 if precision == "float32" else advance_blocks

__all__ = ["LANES_FLOAT32", "advance_cpu", "advance_blocks", "advance_blocks_float32", "driver_for", "advance_kernel", "LANES", "FAIL_NAMES", "FAIL_NONE", "FAIL_NONFINITE", "FAIL_VELOCITY",
           "FAIL_STRETCH", "FAIL_ROTATION", "FAIL_PENETRATION", "MAX_SPEED", "MAX_DIST"]
