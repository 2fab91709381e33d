"""Why a snake missed (snakenav.rl.misses): each cause from a constructed record, the order of the
checks, and the causes in a real reach run's summary and targets.csv."""

from __future__ import annotations

import numpy as np
import pytest

from snakenav.rl.misses import MISS_CAUSES, classify, summary

L = 0.8
STEPS = 30


def _record(path, support=1.0, min_distance=3.0, success=False, failed=False, left=False, target=(3 * L, 0.0)):
    """One run: head positions (STEPS, 2) [m] with headings along the path's direction."""
    path = np.asarray(path, dtype=np.float64)
    d = np.diff(path, axis=0, prepend=path[:1] - [1e-3, 0.0])
    heading = np.arctan2(d[:, 1], d[:, 0])
    pose = np.concatenate([path, heading[:, None]], axis=1)[None].astype(np.float32)
    return dict(success=np.array([success]), failed=np.array([failed]), left_terrain=np.array([left]),
                min_distance=np.array([min_distance]), head_pose=pose,
                anterior_support=np.full((1, STEPS), support, np.float32)), np.array([[target[0]], [target[1]]])


def _line(speed_L, angle=0.0):
    t = np.arange(STEPS)[:, None]
    return speed_L * L * t * np.array([[np.cos(angle), np.sin(angle)]])


@pytest.mark.parametrize("case, expect", [
    (dict(path=_line(0.0), success=True), ""),
    (dict(path=_line(0.0), failed=True), "flagged"),
    (dict(path=_line(0.0), left=True), "left_terrain"),
    (dict(path=_line(0.005), support=0.2), "stuck_lifted"),
    (dict(path=_line(0.005), support=0.9), "stuck_slipping"),
    (dict(path=_line(0.05), min_distance=0.6), "close_miss"),
    (dict(path=_line(0.05, angle=np.pi), min_distance=3.0), "heading_error"),
    (dict(path=_line(0.05), min_distance=1.4), "too_slow"),
])
def test_each_cause_from_its_record(case, expect):
    arrays, targets = _record(**case)
    assert classify(arrays, targets, L) == [expect]


def test_the_checks_go_in_order_a_stuck_snake_near_the_target_is_stuck():
    arrays, targets = _record(path=_line(0.005), support=0.9, min_distance=0.5)
    assert classify(arrays, targets, L) == ["stuck_slipping"]
    arrays, targets = _record(path=_line(0.005), failed=True, left=True)
    assert classify(arrays, targets, L) == ["flagged"]


def test_a_run_without_a_pose_record_is_unrecorded_and_the_summary_lists_every_cause():
    arrays, targets = _record(path=_line(0.05))
    arrays["head_pose"][:] = np.nan
    assert classify(arrays, targets, L) == ["unrecorded"]
    counts = summary(["", "too_slow", "too_slow", "close_miss"])
    assert set(MISS_CAUSES) <= set(counts) and counts["too_slow"] == 2 and counts["close_miss"] == 1
    assert sum(counts.values()) == 3


def test_a_reach_run_records_its_misses(tmp_path):
    pytest.importorskip("stable_baselines3")
    from snakenav.rl.evaluation import evaluate
    from snakenav.rl.policies import load_controller, policy_task

    ctl = load_controller("anisotropic")
    res = evaluate(ctl, policy_task(ctl.meta), 3, time_limit=6.0)
    causes = [r["miss_cause"] for r in res.rows]
    assert all((c == "") == r["success"] for c, r in zip(causes, res.rows))
    counts = res.summary["misses_by_cause"]
    assert sum(counts.values()) == res.summary["n_targets"] - res.summary["n_success"] > 0
    support = res.arrays["anterior_support"]
    ran = np.isfinite(support)
    assert ran.any() and 0.7 < float(np.median(support[ran])) < 1.3  # the head down on flat ground
