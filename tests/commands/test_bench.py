"""``snakenav bench`` at tiny size: one parseable JSON object with the documented keys.

Speed itself is not tested here (it is measured by benchmarks/engine_scaling.py).
"""

from __future__ import annotations

import json

import pytest

from snakenav import cli
from snakenav.bench import bench_spec, run_bench

KEYS = {"rod_steps_per_s", "compile_s", "compile_kind", "backend", "device", "snakes", "n_elem",
        "dt", "sim_time", "n_steps", "wall_s", "env_steps_per_s", "finite", "threads"}
TINY = ["--snakes", "3", "--n-elem", "10", "--dt", "2.5e-4", "--sim-time", "0.1"]


def test_bench_json(capsys):
    assert cli.main(["bench", *TINY, "--json"]) == 0
    out = capsys.readouterr().out
    result = json.loads(out)  # exactly one JSON object on stdout
    assert KEYS <= set(result)
    assert result["backend"] == "numba-cpu"
    assert "threads" in result["device"]
    assert result["snakes"] == 3 and result["n_elem"] == 10 and result["dt"] == 2.5e-4
    assert result["n_steps"] == 400 and result["finite"] == 3
    assert result["rod_steps_per_s"] == pytest.approx(3 * 400 / result["wall_s"])
    assert result["compile_s"] > 0 and result["compile_kind"] in ("compiled", "cache-load", "in-memory")
    assert "ratio" not in result


def test_bench_table(capsys):
    assert cli.main(["bench", *TINY]) == 0
    assert "rod-steps/s" in capsys.readouterr().out


def test_bench_sampling_adapts_to_sim_time():
    # 0.01325 s = 53 steps of 2.5e-4 s: not a whole number of the default 200-step samples
    spec = bench_spec(10, 2.5e-4, 0.01325)
    assert (spec.steps_per_period // spec.samples_per_period) in (1, 53)
    assert 53 % (spec.steps_per_period // spec.samples_per_period) == 0
    assert run_bench(1, 10, 2.5e-4, 0.01325)["n_steps"] == 53


@pytest.mark.parametrize("args, message", [
    (["--snakes", "0"], "snakes must be an int >= 1"),
    (["--dt", "1"], "exceeds the stability bound"),
    (["--sim-time", "1e-5"], "whole number (>= 1) of steps"),
    (["--compare", "jax"], "invalid choice"),
])
def test_bench_bad_values(capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--n-elem", "10", "--dt", "2.5e-4", *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_bench_compare_pyelastica(capsys):
    pytest.importorskip("elastica")
    assert cli.main(["bench", "--snakes", "2", "--n-elem", "10", "--dt", "2.5e-4", "--sim-time", "0.02",
                     "--json", "--compare", "pyelastica"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["pyelastica_rod_steps_per_s"] > 0 and result["pyelastica_finite"]
    assert result["pyelastica_steps"] == 80
    assert result["ratio"] == pytest.approx(result["rod_steps_per_s"] / result["pyelastica_rod_steps_per_s"])
