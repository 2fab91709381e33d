"""Lift amplification (issue 13 item 1; LiftAmplificationSpec, Control.lift_gain)."""

import numpy as np
import pytest

from snakenav.config import FrictionMap, LiftAmplificationSpec, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

SPEC = SnakeSpec()  # the default resolution (at n_elem = 30 the plain gait at Phi = 0.75 trips the deep-penetration flag on anisotropic ground after 4 s)
PHASES = np.array([0.0, 0.25, 0.5, 0.75])


def test_profiles_reach_the_whole_body_and_are_capped():
    m = build_model(SPEC, Ground())
    la = m.lift_amplification
    bv = m.beta_vertical
    assert np.all(bv[m.s_head > 2 / 3] < 0.1 * bv.max())  # head-weighted: under 10 % of its peak on the rear third
    assert np.all(m.lift_extra >= la.floor * bv.mean() - 1e-15) and np.all(m.lift_extra >= bv)
    np.testing.assert_allclose(m.lift_cap, np.maximum(bv, la.cap))
    with pytest.raises(ValueError, match="control lift_gain must be in \\[1, 20\\]; snake 0 has 0.5"):
        advance(m, init_state(m, 1), Control(np.ones(1), np.zeros(1), lift_gain=np.array([0.5])))


def _run(model, gain, seconds=5):
    """The four phases at gain ``gain``: final state and output, the highest node [m], and the
    rear third's mean height above rest [m], averaged over samples every 0.05 s after 2 s."""
    B = PHASES.size
    st = init_state(model, B)
    zmax = np.zeros(B)
    rear = []
    n_rear = SPEC.n_elem // 3
    dt_s = SPEC.period / SPEC.samples_per_period
    for k in range(int(round(seconds / dt_s))):
        st, out = advance(model, st, Control(np.ones(B), PHASES, lift_gain=np.full(B, gain)), duration=dt_s)
        zmax = np.maximum(zmax, st.x[2].max(axis=0))
        if k * dt_s >= 2.0:
            rear.append(st.x[2, :n_rear].mean(axis=0) - SPEC.radius)
    return st, out, zmax, np.mean(rear, axis=0)


def test_gain_one_is_the_plain_gait():
    m = build_model(SPEC, Ground())
    B = PHASES.size
    st = init_state(m, B)
    a, _ = advance(m, st, Control(np.ones(B), PHASES))
    b, _ = advance(m, st, Control(np.ones(B), PHASES, lift_gain=np.ones(B)))
    assert np.array_equal(a.x, b.x)


@pytest.mark.parametrize("ground", ["isotropic", "anisotropic"])
def test_gain_lifts_the_rear_and_the_cap_keeps_the_snake_stable(ground):
    """zeta = 3 lifts the rear third (measured: its mean height 0.42-0.47 R above rest against
    0.005-0.03 R for the plain gait); at the paper's peak gain (zeta = 8.98) the capped envelope
    keeps every snake finite, while the same gain without the cap (cap 1 N m) loses snakes
    (blow-ups, frozen and reported)."""
    g = Ground(friction=FrictionMap.uniform(ground))
    m = build_model(SPEC, g)
    _, out1, _, rear1 = _run(m, 1.0)
    _, out3, _, rear3 = _run(m, 3.0)
    assert out1.finite.all() and out3.finite.all()
    assert np.all(rear3 > 0.2 * SPEC.radius) and np.all(rear3 > 5 * rear1), (rear1, rear3)
    _, out9, zmax9, _ = _run(m, 8.98)
    assert out9.finite.all() and np.all(zmax9 < 10 * SPEC.radius)
    loose = build_model(SPEC, g, lift_amplification=LiftAmplificationSpec(cap=1.0))
    _, out_loose, _, _ = _run(loose, 8.98)
    assert not out_loose.finite.all()
