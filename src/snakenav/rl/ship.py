"""Ship a trained policy with the package: copy its model and write its model card.

    python -m snakenav.rl.ship RUN NAME [--actions mean|sampled] [--reach REACH_DIR ...]

copies the run's policy (``RUN/best/policy.zip``, the best of its evaluations while training,
when there is one, else ``RUN/policy.zip``) to ``snakenav/data/policies/NAME.zip`` (loadable as
``snakenav reach --policy NAME``) and writes ``NAME.md`` next to it: the exact training
command, the configuration, the steps trained, the wall time of every training segment, the
machine, and the results of the given ``snakenav reach`` runs.  ``--actions`` records in the
policy how it is meant to be run (``snakenav reach --actions auto``, the default, follows it);
the policy's card then carries that record, its weights unchanged.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
from pathlib import Path
from typing import Any

from ..run_folders import atomic_copy, atomic_write_text, cpu_model, read_config
from . import learners
from .checkpoint_files import FINAL_MODEL
from .policies import (
    ACTION_MODES,
    BEST,
    check_actions,
    default_actions,
    load_trained,
    policy_folder,
    resolve_policy_path,
)
from .policy_format import read_policy, write_policy
from .train import TrainConfig
from .train_monitor import best_eval, eval_rows, kind_success, segment_totals

ALGORITHM_NAMES = {"ppo": "PPO (Stable-Baselines3)", "sac": "SAC (Stable-Baselines3)", "tqc": "TQC (sb3-contrib)"}


def _machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}"


def card_argv(argv: list[str], run: Path) -> list[str]:
    """The training command line as a model card shows it: ``--out`` names ``run`` (where the run
    folder lies now, relative to the current folder: ``training/NAME`` when shipping from the
    checkout), and every other absolute path is made relative to the current folder."""
    shown = []
    for i, arg in enumerate(argv):
        if i > 0 and argv[i - 1] == "--out":
            arg = os.path.relpath(run)
        elif arg.startswith("--out="):
            arg = "--out=" + os.path.relpath(run)
        elif os.path.isabs(arg):
            arg = os.path.relpath(arg)
        shown.append(arg)
    return shown


def _source(run: Path, final: bool) -> Path:
    """The policy to ship: the run's final ``policy.zip`` (``final``), else what ``reach --policy RUN`` takes."""
    return run / FINAL_MODEL if final else resolve_policy_path(str(run))


def model_card(run: Path, name: str, reach_dirs: list[Path], actions: str | None = None, final: bool = False) -> str:
    cfg = read_config(run)
    argv = card_argv(list(cfg.get("argv") or []), run)
    command = shlex.join(["snakenav", *argv]) if argv else "(not recorded)"
    _, wall, segments = segment_totals(run)
    source = _source(run, final)
    model, meta = load_trained(source)
    steps = int(model.num_timesteps)
    trained = sum(s["segment_steps"] for s in segments) if segments else steps
    c = cfg["config"]
    algo = c.get("algo", "ppo")
    best = best_eval(run) if source.parent.name == BEST else None
    mix = meta.get("terrains")
    ground = (f"across the worlds of `--terrains {mix['spec']}`" if mix
              else f"on **{c['task']['friction']}** ground")
    lines = [
        f"# Policy `{name}`",
        "",
        f"{ALGORITHM_NAMES[algo]} policy, in snakenav's code-free policy format, for the navigation task "
        f"{ground}, trained with `snakenav train`. Load it with `snakenav reach --policy {name}`.",
        "",
        "## Training",
        "",
        f"- command: `{command}`",
        f"- steps trained: **{trained:,}** environment steps (gait periods)",
        f"- the policy: the network after {steps:,} steps"
        + (f", the best of the run's {len(eval_rows(run))} evaluations while training "
           f"({100 * best['success_rate']:.1f} % of {best['n_targets']} held-out targets, mean actions)"
           if best else ", the run's last"),
        f"- wall time: **{wall / 3600:.2f} h** in {len(segments)} segment(s) "
        f"({steps / max(wall, 1e-9):.1f} env-steps/s overall)",
        f"- machine: {_machine()}",
        # the run's date stays in its config.json (created_utc): the card lives under src/, which holds no dates
        f"- snakenav {cfg.get('snakenav_version')} at commit {cfg.get('git_commit')} (the date: `created_utc` in the "
        f"run's config.json)",
        f"- observation layout: {meta['obs_version']} {meta['obs_layout']}",
        f"- actions by default: **{actions or default_actions(meta)}** (`snakenav reach --actions auto`; "
        f"`--actions mean` or `--actions sampled` choose)",
        "",
        "| setting | value |",
        "|---|---|",
    ]
    for key, value in learners.settings(TrainConfig.from_dict(c)).items():
        lines.append(f"| {key} | {value} |")
    lines.append(f"| task | {json.dumps(c['task'])} |")
    if mix:
        # the held-out success per kind: of the evaluation that picked best/, else of the policy's own step
        at_step = next((r for r in eval_rows(run) if r["step"] == steps), None) if best is None else None
        lines += _mix_lines({**mix, "terrains_history": meta.get("terrains_history")}, best or at_step,
                            "the evaluation that picked the policy" if best else f"the run's evaluation at step {steps:,}")
    lines += ["", "Training segments:", ""]
    worlds = c.get("terrains")
    for s in segments:
        how = "finished" if s.get("final", True) else "killed after this checkpoint"
        schedule = f", evaluations every {s['eval_every']:,} steps" if s.get("eval_every") else ""
        if s.get("terrains", worlds) != worlds:  # a curriculum stage (train --resume RUN --terrains SPEC)
            worlds = s["terrains"]
            schedule += f", worlds from `--terrains {worlds}`"
        lines.append(f"- steps {s['steps_done'] - s['segment_steps']:,} to {s['steps_done']:,}: "
                     f"{s['wall_s'] / 60:.1f} min ({how}{schedule})")
    asked = _total_steps_asked(argv)
    if asked is not None and segments and asked != segments[-1]["steps_done"]:
        lines.append(f"- the command asked for {asked:,} steps; the run was resumed to end at "
                     f"{segments[-1]['steps_done']:,} (`snakenav train --resume RUN --total-steps N`)")
    if reach_dirs:
        lines += ["", "## Reachability (`snakenav reach`)", "",
                  "| run | ground | actions | grid | time limit | success | wall time |", "|---|---|---|---|---|---|---|"]
        for d in reach_dirs:
            s = json.loads((d / "summary.json").read_text())
            lines.append(f"| {d.name} | {_reach_ground(d, s)} | {s.get('actions', 'mean')} | {s['grid']} x {s['grid']} | "
                         f"{s['time_limit']:g} s | "
                         f"**{100 * s['success_rate']:.1f} %** ({s['n_success']}/{s['n_targets']}) | "
                         f"{s['wall_time_s'] / 60:.1f} min |")
    return "\n".join(lines) + "\n"


def _reach_ground(folder: Path, summary: dict[str, Any]) -> str:
    """A reach run's ground as a card shows it: the friction preset or court, or on a terrain the
    file's name (its faces' friction beside it)."""
    try:
        terrain = read_config(folder)["config"].get("terrain")
    except (OSError, ValueError, KeyError):
        terrain = None
    return f"{Path(terrain).name} ({summary['friction']})" if terrain else summary["friction"]


def _total_steps_asked(argv: list[str]) -> int | None:
    """The ``--total-steps`` of a recorded training command line (None: not given)."""
    for i, arg in enumerate(argv):
        if arg == "--total-steps" and i + 1 < len(argv):
            return int(argv[i + 1])
        if arg.startswith("--total-steps="):
            return int(arg.split("=", 1)[1])
    return None


def _mix_lines(mix: dict[str, Any], best: dict[str, Any] | None,
               which: str = "the evaluation that picked the policy") -> list[str]:
    """The model card's account of a run trained across worlds (``snakenav train --terrains``):
    each kind's share of the worlds drawn and its seeds, and the held-out success per kind of the
    evaluation that picked the policy."""
    history = mix.get("terrains_history") or []
    stages = [f"steps {h['from_step']:,} on: `--terrains {h['spec']}`" for h in history]
    lines = [""] + (["Curriculum (`snakenav train --resume RUN --terrains SPEC`): " + "; ".join(stages)
                     + ". The table gives the last stage's mix.", ""] if stages else [])
    lines += [f"Worlds (`--terrains {mix['spec']}`; groups of {mix['group_size']} snakes, a new world after "
              f"{mix['rotate_episodes']:g} time limits; seeds {mix['evaluation_seed_range']}):", "",
              "| kind | weight | share of the worlds drawn | seeds or file |", "|---|---|---|---|"]
    for w in mix["worlds"]:
        lines.append(f"| {w['kind']} | {w['weight']:g} | {100 * w['share']:.1f} % | "
                     f"{w.get('seeds') or w.get('path') or ''} |")
    kinds = kind_success(best or {})
    if kinds:
        lines += ["", f"Held-out success per kind at {which} (mean actions): "
                  + ", ".join(f"{k} {100 * v:.1f} %" for k, v in kinds.items()) + "."]
    return lines


def ship(run: str | Path, name: str, reach_dirs=(), dest: str | Path | None = None,
         actions: str | None = None, final: bool = False) -> Path:
    """Copy ``run``'s final model to ``dest`` (default: the package's policy folder) as NAME.zip
    and write NAME.md; returns the zip's path.  ``actions`` ("mean" or "sampled"): record the
    policy's default action mode in the shipped file."""
    check_actions(actions)
    run = Path(run)
    folder = Path(dest) if dest is not None else policy_folder()
    folder.mkdir(parents=True, exist_ok=True)
    reach_dirs = [Path(d) for d in reach_dirs]
    card = model_card(run, name, reach_dirs, actions, final)
    target = folder / f"{name}.zip"
    source = _source(run, final)
    if actions is None:
        atomic_copy(source, target)
    else:
        pf = read_policy(source)
        recorded: dict[str, Any] = {**pf.card, "meta": {**pf.meta, "actions": actions}}
        write_policy(target, recorded, pf.tensors)
    atomic_write_text(folder / f"{name}.md", card)
    return target


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m snakenav.rl.ship", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help=f"training run folder (with best/{FINAL_MODEL} or {FINAL_MODEL})")
    p.add_argument("name", help="policy name, e.g. anisotropic")
    p.add_argument("--reach", nargs="*", default=[], help="snakenav reach run folders to report")
    p.add_argument("--actions", choices=ACTION_MODES, default=None,
                   help="record the policy's default action mode (default: keep the run's, i.e. mean)")
    p.add_argument("--final", action="store_true",
                   help=f"ship the run's final {FINAL_MODEL}, not best/ (the best of its evaluations while training)")
    a = p.parse_args(argv)
    print(ship(a.run, a.name, a.reach, actions=a.actions, final=a.final))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
