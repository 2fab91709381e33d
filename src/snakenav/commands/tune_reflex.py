"""``snakenav tune-reflex``: the design search of the head-raising reflex on Optuna (:mod:`snakenav.experiments.reflex_tune`)."""

from __future__ import annotations

import json

from ..experiments.reflex_tune import REPORT_FILE, TuneReflexConfig, tune_reflex

Config = TuneReflexConfig
HELP = "search the head-raising reflex's design and trigger on rough asphalt (Optuna TPE, resumable)"


def run(config: TuneReflexConfig) -> None:
    folder = tune_reflex(config)
    report = json.loads((folder / REPORT_FILE).read_text())
    base = report["baseline"]
    print(f"snakenav tune-reflex: {report['finished_trials']} trials; the plain policy: objective "
          f"{100 * base['objective']:.1f} %")
    for r in report["best"][:3]:
        print(f"  trial {r['number']:4d}: objective {100 * r['objective']:5.1f} %, behind the start "
              f"{100 * r['asphalt_reached']:5.1f} % reached, plane {100 * r['plane_reached']:5.1f} %, "
              f"trigger {r['params'].get('trigger')}")
    print(f"snakenav tune-reflex: wrote {folder}")
