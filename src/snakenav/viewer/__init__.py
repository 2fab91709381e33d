"""Seeing the runs: the 3D browser viewer (``snakenav view``) and videos (``snakenav video``) of
run folders whose bodies were recorded (``--record-bodies``, :mod:`snakenav.rl.recording`).
docs/viewer.md describes them.

Modules (imported on use; importing this package does nothing):

* :mod:`.scene`: a run folder as a :class:`~.scene.Scene` (bodies, ground raster, targets);
* :mod:`.html`: the self-contained page (three.js inlined), :mod:`.view` its writer;
* :mod:`.video`: the MP4 writer (matplotlib frames, imageio-ffmpeg);
* :mod:`.browser`: headless Chromium over the DevTools protocol, for the tests and the
  README's screenshots (``scripts/viewer_screenshots.py``).
"""

__all__ = ["scene", "html", "view", "video", "browser"]
