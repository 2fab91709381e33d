"""What watches a training run: progress, checkpoints, evaluation on held-out targets, ``best/``.

The :func:`monitor` callback runs between collections (after the learner has trained on what
it collected, so weights, optimisers, replay buffer and counters agree):

* every ``checkpoint_every`` steps a checkpoint (:func:`save_checkpoint`); the in-flight
  episodes then end (each slot starts a new episode), so a run resumed from the checkpoint
  continues exactly as the run that wrote it did (``--resume`` is bit for bit);
* every ``eval_every`` steps the policy's reach success with mean actions on a fixed grid of
  ``eval_grid x eval_grid`` targets over the task's target square (the training targets are
  drawn at random; the grid is never trained on), logged to TensorBoard (``eval/``) and
  ``eval.csv``; the best policy so far (of equal ones, the newest) is written to
  ``best/policy.zip`` with its ``best/eval.json``; ``stop_at_plateau K`` ends the run when K
  evaluations in a row have not beaten the best.
"""

from __future__ import annotations

import csv
import json
import os
import random
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..extras import require
from ..run_folders import atomic_write_text, temporary_path
from . import averaging
from .checkpoint_files import (
    CHECKPOINTS,
    CKPT_JSON,
    FINAL_MODEL,
    LATEST,
    OFF_POLICY,
    REPLAY,
    CheckpointError,
    algorithm_of,
    read_checkpoint_files,
    write_checkpoint_files,
)
from .evaluation import evaluate, model_controller
from .learners import floor_entropy
from .policies import BEST
from .policy_format import card_from_sb3, write_policy

EVAL_CSV = "eval.csv"
EVAL_FIELDS = ("step", "wall_s", "success_rate", "n_success", "n_targets", "n_failed", "mean_time_s", "best")


# ---- generator states -------------------------------------------------------------------------
def rng_states(model, venv) -> dict[str, Any]:
    """Python's, NumPy's, PyTorch's, every env slot's and the action space's generator states."""
    torch = require("torch")

    space = getattr(model.action_space, "_np_random", None)
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
            "slots": venv.slot_rng_states(), "action_space": None if space is None else space.bit_generator.state,
            **({"worlds": venv.world_rng_states()} if hasattr(venv, "world_rng_states") else {})}


def set_rng_states(model, venv, states: dict[str, Any]) -> None:
    torch = require("torch")

    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if len(states["slots"]) != venv.num_envs:
        raise CheckpointError(f"checkpoint has {len(states['slots'])} env slots, the run has {venv.num_envs}")
    venv.set_slot_rng_states(states["slots"])
    if hasattr(venv, "set_world_rng_states"):  # a --terrains run: each group's world generator
        if "worlds" not in states:
            raise CheckpointError("checkpoint has no world generator states, the run trains across --terrains")
        venv.set_world_rng_states(states["worlds"])
    if states.get("action_space") is not None:
        model.action_space.np_random.bit_generator.state = states["action_space"]


# ---- checkpoints ------------------------------------------------------------------------------
def save_checkpoint(folder: Path, model, vec, venv, keep_replay: int = 2) -> Path:
    """Write ``checkpoints/step-N/`` atomically (``run_folders.temporary_path``, then rename).  A process
    killed while writing leaves the temporary folder (never read: resuming looks for complete
    checkpoints only); the resume, taking the run folder's lock, removes it.  An off-policy
    run's replay buffer is kept in the newest ``keep_replay`` checkpoints only."""
    root = folder / CHECKPOINTS
    root.mkdir(exist_ok=True)
    steps = int(model.num_timesteps)
    final = root / f"step-{steps:09d}"
    tmp = temporary_path(final)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        write_checkpoint_files(tmp, model, vec, rng_states(model, venv), getattr(model, "snakenav_meta", {}) or {},
                               replay=keep_replay > 0)
        (tmp / CKPT_JSON).write_text(json.dumps({"num_timesteps": steps, "time_utc": time.time()}) + "\n")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    atomic_write_text(root / LATEST, final.name + "\n")
    if algorithm_of(model) in OFF_POLICY:
        for old in checkpoints(folder)[max(keep_replay, 1):]:
            (old / REPLAY).unlink(missing_ok=True)
    return final


def checkpoints(folder: str | Path) -> list[Path]:
    """The complete checkpoints of a run folder, newest first (CheckpointError if there is none)."""
    root = Path(folder) / CHECKPOINTS
    if not root.is_dir():
        raise CheckpointError(f"{str(folder)!r} has no {CHECKPOINTS}/ folder: nothing to resume")
    done = sorted((p for p in root.glob("step-*") if (p / CKPT_JSON).is_file()), reverse=True)
    if not done:
        raise CheckpointError(f"{str(root)!r} holds no complete checkpoint (none has {CKPT_JSON})")
    return done


def latest_checkpoint(folder: str | Path) -> Path:
    """The newest complete checkpoint of a run folder (CheckpointError if there is none)."""
    return checkpoints(folder)[0]


def read_checkpoint(ckpt: Path, normalized: bool) -> dict[str, Any]:
    try:
        info = json.loads((ckpt / CKPT_JSON).read_text())
        steps = int(info["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} is corrupt: {CKPT_JSON} unreadable ({exc})") from exc
    saved = read_checkpoint_files(ckpt, normalized)
    if saved["num_timesteps"] != steps:
        raise CheckpointError(f"checkpoint {str(ckpt)!r} is inconsistent: its state is at step "
                              f"{saved['num_timesteps']}, {CKPT_JSON} says {steps}")
    return saved


def restart_episodes(model, venv) -> None:
    """End every slot's episode (new targets from the slots' generators): what a resumed run does
    first, and what the run that wrote the checkpoint does right after it."""
    model._last_obs = model.env.reset()
    model._last_episode_starts = np.ones((venv.num_envs,), dtype=bool)
    if getattr(model, "_vec_normalize_env", None) is not None:
        model._last_original_obs = model._vec_normalize_env.get_original_obs()


# ---- evaluation -------------------------------------------------------------------------------
def evaluate_policy(model, task, snake, grid: int) -> dict[str, Any]:
    """Reach success with mean actions on the ``grid x grid`` targets over the task's target square
    (:func:`snakenav.rl.evaluation.evaluate`, as ``snakenav reach --grid``)."""
    torch = require("torch")

    # the evaluation's generators are its own: the training's (torch's for sampled actions) are kept
    state = torch.get_rng_state()
    try:
        summary = evaluate(model_controller(model), task, grid, snake).summary
    finally:
        torch.set_rng_state(state)
    mean_time = summary["mean_time_success_s"]
    return {key: summary[key] for key in ("success_rate", "n_success", "n_targets", "n_failed")} | {
        "mean_time_s": float("nan") if mean_time is None else float(mean_time)}


def evaluate_worlds(model, tasks: dict[str, Any], snake, grid: int) -> dict[str, Any]:
    """:func:`evaluate_policy` on each held-out world of a ``--terrains`` mix (kind -> task): the
    totals over all of them, ``success_rate`` the mean of the kinds' rates, and per kind
    ``success_<kind>``."""
    rows = {kind: evaluate_policy(model, task, snake, grid) for kind, task in tasks.items()}
    n_success = sum(r["n_success"] for r in rows.values())
    times = [r["mean_time_s"] * r["n_success"] for r in rows.values() if r["n_success"]]
    out = {"success_rate": float(np.mean([r["success_rate"] for r in rows.values()])), "n_success": n_success,
           "n_targets": sum(r["n_targets"] for r in rows.values()),
           "n_failed": sum(r["n_failed"] for r in rows.values()),
           "mean_time_s": float(sum(times) / n_success) if n_success else float("nan")}
    return out | {f"{KIND_PREFIX}{kind}": float(r["success_rate"]) for kind, r in rows.items()}


KIND_PREFIX = "success_"  # evaluate_worlds: success_<kind>; also success_rate (their mean) and success_live


def kind_success(row: dict[str, Any]) -> dict[str, float]:
    """The held-out success per world kind of an evaluation row (an ``eval.csv`` row or a
    ``best/eval.json``): kind -> rate, leaving out the mean, the live actor's and empty cells."""
    return {k[len(KIND_PREFIX):]: float(v) for k, v in row.items()
            if k.startswith(KIND_PREFIX) and k not in ("success_rate", "success_live") and v not in ("", None)}


def eval_rows(folder: str | Path) -> list[dict[str, Any]]:
    """The rows of a run's ``eval.csv`` (numbers as floats, ``step`` as int, empty cells left out); [] without one."""
    path = Path(folder) / EVAL_CSV
    if not path.is_file():
        return []
    rows = []
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                rows.append({k: (int(v) if k in ("step", "n_success", "n_targets", "n_failed") else float(v))
                             for k, v in row.items() if v != ""})  # empty: a kind the mix then lacked
            except (TypeError, ValueError):  # the line a kill cut
                continue
    return rows


def _append_eval(folder: Path, row: dict[str, Any]) -> None:
    path = folder / EVAL_CSV
    rows = [r for r in eval_rows(folder) if r["step"] < row["step"]] + [row]  # a resumed run redoes later ones
    names = list(EVAL_FIELDS) + sorted({k for r in rows for k in r} - set(EVAL_FIELDS))  # a mix's kinds
    lines = [",".join(names)] + [",".join("" if r.get(k) is None else f"{r[k]:.6g}" if isinstance(r[k], float)
                                          else str(r[k]) for k in names) for r in rows]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_model_policy(path: Path, model, provenance: dict[str, Any]) -> Path:
    """``model``'s policy at ``path`` in snakenav's policy format, with its metadata and ``provenance``."""
    card, tensors = card_from_sb3(model, getattr(model, "snakenav_meta", {}) or {}, provenance)
    return write_policy(path, card, tensors)


def write_best(folder: Path, model, row: dict[str, Any], provenance: dict[str, Any]) -> Path:
    """``best/policy.zip`` and ``best/eval.json``: the policy of the best evaluation so far."""
    best = folder / BEST
    best.mkdir(exist_ok=True)
    write_model_policy(best / FINAL_MODEL, model, provenance)
    atomic_write_text(best / "eval.json", json.dumps(row, indent=2) + "\n")
    return best


def best_eval(folder: str | Path) -> dict[str, Any] | None:
    path = Path(folder) / BEST / "eval.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


class _Schedule:
    """The next multiple of ``every`` after step ``n`` (0: never)."""

    def __init__(self, every: int, n: int):
        self.every = int(every)
        self.next = (n // self.every + 1) * self.every if self.every > 0 else None

    def due(self, n: int) -> bool:
        if self.next is None or n < self.next:
            return False
        self.next = (n // self.every + 1) * self.every
        return True


def monitor(folder: Path, config, vec, venv, provenance):
    """The SB3 callback of a training run: tqdm bar, checkpoints, evaluation, best/, plateau stop."""
    BaseCallback = require("stable_baselines3.common.callbacks", "BaseCallback")

    class Monitor(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar, self.t0, self.s0 = None, 0.0, 0
            self.raised = self.stepped = 0  # --head-raising: periods with the head raised, periods, per rollout
            self.stop = False
            self.stale = 0

        def _on_training_start(self):
            tqdm = require("tqdm", "tqdm")

            n = self.model.num_timesteps
            self.t0, self.s0 = time.perf_counter(), n
            self.ckpt = _Schedule(config.checkpoint_every, n)
            self.eval = _Schedule(config.evaluation_interval, n)
            # a resumed run: the best and the evaluations since, from eval.csv up to the checkpoint
            self.best, self.stale = -1.0, 0
            for r in eval_rows(folder):
                if r["step"] <= n:
                    self.stale = 0 if r["success_rate"] > self.best else self.stale + 1
                    self.best = max(self.best, r["success_rate"])
            self.bar = tqdm(total=config.steps, initial=n, unit="step", disable=not config.progress,
                            file=sys.stderr, dynamic_ncols=True, desc=f"train {config.algo}")

        def _on_step(self):
            n = self.model.num_timesteps
            h = [info["head_raise"] for info in self.locals.get("infos") or () if "head_raise" in info]
            self.stepped += len(h)
            self.raised += sum(1 for v in h if v > 0.0)
            if self.bar is not None:
                self.bar.update(n - self.bar.n)
                buf = self.model.ep_info_buffer
                rate = (n - self.s0) / max(time.perf_counter() - self.t0, 1e-9)
                post = {"steps/s": f"{rate:.0f}"}
                if buf:
                    post["success"] = f"{np.mean([e.get('success', 0) for e in buf]):.2f}"
                if self.best >= 0:
                    post["eval best"] = f"{self.best:.2f}"
                self.bar.set_postfix(post, refresh=False)
            return not self.stop

        def _on_rollout_start(self):
            # after the previous collection was trained on: weights, optimisers, buffer and counter agree
            n = self.model.num_timesteps
            floor_entropy(self.model, config.ent_coef_floor)
            averaging.update(self.model)
            if self.eval.due(n):
                self._evaluate(n)
            if self.ckpt.due(n):
                save_checkpoint(folder, self.model, vec, venv, config.keep_replay)
                log_segment(folder, self.s0, n, time.perf_counter() - self.t0, final=False,
                            eval_every=config.evaluation_interval, terrains=getattr(config, "terrains", None))
                restart_episodes(self.model, venv)

        def _evaluate(self, n: int):
            t = time.perf_counter()
            with averaging.averaged(self.model):  # --policy-ema: the average is the run's policy
                scores = self._scores()
            if averaging.active(self.model):  # and the live actor beside it
                scores["success_live"] = self._scores()["success_rate"]
            row = {"step": int(n), "wall_s": 0.0, **scores}
            row["wall_s"] = float(time.perf_counter() - t)
            # a tie goes to the newer policy (trained longer); only a strict gain resets the plateau count
            row["best"] = int(row["success_rate"] >= self.best)
            self.stale = 0 if row["success_rate"] > self.best else self.stale + 1
            if row["best"]:
                self.best = row["success_rate"]
                with averaging.averaged(self.model):
                    write_best(folder, self.model, row, provenance())
            _append_eval(folder, row)
            for key in ("n_failed", "mean_time_s", *(k for k in row if k.startswith("success_"))):  # success_rate, _<kind>, _live
                self.logger.record(f"eval/{key}", row[key])
            self.logger.record("eval/best_success_rate", self.best)
            if config.stop_at_plateau and self.stale >= config.stop_at_plateau:
                print(f"snakenav train: stopping at step {n}: {self.stale} evaluations without beating the best "
                      f"success {self.best:.3f} (--stop-at-plateau {config.stop_at_plateau})", file=sys.stderr)
                self.stop = True

        def _scores(self) -> dict[str, Any]:
            if getattr(config, "terrains", None):
                return evaluate_worlds(self.model, self.eval_tasks(), config.snake, config.eval_grid)
            return evaluate_policy(self.model, config.task, config.snake, config.eval_grid)

        def eval_tasks(self) -> dict[str, Any]:
            """The held-out world of each kind of the env's mix (made once: generated terrains on first use)."""
            if not hasattr(self, "_eval_tasks"):
                self._eval_tasks = venv.mix.evaluation_tasks()
            return self._eval_tasks

        def _on_rollout_end(self):
            buf = self.model.ep_info_buffer
            if buf:
                self.logger.record("rollout/success_rate", float(np.mean([e.get("success", 0) for e in buf])))
            if self.stepped:  # --head-raising: the share of this rollout's periods with the head raised
                self.logger.record("rollout/head_raised_fraction", self.raised / self.stepped)
            self.raised = self.stepped = 0

        def _on_training_end(self):
            n = self.model.num_timesteps
            averaging.update(self.model)  # the last collection's gradient steps
            if not self.stop and self.eval.due(n):  # the final policy is evaluated too
                self._evaluate(n)
            if self.bar is not None:
                self.bar.close()

    return Monitor()


# ---- segments ---------------------------------------------------------------------------------
def log_segment(folder: Path, start: int, steps_done: int, wall: float, final: bool,
                eval_every: int | None = None, terrains: str | None = None) -> None:
    """Append the progress of the current training segment to ``wall_time.jsonl``.

    One line per checkpoint and one at the segment's end; a segment's wall time is that of
    its last line (a killed segment keeps the line of its last checkpoint).  ``eval_every``,
    ``terrains``: the segment's evaluation schedule and worlds' mix (a resume may change them).
    """
    with (folder / "wall_time.jsonl").open("a") as fh:
        fh.write(json.dumps({"segment_start": int(start), "steps_done": int(steps_done),
                             "segment_steps": int(steps_done - start), "wall_s": float(wall),
                             "final": bool(final), **({} if eval_every is None else {"eval_every": int(eval_every)}),
                             **({} if terrains is None else {"terrains": str(terrains)})})
                 + "\n")


def segment_totals(folder: str | Path) -> tuple[int, float, list[dict[str, Any]]]:
    """(steps trained, wall seconds, last line per segment) from ``wall_time.jsonl``."""
    path = Path(folder) / "wall_time.jsonl"
    if not path.is_file():
        return 0, 0.0, []
    last: dict[int, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
            last[int(d.get("segment_start", d["steps_done"] - d["segment_steps"]))] = d
        except (ValueError, KeyError, TypeError):  # blank, or the line a kill cut while it was appended
            continue
    segs = [last[k] for k in sorted(last)]
    return (segs[-1]["steps_done"] if segs else 0), float(sum(d["wall_s"] for d in segs)), segs


__all__ = ["monitor", "save_checkpoint", "checkpoints", "latest_checkpoint", "read_checkpoint", "evaluate_policy",
           "eval_rows", "best_eval", "segment_totals", "log_segment", "BEST", "EVAL_CSV"]
