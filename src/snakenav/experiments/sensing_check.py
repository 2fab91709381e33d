"""The H1 that the snake sees while it navigates: ``snakenav calibrate`` and ``snakenav sensing-check``.

The policy switch (:class:`snakenav.control.PolicySwitch`) classifies the ground under the snake
by comparing H1 with H_s once per period.  The open-loop sweep measures H1 at fixed actions;
what matters is the H1 of the closed loop, where each shipped policy changes its lift and
phase every period.  Both commands run, for every shipped policy (``anisotropic``,
``isotropic``) on every homogeneous ground, ``--targets`` snakes for ``--periods`` periods
towards random targets of the policy's training square (a snake that reaches its target gets
a new one and goes on: rod and sensors are not reset), once per sensor seed (the FPFSpec seed
0 .. ``--seeds`` - 1).  The first ``--warmup`` periods after the start are left out: the filter
starts from zero weights and needs them to settle (docs/sensing.md).  With ``--start switch``
(the default) those periods are driven as the policy switch drives them, by its
initial policy (anisotropic), and the measured policy takes over after them; ``--start own``
drives every period with the measured policy (a cold filter under the isotropic gait on
anisotropic ground settles over ~15 periods, a case the switch never runs).

* ``snakenav calibrate --out DIR`` derives the thresholds from these H1 values and writes
  ``DIR/calibration.json``: the remap of the given sweep calibration (default: the shipped one)
  with H_s, H_r, H_i replaced, and a ``thresholds`` block with the rule, the data and the paper's
  rule for comparison.  The rule (ours; the paper's H_s is the mean of the two grounds' H1
  levels, which sits inside the long lower tail of our anisotropic H1):

  - **H_s**: the highest threshold, above the one with the best worst-case accuracy, whose
    worst-case accuracy (the minimum over (policy, ground, seed) of the fraction of periods on
    the correct side of h) stays at least ``ACCURACY_FLOOR`` = 0.98 all the way up from it
    (searched on a 0.5 mN grid).  The two errors do not cost the same on a court: measured on
    court III, the anisotropic policy stalls at the edge of the isotropic ground with part of
    its body still on the anisotropic strip and H1 at 0.25-0.30 N, above the max-min threshold
    (0.233 N), so it never switches; the isotropic policy keeps moving on anisotropic ground.
    The threshold therefore sits as high as the accuracy allows (docs/sensing.md).  The max-min
    threshold (the midpoint of the best interval) is kept in the
    file as ``H_s_max_min``; where no threshold reaches the floor, H_s is it
    (``--accuracy-floor``; ``--h1 DIR`` derives the thresholds again from the H1 an earlier
    run measured, without measuring);
  - **H_r**: the lower bound of typical anisotropic H1, its 5th percentile (both policies, all
    seeds);
  - **H_i**: the upper bound of typical isotropic H1, its 95th percentile.

* ``snakenav sensing-check --seeds 5 --json`` measures, on other targets than the calibration
  (episode seeds 2000 + k against 1000 + k), the accuracy of each (policy, ground) pair per seed
  at the calibration's H_s and their minimum ``min_accuracy``, and the H1 step response on
  court I: the policy switch drives ``--step-targets`` snakes from the centre of the
  anisotropic disc to targets outside it; for every crossing of the disc's edge by the centre of
  mass, the seconds until the first period whose H1 lies on the correct side of H_s for the new
  ground (median and 95th percentile).
"""

from __future__ import annotations

import json
import math
import sys
import time as _time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import CalibrationError, load_calibration
from ..config import RunOptions, SnakeSpec, output_options
from ..control import SWITCH_INITIAL
from ..extras import require
from ..ground.courts import material_grid
from ..rl.evaluation import sensed_of
from ..rl.navigation import NavigationCore
from ..rl.policies import load_controller, load_switch, policy_snake, policy_task, shipped_policy_path
from ..rl.policy_format import read_policy
from ..run_folders import (
    InputError,
    atomic_write_text,
    check_budget,
    check_out_path,
    create_run_folder,
    finish_run,
    out_path,
    package_version,
    relative_to,
    write_config,
    write_npz,
)
from ..sensing import FPFSpec
from ..validation import check_int, opt

GROUNDS = ("anisotropic", "isotropic")
POLICIES = ("anisotropic", "isotropic")
CALIBRATION_TARGETS = 1000  # episode seeds of the calibration's targets: 1000 + k
CHECK_TARGETS = 2000  # the check's: 2000 + k (other targets than the calibration's)
PERCENTILE = 5.0  # H_r: 5th percentile of anisotropic H1; H_i: 95th of isotropic H1
GRID_STEP = 5e-4  # N, the H_s search grid
ACCURACY_FLOOR = 0.98  # H_s: the highest threshold whose worst-case accuracy stays above this
START_MODES = ("switch", "own")  # ClosedLoopSpec.start: who drives the warm-up periods


def _check_start(start: Any) -> None:
    if start not in START_MODES:
        raise ValueError(f"start must be one of {list(START_MODES)}, got {start!r}")


@dataclass(frozen=True)
class ClosedLoopSpec:
    """What the closed-loop H1 measurement runs."""

    seeds: int = field(default=5, metadata=opt("sensor seeds 0 .. S-1 (the FPFSpec seed)", metavar="S"))
    targets: int = field(default=16, metadata=opt("snakes (random targets) per policy, ground and seed",
                                                   metavar="N"))
    periods: int = field(default=40, metadata=opt("periods each snake navigates", metavar="P"))
    warmup: int = field(default=8, metadata=opt("first periods after the start left out (the filter settles)",
                                                 metavar="W"))
    start: str = field(default="switch", metadata=opt(
        "who drives the warm-up: 'switch' (the switch's initial policy, anisotropic, as the switch starts every "
        "snake) or 'own' (the policy measured, from a cold filter)",
        choices=START_MODES))

    def __post_init__(self) -> None:
        check_int("seeds", self.seeds, 1)
        check_int("targets", self.targets, 1)
        check_int("periods", self.periods, 2)
        check_int("warmup", self.warmup, 0)
        if self.warmup >= self.periods:
            raise ValueError(f"warmup ({self.warmup}) must be shorter than periods ({self.periods})")
        _check_start(self.start)


def navigate_h1(policy: str, ground: str, sensor_seed: int, n: int, periods: int, target_seed0: int,
                calibration=None, warmup: int = 0, start: str = "own") -> np.ndarray:
    """H1 per period (periods, n) [N] of ``n`` snakes driven by ``policy`` on the homogeneous
    ``ground`` towards random targets of ``policy``'s task (new ones on arrival), sensors seeded
    ``sensor_seed``; NaN after a snake failed.  ``start="switch"``: the first ``warmup`` periods
    are driven by the switch's initial policy (``control.SWITCH_INITIAL``, with its own remap and action
    mode), as :class:`snakenav.control.PolicySwitch` starts every snake, and ``policy`` takes
    over from the filter state that leaves; ``"own"``: ``policy`` drives from the start."""
    _check_start(start)
    ctrl = load_controller(policy, seed=sensor_seed)
    warm = ctrl if start == "own" or policy == SWITCH_INITIAL else load_controller(SWITCH_INITIAL, seed=sensor_seed)
    task = replace(policy_task(ctrl.meta), friction=ground, remap=policy_task(ctrl.meta).remap_regime,
                   time_limit=float(periods))
    snake = policy_snake(ctrl.meta)
    sensing = replace(FPFSpec(), seed=int(sensor_seed))
    core = NavigationCore(n, task, snake, sensing, calibration=calibration, lanes=8)
    core.seed(target_seed0 + np.arange(n))
    obs = core.reset()
    ctrl.start(n)
    if warm is not ctrl:
        warm.start(n)
    out = np.full((periods, n), np.nan)
    dead = np.zeros(n, bool)
    for k in range(periods):
        dec = (warm if k < warmup else ctrl).decide(sensed_of(core, obs))
        obs, _, term, _, infos = core.step(dec.actions, regime=dec.regime)
        dead |= np.array([i["failed"] for i in infos])
        out[k] = np.where(dead, np.nan, core.H[0])
        arrived = np.flatnonzero(term & ~dead)
        if arrived.size:
            obs = core.retarget(arrived)
    return out


def closed_loop_h1(spec: ClosedLoopSpec, target_seed0: int, calibration=None, bar=None) -> dict[str, np.ndarray]:
    """{"policy|ground": (seeds, periods, targets) H1 [N]} for every shipped policy and ground."""
    res = {}
    for policy in POLICIES:
        for ground in GROUNDS:
            per_seed = []
            for s in range(spec.seeds):
                per_seed.append(navigate_h1(policy, ground, s, spec.targets, spec.periods, target_seed0,
                                            calibration, warmup=spec.warmup, start=spec.start))
                if bar is not None:
                    bar.update(spec.targets * spec.periods)
            res[f"{policy}|{ground}"] = np.stack(per_seed)
    return res


def accuracies(h1: dict[str, np.ndarray], threshold: float, warmup: int) -> dict[str, list[float]]:
    """Per "policy|ground" the fraction of periods (after ``warmup``) on the correct side of
    ``threshold`` for that ground, per seed (H1 >= H_s on anisotropic, < H_s on isotropic)."""
    out = {}
    for key, h in h1.items():
        ground = key.split("|")[1]
        v = h[:, warmup:]
        ok = (v >= threshold) if ground == "anisotropic" else (v < threshold)
        valid = np.isfinite(v)
        out[key] = [float(ok[s][valid[s]].mean()) if valid[s].any() else float("nan") for s in range(h.shape[0])]
    return out


def thresholds_from(h1: dict[str, np.ndarray], warmup: int, floor: float = ACCURACY_FLOOR) -> dict[str, Any]:
    """H_s (the highest threshold above the max-min one whose worst-case accuracy stays >= ``floor``),
    H_r, H_i (percentiles), the max-min threshold and the paper's rule, from closed-loop H1."""
    pooled = {g: np.concatenate([h1[f"{p}|{g}"][:, warmup:].ravel() for p in POLICIES]) for g in GROUNDS}
    pooled = {g: v[np.isfinite(v)] for g, v in pooled.items()}
    lo = float(min(np.percentile(pooled["isotropic"], 50), np.percentile(pooled["anisotropic"], 1)))
    hi = float(max(np.percentile(pooled["anisotropic"], 50), np.percentile(pooled["isotropic"], 99)))
    grid = np.arange(math.floor(lo / GRID_STEP) * GRID_STEP, hi + GRID_STEP, GRID_STEP)
    worst = np.array([min(min(a) for a in accuracies(h1, float(h), warmup).values()) for h in grid])
    best = float(worst.max())
    top = np.flatnonzero(worst >= best - 1e-12)
    # the midpoint of the first best interval (contiguous run of grid points with the best worst case)
    run_end = top[0]
    while run_end + 1 in set(top.tolist()):
        run_end += 1
    H_max_min = float(0.5 * (grid[top[0]] + grid[run_end]))
    # upwards from the max-min threshold while the worst case stays at or above the floor
    # (a late switch to the isotropic policy costs more on a court than an early one; module docstring)
    H_s = H_max_min
    k = run_end
    while k + 1 < grid.size and worst[k + 1] >= floor:
        k += 1
    if worst[run_end] >= floor:  # else no threshold above the max-min one reaches the floor
        H_s = float(grid[k])
    levels = {g: float(pooled[g].mean()) for g in GROUNDS}
    return {
        "H_s": H_s, "H_r": float(np.percentile(pooled["anisotropic"], PERCENTILE)),
        "H_i": float(np.percentile(pooled["isotropic"], 100.0 - PERCENTILE)),
        "worst_case_accuracy_at_H_s": float(min(min(a) for a in accuracies(h1, H_s, warmup).values())),
        "accuracy_floor": float(floor),
        "H_s_max_min": H_max_min,
        "worst_case_accuracy_at_H_s_max_min": best,
        "H_s_paper_rule": float(0.5 * (levels["anisotropic"] + levels["isotropic"])),
        "levels_N": levels,
        "percentiles_N": {g: {str(q): float(np.percentile(pooled[g], q)) for q in (1, 5, 50, 95, 99)}
                          for g in GROUNDS},
        "n_periods": {g: int(pooled[g].size) for g in GROUNDS},
    }


def _load_checked_calibration(path):
    """The calibration ``path`` (None: shipped), refused (InputError) unless it was made for the
    shipped policies' snake and today's sensing."""
    snake = policy_snake(load_controller(POLICIES[0]).meta)
    try:
        return load_calibration(path, snake=snake, sensing=FPFSpec())
    except CalibrationError as exc:
        raise InputError(str(exc)) from None


def _policy_digests() -> dict[str, str]:
    """The weights' digest of each shipped sub-policy (:meth:`snakenav.rl.policy_format.PolicyFile.digest`)."""
    return {p: read_policy(shipped_policy_path(p)).digest() for p in POLICIES}


# ---- snakenav calibrate ------------------------------------------------------------------------

@dataclass(frozen=True)
class CalibrateConfig(RunOptions):
    """Closed-loop H1 thresholds of the shipped policies, written into a calibration file."""

    sweep_calibration: str | None = field(default=None, metadata=opt(
        "calibration.json of `snakenav sweep` whose remap is kept (default: the shipped calibration)", metavar="FILE"))
    accuracy_floor: float = field(default=ACCURACY_FLOOR, metadata=opt(
        "H_s: the highest threshold above the max-min one whose worst-case accuracy stays at least this",
        metavar="A"))
    h1: str | None = field(default=None, metadata=opt(
        "folder of an earlier `snakenav calibrate` run: derive the thresholds from its measured H1 (h1.npz) "
        "instead of measuring again (its measurement settings are used; its policies must be the shipped ones)",
        metavar="DIR"))
    measure: ClosedLoopSpec = field(default_factory=ClosedLoopSpec)

    def __post_init__(self) -> None:
        a = self.accuracy_floor
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not (0.5 < a <= 1.0):
            raise ValueError(f"accuracy_floor must be a number in (0.5, 1], got {a!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _measured_h1(folder: str) -> tuple[dict[str, np.ndarray], ClosedLoopSpec, float]:
    """(H1 per "policy|ground", the measurement's settings, its wall time) of an earlier
    calibrate run folder; InputError where it is not one or was measured with other policies."""
    root = Path(folder)
    h1_file, th_file = root / "h1.npz", root / "thresholds.json"
    if not (h1_file.is_file() and th_file.is_file()):
        raise InputError(f"--h1 {folder!r}: not a `snakenav calibrate` run folder (needs h1.npz and thresholds.json)")
    block = json.loads(th_file.read_text())
    if block.get("policies") != _policy_digests():
        raise InputError(f"--h1 {folder!r}: its H1 was measured with other policies ({block.get('policies')}) than "
                         f"the shipped ones ({_policy_digests()}); measure again without --h1")
    with np.load(h1_file) as data:
        h1 = {k.replace("__", "|"): data[k] for k in data.files}
    expected = {f"{p}|{g}" for p in POLICIES for g in GROUNDS}
    if set(h1) != expected:
        raise InputError(f"--h1 {folder!r}: h1.npz holds {sorted(h1)}, expected {sorted(expected)}")
    measure = {"start": "own", **block["measure"]}  # measured before the start mode existed: own starts
    return h1, ClosedLoopSpec(**measure), float(block.get("wall_time_s", float("nan")))


def _check_budget(command: str, snake_periods: int) -> None:
    """Refuse (run_folders.TooLarge) a measurement of ``snake_periods`` snake-periods past the limits."""
    s = SnakeSpec()
    check_budget(f"{command} of {snake_periods} snake-periods", memory_bytes=200.0 * snake_periods,
                 element_steps=float(snake_periods) * s.period / s.dt * s.n_elem)


def _sweep_thresholds(base) -> dict[str, float]:
    """The open-loop (sweep) thresholds of the calibration ``base``: its own H values, or, where
    ``base`` is itself a closed-loop calibration (the shipped one), the sweep's values it kept."""
    block = getattr(base, "thresholds", None) or {}
    if block.get("source") == "snakenav calibrate" and isinstance(block.get("sweep_thresholds"), dict):
        return {k: float(block["sweep_thresholds"][k]) for k in ("H_s", "H_r", "H_i")}
    return {"H_s": base.H_s, "H_r": base.H_r, "H_i": base.H_i}


def calibrate_closed_loop(config: CalibrateConfig) -> Path:

    tqdm = require("tqdm", "tqdm")

    base = _load_checked_calibration(config.sweep_calibration)
    measured = _measured_h1(config.h1) if config.h1 is not None else None
    spec = config.measure if measured is None else measured[1]
    if measured is None:
        _check_budget("calibrate", len(POLICIES) * len(GROUNDS) * spec.seeds * spec.targets * spec.periods)
    out = out_path(config.out, "runs/calibrate-%Y%m%d-%H%M%S")
    folder = create_run_folder(out, overwrite=config.overwrite, command="calibrate")
    write_config(folder, "calibrate", config.to_dict())
    if measured is None:
        t0 = _time.perf_counter()
        total = len(POLICIES) * len(GROUNDS) * spec.seeds * spec.targets * spec.periods
        with tqdm(total=total, unit="snake-s", disable=not config.progress, file=sys.stderr, desc="calibrate") as bar:
            h1 = closed_loop_h1(spec, CALIBRATION_TARGETS, calibration=base, bar=bar)
        wall = _time.perf_counter() - t0
    else:
        h1, _, wall = measured  # the measurement's own wall time
    write_npz(folder, "h1.npz", **{k.replace("|", "__"): v for k, v in h1.items()})
    floor = float(config.accuracy_floor)
    th = thresholds_from(h1, spec.warmup, floor=floor)
    block = {
        "rule": (f"closed loop: H_s = the highest threshold above the max-min one (the best worst-case (policy, "
                 f"ground, seed) accuracy) whose worst-case accuracy stays >= {floor:g}; H_r = 5th "
                 "percentile of anisotropic H1, H_i = 95th percentile of isotropic H1 "
                 "(snakenav.experiments.sensing_check)"),
        "source": "snakenav calibrate", "policies": _policy_digests(), "measure": asdict(spec),
        "target_seeds": f"{CALIBRATION_TARGETS} + k", "sweep_thresholds": _sweep_thresholds(base),
        "wall_time_s": wall, "snakenav_version": package_version(),
        **({"h1_from": relative_to(Path(config.h1).resolve(), folder)} if config.h1 is not None else {}), **th}
    cal = replace(base, H_s=th["H_s"], H_r=th["H_r"], H_i=th["H_i"], thresholds=block)
    cal.save(folder / "calibration.json")
    atomic_write_text(folder / "thresholds.json", json.dumps(block, indent=2) + "\n")
    finish_run(folder, "calibrate")
    return folder


def run_calibrate(config: CalibrateConfig) -> None:
    folder = calibrate_closed_loop(config)
    th = json.loads((folder / "thresholds.json").read_text())
    print(f"snakenav calibrate: H_i = {th['H_i']:.4f} N, H_s = {th['H_s']:.4f} N, H_r = {th['H_r']:.4f} N "
          f"(worst-case accuracy {th['worst_case_accuracy_at_H_s']:.3f}); wrote {folder / 'calibration.json'}")


# ---- snakenav sensing-check --------------------------------------------------------------------

SensingCheckOutput = output_options("SensingCheckOutput", "also write check.json and the H1 arrays here",
    progress="show a progress bar")


@dataclass(frozen=True)
class SensingCheckConfig(SensingCheckOutput):
    """Accuracy of the ground recognition while navigating, and the H1 step response on court I."""

    calibration: str | None = field(default=None, metadata=opt(
        "calibration.json whose H_s is checked (default: the shipped calibration)", metavar="FILE"))
    step_targets: int = field(default=16, metadata=opt(
        "court I step response: snakes driven by the switch to targets outside the disc (0: skip)", metavar="N"))
    step_periods: int = field(default=60, metadata=opt("court I step response: periods per snake", metavar="P"))
    json: bool = field(default=False, metadata=opt("print one JSON object instead of a table"))
    measure: ClosedLoopSpec = field(default_factory=ClosedLoopSpec)

    def __post_init__(self) -> None:
        check_int("step_targets", self.step_targets, 0)
        check_int("step_periods", self.step_periods, 2)


def court_step_response(n: int, periods: int, calibration=None, seed: int = 0) -> dict[str, Any]:
    """Seconds from each crossing of court I's disc edge (centre of mass) to the first period
    whose H1 is on the correct side of H_s for the new ground, with the switch driving."""
    sw = load_switch(seed=seed, calibration=calibration)
    task = replace(policy_task(sw.meta), friction="court-I", target_half_width=5.0, time_limit=float(periods))
    core = NavigationCore(n, task, calibration=calibration, lanes=8)
    fmap = core.friction_map
    aniso = [m.name for m in fmap.materials].index("anisotropic")
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + np.pi / n
    targets = 4.5 * core.L * np.stack([np.cos(ang), np.sin(ang)])
    core.seed(3000 + np.arange(n))
    obs = core.reset(targets=targets)
    sw.start(n)
    K = core.snake.samples_per_period
    com, H1, alive = [], [], np.ones(n, bool)
    c0 = core.com.copy()
    for _ in range(periods):
        dec = sw.decide(sensed_of(core, obs))
        obs, _, term, _, infos = core.step(dec.actions, regime=dec.regime)
        com.append(core.last_com_track.copy())  # (K, 2, n)
        H1.append(core.H[0].copy())
        alive &= ~np.array([i["failed"] for i in infos]) & ~term
    com = np.concatenate([c0[None]] + com)  # (periods K + 1, 2, n)
    H1 = np.stack(H1)  # (periods, n)
    mat = material_grid(fmap, com[:, 0], com[:, 1]) == aniso  # on the disc
    times = np.arange(com.shape[0]) * core.T / K
    lags, censored = [], 0
    H_s = sw.threshold
    for b in range(n):
        changes = np.flatnonzero(mat[1:, b] != mat[:-1, b]) + 1
        for j, c in enumerate(changes):
            t_c = times[c]
            now_aniso = bool(mat[c, b])
            nxt = times[changes[j + 1]] if j + 1 < len(changes) else times[-1]
            k0 = int(math.ceil(t_c / core.T - 1e-9))  # first period ending after the crossing
            hit = None
            for k in range(max(k0, 1), periods + 1):
                if k * core.T > nxt + 1e-9:
                    break
                h = H1[k - 1, b]
                if (h >= H_s) == now_aniso:
                    hit = k * core.T - t_c
                    break
            if hit is None:
                censored += 1
            else:
                lags.append(hit)
    lags = np.asarray(lags)
    return {"court": "court-I", "snakes": n, "periods": periods, "threshold_N": H_s,
            "n_crossings": int(lags.size + censored), "censored": int(censored),
            "median_s": float(np.median(lags)) if lags.size else None,
            "p95_s": float(np.percentile(lags, 95)) if lags.size else None,
            "lags_s": [round(float(v), 3) for v in lags]}


def sensing_check(config: SensingCheckConfig) -> dict[str, Any]:
    tqdm = require("tqdm", "tqdm")

    cal = _load_checked_calibration(config.calibration)
    spec = config.measure
    t0 = _time.perf_counter()
    total = len(POLICIES) * len(GROUNDS) * spec.seeds * spec.targets * spec.periods + config.step_targets * \
        config.step_periods
    _check_budget("sensing-check", total)
    with tqdm(total=total, unit="snake-s", disable=not config.progress, file=sys.stderr, desc="sensing-check") as bar:
        h1 = closed_loop_h1(spec, CHECK_TARGETS, calibration=cal, bar=bar)
        acc = accuracies(h1, cal.H_s, spec.warmup)
        step = None
        if config.step_targets:
            step = court_step_response(config.step_targets, config.step_periods, calibration=cal)
            bar.update(config.step_targets * config.step_periods)
    result = {
        "min_accuracy": float(min(min(v) for v in acc.values())),
        "accuracy": {f"{k.split('|')[0]} policy on {k.split('|')[1]} ground": v for k, v in acc.items()},
        "threshold_H_s_N": cal.H_s, "H_i_N": cal.H_i, "H_r_N": cal.H_r,
        "calibration": config.calibration or "shipped", "calibration_rule": cal.thresholds.get("rule", "sweep"),
        "warmup_periods": spec.warmup, "start": spec.start, "periods": spec.periods, "targets": spec.targets, "seeds": spec.seeds,
        "target_seeds": f"{CHECK_TARGETS} + k", "step_response": step,
        "wall_time_s": _time.perf_counter() - t0,
    }
    if config.out is not None:
        out = check_out_path(config.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "check.json", json.dumps(result, indent=2) + "\n")
        write_npz(out, "h1.npz", **{k.replace("|", "__"): v for k, v in h1.items()})
    return result


def run_check(config: SensingCheckConfig) -> None:
    res = sensing_check(config)
    if config.json:
        print(json.dumps(res))
        return
    print(f"snakenav sensing-check: H_s = {res['threshold_H_s_N']:.4f} N, warm-up {res['warmup_periods']} periods "
          f"driven by {'the switch' if res['start'] == 'switch' else 'each policy'}")
    for k, v in res["accuracy"].items():
        print(f"  {k:40s} " + " ".join(f"{a:.3f}" for a in v))
    print(f"  min_accuracy {res['min_accuracy']:.3f}")
    st = res["step_response"]
    if st:
        print(f"  court I step response: median {st['median_s']} s, p95 {st['p95_s']} s over "
              f"{st['n_crossings']} crossings ({st['censored']} censored)")


__all__ = ["ClosedLoopSpec", "CalibrateConfig", "SensingCheckConfig", "navigate_h1", "closed_loop_h1",
           "accuracies", "thresholds_from", "court_step_response", "sensing_check", "calibrate_closed_loop"]
