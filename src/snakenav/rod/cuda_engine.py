"""The CUDA driver: the operators of :mod:`snakenav.rod.operators` on an NVIDIA GPU.

One thread per snake.  Each thread runs the whole control interval (``n_steps`` time steps)
of its snake, calling the operators in the order of the CPU driver (:mod:`snakenav.rod.engine`)
on the batch's arrays with ``j`` = its snake.  Why one thread per snake, not one per element:

- the arrays are batch-last ([component, element, snake]), so the 32 threads of a warp read 32
  consecutive snakes' values of the same element: every load and store is coalesced;
- a snake's step is a chain of element -> node -> element dependencies (internal forces,
  couples, contact, the kicks); with a thread per element each step would need about eight
  block-wide barriers and a reduction for the failure checks, and a snake of 50 elements
  would fill only part of a warp;
- the batch sizes this engine is for (a PPO rollout of 1 024 - 16 384 snakes, a reachability
  map of thousands of targets) give thousands of threads, enough to fill a GPU.

Below about 1 000 snakes a GPU is under-filled this way; the CPU driver is the better choice
there.  (Not measured on a GPU here: this project's sessions had none; benchmarks/gpu.sh
measures both sizes where one is lent.)

The workspace (element strains, forces, couples, ground queries, snapshots, mesh caches) is
allocated once per batch size by :class:`CudaEngine`, on the device, not per call.
``NUMBA_ENABLE_CUDASIM=1`` runs this same driver in numba's CUDA simulator (pure Python,
for tests at tiny sizes).
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from ..config import SnakeSpec
from ..ground.generators import heightfield_to_mesh
from ..ground.grid import build_grid
from ..ground.grid_cache import CACHE_D_WIDTH, CACHE_F_WIDTH
from ..jit import cuda_kernel, cuda_module, float32_function, kernel, rebuild, simulator_enabled, to_cuda
from ..sensing import FPFSpec
from .bundles import EngineControl, EngineOutputs, EngineState, engine_outputs, engine_state
from .interval import Control, _sensing_bundle
from .model import Ground, build_model
from .operators import (
    FAIL_NONE,
    drift_element,
    drift_node,
    element_contact,
    element_internal,
    failure_code,
    keep_snapshot,
    kick_element,
    kick_node,
    muscle_torque,
    muscle_waves,
    node_contact,
    node_forces,
    orthonormalise_frame,
    query_mesh,
    query_plane_map,
    query_uniform_plane,
    record_sample,
    restore_snapshot,
    sense_update,
    voronoi_bend_twist,
    voronoi_curvature,
)
from .state import init_state

THREADS_PER_BLOCK = 128

# the working dtype of the velocities, frames, angular velocities and workspace (the positions are
# float64 in both precisions, operators.REAL); the single-precision kernel is this module's driver
# rebuilt with REAL = np.float32 (jit.float32_function)
REAL = np.float64
# the state's fields in the working precision on the device (the host state is float64)
WORKING_FIELDS = ("v", "Q", "w")

CudaWorkspace = namedtuple("CudaWorkspace", [
    "e", "tan", "ff", "tq", "F", "cF", "qn", "qg", "qmu", "wave", "kap", "vrs", "cll", "cml",
    "snap_x", "snap_v", "snap_Q", "snap_w", "snap_t", "sacc", "cache_f", "cache_d",
    "org",  # (3, B) each snake's origin, the positions' offset (float64; zero in the float64 driver)
    "hz",   # (B,) the uniform plane's height above each snake's origin
])


@kernel
def _drift_snake(b, n, x, v, Q, w, h):
    """Kinematic step of length h for snake b (operators drift_node, drift_element)."""
    for i in range(n + 1):
        drift_node(i, b, x, v, h)
    for i in range(n):
        drift_element(i, b, Q, w, h)


def _advance_cuda(model, ground, state, control, sensing, out, ws, n_steps, sample_every):
    """One thread: snake b = the thread's global index, ``n_steps`` steps (see the CPU driver)."""
    b = cuda.grid(1)
    x = state.x
    B = x.shape[2]
    if b >= B:
        return
    v = state.v
    Q = state.Q
    w = state.w
    n = model.l0.shape[0]
    dt = model.dt
    half = 0.5 * dt
    hr = REAL(half)  # the kinematic steps in the working precision (time: float64)
    dtr = REAL(dt)
    mesh = ground.mesh
    uniform_plane = ground.kind == 0 and ground.regions.shape[0] == 0
    base = ground.base
    hdt = sensing.sense_every * dt
    e = ws.e
    tan = ws.tan
    ff = ws.ff
    tq = ws.tq
    F = ws.F
    cF = ws.cF
    qn = ws.qn
    qg = ws.qg
    qmu = ws.qmu
    cll = ws.cll
    cml = ws.cml
    # the interval starts from the state given: snapshot it, empty caches and sums
    ws.hz[b] = ground.height - ws.org[2, b]
    for c in range(2):
        for i in range(n):
            cml[c, i, b] = 0.0
            cll[c, i, b] = 0.0
    ws.sacc[0, b] = 0.0
    ws.sacc[1, b] = 0.0
    if ground.kind == 1:
        for i in range(n):
            ws.cache_f[i * B + b, 0] = -1
    keep_snapshot(b, n, x, v, Q, w, ws.snap_x, ws.snap_v, ws.snap_Q, ws.snap_w)
    ws.snap_t[b] = state.time[b]
    t = state.time[b]
    al = state.alive[b]
    la = control.lat_amp[b]
    lp = control.lat_phase[b]
    va = control.vert_amp[b]
    vp = control.vert_phase[b]
    maxrot = 0.0
    deep = 0
    off = 0
    sample = 0
    for step in range(n_steps):
        if step % sample_every == 0:
            _drift_snake(b, n, x, v, Q, w, hr)
        ws.wave[0, b], ws.wave[1, b], ws.wave[2, b], ws.wave[3, b] = muscle_waves(
            t + half, model.ramp, model.omega, la, lp, va, vp)
        for i in range(n):
            element_internal(i, b, x, v, Q, w, model.l0, model.S, model.J, e, tan, ff, tq)
        for i in range(n - 1):
            voronoi_curvature(i, b, Q, ws.kap, ws.vrs)
        for i in range(n - 1):
            voronoi_bend_twist(i, b, ws.kap, e, model.l0, model.D0, model.Bm, tq)
        for i in range(n - 1):
            maxrot = max(maxrot, ws.vrs[i, b])
        for i in range(n - 1):
            muscle_torque(i, b, ws.wave, model.beta_l, model.beta_v, model.sks_l, model.cks_l, model.sks_v,
                          model.cks_v, control.head_raise, model.raise_torque, model.raise_lateral,
                          model.raise_vertical, model.raise_sin_pitch,
                          control.lift_gain, model.lift_extra, model.lift_cap, tan, Q, tq)
        for i in range(n + 1):
            node_forces(i, b, n, ff, model.mass, model.gravity, model.node_force, F)
        if uniform_plane:
            for i in range(n):
                query_uniform_plane(i, b, x, ws.hz, model.radius, ground.class_mu[base, 0],
                                    ground.class_mu[base, 1], ground.class_mu[base, 2], qn, qg, qmu)
        elif ground.kind == 1:
            for i in range(n):
                off += query_mesh(i, b, i * B + b, x, ws.org, mesh, ws.cache_f, ws.cache_d, model.skin, model.radius,
                                  qn, qg, qmu)
        else:
            for i in range(n):
                query_plane_map(i, b, x, ws.org, ground.height, ground.class_mu, base, ground.regions, model.radius,
                                qn, qg, qmu)
        for i in range(n):
            if element_contact(i, b, n, F, v, Q, w, tan, qn, qg, qmu, model.mass, model.radius, model.k_c,
                               model.nu_c, model.surf_tol, model.slip_tol, ground.friction_law, model.deep_tol,
                               cF, tq, cll, cml) != 0:
                deep = 1
        if sensing.on:
            for i in range(model.i_mid0, model.i_mid1):
                ws.sacc[0, b] += cll[0, i, b]
                ws.sacc[1, b] += cll[1, i, b]
        for i in range(n + 1):
            node_contact(i, b, n, cF, F)
        for c in range(3):
            for i in range(n + 1):
                kick_node(c, i, b, v, F, model.mass, dtr, model.damp_v)
            for i in range(n):
                kick_element(c, i, b, w, tq, model.J, e, dtr, model.rot_rate, model.rot_decay)
        if model.clamp_tail:
            for c in range(3):
                v[c, 0, b] = 0.0
                w[c, 0, b] = 0.0
        if (step + 1) % sample_every == 0:
            _drift_snake(b, n, x, v, Q, w, hr)
        else:
            _drift_snake(b, n, x, v, Q, w, dtr)
        t += dt
        if sensing.on and (step + 1) % sensing.sense_every == 0:
            ks = (step + 1) // sensing.sense_every - 1
            sense_update(b, b, ks, al, ws.sacc, sensing.sense_every, hdt, sensing.sigma_w, sensing.eta,
                         sensing.eta_tau, sensing.eta_min, sensing.theta, sensing.omega, sensing.r, sensing.hhat,
                         sensing.seed, sensing.count, out.H_acc, out.sense_samples)
        if (step + 1) % sample_every == 0:
            if model.single:
                for i in range(n):
                    orthonormalise_frame(i, b, Q)
            if al != 0:
                code = failure_code(b, n, x, v, e, w, maxrot, deep, dtr)
                if code != FAIL_NONE:
                    al = 0
                    state.fail_code[b] = code
                    state.fail_time[b] = t
            maxrot = 0.0
            deep = 0
            if al != 0:
                ws.snap_t[b] = t
                keep_snapshot(b, n, x, v, Q, w, ws.snap_x, ws.snap_v, ws.snap_Q, ws.snap_w)
            else:
                t = ws.snap_t[b]
                restore_snapshot(b, n, x, v, Q, w, ws.snap_x, ws.snap_Q)
            record_sample(b, b, sample, n, x, ws.org, v, model.mass, model.inv_total_mass, cll, model.i_mid0,
                          model.i_mid1, out.com_samples, out.mid_samples)
            sample += 1
    state.time[b] = t
    state.alive[b] = al
    out.off_ground[b] = off
    inv_steps = 1.0 / max(n_steps, 1)
    for c in range(2):
        for i in range(n):
            out.contact_last[c, i, b] = cll[c, i, b]
            out.contact_mean[c, i, b] = cml[c, i, b] * inv_steps


def _scatter_slots(dst, src, idx):
    """dst[..., idx[k]] = src[..., k] on the device (one thread per entry of a flattened (R, K))."""
    t = cuda.grid(1)
    K = idx.shape[0]
    R = src.shape[0]
    if t < R * K:
        r = t // K
        k = t - r * K
        dst[r, idx[k]] = src[r, k]


def _summarize(x, mass, summary):
    """summary[:, b] = head node (3), tail node (3) and centre of mass (3) of snake b [m]."""
    b = cuda.grid(1)
    B = x.shape[2]
    if b >= B:
        return
    n1 = x.shape[1]
    total = 0.0
    for i in range(n1):
        total += mass[i]
    for c in range(3):
        summary[c, b] = x[c, n1 - 1, b]
        summary[3 + c, b] = x[c, 0, b]
        acc = 0.0
        for i in range(n1):
            acc += mass[i] * x[c, i, b]
        summary[6 + c, b] = acc / total


def _zero(a):
    """a[:] = 0 for a flat device array (one thread per entry)."""
    t = cuda.grid(1)
    if t < a.shape[0]:
        a[t] = 0


_compiled: dict = {}
cuda = None  # numba.cuda, bound on first use (NUMBA_ENABLE_CUDASIM must be set before its import)


def _kernels(precision: str = "float64"):
    """The compiled CUDA kernels (numba-cuda compiles them lazily, per argument types); the
    advance kernel of ``precision`` (float32: the same source, jit.float32_function)."""
    global cuda
    if not _compiled:
        cuda = cuda_module()
        _compiled["advance"] = cuda_kernel(_advance_cuda)
        _compiled["scatter"] = cuda_kernel(_scatter_slots)
        _compiled["summarize"] = cuda_kernel(_summarize)
        _compiled["zero"] = cuda_kernel(_zero)
    if precision == "float32" and "advance_float32" not in _compiled:
        _compiled["advance_float32"] = cuda_kernel(float32_function(_advance_cuda))
    out = dict(_compiled)
    if precision == "float32":
        out["advance"] = _compiled["advance_float32"]
    return out


def working_dtype(model):
    """The dtype of the working-precision fields (:data:`WORKING_FIELDS`) of ``model``'s engine."""
    return np.float32 if model.precision == "float32" else np.float64


def _device_state(cuda, model, state_bundle):
    """The state bundle on the device, its working fields in the model's precision."""
    dt = working_dtype(model)
    return type(state_bundle)(*(
        cuda.to_device(np.ascontiguousarray(a, dtype=dt if k in WORKING_FIELDS else a.dtype))
        for k, a in zip(state_bundle._fields, state_bundle)))


def _copy_back(d, host) -> None:
    """A device array into the host array ``host`` (in place), converting its dtype."""
    if d.dtype == host.dtype:
        d.copy_to_host(host)
    else:
        host[...] = d.copy_to_host()


def _to_device(cuda, obj):
    """A bundle (named tuple, nested) with every NumPy array copied to the device."""
    if isinstance(obj, np.ndarray):
        return cuda.to_device(np.ascontiguousarray(obj))
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return type(obj)(*(_to_device(cuda, a) for a in obj))
    return obj


def workspace_arrays(n: int, B: int, mesh: bool, alloc) -> CudaWorkspace:
    """The driver's workspace for n elements and B snakes, each array made by ``alloc(shape, dtype)``
    (device arrays for a run, host arrays to type a compile); mesh caches only on a mesh."""
    return _workspace_arrays(n, B, mesh, alloc, np.float64)


def _workspace_arrays(n: int, B: int, mesh: bool, alloc, real) -> CudaWorkspace:
    """:func:`workspace_arrays` with the working arrays in ``real`` (the snapshot of the positions,
    the time, the sensing sums, the mesh caches and the origins stay float64)."""
    z = lambda *shape, dtype=real: alloc(shape, dtype)  # noqa: E731
    n_cache = n * B if mesh else 1
    return CudaWorkspace(
        e=z(n, B), tan=z(3, n, B), ff=z(3, n, B), tq=z(3, n, B), F=z(3, n + 1, B), cF=z(3, n, B),
        qn=z(3, n, B), qg=z(n, B), qmu=z(3, n, B), wave=z(4, B), kap=z(3, n, B), vrs=z(n, B),
        cll=z(2, n, B), cml=z(2, n, B), snap_x=z(3, n + 1, B, dtype=np.float64), snap_v=z(3, n + 1, B),
        snap_Q=z(9, n, B), snap_w=z(3, n, B), snap_t=z(B, dtype=np.float64), sacc=z(2, B, dtype=np.float64),
        cache_f=z(n_cache, CACHE_F_WIDTH, dtype=np.int32), cache_d=z(n_cache, CACHE_D_WIDTH, dtype=np.float64),
        org=z(3, B, dtype=np.float64), hz=z(B))


class CudaEngine:
    """The CUDA backend for one model: the model and ground bundles on the device (copied once) and
    the workspace for the batch size last used (allocated once per size).  :meth:`advance` copies
    the state, sensing and outputs in and out per call; :meth:`launch` takes device bundles, for
    callers that keep the state on the GPU (:class:`ResidentBatch`)."""

    def __init__(self, model):
        self.cuda = cuda_module()
        self.model = model
        self.kernels = _kernels(model.precision)
        self.d_model = _to_device(self.cuda, model.bundle)
        self.d_ground = _to_device(self.cuda, model.ground_arrays)
        self._ws_batch = 0
        self.ws = None

    def workspace(self, B: int) -> CudaWorkspace:
        if self._ws_batch != B:
            self.ws = _workspace_arrays(self.model.n_elem, B, self.model.ground.mesh is not None,
                                        lambda shape, dtype: self.cuda.device_array(shape, dtype=dtype),
                                        working_dtype(self.model))
            self.zero(self.ws.org)  # the float64 driver's positions are absolute
            self._ws_batch = B
        return self.ws

    def launch(self, d_state, d_control, d_sensing, d_out, n_steps: int, sample_every: int) -> None:
        B = d_state.x.shape[2]
        ws = self.workspace(B)
        blocks = (B + THREADS_PER_BLOCK - 1) // THREADS_PER_BLOCK
        threads = THREADS_PER_BLOCK
        if simulator_enabled():
            threads = min(B, 8)  # the simulator runs each thread as a Python thread
            blocks = (B + threads - 1) // threads
        self.kernels["advance"][blocks, threads](self.d_model, self.d_ground, d_state, d_control, d_sensing, d_out,
                                                 ws, int(n_steps), int(sample_every))
        self.cuda.synchronize()

    def advance(self, state_bundle, control, sensing, out, n_steps: int, sample_every: int):
        """Host bundles in, host bundles out: the state, the sensing state and the outputs are
        copied to the device, advanced and copied back (in place into the given arrays)."""
        d_state = _device_state(self.cuda, self.model, state_bundle)
        d_sensing = _to_device(self.cuda, sensing)
        d_out = _to_device(self.cuda, out)
        self.launch(d_state, _to_device(self.cuda, control), d_sensing, d_out, n_steps, sample_every)
        for host, dev in ((state_bundle, d_state), (sensing, d_sensing), (out, d_out)):
            for h, d in zip(host, dev):
                if isinstance(h, np.ndarray):
                    _copy_back(d, h)

    def _grid(self, total: int) -> tuple[int, int]:
        threads = min(THREADS_PER_BLOCK, max(total, 1))
        if simulator_enabled():
            threads = min(threads, 8)
        return (total + threads - 1) // threads, threads

    def zero(self, d_array) -> None:
        """Set a (contiguous) device array to zero on the device."""
        flat = d_array.reshape(d_array.size)
        blocks, threads = self._grid(d_array.size)
        self.kernels["zero"][blocks, threads](flat)

    def summarize(self, d_x, d_summary) -> None:
        """d_summary (9, B) = head, tail and centre of mass of each snake of d_x (3, n+1, B)."""
        blocks, threads = self._grid(d_x.shape[2])
        self.kernels["summarize"][blocks, threads](d_x, self.d_model.mass, d_summary)

    def scatter(self, d_array, host_columns: np.ndarray, idx) -> None:
        """Write host columns (..., K) into the device array's batch slots ``idx`` (K,)."""
        idx = np.ascontiguousarray(np.asarray(idx, dtype=np.int64))
        shape = tuple(d_array.shape)  # (the simulator's shape takes no negative index)
        R = int(np.prod(shape[:-1]))
        src = self.cuda.to_device(np.ascontiguousarray(host_columns.reshape(R, idx.size)))
        dst = d_array.reshape(R, shape[-1])
        blocks, threads = self._grid(R * idx.size)
        self.kernels["scatter"][blocks, threads](dst, src, self.cuda.to_device(idx))


STATE_FIELDS = ("x", "v", "Q", "w", "time", "alive", "fail_time", "fail_code")
SENSOR_FIELDS = ("theta", "omega", "r", "hhat", "seed", "count")
# what a control interval brings back to the host: the rest stays on the device until asked for
IntervalSummary = namedtuple("IntervalSummary", [
    "head",       # (3, B) head node [m]
    "tail",       # (3, B) tail node [m]
    "com",        # (3, B) centre of mass [m]
    "H_acc",      # (2, B) integral of |hhat| dt over the interval [N s]
    "alive",      # (B,) 1 until a blow-up froze the snake
    "fail_time",  # (B,) [s]
    "fail_code",  # (B,)
])


class ResidentBatch:
    """B snakes' state kept on the GPU between control intervals (the CUDA backend's training
    and reachability path).

    :meth:`advance` copies only the interval's controls in (6 numbers per snake) and an
    :class:`IntervalSummary` out (head, tail, centre of mass, the sensing integral and the
    failure flags: 17 numbers per snake), instead of the whole state, sensor state and outputs
    (about 1 000 numbers per snake of 50 elements) that :meth:`CudaEngine.advance` moves per
    call.  :meth:`write_slots` sends the columns of reset snakes only; :meth:`download` and
    :meth:`outputs` bring the full state and the last interval's outputs back when a caller
    asks for them (a trace, a viewer, a batch that shrinks).
    """

    def __init__(self, model, state):
        self.model = model
        self.engine = engine_for(model)
        self._outs: dict = {}
        self.upload(state)

    def upload(self, state) -> None:
        """Replace the device batch by ``state`` (a :class:`snakenav.rod.state.RodState`)."""
        cuda = self.engine.cuda
        self.batch = state.batch
        real = working_dtype(self.model)
        self.d_state = {k: cuda.to_device(np.ascontiguousarray(getattr(state, k), dtype=real if k in WORKING_FIELDS
                                                               else getattr(state, k).dtype))
                        for k in STATE_FIELDS}
        ss = state.sensors
        self.d_sensors = None if ss is None else {
            k: cuda.to_device(np.ascontiguousarray(getattr(ss, k))) for k in SENSOR_FIELDS}
        self.d_summary = cuda.device_array((9, self.batch), dtype=np.float64)
        self.d_out = None
        self._outs.clear()

    def write_slots(self, state, idx) -> None:
        """Copy the snakes ``idx`` of the host ``state`` (their columns only) to the device."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        if idx.size == 0:
            return
        for k, d in self.d_state.items():
            self.engine.scatter(d, np.ascontiguousarray(getattr(state, k)[..., idx], dtype=d.dtype), idx)
        if self.d_sensors is not None:
            for k, d in self.d_sensors.items():
                self.engine.scatter(d, np.ascontiguousarray(getattr(state.sensors, k)[..., idx]), idx)

    def _outputs(self, K: int, Ks: int):
        key = (K, Ks)
        if key not in self._outs:
            cuda = self.engine.cuda
            n, B = self.model.n_elem, self.batch
            dev = lambda *shape, dtype=np.float64: cuda.device_array(shape, dtype=dtype)  # noqa: E731
            self._outs[key] = EngineOutputs(dev(K, 6, B), dev(K, 2, B), dev(2, n, B), dev(2, n, B),
                                            dev(B, dtype=np.int64), dev(Ks, 4, B), dev(2, B))
        return self._outs[key]

    def advance(self, control, sensing, K: int, Ks: int, n_steps: int, sample_every: int) -> IntervalSummary:
        """One control interval of ``n_steps`` on the device.  ``control``: the host
        :class:`EngineControl`; ``sensing``: the host :class:`EngineSensing` whose constants are
        used (its state arrays are replaced by the device ones)."""
        cuda = self.engine.cuda
        d_state = EngineState(*(self.d_state[k] for k in STATE_FIELDS))
        if self.d_sensors is not None and sensing.on:
            sensing = sensing._replace(**self.d_sensors)
        else:
            sensing = _to_device(cuda, sensing)
        d_out = self._outputs(K, Ks)
        # the driver writes every sample, sensing sample, contact sum and off-ground count of the
        # interval; only the sensing integral accumulates from zero
        self.engine.zero(d_out.H_acc)
        self.engine.launch(d_state, _to_device(cuda, control), sensing, d_out, n_steps, sample_every)
        self.d_out = d_out
        self.engine.summarize(d_state.x, self.d_summary)
        s = self.d_summary.copy_to_host()
        return IntervalSummary(s[0:3], s[3:6], s[6:9], d_out.H_acc.copy_to_host(),
                               d_state.alive.copy_to_host(), d_state.fail_time.copy_to_host(),
                               d_state.fail_code.copy_to_host())

    def download(self, state) -> None:
        """Copy the whole device batch into the host ``state``'s arrays (in place)."""
        for k, d in self.d_state.items():
            _copy_back(d, getattr(state, k))
        if self.d_sensors is not None:
            for k, d in self.d_sensors.items():
                d.copy_to_host(getattr(state.sensors, k))

    def outputs(self) -> EngineOutputs:
        """The last interval's outputs on the host."""
        if self.d_out is None:
            raise RuntimeError("no interval has run on this batch yet")
        return EngineOutputs(*(a.copy_to_host() for a in self.d_out))


def compile_ptx_for(ground: str = "plane", cc=(9, 0)) -> str:
    """PTX of the advance kernel for the argument types of a small model on a ``ground`` of
    "plane" or "mesh" (a check that the whole call tree compiles for the CUDA target; needs
    numba-cuda's NVVM, not a GPU)."""
    global cuda
    cuda = cuda_module(require_device=False)
    if ground == "mesh":
        g = Ground(mesh=build_grid(heightfield_to_mesh(np.zeros((5, 5)), x0=-1.0, y0=-1.0, dx=0.5)))
    else:
        g = Ground()
    model = build_model(SnakeSpec(n_elem=6), g, sensing=FPFSpec())
    B = 2
    st = init_state(model, B)
    sensing, Ks = _sensing_bundle(model, st, 200, B, 0.02)
    n = model.n_elem
    out = engine_outputs(1, Ks, n, B)
    ctrl = EngineControl(*Control.constant(B).arrays(B))
    # the mesh caches' full shape for both grounds: one signature types both
    ws = workspace_arrays(n, B, True, lambda shape, dtype: np.zeros(shape, dtype=dtype))
    args = (model.bundle, model.ground_arrays, engine_state(st), ctrl, sensing, out, ws, 200, 20)
    sig = tuple(numba.typeof(a) for a in args)
    ptx, _ = cuda.compile_ptx(rebuild(_advance_cuda, to_cuda), sig, cc=cc)
    return ptx


_engines: dict = {}


def engine_for(model) -> CudaEngine:
    """The :class:`CudaEngine` of ``model`` (one per model object, kept while it lives)."""
    key = id(model)
    eng = _engines.get(key)
    if eng is None or eng.model is not model:
        eng = CudaEngine(model)
        _engines[key] = eng
    return eng


__all__ = ["compile_ptx_for", "CudaEngine", "ResidentBatch", "IntervalSummary", "CudaWorkspace", "workspace_arrays", "engine_for", "THREADS_PER_BLOCK"]
