"""The CPU driver's two compiled specializations: plane grounds never compile the mesh search."""

import json
import os
import subprocess
import sys

CHILD = r"""
import json, sys
import numpy as np
from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod import engine
from snakenav.rod.interval import Control, advance
from snakenav.rod.model import Ground, build_model
from snakenav.rod.state import init_state
spec = SnakeSpec(n_elem=8)
out = {}
grounds = {"plane": Ground(friction=FrictionMap.uniform("anisotropic")),
           "court": Ground(friction=__import__("snakenav.ground.courts", fromlist=["court"]).court("court-I"))}
if sys.argv[1] == "mesh":
    from snakenav.ground.generators import heightfield_to_mesh
    from snakenav.ground.grid import build_grid
    grounds = {"mesh": Ground(mesh=build_grid(heightfield_to_mesh(np.zeros((9, 9)), x0=-0.8, y0=-0.8, dx=0.2),
                                              margin=2 * spec.radius))}
for name, g in grounds.items():
    model = build_model(spec, g)
    advance(model, init_state(model, 2), Control.constant(2, lift=0.0, phase=0.0), 0.05)
    out[name] = [str(sig[1]) for sig in engine.advance_blocks.signatures]
out["mesh_query_compiled"] = len(engine._mesh_query_block.signatures)
print(json.dumps(out))
"""


def _child(kind):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", CHILD, kind], capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_plane_grounds_use_a_specialization_without_the_mesh_search():
    plane = _child("plane")
    # a uniform plane and a court share one specialization, its ground bundle's mesh typed None
    assert len(plane["plane"]) == 1 and plane["court"] == plane["plane"]
    assert ", none, " in plane["plane"][0] and "MeshArrays" not in plane["plane"][0]
    assert plane["mesh_query_compiled"] == 0  # the mesh search was not compiled in this process
    mesh = _child("mesh")
    assert len(mesh["mesh"]) == 1 and "MeshArrays(" in mesh["mesh"][0] and ", none, " not in mesh["mesh"][0]
