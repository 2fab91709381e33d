"""Body recording: full node positions of some snakes at a fixed frame rate, for the viewer.

The engine samples only the centre of mass inside a control interval.  To record whole bodies
at ``hz`` frames per second, :func:`advance_recorded` splits one interval into sub-intervals of
1/hz and calls :func:`snakenav.rod.interval.advance` once per sub-interval: the state (positions,
velocities, directors, time, sensors) is carried over exactly, so the motion is bit for bit the
one of a single call (``tests/rl/test_recording.py`` checks it); the interval outputs
(centre-of-mass track, contact means, H) are merged back into one
:class:`~snakenav.rod.interval.StepOutput`.

The bodies live in the run folder's ``bodies.npz`` (:data:`BODIES`):

* ``time`` (F,) [s]: frame times, row 0 the start;
* ``x`` (F, 3, n+1, S) float32 [m]: node positions of the S recorded snakes;
* ``snake`` (S,) int: which snake of the run each one is (its batch index, reach: its target
  index, sweep: its row in ``sweep.csv``);
* ``end_time`` (S,) [s]: when each snake's run ended (reach: reached, failed or timed out;
  otherwise the run's end); frames after it repeat the snake's motion under its last action
  and are not shown;
* ``hz`` (): frame rate; ``radius``, ``length`` () [m].

``snakenav reach`` records by replaying the chosen targets' episodes from their recorded
actions (:func:`replay_reach`): the engine is deterministic and a snake's motion does not
depend on the batch it runs in, so the replay is the run itself; the replayed centre-of-mass
track is compared with the run's and the largest difference is stored
(``replay_max_com_error_m``, 0 in our tests).
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..rod.interval import Control, advance
from ..run_folders import write_npz
from .navigation import NavigationCore
from .task import REGIMES

BODIES = "bodies.npz"

__all__ = ["BODIES", "frames_per_interval", "advance_recorded", "BodyRecorder", "replay_reach",
           "record_reach_bodies", "save_sweep_bodies", "estimate_bytes", "size_note", "check_record_rate"]


def check_record_rate(hz: float, spec) -> None:
    """Refuse a frame rate that does not cut the gait period into whole sampling intervals.

    ``hz`` = 0 means off.  Otherwise hz * T must be a whole number of frames per period that
    divides ``samples_per_period`` (the engine records only at its sampling instants).
    """
    if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not math.isfinite(hz) or hz < 0:
        raise ValueError(f"record_bodies must be a rate >= 0 Hz (0: off), got {hz!r}")
    if hz == 0:
        return
    frames_per_interval(hz, spec)


def _allowed(spec) -> list[float]:
    K, T = spec.samples_per_period, spec.period
    return [k / T for k in range(1, K + 1) if K % k == 0]


def frames_per_interval(hz: float, spec) -> int:
    """Engine sampling intervals per frame, for ``hz`` frames per second (checked)."""
    per_period = hz * spec.period
    K = spec.samples_per_period
    k = round(per_period)
    if k < 1 or abs(per_period - k) > 1e-9 * max(per_period, 1.0) or K % k:
        allowed = ", ".join(f"{v:g}" for v in _allowed(spec))
        raise ValueError(f"record_bodies = {hz:g} Hz must give a whole number of frames per gait period "
                         f"T = {spec.period:g} s that divides samples_per_period = {K}; allowed: {allowed} Hz")
    return K // k


def estimate_bytes(hz: float, duration: float, n_nodes: int, snakes: int) -> int:
    """Uncompressed size of the recorded bodies (float32) [bytes]."""
    frames = int(math.floor(hz * duration + 1e-9)) + 1
    return frames * 3 * n_nodes * snakes * 4


def size_note(command: str, hz: float, duration: float, n_nodes: int, snakes: int) -> str:
    mb = estimate_bytes(hz, duration, n_nodes, snakes) / 1e6
    return (f"snakenav {command}: recording the bodies of {snakes} snake(s) at {hz:g} Hz over {duration:g} s: "
            f"about {mb:.2g} MB before compression ({BODIES})")


def _pieces(duration: float, frame_dt: float, sample_dt: float) -> list[float]:
    """Sub-intervals of ``duration``: whole frames, then the remainder (whole samples)."""
    n = int(math.floor(duration / frame_dt + 1e-9))
    out = [frame_dt] * n
    rest = duration - n * frame_dt
    if rest > 1e-9 * frame_dt:
        out.append(round(rest / sample_dt) * sample_dt)
    return out


def advance_recorded(model, state, control, duration: float | None = None, hz: float = 0.0,
                     lanes: int | None = None):
    """:func:`~snakenav.rod.interval.advance` by ``duration`` (default T), recording the nodes at
    ``hz`` frames per second.

    Returns (state, output, frames, offsets): the output merged over the sub-intervals as one
    call would return it, frames (k, 3, n+1, B) [m] at the end of every sub-interval and their
    times (k,) [s] from the interval's start (k = 0 when hz = 0).
    """
    spec = model.spec
    duration = spec.period if duration is None else float(duration)
    if not hz:
        state, out = advance(model, state, control, duration, lanes=lanes)
        return state, out, np.zeros((0,) + state.x.shape), np.zeros(0)
    sample_dt = spec.period / spec.samples_per_period
    frame_dt = frames_per_interval(hz, spec) * sample_dt
    outs, frames, weights = [], [], []
    for d in _pieces(duration, frame_dt, sample_dt):
        state, out = advance(model, state, control, d, lanes=lanes)
        outs.append(out)
        frames.append(out.x)
        weights.append(d)
    weights = np.asarray(weights)
    return state, _merge(outs, weights), np.stack(frames), np.cumsum(weights)


def _merge(outs, weights):
    if len(outs) == 1:
        return outs[0]
    w = weights / weights.sum()
    last = outs[-1]

    def cat(name):
        parts = [getattr(o, name) for o in outs]
        return None if parts[0] is None else np.concatenate(parts, axis=0)

    def mean(name):
        parts = [getattr(o, name) for o in outs]
        return None if parts[0] is None else sum(wi * p for wi, p in zip(w, parts))

    return replace(last, contact_lateral=mean("contact_lateral"), contact_vertical=mean("contact_vertical"),
                   com_track=cat("com_track"), com_velocity_track=cat("com_velocity_track"),
                   mid_forces=cat("mid_forces"), sensed_forces=cat("sensed_forces"), hhat=cat("hhat"),
                   H=mean("H"), off_ground=sum(o.off_ground for o in outs))


class BodyRecorder:
    """Collects frames (3, n+1, S) of the snakes ``select`` of a batch, from the start."""

    def __init__(self, hz: float, x0: np.ndarray, select=None):
        self.hz = float(hz)
        self.select = np.arange(x0.shape[-1]) if select is None else np.asarray(select, dtype=np.int64)
        self.time = [0.0]
        self.frames = [np.asarray(x0[..., self.select], dtype=np.float32)]

    def add(self, t_start: float, frames: np.ndarray, offsets: np.ndarray) -> None:
        """Add frames (k, 3, n+1, B) at times ``t_start + offsets`` [s]."""
        for j in range(frames.shape[0]):
            self.time.append(float(t_start + offsets[j]))
            self.frames.append(np.asarray(frames[j][..., self.select], dtype=np.float32))

    def arrays(self, radius: float, length: float, snake=None, end_time=None, **extra) -> dict[str, np.ndarray]:
        t = np.asarray(self.time)
        S = self.select.size
        return {"time": t, "x": np.stack(self.frames), "snake": self.select if snake is None else np.asarray(snake),
                "end_time": np.full(S, t[-1]) if end_time is None else np.asarray(end_time, float),
                "hz": np.float64(self.hz), "radius": np.float64(radius), "length": np.float64(length), **extra}

    def save(self, folder, **kw):
        return write_npz(folder, BODIES, **self.arrays(**kw))


def replay_reach(task, snake, targets: np.ndarray, seeds: np.ndarray, actions: np.ndarray, hz: float,
                 lanes: int = 8, regime: np.ndarray | None = None, head_raise: np.ndarray | None = None,
                 lift_gain: np.ndarray | None = None):
    """Replay reach episodes from their actions, recording bodies at ``hz``.

    targets (2, S) [m], seeds (S,) the episodes' seeds (the target indices), actions
    (S, steps, 2) and regime (S, steps) (the phase remap used, indices into
    :data:`snakenav.rl.task.REGIMES`, -1 or None: the task's), head_raise and lift_gain (S, steps)
    (the adaptation inputs; NaN or None: 0 and 1) as :func:`snakenav.rl.evaluation.run_targets`
    records them (actions NaN after an episode ended).
    Returns (recorder, end_time (S,) [s], com_track (S, steps*K+1, 2) [m]).
    """
    S = targets.shape[1]
    W = int(lanes)
    pad = -S % W
    src = np.concatenate([np.arange(S), np.full(pad, S - 1)])
    core = NavigationCore(S + pad, task, snake, lanes=W)
    core.seed(np.asarray(seeds)[src])
    core.reset(targets=targets[:, src])
    used = np.isfinite(actions[..., 0]).sum(axis=1)  # steps each episode ran
    steps = int(used.max()) if S else 0
    T = core.T
    K = core.snake.samples_per_period
    rec = BodyRecorder(hz, core.state.x, select=np.arange(S))
    mass = core.model.mass
    com = np.full((S, steps * K + 1, 2), np.nan)
    com[:, 0] = (np.einsum("i,cib->cb", mass, core.state.x[:2]) / mass.sum())[:, :S].T
    last = np.zeros((S + pad, 2))
    default = REGIMES.index(task.remap_regime)
    if regime is None:
        regime = np.full(actions.shape[:2], -1)
    regime = np.where(np.asarray(regime) < 0, default, regime).astype(np.int64)
    adapt = []
    for arr, off in ((head_raise, 0.0), (lift_gain, 1.0)):
        arr = np.full(actions.shape[:2], off) if arr is None else np.asarray(arr, dtype=np.float64)
        adapt.append(np.where(np.isfinite(arr), arr, off))
    t = 0.0
    for k in range(steps):
        a = actions[src, k]
        a = np.where(np.isfinite(a), a, last)  # an ended episode goes on with its last action (not shown)
        last = a
        lift, phase = core.controls(a, regime[src, k])
        core.state, out, frames, offsets = advance_recorded(core.model, core.state,
                                                            Control(lift=lift, phase=phase,
                                                                    head_raise=adapt[0][src, k],
                                                                    lift_gain=adapt[1][src, k]),
                                                            T, hz=hz, lanes=W)
        rec.add(t, frames, offsets)
        t += T
        seg = out.com_track[:, :2, :S].transpose(2, 0, 1)  # (S, K, 2)
        ran = (k < used)[:, None, None]
        com[:, 1 + k * K: 1 + (k + 1) * K] = np.where(ran, seg, np.nan)
    return rec, used * T, com


def record_reach_bodies(folder, config, task, targets: np.ndarray, examples: np.ndarray):
    """``snakenav reach --record-bodies``: replay the chosen targets and write ``bodies.npz``.

    The targets are ``config.record_targets`` or else ``examples``; their actions come from
    the folder's ``reach.npz``.  Returns the written path.
    """
    folder = Path(folder)
    with np.load(folder / "reach.npz") as data:
        actions, success, failed = data["actions"], data["success"], data["failed"]
        tracks, track_index = data["tracks"], data["track_index"]
        regime = data["regime"] if "regime" in data.files else None
        head_raise = data["head_raise"] if "head_raise" in data.files else None
        lift_gain = data["lift_gain"] if "lift_gain" in data.files else None
    idx = np.asarray(config.record_targets or tuple(int(i) for i in examples), dtype=np.int64)
    print(size_note("reach", config.record_bodies, config.time, config.snake.n_elem + 1, idx.size), file=sys.stderr)
    rec, end_time, com = replay_reach(task, config.snake, targets[:, idx], idx, actions[idx], config.record_bodies,
                                      regime=None if regime is None else regime[idx],
                                      head_raise=None if head_raise is None else head_raise[idx],
                                      lift_gain=None if lift_gain is None else lift_gain[idx])
    err = 0.0
    for j, t in enumerate(idx):  # the replay must be the run: compare with the run's own COM tracks
        hit = np.flatnonzero(track_index == t)
        if hit.size:
            ref = tracks[hit[0]]
            n = min(ref.shape[0], com.shape[1])
            ok = np.isfinite(ref[:n, 0]) & np.isfinite(com[j, :n, 0])
            if ok.any():
                err = max(err, float(np.abs(ref[:n][ok] - com[j, :n][ok]).max()))
    if err > 1e-9:
        print(f"snakenav reach: the replayed bodies differ from the run by up to {err:.3g} m "
              f"(centre of mass); they are written anyway", file=sys.stderr)
    return rec.save(folder, radius=config.snake.radius, length=config.snake.length, snake=idx, end_time=end_time,
                    targets=targets[:, idx], success=success[idx], failed=failed[idx],
                    success_radius=np.float64(task.success_radius * config.snake.length),
                    replay_max_com_error_m=np.float64(err))


def save_sweep_bodies(folder, config, recorders):
    """``snakenav sweep --record-bodies``: one ``bodies.npz``, snakes in ``sweep.csv``'s row order
    (friction outer, phase inner); returns its path."""
    first = recorders[0]
    x = np.concatenate([np.stack(r.frames) for r in recorders], axis=-1)
    S = x.shape[-1]
    t = np.asarray(first.time)

    return write_npz(folder, BODIES, time=t, x=x, snake=np.arange(S), end_time=np.full(S, t[-1]),
                     hz=np.float64(first.hz), radius=np.float64(config.snake.radius),
                     length=np.float64(config.snake.length))
