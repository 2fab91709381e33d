"""The CUDA driver (snakenav.rod.cuda_engine) against the CPU driver, on the same operators.

On a machine with an NVIDIA GPU these run on it; elsewhere in numba's CUDA simulator
(NUMBA_ENABLE_CUDASIM=1, set by conftest.py), which runs the driver's Python source thread by
thread: tiny sizes only.  The compile test checks that the whole call tree compiles for the
real CUDA target (PTX for an H100, sm_90) where numba-cuda and its NVVM are installed.
"""

import os

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.grid import build_grid
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state
from snakenav.sensing import FPFSpec

pytestmark = pytest.mark.cuda

SPEC = SnakeSpec(n_elem=6)
# one sampling interval (200 steps of 1e-4 s at the defaults): enough for the crawl to load the
# contact, the muscles and (for the sensing case) two FPF updates of 0.01 s
STEPS = SPEC.steps_per_period // SPEC.samples_per_period


def _flat_mesh():
    z = np.zeros((21, 21))
    mesh = heightfield_to_mesh(z, x0=-1.0, y0=-1.0, dx=0.1, face_class="isotropic")
    return Ground(mesh=build_grid(mesh))


# the floor of the state's agreement relative to its scale, per precision
FLOOR = {"float64": 1e-9, "float32": 1e-6}


def _compare(ground, lift, phase, sensing=None, B=2, seed=0, head_raise=None, lift_gain=None, precision="float64"):
    model = build_model(SPEC, ground, sensing=sensing, precision=precision)
    floor = FLOOR[precision]
    rng = np.random.default_rng(seed)
    state = init_state(model, B, tail=(-0.3 + 0.05 * rng.random(B), 0.05 * rng.random(B)),
                       heading=rng.uniform(-0.5, 0.5, B))
    state.v[:] = rng.normal(0.0, 0.02, state.v.shape)  # moving from the start: friction and damping act
    state.w[:] = rng.normal(0.0, 0.5, state.w.shape)
    control = Control(np.full(B, lift), np.full(B, phase),
                      head_raise=None if head_raise is None else np.full(B, head_raise),
                      lift_gain=None if lift_gain is None else np.full(B, lift_gain))
    duration = STEPS * SPEC.dt
    s_cpu, o_cpu = advance(model, state, control, duration, backend="cpu")
    s_gpu, o_gpu = advance(model, state, control, duration, backend="cuda")
    assert np.all(o_cpu.finite) and np.all(o_gpu.finite)
    # The two drivers round differently (fused multiply-adds on the CPU, none in the simulator),
    # and frictional contact near rest amplifies rounding strongly (on isotropic ground a 1e-15 m
    # nudge of one node grows to ~1e-6 m in 0.05 s).  So the GPU run must stay as close to the
    # CPU run as a CPU run whose one node was nudged by 1e-15 m does (within 10x), or within
    # 1e-9 of the values' scale where that is larger.  In float32 every operation rounds (6e-8 of
    # its value, FMA or not), so the scale of a rounding difference is the float64 run's distance
    # from the float32 one: the GPU's float32 run must stay within 10x of it (or 1e-6 of the scale).
    if precision == "float64":
        nudged = state.copy()
        nudged.x[1, SPEC.n_elem // 2] += 1e-15
        s_nudge, _ = advance(model, nudged, control, duration, backend="cpu")
    else:
        model64 = build_model(SPEC, ground, sensing=sensing, precision="float64")
        s_nudge, _ = advance(model64, state, control, duration, backend="cpu")
    for name in ("x", "v", "Q", "w", "time"):
        a, b = getattr(s_cpu, name), getattr(s_gpu, name)
        spread = np.abs(getattr(s_nudge, name) - a).max()
        scale = max(np.abs(a).max(), 1e-3)
        np.testing.assert_allclose(b, a, rtol=0, atol=max(floor * scale, 10 * spread), err_msg=name)
    tol = max(1e-10, 10 * np.abs(s_nudge.x - s_cpu.x).max())
    np.testing.assert_allclose(o_gpu.com_track, o_cpu.com_track, rtol=0, atol=tol)
    np.testing.assert_allclose(o_gpu.contact_vertical, o_cpu.contact_vertical, rtol=1e-6, atol=1e-6 + 1e4 * tol)
    np.testing.assert_allclose(o_gpu.contact_lateral, o_cpu.contact_lateral, rtol=1e-6, atol=1e-6 + 1e4 * tol)
    assert np.array_equal(o_gpu.off_ground, o_cpu.off_ground)
    if sensing is not None:
        np.testing.assert_allclose(o_gpu.hhat, o_cpu.hhat, rtol=1e-6, atol=1e-6 + 1e4 * tol)
        np.testing.assert_allclose(s_gpu.sensors.theta, s_cpu.sensors.theta, rtol=0, atol=1e-6 + 1e4 * tol)
        assert np.array_equal(s_gpu.sensors.count, s_cpu.sensors.count)
    return o_cpu


@pytest.mark.parametrize("seed,precision", [(0, "float64"), (1, "float64"), (0, "float32")])
def test_crawling_gait_on_anisotropic_ground(seed, precision):
    out = _compare(Ground(FrictionMap.uniform("anisotropic")), lift=0.0, phase=0.0, seed=seed, precision=precision)
    assert np.all(out.contact_vertical.sum(axis=0) > 0)  # the snake rests on the ground


def test_amplified_lifted_gait_with_sensing_on_a_friction_map():
    from snakenav.ground.courts import court

    _compare(Ground(friction=court("court-II")), lift=1.0, phase=0.25, sensing=FPFSpec(update_dt=0.01), seed=2,
             lift_gain=3.0)


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_lifted_gait_with_head_raising_on_a_mesh(precision):
    _compare(_flat_mesh(), lift=1.0, phase=0.75, seed=3, head_raise=0.8, precision=precision)


def test_float32_sensing_on_a_friction_map():
    from snakenav.ground.courts import court

    _compare(Ground(friction=court("court-II")), lift=1.0, phase=0.25, sensing=FPFSpec(update_dt=0.01), seed=2,
             lift_gain=3.0, precision="float32")


def test_a_frozen_snake_is_reported_by_both_drivers():
    """A snake given an absurd speed fails the same check at the same sample on both drivers."""
    model = build_model(SPEC, Ground())
    state = init_state(model, 2)
    state.v[0, :, 1] = 80.0  # > MAX_SPEED
    control = Control.constant(2)
    _, o_cpu = advance(model, state, control, STEPS * SPEC.dt, backend="cpu")
    _, o_gpu = advance(model, state, control, STEPS * SPEC.dt, backend="cuda")
    assert list(o_cpu.finite) == [True, False] and list(o_gpu.finite) == [True, False]
    assert o_cpu.fail_reason == o_gpu.fail_reason and o_cpu.fail_reason[1] == "node speed above limit"


def test_unknown_backend_is_refused():
    model = build_model(SPEC, Ground())
    with pytest.raises(ValueError, match="backend must be one of cpu, cuda, got 'tpu'"):
        advance(model, init_state(model, 1), Control.constant(1), STEPS * SPEC.dt, backend="tpu")


def _nvvm_available():
    try:
        import cuda.bindings  # noqa: F401
        import numba_cuda  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
@pytest.mark.skipif(not _nvvm_available(), reason="numba-cuda with its CUDA toolkit wheels (pip install -e '.[cuda]')")
def test_the_driver_compiles_for_a_real_gpu(tmp_path):
    """PTX for sm_90 of the whole driver, on plane and mesh grounds, in a fresh process without
    the simulator (compiling needs NVVM only, no GPU)."""
    import subprocess
    import sys

    code = (
        "import numba, numba.cuda.dispatcher as d\n"
        "class Dev: compute_capability = (9, 0)\n"
        "d.get_current_device = lambda: Dev()  # no GPU here: device functions compile for sm_90\n"
        "from numba import cuda\n"
        "from snakenav.rod.cuda_engine import compile_ptx_for\n"
        "for kind in ('plane', 'mesh'):\n"
        "    ptx = compile_ptx_for(kind, cc=(9, 0))\n"
        "    assert '.entry' in ptx and 'sm_90' in ptx, ptx[:200]\n"
        "    print(kind, len(ptx))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "plane" in res.stdout and "mesh" in res.stdout


def test_bench_runs_on_the_cuda_backend_from_the_command_line(capsys):
    """`snakenav bench --backend cuda` end to end (on the simulator where there is no GPU)."""
    import json

    from snakenav.cli import main
    from snakenav.rod.backends import get_backend, set_backend

    try:
        assert main(["bench", "--backend", "cuda", "--snakes", "2", "--n-elem", "6", "--dt", "1e-4",
                     "--sim-time", "0.01", "--json"]) == 0
    finally:
        set_backend("cpu")
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["backend"] == "numba-cuda" and res["finite"] == 2 and res["rod_steps_per_s"] > 0
    assert get_backend() == "cpu"


@pytest.mark.skipif(__import__("conftest").HAS_GPU_DEVICE, reason="this machine has a GPU")
def test_cuda_backend_without_a_gpu_is_one_clear_error(tmp_path):
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_ENABLE_CUDASIM"}
    res = subprocess.run([sys.executable, "-m", "snakenav", "bench", "--backend", "cuda", "--snakes", "2",
                          "--n-elem", "6", "--sim-time", "0.05"], capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("snakenav bench: error: the CUDA backend needs an NVIDIA GPU")
    assert "--backend cpu" in lines[0]


def _navigate(backend, spec, steps=2, seed=0):
    """Episodes of the navigation task on ``backend``: reset all, step, reset slot 0 alone, step on."""
    from snakenav.calibration import load_calibration
    from snakenav.rl.navigation import NavigationCore
    from snakenav.rl.task import TaskSpec
    from snakenav.rod.backends import set_backend

    set_backend(backend)
    try:
        # the friction of the 1 s gait: the task's own would scale it to this short period by
        # the Froude number (mu = L / (T^2 g Fr), 1 600x larger)
        core = NavigationCore(3, TaskSpec(time_limit=steps * spec.period), snake=spec,
                              sensing=FPFSpec(update_dt=0.005), calibration=load_calibration(),
                              friction_map=FrictionMap.uniform("anisotropic"))
    finally:
        set_backend("cpu")
    core.seed([seed, seed + 1, seed + 2])
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, 3, 2))
    obs = [core.reset()]
    x0 = core.batch.host_state.x.copy()
    rewards, host_mirror_moved = [], []
    for k in range(steps):
        o, r, term, trunc, infos = core.step(actions[k])
        host_mirror_moved.append(not np.array_equal(core.batch.host_state.x, x0))
        obs.append(o)
        rewards.append(r)
        if k == 0:
            obs.append(core.reset([0]))  # a partial reset: only slot 0's columns go to the device
            x0 = core.batch.host_state.x.copy()
    return core, np.array(obs), np.array(rewards), host_mirror_moved


@pytest.mark.slow
def test_navigation_on_the_cuda_backend_keeps_the_batch_on_the_device():
    """The training and reachability path (NavigationCore, under SnakeVecEnv and reach) on the CUDA
    backend: the state stays on the device between steps (the host mirror does not move until it
    is read), partial resets reach the device, and the episodes match the CPU core's."""
    spec = SnakeSpec(n_elem=6, period=0.025)  # 100 steps a period: tiny, for the simulator
    for seed in (0, 1):
        cpu, obs_c, rew_c, moved_c = _navigate("cpu", spec, seed=seed)
        gpu, obs_g, rew_g, moved_g = _navigate("cuda", spec, seed=seed)
        assert gpu.backend == "cuda" and cpu.backend == "cpu"
        assert all(moved_c) and not any(moved_g)  # the CUDA core's host copy stood still
        np.testing.assert_allclose(obs_g, obs_c, rtol=0, atol=1e-5)
        np.testing.assert_allclose(rew_g, rew_c, rtol=0, atol=1e-6)
        # read back on demand: the whole state, the sensors and the last period's outputs
        s_c, s_g = cpu.state, gpu.state
        assert np.all(s_g.alive == 1)
        for name in ("x", "v", "w", "time"):
            np.testing.assert_allclose(getattr(s_g, name), getattr(s_c, name), rtol=0, atol=1e-6, err_msg=name)
        assert np.array_equal(s_g.sensors.count, s_c.sensors.count)
        assert np.array_equal(s_g.sensors.seed, s_c.sensors.seed)
        np.testing.assert_allclose(gpu.last_com_track, cpu.last_com_track, rtol=0, atol=1e-6)
        np.testing.assert_allclose(gpu.last_output.hhat, cpu.last_output.hhat, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(gpu.head, cpu.head, rtol=0, atol=1e-6)
        # a shrinking batch (reach drops finished episodes) re-uploads the kept snakes
        gpu.keep([2, 0])
        cpu.keep([2, 0])
        a = np.zeros((2, 2))
        o_g, *_ = gpu.step(a)
        o_c, *_ = cpu.step(a)
        np.testing.assert_allclose(o_g, o_c, rtol=0, atol=1e-5)
