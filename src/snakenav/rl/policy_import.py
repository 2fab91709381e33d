"""The one place that reads pickles, and only when asked to: Stable-Baselines3 zips and run
folders of the pickle format into snakenav's code-free formats.

    snakenav policy import MODEL.zip --trust --out POLICY.zip     # an SB3 PPO zip -> a policy
    snakenav policy import RUN --trust                            # a training run folder, in place

Loading a Stable-Baselines3 zip unpickles its ``data`` entry, and a pickle can run any code,
so nothing here runs without ``trust=True`` (``--trust``), and the command says so in one line.
A run folder of the pickle format (``model.zip``, ``checkpoints/step-*/{model.zip,
vecnormalize.pkl, rng.pkl}``) is converted in place: its final policy becomes ``policy.zip``
and each checkpoint the pickle-free checkpoint of :mod:`snakenav.rl.checkpoint_files`, so
``snakenav train --resume RUN`` continues it.
"""

from __future__ import annotations

import os
import pickle
import shutil
import sys
from pathlib import Path
from typing import Any

from ..extras import require
from ..run_folders import lock_run_folder, temporary_path, unlock_run_folder
from .checkpoint_files import (
    CHECKPOINTS,
    CKPT_JSON,
    FINAL_MODEL,
    LEGACY_FILES,
    LEGACY_FINAL_MODEL,
    is_legacy,
    write_checkpoint_files,
)
from .policy_format import (
    PolicyError,
    activation_class,
    card_from_sb3,
    is_sb3_zip,
    library_versions,
    spaces,
    state_dict,
    weights_digest,
    write_policy,
)

TRUST_WARNING = ("snakenav policy import: loading a Stable-Baselines3 zip (a pickle) can run code it carries; "
                 "continuing because --trust was given")


def _need_trust(trust: bool, what: str) -> None:
    if not trust:
        raise PolicyError(f"{what} is in a pickle format: loading it can run code it carries; pass --trust if "
                          f"you trust its source")


def load_sb3_trusted(path: str | Path):
    """``PPO.load`` of an SB3 zip (the unpickling this module exists for); PolicyError if it is none."""
    PPO = require("stable_baselines3", "PPO")

    path = Path(path)
    if not path.is_file() or not is_sb3_zip(path):
        raise PolicyError(f"{str(path)!r} is not a Stable-Baselines3 zip (a zip archive with 'data' and "
                          f"'policy.pth' entries)")
    try:
        return PPO.load(path, device="cpu")
    except Exception as exc:  # noqa: BLE001 - a foreign or damaged zip, whatever SB3 raises
        raise PolicyError(f"{str(path)!r} cannot be loaded as a Stable-Baselines3 PPO zip: "
                          f"{type(exc).__name__}: {exc}") from exc


def convert_sb3_model(model, source: str, meta: dict[str, Any] | None = None):
    """(card, tensors) of a loaded SB3 PPO model, with its ``snakenav_meta`` (or ``meta``)."""
    meta = dict(meta if meta is not None else (getattr(model, "snakenav_meta", None) or {}))
    prov = {"algorithm": "ppo", "imported_from": source, **library_versions()}
    return card_from_sb3(model, meta, prov)


def import_zip(path: str | Path, out: str | Path, trust: bool = False) -> Path:
    """Convert the SB3 zip ``path`` to a snakenav policy at ``out`` (zip or folder)."""
    _need_trust(trust, f"{str(path)!r}")
    print(TRUST_WARNING, file=sys.stderr)
    model = load_sb3_trusted(path)
    card, tensors = convert_sb3_model(model, Path(path).name)
    return write_policy(out, card, tensors)


def _legacy_checkpoint_state(ckpt: Path) -> dict[str, Any]:
    """Everything a pickle-format checkpoint holds, unpickled (trusted)."""
    model = load_sb3_trusted(ckpt / "model.zip")
    vec = None
    if (ckpt / "vecnormalize.pkl").is_file():
        with (ckpt / "vecnormalize.pkl").open("rb") as fh:
            vec = pickle.load(fh)  # VecNormalize pickles itself without its venv
    with (ckpt / "rng.pkl").open("rb") as fh:
        rng = pickle.load(fh)
    return {"model": model, "vec": vec, "rng": rng}


def convert_checkpoint(ckpt: Path) -> None:
    """Rewrite one pickle-format checkpoint folder in snakenav's checkpoint format, in place
    (a temporary folder, then a swap: a kill leaves the old or the new one)."""
    state = _legacy_checkpoint_state(ckpt)
    tmp = temporary_path(ckpt)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model = state["model"]
    write_checkpoint_files(tmp, model, state["vec"], state["rng"],
                           meta=dict(getattr(model, "snakenav_meta", None) or {}))
    shutil.copyfile(ckpt / CKPT_JSON, tmp / CKPT_JSON)  # last: the checkpoint is complete from here on
    old = ckpt.with_name(f".{ckpt.name}.legacy-{os.getpid()}")
    os.replace(ckpt, old)
    os.replace(tmp, ckpt)
    shutil.rmtree(old, ignore_errors=True)


def import_run(folder: str | Path, trust: bool = False) -> list[str]:
    """Convert a training run folder of the pickle format in place; returns what was converted."""
    folder = Path(folder)
    _need_trust(trust, f"run folder {str(folder)!r}")
    done: list[str] = []
    lock_run_folder(folder)
    try:
        legacy = [p for p in sorted((folder / CHECKPOINTS).glob("step-*")) if p.is_dir() and is_legacy(p)]
        if not legacy and not (folder / LEGACY_FINAL_MODEL).is_file():
            raise PolicyError(f"run folder {str(folder)!r} holds nothing in the pickle format (no "
                              f"{LEGACY_FINAL_MODEL}, no checkpoint with {', '.join(LEGACY_FILES)})")
        print(TRUST_WARNING, file=sys.stderr)
        for ckpt in legacy:
            convert_checkpoint(ckpt)
            done.append(str(ckpt.relative_to(folder)))
        if (folder / LEGACY_FINAL_MODEL).is_file():
            model = load_sb3_trusted(folder / LEGACY_FINAL_MODEL)
            card, tensors = convert_sb3_model(model, LEGACY_FINAL_MODEL)
            card["provenance"]["algorithm"] = "ppo"
            write_policy(folder / FINAL_MODEL, card, tensors)
            (folder / LEGACY_FINAL_MODEL).unlink()
            done.append(f"{LEGACY_FINAL_MODEL} -> {FINAL_MODEL} (weights {weights_digest(tensors)})")
    finally:
        unlock_run_folder(folder)
    return done


def sb3_model(pf):
    """A Stable-Baselines3 PPO model holding the policy of the
    :class:`~snakenav.rl.policy_format.PolicyFile` ``pf`` (its ``snakenav_meta`` the card's meta),
    for ``snakenav policy export --sb3``."""
    gym = require("gymnasium")
    PPO = require("stable_baselines3", "PPO")
    DummyVecEnv = require("stable_baselines3.common.vec_env", "DummyVecEnv")

    obs_space, act_space = spaces(pf.card)

    class Spaces(gym.Env):
        """Only the spaces: PPO needs an env to be built; nothing steps it."""

        def __init__(self):
            self.observation_space, self.action_space = obs_space, act_space

    arch = pf.card["architecture"]
    model = PPO("MlpPolicy", DummyVecEnv([Spaces]), n_steps=2, batch_size=2, device="cpu",
                policy_kwargs={"net_arch": {"pi": list(arch["pi"]), "vf": list(arch["vf"])},
                               "activation_fn": activation_class(arch["activation"])})
    model.policy.load_state_dict(state_dict(pf.tensors), strict=True)
    model.num_timesteps = int(pf.card.get("provenance", {}).get("num_timesteps", 0) or 0)
    model.snakenav_meta = dict(pf.meta)
    return model


__all__ = ["import_zip", "import_run", "load_sb3_trusted", "convert_sb3_model", "convert_checkpoint",
           "TRUST_WARNING", "sb3_model"]
