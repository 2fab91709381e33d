"""The head-raising input of the engine (issue 13 item 1; HeadRaiseSpec, Control.head_raise)."""

import numpy as np
import pytest

from snakenav.config import HeadRaiseSpec, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

SPEC = SnakeSpec(n_elem=30)


def test_profiles_follow_the_spec():
    m = build_model(SPEC, Ground())
    hr = m.head_raise
    s = m.s_head
    w = m.mass.sum() * SPEC.gravity / SPEC.length
    inside = s <= hr.segment
    np.testing.assert_allclose(m.raise_torque[inside], hr.gain * w * (s[inside] * SPEC.length) ** 2 / 2)
    assert np.all(m.raise_torque[s >= 2 * hr.segment] == 0.0)
    np.testing.assert_allclose(m.raise_lateral[inside], 1.0 - hr.lateral_min)
    assert np.all(m.raise_lateral[s >= 2 * hr.segment] == 0.0)
    assert np.all(np.diff(m.raise_lateral[~inside]) >= 0)  # s decreases along the array: rising towards the head
    with pytest.raises(ValueError, match="gain must be <= 10, got 20"):
        HeadRaiseSpec(gain=20)
    with pytest.raises(ValueError, match="control head_raise must be in \\[0, 1\\]; snake 1 has 1.5"):
        advance(m, init_state(m, 2), Control(np.zeros(2), np.zeros(2), head_raise=np.array([0.5, 1.5])))


@pytest.mark.parametrize("heading", [0.0, 2.0])
def test_head_raising_lifts_the_anterior_segment_only(heading):
    """Resting snake, no waves: at h = 1 (a couple 4 x the segment's weight moment, faded out
    towards a pitch of 30 deg) the head rises above the ground (measured: 1.2 cm after 3 s) and the posterior half stays on
    it; at h = 0.2 (0.8 x the weight moment, below the cantilever threshold) and at h = 0 the
    head stays down."""
    m = build_model(SPEC, Ground())
    B = 3
    st = init_state(m, B, heading=heading)
    ctl = Control(np.zeros(B), np.zeros(B), lateral=np.zeros(B), head_raise=np.array([0.0, 0.2, 1.0]))
    for _ in range(3):
        st, out = advance(m, st, ctl)
    assert out.finite.all()
    z = st.x[2]
    R = SPEC.radius
    head = z[-1]
    assert abs(head[0] - R) < 1e-3  # no activation: still resting
    assert abs(head[1] - R) < 2e-3  # h gain < 1: the segment is not held up
    assert head[2] > R + 0.01
    assert np.all(np.abs(z[: SPEC.n_elem // 2, 2] - R) < 2e-3)  # the posterior half stays down
