"""Test data of the viewer tests: a scene of the size of a real run."""

from __future__ import annotations

import numpy as np

from snakenav.viewer.scene import GroundRaster, Scene


def synthetic_scene(snakes=3, nodes=51, seconds=20.0, hz=20.0, targets=False) -> Scene:
    """A scene of the size of a real run (the viewer's cost depends on the sizes only)."""
    t = np.arange(int(seconds * hz) + 1) / hz
    s = np.linspace(0, 0.8, nodes)
    x = np.zeros((t.size, snakes, nodes, 3), np.float32)
    for b in range(snakes):
        x[:, b, :, 0] = s[None, :] + 0.02 * t[:, None]
        x[:, b, :, 1] = 0.05 * np.sin(2 * np.pi * (s[None, :] / 0.4 - t[:, None])) + 0.3 * b
        x[:, b, :, 2] = 0.009
    xs, ys = np.linspace(-1, 2, 256), np.linspace(-1, 1.6, 222)
    ground = GroundRaster("plane", xs, ys, (xs[None, :] ** 2 + ys[:, None] ** 2 < 1).astype(np.int16),
                          ["isotropic", "anisotropic"], ["#e3c98a", "#8c8c96"])
    return Scene("simulate", "synthetic", t, x, [f"snake {b}" for b in range(snakes)], ["#1f77b4", "#ff7f0e",
                 "#2ca02c"][:snakes], np.full(snakes, t[-1]), ["finished"] * snakes, 0.009, 0.8, ground,
                 targets=np.zeros((snakes, 2)) if targets else None, success_radius=0.24 if targets else 0.0)
