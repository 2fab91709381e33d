"""The paper's policy adaptations as controllers (Figures 4-5): head raising while H1 < H_r,
lift amplification while H_i < H1 < H_s, and the combined controller's four H1 bands; their
engine inputs reaching the engine through the task, `snakenav reach` and the body replay."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from _controllers import Fixed as _Fixed  # noqa: E402
from _controllers import sensed as _sensed  # noqa: E402

from snakenav.cli import main  # noqa: E402
from snakenav.control import PAPER_ZETA, HeadRaising, LiftAmplification, PolicySwitch, lift_amplification  # noqa: E402
from snakenav.rl.navigation import NavigationCore
from snakenav.rl.task import TaskSpec  # noqa: E402


def _paper_zeta(h):
    return 1.0 + 3.0 / (0.15 * math.sqrt(2.0 * math.pi)) * math.exp(-2.0 * (h - 0.3) ** 2 / 0.15**2)


@pytest.mark.parametrize("H_r", [0.33, 0.4375])
def test_head_raising_fires_exactly_below_H_r_after_the_warmup(H_r):
    ctrl = HeadRaising(_Fixed([0.3, -0.2], 0), threshold=H_r, warmup=2)
    H1 = np.array([H_r - 1e-12, H_r, H_r + 1e-12, 0.0, 1.0, np.nextafter(H_r, 0.0)])
    ctrl.start(H1.size)
    d = ctrl.decide(_sensed(H1, 5))
    assert d.head_raise.tolist() == [1, 0, 0, 1, 0, 1]
    assert d.lift_gain is None
    assert np.array_equal(d.actions, np.tile([0.3, -0.2], (6, 1))) and d.regime.tolist() == [0] * 6  # inner's
    assert ctrl.decide(_sensed(H1, 1)).head_raise.tolist() == [0] * 6  # warm-up: H1 is not valid yet
    with pytest.raises(ValueError, match="threshold H_r"):
        HeadRaising(_Fixed([0, 0], 0), threshold=0.0)


def test_lift_amplification_is_the_papers_formula_on_the_papers_window():
    lo, hi = PAPER_ZETA["window"]
    for h in (0.2251, 0.26, 0.3, 0.3333, 0.3749):
        assert lift_amplification([h], lo, hi)[0] == pytest.approx(_paper_zeta(h), rel=1e-12)
    assert lift_amplification([lo, hi, 0.1, 0.5], lo, hi).tolist() == [1.0, 1.0, 1.0, 1.0]  # open window
    assert _paper_zeta(0.3) == pytest.approx(8.979, abs=1e-3) and _paper_zeta(lo) == pytest.approx(5.84, abs=1e-2)


@pytest.mark.parametrize("lo, hi", [(0.207, 0.233), (0.1, 0.4)])
def test_lift_amplification_maps_a_calibrated_window_onto_the_papers(lo, hi):
    mid = 0.5 * (lo + hi)
    z = lift_amplification([lo + 1e-9, mid, hi - 1e-9, lo - 0.01, hi + 0.01], lo, hi)
    assert z[1] == pytest.approx(_paper_zeta(0.3))  # the window's midpoint -> the paper's centre
    assert z[0] == pytest.approx(_paper_zeta(0.225), rel=1e-6) and z[2] == pytest.approx(_paper_zeta(0.375), rel=1e-6)
    assert z[3] == 1.0 and z[4] == 1.0
    with pytest.raises(ValueError, match="H_i < H_s"):
        lift_amplification([0.2], hi, lo)


def test_combined_controller_has_the_four_bands_of_figure_5c():
    H_i, H_s, H_r = 0.2, 0.25, 0.33
    sw = PolicySwitch(HeadRaising(_Fixed([0.5, 0.5], 0), threshold=H_r, warmup=1),
                      LiftAmplification(_Fixed([-0.5, -0.5], 1), low=H_i, high=H_s, warmup=1),
                      threshold=H_s, warmup=1)
    H1 = np.array([0.1, 0.225, 0.29, 0.4, H_i, H_s, H_r])
    sw.start(H1.size)
    d = sw.decide(_sensed(H1, 3))
    # below H_i: isotropic; H_i..H_s: isotropic + lift amplification; H_s..H_r: anisotropic + head
    # raising; above H_r: anisotropic
    assert d.active.tolist() == [1, 1, 0, 0, 1, 0, 0]
    assert d.head_raise.tolist() == [0, 0, 1, 0, 0, 1, 0]
    assert d.lift_gain[1] == pytest.approx(_paper_zeta(0.3)) and d.lift_gain[1] > 8.9
    assert d.lift_gain[[0, 2, 3, 4, 5, 6]].tolist() == [1.0] * 6
    assert d.regime.tolist() == [1, 1, 0, 0, 1, 0, 0]
    desc = sw.describe()
    assert [a["kind"] for a in desc["adaptations"]] == ["head-raising", "lift-amplification"]


def test_the_task_passes_the_adaptation_inputs_to_the_engine():
    """Three periods on the flat plane with the same actions: head raising lifts the head (no
    lift wave, A = 0: a raised head is not a crest of the wave), lift amplification changes the
    motion (A = 1), the defaults equal the plain step."""
    heads, coms = [], []
    for hr, gain in ((None, None), (np.ones(2), None), (None, np.full(2, 6.0)), (np.zeros(2), np.ones(2))):
        core = NavigationCore(2, TaskSpec(time_limit=5.0), lanes=1)
        core.seed([0, 1])
        core.reset()
        lift = -1.0 if hr is not None and hr.any() else 1.0
        for _ in range(3):
            core.step(np.array([[lift, 0.4], [lift, -0.4]]), head_raise=hr, lift_gain=gain)
        heads.append(core.state.x[2, -1].copy())
        coms.append(core.com.copy())
    assert np.all(heads[1] > 2 * core.snake.radius)  # the head's centre is up by more than a radius
    assert not np.allclose(coms[2], coms[0], atol=1e-3)
    assert np.array_equal(heads[3], heads[0]) and np.array_equal(coms[3], coms[0])  # 0 and 1 are the defaults


def test_reach_head_raising_end_to_end_and_its_replay(tmp_path):
    out = tmp_path / "hr"
    assert main(["reach", "--policy", "head-raising", "--grid", "2", "--time", "4", "--half-width", "2",
                 "--warmup", "1", "--record-bodies", "10", "--out", str(out), "--no-progress"]) == 0
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["switch"]["kind"] == "head-raising" and cfg["switch"]["warmup_periods"] == 1
    data = np.load(out / "reach.npz")
    ran = data["active"] >= 0
    hr = data["head_raise"][ran]
    assert set(np.unique(hr)) <= {0.0, 1.0}
    assert np.all(data["head_raise"][:, 0] == 0)  # no raising in the warm-up
    # it raises exactly in the periods after one whose H1 was below H_r
    H_r = cfg["switch"]["threshold_H_r_N"]
    prev = data["H1"][:, :-1]
    want = (prev < H_r).astype(float)
    got = data["head_raise"][:, 1:]
    valid = np.isfinite(got)
    assert np.array_equal(got[valid], want[valid])
    bodies = np.load(out / "bodies.npz")
    assert float(bodies["replay_max_com_error_m"]) <= 1e-9  # the replay applies the recorded head raising
    summary = json.loads((out / "summary.json").read_text())
    if hr.any():
        assert summary["fraction_of_periods_head_raising"] == pytest.approx(float(hr.mean()))


def test_reach_combined_on_a_mesh_with_two_materials(tmp_path):
    from snakenav.ground.generators import heightfield_to_mesh
    from snakenav.ground.mesh import save_obj

    path = tmp_path / "two.obj"
    x = np.arange(61) * 0.1 - 3.0
    cls = np.where(np.add.outer(np.zeros(60), x[:-1] + 0.05) < 0.0, "isotropic", "anisotropic")
    save_obj(heightfield_to_mesh(np.zeros((61, 61)), x0=-3.0, y0=-3.0, dx=0.1, class_map=cls), path)
    out = tmp_path / "comb"
    assert main(["reach", "--policy", "combined", "--terrain", str(path), "--grid", "2", "--time", "3",
                 "--targets", "-1.5", "1.5", "-1", "1", "--warmup", "1", "--out", str(out), "--no-progress"]) == 0
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert [a["kind"] for a in cfg["switch"]["adaptations"]] == ["head-raising", "lift-amplification"]
    # the switch's own task names court I: it must not be painted over the terrain's materials
    assert cfg["task"]["friction"] == "anisotropic"
    data = np.load(out / "reach.npz")
    ran = data["active"] >= 0
    iso = data["active"] == 1
    assert np.all(data["head_raise"][iso] == 0)  # head raising only under the anisotropic policy
    assert np.all(data["lift_gain"][ran & ~iso] == 1)  # lift amplification only under the isotropic one
    assert json.loads((out / "summary.json").read_text())["time_limit"] == 3.0


def test_an_episode_ends_when_the_snake_leaves_the_terrain(tmp_path):
    from snakenav.ground.generators import heightfield_to_mesh
    from snakenav.ground.mesh import save_obj

    path = tmp_path / "small.obj"
    save_obj(heightfield_to_mesh(np.zeros((31, 31)), x0=-1.5, y0=-1.5, dx=0.1, face_class="anisotropic"), path)
    # the tail at x = 0.3 m, heading +x, straight ahead (Phi' = 1/2) at full lift: the snake crawls
    # towards the edge at x = 1.5 m, away from its target behind it (so it cannot succeed)
    core = NavigationCore(1, TaskSpec(terrain=str(path), time_limit=40.0, tail=(0.3, 0.0), target_half_width=1.8))
    core.seed([0])
    core.reset(targets=np.array([[-1.2], [0.0]]))
    box = core.terrain_box
    assert box is not None and box[1] < core.model.ground.mesh.region[1]
    for k in range(40):
        _, _, term, trunc, infos = core.step(np.array([[1.0, 0.0]]))
        if term[0] or trunc[0]:
            break
    info = infos[0]
    assert term[0] and info.get("left_terrain") and not info["failed"] and not info["success"]
    assert core.com[0, 0] > box[1]


def test_court_trace_on_a_terrain_keeps_its_materials_and_records_the_reflexes(tmp_path):
    """The combined controller's trace on a two-material mesh: the ground under the snake is the
    faces' class (x < 0 isotropic, else anisotropic; court I would make the start anisotropic and
    x = 1.5 m isotropic), and the reflex inputs are recorded per period."""
    from snakenav.ground.generators import heightfield_to_mesh
    from snakenav.ground.mesh import save_obj

    path = tmp_path / "two.obj"
    x = np.arange(61) * 0.1 - 3.0
    cls = np.where(np.add.outer(np.zeros(60), x[:-1] + 0.05) < 0.0, "isotropic", "anisotropic")
    save_obj(heightfield_to_mesh(np.zeros((61, 61)), x0=-3.0, y0=-3.0, dx=0.1, class_map=cls), path)
    out = tmp_path / "trace"
    assert main(["court-trace", "--policy", "combined", "--terrain", str(path), "--tail", "-1.8", "0",
                 "--target", "1.5", "1.5", "--half-width", "2.5", "--time", "3", "--out", str(out)]) == 0
    d = np.load(out / "trace.npz")
    assert set(np.unique(d["ground"])) == {"isotropic"}  # the snake lies on the faces' sand, x < 0
    assert d["head_raise"].shape == d["lift_gain"].shape == (3,) and np.all(d["lift_gain"] >= 1)
    s = json.loads((out / "trace.json").read_text())
    assert s["terrain"] == str(path) and s["threshold_H_s_N"] == pytest.approx(s["thresholds_N"]["H_s"])


def test_reach_records_which_guard_flagged_a_snake(tmp_path):
    """targets.csv names the blow-up guard of each failed snake (empty for the others) and the
    summary counts them; every engine guard has a short name."""
    import csv

    from snakenav.rl.evaluation import FAIL_TAGS, _fail_codes
    from snakenav.rod.engine import FAIL_NAMES

    assert set(_fail_codes().values()) == set(FAIL_NAMES) == set(FAIL_TAGS)
    assert all(FAIL_TAGS[c] for c in FAIL_NAMES if c != 0)
    out = tmp_path / "r"
    assert main(["reach", "--policy", "steer", "--grid", "2", "--time", "2", "--out", str(out), "--no-progress"]) == 0
    with open(out / "targets.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert all(r["fail_reason"] == ("" if r["failed"] == "False" else r["fail_reason"]) for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert sum(summary["failed_by_reason"].values()) == summary["n_failed"]
    assert np.load(out / "reach.npz")["fail_code"].shape == (4,)
