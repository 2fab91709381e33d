"""``snakenav demo``: the main job on built-in defaults, for a first look (``make demo``).

Runs the paper's open-loop characterisation on flat ground with the default corn snake:
slithering and steering on anisotropic ground (no lift, and full lift at three phases) and
sidewinding on isotropic ground (full lift at three phases), each set as one batch, and
writes one ``snakenav simulate`` run folder per set under ``--out`` with its figures.  Then,
for the shipped flat-ground policies (``anisotropic``, ``isotropic``), a small reachability
test on its own ground (``--reach-grid`` x ``--reach-grid`` targets, 40 s; ``snakenav reach``)
writes ``reach-<policy>/`` with its heatmap, action distributions and trajectories, and the
policy switch crosses court I to the paper's Figure 3 target (``snakenav court-trace``,
``switch-court-I/trace.png``).  ``--reach-grid 0`` skips both.  Every run folder also gets a
``view.html``
(``snakenav view``: bodies recorded at 10 frames/s) when three.js is installed
(``make viewer-deps``); ``--no-views`` skips them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..config import SnakeSpec, output_options
from .court_trace import CourtTraceConfig, court_trace
from .simulate import SimulateConfig, run_simulate

SETS = {
    "anisotropic-slither": dict(friction="anisotropic", lift=(0.0,), phase=(0.0,)),
    "anisotropic-steer": dict(friction="anisotropic", lift=(1.0,), phase=(0.2, 0.45, 0.7)),
    "isotropic-sidewind": dict(friction="isotropic", lift=(1.0,), phase=(0.1, 0.35, 0.6)),
}


DemoOutput = output_options("DemoOutput", "output folder (one run folder per gait set)", out_default="demo",
    overwrite="replace existing run folders", progress="show progress bars")


@dataclass(frozen=True)
class DemoConfig(DemoOutput):
    """The demo: a few gait sets of ``time`` seconds each, written under ``out``."""

    time: float = field(default=20.0, metadata={"help": "simulated time of each set [s]", "metavar": "S"})
    reach_grid: int = field(default=7, metadata={"help": "targets per side of each shipped policy's reachability "
                                                         "test (0: skip)", "metavar": "N"})
    views: bool = field(default=True, metadata={"help": "record bodies and write view.html into every run folder "
                                                    "(skipped with a note when three.js is not installed)"})
    snake: SnakeSpec = field(default_factory=SnakeSpec)

    def __post_init__(self) -> None:
        if not isinstance(self.time, (int, float)) or not self.time > 0:
            raise ValueError(f"time must be > 0 s, got {self.time!r}")
        if isinstance(self.reach_grid, bool) or not isinstance(self.reach_grid, int) or self.reach_grid < 0:
            raise ValueError(f"reach_grid must be an int >= 0, got {self.reach_grid!r}")


VIEW_HZ = 10.0


def run_demo(config: DemoConfig, write_view: Callable[[Path], Any] | None = None) -> Path:
    """The demo's runs under ``config.out``; ``write_view(folder)`` (the viewer's page writer, or
    None: no pages) is called on each run folder, which then records the bodies for it."""
    root = Path(config.out)
    views = write_view is not None
    for name, kw in SETS.items():
        folder = run_simulate(SimulateConfig(out=str(root / name), time=config.time, overwrite=config.overwrite,
                                             progress=config.progress, snake=config.snake,
                                             record_bodies=VIEW_HZ if views else 0.0, **kw))
        print(f"{name}: {folder}/top_view.png, {folder}/side_view.png, {folder}/summary.csv")
        if write_view is not None:
            write_view(folder)
    if config.reach_grid:
        _demo_reach(config, root, write_view)
    return root


def _demo_reach(config: DemoConfig, root: Path, write_view: Callable[[Path], Any] | None = None) -> None:
    views = write_view is not None
    try:
        from ..rl.evaluation import SUMMARY  # noqa: PLC0415
        from ..rl.policies import shipped_policies  # noqa: PLC0415
        from ..rl.reach import ReachConfig, run_reach  # noqa: PLC0415
    except ImportError as exc:  # the rl extra is not installed
        print(f"reachability demo skipped: {exc} (install the 'rl' extra)")
        return
    for name in [p for p in shipped_policies() if p in FLAT_POLICIES]:
        folder = run_reach(ReachConfig(policy=name, grid=config.reach_grid, time=40.0,
                                       out=str(root / f"reach-{name}"), overwrite=config.overwrite,
                                       progress=config.progress, snake=config.snake,
                                       record_bodies=VIEW_HZ if views else 0.0))
        s = json.loads((folder / SUMMARY).read_text())
        print(f"reach-{name}: {s['n_success']}/{s['n_targets']} targets reached on {s['friction']} ground "
              f"({s['actions']} actions); "
              f"{folder}/heatmap.png, {folder}/trajectories.png")
        if write_view is not None:
            write_view(folder)
    folder = court_trace(CourtTraceConfig(out=str(root / "switch-court-I"), overwrite=config.overwrite))
    s = json.loads((folder / "trace.json").read_text())
    print(f"switch-court-I: the policy switch on court I, target (-5 L, -1.25 L): "
          f"{'reached' if s['success'] else 'missed'} in {s['time_s']:g} s, switches at {s['switch_times_s']} s; "
          f"{folder}/trace.png")


FLAT_POLICIES = ("anisotropic", "isotropic")  # the demo's reach tests: the shipped flat-ground policies
