"""``snakenav reproduce``: rerun the paper's experiments as stages and write one report.

Each stage is an ordinary run folder inside ``--out``, made by the same command a user would
type (the report names it): the pre-training sweep and calibration (Figure 2a), the closed-loop
thresholds, flat reachability of both shipped policies (Figure 2c-f), the court I trace
(Figure 3b), the policy switch and the fresh policies on courts I-IV (Figure 3c, e), the
anisotropic policy without and with head raising on the generated asphalt (Figure 4d) and the
combined controller on the gravel ground with its sandy basin (Figure 5e); where they are shipped,
the learned alternatives on the same protocols: the ``navigator`` on every one of these
experiments and the ``asphalt`` and ``gravel-sand`` policies on their terrain, set beside the
paper's controllers in a table of their own.  A stage whose folder
is complete is not redone; an interrupted one is rerun with its command, which resumes
(``reach``, ``sweep``) or starts it again (``calibrate``, ``court-trace``).  The terrains are
generated once, seeded, into ``DIR/terrains/`` (``snakenav terrain generate NAME --seed 1``) by
the first stage that needs them.

``--scale full`` uses the paper's protocol where it fits (49 x 49 flat grids, 40 s; court I
41 x 41 instead of 81 x 81, which is about 2.5 h per map on one core; courts II-IV 17 x 17;
the asphalt 25 x 25 instead of 49 x 49, 60 s; the complex terrain 17 x 17, 100 s, as the
paper); ``quick`` runs the whole chain on small grids in about 15 minutes on the 2-core machine;
``smoke`` (for the test suite) on the smallest.  The report, ``report.md`` and a
self-contained ``report.html`` (figures embedded), puts every headline number beside the
paper's (``snakenav/data/paper.json``) with the protocol, the difference, the wall time and the
machine of each stage, the commit and the calibration used.

``--ray [ADDRESS]`` runs the stages on a Ray cluster (:mod:`snakenav.cluster`): the stages that
do not split (``calibrate``, ``court-trace``) go out first, each as one task that runs its
command in a scratch folder on a worker and returns the folder's files, which the driver writes
into ``--out``; meanwhile the driver runs the ``sweep`` and ``reach`` stages one after the other
with ``--ray``, their chunks spread over the cluster.  The stage folders are those of a local run.
"""

from __future__ import annotations

import base64
import html
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime
from importlib.resources import files
from pathlib import Path
from typing import Any, Callable

from ..calibration import load_calibration
from ..cluster import RaySpec, cluster_session
from ..config import output_options
from ..ground.mesh import save_obj
from ..rl.policies import shipped_policies
from ..run_folders import (
    CONFIG_NAME,
    LOCK_NAME,
    MARKER_NAME,
    RELATIVE_PATHS,
    InputError,
    RunFolderExists,
    atomic_copy,
    atomic_write_bytes,
    atomic_write_text,
    check_out_path,
    cpu_model,
    git_commit,
    package_version,
    read_marker,
    relative_record,
    run_is_complete,
)
from ..validation import opt
from .terrain import generate_terrain

SCALES = ("quick", "full", "smoke")
STATE = "reproduce.json"


ReproduceOutput = output_options("ReproduceOutput", "folder of the stages and the report", out_default="reproduce",
    progress="show each stage's own progress bar", progress_default=False)


@dataclass(frozen=True)
class ReproduceConfig(ReproduceOutput):
    """``snakenav reproduce``: the paper's experiments as resumable stages, and a report."""

    scale: str = field(default="quick", metadata=opt(
        "quick (about 15 min on 2 cores), full (the paper's protocol where it fits) or smoke (tests)",
        choices=SCALES))
    only: tuple[str, ...] = field(default=(), metadata=opt(
        "run only these stages (names as in the report); the report still lists every stage", metavar="STAGE"))
    publish: str | None = field(default=None, metadata=opt(
        "also copy the report (report.md, report.html, reproduce.json) and each stage's figures into this folder, "
        "without the stages' raw data (as docs/report/ is made)", metavar="DIR"))
    ray: RaySpec = field(default_factory=RaySpec)

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ValueError(f"scale must be one of {list(SCALES)}, got {self.scale!r}")
        if self.publish is not None and Path(self.publish).resolve() == Path(self.out).resolve():
            raise ValueError(f"--publish {self.publish!r} is the reproduction folder itself; give another folder")
        names = [s.name for s in stages(self.scale)]
        for s in self.only:
            if s not in names:
                raise ValueError(f"unknown stage {s!r}; stages: {', '.join(names)}")


@dataclass(frozen=True)
class Stage:
    name: str
    figure: str
    argv: tuple[str, ...]           # the command, without --out
    estimate_s: float               # rough wall time on the 2-core machine (for the progress line)
    rows: Callable[[Path], list[dict[str, Any]]] = field(repr=False, compare=False, default=lambda f: [])
    terrain: tuple[str, float | None] | None = None  # (generator, size [m] or None): "{terrain}" in argv


# ---- stage definitions ---------------------------------------------------------------------------
GRIDS = {  # scale -> (flat grid, flat time, court I grid, courts II-IV grid, court time)
    "full": (49, 40, 41, 17, 80),
    "quick": (7, 40, 7, 5, 80),
    "smoke": (2, 2, 2, 2, 2),
}


def _shipped() -> tuple[str, ...]:
    return shipped_policies()


def stages(scale: str) -> list[Stage]:
    g_flat, t_flat, g_one, g_courts, t_court = GRIDS[scale]
    sweep = {"full": (), "quick": ("--phases", "6", "--time", "10", "--window", "5"),
             "smoke": ("--phases", "3", "--time", "2", "--window", "1")}[scale]
    cal = {"full": (), "quick": ("--seeds", "2", "--targets", "4", "--periods", "20"),
           "smoke": ("--seeds", "1", "--targets", "1", "--periods", "2", "--warmup", "1")}[scale]
    trace = () if scale != "smoke" else ("--time", "2")
    out = [
        Stage("sweep", "2a", ("sweep", *sweep), {"full": 600, "quick": 60, "smoke": 10}[scale], _sweep_rows),
        Stage("calibrate", "3a", ("calibrate", *cal), {"full": 900, "quick": 60, "smoke": 10}[scale], _calibrate_rows),
        Stage("flat-anisotropic", "2c-d", ("reach", "--policy", "anisotropic", "--grid", str(g_flat), "--time", str(t_flat)),
              g_flat ** 2 * 0.6, _reach_rows("flat-anisotropic")),
        Stage("flat-isotropic", "2e-f", ("reach", "--policy", "isotropic", "--grid", str(g_flat), "--time", str(t_flat)),
              g_flat ** 2 * 0.6, _reach_rows("flat-isotropic")),
        Stage("court-I-trace", "3b", ("court-trace", *trace), 20, lambda f: []),
        Stage("court-I-switch", "3c", ("reach", "--policy", "switch", "--friction", "court-I", "--half-width", "5",
                                       "--time", str(t_court), "--grid", str(g_one)),
              g_one ** 2 * 1.3, _reach_rows("court-I-switch")),
    ]
    shipped = _shipped()
    if "court-I" in shipped:
        out.append(Stage("court-I-fresh", "3c", ("reach", "--policy", "court-I", "--grid", str(g_one), "--time",
                                                 str(t_court)), g_one ** 2 * 0.8, _reach_rows("court-I-fresh")))
    for court in ("court-II", "court-III", "court-IV"):
        out.append(Stage(f"{court}-switch", "3e", ("reach", "--policy", "switch", "--friction", court, "--half-width",
                                                   "5", "--time", str(t_court), "--grid", str(g_courts)),
                         g_courts ** 2 * 1.3, _reach_rows(f"{court}-switch")))
        if court in shipped:
            out.append(Stage(f"{court}-fresh", "3e", ("reach", "--policy", court, "--grid", str(g_courts), "--time",
                                                      str(t_court)), g_courts ** 2 * 0.8, _reach_rows(f"{court}-fresh")))
    out += _terrain_stages(scale)
    out += _learned_stages(scale, shipped)
    return out


NAVIGATOR = "navigator"  # the policy trained across worlds (snakenav train --terrains), where shipped
TERRAIN_POLICIES = {"asphalt": "asphalt", "complex": "gravel-sand"}  # policies trained on one generated terrain
SMOKE_LEARNED = ("navigator-flat-anisotropic", "navigator-court-I", "navigator-asphalt")  # the test suite's share


def _learned_stages(scale: str, shipped: tuple[str, ...]) -> list[Stage]:
    """The learned alternative to the paper's adaptations, for the policies that are shipped: the
    navigator on every experiment of Figures 2-5, and each policy trained on one generated terrain
    (``asphalt``, ``gravel-sand``) on its terrain's experiment; the same protocols as the paper's
    controllers' stages (``smoke``: the navigator on one world of each kind)."""
    g_flat, t_flat, g_one, g_courts, t_court = GRIDS[scale]
    out = []
    if NAVIGATOR in shipped:
        for ground in ("anisotropic", "isotropic"):
            out.append(Stage(f"navigator-flat-{ground}", "2c-f", (
                "reach", "--policy", NAVIGATOR, "--friction", ground, "--grid", str(g_flat), "--time", str(t_flat)),
                g_flat ** 2 * 0.6, _reach_rows(f"navigator-flat-{ground}", f"flat-{ground}")))
        for court in ("court-I", "court-II", "court-III", "court-IV"):
            grid = g_one if court == "court-I" else g_courts
            out.append(Stage(f"navigator-{court}", "3c" if court == "court-I" else "3e", (
                "reach", "--policy", NAVIGATOR, "--friction", court, "--half-width", "5", "--time", str(t_court),
                "--grid", str(grid)), grid ** 2 * 0.8,
                _reach_rows(f"navigator-{court}", f"{court}-switch" if court == "court-I" else court)))
    terrain = {s.name: s for s in _terrain_stages(scale)}
    for kind, stage in (("asphalt", terrain.get("asphalt-plain")), ("complex", terrain.get("complex-combined"))):
        if stage is None:  # a scale without that terrain (smoke: no complex terrain)
            continue
        for policy, name in ((NAVIGATOR, f"navigator-{kind}"), (TERRAIN_POLICIES[kind], f"{kind}-trained")):
            if policy not in shipped:
                continue
            argv = list(stage.argv)
            argv[argv.index("--policy") + 1] = policy
            rows = (_reach_rows(name, "asphalt-head-raising") if kind == "asphalt"
                    else _complex_rows_of(name, f"policy {policy}"))
            out.append(Stage(name, stage.figure, tuple(argv), stage.estimate_s, rows, terrain=stage.terrain))
    return [s for s in out if scale != "smoke" or s.name in SMOKE_LEARNED]


TERRAIN_GRIDS = {  # scale -> (asphalt grid, asphalt size [m] or None: the generator's, complex grid or None: none)
    "full": (25, None, 17),
    "quick": (3, None, 3),
    "smoke": (2, 2.4, None),  # a 3 L patch, targets within +-1.2 L
}


def _terrain_stages(scale: str) -> list[Stage]:
    """Figures 4 and 5: the reach tests on the generated asphalt and the gravel with its sandy basin."""
    g_asphalt, size, g_complex = TERRAIN_GRIDS[scale]
    t_asphalt = "2" if scale == "smoke" else "60"
    half = "1.2" if scale == "smoke" else "3"
    common = ("--terrain", "{terrain}", "--half-width", half, "--grid", str(g_asphalt), "--time", t_asphalt)
    cost = g_asphalt ** 2 * 2.0 + 30.0
    out = [Stage("asphalt-plain", "4d", ("reach", "--policy", "anisotropic", *common), cost,
                 _reach_rows("asphalt-plain"), terrain=("asphalt", size)),
           Stage("asphalt-head-raising", "4d", ("reach", "--policy", "head-raising", *common), cost,
                 _reach_rows("asphalt-head-raising"), terrain=("asphalt", size))]
    if g_complex is not None:
        out.append(Stage("complex-combined", "5e", (
            "reach", "--policy", "combined", "--terrain", "{terrain}", "--tail", "0.8", "-3.0",  # (1 L, -3.75 L)
            "--targets", "1.7", "3.3", "-0.8", "0.8",  # (2.125 .. 4.125 L, -1 .. 1 L)
            "--half-width", "5", "--grid", str(g_complex), "--time", "100"), g_complex ** 2 * 6.0 + 30.0,
            _complex_rows, terrain=("gravel-sand", None)))
    return out


def terrain_path(root: Path, stage: Stage) -> Path:
    """Where the stage's terrain lies in ``root/terrains/``."""
    name, size = stage.terrain
    return root / "terrains" / (f"{name}-seed1" + ("" if size is None else f"-{size:g}m") + ".obj")


def terrain_file(root: Path, stage: Stage) -> Path:
    """The stage's terrain in ``root/terrains/``, generated (seed 1) if it is not there yet."""
    name, size = stage.terrain
    path = terrain_path(root, stage)
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        print(f"{stage.name}: generating the terrain {path} (snakenav terrain generate {name} --seed 1"
              + ("" if size is None else f" --size {size:g}") + ")", file=sys.stderr, flush=True)
        mesh = generate_terrain(name, 1, size=size)
        with tempfile.TemporaryDirectory(dir=path.parent) as tmp:  # whole or not at all: a kill leaves no half file
            part = Path(tmp) / path.name
            save_obj(mesh, part)
            os.replace(part, path)  # same folder: an atomic rename
    return path


def _complex_rows_of(prefix: str, controller: str):
    """The two rows of a run on the complex terrain: the share within 1 L and the share reached
    (keys ``PREFIX-within-1L``, ``PREFIX-reached``; the paper's are ``complex-...``)."""
    def rows(folder: Path) -> list[dict[str, Any]]:
        s = json.loads((folder / "summary.json").read_text())
        protocol = f"{s['grid']} x {s['grid']} targets, {s['time_limit']:g} s, {controller}"
        return [{"key": f"{prefix}-within-1L", "paper_key": "complex-within-1L", "ours": 100.0 * s["within_1L_rate"],
                 "unit": "%", "protocol": protocol,
                 "detail": f"{round(s['within_1L_rate'] * s['n_targets'])}/{s['n_targets']}",
                 "figure_file": "heatmap-min-distance.png"},
                {"key": f"{prefix}-reached", "paper_key": "complex-reached", "ours": 100.0 * s["success_rate"],
                 "unit": "%", "protocol": protocol, "detail": f"{s['n_success']}/{s['n_targets']}",
                 "figure_file": "heatmap-min-distance.png"}]
    return rows


_complex_rows = _complex_rows_of("complex", "combined controller")


# ---- results of a stage folder -------------------------------------------------------------------
def _reach_rows(key: str, paper_key: str | None = None):
    """The row of a reach stage; ``paper_key``: the paper's number it stands beside, when the
    key is not the paper's own (the learned policies' stages)."""
    def rows(folder: Path) -> list[dict[str, Any]]:
        s = json.loads((folder / "summary.json").read_text())
        return [{"key": key, **({"paper_key": paper_key} if paper_key else {}), "ours": 100.0 * s["success_rate"],
                 "unit": "%", "detail": f"{s['n_success']}/{s['n_targets']}",
                 "protocol": f"{s['grid']} x {s['grid']} targets, {s['time_limit']:g} s, {s['friction']}",
                 "figure_file": "heatmap.png"}]
    return rows


def _sweep_rows(folder: Path) -> list[dict[str, Any]]:
    if not (folder / "calibration.json").is_file():
        return [{"key": "H_s (open-loop sweep)", "paper_key": "H_s", "ours": None, "unit": "N",
                 "detail": "no calibration: the sweep had too few phases", "protocol": "fixed-phase gaits, A = 1"}]
    cal = json.loads((folder / "calibration.json").read_text())
    return [{"key": "H_s (open-loop sweep)", "paper_key": "H_s", "ours": cal["H_s"], "unit": "N",
             "detail": f"H_i {cal['H_i']:.3f} < H_s < H_r {cal['H_r']:.3f} N" if cal["H_i"] < cal["H_s"] < cal["H_r"]
             else f"H_i {cal['H_i']:.3f}, H_r {cal['H_r']:.3f} N",
             "protocol": "fixed-phase gaits, A = 1", "figure_file": "sweep.png"}]


def _calibrate_rows(folder: Path) -> list[dict[str, Any]]:
    th = json.loads((folder / "thresholds.json").read_text())
    return [{"key": "H_s", "ours": th["H_s"], "unit": "N", "protocol": "closed loop: both shipped policies on both grounds",
             "detail": f"worst-case accuracy {th['worst_case_accuracy_at_H_s']:.3f}"},
            {"key": "H_r", "ours": th["H_r"], "unit": "N", "protocol": "closed loop: 5th percentile of anisotropic H1",
             "detail": f"H_i {th['H_i']:.3f} N"}]


# ---- running -------------------------------------------------------------------------------------
def _load_state(root: Path) -> dict[str, Any]:
    try:
        return json.loads((root / STATE).read_text())
    except (OSError, ValueError):
        return {}


def _folder_provenance(folder: Path) -> tuple[float, str | None]:
    """A finished run folder's wall time (its config.json's creation to its completion marker, 0 if
    unknown) and the commit it ran on: what a stage records when the process that ran it was stopped
    after the stage finished but before it was recorded."""
    try:
        cfg = json.loads((folder / CONFIG_NAME).read_text())
    except (OSError, ValueError):
        return 0.0, None
    commit = cfg.get("git_commit") if isinstance(cfg, dict) else None
    try:
        finished = (read_marker(folder) or {})["updated_utc"]
        wall = (datetime.fromisoformat(finished) - datetime.fromisoformat(cfg["created_utc"])).total_seconds()
    except (ValueError, KeyError, TypeError):
        wall = 0.0
    return max(wall, 0.0), commit if isinstance(commit, str) else None


def _save_state(root: Path, state: dict[str, Any]) -> None:
    atomic_write_text(root / STATE, json.dumps(state, indent=2) + "\n")


def _command(stage: Stage, folder: Path, progress: bool) -> list[str]:
    argv = list(stage.argv)
    if stage.terrain is not None:
        terrain = str(terrain_path(folder.parent, stage))
        argv = [a.replace("{terrain}", terrain) for a in argv]
    argv += ["--out", str(folder)]
    if stage.argv[0] in ("sweep", "reach", "calibrate"):
        argv.append("--progress" if progress else "--no-progress")
    return argv


CHUNKED = ("sweep", "reach")  # the commands that spread their own chunks over a cluster


def _ray_options(ray: RaySpec) -> list[str]:
    return ["--ray", ray.address, "--ray-cpus", str(ray.cpus), "--ray-retries", str(ray.retries)]


def run_stage(stage: Stage, root: Path, progress: bool, run_command: Callable[[list[str]], Any],
              ray: RaySpec | None = None) -> float:
    """Run (or resume) one stage with its own command, through ``run_command`` (the CLI's
    ``main``: the command as a user types it; with ``ray``: its chunks on the cluster it is
    connected to); returns its wall time [s]."""
    folder = root / stage.name
    if stage.terrain is not None:
        terrain_file(root, stage)
    argv = _command(stage, folder, progress)
    if ray is not None and ray.enabled and stage.argv[0] in CHUNKED:
        argv += _ray_options(ray)
    marker = read_marker(folder) if folder.exists() else None
    if marker is not None and stage.argv[0] in ("calibrate", "court-trace") and (folder / CONFIG_NAME).is_file():
        argv.append("--overwrite")  # these commands do not resume: a partial run starts again
    t0 = time.perf_counter()
    try:
        run_command(argv)
    except SystemExit as exc:
        if exc.code:
            raise InputError(f"stage {stage.name} failed: `snakenav {' '.join(argv)}` exited with status "
                             f"{exc.code} (its error is above); rerun snakenav reproduce to resume") from None
    return time.perf_counter() - t0


def _remote_argv(stage: Stage) -> list[str]:
    """The stage's command without its ``--out`` (a Ray worker writes into a scratch folder)."""
    argv = _command(stage, Path("."), False)
    i = argv.index("--out")
    return argv[:i] + argv[i + 2:]


def stage_files(argv: list[str], run_command: Callable[[list[str]], Any], bar=None) -> dict[str, Any]:
    """Run ``snakenav ARGV --out SCRATCH`` through ``run_command`` (a Ray task's work: one whole
    stage) and return the run folder's files (relative path -> bytes) with the wall time [s]."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="snakenav-stage-") as tmp:
        out = Path(tmp) / "run"
        try:
            run_command([*argv, "--out", str(out)])
        except SystemExit as exc:
            if exc.code:
                raise InputError(f"`snakenav {' '.join(argv)}` exited with status {exc.code} on a Ray worker "
                                 f"(its error is in the worker's log above)") from None
        files = {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
                 if p.is_file() and p.name != LOCK_NAME}
    return {"files": files, "wall_s": time.perf_counter() - t0}


def _write_stage_folder(folder: Path, files: dict[str, bytes]) -> None:
    """A stage's files from a Ray worker, written as the folder its command would have written
    here (its config's ``out`` says this folder, not the worker's scratch one)."""
    shutil.rmtree(folder, ignore_errors=True)  # an interrupted earlier try (these commands do not resume)
    for rel, data in files.items():
        if rel == MARKER_NAME:
            continue  # last: the folder counts as complete only once every file is in place
        if rel == CONFIG_NAME:
            record = json.loads(data)
            # the worker's scratch folder was recorded relative to itself; this folder is recorded as given
            record[RELATIVE_PATHS] = [k for k in record.get(RELATIVE_PATHS, []) if k != ["config", "out"]]
            record.get("config", {})["out"] = str(folder)
            data = (json.dumps(relative_record(record, folder), indent=2) + "\n").encode()
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(folder / rel, data)
    if MARKER_NAME in files:
        atomic_write_bytes(folder / MARKER_NAME, files[MARKER_NAME])


def reproduce(config: ReproduceConfig, run_command: Callable[[list[str]], Any]) -> Path:
    """Run (or resume) the stages of ``config`` into its ``--out`` folder, each through
    ``run_command`` (the CLI's ``main``), and write the report; returns the folder."""
    root = check_out_path(config.out)
    with cluster_session(config.ray, "reproduce") as cluster:  # before any file: an unreachable cluster writes nothing
        return _reproduce(config, root, run_command, cluster)


def _reproduce(config: ReproduceConfig, root: Path, run_command: Callable[[list[str]], Any], cluster=None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    state = _load_state(root)
    if state.get("scale") not in (None, config.scale):
        raise RunFolderExists(f"{str(root)!r} holds a reproduction at scale {state['scale']!r}, not "
                              f"{config.scale!r}; choose another --out")
    state.setdefault("scale", config.scale)
    state.setdefault("stages", {})
    todo = stages(config.scale)
    chosen = [s for s in todo if not config.only or s.name in config.only]

    def record(stage: Stage, wall: float, commit: str | None = None) -> None:
        prev = state["stages"].get(stage.name, {})
        # the command as run inside the reproduction folder: its paths are relative to it
        state["stages"][stage.name] = {"command": "snakenav " + " ".join(_command(stage, Path(stage.name), False)),
                                       "wall_s": prev.get("wall_s", 0.0) + wall, "figure": stage.figure,
                                       "commit": commit or git_commit(), "machine": _machine(),
                                       "finished": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
        _save_state(root, state)

    sent, batch = {}, None
    for k, stage in enumerate(chosen, 1):
        folder = root / stage.name
        cmd = "snakenav " + " ".join(_command(stage, folder, False))
        if run_is_complete(folder):
            print(f"[{k}/{len(chosen)}] {stage.name}: done ({folder})", file=sys.stderr)
            if stage.name not in state["stages"]:  # killed after the stage finished, before it was recorded
                record(stage, *_folder_provenance(folder))
        elif cluster is not None and stage.argv[0] not in CHUNKED:
            print(f"[{k}/{len(chosen)}] {stage.name} (Figure {stage.figure}): {cmd}  (one Ray task)", file=sys.stderr)
            sent[stage.name] = stage
    try:
        if sent:  # the whole stages go out first and run beside the chunked stages below
            batch = cluster.submit(stage_files, {}, [(name, {"argv": _remote_argv(s), "run_command": run_command}, 0.0) for name, s in sent.items()],
                                   what="stage")
        for k, stage in enumerate(chosen, 1):
            folder = root / stage.name
            if stage.name in sent or run_is_complete(folder):
                continue
            cmd = "snakenav " + " ".join(_command(stage, folder, False))
            print(f"[{k}/{len(chosen)}] {stage.name} (Figure {stage.figure}): {cmd}  (about "
                  f"{max(stage.estimate_s / 60, 0.1):.1f} min on 2 cores{', chunks on Ray' if cluster else ''})",
                  file=sys.stderr, flush=True)
            record(stage, run_stage(stage, root, config.progress, run_command, config.ray))
        if batch is not None:
            def done(name: str, res: dict[str, Any]) -> None:
                _write_stage_folder(root / name, res["files"])
                record(sent[name], res["wall_s"])
                print(f"{name}: done on Ray ({root / name})", file=sys.stderr)

            batch.wait(done)
    finally:
        if batch is not None:
            batch.cancel()
    write_report(root, config.scale, todo, state)
    if config.publish is not None:
        publish_report(root, Path(config.publish), todo)
    return root


FIGURES = ("sweep.png", "heatmap.png", "heatmap-min-distance.png", "trace.png")  # a stage's figures, if made


def _figures(root: Path, todo: list[Stage]) -> list[tuple[Stage, str]]:
    return [(stage, name) for stage in todo for name in FIGURES if (root / stage.name / name).is_file()]


def publish_report(root: Path, dest: Path, todo: list[Stage]) -> Path:
    """Copy ``root``'s report and the stages' figures (same relative paths, so report.md's image
    links hold) into ``dest`` (another folder: ReproduceConfig checks it); the stages' raw data
    stay in ``root``."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("report.md", "report.html", STATE):
        atomic_copy(root / name, dest / name)
    for stage, name in _figures(root, todo):
        (dest / stage.name).mkdir(exist_ok=True)
        atomic_copy(root / stage.name / name, dest / stage.name / name)
    return dest


# ---- the report ----------------------------------------------------------------------------------
def paper_numbers() -> dict[str, Any]:
    return json.loads(files("snakenav").joinpath("data").joinpath("paper.json").read_text())


def _fmt(v, unit):
    if v is None:
        return "—"
    return f"{v:.1f} %" if unit == "%" else f"{v:.3f} {unit}"


def collect(root: Path, todo: list[Stage], state: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per headline number: paper, ours, protocol, difference, stage, wall time."""
    paper = paper_numbers()["results"]
    rows: list[dict[str, Any]] = []
    seen = set()
    for stage in todo:
        folder = root / stage.name
        done = run_is_complete(folder)
        got = stage.rows(folder) if done else []
        info = state.get("stages", {}).get(stage.name, {})
        for r in got:
            p = paper.get(r.get("paper_key") or r["key"]) or paper.get(stage.name.rsplit("-", 1)[0], {})
            diff = (r["ours"] - p["value"]) if p.get("value") is not None and r["ours"] is not None else None
            rows.append({**r, "stage": stage.name, "figure": stage.figure, "paper": p.get("paper", "—"),
                         "paper_protocol": p.get("protocol", ""), "difference": diff,
                         "wall_s": info.get("wall_s"), "command": info.get("command")})
            seen.add(stage.name)
        if not done:
            p = paper.get(stage.name) or paper.get(stage.name.rsplit("-", 1)[0], {})
            rows.append({"key": stage.name, "stage": stage.name, "figure": stage.figure, "ours": None, "unit": "",
                         "paper": p.get("paper", "—"), "paper_protocol": p.get("protocol", ""),
                         "detail": "not run yet", "protocol": "", "difference": None, "wall_s": None,
                         "command": info.get("command")})
    names = {s.name for s in todo}
    if "complex-combined" not in names:  # a scale without the complex terrain (smoke)
        for key in ("complex-within-1L", "complex-reached"):
            p = paper[key]
            rows.append({"key": key, "stage": "—", "figure": p["figure"], "ours": None, "unit": p["unit"],
                         "paper": p["paper"], "detail": "not run at this scale", "protocol": "",
                         "paper_protocol": p["protocol"], "difference": None, "wall_s": None, "command": None})
    return rows


def _machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores"


def relative_to_folder(text: str, root: Path) -> str:
    """``text`` with ``root``'s absolute path written relative to ``root`` (``ROOT/x`` -> ``x``,
    ``ROOT`` -> ``.``): what a report states stays true when the folder is moved or published.
    Commands recorded by an older snakenav held absolute paths."""
    for prefix in sorted({str(root), str(root.resolve()), str(root.absolute())}, key=len, reverse=True):
        text = text.replace(prefix + "/", "")
        text = " ".join("." if word == prefix else word for word in text.split(" "))
    return text


SIDE_BY_SIDE = (  # experiment, paper key, (the paper's controller in our model, its name), the policy trained there, the navigator
    ("flat anisotropic ground (2c-d)", "flat-anisotropic", ("flat-anisotropic", "flat policy"), "flat-anisotropic",
     "navigator-flat-anisotropic"),
    ("flat isotropic ground (2e-f)", "flat-isotropic", ("flat-isotropic", "flat policy"), "flat-isotropic",
     "navigator-flat-isotropic"),
    *((f"court {c} ({'3c' if c == 'I' else '3e'})", "court-I-switch" if c == "I" else f"court-{c}",
       (f"court-{c}-switch", "switch"), f"court-{c}-fresh", f"navigator-court-{c}") for c in ("I", "II", "III", "IV")),
    ("asphalt (4d)", "asphalt-head-raising", ("asphalt-head-raising", "head raising"), "asphalt-trained",
     "navigator-asphalt"),
    ("complex terrain, reached (5e)", "complex-reached", ("complex-reached", "combined"), "complex-trained-reached",
     "navigator-complex-reached"),
    ("complex terrain, within 1 L (5e)", "complex-within-1L", ("complex-within-1L", "combined"),
     "complex-trained-within-1L", "navigator-complex-within-1L"),
)


def _side_by_side(rows: list[dict[str, Any]], todo: list[Stage]) -> list[str]:
    """The learned policies' table: for every experiment of Figures 2-5 the paper's number, the paper's
    controller in our model, the policy trained on that ground alone and the navigator (only when
    a learned policy's stage is among the stages)."""
    if not any(s.name.startswith(NAVIGATOR) or s.name.endswith("-trained") for s in todo):
        return []
    paper = paper_numbers()["results"]
    got = {r["key"]: r for r in rows if r.get("ours") is not None}

    def cell(key, name=None):
        r = got.get(key)
        return "—" if r is None else _fmt(r["ours"], r["unit"]) + (f" ({name})" if name else "")

    out = ["", "## The learned policies beside the paper's controllers", "",
           "| experiment | paper | the paper's controller, ours | the policy trained there | the navigator |",
           "|---|---|---|---|---|"]
    for what, paper_key, (controller, name), single, nav in SIDE_BY_SIDE:
        out.append(f"| {what} | {paper.get(paper_key, {}).get('paper', '—')} | {cell(controller, name)} | "
                   f"{cell(single)} | {cell(nav)} |")
    return out


def write_report(root: Path, scale: str, todo: list[Stage], state: dict[str, Any]) -> Path:
    rows = collect(root, todo, state)
    cal = load_calibration()
    commit = git_commit()
    ran_at = sorted({s.get("commit", "not recorded") for s in state.get("stages", {}).values()} - {commit})
    head = [f"# snakenav reproduction of the paper ({scale} scale)", "",
            f"- snakenav {package_version()}, report written at commit `{commit}`; machine: {_machine()}"
            + (f" (some stages ran at other commits: {', '.join(f'`{c}`' for c in ran_at)}; see Commands)"
               if ran_at else ""),
            f"- calibration: the shipped one (H_i {cal.H_i:.4f} N, H_s {cal.H_s:.4f} N, H_r {cal.H_r:.4f} N; "
            f"rule: {cal.thresholds.get('rule', 'open-loop sweep')})",
            f"- paper numbers: `snakenav/data/paper.json` ({paper_numbers()['source']})",
            f"- rerun, inside this folder: `snakenav reproduce --scale {scale} --out .` (finished stages are not "
            "redone; the commands below are relative to this folder too)", "",
            "| figure | result | paper | ours | difference | protocol (ours) | paper's protocol | stage | wall time |",
            "|---|---|---|---|---|---|---|---|---|"]
    body = []
    for r in rows:
        diff = "—" if r["difference"] is None else (f"{r['difference']:+.1f} points" if r["unit"] == "%"
                                                      else f"{r['difference']:+.3f} {r['unit']}")
        ours = _fmt(r["ours"], r["unit"]) + (f" ({r['detail']})" if r.get("detail") else "")
        wall = "—" if r["wall_s"] is None else f"{r['wall_s'] / 60:.1f} min"
        body.append(f"| {r['figure']} | {r['key']} | {r['paper']} | {ours} | {diff} | {r['protocol']} | "
                    f"{r['paper_protocol'] if 'paper_protocol' in r else ''} | {r['stage']} | {wall} |")
    side = _side_by_side(rows, todo)
    commands = side + ["", "## Commands", ""] + [
        f"- {name}: `{relative_to_folder(s['command'], root)}` ({s['wall_s'] / 60:.1f} min"
        + (f"; commit `{s['commit'][:12]}`, {s.get('machine', 'machine not recorded')}, {s.get('finished', '')}"
           if "commit" in s else "; commit and machine not recorded") + ")"
        for name, s in state.get("stages", {}).items()]
    notes = ["", "## Protocol differences", "",
             "- PPO budget: the shipped policies were trained for 196 608 steps (the paper: 10 M); their "
             "model cards give the training command and wall time.",
             "- Grids: `full` runs court I at 41 x 41 (the paper 81 x 81) and courts II-IV at 17 x 17; `quick` and "
             "`smoke` use the small grids in the protocol column.",
             "- Thresholds: the paper takes H_s as the mean of the two homogeneous H1 levels; ours are calibrated on "
             "the closed-loop H1 of the shipped policies (docs/sensing.md)."]
    figures = ["", "## Figures", ""] + [f"![{stage.name} (Figure {stage.figure}): {name}]({stage.name}/{name})"
                                         for stage, name in _figures(root, todo)]
    md = "\n".join(head + body + commands + notes + figures) + "\n"
    atomic_write_text(root / "report.md", md)
    atomic_write_text(root / "report.html", _html(root, head, rows, body, commands + notes, todo))
    return root / "report.md"


def _html(root: Path, head, rows, body, tail, todo) -> str:
    def cells(line):
        return [html.escape(c.strip()).replace("`", "") for c in line.strip().strip("|").split("|")]

    out = ["<!doctype html><html><head><meta charset='utf-8'><title>snakenav reproduction</title>",
           "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto}table{border-collapse:collapse}"
           "td,th{border:1px solid #ccc;padding:4px 8px;font-size:13px}img{max-width:560px;margin:6px}</style>"
           "</head><body>", f"<h1>{html.escape(head[0].lstrip('# '))}</h1><ul>"]
    out += [f"<li>{html.escape(x.lstrip('- '))}</li>" for x in head[2:6] if x]
    out.append("</ul><table><tr>" + "".join(f"<th>{c}</th>" for c in cells(head[7])) + "</tr>")
    out += ["<tr>" + "".join(f"<td>{c}</td>" for c in cells(line)) + "</tr>" for line in body]
    out.append("</table><h2>Figures</h2>")
    for stage, name in _figures(root, todo):
        data = base64.b64encode((root / stage.name / name).read_bytes()).decode()
        out.append(f"<figure><img alt='{stage.name}' src='data:image/png;base64,{data}'>"
                   f"<figcaption>{html.escape(stage.name)} (Figure {stage.figure}): {name}</figcaption></figure>")
    out += [f"<p>{html.escape(x.lstrip('#- '))}</p>" for x in tail if x.strip()]
    out.append("</body></html>")
    return "\n".join(out) + "\n"


__all__ = ["ReproduceConfig", "reproduce", "stages", "collect", "write_report", "paper_numbers"]
