"""Fixtures of the command-level tests."""

from __future__ import annotations

import pytest

from snakenav import run_folders


@pytest.fixture
def restore_limits():
    """The run limits (``run_folders.LIMITS``) as they were before the test, and no run folder
    lock left held after it."""
    saved = dict(run_folders.LIMITS)
    yield
    run_folders.LIMITS.clear()
    run_folders.LIMITS.update(saved)
    run_folders.release_all()
