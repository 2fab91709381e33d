"""The convergence study end to end on two coarse settings and 3 s of simulated time."""

import csv
import json
import math

from snakenav.experiments.convergence import METRICS, run_convergence


def test_convergence_tiny_writes_csv_figure_and_finite_numbers(tmp_path):
    res = run_convergence(n_elems=(20, 25), dts=(2.5e-4,), sim_time=3.0, out_dir=tmp_path,
                          headings=(0.0, 0.01), progress=False)
    csv_path, png = tmp_path / "convergence.csv", tmp_path / "convergence.png"
    assert csv_path.stat().st_size > 0 and png.stat().st_size > 1000
    assert (tmp_path / "tables.md").read_text().count("| 20 |") >= 2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["reference"] == {"n_elem": 25, "dt": 2.5e-4}
    rows = list(csv.DictReader(open(csv_path)))
    assert [(int(r["n_elem"]), float(r["dt"])) for r in rows] == [(20, 2.5e-4), (25, 2.5e-4)]
    for r in rows:
        assert r["all_finite"] == "True"
        for m in METRICS:
            assert math.isfinite(float(r[m])) and math.isfinite(float(r[f"dev_{m}"]))
        assert float(r["cost_s_per_sim_s_per_snake"]) > 0
    ref = [r for r in rows if r["n_elem"] == "25"][0]
    assert all(float(ref[f"dev_{m}"]) == 0.0 for m in METRICS)
    # the snake crawls forward and the two lift phases turn it in opposite directions
    assert float(ref["fwd"]) > 0
    assert float(ref["rate_02"]) * float(ref["rate_07"]) < 0
    assert res["chosen"] is not None
