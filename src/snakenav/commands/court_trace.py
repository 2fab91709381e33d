"""``snakenav court-trace``: one snake with its sensing trace (Figure 3b; :mod:`snakenav.experiments.court_trace`)."""

from __future__ import annotations

import json

from ..experiments.court_trace import CourtTraceConfig, court_trace

Config = CourtTraceConfig
HELP = "one snake on a court with its sensing trace: force, h_hat, H1 against H_s, active policy (Figure 3b)"


def run(config: CourtTraceConfig) -> None:
    folder = court_trace(config)
    s = json.loads((folder / "trace.json").read_text())
    print(f"snakenav court-trace: {'reached' if s['success'] else 'missed'} the target in {s['time_s']:g} s "
          f"(final distance {s['final_distance_L']:.2f} L; policy switches at {s['switch_times_s']} s); "
          f"wrote {folder}")
