"""``snakenav reach``: the reachability test of a policy over a grid of targets (:mod:`snakenav.rl.reach`)."""

from __future__ import annotations

from ..rl.policy_format import PolicyError
from ..rl.reach import ReachConfig, ReachResult, run_reach
from ..run_folders import InputError

Config = ReachConfig
HELP = "reachability test of a policy over a grid of targets (heatmap, actions, trajectories)"


def run(config: ReachConfig) -> None:
    try:
        folder = run_reach(config)
    except (PolicyError, ValueError) as exc:
        raise InputError(str(exc)) from exc
    summary = ReachResult.load(folder).summary
    print(f"snakenav reach: {summary['n_success']}/{summary['n_targets']} targets reached "
          f"({100 * summary['success_rate']:.1f} %) within {summary['time_limit']:g} s; wrote {folder}")
