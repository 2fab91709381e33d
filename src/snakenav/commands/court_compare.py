"""``snakenav court-compare``: success per court of reach runs (Figure 3e; :mod:`snakenav.experiments.court_compare`)."""

from __future__ import annotations

import json

from ..experiments.court_compare import CourtCompareConfig, court_compare

Config = CourtCompareConfig
HELP = "success per court of reach runs: switch vs fresh policies with mix-match bounds (Figure 3e)"


def run(config: CourtCompareConfig) -> None:
    out = court_compare(config)
    for r in json.loads(out.with_suffix(".json").read_text()):
        print(f"  {r['court']:10s} {r['kind']:9s} {r['policy']:28s} {100 * r['success_rate']:5.1f} % "
              f"({r['grid']} x {r['grid']}, {r['time_limit_s']:g} s)")
    print(f"snakenav court-compare: wrote {out}")
