"""Body recording (``--record-bodies``): the motion is the unrecorded one bit for bit, frames
land at the requested rate, bad rates are refused with the allowed ones."""

from __future__ import annotations

import numpy as np
import pytest

from snakenav import cli
from snakenav.config import SnakeSpec
from snakenav.rl.recording import BODIES, check_record_rate, estimate_bytes, frames_per_interval

TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--no-progress"]


def _simulate(out, *extra):
    return cli.main(["simulate", "--friction", "anisotropic", "--lift", "1", "--phase", "0.2", "0.7", *TINY,
                     "--out", str(out), *extra])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("record")
    # 2.5 s: two whole periods and a half-period remainder (a shorter last interval)
    assert _simulate(root / "plain", "--time", "2.5") == 0
    assert _simulate(root / "rec", "--time", "2.5", "--record-bodies", "4") == 0
    return root


def test_recording_does_not_change_the_motion(runs):
    a = np.load(runs / "plain" / "trajectories.npz")
    b = np.load(runs / "rec" / "trajectories.npz")
    for key in ("com", "nodes", "heading", "time"):
        assert np.array_equal(a[key], b[key]), key
    assert not (runs / "plain" / BODIES).exists()  # off by default


def test_frames_at_the_rate_and_equal_to_the_period_end_nodes(runs):
    bodies = np.load(runs / "rec" / BODIES)
    traj = np.load(runs / "rec" / "trajectories.npz")
    t = bodies["time"]
    assert np.allclose(t, np.arange(11) * 0.25)  # 4 Hz over 2.5 s, the start included
    x = bodies["x"]
    assert x.shape == (11, 3, 17, 2) and x.dtype == np.float32
    # the frames at t = 1 s and 2 s are the nodes stored at the period ends
    for k, row in ((4, 1), (8, 2)):
        assert np.array_equal(x[k], traj["nodes"][row].astype(np.float32))
    assert np.array_equal(x[-1], traj["nodes"][-1].astype(np.float32))
    assert list(bodies["snake"]) == [0, 1] and float(bodies["radius"]) == SnakeSpec().radius


@pytest.mark.parametrize("hz", [3.0, 0.5, 40.0, -1.0, float("nan")])
def test_bad_rates_refused_with_the_allowed_ones(hz):
    with pytest.raises(ValueError, match="record_bodies"):
        check_record_rate(hz, SnakeSpec())
    if hz == 3.0:
        with pytest.raises(ValueError, match="allowed: 1, 2, 4, 5, 10, 20 Hz"):
            frames_per_interval(hz, SnakeSpec())


def test_cli_refuses_bad_rate(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        _simulate(tmp_path / "x", "--time", "1", "--record-bodies", "3")
    assert exc.value.code == 2
    assert "record_bodies = 3 Hz" in capsys.readouterr().err


def test_size_estimate():
    # 3 snakes, 51 nodes, 20 s at 10 Hz: 201 frames of 3 x 51 x 3 float32
    assert estimate_bytes(10, 20, 51, 3) == 201 * 3 * 51 * 3 * 4


def test_sweep_records_bodies_without_changing_it(tmp_path):
    args = ["sweep", "--phases", "2", "--time", "2", "--window", "1", *TINY]
    assert cli.main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert cli.main([*args, "--record-bodies", "5", "--out", str(tmp_path / "rec")]) == 0
    a, b = np.load(tmp_path / "plain" / "tracks.npz"), np.load(tmp_path / "rec" / "tracks.npz")
    for f in ("anisotropic", "isotropic"):
        assert np.array_equal(a[f"{f}_com"], b[f"{f}_com"])  # the motion, bit for bit
        # H: per-period means merged from sub-interval means (equal up to rounding)
        assert np.allclose(a[f"{f}_H"], b[f"{f}_H"], rtol=1e-12, atol=0)
    bodies = np.load(tmp_path / "rec" / BODIES)
    assert bodies["x"].shape == (11, 3, 17, 4) and list(bodies["snake"]) == [0, 1, 2, 3]
    # snake order = sweep.csv rows (friction outer, phase inner): each recorded body's node mean
    # lies at its own snake's centre of mass (equal node masses but the two end nodes)
    com = np.concatenate([b["anisotropic_com"][-1, :2], b["isotropic_com"][-1, :2]], axis=1)  # (2, 4)
    mid = bodies["x"][-1, :2].mean(axis=1)  # (2, 4)
    d = np.hypot(*(mid[:, :, None] - com[:, None, :]))
    # (phases 0 and 1 are the same gait; the frictions differ)
    assert d.diagonal().max() < 0.01 and min(d[0, 2], d[0, 3], d[1, 2], d[1, 3]) > 0.02, d


def test_scene_without_bodies_shows_the_period_ends(runs):
    from snakenav.viewer.scene import load_scene

    plain = load_scene(runs / "plain")
    assert "--record-bodies" in plain.note and plain.x.shape == (4, 2, 17, 3)  # t = 0, 1, 2, 2.5 s
    rec = load_scene(runs / "rec")
    assert rec.note == "" and rec.x.shape == (11, 2, 17, 3)
    assert np.array_equal(plain.x[-1], rec.x[-1])
    assert plain.ground.kind == "plane" and plain.ground.names == ["anisotropic"]
