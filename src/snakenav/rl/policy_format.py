"""Trained policies as data: a JSON card and safetensors weights; loading one runs nothing.

A snakenav policy is a zip archive (``NAME.zip``) or a folder holding two files:

* ``policy.json``, the card: ``format`` / ``format_version``, the network's ``architecture``
  from a closed list (PPO's actor-critic MLP: hidden sizes of the policy and value nets and
  the activation's name; or SAC's and TQC's actor MLP: hidden sizes and activation), the
  action ``distribution`` (PPO: a diagonal Gaussian with a state-independent log std; SAC and
  TQC: a diagonal Gaussian with a state-dependent log std, squashed by tanh), the
  ``observation`` box and optional ``normalization``
  statistics as numbers, snakenav's ``meta`` (observation layout version, task, snake,
  sensing, default action mode) and the training ``provenance`` (algorithm, steps, library
  versions, source);
* ``weights.safetensors``: every tensor of the network by its Stable-Baselines3 name
  (``mlp_extractor.policy_net.0.weight`` ... for PPO, ``latent_pi.0.weight`` ... for the
  off-policy actor, whose critics are not part of a policy: a checkpoint keeps them), float32.

Loading reads the card, checks every field against the closed lists and every tensor's name
and shape against the architecture, builds the network from the card and copies the weights
in (:func:`load_policy`).  Nothing is unpickled, so a policy downloaded from anyone is safe to
load.  A Stable-Baselines3 zip (``data`` + ``policy.pth``) is a pickle and is refused with one
line naming ``snakenav policy import MODEL.zip --trust`` (:mod:`snakenav.rl.policy_import`).
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..extras import require
from ..run_folders import atomic_file, package_version, temporary_path

FORMAT = "snakenav-policy"
FORMAT_VERSION = 1
CARD_NAME = "policy.json"
WEIGHTS_NAME = "weights.safetensors"
ACTOR_CRITIC = "actor-critic-mlp"  # PPO's ActorCriticPolicy
SQUASHED_ACTOR = "squashed-gaussian-actor-mlp"  # the actor of SAC and TQC
ARCHITECTURES = (ACTOR_CRITIC, SQUASHED_ACTOR)
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")  # names -> torch.nn classes in activation_class
DISTRIBUTIONS = {ACTOR_CRITIC: "diag-gaussian", SQUASHED_ACTOR: "squashed-diag-gaussian"}
# refuse before reading: a card is a few kB, the weights of the MLPs used here well under 1 MB
MAX_CARD_BYTES = 16 * 2**20
MAX_WEIGHTS_BYTES = 1 * 2**30
SB3_ENTRIES = ("data", "policy.pth")


class PolicyError(ValueError):
    """A policy cannot be loaded or was made for another observation/action layout."""


def import_hint(path: str | Path) -> str:
    """The one line that refuses a Stable-Baselines3 zip and names the command that converts it."""
    p = str(path)
    return (f"policy file {p!r} is a Stable-Baselines3 zip, which is a pickle: loading it can run code it "
            f"carries, so snakenav does not; if you trust its source, convert it once with "
            f"`snakenav policy import {p} --trust --out POLICY.zip`")


def is_sb3_zip(path: str | Path) -> bool:
    """True for a zip archive with Stable-Baselines3's entries (``data`` and ``policy.pth``)."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError):
        return False
    return all(n in names for n in SB3_ENTRIES) and CARD_NAME not in names


# ---- the card ---------------------------------------------------------------------------------
def _need(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise PolicyError(f"policy {where}: {msg}")


def _int_list(value, where: str, name: str) -> list[int]:
    _need(isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 65536
                                          for v in value),
          where, f"{name} must be a list of layer sizes in [1, 65536], got {value!r}")
    return list(value)


def _float_list(value, n: int, where: str, name: str) -> list[float]:
    ok = (isinstance(value, list) and len(value) == n
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value))
    _need(ok, where, f"{name} must be {n} finite numbers, got {value!r}")
    return [float(v) for v in value]


def check_card(card: Any, where: str = "card") -> dict[str, Any]:
    """``card`` if every field is from the closed lists and well formed; PolicyError naming the bad one."""
    _need(isinstance(card, dict), where, f"{CARD_NAME} must hold a JSON object")
    _need(card.get("format") == FORMAT, where, f"format must be {FORMAT!r}, got {card.get('format')!r}")
    _need(card.get("format_version") == FORMAT_VERSION, where,
          f"format_version {card.get('format_version')!r} is not one this snakenav reads ({FORMAT_VERSION})")
    arch = card.get("architecture")
    _need(isinstance(arch, dict), where, "architecture must be an object")
    _need(arch.get("kind") in ARCHITECTURES, where,
          f"architecture kind must be one of {list(ARCHITECTURES)}, got {arch.get('kind')!r}")
    _need(arch.get("activation") in ACTIVATIONS, where,
          f"activation must be one of {list(ACTIVATIONS)}, got {arch.get('activation')!r}")
    for key in ("obs_dim", "act_dim"):
        v = arch.get(key)
        _need(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 4096, where,
              f"architecture {key} must be an integer in [1, 4096], got {v!r}")
    _int_list(arch.get("pi"), where, "architecture pi")
    if arch["kind"] == ACTOR_CRITIC:
        _int_list(arch.get("vf"), where, "architecture vf")
    else:
        _need("vf" not in arch, where, f"a {SQUASHED_ACTOR} has no value net (its critics stay in the checkpoints)")
    dist = card.get("distribution")
    want = DISTRIBUTIONS[arch["kind"]]
    _need(isinstance(dist, dict) and dist.get("kind") == want, where,
          f"distribution kind must be {want!r} for a {arch['kind']}, got "
          f"{dist.get('kind') if isinstance(dist, dict) else dist!r}")
    obs = card.get("observation")
    _need(isinstance(obs, dict), where, "observation must be an object")
    low = _float_list(obs.get("low"), arch["obs_dim"], where, "observation low")
    high = _float_list(obs.get("high"), arch["obs_dim"], where, "observation high")
    _need(all(a < b for a, b in zip(low, high)), where, "observation low must lie below high")
    norm = card.get("normalization")
    if norm is not None:
        _need(isinstance(norm, dict), where, "normalization must be an object or null")
        _float_list(norm.get("mean"), arch["obs_dim"], where, "normalization mean")
        var = _float_list(norm.get("var"), arch["obs_dim"], where, "normalization var")
        _need(all(v >= 0.0 for v in var), where, "normalization var must be >= 0")
        for key in ("epsilon", "clip"):
            v = norm.get(key)
            _need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0, where,
                  f"normalization {key} must be a positive number, got {v!r}")
    _need(isinstance(card.get("meta"), dict), where, "meta must be an object")
    _need(isinstance(card.get("provenance", {}), dict), where, "provenance must be an object")
    return card


def expected_shapes(arch: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """Every tensor of the architecture, by its Stable-Baselines3 name, with its shape."""
    if arch["kind"] == SQUASHED_ACTOR:
        return _actor_shapes(arch)
    shapes: dict[str, tuple[int, ...]] = {"log_std": (arch["act_dim"],)}
    for net, sizes in (("policy_net", arch["pi"]), ("value_net", arch["vf"])):
        prev = arch["obs_dim"]
        for i, h in enumerate(sizes):
            shapes[f"mlp_extractor.{net}.{2 * i}.weight"] = (h, prev)
            shapes[f"mlp_extractor.{net}.{2 * i}.bias"] = (h,)
            prev = h
    shapes["action_net.weight"] = (arch["act_dim"], (arch["pi"] or [arch["obs_dim"]])[-1])
    shapes["action_net.bias"] = (arch["act_dim"],)
    shapes["value_net.weight"] = (1, (arch["vf"] or [arch["obs_dim"]])[-1])
    shapes["value_net.bias"] = (1,)
    return shapes


def _actor_shapes(arch: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """The tensors of SB3's off-policy ``Actor``: the latent MLP, then the mean and log-std heads."""
    shapes: dict[str, tuple[int, ...]] = {}
    prev = arch["obs_dim"]
    for i, h in enumerate(arch["pi"]):
        shapes[f"latent_pi.{2 * i}.weight"] = (h, prev)
        shapes[f"latent_pi.{2 * i}.bias"] = (h,)
        prev = h
    for head in ("mu", "log_std"):
        shapes[f"{head}.weight"] = (arch["act_dim"], prev)
        shapes[f"{head}.bias"] = (arch["act_dim"],)
    return shapes


def check_tensors(tensors: Mapping[str, np.ndarray], arch: Mapping[str, Any], where: str) -> None:
    """Names, shapes, dtype and finiteness of the weights against the architecture."""
    want = expected_shapes(arch)
    missing = sorted(set(want) - set(tensors))
    extra = sorted(set(tensors) - set(want))
    _need(not missing, where, f"{WEIGHTS_NAME} lacks {missing[:3]} for its architecture")
    _need(not extra, where, f"{WEIGHTS_NAME} has tensors {extra[:3]} its architecture has no place for")
    for name, shape in want.items():
        t = tensors[name]
        _need(tuple(t.shape) == shape, where, f"tensor {name!r} has shape {tuple(t.shape)}, its architecture "
                                              f"needs {shape}")
        _need(t.dtype == np.float32, where, f"tensor {name!r} is {t.dtype}, not float32")
        _need(bool(np.isfinite(t).all()), where, f"tensor {name!r} holds non-finite values")


# ---- files ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PolicyFile:
    """A policy as read from disk: its checked card and weights (name -> float32 array)."""

    card: dict[str, Any]
    tensors: dict[str, np.ndarray]

    @property
    def meta(self) -> dict[str, Any]:
        return self.card["meta"]

    def digest(self) -> str:
        """sha256 (16 hex digits) of the weights: the same for the zip and the folder of one policy."""
        return weights_digest(self.tensors)


def weights_digest(tensors: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = np.ascontiguousarray(tensors[name])
        h.update(f"{name}:{t.dtype.str}:{t.shape}".encode())
        h.update(t.tobytes())
    return h.hexdigest()[:16]


def encode(card: Mapping[str, Any], tensors: Mapping[str, np.ndarray]) -> tuple[bytes, bytes]:
    """The two files' bytes (card JSON, safetensors), after checking both."""
    save = require("safetensors.numpy", "save")

    card = check_card(json.loads(json.dumps(dict(card))), "to write")
    arrays = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()}
    check_tensors(arrays, card["architecture"], "to write")
    return (json.dumps(card, indent=2, sort_keys=True) + "\n").encode(), save(arrays)


def write_policy(path: str | Path, card: Mapping[str, Any], tensors: Mapping[str, np.ndarray]) -> Path:
    """Write the policy at ``path``: a zip archive if it ends in ``.zip``, else a folder; atomically
    (a temporary beside it, then a rename), replacing what is there."""
    path = Path(path)
    card_bytes, weights = encode(card, tensors)
    if path.suffix == ".zip":
        with atomic_file(path) as fh:
            with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(CARD_NAME, card_bytes)
                zf.writestr(WEIGHTS_NAME, weights)
        return path
    tmp = temporary_path(path)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir(parents=True)
        (tmp / WEIGHTS_NAME).write_bytes(weights)
        (tmp / CARD_NAME).write_bytes(card_bytes)
        if path.is_dir():
            shutil.rmtree(path)
        tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _read_entry(zf: zipfile.ZipFile, name: str, limit: int, where: str) -> bytes:
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise PolicyError(f"policy {where}: the archive has no {name!r} entry") from None
    _need(info.file_size <= limit, where, f"{name} is {info.file_size} bytes, above the limit of {limit}")
    return zf.read(info)


def _read_file(path: Path, limit: int, where: str) -> bytes:
    _need(path.is_file(), where, f"the folder has no {path.name!r}")
    _need(path.stat().st_size <= limit, where, f"{path.name} is {path.stat().st_size} bytes, above the limit "
                                               f"of {limit}")
    return path.read_bytes()


def read_policy(path: str | Path) -> PolicyFile:
    """Read and check a policy zip or folder (PolicyError naming what is wrong; an SB3 zip is
    refused with :func:`import_hint`)."""
    path = Path(path)
    where = repr(str(path))
    if path.is_dir():
        card_bytes = _read_file(path / CARD_NAME, MAX_CARD_BYTES, where)
        weights = _read_file(path / WEIGHTS_NAME, MAX_WEIGHTS_BYTES, where)
    elif path.is_file():
        if not zipfile.is_zipfile(path):
            raise PolicyError(f"policy file {where} is not a snakenav policy (neither a zip archive nor a folder "
                              f"with {CARD_NAME})")
        if is_sb3_zip(path):
            raise PolicyError(import_hint(path))
        try:
            with zipfile.ZipFile(path) as zf:
                if CARD_NAME not in zf.namelist():
                    raise PolicyError(f"policy file {where} is a zip archive but not a snakenav policy (it has no "
                                      f"{CARD_NAME!r} entry)")
                card_bytes = _read_entry(zf, CARD_NAME, MAX_CARD_BYTES, where)
                weights = _read_entry(zf, WEIGHTS_NAME, MAX_WEIGHTS_BYTES, where)
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
            if isinstance(exc, PolicyError):
                raise
            raise PolicyError(f"policy file {where} is a damaged zip archive ({exc})") from None
    else:
        raise PolicyError(f"policy file {where} does not exist")
    return decode(card_bytes, weights, where)


def decode(card_bytes: bytes, weights: bytes, where: str) -> PolicyFile:
    """A :class:`PolicyFile` from the two files' bytes, checked."""
    SafetensorError = require("safetensors", "SafetensorError")
    load = require("safetensors.numpy", "load")

    try:
        card = json.loads(card_bytes.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise PolicyError(f"policy {where}: {CARD_NAME} is not JSON ({exc})") from None
    card = check_card(card, where)
    try:
        tensors = load(weights)
    except (SafetensorError, ValueError, TypeError, OverflowError) as exc:
        raise PolicyError(f"policy {where}: {WEIGHTS_NAME} is not a safetensors file ({exc})") from None
    check_tensors(tensors, card["architecture"], where)
    return PolicyFile(card, tensors)


# ---- the network ------------------------------------------------------------------------------
def activation_class(name: str):
    """The torch activation class of a card's activation name."""
    nn = require("torch", "nn")

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}[name]


def activation_name(cls) -> str:
    """The card's name of a torch activation class (PolicyError for one outside the closed list)."""
    for name in ACTIVATIONS:
        if activation_class(name) is cls:
            return name
    raise PolicyError(f"activation {getattr(cls, '__name__', cls)!r} is not one snakenav's policy format "
                      f"knows ({list(ACTIVATIONS)})")


def spaces(card: Mapping[str, Any]):
    """(observation space, action space) of the card, as gymnasium boxes."""
    gs = require("gymnasium", "spaces")

    arch, obs = card["architecture"], card["observation"]
    return (gs.Box(np.asarray(obs["low"], np.float32), np.asarray(obs["high"], np.float32), dtype=np.float32),
            gs.Box(-1.0, 1.0, (arch["act_dim"],), dtype=np.float32))


def build_network(card: Mapping[str, Any]):
    """A fresh Stable-Baselines3 network of the card's architecture (random weights): an
    ``ActorCriticPolicy`` (PPO) or the off-policy ``Actor`` (SAC, TQC)."""
    ActorCriticPolicy = require("stable_baselines3.common.policies", "ActorCriticPolicy")

    arch = card["architecture"]
    obs_space, act_space = spaces(card)
    if arch["kind"] == SQUASHED_ACTOR:
        Actor = require("stable_baselines3.sac.policies", "Actor")
        FlattenExtractor = require("stable_baselines3.common.torch_layers", "FlattenExtractor")

        return Actor(obs_space, act_space, net_arch=list(arch["pi"]), features_extractor=FlattenExtractor(obs_space),
                     features_dim=int(arch["obs_dim"]), activation_fn=activation_class(arch["activation"]))
    return ActorCriticPolicy(obs_space, act_space, lambda _: 0.0,
                             net_arch={"pi": list(arch["pi"]), "vf": list(arch["vf"])},
                             activation_fn=activation_class(arch["activation"]), ortho_init=False)


def state_dict(tensors: Mapping[str, np.ndarray]) -> dict[str, Any]:
    torch = require("torch")

    return {k: torch.from_numpy(np.array(v, dtype=np.float32)) for k, v in tensors.items()}


class LoadedPolicy:
    """A policy network built from a :class:`PolicyFile`: ``predict`` as Stable-Baselines3's.

    ``policy`` is the SB3 ``ActorCriticPolicy`` or off-policy ``Actor`` (evaluation mode, on the
    CPU), ``meta`` the card's snakenav metadata, ``num_timesteps`` the steps it was trained for,
    ``squashed`` whether actions are tanh of the Gaussian's draws (SAC, TQC)."""

    def __init__(self, pf: PolicyFile, device: str = "cpu"):
        self.card, self.meta = pf.card, dict(pf.meta)
        self.file = pf
        net = build_network(pf.card)
        net.load_state_dict(state_dict(pf.tensors), strict=True)
        net.set_training_mode(False)
        self.policy = net.to(device)
        self.squashed = pf.card["architecture"]["kind"] == SQUASHED_ACTOR
        self.observation_space, self.action_space = net.observation_space, net.action_space
        self.num_timesteps = int(pf.card.get("provenance", {}).get("num_timesteps", 0) or 0)
        norm = pf.card.get("normalization")
        self._norm = None if norm is None else (np.asarray(norm["mean"], np.float32),
                                                np.sqrt(np.asarray(norm["var"], np.float32)
                                                        + np.float32(norm["epsilon"])),
                                                np.float32(norm["clip"]))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` as the network sees it (the card's normalisation, if it has one)."""
        obs = np.asarray(obs, dtype=np.float32)
        if self._norm is None:
            return obs
        mean, std, clip = self._norm
        return np.clip((obs - mean) / std, -clip, clip).astype(np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        return self.policy.predict(self.normalize(obs), deterministic=deterministic)

    def gaussian(self, obs):
        """(loc, std) torch tensors of the action Gaussian at the (normalised) observation tensor
        ``obs``; an action is ``loc + std * xi``, through tanh when :attr:`squashed`."""
        if self.squashed:
            loc, log_std, _ = self.policy.get_action_dist_params(obs)
            return loc, log_std.exp()
        dist = self.policy.get_distribution(obs).distribution
        return dist.mean, dist.stddev


def load_policy(path: str | Path, device: str = "cpu") -> LoadedPolicy:
    """Read, check and build the policy at ``path`` (a zip or a folder)."""
    return LoadedPolicy(read_policy(path), device=device)


# ---- from a live SB3 model --------------------------------------------------------------------
def card_from_sb3(model, meta: Mapping[str, Any], provenance: Mapping[str, Any] | None = None,
                  normalization: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(card, tensors) of a Stable-Baselines3 model whose policy this format can hold (PPO's MLP
    actor-critic with a state-independent diagonal Gaussian, or the MLP actor of SAC or TQC);
    PolicyError otherwise."""
    if hasattr(model, "actor") and hasattr(model, "critic"):
        return _card_from_off_policy(model, meta, provenance, normalization)
    DiagGaussianDistribution = require("stable_baselines3.common.distributions", "DiagGaussianDistribution")
    ActorCriticPolicy = require("stable_baselines3.common.policies", "ActorCriticPolicy")
    FlattenExtractor = require("stable_baselines3.common.torch_layers", "FlattenExtractor")

    policy = model.policy
    what = type(policy).__name__
    _need(type(policy) is ActorCriticPolicy, "to convert", f"{what} is not an MLP actor-critic policy")
    _need(isinstance(policy.features_extractor, FlattenExtractor), "to convert",
          "its features extractor is not a plain flatten")
    _need(isinstance(policy.action_dist, DiagGaussianDistribution) and not policy.use_sde, "to convert",
          f"its action distribution {type(policy.action_dist).__name__} is not a diagonal Gaussian")
    obs_space = model.observation_space
    _need(len(obs_space.shape or ()) == 1 and len(model.action_space.shape or ()) == 1, "to convert",
          "observations and actions must be vectors")
    net_arch = policy.net_arch
    pi, vf = (list(net_arch.get("pi", [])), list(net_arch.get("vf", []))) if isinstance(net_arch, dict) \
        else (list(net_arch), list(net_arch))
    arch = {"kind": ACTOR_CRITIC, "obs_dim": int(obs_space.shape[0]), "act_dim": int(model.action_space.shape[0]),
            "pi": pi, "vf": vf, "activation": activation_name(policy.activation_fn)}
    card = _card(model, arch, {"kind": DISTRIBUTIONS[ACTOR_CRITIC], "log_std": "state-independent"}, meta, provenance,
                 normalization)
    tensors = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in policy.state_dict().items()}
    return card, tensors


def _card(model, arch, distribution, meta, provenance, normalization) -> dict[str, Any]:
    obs_space = model.observation_space
    return {
        "format": FORMAT, "format_version": FORMAT_VERSION, "architecture": arch, "distribution": distribution,
        "observation": {"low": [float(v) for v in obs_space.low], "high": [float(v) for v in obs_space.high]},
        "normalization": None if normalization is None else dict(normalization),
        "meta": dict(meta),
        "provenance": {"num_timesteps": int(getattr(model, "num_timesteps", 0)), **dict(provenance or {})},
    }


def _card_from_off_policy(model, meta, provenance, normalization) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    Actor = require("stable_baselines3.sac.policies", "Actor")
    FlattenExtractor = require("stable_baselines3.common.torch_layers", "FlattenExtractor")

    actor = model.actor
    actors = (Actor,)
    if type(model).__name__ == "TQC":  # sb3-contrib's TQC actor: the same network as SAC's
        actors += (require("sb3_contrib.tqc.policies", "Actor"),)
    _need(isinstance(actor, actors) and not actor.use_sde, "to convert",
          f"{type(actor).__name__} is not an MLP squashed-Gaussian actor")
    _need(isinstance(actor.features_extractor, FlattenExtractor), "to convert",
          "its features extractor is not a plain flatten")
    obs_space, act_space = model.observation_space, model.action_space
    _need(len(obs_space.shape or ()) == 1 and len(act_space.shape or ()) == 1, "to convert",
          "observations and actions must be vectors")
    _need(bool(np.all(act_space.low == -1.0) and np.all(act_space.high == 1.0)), "to convert",
          "the action box must be [-1, 1]")
    arch = {"kind": SQUASHED_ACTOR, "obs_dim": int(obs_space.shape[0]), "act_dim": int(act_space.shape[0]),
            "pi": [int(h) for h in actor.net_arch], "activation": activation_name(actor.activation_fn)}
    card = _card(model, arch, {"kind": DISTRIBUTIONS[SQUASHED_ACTOR], "log_std": "state-dependent", "squash": "tanh"},
                 meta, provenance, normalization)
    tensors = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    return card, tensors


def library_versions() -> dict[str, str]:
    return {name: package_version(name) for name in ("snakenav", "stable-baselines3", "sb3-contrib", "torch")}


def card_text(card: Mapping[str, Any]) -> str:
    """A short human summary of a card (``snakenav policy info``)."""
    arch, prov, meta = card["architecture"], card.get("provenance", {}), card["meta"]
    task = meta.get("task", {})
    nets = f"pi {arch['pi']}, vf {arch['vf']}" if "vf" in arch else f"pi {arch['pi']}"
    lines = [f"format: {card['format']} v{card['format_version']}",
             f"network: {arch['kind']}, {nets}, {arch['activation']}, "
             f"{arch['obs_dim']} observations -> {arch['act_dim']} actions ({card['distribution']['kind']})",
             f"observation layout: {meta.get('obs_version')} {meta.get('obs_layout')}",
             f"task: friction {task.get('friction')}, time limit {task.get('time_limit')} s",
             f"actions by default: {meta.get('actions', 'mean')}",
             f"trained: {prov.get('algorithm', '?')}, {prov.get('num_timesteps', '?')} steps"]
    if prov.get("imported_from"):
        lines.append(f"imported from: {prov['imported_from']}")
    return "\n".join(lines)


__all__ = ["PolicyError", "PolicyFile", "LoadedPolicy", "read_policy", "write_policy", "load_policy",
           "card_from_sb3", "check_card", "is_sb3_zip", "import_hint", "weights_digest", "FORMAT",
           "FORMAT_VERSION", "CARD_NAME", "WEIGHTS_NAME", "build_network", "state_dict", "card_text"]
