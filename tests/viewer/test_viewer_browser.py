"""``snakenav view`` in a real browser: headless Chromium opens each view.html, and the page
logs no error, draws a non-blank canvas with as many snakes as the run has, and, scrubbed to
the end through its time slider, draws the heads where the run's last frame has them.

Needs Chromium (Debian: ``apt-get install chromium``) and three.js (``make viewer-deps``); a
local run without them skips with the reason, CI (``CI=true``) fails instead.
"""

from __future__ import annotations

import io
import os

import numpy as np
import pytest

from snakenav import cli
from snakenav.viewer.scene import load_scene

pytest.importorskip("websocket", reason="websocket-client is not installed (pip install -e '.[test]')")

from snakenav.viewer.browser import HeadlessChromium, find_chromium, inspect_view, set_all_snakes  # noqa: E402
from snakenav.viewer.html import ThreeMissing, find_three  # noqa: E402


def _need(what: str, ok: bool) -> None:
    if ok:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"{what} is missing on CI (.ci/run installs it)")
    pytest.skip(f"{what} is not installed", allow_module_level=True)


_need("Chromium (apt-get install chromium, or set SNAKENAV_CHROMIUM)", find_chromium() is not None)
try:
    find_three()
    HAVE_THREE = True
except ThreeMissing:
    HAVE_THREE = False
_need("three.js (make viewer-deps)", HAVE_THREE)

TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 3-snake court-I run, a 2-snake mesh-terrain run, a 9-target reach run (3 recorded), a
    3-phase sweep on both frictions (6 snakes)."""
    root = tmp_path_factory.mktemp("views")
    assert cli.main(["simulate", "--court", "court-I", "--lift", "1", "--phase", "0.2", "0.45", "0.7",
                     "--time", "2", "--record-bodies", "10", *TINY, "--out", str(root / "court")]) == 0
    assert cli.main(["terrain", "generate", "gravel-sand", "--seed", "3", "--size", "2", "--resolution", "0.04",
                     "--out", str(root / "t.obj")]) == 0
    assert cli.main(["simulate", "--terrain", str(root / "t.obj"), "--tail", "-0.4", "0", "--lift", "1",
                     "--phase", "0.2", "0.7", "--time", "2", "--record-bodies", "10", *TINY,
                     "--out", str(root / "mesh")]) == 0
    assert cli.main(["reach", "--policy", "steer", "--grid", "3", "--time", "3", "--record-bodies", "5",
                     "--record-targets", "0", "4", "7", "--no-progress", "--out", str(root / "reach")]) == 0
    assert cli.main(["sweep", "--phases", "3", "--time", "2", "--window", "1", "--record-bodies", "5", *TINY,
                     "--out", str(root / "sweep")]) == 0
    for name in ("court", "mesh", "reach", "sweep"):
        assert cli.main(["view", str(root / name)]) == 0
    return root


@pytest.fixture(scope="module")
def browser():
    with HeadlessChromium() as b:
        yield b


def _png(data: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    return mpimg.imread(io.BytesIO(data), format="png")[..., :3]


def _busy(img: np.ndarray, background=(0xee / 255, 0xf1 / 255, 0xf5 / 255)) -> float:
    """Fraction of pixels that are not the page background."""
    return float((np.abs(img - np.asarray(background)).max(axis=2) > 0.03).mean())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["court", "mesh", "reach", "sweep"])
def test_page_draws_the_run(runs, browser, name):
    scene = load_scene(runs / name)
    r = inspect_view(browser, runs / name / "view.html", radius="2")
    assert r["errors"] == []
    fetched = [u for u in browser.requests() if not u.startswith(("file:", "blob:", "data:"))]
    assert fetched == []  # nothing from the network: three.js is inlined
    assert r["n_snakes"] == scene.n_snakes and r["drawn"] == scene.n_snakes
    img = _png(r["png_end"])
    assert _busy(img) > 0.3  # the ground and the snakes cover the canvas
    assert np.unique((img * 31).astype(int).reshape(-1, 3), axis=0).shape[0] > 50  # shaded, not one colour
    # scrubbed to the end: each head ball is where the run's last frame (or the snake's end) has it
    assert r["frame_end"] == scene.x.shape[0] - 1
    expected = np.array([scene.x[scene.frame_at(scene.time[-1], s), s, -1] for s in range(scene.n_snakes)])
    assert np.allclose(np.asarray(r["heads_end"]), expected, atol=1e-6)
    assert r["time_text"].startswith(f"t = {scene.time[-1]:.2f} s")
    if name == "reach":
        assert all(s.split(" ")[0] in ("reached", "missed", "failed") for s in r["status_end"]), r["status_end"]
    else:
        assert all(s.startswith(("finished", "failed")) for s in r["status_end"]), r["status_end"]


def test_selector_hides_and_shows_snakes(runs, browser):
    r = inspect_view(browser, runs / "court" / "view.html", radius="4")
    with_snakes = _png(r["png_end"])
    assert set_all_snakes(browser, False) == 0
    without = _png(browser.screenshot())
    changed = (np.abs(with_snakes - without).max(axis=2) > 0.1).sum()
    assert changed > 300 * r["n_snakes"], changed  # the bodies' pixels are gone
    assert set_all_snakes(browser, True) == r["n_snakes"]
    assert browser.errors() == []


def test_play_and_follow(runs, browser):
    browser.open(runs / "court" / "view.html")
    v = "window.snakenavViewer"
    browser.evaluate(f"{v}.play()")
    # playing advances the time (wait for it: software WebGL on a loaded machine draws slowly)
    state = browser.evaluate(f"""new Promise(r => {{ const t0 = performance.now(); (function wait() {{
        if ({v}.frame > 0 || performance.now() - t0 > 10000) r([{v}.frame, {v}.ticks, {v}.simTime]);
        else setTimeout(wait, 50); }})(); }})""")
    assert state[0] > 0, state
    browser.evaluate(f"{v}.pause()")
    browser.evaluate("document.getElementById('follow').click()")
    browser.evaluate(f"{v}.setFrame(0)")
    before = np.asarray(browser.evaluate(f"{v}.cameraTarget()"))
    last = browser.evaluate(f"{v}.frames") - 1
    browser.evaluate(f"{v}.setFrame({last})")
    after = np.asarray(browser.evaluate(f"{v}.cameraTarget()"))
    scene = load_scene(runs / "court")
    # the camera followed the snakes: its target moved by their (tail, middle, head) mean
    mean = lambda k: scene.x[k][:, [0, scene.x.shape[2] // 2, -1]].reshape(-1, 3).mean(axis=0)  # noqa: E731
    assert np.allclose(after - before, mean(last) - mean(0), atol=1e-5)
    assert browser.errors() == []


def test_view_errors_exit_2(runs, tmp_path, capsys, monkeypatch):
    (tmp_path / "empty").mkdir()
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "config.json").write_text('{"command": "train", "config": {}}')
    for folder, message in ((tmp_path / "nope", "does not exist"), (tmp_path / "empty", "no config.json"),
                            (tmp_path / "train", "is a 'train' run folder")):
        with pytest.raises(SystemExit) as exc:
            cli.main(["view", str(folder)])
        assert exc.value.code == 2 and message in capsys.readouterr().err
    # a reach folder without bodies says how to record them
    cli.main(["reach", "--policy", "steer", "--grid", "2", "--time", "1", "--no-progress", "--out", str(tmp_path / "r")])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        cli.main(["view", str(tmp_path / "r")])
    assert exc.value.code == 2 and "--record-bodies 10" in capsys.readouterr().err
    # three.js missing: one line that says how to install it
    monkeypatch.setenv("SNAKENAV_THREE", str(tmp_path / "empty"))
    with pytest.raises(SystemExit) as exc:
        cli.main(["view", str(runs / "court")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "make viewer-deps" in err and "SNAKENAV_THREE" in err


def test_3_snake_20_s_page_is_small_and_opens_fast(browser, tmp_path):
    """The budget of issue 16: a 3-snake, 20 s run (51 nodes, 20 frames/s) under 5 MB, ready in
    under 2 s (navigation to the viewer's first drawn frame; the best of two loads)."""
    from _viewer_data import synthetic_scene

    from snakenav.viewer.html import write_view

    page = write_view(synthetic_scene(snakes=3, nodes=51, seconds=20.0, hz=20.0), tmp_path / "view.html")
    assert page.stat().st_size < 5e6
    times = [browser.open(page) for _ in range(2)]
    assert browser.evaluate("window.snakenavViewer.drawnSnakes()") == 3
    assert min(times) < 2.0, times
