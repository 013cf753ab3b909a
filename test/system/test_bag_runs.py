"""Recorded closed-loop runs: the goal is in the bag, it replays to the same tracking, and the reference stamps pair.

* A lock-step ``run_demo`` (square path) records ``/path`` and the controller's latched
  ``/controller/plan``. The recorded plan, replayed (``replay --topics /controller/plan
  --remap /controller/plan:=/path``) into a fresh simulator and controller (lock-step, so
  deterministic), gives the same tracking: RMS and max position error within 1 mm, the same
  corners (found from the recorded goal).
* A wall-mode ``run_demo`` (the step path at 3 m/s; /odom at 100 Hz, control at 200 Hz):
  the error ``analyze`` recomputes from ``/odom`` and ``/controller/reference`` agrees within
  5 % with the controller's own ``/controller/tracking_error``, because the reference is
  stamped with the time of the state it was compared with (before: 10.3 against 17.5 mm).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from conftest import CONFIG, DOMAIN_ID, Processes, executable, wait_until

from asoc_ugv_control.analyze import analyze_bag
from asoc_ugv_sim import interface
from asoc_ugv_sim.bag import BagReader


def _demo(out: Path, *args: str) -> Path:
    proc = subprocess.run(
        [executable("run_demo"), "--out", str(out), "--domain-id", str(DOMAIN_ID), *args],
        capture_output=True, text=True, timeout=240, check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (bag,) = out.glob("run_*/bag_inverse_dynamics")
    return bag


def test_recorded_goal_replays_to_the_same_tracking(tmp_path: Path, processes: Processes) -> None:
    first = _demo(tmp_path / "demo", "--shape", "square", "--size", "1.5", "--speed", "1.0")
    with BagReader(first) as bag:
        for topic in (interface.PATH_TOPIC, interface.PLAN_TOPIC):
            assert topic in bag.topics, f"{topic} not recorded (topics: {sorted(bag.topics)})"
            assert bag.topics[topic].message_count >= 1
    ros = ["--ros-args", "--params-file", str(CONFIG)]
    processes.start("simulator", [executable("simulator"), *ros, "-p", "simulator:time_mode:=lockstep"])
    processes.start("controller", [
        executable("controller"), *ros, "-p", "controller:controller_type:=inverse_dynamics",
        "-p", "controller:lockstep:=true", "-p", "controller:use_sim_time:=true",
        "-p", "controller:corner:=blend", "-p", "controller:max_accel:=3.0", "-p", "controller:torque_limit:=.inf",
    ])
    second = tmp_path / "replayed"
    processes.start("recorder", [executable("recorder"), "-o", str(second), "--exclude", "^/clock$"])
    assert processes.wait_for_log("recorder", "recording /odom ", 30.0), processes.log("recorder")
    processes.start("replay", [
        executable("replay"), str(first), "--topics", interface.PLAN_TOPIC,
        "--remap", f"{interface.PLAN_TOPIC}:={interface.PATH_TOPIC}", "--clock-rate", "0",
        "--wait-for-subscribers",
    ])
    assert processes.wait_for_log("controller", "path complete", 120.0), processes.log("controller")
    assert wait_until(lambda: processes.get("replay").returncode is not None, 30.0)
    assert processes.get("replay").returncode == 0, processes.log("replay")
    processes.stop("controller")
    processes.stop("recorder")
    a, b = analyze_bag(first), analyze_bag(second)
    for key in ("rms_position_error_m", "max_position_error_m"):
        assert abs(a.metrics[key] - b.metrics[key]) < 1e-3, (key, a.metrics[key], b.metrics[key])
    assert a.metrics["n_corners"] == b.metrics["n_corners"] == 3
    assert any("corners from the path" in n for n in b.notes)


def test_wall_mode_reference_pairs_with_the_odometry(tmp_path: Path) -> None:
    bag = _demo(tmp_path / "demo", "--time-mode", "wall")
    m = analyze_bag(bag).metrics
    recomputed, own = m["rms_position_error_m"], m["controller_rms_position_error_m"]
    assert abs(recomputed - own) <= 0.05 * own, (recomputed, own)
