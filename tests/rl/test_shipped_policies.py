"""The policies shipped with the package load by name, match the observation layout and
carry a model card recording how they were trained (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from snakenav.rl.policies import load_controller, policy_file, shipped_policies, shipped_policy_path  # noqa: E402
from snakenav.rl.task import OBS_VERSION  # noqa: E402


@pytest.mark.parametrize("name", ["anisotropic", "isotropic", "anisotropic-ppo", "isotropic-ppo"])
def test_shipped_policy_loads_by_name_with_its_model_card(name):
    assert name in shipped_policies()
    ctl = load_controller(name)
    assert ctl.meta["obs_version"] == OBS_VERSION and ctl.task["friction"] == name.removesuffix("-ppo")
    a = ctl.act(np.zeros((4, 6), np.float32))
    assert a.shape == (4, 2) and np.all(np.abs(a) <= 1.0)
    card = shipped_policy_path(name).with_suffix(".md").read_text()
    for needed in ("snakenav train", "steps trained", "wall time", "machine", "Reachability",
                   f"actions by default: **{ctl.actions}**"):
        assert needed in card, needed


COURTS = ("court-I", "court-II", "court-III", "court-IV")
FRESH_COURT_POLICIES = [c + tag for tag in ("", "-ppo") for c in COURTS if c + tag in shipped_policies()]


def test_the_fresh_court_policies_of_figure_3e_are_shipped():
    assert set(FRESH_COURT_POLICIES) == {c + tag for tag in ("", "-ppo") for c in COURTS}, FRESH_COURT_POLICIES


def _budget(name: str) -> tuple[str, int]:
    """(learner, total env-steps of the training run) recorded in a shipped policy's card."""
    prov = policy_file(name).card["provenance"]
    argv = prov.get("training", {}).get("argv")
    if argv is None:  # imported from a Stable-Baselines3 zip: the network's own step count
        return prov["algorithm"], int(prov["num_timesteps"])
    return prov["algorithm"], int(argv[argv.index("--total-steps") + 1])


@pytest.mark.parametrize("name", FRESH_COURT_POLICIES)
def test_shipped_fresh_court_policy_records_its_court_and_budget(name):
    """The Figure 3 policies trained from scratch on a court: its court protocol and, in its card,
    the same learner and training budget as the shipped flat policies of its generation
    (SAC, 50 000 steps; the PPO ones: 196 608 steps, as ``anisotropic-ppo``)."""
    ctl = load_controller(name)
    task = ctl.task
    court = name.removesuffix("-ppo")
    assert task["friction"] == court and task["target_half_width"] == 5.0 and task["time_limit"] == 80.0
    flat = "anisotropic-ppo" if name.endswith("-ppo") else "anisotropic"
    assert _budget(name) == _budget(flat) == (("ppo", 196_608) if name.endswith("-ppo") else ("sac", 50_000))
    card = shipped_policy_path(name).with_suffix(".md").read_text()
    assert "same training budget" in card and name in card and "| 80 s |" in card


def test_clip_distance_caps_only_the_distance_at_the_training_range():
    """--clip-distance: the flat policies (targets in +-3 L, head starting at (1 L, 0)) see at most
    5 L; the court policies (+-5 L) up to the corner of their court; nothing else changes."""
    flat = load_controller("anisotropic", clip_distance=True)
    assert flat.distance_clip == pytest.approx(2.0 * 5.0 / 8.0 - 1.0)
    court = load_controller("court-III", clip_distance=True)
    assert court.distance_clip == pytest.approx(2.0 * np.hypot(6.0, 5.0) / 8.0 - 1.0)
    rng = np.random.default_rng(4)
    obs = rng.uniform(-1, 1, (64, 6)).astype(np.float32)
    seen = flat.observe(obs)
    far = obs[:, 0] > flat.distance_clip
    assert far.any() and (~far).any()
    np.testing.assert_array_equal(seen[far, 0], np.float32(flat.distance_clip))
    np.testing.assert_array_equal(seen[~far], obs[~far])
    np.testing.assert_array_equal(seen[:, 1:], obs[:, 1:])
    np.testing.assert_array_equal(load_controller("anisotropic").observe(obs), obs)  # off by default
    one = flat.observe(obs[far][0])  # one observation keeps its shape, as act() returns one action for it
    assert one.shape == (6,) and one[0] == np.float32(flat.distance_clip) and flat.act(obs[0]).shape == (2,)
    # a far target changes the clipped policy's action, a near one does not
    plain = load_controller("anisotropic")
    m_far = [c.mean_std(obs[far][:4])[0] for c in (plain, flat)]
    m_near = [c.mean_std(obs[~far][:4])[0] for c in (plain, flat)]
    assert not np.allclose(m_far[0], m_far[1]) and np.array_equal(m_near[0], m_near[1])


LEARNED_ACROSS = [n for n in ("navigator", "asphalt", "gravel-sand") if n in shipped_policies()]


def test_the_navigator_and_the_terrain_policies_are_shipped():
    assert LEARNED_ACROSS == ["navigator", "asphalt", "gravel-sand"]


@pytest.mark.parametrize("name", LEARNED_ACROSS)
def test_a_policy_trained_across_worlds_records_its_mix_and_held_out_seeds(name):
    """The navigator and the single-terrain policies (``snakenav train --terrains``): their
    card names the mix, every world's seeds lie outside the held-out 0-99, and they act with
    the anisotropic remap on every ground."""
    from snakenav.rl.terrain_mix import DEFAULT_SEEDS, EVALUATION_SEEDS, parse_terrains

    ctl = load_controller(name)
    mix = ctl.meta["terrains"]
    assert ctl.task["remap"] == "anisotropic" and ctl.actions == "mean"
    entries = parse_terrains(mix["spec"])  # the spec as recorded still parses: no evaluation seed in it
    assert {e.kind for e in entries} == {w["kind"] for w in mix["worlds"]}
    assert all(e.seeds and not set(e.seeds) & set(EVALUATION_SEEDS) for e in entries if e.kind in DEFAULT_SEEDS)
    card = shipped_policy_path(name).with_suffix(".md").read_text()
    for needed in (f"--terrains {mix['spec']}", "share of the worlds drawn", "Held-out success per kind",
                   "steps trained", "wall time", "Reachability"):
        assert needed in card, needed
    a = ctl.act(np.zeros((4, 6), np.float32))
    assert a.shape == (4, 2) and np.all(np.abs(a) <= 1.0)
