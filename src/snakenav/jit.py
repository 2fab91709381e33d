"""Compile targets: the physics is written once, as plain scalar Python functions, and
compiled for the CPU by numba and for NVIDIA GPUs by numba-cuda.

A neutral module (it imports nothing of snakenav), so that the rod, the ground and the
sensing can all decorate their functions without importing one another.

- :func:`kernel` compiles a per-element or per-node function for the CPU (``numba.njit``,
  inlined into its caller so that the batched loops still vectorise across snakes).
- :func:`to_cuda` makes the numba-cuda device function (``cuda.jit(device=True)``) of any
  such function, from the same Python source: it rebuilds the function with every compiled
  function it calls replaced by that function's own device version (recursively, memoised),
  so one call tree exists per target and none of its source is duplicated.

numba-cuda is optional (``pip install -e '.[cuda]'``); without a GPU the CUDA driver still
runs under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, Python speed: tests only).
"""

from __future__ import annotations

import os
import types
from pathlib import Path

import numpy as np


def _numba_threads_problem() -> str | None:
    """Why ``$NUMBA_NUM_THREADS`` is unusable (not a whole number >= 1), or None.

    numba raises at import on such a value; it is taken out of the environment before numba is
    imported, so that ``snakenav`` can refuse it in one line (:func:`environment_problem`).
    """
    raw = os.environ.get("NUMBA_NUM_THREADS")
    if raw is None or not raw.strip():
        return None
    try:
        ok = int(raw.strip()) >= 1
    except ValueError:
        ok = False
    if ok:
        return None
    del os.environ["NUMBA_NUM_THREADS"]
    return f"NUMBA_NUM_THREADS must be a whole number >= 1 (the engine's threads), got {raw!r}"


_THREADS_PROBLEM = _numba_threads_problem()

import llvmlite.binding as _llvm_binding  # noqa: E402
import numba  # noqa: E402
from numba import njit  # noqa: E402
from numba.core import caching  # noqa: E402
from numba.core.compiler import CompilerBase, DefaultPassBuilder  # noqa: E402
from numba.core.compiler_machinery import FunctionPass, register_pass  # noqa: E402
from numba.core.registry import CPUDispatcher  # noqa: E402

PRECISIONS = ("float64", "float32")

if _THREADS_PROBLEM is not None:
    import warnings

    warnings.warn(f"{_THREADS_PROBLEM}; it was ignored (numba's default is used)", RuntimeWarning, stacklevel=2)


def environment_problem() -> str | None:
    """Why snakenav cannot run with this process's numba settings, or None: a ``NUMBA_NUM_THREADS``
    that is not a whole number >= 1, or ``NUMBA_DISABLE_JIT`` (the engine needs numba's JIT: its
    compiled functions are composed as compiled objects)."""
    if _THREADS_PROBLEM is not None:
        return _THREADS_PROBLEM
    if numba.config.DISABLE_JIT:
        return (f"NUMBA_DISABLE_JIT={os.environ.get('NUMBA_DISABLE_JIT', '1')!s} is set, but snakenav's engine "
                f"needs numba's JIT compiler; unset NUMBA_DISABLE_JIT")
    return None

# fast-math without nnan/ninf: NaNs must survive so that a blow-up is seen and reported
FASTMATH = frozenset({"contract", "nsz"})

# LLVM's loop vectoriser interleaves (unrolls) each SIMD loop up to 4 times by default. The
# sweeps' loops over a block's 32 snakes are 4 AVX-512 vectors long, so interleaving buys nothing
# at run time (measured: the same rod-steps/s) and costs a third of the cold compile (plane
# grounds 35.9 -> 28.3 s on an idle 2-core AMD EPYC, results bit for bit the same;
# docs/bench-engine.md). A process-wide LLVM option, as numba sets its own (-vector-library):
# it only changes code compiled in this process, not what loads from the cache.
_llvm_binding.set_option("snakenav", "-force-vector-interleave=1")


def kernel(fn):
    """Compile a scalar physics function for the CPU, inlined into its callers."""
    return njit(inline="always", fastmath=set(FASTMATH), error_model="numpy")(fn)


class _NoAliasArguments(FunctionPass):
    """Compiler pass: mark the function's pointer arguments ``noalias`` (numba's own flag, which
    it sets for the gufuncs of parallel loops whose arrays it proved distinct)."""

    _name = "snakenav_noalias_arguments"

    def __init__(self):
        FunctionPass.__init__(self)

    def run_pass(self, state):
        state.flags.noalias = True
        return False


register_pass(mutates_CFG=False, analysis_only=True)(_NoAliasArguments)


class NoAliasCompiler(CompilerBase):
    """numba's nopython pipeline with :class:`_NoAliasArguments` before lowering."""

    def define_pipelines(self):
        pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm.add_pass_after(_NoAliasArguments, pm.passes[0][0])
        pm.finalize()
        return [pm]


def sweep(fn):
    """Compile a driver's sweep over a block of snakes (loops over elements, then over snakes)
    with its array arguments declared non-overlapping.

    Without it LLVM must check at run time that no two of the sweep's 10-30 arrays overlap
    before it may run the loop over snakes in SIMD registers; with that many arrays the checks
    cost more than a block of 32 snakes saves, so it ran the scalar loop (measured on the bend /
    stretch sweeps: about 5x slower per element).  The contract: an array the sweep writes
    shares no memory with any other argument of the same call (read-only arrays may share).
    The drivers' block workspaces are separate allocations, so every call site keeps it.
    """
    return njit(fastmath=set(FASTMATH), error_model="numpy", pipeline_class=NoAliasCompiler, cache=True)(fn)


def simulator_enabled() -> bool:
    """True when numba's CUDA simulator replaces the GPU (NUMBA_ENABLE_CUDASIM=1)."""
    return os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0")


class CudaUnavailableError(RuntimeError):
    """The CUDA backend was asked for where it cannot run."""


def cuda_module(require_device: bool = True):
    """``numba.cuda`` once it is usable (a GPU and its driver, or the simulator), else a clear
    error; ``require_device=False``: the module only (compiling to PTX needs no GPU)."""
    try:
        from numba import cuda  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - numba always ships numba.cuda or numba-cuda
        raise CudaUnavailableError(f"numba.cuda cannot be imported ({exc}); install the CUDA extra: "
                                   "pip install -e '.[cuda]'") from exc
    if simulator_enabled() or not require_device:
        return cuda
    try:
        ok = cuda.is_available()
    except Exception as exc:  # noqa: BLE001 - the driver's own errors are many
        raise CudaUnavailableError(f"the CUDA backend needs an NVIDIA GPU and its driver: {exc}") from exc
    if not ok:
        raise CudaUnavailableError(
            "the CUDA backend needs an NVIDIA GPU with its driver, and numba-cuda (pip install -e '.[cuda]'); "
            "none was found on this machine. Use --backend cpu, or NUMBA_ENABLE_CUDASIM=1 to run the CUDA "
            "driver in numba's simulator (Python speed, for tests)")
    return cuda


_PACKAGE = Path(__file__).resolve().parent
# the sources every compiled engine function may inline: a change to any of them must
# invalidate the cache of all (numba itself compares only the decorated function's own file)
_PHYSICS_SOURCES = ("jit.py", "sensing.py", "rod/kernels.py", "rod/operators.py", "rod/engine.py",
                    "ground/grid.py", "ground/grid_query.py", "ground/grid_cache.py", "ground/plane.py")


def physics_source_stamp() -> tuple:
    """(path, mtime, size) of every source file the compiled engine inlines."""
    out = []
    for name in _PHYSICS_SOURCES:
        st = (_PACKAGE / name).stat()
        out.append((name, st.st_mtime, st.st_size))
    return tuple(out)


class _PhysicsStamp:
    """numba's cache locators for snakenav's functions, with one source stamp over all the
    physics sources: editing an operator recompiles the drivers that inline it (numba alone
    would load the stale driver from the cache)."""

    def get_source_stamp(self):
        return physics_source_stamp()

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(_PACKAGE)
        except (ValueError, OSError):
            return None  # not ours: numba's own locators
        return super().from_function(py_func, py_file)


class PhysicsUserCacheLocator(_PhysicsStamp, caching.UserProvidedCacheLocator):
    """``$NUMBA_CACHE_DIR`` when it is set, as numba's own order has it."""


class PhysicsCacheLocator(_PhysicsStamp, caching.InTreeCacheLocator):
    """``__pycache__`` beside the source, when it is writable."""


class PhysicsUserWideCacheLocator(_PhysicsStamp, caching.UserWideCacheLocator):
    """The user's cache folder, for an install whose package folder is read-only."""


_PHYSICS_LOCATORS = (PhysicsUserCacheLocator, PhysicsCacheLocator, PhysicsUserWideCacheLocator)
if PhysicsCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes[:0] = _PHYSICS_LOCATORS


_device_memo: dict = {}


def python_source(fn):
    """The Python function behind a numba dispatcher (or ``fn`` itself)."""
    return getattr(fn, "py_func", fn)


def rebuild(fn, resolve, retype=None, code=None, suffix: str = ""):
    """``fn``'s Python function rebuilt with every CPU-compiled function it names replaced by
    ``resolve(that dispatcher)`` (the same code object: nothing of the source is copied).
    ``retype(name, value)``: the value of every other global name it reads (``value`` None for a
    name not bound); ``code``: a code object in place of its own; ``suffix``: added to its qualname."""
    src = python_source(fn)
    glb = dict(src.__globals__)
    for name in src.__code__.co_names:
        obj = glb.get(name)
        if isinstance(obj, CPUDispatcher):
            glb[name] = resolve(obj)
        elif retype is not None:
            value = retype(name, obj)
            if value is not obj:
                glb[name] = value
    new = types.FunctionType(code or src.__code__, glb, src.__name__, src.__defaults__, src.__closure__)
    new.__doc__ = src.__doc__
    new.__qualname__ = src.__qualname__ + suffix
    new.__module__ = src.__module__
    return new


def to_cuda(fn):
    """The numba-cuda device function of the compiled function ``fn`` (see the module docstring)."""
    key = python_source(fn)
    if key not in _device_memo:
        cuda = cuda_module(require_device=False)
        _device_memo[key] = cuda.jit(device=True)(rebuild(fn, to_cuda))
    return _device_memo[key]


def cuda_kernel(fn):
    """A numba-cuda kernel (``cuda.jit``) from the Python driver ``fn``, its callees as device functions."""
    return cuda_module(require_device=False).jit(rebuild(fn, to_cuda))


# ---- the single-precision engine: the same source with its float constants in float32 ----------

# the modules whose compiled functions are precision-generic (their arithmetic follows the arrays'
# dtype once their float constants are float32); every other compiled function a rebuilt one calls
# (the sensing filter, the mesh search, the plane's friction map) runs as it is, in float64
_FLOAT32_MODULES = frozenset({"snakenav.rod.kernels", "snakenav.rod.operators", "snakenav.rod.engine",
                              "snakenav.rod.cuda_engine"})
_keep_float64: set = set()
_float32_memo: dict = {}


def keep_float64(fn):
    """Mark a compiled function of a precision-generic module to run in float64 in the
    single-precision engine too (:func:`to_float32` leaves it as it is)."""
    _keep_float64.add(python_source(fn))
    return fn


def _float32_const(c):
    """A constant of compiled code in float32: floats, the floats in constant tuples (Python folds
    ``return 0.0, 0.0`` into one tuple constant) and nested code."""
    if type(c) is float:
        return np.float32(c)
    if type(c) is tuple:
        return tuple(_float32_const(x) for x in c)
    if isinstance(c, types.CodeType):
        return _float32_code(c)
    return c


def _float32_code(code: types.CodeType) -> types.CodeType:
    """``code`` with every float constant (also in constant tuples and nested code) an
    ``np.float32``: numba types a Python float as float64 and would promote every float32
    expression it meets."""
    return code.replace(co_consts=tuple(_float32_const(c) for c in code.co_consts))


def to_float32(fn):
    """The single-precision build of the compiled function ``fn``: its Python function with its
    float constants and float globals in float32, the global name ``REAL`` (the drivers' working
    dtype) bound to ``np.float32``, and every precision-generic compiled function it calls replaced
    by its own single-precision build (recursively, memoised).  Compiled with ``fn``'s own options;
    cached under its own name (``<qualname>_float32``), beside the float64 build.  Functions of
    other modules, or marked :func:`keep_float64`, are returned as they are."""
    key = python_source(fn)
    if not isinstance(fn, CPUDispatcher) or key.__module__ not in _FLOAT32_MODULES or key in _keep_float64:
        return fn
    if key not in _float32_memo:
        new = float32_function(key)
        options = {k: v for k, v in fn.targetoptions.items() if k != "nopython"}
        cached = not isinstance(fn._cache, caching.NullCache)
        _float32_memo[key] = njit(pipeline_class=fn._compiler.pipeline_class, cache=cached, **options)(new)
    return _float32_memo[key]


def float32_function(fn):
    """The Python function ``fn`` (not compiled) with its float constants and float globals in
    float32, ``REAL`` bound to ``np.float32`` and every compiled function it names replaced by
    :func:`to_float32` of it (the CUDA driver's single-precision kernel is ``cuda_kernel`` of it)."""
    return rebuild(fn, to_float32, retype=_float32_global, code=_float32_code(python_source(fn).__code__),
                   suffix="_float32")


def _float32_global(name: str, value):
    """A global of a rebuilt function in the single-precision engine: floats as float32, ``REAL`` np.float32."""
    if name == "REAL":
        return np.float32
    return np.float32(value) if type(value) is float else value


def check_precision(name) -> str:
    """``name`` if it is an engine precision ("float64", "float32"), else a clear error."""
    if name not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {name!r}")
    return name


__all__ = ["FASTMATH", "kernel", "to_cuda", "rebuild", "cuda_kernel", "cuda_module", "simulator_enabled",
           "CudaUnavailableError", "python_source", "PRECISIONS", "check_precision", "keep_float64", "to_float32", "float32_function"]
