"""``snakenav simulate`` at tiny size: run folder contents, overwrite refusal, bad values."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from snakenav import cli
from snakenav.config import SnakeSpec
from snakenav.experiments.simulate import SUMMARY_COLUMNS, SimulateConfig
from snakenav.run_folders import read_config, read_csv

# 16 elements at dt = 2.5e-4 s: the stability bound is 3.5e-4 s (set by the shear mode of the
# cross-section, so a coarser dt is refused whatever n_elem); with 10 elements the lifted
# gait bends more than the engine allows between two elements and is flagged.  2 s: < 1 s wall.
TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--time", "2", "--no-progress"]


def _simulate(out, *extra):
    return cli.main(["simulate", "--friction", "anisotropic", "--lift", "1", "--phase", "0.2", "0.7",
                     *TINY, "--out", str(out), *extra])


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    assert _simulate(out) == 0
    return out


def test_run_folder_files(run_folder):
    for name in ("config.json", "trajectories.npz", "summary.csv", "top_view.png", "side_view.png"):
        assert (run_folder / name).is_file(), name
    for name in ("top_view.png", "side_view.png"):
        data = (run_folder / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_config_json_has_settings_version_commit(run_folder):
    cfg = read_config(run_folder)
    assert cfg["command"] == "simulate"
    assert cfg["snakenav_version"] and cfg["snakenav_version"] != ""
    assert isinstance(cfg["git_commit"], str) and cfg["git_commit"]
    assert cfg["config"]["phase"] == [0.2, 0.7] and cfg["config"]["lift"] == [1.0]
    assert cfg["config"]["snake"]["n_elem"] == 16 and cfg["config"]["snake"]["dt"] == 2.5e-4
    # every SnakeSpec field is recorded, and the config round-trips
    assert set(cfg["config"]["snake"]) == {f.name for f in dataclasses.fields(SnakeSpec)}
    again = SimulateConfig.from_dict(cfg["config"])
    assert again.snake == SnakeSpec(n_elem=16, dt=2.5e-4) and again.phase == (0.2, 0.7)


def test_summary_one_row_per_snake(run_folder):
    rows = read_csv(run_folder / "summary.csv")
    assert len(rows) == 2
    for col in ("friction", "lift", "phase", "com_dx", "com_dy", "com_dz", "heading_change_rad", "finite"):
        assert col in rows[0], col
    assert list(rows[0]) == SUMMARY_COLUMNS
    assert [float(r["phase"]) for r in rows] == [0.2, 0.7]
    assert all(r["friction"] == "anisotropic" and float(r["lift"]) == 1.0 for r in rows)
    assert all(r["finite"] == "True" for r in rows)
    for r in rows:
        for col in ("com_dx", "com_dy", "com_dz", "heading_change_rad"):
            assert np.isfinite(float(r[col]))


def test_trajectories_match_summary(run_folder):
    data = np.load(run_folder / "trajectories.npz")
    spec = SnakeSpec(n_elem=16, dt=2.5e-4)
    K = 2 * spec.samples_per_period
    assert data["time"].shape == (K + 1,) and data["time"][-1] == pytest.approx(2.0)
    assert data["com"].shape == (K + 1, 3, 2)
    assert data["nodes"].shape == (3, 3, 17, 2)          # start + 2 periods
    assert data["heading"].shape == (3, 2)
    assert data["contact_lateral"].shape == (2, 16, 2)
    rows = read_csv(run_folder / "summary.csv")
    dx = data["com"][-1, 0] - data["com"][0, 0]
    np.testing.assert_allclose([float(r["com_dx"]) for r in rows], dx, rtol=1e-12)
    dh = data["heading"][-1] - data["heading"][0]
    np.testing.assert_allclose([float(r["heading_change_rad"]) for r in rows], dh, rtol=1e-12)
    # the initial centre of mass is the straight snake at rest: x = L/2, z = R
    np.testing.assert_allclose(data["com"][0, :, 0], [0.4, 0.0, 0.009], atol=1e-12)


def test_heading_turns_the_start_pose(tmp_path):
    """--heading lays every snake along that direction from its tail; the spread adds to it."""
    for heading, spread in ((0.5 * np.pi, 0.0), (-2.0, 0.3)):
        out = tmp_path / f"h{heading:g}-{spread:g}"
        assert cli.main(["simulate", "--lift", "0", "--tail", "0.2", "-0.1", "--heading", str(heading),
                         "--heading-spread", str(spread), "--seed", "3", "--n-elem", "16", "--dt", "2.5e-4",
                         "--time", "0.1", "--no-progress", "--out", str(out)]) == 0
        nodes = np.load(out / "trajectories.npz")["nodes"][0]  # (3, n + 1, B) at the start
        want = heading + (np.random.default_rng(3).normal(0.0, spread, 1) if spread else 0.0)
        np.testing.assert_allclose(nodes[:2, 0, 0], [0.2, -0.1], atol=1e-12)
        d = nodes[:2, -1, 0] - nodes[:2, 0, 0]
        np.testing.assert_allclose(np.arctan2(d[1], d[0]), np.angle(np.exp(1j * want)), atol=1e-9)
        np.testing.assert_allclose(np.hypot(*d), 0.8, rtol=1e-9)


def test_refuses_to_overwrite(run_folder, capsys):
    with pytest.raises(SystemExit) as exc:
        _simulate(run_folder)
    assert exc.value.code == 2
    assert "exists and is not empty" in capsys.readouterr().err


def test_overwrite_replaces(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--phase", "0.5", *TINY, "--time", "0.5", "--out", str(out)]) == 0
    (out / "stale.txt").write_text("old")
    assert cli.main(["simulate", "--phase", "0.1", *TINY, "--time", "0.5", "--out", str(out),
                     "--overwrite"]) == 0
    assert not (out / "stale.txt").exists()
    assert read_config(out)["config"]["phase"] == [0.1]


def test_overwrite_never_clears_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep")
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", *TINY, "--out", str(tmp_path), "--overwrite"])
    assert exc.value.code == 2
    assert "not a snakenav run folder" in capsys.readouterr().err
    assert (tmp_path / "precious.txt").read_text() == "keep"


@pytest.mark.parametrize("args, message", [
    (["--dt", "1"], "exceeds the stability bound"),
    (["--n-elem", "2"], "n_elem must be in [4, 1000]"),
    (["--mass", "-1"], "mass must be > 0"),
    (["--dt", "3e-4"], "must divide the period"),
    (["--lift", "2"], "lift values must be in [0, 1]"),
    (["--time", "0.013"], "whole number of sampling intervals"),
    (["--friction", "ice"], "invalid choice"),
    (["--dt", "abc"], "invalid float value"),
])
def test_bad_values_exit_2_with_message(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--out", str(tmp_path / "never"), "--no-progress", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "never").exists()


def test_bad_value_message_is_snakespecs_own(capsys):
    with pytest.raises(ValueError) as ref:
        SnakeSpec(dt=1.0)
    with pytest.raises(SystemExit):
        cli.main(["simulate", "--dt", "1"])
    assert str(ref.value) in capsys.readouterr().err


def test_every_snakespec_field_is_an_option():
    parser = cli.build_parser(["simulate"])
    sub = parser._subparsers._group_actions[0].choices["simulate"]  # noqa: SLF001
    dests = {a.dest for a in sub._actions}  # noqa: SLF001
    for f in dataclasses.fields(SnakeSpec):
        assert f"snake.{f.name}" in dests, f.name
    ns = parser.parse_args(["simulate", "--shear-modulus", "none", "--lateral-coeffs", "1", "2", "3", "4"])
    cfg = cli.config_from_options(SimulateConfig, {k: v for k, v in vars(ns).items()
                                                  if k not in ("command", "_module", "_parser")})
    assert cfg.snake.shear_modulus is None and cfg.snake.lateral_coeffs == (1.0, 2.0, 3.0, 4.0)


def test_nonfinite_snakes_are_reported_and_the_run_goes_on(tmp_path, capsys):
    out = tmp_path / "blowup"
    # a thousand-fold lateral torque tears the coarse rod apart within a second
    coeffs = [str(1000 * c) for c in SnakeSpec().lateral_coeffs]
    # both snakes flagged: every result is written, and the exit status (3) says that all failed
    assert cli.main(["simulate", "--phase", "0", "0.5", *TINY, "--out", str(out),
                     "--lateral-coeffs", *coeffs]) == 3
    err = capsys.readouterr().err
    assert "failed: every snake (2) was flagged" in err
    rows = read_csv(out / "summary.csv")
    failed = [r for r in rows if r["finite"] == "False"]
    assert failed, "expected the overdriven snakes to blow up"
    for r in failed:
        assert f"snake {r['snake']} " in err and "frozen" in err
        assert r["fail_reason"] and np.isfinite(float(r["fail_time_s"]))
    assert (out / "top_view.png").is_file()
    assert json.loads((out / "config.json").read_text())["config"]["snake"]["lateral_coeffs"][0] > 1
