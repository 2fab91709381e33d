"""``snakenav terrain`` subcommands and ``simulate --terrain/--court`` at tiny size, and bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from snakenav import cli
from snakenav.ground.mesh import load_mesh
from snakenav.run_folders import read_csv

# 16 elements at dt = 2.5e-4 s (the stability bound at n_elem = 16 is 3.5e-4 s since the
# convergence commit, so the 4e-4 s of the older tiny runs is refused)
TINY = ["--n-elem", "16", "--dt", "2.5e-4", "--time", "2", "--no-progress"]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def asphalt(tmp_path_factory):
    """A 2 m x 2 m asphalt patch at 2 cm spacing (~2e4 faces)."""
    path = tmp_path_factory.mktemp("terrain") / "asphalt.obj"
    assert cli.main(["terrain", "generate", "asphalt", "--seed", "3", "--size", "2",
                     "--resolution", "0.02", "--out", str(path)]) == 0
    return path


def test_generate_writes_obj_with_material_groups(asphalt, tmp_path):
    text = asphalt.read_text()
    assert "usemtl anisotropic" in text and (asphalt.with_suffix(".mtl")).is_file()
    mesh = load_mesh(asphalt)
    lo, hi = mesh.bounds
    np.testing.assert_allclose([lo[0], hi[0], lo[1], hi[1]], [-1, 1, -1, 1], atol=1e-9)
    out = tmp_path / "gs.obj"
    assert cli.main(["terrain", "generate", "gravel-sand", "--seed", "1", "--size", "1.6",
                     "--resolution", "0.03", "--out", str(out)]) == 0
    assert set(load_mesh(out).class_names) == {"anisotropic", "isotropic"}
    # same seed, same file
    again = tmp_path / "again.obj"
    cli.main(["terrain", "generate", "asphalt", "--seed", "3", "--size", "2", "--resolution", "0.02",
              "--out", str(again)])
    def body(path):  # all but the mtllib line, which names the file
        return [line for line in path.read_bytes().splitlines() if not line.startswith(b"mtllib")]

    assert body(again) == body(asphalt)


def test_generator_parameters_from_the_command_line(tmp_path):
    """--param sets the generator's own parameters, lengths in m or in R / L: no bumps, cracks or
    texture leave the patch flat; one bump of 2 R (one sigma 3 R) on it rises 2 R."""
    from snakenav.experiments.terrain import L, R, generator_params

    base = ["terrain", "generate", "asphalt", "--seed", "2", "--size", "0.4", "--resolution", "0.01"]
    flat, one = tmp_path / "flat.obj", tmp_path / "one.obj"
    assert cli.main([*base, "--out", str(flat), "--param", "bump_density=0", "n_cracks=0", "roughness=0"]) == 0
    assert np.all(load_mesh(flat).vertices[:, 2] == 0.0)
    assert cli.main([*base, "--out", str(one), "--param", "bump_density=6.25", "n_cracks=0", "roughness=0",
                     "bump_height=2R,2R", "bump_width=3R,3R"]) == 0  # 6.25 per m^2 on 0.16 m^2: one bump
    z = load_mesh(one).vertices[:, 2]
    assert 1.9 * R < z.max() <= 2 * R + 1e-12 and z.min() >= 0.0
    assert ("# made by: snakenav terrain generate asphalt --seed 2 --size 0.4 --resolution 0.01 --param "
            "bump_density=6.25 n_cracks=0") in one.read_text()[:400]  # the header records how it was made
    assert generator_params("gravel-sand", ["basin_radius=2.5L"]) == {"basin_radius": pytest.approx(2.5 * L)}


@pytest.mark.parametrize("param, message", [
    ("bump_heigth=1R,2R", "has no parameter 'bump_heigth'; its parameters: bump_density, bump_height"),
    ("bump_height=2R", "bump_height takes 2 values LO,HI"),
    ("bump_height=3R,1R", "needs LO <= HI"),
    ("n_cracks=2.5", "n_cracks is a count"),
    ("crack_depth=deepR", "'deepR' is not a number"),
    ("crack_depth=-1R", "crack_depth must be >= 0"),
    ("crack_depth", "give NAME=VALUE"),
])
def test_bad_generator_parameters_are_named(tmp_path, capsys, param, message):
    out = tmp_path / "never.obj"
    with pytest.raises(SystemExit) as exc:
        cli.main(["terrain", "generate", "asphalt", "--size", "0.4", "--out", str(out), "--param", param])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not out.exists()


def test_info_json_keys(asphalt, capsys):
    assert cli.main(["terrain", "info", str(asphalt), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("n_faces", "n_degenerate", "bounds", "n_vertices", "grid", "report", "classes"):
        assert key in info, key
    assert info["n_faces"] == load_mesh(asphalt).n_faces and info["n_degenerate"] == 0
    assert np.shape(info["bounds"]) == (2, 3)
    assert info["grid"]["max_faces_per_cell"] <= info["grid"]["capacity"]
    # with a crop and a Y-up reading the counts change accordingly
    assert cli.main(["terrain", "info", str(asphalt), "--json", "--crop", "-0.5", "0.5", "-0.5", "0.5"]) == 0
    cropped = json.loads(capsys.readouterr().out)
    assert cropped["report"]["n_cropped"] > 0 and cropped["n_faces"] < info["n_faces"]
    assert cli.main(["terrain", "info", str(asphalt)]) == 0
    assert "faces per cell" in capsys.readouterr().out


def test_show_court_and_mesh_write_png(asphalt, tmp_path):
    court_png, mesh_png = tmp_path / "court.png", tmp_path / "mesh.png"
    assert cli.main(["terrain", "show", "court-IV", "--out", str(court_png), "--pixels", "64"]) == 0
    assert cli.main(["terrain", "show", str(asphalt), "--out", str(mesh_png), "--pixels", "64"]) == 0
    for p in (court_png, mesh_png):
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5_000


def test_simulate_on_terrain_and_court(asphalt, tmp_path):
    out = tmp_path / "run"
    assert cli.main(["simulate", "--terrain", str(asphalt), "--tail", "-0.4", "0", "--lift", "0", "1",
                     "--phase", "0.3", *TINY, "--out", str(out)]) == 0
    rows = read_csv(out / "summary.csv")
    assert len(rows) == 2 and all(r["finite"] == "True" for r in rows)
    assert all(int(r["off_ground_element_steps"]) == 0 for r in rows)
    data = np.load(out / "trajectories.npz")
    assert np.all(np.isfinite(data["com"]))
    assert (out / "top_view.png").read_bytes()[:8] == PNG
    # on a terrain the snakes start on its surface, not on z = 0
    z0 = load_mesh(asphalt).vertices[:, 2]
    assert z0.min() < data["com"][0, 2, 0] < z0.max() + 0.02
    # the tracks of that run drawn on the elevation map
    png = tmp_path / "tracks.png"
    assert cli.main(["terrain", "show", str(asphalt), "--track", str(out), "--out", str(png),
                     "--pixels", "64"]) == 0
    assert png.read_bytes()[:8] == PNG
    court = tmp_path / "court"
    assert cli.main(["simulate", "--court", "court-III", "--phase", "0.3", *TINY, "--time", "1",
                     "--out", str(court)]) == 0
    assert read_csv(court / "summary.csv")[0]["friction"] == "court-III"


@pytest.mark.parametrize("argv, message", [
    (["terrain", "generate", "rocks"], "invalid choice: 'rocks'"),
    (["terrain", "generate", "asphalt", "--size", "-1"], "size must be > 0"),
    (["terrain", "info", "{missing}"], "not found"),
    (["terrain", "info", "{garbage}"], "cannot use terrain file"),
    (["terrain", "show", "{missing}"], "not found"),
    (["terrain", "show", "{garbage}"], "cannot use terrain file"),
    (["terrain", "info", "{garbage_ext}"], "unsupported mesh format"),
    (["terrain", "info", "{missing}", "--crop", "1", "0", "0", "1"], "xmin < xmax"),
    (["simulate", "--terrain", "{missing}", "--out", "{never}"], "not found"),
    (["simulate", "--terrain", "{garbage}", "--out", "{never}"], "cannot use terrain file"),
    (["simulate", "--court", "court-V"], "invalid choice: 'court-V'"),
])
def test_bad_inputs_exit_2_with_a_clear_message(tmp_path, capsys, argv, message):
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("v 0 0 nope\nf 1 2 3\n")
    (tmp_path / "mesh.xyz").write_text("1 2 3\n")
    names = {"missing": tmp_path / "missing.obj", "garbage": garbage,
             "garbage_ext": tmp_path / "mesh.xyz", "never": tmp_path / "never"}
    argv = [a.format(**{k: str(v) for k, v in names.items()}) for a in argv]
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not names["never"].exists()


def test_simulate_refuses_a_start_off_the_terrain(asphalt, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["simulate", "--terrain", str(asphalt), "--tail", "5", "5", *TINY,
                  "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    assert "cannot place the snakes" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
