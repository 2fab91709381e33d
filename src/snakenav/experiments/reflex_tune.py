"""``snakenav tune-reflex``: a systematic search of the head-raising reflex (its design and its
trigger) on rough asphalt, with Optuna's TPE sampler (docs/adaptations.md, "The design search").

    snakenav tune-reflex --out runs/tune-reflex --trials 200 --jobs 2

The paper leaves the head-raising muscle, the attenuation alpha(s) and the trigger to its
supplement, so the design is ours to find.  Each trial is one design:

* the raising physics (:class:`snakenav.config.HeadRaiseSpec`): the raised length, the couple's
  gain and its profile along the segment, the pitch limit, the lateral and the vertical wave's
  factor at the head and at the segment's end (a taper), the taper behind the segment;
* the trigger (:mod:`snakenav.control`): the paper's H1 < H_r (H1 read from the whole contact
  force or from friction alone), the head's contact lost (the anterior segment's support), or a
  turning deficit (the commanded heading rate, measured on the plane for the policy's action,
  against the measured one); each with its threshold, hysteresis and minimum on-time.

The objective of a design, wrapped around ``--policy`` (default ``anisotropic-ppo``, the policy
that fails on asphalt as the paper's does; the SAC policy has no failure left there to rescue,
docs/adaptations.md): the share reached of a fixed grid of targets behind the start (x in
[-3 L, -0.75 L], |y| <= 3 L, the paper's hard targets) on the training asphalt seeds (default
100 and 101, the generator's defaults; the evaluation seed 1 is never searched), plus a quarter
of the share that came within 1 L without arriving (so that designs that reach nothing are still
ranked), less twice the share of flagged snakes, less any loss of reached share on the plane
(a grid over the whole square, against the plain policy measured once per study).

The study lives in ``study.db`` (SQLite) inside the run folder: a killed search resumes where
it stopped (the trials it was running are run again first), and ``--jobs N`` spreads trials
over N processes (one engine thread each) sharing it; ``--ray`` runs those workers as Ray tasks
(a cluster on one machine or sharing the run folder's file system).  Each finished trial writes
``report.json`` and ``search.png`` again: the best designs, the parameters' fANOVA importances
and the search's history.
"""

from __future__ import annotations

import inspect
import json
import math
import multiprocessing as mp
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np

from ..cluster import RaySpec, cluster_session
from ..config import HeadRaiseSpec, RunOptions
from ..control import SPEC_PARAMS, TRIGGER_PARAMS, TRIGGERS, HeadRaising, ReflexDesign
from ..extras import require
from ..ground.generators import asphalt
from ..ground.terrain_cache import cache_path
from ..rl.evaluation import run_targets, target_grid
from ..rl.navigation import NavigationCore
from ..rl.policies import load_controller, policy_snake, policy_task
from ..rl.worlds import task_ground
from ..run_folders import atomic_write_text, check_budget, finish_run, open_resumable, run_started, save_figure
from ..validation import check_choice, check_int, check_range, opt
from .terrain import generator_params

STUDY_NAME = "reflex"
STUDY_FILE = "study.db"
TURN_TABLE_FILE = "turn_table.json"
BASELINE_FILE = "baseline.json"
REPORT_FILE = "report.json"
FIGURE_FILE = "search.png"
CLOSE_WEIGHT = 0.25   # objective: weight of the share within 1 L that did not arrive
FLAG_WEIGHT = 2.0     # objective: penalty per flagged share
TURN_A0 = (-1.0, 0.0, 1.0)            # the turn table's lift actions
TURN_A1 = tuple(np.linspace(-1.0, 1.0, 9))  # and phase actions
TURN_PERIODS = 20     # periods per fixed-action run; the rate is averaged from period TURN_FROM on
TURN_FROM = 6


@dataclass(frozen=True)
class TuneReflexConfig(RunOptions):
    """The design search of the head-raising reflex (docs/adaptations.md)."""

    trials: int = field(default=200, metadata=opt("finished trials the study should hold (a rerun with more "
                                                  "goes on; with as many, it only writes the report)"))
    jobs: int = field(default=1, metadata=opt("trials run at a time, each in its own process (one engine thread)"))
    policy: str = field(default="anisotropic-ppo", metadata=opt(
        "the policy the reflex wraps (a shipped name, a policy .zip or a training run folder)"))
    seeds: tuple[int, ...] = field(default=(100, 101), metadata=opt(
        "training asphalt seeds the objective is measured on (the generator's defaults; never the "
        "evaluation seed 1)", metavar="SEED"))
    terrain_size: float | None = field(default=None, metadata=opt(
        "side of the generated asphalt [m] (default: the generator's, 10 L)", metavar="M"))
    terrain_resolution: float | None = field(default=None, metadata=opt(
        "grid spacing of the generated asphalt [m] (default: the generator's, R)", metavar="M"))
    terrain_param: tuple[str, ...] = field(default=(), metadata=opt(
        "asphalt generator parameters NAME=VALUE, as `snakenav terrain generate --param` (default: none, the "
        "generator's defaults)", metavar="NAME=VALUE"))
    grid: int = field(default=4, metadata=opt("targets per side of the grid behind the start, per seed"))
    time: float = field(default=60.0, metadata=opt("time limit per target on the asphalt [s]"))
    plane_grid: int = field(default=3, metadata=opt("targets per side of the plane check (over +-3 L)"))
    plane_time: float = field(default=40.0, metadata=opt("time limit per target of the plane check [s]"))
    triggers: tuple[str, ...] = field(default=TRIGGERS, metadata=opt(
        "the triggers the search chooses among", choices=TRIGGERS, metavar="TRIGGER"))
    sampler_seed: int = field(default=0, metadata=opt("seed of the TPE sampler (worker k uses seed + k)"))
    startup_trials: int = field(default=20, metadata=opt("random trials before TPE models the objective"))
    ray: RaySpec = field(default_factory=RaySpec)  # --ray: the workers as Ray tasks (the run folder on a shared file system)

    def __post_init__(self) -> None:
        check_int("trials", self.trials, lo=1)
        check_int("jobs", self.jobs, lo=1)
        check_int("grid", self.grid, lo=1)
        check_int("plane_grid", self.plane_grid, lo=1)
        check_int("startup_trials", self.startup_trials, lo=0)
        check_int("sampler_seed", self.sampler_seed, lo=0)
        check_range("time", self.time, lo=0.0, lo_open=True)
        check_range("plane_time", self.plane_time, lo=0.0, lo_open=True)
        if not self.seeds:
            raise ValueError("seeds: give at least one training asphalt seed")
        for s in self.seeds:
            check_int("seeds", s, lo=0)
        if EVALUATION_SEED in self.seeds:
            raise ValueError(f"seeds: asphalt seed {EVALUATION_SEED} is the held-out evaluation seed (Figure 4's "
                             f"terrain); the search may not use it")
        self.asphalt_params()  # names the first bad --terrain-param
        for name in ("terrain_size", "terrain_resolution"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), lo=0.0, lo_open=True)
        if not self.triggers:
            raise ValueError("triggers: give at least one")
        for t in self.triggers:
            check_choice("triggers", t, TRIGGERS)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def asphalt_params(self) -> dict[str, Any]:
        """The asphalt generator's keyword arguments (its defaults for those not given)."""
        params = generator_params("asphalt", self.terrain_param)
        if self.terrain_size is not None:
            params["size"] = float(self.terrain_size)
        if self.terrain_resolution is not None:
            params["resolution"] = float(self.terrain_resolution)
        return params

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TuneReflexConfig":
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        d["ray"] = RaySpec(**d.get("ray", {}))
        return cls(**d)


EVALUATION_SEED = 1  # the asphalt of Figure 4 (snakenav reproduce) and of the must-show: never searched


# -- the design space ----------------------------------------------------------------------------

def suggest_design(trial, triggers: tuple[str, ...]) -> dict[str, Any]:
    """One design's parameters from an Optuna trial (the search space, docs/adaptations.md);
    :meth:`snakenav.control.ReflexDesign.from_params` makes the design of them."""
    p: dict[str, Any] = {
        "segment": trial.suggest_float("segment", 0.05, 0.4),
        "gain": trial.suggest_float("gain", 0.0, 8.0),
        "couple_shape": trial.suggest_float("couple_shape", 0.0, 3.0),
        "max_pitch": trial.suggest_float("max_pitch", 10.0, 60.0),
        "lateral_min": trial.suggest_float("lateral_min", 0.0, 1.0),
        "lateral_end": trial.suggest_float("lateral_end", 0.0, 1.0),
        "vertical_min": trial.suggest_float("vertical_min", 0.0, 1.0),
        "vertical_end": trial.suggest_float("vertical_end", 0.0, 1.0),
        "recovery": trial.suggest_float("recovery", 0.25, 1.5),
        "trigger": trial.suggest_categorical("trigger", list(triggers)),
        "min_on": trial.suggest_int("min_on", 1, 6),
    }
    threshold, hysteresis = TRIGGER_PARAMS[p["trigger"]]
    lo, hi = {"h1": (0.2, 0.6), "head-contact": (0.1, 1.0), "turn-deficit": (0.02, 0.4)}[p["trigger"]]
    p[threshold] = trial.suggest_float(threshold, lo, hi)
    if hysteresis is not None:  # the head-contact trigger is a pulse: it ends after min_on periods
        p[hysteresis] = trial.suggest_float(hysteresis, 0.0, 0.1)
    if p["trigger"] == "h1":
        p["lateral_sensing"] = trial.suggest_categorical("lateral_sensing", ["total", "friction"])
    return p


def paper_params(H_r: float) -> dict[str, Any]:
    """The design shipped before the search as the search's parameters: the HeadRaiseSpec
    defaults (their wave factors constant over the segment) and the paper's H1 < H_r."""
    spec = HeadRaiseSpec()
    p = {k: getattr(spec, k) for k in SPEC_PARAMS}
    p["lateral_end"], p["vertical_end"] = spec.lateral_min, spec.vertical_min
    threshold, hysteresis = TRIGGER_PARAMS["h1"]
    return {**p, "trigger": "h1", "min_on": 1, threshold: float(H_r), hysteresis: 0.0, "lateral_sensing": "total"}


# -- measuring a design --------------------------------------------------------------------------

def turn_table(policy: str = "anisotropic-ppo", a0=TURN_A0, a1=TURN_A1, periods: int = TURN_PERIODS,
               start: int = TURN_FROM) -> dict[str, Any]:
    """The heading rate [rad per period, + left] of fixed actions (a0, a1) on the plane, through
    ``policy``'s task (its remap of the phase action): one snake per pair, head down, the mean
    per-period heading change from period ``start`` on.  The turn-deficit trigger's commanded rate."""
    ctrl = load_controller(policy)
    snake = policy_snake(ctrl.meta)
    far = 100.0  # [m]: a target no snake comes near in the run, straight ahead of the start
    task = replace(policy_task(ctrl.meta), time_limit=float(periods) * snake.period, terrain=None,
                   tail=(0.0, 0.0), heading=0.0, target_half_width=2.0 * far / snake.length,
                   distance_max=2.0 * far / snake.length)  # fixed actions: the observation is unused
    A0, A1 = np.meshgrid(np.asarray(a0, float), np.asarray(a1, float), indexing="ij")
    acts = np.stack([A0.ravel(), A1.ravel()], axis=1)
    n = acts.shape[0]
    core = NavigationCore(n, task, snake)
    core.seed(np.arange(n))
    core.reset(targets=np.tile(np.array([[far], [0.0]]), (1, n)))
    headings = [core._heading.copy()]
    for _ in range(periods):
        core.step(acts)
        headings.append(core._heading.copy())
    h = np.unwrap(np.array(headings), axis=0)
    rates = np.diff(h, axis=0)[start - 1:].mean(axis=0)
    return {"policy": policy, "a0": [float(v) for v in a0], "a1": [float(v) for v in a1],
            "rates": rates.reshape(A0.shape).round(6).tolist(), "periods": periods, "from_period": start}


def back_targets(n: int, L: float) -> np.ndarray:
    """The n x n grid behind the start: x in [-3 L, -0.75 L], |y| <= 3 L (2, n^2) [m]."""
    return target_grid(n, square=(-3.0 * L, -0.75 * L, -3.0 * L, 3.0 * L))


class Evaluator:
    """Measures designs around one policy (the meshes and the policy loaded once per process)."""

    def __init__(self, config: TuneReflexConfig, table: dict[str, Any] | None):
        self.config = config
        self.table = table
        self.ctrl = load_controller(config.policy)
        self.snake = policy_snake(self.ctrl.meta)
        self.base = replace(policy_task(self.ctrl.meta), tail=(0.0, 0.0), heading=0.0, target_half_width=3.0)
        self.grounds: dict[tuple[int, str], Any] = {}
        self._H_r: float | None = None

    @property
    def H_r(self) -> float:
        """The policy's calibrated H_r [N] (where an h1 design without a threshold of its own fires)."""
        if self._H_r is None:
            self._H_r = _policy_H_r(self.config.policy)
        return self._H_r

    def _ground(self, seed: int, sensing: str):
        key = (seed, sensing)
        if key not in self.grounds:
            path = cache_path("asphalt", seed, self.config.asphalt_params() or None)
            task = replace(self.base, terrain=str(path), friction="anisotropic",
                           lateral_sensing=sensing, time_limit=self.config.time)
            self.grounds[key] = task_ground(task, self.snake)
        return self.grounds[key]

    def controller(self, design: ReflexDesign | None):
        if design is None:
            return self.ctrl
        return HeadRaising(self.ctrl, None, trigger=design.make_trigger(self.H_r), head_raise_spec=design.spec)

    def run(self, design: ReflexDesign | None) -> dict[str, Any]:
        """Per seed and on the plane: reached, within 1 L, flagged, raised share (design None: the
        plain policy).  The design's raising physics reaches the engine with its controller."""
        cfg = self.config
        L = self.snake.length
        sensing = "total" if design is None else design.lateral_sensing
        task = replace(self.base, lateral_sensing=sensing, time_limit=cfg.time)
        targets = back_targets(cfg.grid, L)
        out: dict[str, Any] = {"asphalt": {}}
        for seed in cfg.seeds:
            r = run_targets(self.controller(design), task, targets, self.snake, ground=self._ground(seed, sensing))
            out["asphalt"][str(seed)] = _counts(r)
        plane = replace(self.base, lateral_sensing=sensing, time_limit=cfg.plane_time)
        targets = target_grid(cfg.plane_grid, square=(-3.0 * L, 3.0 * L, -3.0 * L, 3.0 * L))
        out["plane"] = _counts(run_targets(self.controller(design), plane, targets, self.snake))
        return out


def _counts(r: dict[str, np.ndarray]) -> dict[str, float]:
    n = int(r["success"].size)
    h = r["head_raise"]
    raised = float(np.nanmean(h)) if np.any(np.isfinite(h)) else 0.0
    return {"n": n, "reached": float(r["success"].mean()), "within_1L": float((r["min_distance"] < 1.0).mean()),
            "flagged": float(r["failed"].mean()), "raised": raised}


def objective_of(result: dict[str, Any], plane_plain: float) -> float:
    """The search's objective of one design's result (module docstring)."""
    a = list(result["asphalt"].values())
    reached = float(np.mean([x["reached"] for x in a]))
    close = float(np.mean([x["within_1L"] for x in a]))
    flagged = float(np.mean([x["flagged"] for x in a] + [result["plane"]["flagged"]]))
    loss = max(0.0, plane_plain - result["plane"]["reached"])
    return reached + CLOSE_WEIGHT * max(0.0, close - reached) - FLAG_WEIGHT * flagged - loss


# -- the study -----------------------------------------------------------------------------------

def _storage_url(folder: Path) -> str:
    return f"sqlite:///{(folder / STUDY_FILE).resolve()}"


def _sampler(config: TuneReflexConfig, worker: int):
    optuna = require("optuna")
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)  # multivariate, group
    return optuna.samplers.TPESampler(seed=config.sampler_seed + worker, n_startup_trials=config.startup_trials,
                                      multivariate=True, group=True, constant_liar=True)


def _load_study(folder: Path, config: TuneReflexConfig, worker: int = 0):
    optuna = require("optuna")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna.create_study(study_name=STUDY_NAME, storage=_storage_url(folder), direction="maximize",
                               sampler=_sampler(config, worker), load_if_exists=True)


def _finished(study) -> int:
    optuna = require("optuna")
    return sum(1 for t in study.get_trials(deepcopy=False)
               if t.state == optuna.trial.TrialState.COMPLETE
               or (t.state == optuna.trial.TrialState.FAIL and not t.user_attrs.get("interrupted")))


def _running(study) -> int:
    optuna = require("optuna")
    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)))


def recover_interrupted(study) -> list[int]:
    """Trials left running by a killed search: marked failed ("interrupted") and queued again
    with the same parameters.  Returns their numbers."""
    optuna = require("optuna")
    again = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study._storage.set_trial_user_attr(t._trial_id, "interrupted", True)
        study._storage.set_trial_state_values(t._trial_id, state=optuna.trial.TrialState.FAIL)
        if t.params:
            study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)
        again.append(t.number)
    return again


def _worker(folder: str, config_dict: dict[str, Any], worker: int, bar=None) -> int:
    """One worker (a process, or a Ray task): trials until the study holds ``trials`` finished
    ones; returns how many it ran."""
    config = TuneReflexConfig.from_dict(config_dict)
    folder_p = Path(folder)
    table = json.loads((folder_p / TURN_TABLE_FILE).read_text()) if (folder_p / TURN_TABLE_FILE).is_file() else None
    base = json.loads((folder_p / BASELINE_FILE).read_text())
    study = _load_study(folder_p, config, worker)
    ev = Evaluator(config, table)
    optuna = require("optuna")
    done = 0

    mine: list[int] = []  # the trials this worker ran

    def objective(trial) -> float:
        mine.append(trial.number)
        params = suggest_design(trial, config.triggers)
        try:
            design = ReflexDesign.from_params(params, turn_table=table)
        except ValueError as exc:
            raise optuna.TrialPruned(f"invalid design: {exc}") from None
        trial.set_user_attr("drawn", True)  # the whole design is drawn: a rerun after a kill repeats it
        t0 = time.perf_counter()
        result = ev.run(design)
        trial.set_user_attr("result", result)
        trial.set_user_attr("wall_s", round(time.perf_counter() - t0, 1))
        return objective_of(result, base["plane"]["reached"])

    # trials the other workers are running count as taken: the study ends with exactly ``trials``
    while _finished(study) + _running(study) < config.trials:
        study.optimize(objective, n_trials=1, catch=(FloatingPointError,))
        done += 1
        if config.progress and mine:  # a line per finished trial: the search's progress
            last = next(t for t in study.get_trials(deepcopy=False) if t.number == mine[-1])
            print(f"snakenav tune-reflex: worker {worker}: trial {last.number} {last.state.name.lower()}"
                  + (f", objective {100 * last.value:.1f} %" if last.value is not None else ""), flush=True)
        write_report(folder_p, study, base)
        if bar is not None:
            bar.update(1)
    return done


def _process_worker(folder: str, config_dict: dict[str, Any], worker: int) -> None:
    numba.set_num_threads(1)
    _worker(folder, config_dict, worker)


def tune_reflex(config: TuneReflexConfig) -> Path:
    """Run (or resume) the search in ``config.out``; returns the run folder."""
    require("optuna")  # the tune extra missing: one line naming it, before anything runs
    out = Path(config.out or "runs/tune-reflex")
    with cluster_session(config.ray, "tune-reflex") as cluster:  # before any file: an unreachable cluster writes nothing
        return _tune(config, out, cluster)


def _comparable(d: dict[str, Any]) -> dict[str, Any]:
    """What a resume must share with the run: all but how many trials and where they run."""
    return {k: v for k, v in d.items() if k not in ("trials", "jobs", "progress", "overwrite", "ray", "out")}


def check_size(config: TuneReflexConfig, snake) -> None:
    """Refuse (TooLarge) a search estimated past the machine's limits (``--allow-large`` lifts it)."""
    targets = back_targets(config.grid, snake.length)
    reach = float(np.abs(targets).max())
    size = config.asphalt_params().get("size", inspect.signature(asphalt).parameters["size"].default)
    if size < 2.0 * reach * (1.0 - 1e-9):
        raise ValueError(f"terrain_size {size:g} m is too small: the targets behind the start reach +-{reach:g} m, so the "
                         f"asphalt must be at least {2 * reach:g} m wide")
    per_snake = snake.n_elem / snake.dt
    trial = (len(config.seeds) * config.grid ** 2 * config.time + config.plane_grid ** 2 * config.plane_time) * per_snake
    table = len(TURN_A0) * len(TURN_A1) * TURN_PERIODS * snake.period * per_snake if "turn-deficit" in config.triggers else 0
    M = max(config.grid ** 2, config.plane_grid ** 2)
    steps = max(config.time, config.plane_time) / snake.period
    check_budget(f"tune-reflex of {config.trials} trials ({len(config.seeds)} x {config.grid ** 2} targets for "
                 f"{config.time:g} s, {config.plane_grid ** 2} on the plane)",
                 memory_bytes=config.jobs * (3.0 * M * (steps * 8.0 * 4 + 256.0) + 2.0e5 * M) + 2e9 * config.jobs,
                 element_steps=(config.trials + 1) * trial + table)


def _tune(config: TuneReflexConfig, out: Path, cluster) -> Path:
    ev = Evaluator(config, None)  # the policy loaded once here: its snake sizes the search, it runs the baseline
    check_size(config, ev.snake)
    folder, resumed = open_resumable(out, "tune-reflex", config.to_dict(), overwrite=config.overwrite,
                                     comparable=_comparable)
    run_started(folder)
    study = _load_study(folder, config)
    again = recover_interrupted(study) if resumed else []
    if again:
        print(f"snakenav tune-reflex: trials {', '.join(map(str, again))} were running when the search stopped; "
              f"they run again first")
    if "turn-deficit" in config.triggers and not (folder / TURN_TABLE_FILE).is_file():
        atomic_write_text(folder / TURN_TABLE_FILE, json.dumps(turn_table(config.policy), indent=1))
    if not (folder / BASELINE_FILE).is_file():
        base = ev.run(None)
        base["objective"] = objective_of(base, base["plane"]["reached"])
        base["H_r"] = ev.H_r
        atomic_write_text(folder / BASELINE_FILE, json.dumps(base, indent=1))
        if not study.get_trials(deepcopy=False):
            study.enqueue_trial(paper_params(ev.H_r), user_attrs={"design": "before the search"})
    base = json.loads((folder / BASELINE_FILE).read_text())
    todo = config.trials - _finished(study)
    if todo > 0:
        jobs = min(config.jobs, todo)
        args = [(str(folder), config.to_dict(), k) for k in range(jobs)]
        if cluster is not None:
            cluster.map(_worker, {"folder": str(folder), "config_dict": config.to_dict()},
                        [(k, {"worker": k}, float(todo) / jobs) for k in range(jobs)], lambda key, n: None,
                        what="tune-reflex worker")
        elif jobs == 1:
            _worker(*args[0])
        else:
            ctx = mp.get_context("spawn")
            procs = [ctx.Process(target=_process_worker, args=a) for a in args]
            for p in procs:
                p.start()
            for p in procs:
                p.join()
            bad = [p.exitcode for p in procs if p.exitcode != 0]
            if bad:
                raise RuntimeError(f"{len(bad)} of {jobs} tune-reflex workers failed (exit {bad}); rerun the same "
                                   f"command to go on from the finished trials")
    study = _load_study(folder, config)
    write_report(folder, study, base)
    finish_run(folder, "tune-reflex")
    return folder


def _policy_H_r(policy: str) -> float:
    from ..rl.policies import load_head_raising  # noqa: PLC0415 - the calibrated H_r of the policy
    return float(load_head_raising(policy).threshold)


# -- the report ----------------------------------------------------------------------------------

def trial_rows(study) -> list[dict[str, Any]]:
    optuna = require("optuna")
    rows = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        res = t.user_attrs.get("result", {})
        a = list(res.get("asphalt", {}).values())
        rows.append({"number": t.number, "objective": float(t.value), "params": dict(t.params),
                     "asphalt_reached": float(np.mean([x["reached"] for x in a])) if a else math.nan,
                     "asphalt_within_1L": float(np.mean([x["within_1L"] for x in a])) if a else math.nan,
                     "asphalt_raised": float(np.mean([x["raised"] for x in a])) if a else math.nan,
                     "plane_reached": res.get("plane", {}).get("reached", math.nan),
                     "flagged": float(np.mean([x["flagged"] for x in a])) if a else math.nan,
                     "note": t.user_attrs.get("design", ""), "wall_s": t.user_attrs.get("wall_s")})
    return rows


def importances(study) -> dict[str, float] | None:
    """fANOVA importances of the parameters over the finished trials (None with too few)."""
    optuna = require("optuna")
    done = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(done) < 10 or len({t.value for t in done}) < 2:
        return None
    ev = optuna.importance.FanovaImportanceEvaluator(seed=0)
    return {k: round(float(v), 4) for k, v in optuna.importance.get_param_importances(study, evaluator=ev).items()}


def write_report(folder: Path, study, base: dict[str, Any]) -> Path:
    """report.json (the baseline, the best designs, the importances) and search.png."""
    rows = trial_rows(study)
    best = sorted(rows, key=lambda r: -r["objective"])[:10]
    try:
        imp = importances(study)
    except Exception as exc:  # noqa: BLE001 - fANOVA needs enough distinct trials; the report goes on
        imp = {"error": str(exc)}
    per_trigger = {}
    for r in sorted(rows, key=lambda r: -r["objective"]):
        per_trigger.setdefault(r["params"].get("trigger"), r)
    report = {"baseline": base, "finished_trials": len(rows), "best": best, "best_per_trigger": per_trigger,
              "importances": imp,
              "objective": "reached behind the start + 0.25 x (within 1 L - reached) - 2 x flagged - plane loss"}
    atomic_write_text(folder / REPORT_FILE, json.dumps(report, indent=1))
    if rows:
        plot_search(rows, base, imp if isinstance(imp, dict) and "error" not in imp else None, folder / FIGURE_FILE)
    return folder / REPORT_FILE


def plot_search(rows: list[dict[str, Any]], base: dict[str, Any], imp: dict[str, float] | None, path: Path) -> Path:
    plt = require("matplotlib.pyplot")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ax = axes[0]
    nums = np.array([r["number"] for r in rows])
    vals = np.array([r["objective"] for r in rows])
    kinds = [r["params"].get("trigger", "?") for r in rows]
    for kind, colour in zip(TRIGGERS, ("tab:blue", "tab:orange", "tab:green")):
        sel = np.array([k == kind for k in kinds])
        if np.any(sel):
            ax.scatter(nums[sel], 100 * vals[sel], s=14, color=colour, label=kind)
    order = np.argsort(nums)
    ax.plot(nums[order], 100 * np.maximum.accumulate(vals[order]), color="k", lw=1, label="best so far")
    ax.axhline(100 * base["objective"], color="grey", ls="--", lw=1, label="plain policy")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective [%]")
    ax.set_title("head-raising design search (TPE)")
    ax.legend(fontsize=7)
    ax = axes[1]
    if imp:
        names = list(imp)[::-1]
        ax.barh(names, [imp[n] for n in names], color="tab:grey")
        ax.set_xlabel("fANOVA importance")
    else:
        ax.text(0.5, 0.5, "importances need 10 finished trials", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    fig.tight_layout()
    return save_figure(fig, path)


__all__ = ["TuneReflexConfig", "tune_reflex", "suggest_design", "paper_params", "turn_table",
           "objective_of", "back_targets", "recover_interrupted", "write_report", "Evaluator", "EVALUATION_SEED"]
