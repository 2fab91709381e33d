"""Figures of snake runs (matplotlib, Agg backend: no display needed).

Every function takes plain arrays (batch axis last, as the engine returns them), draws one
figure, writes it to ``path`` and returns the path.  Lengths are shown in body lengths L.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

MAX_LEGEND = 12  # more snakes than this: the legend lists the first ones and says how many more


def _pyplot():
    import matplotlib  # noqa: PLC0415  (lazy: importing snakenav must not touch matplotlib)

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def snake_colours(batch: int):
    """One distinct colour per snake: tab10 up to 10 snakes, then viridis."""
    plt = _pyplot()
    cmap = plt.get_cmap("tab10") if batch <= 10 else plt.get_cmap("viridis")
    return [cmap(i if batch <= 10 else i / max(batch - 1, 1)) for i in range(batch)]


def _legend(ax, handles, labels, batch: int, **kw):
    shown = min(batch, MAX_LEGEND)
    h, lab = list(handles[:shown]), list(labels[:shown])
    if batch > shown:
        h.append(ax.plot([], [], " ")[0])
        lab.append(f"... and {batch - shown} more")
    ax.legend(h, lab, fontsize="small", framealpha=0.85, **kw)


def top_view(com_track: np.ndarray, snapshots: np.ndarray, labels: Sequence[str], length: float,
             path: str | Path, snapshot_times: Sequence[float] | None = None,
             title: str = "Top view") -> Path:
    """Centre-of-mass tracks seen from above, with body snapshots.

    com_track: (K, 3, B) [m]; snapshots: (S, 3, n+1, B) node positions [m] at S instants
    (drawn faint to solid, the last one with a dot at the head); labels: (B,) legend text.
    """
    plt = _pyplot()
    com_track = np.asarray(com_track)
    snapshots = np.asarray(snapshots)
    B = com_track.shape[2]
    colours = snake_colours(B)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), constrained_layout=True)
    handles = []
    S = snapshots.shape[0]
    for b in range(B):
        c = colours[b]
        for s in range(S):
            alpha = 0.15 + 0.55 * (s + 1) / S
            ax.plot(snapshots[s, 0, :, b] / length, snapshots[s, 1, :, b] / length, color=c,
                    lw=1.6, alpha=alpha, solid_capstyle="round")
        if S:
            ax.plot(snapshots[-1, 0, -1, b] / length, snapshots[-1, 1, -1, b] / length, "o",
                    color=c, ms=4)
        (h,) = ax.plot(com_track[:, 0, b] / length, com_track[:, 1, b] / length, color=c, lw=1.0,
                       ls="--")
        ax.plot(com_track[0, 0, b] / length, com_track[0, 1, b] / length, "x", color=c, ms=6)
        handles.append(h)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    sub = "dashed: centre of mass (x: start); solid: body, faint to dark over time, dot: head"
    if snapshot_times is not None and len(snapshot_times):
        sub += "\nsnapshots at t = " + ", ".join(f"{t:g}" for t in snapshot_times) + " s"
    ax.set_title(f"{title}\n{sub}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    _legend(ax, handles, labels, B, loc="best")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def side_view(snapshots: np.ndarray, labels: Sequence[str], length: float, path: str | Path,
              ground_height: float = 0.0, radius: float = 0.0,
              snapshot_times: Sequence[float] | None = None, title: str = "Side view") -> Path:
    """Height of the body's underside above the ground along the body.

    snapshots: (S, 3, n+1, B) node positions [m]; plotted against arc length from the head
    (rest arc length, s / L = 0 at the head), so lifted parts of a sidewinding or crawling
    body show at the same abscissa whatever its heading.  The last snapshot is solid, the
    earlier ones faint.
    """
    plt = _pyplot()
    snapshots = np.asarray(snapshots)
    S, _, n1, B = snapshots.shape
    colours = snake_colours(B)
    s_head = np.linspace(1.0, 0.0, n1)  # node 0 is the tail
    fig, ax = plt.subplots(figsize=(7.5, 4.0), constrained_layout=True)
    handles = []
    for b in range(B):
        c = colours[b]
        for s in range(S):
            z = (snapshots[s, 2, :, b] - ground_height - radius) / length
            last = s == S - 1
            (h,) = ax.plot(s_head, z, color=c, lw=1.6 if last else 0.8, alpha=1.0 if last else 0.25)
        handles.append(h)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("arc length from the head, s / L")
    ax.set_ylabel("height of the underside above the ground, z / L")
    sub = "solid: last snapshot"
    if snapshot_times is not None and len(snapshot_times):
        sub += f" (t = {snapshot_times[-1]:g} s)"
        if len(snapshot_times) > 1:
            sub += "; faint: t = " + ", ".join(f"{t:g}" for t in snapshot_times[:-1]) + " s"
    ax.set_title(f"{title}\n{sub}", fontsize="medium")
    ax.grid(True, alpha=0.3)
    _legend(ax, handles, labels, B, loc="upper right")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


__all__ = ["top_view", "side_view", "snake_colours"]
