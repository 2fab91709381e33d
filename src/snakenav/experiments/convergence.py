"""Convergence study: forward speed, turning rate and contact forces against n_elem and dt.

For every setting (n_elem, dt) two batched runs (anisotropic, isotropic ground) hold all gaits
of the study, each repeated at ``len(headings)`` initial headings (default 0, 0.01, ..., 0.07 rad):

* ``fwd``        anisotropic ground, no lift: COM displacement along the initial heading over
                 the last ``window`` seconds, per second, in body lengths per second [L/s];
* ``rate_02``,   anisotropic ground, lift A = 1 at phase 0.2 and 0.7: mean heading rate over
  ``rate_07``    the last ``window`` seconds (per-period heading, unwrapped) [rad/s]; they
                 turn in opposite directions;
* ``a02_*``      mid-body (central 20 %) net lateral / vertical contact force, mean and
                 standard deviation over the samples of the last ``window`` seconds, for the
                 anisotropic A = 1, phase 0.2 snake [N];
* ``i01_*``      the same for an isotropic-ground snake, A = 1, phase 0.1 [N].

The three anisotropic gaits share one batched run and the isotropic one has its own, so
that both grounds are uniform planes (the engine's fast contact path, as in training on
flat ground); the cost is the wall time of both runs per simulated second per snake.

On uniform ground the physics is invariant under a rotation of the initial heading, so the
headings are physically identical repeats: their spread measures how sensitive each metric
is to a tiny perturbation (the gaits are weakly chaotic).  The metric of a setting is the
mean over headings; ``*_sem`` is its standard error.  The reference (converged) setting is
the finest: largest n_elem, then smallest dt (for the forward speed: the finest setting on
the slithering branch, see ``references``).  The deviation of a metric is
``|x - ref| / |ref|``; ``turn`` is the mean of the two turning magnitudes.

The default resolution is the cheapest setting (wall time per simulated second per snake)
whose every deviation is within ``tol`` (5 %).

``python -m snakenav.experiments.convergence --out DIR`` writes ``DIR/convergence.csv``,
``DIR/convergence.png``, ``DIR/tables.md`` and ``DIR/summary.json``; ``--reanalyse CSV``
redoes the analysis of an earlier run without simulating.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

import numba
import numpy as np

from ..config import FrictionMap, SnakeSpec
from ..extras import require
from ..rod.interval import Control, advance
from ..rod.model import Ground, build_model
from ..rod.state import heading_of, init_state
from ..run_folders import atomic_write_text, save_figure

N_ELEMS = (15, 20, 25, 30, 40, 50, 70)
DTS = (5e-5, 1e-4, 2e-4, 2.5e-4, 4e-4)
HEADINGS = tuple(0.01 * k for k in range(8))
TOL = 0.05

# (name, ground, lift A, phase Phi)
GAITS = (
    ("fwd", "anisotropic", 0.0, 0.0),
    ("a02", "anisotropic", 1.0, 0.2),
    ("a07", "anisotropic", 1.0, 0.7),
    ("i01", "isotropic", 1.0, 0.1),
)
FORCE_STATS = ("lat_mean", "lat_std", "vert_mean", "vert_std")
# the metrics that must each be within TOL of the reference
METRICS = (("fwd", "rate_02", "rate_07")
           + tuple(f"a02_{s}" for s in FORCE_STATS) + tuple(f"i01_{s}" for s in FORCE_STATS))
LABELS = {
    "fwd": "forward speed, aniso A=0 [L/s]",
    "rate_02": "turning rate, aniso A=1 Φ=0.2 [rad/s]",
    "rate_07": "turning rate, aniso A=1 Φ=0.7 [rad/s]",
    "turn": "mean |turning rate| [rad/s]",
    "a02_lat_mean": "mid lateral force mean, aniso Φ=0.2 [N]",
    "a02_lat_std": "mid lateral force std, aniso Φ=0.2 [N]",
    "a02_vert_mean": "mid vertical force mean, aniso Φ=0.2 [N]",
    "a02_vert_std": "mid vertical force std, aniso Φ=0.2 [N]",
    "i01_lat_mean": "mid lateral force mean, iso Φ=0.1 [N]",
    "i01_lat_std": "mid lateral force std, iso Φ=0.1 [N]",
    "i01_vert_mean": "mid vertical force mean, iso Φ=0.1 [N]",
    "i01_vert_std": "mid vertical force std, iso Φ=0.1 [N]",
}


def settings_grid(n_elems=N_ELEMS, dts=DTS):
    """The (n_elem, dt) pairs that are valid specs (stable, whole steps divisible by K)."""
    out, skipped = [], []
    for n in n_elems:
        for dt in dts:
            try:
                SnakeSpec(n_elem=int(n), dt=float(dt))
            except ValueError as e:
                skipped.append((int(n), float(dt), str(e)))
                continue
            out.append((int(n), float(dt)))
    return out, skipped


def default_window(sim_time: float) -> float:
    """Averaging window: the last 10 s, or the last two thirds of shorter runs (>= 1 s)."""
    return float(max(1, min(10, int(round(sim_time * 2.0 / 3.0)))))


def run_setting(n_elem: int, dt: float, sim_time: float = 15.0, window: float | None = None,
                headings=HEADINGS) -> dict:
    """Metrics of one setting (two batched runs: anisotropic, isotropic); see the module docstring."""
    spec = SnakeSpec(n_elem=int(n_elem), dt=float(dt))
    T = spec.period
    periods = int(round(sim_time / T))
    window = default_window(sim_time) if window is None else float(window)
    w = int(round(window / T))
    if periods < 1 or not 1 <= w <= periods:
        raise ValueError(f"need 1 <= window ({window}) <= sim_time ({sim_time}), whole periods")
    headings = np.asarray(headings, dtype=np.float64)
    H, G = headings.size, len(GAITS)
    res = {}
    wall = 0.0
    for ground_name in ("anisotropic", "isotropic"):
        gaits = [g for g in GAITS if g[1] == ground_name]
        r = _run_batch(spec, ground_name, gaits, headings, periods, w)
        wall += r.pop("wall")
        for gi, g in enumerate(gaits):
            res[g[0]] = {k: v[:, gi] for k, v in r.items()}
    finite = np.array([res[g[0]]["finite"] for g in GAITS]).all(0)  # (H,)
    B = H * G
    samples = {  # (H,) per metric
        "fwd": res["fwd"]["fwd"],
        "rate_02": res["a02"]["rate"],
        "rate_07": res["a07"]["rate"],
    }
    for prefix in ("a02", "i01"):
        for s in FORCE_STATS:
            samples[f"{prefix}_{s}"] = res[prefix][s]
    samples = {k: np.where(finite, v, np.nan) for k, v in samples.items()}
    samples["turn"] = 0.5 * (np.abs(samples["rate_02"]) + np.abs(samples["rate_07"]))
    row = {"n_elem": int(n_elem), "dt": float(dt), "steps_per_s": spec.steps_per_period / T,
           "batch": B, "headings": H, "sim_time": float(periods * T), "window": window,
           "wall_s": wall, "cost_s_per_sim_s_per_snake": wall / (periods * T * B),
           "elem_steps_per_sim_s": n_elem * spec.steps_per_period / T,
           "all_finite": bool(finite.all())}
    for k, v in samples.items():
        row[k] = float(np.mean(v))
        row[f"{k}_sem"] = float(np.std(v, ddof=1) / math.sqrt(H)) if H > 1 else float("nan")
        row[f"{k}_h0"] = float(v[0])
    return row


def _run_batch(spec: SnakeSpec, ground_name: str, gaits, headings, periods: int, w: int) -> dict:
    """One batched run of ``gaits`` x ``headings`` on uniform ``ground_name`` ground.

    Returns per-snake metrics as (H, len(gaits)) arrays and the wall time of the run.
    """
    T = spec.period
    H, G = headings.size, len(gaits)
    # batch index = h * G + g
    lift = np.tile([g[2] for g in gaits], H).astype(np.float64)
    phase = np.tile([g[3] for g in gaits], H).astype(np.float64)
    head = np.repeat(headings, G)
    B = lift.size
    model = build_model(spec, Ground(friction=FrictionMap.uniform(ground_name)))
    state = init_state(model, B, heading=head)
    control = Control(lift, phase)
    # warm-up (compilation is cached on disk; keeps loading and dispatch out of the timing)
    advance(model, state.select([0]), Control.constant(1), duration=T / spec.samples_per_period)
    com = np.empty((periods + 1, 3, B))
    hd = np.empty((periods + 1, B))
    mids = []
    hd[0] = heading_of(state.x[:, -1, :], state.x[:, 0, :])
    com[0] = np.einsum("i,cib->cb", model.mass, state.x) / model.mass.sum()
    finite = np.ones(B, dtype=bool)
    t0 = time.perf_counter()
    for k in range(periods):
        state, out = advance(model, state, control)
        com[k + 1] = out.com
        hd[k + 1] = out.heading
        mids.append(out.mid_forces)
        finite &= out.finite
    wall = time.perf_counter() - t0
    hd = np.unwrap(hd, axis=0)
    mid = np.concatenate(mids[periods - w:], axis=0)  # (w K, 2, B)
    window = w * T
    disp = com[-1] - com[-1 - w]
    res = {
        "fwd": (disp[0] * np.cos(head) + disp[1] * np.sin(head)) / window / spec.length,
        "rate": (hd[-1] - hd[-1 - w]) / window,
        "lat_mean": mid[:, 0].mean(0), "lat_std": mid[:, 0].std(0),
        "vert_mean": mid[:, 1].mean(0), "vert_std": mid[:, 1].std(0),
        "finite": finite,
    }
    res = {k: v.reshape(H, G) for k, v in res.items()}
    res["wall"] = wall
    return res


STUCK_FRACTION = 0.9  # a forward speed below this fraction of the fastest setting: stuck branch


def _rms_scale(ref_rows: dict, m: str) -> float:
    """Force scale of a force statistic: RMS of that force component in its reference."""
    if not m.startswith(("a02_", "i01_")):
        return abs(ref_rows[m][m])
    prefix, comp = m[:4], m.split("_")[1]
    r = ref_rows[m]
    return math.hypot(r[f"{prefix}{comp}_mean"], r[f"{prefix}{comp}_std"])


def references(rows: list[dict]) -> dict:
    """Reference row per metric: the finest setting (largest n_elem, then smallest dt).

    The forward (no-lift) gait is bistable: from the straight rest state at small dt the
    snake can stay stuck in a low-amplitude undulation (docs/convergence.md).  Rows whose
    forward speed is below ``STUCK_FRACTION`` of the fastest are marked ``stuck`` and the
    forward-speed reference is the finest setting on the slithering branch.
    """
    good = [r for r in rows if r["all_finite"]]
    if not good:
        raise ValueError("no setting ran without blow-ups")
    vmax = max(r["fwd"] for r in good)
    for r in rows:
        r["fwd_branch"] = ("failed" if not r["all_finite"] else
                           "slither" if r["fwd"] >= STUCK_FRACTION * vmax else "stuck")
    ref = reference_of(good)
    refs = {m: ref for m in METRICS + ("turn",)}
    refs["fwd"] = reference_of([r for r in good if r["fwd_branch"] == "slither"])
    return refs


def add_deviations(rows: list[dict], refs: dict, tol: float = TOL) -> None:
    """Deviations of every row from its references (see the module docstring).

    ``dev_<m>``: |x - ref| / |ref| of the mean over headings; ``dev0_<m>``: the same for
    heading 0 alone; ``sdev_<m>``: force statistics relative to the RMS of that force
    component in the reference (other metrics as ``dev``); ``noise_<m>``: relative standard
    error of (x - ref) from the spread over headings.
    """
    for r in rows:
        for m in METRICS + ("turn",):
            ref = refs[m]
            r[f"dev_{m}"] = abs(r[m] - ref[m]) / abs(ref[m])
            r[f"dev0_{m}"] = abs(r[f"{m}_h0"] - ref[f"{m}_h0"]) / abs(ref[f"{m}_h0"])
            r[f"sdev_{m}"] = abs(r[m] - ref[m]) / _rms_scale(refs, m)
            r[f"noise_{m}"] = math.hypot(r[f"{m}_sem"], ref[f"{m}_sem"]) / abs(ref[m])
        for key, pre in (("max_dev", "dev_"), ("max_dev0", "dev0_"), ("max_sdev", "sdev_")):
            vals = [r[f"{pre}{m}"] for m in METRICS]
            r[key] = max(vals) if all(math.isfinite(v) for v in vals) else float("nan")
        r["worst"] = max(METRICS, key=lambda m: r[f"dev_{m}"] if math.isfinite(r[f"dev_{m}"]) else -1)
        for key, mx in (("ok", "max_dev"), ("ok_h0", "max_dev0"), ("ok_scaled", "max_sdev")):
            r[key] = bool(r["all_finite"] and r[mx] <= tol)


def reference_of(rows: list[dict]) -> dict:
    return max(rows, key=lambda r: (r["n_elem"], -r["dt"]))


def choose(rows: list[dict], key: str = "ok", cost: str = "cost_s_per_sim_s_per_snake") -> dict | None:
    ok = [r for r in rows if r[key]]
    return min(ok, key=lambda r: r[cost]) if ok else None


def analyse(rows: list[dict]) -> dict:
    """References, deviations and the three choices (strict, heading 0 only, force-scaled)."""
    refs = references(rows)
    add_deviations(rows, refs)
    return {"refs": refs, "chosen": choose(rows, "ok"), "chosen_h0": choose(rows, "ok_h0"),
            "chosen_scaled": choose(rows, "ok_scaled")}


def load_rows(path) -> list[dict]:
    """Rows of a convergence CSV with numbers and booleans parsed back."""
    out = []
    for raw in csv.DictReader(open(path)):
        r = {}
        for k, v in raw.items():
            if v in ("True", "False"):
                r[k] = v == "True"
            else:
                try:
                    r[k] = int(v) if k in ("n_elem", "batch", "headings") else float(v)
                except ValueError:
                    r[k] = v
        out.append(r)
    return out


def write_csv(rows: list[dict], path: Path) -> Path:
    keys = list(rows[0].keys())
    f = io.StringIO(newline="")
    w = csv.DictWriter(f, fieldnames=keys)
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(path, f.getvalue())
    return path


def plot(rows: list[dict], refs: dict, path: Path, tol: float = TOL) -> Path:
    matplotlib = require("matplotlib")

    matplotlib.use("Agg", force=True)
    plt = require("matplotlib.pyplot")

    panels = list(METRICS) + ["cost_s_per_sim_s_per_snake"]
    ncol = 4
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.1 * nrow), squeeze=False)
    dts = sorted({r["dt"] for r in rows})
    cmap = plt.get_cmap("viridis")
    colours = {dt: cmap(i / max(len(dts) - 1, 1)) for i, dt in enumerate(dts)}
    for ax, m in zip(axes.flat, panels):
        for dt in dts:
            rr = sorted((r for r in rows if r["dt"] == dt), key=lambda r: r["n_elem"])
            x = [r["n_elem"] for r in rr]
            y = [r[m] for r in rr]
            if m == "cost_s_per_sim_s_per_snake":
                ax.plot(x, np.array(y) * 1e3, "o-", color=colours[dt], ms=3, label=f"dt={dt:g}")
            else:
                e = [r[f"{m}_sem"] for r in rr]
                ax.errorbar(x, y, yerr=e, fmt="o-", color=colours[dt], ms=3, capsize=2,
                            label=f"dt={dt:g}")
        if m == "cost_s_per_sim_s_per_snake":
            ax.set_yscale("log")
            ax.set_title("cost [ms wall / sim s / snake]", fontsize=9)
        else:
            v = refs[m][m]
            lo, hi = sorted((v * (1 - tol), v * (1 + tol)))
            ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"ref ±{tol:.0%}")
            ax.axhline(v, color="0.4", lw=0.8, zorder=0)
            ax.set_title(LABELS[m], fontsize=9)
            if refs[m] is not refs["turn"]:
                ax.text(0.02, 0.03, f"ref: n={refs[m]['n_elem']}, dt={refs[m]['dt']:g}",
                        transform=ax.transAxes, fontsize=7)
        ax.set_xlabel("n_elem")
        ax.tick_params(labelsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    ref = refs["turn"]
    fig.suptitle(f"Convergence (reference n_elem={ref['n_elem']}, dt={ref['dt']:g}; "
                 f"error bars: s.e. over {ref['headings']} perturbed headings; "
                 f"mean over the last {ref['window']:g} s of {ref['sim_time']:g} s)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _pct(x: float) -> str:
    return f"{100 * x:.1f}" if math.isfinite(x) else "nan"


def tables_md(rows: list[dict], res: dict) -> str:
    """Markdown tables: metric values and deviations for every setting."""
    short = {"fwd": "fwd", "rate_02": "ω0.2", "rate_07": "ω0.7", "a02_lat_mean": "aL̄",
             "a02_lat_std": "aσL", "a02_vert_mean": "aV̄", "a02_vert_std": "aσV",
             "i01_lat_mean": "iL̄", "i01_lat_std": "iσL", "i01_vert_mean": "iV̄", "i01_vert_std": "iσV"}
    refs = res["refs"]
    by_cost = sorted(rows, key=lambda r: r["cost_s_per_sim_s_per_snake"])
    by_n = sorted(rows, key=lambda r: (r["n_elem"], r["dt"]))
    head = "| n_elem | dt | cost [ms] | " + " | ".join(short[m] for m in METRICS)
    lines = ["### Metric values (mean over headings)", "", head + " | fwd branch |",
             "|---:|---:|---:|" + "---:|" * len(METRICS) + ":---|"]
    for r in by_n:
        lines.append(f"| {r['n_elem']} | {r['dt']:g} | {1e3 * r['cost_s_per_sim_s_per_snake']:.2f} | "
                     + " | ".join(f"{r[m]:.4g}" for m in METRICS) + f" | {r['fwd_branch']} |")
    lines += ["", "### Relative deviation |x − ref| / |ref| [%], sorted by cost", "",
              head + " | max | max (h=0) | max (force-scaled) | strict ok | scaled ok |",
              "|---:|---:|---:|" + "---:|" * len(METRICS) + "---:|---:|---:|:---:|:---:|"]
    for r in by_cost:
        lines.append(f"| {r['n_elem']} | {r['dt']:g} | {1e3 * r['cost_s_per_sim_s_per_snake']:.2f} | "
                     + " | ".join(_pct(r[f'dev_{m}']) for m in METRICS)
                     + f" | {_pct(r['max_dev'])} | {_pct(r['max_dev0'])} | {_pct(r['max_sdev'])}"
                     + f" | {'yes' if r['ok'] else 'no'} | {'yes' if r['ok_scaled'] else 'no'} |")
    lines += ["", "### Force statistics relative to the reference RMS force of that component [%]", "",
              "| n_elem | dt | " + " | ".join(short[m] for m in METRICS[3:]) + " |",
              "|---:|---:|" + "---:|" * len(METRICS[3:])]
    for r in by_n:
        lines.append(f"| {r['n_elem']} | {r['dt']:g} | "
                     + " | ".join(_pct(r[f'sdev_{m}']) for m in METRICS[3:]) + " |")
    lines += ["", "### Noise: relative standard error of (setting − reference) over headings [%]", "",
              "| n_elem | dt | " + " | ".join(short[m] for m in METRICS) + " |",
              "|---:|---:|" + "---:|" * len(METRICS)]
    for r in by_n:
        lines.append(f"| {r['n_elem']} | {r['dt']:g} | "
                     + " | ".join(_pct(r[f'noise_{m}']) for m in METRICS) + " |")
    ref, rf = refs["turn"], refs["fwd"]
    lines += ["", f"Reference: n_elem = {ref['n_elem']}, dt = {ref['dt']:g}; forward speed: "
              f"n_elem = {rf['n_elem']}, dt = {rf['dt']:g} (finest on the slithering branch)."]
    for label, key, mx in (("strict, mean over headings", "chosen", "max_dev"),
                           ("strict, heading 0 only", "chosen_h0", "max_dev0"),
                           ("force statistics scaled by RMS force", "chosen_scaled", "max_sdev")):
        c = res[key]
        lines.append(f"- cheapest within {TOL:.0%} ({label}): "
                     + (f"n_elem = {c['n_elem']}, dt = {c['dt']:g} (max deviation {_pct(c[mx])} %)"
                        if c else "none"))
    return "\n".join(lines) + "\n"


def _brief(c: dict | None, mx: str) -> dict | None:
    return None if c is None else {"n_elem": c["n_elem"], "dt": c["dt"], "max_dev": c[mx]}


def write_outputs(rows: list[dict], out_dir: Path) -> dict:
    """Analyse ``rows`` and write convergence.csv, convergence.png and tables.md."""
    res = analyse(rows)
    write_csv(rows, out_dir / "convergence.csv")
    plot(rows, res["refs"], out_dir / "convergence.png")
    atomic_write_text(out_dir / "tables.md", tables_md(rows, res))
    return res


def machine() -> dict:
    model = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                model = line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return {"cpu": model, "cores": os.cpu_count(), "numba_threads": numba.get_num_threads()}


def run_convergence(n_elems=N_ELEMS, dts=DTS, sim_time: float = 15.0, out_dir="docs/convergence",
                    headings=HEADINGS, window: float | None = None, progress: bool = True) -> dict:
    """Run the study, write CSV, figure, tables and summary into ``out_dir``; return the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grid, skipped = settings_grid(n_elems, dts)
    if not grid:
        raise ValueError("no valid (n_elem, dt) setting")
    rows = []
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    for n, dt in grid:
        r = run_setting(n, dt, sim_time, window, headings)
        rows.append(r)
        if progress:
            print(f"n_elem={n:3d} dt={dt:7.2e}  wall {r['wall_s']:7.1f} s  "
                  f"fwd {r['fwd']:.4f}  turn {r['rate_02']:+.4f} {r['rate_07']:+.4f}  "
                  f"[{time.perf_counter() - t_start:6.0f} s total]", flush=True)
    res = write_outputs(rows, out_dir)
    summary = {
        "reference": {"n_elem": res["refs"]["turn"]["n_elem"], "dt": res["refs"]["turn"]["dt"]},
        "reference_fwd": {"n_elem": res["refs"]["fwd"]["n_elem"], "dt": res["refs"]["fwd"]["dt"]},
        "chosen": _brief(res["chosen"], "max_dev"),
        "chosen_heading0": _brief(res["chosen_h0"], "max_dev0"),
        "chosen_scaled": _brief(res["chosen_scaled"], "max_sdev"),
        "tol": TOL, "sim_time": sim_time, "window": rows[0]["window"], "headings": list(map(float, headings)),
        "skipped": [{"n_elem": n, "dt": dt, "reason": why} for n, dt, why in skipped],
        "study_wall_s": time.perf_counter() - t_start,
        "study_cpu_s": time.process_time() - cpu_start,
        "machine": machine(),
    }
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2))
    return {"rows": rows, **summary}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs/convergence", help="output folder")
    p.add_argument("--n-elems", type=int, nargs="+", default=list(N_ELEMS))
    p.add_argument("--dts", type=float, nargs="+", default=list(DTS))
    p.add_argument("--sim-time", type=float, default=15.0)
    p.add_argument("--window", type=float, default=None)
    p.add_argument("--headings", type=int, default=len(HEADINGS),
                   help="number of perturbed initial headings 0, 0.01, ... rad")
    p.add_argument("--reanalyse", metavar="CSV", default=None,
                   help="redo the analysis, tables and figure of an earlier run's CSV into --out")
    a = p.parse_args(argv)
    if a.reanalyse:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        res = write_outputs(load_rows(a.reanalyse), out)
        print({k: _brief(res[k], m) for k, m in (("chosen", "max_dev"), ("chosen_h0", "max_dev0"),
                                                 ("chosen_scaled", "max_sdev"))})
        return 0
    res = run_convergence(a.n_elems, a.dts, a.sim_time, a.out,
                          headings=tuple(0.01 * k for k in range(a.headings)), window=a.window)
    print(json.dumps({k: v for k, v in res.items() if k != "rows"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
