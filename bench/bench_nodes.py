"""The ROS nodes at work: simulator in real time, controller cost and latency, lock-step speed.

Run: ``.venv/bin/python bench/bench_nodes.py`` (about 2 minutes; ``--quick`` for about 40 s).

Four measurements, each with the real console scripts (``simulator``,
``controller``) in their own processes, on their own ROS domain and namespace:

1. **Controller compute, in-process**: the control laws' ``compute()`` (and
   ``Trajectory.sample``) timed directly for the 4-caster vehicle (target < 0.2 ms).
2. **Real time, closed loop** (``time_mode:=wall``, 1 kHz physics, controller on
   its 200 Hz timer, tracking a long figure-eight path) for ``--wall-duration``
   (default 60 s): the simulator's achieved physics rate, late steps and
   real-time factor (from its /diagnostics), the controller's compute per tick
   (its /diagnostics), the 200 Hz command jitter (inter-publication times from
   the DDS source timestamps, and inter-arrival times at a monitor), and each
   process's CPU use (psutil).
3. **Odometry-to-torque latency**: a probe process plays a lock-step simulator
   at 200 Hz (publishes /joint_states and /odom for one state, integrates the
   model with the last torque it got) and times the controller's
   (``lockstep:=true``) command for each state; in the same run the bare rclpy
   echo of ``bench_rclpy_floor.py`` over the same time (target: controller <= 2x floor).
4. **Lock-step closed loop** (``time_mode:=lockstep``, 5 ms periods, controller
   ``lockstep:=true``): simulated time per wall time (target >= 10x real time).

Figures are from one run each: the machine is shared, so the script also
prints how busy the whole machine was during each window.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _whatif
import numpy as np
from _common import print_header, time_call
from _ros import BIN, CONFIG, Procs, percentiles, ros_env

SCRIPT = Path(__file__).resolve()
CONTROL_RATE = 200.0  # [Hz]
LOCKSTEP_PERIOD = 0.005  # [s]


def figure_eight_poses(loops: int = 8, size: float = 1.5) -> np.ndarray:
    """A long closed path: ``loops`` figure-eights of ``size`` [m] from the origin, heading 0."""
    from asoc_ugv_control.shapes import make_path

    one = make_path("figure_eight", size=size, points=145)
    return np.vstack([one] + [one[1:]] * (loops - 1))


def _cpu_seconds(proc: Any) -> float:
    t = proc.cpu_times()
    return t.user + t.system


def _machine_busy() -> float:
    import psutil

    c = psutil.cpu_times()
    return c.user + c.nice + c.system + c.irq + c.softirq + c.steal


class CpuWindow:
    """CPU seconds of some processes and of the whole machine between start() and stop()."""

    def __init__(self, pids: dict[str, int]) -> None:
        import psutil

        self.procs = {name: psutil.Process(pid) for name, pid in pids.items()}
        self.cores = psutil.cpu_count()

    def start(self) -> None:
        """Start the window."""
        self.t0 = time.monotonic()
        self.c0 = {name: _cpu_seconds(p) for name, p in self.procs.items()}
        self.m0 = _machine_busy()

    def stop(self) -> dict[str, float]:
        """End the window: CPU use [% of one core] per process and of the machine, and the wall time."""
        wall = time.monotonic() - self.t0
        out = {f"cpu_{name}_pct": 100.0 * (_cpu_seconds(p) - self.c0[name]) / wall for name, p in self.procs.items()}
        out["cpu_machine_pct"] = 100.0 * (_machine_busy() - self.m0) / wall
        out["cores"] = self.cores
        out["wall_s"] = wall
        return out


# -- 1. in-process compute -----------------------------------------------------------------------


def bench_compute(repeat: int) -> None:
    """Time the controllers' compute() in-process (part 1)."""
    from asoc_ugv_control.controllers import InverseDynamicsController, KinematicController
    from asoc_ugv_control.trajectory import Trajectory
    from asoc_ugv_sim import AsocModel, VehicleParams

    model = AsocModel(VehicleParams.table2(), "exact")
    traj = Trajectory.from_poses(figure_eight_poses(1), None, nominal_speed=1.0)
    rng = np.random.default_rng(5)
    samples = []
    for t in np.linspace(0.0, traj.duration, 200):
        ref = traj.sample(float(t))
        pose = ref.position + rng.normal(0.0, 0.02, 3)
        vel = ref.velocity + rng.normal(0.0, 0.05, 3)
        alpha = rng.uniform(-math.pi, math.pi, model.n)
        x = model.initial_state(pose=pose, velocity=vel, caster_headings=alpha)
        _, omega = model.caster_rates(x)
        samples.append((pose, vel, alpha, omega, ref, float(t)))
    laws = {
        "InverseDynamicsController.compute": InverseDynamicsController(model),
        "InverseDynamicsController.compute (hold_period 5 ms)": InverseDynamicsController(model, hold_period=0.005),
        "KinematicController.compute": KinematicController(model),
        "KinematicController.compute (feedforward)": KinematicController(model, feedforward=True),
    }
    print(
        f"## 1. controller compute in-process, 4-caster Table II, exact model [us per call: best / median of {repeat}]"
    )
    rows = []
    for name, law in laws.items():
        it = iter(())

        def call(law: Any = law) -> None:
            nonlocal it
            try:
                s = next(it)
            except StopIteration:
                it = iter(samples)
                s = next(it)
            law.compute(s[0], s[1], s[2], s[3], s[4])

        rows.append((name, time_call(call, repeat=repeat, min_time=0.1)))
    k = [0]

    def sample(hold: float) -> None:
        k[0] = (k[0] + 1) % len(samples)
        traj.sample(samples[k[0]][5], hold=hold)

    rows.append(("Trajectory.sample(t)", time_call(lambda: sample(0.0), repeat=repeat, min_time=0.1)))
    rows.append(("Trajectory.sample(t, hold=5 ms)", time_call(lambda: sample(0.005), repeat=repeat, min_time=0.1)))
    for name, t in rows:
        print(f"{name:58s} {t.us()}")
    worst = max(t.best for name, t in rows if "compute" in name)
    print(f"slowest law: {worst * 1e3:.4f} ms per call (target < 0.2 ms): {'met' if worst < 2e-4 else 'NOT met'}")
    print()


# -- the monitor (in this process) ---------------------------------------------------------------


class Monitor:
    """A node in the benchmark process: publishes the path, collects diagnostics, commands and status."""

    def __init__(self, namespace: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Path as PathMsg
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        self.node = rclpy.create_node("bench_monitor", namespace=namespace)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self._path_pub = self.node.create_publisher(PathMsg, "path", latched)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diag, qos)
        self._qos = qos
        self._cmd_sub: Any = None
        self._root_diag: Any = None
        self.node.create_subscription(String, "controller/status", self._on_status, latched)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.status = ""
        self.recording = False
        self.diag: dict[str, list[tuple[float, dict[str, str]]]] = {}
        self.cmd_source_ns: list[int] = []
        self.cmd_received_ns: list[int] = []
        self.cmd_callback_ns: list[int] = []

    def watch_commands(self, on: bool) -> None:
        """Subscribe to the torque commands (the real-time run) or not (a subscriber more costs the loop)."""
        from std_msgs.msg import Float64MultiArray

        if on and self._cmd_sub is None:
            self._cmd_sub = self.node.create_subscription(
                Float64MultiArray, "wheel_torque_controller/commands", self._on_cmd, self._qos)
        elif not on and self._cmd_sub is not None:
            self.node.destroy_subscription(self._cmd_sub)
            self._cmd_sub = None

    def listen_root_diagnostics(self) -> None:
        """Also take ``/diagnostics`` (the one-process runner's simulator is at the root, its vehicle in ours)."""
        from diagnostic_msgs.msg import DiagnosticArray

        if self._root_diag is None:
            self._root_diag = self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, self._qos)

    def reset(self) -> None:
        """Forget what was received so far."""
        self.status = ""
        self.recording = False
        self.diag = {}
        self.cmd_source_ns, self.cmd_received_ns, self.cmd_callback_ns = [], [], []

    def send_path(self, poses: np.ndarray) -> None:
        """Publish ``poses`` as the path (latched)."""
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path as PathMsg

        from asoc_ugv_sim.conversions import poses_to_path

        msg = poses_to_path(poses, None, "odom", self.node.get_clock().now().nanoseconds, PathMsg, PoseStamped)
        self._path_pub.publish(msg)

    def _on_diag(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            who = st.name.split(":")[0]
            self.diag.setdefault(who, []).append((now, {kv.key: kv.value for kv in st.values}))

    def _on_cmd(self, msg: Any, info: Any) -> None:
        if self.recording:
            self.cmd_callback_ns.append(time.monotonic_ns())
            self.cmd_source_ns.append(int(info["source_timestamp"]))
            self.cmd_received_ns.append(int(info["received_timestamp"]))

    def _on_status(self, msg: Any) -> None:
        self.status = msg.data

    def spin_for(self, seconds: float, until: Any = None) -> bool:
        """Spin up to ``seconds``; return True as soon as ``until()`` is true (if given)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return until() if until is not None else True

    def close(self) -> None:
        """Shut the monitor's executor and node down."""
        self.executor.shutdown()
        self.node.destroy_node()


_MODULES = {"simulator": "asoc_ugv_sim.simulator_node", "controller": "asoc_ugv_control.controller_node",
            "lockstep": "asoc_ugv_control.lockstep_runner"}
VARIANT = "stock"  # set from --variant: see _node_variant.py and _node_argv
TIMELINE_DIR = Path(tempfile.gettempdir())  # variant timeline: where the nodes save their marks (set per run)
_WHATIF = ("timeline", "null_simulator", "null_controller")  # variants of _whatif.py
# Runs a node's main from another source tree (argv: tree, module, program name, args): the code before a change,
# measured in the same run as the code after it. The editable install's finder goes first, so it is removed.
_TREE_LAUNCHER = (
    "import importlib, sys\n"
    "tree, module = sys.argv[1:3]\n"
    "sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, '__module__', '').startswith('__editable__')]\n"
    "sys.path.insert(0, tree)\n"
    "sys.exit(importlib.import_module(module).main(sys.argv[3:]))\n"
)


def _node_argv(name: str, namespace: str, params: list[str]) -> list[str]:
    """The command line of node ``name`` for the variant of the run in progress (:data:`VARIANT`).

    A variant is a comma-joined list of items: ``stock``, runtime variants of _node_variant.py
    (``gc_freeze``, ``events``), parameters ``NAME:=VALUE`` for both nodes or
    ``NODE:NAME:=VALUE`` for one (rcl's node-qualified form), ``tree=DIR``: the nodes'
    code from the source tree DIR (e.g. ``git archive`` of the commit before a change), and
    ``env:NAME=VALUE``: an environment variable of both nodes (through ``env(1)``), ``pin``:
    the simulator on the first CPU, the controller on the last (through ``taskset(1)``), and
    ``timeline``: the nodes with marks at the points of the round trip, and ``null_simulator``,
    ``null_controller``: that node's own work per lock-step period removed, its messages kept
    (``_whatif.py``; lock-step only: where a period goes), and ``composed``: lock-step with
    both nodes in one process (the ``lockstep`` runner, ``asoc_ugv_control.lockstep_runner``).
    """
    items = [v for v in VARIANT.split(",") if v and not v.startswith("env:") and v not in ("pin", "composed", *_WHATIF)]
    extra = [v for v in items if ":=" in v]
    tree = next((v.split("=", 1)[1] for v in items if v.startswith("tree=")), None)
    runtime = [v for v in items if ":=" not in v and not v.startswith("tree=") and v != "stock"]
    whatif = [m for m in ("timeline", f"null_{name}") if m in VARIANT.split(",")]
    if whatif:  # the node patched from outside (_whatif.py)
        modes = ",".join("null" if m.startswith("null_") else m for m in whatif)
        argv = [sys.executable, str(SCRIPT.parent / "_whatif.py"), modes, str(TIMELINE_DIR), _MODULES[name], name]
    elif tree is not None:
        argv = [sys.executable, "-c", _TREE_LAUNCHER, tree, _MODULES[name], name]
    elif runtime:
        argv = [sys.executable, str(SCRIPT.parent / "_node_variant.py"), ",".join(runtime), _MODULES[name]]
    else:
        argv = [str(BIN / name)]
    environment = [v[4:] for v in VARIANT.split(",") if v.startswith("env:")]
    if environment:
        argv = ["env", *environment, *argv]
    if "pin" in VARIANT.split(","):  # each node on a CPU of its own: the simulator the first, the controller the last
        argv = ["taskset", "-c", "0" if name == "simulator" else str((os.cpu_count() or 1) - 1), *argv]
    argv += ["--ros-args", "--params-file", str(CONFIG)]
    if name != "lockstep":  # (the one-process runner names its nodes: its vehicle's namespace is the simulator's)
        argv += ["-r", f"__ns:={namespace}"]
    for p in [*params, *extra]:
        argv += ["-p", p]
    return argv


def _diag_series(
    samples: list[tuple[float, dict[str, str]]], t0: float, t1: float, key: str
) -> list[tuple[float, float]]:
    return [(t, float(v[key])) for t, v in samples if t0 <= t <= t1 and key in v]


class BenchFailure(RuntimeError):  # noqa: N818 (a failed benchmark run, not an error of the code)
    """A node died or never got going: the figures cannot be measured."""


def _wait_tracking(monitor: Monitor, procs: Procs, timeout: float) -> None:
    ok = monitor.spin_for(timeout, lambda: monitor.status in ("tracking", "complete") or bool(procs.dead()))
    if procs.dead():
        name = procs.dead()[0]
        raise BenchFailure(f"{name} exited with code {procs.procs[name].returncode}:\n{procs.log(name)}")
    if not ok:
        raise BenchFailure(f"controller not tracking after {timeout:.0f} s (status {monitor.status!r}):\n"
                           f"{procs.log('controller')}\n{procs.log('simulator')}")


# -- 2. real time, closed loop -------------------------------------------------------------------


def run_wall(monitor: Monitor, env: dict[str, str], namespace: str, log_dir: Path, duration: float) -> dict[str, Any]:
    """Run simulator and controller in real time and measure them (part 2)."""
    monitor.reset()
    monitor.watch_commands(True)
    with Procs(log_dir / "wall", env) as procs:
        sim = procs.start("simulator", _node_argv("simulator", namespace, ["time_mode:=wall", "physics_rate:=1000.0"]))
        ctl = procs.start("controller", _node_argv("controller", namespace, [f"control_rate:={CONTROL_RATE}"]))
        monitor.send_path(figure_eight_poses())
        _wait_tracking(monitor, procs, 60.0)
        monitor.spin_for(2.0)  # warm-up
        cpu = CpuWindow({"simulator": sim.pid, "controller": ctl.pid, "monitor": os.getpid()})
        cpu.start()
        t0 = time.monotonic()
        monitor.recording = True
        monitor.spin_for(duration, lambda: bool(procs.dead()))
        monitor.recording = False
        monitor.watch_commands(False)
        t1 = time.monotonic()
        out = cpu.stop()
        out["status_at_end"] = monitor.status
        if procs.dead():
            name = procs.dead()[0]
            raise BenchFailure(f"{name} died during the window:\n{procs.log(name)}")
    sim_d = monitor.diag.get("simulator", [])
    ctl_d = monitor.diag.get("controller", [])
    steps = _diag_series(sim_d, t0, t1 + 0.5, "steps")
    late = _diag_series(sim_d, t0, t1 + 0.5, "late_steps")
    if len(steps) >= 2:
        (ta, sa), (tb, sb) = steps[0], steps[-1]
        out["physics_rate_hz"] = (sb - sa) / (tb - ta)
        out["steps_in_window"] = sb - sa
        out["late_steps_in_window"] = late[-1][1] - late[0][1]
    out["rtf"] = [v for _, v in _diag_series(sim_d, t0, t1 + 0.5, "real_time_factor")]
    out["max_lateness_ms"] = max(
        (v for _, v in _diag_series(sim_d, t0, t1 + 0.5, "max_lateness_ms")), default=float("nan")
    )
    out["slips"] = max((v for _, v in _diag_series(sim_d, t0, t1 + 0.5, "slips")), default=float("nan"))
    ticks = _diag_series(ctl_d, t0, t1 + 0.5, "ticks")
    if len(ticks) >= 2:
        out["control_rate_hz"] = (ticks[-1][1] - ticks[0][1]) / (ticks[-1][0] - ticks[0][0])
    out["compute_mean_ms"] = float(
        np.mean([v for _, v in _diag_series(ctl_d, t0, t1 + 0.5, "compute_time_mean_ms")] or [np.nan])
    )
    out["compute_max_ms"] = max(
        (v for _, v in _diag_series(ctl_d, t0, t1 + 0.5, "compute_time_max_ms")), default=float("nan")
    )
    out["cmd_publish_interval"] = percentiles(np.diff(monitor.cmd_source_ns))
    out["cmd_receive_interval"] = percentiles(np.diff(monitor.cmd_received_ns))
    out["cmd_count"] = len(monitor.cmd_source_ns)
    return out


def print_wall(r: dict[str, Any], duration: float) -> None:
    """Print the results of part 2."""
    print(f"## 2. real time, closed loop: simulator (wall, 1 kHz physics) + controller (200 Hz timer), "
          f"{r['wall_s']:.0f} s window")
    print(f"machine busy during the window: {r['cpu_machine_pct']:.0f} % of {100 * r['cores']} % (all processes)")
    if "physics_rate_hz" in r:
        pct = 100.0 * r["late_steps_in_window"] / max(1.0, r["steps_in_window"])
        print(f"simulator: achieved physics rate {r['physics_rate_hz']:.1f} Hz (target 1000); "
              f"late steps {r['late_steps_in_window']:.0f} of {r['steps_in_window']:.0f} ({pct:.2f} %); "
              f"max lateness {r['max_lateness_ms']:.1f} ms; slips {r['slips']:.0f}")
    rtf = r["rtf"]
    if rtf:
        print(f"simulator real-time factor per 1 s window: min {min(rtf):.3f}, median {float(np.median(rtf)):.3f}, "
              f"max {max(rtf):.3f}")
    print(f"simulator CPU {r['cpu_simulator_pct']:.1f} % of one core; controller CPU {r['cpu_controller_pct']:.1f} %; "
          f"monitor (this process) {r['cpu_monitor_pct']:.1f} %")
    if "control_rate_hz" in r:
        print(
            f"controller: {r['control_rate_hz']:.1f} ticks/s; "
            f"compute() per tick mean {r['compute_mean_ms'] * 1e3:.1f} us, "
            f"max {r['compute_max_ms'] * 1e3:.0f} us (its /diagnostics; target < 200 us)"
        )
    pub, rec = r["cmd_publish_interval"], r["cmd_receive_interval"]
    print(f"200 Hz command jitter, {r['cmd_count']} commands [us]: publish interval p50 {pub['p50']:.0f}, "
          f"p99 {pub['p99']:.0f}, max {pub['max']:.0f}; receive interval p50 {rec['p50']:.0f}, "
          f"p99 {rec['p99']:.0f}, max {rec['max']:.0f} (nominal 5000)")
    print(f"controller status at the end: {r['status_at_end']}")
    print()


# -- 3. latency: probe (a paced lock-step simulator) against the controller -----------------------


def run_probe(args: argparse.Namespace) -> int:
    """Child process: publish states at 200 Hz, time the controller's command for each."""
    import psutil
    import rclpy
    from geometry_msgs.msg import PoseStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from asoc_ugv_sim import AsocModel, VehicleParams, wrap_angle
    from asoc_ugv_sim.conversions import ns_to_stamp, poses_to_path
    from asoc_ugv_sim.interface import joint_names

    model = AsocModel(VehicleParams.table2(), "exact")
    n = model.n
    peer = psutil.Process(args.peer_pid)

    class Probe(Node):
        def __init__(self) -> None:
            super().__init__("bench_probe", namespace=args.namespace)
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.done = Future()
            self._odom = self.create_publisher(Odometry, "odom", qos)
            self._joints = self.create_publisher(JointState, "joint_states", qos)
            self._path = self.create_publisher(PathMsg, "path", latched)
            self.create_subscription(Float64MultiArray, "wheel_torque_controller/commands", self._on_cmd, qos)
            self.create_subscription(Vector3Stamped, "controller/tracking_error", self._on_err, qos)
            self._path.publish(poses_to_path(figure_eight_poses(), None, "odom", self.get_clock().now().nanoseconds,
                                             PathMsg, PoseStamped))
            self.x = model.initial_state()
            self.tau = np.zeros(2 * n)
            self.k = 0
            self.sent: dict[int, int] = {}
            self.cmd_ns: list[int] = []  # arrival, monotonic [ns]
            self.cmd_src: list[int] = []  # DDS source timestamp (the controller's publish time) [ns]
            self.err_stamps: list[int] = []  # stamp of the state each tracking error answers [ns]
            self.err_src: list[int] = []
            self.phase = "discovery"
            self.phase_end = time.monotonic() + 30.0
            self.window: tuple[int, int] = (0, 0)  # stamps of the measured states
            self.result: dict[str, Any] = {}
            self.js = JointState()
            self.js.name = joint_names(n)
            self.od = Odometry()
            self.od.header.frame_id = "odom"
            self.od.child_frame_id = "base_link"
            self.create_timer(1.0 / CONTROL_RATE, self._tick)

        def _on_cmd(self, msg: Float64MultiArray, info: Any) -> None:
            self.cmd_ns.append(time.monotonic_ns())
            self.cmd_src.append(int(info["source_timestamp"]))
            data = np.asarray(msg.data, dtype=float)
            if data.shape == (2 * n,) and np.isfinite(data).all():
                self.tau[:] = data
            if self.phase == "discovery":
                self.phase, self.phase_end = "warmup", time.monotonic() + 1.0

        def _on_err(self, msg: Vector3Stamped, info: Any) -> None:
            self.err_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            self.err_src.append(int(info["source_timestamp"]))

        def _tick(self) -> None:
            now = time.monotonic()
            if now >= self.phase_end:
                if self.phase == "discovery":
                    self.result = {"error": "no command from the controller within 30 s"}
                    self.done.set_result(True)
                    return
                if self.phase == "warmup":
                    self.t0, self.me0, self.peer0, self.m0 = (
                        now,
                        _cpu_seconds(psutil.Process()),
                        _cpu_seconds(peer),
                        _machine_busy(),
                    )
                    self.first_cmd = len(self.cmd_ns)
                    self.window = (self.k + 1, 0)
                    self.phase, self.phase_end = "measure", now + args.duration
                elif self.phase == "measure":
                    wall = now - self.t0
                    self.result = {
                        "wall_s": wall,
                        "cpu_probe_pct": 100.0 * (_cpu_seconds(psutil.Process()) - self.me0) / wall,
                        "cpu_controller_pct": 100.0 * (_cpu_seconds(peer) - self.peer0) / wall,
                        "cpu_machine_pct": 100.0 * (_machine_busy() - self.m0) / wall,
                        "cores": psutil.cpu_count(),
                    }
                    self.window = (self.window[0], self.k)
                    self.phase, self.phase_end = "drain", now + 1.0
                elif self.phase == "drain":
                    self._finish()
                    return
            if self.phase == "drain":
                return
            model.step(self.x, self.tau, 1e-3, 5)  # the last command, held for one 5 ms period
            self.k += 1
            self._publish_state()

        def _publish_state(self) -> None:
            x = self.x
            stamp = round(self.k * LOCKSTEP_PERIOD * 1e9)
            alpha_dot, omega = model.caster_rates(x)
            phi = float(x[2])
            self.sent[stamp] = time.monotonic_ns()
            js = self.js
            ns_to_stamp(stamp, js.header.stamp)
            js.position = [*np.asarray(wrap_angle(x[6 : 6 + n] - phi)).tolist(), *x[6 + n :].tolist()]
            js.velocity = [*(alpha_dot - x[5]).tolist(), *omega.tolist()]
            js.effort = [0.0] * n + self.tau.tolist()
            self._joints.publish(js)
            od = self.od
            ns_to_stamp(stamp, od.header.stamp)
            od.pose.pose.position.x = float(x[0])
            od.pose.pose.position.y = float(x[1])
            od.pose.pose.orientation.z = math.sin(0.5 * phi)
            od.pose.pose.orientation.w = math.cos(0.5 * phi)
            c, s = math.cos(phi), math.sin(phi)
            od.twist.twist.linear.x = float(c * x[3] + s * x[4])
            od.twist.twist.linear.y = float(-s * x[3] + c * x[4])
            od.twist.twist.angular.z = float(x[5])
            self._odom.publish(od)

        def _finish(self) -> None:
            # Each answer publishes one command, then the reference, then one tracking error stamped
            # with the state's stamp. So a tracking error belongs to the last command the controller
            # published before it (DDS source timestamps, the controller's clock), if that command is
            # not paired yet and less than 50 ms older; lost or unpaired messages are not counted.
            import bisect

            lo, hi = self.window
            order = sorted(range(len(self.cmd_src)), key=lambda i: self.cmd_src[i])
            src_sorted = [self.cmd_src[i] for i in order]
            used: set[int] = set()
            lat = []
            negative = 0
            answered = 0
            for stamp, esrc in zip(self.err_stamps, self.err_src, strict=False):
                k = round(stamp / (LOCKSTEP_PERIOD * 1e9))
                if not (lo <= k <= hi) or stamp not in self.sent:
                    continue
                answered += 1
                j = bisect.bisect_right(src_sorted, esrc) - 1
                if j < 0 or esrc - src_sorted[j] > 50_000_000 or order[j] in used:
                    continue
                used.add(order[j])
                d = self.cmd_ns[order[j]] - self.sent[stamp]
                if d < 0:
                    negative += 1  # would be a pairing error: reported, not used
                    continue
                lat.append(d)
            self.result.update({
                "states_sent": hi - lo + 1,
                "states_answered": answered,
                "commands": len(self.cmd_ns),
                "tracking_errors": len(self.err_stamps),
                "paired": len(lat),
                "negative": negative,
                "latency": percentiles(lat),
                "distance_m": float(math.hypot(self.x[0], self.x[1])),
            })
            self.done.set_result(True)

    rclpy.init(args=None)
    node = Probe()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin_until_future_complete(node.done)
    finally:
        result = node.result
        node.destroy_node()
        rclpy.try_shutdown()
    Path(args.result).write_text(json.dumps(result), encoding="utf-8")
    return 0 if "error" not in result else 1


def run_latency(env: dict[str, str], namespace: str, log_dir: Path, duration: float, domain_id: int) -> dict[str, Any]:
    """Measure the controller's latency against the bare rclpy floor (part 3)."""
    from bench_rclpy_floor import measure_floor

    result_path = log_dir / "probe.json"
    with Procs(log_dir / "latency", env) as procs:
        ctl = procs.start("controller", _node_argv("controller", namespace, [f"control_rate:={CONTROL_RATE}",
                                                                             "lockstep:=true"]))
        probe = procs.start("probe", [sys.executable, str(SCRIPT), "--role", "probe", "--namespace", namespace,
                                      "--peer-pid", str(ctl.pid), "--result", str(result_path),
                                      "--duration", str(duration)])
        try:
            probe.wait(timeout=duration + 90.0)
        except subprocess.TimeoutExpired:
            raise BenchFailure(f"probe did not finish:\n{procs.log('probe')}\n{procs.log('controller')}") from None
        if not result_path.exists():
            raise BenchFailure(f"probe exited {probe.returncode}:\n{procs.log('probe')}\n{procs.log('controller')}")
        ctl_result = json.loads(result_path.read_text(encoding="utf-8"))
    floor = measure_floor("single", duration, CONTROL_RATE, domain_id, log_dir / "floor")
    return {"controller": ctl_result, "floor": floor}


def print_latency(r: dict[str, Any]) -> None:
    """Print the results of part 3."""
    c, f = r["controller"], r["floor"]
    print("## 3. odometry-to-torque latency at 200 Hz (published -> command received, one clock)")
    if "error" in c or "error" in f:
        print(f"FAILED: controller {c.get('error', 'ok')}; floor {f.get('error', 'ok')}")
        print()
        return
    lc, lf = c["latency"], f["latency"]
    print(f"{'':34s} {'p50':>8s} {'p99':>8s} {'max':>8s} {'mean':>8s}  [us]")
    print(
        f"{'controller node (lockstep:=true)':34s} {lc['p50']:8.0f} {lc['p99']:8.0f} {lc['max']:8.0f} {lc['mean']:8.0f}"
        f"  {c['states_answered']} of {c['states_sent']} states answered, {c['paired']} timed"
        + (f" ({c['negative']} pairings rejected)" if c.get("negative") else "")
    )
    print(f"{'bare rclpy echo (floor)':34s} {lf['p50']:8.0f} {lf['p99']:8.0f} {lf['max']:8.0f} {lf['mean']:8.0f}"
          f"  {f['received']} of {f['sent']} echoed")
    print(f"ratio controller / floor: p50 {lc['p50'] / lf['p50']:.2f}x, p99 {lc['p99'] / lf['p99']:.2f}x, "
          f"mean {lc['mean'] / lf['mean']:.2f}x (target <= 2x)")
    print(
        f"CPU: controller {c['cpu_controller_pct']:.1f} %, probe {c['cpu_probe_pct']:.1f} % "
        f"(machine busy {c['cpu_machine_pct']:.0f} % of {100 * c['cores']} %); floor: echo {f['cpu_echo_pct']:.1f} %, "
        f"source {f['cpu_source_pct']:.1f} % (machine busy {f['cpu_machine_pct']:.0f} %)"
    )
    print(f"(the probe's vehicle tracked the path {c['distance_m']:.2f} m from the origin at the end)")
    print()


# -- 4. lock-step closed loop --------------------------------------------------------------------


def run_lockstep(
    monitor: Monitor, env: dict[str, str], namespace: str, log_dir: Path, duration: float
) -> dict[str, Any]:
    """Run the lock-step closed loop as fast as it goes (part 4)."""
    global TIMELINE_DIR  # noqa: PLW0603  (the variant timeline's marks of this run)
    monitor.reset()
    TIMELINE_DIR = log_dir / "lockstep"
    composed = "composed" in VARIANT.split(",")
    with Procs(log_dir / "lockstep", env) as procs:
        if composed:  # one process: the simulator with its vehicle in the bench's namespace, and its controller
            monitor.listen_root_diagnostics()
            sim = ctl = procs.start("controller", _node_argv("lockstep", namespace, [
                "simulator:physics_rate:=1000.0", f"simulator:lockstep_period:={LOCKSTEP_PERIOD}",
                f"simulator:vehicles:=[{namespace.strip('/')}]"]))
        else:
            sim = procs.start("simulator", _node_argv("simulator", namespace, [
                "time_mode:=lockstep", "physics_rate:=1000.0", f"lockstep_period:={LOCKSTEP_PERIOD}"]))
            ctl = procs.start("controller", _node_argv("controller", namespace, [
                f"control_rate:={CONTROL_RATE}", "lockstep:=true", "use_sim_time:=true"]))
        monitor.send_path(figure_eight_poses())
        _wait_tracking(monitor, procs, 60.0)
        monitor.spin_for(1.0)
        cpu = CpuWindow({"simulator": sim.pid, "monitor": os.getpid()} if composed else
                        {"simulator": sim.pid, "controller": ctl.pid, "monitor": os.getpid()})
        cpu.start()
        t0 = time.monotonic()
        monitor.spin_for(duration, lambda: bool(procs.dead()))
        t1 = time.monotonic()
        out = cpu.stop()
        out["composed"] = composed
        if composed:  # (the process's CPU is said as the simulator's: both nodes' work)
            out["cpu_controller_pct"] = 0.0
        if procs.dead():
            name = procs.dead()[0]
            raise BenchFailure(f"{name} died during the window:\n{procs.log(name)}")
        out["status_at_end"] = monitor.status
    marks = [TIMELINE_DIR / f"{name}.npy" for name in ("simulator", "controller")]
    if all(path.exists() for path in marks):  # (variant timeline)
        out["timeline"] = _whatif.breakdown(*(np.load(path) for path in marks))
    sim_t = _diag_series(monitor.diag.get("simulator", []), t0, t1 + 0.5, "sim_time_s")
    if len(sim_t) >= 2:
        out["speed"] = (sim_t[-1][1] - sim_t[0][1]) / (sim_t[-1][0] - sim_t[0][0])
        out["sim_seconds"] = sim_t[-1][1] - sim_t[0][1]
        periods_per_s = out["speed"] / LOCKSTEP_PERIOD
        # CPU per control period [us]: less sensitive than the speed to other work on the machine
        out["cpu_us_per_period_simulator"] = 1e4 * out["cpu_simulator_pct"] / periods_per_s
        out["cpu_us_per_period_controller"] = 1e4 * out["cpu_controller_pct"] / periods_per_s
    ctl_d = monitor.diag.get("controller", [])
    out["compute_mean_ms"] = float(
        np.mean([v for _, v in _diag_series(ctl_d, t0, t1 + 0.5, "compute_time_mean_ms")] or [np.nan])
    )
    return out


def print_lockstep(r: dict[str, Any]) -> None:
    """Print the results of part 4."""
    where = "in one process (the lockstep runner)" if r.get("composed") else "in two processes"
    print(f"## 4. lock-step closed loop: simulator (lockstep, 5 ms periods of 5 physics steps) + controller "
          f"(lockstep:=true) {where}, {r['wall_s']:.0f} s window")
    if "speed" in r:
        print(
            f"simulated {r['sim_seconds']:.1f} s in {r['wall_s']:.1f} s: "
            f"{r['speed']:.2f} x real time at 200 Hz control "
            f"(target >= 10x): {'met' if r['speed'] >= 10.0 else 'NOT met'}; "
            f"{r['speed'] * CONTROL_RATE:.0f} control periods per second"
        )
        if r.get("composed"):
            print(f"CPU per control period: the process {r['cpu_us_per_period_simulator']:.0f} us (both nodes; "
                  "a period at 5x real time is 1000 us of wall time)")
        else:
            print(f"CPU per control period: simulator {r['cpu_us_per_period_simulator']:.0f} us, controller "
                  f"{r['cpu_us_per_period_controller']:.0f} us (a period at 5x real time is 1000 us of wall time)")
    if r.get("composed"):
        print(f"CPU: the process {r['cpu_simulator_pct']:.1f} %, monitor "
              f"{r['cpu_monitor_pct']:.1f} % (machine busy {r['cpu_machine_pct']:.0f} % of {100 * r['cores']} %); "
              f"controller compute() mean {r['compute_mean_ms'] * 1e3:.1f} us; status at the end: {r['status_at_end']}")
    else:
        print(f"CPU: simulator {r['cpu_simulator_pct']:.1f} %, controller {r['cpu_controller_pct']:.1f} %, monitor "
              f"{r['cpu_monitor_pct']:.1f} % (machine busy {r['cpu_machine_pct']:.0f} % of {100 * r['cores']} %); "
              f"controller compute() mean {r['compute_mean_ms'] * 1e3:.1f} us; status at the end: "
              f"{r['status_at_end']}")
    if "timeline" in r:
        periods, legs, period = r["timeline"]
        print(f"where a period goes (medians over {periods} periods of the whole run; the median period "
              f"{period:.0f} us):")
        for leg, us in zip(_whatif.LEGS, legs, strict=True):
            print(f"  {leg:55s} {us:7.1f} us")
    print()


# -- comparison of variants ----------------------------------------------------------------------


def print_summary(summary: dict[tuple[str, str], list[dict[str, Any]]], variants: list[str]) -> None:
    """Medians over the rounds, per variant (each figure from runs interleaved in time)."""
    med = lambda xs: float(np.median(xs)) if xs else float("nan")  # noqa: E731 (a one-line helper of this summary)
    print("## summary over rounds (medians; the runs of the variants alternated in time)")
    for variant in variants:
        parts = []
        lat = [
            r
            for r in summary.get(("latency", variant), [])
            if "error" not in r["controller"] and "error" not in r["floor"]
        ]
        if lat:
            parts.append(f"latency controller p50 {med([r['controller']['latency']['p50'] for r in lat]):.0f} us, "
                         f"p99 {med([r['controller']['latency']['p99'] for r in lat]):.0f} us; floor p50 "
                         f"{med([r['floor']['latency']['p50'] for r in lat]):.0f} us, p99 "
                         f"{med([r['floor']['latency']['p99'] for r in lat]):.0f} us; controller CPU "
                         f"{med([r['controller']['cpu_controller_pct'] for r in lat]):.1f} %")
        lock = [r for r in summary.get(("lockstep", variant), []) if "speed" in r]
        if lock:
            cpu = (f"the process {med([r['cpu_us_per_period_simulator'] for r in lock]):.0f} us"
                   if lock[0].get("composed") else
                   f"simulator {med([r['cpu_us_per_period_simulator'] for r in lock]):.0f} us, controller "
                   f"{med([r['cpu_us_per_period_controller'] for r in lock]):.0f} us")
            parts.append(f"lock-step {med([r['speed'] for r in lock]):.2f} x real time, CPU per period: {cpu} "
                         "(runs: " + ", ".join(f"{r['speed']:.2f}" for r in lock) + ")")
        wall = [r for r in summary.get(("wall", variant), []) if "physics_rate_hz" in r]
        if wall:
            parts.append(
                "real time: late steps "
                f"{med([100.0 * r['late_steps_in_window'] / r['steps_in_window'] for r in wall]):.2f} %, "
                f"command interval p99 {med([r['cmd_publish_interval']['p99'] for r in wall]):.0f} us, "
                f"compute max {med([r['compute_max_ms'] for r in wall]) * 1e3:.0f} us"
            )
        print(f"{variant:18s} " + "; ".join(parts))
    print()


# -- main ----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:  # noqa: PLR0912, PLR0915 (the options and the rounds of one benchmark run)
    """Run the node benchmarks; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="short windows (10 s real time, 5 s latency, 5 s lock-step)")
    p.add_argument("--wall-duration", type=float, default=None, help="real-time window [s] (default 60)")
    p.add_argument("--latency-duration", type=float, default=None, help="latency window, each of two [s] (default 10)")
    p.add_argument("--lockstep-duration", type=float, default=None, help="lock-step window [s] (default 15)")
    p.add_argument("--only", choices=("compute", "wall", "latency", "lockstep"), action="append",
                   help="run only these parts (repeatable; default all)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: from the process id)")
    p.add_argument("--variant", action="append", default=None,
                   help="what-if variant of the nodes, a comma-joined list of: stock, gc_freeze, events "
                   "(bench/_node_variant.py); node parameters NAME:=VALUE (both nodes) or NODE:NAME:=VALUE (one); "
                   "tree=DIR (the nodes' code from the source tree DIR, e.g. the commit before a change); "
                   "env:NAME=VALUE (an environment variable of both nodes); pin (a CPU per node); timeline, "
                   "null_simulator, null_controller (where a lock-step period goes, bench/_whatif.py); repeat to "
                   "compare variants in one run, alternating (default: stock, the console scripts as installed)")
    p.add_argument("--rounds", type=int, default=1, help="with several variants: rounds of alternation (default 1)")
    p.add_argument("--role", choices=("orchestrator", "probe"), default="orchestrator", help=argparse.SUPPRESS)
    p.add_argument("--namespace", default="", help=argparse.SUPPRESS)
    p.add_argument("--peer-pid", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--result", default="", help=argparse.SUPPRESS)
    p.add_argument("--duration", type=float, default=10.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "probe":
        return run_probe(args)
    global VARIANT  # noqa: PLW0603  (the variant of the run in progress)
    variants = args.variant or ["stock"]
    VARIANT = variants[0]
    wall_s = args.wall_duration or (10.0 if args.quick else 60.0)
    lat_s = args.latency_duration or (5.0 if args.quick else 10.0)
    lock_s = args.lockstep_duration or (5.0 if args.quick else 15.0)
    parts = args.only or ["compute", "wall", "latency", "lockstep"]
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    namespace = f"/bench_nodes_{os.getpid()}"
    env = ros_env(domain_id)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    print_header("bench_nodes: simulator and controller nodes at work", modules=("numpy", "numba", "psutil", "rclpy"),
                 extra=[f"ros     : RMW {env['RMW_IMPLEMENTATION']}, ROS_DOMAIN_ID {domain_id}, namespace {namespace}, "
                        f"params {CONFIG.relative_to(CONFIG.parents[1])}",
                        f"nodes   : variant(s) {', '.join(variants)}" + ("" if variants == ["stock"] else
                                                                         " (bench/_node_variant.py)")
                        + (f", {args.rounds} rounds alternating" if len(variants) > 1 or args.rounds > 1 else "")])
    t_start = time.monotonic()
    if "compute" in parts:
        bench_compute(5)
    code = 0
    if any(x in parts for x in ("wall", "latency", "lockstep")):
        import rclpy

        rclpy.init(args=None)
        monitor = Monitor(namespace)
        try:
            with tempfile.TemporaryDirectory(prefix="bench_nodes_") as tmp:
                log_dir = Path(tmp)
                several = len(variants) > 1 or args.rounds > 1
                summary: dict[tuple[str, str], list[dict[str, Any]]] = {}
                for part in ("wall", "latency", "lockstep"):
                    if part not in parts:
                        continue
                    for rnd in range(args.rounds):
                        for variant in variants:
                            VARIANT = variant
                            run_dir = log_dir / f"{part}_{variant}_{rnd}"
                            if several:
                                print(f"[variant {variant}, round {rnd + 1} of {args.rounds}]")
                            try:
                                if part == "wall":
                                    r = run_wall(monitor, env, namespace, run_dir, wall_s)
                                    print_wall(r, wall_s)
                                elif part == "latency":
                                    r = run_latency(env, namespace, run_dir, lat_s, domain_id)
                                    print_latency(r)
                                else:
                                    r = run_lockstep(monitor, env, namespace, run_dir, lock_s)
                                    print_lockstep(r)
                                summary.setdefault((part, variant), []).append(r)
                            except BenchFailure as exc:
                                print(f"## {part}: FAILED: {exc}\n")
                                code = 1
                            sys.stdout.flush()
                if several:
                    print_summary(summary, variants)
        finally:
            monitor.close()
            rclpy.try_shutdown()
    print(f"(wall time of this run: {time.monotonic() - t_start:.0f} s)")
    return code


if __name__ == "__main__":
    sys.exit(main())
