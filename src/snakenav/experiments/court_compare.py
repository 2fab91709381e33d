"""``snakenav court-compare``: success per court of several controllers (the paper's Figure 3e).

    snakenav court-compare runs/reach-switch-court-I runs/reach-fresh-court-I runs/reach-switch-court-II ... \\
        --out runs/fig3e.png

Reads the ``summary.json`` and ``config.json`` of ``snakenav reach`` run folders and draws, per
court, one bar per controller: the policy switch (``--policy switch``) and the policy trained
on that court ("fresh": a policy whose training court is the court it is tested on).  Runs of a
policy trained on another court are the paper's mix-match runs: their lowest and highest
success on a court give the shaded band.  Writes the figure and a ``.json`` table beside it.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..config import output_options
from ..plots import plot_court_compare
from ..rl.policies import PolicyError, load_controller
from ..run_folders import InputError, atomic_write_text, check_out_path, read_config
from ..validation import opt

CourtCompareOutput = output_options("CourtCompareOutput", "figure path (.png); the table goes beside it as .json",
    out_default="court-compare.png", metavar="FILE")


@dataclass(frozen=True)
class CourtCompareConfig(CourtCompareOutput):
    """Success per court of the reach runs given."""

    runs: tuple[str, ...] = field(default=(), metadata=opt("reach run folders", positional=True, nargs="+",
                                                            metavar="RUN"))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def classify(folder: Path, table: Path = Path(".")) -> dict[str, Any]:
    """One reach run: its court, its controller's kind (switch, fresh, mix-match, other), success;
    the run folder and a policy file named by their paths relative to ``table``, the folder of
    the table that records them."""
    try:
        summary = json.loads((folder / "summary.json").read_text())
        cfg = read_config(folder)
    except (OSError, ValueError) as exc:
        raise InputError(f"{str(folder)!r} is not a finished `snakenav reach` run folder ({exc})") from None
    if cfg.get("command") != "reach":
        raise InputError(f"{str(folder)!r} holds a `snakenav {cfg.get('command')}` run, not a reach run")
    court = summary["friction"]
    policy = summary["policy"]
    source = (cfg.get("config") or {}).get("policy", policy)  # a policy file's path as this process opens it
    if Path(source).exists():
        policy = os.path.relpath(source, table)
    trained_on = None
    if policy == "switch" or policy.startswith("switch:"):
        kind = "switch"
    else:
        try:
            trained_on = load_controller(source).meta.get("task", {}).get("friction")
        except (PolicyError, ValueError):
            trained_on = None
        kind = "fresh" if trained_on == court else ("mix-match" if trained_on and trained_on.startswith("court")
                                                     else "other")
    return {"run": os.path.relpath(folder, table), "court": court, "policy": policy, "kind": kind, "trained_on": trained_on,
            "success_rate": float(summary["success_rate"]), "grid": int(summary["grid"]),
            "time_limit_s": float(summary["time_limit"]), "wall_time_s": float(summary.get("wall_time_s", 0.0))}


def court_compare(config: CourtCompareConfig) -> Path:
    if not config.runs:
        raise InputError("give at least one reach run folder")
    out = check_out_path(config.out)
    rows = [classify(Path(r), out.parent) for r in config.runs]
    if out.suffix.lower() != ".png":
        raise InputError(f"--out must name a .png file, got {config.out!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".json"), json.dumps(rows, indent=2) + "\n")
    plot_court_compare(out, rows)
    return out


__all__ = ["CourtCompareConfig", "court_compare", "classify"]
