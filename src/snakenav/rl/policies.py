"""Controllers for the navigation task: trained policies (by file or shipped name) and baselines.

A *controller* is any object with ``act(obs) -> actions``: ``obs`` (B, 6) float32 in the
layout :data:`snakenav.rl.task.OBS_LAYOUT`, actions (B, 2) in [-1, 1]
(:data:`snakenav.rl.task.ACTION_LAYOUT`).  ``snakenav reach`` accepts a shipped policy name
(``anisotropic``, ``isotropic``), a policy (``.zip`` or folder, snakenav's code-free format of
:mod:`snakenav.rl.policy_format`) written by ``snakenav train``, a training run folder, the
built-in baseline ``steer`` (no learning: full lift and Phi' proportional to the bearing), or
``switch``: the paper's policy switch between the shipped ``anisotropic`` and ``isotropic``
policies on the sensed H1 (:class:`snakenav.control.PolicySwitch`).  Every controller here is
a batched :class:`snakenav.control.Controller`.

Every policy saved by snakenav records its observation layout (its card's ``meta``); a file
for another layout, or one that is not a readable snakenav policy, is refused with
:class:`PolicyError`, and so is a Stable-Baselines3 zip (a pickle), with one line naming
``snakenav policy import MODEL.zip --trust``.

A PPO policy acts either with the mean of its Gaussian (``"mean"``) or with actions drawn from
it as in training (``"sampled"``).  A policy may record which of the two it is meant to be run
with (``meta["actions"]``, set by ``python -m snakenav.rl.ship --actions``); without
a record the mean is used.
"""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration import calibration_for_policies
from ..config import SnakeSpec
from ..control import (
    SWITCH_WARMUP,
    Controller,
    Decision,
    HeadRaising,
    LiftAmplification,
    PolicySwitch,
    ReflexDesign,
    Sensed,
    action_normals,
    check_same,
)
from ..extras import require
from ..sensing import FPFSpec
from . import checkpoint_files
from .checkpoint_files import FINAL_MODEL, LEGACY_FINAL_MODEL
from .policy_format import CARD_NAME, LoadedPolicy, PolicyError, is_sb3_zip, read_policy
from .task import (
    HEAD_OBS_LAYOUT,
    HEAD_OBS_VERSION,
    OBS_LAYOUT,
    OBS_VERSION,
    REGIMES,
    TaskSpec,
    head_observation,
    layouts,
)

BEST = "best"  # a training run's best policy so far (snakenav.rl.train_monitor)
POLICY_PACKAGE = "snakenav.data"
POLICY_DIR = "policies"
BASELINES = ("steer",)
SWITCH = "switch"
HEAD_RAISING = "head-raising"      # the paper's Figure 4: the anisotropic policy + head raising while H1 < H_r
COMBINED = "combined"              # Figure 5c: the switch over (anisotropic + head raising, isotropic + lift amp.)
ADAPTED = (HEAD_RAISING, COMBINED)


def head_raising_inner(policy: str) -> str | None:
    """The policy inside ``--policy head-raising`` (the shipped anisotropic one) or
    ``--policy head-raising:POLICY`` (any policy: a name, a .zip or a training run folder, e.g.
    one trained with ``snakenav train --head-raising``); None for any other policy."""
    if policy == HEAD_RAISING:
        return "anisotropic"
    if not policy.startswith(HEAD_RAISING + ":"):
        return None
    inner = policy[len(HEAD_RAISING) + 1:].strip()
    if not inner:
        raise PolicyError(f"--policy head-raising:POLICY needs a policy after the colon, got {policy!r}")
    return inner
ACTION_MODES = ("mean", "sampled")


def policy_meta(task_dict: dict[str, Any], extra: dict[str, Any] | None = None,
                head_action: bool = False) -> dict[str, Any]:
    """The metadata stored with a trained policy (``head_action``: one that raises its own head,
    :data:`snakenav.rl.task.HEAD_OBS_LAYOUT`)."""
    obs_layout, action_layout, version = layouts(head_action)
    meta = {"obs_version": version, "obs_layout": list(obs_layout), "action_layout": list(action_layout),
            "task": dict(task_dict)}
    if extra:
        meta.update(extra)
    return meta


class SteerController(Controller):
    """Baseline without learning: A = ``lift``, Phi' = 1/2 + ``gain`` * bearing / pi, clipped.

    With the calibration's remap Phi' = 0 is the strongest right turn and Phi' = 1 the
    strongest left one, so a positive gain turns the snake towards the target.
    """

    def __init__(self, lift: float = 1.0, gain: float = 1.0):
        if not 0.0 <= lift <= 1.0:
            raise ValueError(f"lift must be in [0, 1], got {lift!r}")
        self.lift, self.gain = float(lift), float(gain)
        self.name = f"steer(lift={lift:g}, gain={gain:g})"
        self.meta = {"obs_version": OBS_VERSION, "obs_layout": list(OBS_LAYOUT), "kind": "baseline"}

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        a = np.empty((obs.shape[0], 2))
        a[:, 0] = 2.0 * self.lift - 1.0
        a[:, 1] = np.clip(2.0 * self.gain * obs[:, 1], -1.0, 1.0)  # Phi' - 1/2 = gain * alpha / pi
        return a

    def decide(self, sensed: Sensed) -> Decision:
        return Decision(self.act(sensed.obs), None, np.zeros(sensed.n, dtype=np.int64))


class PPOController(Controller):
    """A trained policy (a Gaussian actor: PPO's, or the tanh-squashed one of SAC and TQC): the
    mean action, or sampled ones (``deterministic=False``).

    ``model`` is a :class:`~snakenav.rl.policy_format.LoadedPolicy` (or anything with its
    ``predict`` and ``policy``).

    As a batched controller (:meth:`decide`) it acts with the remap regime of its own training
    task, and its sampled actions are mean + std * xi with xi a pure function of
    (``seed``, the episode's key, the period): a snake's actions do not depend on the batch.
    """

    def __init__(self, model, source: str, meta: dict[str, Any], path: str | Path | None = None,
                 deterministic: bool = True, seed: int = 0, clip_distance: bool = False):
        self.model, self.name, self.meta = model, source, meta
        # a policy that raises its own head (train --head-action) observes h and the anterior support
        # of the last period too, and its third action is h: kept per snake like a controller's state
        self.head_action = list(meta.get("obs_layout", OBS_LAYOUT)) == list(HEAD_OBS_LAYOUT)
        self.obs_layout, self.action_layout, _ = layouts(self.head_action)
        self._h = np.zeros(0)
        self.path = None if path is None else Path(path)
        self.deterministic = bool(deterministic)
        self.seed = int(seed)
        task = policy_task(meta)
        self.regime = REGIMES.index(task.remap_regime)
        # clip_distance: targets farther than any at the start of a training episode are observed at
        # that distance (in their own direction), so a policy trained on the flat +-3 L square is not
        # asked about distances it never saw on the +-5 L courts (docs/learning.md)
        self.distance_clip = None
        if clip_distance:
            length = policy_snake(meta).length
            self.distance_clip = float(2.0 * task.start_distance_range(length) / (task.distance_max * length) - 1.0)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` (one observation or a batch, shape kept) as this policy sees it: with
        ``clip_distance``, the distance entry capped at the training range's (every other entry
        unchanged)."""
        obs = np.asarray(obs, dtype=np.float32)
        if self.distance_clip is not None:
            obs = obs.copy()
            obs[..., 0] = np.minimum(obs[..., 0], np.float32(self.distance_clip))
        normalize = getattr(self.model, "normalize", None)
        return obs if normalize is None else normalize(obs)

    @property
    def actions(self) -> str:
        """``"mean"`` or ``"sampled"``: how this controller acts."""
        return "mean" if self.deterministic else "sampled"

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The mean action (``deterministic``) or one drawn from the policy's Gaussian, as in
        training (PyTorch's generator: seed it with ``torch.manual_seed`` for repeatable runs)."""
        action, _ = self.model.policy.predict(self.observe(obs), deterministic=self.deterministic)
        return np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    @property
    def task(self) -> dict[str, Any]:
        return dict(self.meta.get("task", {}))

    @property
    def squashed(self) -> bool:
        """True when actions are tanh of the Gaussian's draws (SAC, TQC): the mean action is tanh(mean)."""
        return bool(getattr(self.model, "squashed", False))

    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation (B, 2) of the policy's Gaussian at ``obs`` (B, 6), before
        the squashing of a SAC or TQC actor (:attr:`squashed`).

        Evaluated one snake at a time: a batched float32 matrix product rounds differently with
        the batch size, and the snake's chaotic dynamics would amplify that into different runs
        (the network is tiny; B forward passes cost far less than one period of physics)."""
        torch = require("torch")

        obs = self.observe(obs).reshape(-1, len(self.obs_layout))
        mean = np.empty((obs.shape[0], len(self.action_layout)))
        std = np.empty_like(mean)
        with torch.no_grad():
            t = torch.as_tensor(obs).to(self.model.policy.device)
            for b in range(obs.shape[0]):
                loc, scale = self.model.gaussian(t[b:b + 1])
                mean[b] = loc.cpu().numpy()[0]
                std[b] = scale.cpu().numpy()[0]
        return mean, std

    def start(self, n: int) -> None:
        self._h = np.zeros(int(n))

    def restart(self, idx) -> None:
        self._h[np.asarray(idx, dtype=np.int64)] = 0.0

    def keep(self, idx) -> None:
        self._h = np.ascontiguousarray(self._h[np.asarray(idx, dtype=np.int64)])

    def decide(self, sensed: Sensed) -> Decision:
        obs = sensed.obs
        if self.head_action:
            if sensed.support is None:
                raise ValueError(f"policy {self.name!r} raises its own head and observes the anterior support, "
                                 f"which this caller does not give (snakenav reach does)")
            if self._h.shape[0] != sensed.n:
                self.start(sensed.n)
            h_last = np.where(np.asarray(sensed.step) > 0, self._h, 0.0)
            obs = head_observation(obs, h_last, sensed.support)
        mean, std = self.mean_std(obs)
        if not self.deterministic:
            mean = mean + std * action_normals(self.seed, sensed.keys, sensed.step, mean.shape[1])
        if self.squashed:
            mean = np.tanh(mean)
        a = np.clip(mean, -1.0, 1.0)
        head_raise = None
        if self.head_action:
            head_raise = np.clip(0.5 * (a[:, 2] + 1.0), 0.0, 1.0)
            self._h = head_raise.copy()
            a = a[:, :2]
        return Decision(a, np.full(sensed.n, self.regime, dtype=np.int64), np.zeros(sensed.n, dtype=np.int64),
                        head_raise)


def policy_task(meta: dict[str, Any] | None) -> TaskSpec:
    """The TaskSpec a policy was trained with (from its metadata; defaults for missing fields)."""
    names = {f.name for f in fields(TaskSpec)}
    task = dict((meta or {}).get("task", {}) or {})
    return TaskSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in task.items() if k in names})


def policy_folder() -> Path:
    """The package's folder of shipped policies (``snakenav/data/policies``)."""
    return Path(__file__).resolve().parent.parent / "data" / POLICY_DIR


def shipped_policy_path(name: str) -> Path:
    return policy_folder() / f"{name}.zip"


def shipped_policies() -> tuple[str, ...]:
    folder = policy_folder()
    return tuple(sorted(p.stem for p in folder.glob("*.zip"))) if folder.is_dir() else ()


def load_trained(path: str | Path, device: str = "cpu") -> tuple[LoadedPolicy, dict[str, Any]]:
    """(network, meta) of a snakenav policy zip or folder, refusing unreadable files, SB3 zips
    and foreign layouts with PolicyError; nothing in the file is executed."""
    model = LoadedPolicy(read_policy(path), device=device)
    meta = model.meta
    obs_shape = tuple(model.observation_space.shape or ())
    act_shape = tuple(model.action_space.shape or ())
    head = isinstance(meta, dict) and meta.get("obs_version") == HEAD_OBS_VERSION
    obs_layout, action_layout, version = layouts(head)
    if obs_shape != (len(obs_layout),) or act_shape != (len(action_layout),):
        raise PolicyError(f"policy {str(path)!r} expects observations of shape {obs_shape} and actions of shape "
                          f"{act_shape}; snakenav's layout {version} has observations "
                          f"{list(obs_layout)} and actions {list(action_layout)}")
    if not isinstance(meta, dict) or meta.get("obs_version") not in (OBS_VERSION, HEAD_OBS_VERSION):
        found = meta.get("obs_version") if isinstance(meta, dict) else None
        raise PolicyError(f"policy {str(path)!r} was made for observation layout {found!r}, not {OBS_VERSION!r} "
                          f"({list(OBS_LAYOUT)}) or {HEAD_OBS_VERSION!r}; retrain it with `snakenav train`")
    if list(meta.get("obs_layout", [])) != list(obs_layout):
        raise PolicyError(f"policy {str(path)!r} has observation layout {meta.get('obs_layout')}, "
                          f"expected {list(obs_layout)}")
    return model, meta


def check_actions(actions: str | None) -> str | None:
    """``actions`` if it is None or one of :data:`ACTION_MODES`; ValueError naming it otherwise."""
    if actions is not None and actions not in ACTION_MODES:
        raise ValueError(f"actions must be one of {list(ACTION_MODES)}, got {actions!r}")
    return actions


def check_clip_distance(policy: str, clip_distance) -> None:
    """Refuse a ``clip_distance`` that is not a bool, or one asked of a baseline (which observes
    no trained input): ValueError naming it (``reach`` and ``court-trace`` share this rule)."""
    if not isinstance(clip_distance, bool):
        raise ValueError(f"clip_distance must be true or false, got {clip_distance!r}")
    if clip_distance and policy in BASELINES:
        raise ValueError(f"--clip-distance applies to trained policies; the {policy!r} baseline observes none")


def default_actions(meta: dict[str, Any] | None) -> str:
    """The action mode a policy records for itself (``"mean"`` when it records none)."""
    mode = (meta or {}).get("actions", "mean")
    if mode not in ACTION_MODES:
        raise PolicyError(f"policy metadata names action mode {mode!r}; expected one of {list(ACTION_MODES)}")
    return mode


def policy_snake(meta: dict[str, Any] | None):
    """The SnakeSpec a policy was trained with (from its metadata; the default snake if none)."""
    snake = (meta or {}).get("snake")
    return SnakeSpec.from_dict(snake) if snake else SnakeSpec()


def load_switch(anisotropic: str = "anisotropic", isotropic: str = "isotropic", calibration=None,
                seed: int = 0, clip_distance: bool = False, **switch_options):
    """The paper's policy switch over two policies (names or files, each with its own default
    action mode), at the threshold H_s of ``calibration`` (default: the shipped one);
    ``clip_distance``: see :func:`load_controller`."""
    subs = [load_controller(p, seed=seed, clip_distance=clip_distance) for p in (anisotropic, isotropic)]
    return _make_switch(subs, _calibration_for(subs, calibration), SWITCH, **switch_options)


def _make_switch(subs, calibration, name: str, **switch_options):
    """The switch at H_s of ``calibration`` over two controllers (checked: one snake, one sensing,
    the anisotropic and isotropic remaps, one observation scale)."""
    check_same(subs, ("snake", "sensing"))
    for sub, want in zip(subs, REGIMES):
        if REGIMES[sub.regime] != want:
            raise PolicyError(f"the {want} policy of a switch must use the {want} phase remap; "
                              f"{sub.name!r} uses {REGIMES[sub.regime]!r}")
    scales = [{k: policy_task(s.meta).to_dict()[k] for k in ("distance_max", "speed_max", "force_max")}
              for s in subs]
    if scales[0] != scales[1]:
        raise PolicyError(f"the switch's policies observe on different scales: {scales[0]} vs {scales[1]}")
    sw = PolicySwitch(subs[0], subs[1], threshold=calibration.H_s, name=name, **switch_options)
    task = dict(subs[0].meta.get("task", {}))
    task.update(friction="court-I", remap=None, target_half_width=5.0, time_limit=80.0)  # the paper's courts
    sw.meta = {**subs[0].meta, "task": task, "kind": "policy-switch", "switch": sw.describe()}
    sw.actions = "auto"
    sw.path = None
    return sw


def weights_digest(controller) -> str | None:
    """The digest of a loaded policy controller's weights (``PolicyFile.digest``), from the file it
    was loaded from (kept with its model, so the file is not read again); None for a controller
    without a policy file."""
    file = getattr(getattr(controller, "model", None), "file", None)
    if file is not None:
        return file.digest()
    if getattr(controller, "inner", None) is not None:  # an adaptation (head raising) around a policy
        return weights_digest(controller.inner)
    path = getattr(controller, "path", None)
    if path is None:
        return None
    try:
        return read_policy(resolve_policy_path(str(path))).digest()
    except PolicyError:
        return None


def _calibration_for(subs, calibration):
    """``calibration``, or (None) the shipped calibration measured with these policies, in the
    roles (anisotropic, isotropic) they play here (:func:`snakenav.calibration.calibration_for_policies`):
    the thresholds measured with the PPO policies for a switch over ``anisotropic-ppo`` and
    ``isotropic-ppo``; the default one for policies no calibration was measured with."""
    if calibration is not None:
        return calibration
    digests = {}
    for role, sub in zip(REGIMES, subs):
        digest = weights_digest(sub)
        if digest is not None:
            digests[role] = digest
    return calibration_for_policies(digests, snake=policy_snake(subs[0].meta), sensing=FPFSpec())


DESIGNS_FILE = "head-raising.json"  # the shipped head-raising designs (snakenav/data)


def load_reflex_design(source: str | Path | None = None, trigger: str | None = None) -> ReflexDesign:
    """A head-raising design (:class:`snakenav.control.ReflexDesign`).

    ``source`` None: the shipped designs (``snakenav/data/head-raising.json``), the default one or
    ``trigger``'s; a ``snakenav tune-reflex`` run folder or its ``report.json``: its best finished
    trial (``trigger``: the best of that trigger), with the turn table measured beside it; a JSON
    file of one design (``{"reflex_design": {...}}``) or of designs in the shipped form.
    PolicyError names what is missing or wrong.
    """
    path = Path(__file__).resolve().parent.parent / "data" / DESIGNS_FILE if source is None else Path(source)
    if path.is_dir():
        path = path / "report.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise PolicyError(f"cannot read the head-raising design {str(path)!r}: {exc}") from None
    try:
        if "best" in data and "baseline" in data:  # a tune-reflex report
            rows = data["best_per_trigger"]
            if trigger is None:
                if not data.get("best"):
                    raise PolicyError(f"the search {str(path.parent)!r} has no finished trial yet")
                row = data["best"][0]
            elif trigger not in rows:
                raise PolicyError(f"the search {str(path.parent)!r} has no finished trial with the {trigger} trigger "
                                  f"(it has: {', '.join(sorted(rows)) or 'none'})")
            else:
                row = rows[trigger]
            table = None
            if row["params"].get("trigger") == "turn-deficit":
                table = json.loads((path.parent / "turn_table.json").read_text())
            return ReflexDesign.from_params(row["params"], turn_table=table,
                                            source=f"trial {row['number']} of the search in {path.parent.name}")
        if "reflex_design" in data:
            design = ReflexDesign.from_dict(data["reflex_design"])
            if trigger is not None and design.trigger != trigger:
                raise PolicyError(f"the design {str(path)!r} uses the {design.trigger} trigger, not {trigger}")
            return design
        designs = data["designs"]
        key = trigger or data["default"]
        if key not in designs:
            where = "the shipped head-raising designs" if source is None else f"the designs in {str(path)!r}"
            raise PolicyError(f"{where} have no {key} design (they have: {', '.join(sorted(designs))}); give "
                              f"--reflex-design a `snakenav tune-reflex` run folder for it")
        return ReflexDesign.from_dict(designs[key])
    except (KeyError, TypeError) as exc:
        raise PolicyError(f"{str(path)!r} is not a head-raising design file (missing {exc})") from None


def load_head_raising(policy: str = "anisotropic", calibration=None, seed: int = 0, warmup: int | None = None,
                      clip_distance: bool = False, design: ReflexDesign | None = None):
    """The head-raising controller (Figure 4c): ``policy`` (default the shipped anisotropic one)
    with the head-raising ``design`` (default: the shipped one, :func:`load_reflex_design`); an
    ``h1`` design without a threshold of its own fires below the H_r of ``calibration`` (default:
    the shipped one measured with the policy)."""
    design = load_reflex_design() if design is None else design
    sub = load_controller(policy, seed=seed, clip_distance=clip_distance)
    cal = _calibration_for([sub], calibration)
    warmup = SWITCH_WARMUP if warmup is None else warmup
    if design == replace(ReflexDesign(), source=design.source):  # the paper's rule: H1 < H_r, the default physics
        ctrl = HeadRaising(sub, threshold=cal.H_r, warmup=warmup, name=HEAD_RAISING)
    else:
        ctrl = HeadRaising(sub, None, warmup=warmup, name=HEAD_RAISING, trigger=design.make_trigger(cal.H_r, warmup),
                           head_raise_spec=design.spec)
    ctrl.lateral_sensing = design.lateral_sensing
    ctrl.design = design
    task = dict(sub.meta.get("task", {}))
    task.update(time_limit=60.0)  # the paper's asphalt test
    ctrl.meta = {**sub.meta, "task": task, "kind": "head-raising",
                 "head_raising": {**ctrl.describe(), "design": design.to_dict()}}
    return ctrl


def load_combined(anisotropic: str = "anisotropic", isotropic: str = "isotropic", calibration=None, seed: int = 0,
                  head_raising: bool = True, lift_amplification: bool = True, clip_distance: bool = False,
                  **switch_options):
    """The paper's combined controller (Figure 5c): the policy switch at H_s over the
    anisotropic policy with head raising (H1 < H_r) and the isotropic policy with lift
    amplification (H_i < H1 < H_s), thresholds from ``calibration`` (default: the shipped one).
    ``head_raising`` / ``lift_amplification`` False leave that reflex out (the ablations of
    Figure 5e)."""
    warmup = switch_options.get("warmup") or SWITCH_WARMUP
    subs = [load_controller(p, seed=seed, clip_distance=clip_distance) for p in (anisotropic, isotropic)]
    cal = _calibration_for(subs, calibration)
    wrapped = (HeadRaising(subs[0], threshold=cal.H_r, warmup=warmup) if head_raising else subs[0],
               LiftAmplification(subs[1], low=cal.H_i, high=cal.H_s, warmup=warmup) if lift_amplification
               else subs[1])
    sw = _make_switch(wrapped, cal, COMBINED, **switch_options)
    sw.meta["task"].update(time_limit=100.0)  # the paper's complex-terrain test
    sw.meta["kind"] = "combined"
    return sw


def resolve_policy_path(name_or_file: str) -> Path:
    """The policy behind a shipped policy name, a policy file or folder, or a training run
    folder (its ``best/policy.zip``, the best of its evaluations while training, else its
    ``policy.zip``); PolicyError names what is missing."""
    path = Path(name_or_file)
    if path.is_dir():
        if (path / CARD_NAME).is_file():
            return path
        if (path / BEST / FINAL_MODEL).is_file():  # a training run evaluated while it trained: its best policy
            return path / BEST / FINAL_MODEL
        if not (path / FINAL_MODEL).is_file():
            if (path / LEGACY_FINAL_MODEL).is_file() and is_sb3_zip(path / LEGACY_FINAL_MODEL):
                raise PolicyError(f"run folder {str(path)!r} holds a Stable-Baselines3 {LEGACY_FINAL_MODEL} (a pickle "
                                  f"of earlier snakenav versions): loading it can run code it carries; if you trust "
                                  f"its source, convert the run once with `snakenav policy import {path} --trust`")
            ckpts = sorted(path.glob(f"checkpoints/step-*/{checkpoint_files.POLICY}"))
            hint = (f"; its newest checkpoint is {ckpts[-1].parent.name} (export it with `snakenav policy export "
                    f"{ckpts[-1].parent} --out POLICY.zip`)") if ckpts else ""
            raise PolicyError(f"run folder {str(path)!r} has no {FINAL_MODEL} yet (training unfinished?){hint}")
        return path / FINAL_MODEL
    if not path.exists() and path.suffix != ".zip":
        shipped = shipped_policies()
        if name_or_file in shipped:
            return shipped_policy_path(name_or_file)
        raise PolicyError(f"no policy {name_or_file!r}: not a file, and not a shipped policy "
                          f"{list(shipped)} or baseline {list(BASELINES)}")
    return path


def policy_file(name_or_path: str):
    """The :class:`~snakenav.rl.policy_format.PolicyFile` behind a shipped name, a policy zip or
    folder, a training run folder or one of its checkpoint folders (its card and weights, checked)."""
    path = Path(name_or_path)
    if path.is_dir() and (path / checkpoint_files.STATE).is_file():
        return checkpoint_files.checkpoint_policy(path)
    return read_policy(resolve_policy_path(name_or_path))


def _pair(policy: str, kind: str):
    """(anisotropic, isotropic) of ``kind`` (the shipped pair) or ``kind:ANISO,ISO``; None otherwise."""
    if policy == kind:
        return ("anisotropic", "isotropic")
    if not policy.startswith(kind + ":"):
        return None
    parts = tuple(p.strip() for p in policy[len(kind) + 1:].split(","))
    if len(parts) != 2 or not all(parts):
        raise PolicyError(f"--policy {kind}:ANISO,ISO needs two policies separated by a comma, got {policy!r}")
    return parts


def switch_parts(policy: str):
    """(anisotropic, isotropic) of ``--policy switch`` (the shipped pair) or
    ``--policy switch:ANISO,ISO`` (any two policies: names, .zip files or training run folders);
    None for any other policy."""
    return _pair(policy, "switch")


def combined_parts(policy: str):
    """(anisotropic, isotropic) of ``--policy combined`` (the shipped pair) or
    ``--policy combined:ANISO,ISO`` (the combined controller over any two policies, e.g.
    ``combined:anisotropic-ppo,isotropic-ppo``); None for any other policy."""
    return _pair(policy, "combined")


def load_controller(name_or_file: str, device: str = "cpu", actions: str | None = None, seed: int = 0,
                    clip_distance: bool = False, dwell: int | None = None):
    """A controller from a shipped name, a policy file, a run folder, a baseline name or
    ``"switch"`` (the paper's policy switch over the shipped anisotropic and isotropic policies).

    ``actions``: ``"mean"`` or ``"sampled"`` for a PPO policy; None (default) uses the mode the
    policy records for itself (:func:`default_actions`); ``seed`` seeds sampled actions;
    ``clip_distance``: a PPO policy observes targets farther than any at the start of its
    training episodes at that distance, in their own direction (:meth:`PPOController.observe`);
    ``dwell``: the switch's dwell (:class:`snakenav.control.PolicySwitch`; switch and combined only)."""
    check_actions(actions)
    pair = switch_parts(name_or_file) or combined_parts(name_or_file)
    if dwell is not None and pair is None:
        raise PolicyError(f"a dwell applies to the policy switch ('{SWITCH}', '{COMBINED}') only, not to "
                          f"{name_or_file!r}")
    if name_or_file in BASELINES:
        return SteerController()
    if pair is not None:
        if actions is not None:
            raise PolicyError("the switch runs each sub-policy with its own default action mode; "
                              f"give no --actions (or 'auto') with --policy {name_or_file}")
        load = load_switch if switch_parts(name_or_file) is not None else load_combined
        return load(*pair, seed=seed, clip_distance=clip_distance, **({} if dwell is None else {"dwell": dwell}))
    inner = head_raising_inner(name_or_file)
    if inner is not None:
        if actions is not None:
            raise PolicyError("head-raising runs its policy with the policy's own action mode; "
                              f"give no --actions (or 'auto') with --policy {name_or_file}")
        return load_head_raising(inner, seed=seed, clip_distance=clip_distance)
    path = resolve_policy_path(name_or_file)
    model, meta = load_trained(path, device=device)
    mode = actions or default_actions(meta)
    return PPOController(model, str(name_or_file), meta, path=path, deterministic=mode == "mean", seed=seed,
                         clip_distance=clip_distance)


__all__ = ["PolicyError", "Controller", "SteerController", "PPOController", "load_controller", "load_trained",
           "load_switch", "load_head_raising", "load_reflex_design", "DESIGNS_FILE", "head_raising_inner", "resolve_policy_path", "load_combined", "HEAD_RAISING", "COMBINED", "ADAPTED", "policy_task", "policy_snake", "SWITCH",
           "ACTION_MODES", "check_actions", "check_clip_distance", "default_actions",
           "shipped_policies", "shipped_policy_path", "policy_meta", "policy_file", "switch_parts", "combined_parts",
           "weights_digest"]
