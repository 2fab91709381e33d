"""Controllers: per control period, the observations and sensing outputs of B snakes -> actions.

One batched interface serves every way of driving the snakes (a learned policy, the ``steer``
baseline, the policy switch of the paper's Figure 3, and the adaptations of its Figures 4-5
wrapped around them).  Once per gait period the caller (``snakenav reach``, the Figure 3
experiments) hands the controller a :class:`Sensed` record of the whole batch and receives a
:class:`Decision`:

* ``actions`` (B, 2) in [-1, 1]: lift A = (a0 + 1) / 2 and Phi' = (a1 + 1) / 2, the paper's
  action {A, Phi'};
* ``regime`` (B,): the phase remap each snake's Phi' goes through (indices into
  :data:`snakenav.rl.task.REGIMES`; None: the task's own), so that each sub-policy of a switch
  keeps the remap it was trained with;
* ``active`` (B,): which of the controller's ``labels`` acted (recorded per period by
  ``snakenav reach`` and drawn by the Figure 3b command);
* ``head_raise`` (B,) in [0, 1] and ``lift_gain`` (B,) >= 1: the two engine inputs of the
  paper's policy adaptations (Figures 4-5; None: off, 0 and 1), set by :class:`HeadRaising` and
  :class:`LiftAmplification` around a sub-policy.

A controller may hold state per snake (the switch remembers its active policy for the
hysteresis).  The batch changes between periods only through :meth:`Controller.start` (B new
episodes), :meth:`Controller.restart` (episodes restarted in some slots) and
:meth:`Controller.keep` (finished snakes leave the batch, the others keep their order).

Controllers compose: :class:`PolicySwitch` holds two controllers and asks both for their
decision every period (a policy's forward pass costs microseconds next to the physics), then
takes each snake's from the active one, so wrapping a sub-policy in an adaptation (head raising,
lift amplification) needs no change to the switch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numba
import numpy as np

from .config import HeadRaiseSpec
from .sensing import gaussian

__all__ = ["Sensed", "Decision", "Controller", "ActController", "PolicySwitch", "HeadRaising", "ReflexTrigger",
           "H1Trigger", "HeadContactTrigger", "TurnDeficitTrigger", "make_trigger", "TRIGGERS", "ReflexDesign",
           "LiftAmplification", "lift_amplification", "head_raise_rule", "as_controller", "action_normals", "SWITCH_WARMUP", "SWITCH_INITIAL",
           "SWITCH_HYSTERESIS", "SWITCH_DWELL", "PAPER_ZETA"]

# The switch's defaults (docs/sensing.md, "The policy switch", gives the measurements behind them)
SWITCH_WARMUP = 8  # periods run with the initial policy after a reset, while the filter settles
SWITCH_INITIAL = "anisotropic"  # the policy every snake starts with (the paper's snake starts with it)
SWITCH_HYSTERESIS = 0.0  # N: the paper's rule, one threshold
SWITCH_DWELL = 0  # periods a newly chosen policy acts before the next switch: 0, the paper's rule


@dataclass(frozen=True)
class Sensed:
    """What a controller is given each period, for B snakes (batch axis first for obs).

    obs: (B, 6) float32 observation (:data:`snakenav.rl.task.OBS_LAYOUT`);
    H: (2, B) cycle-averaged sensing outputs H1 (lateral), H2 (vertical) of the last period [N]
    (0 before the first period of an episode); time: (B,) time since the episode's start [s];
    step: (B,) periods done in the episode; keys: (B,) int64 per-episode keys (they seed
    sampled actions, so that a snake's actions do not depend on the rest of the batch);
    support: (B,) the anterior segment's ground support of the last period
    (:mod:`snakenav.rl.misses`; 1 with the head down on flat ground, 0 in the air; NaN before the
    first period and where it is not measured); heading: (B,) the body's heading now [rad]
    (None where the caller does not give them: the triggers that read them refuse to act).
    """

    obs: np.ndarray
    H: np.ndarray
    time: np.ndarray
    step: np.ndarray
    keys: np.ndarray
    support: np.ndarray | None = None
    heading: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.obs.shape[0])


@dataclass(frozen=True)
class Decision:
    """A controller's output for B snakes: actions (B, 2) in [-1, 1]; regime (B,) int64 indices
    into :data:`snakenav.rl.task.REGIMES` or None (the task's remap); active (B,) int64 index
    into the controller's ``labels``; head_raise (B,) in [0, 1] (``Control.head_raise``; None:
    0) and lift_gain (B,) >= 1 (``Control.lift_gain``, the paper's zeta; None: 1)."""

    actions: np.ndarray
    regime: np.ndarray | None
    active: np.ndarray
    head_raise: np.ndarray | None = None
    lift_gain: np.ndarray | None = None

    def head_raise_or_default(self) -> np.ndarray:
        n = np.asarray(self.actions).shape[0]
        return np.zeros(n) if self.head_raise is None else np.asarray(self.head_raise, dtype=np.float64)

    def lift_gain_or_default(self) -> np.ndarray:
        n = np.asarray(self.actions).shape[0]
        return np.ones(n) if self.lift_gain is None else np.asarray(self.lift_gain, dtype=np.float64)


class Controller:
    """Base class of batched controllers (see the module docstring for the protocol).

    Subclasses implement :meth:`decide`; stateless ones need nothing else.  ``labels`` names
    the sub-controllers that ``Decision.active`` indexes; ``meta`` describes the task and snake
    the controller was made for (``task``, ``snake``, ``sensing`` dicts, as stored with a
    trained policy).
    """

    labels: tuple[str, ...] = ("policy",)
    meta: dict[str, Any]  # set by subclasses that know their task and snake
    name: str  # set by subclasses; reach names a controller without one by its class

    def start(self, n: int) -> None:
        """B = ``n`` new episodes in every slot."""

    def restart(self, idx) -> None:
        """New episodes in the slots ``idx`` (the others go on)."""

    def keep(self, idx) -> None:
        """Only the slots ``idx`` go on, in that order."""

    def decide(self, sensed: Sensed) -> Decision:  # pragma: no cover - interface
        raise NotImplementedError


class ActController(Controller):
    """Adapter of any object with ``act(obs) -> actions`` (and optionally ``meta``, ``name``)."""

    def __init__(self, inner, regime: int | None = None):
        self.inner = inner
        self.regime = regime
        self.meta = dict(getattr(inner, "meta", None) or {})
        self.name = str(getattr(inner, "name", None) or f"{type(inner).__module__}.{type(inner).__qualname__}")

    def decide(self, sensed: Sensed) -> Decision:
        a = np.asarray(self.inner.act(sensed.obs), dtype=np.float64).reshape(sensed.n, 2)
        regime = None if self.regime is None else np.full(sensed.n, self.regime, dtype=np.int64)
        return Decision(np.clip(a, -1.0, 1.0), regime, np.zeros(sensed.n, dtype=np.int64))


def as_controller(obj) -> Controller:
    """``obj`` itself if it is a controller (a :class:`Controller`, or any object with ``decide``,
    ``start``, ``restart`` and ``keep``), else an :class:`ActController` around its ``act``."""
    if isinstance(obj, Controller) or all(callable(getattr(obj, m, None)) for m in ("decide", "start", "restart",
                                                                                     "keep")):
        return obj
    if not callable(getattr(obj, "act", None)):
        raise TypeError(f"a controller needs decide(sensed) or act(obs), got {type(obj).__name__}")
    return ActController(obj)


@numba.njit(cache=True)
def _normals(seed, keys, steps, out):
    width = out.shape[1]
    for b in range(keys.shape[0]):
        for j in range(width):
            out[b, j] = gaussian(seed, keys[b], steps[b] * width + j)


def action_normals(seed: int, keys, steps, width: int = 2) -> np.ndarray:
    """(B, width) standard normals, a pure function of (seed, key_b, step_b): the noise of
    sampled actions (counter-based, :func:`snakenav.sensing.gaussian`)."""
    keys = np.ascontiguousarray(keys, dtype=np.int64)
    steps = np.ascontiguousarray(np.broadcast_to(steps, keys.shape), dtype=np.int64)
    out = np.empty((keys.shape[0], int(width)))
    _normals(np.int64(seed), keys, steps, out)
    return out


class PolicySwitch(Controller):
    """The paper's policy switch (Figure 3): H1 < H_s -> the isotropic policy, else the anisotropic one.

    anisotropic, isotropic: controllers (each keeps its own remap regime and action mode);
    threshold: H_s [N]; hysteresis: delta >= 0 [N]: the switch goes to the isotropic policy when
    H1 < H_s - delta and back to the anisotropic one when H1 >= H_s + delta, and keeps its
    choice in between (delta = 0: exactly the paper's rule, a flip at H_s); warmup: periods
    after a reset during which the ``initial`` policy acts whatever H1 says (H1 is 0 before the
    first period and the filter needs a few periods to settle); initial: ``"anisotropic"``
    (the paper's snake starts with it) or ``"isotropic"``; dwell: periods a policy acts after the
    switch chose it before H1 may switch again (0: the paper's rule, H1 decides every period;
    ours, against the chatter at strip edges, docs/learning.md).
    """

    labels = ("anisotropic", "isotropic")

    def __init__(self, anisotropic, isotropic, threshold: float, hysteresis: float = SWITCH_HYSTERESIS,
                 warmup: int = SWITCH_WARMUP, initial: str = SWITCH_INITIAL, name: str = "switch",
                 dwell: int = SWITCH_DWELL):
        if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold > 0):
            raise ValueError(f"threshold H_s must be a finite number > 0 N, got {threshold!r}")
        if not (isinstance(hysteresis, (int, float)) and math.isfinite(hysteresis) and 0 <= hysteresis < threshold):
            raise ValueError(f"hysteresis must be a number in [0, H_s = {threshold:g}) N, got {hysteresis!r}")
        if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)) or warmup < 1:
            raise ValueError(f"warmup must be an integer >= 1 period (H1 is 0 before the first), got {warmup!r}")
        if initial not in self.labels:
            raise ValueError(f"initial must be one of {list(self.labels)}, got {initial!r}")
        if isinstance(dwell, bool) or not isinstance(dwell, (int, np.integer)) or dwell < 0:
            raise ValueError(f"dwell must be an integer >= 0 periods, got {dwell!r}")
        self.dwell = int(dwell)
        self.subs = (as_controller(anisotropic), as_controller(isotropic))
        self.threshold = float(threshold)
        self.hysteresis = float(hysteresis)
        self.warmup = int(warmup)
        self.initial = self.labels.index(initial)
        self.name = name
        self.meta = dict(getattr(self.subs[0], "meta", {}))
        self.active = np.zeros(0, dtype=np.int64)
        self.held = np.zeros(0, dtype=np.int64)  # periods the active policy has acted since chosen (at most dwell)

    @property
    def head_raise_spec(self) -> HeadRaiseSpec | None:
        """The raising physics of a sub-controller designed with one (head raising), else None."""
        specs = [getattr(sub, "head_raise_spec", None) for sub in self.subs]
        return next((x for x in specs if x is not None), None)

    def describe(self) -> dict[str, Any]:
        return {"kind": "policy-switch", "threshold_N": self.threshold, "hysteresis_N": self.hysteresis,
                "warmup_periods": self.warmup, "dwell_periods": self.dwell, "initial": self.labels[self.initial],
                "sub_policies": [s.name for s in self.subs],
                "adaptations": [s.describe() if callable(getattr(s, "describe", None)) else None for s in self.subs]}

    def start(self, n: int) -> None:
        self.active = np.full(int(n), self.initial, dtype=np.int64)
        self.held = np.full(int(n), self.dwell, dtype=np.int64)
        for s in self.subs:
            s.start(n)

    def restart(self, idx) -> None:
        idx = np.asarray(idx, dtype=np.int64)
        self.active[idx] = self.initial
        self.held[idx] = self.dwell
        for s in self.subs:
            s.restart(idx)

    def keep(self, idx) -> None:
        idx = np.asarray(idx, dtype=np.int64)
        self.active = np.ascontiguousarray(self.active[idx])
        self.held = np.ascontiguousarray(self.held[idx])
        for s in self.subs:
            s.keep(idx)

    def choose(self, H1, step) -> np.ndarray:
        """Update and return the active policy per snake from H1 (B,) [N] and the period count (B,)."""
        H1 = np.asarray(H1, dtype=np.float64)
        if self.active.shape != H1.shape:
            self.start(H1.shape[0])
        act = self.active.copy()
        act[H1 < self.threshold - self.hysteresis] = 1
        act[H1 >= self.threshold + self.hysteresis] = 0
        warm = np.asarray(step) < self.warmup
        act[warm] = self.initial
        # a policy the switch chose acts for at least `dwell` periods (the warm-up's is not a choice:
        # held starts at dwell, free to switch)
        hold = ~warm & (self.held < self.dwell)
        act[hold] = self.active[hold]
        self.held = np.where(act != self.active, 1, np.minimum(self.held + 1, self.dwell))
        self.held[warm] = self.dwell
        self.active = act
        return act

    def decide(self, sensed: Sensed) -> Decision:
        act = self.choose(sensed.H[0], sensed.step)
        subs = [s.decide(sensed) for s in self.subs]
        actions = np.where((act == 0)[:, None], subs[0].actions, subs[1].actions)
        regimes = []
        for d in subs:
            if d.regime is None:
                raise ValueError("each sub-policy of a switch must name its remap regime")
            regimes.append(d.regime)
        regime = np.where(act == 0, regimes[0], regimes[1]).astype(np.int64)
        head_raise = lift_gain = None  # each snake gets the adaptation of its active sub-policy
        if any(d.head_raise is not None for d in subs):
            head_raise = np.where(act == 0, subs[0].head_raise_or_default(), subs[1].head_raise_or_default())
        if any(d.lift_gain is not None for d in subs):
            lift_gain = np.where(act == 0, subs[0].lift_gain_or_default(), subs[1].lift_gain_or_default())
        return Decision(actions, regime, act, head_raise, lift_gain)


class _Adaptation(Controller):
    """A sub-controller with a sensing-driven engine input added (the paper's policy
    adaptations): the inner controller's actions, remap and labels unchanged."""

    def __init__(self, inner, warmup: int, name: str):
        if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)) or warmup < 0:
            raise ValueError(f"warmup must be an integer >= 0 periods, got {warmup!r}")
        self.inner = as_controller(inner)
        self.warmup = int(warmup)
        self.name = name
        self.labels = tuple(getattr(self.inner, "labels", ("policy",)))
        self.meta = dict(getattr(self.inner, "meta", {}) or {})
        for attr in ("path", "actions", "regime"):
            if hasattr(self.inner, attr):
                setattr(self, attr, getattr(self.inner, attr))

    def start(self, n: int) -> None:
        self.inner.start(n)

    def restart(self, idx) -> None:
        self.inner.restart(idx)

    def keep(self, idx) -> None:
        self.inner.keep(idx)

    def _on(self, sensed: Sensed) -> np.ndarray:
        """Periods in which the adaptation may act: after the warm-up (H1 is 0 before the first
        period and settles over the first few)."""
        return np.asarray(sensed.step) >= self.warmup


TRIGGERS = ("h1", "head-contact", "turn-deficit")


class ReflexTrigger:
    """When a reflex acts, per snake and period: a condition on a signal with hysteresis and a
    minimum on-time (the state machine of ``snakenav tune-reflex``'s triggers, docs/adaptations.md).

    Subclasses give :meth:`signal` (B,) from the :class:`Sensed` record and the sub-controller's
    decision of the period before, and the sense of the condition: a trigger turns on where the
    signal crosses ``threshold`` (below it with ``below``, above it otherwise) and off once it is
    back past ``threshold`` +- ``hysteresis`` (on the far side), but not before it has been on
    for ``min_on`` periods; a NaN signal (not measured) counts as off.  ``pulse``: it turns off
    after ``min_on`` periods whatever the signal says (a signal the reflex itself drives cannot
    say when to stop).  Nothing acts during the ``warmup`` periods after a reset.
    """

    kind = "trigger"
    below = True
    pulse = False

    def __init__(self, threshold: float, hysteresis: float = 0.0, min_on: int = 1, warmup: int = SWITCH_WARMUP):
        for name, v in (("threshold", threshold), ("hysteresis", hysteresis)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ValueError(f"{self.kind} trigger: {name} must be a finite number, got {v!r}")
        if hysteresis < 0:
            raise ValueError(f"{self.kind} trigger: hysteresis must be >= 0, got {hysteresis!r}")
        for name, v, lo in (("min_on", min_on, 1), ("warmup", warmup, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{self.kind} trigger: {name} must be an integer >= {lo} periods, got {v!r}")
        self.threshold, self.hysteresis = float(threshold), float(hysteresis)
        self.min_on, self.warmup = int(min_on), int(warmup)
        self.on = np.zeros(0, bool)
        self.held = np.zeros(0, np.int64)  # periods on since it turned on

    def describe(self) -> dict[str, Any]:
        return {"trigger": self.kind, "threshold": self.threshold, "hysteresis": self.hysteresis,
                "min_on_periods": self.min_on, "warmup_periods": self.warmup}

    # per-snake state, kept in the batch's order like a controller's
    def start(self, n: int) -> None:
        self.on = np.zeros(int(n), bool)
        self.held = np.zeros(int(n), np.int64)

    def restart(self, idx) -> None:
        idx = np.asarray(idx, dtype=np.int64)
        self.on[idx] = False
        self.held[idx] = 0

    def keep(self, idx) -> None:
        idx = np.asarray(idx, dtype=np.int64)
        self.on = np.ascontiguousarray(self.on[idx])
        self.held = np.ascontiguousarray(self.held[idx])

    def signal(self, sensed: Sensed, decision: Decision) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, sensed: Sensed, decision: Decision) -> np.ndarray:
        """h (B,) in {0, 1} for this period (and the trigger's state advanced)."""
        if self.on.shape[0] != sensed.n:
            self.start(sensed.n)
        x = np.asarray(self.signal(sensed, decision), dtype=np.float64)
        known = np.isfinite(x)
        sign = 1.0 if self.below else -1.0  # compare in the sense "signal below threshold" for both
        y = np.where(known, sign * x, np.inf)
        t = sign * self.threshold
        turn_on = y < t
        stay_on = y < t + self.hysteresis
        may_stop = self.held >= self.min_on
        if self.pulse:
            on = np.where(self.on, ~may_stop, turn_on)
        else:
            on = np.where(self.on, stay_on | ~may_stop, turn_on)
        on &= np.asarray(sensed.step) >= self.warmup
        self.held = np.where(on, np.where(self.on, self.held + 1, 1), 0)
        self.on = on
        return on.astype(np.float64)


class H1Trigger(ReflexTrigger):
    """The paper's trigger: H1 of the period before below H_r = ``threshold`` [N] ("a transient
    loss of effective ground contact"), with hysteresis and a minimum on-time (ours)."""

    kind = "h1"

    def signal(self, sensed: Sensed, decision: Decision) -> np.ndarray:
        return np.asarray(sensed.H[0], dtype=np.float64)


class HeadContactTrigger(ReflexTrigger):
    """The head's contact lost: the anterior segment's ground support of the period before
    (``Sensed.support``, its weight's share carried by the ground) below ``threshold``, at a
    bump's crest or over a crack.  A raised head carries less of its weight by design, so the
    support cannot say when to lower it: the reflex is a pulse of ``min_on`` periods (then the
    support is read again)."""

    kind = "head-contact"
    pulse = True

    def signal(self, sensed: Sensed, decision: Decision) -> np.ndarray:
        if sensed.support is None:
            raise ValueError("the head-contact trigger needs the anterior support (Sensed.support), "
                             "which this caller does not give")
        return np.asarray(sensed.support, dtype=np.float64)


class TurnDeficitTrigger(ReflexTrigger):
    """A turning deficit: the heading rate the sub-policy commanded in the period before (its
    action's rate on the plane, ``turn_table``) less the one measured (``Sensed.heading``), in
    the commanded sense [rad per period], above ``threshold``; periods commanding less than
    ``min_command`` rad per period in either sense count as 0.

    turn_table: (a0 grid (P,), a1 grid (Q,), rates (P, Q)) [rad per period, + left]: the heading
    change per period of fixed actions on the plane (:func:`snakenav.experiments.reflex_tune.turn_table`
    measures it), read by bilinear interpolation.
    """

    kind = "turn-deficit"
    below = False

    def __init__(self, threshold: float, turn_table, hysteresis: float = 0.0, min_on: int = 1,
                 warmup: int = SWITCH_WARMUP, min_command: float = 0.05):
        super().__init__(threshold, hysteresis, min_on, warmup)
        a0, a1, rates = (np.asarray(v, dtype=np.float64) for v in turn_table)
        if a0.ndim != 1 or a1.ndim != 1 or rates.shape != (a0.size, a1.size) or a0.size < 2 or a1.size < 2:
            raise ValueError(f"turn_table must be (a0 (P,), a1 (Q,), rates (P, Q)) with P, Q >= 2, got shapes "
                             f"{a0.shape}, {a1.shape}, {rates.shape}")
        if np.any(np.diff(a0) <= 0) or np.any(np.diff(a1) <= 0) or not np.all(np.isfinite(rates)):
            raise ValueError("turn_table: the action grids must increase and the rates be finite")
        self.table = (a0, a1, rates)
        self.min_command = float(min_command)
        self.last_heading = np.zeros(0)
        self.last_command = np.zeros(0)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "min_command_rad_per_period": self.min_command}

    def start(self, n: int) -> None:
        super().start(n)
        self.last_heading = np.full(int(n), np.nan)
        self.last_command = np.zeros(int(n))

    def restart(self, idx) -> None:
        super().restart(idx)
        idx = np.asarray(idx, dtype=np.int64)
        self.last_heading[idx] = np.nan
        self.last_command[idx] = 0.0

    def keep(self, idx) -> None:
        super().keep(idx)
        idx = np.asarray(idx, dtype=np.int64)
        self.last_heading = np.ascontiguousarray(self.last_heading[idx])
        self.last_command = np.ascontiguousarray(self.last_command[idx])

    def command(self, actions) -> np.ndarray:
        """The plane's heading rate (B,) of ``actions`` (B, 2) [rad per period]."""
        a0, a1, rates = self.table
        a = np.asarray(actions, dtype=np.float64).reshape(-1, 2)
        x = np.clip(a[:, 0], a0[0], a0[-1])
        y = np.clip(a[:, 1], a1[0], a1[-1])
        i = np.clip(np.searchsorted(a0, x) - 1, 0, a0.size - 2)
        j = np.clip(np.searchsorted(a1, y) - 1, 0, a1.size - 2)
        u = (x - a0[i]) / (a0[i + 1] - a0[i])
        v = (y - a1[j]) / (a1[j + 1] - a1[j])
        return ((1 - u) * (1 - v) * rates[i, j] + u * (1 - v) * rates[i + 1, j] + (1 - u) * v * rates[i, j + 1]
                + u * v * rates[i + 1, j + 1])

    def signal(self, sensed: Sensed, decision: Decision) -> np.ndarray:
        if sensed.heading is None:
            raise ValueError("the turn-deficit trigger needs the heading (Sensed.heading), which this caller does "
                             "not give")
        if self.last_heading.shape[0] != sensed.n:
            self.start(sensed.n)
        heading = np.asarray(sensed.heading, dtype=np.float64)
        measured = np.angle(np.exp(1j * (heading - self.last_heading)))  # NaN in a snake's first period
        cmd = self.last_command
        deficit = np.where(np.abs(cmd) >= self.min_command, np.sign(cmd) * (cmd - measured), 0.0)
        self.last_heading = heading.copy()
        self.last_command = self.command(decision.actions)
        return deficit


def make_trigger(kind: str, threshold: float, hysteresis: float = 0.0, min_on: int = 1,
                 warmup: int = SWITCH_WARMUP, turn_table=None) -> ReflexTrigger:
    """The trigger ``kind`` (one of :data:`TRIGGERS`); ``turn_table`` for ``turn-deficit``."""
    if kind == "h1":
        return H1Trigger(threshold, hysteresis, min_on, warmup)
    if kind == "head-contact":
        return HeadContactTrigger(threshold, hysteresis, min_on, warmup)
    if kind == "turn-deficit":
        if turn_table is None:
            raise ValueError("the turn-deficit trigger needs a turn_table (snakenav.experiments.reflex_tune.turn_table)")
        return TurnDeficitTrigger(threshold, turn_table, hysteresis, min_on, warmup)
    raise ValueError(f"unknown trigger {kind!r}; choose one of {', '.join(TRIGGERS)}")


# the design search's parameter names (snakenav tune-reflex) -> the trigger's threshold and hysteresis
TRIGGER_PARAMS = {"h1": ("h1_threshold", "h1_hysteresis"), "head-contact": ("contact_threshold", None),
                  "turn-deficit": ("deficit_threshold", "deficit_hysteresis")}
SPEC_PARAMS = ("segment", "gain", "couple_shape", "max_pitch", "lateral_min", "lateral_end", "vertical_min",
               "vertical_end", "recovery")


@dataclass(frozen=True)
class ReflexDesign:
    """One head-raising design: its physics (:class:`snakenav.config.HeadRaiseSpec`) and its
    trigger (:data:`TRIGGERS`) with threshold (None with ``h1``: the policy's calibrated H_r),
    hysteresis and minimum on-time; ``lateral_sensing``: the H1 the snakes sense ('total' or
    'friction'); ``turn_table``: the plane's heading rates of the policy's actions (``turn-deficit``
    only; see :class:`TurnDeficitTrigger`); ``source``: where it comes from (a search's trial)."""

    spec: HeadRaiseSpec = HeadRaiseSpec()
    trigger: str = "h1"
    threshold: float | None = None
    hysteresis: float = 0.0
    min_on: int = 1
    lateral_sensing: str = "total"
    turn_table: dict[str, Any] | None = None
    source: str = "the HeadRaiseSpec defaults and the paper's H1 < H_r"

    def __post_init__(self) -> None:
        if self.trigger not in TRIGGERS:
            raise ValueError(f"unknown trigger {self.trigger!r}; choose one of {', '.join(TRIGGERS)}")
        if self.threshold is None and self.trigger != "h1":
            raise ValueError(f"the {self.trigger} trigger needs a threshold")
        if self.trigger == "turn-deficit" and self.turn_table is None:
            raise ValueError("the turn-deficit trigger needs the turn table its search measured (turn_table.json)")
        if self.lateral_sensing not in ("total", "friction"):
            raise ValueError(f"lateral_sensing must be 'total' or 'friction', got {self.lateral_sensing!r}")
        self.make_trigger(1.0)  # checks threshold, hysteresis, min_on

    def make_trigger(self, H_r: float, warmup: int = SWITCH_WARMUP) -> ReflexTrigger:
        """A fresh trigger of this design (``H_r``: the threshold of an ``h1`` design without its own)."""
        table = None if self.turn_table is None else (self.turn_table["a0"], self.turn_table["a1"],
                                                      self.turn_table["rates"])
        threshold = H_r if self.threshold is None else self.threshold
        return make_trigger(self.trigger, threshold, self.hysteresis, self.min_on, warmup, turn_table=table)

    @classmethod
    def from_params(cls, params: dict[str, Any], turn_table=None, source: str = "") -> "ReflexDesign":
        """The design of a ``snakenav tune-reflex`` trial's parameters."""
        trig = params.get("trigger", "h1")
        if trig not in TRIGGER_PARAMS:
            raise ValueError(f"unknown trigger {trig!r}; choose one of {', '.join(TRIGGERS)}")
        th, hy = TRIGGER_PARAMS[trig]
        return cls(spec=HeadRaiseSpec(**{k: params[k] for k in SPEC_PARAMS if k in params}), trigger=trig,
                   threshold=params.get(th), hysteresis=float(params.get(hy, 0.0)) if hy else 0.0,
                   min_on=int(params.get("min_on", 1)), lateral_sensing=params.get("lateral_sensing", "total"),
                   turn_table=turn_table if trig == "turn-deficit" else None, source=source)

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec.to_dict(), "trigger": self.trigger, "threshold": self.threshold,
                "hysteresis": self.hysteresis, "min_on": self.min_on, "lateral_sensing": self.lateral_sensing,
                "turn_table": self.turn_table, "source": self.source}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ReflexDesign":
        known = {"spec", "trigger", "threshold", "hysteresis", "min_on", "lateral_sensing", "turn_table", "source"}
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"a head-raising design has no field {extra[0]!r} (its fields: {', '.join(sorted(known))})")
        d = dict(d)
        d["spec"] = HeadRaiseSpec.from_dict(d.get("spec") or {})
        return cls(**d)


class HeadRaising(_Adaptation):
    """The paper's head raising (Figure 4c): the inner (anisotropic) policy, plus the head-raising
    input h = 1 (``Control.head_raise``, :class:`snakenav.config.HeadRaiseSpec`) in every period
    whose H1 from the period before is below ``threshold`` H_r, h = 0 otherwise.

    warmup: periods after a reset without head raising (H1 starts at 0: without it every
    snake would raise its head at the start).  ``trigger``: a :class:`ReflexTrigger` instead of
    the paper's rule (then ``threshold`` is ignored and may be None).
    """

    def __init__(self, inner, threshold: float | None, warmup: int = SWITCH_WARMUP, name: str = "head-raising",
                 trigger: ReflexTrigger | None = None, head_raise_spec: HeadRaiseSpec | None = None):
        if trigger is None and not (isinstance(threshold, (int, float)) and math.isfinite(threshold)
                                    and threshold > 0):
            raise ValueError(f"threshold H_r must be a finite number > 0 N, got {threshold!r}")
        if trigger is not None and not isinstance(trigger, ReflexTrigger):
            raise TypeError(f"trigger must be a snakenav.control.ReflexTrigger, got {type(trigger).__name__}")
        super().__init__(inner, warmup, name)
        self.threshold = None if trigger is not None else float(threshold)
        self.trigger = trigger
        # the raising physics this controller was designed with: the engine's profiles (run_targets
        # builds the snakes with it; None: the HeadRaiseSpec defaults)
        self.head_raise_spec = head_raise_spec

    def describe(self) -> dict[str, Any]:
        d = {"kind": "head-raising", "warmup_periods": self.warmup, "inner": self.inner.name}
        if self.trigger is None:
            d["threshold_H_r_N"] = self.threshold
        else:
            d["trigger"] = self.trigger.describe()
        if self.head_raise_spec is not None:
            d["head_raise"] = self.head_raise_spec.to_dict()
        return d

    def start(self, n: int) -> None:
        super().start(n)
        if self.trigger is not None:
            self.trigger.start(n)

    def restart(self, idx) -> None:
        super().restart(idx)
        if self.trigger is not None:
            self.trigger.restart(idx)

    def keep(self, idx) -> None:
        super().keep(idx)
        if self.trigger is not None:
            self.trigger.keep(idx)

    def decide(self, sensed: Sensed) -> Decision:
        d = self.inner.decide(sensed)
        if self.trigger is None:
            h = head_raise_rule(sensed.H[0], sensed.step, self.threshold, self.warmup)
        else:
            h = self.trigger.update(sensed, d) * self._on(sensed)
        return Decision(d.actions, d.regime, d.active, h, d.lift_gain)


def head_raise_rule(H1, step, threshold: float, warmup: int = SWITCH_WARMUP) -> np.ndarray:
    """The head-raising input h per snake (B,): 1.0 where the snake has run ``warmup`` periods
    or more since its reset (``step``) and its H1 from the period before is below
    ``threshold`` H_r, else 0.0.  :class:`HeadRaising` applies it around a controller, and
    ``snakenav train --head-raising`` inside the training env (the same rule in both)."""
    H1 = np.asarray(H1, dtype=np.float64)
    return ((np.asarray(step) >= warmup) & (H1 < threshold)).astype(np.float64)


# The paper's amplification factor (Figure 5c): zeta = 1 + scale / (sigma sqrt(2 pi)) exp(-2 (H1 - centre)^2 / sigma^2)
# over the window H_i < H1 < H_s; its window (0.225, 0.375) N is the one its numbers imply (H_s = 0.375 N, centre
# 0.3 N its midpoint, sigma = 0.15 N its width: "sigma restricts the span of amplification in between H_i and H_s")
PAPER_ZETA = {"scale": 3.0, "sigma": 0.15, "centre": 0.3, "window": (0.225, 0.375)}


def lift_amplification(H1, low: float, high: float, zeta=PAPER_ZETA) -> np.ndarray:
    """The lift gain zeta per snake from H1 (B,) [N] for the window ``low`` = H_i < H1 < ``high``
    = H_s: the paper's formula with the calibrated window mapped affinely onto the paper's
    (u = 0.225 + 0.15 (H1 - H_i) / (H_s - H_i); with the paper's thresholds u = H1, the formula
    itself), 1 outside the window.  Inside it zeta runs from 5.84 at the edges to 8.98 at the
    centre, as in the paper."""
    if not (math.isfinite(low) and math.isfinite(high) and 0 < low < high):
        raise ValueError(f"the lift window needs 0 < H_i < H_s, got H_i = {low!r}, H_s = {high!r} N")
    H1 = np.asarray(H1, dtype=np.float64)
    w0, w1 = zeta["window"]
    u = w0 + (w1 - w0) * (H1 - low) / (high - low)
    sigma = zeta["sigma"]
    z = 1.0 + zeta["scale"] / (sigma * math.sqrt(2.0 * math.pi)) * np.exp(-2.0 * (u - zeta["centre"]) ** 2 / sigma**2)
    return np.where((H1 > low) & (H1 < high), z, 1.0)


class LiftAmplification(_Adaptation):
    """The paper's lift amplification (Figure 5c): the inner (isotropic) policy, with its lift
    multiplied by zeta(H1) (:func:`lift_amplification`, ``Control.lift_gain``,
    :class:`snakenav.config.LiftAmplificationSpec`) while H_i = ``low`` < H1 < ``high`` = H_s;
    Phi is the policy's.  warmup: periods after a reset without amplification."""

    def __init__(self, inner, low: float, high: float, warmup: int = SWITCH_WARMUP, zeta=PAPER_ZETA,
                 name: str = "lift-amplification"):
        lift_amplification(np.zeros(1), low, high, zeta)  # checks the window
        super().__init__(inner, warmup, name)
        self.low, self.high, self.zeta = float(low), float(high), dict(zeta)

    def describe(self) -> dict[str, Any]:
        return {"kind": "lift-amplification", "window_N": [self.low, self.high], "warmup_periods": self.warmup,
                "zeta": {k: list(v) if isinstance(v, tuple) else v for k, v in self.zeta.items()},
                "inner": self.inner.name}

    def decide(self, sensed: Sensed) -> Decision:
        d = self.inner.decide(sensed)
        gain = lift_amplification(sensed.H[0], self.low, self.high, self.zeta)
        gain = np.where(self._on(sensed), gain, 1.0)
        return Decision(d.actions, d.regime, d.active, d.head_raise, gain)


def check_same(controllers: Sequence[Controller], keys: Sequence[str] = ("snake",)) -> None:
    """Refuse sub-controllers made for different snakes (their ``meta``)."""
    for k in keys:
        vals = [getattr(c, "meta", {}).get(k) for c in controllers if getattr(c, "meta", {}).get(k) is not None]
        if any(v != vals[0] for v in vals[1:]):
            raise ValueError(f"the sub-policies were made for different {k} specs; a switch needs one snake")
