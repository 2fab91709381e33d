"""Sensing inside the engine loop: FPF on the mid-body contact forces, H1/H2, reproducibility."""

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import RodState, init_state
from snakenav.sensing import FPFSpec


def sensing_model(friction="anisotropic", **fpf):
    return build_model(SnakeSpec(), Ground(FrictionMap.uniform(friction)), sensing=FPFSpec(**fpf))


def test_sensing_outputs_and_cycle_average():
    model = sensing_model()
    state = init_state(model, 3)
    for _ in range(12):
        state, out = advance(model, state, Control(np.ones(3), np.array([0.0, 0.3, 0.6])))
    Ks = round(model.spec.period / model.sensing.update_dt)
    assert out.hhat.shape == (Ks, 2, 3) and out.sensed_forces.shape == (Ks, 2, 3)
    assert out.H.shape == (2, 3) and np.all(out.H > 0)
    # H = (1/T) int |hhat| dt over the interval
    np.testing.assert_allclose(out.H, np.abs(out.hhat).mean(axis=0), rtol=1e-12)
    # the vertical filter tracks the mid-body load: about the weight of 20 % of the body
    w = 0.2 * model.spec.mass * model.spec.gravity
    assert 0.5 * w < out.hhat[:, 1].mean() < 1.5 * w
    assert state.sensors.count.tolist() == [12 * Ks] * 3


def test_sensing_reproducible_and_independent_of_batch_position():
    model = sensing_model()
    ctl = Control(np.ones(3), np.array([0.1, 0.5, 0.9]))
    a = init_state(model, 3, seeds=[7, 8, 9])
    b = init_state(model, 3, seeds=[7, 8, 9])
    a, oa = advance(model, a, ctl)
    b, ob = advance(model, b, ctl)
    assert np.array_equal(oa.hhat, ob.hhat) and np.array_equal(a.sensors.theta, b.sensors.theta)
    # snake with seed 8 alone gives what it gives in the batch
    single = init_state(model, 1, seeds=[8])
    s1, o1 = advance(model, single, Control(np.ones(1), np.array([0.5])))
    np.testing.assert_allclose(o1.hhat[..., 0], oa.hhat[..., 1], atol=1e-9)
    # select/stack carry the sensor state
    both = RodState.stack([a.select([2]), a.select([0])])
    assert np.array_equal(both.sensors.theta[..., 0], a.sensors.theta[..., 2])


def test_bad_sensing_rate_is_refused():
    with pytest.raises(ValueError, match=r"update_dt = 0.0001 s is not a whole number of time steps"):
        build_model(SnakeSpec(), sensing=FPFSpec(update_dt=1e-4))
    with pytest.raises(ValueError, match=r"update_dt = 0.3 s must divide the period"):
        build_model(SnakeSpec(), sensing=FPFSpec(update_dt=0.3))
    with pytest.raises(ValueError, match=r"n_oscillators must be >= 1, got 0"):
        FPFSpec(n_oscillators=0)
    with pytest.raises(ValueError, match=r"sigma_w must be > 0, got 0.0"):
        FPFSpec(sigma_w=0.0)
