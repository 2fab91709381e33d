"""Test-session setup.

Where this machine has no NVIDIA GPU, the CUDA driver's tests run in numba's CUDA simulator:
NUMBA_ENABLE_CUDASIM must be set before numba.cuda is first imported, so it is set here,
before any test module loads (it changes nothing for code that does not use numba.cuda).
"""

import os
from pathlib import Path

import pytest

HAS_GPU_DEVICE = Path("/dev/nvidiactl").exists() or Path("/dev/nvidia0").exists()
if not HAS_GPU_DEVICE:
    os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")


TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``pytest -n 2 --dist loadgroup``) each test file runs
    in one worker, so that its module fixtures are built once; the files of ``tests/cluster/`` (Ray)
    share one worker (one Ray instance at a time on this machine).  A file's group is its path
    under ``tests/`` (``rl/test_rl_env.py``), so files of the same name in two folders never share
    a group."""
    import pytest  # noqa: PLC0415

    for item in items:
        path = Path(item.path).resolve()
        try:
            rel = path.relative_to(TESTS).as_posix()
        except ValueError:  # a test file outside tests/ (pytest given a path elsewhere)
            rel = path.as_posix()
        item.add_marker(pytest.mark.xdist_group("ray" if rel.startswith("cluster/") else rel))


@pytest.fixture
def restore_limits():
    """The run limits (``run_folders.LIMITS``) as they were before the test, and no run folder
    lock left held after it (the command-level tests use it)."""
    from snakenav import run_folders

    saved = dict(run_folders.LIMITS)
    yield
    run_folders.LIMITS.clear()
    run_folders.LIMITS.update(saved)
    run_folders.release_all()
