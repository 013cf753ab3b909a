"""The bare rclpy floor: what two Python ROS processes cost at our message types and rates, no maths.

Run: ``.venv/bin/python bench/bench_rclpy_floor.py`` (about 45 s; ``--duration 5`` for less).

Two processes on this machine, as the simulator and the controller are:

* ``source`` publishes ``nav_msgs/Odometry`` at 200 Hz from a timer (reliable,
  volatile, depth 10, as ``/odom``), with a sequence number in the pose;
* ``echo`` answers every odometry message with a ``std_msgs/Float64MultiArray``
  of 8 values (as ``/wheel_torque_controller/commands``) carrying that number back.

The source measures the echo latency (odometry published -> command received,
one clock, so no clock offset), its timer's period jitter, the command
inter-arrival jitter, and losses; both processes' CPU use comes from psutil over
the same window. This is the floor under the controller node's
odometry-to-torque latency (``bench_nodes.py`` measures that against this floor
in the same run). By default it is measured with rclpy's default single-threaded
executor (what ``rclpy.spin`` uses) and with the experimental ``EventsExecutor``.

Isolation: its own ROS_DOMAIN_ID (from the process id, or ``--domain-id``),
localhost discovery, topic names under ``/bench_floor_<pid>``; both processes
are stopped at the end whatever happens.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import print_header
from _ros import Procs, percentiles, ros_env

SCRIPT = Path(__file__).resolve()
QOS_DEPTH = 10


# -- the two roles (child processes) -------------------------------------------------------------


def _qos() -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=QOS_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def _executor(kind: str) -> Any:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def _spin(executor: Any, kind: str, until: Any = None) -> None:
    """Spin until shutdown (or until the future ``until`` is done).

    The ``EventsExecutor`` of these rclpy 7.1.6 wheels busy-loops in ``spin()`` and
    ``spin_until_future_complete()`` (a full core, and SIGINT does not stop it), while
    ``spin_once`` works; so it is driven by ``spin_once`` here.
    """
    import rclpy

    if kind == "events":
        while rclpy.ok() and not (until is not None and until.done()):
            executor.spin_once(timeout_sec=0.1)
    elif until is None:
        executor.spin()
    else:
        executor.spin_until_future_complete(until)


def run_echo(args: argparse.Namespace) -> int:
    """Answer every Odometry with a Float64MultiArray of 8 values carrying its sequence number."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    class Echo(Node):
        def __init__(self) -> None:
            super().__init__("floor_echo")
            self._pub = self.create_publisher(Float64MultiArray, f"{args.prefix}/commands", _qos())
            self.create_subscription(Odometry, f"{args.prefix}/odom", self._on_odom, _qos())

        def _on_odom(self, msg: Odometry) -> None:
            out = Float64MultiArray()
            out.data = [msg.pose.pose.position.x, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            self._pub.publish(out)

    rclpy.init(args=None)
    node = Echo()
    executor = _executor(args.executor)
    executor.add_node(node)
    try:
        _spin(executor, args.executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_source(args: argparse.Namespace) -> int:
    """Publish Odometry at ``rate`` and time the echoes; write the figures as JSON to ``args.result``."""
    import psutil
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.task import Future
    from std_msgs.msg import Float64MultiArray

    me = psutil.Process()
    echo = psutil.Process(args.echo_pid)

    class Source(Node):
        def __init__(self) -> None:
            super().__init__("floor_source")
            self.done = Future()
            self._pub = self.create_publisher(Odometry, f"{args.prefix}/odom", _qos())
            self.create_subscription(Float64MultiArray, f"{args.prefix}/commands", self._on_command, _qos())
            self._seq = 0
            self._sent: dict[int, int] = {}  # seq -> monotonic ns at publish
            self.phase = "discovery"  # -> warmup -> measure -> drain
            self._phase_end = time.monotonic() + args.discovery_timeout
            self.latency_ns: list[int] = []
            self.timer_ns: list[int] = []
            self.arrival_ns: list[int] = []
            self.window_seqs: set[int] = set()
            self.received_in_window = 0
            self.cpu0: tuple[float, float, float] | None = None
            self.result: dict[str, Any] = {}
            self.create_timer(1.0 / args.rate, self._tick)

        def _cpu(self) -> tuple[float, float, float, float]:
            a = me.cpu_times()
            b = echo.cpu_times()
            c = psutil.cpu_times()
            busy = c.user + c.nice + c.system + c.irq + c.softirq + c.steal
            return time.monotonic(), a.user + a.system, b.user + b.system, busy

        def _tick(self) -> None:
            now = time.monotonic_ns()
            if self.phase == "measure":
                self.timer_ns.append(now)
            self._advance_phase()
            if self.phase == "drain" or self.done.done():
                return
            self._seq += 1
            msg = Odometry()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = "odom"
            msg.child_frame_id = "base_link"
            msg.pose.pose.position.x = float(self._seq)
            msg.pose.pose.orientation.w = 1.0
            self._sent[self._seq] = time.monotonic_ns()
            if self.phase == "measure":
                self.window_seqs.add(self._seq)
            self._pub.publish(msg)

        def _on_command(self, msg: Float64MultiArray) -> None:
            now = time.monotonic_ns()
            seq = int(msg.data[0])
            sent = self._sent.pop(seq, None)
            if self.phase == "discovery":
                self._set_phase("warmup", args.warmup)
            if sent is not None and seq in self.window_seqs:
                self.latency_ns.append(now - sent)
                self.arrival_ns.append(now)
                self.received_in_window += 1

        def _set_phase(self, phase: str, seconds: float) -> None:
            self.phase = phase
            self._phase_end = time.monotonic() + seconds

        def _advance_phase(self) -> None:
            if time.monotonic() < self._phase_end:
                return
            if self.phase == "discovery":
                self.result = {"error": f"no echo within {args.discovery_timeout} s (discovery failed)"}
                self.done.set_result(True)
            elif self.phase == "warmup":
                self.cpu0 = self._cpu()
                self._set_phase("measure", args.duration)
            elif self.phase == "measure":
                t1, me1, echo1, busy1 = self._cpu()
                t0, me0, echo0, busy0 = self.cpu0
                wall = t1 - t0
                self.result = {
                    "wall_s": wall,
                    "cpu_source_pct": 100.0 * (me1 - me0) / wall,
                    "cpu_echo_pct": 100.0 * (echo1 - echo0) / wall,
                    "cpu_machine_pct": 100.0 * (busy1 - busy0) / wall,  # all processes, all cores
                    "cores": psutil.cpu_count(),
                }
                self._set_phase("drain", 1.0)
            elif self.phase == "drain":
                sent = len(self.window_seqs)
                self.result.update({
                    "sent": sent,
                    "received": self.received_in_window,
                    "lost": sent - self.received_in_window,
                    "latency": percentiles(self.latency_ns),
                    "timer_period": percentiles(np.diff(self.timer_ns)),
                    "command_interarrival": percentiles(np.diff(np.sort(self.arrival_ns))),
                })
                self.done.set_result(True)

    rclpy.init(args=None)
    node = Source()
    executor = _executor(args.executor)
    executor.add_node(node)
    try:
        _spin(executor, args.executor, node.done)
    finally:
        result = node.result
        node.destroy_node()
        rclpy.try_shutdown()
    Path(args.result).write_text(json.dumps(result), encoding="utf-8")
    return 0 if "error" not in result else 1


# -- in-process costs ----------------------------------------------------------------------------


def inprocess_costs(domain_id: int) -> None:
    """Per-callback cost of the executors and per-message cost of publish, in this process.

    A timer that is always due is spun 2000 times: the time per callback is the
    executor's own overhead (wait-set building over every entity of the node, taking,
    dispatch), since the callback does nothing. Nodes as the controller has them
    (3 subscriptions, 5 publishers) with and without the parameter services.
    """
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import array

    import rclpy
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init(args=None)
    prefix = f"/bench_floor_cost_{os.getpid()}"
    try:
        print("## in-process: executor overhead per callback (a due timer doing nothing), best of 5 x 2000")
        cases = [
            ("timer only, parameter services (the default)", True, 0, 0, "single"),
            ("timer only, start_parameter_services=False", False, 0, 0, "single"),
            ("timer + 3 subscriptions + 5 publishers, parameter services", True, 3, 5, "single"),
            ("timer + 3 subscriptions + 5 publishers, no parameter services", False, 3, 5, "single"),
            ("timer + 3 subscriptions + 5 publishers, parameter services", True, 3, 5, "events"),
        ]
        for i, (label, services, subs, pubs, kind) in enumerate(cases):
            node = rclpy.create_node(f"bench_floor_cost_{i}", start_parameter_services=services)
            count = [0]

            def tick(count: list[int] = count) -> None:
                count[0] += 1

            node.create_timer(1e-6, tick)
            for j in range(subs):
                node.create_subscription(Odometry, f"{prefix}/sub{i}_{j}", lambda _m: None, _qos())
            for j in range(pubs):
                node.create_publisher(Float64MultiArray, f"{prefix}/pub{i}_{j}", _qos())
            executor = _executor(kind)
            executor.add_node(node)
            for _ in range(200):
                executor.spin_once(timeout_sec=0.01)
            best = float("inf")
            for _ in range(5):
                c0 = count[0]
                t0 = time.perf_counter()
                for _ in range(2000):
                    executor.spin_once(timeout_sec=0.01)
                best = min(best, (time.perf_counter() - t0) / max(1, count[0] - c0))
            print(f"  {label:62s} {kind:6s} {best * 1e6:7.1f} us")
            executor.shutdown()
            node.destroy_node()
        print("## in-process: publish() per message, no subscriber, best of 5 x 2000")
        node = rclpy.create_node("bench_floor_publish")
        js = JointState()
        js.name = [f"joint{i}" for i in range(12)]
        js.position = js.velocity = js.effort = array.array("d", [0.0] * 12)
        cmd = Float64MultiArray()
        cmd.data = array.array("d", [0.0] * 8)
        for name, msg in (("nav_msgs/Odometry", Odometry()), ("sensor_msgs/JointState (12 joints)", js),
                          ("std_msgs/Float64MultiArray (8)", cmd), ("geometry_msgs/Vector3Stamped", Vector3Stamped())):
            pub = node.create_publisher(type(msg), f"{prefix}/{type(msg).__name__}", _qos())
            best = float("inf")
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(2000):
                    pub.publish(msg)
                best = min(best, (time.perf_counter() - t0) / 2000)
            print(f"  {name:62s} {best * 1e6:7.1f} us")
        node.destroy_node()
        print()
    finally:
        rclpy.try_shutdown()


# -- the orchestrator ----------------------------------------------------------------------------


def measure_floor(executor: str, duration: float, rate: float, domain_id: int, log_dir: Path) -> dict[str, Any]:
    """Start echo and source with ``executor``, wait for the source's figures, stop both."""
    prefix = f"/bench_floor_{os.getpid()}_{executor}"
    common = ["--executor", executor, "--prefix", prefix]
    log_dir.mkdir(parents=True, exist_ok=True)
    result_path = log_dir / f"floor_{executor}.json"
    result_path.unlink(missing_ok=True)
    with Procs(log_dir, ros_env(domain_id)) as procs:
        echo = procs.start(f"echo_{executor}", [sys.executable, str(SCRIPT), "--role", "echo", *common])
        source = procs.start(f"source_{executor}", [
            sys.executable, str(SCRIPT), "--role", "source", *common, "--echo-pid", str(echo.pid),
            "--result", str(result_path), "--duration", str(duration), "--rate", str(rate)])
        try:
            source.wait(timeout=duration + 90.0)
        except subprocess.TimeoutExpired:
            return {"error": "source did not finish in time"}
        if not result_path.exists():
            return {"error": f"source exited {source.returncode} without figures:\n{procs.log(f'source_{executor}')}"}
        return json.loads(result_path.read_text(encoding="utf-8"))


def print_floor(executor: str, r: dict[str, Any], rate: float) -> None:
    """Print the floor measured with ``executor``."""
    if "error" in r:
        print(f"{executor}: FAILED: {r['error']}")
        return
    lat, per, arr = r["latency"], r["timer_period"], r["command_interarrival"]
    print(
        f"### executor: {executor}  ({r['wall_s']:.1f} s window, {r['sent']} sent = {r['sent'] / r['wall_s']:.1f} Hz, "
        f"{r['received']} echoed, {r['lost']} lost)"
    )
    print(f"echo latency, odometry published -> command received [us]: p50 {lat['p50']:8.0f}  p99 {lat['p99']:8.0f}  "
          f"max {lat['max']:8.0f}  mean {lat['mean']:8.0f}")
    print(
        f"source timer period (nominal {1e6 / rate:.0f}) [us]:              p50 {per['p50']:8.0f}  "
        f"p99 {per['p99']:8.0f}  max {per['max']:8.0f}"
    )
    print(f"command inter-arrival at the source [us]:                  p50 {arr['p50']:8.0f}  p99 {arr['p99']:8.0f}  "
          f"max {arr['max']:8.0f}")
    print(f"CPU (psutil, % of one core): source {r['cpu_source_pct']:5.1f} %, echo {r['cpu_echo_pct']:5.1f} %; "
          f"whole machine busy {r['cpu_machine_pct']:.0f} % of {100 * r['cores']} % (other work included)")
    print()


def main(argv: list[str] | None = None) -> int:
    """Run the floor benchmark (or one of its roles); returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=15.0, help="measurement window per executor [s] (default 15)")
    p.add_argument("--rate", type=float, default=200.0, help="odometry rate [Hz] (default 200, the control rate)")
    p.add_argument("--executor", choices=("single", "events", "both"), default="both",
                   help="rclpy executor in both processes (default: both, one after the other)")
    p.add_argument("--rounds", type=int, default=1,
                   help="repeat, alternating the executors, and print medians over the rounds (default 1)")
    p.add_argument("--no-inprocess", action="store_true", help="skip the in-process executor and publish costs")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: from the process id)")
    p.add_argument("--role", choices=("orchestrator", "source", "echo"), default="orchestrator", help=argparse.SUPPRESS)
    p.add_argument("--prefix", default="/bench_floor", help=argparse.SUPPRESS)
    p.add_argument("--echo-pid", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--result", default="", help=argparse.SUPPRESS)
    p.add_argument("--warmup", type=float, default=1.0, help=argparse.SUPPRESS)
    p.add_argument("--discovery-timeout", type=float, default=30.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == "echo":
        return run_echo(args)
    if args.role == "source":
        return run_source(args)
    executors = ["single", "events"] if args.executor == "both" and args.role == "orchestrator" else [args.executor]
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    env = ros_env(domain_id)
    print_header("bench_rclpy_floor: two bare rclpy processes, Odometry at 200 Hz -> Float64MultiArray(8) back",
                 modules=("numpy", "psutil", "rclpy"),
                 extra=[f"ros     : RMW {env['RMW_IMPLEMENTATION']}, ROS_DOMAIN_ID {domain_id}, "
                        f"discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}, QoS reliable/volatile/depth {QOS_DEPTH}"])
    if not args.no_inprocess:
        inprocess_costs(domain_id)
    failed = False
    results: dict[str, list[dict[str, Any]]] = {e: [] for e in executors}
    with tempfile.TemporaryDirectory(prefix="bench_floor_") as tmp:
        for rnd in range(args.rounds):
            for executor in executors:
                if args.rounds > 1:
                    print(f"[round {rnd + 1} of {args.rounds}]")
                r = measure_floor(executor, args.duration, args.rate, domain_id, Path(tmp) / f"{executor}_{rnd}")
                print_floor(executor, r, args.rate)
                failed |= "error" in r
                if "error" not in r:
                    results[executor].append(r)
                sys.stdout.flush()
    if args.rounds > 1:
        print(f"## medians over {args.rounds} rounds (executors alternating in time)")
        for executor, rs in results.items():
            if not rs:
                continue
            med = lambda key, sub=None, rs=rs: float(np.median([r[key][sub] if sub else r[key] for r in rs]))  # noqa: E731 (a one-line helper of this print)
            print(f"{executor:7s} latency p50 {med('latency', 'p50'):6.0f} us, p99 {med('latency', 'p99'):7.0f} us, "
                  f"max {med('latency', 'max'):7.0f} us; CPU source {med('cpu_source_pct'):5.1f} %, echo "
                  f"{med('cpu_echo_pct'):5.1f} %; lost {sum(r['lost'] for r in rs)} of {sum(r['sent'] for r in rs)}; "
                  f"machine busy {med('cpu_machine_pct'):.0f} %")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
