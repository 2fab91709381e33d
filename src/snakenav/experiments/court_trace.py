"""``snakenav court-trace``: one snake on a court with what it senses (the paper's Figure 3a-b).

    snakenav court-trace --out runs/fig3b                        # switch, court I, target (-5 L, -1.25 L), 80 s
    snakenav court-trace --policy anisotropic --court court-III --target 3 1 --out runs/trace
    snakenav court-trace --policy head-raising --terrain asphalt.obj --target -2.4 -2.4 --time 60 --out runs/fig4c
    snakenav court-trace --policy combined --terrain gravel-sand.obj --tail 0.8 -3 --target -3.15 0.95 \
        --time 100 --out runs/fig5d

The snake starts as in training (tail at ``--tail``, default the origin, heading +x) and is
driven by ``--policy`` (default ``switch``, the paper's policy switch) until it reaches the
target or the time is up.  The run folder holds ``trace.npz`` (per filter step: the noise-free
mid-body lateral force F_l, the noisy measurement the filter receives F_l + sigma_w xi /
sqrt(dt) (the same numbers as inside the engine), the group estimate h_hat_1; per period: H1,
H2, the active policy, the actions; per sample: the centre-of-mass and the material under it),
``trace.json`` (outcome, switching times) and ``trace.png``: the court with the track coloured
by the active policy, and the sensing over time against H_s (Figure 3b).

On a mesh (``--terrain FILE``, read as ``snakenav simulate --terrain`` reads it) the map is the
terrain's elevation in units of R, and with the adaptation controllers (``head-raising``,
``combined``, Figures 4-5) the trace also holds the head-raising input and the lift gain per
period, the figure the thresholds H_r and H_i and the band that acted (Figures 4c and 5d).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..config import output_options
from ..control import PolicySwitch
from ..ground.courts import material_grid
from ..ground.loading import MeshLoad
from ..ground.rasters import classes_at
from ..plots import plot_court_trace
from ..rl.evaluation import sensed_of
from ..rl.navigation import NavigationCore
from ..rl.policies import PolicyError, check_clip_distance, load_controller, policy_snake, policy_task
from ..rl.task import terrain_options
from ..rl.worlds import preflight
from ..run_folders import (
    InputError,
    atomic_write_text,
    check_budget,
    create_run_folder,
    finish_run,
    out_path,
    write_config,
    write_npz,
)
from ..sensing import gaussian
from ..validation import opt

CourtTraceOutput = output_options("CourtTraceOutput", "run folder (default: runs/court-trace-<date>)",
    overwrite="replace an existing run folder")


@dataclass(frozen=True)
class CourtTraceConfig(CourtTraceOutput):
    """One snake on a court, with its sensing trace."""

    policy: str = field(default="switch", metadata=opt(
        "'switch' (the paper's policy switch), 'head-raising' or 'combined' (the adaptations of Figures 4-5), "
        "a shipped policy name, a policy .zip or run folder", metavar="NAME"))
    court: str | None = field(default=None, metadata=opt(
        "friction court or preset (default: court-I; on a --terrain the faces' own materials, and this names the "
        "friction of faces without one: a court given here is painted over the terrain by position)",
        metavar="COURT"))
    half_width: float = field(default=5.0, metadata=opt("court half-width [L]", metavar="H"))
    target: tuple[float, ...] = field(default=(-4.0, -1.0), metadata=opt(
        "target X Y [m] (default: the paper's (-5 L, -1.25 L) for L = 0.8 m)", metavar="M"))
    tail: tuple[float, ...] = field(default=(0.0, 0.0), metadata=opt("start position of the tail X Y [m]",
                                                                      metavar="M"))
    heading: float = field(default=0.0, metadata=opt("start heading [rad] from +x", metavar="RAD"))
    time: float = field(default=80.0, metadata=opt("time limit [s] (whole periods)", metavar="S"))
    seed: int = field(default=0, metadata=opt("episode seed (sensor noise, sampled actions)", metavar="S"))
    clip_distance: bool = field(default=False, metadata=opt(
        "trained policies observe a target farther than any at the start of their training episodes at that "
        "distance, in its own direction (as `snakenav reach --clip-distance`; docs/learning.md)"))
    dwell: int | None = field(default=None, metadata=opt(
        "--policy switch, combined: periods a policy the switch chose acts before H1 may switch again "
        "(as `snakenav reach --dwell`; default 0)", metavar="K"))
    terrain: str | None = field(default=None, metadata=opt(
        "mesh terrain to run on (OBJ/PLY/STL, read with --up-axis --scale --translate --crop as `snakenav simulate "
        "--terrain` reads it; the court then only names the friction of faces without a material)", metavar="FILE"))
    load: MeshLoad = field(default_factory=MeshLoad)

    def __post_init__(self) -> None:
        for name in ("target", "tail"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or len(v) != 2 or not all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v):
                raise ValueError(f"{name} needs 2 finite values X Y [m], got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        check_clip_distance(self.policy, self.clip_distance)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _noise(seeds: int, counter0: int, n: int) -> np.ndarray:
    """The engine's measurement noise xi of the lateral group for one snake: n values from counter0."""
    return np.array([gaussian(np.int64(seeds), np.int64(0), np.int64(counter0 + k)) for k in range(n)])


def court_trace(config: CourtTraceConfig) -> Path:

    try:
        ctrl = load_controller(config.policy, seed=config.seed, clip_distance=config.clip_distance, dwell=config.dwell)
        base = policy_task(ctrl.meta)
        terrain = {}
        if config.terrain is not None:
            terrain = terrain_options(config.terrain, config.load)
        court = config.court or ("anisotropic" if config.terrain is not None else "court-I")
        task = replace(base, friction=court, remap=base.remap_regime, target_half_width=config.half_width,
                       tail=config.tail, heading=config.heading, time_limit=float(config.time), **terrain)
        snake = policy_snake(ctrl.meta)
        preflight(task, snake, command="court-trace")
        check_budget(f"court-trace of {task.time_limit:g} s", memory_bytes=4.0e4 * task.time_limit / snake.period,
                     element_steps=task.time_limit / snake.dt * snake.n_elem, cores=1)
        core = NavigationCore(1, task, snake, lanes=1)
        target = np.asarray(config.target, dtype=np.float64).reshape(2, 1)
        core.seed([config.seed])
        obs = core.reset(targets=target)
    except (PolicyError, ValueError) as exc:
        raise InputError(str(exc)) from None
    out = out_path(config.out, "runs/court-trace-%Y%m%d-%H%M%S")
    folder = create_run_folder(out, overwrite=config.overwrite, command="court-trace")
    write_config(folder, "court-trace", {**config.to_dict(), "task": task.to_dict()})
    labels = tuple(getattr(ctrl, "labels", ("policy",)))
    ctrl.start(1)
    sens = core.sensing
    hdt = sens.update_dt
    F, noisy, hhat, H, active, acts, com = [], [], [], [], [], [], [core.com[:, 0].copy()]
    head_raise, lift_gain, head_z = [], [], []
    success = failed = False
    for _ in range(core.max_steps):
        c0 = int(core.state.sensors.count[0])
        seed = int(core.state.sensors.seed[0])
        dec = ctrl.decide(sensed_of(core, obs))
        obs, _, term, trunc, infos = core.step(dec.actions, regime=dec.regime, head_raise=dec.head_raise,
                                               lift_gain=dec.lift_gain)
        head_raise.append(float(dec.head_raise_or_default()[0]))
        lift_gain.append(float(dec.lift_gain_or_default()[0]))
        head_z.append(float(core.state.x[2, -1, 0]))
        o = core.last_output
        f = o.sensed_forces[:, 0, 0]
        F.append(f)
        noisy.append(f + sens.sigma_w / math.sqrt(hdt) * _noise(seed, c0, f.size))
        hhat.append(o.hhat[:, 0, 0])
        H.append(core.H[:, 0].copy())
        active.append(int(np.asarray(dec.active)[0]))
        acts.append(np.asarray(dec.actions)[0])
        com.append(core.last_com_track[:, :, 0])
        success, failed = bool(infos[0]["success"]), bool(infos[0]["failed"])
        if term[0] or trunc[0]:
            break
    F, noisy, hhat = np.concatenate(F), np.concatenate(noisy), np.concatenate(hhat)
    H, active, acts = np.stack(H), np.asarray(active), np.stack(acts)
    com = np.concatenate([com[0][None]] + com[1:])  # (samples + 1, 2)
    mesh = core.model.ground.mesh
    if mesh is None:
        fmap = core.friction_map
        names = np.array([m.name for m in fmap.materials])
        ground = names[material_grid(fmap, com[:, 0], com[:, 1])]
    else:
        cls = classes_at(mesh, com[:, 0], com[:, 1])
        names = np.array(list(mesh.class_names) + ["none"])
        ground = names[np.where(cls >= 0, cls, len(names) - 1)]
    t_filter = hdt * np.arange(1, F.size + 1)
    t_period = core.T * np.arange(1, H.shape[0] + 1)
    t_sample = core.T / core.snake.samples_per_period * np.arange(com.shape[0])
    write_npz(folder, "trace.npz", t_filter=t_filter, force_lateral=F, measurement_lateral=noisy,
              hhat_lateral=hhat, t_period=t_period, H=H, active=active, actions=acts, t_sample=t_sample,
              com=com, ground=ground.astype("U16"), target=target[:, 0],
              head_raise=np.asarray(head_raise), lift_gain=np.asarray(lift_gain), head_z=np.asarray(head_z))
    # the switch's own H_s (it may differ from the calibration's); head raising's threshold is H_r, not H_s
    threshold = ctrl.threshold if isinstance(ctrl, PolicySwitch) else core.calibration.H_s
    # the decision of period k is taken at its start, k T
    switches = [float(k * core.T) for k in range(1, active.size) if active[k] != active[k - 1]]
    summary = {"success": success, "failed": failed, "time_s": float(t_period[-1]),
               "final_distance_L": float(core.dist[0] / core.L), "threshold_H_s_N": float(threshold),
               "switch_times_s": switches, "labels": list(labels),
               "fraction_isotropic_policy": float((active == 1).mean()) if len(labels) > 1 else None,
               "fraction_head_raising": float(np.mean(np.asarray(head_raise) > 0)),
               "fraction_lift_amplified": float(np.mean(np.asarray(lift_gain) > 1)),
               "thresholds_N": {"H_s": core.calibration.H_s, "H_r": core.calibration.H_r, "H_i": core.calibration.H_i},
               "terrain": config.terrain, "left_terrain": bool(infos[0].get("left_terrain", False))}
    atomic_write_text(folder / "trace.json", json.dumps(summary, indent=2) + "\n")
    where = Path(config.terrain).name if config.terrain else court
    plot_court_trace(folder / "trace.png", task, core.L, np.load(folder / "trace.npz"), labels, threshold,
                     title=f"{config.policy} on {where}: " + ("reached" if success else "missed") +
                     f" in {t_period[-1]:g} s", mesh=mesh, thresholds=summary["thresholds_N"],
                     friction=core.friction_map)
    finish_run(folder, "court-trace", failed=(f"the snake was flagged by the engine's guards "
                                              f"({infos[0].get('fail_reason') or 'flagged'})" if failed else None))
    return folder


__all__ = ["CourtTraceConfig", "court_trace"]
