"""Regression tests of the second adversarial run's defects (issue 29, item 6): files left cut on a
full disk, debris that blocks a folder, a resume hint toward data loss, tracebacks and internal
errors on extreme values, silently different results, all-flagged runs that looked fine, and
Ray faults.

Commands run through ``snakenav.cli.main`` as a user would.  A full disk is simulated by
making the writes into snakenav's temporary files raise ``OSError(ENOSPC)`` once a byte budget
is spent (after writing what fits, as a real disk does).
"""

from __future__ import annotations

import ast
import errno
import os
import re
import sys
from pathlib import Path

import pytest

from snakenav import run_folders
from snakenav.cli import main

SRC = Path(run_folders.__file__).resolve().parent


def cli(capsys, *argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``snakenav ARGV``; argparse usage errors count as status 2."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def one_line(err: str) -> str:
    """The one error line of ``err`` (progress and information lines before it aside)."""
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith(("snakenav: loading", "snakenav: engine ready", "\r"))]
    assert "Traceback" not in err, err
    assert lines and sum("error:" in x for x in lines) == 1 and "error:" in lines[-1], err
    return lines[-1]


def refused(capsys, *argv, match: str = "", status: int = 2) -> str:
    rc, _, err = cli(capsys, *argv)
    line = one_line(err)
    assert rc == status, err
    assert "internal error" not in line, line
    assert match in line, line
    return line


def debris(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if ".tmp-" in p.name]


pytestmark = pytest.mark.usefixtures("restore_limits")  # tests/conftest.py


# ---- every file goes through the atomic path ---------------------------------------------------
# calls that write a file; numpy's array .copy() and the like are not in the list
WRITERS = {"write_text", "write_bytes", "savefig", "save", "savez", "savez_compressed", "tofile", "dump",
           "copyfile", "copy2", "copyfileobj", "move", "write_frames", "export", "to_csv", "imwrite"}
# (file, function, call): why it may write outside run_folders's atomic helpers
ALLOWED = {
    ("run_folders.py", "lock_run_folder", "open('a+')"): "the lock file: holds only the pid, never read as a result",
    ("rl/train_monitor.py", "log_segment", ".open('a')"): "append-only log of training segments, one line per write",
    ("rl/checkpoint_files.py", "write_checkpoint_files", ".save()"): (
        "files of one checkpoint inside the temporary folder that save_checkpoint renames into place"),
    ("rl/checkpoint_files.py", "write_checkpoint_files", ".savez()"): "the same temporary checkpoint folder",
    ("rl/checkpoint_files.py", "write_checkpoint_files", ".write_text()"): "the same temporary checkpoint folder",
    ("experiments/sensing_check.py", "calibrate_closed_loop", ".save()"): "Calibration.save: atomic_write_text",
    ("experiments/sweep.py", "_run_sweep", ".save()"): "Calibration.save: atomic_write_text",
    ("experiments/simulate.py", "run_simulate", ".save()"): "BodyRecorder.save: run_folders.write_npz",
    ("rl/recording.py", "record_reach_bodies", ".save()"): "BodyRecorder.save: run_folders.write_npz",
}


def _mode(call: ast.Call, pos: int) -> str | None:
    m = call.args[pos] if len(call.args) > pos else next((k.value for k in call.keywords if k.arg == "mode"), None)
    return m.value if isinstance(m, ast.Constant) and isinstance(m.value, str) else None


class _Writes(ast.NodeVisitor):
    """The calls of a module that write a file, with their function, except those into a handle of
    ``atomic_file``, an in-memory buffer (``io.BytesIO``) or a ``run_folders.temporary_path`` (a temporary
    file or folder renamed into place; the lock and the CLI's failure path remove it)."""

    def __init__(self, rel: str):
        self.rel, self.found, self.stack = rel, [], [("<module>", set())]

    def visit_FunctionDef(self, node):
        safe = set(self.stack[-1][1])  # a closure writes through its outer function's handles
        for n in ast.walk(node):
            if isinstance(n, ast.Assign) and isinstance(n.value, ast.Call):
                called = getattr(n.value.func, "id", getattr(n.value.func, "attr", None))
                if called in ("BytesIO", "StringIO", "temporary_path"):
                    safe.update(t.id for t in n.targets if isinstance(t, ast.Name))
        for n in ast.walk(node):
            if isinstance(n, ast.With):
                for item in n.items:
                    c = item.context_expr
                    # `with atomic_file(p) as fh`, or a file opened under a temporary path
                    if isinstance(c, ast.Call) and isinstance(item.optional_vars, ast.Name) and (
                            getattr(c.func, "id", getattr(c.func, "attr", None)) == "atomic_file"
                            or {x.id for x in ast.walk(c) if isinstance(x, ast.Name)} & safe):
                        safe.add(item.optional_vars.id)
        self.stack.append((node.name, safe))
        self.generic_visit(node)
        self.stack.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_Call(self, call):
        f = call.func
        name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
        hit = None
        if name == "open":
            m = _mode(call, 1 if isinstance(f, ast.Name) else 0)
            if m and set(m) & set("wax+"):
                hit = f"{'' if isinstance(f, ast.Name) else '.'}open({m!r})"
        elif isinstance(f, ast.Attribute) and name in WRITERS:
            hit = f".{name}()"
        if hit:
            safe = self.stack[-1][1]
            names = {n.id for part in [f] + call.args + [k.value for k in call.keywords] for n in ast.walk(part)
                     if isinstance(n, ast.Name)}
            if not names & safe:
                self.found.append((self.rel, self.stack[-1][0], hit, call.lineno))
        self.generic_visit(call)


def non_atomic_writes() -> list[tuple[str, str, str, int]]:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        visitor = _Writes(str(path.relative_to(SRC)))
        visitor.visit(ast.parse(path.read_text(encoding="utf-8")))
        found += visitor.found
    return found


def test_every_file_snakenav_writes_goes_through_the_atomic_path():
    found = non_atomic_writes()
    new = [f"{rel}:{line} in {fn}: {call}" for rel, fn, call, line in found if (rel, fn, call) not in ALLOWED]
    assert not new, "writes outside run_folders's atomic helpers (use atomic_file / atomic_write_bytes / write_npz / " \
                    "save_figure, or allow-list them with a reason):\n" + "\n".join(new)
    # an allow-list entry whose file still exists must still be needed
    seen = {(rel, fn, call) for rel, fn, call, _ in found}
    stale = [k for k in ALLOWED if (SRC / k[0]).exists() and k not in seen]
    assert not stale, stale


def test_the_scan_finds_a_plain_write(tmp_path):
    code = ("def f(p, fig, obj):\n    p.write_text('x')\n    fig.savefig(p)\n    open(p, 'w')\n"
            "def g(p):\n    with atomic_file(p) as fh:\n        fh.write(b'x')\n        np.savez(fh, a=1)\n")
    v = _Writes("x.py")
    v.visit(ast.parse(code))
    assert [(fn, call) for _, fn, call, _ in v.found] == [("f", ".write_text()"), ("f", ".savefig()"), ("f", "open('w')")]


# ---- a full disk -------------------------------------------------------------------------------
class _Disk:
    """A file of a disk with ``budget[0]`` bytes left: writes what fits, then raises ENOSPC."""

    def __init__(self, fh, budget):
        self._fh, self._budget = fh, budget

    def write(self, data):
        n = len(data)
        if n > self._budget[0]:
            self._fh.write(data[: self._budget[0]])
            self._budget[0] = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._budget[0] -= n
        return self._fh.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()

    def __getattr__(self, name):
        return getattr(self._fh, name)


@pytest.fixture
def full_disk(monkeypatch):
    """``full_disk(bytes_left, only=REGEX)``: from now on, writes into snakenav's temporary files
    (those whose name, or whose folder's name, matches ``only``) share ``bytes_left`` bytes."""
    real_open = Path.open

    def arm(bytes_left: int, only: str = r"^\..+\.tmp-\d+$"):
        budget = [int(bytes_left)]
        pattern = re.compile(only)

        def open_(self, mode="r", *a, **kw):
            fh = real_open(self, mode, *a, **kw)
            if set(mode) & set("wa") and (pattern.search(self.name) or pattern.search(self.parent.name)):
                return _Disk(fh, budget)
            return fh

        monkeypatch.setattr(Path, "open", open_)
        return budget

    return arm


def test_terrain_generate_on_a_full_disk_leaves_no_obj_and_names_the_file(tmp_path, capsys, full_disk, monkeypatch):
    monkeypatch.chdir(tmp_path)
    full_disk(20_000)
    line = refused(capsys, "terrain", "generate", "asphalt", "--size", "0.3", "--out", "a.obj",
                   match="No space left on device")
    assert "a.obj" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())  # no obj, mtl or temporary
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    rc, _, err = cli(capsys, "terrain", "generate", "asphalt", "--size", "0.3", "--out", "a.obj")
    assert rc == 0, err
    assert cli(capsys, "terrain", "info", "a.obj")[0] == 0


@pytest.mark.parametrize("command,failing", [
    (["simulate", "--time", "0.2", "--record-bodies", "10", "--no-progress"], r"^\.bodies\.npz\.tmp-\d+$"),
    (["reach", "--policy", "steer", "--grid", "2", "--time", "1", "--chunk", "2", "--no-progress"],
     r"^\.chunk-0000\.npz\.tmp-\d+$"),
    (["reach", "--policy", "steer", "--grid", "2", "--time", "1", "--chunk", "2", "--no-progress"],
     r"^\.targets\.csv\.tmp-\d+$"),
])
def test_a_full_disk_leaves_no_temporary_and_the_error_names_the_file(tmp_path, capsys, full_disk, monkeypatch,
                                                                     command, failing):
    out = tmp_path / "run"
    full_disk(100, only=failing)
    line = refused(capsys, *command, "--out", out, match="No space left on device")
    name = re.match(r"\^\\\.(.+)\\\.tmp", failing).group(1).replace("\\", "")
    assert str(out) in line and name in line, line
    assert debris(tmp_path) == []
    assert run_folders.read_marker(out)["status"] == "running"
    monkeypatch.undo()
    rc, _, err = cli(capsys, *command, "--out", out, *(["--overwrite"] if command[0] == "simulate" else []))
    assert rc == 0, err
    assert run_folders.run_is_complete(out) and debris(tmp_path) == []


def test_a_marker_that_cannot_be_written_leaves_a_reusable_folder(tmp_path, capsys, full_disk, monkeypatch):
    out = tmp_path / "run"
    argv = ["simulate", "--time", "0.1", "--no-progress", "--out", out]
    full_disk(0)
    line = refused(capsys, *argv, match="No space left on device")
    assert run_folders.MARKER_NAME in line, line
    assert debris(tmp_path) == []
    monkeypatch.undo()
    assert cli(capsys, *argv)[0] == 0
    # the debris a start leaves when it is killed while writing the marker: lock and the marker's temporary
    for name in ("again", "replace"):
        d = tmp_path / name
        d.mkdir()
        (d / run_folders.LOCK_NAME).write_text("123")
        (d / f".{run_folders.MARKER_NAME}.tmp-123").write_text('{"comm')
        rc, _, err = cli(capsys, "simulate", "--time", "0.1", "--no-progress", "--out", d,
                         *(["--overwrite"] if name == "replace" else []))
        assert rc == 0, err
        assert run_folders.run_is_complete(d) and debris(d) == []


def test_atomic_file_removes_its_temporary_on_any_error(tmp_path):
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with run_folders.atomic_file(target) as fh:
            fh.write(b"half")
            raise KeyboardInterrupt
    assert target.read_bytes() == b"old" and debris(tmp_path) == []


# ---- a truncated OBJ ---------------------------------------------------------------------------
def test_the_obj_reader_refuses_a_truncated_file(tmp_path, capsys):
    from snakenav.ground.mesh import MeshError, load_mesh

    rc, _, err = cli(capsys, "terrain", "generate", "asphalt", "--size", "0.3", "--out", tmp_path / "a.obj")
    assert rc == 0, err
    data = (tmp_path / "a.obj").read_bytes()
    start = data.index(b"\nf ", len(data) * 3 // 4) + 1
    line = data[start:data.index(b"\n", start)]
    cuts = {"mid-number": data[:start + len(line) - 1],  # the third index loses its last digit
            "two vertices": data[:start + line.rindex(b" ")] + b"\n",
            "missing vertex": data + b"f 1 2 %d\n" % (data.count(b"\nv ") + 5)}
    for what, cut in cuts.items():
        path = tmp_path / f"{what.replace(' ', '-')}.obj"
        path.write_bytes(cut)
        with pytest.raises(MeshError, match="truncated"):
            load_mesh(path)
        line = refused(capsys, "terrain", "info", path, match="truncated")
        assert path.name in line
    refused(capsys, "simulate", "--terrain", tmp_path / "mid-number.obj", "--time", "0.1", "--no-progress",
            "--out", tmp_path / "run", match="truncated")
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())
    # a complete file without its final newline is also refused, with the way out
    (tmp_path / "no-newline.obj").write_bytes(data.rstrip(b"\n"))
    with pytest.raises(MeshError, match="end it with a newline"):
        load_mesh(tmp_path / "no-newline.obj")


# ---- the hint of an interrupted run ------------------------------------------------------------
@pytest.fixture
def ctrl_c_once_started(monkeypatch):
    """Ctrl-C (KeyboardInterrupt) right after the run has started cleanly (its first results written)."""
    real = run_folders.run_started

    def started(folder):
        real(folder)
        raise KeyboardInterrupt

    # every module that imported the function holds its own reference: import them all (every
    # command's), then patch it there too
    import importlib

    from snakenav.commands import SUBCOMMANDS

    for path in SUBCOMMANDS.values():
        importlib.import_module(path)
    for name, module in list(sys.modules.items()):
        if (name == "snakenav" or name.startswith("snakenav.")) and getattr(module, "run_started", None) is real:
            monkeypatch.setattr(module, "run_started", started)
    return monkeypatch


def test_an_interrupted_train_names_train_resume_with_its_folder_and_that_resumes(tmp_path, capsys, monkeypatch,
                                                                                ctrl_c_once_started):
    pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--algo", "ppo", "--total-steps", "16", "--n-envs", "2", "--n-steps", "8", "--batch-size", "16", "--n-epochs", "1",
            "--checkpoint-every", "16", "--time-limit", "4", "--no-progress", "--out", "t"]
    rc, _, err = cli(capsys, *argv)
    assert rc == 130, err
    line = err.strip().splitlines()[-1]
    assert line == "snakenav train: interrupted; resume it with: snakenav train --resume t", line
    ctrl_c_once_started.undo()
    monkeypatch.chdir(tmp_path)
    rc, _, err = cli(capsys, *line.split(": ", 2)[2].split()[1:])  # the hinted command, as printed
    assert rc == 0, err
    assert run_folders.run_is_complete(tmp_path / "t")
    # the same command again would not have resumed it
    assert "--overwrite" in refused(capsys, *argv)


def test_an_interrupted_simulate_claims_no_resume_and_reach_does(tmp_path, capsys, ctrl_c_once_started):
    rc, _, err = cli(capsys, "simulate", "--time", "0.1", "--no-progress", "--out", tmp_path / "s")
    line = err.strip().splitlines()[-1]
    assert rc == 130 and "nothing of it can be resumed" in line and "rerun" not in line, err
    reach = ["reach", "--policy", "steer", "--grid", "2", "--time", "1", "--chunk", "2", "--no-progress",
             "--out", tmp_path / "r"]
    rc, _, err = cli(capsys, *reach)
    line = err.strip().splitlines()[-1]
    assert rc == 130 and "rerun the same command to resume" in line, err
    ctrl_c_once_started.undo()
    rc, _, err = cli(capsys, *reach)
    assert rc == 0 and run_folders.run_is_complete(tmp_path / "r"), err


# ---- extreme values and environments: one line, never a traceback or an internal error ----------
@pytest.mark.parametrize("argv,match", [
    (["simulate", "--time", "1e308"], "time = 1e+308 s is inf sampling intervals"),
    (["simulate", "--period", "1e308"], "period / dt = 1e+308 s / 0.00025 s"),
    (["simulate", "--dt", "5e-324"], "period / dt = 1 s / 4.94066e-324 s"),
    (["bench", "--sim-time", "1e308"], "sim_time = 1e+308 s"),
    (["bench", "--dt", "5e-324"], "period / dt = 1 s / 4.94066e-324 s"),
    (["simulate", "--gravity", "0", "--time", "0.1"], "gravity must be > 0 m/s^2 on a ground with friction"),
    (["train", "--algo", "ppo", "--clip-range", "1e308", "--total-steps", "16"], "clip_range must be <= 1, got 1e+308"),
    (["train", "--algo", "ppo", "--target-kl", "1e308", "--total-steps", "16"], "target_kl must be <= 10, got 1e+308"),
])
def test_extreme_values_are_refused_in_one_line(tmp_path, capsys, monkeypatch, argv, match):
    monkeypatch.chdir(tmp_path)
    refused(capsys, *argv, match=match)
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("env,match", [
    ({"NUMBA_NUM_THREADS": "0"}, "NUMBA_NUM_THREADS must be a whole number >= 1 (the engine's threads), got '0'"),
    ({"NUMBA_NUM_THREADS": "two"}, "got 'two'"),
    ({"NUMBA_DISABLE_JIT": "1"}, "needs numba's JIT compiler; unset NUMBA_DISABLE_JIT"),
])
def test_unusable_numba_settings_are_refused_in_one_line(tmp_path, env, match):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "snakenav", "simulate", "--time", "0.1", "--out", str(tmp_path / "r")],
                         env={**os.environ, **env}, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    line = one_line(res.stderr)
    assert line.startswith("snakenav simulate: error: ") and match in line, line
    assert not (tmp_path / "r").exists()


# ---- silently different results: values past what they mean are refused -----------------------
@pytest.mark.parametrize("param,match", [
    ("bump_height=1e10,1e10", "bump_height must be <= 10 L (8 m), got 1e+10 m"),
    ("crack_depth=1e10", "crack_depth must be <= 10 L (8 m)"),
    ("crack_depth=1e308", "crack_depth must be <= 10 L (8 m), got 1e+308 m"),
    ("bump_density=1e9", "bump_density must be <= 1 / R^2"),
    ("n_cracks=100000000", "n_cracks must be <= 1e4"),
])
def test_generator_parameters_have_upper_bounds(tmp_path, capsys, param, match):
    refused(capsys, "terrain", "generate", "asphalt", "--size", "0.3", "--param", param, "--out", tmp_path / "a.obj",
            match=match)
    assert not any(tmp_path.iterdir())


def test_a_generated_terrain_at_the_bounds_keeps_every_face(tmp_path, capsys):
    from snakenav.ground.mesh import load_mesh

    faces = None
    for param in ("n_cracks=0", "bump_height=10L,10L", "crack_depth=10L"):
        out = tmp_path / f"{param.split('=')[0]}.obj"
        rc, _, err = cli(capsys, "terrain", "generate", "asphalt", "--size", "0.3", "--param", param, "--out", out)
        assert rc == 0, err
        mesh = load_mesh(out)
        faces = faces or mesh.n_faces
        assert mesh.n_faces == faces == 2178 and mesh.report.n_degenerate == 0, param


@pytest.mark.parametrize("argv,match", [
    (["train", "--half-width", "1e308", "--total-steps", "16"], "target_half_width must be <= distance_max = 8 L"),
    (["reach", "--success-radius", "1e308", "--grid", "2", "--time", "1"], "success_radius must be <= distance_max"),
])
def test_task_sizes_are_bounded_in_L(tmp_path, capsys, monkeypatch, argv, match):
    monkeypatch.chdir(tmp_path)
    refused(capsys, *argv, match=match)
    assert not any(tmp_path.iterdir())


# ---- a run whose every snake is flagged ends with exit status 3 -------------------------------
def test_a_run_whose_every_snake_is_flagged_exits_3_and_its_marker_says_so(tmp_path, capsys):
    out = tmp_path / "run"
    # a penetration limit far below the contact's own resting depth flags every snake within a period
    rc, _, err = cli(capsys, "simulate", "--time", "0.5", "--lift", "0", "0.5", "--penetration-limit", "1e-12",
                     "--no-progress", "--out", out)
    assert rc == run_folders.EXIT_FAILED == 3, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("snakenav simulate: failed: every snake (2) was flagged") and str(out) in line, line
    assert "deep penetration" in line
    marker = run_folders.read_marker(out)
    assert marker["status"] == "complete" and "every snake (2)" in marker["failed"]
    assert run_folders.run_failed(out) == marker["failed"]
    rows = run_folders.read_csv(out / "summary.csv")
    assert [r["finite"] for r in rows] == ["False", "False"]
    # one snake that runs to the end: exit 0, no failure in the marker
    rc, _, err = cli(capsys, "simulate", "--time", "0.5", "--no-progress", "--out", tmp_path / "ok")
    assert rc == 0 and run_folders.run_failed(tmp_path / "ok") is None, err
    assert "failed" not in run_folders.read_marker(tmp_path / "ok")
