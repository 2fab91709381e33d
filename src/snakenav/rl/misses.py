"""Why a snake missed its target: each reach run's miss classified from its per-period record
(the head's pose, the bearing to the target, the anterior segment's ground support).

The causes, checked in this order (the first that holds; ours, docs/adaptations.md):

==================  ==========================================================================
``flagged``         a numerical guard stopped the snake (``failed``)
``left_terrain``    its centre of mass reached the edge of the terrain
``stuck_lifted``    over its last ``STUCK_PERIODS`` periods the head moved less than
                    ``STUCK_DISTANCE`` L, with the anterior segment carrying less than
                    ``LIFTED_SUPPORT`` of its weight on average (hung on a bump, over a crack)
``stuck_slipping``  the same, with the anterior segment on the ground: the wave runs, the body
                    slips in place
``close_miss``      it came within ``CLOSE`` L of the target (not within the success radius)
``heading_error``   over the second half of its run the bearing to the target averaged more than
                    ``HEADING_ERROR`` degrees: it could not turn to the target (or circled it)
``too_slow``        it faced the target and made way toward it, and the time ran out
==================  ==========================================================================

The anterior support is the vertical contact force on the head's 20 % of the body over that
segment's weight, averaged over the period: 1 on flat ground with the head down, 0 with it in
the air.
"""

from __future__ import annotations

import math

import numpy as np

MISS_CAUSES = ("flagged", "left_terrain", "stuck_lifted", "stuck_slipping", "close_miss", "heading_error",
               "too_slow")
STUCK_PERIODS = 10
STUCK_DISTANCE = 0.25  # L
LIFTED_SUPPORT = 0.5
CLOSE = 1.0  # L
HEADING_ERROR = 60.0  # degrees
ANTERIOR = 0.2  # the head's share of the body whose support is recorded


def bearings(head_pose: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(M, steps) bearing [rad] from each period-end head pose (M, steps, 3: x, y, heading) to
    its target (2, M), in (-pi, pi]."""
    dx = targets[0][:, None] - head_pose[..., 0]
    dy = targets[1][:, None] - head_pose[..., 1]
    a = np.arctan2(dy, dx) - head_pose[..., 2]
    return np.arctan2(np.sin(a), np.cos(a))


def classify(arrays: dict, targets: np.ndarray, L: float) -> list[str]:
    """The cause of every target's miss ("" where it was reached), from a reach run's arrays
    (``success``, ``failed``, ``left_terrain``, ``min_distance``, ``head_pose``,
    ``anterior_support``); "unrecorded" where a run has no pose record (older chunks)."""
    success, failed = arrays["success"], arrays["failed"]
    left = arrays.get("left_terrain", np.zeros_like(success))
    pose = arrays.get("head_pose")
    support = arrays.get("anterior_support")
    out = []
    bear = bearings(pose, targets) if pose is not None else None
    for i in range(success.size):
        if success[i]:
            out.append("")
        elif failed[i]:
            out.append("flagged")
        elif left[i]:
            out.append("left_terrain")
        elif pose is None or not np.isfinite(pose[i, :, 0]).any():
            out.append("unrecorded")
        else:
            out.append(_cause(pose[i], None if support is None else support[i], bear[i],
                              float(arrays["min_distance"][i]), L))
    return out


def _cause(pose: np.ndarray, support, bearing: np.ndarray, min_distance_L: float, L: float) -> str:
    ran = np.flatnonzero(np.isfinite(pose[:, 0]))
    last = ran[-STUCK_PERIODS:]
    moved = float(np.hypot(*(pose[last[-1], :2] - pose[last[0], :2]))) / L if last.size > 1 else 0.0
    if last.size >= STUCK_PERIODS and moved < STUCK_DISTANCE:
        s = np.nan if support is None else float(np.nanmean(support[last])) if np.isfinite(support[last]).any() \
            else np.nan
        return "stuck_lifted" if np.isfinite(s) and s < LIFTED_SUPPORT else "stuck_slipping"
    if min_distance_L < CLOSE:
        return "close_miss"
    second = ran[ran.size // 2:]
    if np.degrees(float(np.mean(np.abs(bearing[second])))) > HEADING_ERROR:
        return "heading_error"
    return "too_slow"


def summary(causes: list[str]) -> dict[str, int]:
    """Counts of each miss cause (reached runs left out), every cause listed."""
    counts = {c: 0 for c in MISS_CAUSES}
    for c in causes:
        if c:
            counts[c] = counts.get(c, 0) + 1
    return counts


def anterior_mass_share(mass_elements: np.ndarray) -> tuple[slice, float]:
    """The head's ANTERIOR share of the elements (they run tail to head) and their mass [kg]."""
    n = mass_elements.size
    k = max(1, int(math.ceil(ANTERIOR * n)))
    sl = slice(n - k, n)
    return sl, float(mass_elements[sl].sum())


__all__ = ["MISS_CAUSES", "classify", "summary", "bearings", "anterior_mass_share", "STUCK_PERIODS",
           "STUCK_DISTANCE", "LIFTED_SUPPORT", "CLOSE", "HEADING_ERROR", "ANTERIOR"]
