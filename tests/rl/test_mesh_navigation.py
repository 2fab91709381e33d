"""Navigation on mesh terrains (issue 13 item 2): the task, `snakenav reach` and `snakenav train`
with --terrain, snakes starting at rest on the surface, per-face friction from the materials."""

import csv

import numpy as np
import pytest

from snakenav.cli import main
from snakenav.ground.generators import heightfield_to_mesh
from snakenav.ground.mesh import save_obj
from snakenav.rl.navigation import NavigationCore
from snakenav.rl.task import TaskSpec
from snakenav.run_folders import read_config


@pytest.fixture(scope="module")
def flat_obj(tmp_path_factory):
    """A flat anisotropic 6 m x 6 m mesh (10 cm cells) centred on the origin, as an OBJ file."""
    path = tmp_path_factory.mktemp("terrain") / "flat.obj"
    mesh = heightfield_to_mesh(np.zeros((61, 61)), x0=-3.0, y0=-3.0, dx=0.1, face_class="anisotropic")
    save_obj(mesh, path)
    return path


@pytest.fixture(scope="module")
def ramp_obj(tmp_path_factory):
    """A tilted isotropic plane (slope 0.05, z = 0.05 x + 0.3) as an OBJ file."""
    path = tmp_path_factory.mktemp("terrain") / "ramp.obj"
    x = np.linspace(-3.0, 3.0, 61)
    z = np.broadcast_to(0.05 * x + 0.3, (61, 61)).copy()
    save_obj(heightfield_to_mesh(z, x0=-3.0, y0=-3.0, dx=0.1, face_class="isotropic"), path)
    return path


def _rows(folder):
    with open(folder / "targets.csv") as fh:
        return list(csv.DictReader(fh))


def test_the_task_starts_resting_on_the_terrain_with_its_face_friction(ramp_obj):
    core = NavigationCore(2, TaskSpec(friction="anisotropic", terrain=str(ramp_obj), time_limit=2.0,
                                      tail=(-0.5, 0.2)))
    x = core.state.x
    surface = 0.05 * x[0] + 0.3
    np.testing.assert_allclose(x[2], surface + core.snake.radius, atol=2e-3)  # on the slope, one radius up
    mu = core.model.ground.mesh.class_mu
    assert mu.shape[0] == 1 and mu[0, 2] == pytest.approx(mu[0, 0])  # the faces' isotropic class, not the task's
    core.reset()
    _, _, term, _, infos = core.step(np.zeros((2, 2)))
    assert not any(i["failed"] for i in infos)


@pytest.mark.slow
def test_reach_on_a_flat_mesh_matches_the_analytic_plane(flat_obj, tmp_path):
    """The same 3 x 3 reach (the shipped anisotropic policy, 16 s) on the plane and on a flat mesh:
    the targets end at nearly the same closest distances and as many are reached (frictional
    crawling amplifies rounding to millimetres within a second, so the runs are not identical;
    measured with the steer baseline: mean 0.06 L, largest 0.22 L)."""
    common = ["--policy", "anisotropic", "--grid", "3", "--time", "16", "--half-width", "2", "--no-progress"]
    assert main(["reach", *common, "--out", str(tmp_path / "plane")]) == 0
    assert main(["reach", *common, "--terrain", str(flat_obj), "--out", str(tmp_path / "mesh")]) == 0
    plane, mesh = _rows(tmp_path / "plane"), _rows(tmp_path / "mesh")
    assert len(plane) == len(mesh) == 9
    d_plane = np.array([float(r["min_distance_L"]) for r in plane])
    d_mesh = np.array([float(r["min_distance_L"]) for r in mesh])
    diff = np.abs(d_plane - d_mesh)
    assert diff.mean() < 0.1 and diff.max() < 0.4, (d_plane, d_mesh)
    won = [sum(r["success"] == "True" for r in rows) for rows in (plane, mesh)]
    assert min(won) >= 2 and abs(won[0] - won[1]) <= 1, won
    assert not any(r["failed"] == "True" for r in mesh)
    cfg = read_config(tmp_path / "mesh")  # stored relative to the run folder, read back as a path that opens
    assert cfg["config"]["task"]["terrain"] == str(flat_obj)


def test_bad_terrain_input_is_one_clear_error(flat_obj, tmp_path, capsys):
    for argv, msg in (
        (["--terrain", str(tmp_path / "missing.obj")], "terrain file"),
        (["--terrain", str(flat_obj), "--targets", "2.5", "3.5", "0", "1", "--half-width", "5"],
         "is off the terrain"),
        (["--terrain", str(flat_obj), "--tail", "4", "0", "--half-width", "6", "--targets", "0", "1", "0", "1"],
         "no terrain surface under"),
        (["--terrain", str(flat_obj), "--tail", "2.7", "0", "--heading", "1.5708", "--half-width", "6", "--targets",
          "0", "1", "0", "1"], "of the terrain's edge"),
    ):
        with pytest.raises(SystemExit) as e:
            main(["reach", "--policy", "steer", "--grid", "2", "--time", "2", "--no-progress",
                  "--out", str(tmp_path / "bad"), *argv])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err


def test_train_on_a_terrain_end_to_end(flat_obj, tmp_path):
    out = tmp_path / "train"
    assert main(["train", "--algo", "ppo", "--terrain", str(flat_obj), "--half-width", "2", "--time-limit", "2", "--n-envs", "2",
                 "--n-steps", "8", "--batch-size", "16", "--total-steps", "16", "--checkpoint-every", "16",
                 "--out", str(out), "--no-progress"]) == 0
    cfg = read_config(out)
    assert cfg["config"]["task"]["terrain"] == str(flat_obj)
    assert (out / "policy.zip").is_file()
