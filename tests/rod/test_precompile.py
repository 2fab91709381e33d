"""``snakenav compile`` (snakenav.rod.precompile): it compiles the engine into numba's cache, and a
fresh process then loads that specialization instead of compiling it; bad options are one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from snakenav.cli import main
from snakenav.rod.precompile import precompile

# a fresh process, a run unlike compile's own (the default snake, isotropic friction, no
# sensing, three snakes): the cache misses of its first plane run in float64
CHILD = r"""
import contextlib, io, json
from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod import engine
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state
model = build_model(SnakeSpec(), Ground(friction=FrictionMap.uniform("isotropic")), precision="float64")
with contextlib.redirect_stderr(io.StringIO()):
    advance(model, init_state(model, 3), Control.constant(3, lift=0.5, phase=0.2), 0.1)
print(json.dumps(sum(engine.advance_blocks.stats.cache_misses.values())))
"""


@pytest.mark.slow
def test_after_compile_a_fresh_process_loads_the_engine_from_the_cache(tmp_path):
    # an empty cache of its own, so that the first compile is a real one
    env = dict(os.environ, NUMBA_NUM_THREADS="1", NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "snakenav", "compile", "--precision", "float64", "--ground", "plane"]
    for expect in ("compiled and cached", "already in the cache"):
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
        assert done.returncode == 0, done.stderr[-2000:]
        (line,) = done.stdout.strip().splitlines()
        assert line.startswith("snakenav compile: planes and courts, float64: " + expect), line
    child = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, timeout=900)
    assert child.returncode == 0, child.stderr[-2000:]
    assert json.loads(child.stdout.strip().splitlines()[-1]) == 0
    assert any((tmp_path / "cache").rglob("*.nbi"))


def test_bad_options_are_one_line(capsys):
    for argv, says in ((["--jobs", "0"], "jobs must be an integer >= 1, got 0"),
                       (["--precision", "float16"], "invalid choice: 'float16'"),
                       (["--ground", "court"], "invalid choice: 'court'")):
        with pytest.raises(SystemExit) as exc:
            main(["compile", *argv])
        assert exc.value.code == 2 and says in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"unknown engine kind \('court', 'float64'\)"):
        precompile([("court", "float64")])
