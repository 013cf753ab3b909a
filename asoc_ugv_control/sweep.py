"""``sweep``: parameter studies of the offline closed loop on Dask (grids, Monte Carlo).

Each run is the closed loop of ``reproduce`` (``reproduce.simulate``: the controller at
``control_rate`` with zero-order hold, RK4 plant at 1 kHz) on a path of ``shapes`` timed
by ``Trajectory.from_poses``, with the metrics of ``metrics`` and the wheel odometry's
drift (:mod:`asoc_ugv_sim.sensors`). What is varied, how the Monte Carlo draws and the
seeds are made: :mod:`asoc_ugv_control.sweep_plan`. Usage::

    sweep --grid kp=1,3,10 --grid kd=0.5,1,2 --out out/gains
    sweep --mc chassis_mass=0.1 --mc caster_mass=0.1 --samples 200 --seed 1 --out out/mass
    sweep --grid wheel_slip_noise=0,0.02 --mc wheel_radius_error=0.01 --samples 50 --out out/odom
    sweep ... --scheduler tcp://host:8786      # an existing Dask cluster instead of the embedded one

Writes ``results.csv`` (one row per run), ``summary.json`` (the command, the grid, the seeds,
versions, statistics) and plots (a line for a 1-D grid, a heat map for a 2-D grid,
histograms for Monte Carlo) into ``--out``. The runs are distributed with Dask distributed:
an embedded ``LocalCluster`` of ``--workers`` processes, or the cluster of ``--scheduler``
(its workers need this package installed). Every value of a run is fixed before it is
sent, so the results do not depend on where it runs.

Exit codes: 0 done (failed runs are rows with ``completed`` false); 1 the cluster failed;
2 bad options (an unknown name is answered with the nearest one).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from asoc_ugv_sim.params import ParameterError, VehicleParams, add_vehicle_argument, vehicle_from_arg

from .metrics import jsonable
from .sweep_plan import (
    DISTRIBUTIONS,
    METRICS,
    RunSpec,
    SweepError,
    build,
    expand,
    flat_values,
    knob_help,
    parse_grid,
    parse_mc,
    run_one,
    value_columns,
)

__all__ = ["main", "run_runs", "summarise", "write_csv"]

_NUMERIC = tuple(m for m in METRICS if m not in ("completed", "error"))
_HISTOGRAMS = ("rms_position_error_mm", "max_position_error_mm", "peak_torque_nm", "odom_final_error_mm")
_VERSIONS = ("asoc_ugv", "numpy", "numba", "dask", "distributed", "tqdm", "matplotlib")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sweep", description=__doc__.split("\n\n")[0].strip("`"), formatter_class=argparse.RawTextHelpFormatter,
        epilog="names (--grid; --mc takes the vehicle names and wheel_radius_error):\n" + knob_help()
        + "\nvehicle NAME: plant and controller model; plant.NAME: the plant only (a model error)",
    )
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="a swept name and its values (or LO:HI:N); the grid is the product of all --grid")
    p.add_argument("--mc", action="append", default=[], metavar="NAME=REL",
                   help="draw the plant's NAME as p0 (1 + REL z) per sample (wheel_radius_error: REL z per wheel)")
    p.add_argument("--mc-dist", choices=DISTRIBUTIONS, default="normal",
                   help="z: standard normal clipped to +-3 (default) or uniform on [-1, 1]")
    p.add_argument("--samples", type=int, default=None, help="Monte Carlo samples per grid point (default 1; 20 "
                   "with --mc)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws and of the sensor noise (default 0)")
    p.add_argument("--shape", default="step", help="path shape (step, square, circle, figure_eight, trajectory1, line)")
    p.add_argument("--speed", type=float, default=3.0, help="path speed [m/s]")
    p.add_argument("--size", type=float, default=6.0, help="path size [m] (step length, side, radius)")
    p.add_argument("--steps", type=int, default=3, help="step shape: number of stairs")
    p.add_argument("--corner", choices=("blend", "impulse"), default="blend", help="corner handling")
    p.add_argument("--max-accel", type=float, default=3.0, help="blend: acceleration of corner ramps [m/s^2]")
    p.add_argument("--heading", type=float, default=0.0, help="vehicle heading along the path [rad]")
    add_vehicle_argument(p)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--workers", type=int, default=None, help="embedded cluster: worker processes (default: CPUs, "
                   "at most 4)")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to connect to --scheduler")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def _base(args: argparse.Namespace) -> dict[str, Any]:
    """The study's settings from the command line (the path options); the grid overrides them per run."""
    return {"shape": args.shape, "speed": args.speed, "size": args.size, "steps": args.steps, "corner": args.corner,
            "max_accel": args.max_accel, "heading": args.heading}


def plan(args: argparse.Namespace, nominal: VehicleParams) -> tuple[dict[str, list[Any]], dict[str, float],
                                                                     list[RunSpec]]:
    """Parse and check the grid and the Monte Carlo, expand them, and check every grid point (SweepError)."""
    grid = parse_grid(args.grid)
    mc = parse_mc(args.mc, args.mc_dist)
    samples = args.samples if args.samples is not None else (20 if mc else 1)
    runs = expand(grid, mc, samples=samples, seed=args.seed, nominal=nominal, distribution=args.mc_dist)
    base = _base(args)
    for point in {r.point: r for r in runs}.values():  # one check per grid point (the draws are checked by runs)
        build({k: v for k, v in point.values.items() if k in grid}, base, nominal)
    return grid, mc, runs


def run_runs(runs: Sequence[RunSpec], base: Mapping[str, Any], nominal: VehicleParams, *,
             scheduler: str | None = None, workers: int | None = None, timeout: float = 30.0,
             progress: bool = True) -> list[dict[str, Any]]:
    """Run every run on Dask (an embedded LocalCluster, or ``scheduler``); the rows in run order."""
    from distributed import Client, LocalCluster, as_completed  # noqa: PLC0415 (Dask loads only for a study)
    from tqdm import tqdm  # noqa: PLC0415 (with Dask)

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout=timeout)
    else:
        n = workers or min(4, os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        mapping = nominal.to_mapping()
        futures = client.map(run_one, list(runs), base=dict(base), nominal=mapping, pure=False)
        index = {f.key: r.index for f, r in zip(futures, runs, strict=True)}
        rows: dict[int, dict[str, Any]] = {}
        with tqdm(total=len(futures), desc="sweep", unit="run", disable=None if progress else True,
                  file=sys.stderr) as bar:
            for fut in as_completed(futures):
                rows[index[fut.key]] = fut.result()
                bar.update(1)
        return [rows[r.index] for r in runs]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- output ------------------------------------------------------------------------------------


def _cell(value: Any) -> str:
    """A CSV cell: floats as the shortest text that reads back exactly, booleans as true/false."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_csv(path: Path, columns: Sequence[str], runs: Sequence[RunSpec], rows: Sequence[Mapping[str, Any]]) -> None:
    """``results.csv``: run, point, sample, the values, the metrics (one row per run)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["run", "point", "sample", *columns, *METRICS])
        for spec, row in zip(runs, rows, strict=True):
            values = flat_values(spec)
            w.writerow([spec.index, spec.point, spec.sample, *(_cell(values.get(c, "")) for c in columns),
                        *(_cell(row[m]) for m in METRICS)])


def _stats(values: Sequence[float]) -> dict[str, float | int | None]:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"n": 0}
    q = np.percentile(a, [5, 50, 95])
    return {"n": int(a.size), "mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "p5": float(q[0]), "median": float(q[1]), "p95": float(q[2]), "max": float(a.max())}


def summarise(grid: Mapping[str, Sequence[Any]], runs: Sequence[RunSpec],
              rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate statistics: over every run, and per grid point (over its samples)."""
    overall = {m: _stats([float(r[m]) for r in rows]) for m in _NUMERIC}
    points = []
    for p in sorted({s.point for s in runs}):
        members = [(s, r) for s, r in zip(runs, rows, strict=True) if s.point == p]
        values = {k: v for k, v in members[0][0].values.items() if k in grid}
        points.append({
            "point": p, "values": values, "runs": len(members),
            "completed": sum(bool(r["completed"]) for _, r in members),
            **{f"mean_{m}": _stats([float(r[m]) for _, r in members]).get("mean") for m in _NUMERIC},
        })
    return {"runs": len(rows), "completed": sum(bool(r["completed"]) for r in rows),
            "failed": [{"run": s.index, "error": r["error"]} for s, r in zip(runs, rows, strict=True) if r["error"]],
            "metrics": overall, "by_point": points}


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _VERSIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


# -- plots -------------------------------------------------------------------------------------


def _axis(values: Sequence[Any]) -> tuple[np.ndarray, list[str], bool]:
    """Positions of a grid axis, its tick labels, whether it is numeric."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
    pos = np.asarray(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
    return pos, [f"{v:g}" if numeric else str(v) for v in values], numeric


def write_plots(out: Path, grid: Mapping[str, Sequence[Any]], summary: Mapping[str, Any],
                rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """A line plot (1-D grid), a heat map (2-D grid), histograms (Monte Carlo); returns the paths."""
    import matplotlib  # noqa: PLC0415 (plotting stays out of the runs)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (plotting stays out of the runs)

    written: list[Path] = []
    swept = [n for n, v in grid.items() if len(v) > 1]
    points = summary["by_point"]
    if len(swept) == 1:
        name = swept[0]
        pos, labels, numeric = _axis(grid[name])
        fig, ax = plt.subplots(figsize=(6.5, 4))
        for metric, style in (("rms_position_error_mm", "o-"), ("max_position_error_mm", "s--")):
            y = [p[f"mean_{metric}"] for p in points]
            ax.plot(pos, [math.nan if v is None else v for v in y], style, label=metric.replace("_", " "))
        if not numeric:
            ax.set_xticks(pos, labels)
        ax.set_xlabel(name)
        ax.set_ylabel("position error [mm]" + (" (mean over samples)" if len(rows) > len(points) else ""))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        written.append(out / f"line_{name}.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    elif len(swept) == 2:  # noqa: PLR2004 (a heat map has two axes)
        written.append(_heat_map(plt, out, grid, swept, points))
    if len(rows) > len(points):
        written.append(_histograms(plt, out, rows))
    return written


def _heat_map(plt: Any, out: Path, grid: Mapping[str, Sequence[Any]], swept: list[str],
              points: Sequence[Mapping[str, Any]]) -> Path:
    ny, nx = len(grid[swept[0]]), len(grid[swept[1]])
    keys = [tuple(p["values"][n] for n in swept) for p in points]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, metric in zip(axes, ("rms_position_error_mm", "max_position_error_mm"), strict=True):
        z = np.full((ny, nx), math.nan)
        for key, p in zip(keys, points, strict=True):
            i, j = grid[swept[0]].index(key[0]), grid[swept[1]].index(key[1])
            v = p[f"mean_{metric}"]
            z[i, j] = math.nan if v is None else v
        im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
        for (i, j), v in np.ndenumerate(z):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(nx), _axis(grid[swept[1]])[1])
        ax.set_yticks(range(ny), _axis(grid[swept[0]])[1])
        ax.set_xlabel(swept[1])
        ax.set_ylabel(swept[0])
        ax.set_title(metric.replace("_", " "))
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    path = out / f"heatmap_{swept[0]}_{swept[1]}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _histograms(plt: Any, out: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, metric in zip(axes.flat, _HISTOGRAMS, strict=True):
        v = np.asarray([float(r[metric]) for r in rows])
        v = v[np.isfinite(v)]
        ax.hist(v, bins=max(5, min(40, int(math.sqrt(v.size)) * 2)) if v.size else 5, color="C0", alpha=0.8)
        ax.set_xlabel(metric.replace("_", " "))
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    fig.suptitle(f"{len(rows)} runs")
    fig.tight_layout()
    path = out / "histograms.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- main --------------------------------------------------------------------------------------


def _fail(text: str) -> int:
    print(f"sweep: {text}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Console script ``sweep``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    try:
        nominal = vehicle_from_arg(args.params)
        grid, mc, runs = plan(args, nominal)
    except (SweepError, ParameterError) as exc:
        return _fail(str(exc))
    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be >= 1, got {args.workers}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"cannot create --out {args.out}: {exc.strerror}")
    where = args.scheduler or f"embedded LocalCluster ({args.workers or min(4, os.cpu_count() or 1)} workers)"
    print(f"sweep: {len(runs)} runs on {where}", file=sys.stderr)
    start = time.perf_counter()
    try:
        rows = run_runs(runs, _base(args), nominal, scheduler=args.scheduler, workers=args.workers,
                        timeout=args.timeout, progress=not args.no_progress)
    except (OSError, TimeoutError) as exc:
        print(f"sweep: the Dask cluster failed: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 (a worker lost, a scheduler gone: Dask raises its own types)
        print(f"sweep: the Dask cluster failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    columns = value_columns(grid, mc, runs)
    write_csv(args.out / "results.csv", columns, runs, rows)
    summary = summarise(grid, runs, rows)
    doc = {
        "command": shlex.join(["sweep", *argv]),
        "grid": grid,
        "mc": {"relative": mc, "distribution": args.mc_dist, "samples": max(r.sample for r in runs) + 1},
        "seed": args.seed,
        "sensor_seeds": sorted({int(r.values["sensor_seed"]) for r in runs}),
        "settings": _base(args),
        "vehicle": nominal.to_mapping(),
        "scheduler": where,
        "versions": _versions(),
        "elapsed_s": elapsed,
        **summary,
    }
    (args.out / "summary.json").write_text(json.dumps(jsonable(doc), indent=2) + "\n", encoding="utf-8")
    written = [] if args.no_plots else write_plots(args.out, grid, summary, rows)
    rms = summary["metrics"]["rms_position_error_mm"]
    print(f"sweep: {summary['completed']}/{len(runs)} runs completed in {elapsed:.1f} s; RMS position error "
          + (f"{rms['min']:.3g} .. {rms['max']:.3g} mm (median {rms['median']:.3g})" if rms["n"] else "-"))
    for path in [args.out / "results.csv", args.out / "summary.json", *written]:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
