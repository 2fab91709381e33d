"""Policies and checkpoints as data: the code-free policy format, `snakenav policy import|export|info`,
the shipped policies' identity with the SB3 zips they came from, planted pickle payloads in every
kind of input file, and a scan of src/ for calls that unpickle."""

from __future__ import annotations

import ast
import base64
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")

from snakenav.cli import main  # noqa: E402
from snakenav.rl.policies import PolicyError, load_controller, load_trained, shipped_policy_path  # noqa: E402
from snakenav.rl.policy_format import CARD_NAME, WEIGHTS_NAME, read_policy, write_policy  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SB3_ZIPS = Path(__file__).resolve().parents[1] / "data" / "sb3-policies"
SHIPPED_PPO = ("anisotropic-ppo", "isotropic-ppo", "court-I-ppo", "court-II-ppo", "court-III-ppo", "court-IV-ppo")  # converted from SB3 zips


class Payload:
    """Unpickling this runs `touch MARKER` (what a hostile file would do)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def payload_bytes(marker: Path) -> bytes:
    data = pickle.dumps(Payload(marker))
    # the payload is live: unpickling it here creates the marker (so a test that finds no marker
    # means the code under test did not unpickle it)
    probe = marker.with_name(marker.name + "-probe")
    pickle.loads(pickle.dumps(Payload(probe)))
    assert probe.exists()
    probe.unlink()
    return data


def one_error_line(capsys, code, argv, warnings: bool = False) -> str:
    """The command's one error line (after its warning lines, with ``warnings``)."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert exc.value.code == code, err
    lines = err.splitlines()
    if warnings:
        assert all("warning:" in line for line in lines[:-1]), err
    assert (len(lines) == 1 or warnings) and "error:" in lines[-1] and "Traceback" not in err, err
    return lines[-1]


def evil_sb3_zip(tmp_path: Path, marker: Path) -> Path:
    """The shipped SB3 zip with one `:serialized:` field of its `data` replaced by the payload."""
    src = SB3_ZIPS / "anisotropic-ppo.zip"
    out = tmp_path / "evil.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            body = zin.read(item)
            if item.filename == "data":
                data = json.loads(body)
                data["observation_space"][":serialized:"] = base64.b64encode(payload_bytes(marker)).decode()
                body = json.dumps(data).encode()
            zout.writestr(item, body)
    return out


# ---- the shipped policies are the SB3 zips they were converted from ---------------------------
@pytest.mark.parametrize("name", SHIPPED_PPO)
def test_shipped_policies_act_bit_for_bit_as_the_sb3_zips_they_came_from(name):
    import torch
    from stable_baselines3 import PPO

    from snakenav.rl.policy_import import load_sb3_trusted

    old = load_sb3_trusted(SB3_ZIPS / f"{name}.zip")
    assert isinstance(old, PPO)
    new = load_controller(name, actions="mean")
    obs = np.random.default_rng(7).uniform(-1, 1, (200, 6)).astype(np.float32)
    want, _ = old.predict(obs, deterministic=True)
    assert np.array_equal(new.act(obs), np.clip(want, -1, 1).astype(np.float64))
    mean, std = new.mean_std(obs[:20])
    with torch.no_grad():
        for b in range(20):
            dist = old.policy.get_distribution(torch.as_tensor(obs[b:b + 1])).distribution
            assert np.array_equal(mean[b], dist.mean.numpy()[0]) and np.array_equal(std[b], dist.stddev.numpy()[0])
    new.deterministic = False
    torch.manual_seed(11)
    drawn, _ = old.predict(obs, deterministic=False)
    torch.manual_seed(11)
    assert np.array_equal(new.act(obs), np.clip(drawn, -1, 1).astype(np.float64))
    assert new.meta == old.snakenav_meta
    assert not zipfile.ZipFile(shipped_policy_path(name)).namelist().count("data")  # no pickle entry


# ---- the format ------------------------------------------------------------------------------
def test_export_info_and_sb3_round_trip_keep_the_weights(tmp_path, capsys):
    base = read_policy(shipped_policy_path("isotropic-ppo"))
    assert main(["policy", "export", "isotropic-ppo", "--out", str(tmp_path / "iso")]) == 0
    folder = read_policy(tmp_path / "iso")
    assert sorted(p.name for p in (tmp_path / "iso").iterdir()) == sorted([CARD_NAME, WEIGHTS_NAME])
    assert folder.digest() == base.digest() and folder.card == base.card
    assert load_controller(str(tmp_path / "iso")).actions == "sampled"  # the card's default action mode
    one_error_line(capsys, 2, ["policy", "export", "isotropic-ppo", "--out", str(tmp_path / "iso")])  # exists
    # as an SB3 zip, for SB3 users; back through import --trust: the same weights
    assert main(["policy", "export", "isotropic-ppo", "--sb3", "--out", str(tmp_path / "iso-sb3.zip")]) == 0
    from stable_baselines3 import PPO

    model = PPO.load(tmp_path / "iso-sb3.zip", device="cpu")
    assert model.snakenav_meta == base.meta and model.num_timesteps == base.card["provenance"]["num_timesteps"]
    assert main(["policy", "import", str(tmp_path / "iso-sb3.zip"), "--trust", "--out",
                 str(tmp_path / "back.zip")]) == 0
    assert "can run code" in capsys.readouterr().err
    assert read_policy(tmp_path / "back.zip").digest() == base.digest()
    assert main(["policy", "info", str(tmp_path / "back.zip"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["weights_sha256_16"] == base.digest() and info["architecture"]["pi"] == [64, 64]


def _card_and_tensors():
    pf = read_policy(shipped_policy_path("anisotropic-ppo"))
    return json.loads(json.dumps(pf.card)), {k: v.copy() for k, v in pf.tensors.items()}


@pytest.mark.parametrize("mutate, says", [
    (lambda c, t: c["architecture"].update(activation="sigmoid"), "activation must be one of"),
    (lambda c, t: c["architecture"].update(kind="transformer"), "architecture kind"),
    (lambda c, t: c["distribution"].update(kind="categorical"), "distribution kind"),
    (lambda c, t: c.update(format_version=99), "format_version 99"),
    (lambda c, t: c["architecture"].update(pi=[64, 32]), "shape"),
    (lambda c, t: t.update(extra=np.zeros(3, np.float32)), "no place for"),
    (lambda c, t: t.pop("action_net.bias"), "lacks"),
    (lambda c, t: t["log_std"].__setitem__(0, np.nan), "non-finite"),
    (lambda c, t: c.update(normalization={"mean": [0] * 6, "var": [-1] * 6, "epsilon": 1e-8, "clip": 10}),
     "var must be >= 0"),
])
def test_a_card_or_weights_outside_the_closed_lists_are_refused_naming_the_field(tmp_path, mutate, says):
    card, tensors = _card_and_tensors()
    mutate(card, tensors)
    from safetensors.numpy import save

    with zipfile.ZipFile(tmp_path / "p.zip", "w") as zf:
        zf.writestr(CARD_NAME, json.dumps(card))
        zf.writestr(WEIGHTS_NAME, save({k: np.ascontiguousarray(v) for k, v in tensors.items()}))
    with pytest.raises(PolicyError, match=says):
        read_policy(tmp_path / "p.zip")


def test_observation_normalisation_in_the_card_is_applied(tmp_path):
    card, tensors = _card_and_tensors()
    mean, var = [0.1, -0.2, 0.0, 0.3, 0.05, 0.0], [4.0, 1.0, 0.25, 1.0, 9.0, 1.0]
    card["normalization"] = {"mean": mean, "var": var, "epsilon": 1e-8, "clip": 10.0}
    write_policy(tmp_path / "norm.zip", card, tensors)
    obs = np.random.default_rng(3).uniform(-1, 1, (16, 6)).astype(np.float32)
    scaled = ((obs - np.float32(mean)) / np.sqrt(np.float32(var) + np.float32(1e-8))).astype(np.float32)
    plain = load_controller("anisotropic-ppo", actions="mean")
    normed = load_controller(str(tmp_path / "norm.zip"), actions="mean")
    assert np.array_equal(normed.act(obs), plain.act(scaled))
    assert not np.array_equal(normed.act(obs), plain.act(obs))


# ---- planted payloads, one per input kind ----------------------------------------------------
def test_sb3_zip_with_a_payload_is_refused_everywhere_and_never_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "PWNED"
    evil = evil_sb3_zip(tmp_path, marker)
    for argv in (["reach", "--policy", str(evil), "--grid", "2", "--time", "2", "--out", "r1"],
                 ["reach", "--policy", f"switch:{evil},isotropic", "--grid", "2", "--time", "2", "--out", "r2"],
                 ["reach", "--policy", f"head-raising:{evil}", "--grid", "2", "--time", "2", "--out", "r3"],
                 ["train", "--algo", "ppo", "--init-policy", str(evil), "--total-steps", "8", "--n-envs", "2", "--n-steps", "4",
                  "--batch-size", "8", "--out", "t1", "--no-progress"],
                 ["court-trace", "--policy", str(evil), "--out", "c1"],
                 ["policy", "export", str(evil), "--out", "x.zip"],
                 ["policy", "info", str(evil)],
                 ["policy", "import", str(evil), "--out", "y.zip"]):  # no --trust: refused before reading
        err = one_error_line(capsys, 2, argv)
        assert not marker.exists(), argv
        assert "policy import" in err or "--trust" in err, err
    # and a run folder holding it as its final model (the pickle format's model.zip)
    run = tmp_path / "oldrun"
    run.mkdir()
    shutil.copy(evil, run / "model.zip")
    err = one_error_line(capsys, 2, ["reach", "--policy", str(run), "--grid", "2", "--time", "2", "--out", "r4"])
    assert "snakenav policy import" in err and not marker.exists()
    # import --trust does what it says: it loads the pickle (the payload runs: the user said so)
    with pytest.raises(SystemExit):
        main(["policy", "import", str(evil), "--trust", "--out", "z.zip"])
    assert marker.exists()


def test_policy_zip_and_folder_with_payloads_are_clean_errors_or_ignored_data(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "PWNED"
    evil = payload_bytes(marker)
    card, tensors = _card_and_tensors()
    # the payload as the weights file: not safetensors, refused
    for kind in ("zip", "folder"):
        path = tmp_path / ("w.zip" if kind == "zip" else "w")
        write_policy(path, card, tensors)
        if kind == "zip":
            with zipfile.ZipFile(path, "w") as zf:
                zf.writestr(CARD_NAME, json.dumps(card))
                zf.writestr(WEIGHTS_NAME, evil)
        else:
            (path / WEIGHTS_NAME).write_bytes(evil)
        err = one_error_line(capsys, 2, ["reach", "--policy", str(path), "--grid", "2", "--time", "2",
                                         "--out", f"o-{kind}"])
        assert "not a safetensors file" in err and not marker.exists()
    # the payload as the card: not JSON, refused
    (tmp_path / "w" / CARD_NAME).write_bytes(evil)
    err = one_error_line(capsys, 2, ["policy", "info", str(tmp_path / "w")])
    assert "not JSON" in err and not marker.exists()
    # the payload in a free-text field of the card: data, never read as code; the policy runs
    card["provenance"]["note"] = base64.b64encode(evil).decode()
    write_policy(tmp_path / "noted.zip", card, tensors)
    obs = np.random.default_rng(0).uniform(-1, 1, (8, 6)).astype(np.float32)
    assert np.array_equal(load_controller(str(tmp_path / "noted.zip")).act(obs),
                          load_controller("anisotropic-ppo").act(obs))
    assert not marker.exists()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("train") / "run"
    assert main(["train", "--algo", "ppo", "--n-envs", "2", "--n-steps", "4", "--batch-size", "8", "--n-epochs", "1",
                 "--checkpoint-every", "8", "--total-steps", "16", "--time-limit", "4", "--no-progress",
                 "--out", str(run)]) == 0
    return run


def test_training_run_and_checkpoints_with_payloads_never_run_them(tiny_run, tmp_path, capsys):
    import torch

    marker = tmp_path / "PWNED"
    evil = payload_bytes(marker)
    ckpts = sorted((tiny_run / "checkpoints").glob("step-*"))
    # a run folder in the pickle format with a payload in its rng.pkl: refused, naming the import
    legacy = tmp_path / "legacy"
    shutil.copytree(tiny_run, legacy)
    newest = sorted((legacy / "checkpoints").glob("step-*"))[-1]
    for name in ("policy.safetensors", "optimizer.pt", "rng.json", "state.json", "vecnormalize.npz"):
        (newest / name).unlink()
    (newest / "rng.pkl").write_bytes(evil)
    (newest / "model.zip").write_bytes(evil)
    err = one_error_line(capsys, 2, ["train", "--resume", str(legacy), "--total-steps", "24", "--no-progress"])
    assert "pickle format" in err and f"snakenav policy import {legacy} --trust" in err and not marker.exists()
    # the payload as a checkpoint's optimiser state (torch.save of an object): weights_only refuses
    # it, the checkpoint counts as damaged and the previous one is used
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    newest = sorted((run / "checkpoints").glob("step-*"))[-1]
    torch.save({"state": Payload(marker), "param_groups": []}, newest / "optimizer.pt")
    (newest / "rng.json").write_bytes(evil)
    (run / "policy.zip").unlink()
    assert main(["train", "--resume", str(run), "--total-steps", "24", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "corrupt: optimizer.pt" in err and not marker.exists()
    assert load_trained(run / "policy.zip")[0].num_timesteps == 24
    # every checkpoint poisoned: one clean line, nothing run
    for c in sorted((run / "checkpoints").glob("step-*")):
        (c / "state.json").write_bytes(evil)
    err = one_error_line(capsys, 2, ["train", "--resume", str(run), "--total-steps", "40", "--no-progress"],
                         warnings=True)
    assert "no intact checkpoint" in err
    assert not marker.exists() and len(ckpts) >= 2


def test_run_folder_terrain_and_calibration_files_with_payloads(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "PWNED"
    evil_obj = np.array([Payload(marker)], dtype=object)
    payload_bytes(marker)
    # a reach run folder whose reach.npz holds a pickled object array: `view` refuses it
    reach = tmp_path / "reach"
    assert main(["reach", "--policy", "steer", "--grid", "2", "--time", "1", "--out", str(reach),
                 "--no-progress"]) == 0
    with np.load(reach / "reach.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["final_xy"] = evil_obj
    np.savez(reach / "reach.npz", **arrays)
    one_error_line(capsys, 2, ["view", str(reach), "--out", str(tmp_path / "v.html")])
    assert not marker.exists()
    # a heightmap .npz whose z is a pickled object array: a clean error
    from snakenav.ground.generators import heightmap_to_mesh

    np.savez(tmp_path / "hm.npz", z=evil_obj, dx=0.01)
    with pytest.raises(ValueError):
        heightmap_to_mesh(tmp_path / "hm.npz")
    assert not marker.exists()
    # an OBJ terrain with the payload in a comment: ignored data, the run is correct
    obj = tmp_path / "floor.obj"
    obj.write_text(f"# {base64.b64encode(pickle.dumps(Payload(marker))).decode()}\n"
                   "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n")
    assert main(["terrain", "info", str(obj), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)
    assert not marker.exists()
    # a calibrate run folder whose h1.npz holds a pickled object array (calibrate --h1 DIR)
    from snakenav.experiments.sensing_check import _policy_digests

    cal = tmp_path / "cal"
    cal.mkdir()
    (cal / "thresholds.json").write_text(json.dumps({"policies": _policy_digests(), "measure": {}}))
    np.savez(cal / "h1.npz", anisotropic__anisotropic=evil_obj)
    one_error_line(capsys, 2, ["calibrate", "--h1", str(cal), "--out", str(tmp_path / "cal-out")])
    assert not marker.exists()
    # a calibration JSON with the payload in a field: JSON is data; the field is ignored
    from snakenav.calibration import load_calibration

    data = json.loads((ROOT / "src" / "snakenav" / "data" / "calibration.json").read_text())
    data["note"] = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    (tmp_path / "calibration.json").write_text(json.dumps(data))
    assert load_calibration(tmp_path / "calibration.json").H_s == load_calibration().H_s
    assert not marker.exists()


# ---- nothing in src/ unpickles, except `policy import` ---------------------------------------
ALLOWED = {"src/snakenav/rl/policy_import.py"}


def unpickling_calls(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, what) of every call that can unpickle: pickle/cloudpickle/dill loads, SB3's
    ``*.load`` of an algorithm or VecNormalize, torch.load without weights_only=True,
    np.load(..., allow_pickle=True)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) else [])
            if any(n and n.split(".")[0] in ("pickle", "cloudpickle", "dill", "_pickle", "shelve") for n in names):
                found.append((node.lineno, "imports a pickle module"))
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else ""
        kw = {k.arg: k.value for k in node.keywords}
        if name in ("load", "loads", "Unpickler") and owner in ("pickle", "cloudpickle", "dill", "_pickle"):
            found.append((node.lineno, f"{owner}.{name}"))
        elif name in ("load", "load_from_zip_file") and owner in ("PPO", "SAC", "TQC", "A2C", "DQN", "TD3", "DDPG",
                                                                  "VecNormalize", "BaseAlgorithm"):
            found.append((node.lineno, f"{owner}.{name}"))
        elif name == "load" and owner == "torch":
            w = kw.get("weights_only")
            if not (isinstance(w, ast.Constant) and w.value is True):
                found.append((node.lineno, "torch.load without weights_only=True"))
        elif name == "load" and owner in ("np", "numpy"):
            a = kw.get("allow_pickle")
            if a is not None and not (isinstance(a, ast.Constant) and a.value is False):
                found.append((node.lineno, "np.load with allow_pickle"))
    return found


def test_no_module_in_src_unpickles_except_policy_import():
    bad = []
    for path in sorted((ROOT / "src").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel in ALLOWED:
            continue
        bad += [f"{rel}:{line}: {what}" for line, what in unpickling_calls(ast.parse(path.read_text()))]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("code", [
    "import pickle\npickle.load(fh)", "import cloudpickle", "from stable_baselines3 import PPO\nPPO.load(p)",
    "VecNormalize.load(p, venv)", "import torch\ntorch.load(p)", "torch.load(p, weights_only=False)",
    "np.load(p, allow_pickle=True)"])
def test_the_scan_finds_each_planted_unpickling_call(code):
    assert unpickling_calls(ast.parse(code))
    assert not unpickling_calls(ast.parse("torch.load(p, weights_only=True)\nnp.load(p)\njson.load(fh)"))


def test_a_pickle_format_run_converted_by_import_resumes_with_the_same_state(tmp_path, capsys):
    """A run folder as earlier versions wrote it (SB3 model.zip, vecnormalize.pkl, rng.pkl) is
    converted by `policy import RUN --trust`; the checkpoint then holds the very weights, optimiser
    state, normalisation statistics and RNG states, and `train --resume` continues it."""
    import torch

    from snakenav.rl.checkpoint_files import read_checkpoint_files
    from snakenav.rl.train import TrainConfig, _build
    from snakenav.rl.train_monitor import rng_states
    from snakenav.run_folders import create_run_folder, finish_run, write_config

    config = TrainConfig(algo="ppo", total_steps=16, n_envs=2, n_steps=4, batch_size=8, n_epochs=1, checkpoint_every=8,
                         progress=False, out=str(tmp_path / "old"))
    run = create_run_folder(tmp_path / "old", command="train")
    write_config(run, "train", config.to_dict())
    model, vec, venv = _build(config, run)
    model.learn(8)  # one update: a non-trivial optimiser state and return statistics
    ckpt = run / "checkpoints" / f"step-{model.num_timesteps:09d}"
    ckpt.mkdir(parents=True)
    model.save(ckpt / "model.zip")
    vec.save(str(ckpt / "vecnormalize.pkl"))
    states = rng_states(model, venv)
    with (ckpt / "rng.pkl").open("wb") as fh:
        pickle.dump(states, fh)
    (ckpt / "checkpoint.json").write_text(json.dumps({"num_timesteps": int(model.num_timesteps)}))
    model.save(run / "model.zip")
    finish_run(run, "train")
    venv.close()
    capsys.readouterr()
    err = one_error_line(capsys, 2, ["train", "--resume", str(run), "--total-steps", "24", "--no-progress"])
    assert "pickle format" in err and "snakenav policy import" in err
    assert main(["policy", "import", str(run), "--trust"]) == 0
    saved = read_checkpoint_files(ckpt, normalized=True)
    live = model.policy.state_dict()
    assert all(np.array_equal(saved["tensors"][k], live[k].numpy()) for k in live)
    opt = model.policy.optimizer.state_dict()
    assert all(torch.equal(saved["optimizer"]["state"][i]["exp_avg"], opt["state"][i]["exp_avg"])
               for i in opt["state"])
    assert float(saved["vec"]["ret_var"]) == float(vec.ret_rms.var) and saved["vec"]["ret_count"] == vec.ret_rms.count
    assert saved["rng"]["python"] == states["python"] and torch.equal(saved["rng"]["torch"], states["torch"])
    assert np.array_equal(saved["rng"]["numpy"][1], states["numpy"][1]) and saved["rng"]["slots"] == states["slots"]
    assert not any((run / n).exists() for n in ("model.zip", "checkpoints/step-000000008/rng.pkl"))
    assert main(["train", "--resume", str(run), "--total-steps", "24", "--no-progress"]) == 0
    assert load_trained(run / "policy.zip")[0].num_timesteps == 24
