"""Every script in examples/ runs at its tiny size (``--tiny``) and writes what its docstring says."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import snakenav as sn

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TESTED = ("simulate_and_plot", "heightmap_terrain", "train_sb3", "evaluate_reach", "write_viewer")


def run_example(name: str, out: Path, tiny_flag: bool = True) -> str:
    """Run examples/NAME.py into ``out`` from a temporary working folder; its stdout (exit 0 asserted)."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("SNAKENAV_EXAMPLE_TINY", None)
    if not tiny_flag:
        env["SNAKENAV_EXAMPLE_TINY"] = "1"
    argv = [sys.executable, str(EXAMPLES / f"{name}.py"), "--out", str(out)] + (["--tiny"] if tiny_flag else [])
    proc = subprocess.run(argv, check=False, cwd=out.parent, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr[-3000:]}"
    return proc.stdout


def assert_picture(path: Path) -> None:
    """A PNG that is not blank: many colours and real contrast."""
    import matplotlib.image as mpimg

    assert path.stat().st_size > 20_000, path
    img = mpimg.imread(path)[..., :3]
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert img.std() > 0.05
    assert len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50


def test_every_example_is_tested_and_listed():
    scripts = sorted(p.stem for p in EXAMPLES.glob("*.py"))
    assert scripts == sorted(TESTED)
    readme = (EXAMPLES / "README.md").read_text()
    for name in scripts:
        assert f"({name}.py)" in readme, name
        text = (EXAMPLES / f"{name}.py").read_text()
        assert text.startswith('"""') and "--tiny" in text and "def main(argv=None)" in text, name
        assert 30 <= len(text.splitlines()) <= 90, (name, len(text.splitlines()))


def test_simulate_and_plot(tmp_path):
    out = tmp_path / "sim"
    stdout = run_example("simulate_and_plot", out, tiny_flag=False)  # SNAKENAV_EXAMPLE_TINY=1 instead of --tiny
    assert_picture(out / "simulate.png")
    data = np.load(out / "tracks.npz")
    assert data["com"].shape == (3 * 20, 3, 2) and data["bodies"].shape == (3, 3, 51, 2)  # 2 snakes, 3 s
    assert np.all(np.isfinite(data["com"])) and data["time"][-1] == pytest.approx(3.0)
    moved = np.linalg.norm(data["com"][-1, :2] - data["com"][0, :2], axis=0)
    assert np.all(moved > 0.05), moved  # the gait moves every snake (> 4 cm in 3 s)
    assert stdout.count("centre of mass moved") == 2


def test_heightmap_terrain(tmp_path):
    out = tmp_path / "terrain"
    stdout = run_example("heightmap_terrain", out)
    assert_picture(out / "terrain.png")
    n_faces = int(re.search(r"terrain: (\d+) triangles", stdout).group(1))
    mesh = sn.load_mesh(out / "terrain.obj")  # what `snakenav simulate --terrain` reads
    assert mesh.n_faces == n_faces == 2 * 200 * 200  # 2 m at 1 cm
    assert set(mesh.class_names) == {"anisotropic", "isotropic"}
    assert np.ptp(mesh.vertices[:, 2]) > 0.01  # the bumps are there
    com = np.load(out / "tracks.npz")["com"]
    assert np.all(np.isfinite(com)) and com.shape[2] == 2
    assert np.linalg.norm(com[-1, :2, 1] - com[0, :2, 1]) > 0.1  # the lifted snake crawls over the bumps
    assert np.all(com[:, 2] > mesh.vertices[:, 2].min())  # on the surface, not through it
    assert "off-terrain element-steps: 0" in stdout


@pytest.mark.slow
def test_train_sb3(tmp_path):
    out = tmp_path / "train"
    stdout = run_example("train_sb3", out)
    summary = json.loads((out / "train.json").read_text())
    assert summary["steps"] == 64 and summary["loaded_acts_as_sb3"] is True
    assert "acts as the SB3 model: True" in stdout
    policy = sn.load_policy(out / "policy.zip")
    assert policy.meta["task"]["friction"] == "anisotropic" and policy.meta["snake"]["n_elem"] == 51 - 1
    controller = sn.load_controller(str(out / "policy.zip"))
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 6)).astype(np.float32)
    actions = controller.act(obs)
    assert actions.shape == (5, 2) and np.all(np.abs(actions) <= 1)
    assert np.ptp(actions, axis=0).max() > 0  # the network's output depends on its input
    assert np.array_equal(controller.act(obs), actions)  # mean actions: repeatable


@pytest.mark.slow
def test_evaluate_reach(tmp_path):
    out = tmp_path / "reach"
    stdout = run_example("evaluate_reach", out)
    summary = json.loads((out / "summary.json").read_text())
    m = re.search(r"(\d+)/(\d+) targets reached in 10 s, success rate ([0-9.]+)", stdout)
    assert m, stdout
    assert int(m.group(2)) == summary["n_targets"] == 4 and int(m.group(1)) == summary["n_success"]
    assert float(m.group(3)) == pytest.approx(summary["success_rate"], abs=5e-4)
    assert summary["success_rate"] >= 0.5  # targets 1-1.5 L ahead: the shipped policy reaches them
    assert (out / "heatmap.png").is_file() and len((out / "targets.csv").read_text().splitlines()) == 1 + 4


@pytest.mark.slow
def test_write_viewer(tmp_path):
    from snakenav.viewer.html import ThreeMissing, find_three

    try:
        find_three()
    except ThreeMissing:  # as tests/test_viewer_browser.py: a local run skips, CI fails
        if os.environ.get("CI") == "true":
            pytest.fail("three.js is missing on CI (make viewer-deps)")
        pytest.skip("three.js is not installed (make viewer-deps)")
    out = tmp_path / "viewer"
    stdout = run_example("write_viewer", out)
    page = out / "view.html"
    assert str(page) in stdout and page.stat().st_size > 100_000  # three.js is inlined
    text = page.read_text()
    assert 'id="module-three"' in text and not re.search(r"""<script[^>]+src=""", text)
    payload = json.loads(text.split('id="snakenav-data">')[1].split("</script>")[0])
    assert payload["snakes"] == 2 and payload["frames"] == 3 * 10 + 1  # 2 snakes, 3 s at 10 frames/s
    bodies = np.load(out / "bodies.npz")
    assert bodies["x"].shape[0] == payload["frames"] and np.all(np.isfinite(bodies["x"]))
    from snakenav.viewer.browser import find_chromium

    if find_chromium() is None:  # where Chromium is installed, the page draws both snakes without an error
        return
    pytest.importorskip("websocket")
    from snakenav.viewer.browser import HeadlessChromium, inspect_view

    with HeadlessChromium() as browser:
        seen = inspect_view(browser, page)
    assert seen["errors"] == [] and seen["n_snakes"] == seen["drawn"] == 2 and seen["frames"] == 31
    assert seen["time_text"].startswith("t = 3.00 s")
