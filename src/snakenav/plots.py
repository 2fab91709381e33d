"""Figures of snake runs (matplotlib, Agg backend: no display needed).

Every function takes plain arrays (batch axis last, as the engine returns them), draws one
figure, writes it to ``path`` and returns the path.  Lengths are shown in body lengths L.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .extras import require
from .ground.courts import court_names, material_grid
from .ground.mesh import SNAKE_RADIUS
from .ground.rasters import classes_at, elevation_raster
from .run_folders import save_figure

MAX_LEGEND = 12  # more snakes than this: the legend lists the first ones and says how many more


def _pyplot():
    matplotlib = require("matplotlib")

    matplotlib.use("Agg", force=True)
    plt = require("matplotlib.pyplot")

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


# colours of friction classes in maps (anisotropic: grey asphalt/gravel, isotropic: sand)
MATERIAL_COLOURS = {"anisotropic": "#8c8c96", "isotropic": "#e3c98a"}
_EXTRA_COLOURS = ("#7fa37a", "#a0705a", "#6a8fb3")


def _material_colours(names: Sequence[str]):
    return [MATERIAL_COLOURS.get(n, _EXTRA_COLOURS[i % len(_EXTRA_COLOURS)]) for i, n in enumerate(names)]


def _edges(c: np.ndarray) -> tuple[float, float]:
    h = 0.5 * (c[1] - c[0]) if len(c) > 1 else 0.5
    return float(c[0] - h), float(c[-1] + h)


def draw_materials(ax, xs, ys, classes, names: Sequence[str], length: float, alpha: float = 1.0):
    """Draw a material raster: classes (ny, nx) index ``names`` at pixel centres xs, ys [m].

    Returns legend handles (one patch per material present).
    """
    ListedColormap = require("matplotlib.colors", "ListedColormap")
    Patch = require("matplotlib.patches", "Patch")

    colours = _material_colours(names)
    ext = (*np.divide(_edges(xs), length), *np.divide(_edges(ys), length))
    ax.imshow(np.asarray(classes), origin="lower", extent=ext, cmap=ListedColormap(colours),
              vmin=-0.5, vmax=len(names) - 0.5, interpolation="nearest", alpha=alpha, zorder=0)
    present = set(np.unique(classes).tolist())
    return [Patch(facecolor=colours[i], edgecolor="k", lw=0.5, label=n)
            for i, n in enumerate(names) if i in present]


def draw_elevation(ax, xs, ys, z, classes, names: Sequence[str], length: float, radius: float):
    """Draw an elevation raster z (ny, nx) [m] in units of ``radius`` with material outlines.

    classes (ny, nx): friction class index per pixel (-1: none); the boundaries between classes
    are drawn as black contour lines.  Returns the image (for a colour bar).
    """
    z = np.asarray(z, dtype=np.float64)
    ext = (*np.divide(_edges(xs), length), *np.divide(_edges(ys), length))
    zr = z / radius
    finite = np.isfinite(zr)
    lo = np.nanmin(zr) if finite.any() else 0.0
    im = ax.imshow(zr - lo, origin="lower", extent=ext, cmap="terrain", interpolation="nearest",
                   zorder=0)
    classes = np.asarray(classes)
    if classes is not None and len(set(np.unique(classes[classes >= 0]).tolist())) > 1:
        gx, gy = np.meshgrid(np.asarray(xs) / length, np.asarray(ys) / length)
        for k in np.unique(classes[classes >= 0])[:-1]:
            ax.contour(gx, gy, (classes > k).astype(float), levels=[0.5], colors="k",
                       linewidths=1.0, zorder=1)
    return im


def _draw_tracks(ax, tracks, length):
    tracks = np.asarray(tracks)
    colours = snake_colours(tracks.shape[2])
    for b in range(tracks.shape[2]):
        ax.plot(tracks[:, 0, b] / length, tracks[:, 1, b] / length, color="w", lw=3.0, zorder=2)
        ax.plot(tracks[:, 0, b] / length, tracks[:, 1, b] / length, color=colours[b], lw=1.5, zorder=3)
        ax.plot(tracks[0, 0, b] / length, tracks[0, 1, b] / length, "x", color=colours[b], ms=7,
                mew=2, zorder=3)
        ax.plot(tracks[-1, 0, b] / length, tracks[-1, 1, b] / length, "o", color=colours[b], ms=5,
                zorder=3)


def court_figure(panels, names: Sequence[str], length: float, path: str | Path,
                 tracks: np.ndarray | None = None, title: str | None = None) -> Path:
    """One panel per court: panels is a list of (title, xs, ys, classes (ny, nx)) rasters [m];
    names: the material names the classes index; tracks (K, 3, B) [m] drawn on every panel."""
    plt = _pyplot()
    n = len(panels)
    cols = 1 if n == 1 else 2
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.9 * rows), constrained_layout=True,
                             squeeze=False)
    handles = []
    for ax, (name, xs, ys, cls) in zip(axes.ravel(), panels):
        h = draw_materials(ax, xs, ys, cls, names, length)
        handles.extend(x for x in h if x.get_label() not in {y.get_label() for y in handles})
        if tracks is not None:
            _draw_tracks(ax, tracks, length)
        ax.set_title(name.replace(": ", "\n", 1), fontsize="medium")
        ax.set_xlabel("x / L")
        ax.set_ylabel("y / L")
        ax.set_aspect("equal")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles),
               title="friction class (anisotropic: \u03bc_t/\u03bc_f = 10, isotropic: 1)")
    if title:
        fig.suptitle(title)
    path = Path(path)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def elevation_figure(xs, ys, z, classes, names: Sequence[str], length: float, radius: float,
                     path: str | Path, title: str = "Elevation", tracks: np.ndarray | None = None) -> Path:
    """Elevation map (Z above the lowest point, in units of R) with material outlines and
    optional centre-of-mass tracks (K, 3, B) [m]; axes in units of L."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 6.0), constrained_layout=True)
    im = draw_elevation(ax, xs, ys, z, classes, names, length, radius)
    fig.colorbar(im, ax=ax, label="Z / R (above the lowest point)", shrink=0.85)
    if tracks is not None:
        _draw_tracks(ax, tracks, length)
    present = sorted(set(np.unique(np.asarray(classes)[np.asarray(classes) >= 0]).tolist()))
    sub = "classes: " + ", ".join(names[i] for i in present)
    if len(present) > 1:
        sub += " (black: boundaries)"
    if tracks is not None:
        sub += "\ncentre-of-mass track (x: start, dot: end)"
    ax.set_title(f"{title}\n{sub}", fontsize="medium")
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_aspect("equal")
    path = Path(path)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def top_view(com_track: np.ndarray, snapshots: np.ndarray, labels: Sequence[str], length: float,
             path: str | Path, snapshot_times: Sequence[float] | None = None,
             title: str = "Top view", materials=None, elevation=None, radius: float = 0.009) -> Path:
    """Centre-of-mass tracks seen from above, with body snapshots.

    com_track: (K, 3, B) [m]; snapshots: (S, 3, n+1, B) node positions [m] at S instants
    (drawn faint to solid, the last one with a dot at the head); labels: (B,) legend text.
    Underneath, optionally: ``materials`` = (xs, ys, classes (ny, nx), names), a friction-map
    raster (a court), or ``elevation`` = (xs, ys, z (ny, nx) [m], classes, names), a terrain
    drawn in units of ``radius``.
    """
    plt = _pyplot()
    com_track = np.asarray(com_track)
    snapshots = np.asarray(snapshots)
    B = com_track.shape[2]
    colours = snake_colours(B)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), constrained_layout=True)
    extra = []
    if materials is not None:
        xs, ys, cls, names = materials
        extra = draw_materials(ax, xs, ys, cls, names, length, alpha=0.8)
    if elevation is not None:
        xs, ys, z, cls, names = elevation
        im = draw_elevation(ax, xs, ys, z, cls, names, length, radius)
        fig.colorbar(im, ax=ax, label="Z / R (above the lowest point shown)", shrink=0.8)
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
    if extra:
        ax.add_artist(ax.get_legend())
        ax.legend(handles=extra, loc="lower right", fontsize="small", title="ground")
    path = Path(path)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def side_view(snapshots: np.ndarray, labels: Sequence[str], length: float, path: str | Path,
              ground_height: float = 0.0, radius: float = 0.0,
              snapshot_times: Sequence[float] | None = None, title: str = "Side view") -> Path:
    """Height of the body's underside above the ground along the body.

    snapshots: (S, 3, n+1, B) node positions [m]; plotted against arc length from the head
    (rest arc length, s / L = 0 at the head), so lifted parts of a sidewinding or crawling
    body show at the same abscissa whatever its heading.  The last snapshot is solid, the
    earlier ones faint.  ground_height [m]: a scalar (a plane) or (S, n+1, B), the terrain
    surface under each node.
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
            g = ground_height[s, :, b] if np.ndim(ground_height) else ground_height
            z = (snapshots[s, 2, :, b] - g - radius) / length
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
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


__all__ = ["top_view", "side_view", "snake_colours", "court_figure", "elevation_figure",
           "draw_materials", "draw_elevation", "MATERIAL_COLOURS"]


def _draw_court_boundary(ax, ground, L: float, extent) -> None:
    """The boundary between the materials (white dashed line) of ``ground`` (a
    :class:`~snakenav.ground.contact.Ground`: a court's plane or a terrain mesh; None: nothing)
    over ``extent`` [L], if any."""
    if ground is None:
        return
    if ground.mesh is not None:
        mesh = ground.mesh
        x = np.linspace(extent[0], extent[1], 300)
        y = np.linspace(extent[2], extent[3], 300)
        X, Y = np.meshgrid(x, y)
        c = classes_at(mesh, X.ravel() * L, Y.ravel() * L).reshape(X.shape).astype(float)
        c[c < 0] = np.nan
        if np.nanmax(c) > np.nanmin(c):
            ax.contour(x, y, c, levels=[0.5], colors="w", linewidths=1.2, linestyles="--")
        return
    fmap = ground.friction
    if not getattr(fmap, "regions", None):
        return
    x = np.linspace(extent[0], extent[1], 400)
    y = np.linspace(extent[2], extent[3], 400)
    X, Y = np.meshgrid(x, y)
    m = material_grid(fmap, X * L, Y * L)
    if np.ptp(m) > 0:
        ax.contour(x, y, m, levels=[0.5], colors="w", linewidths=1.2, linestyles="--")


def plot_reach(folder, config, task, targets, res, tracks, track_index, head_tracks=None, ground=None) -> list[Path]:
    """The reachability figures of ``snakenav reach``: heatmap, action distributions, tracks.

    ``trajectories.png`` draws each example's head track (head_tracks (k, steps+1, 2) [m]: the
    head at the end of every step, where success is checked) over its centre-of-mass track
    (faint), its success circle, and marks a reached target with a star and a missed one with
    a cross at the target and a cross at the head's final position.  Without head tracks (an
    old run folder) it draws the centre-of-mass tracks only and says so.
    """
    plt = _pyplot()
    folder = Path(folder)
    L = config.snake.length
    n = config.grid
    d_e = np.asarray(res["final_distance"]).reshape(n, n)
    ok = np.asarray(res["success"])
    axis = targets[0, :n] / L
    axis_y = targets[1, ::n] / L
    lo, hi = _edges(axis) if n > 1 else (axis[0] - 0.5, axis[0] + 0.5)
    lo_y, hi_y = _edges(axis_y) if n > 1 else (axis_y[0] - 0.5, axis_y[0] + 0.5)
    tail = np.asarray(getattr(task, "tail", (0.0, 0.0))) / L
    heading = float(getattr(task, "heading", 0.0))
    head = tail + np.array([np.cos(heading), np.sin(heading)])
    title = f"{config.policy} on {task.friction} ground: {100 * ok.mean():.1f} % of {ok.size} targets in {config.time:g} s"
    paths = []

    fig, ax = plt.subplots(figsize=(5.6, 4.8), constrained_layout=True)
    im = ax.imshow(d_e, origin="lower", extent=(lo, hi, lo_y, hi_y), cmap="magma_r", vmin=0.0,
                   vmax=max(1.0, float(np.nanmax(d_e)) if np.isfinite(d_e).any() else 1.0), interpolation="nearest")
    fig.colorbar(im, ax=ax, label="final distance $d_e$ [L]")
    if n > 1:
        ax.contour(axis, axis_y, d_e, levels=[task.success_radius], colors="c", linewidths=0.8)
    _draw_court_boundary(ax, ground, L, (lo, hi, lo_y, hi_y))
    ax.plot([tail[0], head[0]], [tail[1], head[1]], "-", color="limegreen", lw=3, solid_capstyle="round",
            label="snake at start")
    ax.plot([tail[0]], [tail[1]], "o", color="limegreen", ms=4)
    ax.set_xlabel("target x [L]")
    ax.set_ylabel("target y [L]")
    ax.set_title(title, fontsize="small")
    ax.legend(fontsize="x-small", loc="upper right")
    paths.append(folder / "heatmap.png")
    save_figure(fig, paths[-1], dpi=130)
    plt.close(fig)

    d_min = np.asarray(res["min_distance"]).reshape(n, n)  # the paper's Figure 5e: the closest approach
    fig, ax = plt.subplots(figsize=(5.6, 4.8), constrained_layout=True)
    im = ax.imshow(d_min, origin="lower", extent=(lo, hi, lo_y, hi_y), cmap="magma_r", vmin=0.0,
                   vmax=max(1.0, float(np.nanmax(d_min)) if np.isfinite(d_min).any() else 1.0),
                   interpolation="nearest")
    fig.colorbar(im, ax=ax, label="minimum distance $d_{min}$ [L]")
    if n > 1:
        levels = {float(task.success_radius): "c", 1.0: "w"}  # reached, within 1 L (one line if they coincide)
        ax.contour(axis, axis_y, d_min, levels=sorted(levels), colors=[levels[k] for k in sorted(levels)],
                   linewidths=0.8)
    _draw_court_boundary(ax, ground, L, (lo, hi, lo_y, hi_y))
    within = float(np.mean(d_min < 1.0))
    ax.set_xlabel("target x [L]")
    ax.set_ylabel("target y [L]")
    ax.set_title(f"{config.policy}: {100 * within:.1f} % within 1 L, {100 * ok.mean():.1f} % reached "
                 f"({ok.size} targets, {config.time:g} s)", fontsize="small")
    paths.append(folder / "heatmap-min-distance.png")
    save_figure(fig, paths[-1], dpi=130)
    plt.close(fig)

    acts = np.asarray(res["actions"])  # (M, steps, 2)
    used = np.isfinite(acts[..., 0]).sum(axis=1)
    first, second = [], []
    for i in range(acts.shape[0]):
        k = int(used[i])
        if k == 0:
            continue
        h = max(k // 2, 1)
        first.append(acts[i, :h])
        second.append(acts[i, h:k])
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.2), constrained_layout=True)
    bins = np.linspace(0.0, 1.0, 21)
    for j, (ax, label) in enumerate(zip(axes, ("lift A", "phase $\\Phi'$"))):
        for part, name, colour in ((first, "first half", "tab:blue"), (second, "second half", "tab:orange")):
            vals = np.concatenate([p[:, j] for p in part]) if part else np.zeros(0)
            vals = 0.5 * (vals[np.isfinite(vals)] + 1.0)
            ax.hist(vals, bins=bins, density=True, alpha=0.55, color=colour, label=f"{name} of each run")
        ax.set_xlabel(label)
        ax.set_ylabel("density")
    axes[0].legend(fontsize="x-small")
    fig.suptitle(f"actions of {config.policy} on {task.friction} ground", fontsize="small")
    paths.append(folder / "actions.png")
    save_figure(fig, paths[-1], dpi=130)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.2, 5.0), constrained_layout=True)
    hw = task.target_half_width
    ax.add_patch(plt.Rectangle((-hw, -hw), 2 * hw, 2 * hw, fill=False, ls="--", color="0.6", lw=0.8))
    colours = snake_colours(max(len(track_index), 1))
    have_heads = head_tracks is not None and np.isfinite(np.asarray(head_tracks, float)).any()
    for j, t in enumerate(track_index):
        tr = tracks[j] / L
        good = np.isfinite(tr[:, 0])
        c = colours[j]
        ax.plot(tr[good, 0], tr[good, 1], "-", color=c, lw=0.6 if have_heads else 1.0,
                alpha=0.35 if have_heads else 1.0)
        end = None
        if have_heads:
            hd = np.asarray(head_tracks[j], float) / L
            hd = hd[np.isfinite(hd[:, 0])]
            if len(hd):
                ax.plot(hd[:, 0], hd[:, 1], ".-", color=c, lw=1.2, ms=2.5)
                end = hd[-1]
        tx, ty = targets[0, t] / L, targets[1, t] / L
        ax.add_patch(plt.Circle((tx, ty), task.success_radius, fill=ok[t], color=c, lw=0.8,
                                alpha=0.25 if ok[t] else 1.0))
        if ok[t]:
            ax.plot(tx, ty, "*", color=c, ms=10, mec="k", mew=0.4)
        else:
            ax.plot(tx, ty, "x", color=c, ms=8, mew=2.0)
            if end is not None:  # where the head stopped: the miss distance is the gap to the circle
                ax.plot([end[0], tx], [end[1], ty], ":", color=c, lw=0.8)
                ax.plot(end[0], end[1], "X", color=c, ms=7, mec="k", mew=0.5)
    ax.plot([tail[0], head[0]], [tail[1], head[1]], "-", color="k", lw=3, solid_capstyle="round")
    ax.set_aspect("equal")
    lim = hw + 0.5
    if have_heads:  # keep every final head in view
        ends = np.asarray(head_tracks, float) / L
        if np.isfinite(ends).any():
            lim = max(lim, float(np.nanmax(np.abs(ends))) + 0.2)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("x [L]")
    ax.set_ylabel("y [L]")
    n_miss = int(sum(1 for t in track_index if not ok[t]))
    what = ("head tracks at the step ends (faint: centre of mass)" if have_heads
            else "centre-of-mass tracks (no head tracks in this run folder)")
    ax.set_title(f"example {what}\n{config.policy}: * reached (filled circle), "
                 f"x missed ({n_miss} of {len(track_index)}; X: final head)", fontsize="small")
    paths.append(folder / "trajectories.png")
    save_figure(fig, paths[-1], dpi=130)
    plt.close(fig)
    return paths


def plot_court_trace(path, task, L: float, data, labels, threshold: float, title: str = "", mesh=None,
                     thresholds: dict | None = None, friction=None) -> Path:
    """Figure 3a-b: the track on the court coloured by the active policy, and over time the
    noisy lateral force (dots), h_hat_1 (line), H1 per period (squares) against H_s and the
    active policy (shaded where the isotropic policy acts).  The map is the court's materials
    (``friction``, a FrictionMap) or, on a terrain (``mesh``), its elevation in R; where the trace holds the adaptations (Figures 4c, 5d), the periods
    with head raising and with lift amplification are marked and H_r, H_i drawn
    (``thresholds``: {"H_s", "H_r", "H_i"} [N])."""
    plt = _pyplot()
    path = Path(path)
    com, tgt = np.asarray(data["com"]) / L, np.asarray(data["target"]) / L
    active = np.asarray(data["active"])
    K = max(1, (com.shape[0] - 1) // max(active.size, 1))
    fig = plt.figure(figsize=(11.0, 4.6), constrained_layout=True)
    gs = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.9))
    ax = fig.add_subplot(gs[:, 0])
    hw = task.target_half_width
    ext = (-hw, hw, -hw, hw)
    files = getattr(data, "files", data)
    hr = np.asarray(data["head_raise"]) if "head_raise" in files else np.zeros(active.size)
    gain = np.asarray(data["lift_gain"]) if "lift_gain" in files else np.ones(active.size)
    if mesh is not None:
        pts = np.concatenate([com, tgt[:, None].T])
        lo = np.nanmin(pts, axis=0) - 1.0
        hi = np.nanmax(pts, axis=0) + 1.0
        x0, x1, y0, y1 = mesh.region
        box = (max(lo[0] * L, x0), min(hi[0] * L, x1)), (max(lo[1] * L, y0), min(hi[1] * L, y1))
        xs, ys, z, _ = elevation_raster(mesh, *box, pixels=300)
        zr = (z - np.nanmin(z)) / SNAKE_RADIUS
        im = ax.imshow(zr, origin="lower", extent=(xs[0] / L, xs[-1] / L, ys[0] / L, ys[-1] / L), cmap="terrain",
                       interpolation="nearest")
        fig.colorbar(im, ax=ax, shrink=0.6, label="Z / R")
        ext = (xs[0] / L, xs[-1] / L, ys[0] / L, ys[-1] / L)
    try:
        if mesh is not None or friction is None:
            raise ValueError("a terrain, or no friction map given")
        fmap = friction
        x = np.linspace(-hw, hw, 300)
        X, Y = np.meshgrid(x, x)
        m = material_grid(fmap, X * L, Y * L)
        names = [mat.name for mat in fmap.materials]
        aniso = names.index("anisotropic") if "anisotropic" in names else 0
        ax.imshow((m == aniso).astype(float), origin="lower", extent=ext, cmap="Greys", vmin=-1.5, vmax=2.5,
                  interpolation="nearest")
    except (ValueError, AttributeError):
        pass
    colours = {0: "tab:red", 1: "tab:blue"}
    for k in range(active.size):
        seg = com[k * K: (k + 1) * K + 1]
        ax.plot(seg[:, 0], seg[:, 1], "-", color=colours.get(int(active[k]), "k"), lw=1.4)
        if hr[k] > 0 or gain[k] > 1:
            ax.plot(seg[-1, 0], seg[-1, 1], "^" if hr[k] > 0 else "o", color="tab:orange" if hr[k] > 0 else "tab:green",
                    ms=3.5)
    ax.plot(tgt[0], tgt[1], "*", color="gold", ms=14, mec="k")
    ax.add_patch(plt.Circle((tgt[0], tgt[1]), task.success_radius, fill=False, color="k", lw=0.8))
    for k, lab in enumerate(labels[:2]):
        ax.plot([], [], "-", color=colours[k], label=f"{lab} policy" if len(labels) > 1 else lab)
    if hr.any():
        ax.plot([], [], "^", color="tab:orange", ms=3.5, label="head raising")
    if (gain > 1).any():
        ax.plot([], [], "o", color="tab:green", ms=3.5, label="lift amplification")
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [L]")
    ax.set_ylabel("y [L]")
    ax.legend(fontsize="x-small", loc="upper right")
    ax.set_title("court (dark: anisotropic), centre-of-mass track" if mesh is None else
                 "terrain elevation, centre-of-mass track", fontsize="small")

    tf, tp = np.asarray(data["t_filter"]), np.asarray(data["t_period"])
    a1 = fig.add_subplot(gs[0, 1])
    a1.plot(tf, np.asarray(data["measurement_lateral"]), ".", color="tab:blue", ms=1.0, alpha=0.25,
            label=r"noisy measurement $dZ/dt$")
    a1.plot(tf, np.asarray(data["force_lateral"]), "-", color="0.6", lw=0.5, label="$F_l$ (noise-free)")
    a1.plot(tf, np.asarray(data["hhat_lateral"]), "-", color="k", lw=0.8, label=r"$\hat h_1$")
    a1.set_ylim(-1.5, 1.5)
    a1.set_ylabel("lateral force [N]")
    a1.legend(fontsize="x-small", loc="upper right", ncol=3)
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    H1 = np.asarray(data["H"])[:, 0]
    T = tp[0] if tp.size else 1.0
    for k in range(active.size):
        if int(active[k]) == 1:
            a2.axvspan(tp[k] - T, tp[k], color="tab:blue", alpha=0.12, lw=0)
        if hr[k] > 0:
            a2.axvspan(tp[k] - T, tp[k], color="tab:orange", alpha=0.25, lw=0)
        if gain[k] > 1:
            a2.axvspan(tp[k] - T, tp[k], color="tab:green", alpha=0.25, lw=0)
    a2.plot(tp, H1, "s", color="tab:red", ms=3.5, label="$H_1$ (per period)")
    a2.axhline(threshold, color="k", ls="--", lw=0.9, label=f"$H_s$ = {threshold:.3f} N")
    if thresholds and hr.any():
        a2.axhline(thresholds["H_r"], color="tab:orange", ls=":", lw=1.1, label=f"$H_r$ = {thresholds['H_r']:.3f} N")
    if thresholds and (gain > 1).any():
        a2.axhline(thresholds["H_i"], color="tab:green", ls=":", lw=1.1, label=f"$H_i$ = {thresholds['H_i']:.3f} N")
    a2.set_ylim(0.0, max(0.7, float(np.nanmax(H1)) + 0.05 if H1.size else 0.7))
    a2.set_xlabel("time [s]")
    a2.set_ylabel("$H_1$ [N]")
    shaded = "shaded: isotropic policy" + (", head raising (orange)" if hr.any() else "") + \
        (", lift amplification (green)" if (gain > 1).any() else "")
    a2.legend(fontsize="x-small", loc="upper right", title=shaded, title_fontsize="x-small", ncol=2)
    if title:
        fig.suptitle(title, fontsize="small")
    save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path


def plot_court_compare(path, rows) -> Path:
    """Figure 3e: success per court, one bar per controller kind (switch, fresh), with the
    mix-match runs' range shaded."""
    plt = _pyplot()
    path = Path(path)
    order = list(court_names())
    courts = sorted({r["court"] for r in rows}, key=lambda c: (order.index(c) if c in order else len(order), c))
    kinds = [k for k in ("switch", "fresh", "other") if any(r["kind"] == k for r in rows)]
    colours = {"switch": "tab:red", "fresh": "tab:blue", "other": "0.5"}
    fig, ax = plt.subplots(figsize=(1.6 + 1.5 * len(courts), 3.6), constrained_layout=True)
    width = 0.8 / max(len(kinds), 1)
    for i, court in enumerate(courts):
        mix = [r["success_rate"] for r in rows if r["court"] == court and r["kind"] == "mix-match"]
        if mix:
            ax.fill_between([i - 0.45, i + 0.45], 100 * min(mix), 100 * max(mix), color="0.85", lw=0,
                            label="mix-match range" if i == 0 else None)
        for j, kind in enumerate(kinds):
            vals = [r for r in rows if r["court"] == court and r["kind"] == kind]
            if not vals:
                continue
            v = vals[0]
            x = i - 0.4 + (j + 0.5) * width
            ax.bar(x, 100 * v["success_rate"], width * 0.9, color=colours[kind],
                   label=kind if i == courts.index(next(r["court"] for r in rows if r["kind"] == kind)) else None)
            ax.text(x, 100 * v["success_rate"] + 1, f"{100 * v['success_rate']:.1f}", ha="center", fontsize=7)
            ax.text(x, 2, f"{v['grid']}$^2$", ha="center", fontsize=6, color="w")
    ax.set_xticks(range(len(courts)))
    ax.set_xticklabels(courts)
    ax.set_ylim(0, 118)
    ax.set_ylabel("targets reached [%]")
    ax.legend(fontsize="x-small", loc="upper center", ncol=3)
    ax.set_title("reachability per court (grid size at the bar's foot)", fontsize="small")
    save_figure(fig, path, dpi=130)
    plt.close(fig)
    return path
