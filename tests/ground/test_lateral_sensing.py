"""What the FPF senses as the lateral contact force (`--lateral-sensing total|friction`): the
same on a horizontal plane; on a slope the whole force carries the normal reaction's horizontal
part, the friction force does not; the dynamics are the same either way."""

from __future__ import annotations

import math

import numpy as np
import pytest

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.ground.contact import Ground
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.loading import index_terrain
from snakenav.rl.navigation import NavigationCore
from snakenav.rl.task import TaskSpec

SNAKE = SnakeSpec()
L = SNAKE.length


def _run(task, ground=None, seeds=(0, 1, 2), periods=3, actions=(-1.0, 0.0)):
    core = NavigationCore(len(seeds), task, SNAKE, ground=ground)
    core.seed(seeds)
    core.reset()
    lat, xs = [], []
    for _ in range(periods):
        core.step(np.tile(actions, (len(seeds), 1)))
        lat.append(core.last_output.contact_lateral.copy())
        xs.append(core.state.x.copy())
    return core, np.array(lat), np.array(xs)


def test_the_two_sensings_agree_on_a_horizontal_plane():
    _, a, xa = _run(TaskSpec(), actions=(0.4, 0.3))
    _, b, xb = _run(TaskSpec(lateral_sensing="friction"), actions=(0.4, 0.3))
    assert np.array_equal(xa, xb) and np.array_equal(a, b) and np.abs(a).max() > 0


def _slope(theta: float) -> Ground:
    """A plane rising along +y at ``theta``: across the body of a snake heading along +x."""
    n, dx = 81, 4 * L / 80
    x = -2 * L + dx * np.arange(n)
    gx, gy = np.meshgrid(x, x)
    mesh = heightfield_to_mesh(math.tan(theta) * gy, x[0], x[0], dx, source="slope")
    scale = dict(length=SNAKE.length, period=SNAKE.period, gravity=SNAKE.gravity)
    return Ground(friction=FrictionMap.uniform("anisotropic", **scale), mesh=index_terrain(mesh, snake=SNAKE))


def _reaction_share(degrees: float) -> np.ndarray:
    """(whole - friction) lateral force summed over the body, per period after the first and per
    snake, over -M g sin(theta) cos(theta): the reaction's part across a body lying on the slope."""
    theta = math.radians(degrees)
    ground = _slope(theta)
    task = TaskSpec(tail=(-0.5 * L, 0.0), target_half_width=2.0)
    core, total, x_total = _run(task, ground)
    friction_ground = Ground(friction=ground.friction, mesh=ground.mesh, lateral_sensing="friction")
    _, friction, x_friction = _run(task, friction_ground)
    assert np.array_equal(x_total, x_friction)  # what is sensed does not change the motion
    weight = float(core.model.mass.sum()) * SNAKE.gravity
    return (total - friction).sum(axis=1)[1:] / (-weight * math.sin(theta) * math.cos(theta))


def test_on_a_slope_the_whole_force_carries_the_reaction_and_the_friction_does_not():
    """The whole force less its friction part is the normal reaction's horizontal part across the
    body, -N sin(theta) cos(phi) per element (phi: the element's angle to the contour line), which
    sums to about -M g sin(theta) cos(theta) <cos(phi)> with the body on the ground (no lift): a
    share below 1 of the straight body's, the same on both slopes."""
    gentle, steep = _reaction_share(8.0), _reaction_share(15.0)
    for share in (gentle, steep):
        assert np.all((share > 0.6) & (share < 1.05)), share
    np.testing.assert_allclose(gentle, steep, rtol=0.15)


def test_a_bad_lateral_sensing_is_refused():
    with pytest.raises(ValueError, match="lateral_sensing must be"):
        Ground(lateral_sensing="normal")
    with pytest.raises(ValueError, match="lateral_sensing must be"):
        TaskSpec(lateral_sensing="normal")
