"""Property-based tests (hypothesis): random values for every CLI option of every command,
random and garbled mesh files, random policy, calibration and checkpoint files.

Each case must be refused cleanly (exit status 2, the last line ``snakenav CMD: error: ...``,
no traceback) or run correctly (status 0; status 3 with a last line ``snakenav CMD: failed: ...``
when the engine flagged every snake), within a time limit (no hang).  Real runs are kept
small by the base command line of each command and by a tight compute limit
(``run_folders.LIMITS["max_hours"]``), so a random value that asks for a long job is refused by the
limit check, which is itself under test.  ``SNAKENAV_FUZZ_EXAMPLES`` scales the example counts
(the `slow` campaign in docs/reliability.md used 10x); ``SNAKENAV_FUZZ_REPORT=FILE`` appends
the tallies as JSON lines.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import struct
import tempfile
import zipfile
from collections import Counter
from pathlib import Path

import hypothesis  # noqa: E402,F401 -- a test dependency (pyproject [test]): a missing one fails, not skips
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from snakenav import run_folders  # noqa: E402
from snakenav.cli import SUBCOMMANDS, build_parser, main  # noqa: E402

SCALE = float(os.environ.get("SNAKENAV_FUZZ_EXAMPLES", "1"))
HANG_S = 120
TALLY: Counter = Counter()


def _examples(n: int) -> int:
    return max(1, int(n * SCALE))


def fuzz(n: int):
    return settings(deadline=None, max_examples=_examples(n), derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))


FUZZ = fuzz(150)


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang(f"no answer within {HANG_S} s")


def run_cli(argv: list[str]) -> tuple[int, str]:
    """(exit status, stderr) of ``snakenav ARGV`` in-process, with a hang alarm."""
    err = io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                rc = main(argv)
            except SystemExit as exc:
                rc = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return rc, err.getvalue()


def check_clean(argv: list[str], rc, err: str, kind: str) -> None:
    """A clean refusal or a correct run; tallies the outcome."""
    assert "Traceback" not in err, (argv, err)
    assert rc in (0, 2, 3), (argv, rc, err)
    if rc == 3:  # a run whose every snake was flagged (an extreme value of a physical option): one line says so
        lines = [x for x in err.replace("\r", "\n").splitlines() if x.strip()]
        assert lines and lines[-1].startswith("snakenav") and ": failed: " in lines[-1], (argv, err)
        TALLY[f"{kind}:ran"] += 1
    elif rc == 2:
        lines = [x for x in err.replace("\r", "\n").splitlines() if x.strip()]
        assert lines and lines[-1].startswith("snakenav") and ": error: " in lines[-1], (argv, err)
        assert "internal error" not in lines[-1], (argv, lines[-1])
        TALLY[f"{kind}:refused"] += 1
    else:
        TALLY[f"{kind}:ran"] += 1


@pytest.fixture(scope="module")
def workdir():
    """A scratch folder holding the fixtures (a reach run, a mesh) and the fuzzed outputs."""
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        old = os.getcwd()
        os.chdir(root)
        saved = dict(run_folders.LIMITS)
        cache = os.environ.get("SNAKENAV_TERRAIN_CACHE")
        os.environ["SNAKENAV_TERRAIN_CACHE"] = str(root / "tcache")  # tune-reflex's generated asphalt
        try:
            assert main(["reach", "--policy", "steer", "--grid", "2", "--time", "2", "--out", "reach",
                         "--no-progress", "--record-bodies", "5"]) == 0
            assert main(["terrain", "generate", "asphalt", "--size", "0.3", "--out", "mesh.obj"]) == 0
            shutil.copy(Path(__file__).resolve().parents[1] / "data" / "sb3-policies" / "anisotropic-ppo.zip", root / "sb3.zip")
            yield root
        finally:
            run_folders.LIMITS.clear()
            run_folders.LIMITS.update(saved)
            os.chdir(old)
            if cache is None:
                os.environ.pop("SNAKENAV_TERRAIN_CACHE", None)
            else:
                os.environ["SNAKENAV_TERRAIN_CACHE"] = cache
            if os.environ.get("SNAKENAV_FUZZ_REPORT"):
                with open(os.environ["SNAKENAV_FUZZ_REPORT"], "a") as fh:
                    fh.write(json.dumps(dict(TALLY)) + "\n")


# ---- every option of every command -----------------------------------------------------------
# the smallest real run of each command; a fuzzed option is appended (argparse keeps the last value)
BASE = {
    "simulate": ["--time", "0.1", "--no-progress", "--out", "out/sim"],
    "reach": ["--policy", "steer", "--grid", "2", "--time", "2", "--no-progress", "--out", "out/reach"],
    "sweep": ["--phases", "2", "--time", "2", "--window", "1", "--frictions", "anisotropic", "--no-progress",
              "--out", "out/sweep"],
    "train": ["--algo", "ppo", "--total-steps", "8", "--n-envs", "2", "--n-steps", "4", "--batch-size", "8", "--n-epochs", "1",
              "--time-limit", "2", "--no-progress", "--out", "out/train"],
    "bench": ["--snakes", "2", "--n-elem", "10", "--sim-time", "0.01", "--json"],
    "compile": ["--precision", "float64", "--ground", "plane"],
    "demo": ["--time", "0.1", "--reach-grid", "2", "--no-progress", "--out", "out/demo"],
    "calibrate": ["--seeds", "1", "--targets", "1", "--periods", "2", "--warmup", "1", "--no-progress",
                  "--out", "out/cal"],
    "sensing-check": ["--seeds", "1", "--targets", "1", "--periods", "2", "--warmup", "1", "--step-targets", "0",
                      "--no-progress", "--json"],
    "court-trace": ["--time", "2", "--out", "out/trace"],
    "reproduce": ["--scale", "smoke", "--only", "calibrate", "--out", "out/repro"],
    "court-compare": ["reach", "--out", "out/compare.png"],
    "tune-reflex": ["--trials", "1", "--grid", "1", "--time", "2", "--plane-grid", "1", "--plane-time", "2", "--seeds",
                    "100", "--startup-trials", "0", "--triggers", "h1", "--terrain-size", "4", "--terrain-resolution",
                    "0.05", "--no-progress", "--out", "out/tune"],
    "view": ["reach", "--out", "out/view.html"],
    "video": ["reach", "--out", "out/run.mp4", "--size", "64", "64", "--fps", "2"],
    "terrain generate": ["asphalt", "--size", "0.3", "--out", "out/t.obj"],
    "terrain show": ["court-I", "--pixels", "16", "--out", "out/show.png"],
    "terrain info": ["mesh.obj", "--json"],
    "policy import": ["sb3.zip", "--out", "out/imported.zip"],
    "policy export": ["anisotropic", "--out", "out/exported.zip"],
    "policy info": ["anisotropic"],
}


def _options() -> list[tuple[str, str, bool]]:
    """(command, option, takes a value) for every option of every command."""
    import argparse

    out = []
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        inner = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        targets = {f"{name} {k}": q for k, q in inner[0].choices.items()} if inner else {name: p}
        for cmd, q in targets.items():
            for a in q._actions:
                if not a.option_strings or a.dest in ("help", "_debug", "_allow_large"):
                    continue
                out.append((cmd, a.option_strings[-1] if a.nargs == 0 else a.option_strings[0], a.nargs != 0))
    return out


OPTIONS = _options()
SPECIAL = ["", " ", "none", "None", "-1", "0", "1", "2", "0.5", "1e308", "-1e308", "nan", "inf", "-inf", "1e-300",
           "/proc/x", "/dev/null", "court-IX", "court-II", "anisotropic", "isotropic", "switch", "steer", "mesh.obj",
           "reach", "--", "-x", "3 4", "\u00e9", "\x00", "9" * 40, "0x10", "1_000"]
VALUES = st.one_of(st.sampled_from(SPECIAL), st.integers(-10 ** 12, 10 ** 12).map(str),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=10))


def test_every_command_and_option_is_covered():
    commands = {c for c, _, _ in OPTIONS}
    assert commands == set(BASE), commands ^ set(BASE)
    assert set(SUBCOMMANDS) <= {c.split()[0] for c in commands}
    assert len(OPTIONS) > 150


@pytest.mark.slow
@FUZZ
@given(pick=st.sampled_from(OPTIONS), values=st.lists(VALUES, min_size=1, max_size=3))
def test_random_option_values_are_refused_cleanly_or_run(workdir, pick, values):
    cmd, option, takes = pick
    run_folders.LIMITS["max_hours"] = 2e-4  # about 8e6 element-steps on 2 cores: seconds at most
    argv = cmd.split() + BASE[cmd] + ([option] + (values if takes else []))
    rc, err = run_cli(argv)
    check_clean(argv, rc, err, "option")


# ---- mesh files ------------------------------------------------------------------------------
def _valid_mesh_bytes(kind: str, z: np.ndarray) -> bytes:
    ny, nx = z.shape
    xs, ys = np.meshgrid(np.linspace(0, 0.1 * (nx - 1), nx), np.linspace(0, 0.1 * (ny - 1), ny))
    v = np.column_stack([xs.ravel(), ys.ravel(), z.ravel()])
    f = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            f += [(a, a + 1, a + nx + 1), (a, a + nx + 1, a + nx)]
    f = np.asarray(f)
    if kind == "obj":
        return ("".join(f"v {x!r} {y!r} {w!r}\n" for x, y, w in v.tolist()) +
                "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)).encode()
    if kind == "ply":
        head = (f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
                f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        return (head + "".join(f"{x} {y} {w}\n" for x, y, w in v.tolist()) +
                "".join(f"3 {a} {b} {c}\n" for a, b, c in f)).encode()
    tri = v[f].astype("<f4")
    out = b"\0" * 80 + struct.pack("<I", len(f))
    for t in tri:
        out += struct.pack("<3f", 0, 0, 1) + t.tobytes() + b"\0\0"
    return out


MESHES = st.tuples(st.sampled_from(["obj", "ply", "stl"]), st.integers(2, 6), st.integers(2, 6),
                   st.floats(-1.0, 1.0), st.integers(0, 2 ** 31))


@FUZZ
@given(mesh=MESHES)
def test_random_valid_meshes_load_with_all_their_faces(workdir, mesh):
    from snakenav.ground.mesh import load_mesh

    kind, nx, ny, amp, seed = mesh
    z = amp * 0.05 * np.random.default_rng(seed).random((ny, nx))
    path = workdir / f"valid.{kind}"
    path.write_bytes(_valid_mesh_bytes(kind, z))
    m = load_mesh(path)
    assert m.n_faces == 2 * (nx - 1) * (ny - 1)
    rc, err = run_cli(["terrain", "info", str(path), "--json"])
    check_clean([str(path)], rc, err, "mesh-valid")
    assert rc == 0, err


@FUZZ
@given(mesh=MESHES, edits=st.lists(st.tuples(st.floats(0, 1), st.sampled_from(["flip", "drop", "insert", "cut"]),
                                            st.binary(min_size=1, max_size=8)), min_size=1, max_size=6),
       raw=st.one_of(st.none(), st.binary(max_size=400)))
def test_garbled_and_random_mesh_bytes_are_refused_cleanly_or_load(workdir, mesh, edits, raw):
    kind = mesh[0]
    data = bytearray(_valid_mesh_bytes(kind, np.zeros((mesh[2], mesh[1]))) if raw is None else raw)
    for where, op, blob in edits:
        i = int(where * len(data))
        if op == "flip" and data:
            data[min(i, len(data) - 1)] ^= 0xFF
        elif op == "drop":
            del data[i:i + len(blob)]
        elif op == "insert":
            data[i:i] = blob
        elif op == "cut":
            del data[i:]
    path = workdir / f"garbled.{kind}"
    path.write_bytes(bytes(data))
    rc, err = run_cli(["terrain", "info", str(path)])
    check_clean([str(path)], rc, err, "mesh-garbled")


# ---- policy, calibration and checkpoint files ------------------------------------------------
def _zip_with(entries: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for k, v in entries.items():
            zf.writestr(k, v)
    return buf.getvalue()


@fuzz(100)
@given(content=st.one_of(st.binary(max_size=300),
                         st.dictionaries(st.sampled_from(["data", "policy.pth", "pytorch_variables.pth",
                                                          "_stable_baselines3_version", "system_info.txt", "x"]),
                                         st.binary(max_size=60), max_size=5).map(_zip_with)))
def test_random_policy_files_are_refused_cleanly(workdir, content):
    path = workdir / "policy.zip"
    path.write_bytes(content)
    argv = ["reach", "--policy", str(path), "--grid", "2", "--time", "2", "--no-progress", "--out", "out/p"]
    rc, err = run_cli(argv)
    check_clean(argv, rc, err, "policy")
    assert rc == 2


def _calibration_variants():
    from snakenav.calibration import load_calibration

    good = load_calibration().to_dict()

    def mutate(edits):
        d = json.loads(json.dumps(good))
        for path, value in edits:
            node = d
            keys = path.split(".")
            for k in keys[:-1]:
                node = node.get(k, {}) if isinstance(node, dict) else {}
            if isinstance(node, dict):
                node[keys[-1]] = value
        return json.dumps(d)

    leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True), st.text(max_size=5),
                     st.lists(st.floats(allow_nan=True), max_size=3))
    paths = st.sampled_from(["format", "H_s", "H_r", "H_i", "snake", "sensing", "fingerprint", "remap",
                             "remap.anisotropic", "thresholds", "snake.length", "fingerprint.snake", "version"])
    return st.one_of(st.text(max_size=50), st.lists(st.tuples(paths, leaf), min_size=1, max_size=4).map(mutate))


@pytest.mark.slow
@fuzz(100)
@given(text=_calibration_variants())
def test_random_calibration_files_are_refused_cleanly_or_used(workdir, text):
    path = workdir / "calibration.json"
    path.write_text(text)
    run_folders.LIMITS["max_hours"] = 2e-4
    argv = ["sensing-check", "--calibration", str(path)] + BASE["sensing-check"]
    rc, err = run_cli(argv)
    check_clean(argv, rc, err, "calibration")


@pytest.fixture(scope="module")
def train_run(workdir):
    pytest.importorskip("stable_baselines3")
    assert main(["train"] + BASE["train"][:-2] + ["--checkpoint-every", "8", "--total-steps", "16",
                                                  "--out", "train-base"]) == 0
    return workdir / "train-base"


@pytest.mark.slow
@fuzz(25)
@given(victim=st.sampled_from(["policy.safetensors", "optimizer.pt", "rng.json", "vecnormalize.npz", "state.json",
                               "checkpoint.json", "latest"]),
       content=st.binary(max_size=200), which=st.sampled_from(["newest", "all"]))
def test_random_checkpoint_files_resume_from_an_intact_one_or_are_refused(workdir, train_run, victim, content, which):
    import shutil

    run = workdir / "train-fuzz"
    shutil.rmtree(run, ignore_errors=True)
    shutil.copytree(train_run, run)
    ckpts = sorted((run / "checkpoints").glob("step-*"), reverse=True)
    for c in ckpts[:1] if which == "newest" else ckpts:
        target = c / victim if victim != "latest" else run / "checkpoints" / "latest"
        target.write_bytes(content)
    argv = ["train", "--resume", str(run), "--total-steps", "24", "--no-progress"]
    rc, err = run_cli(argv)
    check_clean(argv, rc, err, "checkpoint")
    if which == "newest" or victim == "latest":
        assert rc == 0, err  # an intact older checkpoint is left (or the pointer file is not used)
        assert (run / "policy.zip").is_file()
