"""Learning curves of `snakenav train`, side by side on one machine: held-out reach success
(mean actions, the evaluation grid of `--eval-grid`) against env-steps and against wall time,
per learner, seed and ground.

    python benchmarks/learning_curves.py --out runs/curves                       # the full set
    python benchmarks/learning_curves.py --out runs/curves --algos sac --seeds 0 --frictions isotropic
    python benchmarks/learning_curves.py --out runs/curves --algos sac sac+FLAG --steps 16000   # with and without --FLAG
    python benchmarks/learning_curves.py --out runs/curves --plot-only --figure docs/img/learning-curves.png
    (with --plot-only, --steps cuts the curves at that step: longer runs can be drawn beside shorter ones)
    python benchmarks/learning_curves.py --out runs/nav --algos sac --frictions navigator \
        --terrains "anisotropic,isotropic,courts,asphalt=2,gravel-sand=2"    # the navigator, per world kind

Each run is one `snakenav train` process (one PyTorch and one numba thread, `--jobs` at a
time); a run folder that is already complete is skipped and an interrupted one is resumed, so
the script can be stopped and started again.  PPO runs with 16 snakes and rollouts of 16 x 128
steps here (the paper's 64 x 256 rollout is larger than the budgets compared); SAC and TQC with
their `snakenav train` defaults.  `summary.json` holds, per learner and ground, for each seed:
the steps and wall time to the first evaluation at or above `--quality`, the best success,
the last success and the largest drop below the best after first reaching 95 %.  The ground
``navigator`` trains across the worlds of ``--terrains`` (``snakenav train --terrains``); its
curves are the held-out success of each world kind (the ``success_<kind>`` columns of eval.csv).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from snakenav.rl.terrain_mix import HELD_OUT_WORLDS
from snakenav.rl.train_monitor import kind_success

PPO_CURVE = ["--n-envs", "16", "--n-steps", "128", "--batch-size", "512"]
NAVIGATOR = "navigator"


def run_name(algo: str, friction: str, seed: int) -> str:
    return f"{algo}-{friction}-s{seed}"


def learner(algo: str) -> tuple[str, list[str]]:
    """(``snakenav train --algo``, its extra flags) of a learner token: ``sac``, or a variant
    ``sac+FLAG`` (SAC with ``--FLAG``; each ``+FLAG`` adds one)."""
    base, *flags = algo.split("+")
    return base, [f"--{f}" for f in flags]


def train(out: Path, algo: str, friction: str, seed: int, steps: int, eval_every: int, eval_grid: int,
          extra: list[str], terrains: str | None = None) -> tuple[str, int]:
    folder = out / run_name(algo, friction, seed)
    if (folder / "policy.zip").is_file():  # complete
        return folder.name, 0
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    base = [sys.executable, "-m", "snakenav.cli", "train"]
    if (folder / "checkpoints").is_dir():
        cmd = base + ["--resume", str(folder), "--no-progress"]
    else:
        ground = ["--terrains", terrains] if friction == NAVIGATOR else ["--friction", friction]
        name, flags = learner(algo)
        cmd = base + ["--algo", name, *flags, *ground, "--seed", str(seed), "--total-steps", str(steps),
                      "--eval-every", str(eval_every), "--eval-grid", str(eval_grid),
                      "--checkpoint-every", str(max(eval_every, steps // 5)), "--no-progress", "--out", str(folder),
                      *(PPO_CURVE if name == "ppo" else []), *extra]
    with (out / f"{folder.name}.log").open("a") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    return folder.name, rc


def curve(folder: Path) -> list[dict[str, float]]:
    """(step, success, wall) rows: the evaluation's success and the training wall time (the
    segments' steps/s, evaluations included) at that step."""
    path = folder / "eval.csv"
    if not path.is_file():
        return []
    rows = list(csv.DictReader(path.open()))
    segs = []
    if (folder / "wall_time.jsonl").is_file():
        for line in (folder / "wall_time.jsonl").read_text().splitlines():
            try:
                segs.append(json.loads(line))
            except ValueError:
                continue
    pts = sorted((int(d["steps_done"]), float(d["wall_s"]), int(d["segment_start"])) for d in segs)
    out = []
    for r in rows:
        step = int(r["step"])  # wall time at this step: the checkpoints' cumulative wall times, interpolated
        kinds = kind_success(r)
        live = r.get("success_live")  # --policy-ema: the live actor beside the average
        out.append({"step": step, "success": float(r["success_rate"]), "wall_s": _wall_at(pts, step), "kinds": kinds,
                    **({"live": float(live)} if live not in ("", None) else {})})
    return out


def _wall_at(pts, step: int) -> float:
    """Cumulative wall seconds at ``step`` from the (steps_done, segment wall, segment start) lines."""
    total = 0.0
    by_segment: dict[int, list[tuple[int, float]]] = {}
    for done, wall, start in pts:
        by_segment.setdefault(start, []).append((done, wall))
    for start in sorted(by_segment):
        line = [(start, 0.0)] + sorted(by_segment[start])
        for (s0, w0), (s1, w1) in zip(line, line[1:]):
            if s0 <= step <= s1 and s1 > s0:
                return total + w0 + (w1 - w0) * (step - s0) / (s1 - s0)
        total += line[-1][1]
    return total


def max_drop_after_95(values: list[float]) -> float | None:
    """The largest fall below the best so far after the first value at or above 95 % (None: never there)."""
    at95 = next((i for i, v in enumerate(values) if v >= 0.95), None)
    if at95 is None:
        return None
    run_best, drop = 0.0, 0.0
    for v in values[at95:]:
        run_best = max(run_best, v)
        drop = max(drop, run_best - v)
    return drop


def summarise(rows: list[dict[str, float]], quality: float) -> dict[str, float | None]:
    if not rows:
        return {}
    best = max(r["success"] for r in rows)
    first = next((r for r in rows if r["success"] >= quality), None)
    out = {"steps_to_quality": None if first is None else first["step"],
           "wall_s_to_quality": None if first is None else round(first["wall_s"], 1),
           "best": best, "last": rows[-1]["success"], "last_step": rows[-1]["step"],
           "max_drop_after_95": max_drop_after_95([r["success"] for r in rows])}
    if all("live" in r for r in rows):  # --policy-ema runs: the live actor's curve too
        out["max_drop_after_95_live"] = max_drop_after_95([r["live"] for r in rows])
    return out


def plot(out: Path, algos, frictions, seeds, figure: Path, max_step: int | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    colors = {"ppo": "tab:blue", "sac": "tab:orange", "tqc": "tab:green"}
    fig, axes = plt.subplots(2, len(frictions), figsize=(5.5 * len(frictions), 7), squeeze=False)
    for j, fr in enumerate(frictions):
        for algo in algos:
            labelled = False
            for seed in seeds:
                rows = [r for r in curve(out / run_name(algo, fr, seed)) if max_step is None or r["step"] <= max_step]
                if not rows:
                    continue
                k, labelled = int(labelled), True  # the first seed plotted names the learner
                if fr == NAVIGATOR:  # one line per world kind
                    for c, kind in enumerate(sorted({kd for r in rows for kd in r["kinds"]})):  # a curriculum may change them
                        kw = dict(color=f"C{c}", alpha=0.8, lw=1.2,
                                  label=f"{algo.upper()} {HELD_OUT_WORLDS.get(kind, kind)}" if k == 0 else None)
                        ys = [100 * r["kinds"].get(kind, float("nan")) for r in rows]
                        axes[0, j].plot([r["step"] for r in rows], ys, **kw)
                        axes[1, j].plot([r["wall_s"] / 60 for r in rows], ys, **kw)
                    continue
                base, flags = learner(algo)
                averaged = all("live" in r for r in rows)  # --policy-ema: the average, and the live actor below
                kw = dict(color=colors.get(base), alpha=0.8, lw=1.2, ls="--" if flags else "-",
                          label=(algo.upper() + (" policy average" if averaged else "")) if k == 0 else None)
                axes[0, j].plot([r["step"] for r in rows], [100 * r["success"] for r in rows], **kw)
                axes[1, j].plot([r["wall_s"] / 60 for r in rows], [100 * r["success"] for r in rows], **kw)
                if averaged:  # the live actor, dotted
                    kw.update(ls=":", lw=1.0, label=f"{algo.upper()} live actor" if k == 0 else None)
                    axes[0, j].plot([r["step"] for r in rows], [100 * r["live"] for r in rows], **kw)
                    axes[1, j].plot([r["wall_s"] / 60 for r in rows], [100 * r["live"] for r in rows], **kw)
        axes[0, j].set_title("navigator, held-out world per kind" if fr == NAVIGATOR else f"flat {fr}")
        axes[0, j].set_xlabel("env-steps (periods), thousands")
        axes[0, j].xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:g}"))
        axes[1, j].set_xlabel("wall time [min], one core")
        for ax in axes[:, j]:
            ax.set_ylabel("held-out success [%]")
            ax.set_ylim(0, 101)
            ax.grid(alpha=0.3)
            ax.legend(loc="lower right")
    fig.tight_layout()
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/learning-curves"))
    ap.add_argument("--algos", nargs="+", default=["ppo", "sac", "tqc"],
                    help="learners: ppo, sac, tqc, or a variant such as sac+FLAG (SAC with --FLAG, dashed)")
    ap.add_argument("--frictions", nargs="+", default=["anisotropic", "isotropic"],
                    help=f"grounds: anisotropic, isotropic, or {NAVIGATOR} (the worlds of --terrains)")
    ap.add_argument("--terrains", default=None, help=f"the {NAVIGATOR}'s world mix (snakenav train --terrains)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=32000)
    ap.add_argument("--eval-every", type=int, default=2000)
    ap.add_argument("--eval-grid", type=int, default=7)
    ap.add_argument("--quality", type=float, default=0.95, help="success that counts as learnt")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("extra", nargs="*", help="more `snakenav train` options for every run (after --)")
    args = ap.parse_args(argv)
    if NAVIGATOR in args.frictions and not args.terrains:
        ap.error(f"--frictions {NAVIGATOR} needs --terrains SPEC")
    args.out.mkdir(parents=True, exist_ok=True)
    combos = list(itertools.product(args.algos, args.frictions, args.seeds))
    if not args.plot_only:
        with ThreadPoolExecutor(args.jobs) as pool:
            for name, rc in pool.map(lambda c: train(args.out, *c, args.steps, args.eval_every, args.eval_grid,
                                                     args.extra, args.terrains), combos):
                print(f"{name}: {'done' if rc == 0 else f'exit {rc}'}", flush=True)
    summary = {f"{a}-{f}": {f"s{s}": summarise(curve(args.out / run_name(a, f, s)), args.quality)
                            for s in args.seeds} for a in args.algos for f in args.frictions}
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    plot(args.out, args.algos, args.frictions, args.seeds, args.figure or args.out / "learning-curves.png",
         args.steps if args.plot_only else None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
