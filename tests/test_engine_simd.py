"""The CPU driver's SIMD sweeps: compiled with their arrays declared non-overlapping
(``targets.sweep``) and min/max as inline selects (``kernels.fmin`` / ``fmax``), each must give
bit for bit what the same source gives as ordinary scalar numba code."""

import math

import numpy as np
import pytest
from numba import njit

from snakenav.config import FrictionMap, SnakeSpec
from snakenav.rod import engine as E
from snakenav.rod.kernels import fmax, fmin
from snakenav.rod.model import Control, Ground, advance, build_model, init_state
from snakenav.targets import FASTMATH

SPECIAL = [math.nan, -math.inf, -1.5, -0.0, 0.0, 1e-300, 2.0, math.inf]


@njit
def _builtin_pairs(a, b, out):
    for i in range(a.size):
        out[0, i] = min(a[i], b[i])
        out[1, i] = max(a[i], b[i])


@njit
def _select_pairs(a, b, out):
    for i in range(a.size):
        out[0, i] = fmin(a[i], b[i])
        out[1, i] = fmax(a[i], b[i])


def test_fmin_fmax_follow_the_builtins_rule_with_nan_infinities_and_signed_zeros():
    a, b = (np.array(v, dtype=float) for v in zip(*[(x, y) for x in SPECIAL for y in SPECIAL]))
    ref, got = np.empty((2, a.size)), np.empty((2, a.size))
    _builtin_pairs(a, b, ref)
    _select_pairs(a, b, got)
    same = (ref == got) | (np.isnan(ref) & np.isnan(got))
    assert same.all(), [(a[i], b[i], ref[:, i], got[:, i]) for i in np.flatnonzero(~same.all(axis=0))]
    # where the builtin returns a zero, the select returns the same zero (the sign matters to 1/x)
    assert np.array_equal(np.signbit(ref), np.signbit(got))


def _plain(dispatcher):
    """The same Python source as ordinary numba code: no noalias promise, so LLVM keeps the
    scalar loop wherever it cannot prove the arrays apart."""
    return njit(fastmath=set(FASTMATH), error_model="numpy")(dispatcher.py_func)


@pytest.fixture(scope="module")
def block():
    """A block's worth of realistic inputs: W = 13 snakes (one 8-wide vector and a scalar
    remainder), state after half a second of lifted crawling, random workspaces."""
    W = 13
    model = build_model(SnakeSpec(), Ground(FrictionMap.uniform("anisotropic")))
    rng = np.random.default_rng(4)
    st = init_state(model, W, heading=rng.uniform(0, 6.28, W))
    st, _ = advance(model, st, Control(rng.uniform(0, 1, W), rng.uniform(0, 1, W)), 0.5)
    n = model.n_elem
    A = {"xl": st.x.copy(), "vl": st.v.copy(), "Ql": st.Q.copy(), "wl": st.w.copy()}
    for name, shape in (("e", (n, W)), ("tan", (3, n, W)), ("ff", (3, n, W)), ("tq", (3, n, W)), ("F", (3, n + 1, W)),
                        ("cF", (3, n, W)), ("qn", (3, n, W)), ("qg", (n, W)), ("qmu", (3, n, W)), ("kap", (3, n, W)),
                        ("vrs", (n, W)), ("cll", (2, n, W)), ("cml", (2, n, W)), ("wave", (4, W)), ("maxrot", (W,))):
        A[name] = rng.standard_normal(shape)
    A["qn"][2] = np.abs(A["qn"][2]) + 0.5  # contact normals pointing up, gaps around the contact band
    A["qg"] *= 2.0 * model.spec.radius
    A["deep"] = np.zeros(W, dtype=np.int64)
    A["hrl"], A["gnl"] = rng.uniform(0, 1, W), rng.uniform(1, 3, W)
    return model.bundle, model.ground_arrays, n, W, A


def _calls(M, G, n, W):
    cm, base, law = G.class_mu, G.base, G.friction_law
    return {
        "_drift": lambda f, A: f(A["xl"], A["vl"], A["Ql"], A["wl"], M.dt, n, W),
        "_sweep_internal": lambda f, A: f(A["xl"], A["vl"], A["Ql"], A["wl"], M.l0, M.S, M.J, A["e"], A["tan"],
                                          A["ff"], A["tq"], n, W),
        "_sweep_bend": lambda f, A: f(A["Ql"], A["kap"], A["vrs"], A["e"], M.l0, M.D0, M.Bm, A["tq"], A["maxrot"],
                                      n, W),
        "_sweep_muscles": lambda f, A: f(A["wave"], M.beta_l, M.beta_v, M.sks_l, M.cks_l, M.sks_v, M.cks_v,
                                         A["hrl"], M.raise_torque, M.raise_lateral, M.raise_vertical,
                                         M.raise_sin_pitch, A["gnl"], M.lift_extra, M.lift_cap, A["tan"], A["Ql"],
                                         A["tq"], n, W),
        "_sweep_node_forces": lambda f, A: f(A["ff"], M.mass, M.gravity, M.node_force, A["F"], n, W),
        "_sweep_uniform_plane": lambda f, A: f(A["xl"], G.height, M.radius, cm[base, 0], cm[base, 1], cm[base, 2],
                                               A["qn"], A["qg"], A["qmu"], n, W),
        "_sweep_contact": lambda f, A: f(A["F"], A["vl"], A["Ql"], A["wl"], A["tan"], A["qn"], A["qg"], A["qmu"],
                                         M.mass, M.radius, M.k_c, M.nu_c, M.surf_tol, M.slip_tol, law, M.deep_tol,
                                         A["cF"], A["tq"], A["cll"], A["cml"], A["deep"], n, W),
        "_sweep_kick": lambda f, A: f(A["cF"], A["F"], A["vl"], A["wl"], A["tq"], M.mass, M.J, A["e"], M.dt,
                                      M.damp_v, M.rot_rate, M.rot_decay, n, W),
    }


@pytest.mark.parametrize("name", ["_drift", "_sweep_internal", "_sweep_bend", "_sweep_muscles", "_sweep_node_forces",
                                  "_sweep_uniform_plane", "_sweep_contact", "_sweep_kick"])
def test_each_sweep_gives_what_its_scalar_build_gives(block, name):
    M, G, n, W, A = block
    call = _calls(M, G, n, W)[name]
    simd = {k: v.copy() for k, v in A.items()}
    scalar = {k: v.copy() for k, v in A.items()}
    call(getattr(E, name), simd)
    call(_plain(getattr(E, name)), scalar)
    changed = [k for k in A if not np.array_equal(A[k], simd[k], equal_nan=True)]
    assert changed, f"{name} wrote nothing: the test's inputs do not exercise it"
    differ = [k for k in A if not np.array_equal(simd[k], scalar[k], equal_nan=True)]
    assert not differ, f"{name}: the SIMD build differs from the scalar build in {differ}"
