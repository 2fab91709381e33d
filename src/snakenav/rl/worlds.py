"""What a :class:`~snakenav.rl.task.TaskSpec` names, resolved: the friction map for a snake, the
terrain mesh loaded and indexed (cached per process), and the checks that need them.

A TaskSpec is plain data; everything here reads files or builds grounds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..calibration import StaleCalibration, load_calibration
from ..config import FRICTION_PRESETS, FrictionMap, SnakeSpec, friction_scale
from ..ground.contact import Ground
from ..ground.courts import court
from ..ground.loading import make_ground
from ..sensing import FPFSpec
from .task import EDGE_MARGIN, TaskSpec

_TERRAINS: dict = {}


def friction_map_of(task: TaskSpec, snake: SnakeSpec | None = None) -> FrictionMap:
    """The task's ground for ``snake`` (default: the default snake): court sizes in its L, friction
    from its Froude number (snakenav.config.friction_scale), as in ``snakenav simulate``."""
    scale = friction_scale(snake)
    if task.friction in FRICTION_PRESETS:
        return FrictionMap.uniform(task.friction, **scale)
    return court(task.friction, **scale)


def task_ground(task: TaskSpec, snake: SnakeSpec | None = None) -> Ground:
    """The task's :class:`~snakenav.ground.contact.Ground` for ``snake``: the friction map's plane,
    or the terrain mesh (loaded and indexed once per process for the same file, options and snake)."""
    snake = snake or SnakeSpec()
    if task.terrain is None:
        return Ground(friction=friction_map_of(task, snake), lateral_sensing=task.lateral_sensing)
    return _terrain_ground(task, snake)


def _terrain_ground(task: TaskSpec, snake: SnakeSpec) -> Ground:
    path = Path(task.terrain).expanduser()
    try:
        st = path.resolve().stat()
        stamp = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = (str(path), None, None)  # make_ground names the problem
    key = (stamp, task.mesh_load(), task.friction, snake.radius, snake.length, snake.period, snake.gravity,
           task.lateral_sensing)
    ground = _TERRAINS.get(key)
    if ground is None:
        court = task.friction if task.friction not in FRICTION_PRESETS else None
        preset = task.friction if court is None else "anisotropic"
        ground = make_ground(preset, court, str(path), task.mesh_load(), snake, lateral_sensing=task.lateral_sensing)
        _TERRAINS.clear()  # one terrain at a time: meshes are large
        _TERRAINS[key] = ground
    return ground


def check_terrain(task: TaskSpec, snake: SnakeSpec) -> None:
    """Load the terrain (an InputError names a missing or unusable file) and refuse a target
    square off its indexed region or a start pose with no surface under it."""
    ground = task_ground(task, snake)
    x0, x1, y0, y1 = ground.mesh.region
    tx0, tx1, ty0, ty1 = task.target_square(snake.length)
    if tx0 < x0 or tx1 > x1 or ty0 < y0 or ty1 > y1:
        raise ValueError(f"target square {tx0:g} {tx1:g} {ty0:g} {ty1:g} m is off the terrain, whose indexed "
                         f"region is x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m; shrink --targets or --half-width")
    tail = np.asarray(task.tail)
    head = tail + snake.length * np.array([math.cos(task.heading), math.sin(task.heading)])
    ground.surface_height(np.array([tail[0], head[0]]), np.array([tail[1], head[1]]))  # names a point off it
    mid = 0.5 * (tail + head)
    m = EDGE_MARGIN * snake.length
    if not (x0 + m <= mid[0] <= x1 - m and y0 + m <= mid[1] <= y1 - m):
        raise ValueError(f"start pose (tail {tail[0]:g} {tail[1]:g} m, heading {task.heading:g} rad) puts the "
                         f"snake's middle within {EDGE_MARGIN:g} L of the terrain's edge (indexed region x "
                         f"{x0:g}..{x1:g}, y {y0:g}..{y1:g} m), where an episode ends as having left the terrain")


def preflight(task: TaskSpec, snake: SnakeSpec, sensing: FPFSpec | None = None, command: str = "reach") -> None:
    """Refuse (ValueError naming the value) what a NavigationCore of ``task`` and ``snake``
    cannot run (time limit, start pose, target square, terrain, calibration), before any file is written."""
    task.max_steps(snake.period)
    task.check_pose(snake.length)
    if task.terrain is not None:
        check_terrain(task, snake)
    try:
        load_calibration(snake=snake, sensing=sensing or FPFSpec())
    except StaleCalibration as exc:
        raise ValueError(
            f"`snakenav {command}` uses the shipped calibration, made for the default {exc.spec}, and the "
            f"given options differ from it ({exc.differs}); leave those options at their defaults, or make a "
            f"calibration for them with `snakenav sweep` and pass it from Python "
            f"(NavigationCore(..., calibration=load_calibration(PATH)))") from None


__all__ = ["friction_map_of", "task_ground", "check_terrain", "preflight"]
