"""Regression tests of the adversarial run's defects (issue 11): data loss, runaway jobs, silent
wrong physics, tracebacks, resume gaps and misleading messages.

Every command is run through ``snakenav.cli.main`` as a user would; a failure must be one line
on stderr with exit status 2 and no traceback.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from snakenav import run_folders
from snakenav.cli import main


def cli(capsys, *argv) -> tuple[int, str]:
    """(exit status, stderr) of ``snakenav ARGV``; argparse usage errors count as status 2."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    return rc, err


def refused(capsys, *argv, match: str = "") -> str:
    """Run ``argv``, assert a clean one-line refusal (status 2) containing ``match``; return it."""
    rc, err = cli(capsys, *argv)
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith(("snakenav: loading", "snakenav: engine ready", "\r"))]
    assert rc == 2, err
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert match in lines[0], lines[0]
    return lines[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


pytestmark = pytest.mark.usefixtures("restore_limits")  # tests/conftest.py


# ---- data loss -------------------------------------------------------------------------------
def test_overwrite_refuses_a_folder_that_is_not_a_snakenav_run(tmp_path, capsys):
    other = tmp_path / "thesis"
    (other / "figures").mkdir(parents=True)
    (other / "config.json").write_text('{"tool": "another program"}')
    (other / "thesis.tex").write_text("\\documentclass{article}")
    (other / "figures" / "a.pdf").write_bytes(b"%PDF")
    before = snapshot(other)
    refused(capsys, "simulate", "--time", "0.1", "--out", other, "--overwrite", "--no-progress",
            match="not a snakenav run folder")
    assert snapshot(other) == before


def test_overwrite_refuses_a_run_of_another_command(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--time", "0.1", "--out", str(out), "--no-progress"]) == 0
    assert run_folders.read_marker(out) == {**run_folders.read_marker(out), "command": "simulate", "status": "complete"}
    before = snapshot(out)
    refused(capsys, "sweep", "--phases", "2", "--time", "2", "--window", "1", "--out", out, "--overwrite",
            "--no-progress", match="holds a `snakenav simulate` run")
    assert snapshot(out) == before


def test_overwrite_puts_the_old_run_back_when_the_new_one_fails_to_start(tmp_path, capsys, monkeypatch):
    from snakenav.rl import evaluation

    out = tmp_path / "reach"
    assert main(["reach", "--policy", "steer", "--grid", "2", "--time", "2", "--out", str(out), "--no-progress"]) == 0
    before = snapshot(out)

    def broken(*args, **kwargs):
        raise RuntimeError("engine failed to start")

    monkeypatch.setattr(evaluation, "run_targets", broken)
    line = refused(capsys, "reach", "--policy", "steer", "--grid", "3", "--time", "2", "--out", out,
                   "--overwrite", "--no-progress", match="internal error (RuntimeError: engine failed to start)")
    assert "was put back" in line
    assert snapshot(out) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".reach.replaced")]


def test_overwrite_replaces_a_run_of_the_same_command(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--time", "0.1", "--out", str(out), "--no-progress"]) == 0
    (out / "stale.txt").write_text("from the old run")
    assert main(["simulate", "--time", "0.2", "--out", str(out), "--no-progress", "--overwrite"]) == 0
    assert not (out / "stale.txt").exists()
    assert json.loads((out / "config.json").read_text())["config"]["time"] == 0.2
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # nothing left aside


# ---- runaway jobs ----------------------------------------------------------------------------
@pytest.mark.parametrize("argv, what", [
    (["reach", "--policy", "steer", "--grid", "10000"], "reach of 100000000 targets"),
    (["simulate", "--time", "1e9"], "simulate of 1 snakes"),
    (["terrain", "generate", "asphalt", "--resolution", "1e-6"], "terrain generate asphalt"),
    (["terrain", "generate", "asphalt", "--size", "1e9"], "terrain generate asphalt"),
    (["sweep", "--phases", "400", "--time", "100000"], "sweep of 400 phases"),
])
def test_runaway_jobs_are_refused_with_their_estimate(tmp_path, capsys, argv, what):
    out = tmp_path / "out.obj" if argv[0] == "terrain" else tmp_path / "run"
    line = refused(capsys, *argv, "--out", out, match=what)
    assert "--allow-large" in line and ("GiB" in line or "TiB" in line or " h of compute" in line)
    assert not out.exists()


def test_a_large_mesh_gets_a_memory_estimate_and_allow_large_lifts_the_limit(tmp_path, capsys):
    mesh = tmp_path / "t.obj"
    assert main(["terrain", "generate", "asphalt", "--size", "0.5", "--out", str(mesh)]) == 0
    capsys.readouterr()
    run_folders.LIMITS["memory_fraction"] = 1e-9  # as if the mesh were far larger than the machine
    refused(capsys, "terrain", "info", mesh, match=f"loading and indexing {str(mesh)!r}")
    rc, err = cli(capsys, "terrain", "info", mesh, "--allow-large")
    assert rc == 0, err


# ---- silent wrong physics --------------------------------------------------------------------
def _obj(path: Path, verts, faces) -> Path:
    path.write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in verts)
                    + "".join(f"f {a} {b} {c}\n" for a, b, c in faces))
    return path


def _floor(x0=-2.0, x1=3.0, y=2.0):
    return [(x0, -y, 0.0), (x1, -y, 0.0), (x1, y, 0.0), (x0, y, 0.0)], [(1, 2, 3), (1, 3, 4)]


def _summary(folder: Path) -> dict[str, str]:
    return run_folders.read_csv(folder / "summary.csv")[0]


def test_a_mesh_20_km_from_the_origin_runs_like_one_at_the_origin(tmp_path):
    v, f = _floor()
    mesh = _obj(tmp_path / "floor.obj", v, f)
    near, far = tmp_path / "near", tmp_path / "far"
    assert main(["simulate", "--terrain", str(mesh), "--time", "2", "--out", str(near), "--no-progress"]) == 0
    assert main(["simulate", "--terrain", str(mesh), "--translate", "20000", "0", "0", "--tail", "20000", "0",
                 "--time", "2", "--out", str(far), "--no-progress"]) == 0
    a, b = _summary(near), _summary(far)
    assert a["finite"] == b["finite"] == "True", (a, b)
    assert float(a["com_dx"]) > 0.02  # it crawled (the gait ramps up over the first second)
    # the gait is sensitive to rounding (stick-slip friction): translating the same run by 0.5 m or
    # 1 m changes the 2 s displacement by 2-4 % (measured); 20 km away must stay within that spread
    assert abs(float(a["com_dx"]) - float(b["com_dx"])) < 0.08 * float(a["com_dx"])
    assert abs(float(a["com_dy"]) - float(b["com_dy"])) < 0.003
    assert abs(float(a["com_dz"]) - float(b["com_dz"])) < 1e-6  # resting on the surface, not sinking


@pytest.mark.parametrize("facing", ["away", "toward"])
def test_a_wall_facing_away_is_flagged_as_deep_penetration_not_crossed(tmp_path, facing):
    """A one-sided wall ahead of the head (x = 0.9 m): facing the snake it stops it; facing away
    (the snake behind it) the run is flagged per snake instead of pulling the body through."""
    v, f = _floor()
    x = 0.9
    v = v + [(x, -1.0, 0.0), (x, 1.0, 0.0), (x, 1.0, 0.3), (x, -1.0, 0.3)]
    # (5, 6, 7) winds to the normal +x: the wall faces away from the snake at x < 0.9
    wall = [(5, 6, 7), (5, 7, 8)] if facing == "away" else [(5, 7, 6), (5, 8, 7)]
    mesh = _obj(tmp_path / "wall.obj", v, f + wall)
    out = tmp_path / "run"
    # its one snake flagged: the run's exit status says so (3)
    assert main(["simulate", "--terrain", str(mesh), "--time", "4", "--out", str(out),
                 "--no-progress"]) == (3 if facing == "away" else 0)
    row = _summary(out)
    nodes = np.load(out / "trajectories.npz")["nodes"]
    if facing == "away":
        assert row["finite"] == "False" and "deep penetration" in row["fail_reason"], row
        assert "the body had reached the terrain's edge" not in row["fail_reason"], row  # 1 m from any edge
    else:
        assert row["finite"] == "True", row
        assert nodes[:, 0].max() < x + 0.01  # held at the wall


def test_a_body_that_walks_off_a_meshs_edge_is_flagged_with_the_edge_named(tmp_path):
    """Past a mesh's edge there is no ground: a snake crawling over it drops, is flagged (deep
    penetration) and frozen, and its failure names the terrain's edge (summary.csv, stderr)."""
    v, f = _floor(x0=-0.6, x1=0.6, y=0.6)
    mesh = _obj(tmp_path / "small.obj", v, f)
    out = tmp_path / "run"
    assert main(["simulate", "--terrain", str(mesh), "--tail", "-0.55", "0", "--lift", "0", "--phase", "0.25",
                 "--time", "8", "--out", str(out), "--no-progress"]) == 3  # its one snake flagged
    row = _summary(out)
    assert row["finite"] == "False", row
    assert "deep penetration" in row["fail_reason"] and "the body had reached the terrain's edge" in row["fail_reason"], row
    nodes = np.load(out / "trajectories.npz")["nodes"][-1]
    assert np.abs(nodes[:2]).max() > 0.6 - 0.02  # at the edge (0.6 m), or past it


def test_latin1_ascii_stl_loads(tmp_path, capsys):
    facet = "facet normal 0 0 1\nouter loop\nvertex {} {} 0\nvertex {} {} 0\nvertex {} {} 0\nendloop\nendfacet\n"
    text = (b"solid caf\xe9\n" + (facet.format(0, 0, 1, 0, 0, 1) + facet.format(1, 0, 1, 1, 0, 1)).encode()
            + b"endsolid caf\xe9\n")
    path = tmp_path / "latin1.stl"
    path.write_bytes(text)
    rc, err = cli(capsys, "terrain", "info", path, "--json")
    assert rc == 0, err


# ---- one error path --------------------------------------------------------------------------
def _non_sb3_zip(tmp_path: Path) -> Path:
    path = tmp_path / "notes.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("notes.txt", "not a policy")
    return path


@pytest.mark.parametrize("case", [
    "reach-time", "reach-court", "simulate-seed", "train-time", "train-resume-file", "out-proc", "out-under-file",
    "show-under-file", "non-sb3-zip", "reach-snake-option", "train-snake-option", "out-empty",
    "resume-reach-folder",
])
def test_ordinary_mistakes_get_one_line_and_write_nothing(tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)  # where a default runs/ folder would appear
    afile = tmp_path / "afile"
    afile.write_text("x")
    out = tmp_path / "run"
    argv, match = {
        "reach-time": (["reach", "--policy", "steer", "--time", "2.5", "--out", out], "2.5 s must be a whole number"),
        "reach-court": (["reach", "--policy", "steer", "--friction", "court-IX", "--out", out], "'court-IX'"),
        "simulate-seed": (["simulate", "--seed", "-1", "--out", out], "seed must be"),
        "train-time": (["train", "--time-limit", "0.5", "--out", out], "0.5 s must be a whole number"),
        "train-resume-file": (["train", "--resume", afile], "not a training run folder"),
        "out-proc": (["simulate", "--time", "0.1", "--out", "/proc/snakenav-run"], "/proc/snakenav-run"),
        "out-under-file": (["simulate", "--time", "0.1", "--out", afile / "sub"], "which is a file"),
        "show-under-file": (["terrain", "show", "court-I", "--out", afile / "x.png"], "which is a file"),
        "non-sb3-zip": (["reach", "--policy", _non_sb3_zip(tmp_path), "--out", out], "not a snakenav policy"),
        "reach-snake-option": (["reach", "--policy", "steer", "--damping", "0.02", "--out", out],
                               "damping: calibrated 0.01, given 0.02"),
        "train-snake-option": (["train", "--damping", "0.02", "--total-steps", "64", "--out", out],
                               "damping: calibrated 0.01, given 0.02"),
        "out-empty": (["simulate", "--time", "0.1", "--out", ""], "--out must name a folder"),
        "resume-reach-folder": ([], ""),
    }[case]
    if case == "resume-reach-folder":  # a reach run folder given to train --resume
        out.mkdir()
        (out / "config.json").write_text(json.dumps({"command": "reach", "config": {"policy": "steer"}}))
        argv, match = ["train", "--resume", out], "holds a 'reach' run, not a `snakenav train` run"
    line = refused(capsys, *argv, match=match)
    assert "pass its calibration.json" not in line
    if case != "resume-reach-folder":
        assert not out.exists()
    assert not (tmp_path / "runs").exists()


def test_debug_shows_the_traceback(tmp_path, capsys):
    with pytest.raises(ValueError, match="2.5 s must be a whole number"):
        main(["reach", "--policy", "steer", "--time", "2.5", "--out", str(tmp_path / "r"), "--debug"])


# ---- resume gaps -----------------------------------------------------------------------------
def test_a_truncated_reach_chunk_is_recomputed(tmp_path, capsys):
    out = tmp_path / "reach"
    argv = ["reach", "--policy", "steer", "--grid", "3", "--time", "3", "--chunk", "4", "--out", str(out),
            "--no-progress"]
    assert main(argv) == 0
    reference = (out / "targets.csv").read_bytes()
    chunk = out / "chunks" / "chunk-0001.npz"
    chunk.write_bytes(chunk.read_bytes()[:100])
    (out / "targets.csv").unlink()
    capsys.readouterr()
    assert main(argv) == 0
    assert "chunk-0001.npz" in capsys.readouterr().err
    assert (out / "targets.csv").read_bytes() == reference


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "reach"
    argv = ["reach", "--policy", "steer", "--grid", "2", "--time", "2", "--out", out, "--no-progress"]
    assert main([str(a) for a in argv]) == 0
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from snakenav.run_folders import lock_run_folder
        lock_run_folder({str(out)!r})
        print("locked", flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        refused(capsys, *argv, match="in use by another snakenav process")
    finally:
        holder.kill()
        holder.wait()
    assert main([str(a) for a in argv]) == 0  # the lock goes with its process


def test_run_marker_says_running_until_the_run_is_complete(tmp_path):
    out = tmp_path / "sweep"
    run_folders.create_run_folder(out, command="sweep")
    assert run_folders.read_marker(out)["status"] == "running" and not run_folders.run_is_complete(out)
    run_folders.finish_run(out, "sweep")
    assert run_folders.run_is_complete(out)


def test_atomic_writes_leave_no_temporary_files(tmp_path):
    run_folders.write_csv(tmp_path, "a.csv", [{"x": 1.0}])
    run_folders.write_npz(tmp_path, "a.npz", x=np.arange(3))
    run_folders.write_config(tmp_path, "simulate", {"time": 1.0})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.npz", "config.json"]
    assert np.array_equal(np.load(tmp_path / "a.npz")["x"], np.arange(3))
