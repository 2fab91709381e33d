"""Open-loop gaits of the default corn snake (paper, Figure 2a): slithering, sidewinding, turning."""

import numpy as np

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state

L = 0.8


def run(friction, lift, phases, seconds=20):
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform(friction)))
    phases = np.atleast_1d(np.asarray(phases, dtype=float))
    B = phases.size
    state = init_state(model, B)
    com, heading = [], []
    for _ in range(seconds):
        state, out = advance(model, state, Control(np.full(B, float(lift)), phases))
        assert out.finite.all()
        com.append(out.com.copy())
        heading.append(out.heading.copy())
    return np.array(com), np.unwrap(np.array(heading), axis=0)


def test_anisotropic_without_lift_slithers_forward():
    """At least 1 L along the initial heading (+x) in 20 s, with little sideways drift."""
    com, heading = run("anisotropic", 0.0, [0.0])
    start = np.array([L / 2, 0.0])
    dx, dy = com[-1, :2, 0] - start
    assert dx > 1.0 * L
    assert abs(dy) < 0.25 * dx
    assert abs(heading[-1, 0]) < 0.3


def test_isotropic_with_lift_sidewinds():
    """Over the last 10 s the displacement is mostly across the mean body axis."""
    com, heading = run("isotropic", 1.0, [0.1])
    d = com[-1, :2, 0] - com[-11, :2, 0]
    axis = heading[-11:, 0].mean()
    along = d[0] * np.cos(axis) + d[1] * np.sin(axis)
    across = -d[0] * np.sin(axis) + d[1] * np.cos(axis)
    assert abs(across) > 1.0 * L
    assert abs(across) > 2.0 * abs(along)


def test_phase_sweep_at_full_lift_changes_turning_rate():
    """On anisotropic ground the lift phase steers: two phases turn in opposite directions."""
    phases = [0.2, 0.45, 0.7]
    _, heading = run("anisotropic", 1.0, phases)
    rate = (heading[-1] - heading[5]) / (len(heading) - 6)
    assert rate[0] > 0.1 and rate[2] < -0.1, rate
    assert abs(rate[1]) < 0.5 * min(abs(rate[0]), abs(rate[2])), rate
