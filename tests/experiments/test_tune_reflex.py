"""``snakenav tune-reflex`` end to end at tiny size: a search killed in the middle of a trial
resumes, runs that trial's design again first and ends with the trials asked for; the report and
the figure are written; bad options get one error line."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

pytest.importorskip("optuna")
pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402

TINY = ["--trials", "2", "--grid", "1", "--time", "8", "--plane-grid", "1", "--seeds", "100", "--startup-trials", "1",
        "--terrain-size", "4.8", "--terrain-resolution", "0.018"]


def _states(db, with_params=False):
    """number -> state of the study's trials (with_params: only those whose whole design is drawn)."""
    if not db.is_file():
        return {}
    try:
        with sqlite3.connect(db, timeout=1) as con:
            rows = con.execute("select number, state, (select count(*) from trial_user_attributes a where "
                               "a.trial_id = t.trial_id and a.key = 'drawn') from trials t").fetchall()
    except sqlite3.OperationalError:  # the tables are not made yet
        return {}
    return {n: s for n, s, k in rows if k > 0 or not with_params}


@pytest.mark.slow
def test_a_killed_search_resumes_and_reruns_the_interrupted_trial(tmp_path):
    out = tmp_path / "tune"
    env = {**os.environ, "SNAKENAV_TERRAIN_CACHE": str(tmp_path / "tcache"), "NUMBA_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "snakenav", "tune-reflex", "--out", str(out), *TINY]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 300
    try:
        while _states(out / "study.db", with_params=True).get(1) != "RUNNING":
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "trial 1 never started"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)  # mid-trial (its design drawn, not measured yet): no handler runs
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _states(out / "study.db") == {0: "COMPLETE", 1: "RUNNING"}

    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "trials 1 were running when the search stopped; they run again first" in res.stdout
    assert "worker 0: trial 2 complete, objective" in res.stdout  # a line per trial
    import optuna

    study = optuna.load_study(study_name="reflex", storage=f"sqlite:///{out / 'study.db'}")
    trials = study.get_trials(deepcopy=False)
    assert [t.state.name for t in trials] == ["COMPLETE", "FAIL", "COMPLETE"]
    assert trials[1].user_attrs["interrupted"] is True
    assert trials[2].params == trials[1].params and trials[2].user_attrs["retry_of"] == 1
    assert trials[0].user_attrs["design"] == "before the search"  # the shipped design is trial 0
    assert trials[0].params["trigger"] == "h1" and trials[0].params["segment"] == pytest.approx(0.1)
    report = json.loads((out / "report.json").read_text())
    assert report["finished_trials"] == 2
    assert {r["number"] for r in report["best"]} == {0, 2}
    base = report["baseline"]
    assert set(base["asphalt"]) == {"100"} and base["asphalt"]["100"]["n"] == 1
    assert (out / "search.png").stat().st_size > 0
    table = json.loads((out / "turn_table.json").read_text())
    assert len(table["rates"]) == 3 and len(table["rates"][0]) == 9
    # a sharp turn on the plane turns, the straight action does not (the commanded rates)
    assert table["rates"][2][0] < -0.3 < 0.3 < table["rates"][2][-1] and abs(table["rates"][0][4]) < 0.01

    # the search's best design, and its best per trigger, as reach --reflex-design reads them
    from snakenav.rl.policies import load_reflex_design

    best = report["best"][0]
    design = load_reflex_design(out)
    assert design.source == f"trial {best['number']} of the search in tune" and design.trigger == best["params"]["trigger"]
    assert design.spec.segment == pytest.approx(best["params"]["segment"])
    assert "h1" in report["best_per_trigger"]  # trial 0, at least
    for trig, row in report["best_per_trigger"].items():
        d = load_reflex_design(out, trig)
        assert d.trigger == trig and d.spec.segment == pytest.approx(row["params"]["segment"])
    # asking for as many only reports; asking for more goes on from the finished ones, here in two processes
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "2 trials" in res.stdout
    assert len(optuna.load_study(study_name="reflex", storage=f"sqlite:///{out / 'study.db'}").trials) == 3
    res = subprocess.run([*cmd, "--trials", "4", "--jobs", "2"], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "worker 0: trial" in res.stdout and "worker 1: trial" in res.stdout and "4 trials" in res.stdout
    assert "running" not in res.stdout.replace("were running", "")  # each line names its own, finished trial
    trials = optuna.load_study(study_name="reflex", storage=f"sqlite:///{out / 'study.db'}").trials
    assert [t.state.name for t in trials].count("COMPLETE") == 4
    # another search in the same folder is refused
    res = subprocess.run([*cmd[:-len(TINY)], *TINY[:2], "--grid", "2", *TINY[4:]], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and "holds a different run (differs in: grid)" in res.stderr


@pytest.mark.parametrize("args, message", [
    (["--seeds", "1"], "asphalt seed 1 is the held-out evaluation seed"),
    (["--triggers", "tail-wag"], "invalid choice: 'tail-wag'"),
    (["--terrain-param", "bump_size=3"], "the asphalt generator has no parameter 'bump_size'"),
    (["--jobs", "0"], "jobs must be an integer >= 1, got 0"),
])
def test_bad_options_get_one_error_line(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["tune-reflex", "--out", str(tmp_path / "t"), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1]
    assert not (tmp_path / "t").exists()
