"""Reliability: a soak run of the whole system in lock-step, recorded.

Simulator (``time_mode:=lockstep``, 5 ms per command), controller (``lockstep:=true``,
``use_sim_time:=true``) and recorder (every topic) run while the vehicle drives circles
of 2 m radius at 1 m/s, one long untimed path, for ``ASOC_UGV_SOAK_MINUTES`` simulated
minutes (default 2 in CI; set 10 for the full soak, which takes about as long in wall
time as the lock-step real-time factor allows). In lock-step the simulator applies
exactly one command per published state, so the commands it accepted are the commands
the controller sent (a lost one would stall the loop, which the time limit catches).

Checks:

* **memory flat**: the RSS of each process (psutil) at 20 % of the run and at the end;
  growth below max(5 MiB, 100 bytes per control step in between) each. 100 B/step is
  1.2 MiB per simulated minute at 200 Hz; allocator noise is a few MiB at most. (A
  known rclpy Jazzy bug, ros2/rclpy#1371, fixed upstream by #1374, grows a process
  spinning ``spin_until_future_complete`` by one closure per callback: we measured
  ~720 B/step in the controller and ~250 B/step in the simulator that way.)
* **no message lost**: the torque commands in the bag equal the simulator's accepted
  count in its last /diagnostics (recorded in the same bag), none rejected, and the bag's
  /odom stamps are an unbroken run of 5 ms lock-step states, one more than the commands;
* **control rate steady**: the wall-clock command rate of the last fifth of the run is
  at least half that of the first fifth (others share this machine; the numbers are printed);
* every process still alive at the end and exits cleanly (code 0) on SIGINT.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import psutil
from conftest import CONFIG, Processes, executable
from diagnostic_msgs.msg import DiagnosticArray
from reliability_common import LATCHED, Probe, diagnostic_values, wait
from std_msgs.msg import String

from asoc_ugv_control.shapes import make_path as shape_path
from asoc_ugv_sim.bag import BagReader
from asoc_ugv_sim.bag.views import read_odometry

SOAK_MINUTES = float(os.environ.get("ASOC_UGV_SOAK_MINUTES", "2"))  # simulated minutes
PERIOD_NS = 5_000_000  # lock-step period [ns]
RADIUS = 2.0  # [m]
MIB = 1024 * 1024


def test_soak_lockstep_recorded(processes: Processes, tmp_path: Path) -> None:
    target_s = 60.0 * SOAK_MINUTES
    # wall budget: a real-time factor of at least 1 plus start-up; CI's default 2 min takes ~1 min here
    wall_limit = 60.0 + target_s
    loops = math.ceil(target_s * 1.0 / (2.0 * math.pi * RADIUS)) + 2
    circle = shape_path("circle", size=RADIUS, points=73)
    poses = np.vstack([circle] + [circle[1:]] * (loops - 1))
    csv = tmp_path / "circles.csv"
    csv.write_text("x,y,yaw\n" + "\n".join(f"{x:.9f},{y:.9f},{yaw:.9f}" for x, y, yaw in poses) + "\n")
    bag = tmp_path / "soak"

    rec = processes.start("recorder", [executable("recorder"), "-o", str(bag), "--status-period", "30"])
    sim = processes.start("simulator", [executable("simulator"), "--ros-args", "--params-file", str(CONFIG),
                                        "-p", "time_mode:=lockstep", "-p", "log_period:=30.0"])
    ctl = processes.start("controller", [executable("controller"), "--ros-args", "--params-file", str(CONFIG),
                                         "-p", "lockstep:=true", "-p", "use_sim_time:=true"])
    procs = {"simulator": sim, "controller": ctl, "recorder": rec}
    with Probe("soak_probe") as probe:
        diag = probe.record(DiagnosticArray, "/diagnostics", keep=lambda m: diagnostic_values(m, "physics"))
        status = probe.record(String, "/controller/status", LATCHED, keep=lambda m: m.data)
        for topic in ("/odom", "/joint_states", "/wheel_torque_controller/commands", "/clock"):
            assert processes.wait_for_log("recorder", f"recording {topic} ", 60), processes.log("recorder")
        sender = processes.start("send_path", [executable("send_path"), "--file", str(csv), "--wait", "30"])
        assert sender.wait(timeout=60) == 0, processes.log("send_path")
        assert wait(lambda: status.last() == "tracking", 20.0), processes.dump_logs()
        t0 = time.monotonic()

        def sim_time() -> float:
            values = [d for d in diag.messages if d is not None]
            return float(values[-1]["sim_time_s"]) if values else 0.0

        rss0: dict[str, int] = {}
        steps0 = 0
        while sim_time() < target_s and time.monotonic() - t0 < wall_limit:
            if not rss0 and sim_time() >= 0.2 * target_s:
                rss0 = {name: psutil.Process(p.pid).memory_info().rss for name, p in procs.items()}
                steps0 = round(sim_time() * 1e9 / PERIOD_NS)
            assert all(p.poll() is None for p in procs.values()), processes.dump_logs()
            time.sleep(0.5)
        wall = time.monotonic() - t0
        reached = sim_time()
        rss1 = {name: psutil.Process(p.pid).memory_info().rss for name, p in procs.items()}
        assert reached >= target_s, f"only {reached:.1f} s simulated in {wall:.0f} s of wall time"
        assert status.last() == "tracking", status.messages  # still driving: the path outlasts the soak

        # Stop the controller (zero torque on exit: one more command), let the simulator publish
        # its final counts (diagnostics every 1 s, recorded), then close the bag.
        assert processes.stop("controller", signal.SIGINT) == 0, processes.log("controller")
        time.sleep(2.5)
        assert processes.stop("recorder", signal.SIGINT) == 0, processes.log("recorder")
        assert processes.stop("simulator", signal.SIGINT) == 0, processes.log("simulator")

    with BagReader(bag) as reader:
        n_cmd = reader.topics["/wheel_torque_controller/commands"].message_count
        stamps = np.unique(read_odometry(reader).stamp_ns)
        log_ns = np.array([m.log_time_ns for m in reader.messages(["/wheel_torque_controller/commands"])])
        sim_diag = [diagnostic_values(reader.decode(m), "physics") for m in reader.messages(["/diagnostics"])]
    final = [d for d in sim_diag if d is not None][-1]
    accepted = int(final["commands_accepted"])
    rejected = int(final["commands_rejected_length"]) + int(final["commands_rejected_nonfinite"])

    fifth = len(log_ns) // 5
    rate_first = (fifth - 1) / ((log_ns[fifth - 1] - log_ns[0]) * 1e-9)
    rate_last = (fifth - 1) / ((log_ns[-1] - log_ns[-fifth]) * 1e-9)
    growth = {k: (rss1[k] - rss0[k]) / MIB for k in rss1}
    steps_between = accepted - steps0
    bound = max(5.0, 100.0 * steps_between / MIB)  # [MiB]
    print(f"soak: {reached:.0f} s simulated in {wall:.0f} s wall (x{reached / wall:.2f}); commands sent (accepted by "
          f"the simulator) {accepted}, recorded {n_cmd}, rejected {rejected}; /odom states {len(stamps)}; "
          f"command rate first fifth {rate_first:.0f} Hz, last fifth {rate_last:.0f} Hz (wall)")
    print(f"soak RSS [MiB] at 20 % -> end ({steps_between} steps, bound {bound:.1f} MiB): " + ", ".join(
        f"{k} {rss0[k] / MIB:.1f} -> {rss1[k] / MIB:.1f} ({growth[k]:+.1f}, "
        f"{growth[k] * MIB / max(steps_between, 1):.0f} B/step)" for k in rss1))

    assert rejected == 0
    assert n_cmd == accepted, (n_cmd, accepted)  # nothing the controller sent is missing from the bag
    assert np.all(np.diff(stamps) == PERIOD_NS), np.unique(np.diff(stamps))  # unbroken lock-step states
    assert len(stamps) == accepted + 1  # the initial state plus one per command
    assert stamps[-1] - stamps[0] >= target_s * 1e9
    assert rate_last >= 0.5 * rate_first, (rate_first, rate_last)
    for name, g in growth.items():
        assert g < bound, f"{name} grew by {g:.1f} MiB over {steps_between} steps"
