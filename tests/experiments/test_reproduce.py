"""`snakenav reproduce` at the smoke scale end to end, killed between two stages and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("stable_baselines3")

from snakenav import run_folders  # noqa: E402
from snakenav.experiments.reproduce import paper_numbers, stages  # noqa: E402

ROWS = ["flat-anisotropic", "flat-isotropic", "court-I-switch", "court-I-fresh", "court-II-switch", "court-III-switch",
        "court-IV-switch", "asphalt-plain", "asphalt-head-raising", "complex-within-1L", "complex-reached", "| H_s |",
        "| H_r |"]


def test_paper_numbers_are_the_papers():
    p = paper_numbers()["results"]
    assert p["court-I-switch"]["value"] == 86.2 and p["court-I-fresh"]["value"] == 81.1
    assert p["asphalt-plain"]["value"] == 20.8 and p["asphalt-head-raising"]["value"] == 88.1
    assert p["complex-within-1L"]["value"] == 55.7 and p["H_s"]["value"] == 0.375 and p["H_r"]["value"] == 0.4375


@pytest.mark.slow
def test_reproduce_smoke_killed_between_stages_resumes_without_redoing_finished_stages(tmp_path):
    out = tmp_path / "repro"
    cmd = [sys.executable, "-m", "snakenav", "reproduce", "--scale", "smoke", "--out", str(out)]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.time() + 900
        while time.time() < deadline and not run_folders.run_is_complete(out / "calibrate"):
            assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
            time.sleep(0.2)
        assert run_folders.run_is_complete(out / "sweep")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    first = {name: (out / name / run_folders.MARKER_NAME).read_text() for name in ("sweep", "calibrate")}
    assert not (out / "report.md").exists()
    # the kill may land after calibrate's folder is complete but before reproduce.json records it
    # (the CI run of 2026-12-21 hit that window): make that order certain, the resume must record it
    saved = json.loads((out / "reproduce.json").read_text())
    saved["stages"].pop("calibrate", None)
    (out / "reproduce.json").write_text(json.dumps(saved))
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "[1/" in done.stderr and "sweep: done" in done.stderr and "calibrate: done" in done.stderr
    for name, marker in first.items():  # finished stages were not redone
        assert (out / name / run_folders.MARKER_NAME).read_text() == marker
    for stage in stages("smoke"):
        assert run_folders.run_is_complete(out / stage.name), stage.name
    report = (out / "report.md").read_text()
    for row in ROWS:
        assert row in report, row
    assert "86.2 %" in report and "81.1 %" in report and "20.8 %" in report and "0.4375 N" in report
    # the shipped navigator runs as stages of its own, set beside the paper's controllers
    assert "## The learned policies beside the paper's controllers" in report
    court = [ln for ln in report.splitlines() if ln.startswith("| court I (3c) | 86.2 % |")]
    assert court and court[0].count("%") == 4 and "(switch)" in court[0], court  # paper, switch, fresh, navigator
    assert (out / "terrains" / "asphalt-seed1-2.4m.obj").is_file()  # generated once for both asphalt stages
    asphalt = [ln for ln in report.splitlines() if "| asphalt-head-raising |" in ln]
    assert asphalt and "not run" not in asphalt[0] and "/4)" in asphalt[0], asphalt  # a result of 2 x 2 targets
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 5 and "http" not in html.split("<body>")[1].split("Figures")[0]
    state = json.loads((out / "reproduce.json").read_text())
    assert state["scale"] == "smoke" and set(state["stages"]) == {s.name for s in stages("smoke")}
    commit = run_folders.git_commit()  # each stage records the commit and machine it ran on
    assert all(s["commit"] == commit and "cores" in s["machine"] for s in state["stages"].values()), state
    cal = json.loads((out / "calibrate" / "config.json").read_text())
    assert state["stages"]["calibrate"]["commit"] == cal["git_commit"]  # recorded from its folder
    assert f"commit `{commit}`" in report and "other commits" not in report
    # report.md shows each stage's figures; --publish on the finished run copies the report and
    # those figures (the links resolve there) and none of the stages' raw data
    links = [ln.split("](")[1].rstrip(")") for ln in report.splitlines() if ln.startswith("![")]
    assert len(links) >= 5 and all((out / ln).is_file() for ln in links), links
    pub = tmp_path / "published"
    done = subprocess.run([*cmd, "--publish", str(pub)], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "published" in done.stdout, done.stderr[-3000:]
    assert (pub / "report.md").read_text() == (out / "report.md").read_text()
    assert all((pub / ln).read_bytes() == (out / ln).read_bytes() for ln in links)
    assert sorted(p.suffix for p in pub.rglob("*") if p.is_file()) == sorted([".md", ".html", ".json"]
                                                                            + [".png"] * len(links))
    # the report and the stages' record name paths relative to the reproduction folder, so they
    # hold where the folder is published or moved: no absolute path of this machine's folder
    for text in (report, html, (pub / "reproduce.json").read_text()):
        assert str(tmp_path) not in text
    assert "--out ." in report and "--out sweep " in report and "--terrain terrains/asphalt-seed1" in report
    # another scale into the same folder is refused
    again = subprocess.run([*cmd[:-4], "--scale", "quick", "--out", str(out)], env=env, capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 2 and "scale 'smoke'" in again.stderr


def test_learned_policies_stand_beside_the_papers_controllers_in_the_report():
    from snakenav.experiments import reproduce

    shipped = reproduce.shipped_policies() + ("navigator", "asphalt", "gravel-sand")
    full = {s.name: s for s in reproduce.stages("full")}
    learned = {s.name: s for s in reproduce._learned_stages("full", shipped)}
    # each learned stage runs the protocol of the paper's controller on that experiment, its policy swapped in
    for name, twin in (("navigator-asphalt", "asphalt-plain"), ("complex-trained", "complex-combined")):
        a, b = list(learned[name].argv), list(full[twin].argv)
        i = b.index("--policy")
        assert a[:i + 1] + a[i + 2:] == b[:i + 1] + b[i + 2:] and learned[name].terrain == full[twin].terrain
    assert learned["navigator-court-III"].argv[learned["navigator-court-III"].argv.index("--grid") + 1] == "17"
    without = tuple(n for n in shipped if n not in ("navigator", "asphalt", "gravel-sand"))
    assert not reproduce._learned_stages("full", without)  # none shipped: no learned stage
    rows = [{"key": "court-I-switch", "ours": 91.0, "unit": "%"}, {"key": "court-I-fresh", "ours": 83.25, "unit": "%"},
            {"key": "navigator-court-I", "ours": 99.5, "unit": "%"},
            {"key": "navigator-complex-reached", "ours": 88.0, "unit": "%"}]
    table = reproduce._side_by_side(rows, list(learned.values()))
    assert "| court I (3c) | 86.2 % | 91.0 % (switch) | 83.2 % | 99.5 % |" in table
    assert "| complex terrain, reached (5e) | about 30 % | — | — | 88.0 % |" in table
    assert reproduce._side_by_side(rows, [full["court-I-switch"]]) == []  # no learned stage: no table
