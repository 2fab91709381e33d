"""snakenav: batched Cosserat-rod soft snakes that sense the ground and learn to navigate terrain.

The public API (imported lazily, so that ``import snakenav`` stays fast and the learning stack
is only loaded when it is used)::

    import snakenav as sn
    spec = sn.SnakeSpec()                                   # the corn snake, numerics included
    model = sn.build_model(spec, sn.Ground(friction=sn.FrictionMap.uniform("anisotropic")))
    state = sn.init_state(model, batch=8)
    state, out = sn.advance(model, state, sn.Control.constant(8, lift=0.5, phase=0.3))

Specs: :class:`SnakeSpec`, :class:`FPFSpec`, :class:`FrictionMap`, :func:`court`; engine:
:class:`Ground`, :func:`build_model`, :func:`init_state`, :class:`Control`, :func:`advance`;
terrain: :func:`load_mesh`, :func:`build_grid`; sensing: :func:`run_fpf`,
:func:`load_calibration`; navigation: :class:`TaskSpec`, :class:`NavigationCore`,
:func:`load_controller`, :func:`load_switch`, :func:`evaluate` (a controller over targets, in memory:
a :class:`ReachResult`), :func:`run_reach` (:class:`ReachConfig`; ``ReachResult.load`` reads its folder back),
:func:`run_train` (:class:`TrainConfig`); runs: :func:`run_simulate` (:class:`SimulateConfig`);
terrains: :func:`heightfield_to_mesh`, :func:`index_terrain` (as ``--terrain`` indexes a mesh),
:func:`save_obj`; a batch on its backend: :func:`engine_batch`; policies as
data: :func:`load_policy`, :func:`write_policy`.  The command
line is ``snakenav`` (or ``python -m snakenav``); docs/ describes every part.
"""

from __future__ import annotations

import importlib
from typing import Any

from . import jit as _jit  # noqa: F401 -- first: its cache locator must see every compiled function
from .run_folders import package_version

__all__ = ["SnakeSpec", "FrictionMap", "FrictionClass", "Region", "FPFSpec", "court", "Ground", "RodModel",
           "RodState", "Control", "StepOutput", "build_model", "init_state", "advance", "load_mesh",
           "mesh_from_arrays", "build_grid", "run_fpf", "load_calibration", "Calibration", "TaskSpec",
           "NavigationCore", "load_controller", "load_switch", "evaluate", "run_reach", "run_train", "resume_train",
           "load_policy", "write_policy", "InputError", "ReachConfig", "ReachResult", "TrainConfig", "SimulateConfig", "run_simulate",
           "index_terrain", "heightfield_to_mesh", "save_obj", "engine_batch", "__version__"]

_WHERE = {
    "SnakeSpec": "config", "FrictionMap": "config", "FrictionClass": "config", "Region": "config",
    "FPFSpec": "sensing", "run_fpf": "sensing", "court": "ground.courts",
    "Ground": "rod.model", "RodModel": "rod.model", "RodState": "rod.state", "Control": "rod.interval",
    "StepOutput": "rod.interval", "build_model": "rod.model", "init_state": "rod.state", "advance": "rod.interval",
    "load_mesh": "ground.mesh", "mesh_from_arrays": "ground.mesh", "build_grid": "ground.grid",
    "load_calibration": "calibration", "Calibration": "calibration",
    "TaskSpec": "rl.task", "NavigationCore": "rl.navigation", "load_controller": "rl.policies",
    "load_switch": "rl.policies", "evaluate": "rl.evaluation", "run_reach": "rl.reach", "run_train": "rl.train", "resume_train": "rl.train",
    "load_policy": "rl.policy_format", "write_policy": "rl.policy_format", "InputError": "run_folders",
    "ReachConfig": "rl.reach", "ReachResult": "rl.evaluation", "TrainConfig": "rl.train", "SimulateConfig": "experiments.simulate",
    "run_simulate": "experiments.simulate", "index_terrain": "ground.loading", "heightfield_to_mesh": "ground.generators",
    "save_obj": "ground.mesh", "engine_batch": "rod.batch",
}


def __getattr__(name: str) -> Any:
    if name == "__version__":
        return package_version()
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'snakenav' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{where}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
