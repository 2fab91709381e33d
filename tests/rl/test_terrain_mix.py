"""`snakenav train --terrains SPEC`: the spec and its refusals, the world sampler's weights and
seeds, random courts, start poses on every world (never off it, never inside a mesh), the cache of
generated terrains, the mixed VecEnv, and a tiny mixed training that resumes bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from snakenav.config import SnakeSpec
from snakenav.ground.generators import asphalt, heightfield_to_mesh
from snakenav.ground.mesh import save_obj
from snakenav.ground.terrain import surface_heights
from snakenav.ground.terrain_cache import cache_key, cached_terrain
from snakenav.rl.mix_env import MixVecEnv
from snakenav.rl.navigation import NavigationCore
from snakenav.rl.terrain_mix import (
    DEFAULT_SEEDS,
    TerrainMix,
    TerrainSpecError,
    parse_terrains,
    random_court,
)

L = SnakeSpec().length
R = SnakeSpec().radius


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "terrain-cache"
    monkeypatch.setenv("SNAKENAV_TERRAIN_CACHE", str(folder))
    return folder


@pytest.fixture(scope="module")
def bumpy_obj(tmp_path_factory):
    """A 5 L x 5 L bumpy height field (bumps of 2-4 R) as an OBJ file."""
    n, dx = 101, 5 * L / 100
    x = -2.5 * L + dx * np.arange(n)
    gx, gy = np.meshgrid(x, x)
    z = 3 * R * np.sin(gx / (0.3 * L)) * np.cos(gy / (0.4 * L)) + 0.02 * gx
    path = tmp_path_factory.mktemp("mesh") / "bumpy.obj"
    save_obj(heightfield_to_mesh(z, x[0], x[0], dx, source="bumpy"), path)
    return path


# ---- the spec --------------------------------------------------------------------------------
def test_spec_entries_weights_and_seeds(bumpy_obj):
    e = parse_terrains(f"anisotropic=2, isotropic, courts:100-109=0.5, asphalt:100+105=3, mesh:{bumpy_obj}=1")
    assert [x.kind for x in e] == ["anisotropic", "isotropic", "courts", "asphalt", "mesh"]
    assert [x.weight for x in e] == [2.0, 1.0, 0.5, 3.0, 1.0]
    assert e[2].seeds == tuple(range(100, 110)) and e[3].seeds == (100, 105) and e[4].path == str(bumpy_obj)
    assert parse_terrains("gravel-sand")[0].seeds == tuple(DEFAULT_SEEDS["gravel-sand"])
    assert parse_terrains("mars=2")[0].seeds == tuple(DEFAULT_SEEDS["mars"]) == (100, 101, 102, 103)


@pytest.mark.parametrize("spec, match", [
    ("lava=1", "unknown kind 'lava'"),
    ("anisotropic=-1", "a weight must be a finite number >= 0"),
    ("anisotropic=heavy", "the weight 'heavy' is not a number"),
    ("mesh:/no/such/file.obj", "no mesh file"),
    ("asphalt:3", "seed 3 is an evaluation seed"),
    ("mars:1", "seed 1 is an evaluation seed"),
    ("courts:50-150", "seed 50 is an evaluation seed"),
    ("court-I", "evaluation layouts"),
    ("anisotropic=0,isotropic=0", "every weight is 0"),
    ("asphalt:abc", r"seeds must be A-B or A\+B\+C"),
    ("anisotropic,,isotropic", "an empty item"),
    ("isotropic:3", "takes no argument"),
    ("courts:100-110,courts:100-110", "given twice"),
])
def test_bad_specs_name_the_bad_item(spec, match):
    with pytest.raises(TerrainSpecError, match=match):
        parse_terrains(spec)


@pytest.mark.parametrize("argv, match", [
    (["--terrains", "lava"], "unknown kind 'lava'"),
    (["--terrains", "anisotropic=-2"], "a weight must be a finite number >= 0"),
    (["--terrains", "mesh:/no/such.obj"], "no mesh file"),
    (["--terrains", "asphalt:1"], "seed 1 is an evaluation seed"),
    (["--terrains", "anisotropic", "--friction", "isotropic"], "--friction cannot be given with it"),
    (["--terrains", "anisotropic", "--n-envs", "6", "--group-size", "4"], "--group-size 4 must divide"),
])
def test_bad_terrains_options_get_one_line(tmp_path, capsys, argv, match):
    from snakenav.cli import main

    try:
        rc = main(["train", "--algo", "sac", *argv, "--total-steps", "8", "--no-progress", "--out",
                   str(tmp_path / "x")])
    except SystemExit as exc:  # a config's refusal, through argparse
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and match in err[-1], err
    assert not (tmp_path / "x").exists()


# ---- sampling --------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_sampler_honours_the_weights(seed):
    mix = TerrainMix("anisotropic=1,isotropic=3,courts:100-199=4")
    rng = np.random.default_rng(seed)
    kinds = [mix.sample(rng).kind for _ in range(4000)]
    for kind, p in (("anisotropic", 1 / 8), ("isotropic", 3 / 8), ("courts", 4 / 8)):
        share = kinds.count(kind) / len(kinds)
        assert abs(share - p) < 4 * math.sqrt(p * (1 - p) / len(kinds)), (kind, share)
    courts = [w.seed for w in (mix.sample(rng) for _ in range(2000)) if w.kind == "courts"]
    assert set(courts) <= set(range(100, 200)) and len(set(courts)) > 90  # every seed drawn, uniformly enough


def test_a_seed_gives_the_same_worlds():
    mix = TerrainMix("anisotropic,isotropic,courts")

    def draw(seed):
        rng = np.random.default_rng(seed)
        return [mix.sample(rng).name for _ in range(30)]

    assert draw(7) == draw(7) and draw(7) != draw(8)


def test_random_courts_are_seeded_layouts_unlike_the_papers():
    a, b, c = random_court(100), random_court(100), random_court(101)
    assert a == b and a != c
    for seed in range(100, 140):
        fmap = random_court(seed)
        assert {m.name for m in fmap.materials} == {"anisotropic", "isotropic"}
        assert 1 <= len(fmap.regions) <= 3 and all(r.material != fmap.base for r in fmap.regions)


# ---- start poses -------------------------------------------------------------------------------
def _starts(mix, world, n=24, seed=0):
    core = NavigationCore(n, world.task, mix.snake, ground=mix.ground(world), start=mix.start(world))
    core.seed(range(seed, seed + n))
    core.reset()
    return core


@pytest.mark.parametrize("spec", ["anisotropic", "courts:100-120"])
def test_plane_episodes_start_on_the_court_with_random_poses(spec):
    mix = TerrainMix(spec)
    world = mix.sample(np.random.default_rng(3))
    core = _starts(mix, world)
    x = core.state.x
    h = world.task.target_half_width * L
    assert np.all(np.abs(x[:2]) <= h + 1e-9)
    headings = core._heading
    assert np.ptp(headings) > 2.0 and np.ptp(x[0, 0]) > L  # poses differ from episode to episode
    assert np.all(np.abs(core.target) <= h + 1e-9)
    assert np.all(core.dist >= world.task.success_radius * L)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mesh_episodes_start_on_the_mesh_never_inside_it(bumpy_obj, seed):
    mix = TerrainMix(f"mesh:{bumpy_obj}")
    world = mix.sample(np.random.default_rng(seed))
    core = _starts(mix, world, seed=100 * seed)
    x = core.state.x
    x0, x1, y0, y1 = mix.ground(world).mesh.region
    assert np.all((x[0] > x0 + 0.5 * L) & (x[0] < x1 - 0.5 * L) & (x[1] > y0 + 0.5 * L) & (x[1] < y1 - 0.5 * L))
    ground = mix.ground(world).mesh
    below = x[2] - surface_heights(ground, x[0], x[1])
    assert np.all(below >= R * (1 - 1e-6)), below.min() / R  # every node at least R above the surface
    sq = world.task.target_square(L)
    assert np.all((core.target[0] >= sq[0]) & (core.target[0] <= sq[1]))


@pytest.fixture(scope="module")
def spike():
    """A flat 6 m square with one vertex raised 0.3 m at (0.4, 1.0) m."""
    from snakenav.ground.grid import build_grid
    from snakenav.rod.model import Ground

    dx = 0.02  # one vertex of a coarser grid makes a cone the body can be laid over
    z = np.zeros((301, 301))
    z[int(round(4.0 / dx)), int(round(3.4 / dx))] = 0.3
    return Ground(mesh=build_grid(heightfield_to_mesh(z, x0=-3.0, y0=-3.0, dx=dx), margin=2 * R))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_start_pose_too_rough_to_lay_is_drawn_again(spike, seed):
    """A drawn start pose whose body cannot be laid straight (here across the spike) is drawn
    again from the slot's generator: the episodes start on the good poses only, the same ones
    for the same seed."""
    draws = []

    def start(rng):  # half the draws lie across the spike
        bad = rng.uniform() < 0.5
        draws.append(bad)
        return (np.array([0.0, 1.0]) if bad else np.array([-2.0, rng.uniform(-1.0, 1.0)])), 0.0

    tails = []
    for _ in range(2):
        core = NavigationCore(8, ground=spike, start=start)
        core.seed(100 * seed + np.arange(8))
        core.reset()
        tails.append(core.state.x[:2, 0].copy())
    assert any(draws) and not all(draws)  # some poses were refused, and drawn again
    assert np.allclose(tails[0][0], -2.0) and np.array_equal(tails[0], tails[1])


def test_a_sampler_that_never_draws_a_pose_that_can_be_laid_is_one_clear_error(spike, monkeypatch):
    from snakenav.rl import navigation
    from snakenav.rod.state import StartPoseError

    monkeypatch.setattr(navigation, "MAX_START_DRAWS", 5)
    core = NavigationCore(2, ground=spike, start=lambda rng: (np.array([0.0, 1.0]), 0.0))
    with pytest.raises(StartPoseError, match="none of 5 start poses drawn for slot 0"):
        core.reset()


# ---- the cache of generated terrains -----------------------------------------------------------
SMALL = {"size": 1.2, "resolution": 0.04}


def test_cache_reuses_a_terrain_and_rebuilds_on_new_parameters(cache):
    mesh, hit = cached_terrain("asphalt", 100, SMALL)
    assert not hit
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and files[0].stem == cache_key("asphalt", 100, SMALL)
    stamp = files[0].stat().st_mtime_ns
    again, hit = cached_terrain("asphalt", 100, SMALL)
    assert hit and files[0].stat().st_mtime_ns == stamp
    assert np.array_equal(again.vertices, mesh.vertices) and np.array_equal(again.faces, mesh.faces)
    direct = asphalt(100, **SMALL)
    assert np.array_equal(direct.vertices, mesh.vertices)  # the cached terrain is the generator's
    other, hit = cached_terrain("asphalt", 100, {**SMALL, "n_cracks": 3})
    assert not hit and len(list(cache.glob("*.npz"))) == 2
    assert not np.array_equal(other.vertices[:, 2], mesh.vertices[:, 2])
    assert cache_key("asphalt", 100, SMALL) != cache_key("asphalt", 101, SMALL)


def test_cache_rebuilds_a_damaged_file(cache):
    cached_terrain("asphalt", 100, SMALL)
    path = next(cache.glob("*.npz"))
    path.write_bytes(path.read_bytes()[:1000])  # truncated
    mesh, hit = cached_terrain("asphalt", 100, SMALL)
    assert not hit and mesh.n_faces > 0
    assert cached_terrain("asphalt", 100, SMALL)[1]


def test_cache_path_keeps_a_good_file_and_rebuilds_a_foreign_one(cache):
    from snakenav.ground.terrain_cache import cache_path

    path = cache_path("asphalt", 100, SMALL)
    assert path.is_file() and path.stem == cache_key("asphalt", 100, SMALL)
    stamp = path.stat().st_mtime_ns
    assert cache_path("asphalt", 100, SMALL) == path and path.stat().st_mtime_ns == stamp
    other = cache_path("asphalt", 101, SMALL)
    path.write_bytes(other.read_bytes())  # another terrain's file under this one's name
    assert cache_path("asphalt", 100, SMALL) == path and path.stat().st_mtime_ns != stamp
    mesh, hit = cached_terrain("asphalt", 100, SMALL)
    assert hit and np.array_equal(mesh.vertices, asphalt(100, **SMALL).vertices)


def test_a_cache_file_is_a_terrain_file(cache):
    from snakenav.ground.loading import MeshLoad

    mesh, _ = cached_terrain("asphalt", 100, SMALL)
    path = next(cache.glob("*.npz"))
    loaded = MeshLoad().load(str(path))
    assert np.allclose(loaded.vertices, mesh.vertices) and loaded.n_faces == mesh.n_faces


def test_bad_cache_requests_are_refused(cache):
    with pytest.raises(ValueError, match="unknown terrain generator"):
        cached_terrain("lava", 100)
    with pytest.raises(ValueError, match="no parameter 'bumpiness'"):
        cached_terrain("asphalt", 100, {"bumpiness": 1})
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        cached_terrain("asphalt", -1)


# ---- the mixed VecEnv --------------------------------------------------------------------------
def _rollout(env, steps=30, seed=0):
    rng = np.random.default_rng(seed)
    obs = [env.reset()]
    worlds, ends = [env.world_names()], []
    for _ in range(steps):
        o, r, d, infos = env.step(rng.uniform(-1, 1, (env.num_envs, 2)))
        obs.append(o)
        worlds.append(env.world_names())
        ends += [(i, info["episode"]["world"], info["TimeLimit.truncated"]) for i, info in enumerate(infos)
                 if "episode" in info]
    return np.array(obs), worlds, ends


def test_mixed_env_rotates_worlds_reproducibly():
    mix = TerrainMix("anisotropic,isotropic,courts:100-199")
    make = lambda seed: MixVecEnv(4, mix, seed=seed, group_size=2, rotate_episodes=0.25)  # noqa: E731
    a, b, c = _rollout(make(0)), _rollout(make(0)), _rollout(make(1))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]
    assert not np.array_equal(a[0], c[0])
    names = {n for step in a[1] for n in step}
    assert len(names) >= 3  # groups drew several worlds
    assert all(step[0] == step[1] and step[2] == step[3] for step in a[1])  # one world per group
    rotated = [e for e in a[2] if e[2]]
    assert rotated  # a rotation ends the group's episodes as truncated


def test_mixed_env_rotates_between_a_plane_and_a_mesh(bumpy_obj):
    mix = TerrainMix(f"anisotropic,mesh:{bumpy_obj}")
    env = MixVecEnv(4, mix, seed=3, group_size=2, rotate_episodes=0.1)
    obs, worlds, ends = _rollout(env, steps=24, seed=3)
    kinds = {n.split(":")[0] for step in worlds for n in step}
    assert kinds == {"anisotropic", "mesh"} and np.all(np.isfinite(obs))
    assert all(not e[2] or e[1] in {n for step in worlds for n in step} for e in ends)


def test_mixed_env_refuses_a_group_size_that_does_not_divide():
    with pytest.raises(ValueError, match="group_size must be a positive divisor"):
        MixVecEnv(6, TerrainMix("anisotropic"), group_size=4)


# ---- training across terrains ------------------------------------------------------------------
pytest.importorskip("stable_baselines3")


def _config(out, total, **kw):
    from snakenav.rl.train import TrainConfig

    small = dict(algo="sac", n_envs=4, group_size=2, batch_size=16, learning_starts=16, net_arch=(16, 16),
                 buffer_size=1000, checkpoint_every=32, eval_every=0, progress=False, total_steps=total,
                 out=str(out), seed=0, terrains="anisotropic,isotropic,courts:100-199", rotate_episodes=0.5)
    small.update(kw)
    return TrainConfig(**small)


def test_training_across_terrains_resumes_bit_for_bit(tmp_path):
    import json

    from safetensors.numpy import load_file

    from snakenav.rl.checkpoint_files import read_checkpoint_files
    from snakenav.rl.policies import load_trained
    from snakenav.rl.train import resume_train, run_train
    from snakenav.rl.train_monitor import eval_rows

    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    run_train(_config(straight, 96))
    run_train(_config(resumed, 32, eval_grid=1))
    # the resume also evaluates on a new schedule: evaluating draws nothing the training draws
    resume_train(resumed, total_steps=96, progress=False, eval_every=32)
    assert [r["step"] for r in eval_rows(resumed)] == [64, 96] and not eval_rows(straight)
    lines = [json.loads(ln) for ln in (resumed / "wall_time.jsonl").read_text().splitlines()]
    assert lines[-1]["final"] and lines[-1]["eval_every"] == 32 and lines[0]["eval_every"] == 0
    with pytest.raises(ValueError, match="eval_every must be an integer >= 0, got -1"):
        resume_train(resumed, total_steps=128, progress=False, eval_every=-1)
    a, b = straight / "checkpoints" / "step-000000096", resumed / "checkpoints" / "step-000000096"
    for name in ("policy.safetensors", "critic.safetensors"):
        ta, tb = load_file(str(a / name)), load_file(str(b / name))
        assert all(np.array_equal(ta[k], tb[k]) for k in ta), name
    ra, rb = read_checkpoint_files(a, False)["replay"], read_checkpoint_files(b, False)["replay"]
    assert all(np.array_equal(ra[k], rb[k]) for k in ra)
    meta = load_trained(straight / "policy.zip")[1]
    assert meta["terrains"]["spec"] == "anisotropic,isotropic,courts:100-199"
    assert {w["kind"] for w in meta["terrains"]["worlds"]} == {"anisotropic", "isotropic", "courts"}
    assert meta["task"]["remap"] == "anisotropic"


def test_a_resume_can_change_the_mix_and_the_next_resume_keeps_it(tmp_path):
    """A curriculum stage: ``train --resume RUN --terrains SPEC`` draws the worlds from the new mix
    (its evaluation scores the new kinds only), records it per segment and in the policy's
    history; a later resume without --terrains goes on with it; a one-task run refuses it."""
    import json

    from snakenav.rl.checkpoint_files import CheckpointError
    from snakenav.rl.policies import load_trained
    from snakenav.rl.ship import ship
    from snakenav.rl.train import resume_train, run_train
    from snakenav.rl.train_monitor import eval_rows

    run = tmp_path / "run"
    run_train(_config(run, 32, eval_every=32, eval_grid=1, terrains="anisotropic,courts:100-199"))
    resume_train(run, total_steps=64, progress=False, terrains="isotropic=3,courts:100-199")
    resume_train(run, total_steps=96, progress=False)
    rows = eval_rows(run)
    assert [r["step"] for r in rows] == [32, 64, 96]
    assert "success_anisotropic" in rows[0] and "success_isotropic" not in rows[0]
    assert all("success_isotropic" in r and "success_anisotropic" not in r for r in rows[1:])
    lines = [json.loads(ln) for ln in (run / "wall_time.jsonl").read_text().splitlines()]
    assert [ln["terrains"] for ln in lines if ln["final"]] == [
        "anisotropic,courts:100-199", "isotropic=3,courts:100-199", "isotropic=3,courts:100-199"]
    assert all(ln["eval_every"] == 32 for ln in lines)  # the schedule goes on too
    meta = load_trained(run / "policy.zip")[1]
    assert meta["terrains"]["spec"] == "isotropic=3,courts:100-199"
    assert [w["share"] for w in meta["terrains"]["worlds"]] == [0.75, 0.25]
    assert meta["terrains_history"] == [{"from_step": 0, "spec": "anisotropic,courts:100-199"},
                                        {"from_step": 32, "spec": "isotropic=3,courts:100-199"}]
    card = ship(run, "nav", dest=tmp_path / "policies", final=True).with_suffix(".md").read_text()
    assert ("Curriculum (`snakenav train --resume RUN --terrains SPEC`): steps 0 on: `--terrains "
            "anisotropic,courts:100-199`; steps 32 on: `--terrains isotropic=3,courts:100-199`.") in card
    assert "| isotropic | 3 | 75.0 % |  |" in card
    assert "- steps 32 to 64: " in card and ", worlds from `--terrains isotropic=3,courts:100-199`)" in card
    assert card.count("worlds from `--terrains") == 1  # the third segment changed nothing
    # shipped --final: the held-out success per kind is the final step's evaluation (the last stage's kinds)
    line = next(ln for ln in card.splitlines() if ln.startswith("Held-out success per kind"))
    assert line == (f"Held-out success per kind at the run's evaluation at step 96 (mean actions): "
                    f"courts {100 * rows[-1]['success_courts']:.1f} %, isotropic {100 * rows[-1]['success_isotropic']:.1f} %.")
    with pytest.raises(ValueError, match="unknown kind 'lava'"):
        resume_train(run, total_steps=128, progress=False, terrains="lava")
    with pytest.raises(ValueError, match="seed 1 is an evaluation seed"):
        resume_train(run, total_steps=128, progress=False, terrains="asphalt:1")
    single = tmp_path / "single"
    run_train(_config(single, 32, terrains=None))
    with pytest.raises(CheckpointError, match="only a run trained with --terrains can change its worlds"):
        resume_train(single, total_steps=64, progress=False, terrains="anisotropic")


@pytest.mark.slow
def test_training_across_terrains_evaluates_each_kind_on_its_held_out_world(tmp_path):
    from snakenav.rl.train import run_train
    from snakenav.rl.train_monitor import eval_rows

    run_train(_config(tmp_path / "run", 48, eval_every=48, eval_grid=2, terrains="anisotropic,courts:100-199"))
    rows = eval_rows(tmp_path / "run")
    assert [r["step"] for r in rows] == [48]
    assert {"success_anisotropic", "success_courts"} <= set(rows[0])
    assert rows[0]["n_targets"] == 2 * 4
    assert rows[0]["success_rate"] == pytest.approx((rows[0]["success_anisotropic"] + rows[0]["success_courts"]) / 2)
    # the model card of a policy trained across worlds gives its mix and the held-out success per kind
    from snakenav.rl.ship import ship

    card = ship(tmp_path / "run", "nav", dest=tmp_path / "policies").with_suffix(".md").read_text()
    assert "across the worlds of `--terrains anisotropic,courts:100-199`" in card
    assert "| courts | 1 | 50.0 % | 100-199 |" in card and "| anisotropic | 1 | 50.0 % |  |" in card
    assert "- steps 0 to 48: " in card and "(finished, evaluations every 48 steps)" in card
    assert (f"(mean actions): anisotropic {100 * rows[0]['success_anisotropic']:.1f} %, "
            f"courts {100 * rows[0]['success_courts']:.1f} %.\n") in card  # the kinds only: no mean, no live actor


def test_evaluation_worlds_are_held_out(cache):
    mix = TerrainMix("anisotropic,courts,asphalt:100+101,mars")
    with pytest.MonkeyPatch.context() as mp:  # the held-out asphalt at a small size, not generated in full here
        import snakenav.rl.terrain_mix as tm

        mp.setattr(tm, "cache_path", lambda kind, seed: f"{kind}-seed{seed}.npz")
        tasks = mix.evaluation_tasks()
    assert tasks["anisotropic"].friction == "anisotropic" and tasks["courts"].friction == "court-I"
    assert tasks["asphalt"].terrain == "asphalt-seed1.npz"
    assert tasks["mars"].terrain == "mars-seed1.npz" and tasks["mars"].target_half_width == 2.5
    assert tasks["mars"].time_limit == 60.0 and tasks["mars"].tail == (0.0, 0.0)
    assert all(t.remap == "anisotropic" for t in tasks.values())
