"""Energies of a batch of rods (diagnostics and validation).

Kinetic: sum 1/2 m |v|^2 + sum 1/2 w . (J w) / e; elastic: sum 1/2 (sigma . S sigma) l0
(shear/stretch) + sum 1/2 (kappa . B kappa) D0 (bend/twist); gravity: sum m g z.
These are the discrete energies of Gazzola et al. 2018 whose sum the undamped, unforced
position-Verlet scheme conserves up to O(dt^2) oscillations.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import matvec, relative_rotation_vector


@njit(cache=True)
def _energies(l0, D0, mass, J, S, Bm, gravity, x, v, Q, w):
    n = l0.shape[0]
    B = x.shape[2]
    out = np.zeros((5, B))  # translational, rotational, shear, bend, gravity
    for b in range(B):
        for i in range(n + 1):
            out[0, b] += 0.5 * mass[i] * (v[0, i, b] ** 2 + v[1, i, b] ** 2 + v[2, i, b] ** 2)
            out[4, b] += mass[i] * gravity * x[2, i, b]
        for i in range(n):
            dx = x[0, i + 1, b] - x[0, i, b]
            dy = x[1, i + 1, b] - x[1, i, b]
            dz = x[2, i + 1, b] - x[2, i, b]
            ln = np.sqrt(dx * dx + dy * dy + dz * dz)
            e = ln / l0[i]
            lx, ly, lz = matvec(Q[0, i, b], Q[1, i, b], Q[2, i, b], Q[3, i, b], Q[4, i, b], Q[5, i, b],
                                Q[6, i, b], Q[7, i, b], Q[8, i, b], dx / l0[i], dy / l0[i], dz / l0[i])
            s0, s1, s2 = lx, ly, lz - 1.0
            out[2, b] += 0.5 * (S[0, i] * s0 * s0 + S[1, i] * s1 * s1 + S[2, i] * s2 * s2) * l0[i]
            out[1, b] += 0.5 * (J[0, i] * w[0, i, b] ** 2 + J[1, i] * w[1, i, b] ** 2
                                + J[2, i] * w[2, i, b] ** 2) / e
        for i in range(n - 1):
            k0, k1, k2, _ = relative_rotation_vector(
                Q[0, i, b], Q[1, i, b], Q[2, i, b], Q[3, i, b], Q[4, i, b], Q[5, i, b], Q[6, i, b],
                Q[7, i, b], Q[8, i, b], Q[0, i + 1, b], Q[1, i + 1, b], Q[2, i + 1, b], Q[3, i + 1, b],
                Q[4, i + 1, b], Q[5, i + 1, b], Q[6, i + 1, b], Q[7, i + 1, b], Q[8, i + 1, b])
            k0 /= D0[i]
            k1 /= D0[i]
            k2 /= D0[i]
            out[3, b] += 0.5 * (Bm[0, i] * k0 * k0 + Bm[1, i] * k1 * k1 + Bm[2, i] * k2 * k2) * D0[i]
    return out


def energies(model, state) -> dict[str, np.ndarray]:
    """Energy terms per snake [J], each (B,), and their ``total``."""
    e = _energies(model.rest_lengths, model.rest_voronoi, model.mass, model.inertia, model.shear_matrix,
                  model.bend_matrix, model.spec.gravity, state.x, state.v, state.Q, state.w)
    names = ("translational", "rotational", "shear", "bend", "gravity")
    out = {k: e[i] for i, k in enumerate(names)}
    out["total"] = e.sum(axis=0)
    return out
