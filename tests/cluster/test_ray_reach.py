"""``snakenav reach --ray``: on a Ray instance started here (``ray.init(num_cpus=2)``) a reach gives
the local run's files bit for bit, also when a worker process dies in the middle of a chunk;
an unreachable cluster, a bad address and a missing Ray are one-line errors that write nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("stable_baselines3")

from snakenav.cli import main  # noqa: E402
from snakenav.cluster import Cluster, RaySpec, cluster_session  # noqa: E402
from snakenav.rl.policies import load_controller  # noqa: E402
from snakenav.rl.reach import ReachConfig, run_reach  # noqa: E402

# 25 targets in 7 chunks of 4 for 3 s (3 periods); a success radius of 1.6 L lets the targets
# near the start finish early, so that snakes leave their batches as in a real run
ARGS = ["reach", "--policy", "anisotropic", "--grid", "5", "--time", "3", "--chunk", "4", "--success-radius", "1.6",
        "--no-progress"]


@pytest.fixture(scope="module")
def cluster():
    """A two-CPU Ray instance for this module; the commands use it instead of starting their own."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the test's controller, by value
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach") / "local"
    assert main([*ARGS, "--out", str(out)]) == 0
    return out


def _arrays(folder: Path) -> dict[str, np.ndarray]:
    with np.load(folder / "reach.npz") as data:
        return {k: data[k] for k in data.files}


def _same_arrays(a: Path, b: Path) -> None:
    x, y = _arrays(a), _arrays(b)
    assert set(x) == set(y)
    for k in x:
        assert np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind == "f"), k


@pytest.mark.slow
def test_reach_on_ray_equals_the_local_run_and_resumes(cluster, local_run, tmp_path):
    out = tmp_path / "ray"
    assert main([*ARGS, "--ray", "--out", str(out)]) == 0  # --ray alone: local (here: the running instance)
    assert (out / "targets.csv").read_bytes() == (local_run / "targets.csv").read_bytes()
    _same_arrays(out, local_run)
    rows = (out / "targets.csv").read_text().splitlines()[1:]
    success = [r.split(",")[8] for r in rows]
    assert "True" in success and "False" in success  # some snakes left their batch early
    assert sorted(p.name for p in (out / "chunks").glob("chunk-*.npz")) == [f"chunk-{c:04d}.npz" for c in range(7)]
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["ray"] == {"address": "local", "cpus": 1, "retries": 3}
    # a rerun resumes from the chunks the driver saved, and so does a local run of the same folder
    (out / "chunks" / "chunk-0003.npz").unlink()
    assert main([*ARGS, "--ray", "local", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["resumed"] is True
    assert (out / "targets.csv").read_bytes() == (local_run / "targets.csv").read_bytes()
    assert main([*ARGS, "--out", str(out)]) == 0
    assert (out / "targets.csv").read_bytes() == (local_run / "targets.csv").read_bytes()


class _DiesOnce:
    """The shipped anisotropic policy, except that the first Ray worker to reach period 2 of a
    chunk kills its own process (once for the whole run: a marker file says it happened)."""

    def __init__(self, marker: Path):
        self.inner, self.marker, self.driver = load_controller("anisotropic"), str(marker), os.getpid()
        self.name, self.meta, self.actions = "dies-once", self.inner.meta, self.inner.actions

    def start(self, n):
        return self.inner.start(n)

    def restart(self, idx):
        return self.inner.restart(idx)

    def keep(self, idx):
        return self.inner.keep(idx)

    def decide(self, sensed):
        if os.getpid() != self.driver and int(sensed.step.min()) >= 2 and not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os._exit(1)  # as a killed worker or a lost node: no exception, no cleanup
        return self.inner.decide(sensed)


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_the_result_is_unchanged(cluster, local_run, tmp_path):
    marker = tmp_path / "died"
    out = tmp_path / "killed"
    run_reach(ReachConfig(policy="x", grid=5, time=3.0, chunk=4, success_radius=1.6, out=str(out), progress=False,
                          ray=RaySpec("local")), controller=_DiesOnce(marker))
    assert marker.is_file() and int(marker.read_text()) != os.getpid()  # a worker did die
    assert (out / "targets.csv").read_bytes() == (local_run / "targets.csv").read_bytes()
    _same_arrays(out, local_run)


def _count_to(n: int, lower: int, bar=None):
    """A toy task: n units of progress, then the total lowered by ``lower`` (as a finished snake does)."""
    for _ in range(n):
        bar.update(1)
    bar.total -= lower
    bar.refresh()
    return n


def test_one_progress_bar_adds_up_every_task(cluster):
    class Bar:
        n, total = 0.0, 100.0

        def refresh(self):
            pass

    bar, got = Bar(), {}
    Cluster(ray, RaySpec("local")).map(_count_to, {}, [(k, {"n": 10 + k, "lower": 5}, 20.0) for k in range(5)],
                                       got.__setitem__, bar=bar)
    assert got == {k: 10 + k for k in range(5)}
    assert bar.n == sum(10 + k for k in range(5)) and bar.total == 100.0 - 5 * 5


@pytest.mark.slow
def test_unreachable_cluster_is_one_line_and_writes_nothing(tmp_path):
    import time

    out = tmp_path / "never"
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "snakenav", *ARGS, "--ray", "127.0.0.1:9", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert time.monotonic() - t0 < 30.0  # nothing listens there: the refusal is prompt, not a long retry
    assert done.returncode == 2
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert lines[-1].startswith("snakenav reach: error: cannot reach the Ray cluster at '127.0.0.1:9'"), done.stderr
    assert "ray start --head" in lines[-1]
    assert not out.exists()


def test_bad_addresses_and_a_missing_ray_are_clear_errors(tmp_path, capsys, monkeypatch):
    for bad in ("nowhere", "host:99999", "http://h:1"):
        with pytest.raises(SystemExit) as exc:
            main([*ARGS, "--ray", bad, "--out", str(tmp_path / "bad")])
        assert exc.value.code == 2
        assert f"--ray must be 'local'" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(SystemExit):
        main([*ARGS, "--ray", "--out", str(tmp_path / "none")])
    err = capsys.readouterr().err.strip()
    assert err.startswith("snakenav reach: error: --ray needs Ray") and "pip install -e '.[ray]'" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "none").exists()
    with cluster_session(RaySpec(), "reach") as none:  # no --ray: no Ray at all
        assert none is None


@pytest.mark.slow
def test_reproduce_on_ray_writes_the_stage_folders_of_a_local_run(cluster, tmp_path):
    """A whole stage (court-I-trace) as one Ray task, a reach stage with its chunks on Ray."""
    only = ["reproduce", "--scale", "smoke", "--only", "court-I-trace", "flat-anisotropic"]
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert main([*only, "--out", str(local)]) == 0
    assert main([*only, "--ray", "--out", str(remote)]) == 0
    assert (remote / "flat-anisotropic" / "targets.csv").read_bytes() == \
        (local / "flat-anisotropic" / "targets.csv").read_bytes()
    trace = {p.name for p in (remote / "court-I-trace").iterdir()}
    assert trace == {p.name for p in (local / "court-I-trace").iterdir()} - {".snakenav.lock"}
    assert (remote / "court-I-trace" / "trace.json").read_bytes() == (local / "court-I-trace" / "trace.json").read_bytes()
    with np.load(remote / "court-I-trace" / "trace.npz") as a, np.load(local / "court-I-trace" / "trace.npz") as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    from snakenav.run_folders import read_config, run_is_complete

    config = json.loads((remote / "court-I-trace" / "config.json").read_text())
    local_config = json.loads((local / "court-I-trace" / "config.json").read_text())
    # not the worker's scratch folder: the folder itself, recorded as a local run records it
    assert config["config"]["out"] == local_config["config"]["out"] == "."
    assert config["relative_paths"] == local_config["relative_paths"]
    assert read_config(remote / "court-I-trace")["config"]["out"] == str(remote / "court-I-trace")
    assert run_is_complete(remote / "court-I-trace") and (remote / "report.md").is_file()
    assert main([*only, "--ray", "--out", str(remote)]) == 0  # finished stages are not redone
