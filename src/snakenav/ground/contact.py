"""The ground the snakes crawl on, as the engine sees it: :class:`Ground` and its bundle.

A :class:`Ground` is an analytic horizontal plane with a friction map (courts included) or a
grid-indexed triangle mesh whose faces carry their friction classes; ``Ground.arrays()`` is the
engine's ground bundle :class:`EngineGround` (one of the drivers' typed arguments, see
:mod:`snakenav.rod.bundles`).  Mesh files are read and indexed by :mod:`snakenav.ground.loading`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from ..config import FrictionMap
from .grid import placeholder_mesh
from .plane import friction_map_arrays
from .terrain import surface_heights

GROUND_PLANE = 0
GROUND_MESH = 1

EngineGround = namedtuple("EngineGround", [
    "kind",      # 0 plane, 1 mesh
    "height",    # plane height [m]
    "class_mu",  # (C, 3) (mu_f, mu_b, mu_t) per friction class
    "base",      # the plane's base class
    "regions",   # (R, 6) friction-map regions (snakenav.ground.plane)
    "mesh",      # snakenav.ground.grid.MeshArrays (a placeholder on a plane)
    "friction_law",  # the contact code: FRICTION_LAWS index + 2 x LATERAL_SENSING index
])

#: How kinetic friction scales with the contact (snakenav.rod.kernels.contact_force): "total",
#: with the whole normal force (cancellation + penalty + damping, clamped >= 0; the engine's
#: default and the law of every shipped result), or "cancellation", with the part of it that
#: cancels the body's push into the ground only (PyElastica 1.0's law).
FRICTION_LAWS = ("total", "cancellation")

#: What the lateral contact force sensed by the FPF is (snakenav.rod.operators.element_contact):
#: "total", the horizontal part across the body of the whole contact force, normal reaction
#: included (the engine's default and the sensing of every shipped result), or "friction", of the
#: friction force alone. On a horizontal plane the normal reaction has no horizontal part, so the
#: two are the same there; on a slope or a bump's flank "total" adds the reaction's part.
LATERAL_SENSING = ("total", "friction")



@dataclass(frozen=True, eq=False)
class Ground:
    """The ground the snakes crawl on: one contact operator for the engine.

    Either an analytic horizontal plane at ``height`` whose friction is the ``friction`` map,
    or, when ``mesh`` is given, a grid-indexed triangle terrain
    (:func:`snakenav.ground.grid.build_grid`) whose faces carry their own friction classes.
    """

    friction: FrictionMap = field(default_factory=lambda: FrictionMap.uniform("anisotropic"))
    height: float = 0.0
    mesh: object | None = None
    # penetration [m] past which a snake is flagged (deep penetration) instead of pushed out;
    # None: the snake's radius R, i.e. an element's centreline reached the surface
    penetration_limit: float | None = None
    # how kinetic friction scales with the contact: FRICTION_LAWS ("total": the default)
    friction_law: str = "total"
    # what the sensed lateral force is: LATERAL_SENSING ("total": the default)
    lateral_sensing: str = "total"

    def __post_init__(self) -> None:
        lim = self.penetration_limit
        if lim is not None and not (isinstance(lim, (int, float)) and lim > 0 and not math.isnan(lim)):
            raise ValueError(f"penetration_limit must be a length > 0 [m] (or inf: never flag), got {lim!r}")
        if self.friction_law not in FRICTION_LAWS:
            raise ValueError(f"friction_law must be one of {', '.join(FRICTION_LAWS)}, got {self.friction_law!r}")
        if self.lateral_sensing not in LATERAL_SENSING:
            raise ValueError(f"lateral_sensing must be one of {', '.join(LATERAL_SENSING)}, got "
                             f"{self.lateral_sensing!r}")

    def arrays(self) -> EngineGround:
        """The engine's ground bundle (:class:`EngineGround`)."""
        class_mu, base, regions = friction_map_arrays(self.friction)
        law = np.int64(FRICTION_LAWS.index(self.friction_law) + 2 * LATERAL_SENSING.index(self.lateral_sensing))
        if self.mesh is None:
            return EngineGround(GROUND_PLANE, float(self.height), class_mu, np.int64(base), regions,
                                placeholder_mesh(), law)
        return EngineGround(GROUND_MESH, 0.0, class_mu, np.int64(base), regions, self.mesh.arrays(), law)

    def surface_height(self, x, y):
        if self.mesh is None:
            return np.full(np.broadcast(x, y).shape, self.height)
        z = surface_heights(self.mesh, x, y)
        if not np.all(np.isfinite(z)):
            bad = np.flatnonzero(~np.isfinite(np.ravel(z)))[0]
            xb, yb = np.broadcast_to(x, z.shape).ravel()[bad], np.broadcast_to(y, z.shape).ravel()[bad]
            raise ValueError(f"no terrain surface under ({xb:.3f}, {yb:.3f}) m: the snake must start on the mesh")
        return z

    def rest_height(self, x, y, radius: float):
        """Height [m] of the centre of a sphere of ``radius`` [m] resting on the ground above each
        (x, y): on the plane ``height + radius``; on a mesh the highest of ``h(q) + sqrt(r^2 - |q - p|^2)``
        over surface samples q within the radius of p = (x, y) (the centre, 3 rings of 12),
        so that a body laid at these heights starts clear of a sloped or rough surface (on a
        flat mesh it is ``h + radius``, as on the plane). Raises ValueError where the centre has no
        surface under it."""
        if self.mesh is None:
            return self.surface_height(x, y) + radius
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = self.surface_height(x, y) + radius
        # the 36 ring samples of every point in one query: offsets (36,), heights (36, *shape)
        ang = np.tile(2.0 * np.pi * np.arange(12) / 12.0, 3)
        r = np.repeat([f * radius for f in (1.0 / 3.0, 2.0 / 3.0, 1.0)], 12)
        lift = np.sqrt(np.maximum(radius * radius - r * r, 0.0))
        ex = (slice(None),) + (None,) * z.ndim
        dx = np.array([ri * math.cos(a) for ri, a in zip(r, ang)])
        dy = np.array([ri * math.sin(a) for ri, a in zip(r, ang)])
        h = surface_heights(self.mesh, x + dx[ex], y + dy[ex]) + lift[ex]
        # a hole beside p gives no support there
        return np.maximum(z, np.max(np.where(np.isfinite(h), h, -np.inf), axis=0))


__all__ = ["Ground", "EngineGround", "FRICTION_LAWS", "GROUND_PLANE", "GROUND_MESH"]
