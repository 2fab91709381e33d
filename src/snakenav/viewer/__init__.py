"""Seeing the runs: body recording, the 3D browser viewer (``snakenav view``) and videos
(``snakenav video``).  docs/viewer.md describes them.

Modules (imported on use; importing this package does nothing):

* :mod:`.record`: ``--record-bodies``: whole bodies at a frame rate (``bodies.npz``);
* :mod:`.scene`: a run folder as a :class:`~.scene.Scene` (bodies, ground raster, targets);
* :mod:`.html`: the self-contained page (three.js inlined), :mod:`.view` its command;
* :mod:`.video`: the MP4 command (matplotlib frames, imageio-ffmpeg);
* :mod:`.browser`: headless Chromium over the DevTools protocol, for the tests and the
  screenshots (:mod:`.screenshots`).
"""

__all__ = ["record", "scene", "html", "view", "video", "browser", "screenshots"]
