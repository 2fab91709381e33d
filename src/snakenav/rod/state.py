"""The batched state of the rods and their sensors, and ``init_state(model, batch)``, which lays B
straight snakes on the model's ground (on a mesh, element by element over its relief)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sensing import FPFSpec, fpf_init, sensor_key
from .model import RodModel

# init_state on a mesh lays each element by a fixed point and, where that leaves its chord more
# than this far from the rest length (a step higher than the element's horizontal reach, e.g. a
# rock wall), by bisection of the horizontal step, so that the element climbs the step; a pose
# that still strains an element by more than this is refused (a spring-loaded kink blew up within
# 0.05 s).  The fixed point alone would refuse 28 % of the start poses drawn on the Mars scan;
# laid over their rock edges they run like the others (docs/terrains.md)
MAX_START_STRAIN = 0.1


@dataclass(frozen=True)
class SensorState:
    """FPF sensing state of B snakes (batch axis last), two groups: lateral (0), vertical (1).

    theta, omega: (2, N, B) oscillator phases [rad] and frequencies [rad/s]; r: (2, M, B)
    observation weights [N]; hhat: (2, B) group estimates [N]; seed: (B,) per-snake noise
    seed; count: (B,) FPF updates done (the noise counter).
    """

    theta: np.ndarray
    omega: np.ndarray
    r: np.ndarray
    hhat: np.ndarray
    seed: np.ndarray
    count: np.ndarray

    def map(self, fn) -> "SensorState":
        return SensorState(*(fn(a) for a in (self.theta, self.omega, self.r, self.hhat, self.seed,
                                             self.count)))

    @staticmethod
    def stack(parts) -> "SensorState":
        names = ("theta", "omega", "r", "hhat", "seed", "count")
        return SensorState(*(np.ascontiguousarray(np.concatenate([getattr(p, k) for p in parts], axis=-1))
                             for k in names))

    @staticmethod
    def init(spec: FPFSpec, seeds) -> "SensorState":
        """The two groups' initial state of :func:`snakenav.sensing.fpf_init` (phases and
        frequencies drawn per snake from ``default_rng([spec.seed, seed_b])``, so a snake's
        sensors do not depend on its batch) and the noise keys ``sensor_key(spec.seed, seed_b)``:
        the offline filter's convention, so both give the same numbers for the same seeds."""
        seeds = np.asarray(seeds, dtype=np.int64)
        B = seeds.shape[0]
        st = fpf_init(spec, 2, B, seeds)
        return SensorState(st.theta, st.omega, st.r, st.hhat, sensor_key(spec.seed, seeds).astype(np.int64),
                           np.zeros(B, np.int64))


@dataclass(frozen=True)
class RodState:
    """A batch of B rods.

    x, v: (3, n+1, B) node positions [m] and velocities [m/s]; Q: (9, n, B) directors
    (rows d1, d2, d3 flattened row-major); w: (3, n, B) angular velocities in the local
    frame [rad/s]; time: (B,) time since the snake's reset [s]; alive: (B,) 1 until a
    blow-up freezes the snake; fail_time (B,) [s] and fail_code (B,) say when and why.
    """

    x: np.ndarray
    v: np.ndarray
    Q: np.ndarray
    w: np.ndarray
    time: np.ndarray
    alive: np.ndarray
    fail_time: np.ndarray
    fail_code: np.ndarray
    sensors: SensorState | None = None

    @property
    def batch(self) -> int:
        return self.x.shape[2]

    def _map(self, fn) -> "RodState":
        arrays = (fn(a) for a in (self.x, self.v, self.Q, self.w, self.time, self.alive,
                                  self.fail_time, self.fail_code))
        return RodState(*arrays, sensors=None if self.sensors is None else self.sensors.map(fn))

    def copy(self) -> "RodState":
        return self._map(lambda a: np.array(a, copy=True))

    def select(self, idx) -> "RodState":
        """The snakes ``idx`` as a new batch."""
        idx = np.atleast_1d(np.asarray(idx))
        return self._map(lambda a: np.ascontiguousarray(a[..., idx]))

    @staticmethod
    def stack(states) -> "RodState":
        names = ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code")
        cat = lambda arrays: np.ascontiguousarray(np.concatenate(arrays, axis=-1))  # noqa: E731
        sensors = None
        if states[0].sensors is not None:
            sensors = SensorState.stack([s.sensors for s in states])
        return RodState(*(cat([getattr(s, k) for s in states]) for k in names), sensors=sensors)


class StartPoseError(ValueError):
    """A start pose the ground does not allow: the body cannot be laid straight on it (a rock
    edge or a step under it)."""


def init_state(model: RodModel, batch: int, tail=(0.0, 0.0), heading=0.0, seeds=None) -> RodState:
    """B straight snakes resting on the ground, tail at ``tail``, pointing along ``heading``.

    ``tail`` (2,) or (2, B) [m], ``heading`` scalar or (B,) [rad] from +x; ``seeds`` (B,) ints
    seed each snake's sensors (default 0..B-1) when the model senses.
    """
    if not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be a positive int, got {batch!r}")
    n = model.n_elem
    tail = np.broadcast_to(np.asarray(tail, dtype=np.float64).reshape(2, -1), (2, batch))
    heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), (batch,))
    if not (np.all(np.isfinite(tail)) and np.all(np.isfinite(heading))):
        raise ValueError("tail and heading must be finite")
    ch, sh = np.cos(heading), np.sin(heading)
    x = np.empty((3, n + 1, batch))
    x[0, 0], x[1, 0] = tail[0], tail[1]
    R = model.spec.radius
    rest = model.ground.rest_height  # a sphere of radius R resting on the ground (h + R on a plane)
    mesh = model.ground.mesh is not None
    x[2, 0] = rest(x[0, 0], x[1, 0], R)
    # lay the rod on the surface node by node: the horizontal step d is solved so that each
    # element keeps its rest length over uneven ground (fixed point, a few iterations); on a mesh
    # the element's centre is kept clear of the ground too (a rock between two nodes): the new
    # node rises to 2 rest(centre) - z_i where that is higher than its own resting height
    def next_node(i, d, sel):
        xn, yn = x[0, i, sel] + d * ch[sel], x[1, i, sel] + d * sh[sel]
        zn = rest(xn, yn, R)
        if mesh:
            zn = np.maximum(zn, 2.0 * rest(0.5 * (x[0, i, sel] + xn), 0.5 * (x[1, i, sel] + yn), R) - x[2, i, sel])
        return xn, yn, zn

    every = np.arange(batch)
    for i in range(n):
        l0 = model.rest_lengths[i]
        d = np.full(batch, l0)
        for _ in range(6):
            xn, yn, zn = next_node(i, d, every)
            d = np.sqrt(np.maximum(l0**2 - (zn - x[2, i]) ** 2, (0.2 * l0) ** 2))
        if mesh:
            # where the fixed point failed (a step higher than the element's horizontal reach, e.g.
            # a rock wall: it oscillates between the foot and the top), bisect for the horizontal
            # step whose chord has the rest length: the element climbs the step, steeply if need be
            chord = np.sqrt((xn - x[0, i]) ** 2 + (yn - x[1, i]) ** 2 + (zn - x[2, i]) ** 2)
            bad = np.flatnonzero(np.abs(chord / l0 - 1.0) > MAX_START_STRAIN)
            if bad.size:
                lo, hi = np.zeros(bad.size), np.full(bad.size, l0)
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    _, _, zm = next_node(i, mid, bad)
                    longer = np.hypot(mid, zm - x[2, i, bad]) >= l0
                    hi = np.where(longer, mid, hi)
                    lo = np.where(longer, lo, mid)
                xb, yb, zb = next_node(i, hi, bad)
                xn, yn, zn = xn.copy(), yn.copy(), zn.copy()
                xn[bad], yn[bad], zn[bad] = xb, yb, zb
        x[0, i + 1], x[1, i + 1], x[2, i + 1] = xn, yn, zn
    if mesh:
        strain = np.linalg.norm(np.diff(x, axis=1), axis=0) / model.rest_lengths[:, None]  # (n, B)
        bad = np.abs(strain - 1.0) > MAX_START_STRAIN
        if bad.any():
            i, b = (int(v[0]) for v in np.nonzero(bad.T)[::-1])
            raise StartPoseError(
                f"start pose of snake {b} (tail {tail[0, b]:.3f} {tail[1, b]:.3f} m, heading {heading[b]:.3f} rad): "
                f"the ground under it is too rough to lay the body straight (element {i} at "
                f"{100.0 * strain[i, b]:.0f} % of its rest length, e.g. across a rock edge); move the start")
    # frames along the chords: d3 = tangent, d1 = the up direction made normal to it
    t = np.diff(x, axis=1)
    t /= np.linalg.norm(t, axis=0, keepdims=True)
    up = np.zeros_like(t)
    up[2] = 1.0
    d1 = up - (t * up).sum(axis=0, keepdims=True) * t
    steep = np.linalg.norm(d1, axis=0) < 0.1  # an element climbing a step almost vertically
    if steep.any():  # its d1: the backward horizontal direction made normal to it
        back = -np.stack([np.broadcast_to(ch, (n, batch)), np.broadcast_to(sh, (n, batch)), np.zeros((n, batch))])
        d1b = back - (t * back).sum(axis=0, keepdims=True) * t
        d1 = np.where(steep[None], d1b, d1)
    d1 /= np.linalg.norm(d1, axis=0, keepdims=True)
    d2 = np.cross(t, d1, axis=0)
    Q = np.concatenate([d1, d2, t], axis=0)  # rows d1, d2, d3 flattened row-major
    sensors = None
    if model.sensing is not None:
        seeds = np.arange(batch) if seeds is None else np.broadcast_to(np.asarray(seeds), (batch,))
        sensors = SensorState.init(model.sensing, seeds)
    return RodState(
        x=x, v=np.zeros_like(x), Q=Q, w=np.zeros((3, n, batch)),
        time=np.zeros(batch), alive=np.ones(batch, dtype=np.int64),
        fail_time=np.full(batch, np.nan), fail_code=np.zeros(batch, dtype=np.int64), sensors=sensors)


def heading_of(head, tail) -> np.ndarray:
    """Heading [rad] from +x of the tail-to-head chord, from head and tail positions (x, y, ...)."""
    return np.arctan2(head[1] - tail[1], head[0] - tail[0])
