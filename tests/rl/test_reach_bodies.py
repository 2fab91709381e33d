"""``snakenav reach --record-bodies``: the replayed bodies are the run itself, head tracks are
stored for the track figure, and adding bodies to a finished folder only replays."""

from __future__ import annotations

import json

import numpy as np
import pytest

from snakenav.cli import main
from snakenav.rl.recording import BODIES

ARGS = ["reach", "--policy", "steer", "--grid", "3", "--time", "4", "--no-progress"]


@pytest.fixture(scope="module")
def reach_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach") / "r"
    assert main([*ARGS, "--out", str(out)]) == 0
    assert not (out / BODIES).exists()
    # the same run again with bodies: every chunk is resumed, only the replay runs
    assert main([*ARGS, "--out", str(out), "--record-bodies", "5", "--record-targets", "0", "4", "8"]) == 0
    return out


def test_replayed_bodies_match_the_run(reach_folder):
    b = np.load(reach_folder / BODIES)
    r = np.load(reach_folder / "reach.npz")
    assert list(b["snake"]) == [0, 4, 8]
    assert float(b["replay_max_com_error_m"]) == 0.0  # compared on the tracked examples among them
    assert set(b["snake"]) & set(r["track_index"])
    x = b["x"]
    assert x.shape[1:] == (3, 51, 3) and np.allclose(np.diff(b["time"]), 0.2)
    # the head at the end of every step is the stored head track, where success is checked
    for j, t in enumerate(b["snake"]):
        hit = np.flatnonzero(r["track_index"] == t)
        if not hit.size:
            continue
        heads = r["head_tracks"][hit[0]]
        steps = int(np.isfinite(heads[:, 0]).sum()) - 1
        assert steps >= 1 and np.isclose(b["end_time"][j], steps * 1.0)
        frames = np.round(np.arange(steps + 1) / 0.2).astype(int)
        assert np.allclose(x[frames, :2, -1, j], heads[: steps + 1], atol=1e-6)
        # success is decided at the head: reached <=> final head within the success radius
        tgt = r["targets"][:, t]
        d = np.hypot(*(heads[steps] - tgt))
        assert bool(r["success"][t]) == (d < float(b["success_radius"]))


def test_bad_record_targets_refused(reach_folder, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*ARGS, "--out", str(reach_folder), "--record-bodies", "5", "--record-targets", "9"])
    assert exc.value.code == 2 and "record_targets must be target indices in [0, 8]" in capsys.readouterr().err


def test_summary_unchanged_by_recording(reach_folder):
    s = json.loads((reach_folder / "summary.json").read_text())
    assert s["resumed"] is True and s["n_targets"] == 9


def test_switch_policy_replay_uses_the_recorded_remaps(tmp_path):
    """The switch changes the phase remap per snake and period; the replay follows the
    recorded regimes, so it is still the run."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "sw"
    assert main(["reach", "--policy", "switch", "--friction", "court-I", "--half-width", "5", "--grid", "2",
                 "--time", "4", "--targets", "-4", "-3", "-1", "0", "--warmup", "1", "--record-bodies", "4",
                 "--record-targets", "0", "1", "2", "3", "--out", str(out), "--no-progress"]) == 0
    r = np.load(out / "reach.npz")
    assert set(np.unique(r["regime"])) <= {-1, 0, 1} and r["regime"].shape == r["active"].shape
    b = np.load(out / BODIES)
    assert float(b["replay_max_com_error_m"]) == 0.0
    assert np.allclose(b["targets"], r["targets"])
