"""Training checkpoints without pickle: what a PPO, SAC or TQC run needs to continue, as plain data.

A checkpoint folder (``checkpoints/step-N/``) holds

* ``policy.safetensors``: every tensor of the policy, float32 (PPO: actor and critic; SAC and
  TQC: the actor, the policy's card);
* ``critic.safetensors`` (SAC, TQC): the critics, their target networks and the log of the
  entropy coefficient;
* ``replay.npz`` (SAC, TQC; the newest checkpoints only, ``keep_replay``): the replay buffer's
  filled rows (observations, next observations, actions, rewards, dones, time-outs) and its
  write position, read with ``allow_pickle=False``;
* ``optimizer.pt``: the optimisers' state dicts (tensors, numbers, lists), read back with
  ``torch.load(..., weights_only=True)``, which refuses anything but those;
* ``vecnormalize.npz``: the reward-normalisation statistics (running return mean, variance,
  count, and each slot's discounted return), read with ``allow_pickle=False``;
* ``rng.json``: the states of Python's, NumPy's and PyTorch's generators, of every env
  slot's generator and of the action space's (the random actions before learning starts);
* ``state.json``: the step and update counters, the recent episodes' statistics, the policy's
  metadata and card (:mod:`snakenav.rl.policy_format`: ``snakenav policy export`` writes a
  checkpoint's policy), the normalisation's settings;
* ``checkpoint.json``: written last by :func:`snakenav.rl.train_monitor.save_checkpoint`.

A folder with the pickle files of earlier versions (``model.zip``, ``vecnormalize.pkl``,
``rng.pkl``) is refused; ``snakenav policy import RUN --trust`` converts it.
"""

from __future__ import annotations

import collections
import json
import math
import random
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..extras import require
from . import averaging
from .policy_format import card_from_sb3, decode, library_versions

# a training run folder's files (snakenav.rl.train)
CHECKPOINTS = "checkpoints"  # checkpoints/step-N/, one folder per checkpoint
LATEST = "latest"  # checkpoints/latest: the newest complete one's name
FINAL_MODEL = "policy.zip"  # the trained policy, in snakenav's policy format
LEGACY_FINAL_MODEL = "model.zip"  # the SB3 zip of earlier versions (snakenav policy import converts it)
FORMAT = "snakenav-checkpoint"
FORMAT_VERSION = 1
POLICY = "policy.safetensors"
OPTIMIZER = "optimizer.pt"
VECNORM = "vecnormalize.npz"
RNG = "rng.json"
STATE = "state.json"
CKPT_JSON = "checkpoint.json"  # the step counter, written last (snakenav.rl.train_monitor.save_checkpoint)
CRITIC = "critic.safetensors"
REPLAY = "replay.npz"
FILES = (POLICY, OPTIMIZER, RNG, STATE)
ALGORITHMS = ("ppo", "sac", "tqc")
OFF_POLICY = ("sac", "tqc")
REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
LEGACY_FILES = ("model.zip", "vecnormalize.pkl", "rng.pkl")


class CheckpointError(ValueError):
    """A checkpoint or run folder cannot be resumed; the message says why."""


def is_legacy(ckpt: Path) -> bool:
    """True for a checkpoint folder in the pickle format of earlier versions."""
    return not (ckpt / STATE).is_file() and any((ckpt / n).exists() for n in LEGACY_FILES)


def legacy_refusal(ckpt: Path, run: Path) -> str:
    return (f"checkpoint {str(ckpt)!r} is in the pickle format of earlier snakenav versions "
            f"({', '.join(n for n in LEGACY_FILES if (ckpt / n).exists())}): loading it can run code it carries, "
            f"so snakenav does not; if you trust its source, convert the run once with "
            f"`snakenav policy import {run} --trust`, then resume it")


def algorithm_of(model) -> str:
    """``"ppo"``, ``"sac"`` or ``"tqc"``: the Stable-Baselines3 algorithm of ``model`` (CheckpointError otherwise)."""
    name = type(model).__name__.lower()
    if name not in ALGORITHMS:
        raise CheckpointError(f"snakenav checkpoints hold {list(ALGORITHMS)} models, not {type(model).__name__}")
    return name


def _plain(value: Any) -> Any:
    """JSON-ready copy of episode statistics (NumPy scalars to Python numbers)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def rng_to_json(states: Mapping[str, Any]) -> dict[str, Any]:
    """The generator states of :func:`snakenav.rl.train_monitor.rng_states` as JSON data."""
    version, internal, gauss = states["python"]
    kind, keys, pos, has_gauss, cached = states["numpy"]
    torch_state = states["torch"]
    torch_bytes = bytes(torch_state.numpy().tobytes()) if hasattr(torch_state, "numpy") else bytes(torch_state)
    return {"python": [int(version), [int(v) for v in internal], gauss],
            "numpy": {"kind": str(kind), "keys": [int(k) for k in np.asarray(keys)], "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "torch": torch_bytes.hex(),
            "slots": _plain(list(states["slots"])),
            "action_space": _plain(states.get("action_space")),
            **({"worlds": _plain(list(states["worlds"]))} if "worlds" in states else {})}


def rng_from_json(data: Mapping[str, Any]) -> dict[str, Any]:
    torch = require("torch")

    version, internal, gauss = data["python"]
    py = (int(version), tuple(int(v) for v in internal), None if gauss is None else float(gauss))
    random.Random().setstate(py)  # validates the shape before anything is changed
    n = data["numpy"]
    keys = np.asarray(n["keys"], dtype=np.uint32)
    if keys.shape != (624,):
        raise ValueError(f"NumPy generator state has {keys.size} keys, not 624")
    state = np.random.RandomState()
    np_state = (str(n["kind"]), keys, int(n["pos"]), int(n["has_gauss"]), float(n["cached_gaussian"]))
    state.set_state(np_state)
    torch_state = torch.tensor(list(bytes.fromhex(data["torch"])), dtype=torch.uint8)
    space = data.get("action_space")
    if space is not None:
        np.random.Generator(np.random.PCG64()).bit_generator.state = space  # validates before anything changes
    return {"python": py, "numpy": np_state, "torch": torch_state, "slots": list(data["slots"]),
            "action_space": space, **({"worlds": list(data["worlds"])} if "worlds" in data else {})}


def _critic_tensors(model) -> dict[str, np.ndarray]:
    """The critics, their targets and the log entropy coefficient of a SAC or TQC model, float32."""
    out = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in model.policy.state_dict().items()
           if not k.startswith("actor.")}
    if getattr(model, "log_ent_coef", None) is not None:
        out["log_ent_coef"] = model.log_ent_coef.detach().cpu().numpy().astype(np.float32)
    return out


def _optimizers(model, algorithm: str) -> dict[str, Any]:
    if algorithm == "ppo":
        return model.policy.optimizer.state_dict()
    ent = getattr(model, "ent_coef_optimizer", None)
    return {"actor": model.actor.optimizer.state_dict(), "critic": model.critic.optimizer.state_dict(),
            "ent_coef": None if ent is None else ent.state_dict()}


def write_checkpoint_files(folder: Path, model, vec, rng: Mapping[str, Any], meta: Mapping[str, Any],
                           replay: bool = True) -> None:
    """Write the files of one checkpoint of the SB3 PPO, SAC or TQC ``model`` (with its
    VecNormalize ``vec`` or None, and the generator states ``rng``) into ``folder`` (the caller
    renames it into place); ``replay``: also the replay buffer of an off-policy model."""
    torch = require("torch")
    save_file = require("safetensors.numpy", "save_file")

    folder = Path(folder)
    meta = _plain(dict(meta))
    algorithm = algorithm_of(model)
    card, tensors = card_from_sb3(model, meta, {"algorithm": algorithm, **library_versions()})
    save_file(tensors, str(folder / POLICY))
    ema = averaging.state(model)  # --policy-ema: the average of the actor's weights
    if ema is not None:
        save_file(ema[0], str(folder / averaging.EMA_FILE))
    if algorithm in OFF_POLICY:
        save_file(_critic_tensors(model), str(folder / CRITIC))
        if replay:
            rb = model.replay_buffer
            n = rb.buffer_size if rb.full else rb.pos
            np.savez(folder / REPLAY, pos=np.int64(rb.pos), full=np.bool_(rb.full),
                     **{k: getattr(rb, k)[:n] for k in REPLAY_FIELDS})
    torch.save(_optimizers(model, algorithm), folder / OPTIMIZER)
    norm = None
    if vec is not None:
        v = vars(vec)  # not getattr: an unpickled VecNormalize has no venv to forward lookups to
        # a VecNormalize restored from its pickle starts with zero returns (it does not pickle them)
        returns = v.get("returns")
        returns = np.zeros(int(model.n_envs)) if returns is None else returns
        rms = v["ret_rms"]
        np.savez(folder / VECNORM, ret_mean=np.asarray(rms.mean, np.float64),
                 ret_var=np.asarray(rms.var, np.float64), ret_count=np.float64(rms.count),
                 returns=np.asarray(returns, np.float64))
        norm = {k: (bool(v[k]) if k.startswith("norm") else float(v[k]))
                for k in ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")}
    (folder / RNG).write_text(json.dumps(rng_to_json(rng)) + "\n")
    state = {"format": FORMAT, "format_version": FORMAT_VERSION, "algorithm": algorithm,
             "replay": bool(replay and algorithm in OFF_POLICY),
             "num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0)),
             "episode_num": int(getattr(model, "_episode_num", 0)),
             "progress_remaining": float(getattr(model, "_current_progress_remaining", 1.0)),
             "ep_info_buffer": _plain(list(model.ep_info_buffer or [])),
             "ep_success_buffer": _plain(list(model.ep_success_buffer or [])),
             "vecnormalize": norm, "meta": meta, "policy_card": card,
             "policy_ema": None if ema is None else ema[1]}
    (folder / STATE).write_text(json.dumps(state) + "\n")


def _corrupt(ckpt: Path, name: str, exc: BaseException | str) -> CheckpointError:
    why = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    return CheckpointError(f"checkpoint {str(ckpt)!r} is corrupt: {name} unreadable ({why})")


def read_checkpoint_files(ckpt: Path, normalized: bool) -> dict[str, Any]:
    """The data of one checkpoint folder, checked; CheckpointError naming the damaged file.
    ``normalized``: the run scales rewards (VecNormalize), so its statistics must be there."""
    torch = require("torch")
    SafetensorError = require("safetensors", "SafetensorError")
    load_file = require("safetensors.numpy", "load_file")

    ckpt = Path(ckpt)
    try:
        state = json.loads((ckpt / STATE).read_text())
        if state.get("format") != FORMAT or state.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"format {state.get('format')!r} v{state.get('format_version')!r}")
        int(state["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise _corrupt(ckpt, STATE, exc) from None
    algorithm = state.get("algorithm", "ppo")
    if algorithm not in ALGORITHMS:
        raise _corrupt(ckpt, STATE, f"algorithm {algorithm!r} is not one of {list(ALGORITHMS)}")
    tensors = _read_tensors(ckpt, POLICY, load_file, SafetensorError)
    critic = _read_tensors(ckpt, CRITIC, load_file, SafetensorError) if algorithm in OFF_POLICY else None
    ema = None
    if state.get("policy_ema") is not None:
        ema = (_read_tensors(ckpt, averaging.EMA_FILE, load_file, SafetensorError), state["policy_ema"])
    try:
        optimizer = torch.load(ckpt / OPTIMIZER, map_location="cpu", weights_only=True)
        parts = [optimizer] if algorithm == "ppo" else [optimizer.get(k) for k in ("actor", "critic")]
        if algorithm != "ppo" and optimizer.get("ent_coef") is not None:
            parts.append(optimizer["ent_coef"])
        if not all(isinstance(o, dict) and "state" in o and "param_groups" in o for o in parts):
            raise ValueError("not an optimiser state dict")
    except Exception as exc:  # noqa: BLE001 - weights_only refuses pickled objects with UnpicklingError
        raise _corrupt(ckpt, OPTIMIZER, exc) from None
    try:
        rng = rng_from_json(json.loads((ckpt / RNG).read_text()))
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise _corrupt(ckpt, RNG, exc) from None
    vec = None
    if normalized:
        try:
            with np.load(ckpt / VECNORM, allow_pickle=False) as data:
                vec = {k: np.array(data[k], dtype=np.float64) for k in ("ret_mean", "ret_var", "ret_count", "returns")}
            if not all(np.isfinite(v).all() for v in vec.values()) or float(vec["ret_count"]) < 0:
                raise ValueError("non-finite or negative statistics")
            if not isinstance(state.get("vecnormalize"), dict):
                raise ValueError(f"{STATE} has no normalisation settings")
        except (OSError, ValueError, KeyError) as exc:
            raise _corrupt(ckpt, VECNORM, exc) from None
    replay = None
    if algorithm in OFF_POLICY and (ckpt / REPLAY).is_file():
        try:
            with np.load(ckpt / REPLAY, allow_pickle=False) as data:
                replay = {k: np.array(data[k]) for k in (*REPLAY_FIELDS, "pos", "full")}
            rows = {replay[k].shape[0] for k in REPLAY_FIELDS}
            if len(rows) != 1 or not all(np.isfinite(replay[k]).all() for k in REPLAY_FIELDS):
                raise ValueError("rows of unequal length or non-finite values")
        except (OSError, ValueError, KeyError) as exc:
            raise _corrupt(ckpt, REPLAY, exc) from None
    return {"num_timesteps": int(state["num_timesteps"]), "state": state, "algorithm": algorithm,
            "tensors": tensors, "critic": critic, "replay": replay, "ema": ema, "optimizer": optimizer, "rng": rng, "vec": vec}


def _read_tensors(ckpt: Path, name: str, load_file, SafetensorError) -> dict[str, np.ndarray]:
    try:
        tensors = load_file(str(ckpt / name))
    except (OSError, SafetensorError, ValueError) as exc:
        raise _corrupt(ckpt, name, exc) from None
    bad = [k for k, v in tensors.items() if v.dtype != np.float32 or not np.isfinite(v).all()]
    if bad:
        raise _corrupt(ckpt, name, f"tensor {bad[0]!r} is not finite float32")
    return tensors


def apply_checkpoint(model, vec, saved: Mapping[str, Any]) -> None:
    """Put a checkpoint's weights, optimiser state, counters and statistics into a freshly built
    ``model`` (and its VecNormalize ``vec``); CheckpointError if the network does not fit."""
    torch = require("torch")

    algorithm = algorithm_of(model)
    if saved.get("algorithm", "ppo") != algorithm:
        raise CheckpointError(f"the checkpoint holds a {saved.get('algorithm')!r} model, the run trains {algorithm!r}")
    tensors = dict(saved["tensors"])
    if algorithm in OFF_POLICY:
        critic = dict(saved["critic"])
        log_ent = critic.pop("log_ent_coef", None)
        tensors = {**{f"actor.{k}": v for k, v in tensors.items()}, **critic}
    have = model.policy.state_dict()
    if set(have) != set(tensors) or any(tuple(have[k].shape) != tuple(tensors[k].shape) for k in have):
        diff = sorted(set(have) ^ set(tensors)) or [k for k in have if tuple(have[k].shape) != tensors[k].shape]
        raise CheckpointError(f"the checkpoint's network does not match the run's config (first difference: "
                              f"{diff[0]!r})")
    model.policy.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in tensors.items()}, strict=True)
    try:
        if algorithm == "ppo":
            model.policy.optimizer.load_state_dict(saved["optimizer"])
        else:
            _apply_off_policy(model, saved, log_ent)
    except CheckpointError:
        raise
    except (ValueError, KeyError, RuntimeError, TypeError) as exc:
        raise CheckpointError(f"the checkpoint's optimiser state does not fit the network ({exc})") from None
    if averaging.active(model) or saved.get("ema") is not None:
        if saved.get("ema") is None:
            raise CheckpointError("the run keeps a policy average (--policy-ema) but the checkpoint has none")
        try:
            averaging.restore(model, *saved["ema"])
        except (ValueError, KeyError) as exc:
            raise CheckpointError(str(exc)) from None
    st = saved["state"]
    model.num_timesteps = int(st["num_timesteps"])
    model._n_updates = int(st.get("n_updates", 0))
    model._episode_num = int(st.get("episode_num", 0))
    model._current_progress_remaining = float(st.get("progress_remaining", 1.0))
    window = getattr(model, "_stats_window_size", 100)
    model.ep_info_buffer = collections.deque(st.get("ep_info_buffer", []), maxlen=window)
    model.ep_success_buffer = collections.deque(st.get("ep_success_buffer", []), maxlen=window)
    if vec is not None and saved.get("vec") is not None:
        v = saved["vec"]
        if v["returns"].shape != np.shape(vec.returns):
            raise CheckpointError(f"the checkpoint's normalisation has {v['returns'].size} slots, the run "
                                  f"{np.size(vec.returns)}")
        vec.ret_rms.mean = v["ret_mean"]
        vec.ret_rms.var = v["ret_var"]
        vec.ret_rms.count = float(v["ret_count"])
        vec.returns = v["returns"].copy()
        for key in ("clip_obs", "clip_reward", "gamma", "epsilon"):
            value = st["vecnormalize"].get(key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                setattr(vec, key, float(value))




def _apply_off_policy(model, saved: Mapping[str, Any], log_ent) -> None:
    """The optimisers, the entropy coefficient and the replay buffer of a SAC or TQC checkpoint."""
    torch = require("torch")

    opt = saved["optimizer"]
    model.actor.optimizer.load_state_dict(opt["actor"])
    model.critic.optimizer.load_state_dict(opt["critic"])
    auto = getattr(model, "ent_coef_optimizer", None) is not None
    if auto != (opt.get("ent_coef") is not None) or auto != (log_ent is not None):
        raise ValueError("the entropy coefficient is learnt in one and fixed in the other")
    if auto:
        with torch.no_grad():
            model.log_ent_coef.copy_(torch.from_numpy(np.array(log_ent)))
        model.ent_coef_optimizer.load_state_dict(opt["ent_coef"])
    replay = saved.get("replay")
    if replay is None:
        raise CheckpointError("the checkpoint keeps no replay buffer (only the newest checkpoints do)")
    rb = model.replay_buffer
    n = replay["observations"].shape[0]
    if n > rb.buffer_size or replay["observations"].shape[1:] != rb.observations.shape[1:] \
            or replay["actions"].shape[1:] != rb.actions.shape[1:]:
        raise CheckpointError(f"the checkpoint's replay buffer ({replay['observations'].shape}) does not fit the "
                              f"run's ({rb.observations.shape})")
    for k in REPLAY_FIELDS:
        getattr(rb, k)[:n] = replay[k]
    rb.pos, rb.full = int(replay["pos"]), bool(replay["full"])


def checkpoint_policy(ckpt: Path):
    """The policy of a checkpoint folder as a :class:`~snakenav.rl.policy_format.PolicyFile`
    (its card from ``state.json``, its weights from ``policy.safetensors``), checked."""
    ckpt = Path(ckpt)
    if is_legacy(ckpt):
        raise CheckpointError(legacy_refusal(ckpt, ckpt.parent.parent))
    try:
        card = json.loads((ckpt / STATE).read_text())["policy_card"]
        weights = (ckpt / POLICY).read_bytes()
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _corrupt(ckpt, STATE, exc) from None
    return decode(json.dumps(card).encode(), weights, repr(str(ckpt)))


__all__ = ["CheckpointError", "algorithm_of", "ALGORITHMS", "OFF_POLICY", "write_checkpoint_files", "read_checkpoint_files", "apply_checkpoint", "is_legacy",
           "legacy_refusal", "checkpoint_policy", "FILES", "LEGACY_FILES"]
