"""Analytic horizontal plane with a friction map, as compiled ground-query data.

A ground is queried per element inside the engine loop through one interface,

    query(ground, px, py, pz, radius) -> (nx, ny, nz, gap, mu_f, mu_b, mu_t, status)

(unit normal from the surface to the element, gap = distance - radius, the friction
coefficients of the material there, status 0 = ok).  This module holds the plane and the
friction-map lookup; :mod:`snakenav.ground.grid` holds the triangle-mesh version.
"""

from __future__ import annotations

import numpy as np

from ..config import FrictionMap
from ..jit import kernel

REGION_CODES = {"disc": 0, "strip_x": 1, "strip_y": 2, "rect": 3}


def friction_map_arrays(fmap: FrictionMap) -> tuple[np.ndarray, int, np.ndarray]:
    """(class_mu (C, 3), base class index, regions (R, 6)) for the compiled lookup.

    Each region row is [kind code, p0, p1, p2, p3, class index]; later rows win.
    """
    class_mu = np.array([[m.mu_f, m.mu_b, m.mu_t] for m in fmap.materials], dtype=np.float64)
    regions = np.zeros((len(fmap.regions), 6), dtype=np.float64)
    for i, r in enumerate(fmap.regions):
        regions[i, 0] = REGION_CODES[r.kind]
        regions[i, 1:1 + len(r.params)] = r.params
        regions[i, 5] = fmap.index(r.material)
    return class_mu, fmap.index(fmap.base), regions


@kernel
def material_at(base, regions, x, y):
    """Friction class index at (x, y): the last region containing the point, else ``base``."""
    cls = base
    for i in range(regions.shape[0]):
        code = regions[i, 0]
        inside = False
        if code == 0.0:
            dx = x - regions[i, 1]
            dy = y - regions[i, 2]
            inside = dx * dx + dy * dy <= regions[i, 3] * regions[i, 3]
        elif code == 1.0:
            inside = regions[i, 1] <= y <= regions[i, 2]
        elif code == 2.0:
            inside = regions[i, 1] <= x <= regions[i, 2]
        else:
            inside = regions[i, 1] <= x <= regions[i, 2] and regions[i, 3] <= y <= regions[i, 4]
        if inside:
            cls = int(regions[i, 5])
    return cls


@kernel
def plane_query(height, class_mu, base, regions, px, py, pz, radius):
    """The horizontal plane z = height with its friction map (see module docstring)."""
    cls = material_at(base, regions, px, py)
    return (0.0, 0.0, 1.0, pz - height - radius,
            class_mu[cls, 0], class_mu[cls, 1], class_mu[cls, 2], 0)
