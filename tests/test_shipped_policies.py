"""The policies shipped with the package load by name, match the observation layout and
carry a model card recording how they were trained (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.rl.policies import load_controller, shipped_policies, shipped_policy_path  # noqa: E402
from snakenav.rl.task import OBS_VERSION  # noqa: E402


@pytest.mark.parametrize("name", ["anisotropic", "isotropic"])
def test_shipped_policy_loads_by_name_with_its_model_card(name):
    assert name in shipped_policies()
    ctl = load_controller(name)
    assert ctl.meta["obs_version"] == OBS_VERSION and ctl.task["friction"] == name
    a = ctl.act(np.zeros((4, 6), np.float32))
    assert a.shape == (4, 2) and np.all(np.abs(a) <= 1.0)
    card = shipped_policy_path(name).with_suffix(".md").read_text()
    for needed in ("snakenav train", "steps trained", "wall time", "machine", "Reachability",
                   f"actions by default: **{ctl.actions}**"):
        assert needed in card, needed


FRESH_COURT_POLICIES = [c for c in ("court-I", "court-II", "court-III", "court-IV") if c in shipped_policies()]


def test_the_fresh_court_policies_of_figure_3e_are_shipped():
    assert FRESH_COURT_POLICIES[:2] == ["court-I", "court-II"], FRESH_COURT_POLICIES


@pytest.mark.parametrize("name", FRESH_COURT_POLICIES)
def test_shipped_fresh_court_policy_records_its_court_and_budget(name):
    """The Figure 3 policies trained from scratch on a court: its court protocol and, in its card,
    the same training budget as the shipped flat policies."""
    ctl = load_controller(name)
    task = ctl.task
    assert task["friction"] == name and task["target_half_width"] == 5.0 and task["time_limit"] == 80.0
    flat = load_controller("anisotropic")
    assert ctl.model.num_timesteps == flat.model.num_timesteps == 196_608
    card = shipped_policy_path(name).with_suffix(".md").read_text()
    assert "same training budget" in card and name in card and "| 80 s |" in card
