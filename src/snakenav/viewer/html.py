"""One self-contained HTML file of a :class:`~snakenav.viewer.scene.Scene`.

The page draws with three.js (https://threejs.org, MIT), which is not part of this repository:
it comes from the npm registry at install time (``make viewer-deps`` runs
``npm install three@THREE_VERSION`` into the git-ignored ``.viewer-deps/``) and is copied into
every ``view.html``, so nothing is fetched when the page opens.  :func:`find_three` looks for
the package in, in order: the ``three`` argument (``snakenav view --three DIR``),
``$SNAKENAV_THREE``, this checkout's ``.viewer-deps/node_modules/three`` and
``$XDG_CACHE_HOME/snakenav/node_modules/three`` (default ``~/.cache``).

three ships as ES modules (``three.module.min.js`` imports ``./three.core.min.js``; the orbit
control, ``examples/jsm/controls/OrbitControls.js``, imports ``three``).  Each module's text is
inlined in a ``<script type="text/plain">`` with its import specifiers replaced by placeholders;
a small classic script turns them into blob URLs in dependency order and imports the viewer's
own module (:file:`viewer.js`).  This works from ``file://`` pages (no import map, no server)
and is checked in a real browser by ``tests/viewer/test_viewer_browser.py``.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
from pathlib import Path

import numpy as np

from ..run_folders import InputError, atomic_write_text

__all__ = ["THREE_VERSION", "find_three", "three_modules", "scene_payload", "render_html", "write_view",
           "ThreeMissing", "install_hint"]

THREE_VERSION = "0.183.2"  # the last 0.18x release shipping minified builds (0.187 ships none)
_HERE = Path(__file__).resolve().parent
_CHECKOUT = _HERE.parents[2]  # src/snakenav/viewer -> repository root (an editable install)


class ThreeMissing(InputError):
    """three.js is not installed where :func:`find_three` looks."""


def install_hint() -> str:
    return (f"snakenav view needs three.js {THREE_VERSION} from npm: run `make viewer-deps` in the snakenav "
            f"checkout, or `npm install --prefix ~/.cache/snakenav three@{THREE_VERSION}`, or pass --three "
            f"DIR (a three package folder; also $SNAKENAV_THREE)")


def _candidates(three: str | Path | None):
    if three:
        yield Path(three), "--three"
    env = os.environ.get("SNAKENAV_THREE")
    if env:
        yield Path(env), "SNAKENAV_THREE"
    yield _CHECKOUT / ".viewer-deps" / "node_modules" / "three", "checkout"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    yield cache / "snakenav" / "node_modules" / "three", "cache"


_FILES = {"core": "build/three.core.min.js", "three": "build/three.module.min.js",
          "orbit": "examples/jsm/controls/OrbitControls.js"}


def find_three(three: str | Path | None = None) -> Path:
    """The three package folder (holding ``package.json`` and the files the page needs)."""
    for path, origin in _candidates(three):
        if (path / "node_modules" / "three").is_dir():
            path = path / "node_modules" / "three"
        if all((path / f).is_file() for f in _FILES.values()):
            return path
        if origin in ("--three", "SNAKENAV_THREE"):
            missing = [f for f in _FILES.values() if not (path / f).is_file()]
            raise ThreeMissing(f"{origin} = {str(path)!r} is not a three {THREE_VERSION} package folder "
                               f"(missing {', '.join(missing)}); {install_hint()}")
    raise ThreeMissing(install_hint())


# import specifiers each module may use, and the module they name
_IMPORTS = {
    "core": {},
    "three": {"./three.core.min.js": "core", "./three.core.js": "core"},
    "orbit": {"three": "three"},
    "app": {"three": "three", "three/addons/controls/OrbitControls.js": "orbit"},
}
# a static import/export statement (at the start of the text, a line or after ';' or '}': not in a
# comment such as OrbitControls.js's " * @three_import import { ... } from '...'")
_SPEC = re.compile(r"""((?:^|[;}\n])\s*(?:import|export)\b[^;'"]*?\bfrom\s*)(["'])([^"'\n]+)\2""")


def _rewrite(name: str, text: str) -> str:
    """Replace the module's import specifiers by placeholders "@snakenav-module:<name>@"."""
    allowed = _IMPORTS[name]

    def sub(m):
        spec = m.group(3)
        if spec not in allowed:
            raise InputError(f"the {name} module imports {spec!r}, which the viewer does not inline "
                             f"(three {THREE_VERSION} expected)")
        return f'{m.group(1)}"@snakenav-module:{allowed[spec]}@"'

    return _SPEC.sub(sub, text)


def three_modules(three: str | Path | None = None) -> tuple[dict[str, str], str]:
    """({core, three, orbit}: module texts with placeholder imports, three's version)."""
    pkg = find_three(three)
    try:
        version = json.loads((pkg / "package.json").read_text()).get("version", "?")
    except (OSError, ValueError):
        version = "?"
    return {name: _rewrite(name, (pkg / rel).read_text(encoding="utf-8")) for name, rel in _FILES.items()}, version


def _b64(a: np.ndarray, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode()


def scene_payload(scene, view: str = "3d") -> dict:
    """The JSON the page reads (arrays base64-encoded)."""
    g = scene.ground
    cls = np.where(g.cls < 0, 255, g.cls).astype(np.uint8)
    ground = {"kind": g.kind, "nx": int(g.xs.size), "ny": int(g.ys.size), "x0": float(g.xs[0]),
              "x1": float(g.xs[-1]), "y0": float(g.ys[0]), "y1": float(g.ys[-1]), "cls": _b64(cls, np.uint8),
              "names": list(g.names), "colours": list(g.colours), "height": float(g.height), "source": g.source}
    if g.z is not None:
        ground["z"] = _b64(g.z, np.float32)
    return {
        "title": scene.title, "kind": scene.kind, "note": scene.note, "info": scene.info, "view": view,
        "frames": int(scene.x.shape[0]), "snakes": int(scene.x.shape[1]), "nodes": int(scene.x.shape[2]),
        "time": _b64(scene.time, np.float64), "x": _b64(scene.x, np.float32),
        "labels": list(scene.labels), "colours": list(scene.colours),
        "endTime": [float(v) for v in scene.end_time], "outcome": list(scene.outcome),
        "radius": float(scene.radius), "length": float(scene.length),
        "targets": None if scene.targets is None else np.asarray(scene.targets, float).tolist(),
        "successRadius": float(scene.success_radius), "hz": float(scene.hz), "ground": ground,
    }


def _script_text(text: str, what: str) -> str:
    """Text safe inside <script type="text/plain"> (the HTML parser ends it at '</script')."""
    low = text.lower()
    if "</script" in low or "<!--" in low:
        raise InputError(f"{what} contains '</script' or '<!--' and cannot be inlined as is")
    return text


_LOADER = """
window.snakenavViewer = {ready: false, errors: []};
window.addEventListener("error", e => { window.snakenavViewer.errors.push(String(e.message || e)); showError(e.message); });
window.addEventListener("unhandledrejection", e => { window.snakenavViewer.errors.push(String(e.reason)); showError(e.reason); });
function showError(msg) { const b = document.getElementById("error"); b.hidden = false; b.textContent = "viewer error: " + msg; }
(function () {
  const urls = {};
  const text = id => document.getElementById(id).textContent;
  const link = src => src.replace(/"@snakenav-module:([a-z]+)@"/g, (m, name) => JSON.stringify(urls[name]));
  for (const name of ["core", "three", "orbit", "app"]) {
    urls[name] = URL.createObjectURL(new Blob([link(text("module-" + name))], {type: "text/javascript"}));
  }
  import(urls.app).catch(e => { console.error("snakenav viewer failed to start:", e); showError(e); });
})();
"""

_CSS = """
html, body { margin: 0; height: 100%; font: 13px/1.35 system-ui, sans-serif; color: #1d232b; overflow: hidden; }
#view { position: absolute; inset: 0; width: 100%; height: 100%; display: block; }
#bar { position: absolute; left: 0; right: 0; bottom: 0; display: flex; gap: 8px; align-items: center;
       padding: 6px 10px; background: rgba(255,255,255,0.88); border-top: 1px solid #c9d0d8; }
#bar input[type=range] { flex: 1; }
#panel { position: absolute; top: 8px; left: 8px; max-width: 520px; max-height: calc(100% - 70px); overflow: auto;
         padding: 8px 10px; background: rgba(255,255,255,0.88); border: 1px solid #c9d0d8; border-radius: 6px; }
#title { font-weight: 600; margin-bottom: 4px; }
#note { color: #8a4b00; margin-bottom: 4px; }
#error { position: absolute; top: 8px; right: 8px; padding: 8px; background: #b00020; color: #fff; border-radius: 4px; }
.snake { display: grid; grid-template-columns: auto 12px auto 1fr; gap: 5px; align-items: center; white-space: nowrap; }
.swatch { width: 12px; height: 12px; border-radius: 6px; display: inline-block; }
.status { color: #4a5663; justify-self: end; padding-left: 8px; }
#time { font-variant-numeric: tabular-nums; min-width: 130px; }
button, select { font: inherit; }
"""

_BODY = """
<canvas id="view"></canvas>
<div id="panel">
  <div id="title"></div>
  <div id="note" hidden></div>
  <div>show: <button id="all">all</button> <button id="none">none</button>
    <button id="reached" hidden>reached</button> <button id="missed" hidden>missed</button></div>
  <div id="snakes"></div>
  <div id="legend"></div>
</div>
<div id="error" hidden></div>
<div id="bar">
  <button id="play">&#9654; play</button>
  <input id="scrub" type="range" min="0" max="0" value="0" step="1" aria-label="time">
  <span id="time"></span>
  <label>speed <select id="speed"><option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
    <option value="1" selected>1&times;</option><option value="2">2&times;</option><option value="4">4&times;</option>
    <option value="8">8&times;</option></select></label>
  <label>radius <select id="thick"><option value="1" selected>1&times;</option><option value="2">2&times;</option>
    <option value="4">4&times;</option></select></label>
  <label><input id="follow" type="checkbox"> follow</label>
  <button id="view3d">3D</button> <button id="viewtop">top</button>
</div>
"""


def render_html(scene, three: str | Path | None = None, view: str = "3d") -> str:
    """The page's text."""
    modules, version = three_modules(three)
    modules["app"] = _rewrite("app", (_HERE / "viewer.js").read_text(encoding="utf-8"))
    payload = json.dumps(scene_payload(scene, view), separators=(",", ":")).replace("</", "<\\/")
    g = scene.ground
    legend = " ".join(f'<span class="swatch" style="background:{c}"></span> {html.escape(n)}'
                      for n, c in zip(g.names, g.colours))
    body = _BODY.replace('<div id="legend"></div>',
                         f'<div id="legend">ground: {legend}{" (shaded by elevation)" if g.kind == "mesh" else ""}'
                         f'; L = {scene.length:g} m; three.js {html.escape(version)}</div>')
    parts = ["<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">",
             f"<title>{html.escape(scene.title)}</title>",
             "<meta name=\"generator\" content=\"snakenav view\">",
             f"<style>{_CSS}</style></head><body>{body}",
             f'<script type="application/json" id="snakenav-data">{payload}</script>']
    for name in ("core", "three", "orbit", "app"):
        parts.append(f'<script type="text/plain" id="module-{name}">{_script_text(modules[name], name)}</script>')
    parts.append(f"<script>{_LOADER}</script></body></html>\n")
    return "\n".join(parts)


def write_view(scene, out: str | Path, three: str | Path | None = None, view: str = "3d") -> Path:
    out = Path(out)
    text = render_html(scene, three, view)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    return out
