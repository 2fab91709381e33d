"""The viewer's HTML without a browser: three.js found and inlined (never fetched), the data
block round-trips, a 3-snake 20 s run stays under 5 MB, bad inputs are refused clearly."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from _viewer_data import synthetic_scene

from snakenav.viewer import html as vhtml

ROOT = Path(__file__).resolve().parents[2]


def test_pinned_three_version_is_the_makefiles():
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"^THREE_VERSION := (\S+)$", make, re.M).group(1) == vhtml.THREE_VERSION


def test_no_third_party_build_in_the_repository():
    import subprocess

    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    assert not [f for f in files if "three" in Path(f).name.lower() and f.endswith(".js")]
    assert "/.viewer-deps/" in (ROOT / ".gitignore").read_text()


def test_payload_round_trips():
    scene = synthetic_scene(snakes=2, seconds=1.0)
    data = vhtml.scene_payload(scene)
    x = np.frombuffer(base64.b64decode(data["x"]), "<f4").reshape(scene.x.shape)
    assert np.array_equal(x, scene.x)
    assert np.array_equal(np.frombuffer(base64.b64decode(data["time"]), "<f8"), scene.time)
    cls = np.frombuffer(base64.b64decode(data["ground"]["cls"]), np.uint8).reshape(scene.ground.cls.shape)
    assert np.array_equal(cls, scene.ground.cls)
    assert data["frames"] == scene.time.size and data["snakes"] == 2 and data["nodes"] == 51


def _have_three() -> bool:
    try:
        vhtml.find_three()
        return True
    except vhtml.ThreeMissing:
        return False


@pytest.mark.skipif(not _have_three(), reason="three.js is not installed (make viewer-deps)")
def test_page_is_self_contained_and_small(tmp_path):
    out = vhtml.write_view(synthetic_scene(), tmp_path / "view.html")
    text = out.read_text()
    size = out.stat().st_size
    assert size < 5e6, size  # a 3-snake, 20 s run at 20 frames/s
    # nothing to fetch: no external scripts, styles, images or module URLs
    assert not re.search(r"""<(script|link|img)[^>]+(src|href)=""", text)
    assert "https://" not in text.split('id="module-app"')[1]  # the viewer's own code fetches nothing
    # the modules' imports were rewritten to the inlined ones
    for name in ("three", "orbit", "app"):
        block = text.split(f'id="module-{name}">')[1].split("</script>")[0]
        assert "@snakenav-module:" in block
        for line in block.splitlines():
            if line.strip().startswith(("*", "//")):
                continue  # a doc comment (OrbitControls.js shows its own import line in one)
            assert not re.search(r"""\bfrom\s*["'](?!@snakenav-module)""", line), line[:200]
    payload = json.loads(text.split('id="snakenav-data">')[1].split("</script>")[0])
    assert payload["snakes"] == 3 and payload["frames"] == 401


def test_unknown_import_refused():
    with pytest.raises(vhtml.InputError, match="'./other.js'"):
        vhtml._rewrite("orbit", "import { A } from './other.js';\n")
    # a specifier inside a comment is not an import
    assert vhtml._rewrite("orbit", " * @three_import import { X } from 'three/addons/x.js';\n") \
        == " * @three_import import { X } from 'three/addons/x.js';\n"


def test_three_missing_is_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("SNAKENAV_THREE", str(tmp_path))
    with pytest.raises(vhtml.ThreeMissing, match="make viewer-deps"):
        vhtml.find_three()
    with pytest.raises(vhtml.ThreeMissing, match="missing build/three.core.min.js"):
        vhtml.find_three(tmp_path)
