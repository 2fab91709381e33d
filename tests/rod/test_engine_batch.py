"""Batching, determinism, blow-up handling and input validation of the engine."""


import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state


@pytest.fixture(scope="module")
def model():
    return build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")))


def _controls(B):
    return Control(np.linspace(0.0, 1.0, B), np.linspace(0.05, 0.95, B))


def test_batch_equals_separate_runs(model):
    """B snakes in one batch give bit for bit what each gives alone (the engine compiles without
    reassociation, so the vector path of a block and the scalar path of a lone snake round alike)."""
    B = 5
    state = init_state(model, B, heading=np.linspace(0, 2, B))
    ctl = _controls(B)
    batch_state, batch_out = advance(model, state, ctl, duration=1.0, lanes=2)
    for b in range(B):
        single = state.select([b])
        s1, o1 = advance(model, single, Control(ctl.lift[[b]], ctl.phase[[b]]), duration=1.0)
        assert np.array_equal(s1.x[..., 0], batch_state.x[..., b])
        assert np.array_equal(o1.mid_forces[..., 0], batch_out.mid_forces[..., b])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_snake_does_not_depend_on_its_batch_position_block_width_or_batch_size(seed):
    """Determinism as an engine property: random snakes, controls and grounds (uniform, court,
    with sensing), run as one batch at block widths 1, 3, 8 and 32 and as sub-batches in another
    order: every snake's state, samples and sensing are bit for bit the same."""
    from snakenav.ground.courts import court
    from snakenav.sensing import FPFSpec

    rng = np.random.default_rng(seed)
    ground = Ground(friction=court(["court-I", "court-II", "court-IV"][seed]))
    m = build_model(SnakeSpec(n_elem=20), ground, sensing=FPFSpec())
    B = 11
    state = init_state(m, B, tail=rng.uniform(-0.5, 0.5, (2, B)), heading=rng.uniform(-3, 3, B),
                       seeds=rng.integers(0, 1000, B))
    ctl = Control(rng.uniform(0, 1, B), rng.uniform(0, 1, B))
    ref_state, ref_out = advance(m, state, ctl, duration=1.0, lanes=1)
    for lanes in (3, 8, 32):
        s, o = advance(m, state, ctl, duration=1.0, lanes=lanes)
        for name in ("x", "v", "Q", "w"):
            assert np.array_equal(getattr(s, name), getattr(ref_state, name)), (lanes, name)
        assert np.array_equal(o.hhat, ref_out.hhat) and np.array_equal(o.com_track, ref_out.com_track)
    perm = rng.permutation(B)
    for part in (perm[:4], perm[4:]):
        s, o = advance(m, state.select(part), Control(ctl.lift[part], ctl.phase[part]), duration=1.0)
        assert np.array_equal(s.x, ref_state.x[..., part])
        assert np.array_equal(o.hhat, ref_out.hhat[..., part])


def test_a_snake_does_not_depend_on_the_thread_count(tmp_path):
    """The same batch in processes with 1 and 2 numba threads: identical results."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from snakenav.config import SnakeSpec\n"
            "from snakenav.rod.interval import Control, advance\nfrom snakenav.rod.model import Ground, build_model\nfrom snakenav.rod.state import init_state\n"
            "m = build_model(SnakeSpec(n_elem=20), Ground())\n"
            "s, _ = advance(m, init_state(m, 9, heading=np.linspace(0, 3, 9)),"
            " Control(np.linspace(0, 1, 9), np.linspace(0, 1, 9)), duration=1.0)\n"
            "np.save(sys.argv[1], s.x)\n")
    out = []
    for threads in ("1", "2"):
        f = tmp_path / f"x{threads}.npy"
        env = dict(__import__("os").environ, NUMBA_NUM_THREADS=threads)
        subprocess.run([sys.executable, "-c", code, str(f)], check=True, env=env, timeout=600)
        out.append(np.load(f))
    assert np.array_equal(out[0], out[1])


def test_same_inputs_give_bit_identical_results(model):
    state = init_state(model, 6)
    a, oa = advance(model, state, _controls(6), duration=1.0)
    b, ob = advance(model, state, _controls(6), duration=1.0)
    for name in ("x", "v", "Q", "w", "time"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(oa.com_track, ob.com_track)
    # the input state is not modified
    assert np.array_equal(state.x, init_state(model, 6).x)


def test_blow_up_is_flagged_frozen_and_reported_per_snake(model):
    B = 4
    state = init_state(model, B)
    v = state.v.copy()
    v[2, 5, 1] = 1e3          # snake 1: an absurd kick
    x = state.x.copy()
    x[0, 3, 2] = np.nan       # snake 2: a non-finite state
    state = type(state)(x, v, state.Q, state.w, state.time, state.alive, state.fail_time, state.fail_code)
    s1, out = advance(model, state, Control.constant(B, 0.5, 0.3), duration=1.0, lanes=B)  # one block
    assert out.finite.tolist() == [True, False, False, True]
    assert out.fail_reason[1] and out.fail_reason[2] and not out.fail_reason[0]
    assert out.fail_reason[2] == "non-finite state"
    dt_sample = model.spec.period / model.spec.samples_per_period
    assert out.fail_time[1] == pytest.approx(dt_sample) and out.fail_time[2] == pytest.approx(dt_sample)
    assert np.isnan(out.fail_time[[0, 3]]).all()
    # frozen: a later interval leaves the flagged snakes where they were, the others move on
    s2, out2 = advance(model, s1, Control.constant(B, 0.5, 0.3), duration=1.0)
    assert np.array_equal(s2.x[..., 1], s1.x[..., 1])
    assert np.all(np.isfinite(s2.x[..., [0, 1, 3]]))
    assert np.abs(s2.x[..., 0] - s1.x[..., 0]).max() > 1e-3
    # the healthy snakes of the block are unaffected by their neighbours' failure
    ref, _ = advance(model, init_state(model, B), Control.constant(B, 0.5, 0.3), duration=1.0, lanes=B)
    assert np.array_equal(ref.x[..., [0, 3]], s1.x[..., [0, 3]])


@pytest.mark.parametrize("kwargs, message", [
    (dict(length=float("nan")), r"length must be a finite number, got nan"),
    (dict(radius=-0.01), r"radius must be > 0, got -0.01"),
    (dict(youngs_modulus=0.0), r"youngs_modulus must be > 0, got 0.0"),
    (dict(damping=-1.0), r"damping must be >= 0, got -1.0"),
    (dict(n_elem=2), r"n_elem must be in \[4, 1000\], got 2"),
    (dict(n_elem=30.5), r"n_elem must be an int"),
    (dict(dt=1e-3), r"dt = 0.001 s exceeds the stability bound"),
    (dict(dt=3e-4), r"dt = 0.0003 s must divide the period"),
    (dict(lateral_coeffs=(1.0, 2.0)), r"lateral_coeffs needs at least 4"),
    (dict(vertical_coeffs=(0.0, float("inf"), 0.0, 0.0)), r"vertical_coeffs must be a finite number, got inf"),
    (dict(lateral_wavelength=0.0), r"lateral_wavelength must be > 0, got 0.0"),
    (dict(samples_per_period=7), r"samples_per_period = 7 must divide the 4000 time steps"),
    (dict(radius=0.3), r"radius must be < length/4"),
])
def test_bad_spec_values_are_refused_with_the_value(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        SnakeSpec(**kwargs)


def test_bad_controls_and_durations_are_refused(model):
    state = init_state(model, 2)
    with pytest.raises(ValueError, match=r"control lift must be in \[0, 1\]; snake 1 has 1.5"):
        advance(model, state, Control(np.array([0.5, 1.5]), np.zeros(2)))
    with pytest.raises(ValueError, match=r"control phase of snake 0 is not finite: nan"):
        advance(model, state, Control(np.zeros(2), np.array([np.nan, 0.0])))
    with pytest.raises(ValueError, match=r"duration 0.0001 s must be a positive whole number of steps"):
        advance(model, state, Control.constant(2), duration=1e-4)
    with pytest.raises(ValueError, match=r"duration 0.01 s must be a whole number of sampling intervals"):
        advance(model, state, Control.constant(2), duration=1e-2)
    with pytest.raises(ValueError, match=r"batch must be a positive int"):
        init_state(model, 0)
    with pytest.raises(ValueError, match=r"unknown friction preset 'icy'"):
        FrictionMap.uniform("icy")


def test_contact_outputs_balance_weight_at_rest(model):
    """Unactuated snake at rest: the vertical contact forces carry the weight, no lateral force."""
    spec = SnakeSpec(lateral_coeffs=(0.0,) * 6, vertical_coeffs=(0.0,) * 6)
    m = build_model(spec)
    s, out = advance(m, init_state(m, 1), Control.constant(1), duration=1.0)
    weight = spec.mass * spec.gravity
    assert out.contact_vertical[:, 0].sum() == pytest.approx(weight, rel=1e-3)
    assert np.abs(out.contact_lateral).max() < 1e-9
    assert out.mid_forces[-1, 1, 0] == pytest.approx(0.2 * weight, rel=0.05)


def test_friction_law_is_checked_and_changes_only_the_friction():
    """The two friction laws agree on a snake that lies still (no slip: no friction) and differ
    once it crawls; an unknown law is refused by name."""
    with pytest.raises(ValueError, match="friction_law must be one of total, cancellation, got 'coulomb'"):
        Ground(friction_law="coulomb")
    spec = SnakeSpec(n_elem=20)
    runs = {}
    for law in ("total", "cancellation"):
        m = build_model(spec, Ground(friction=FrictionMap.uniform("isotropic"), friction_law=law))
        st, out = advance(m, init_state(m, 2), Control(np.array([0.0, 1.0]), np.array([0.0, 0.25]),
                                                        lateral=np.array([0.0, 1.0])), duration=2.0)
        runs[law] = st.x
    assert np.abs(runs["total"][..., 0] - runs["cancellation"][..., 0]).max() < 1e-9  # at rest: the same
    assert np.abs(runs["total"][..., 1] - runs["cancellation"][..., 1]).max() > 1e-3  # crawling: not
