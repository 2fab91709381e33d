"""Soak test: reach, simulate and training back to back in one long-lived process, memory sampled.

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/soak.py --minutes 30 --out /tmp/soak-out
        [--warmup-minutes 3] [--max-growth 5] [--sample-every 5]
        [--reach-grid 3] [--reach-time 10] [--reach-chunk 3] [--reach-policy anisotropic]
        [--sim-snakes 8] [--sim-time 5] [--train-steps 2048] [--train-envs 8] [--train-n-steps 256]
        [--tracemalloc] [--no-gc] [--tmp DIR]

One cycle is one unit of each kind of work, in this order, each through the library's Python
API (config dataclass + run function) into a fresh temporary folder that is deleted afterwards:

- ``reach``: ``run_reach`` of a shipped policy on an N x N target grid, written in chunks;
- ``simulate``: ``run_simulate`` of a batch of snakes (lift 1, phases spread over [0, 1));
- ``train``: ``run_train`` of PPO into a new run folder (checkpoints, model.zip, TensorBoard log).

Cycles are started until ``--minutes`` have passed (a cycle is not started when the mean
cycle so far would end past the deadline; at least two cycles after warm-up are always run).
The resident memory (VmRSS of /proc/self/status) and its peak (VmHWM), the open file
descriptors and the threads are sampled after every unit (after ``gc.collect()`` unless
``--no-gc``) and on a timer (a thread, every ``--sample-every`` s; it cannot sample while a
compiled call holds the GIL).

Warm-up ends with the first cycle that finishes at or after ``--warmup-minutes`` (at least the
first cycle: every kind of work has compiled and loaded its libraries once).  The growth is
the RSS after the last cycle against the RSS after the warm-up's last cycle (both samples
taken at the same point, right after the cycle's last unit), in percent; the per-kind RSS change
over each unit and the slope of the cycle-end RSS after warm-up are printed beside it.

Writes into ``--out``: ``soak.csv`` (elapsed_s, kind, rss_mib, hwm_mib, fds, threads, unit,
cycle, unit_s), ``soak.png`` (RSS against time, the work kinds marked) and ``summary.json``.
Exit status 0 if the growth is at most ``--max-growth`` percent, 1 if it is above, 3 if there
was no cycle after warm-up to compare.
"""

from __future__ import annotations

import os

os.environ["NUMBA_NUM_THREADS"] = "1"  # before numba is imported: one thread for everything
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import argparse  # noqa: E402
import csv  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ALL_KINDS = ("reach", "simulate", "train")
KINDS = ALL_KINDS  # the kinds of this run (--kinds), in cycle order
COLORS = {"reach": "tab:blue", "simulate": "tab:green", "train": "tab:red", "timer": "0.6", "start": "k"}
COLUMNS = ("elapsed_s", "kind", "rss_mib", "hwm_mib", "fds", "threads", "unit", "cycle", "unit_s")


def proc_status() -> dict[str, float]:
    """VmRSS and VmHWM [MiB] and the thread count of this process (/proc/self/status)."""
    out: dict[str, float] = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                out[key] = int(value.split()[0]) / 1024.0  # kB
            elif key == "Threads":
                out[key] = int(value)
    return out


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


class Sampler:
    """Rows of (elapsed, kind, rss, hwm, fds, threads, unit, cycle, unit_s); a timer thread adds 'timer' rows."""

    def __init__(self, every: float) -> None:
        self.t0 = time.perf_counter()
        self.rows: list[dict] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.every = every
        self.thread = threading.Thread(target=self._run, name="soak-sampler", daemon=True)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def sample(self, kind: str, unit: int = -1, cycle: int = -1, unit_s: float = float("nan")) -> dict:
        st = proc_status()
        row = {"elapsed_s": self.elapsed(), "kind": kind, "rss_mib": st["VmRSS"], "hwm_mib": st["VmHWM"],
               "fds": open_fds(), "threads": int(st["Threads"]), "unit": unit, "cycle": cycle, "unit_s": unit_s}
        with self.lock:
            self.rows.append(row)
        return row

    def _run(self) -> None:
        while not self.stop.wait(self.every):
            self.sample("timer")

    def start(self) -> None:
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=self.every + 1.0)


# ---- units of work ---------------------------------------------------------------------------
def unit_reach(a, out: Path) -> None:
    from snakenav.rl.reach import ReachConfig, run_reach

    run_reach(ReachConfig(policy=a.reach_policy, grid=a.reach_grid, time=a.reach_time, chunk=a.reach_chunk,
                          out=str(out), progress=False))


def unit_simulate(a, out: Path) -> None:
    from snakenav.experiments.simulate import SimulateConfig, run_simulate

    phases = tuple(i / a.sim_snakes for i in range(a.sim_snakes))
    run_simulate(SimulateConfig(lift=(1.0,), phase=phases, time=a.sim_time, out=str(out), progress=False))


def unit_train(a, out: Path) -> None:
    from snakenav.rl.train import TrainConfig, run_train

    rollout = a.train_envs * a.train_n_steps
    run_train(TrainConfig(algo="ppo", total_steps=a.train_steps, n_envs=a.train_envs, n_steps=a.train_n_steps,
                          batch_size=min(512, rollout), checkpoint_every=max(rollout, a.train_steps // 2),
                          torch_threads=1, seed=0, out=str(out), progress=False))


UNITS = {"reach": unit_reach, "simulate": unit_simulate, "train": unit_train}


def run_unit(kind: str, a, tmp_root: str | None) -> float:
    """One unit of ``kind`` into a fresh temporary folder, deleted afterwards; returns its wall time."""
    tmp = Path(tempfile.mkdtemp(prefix=f"soak-{kind}-", dir=tmp_root))
    t0 = time.perf_counter()
    try:
        UNITS[kind](a, tmp / "run")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return time.perf_counter() - t0


# ---- analysis --------------------------------------------------------------------------------
def analyse(rows: list[dict], warmup_s: float, n_cycles: int) -> dict:
    """Warm-up end, growth and per-kind RSS changes of the sampled rows."""
    ends = [r for r in rows if r["kind"] == KINDS[-1]]  # the last unit of each cycle
    units = [r for r in rows if r["kind"] in KINDS]
    warm = next((r for r in ends if r["elapsed_s"] >= warmup_s), None)
    out: dict = {"cycles": n_cycles, "units": {k: sum(1 for r in units if r["kind"] == k) for k in KINDS},
                 "elapsed_s": rows[-1]["elapsed_s"], "peak_rss_mib": max(r["hwm_mib"] for r in rows),
                 "max_sampled_rss_mib": max(r["rss_mib"] for r in rows),
                 "start_rss_mib": rows[0]["rss_mib"]}
    if warm is None or warm is ends[-1]:
        out["warmup_end_cycle"] = None if warm is None else warm["cycle"]
        return out
    last = ends[-1]
    after = [r for r in rows if r["elapsed_s"] > warm["elapsed_s"]]
    out.update({
        "warmup_end_cycle": warm["cycle"], "warmup_end_s": warm["elapsed_s"], "warmup_rss_mib": warm["rss_mib"],
        "end_cycle": last["cycle"], "end_s": last["elapsed_s"], "end_rss_mib": last["rss_mib"],
        "growth_pct": 100.0 * (last["rss_mib"] - warm["rss_mib"]) / warm["rss_mib"],
        "max_after_warmup_rss_mib": max(r["rss_mib"] for r in after),
        "max_after_warmup_pct": 100.0 * (max(r["rss_mib"] for r in after) - warm["rss_mib"]) / warm["rss_mib"],
        "fds_warmup_end": warm["fds"], "fds_end": last["fds"],
        "threads_warmup_end": warm["threads"], "threads_end": last["threads"],
    })
    cyc = [r for r in ends if r["elapsed_s"] >= warm["elapsed_s"]]
    if len(cyc) >= 3:  # least-squares slope of the cycle-end RSS after warm-up
        import numpy as np

        t = np.array([r["elapsed_s"] for r in cyc]) / 3600.0
        y = np.array([r["rss_mib"] for r in cyc])
        out["slope_mib_per_h"] = float(np.polyfit(t, y, 1)[0])
    # the RSS change over each unit (sample after it minus sample after the unit before), after warm-up
    per_kind: dict[str, list[float]] = {k: [] for k in KINDS}
    prev = None
    for r in units:
        if prev is not None and r["elapsed_s"] > warm["elapsed_s"]:
            per_kind[r["kind"]].append(r["rss_mib"] - prev["rss_mib"])
        prev = r
    out["per_kind_delta_mib"] = {k: {"sum": sum(v), "mean": sum(v) / len(v) if v else 0.0, "n": len(v)}
                                 for k, v in per_kind.items()}
    out["per_kind_unit_s"] = {k: sum(r["unit_s"] for r in units if r["kind"] == k) /
                              max(1, sum(1 for r in units if r["kind"] == k)) for k in KINDS}
    return out


def figure(rows: list[dict], summary: dict, path: Path, max_growth: float, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 4.6), constrained_layout=True)
    t = [r["elapsed_s"] / 60.0 for r in rows]
    ax.plot(t, [r["rss_mib"] for r in rows], color="0.35", lw=0.9, label="RSS (every sample)", zorder=1)
    ax.plot(t, [r["hwm_mib"] for r in rows], color="0.35", lw=0.8, ls=":", label="peak RSS (VmHWM)", zorder=1)
    for kind in KINDS:
        sel = [r for r in rows if r["kind"] == kind]
        ax.scatter([r["elapsed_s"] / 60.0 for r in sel], [r["rss_mib"] for r in sel], s=14, color=COLORS[kind],
                   label=f"after {kind} ({len(sel)})", zorder=3)
    if summary.get("warmup_rss_mib") is not None:
        w = summary["warmup_rss_mib"]
        ax.axvline(summary["warmup_end_s"] / 60.0, color="k", lw=0.8, ls="--")
        ax.axhline(w, color="k", lw=0.6, ls="--")
        ax.axhline(w * (1 + max_growth / 100.0), color="tab:red", lw=0.8, ls="--",
                   label=f"warm-up end RSS + {max_growth:g} %")
        ax.annotate(" warm-up end", (summary["warmup_end_s"] / 60.0, ax.get_ylim()[0]), va="bottom", fontsize=8)
        title += f": growth after warm-up {summary['growth_pct']:+.2f} %"
    ax.set_xlabel("elapsed [min]")
    ax.set_ylabel("resident memory [MiB]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                              capture_output=True, text=True, check=True).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def tracemalloc_diff(before, after, n: int = 15) -> list[str]:
    stats = after.compare_to(before, "lineno")
    return [str(s) for s in stats[:n]]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0, help="soak duration [min]")
    p.add_argument("--out", default="soak-out", help="folder for soak.csv, soak.png, summary.json")
    p.add_argument("--warmup-minutes", type=float, default=3.0,
                   help="warm-up ends with the first cycle finishing at or after this [min]")
    p.add_argument("--max-growth", type=float, default=5.0, help="exit 1 if RSS grows more after warm-up [%%]")
    p.add_argument("--sample-every", type=float, default=5.0, help="timer sampling interval [s]")
    p.add_argument("--reach-policy", default="anisotropic")
    p.add_argument("--reach-grid", type=int, default=3, help="N of the N x N target grid")
    p.add_argument("--reach-time", type=float, default=10.0, help="time limit per target [s]")
    p.add_argument("--reach-chunk", type=int, default=3, help="targets per reach chunk")
    p.add_argument("--sim-snakes", type=int, default=8)
    p.add_argument("--sim-time", type=float, default=5.0, help="simulated time [s]")
    p.add_argument("--train-steps", type=int, default=2048, help="PPO env-steps per training unit")
    p.add_argument("--train-envs", type=int, default=8)
    p.add_argument("--train-n-steps", type=int, default=256, help="steps per env per rollout")
    p.add_argument("--kinds", nargs="+", default=list(ALL_KINDS), choices=ALL_KINDS,
                   help="kinds of work in each cycle (for isolating a leak; the cycle ends after the last)")
    p.add_argument("--tmp", default=None, help="parent of the temporary run folders (default: the system's)")
    p.add_argument("--no-gc", action="store_true", help="sample without gc.collect() after each unit")
    p.add_argument("--tracemalloc", action="store_true",
                   help="trace Python allocations; print the largest growths between warm-up end and the end")
    a = p.parse_args()
    global KINDS
    KINDS = tuple(k for k in ALL_KINDS if k in a.kinds)

    import torch

    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.tracemalloc:
        import tracemalloc
        tracemalloc.start(10)
    sampler = Sampler(a.sample_every)
    sampler.sample("start")
    sampler.start()
    deadline = 60.0 * a.minutes
    warmup_s = 60.0 * a.warmup_minutes
    unit = cycle = 0
    cycle_times: list[float] = []
    warm_snap = None
    warm_done = False
    after_warm = 0
    try:
        while True:
            mean_cycle = sum(cycle_times) / len(cycle_times) if cycle_times else 0.0
            if cycle_times and sampler.elapsed() + mean_cycle > deadline and (warm_done and after_warm >= 2):
                break
            c0 = sampler.elapsed()
            for kind in KINDS:
                dt = run_unit(kind, a, a.tmp)
                if not a.no_gc:
                    gc.collect()
                r = sampler.sample(kind, unit=unit, cycle=cycle, unit_s=dt)
                print(f"[{r['elapsed_s']:7.1f} s] cycle {cycle:3d} {kind:8s} {dt:6.1f} s  rss {r['rss_mib']:7.1f} MiB"
                      f"  peak {r['hwm_mib']:7.1f} MiB  fds {r['fds']:3d}  threads {r['threads']:3d}", flush=True)
                unit += 1
            cycle_times.append(sampler.elapsed() - c0)
            if warm_done:
                after_warm += 1
            elif sampler.elapsed() >= warmup_s:
                warm_done = True
                print(f"warm-up ends after cycle {cycle}", flush=True)
                if a.tracemalloc:
                    warm_snap = tracemalloc.take_snapshot()
            cycle += 1
    finally:
        sampler.close()
    rows = sorted(sampler.rows, key=lambda r: r["elapsed_s"])
    with open(out / "soak.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.3f}" if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    summary = analyse(rows, warmup_s, cycle)
    summary.update({"commit": git_commit(), "python": sys.version.split()[0], "torch": torch.__version__,
                    "numba_threads": os.environ.get("NUMBA_NUM_THREADS"), "torch_threads": torch.get_num_threads(),
                    "kinds": list(KINDS), "max_growth_pct": a.max_growth, "gc_after_unit": not a.no_gc,
                    "args": vars(a)})
    import numba
    summary["numba"] = numba.__version__
    if a.tracemalloc and warm_snap is not None:
        import tracemalloc
        summary["tracemalloc_top"] = tracemalloc_diff(warm_snap, tracemalloc.take_snapshot())
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figure(rows, summary, out / "soak.png", a.max_growth,
           f"soak {summary['elapsed_s'] / 60:.0f} min, {cycle} cycles of {' + '.join(KINDS)}")

    print(f"\nsoak: {summary['elapsed_s'] / 60:.1f} min, {cycle} cycles, units {summary['units']}, "
          f"commit {summary['commit']}")
    print(f"peak RSS (VmHWM) {summary['peak_rss_mib']:.1f} MiB; start {summary['start_rss_mib']:.1f} MiB")
    if summary.get("growth_pct") is None:
        print("no cycle after warm-up: nothing to compare (run longer or lower --warmup-minutes)")
        return 3
    print(f"warm-up ended after cycle {summary['warmup_end_cycle']} at {summary['warmup_end_s']:.0f} s: "
          f"RSS {summary['warmup_rss_mib']:.1f} MiB; end (cycle {summary['end_cycle']}, {summary['end_s']:.0f} s): "
          f"RSS {summary['end_rss_mib']:.1f} MiB")
    print(f"growth after warm-up: {summary['growth_pct']:+.2f} % (limit {a.max_growth:g} %); highest sample after "
          f"warm-up {summary['max_after_warmup_rss_mib']:.1f} MiB ({summary['max_after_warmup_pct']:+.2f} %)"
          + (f"; slope {summary['slope_mib_per_h']:+.1f} MiB/h" if "slope_mib_per_h" in summary else ""))
    print(f"open fds {summary['fds_warmup_end']} -> {summary['fds_end']}, threads "
          f"{summary['threads_warmup_end']} -> {summary['threads_end']}")
    for k, d in summary["per_kind_delta_mib"].items():
        print(f"  {k:8s} RSS change over its units after warm-up: sum {d['sum']:+.1f} MiB, mean {d['mean']:+.2f} MiB "
              f"(n = {d['n']}); mean unit {summary['per_kind_unit_s'][k]:.1f} s")
    for line in summary.get("tracemalloc_top", []):
        print("  " + line)
    print(f"wrote {out / 'soak.csv'}, {out / 'soak.png'}, {out / 'summary.json'}")
    return 0 if summary["growth_pct"] <= a.max_growth else 1


if __name__ == "__main__":
    sys.exit(main())
