"""The main job as a user runs it: ``run_demo`` end to end, and the setup script's failures.

``run_demo`` starts the simulator, the controller and the recorder as separate
processes (real DDS, lock-step), sends the paper's step path at 3 m/s, waits for
completion, stops everything and analyses the bag. The bounds asserted here are
the ones README.md states for the default run; they follow from the offline
study (``reproduce``: step path, blended corners, exact plant, exact-model
inverse dynamics: 2.8 mm RMS, minimum corner speed 71 %, i.e. 1/sqrt(2) of a
90-degree velocity turn):

* RMS position error below 10 mm (measured 2.8 mm; the closed loop over DDS in
  lock-step is the offline loop, so anything near 10 mm means a real fault);
* heading error below 1 mrad (the symmetric vehicle never excites yaw);
* minimum speed at the corners between 60 % and 80 % of 3 m/s;
* a bag with every topic the analysis needs and the six plots.

Two runs of the same lock-step demo print the same table, to the last digit (the
metrics' window is the path's, not the recording's), and the shipped 3-caster example
vehicle runs the demo as well.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import psutil
from conftest import DOMAIN_ID, REPO, executable

README_BOUNDS = {
    "rms_position_error_m": 0.010,
    "max_heading_error_rad": 1e-3,
    "min_corner_speed_pct": (60.0, 80.0),
}
PLOTS = ("xy.png", "error.png", "speed.png", "heading.png", "casters.png", "torques.png")


def _our_children() -> set[int]:
    return {p.pid for p in psutil.Process().children(recursive=True)}


def test_run_demo_drives_the_step_path_and_reports_metrics_within_readme_bounds(tmp_path: Path) -> None:
    before = _our_children()
    out = tmp_path / "demo"
    demo = subprocess.Popen(
        [executable("run_demo"), "--out", str(out), "--domain-id", str(DOMAIN_ID)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        stdout, stderr = demo.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        demo.terminate()  # run_demo stops every process it started on SIGTERM
        stdout, stderr = demo.communicate(timeout=60)
        raise AssertionError(f"run_demo did not finish in 240 s:\n{stdout[-3000:]}{stderr[-3000:]}") from None
    proc = subprocess.CompletedProcess(demo.args, demo.returncode, stdout, stderr)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "path complete" in proc.stdout
    (run_dir,) = out.iterdir()
    bag = run_dir / "bag_inverse_dynamics"
    assert (bag / "metadata.yaml").exists()
    assert list(bag.glob("*.mcap"))
    analysis = run_dir / "analysis"
    for name in PLOTS:
        png = analysis / name
        assert png.exists() and png.stat().st_size > 5000, name
        assert str(png) in proc.stdout  # the user is told where the plots are
    metrics = json.loads((analysis / "metrics.json").read_text())["bags"][0]["metrics"]
    assert metrics["rms_position_error_m"] < README_BOUNDS["rms_position_error_m"], metrics
    assert metrics["max_heading_error_rad"] < README_BOUNDS["max_heading_error_rad"], metrics
    low, high = README_BOUNDS["min_corner_speed_pct"]
    assert low < metrics["min_corner_speed_pct"] < high, metrics
    assert metrics["n_corners"] >= 5  # 3 stairs: 5 turns between 6 legs
    # Nothing left behind: every process the demo started has exited.
    assert _our_children() <= before


def _table(stdout: str) -> str:
    """The metrics table run_demo prints: from its header to the line before the notes / the metrics path."""
    lines = stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("metric "))
    end = next(i for i in range(start, len(lines)) if lines[i].startswith(("note [", "metrics:")))
    return "\n".join(lines[start:end])


def _run_demo(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [executable("run_demo"), "--out", str(out), "--domain-id", str(DOMAIN_ID), "--no-animation", *args]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_the_same_lockstep_run_prints_the_same_table_every_time(tmp_path: Path) -> None:
    # The recordings of two runs end a different number of ticks after completion (the
    # recorder is stopped by wall-clock events): the table must not depend on that.
    first = _table(_run_demo(tmp_path / "a", "--controller", "kinematic").stdout)
    second = _table(_run_demo(tmp_path / "b", "--controller", "kinematic").stdout)
    assert first == second
    assert "control rate, simulated [Hz]" in first and "wall clock" not in first
    assert "odom publish rate, simulated [Hz]" in first


def test_the_three_caster_example_vehicle_runs_the_demo(tmp_path: Path) -> None:
    three = REPO / "config" / "three_caster.yaml"
    proc = _run_demo(tmp_path, "--params", str(three), "--steps", "1", "--size", "2", "--speed", "1.5")
    assert "path complete" in proc.stdout
    (run_dir,) = tmp_path.iterdir()
    doc = json.loads((run_dir / "analysis" / "metrics.json").read_text())["bags"][0]
    metrics = doc["metrics"]
    assert metrics["rms_position_error_m"] < README_BOUNDS["rms_position_error_m"], metrics
    assert "wheel5_max_abs_torque_nm" in metrics and "wheel6_max_abs_torque_nm" not in metrics  # 2 x 3 wheels
    meta = (run_dir / "bag_inverse_dynamics" / "metadata.yaml").read_text()
    assert str(three) in meta  # the run's options, the params file among them, are in the bag


def test_run_demo_rejects_bad_options_with_a_clear_message(tmp_path: Path) -> None:
    proc = subprocess.run(
        [executable("run_demo"), "--out", str(tmp_path), "--params", str(tmp_path / "missing.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert "missing.yaml" in proc.stderr and "does not exist" in proc.stderr


def _setup_copy(tmp_path: Path) -> Path:
    """A copy of the files scripts/setup.sh reads, in a scratch project folder."""
    root = tmp_path / "project"
    (root / "scripts").mkdir(parents=True)
    shutil.copy(REPO / "scripts" / "setup.sh", root / "scripts" / "setup.sh")
    shutil.copy(REPO / "requirements.txt", root / "requirements.txt")
    shutil.copy(REPO / "setup.py", root / "setup.py")
    return root


def test_setup_without_python_says_what_is_missing(tmp_path: Path) -> None:
    root = _setup_copy(tmp_path)
    env = {**os.environ, "PYTHON": str(tmp_path / "no-such-python3")}
    proc = subprocess.run(
        ["bash", str(root / "scripts" / "setup.sh")], capture_output=True, text=True, env=env, timeout=60, check=False
    )
    assert proc.returncode == 2
    assert "not found" in proc.stderr and "PYTHON=" in proc.stderr


def test_setup_with_a_broken_environment_says_how_to_fix_it(tmp_path: Path) -> None:
    # A .venv whose install stamp is current but whose python cannot import ROS: the
    # script must not report success; it names the problem and the fix.
    root = _setup_copy(tmp_path)
    venv_bin = root / ".venv" / "bin"
    venv_bin.mkdir(parents=True)
    fake = venv_bin / "python"
    fake.write_text(f"#!/bin/sh\nexec {sys.executable} -I -S -c 'import rclpy' \"$@\"\n")
    fake.chmod(0o755)
    digest = subprocess.run(  # noqa: S602 (a fixed pipeline of our own, no input)
        "cat requirements.txt setup.py | sha256sum | cut -d' ' -f1",
        shell=True,
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    (root / ".venv" / ".asoc_ugv_installed").write_text(digest + "\n")
    proc = subprocess.run(
        ["bash", str(root / "scripts" / "setup.sh")], capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 3
    assert "broken" in proc.stderr and "remove .venv" in proc.stderr


def test_run_demo_stopped_by_sigterm_leaves_no_process_behind(tmp_path: Path) -> None:
    # A user's Ctrl-C or a CI timeout must not leave a simulator, controller or recorder
    # running on the domain (they are in sessions of their own, so the signal to run_demo
    # does not reach them by itself).
    import signal
    import time

    demo = subprocess.Popen(
        [executable("run_demo"), "--out", str(tmp_path / "demo"), "--domain-id", str(DOMAIN_ID)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    parent = psutil.Process(demo.pid)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(parent.children(recursive=True)) < 3:
        time.sleep(0.2)
    children = parent.children(recursive=True)
    assert len(children) >= 3, children  # recorder, simulator, controller are up
    demo.send_signal(signal.SIGTERM)
    out, _ = demo.communicate(timeout=60)
    assert demo.returncode == 1, out
    assert "stopped by signal" in out
    _gone, alive = psutil.wait_procs(children, timeout=20)
    assert not alive, alive
