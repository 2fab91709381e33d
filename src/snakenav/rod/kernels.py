"""Per-element physics of the discrete Cosserat rod as small scalar functions.

Every function here takes and returns scalars only: no arrays are allocated and no
Python objects are touched, so the same source compiles for the CPU (``numba.njit``,
inlined into the batched loop of :mod:`snakenav.rod.engine`) and for CUDA devices
(``numba.cuda.jit(device=True)``).  Transcendental functions are avoided on purpose: the
batched loop vectorises across snakes only when every operation has a SIMD form, so
rotations and their logarithm use short polynomials (accurate to ~1e-15 in the range a
physical rod visits; the engine flags a snake that leaves that range).

Conventions follow Gazzola et al. 2018 (the model PyElastica implements): a director
frame Q has the directors d1, d2, d3 as rows, local vectors are v_local = Q v_lab, and
d3 is the (unsheared) tangent.
"""

from __future__ import annotations

import math

from ..jit import kernel  # noqa: F401 -- the decorator, re-exported for earlier imports


@kernel
def fmin(a, b):
    """min(a, b) exactly as numba computes the builtin (b if b < a else a, so the same NaN rule).

    The builtin is lowered to a call of a helper function, and a call in a loop keeps LLVM from
    vectorising it across snakes; this select compiles inline (measured: the muscle, bend and
    contact sweeps went from scalar to SIMD code, docs/bench-engine.md)."""
    return b if b < a else a


@kernel
def fmax(a, b):
    """max(a, b) exactly as numba computes the builtin (b if b > a else a); see :func:`fmin`."""
    return b if b > a else a


@kernel
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@kernel
def matvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, x, y, z):
    """Q v: a lab vector into the local frame."""
    return (q00 * x + q01 * y + q02 * z,
            q10 * x + q11 * y + q12 * z,
            q20 * x + q21 * y + q22 * z)


@kernel
def matTvec(q00, q01, q02, q10, q11, q12, q20, q21, q22, x, y, z):
    """Q^T v: a local vector into the lab frame."""
    return (q00 * x + q10 * y + q20 * z,
            q01 * x + q11 * y + q21 * z,
            q02 * x + q12 * y + q22 * z)


@kernel
def rodrigues_coeffs(theta2):
    """(sin t / t, (1 - cos t) / t^2) for t^2 = theta2, Taylor to t^12 (exact to 1e-16 for t < 0.5)."""
    s = 1.0 + theta2 * (-1.0 / 6.0 + theta2 * (1.0 / 120.0 + theta2 * (-1.0 / 5040.0 + theta2 * (
        1.0 / 362880.0 + theta2 * (-1.0 / 39916800.0 + theta2 * (1.0 / 6227020800.0))))))
    c = 0.5 + theta2 * (-1.0 / 24.0 + theta2 * (1.0 / 720.0 + theta2 * (-1.0 / 40320.0 + theta2 * (
        1.0 / 3628800.0 + theta2 * (-1.0 / 479001600.0 + theta2 * (1.0 / 87178291200.0))))))
    return s, c


@kernel
def exp_neg(x):
    """exp(x) for x <= 0 without a library call: (Taylor of exp(x/1024))^(2^10).

    x is clamped to [-40, 0] (exp(-40) = 4e-18 is zero for our purposes); relative error < 1e-13.
    """
    x = fmax(x, -40.0) * (1.0 / 1024.0)
    y = 1.0 + x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0 + x * (1.0 / 720.0))))))
    for _ in range(10):
        y = y * y
    return y


@kernel
def theta_over_sin(vv, c):
    """theta / sin(theta) of a rotation, from vv = |v|^2 with |v| = 2 sin(theta) and c = cos(theta).

    Uses t = tan(theta/2) = sin/(1 + cos), then one more half angle, t2 = tan(theta/4), where the
    atan series converges fast:  theta/sin = (1 + t^2) * 2 atan(t2)/t2 / (1 + sqrt(1 + t^2)).
    Valid for 0 <= theta < pi (|t2| < 1); the engine flags |theta| > pi/2 between elements.
    """
    one_c = fmax(1.0 + c, 1e-12)
    t2sq = 0.25 * vv / (one_c * one_c)  # tan^2(theta/2)
    r = math.sqrt(1.0 + t2sq)
    u = t2sq / ((1.0 + r) * (1.0 + r))  # tan^2(theta/4)
    p = 1.0 + u * (-1.0 / 3.0 + u * (1.0 / 5.0 + u * (-1.0 / 7.0 + u * (1.0 / 9.0 + u * (-1.0 / 11.0 + u * (
        1.0 / 13.0 + u * (-1.0 / 15.0 + u * (1.0 / 17.0 + u * (-1.0 / 19.0 + u * (1.0 / 21.0 + u * (-1.0 / 23.0)))))))))))
    return (1.0 + t2sq) * 2.0 * p / (1.0 + r)


@kernel
def rotate_frame(q00, q01, q02, q10, q11, q12, q20, q21, q22, wx, wy, wz):
    """Q <- exp(-[w]x) Q for a local rotation vector w (the director update of Gazzola et al. 2018)."""
    th2 = wx * wx + wy * wy + wz * wz
    s, c = rodrigues_coeffs(th2)
    # R = I - s K + c K^2, K = [w]x
    r00 = 1.0 - c * (wy * wy + wz * wz)
    r11 = 1.0 - c * (wx * wx + wz * wz)
    r22 = 1.0 - c * (wx * wx + wy * wy)
    r01 = s * wz + c * wx * wy
    r10 = -s * wz + c * wx * wy
    r02 = -s * wy + c * wx * wz
    r20 = s * wy + c * wx * wz
    r12 = s * wx + c * wy * wz
    r21 = -s * wx + c * wy * wz
    return (r00 * q00 + r01 * q10 + r02 * q20, r00 * q01 + r01 * q11 + r02 * q21, r00 * q02 + r01 * q12 + r02 * q22,
            r10 * q00 + r11 * q10 + r12 * q20, r10 * q01 + r11 * q11 + r12 * q21, r10 * q02 + r11 * q12 + r12 * q22,
            r20 * q00 + r21 * q10 + r22 * q20, r20 * q01 + r21 * q11 + r22 * q21, r20 * q02 + r21 * q12 + r22 * q22)


@kernel
def relative_rotation_vector(a00, a01, a02, a10, a11, a12, a20, a21, a22,
                             b00, b01, b02, b10, b11, b12, b20, b21, b22):
    """Rotation vector of Q_b Q_a^T with the sign convention of Gazzola et al. 2018 (kappa * D).

    Returns (vx, vy, vz, theta2_proxy) where theta2_proxy = 1 - cos(theta) flags large angles.
    """
    # v = axial vector built from the antisymmetric part of Q_b Q_a^T
    vx = (b20 * a10 + b21 * a11 + b22 * a12) - (b10 * a20 + b11 * a21 + b12 * a22)
    vy = (b00 * a20 + b01 * a21 + b02 * a22) - (b20 * a00 + b21 * a01 + b22 * a02)
    vz = (b10 * a00 + b11 * a01 + b12 * a02) - (b00 * a10 + b01 * a11 + b02 * a12)
    tr = ((b00 * a00 + b01 * a01 + b02 * a02) + (b10 * a10 + b11 * a11 + b12 * a12)
          + (b20 * a20 + b21 * a21 + b22 * a22))
    c = fmin(fmax(0.5 * tr - 0.5, -1.0), 1.0)
    f = -0.5 * theta_over_sin(vx * vx + vy * vy + vz * vz, c)
    return f * vx, f * vy, f * vz, 1.0 - c


# the contact's backstop (contact_force): an element deeper than BACKSTOP_ONSET R is pushed out by
# a further BACKSTOP_GAIN * k per metre beyond that depth while it moves into the face, and that
# part of the normal force makes no friction (an element moving out, e.g. behind a one-sided wall
# that faces away, is left to the deep-penetration flag instead of being pulled through).  Why: an element that drops off a rock edge (1-2 m/s, sqrt(2 g h) for h = 5-20 cm on a
# raw scan) sinks past R under the penalty k alone (100 N/m: ~13 mm at 2 m/s) and is flagged; a
# stiffer k everywhere changes every result, and under the "total" law a stiff penalty feeds the
# friction (friction ~ N, N ~ penetration) into a growing oscillation between neighbouring elements
# on differently sloped faces (measured: docs/terrains.md).  It is exactly zero above 0.5 R, so
# ordinary contact (the test suite's plane, court, flat-mesh and PyElastica results) is unchanged.
# The gain: an element (m = 4.1e-3 kg) arriving at v = 2 m/s stops v sqrt(m / ((1 + G) k)) past
# the onset, 2.8 mm at G = 19 (0.81 R in all, 1.7 mm short of the flag at R) and 1.6 mm at G = 60
# (0.68 R); the stiffest contact then has omega dt = sqrt((1 + G) k / m) dt = 0.31 at dt = 2.5e-4 s,
# well inside position Verlet's bound of 2.  Measured on the Mars scan (docs/terrains.md): 4 of 185
# starts flagged at G = 60 against 12 of 185 at G = 19 (the same 8 seeds).
BACKSTOP_ONSET = 0.5
BACKSTOP_GAIN = 60.0


@kernel
def contact_force(fx, fy, fz, vx, vy, vz, wx, wy, wz, tx, ty, tz,
                  nx, ny, nz, gap, radius, mu_f, mu_b, mu_t,
                  k, nu, surface_tol, slip_tol, law):
    """Ground reaction and anisotropic kinetic Coulomb friction on one element (lab frame).

    Normal law (Gazzola et al. 2018, eq. 4.8): within ``surface_tol`` of the surface the
    ground cancels the part of the element's total force ``f`` that pushes into it, plus a
    penalty ``k * penetration`` and a damping ``-nu * v_n``; the magnitude is clamped at 0
    (no adhesion); beyond BACKSTOP_ONSET R of penetration a frictionless backstop adds
    BACKSTOP_GAIN * k per metre (module note).  Friction acts in the contact's tangent plane
    along the element tangent projected on it (axial a, coefficient mu_f forward / mu_b backward) and across it
    (r = a x n, coefficient mu_t) on the slip velocity of the contact point, v + w x (-R n);
    each component ramps in between 1x and 2x ``slip_tol`` (PyElastica's regularisation).
    The friction scales with the normal force N (``law`` 0, the engine's default "total" law)
    or with its force-cancellation part max(-f.n, 0) alone (``law`` 1, "cancellation":
    PyElastica 1.0's law, which leaves the penalty and damping terms out of the friction).

    Returns (Fx, Fy, Fz, Tx, Ty, Tz, N, f_axial, f_rolling): force, torque about the
    centreline (lab frame), normal force magnitude and the two friction components.
    """
    if gap > surface_tol:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    fn = fx * nx + fy * ny + fz * nz
    vn = vx * nx + vy * ny + vz * nz
    N = -fmin(fn, 0.0) + k * fmax(-gap, 0.0) - nu * vn
    N = fmax(N, 0.0)
    # axial direction: tangent projected on the contact plane
    tn = tx * nx + ty * ny + tz * nz
    ax = tx - tn * nx
    ay = ty - tn * ny
    az = tz - tn * nz
    inv = 1.0 / (math.sqrt(ax * ax + ay * ay + az * az) + 1e-14)
    ax *= inv
    ay *= inv
    az *= inv
    rx, ry, rz = cross(ax, ay, az, nx, ny, nz)
    # contact-point velocity: centreline velocity plus w x arm, arm = -R n
    cx, cy, cz = cross(wx, wy, wz, -radius * nx, -radius * ny, -radius * nz)
    va = vx * ax + vy * ay + vz * az
    vr = (vx + cx) * rx + (vy + cy) * ry + (vz + cz) * rz
    inv_slip = 1.0 / slip_tol
    wa = fmin(fmax(abs(va) * inv_slip - 1.0, 0.0), 1.0)
    wr = fmin(fmax(abs(vr) * inv_slip - 1.0, 0.0), 1.0)
    speed = math.sqrt(va * va + vr * vr) + 1e-14
    mu_a = mu_f if va > 0.0 else mu_b
    Nf = N if law == 0 else -fmin(fn, 0.0)
    fa = -wa * mu_a * Nf * va / speed
    fr = -wr * mu_t * Nf * vr / speed
    # the backstop: beyond BACKSTOP_ONSET R of penetration a stiff, frictionless spring (exactly 0
    # above it, so ordinary contact is unchanged)
    if vn < 0.0:  # only against motion into the face: a body behind a one-sided wall is not pulled through
        N += BACKSTOP_GAIN * k * fmax(-gap - BACKSTOP_ONSET * radius, 0.0)
    Fx = N * nx + fa * ax + fr * rx
    Fy = N * ny + fa * ay + fr * ry
    Fz = N * nz + fa * az + fr * rz
    # torque of the rolling friction about the centreline: (-R n) x (fr r)
    Tx, Ty, Tz = cross(-radius * nx, -radius * ny, -radius * nz, fr * rx, fr * ry, fr * rz)
    return Fx, Fy, Fz, Tx, Ty, Tz, N, fa, fr


@kernel
def exp_small(x):
    """exp(x) for |x| << 1 (Taylor to x^5: relative error < 2e-15 for |x| < 1e-2)."""
    return 1.0 + x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0)))))
