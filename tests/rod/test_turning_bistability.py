"""The jump of the anisotropic turning curve near Phi = 0.755 is a bistable gait (docs/sensing.md).

About a minute, outside CI: ``pytest -m long tests/rod/test_turning_bistability.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state


def _turn_rates(phis, pre_phase=None, pre=15, T=30, W=20):
    model = build_model(SnakeSpec(), Ground(friction=FrictionMap.uniform("anisotropic")), sensing=None)
    K = len(phis)
    st = init_state(model, K)
    if pre_phase is not None:
        c = Control(lift=np.ones(K), phase=np.full(K, pre_phase))
        for _ in range(pre):
            st, _ = advance(model, st, c)
    c = Control(lift=np.ones(K), phase=np.asarray(phis, float))
    heads = []
    for _ in range(T):
        st, out = advance(model, st, c)
        heads.append(out.heading)
    h = np.unwrap(np.stack(heads), axis=0)
    return (h[-1] - h[-1 - W]) / W


@pytest.mark.slow
@pytest.mark.long
def test_turning_jump_is_bistable():
    phis = [0.745, 0.75, 0.76, 0.77]
    fresh = _turn_rates(phis)
    after_turn = _turn_rates(phis, pre_phase=0.70)  # the gait arrives from the sharp-turning side
    # a continuous fine sweep shows a jump, not a ramp: -0.5 rad/s up to 0.75, ~0 from 0.76
    assert fresh[0] < -0.45 and fresh[1] < -0.45
    assert abs(fresh[2]) < 0.1 and abs(fresh[3]) < 0.1
    # at 0.76 the steady gait depends on where it came from: two coexisting gaits
    assert after_turn[2] < -0.25
    assert abs(after_turn[0] - fresh[0]) < 0.02 and abs(after_turn[3] - fresh[3]) < 0.1
