"""``sweep`` on Dask: an embedded LocalCluster and a scheduler plus a worker started here give the same results.

A 2 x 2 grid and a 4-sample Monte Carlo, each on a 1 m line at 1 m/s (a run costs a fraction
of a second), once on the embedded cluster and once on ``dask scheduler`` + ``dask worker``
processes on localhost; the CSVs must be equal value for value. Every process is stopped
(the ``processes`` fixture), every wait is bounded.
"""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

from conftest import BIN, Processes, executable, wait_until

PATH = ["--shape", "line", "--size", "1", "--speed", "1"]
STUDIES = {
    "grid": ["--grid", "kp=3,6", "--grid", "plant.caster_mass=7.56,8.3"],
    "mc": ["--mc", "chassis_mass=0.1", "--mc", "wheel_radius_error=0.01", "--samples", "4", "--seed", "5"],
}
TIMEOUT = 240.0  # [s] per sweep: worker processes start, import and load the compiled kernels


def run_sweep(argv: list[str], out: Path) -> subprocess.CompletedProcess[str]:
    done = subprocess.run([executable("sweep"), *argv, *PATH, "--out", str(out), "--no-progress"],
                          capture_output=True, text=True, timeout=TIMEOUT, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    return done


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_embedded_and_external_cluster_give_identical_results(tmp_path: Path, processes: Processes) -> None:
    embedded = {}
    for name, argv in STUDIES.items():
        out = tmp_path / f"embedded_{name}"
        done = run_sweep([*argv, "--workers", "2"], out)
        assert "embedded LocalCluster (2 workers)" in done.stderr
        embedded[name] = read_csv(out / "results.csv")
        summary = json.loads((out / "summary.json").read_text())
        assert summary["completed"] == summary["runs"] == 4, summary
        assert summary["versions"]["dask"] and summary["versions"]["distributed"]
        assert summary["command"].startswith("sweep ")
    assert (tmp_path / "embedded_grid" / "heatmap_kp_plant.caster_mass.png").exists()
    assert (tmp_path / "embedded_mc" / "histograms.png").exists()
    grid = embedded["grid"]
    assert [(r["kp"], r["plant.caster_mass"]) for r in grid] == [("3.0", "7.56"), ("3.0", "8.3"), ("6.0", "7.56"),
                                                                 ("6.0", "8.3")]
    assert all(r["completed"] == "true" for r in grid)
    assert float(grid[1]["rms_position_error_mm"]) != float(grid[0]["rms_position_error_mm"])  # a model error
    mc = embedded["mc"]
    assert len({r["plant.chassis_mass"] for r in mc}) == 4
    assert all(float(r["odom_final_error_mm"]) > 0.1 for r in mc)  # radius errors of ~1 %: mm over 1 m

    # the same on a scheduler and a worker of our own, on localhost
    scheduler_file = tmp_path / "scheduler.json"
    dask = str(BIN / "dask")
    processes.start("scheduler", [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                  "--scheduler-file", str(scheduler_file)])
    assert wait_until(scheduler_file.exists, 60.0), processes.dump_logs()
    assert wait_until(lambda: "tcp://" in scheduler_file.read_text(), 10.0)
    address = json.loads(scheduler_file.read_text())["address"]
    # the tasks wait on the scheduler until this worker joins (the sweep's own timeout bounds it)
    processes.start("worker", [dask, "worker", "--scheduler-file", str(scheduler_file), "--nworkers", "1",
                               "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"])
    for name, argv in STUDIES.items():
        out = tmp_path / f"external_{name}"
        done = run_sweep([*argv, "--scheduler", address], out)
        assert address in done.stderr
        assert read_csv(out / "results.csv") == embedded[name], f"{name}: the clusters disagree"
    for name in ("worker", "scheduler"):  # the worker first: it would wait for a scheduler that has gone
        processes.stop(name)
