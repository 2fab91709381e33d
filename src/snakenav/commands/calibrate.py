"""``snakenav calibrate``: the H1 thresholds H_s, H_r, H_i measured while the shipped policies navigate.

    snakenav calibrate --out runs/cal                                  # 5 sensor seeds, 16 targets, 40 periods
    snakenav calibrate --sweep-calibration runs/sweep/calibration.json --out runs/cal

Keeps the phase remap of a sweep calibration (``snakenav sweep``) and replaces its thresholds by
closed-loop ones; the rule and the data are described in :mod:`snakenav.experiments.sensing_check`
and docs/sensing.md.  The folder holds ``calibration.json`` (pass it to ``--calibration`` or copy
it over ``src/snakenav/data/calibration.json`` to ship it), ``thresholds.json`` and ``h1.npz``.
"""

from __future__ import annotations

from ..experiments.sensing_check import CalibrateConfig, run_calibrate

Config = CalibrateConfig
HELP = "closed-loop H1 thresholds H_s, H_r, H_i of the shipped policies, written into a calibration file"


def run(config: CalibrateConfig) -> None:
    run_calibrate(config)
