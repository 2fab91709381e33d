"""``snakenav bench``: rod-steps per second of the compiled engine (:mod:`snakenav.bench`)."""

from __future__ import annotations

import json

from ..bench import BenchConfig, format_table, run_bench, run_bench_both
from ..run_folders import check_budget

Config = BenchConfig
HELP = "rod-steps per second of the compiled engine (optionally against PyElastica 1.0.0)"


def run(config: BenchConfig) -> dict:
    """Print the result (one JSON object with ``--json``) and return it."""
    work = config.snakes * config.sim_time / config.dt * config.n_elem
    check_budget(f"bench of {config.snakes} snakes x {config.n_elem} elements for {config.sim_time:g} s",
                 memory_bytes=800.0 * config.snakes * (config.n_elem + 1) + 1e6,
                 element_steps=work * (2.0 if config.compare is None else 60.0)  # PyElastica: ~30x slower
                 * (2.0 if config.precision == "both" else 1.0))
    if config.precision == "both":
        result = run_bench_both(config.snakes, config.n_elem, config.dt, config.sim_time, config.compare)
    else:
        result = run_bench(config.snakes, config.n_elem, config.dt, config.sim_time, config.compare,
                           config.precision)
    print(json.dumps(result) if config.json else format_table(result))
    return result
