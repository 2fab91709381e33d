"""Batching, determinism, blow-up handling and input validation of the engine."""

import math

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.model import Control, Ground, advance, build_model, init_state


@pytest.fixture(scope="module")
def model():
    return build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")))


def _controls(B):
    return Control(np.linspace(0.0, 1.0, B), np.linspace(0.05, 0.95, B))


def test_batch_equals_separate_runs(model):
    """B snakes in one batch give what each gives alone, to round-off.

    The blocks are pinned at 2 snakes (the default width depends on the thread count): blocks
    narrower than the SIMD registers take the lone snake's scalar path.  Wider blocks take the
    vector path, whose round-off differs and which frictional contact amplifies to ~1e-5 m in
    1 s; ``test_a_snake_does_not_depend_on_its_block_mates`` covers those."""
    B = 5
    state = init_state(model, B, heading=np.linspace(0, 2, B))
    ctl = _controls(B)
    batch_state, batch_out = advance(model, state, ctl, duration=1.0, lanes=2)
    for b in range(B):
        single = state.select([b])
        s1, o1 = advance(model, single, Control(ctl.lift[[b]], ctl.phase[[b]]), duration=1.0)
        np.testing.assert_allclose(s1.x[..., 0], batch_state.x[..., b], rtol=0, atol=1e-11)
        np.testing.assert_allclose(o1.mid_forces[..., 0], batch_out.mid_forces[..., b], rtol=0, atol=1e-8)


def test_a_snake_does_not_depend_on_its_block_mates(model):
    """In a block of fixed width (8, vectorised), a snake's run is bit for bit the same whoever
    shares the block: here its own copies instead of four other snakes."""
    B = 5
    state = init_state(model, B, heading=np.linspace(0, 2, B))
    ctl = _controls(B)
    batch_state, _ = advance(model, state, ctl, duration=1.0, lanes=8)
    for b in (0, 3):
        same = [b] * B
        s1, _ = advance(model, state.select(same), Control(ctl.lift[same], ctl.phase[same]), duration=1.0, lanes=8)
        assert np.array_equal(s1.x[..., 0], batch_state.x[..., b])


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
    (dict(length=float("nan")), r"length must be finite, got nan"),
    (dict(radius=-0.01), r"radius must be > 0, got -0.01"),
    (dict(youngs_modulus=0.0), r"youngs_modulus must be > 0, got 0.0"),
    (dict(damping=-1.0), r"damping must be >= 0, got -1.0"),
    (dict(n_elem=2), r"n_elem must be in \[4, 1000\], got 2"),
    (dict(n_elem=30.5), r"n_elem must be an int"),
    (dict(dt=1e-3), r"dt = 0.001 s exceeds the stability bound"),
    (dict(dt=3e-4), r"dt = 0.0003 s must divide the period"),
    (dict(lateral_coeffs=(1.0, 2.0)), r"lateral_coeffs needs at least 4"),
    (dict(vertical_coeffs=(0.0, float("inf"), 0.0, 0.0)), r"vertical_coeffs must be finite, got inf"),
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
