"""Recorder headroom: how many messages per second it records without losing one.

Run: ``.venv/bin/python bench/bench_recorder.py`` (about 1.5 minutes; ``--quick`` for less).

Part 1, load: a generator process publishes small messages
(``std_msgs/Float64MultiArray`` of 8 values, 100 bytes of CDR, the size of a
torque command; sequence number and phase in the payload) on one topic, in
phases of increasing rate (``--rates``, then as fast as it can), with the
system's QoS (reliable, volatile, depth 10; ``--pub-depth`` to change it). The
``recorder`` (default options: zstd, queue depth 1000) records the topic; after
it is stopped the bag is read back with the ``mcap`` library and every phase's
payload sequence numbers are counted: lost = published - recorded. The
recorder's CPU use per phase comes from psutil.

Part 2, the system: simulator and controller (lock-step, the demo's mode and
the system's highest message rate; then real time) with the recorder recording
every topic; afterwards every topic's DDS publication sequence numbers in the
bag are checked for gaps (a gap is a lost message).

Target: >= 10 000 msg/s recorded with no loss, and no message lost at the full
system rate.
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
from collections import defaultdict
from pathlib import Path
from typing import Any

from _common import print_header
from _ros import BIN, CONFIG, Procs, ros_env

SCRIPT = Path(__file__).resolve()
DEFAULT_RATES = (1000, 2000, 5000, 10000, 15000, 20000)


# -- the load generator (child process) ----------------------------------------------------------


def run_generator(args: argparse.Namespace) -> int:
    """Publish the load (the child process's role); returns the exit code."""
    import psutil
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    rclpy.init(args=None)
    node = rclpy.create_node("bench_load")
    qos = QoSProfile(depth=args.pub_depth, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(Float64MultiArray, args.topic, qos)
    recorder = psutil.Process(args.peer_pid)
    me = psutil.Process()
    result: dict[str, Any] = {"phases": []}
    try:
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if pub.get_subscription_count() == 0:
            result["error"] = "the recorder never subscribed (30 s)"
            return 1
        time.sleep(1.0)  # let the match settle on both sides
        msg = Float64MultiArray()
        values = [0.0] * 8
        seq = 0
        rates: list[float] = [float(r) for r in args.rates] + ([math.inf] if args.max_phase else [])
        for phase, rate in enumerate(rates):
            first = seq
            c_rec0, c_me0 = recorder.cpu_times(), me.cpu_times()
            t0 = time.perf_counter()
            end = t0 + args.phase_duration
            while True:
                now = time.perf_counter()
                if now >= end:
                    break
                due = (args.phase_duration * 1e9 if math.isinf(rate) else int((now - t0) * rate)) - (seq - first)
                if due <= 0:
                    time.sleep(0.0002)
                    continue
                for _ in range(int(min(due, 200))):
                    values[0] = float(seq)
                    values[1] = float(phase)
                    msg.data = values
                    pub.publish(msg)
                    seq += 1
            t1 = time.perf_counter()
            c_rec1, c_me1 = recorder.cpu_times(), me.cpu_times()
            wall = t1 - t0
            result["phases"].append({
                "phase": phase,
                "target_rate": None if math.isinf(rate) else rate,
                "sent": seq - first,
                "wall_s": wall,
                "rate": (seq - first) / wall,
                "cpu_recorder_pct": 100.0 * (c_rec1.user + c_rec1.system - c_rec0.user - c_rec0.system) / wall,
                "cpu_generator_pct": 100.0 * (c_me1.user + c_me1.system - c_me0.user - c_me0.system) / wall,
            })
            time.sleep(args.pause)  # let the recorder drain before the next phase
        return 0
    finally:
        Path(args.result).write_text(json.dumps(result), encoding="utf-8")
        node.destroy_node()
        rclpy.try_shutdown()


# -- reading the bag back --------------------------------------------------------------------------


def read_bag(bag: Path) -> tuple[dict[str, str], list[tuple[str, int, int, int, bytes]]]:
    """(topic -> type, [(topic, log_time_ns, publish_time_ns, sequence, data)]) of every MCAP file in ``bag``."""
    from mcap.reader import make_reader

    types: dict[str, str] = {}
    out = []
    for path in sorted(bag.glob("*.mcap")):
        with path.open("rb") as f:
            for schema, channel, message in make_reader(f).iter_messages():
                types[channel.topic] = schema.name if schema else "?"
                out.append((channel.topic, message.log_time, message.publish_time, message.sequence, message.data))
    return types, out


def _publisher_key(msgtype: str, data: bytes) -> str:
    """Who published a message on a topic with several publishers; '' otherwise.

    The topics with several publishers are /diagnostics, /rosout and /parameter_events.
    """
    if msgtype not in ("diagnostic_msgs/msg/DiagnosticArray", "rcl_interfaces/msg/Log",
                       "rcl_interfaces/msg/ParameterEvent"):
        return ""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Log, ParameterEvent
    from rclpy.serialization import deserialize_message

    if msgtype == "rcl_interfaces/msg/Log":
        return deserialize_message(data, Log).name
    if msgtype == "rcl_interfaces/msg/ParameterEvent":
        return deserialize_message(data, ParameterEvent).node
    msg = deserialize_message(data, DiagnosticArray)
    return msg.status[0].name.split(":")[0] if msg.status else ""


def sequence_gaps(seqs: list[int]) -> tuple[int, int]:
    """(missing, duplicates) between the first and the last sequence number seen."""
    if not seqs:
        return 0, 0
    s = sorted(seqs)
    distinct = len(set(s))
    return (s[-1] - s[0] + 1) - distinct, len(s) - distinct


# -- part 1: load ----------------------------------------------------------------------------------


def _recorder_cmd(variant: str) -> list[str]:
    """The recorder's command line: the console script, or wrapped in a what-if variant (bench/_node_variant.py)."""
    if variant == "stock":
        return [str(BIN / "recorder")]
    return [sys.executable, str(SCRIPT.parent / "_node_variant.py"), variant, "asoc_ugv_sim.recorder_node",
            "--no-program-name"]


def run_load(env: dict[str, str], log_dir: Path, args: argparse.Namespace) -> dict[str, Any]:
    """Record the generated load and read the bag back (part 1)."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    topic = f"/bench_recorder_{os.getpid()}/load"
    bag = log_dir / "load_bag"
    result_path = log_dir / "load.json"
    with Procs(log_dir / "load", env) as procs:
        rec = procs.start("recorder", [*_recorder_cmd(args.variant), "-o", str(bag), "--status-period", "0",
                                       "--compression", args.compression, topic])
        gen_argv = [sys.executable, str(SCRIPT), "--role", "generator", "--topic", topic, "--peer-pid", str(rec.pid),
                    "--result", str(result_path), "--phase-duration", str(args.phase_duration),
                    "--pause", str(args.pause), "--pub-depth", str(args.pub_depth), "--rates",
                    *[str(r) for r in args.rates]]
        if not args.no_max:
            gen_argv.append("--max-phase")
        gen = procs.start("generator", gen_argv)
        budget = 60.0 + (len(args.rates) + 1) * (args.phase_duration + args.pause)
        try:
            gen.wait(timeout=budget)
        except subprocess.TimeoutExpired:
            return {"error": f"generator did not finish in {budget:.0f} s:\n{procs.log('generator')}"}
        code = procs.stop("recorder")
        if code != 0:
            return {"error": f"recorder exited {code}:\n{procs.log('recorder')}"}
        gen_result = json.loads(result_path.read_text(encoding="utf-8")) if result_path.exists() else {}
        if "error" in gen_result or gen.returncode != 0:
            return {"error": f"generator: {gen_result.get('error', gen.returncode)}:\n{procs.log('generator')}"}
    _, messages = read_bag(bag)
    per_phase: dict[int, list[int]] = defaultdict(list)
    dds_seq: list[int] = []
    log_times: dict[int, list[int]] = defaultdict(list)
    for t, log_ns, _pub_ns, dseq, data in messages:
        if t != topic:
            continue
        m = deserialize_message(data, Float64MultiArray)
        phase = int(m.data[1])
        per_phase[phase].append(int(m.data[0]))
        log_times[phase].append(log_ns)
        dds_seq.append(dseq)
    for ph in gen_result["phases"]:
        got = per_phase.get(ph["phase"], [])
        ph["recorded"] = len(set(got))
        ph["duplicates"] = len(got) - len(set(got))
        ph["lost"] = ph["sent"] - ph["recorded"]
        lt = sorted(log_times.get(ph["phase"], []))
        ph["receive_span_s"] = (lt[-1] - lt[0]) * 1e-9 if len(lt) > 1 else float("nan")
    missing, dups = sequence_gaps(dds_seq)
    return {"phases": gen_result["phases"], "dds_missing": missing, "dds_duplicates": dups,
            "bag_bytes": sum(p.stat().st_size for p in bag.glob("*.mcap"))}


def print_load(r: dict[str, Any], args: argparse.Namespace) -> None:
    """Print the results of part 1."""
    print(f"## 1. load: Float64MultiArray(8) on one topic, publisher QoS reliable/volatile/depth {args.pub_depth}, "
          f"recorder --compression {args.compression} (queue depth 1000), {args.phase_duration:g} s per phase"
          + ("" if args.variant == "stock" else f"; recorder variant {args.variant} (bench/_node_variant.py)"))
    if "error" in r:
        print(f"FAILED: {r['error']}\n")
        return
    print(f"{'target [msg/s]':>14s} {'published [msg/s]':>18s} {'sent':>8s} {'recorded':>9s} {'lost':>7s} "
          f"{'recorder CPU':>13s} {'generator CPU':>14s}")
    best = 0.0
    for ph in r["phases"]:
        target = "max" if ph["target_rate"] is None else f"{ph['target_rate']:.0f}"
        print(f"{target:>14s} {ph['rate']:18,.0f} {ph['sent']:8d} {ph['recorded']:9d} {ph['lost']:7d} "
              f"{ph['cpu_recorder_pct']:12.0f}% {ph['cpu_generator_pct']:13.0f}%")
        if ph["lost"] == 0 and ph["duplicates"] == 0:
            best = max(best, ph["rate"])
    print(f"highest rate recorded with no loss: {best:,.0f} msg/s (target >= 10 000): "
          f"{'met' if best >= 10000 else 'NOT met'}")
    print(f"DDS publication sequence numbers in the bag: {r['dds_missing']} missing, {r['dds_duplicates']} duplicated; "
          f"bag {r['bag_bytes'] / 1e6:.1f} MB")
    print()


# -- part 2: the system ----------------------------------------------------------------------------


def _wait_for_subscriber(topic: str, node_name: str, timeout: float) -> bool:
    """Poll the ROS graph until ``node_name`` subscribes to ``topic``."""
    import rclpy

    if not rclpy.ok():
        rclpy.init(args=None)
    node = rclpy.create_node(f"bench_recorder_graph_{os.getpid()}")
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(i.node_name == node_name for i in node.get_subscriptions_info_by_topic(topic)):
                return True
            rclpy.spin_once(node, timeout_sec=0.1)
        return False
    finally:
        node.destroy_node()


def run_system(env: dict[str, str], log_dir: Path, mode: str, duration: float) -> dict[str, Any]:
    """Record the running system in ``mode`` (part 2)."""
    import psutil

    ns = f"/bench_recorder_{os.getpid()}_{mode}"
    bag = log_dir / f"system_{mode}_bag"
    lockstep = mode == "lockstep"

    def node(name: str, params: list[str]) -> list[str]:
        argv = [str(BIN / name), "--ros-args", "--params-file", str(CONFIG), "-r", f"__ns:={ns}"]
        for p in params:
            argv += ["-p", p]
        return argv

    with Procs(log_dir / f"system_{mode}", env) as procs:
        rec = procs.start("recorder", [str(BIN / "recorder"), "-o", str(bag), "--status-period", "0"])
        time.sleep(1.0)
        procs.start("simulator", node("simulator", [f"time_mode:={mode}"]))
        procs.start("controller", node("controller", [f"lockstep:={'true' if lockstep else 'false'}",
                                                      f"use_sim_time:={'true' if lockstep else 'false'}"]))
        time.sleep(2.0)  # the recorder subscribes to the new topics (discovery every 0.5 s)
        # send_path waits for *a* subscriber of /path, and the recorder is one: wait until the
        # controller's subscription is in the graph too, or the path may go to the recorder only.
        if not _wait_for_subscriber(f"{ns}/path", "controller", 30.0):
            return {"error": f"the controller never subscribed to {ns}/path:\n{procs.log('controller')}"}
        sender = procs.start("send_path", [str(BIN / "send_path"), "--shape", "figure_eight", "--size", "1.5",
                                           "--wait", "30", "--linger", "5", "--ros-args", "-r", f"__ns:={ns}"])
        try:  # it exits once the controller has acknowledged the path: the run is going from then on
            sender.wait(timeout=45.0)
        except subprocess.TimeoutExpired:
            return {"error": f"send_path did not finish:\n{procs.log('send_path')}"}
        if sender.returncode != 0:
            return {"error": f"send_path exited {sender.returncode}:\n{procs.log('send_path')}"}
        r = psutil.Process(rec.pid)
        c0 = r.cpu_times()
        t0 = time.monotonic()
        while time.monotonic() - t0 < duration:
            time.sleep(0.2)
            dead = [n for n in procs.dead() if n != "send_path"]
            if dead:
                return {"error": f"{dead[0]} exited:\n{procs.log(dead[0])}"}
        c1 = r.cpu_times()
        wall = time.monotonic() - t0
        for name in ("controller", "simulator"):
            procs.stop(name)
        time.sleep(0.5)
        code = procs.stop("recorder")
        if code != 0:
            return {"error": f"recorder exited {code}:\n{procs.log('recorder')}"}
        path_log = procs.log("send_path")
    types, messages = read_bag(bag)
    by_topic: dict[str, list[tuple[int, int, bytes]]] = defaultdict(list)
    for t, log_ns, _pub_ns, seq, data in messages:
        by_topic[t].append((log_ns, seq, data))
    rows = []
    for t in sorted(by_topic):
        entries = by_topic[t]
        times = sorted(e[0] for e in entries)
        span = (times[-1] - times[0]) * 1e-9 if len(times) > 1 else 0.0
        # Sequence numbers count per publisher: split topics with several publishers by who sent each message.
        groups: dict[str, list[int]] = defaultdict(list)
        for _, seq, data in entries:
            groups[_publisher_key(types[t], data)].append(seq)
        missing = dups = 0
        for seqs in groups.values():
            m, d = sequence_gaps(seqs)
            missing += m
            dups += d
        rows.append({"topic": t, "type": types[t], "count": len(entries), "rate": len(entries) / span if span else 0.0,
                     "missing": missing, "duplicates": dups, "publishers": len(groups)})
    total = len(messages)
    span = (max(m[1] for m in messages) - min(m[1] for m in messages)) * 1e-9 if messages else 0.0
    return {"rows": rows, "total": total, "rate": total / span if span else 0.0, "wall_s": wall,
            "cpu_recorder_pct": 100.0 * (c1.user + c1.system - c0.user - c0.system) / wall,
            "send_path": path_log.strip().splitlines()[-1:] if path_log else []}


def print_system(mode: str, r: dict[str, Any]) -> None:
    """Print the results of part 2."""
    print(f"## 2. the system recorded: simulator ({mode}) + controller, every topic")
    if "error" in r:
        print(f"FAILED: {r['error']}\n")
        return
    print(f"{'topic':64s} {'messages':>9s} {'rate [Hz]':>10s} {'publishers':>10s} {'missing':>8s} {'dup':>4s}")
    for row in r["rows"]:
        print(f"{row['topic']:64s} {row['count']:9d} {row['rate']:10.1f} {row['publishers']:10d} {row['missing']:8d} "
              f"{row['duplicates']:4d}")
    lost = sum(row["missing"] for row in r["rows"])
    print(f"total {r['total']} messages, {r['rate']:.0f} msg/s over the recording; recorder CPU "
          f"{r['cpu_recorder_pct']:.0f} % of one core; messages lost (sequence gaps): {lost}")
    print()


def main(argv: list[str] | None = None) -> int:
    """Run the recorder benchmarks; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="shorter phases and system runs")
    p.add_argument("--rates", type=float, nargs="+", default=list(DEFAULT_RATES), help="load phases [msg/s]")
    p.add_argument("--no-max", action="store_true", help="no final as-fast-as-possible phase")
    p.add_argument("--phase-duration", type=float, default=None, help="seconds per load phase (default 4, quick 2)")
    p.add_argument("--pause", type=float, default=1.5, help="pause between phases [s] (default 1.5)")
    p.add_argument("--pub-depth", type=int, default=10, help="publisher history depth (default 10, the system's QoS)")
    p.add_argument("--compression", choices=("none", "lz4", "zstd"), default="zstd", help="recorder compression")
    p.add_argument("--system-duration", type=float, default=None, help="seconds per system run (default 12, quick 5)")
    p.add_argument("--only", choices=("load", "system"), action="append", help="run only these parts")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: from the process id)")
    p.add_argument(
        "--variant",
        default="stock",
        help="load part: run the recorder as a what-if variant (stock, events, gc_freeze; bench/_node_variant.py)",
    )
    p.add_argument(
        "--keep", type=Path, default=None, help="keep logs and bags in this new directory (default: deleted)"
    )
    p.add_argument("--role", choices=("orchestrator", "generator"), default="orchestrator", help=argparse.SUPPRESS)
    p.add_argument("--topic", default="", help=argparse.SUPPRESS)
    p.add_argument("--peer-pid", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--result", default="", help=argparse.SUPPRESS)
    p.add_argument("--max-phase", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.phase_duration is None:
        args.phase_duration = 2.0 if args.quick else 4.0
    if args.role == "generator":
        return run_generator(args)
    system_s = args.system_duration or (5.0 if args.quick else 12.0)
    parts = args.only or ["load", "system"]
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    env = ros_env(domain_id)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION")})
    print_header("bench_recorder: recorder headroom", modules=("psutil", "rclpy", "rosbags", "mcap"),
                 extra=[f"ros     : RMW {env['RMW_IMPLEMENTATION']}, ROS_DOMAIN_ID {domain_id}, discovery LOCALHOST"])
    t_start = time.monotonic()
    code = 0
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        log_dir = Path(tmp) if args.keep is None else args.keep
        log_dir.mkdir(parents=True, exist_ok=args.keep is None)
        if "load" in parts:
            r = run_load(env, log_dir, args)
            print_load(r, args)
            code |= "error" in r
            sys.stdout.flush()
        if "system" in parts:
            for mode in ("lockstep", "wall"):
                r = run_system(env, log_dir, mode, system_s)
                print_system(mode, r)
                code |= "error" in r
                sys.stdout.flush()
    print(f"(wall time of this run: {time.monotonic() - t_start:.0f} s)")
    import rclpy

    rclpy.try_shutdown()
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
