"""The CPU driver's SIMD sweeps: compiled with their arrays declared non-overlapping
(``targets.sweep``) and min/max as inline selects (``kernels.fmin`` / ``fmax``), each must give
bit for bit what the same source gives as ordinary scalar numba code."""

import math

import numpy as np
import pytest
from numba import njit

from snakenav.bench import SWEEPS, scalar_sweep, sweep_block, sweep_call
from snakenav.rod import engine as E
from snakenav.rod.kernels import fmax, fmin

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


W = 13  # one 8-wide vector and a scalar remainder


@pytest.fixture(scope="module")
def block():
    return sweep_block(W, seed=4)


@pytest.mark.parametrize("name", SWEEPS)
def test_each_sweep_gives_what_its_scalar_build_gives(block, name):
    M, G, n, A = block
    call = sweep_call(name, M, G, n, W)
    simd = {k: v.copy() for k, v in A.items()}
    scalar = {k: v.copy() for k, v in A.items()}
    call(getattr(E, name), simd)
    call(scalar_sweep(name), scalar)
    changed = [k for k in A if not np.array_equal(A[k], simd[k], equal_nan=True)]
    assert changed, f"{name} wrote nothing: the test's inputs do not exercise it"
    differ = [k for k in A if not np.array_equal(simd[k], scalar[k], equal_nan=True)]
    assert not differ, f"{name}: the SIMD build differs from the scalar build in {differ}"


def test_an_unknown_sweep_is_refused_by_name(block):
    M, G, n, _ = block
    with pytest.raises(ValueError, match="_sweep_bogus"):
        sweep_call("_sweep_bogus", M, G, n, W)
