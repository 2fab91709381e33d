"""Run folders and reports store no absolute path: commands given absolute --out and input paths
write them relative to the folder that stores them, and read_config gives them back as paths
that open (a reach run resumes with the same absolute options)."""

import csv
import json
from pathlib import Path

import pytest

from snakenav.cli import main
from snakenav.run_folders import read_config, relative_record, relative_to, resolve_from

pytest.importorskip("torch")

POLICY = Path(__file__).resolve().parents[2] / "src" / "snakenav" / "data" / "policies" / "court-I.zip"


def absolute_strings(value, where: str):
    """(where, string) of every string in a JSON value that is an absolute path."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from absolute_strings(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from absolute_strings(v, f"{where}[{i}]")
    elif isinstance(value, str) and (value.startswith("/") or "=/" in value):
        yield where, value


def written_absolute_paths(root: Path) -> list:
    """Every absolute path in the JSON, CSV and Markdown files under ``root``."""
    found = []
    for path in sorted(root.rglob("*")):
        if path.suffix == ".json":
            found += list(absolute_strings(json.loads(path.read_text()), str(path.relative_to(root))))
        elif path.suffix == ".csv":
            with path.open(newline="") as fh:
                found += [(str(path), cell) for row in csv.reader(fh) for cell in row if cell.startswith("/")]
        if path.suffix in (".json", ".csv", ".md") and str(root) in path.read_text():
            found.append((str(path.relative_to(root)), str(root)))
    return found


def run(*argv: str) -> None:
    assert main(list(argv)) == 0, argv


@pytest.mark.slow
def test_commands_given_absolute_paths_store_them_relative_to_their_folders(tmp_path, monkeypatch):
    a = tmp_path.resolve()
    monkeypatch.chdir("/")  # every path given is absolute; none relative to the current folder could help
    run("terrain", "generate", "asphalt", "--seed", "1", "--size", "3", "--out", str(a / "terrain" / "asphalt.obj"))
    run("simulate", "--time", "2", "--lift", "0.5", "--phase", "0.2", "--terrain", str(a / "terrain" / "asphalt.obj"),
        "--out", str(a / "sim"), "--no-progress")
    reach = ("reach", "--policy", str(POLICY), "--friction", "court-I", "--grid", "2", "--time", "2",
             "--record-bodies", "5", "--out", str(a / "reach"), "--no-progress")
    run(*reach)
    run("reach", "--policy", "steer", "--grid", "2", "--time", "2", "--out", str(a / "steer"), "--no-progress")
    run("court-compare", str(a / "reach"), str(a / "steer"), "--out", str(a / "compare" / "fig.png"))
    run("court-trace", "--time", "2", "--out", str(a / "trace"))
    run("calibrate", "--seeds", "1", "--targets", "1", "--periods", "9", "--out", str(a / "cal"), "--no-progress")
    run("calibrate", "--h1", str(a / "cal"), "--out", str(a / "cal2"), "--no-progress")
    assert written_absolute_paths(a) == []

    assert json.loads((a / "reach" / "config.json").read_text())["config"]["out"] == "."
    assert json.loads((a / "cal2" / "thresholds.json").read_text())["h1_from"] == "../cal"
    rows = json.loads((a / "compare" / "fig.json").read_text())
    assert [r["run"] for r in rows] == ["../reach", "../steer"] and (a / "compare" / rows[0]["policy"]).samefile(POLICY)
    # read back, the paths open: the policy, the terrain; the reach run resumes with the same absolute options
    assert Path(read_config(a / "reach")["config"]["policy"]).samefile(POLICY)
    assert Path(read_config(a / "sim")["config"]["terrain"]).is_file()
    run(*reach)
    assert json.loads((a / "reach" / "summary.json").read_text())["resumed"] is True


def test_relative_record_round_trips_and_leaves_relative_paths_alone(tmp_path):
    folder = tmp_path / "run"
    record = {"config": {"out": str(folder), "terrain": str(tmp_path / "t.obj"), "policy": "runs/p.zip",
                         "name": "anisotropic"}, "argv": ["--out", str(folder), f"--terrain={tmp_path}/t.obj"]}
    stored = relative_record(record, folder)
    assert stored["config"] == {"out": ".", "terrain": "../t.obj", "policy": "runs/p.zip", "name": "anisotropic"}
    assert stored["argv"] == ["--out", ".", "--terrain=../t.obj"]
    assert stored["relative_paths"] == [["config", "out"], ["config", "terrain"], ["argv", 1], ["argv", 2]]
    assert relative_to("runs/x", folder) == "runs/x" and resolve_from("../t.obj", folder) == str(tmp_path / "t.obj")
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps(stored))
    back = read_config(folder)
    assert back["config"] == record["config"] and back["argv"] == record["argv"]
