"""The head-raising reflex's triggers on hand-built signals (snakenav.control: H1 < H_r with
hysteresis and a minimum on-time, the head's contact lost, a turning deficit), and the raising
design's profiles and bad values (HeadRaiseSpec)."""

from __future__ import annotations

import numpy as np
import pytest
from _controllers import Fixed

from snakenav.config import HeadRaiseSpec
from snakenav.control import (
    Decision,
    H1Trigger,
    HeadContactTrigger,
    HeadRaising,
    Sensed,
    TurnDeficitTrigger,
    make_trigger,
)


def _sensed(step, H1=None, support=None, heading=None, n=None):
    given = [np.atleast_1d(v) for v in (H1, support, heading) if v is not None]
    n = n or (given[0].size if given else 1)
    H1 = np.zeros(n) if H1 is None else np.atleast_1d(np.asarray(H1, float))
    st = np.full(n, step, np.int64)
    return Sensed(obs=np.zeros((n, 6), np.float32), H=np.stack([H1, np.zeros(n)]), time=st.astype(float), step=st,
                  keys=np.arange(n, dtype=np.int64),
                  support=None if support is None else np.atleast_1d(np.asarray(support, float)),
                  heading=None if heading is None else np.atleast_1d(np.asarray(heading, float)))


def _decision(actions):
    a = np.atleast_2d(np.asarray(actions, float))
    return Decision(a, None, np.zeros(a.shape[0], np.int64))


def _run(trigger, signals, key):
    trigger.start(1)
    out = []
    for k, x in enumerate(signals):
        out.append(int(trigger.update(_sensed(10 + k, **{key: [x]}), _decision([0.0, 0.0]))[0]))
    return out


def test_h1_trigger_has_hysteresis_and_a_minimum_on_time():
    # on below 0.30 N, off again only at 0.35 N or above, and never before 3 periods on
    trig = H1Trigger(0.30, hysteresis=0.05, min_on=3, warmup=0)
    H1 = [0.40, 0.29, 0.40, 0.40, 0.40, 0.32, 0.29, 0.33, 0.34, 0.36, 0.31]
    assert _run(trig, H1, "H1") == [0, 1, 1, 1, 0, 0, 1, 1, 1, 0, 0]
    # the paper's rule: no hysteresis, one period
    assert _run(H1Trigger(0.30), [0.40, 0.29, 0.31, 0.29, 0.30], "H1") == [0, 1, 0, 1, 0]


def test_no_trigger_acts_in_the_warmup():
    trig = H1Trigger(0.30, warmup=4)
    trig.start(2)
    for step, want in ((0, [0, 0]), (3, [0, 0]), (4, [1, 0])):
        h = trig.update(_sensed(step, H1=[0.1, 0.5]), _decision([[0, 0], [0, 0]]))
        assert h.tolist() == want


def test_head_contact_trigger_pulses_for_its_minimum_on_time():
    trig = HeadContactTrigger(0.5, min_on=2, warmup=0)
    support = [1.0, 0.3, 0.1, 0.1, 0.1, 0.9, 0.2, 1.0, 1.0, np.nan]
    # a pulse of 2 periods; the support measured in its last (raised) period is not read: off for a
    # period, then read again (still lost: a new pulse); NaN reads as off
    assert _run(trig, support, "support") == [0, 1, 1, 0, 1, 1, 0, 0, 0, 0]
    with pytest.raises(ValueError, match="needs the anterior support"):
        trig.update(_sensed(10), _decision([0, 0]))


def test_turn_deficit_compares_the_commanded_rate_with_the_measured_one():
    table = ([-1.0, 1.0], [-1.0, 1.0], [[-0.5, 0.5], [-0.5, 0.5]])  # rate = 0.5 a1 rad per period
    trig = TurnDeficitTrigger(0.2, table, hysteresis=0.05, warmup=0)
    assert trig.command([[0.0, 1.0], [0.3, -0.4], [5.0, 0.2]]).tolist() == pytest.approx([0.5, -0.2, 0.1])
    trig.start(3)
    left = _decision([[0, 1.0], [0, -1.0], [0, 0.0]])  # commands +0.5, -0.5, 0 rad per period
    assert trig.update(_sensed(10, heading=[0.0, 0.0, 0.0]), left).tolist() == [0, 0, 0]  # nothing measured yet
    # turned +0.1 (deficit 0.4: on), -0.45 (0.05: off), 0.3 with no command (off)
    assert trig.update(_sensed(11, heading=[0.1, -0.45, 0.3]), left).tolist() == [1, 0, 0]
    # +0.28 (deficit 0.22 >= 0.2 - 0.05: stays on), then +0.36 (0.14: off)
    assert trig.update(_sensed(12, heading=[0.38, -0.9, 0.3]), left).tolist() == [1, 0, 0]
    assert trig.update(_sensed(13, heading=[0.74, -1.35, 0.3]), left).tolist() == [0, 0, 0]
    # across the +-pi cut: +0.2 measured from 3.1 to -2.983
    trig.start(1)
    trig.update(_sensed(10, heading=[3.1]), _decision([0, 1.0]))
    assert trig.update(_sensed(11, heading=[3.3 - 2 * np.pi]), _decision([0, 1.0])).tolist() == [1]


def test_triggers_keep_their_state_with_the_batch():
    trig = H1Trigger(0.3, hysteresis=0.1, min_on=1, warmup=0)
    trig.start(3)
    trig.update(_sensed(10, H1=[0.2, 0.5, 0.2]), _decision(np.zeros((3, 2))))  # on, off, on
    trig.keep([2, 1])  # the first snake finished
    assert trig.update(_sensed(11, H1=[0.35, 0.35]), _decision(np.zeros((2, 2)))).tolist() == [1, 0]
    trig.restart([0])
    assert trig.update(_sensed(12, H1=[0.35, 0.35]), _decision(np.zeros((2, 2)))).tolist() == [0, 0]


def test_head_raising_with_a_trigger_wraps_the_policy():
    ctrl = HeadRaising(Fixed([0.2, 0.1], 0), None, warmup=8, trigger=HeadContactTrigger(0.5, min_on=1, warmup=0))
    ctrl.start(2)
    d = ctrl.decide(_sensed(9, support=[0.2, 0.9], n=2))
    assert d.head_raise.tolist() == [1, 0] and np.allclose(d.actions, [[0.2, 0.1]] * 2)
    assert ctrl.decide(_sensed(3, support=[0.2, 0.9], n=2)).head_raise.tolist() == [0, 0]  # its own warm-up
    assert ctrl.describe()["trigger"]["trigger"] == "head-contact"


@pytest.mark.parametrize("make, message", [
    (lambda: make_trigger("tail-wag", 0.3), "unknown trigger 'tail-wag'; choose one of h1, head-contact, "
                                            "turn-deficit"),
    (lambda: H1Trigger(0.3, hysteresis=-0.1), "hysteresis must be >= 0, got -0.1"),
    (lambda: H1Trigger(0.3, min_on=0), "min_on must be an integer >= 1 periods, got 0"),
    (lambda: H1Trigger(float("nan")), "threshold must be a finite number, got nan"),
    (lambda: make_trigger("turn-deficit", 0.2), "needs a turn_table"),
    (lambda: TurnDeficitTrigger(0.2, ([0.0], [0.0, 1.0], [[0.0, 0.0]])), "turn_table must be"),
    (lambda: HeadRaiseSpec(segment=0.4, recovery=2.0), "segment \\(1 \\+ recovery\\) = 0.4 x \\(1 \\+ 2\\) = 1.2 L, "
                                                       "reach beyond the body"),
    (lambda: HeadRaiseSpec(gain=-1.0), "gain must be >= 0, got -1.0"),
    (lambda: HeadRaiseSpec(lateral_end=1.5), "lateral_end must be <= 1, got 1.5"),
])
def test_bad_reflex_values_get_one_clear_error(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_the_raising_design_tapers_along_the_segment():
    s = np.linspace(1.0, 0.0, 101)[1:-1]  # interior nodes, tail to head
    spec = HeadRaiseSpec(segment=0.2, gain=2.0, couple_shape=0.0, lateral_min=0.2, lateral_end=0.6, vertical_min=1.0,
                         vertical_end=0.0, recovery=0.5)
    torque, lat, vert = spec.profiles(s, 0.8, 2.0)
    base = 2.0 * 2.0 * (0.2 * 0.8) ** 2 / 2
    seg = s <= 0.2
    np.testing.assert_allclose(torque[seg], base)  # couple_shape 0: the root's couple along the segment
    np.testing.assert_allclose(lat[seg], 0.8 + (0.4 - 0.8) * s[seg] / 0.2)  # 1 - alpha: 0.8 at the head to 0.4
    np.testing.assert_allclose(vert[seg], s[seg] / 0.2)  # kept at the head, off at the segment's end
    behind = s >= 0.3  # (1 + recovery) segment
    assert np.all(torque[behind] == 0) and np.all(lat[behind] == 0) and np.all(vert[behind] == 0)
    mid = np.argmin(np.abs(s - 0.25))
    assert torque[mid] == pytest.approx(base * 0.5) and lat[mid] == pytest.approx(0.4 * 0.5)


# ---- designs: the shipped one, one from a file, and the physics reaching the engine -------------
def test_the_shipped_design_loads_into_the_controllers_card():
    pytest.importorskip("stable_baselines3")
    import json

    from snakenav.rl.policies import DESIGNS_FILE, load_head_raising, policy_folder

    shipped = json.loads((policy_folder().parent / DESIGNS_FILE).read_text())
    ctrl = load_head_raising("anisotropic-ppo")
    card = ctrl.meta["head_raising"]
    assert card["design"] == shipped["designs"][shipped["default"]]
    assert card["design"]["spec"] == HeadRaiseSpec().to_dict() and card["design"]["trigger"] == "h1"
    assert card["threshold_H_r_N"] == pytest.approx(0.33816, abs=1e-4)  # the PPO policy's calibrated H_r


def test_a_design_from_a_file_runs_in_reach_with_its_trigger(tmp_path):
    pytest.importorskip("stable_baselines3")
    import json

    from snakenav.cli import main

    design = {"spec": {"segment": 0.15, "gain": 3.0, "couple_shape": 1.0}, "trigger": "head-contact",
              "threshold": 2.0, "min_on": 2}  # support below 2: fires in every period after the warm-up
    f = tmp_path / "design.json"
    f.write_text(json.dumps({"reflex_design": design}))
    out = tmp_path / "r"
    assert main(["reach", "--policy", "head-raising:anisotropic-ppo", "--reflex-design", str(f), "--trigger",
                 "head-contact", "--grid", "1", "--time", "14", "--no-progress", "--out", str(out)]) == 0
    h = np.load(out / "reach.npz")["head_raise"][0]
    # the warm-up (8 periods), then pulses of 2 periods on, 1 off (the support of a raised period is not read)
    assert h[:8].tolist() == [0] * 8 and h[8:14].tolist() == [1, 1, 0, 1, 1, 0]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["trigger"] == "head-contact"
    rec = cfg["config"]["switch"]  # the controller as it ran
    assert rec["head_raise"]["segment"] == 0.15 and rec["trigger"]["trigger"] == "head-contact"


def test_the_designs_physics_reaches_the_engine():
    pytest.importorskip("stable_baselines3")
    from snakenav.control import ReflexDesign
    from snakenav.rl.evaluation import run_targets
    from snakenav.rl.policies import load_controller, load_head_raising
    from snakenav.rl.task import TaskSpec

    task = TaskSpec(time_limit=12.0)
    targets = np.array([[1.5, -1.0], [1.0, 1.5]])
    always = dict(trigger="head-contact", threshold=5.0, min_on=50)  # raised from the warm-up's end on
    idle = ReflexDesign(spec=HeadRaiseSpec(gain=0.0, lateral_min=1.0, vertical_min=1.0), **always)  # raises nothing
    plain = run_targets(load_controller("anisotropic-ppo"), task, targets)
    raised_idle = run_targets(load_head_raising("anisotropic-ppo", design=idle), task, targets)
    raised = run_targets(load_head_raising("anisotropic-ppo", design=ReflexDesign(**always)), task, targets)
    assert np.nanmin(raised_idle["head_raise"][:, 8:12]) == 1.0
    np.testing.assert_array_equal(raised_idle["head_pose"], plain["head_pose"])  # h = 1 with a design doing nothing
    assert not np.array_equal(raised["head_pose"], plain["head_pose"])  # the default design moves the head


@pytest.mark.parametrize("argv, message", [
    (["--policy", "anisotropic", "--trigger", "h1"], "--trigger applies to --policy head-raising only"),
    (["--policy", "head-raising", "--trigger", "head-contact"], "the shipped head-raising designs have no "
                                                                "head-contact design"),
    (["--policy", "head-raising", "--reflex-design", "nowhere.json"], "cannot read the head-raising design"),
])
def test_bad_design_options_get_one_error_line(tmp_path, capsys, argv, message):
    pytest.importorskip("stable_baselines3")
    from snakenav.cli import main

    try:
        rc = main(["reach", *argv, "--grid", "1", "--time", "2", "--no-progress", "--out", str(tmp_path / "x")])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_a_design_names_its_bad_fields():
    from snakenav.control import ReflexDesign

    with pytest.raises(ValueError, match="has no field 'gian'"):
        ReflexDesign.from_dict({"gian": 3})
    with pytest.raises(ValueError, match="unknown HeadRaiseSpec field"):
        ReflexDesign.from_dict({"spec": {"gian": 3}})
    with pytest.raises(ValueError, match="needs a threshold"):
        ReflexDesign(trigger="head-contact")
    with pytest.raises(ValueError, match="turn table"):
        ReflexDesign(trigger="turn-deficit", threshold=0.1)
