"""Policy switching (the paper's Figure 3): controllers, the switch rule, courts in the task and
in `snakenav reach`, the closed-loop calibration and the sensing check at tiny size."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from _controllers import Fixed as _Fixed  # noqa: E402
from _controllers import sensed as _sensed  # noqa: E402

from snakenav.cli import main  # noqa: E402
from snakenav.control import PolicySwitch, Sensed, action_normals  # noqa: E402
from snakenav.experiments.sensing_check import accuracies, thresholds_from  # noqa: E402
from snakenav.rl.navigation import NavigationCore  # noqa: E402
from snakenav.rl.policies import load_controller, load_switch  # noqa: E402
from snakenav.rl.task import REGIMES, TaskSpec  # noqa: E402


def _switch(**kw):
    return PolicySwitch(_Fixed([0.5, 0.5], 0), _Fixed([-0.5, -0.5], 1), threshold=0.2, **kw)


@pytest.mark.parametrize("H_s", [0.2, 0.3141])
def test_switch_flips_exactly_at_threshold(H_s):
    sw = PolicySwitch(_Fixed([0.5, 0.5], 0), _Fixed([-0.5, -0.5], 1), threshold=H_s, warmup=1)
    H1 = np.array([H_s - 1e-12, H_s, H_s + 1e-12, 0.0, 1.0, np.nextafter(H_s, 0.0)])
    sw.start(H1.size)
    d = sw.decide(_sensed(H1, 5))
    assert d.active.tolist() == [1, 0, 0, 1, 0, 1]  # H1 < H_s -> isotropic (1), else anisotropic (0)
    assert d.regime.tolist() == [1, 0, 0, 1, 0, 1]  # each snake gets the remap of the policy that acts
    assert np.array_equal(d.actions[d.active == 0], np.tile([0.5, 0.5], (3, 1)))
    assert np.array_equal(d.actions[d.active == 1], np.tile([-0.5, -0.5], (3, 1)))


def test_switch_hysteresis_edges():
    sw = _switch(hysteresis=0.05, warmup=1)
    sw.start(1)
    trace = [0.30, 0.151, 0.1500001, 0.149999, 0.20, 0.249999, 0.25, 0.20, 0.1499]
    want = [0, 0, 0, 1, 1, 1, 0, 0, 1]  # to isotropic below H_s - d, back at H_s + d, kept in between
    got = [int(sw.decide(_sensed([h], 3)).active[0]) for h in trace]
    assert got == want


def test_switch_dwell_holds_a_chosen_policy_for_its_periods():
    """dwell 3: a policy the switch chose acts for 3 periods whatever H1 says, then H1 decides
    again each period; the warm-up's policy is not held; dwell 0 is the paper's flip."""
    trace = [0.30, 0.10, 0.30, 0.30, 0.30, 0.10, 0.10, 0.30, 0.10, 0.30, 0.30]
    runs = {}
    for dwell in (0, 3):
        sw = _switch(warmup=1, dwell=dwell)
        sw.start(1)
        runs[dwell] = [int(sw.decide(_sensed([h], 3)).active[0]) for h in trace]
    assert runs[0] == [0, 1, 0, 0, 0, 1, 1, 0, 1, 0, 0]
    # each choice holds for 3 periods, either way: isotropic at 1 (1-3), anisotropic at 4 (4-6,
    # though H1 says isotropic at 5 and 6), isotropic at 8 (8-10, though H1 says anisotropic)
    assert runs[3] == [0, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1]
    sw = _switch(warmup=4, dwell=5)
    sw.start(1)
    got = [int(sw.decide(_sensed([h], k)).active[0]) for k, h in enumerate([0.1, 0.1, 0.1, 0.1, 0.1, 0.3])]
    assert got == [0, 0, 0, 0, 1, 1]  # the warm-up's policy is not held; the choice at 4 is
    sw.restart([0])
    assert int(sw.decide(_sensed([0.3], 4)).active[0]) == 0  # a new episode is free to choose


def test_switch_warmup_and_initial_policy():
    sw = _switch(warmup=4, initial="anisotropic")
    sw.start(2)
    for step in range(4):  # H1 says isotropic, but the warm-up runs the initial policy
        assert sw.decide(_sensed([0.0, 0.01], step)).active.tolist() == [0, 0]
    assert sw.decide(_sensed([0.0, 0.5], 4)).active.tolist() == [1, 0]
    sw.restart([0])  # a new episode in slot 0 starts again with the initial policy
    assert sw.decide(_sensed([0.0, 0.0], [0, 5])).active.tolist() == [0, 1]
    sw.keep([1])
    assert sw.active.tolist() == [1]
    iso_first = _switch(warmup=2, initial="isotropic")
    iso_first.start(1)
    assert iso_first.decide(_sensed([0.9], 0)).active.tolist() == [1]


@pytest.mark.parametrize("kw, message", [
    (dict(threshold=-1.0), "threshold H_s"), (dict(threshold=0.2, hysteresis=0.3), "hysteresis"),
    (dict(threshold=0.2, warmup=0), "warmup"), (dict(threshold=0.2, initial="sand"), "initial"),
    (dict(threshold=0.2, dwell=-1), "dwell"), (dict(threshold=0.2, dwell=1.5), "dwell"),
])
def test_switch_bad_values(kw, message):
    with pytest.raises(ValueError, match=message):
        PolicySwitch(_Fixed([0, 0], 0), _Fixed([0, 0], 1), **kw)


def test_shipped_switch_sub_policies_keep_their_remap_and_action_mode():
    sw = load_switch(seed=3)
    aniso, iso = sw.subs
    assert REGIMES[aniso.regime] == "anisotropic" and aniso.actions == "mean"
    assert REGIMES[iso.regime] == "isotropic" and iso.actions == "mean"  # the shipped isotropic default
    assert iso.seed == 3
    assert sw.warmup == 8 and sw.hysteresis == 0.0  # the documented defaults (docs/sensing.md)
    from snakenav.calibration import load_calibration
    assert sw.threshold == load_calibration().H_s
    # decisions of a mixed batch: each snake acts with the active sub-policy's actions and remap
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 6)).astype(np.float32)
    sens = Sensed(obs=obs, H=np.array([[0.0, 0.9, 0.0, 0.9], [0.4] * 4]), time=np.full(4, 20.0),
                  step=np.full(4, 20), keys=np.arange(4, dtype=np.int64))
    sw.start(4)
    d = sw.decide(sens)
    assert d.active.tolist() == [1, 0, 1, 0] and d.regime.tolist() == [1, 0, 1, 0]
    da, di = aniso.decide(sens), iso.decide(sens)
    assert np.array_equal(d.actions[1], da.actions[1]) and np.array_equal(d.actions[0], di.actions[0])


def test_sampled_actions_do_not_depend_on_the_batch():
    pol = load_controller("isotropic", actions="sampled", seed=7)
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, (5, 6)).astype(np.float32)
    keys = np.array([11, 12, 13, 14, 15])
    full = pol.decide(Sensed(obs, np.zeros((2, 5)), np.zeros(5), np.full(5, 3), keys))
    one = pol.decide(Sensed(obs[2:3], np.zeros((2, 1)), np.zeros(1), np.full(1, 3), keys[2:3]))
    assert np.array_equal(full.actions[2], one.actions[0])
    mean = load_controller("isotropic", actions="mean").decide(Sensed(obs, np.zeros((2, 5)), np.zeros(5),
                                                                      np.full(5, 3), keys))
    assert not np.allclose(full.actions, mean.actions)  # sampling moves the actions
    other_step = pol.decide(Sensed(obs, np.zeros((2, 5)), np.zeros(5), np.full(5, 4), keys))
    assert not np.array_equal(other_step.actions, full.actions)  # new noise every period
    z = action_normals(7, np.arange(4000), 0)
    assert abs(z.mean()) < 0.05 and abs(z.std() - 1.0) < 0.05


def test_per_snake_remap_regime():
    core = NavigationCore(3, TaskSpec(friction="court-I", target_half_width=5.0), lanes=1)
    a = np.array([[0.0, -0.6], [0.0, -0.6], [0.0, 0.2]])
    _, ph = core.controls(a, regime=np.array([0, 1, 1]))
    cal = core.calibration
    assert ph[0] == pytest.approx(cal.remap(0.2, "anisotropic"))
    assert ph[1] == pytest.approx(cal.remap(0.2, "isotropic"))
    assert ph[2] == pytest.approx(cal.remap(0.6, "isotropic"))
    _, default = core.controls(a)
    assert default[1] == pytest.approx(cal.remap(0.2, "anisotropic"))  # a court's task default
    with pytest.raises(ValueError, match="regime"):
        core.controls(a, regime=np.array([0, 2, 1]))


def test_task_start_pose_and_target_square():
    L = 0.8
    task = TaskSpec(friction="court-I", target_half_width=5.0, tail=(-1.0, 0.5), heading=np.pi / 2,
                    targets=(-4.0, -2.0, -1.0, 0.0))
    core = NavigationCore(6, task, lanes=1)
    core.seed(range(6))
    core.reset()
    assert np.allclose(core.state.x[:2, 0], [[-1.0] * 6, [0.5] * 6], atol=1e-9)  # tail
    assert np.allclose(core.state.x[0, -1], -1.0, atol=1e-9) and np.allclose(core.state.x[1, -1], 0.5 + L, atol=1e-3)
    t = core.target
    assert np.all((t[0] >= -4.0) & (t[0] <= -2.0) & (t[1] >= -1.0) & (t[1] <= 0.0))
    assert np.ptp(t[0]) > 0.1  # drawn, not fixed
    z = core.state.x[2]
    assert np.allclose(z, 0.009, atol=1e-6)  # resting on the ground


@pytest.mark.parametrize("kw, message", [
    (dict(tail=(3.9, 0.0)), "start pose off the court"),
    (dict(tail=(0.0, 0.0), heading=np.pi / 2, target_half_width=0.9), "start pose off the court"),
    (dict(targets=(-5.0, 0.0, 0.0, 1.0)), "off the court"),
])
def test_pose_or_targets_off_the_court_are_refused(kw, message):
    task = TaskSpec(friction="court-I", **{"target_half_width": 5.0, **kw})
    with pytest.raises(ValueError, match=message):
        NavigationCore(1, task)


def test_reach_switch_on_a_court_end_to_end(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["reach", "--policy", "switch", "--friction", "court-I", "--half-width", "5", "--grid", "2",
                 "--time", "3", "--targets", "-4", "-3", "-1", "0", "--warmup", "1", "--out", str(out),
                 "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_targets"] == 4 and summary["friction"] == "court-I"
    assert summary["target_square_m"] == [-4.0, -3.0, -1.0, 0.0]
    assert 0.0 <= summary["fraction_of_periods_isotropic_policy"] <= 1.0
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["switch"]["kind"] == "policy-switch" and cfg["switch"]["warmup_periods"] == 1
    data = np.load(out / "reach.npz")
    assert data["active"].shape == (4, 3) and set(np.unique(data["active"])) <= {0, 1}
    assert np.all(data["active"][:, 0] == 0)  # the warm-up period runs the anisotropic policy
    assert np.all(np.isfinite(data["H1"]))
    assert np.allclose(data["targets"][0], [-4, -3, -4, -3]) and np.allclose(data["targets"][1], [-1, -1, 0, 0])
    for name in ("heatmap.png", "trajectories.png", "actions.png"):
        assert (out / name).stat().st_size > 0
    # --clip-distance: two of these targets lie beyond the flat policies' 5 L from the start head (0.8, 0) m
    clipped = tmp_path / "sw-clip"
    assert main(["reach", "--policy", "switch", "--friction", "court-I", "--half-width", "5", "--grid", "2",
                 "--time", "3", "--targets", "-4", "-3", "-1", "0", "--warmup", "1", "--clip-distance",
                 "--out", str(clipped), "--no-progress"]) == 0
    assert json.loads((clipped / "config.json").read_text())["config"]["clip_distance"] is True
    assert cfg["clip_distance"] is False
    first = [np.load(f / "reach.npz")["actions"][:, 0] for f in (out, clipped)]  # (targets, 2), first period
    far = np.hypot(data["targets"][0] - 0.8, data["targets"][1]) > 5.0 * 0.8
    assert far.tolist() == [True, False, True, False]
    changed = np.abs(first[0] - first[1]).max(axis=-1) > 1e-3
    assert changed.tolist() == far.tolist(), first  # the far ones acted on another input, the near ones did not


@pytest.mark.parametrize("args, message", [
    (["--policy", "steer", "--clip-distance"], "applies to trained policies"),
    (["--policy", "switch", "--friction", "court-IX"], "court-IX"),
    (["--policy", "switch", "--friction", "court-I", "--targets", "-5", "0", "0", "1"], "off the court"),
    (["--policy", "switch", "--friction", "court-I", "--half-width", "5", "--tail", "3.9", "0"],
     "start pose off the court"),
    (["--policy", "steer", "--warmup", "3"], "--policy switch, combined or head-raising only"),
    (["--policy", "head-raising", "--dwell", "3"], "--dwell applies to --policy switch, combined only"),
    (["--policy", "switch", "--dwell", "-2"], "dwell"),
    (["--policy", "switch", "--actions", "mean"], "own default action mode"),
    (["--policy", "combined:anisotropic"], "combined:ANISO,ISO needs two policies"),
    (["--policy", "switch:anisotropic,"], "switch:ANISO,ISO needs two policies"),
])
def test_reach_bad_court_input(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        main(["reach", "--grid", "1", "--time", "1", "--out", str(tmp_path / "x"), "--no-progress", *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_each_controller_takes_the_thresholds_measured_with_its_policies():
    """The thresholds are measured in closed loop per pair of policies: the shipped pairs' switch,
    head raising and combined controllers read the calibration of their own pair, a pair no
    calibration was measured with the default one; each shipped calibration records the
    digests of the shipped policies it was measured with (a newly shipped policy needs its own)."""
    from snakenav.calibration import calibration_for_policies, load_calibration, shipped_calibrations
    from snakenav.rl.policies import policy_file

    names = shipped_calibrations()
    assert names[0] == "calibration.json" and "calibration-ppo.json" in names
    default, ppo = load_calibration(), load_calibration(shipped="calibration-ppo.json")
    for cal, tag in ((default, ""), (ppo, "-ppo")):
        assert cal.thresholds["policies"] == {g: policy_file(g + tag).digest() for g in ("anisotropic", "isotropic")}
    assert default.H_s != ppo.H_s and default.H_r != ppo.H_r and default.H_i != ppo.H_i
    assert load_controller("switch").threshold == default.H_s
    assert load_controller("switch:anisotropic-ppo,isotropic-ppo").threshold == ppo.H_s
    assert load_controller("head-raising").threshold == default.H_r
    assert load_controller("head-raising:anisotropic-ppo").threshold == ppo.H_r
    comb = load_controller("combined:anisotropic-ppo,isotropic-ppo")
    assert comb.threshold == ppo.H_s and comb.subs[0].threshold == ppo.H_r
    assert (comb.subs[1].low, comb.subs[1].high) == (ppo.H_i, ppo.H_s)
    assert [s.inner.name for s in comb.subs] == ["anisotropic-ppo", "isotropic-ppo"]
    mixed = {"anisotropic": policy_file("anisotropic-ppo").digest(), "isotropic": policy_file("isotropic").digest()}
    assert calibration_for_policies(mixed).H_s == default.H_s  # measured with neither pair: the default
    assert calibration_for_policies({"anisotropic": mixed["anisotropic"]}).H_r == ppo.H_r


def test_stale_calibration_is_refused_by_the_sensing_check(tmp_path, capsys):
    from snakenav.calibration import load_calibration
    cal = load_calibration().to_dict()
    cal["sensing"]["sigma_w"] = 0.2
    cal["fingerprint"]["sensing"] = "0" * 16
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(cal))
    with pytest.raises(SystemExit) as exc:
        main(["sensing-check", "--calibration", str(path), "--seeds", "1", "--targets", "1", "--periods", "3",
              "--warmup", "1", "--step-targets", "0", "--no-progress"])
    assert exc.value.code == 2
    assert "stale" in capsys.readouterr().err


def _worst(h1, h, warmup):
    return min(min(v) for v in accuracies(h1, h, warmup).values())


def test_thresholds_rule_on_known_distributions():
    rng = np.random.default_rng(0)
    h1 = {"anisotropic|anisotropic": rng.uniform(0.30, 0.50, (3, 20, 8)),
          "isotropic|anisotropic": rng.uniform(0.26, 0.50, (3, 20, 8)),
          "anisotropic|isotropic": rng.uniform(0.05, 0.20, (3, 20, 8)),
          "isotropic|isotropic": rng.uniform(0.05, 0.22, (3, 20, 8))}
    h1["isotropic|anisotropic"][:, :2] = 0.0  # a warm-up left out
    th = thresholds_from(h1, warmup=2)
    # the max-min threshold: inside the gap between the grounds, every period right
    assert th["worst_case_accuracy_at_H_s_max_min"] == 1.0
    assert 0.22 <= th["H_s_max_min"] <= 0.26
    assert all(a == 1.0 for v in accuracies(h1, th["H_s_max_min"], 2).values() for a in v)
    # H_s: as high as the floor allows; the anisotropic ground's lowest H1 (0.26 N, uniform to 0.50)
    # leaves 2.5 % of its periods below 0.266 N
    assert th["accuracy_floor"] == 0.98
    assert 0.26 <= th["H_s"] <= 0.2655
    assert th["worst_case_accuracy_at_H_s"] == _worst(h1, th["H_s"], 2) >= 0.98
    assert _worst(h1, th["H_s"] + 5e-4, 2) < 0.98  # the next grid point is below the floor
    lower = thresholds_from(h1, warmup=2, floor=0.995)  # a higher floor: a lower H_s, still above the max-min one
    assert th["H_s_max_min"] < lower["H_s"] < th["H_s"] and _worst(h1, lower["H_s"], 2) >= 0.995
    assert th["H_i"] < th["H_s"] < th["H_r"]
    assert min(accuracies(h1, th["H_s"], 0)["isotropic|anisotropic"]) < 0.9  # the warm-up counts when included
    # a floor above the best worst case: H_s is the max-min threshold
    assert thresholds_from(h1, warmup=2, floor=1.01)["H_s"] == th["H_s_max_min"]
    # overlapping grounds: the max-min threshold maximises the worst case
    h1["isotropic|isotropic"][:, 5:] = rng.uniform(0.05, 0.28, (3, 15, 8))
    th2 = thresholds_from(h1, warmup=2)
    worst = _worst(h1, th2["H_s_max_min"], 2)
    for h in (th2["H_s_max_min"] - 0.01, th2["H_s_max_min"] + 0.01):
        assert _worst(h1, h, 2) <= worst + 1e-12
    assert th2["H_s"] == th2["H_s_max_min"]  # nothing above it reaches the floor


@pytest.mark.slow
def test_calibrate_and_sensing_check_tiny(tmp_path, capsys):
    cal_dir = tmp_path / "cal"
    assert main(["calibrate", "--seeds", "1", "--targets", "2", "--periods", "6", "--warmup", "2",
                 "--out", str(cal_dir), "--no-progress"]) == 0
    cal = json.loads((cal_dir / "calibration.json").read_text())
    th = cal["thresholds"]
    assert th["source"] == "snakenav calibrate" and "rule" in th and th["measure"]["seeds"] == 1
    assert cal["H_s"] == th["H_s"] and set(th["policies"]) == {"anisotropic", "isotropic"}
    capsys.readouterr()
    assert main(["sensing-check", "--calibration", str(cal_dir / "calibration.json"), "--seeds", "2",
                 "--targets", "2", "--periods", "6", "--warmup", "2", "--step-targets", "2", "--step-periods", "4",
                 "--json", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out)
    per = res["accuracy"]
    assert len(per) == 4 and all(len(v) == 2 for v in per.values())
    assert res["min_accuracy"] == min(min(v) for v in per.values())
    assert res["threshold_H_s_N"] == cal["H_s"] and res["warmup_periods"] == 2
    assert res["step_response"]["court"] == "court-I"
    # the thresholds again from the measured H1, with another floor: no new measurement
    again = tmp_path / "cal-again"
    assert main(["calibrate", "--h1", str(cal_dir), "--accuracy-floor", "0.9", "--out", str(again),
                 "--no-progress"]) == 0
    cal2 = json.loads((again / "calibration.json").read_text())
    with np.load(cal_dir / "h1.npz") as data:
        h1 = {k.replace("__", "|"): data[k] for k in data.files}
    expect = thresholds_from(h1, 2, floor=0.9)
    assert cal2["H_s"] == expect["H_s"] and cal2["H_r"] == cal["H_r"] and cal2["H_i"] == cal["H_i"]
    assert cal2["thresholds"]["measure"] == th["measure"] and ">= 0.9;" in cal2["thresholds"]["rule"]
    assert cal2["thresholds"]["sweep_thresholds"] == th["sweep_thresholds"]
    with pytest.raises(SystemExit) as exc:  # not a calibrate run folder
        main(["calibrate", "--h1", str(tmp_path), "--out", str(tmp_path / "x"), "--no-progress"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit):
        main(["calibrate", "--accuracy-floor", "1.5", "--out", str(tmp_path / "y"), "--no-progress"])


def test_closed_loop_start_modes_drive_the_warmup_as_the_switch_does():
    """start="switch": the isotropic policy's snakes are driven by the anisotropic policy (the
    switch's initial one) for the warm-up, so their H1 equals the anisotropic pair's bit for bit
    there (same targets, sensors and episode seeds) and departs once the isotropic policy takes
    over; start="own" drives them with the isotropic policy from the start."""
    from snakenav.calibration import load_calibration
    from snakenav.control import SWITCH_INITIAL
    from snakenav.experiments.sensing_check import ClosedLoopSpec, navigate_h1

    assert _switch().describe()["initial"] == SWITCH_INITIAL  # the switch's default initial policy
    cal = load_calibration()
    for sensor_seed in (0, 3):
        kw = dict(ground="anisotropic", sensor_seed=sensor_seed, n=2, periods=5, target_seed0=2000, calibration=cal,
                  warmup=3)
        aniso = navigate_h1("anisotropic", start="switch", **kw)
        assert np.array_equal(aniso, navigate_h1("anisotropic", start="own", **kw))  # its own initial policy
        switched = navigate_h1("isotropic", start="switch", **kw)
        own = navigate_h1("isotropic", start="own", **kw)
        assert np.array_equal(switched[:3], aniso[:3])
        assert not np.array_equal(switched[3:], aniso[3:])
        assert not np.allclose(own[:3], aniso[:3])
    with pytest.raises(ValueError, match="start must be one of"):
        ClosedLoopSpec(start="cold")
    with pytest.raises(ValueError, match="'cold'"):
        navigate_h1("isotropic", "anisotropic", 0, 1, 2, 2000, cal, start="cold")


def test_measured_h1_of_a_run_before_the_start_mode_reads_as_own_starts(tmp_path):
    """A calibrate run folder written before ClosedLoopSpec.start existed measured own starts."""
    from snakenav.experiments.sensing_check import GROUNDS, POLICIES, _measured_h1, _policy_digests

    h1 = {f"{p}__{g}": np.full((1, 3, 1), 0.3) for p in POLICIES for g in GROUNDS}
    np.savez_compressed(tmp_path / "h1.npz", **h1)
    block = {"policies": _policy_digests(), "measure": {"seeds": 1, "targets": 1, "periods": 3, "warmup": 1},
             "wall_time_s": 1.0}
    (tmp_path / "thresholds.json").write_text(json.dumps(block))
    _, spec, _ = _measured_h1(str(tmp_path))
    assert spec.start == "own" and spec.warmup == 1
    block["measure"]["start"] = "switch"
    (tmp_path / "thresholds.json").write_text(json.dumps(block))
    assert _measured_h1(str(tmp_path))[1].start == "switch"


def test_train_on_a_court_with_start_pose_and_target_square(tmp_path):
    from snakenav.rl.policies import load_controller as load
    from snakenav.rl.train import TrainConfig, run_train

    out = tmp_path / "court"
    task = TaskSpec(friction="court-I", target_half_width=5.0, time_limit=6.0, tail=(0.5, -0.5), heading=0.3,
                    targets=(-4.0, 4.0, -4.0, -2.0))
    run_train(TrainConfig(algo="ppo", total_steps=32, n_envs=4, n_steps=8, batch_size=16, n_epochs=1, checkpoint_every=32,
                          progress=False, out=str(out), task=task))
    pol = load(str(out))
    t = pol.meta["task"]
    assert t["friction"] == "court-I" and t["target_half_width"] == 5.0
    assert tuple(t["tail"]) == (0.5, -0.5) and tuple(t["targets"]) == (-4.0, 4.0, -4.0, -2.0)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["command"] == "train"


def test_court_trace_tiny(tmp_path):
    out = tmp_path / "trace"
    assert main(["court-trace", "--time", "3", "--out", str(out)]) == 0
    d = np.load(out / "trace.npz")
    assert d["force_lateral"].shape == d["measurement_lateral"].shape == d["hhat_lateral"].shape == (300,)
    # the filter's input is the noisy force: noise of std sigma_w / sqrt(dt) = 1 N around the force
    resid = d["measurement_lateral"] - d["force_lateral"]
    assert 0.8 < resid.std() < 1.2
    assert d["H"].shape == (3, 2) and d["active"].tolist() == [0, 0, 0]  # warm-up: anisotropic policy
    assert set(np.unique(d["ground"])) == {"anisotropic"}  # the start lies on court I's disc
    s = json.loads((out / "trace.json").read_text())
    assert s["labels"] == ["anisotropic", "isotropic"] and not s["success"]
    assert (out / "trace.png").stat().st_size > 0


def test_court_trace_clip_distance_changes_the_far_targets_first_action(tmp_path, capsys):
    # the default target (-4, -1) m lies 4.9 m = 6.1 L from the start head (0.8, 0) m, beyond the
    # shipped flat policies' 5 L: clipped, the anisotropic policy acts on another input from the start
    first = []
    for name, extra in (("plain", []), ("clip", ["--clip-distance"])):
        out = tmp_path / name
        assert main(["court-trace", "--time", "1", "--out", str(out), *extra]) == 0
        first.append(np.load(out / "trace.npz")["actions"][0])
        assert json.loads((out / "config.json").read_text())["config"]["clip_distance"] is bool(extra)
    assert np.abs(first[0] - first[1]).max() > 1e-3, first
    with pytest.raises(SystemExit) as exc:
        main(["court-trace", "--policy", "steer", "--clip-distance", "--time", "1", "--out", str(tmp_path / "s")])
    assert exc.value.code == 2
    assert "applies to trained policies" in capsys.readouterr().err


def test_court_compare_classifies_switch_fresh_and_mix_match(tmp_path, capsys):
    from snakenav.rl.train import TrainConfig, run_train

    pol = tmp_path / "fresh-I"
    run_train(TrainConfig(algo="ppo", total_steps=16, n_envs=2, n_steps=8, batch_size=16, n_epochs=1, checkpoint_every=16,
                          progress=False, out=str(pol), task=TaskSpec(friction="court-I", target_half_width=5.0,
                                                                      time_limit=4.0)))
    common = ["--grid", "1", "--time", "2", "--half-width", "5", "--no-progress"]
    runs = {"fresh": ["--policy", str(pol), "--friction", "court-I"],
            "mix": ["--policy", str(pol), "--friction", "court-III"],
            "switch": ["--policy", "switch", "--friction", "court-I", "--warmup", "1"]}
    for name, args in runs.items():
        assert main(["reach", *args, *common, "--out", str(tmp_path / name)]) == 0
    fig = tmp_path / "fig3e.png"
    assert main(["court-compare", *(str(tmp_path / n) for n in runs), "--out", str(fig)]) == 0
    rows = {r["run"].rsplit("/", 1)[-1]: r for r in json.loads(fig.with_suffix(".json").read_text())}
    assert rows["fresh"]["kind"] == "fresh" and rows["fresh"]["trained_on"] == "court-I"
    assert rows["mix"]["kind"] == "mix-match" and rows["mix"]["court"] == "court-III"
    assert rows["switch"]["kind"] == "switch"
    assert fig.stat().st_size > 0
    with pytest.raises(SystemExit) as exc:
        main(["court-compare", str(tmp_path), "--out", str(fig)])
    assert exc.value.code == 2 and "not a finished" in capsys.readouterr().err
