"""Fault injection: ``kill -9`` of ``reach``, ``sweep`` and ``train`` at random moments, then the
same command again, compared with an uninterrupted run.

``reach`` and ``sweep`` must end byte for byte like the uninterrupted run; ``train`` must end at
its step count with at most one checkpoint interval redone; no temporary file and no folder
that looks complete may be left by a killed run.  The kill moments are drawn from a seeded
generator over the uninterrupted run's own wall time; ``SNAKENAV_FAULTS`` sets the kills per
command (the campaign in docs/reliability.md used 10).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from snakenav import run_folders
from snakenav.rl.checkpoint_files import FINAL_MODEL

KILLS = int(os.environ.get("SNAKENAV_FAULTS", "2"))
TALLY: dict[str, int] = {}


def _count(key: str, n: int = 1) -> None:
    TALLY[key] = TALLY.get(key, 0) + n
    if os.environ.get("SNAKENAV_FUZZ_REPORT"):  # the campaign's tallies, one JSON line per update
        with open(os.environ["SNAKENAV_FUZZ_REPORT"] + ".faults", "w") as fh:
            fh.write(json.dumps(TALLY) + "\n")
COMMANDS = {
    "reach": ["reach", "--policy", "steer", "--grid", "4", "--time", "3", "--chunk", "3", "--no-progress"],
    "sweep": ["sweep", "--phases", "3", "--time", "2", "--window", "1", "--no-progress"],
}
RESULTS = {"reach": ["targets.csv", "summary.json", "reach.npz"], "sweep": ["sweep.csv", "calibration.json", "tracks.npz"]}


def _run(argv, out: Path, kill_after: float | None = None) -> tuple[int | None, float]:
    """Run ``snakenav ARGV --out OUT`` in a subprocess; SIGKILL it after ``kill_after`` s if still running."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "snakenav.cli", *argv, "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        if kill_after is None:
            _, err = proc.communicate(timeout=900)
            assert proc.returncode == 0, err.decode()[-2000:]
            return 0, time.perf_counter() - t0
        try:
            proc.wait(timeout=kill_after)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return None, kill_after
        return proc.returncode, time.perf_counter() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _reference(tmp_path_factory, name):
    # run twice: the first run may compile the engine (a cold numba cache makes its wall time
    # many times a warm run's, and kills drawn over it would all land after the reruns finish);
    # the second, timed run loads the engine from the cache as the killed runs do
    warm = tmp_path_factory.mktemp(f"{name}-warm") / "run"
    _run(COMMANDS[name], warm)
    out = tmp_path_factory.mktemp(f"{name}-ref") / "run"
    _, wall = _run(COMMANDS[name], out)
    return out, wall


@pytest.fixture(scope="module")
def references(tmp_path_factory):
    return {name: _reference(tmp_path_factory, name) for name in COMMANDS}


def _no_leftovers(folder: Path, allowed: tuple[str, ...] = ()) -> None:
    """No temporary file or folder under ``folder`` except those whose path relative to it
    starts with one of ``allowed`` (and their contents)."""
    def ok(p: Path) -> bool:
        rel = p.relative_to(folder).as_posix()
        return any(rel.startswith(a) for a in allowed)

    tmp = [p for p in folder.rglob("*") if ".tmp" in p.name and not ok(p)]
    assert not tmp, tmp


@pytest.mark.slow
@pytest.mark.parametrize("name", list(COMMANDS))
def test_kill_then_rerun_equals_the_uninterrupted_run(tmp_path, references, name):
    ref, wall = references[name]
    rng = np.random.default_rng(11 if name == "reach" else 12)
    killed = 0
    # start-up (imports, cache load) takes part of the wall time; draw over all of it
    for k, moment in enumerate(rng.uniform(0.2, 1.0, KILLS) * wall):
        out = tmp_path / f"run{k}"
        rc, _ = _run(COMMANDS[name], out, kill_after=float(moment))
        killed += rc is None
        if rc is None and run_folders.run_is_complete(out):  # killed after it finished (interpreter exit)
            assert all((out / r).is_file() for r in RESULTS[name])
        _run(COMMANDS[name], out)  # the same command again resumes (or starts, if nothing was written)
        assert run_folders.run_is_complete(out)
        for result in RESULTS[name]:
            a, b = (ref / result).read_bytes(), (out / result).read_bytes()
            if result.endswith(".json"):  # wall times and the resumed flag differ; the numbers may not
                a, b = (_numbers(json.loads(x)) for x in (a, b))
            assert a == b, (name, result, moment)
        _no_leftovers(out)
        _count(f"{name}:killed", rc is None)
        _count(f"{name}:recovered identical", rc is None)
    assert killed >= 1


def _numbers(d):
    skip = ("wall", "resumed", "chunks_wall_s", "snakenav_version", "created")
    return {k: v for k, v in d.items() if not any(s in k for s in skip)}


@pytest.mark.slow
def test_train_killed_at_random_moments_resumes_with_at_most_one_interval_redone(tmp_path):
    pytest.importorskip("stable_baselines3")
    every, total = 16, 96
    argv = ["train", "--algo", "ppo", "--n-envs", "2", "--n-steps", "8", "--batch-size", "16", "--n-epochs", "1",
            "--checkpoint-every", str(every), "--total-steps", str(total), "--time-limit", "4", "--no-progress"]
    out = tmp_path / "train"
    rng = np.random.default_rng(13)
    _, wall = _run(argv, tmp_path / "reference")  # the uninterrupted run's wall time (compiled, imported)
    killed = 0
    for moment in rng.uniform(0.25, 0.6, KILLS) * wall:  # a resumed run needs less than the full wall time
        done_before = _steps_checkpointed(out)
        args = argv if not (out / "config.json").is_file() else ["train", "--resume", str(out), "--no-progress"]
        rc, _ = _run(args, out, kill_after=float(moment))
        if rc is None:
            killed += 1
            # marked complete only once policy.zip is written (a kill during interpreter exit)
            assert not run_folders.run_is_complete(out) or (out / FINAL_MODEL).is_file()
        assert _steps_checkpointed(out) >= done_before  # nothing already saved is lost
        # a kill while a checkpoint or the final model is written leaves its temporary
        # (`run_folders.temporary_path`; the resume removes it, below); nothing else may be left
        _no_leftovers(out, allowed=("checkpoints/.step-", f".{FINAL_MODEL}.tmp-") if rc is None else ())
        if (out / FINAL_MODEL).is_file():
            break
    assert killed >= 1
    if not (out / FINAL_MODEL).is_file():
        _run(["train", "--resume", str(out), "--no-progress"], out)
    from snakenav.rl.policies import load_trained

    assert load_trained(out / FINAL_MODEL)[0].num_timesteps == total
    assert run_folders.run_is_complete(out)
    _count("train:killed", killed)
    # work redone: steps trained in all segments minus the total; each kill loses at most the
    # steps since its last checkpoint (< one interval, plus the rollout in flight)
    segments: dict[int, dict] = {}
    for line in (out / "wall_time.jsonl").read_text().splitlines():
        d = json.loads(line)
        segments[d["segment_start"]] = d
    starts = sorted(segments)
    assert 1 <= len(starts) <= 1 + killed  # one segment per process that reached a checkpoint
    for a, b in zip(starts, starts[1:]):
        # a resumed segment starts at the newest checkpoint of the killed one: its last logged
        # checkpoint, or one interval later when the kill fell between writing a checkpoint and
        # logging it; so at most the steps since that checkpoint (< one interval) are redone
        last = segments[a]["steps_done"]
        assert last <= b <= last + every, (a, b, last)
    _no_leftovers(out)
    _count("train:recovered within one interval", killed)


def _steps_checkpointed(out: Path) -> int:
    root = out / "checkpoints"
    if not root.is_dir():
        return 0
    done = [int(json.loads((p / "checkpoint.json").read_text())["num_timesteps"])
            for p in root.glob("step-*") if (p / "checkpoint.json").is_file()]
    return max(done, default=0)


def test_taking_a_run_folders_lock_removes_temporary_files_a_killed_writer_left(tmp_path):
    """A kill between writing a `run_folders.temporary_path` (`.NAME.tmp-PID`: atomic file writes,
    train's checkpoint folders) and renaming it leaves it; the next process to take the folder's
    lock (a resume) removes it, files and folders, and nothing else."""
    run = tmp_path / "run"
    (run / "chunks").mkdir(parents=True)
    partial = run_folders.temporary_path(run / "checkpoints" / "step-000000064")
    assert partial.name == f".step-000000064.tmp-{os.getpid()}"
    partial.mkdir(parents=True)
    (partial / "policy.safetensors").write_text("x")
    stale = [run / ".summary.json.tmp-12345", run / "chunks" / ".chunk-0003.npz.tmp-7", partial]
    keep = [run / "summary.json", run / "chunks" / "notes.tmp-12", run / "chunks" / ".tmp-step-000000064"]
    for p in stale[:2] + keep[:2]:
        p.write_text("x")
    keep[2].mkdir()
    run_folders.lock_run_folder(run)
    try:
        assert not any(p.exists() for p in stale)
        assert all(p.exists() for p in keep)
    finally:
        run_folders.unlock_run_folder(run)


def test_reach_chunks_and_trains_final_model_are_written_under_temporary_path_names(tmp_path, monkeypatch):
    """reach's chunk files and train's final model are written to `run_folders.temporary_path` names
    (not numpy's / SB3's NAME.tmp.npz / .tmp.zip, which the lock's clean-up would not match)
    and renamed into place."""
    import snakenav.rl.reach as reach_mod

    written = []
    real_replace = os.replace

    def spy(src, dst, *a, **kw):
        written.append((Path(src).name, Path(dst).name))
        return real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(os, "replace", spy)
    cfg = reach_mod.ReachConfig(policy="steer", grid=2, time=1.0, chunk=2, out=str(tmp_path / "r"), progress=False)
    reach_mod.run_reach(cfg)
    chunks = [(a, b) for a, b in written if b.startswith("chunk-")]
    assert chunks and all(a == f".{b}.tmp-{os.getpid()}" for a, b in chunks), chunks
    assert not [p for p in (tmp_path / "r").rglob("*") if ".tmp" in p.name]

    pytest.importorskip("stable_baselines3")
    from snakenav.rl.task import TaskSpec
    from snakenav.rl.train import TrainConfig, run_train

    run_train(TrainConfig(algo="ppo", total_steps=16, out=str(tmp_path / "t"), task=TaskSpec(time_limit=4.0), n_envs=2, n_steps=8,
                          batch_size=16, n_epochs=1, checkpoint_every=16, progress=False))
    final = [(a, b) for a, b in written if b == FINAL_MODEL]
    assert final == [(f".{FINAL_MODEL}.tmp-{os.getpid()}", FINAL_MODEL)], final
    assert not [p for p in (tmp_path / "t").rglob("*") if ".tmp" in p.name]
