"""The ``replay`` executable, live: a synthetic bag replayed to a subscriber process.

The bag (written with our BagWriter) holds /controller/status "tracking" (transient
local, depth 1) just before 100 /odom messages spaced 20 ms apart (volatile) whose
pose.x is the message index. A subscriber process records what arrives, when
(monotonic clock), and the publishers' QoS as the ROS graph reports them. Replays start
only when their topics have a subscriber (``--wait-for-subscribers``), so nothing is
lost to discovery.

Why the transient-local check is sound: a TRANSIENT_LOCAL subscription is incompatible
with a VOLATILE publisher (offered durability must be at least the requested one), so
receiving the status on such a subscription, and on one created late (after half of the
odometry), shows that the replay publishes it transient local with its history.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_messages import odometry_cdr, string_cdr
from conftest import Processes, executable

from asoc_ugv_sim.bag import BagWriter, make_qos

T0_NS = 1_750_000_000_000_000_000
SPACING_NS = 20_000_000  # recorded /odom spacing [ns]
N = 100

SUBSCRIBER = r"""
import faulthandler, json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, DurabilityPolicy, ReliabilityPolicy
from nav_msgs.msg import Odometry
from std_msgs.msg import String
from rosgraph_msgs.msg import Clock

out, odom_topic, need, want_late = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"
rclpy.init()
node = Node("test_subscriber")
got = {"odom": [], "status": [], "late_status": [], "clock": [], "durability": {}}
latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
late = []

def on_odom(m):
    got["odom"].append((time.monotonic_ns(), m.pose.pose.position.x))
    if want_late and len(got["odom"]) == need // 2 and not late:
        late.append(node.create_subscription(String, "/controller/status",
                                             lambda s: got["late_status"].append(s.data), latched))
        for topic in (odom_topic, "/controller/status"):
            got["durability"][topic] = [int(p.qos_profile.durability) for p in node.get_publishers_info_by_topic(topic)]

node.create_subscription(Odometry, odom_topic, on_odom, QoSProfile(depth=1000))
node.create_subscription(String, "/controller/status", lambda s: got["status"].append(s.data), latched)
node.create_subscription(Clock, "/clock",
                         lambda c: got["clock"].append((time.monotonic_ns(), c.clock.sec * 10**9 + c.clock.nanosec)),
                         QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
print("ready", flush=True)
deadline = time.monotonic() + 60
while time.monotonic() < deadline and not (len(got["odom"]) >= need and (not want_late or got["late_status"])):
    rclpy.spin_once(node, timeout_sec=0.05)
with open(out, "w") as f:
    json.dump(got, f)
print("done", len(got["odom"]), flush=True)
# The result is written; the test reads it on "done". Should the DDS teardown below ever hang,
# say where and leave (the test's process group would kill it anyway).
faulthandler.dump_traceback_later(15, exit=True)
node.destroy_node()
rclpy.shutdown()
"""


def _write_bag(path: Path) -> None:
    with BagWriter(path) as bag:
        bag.add_topic(
            "/controller/status", "std_msgs/msg/String", qos=[make_qos(durability="transient_local", depth=1)]
        )
        bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos=[make_qos()])
        bag.write("/controller/status", T0_NS - 1_000_000, string_cdr("tracking"))
        for k in range(N):
            bag.write(
                "/odom", T0_NS + k * SPACING_NS, odometry_cdr(k * SPACING_NS, (float(k), 0.0, 0.0), (1.0, 0.0, 0.0))
            )


def _subscriber(
    processes: Processes, tmp_path: Path, odom_topic: str, need: int, want_late: bool
) -> tuple[subprocess.Popen[bytes], Path]:
    script = tmp_path / "subscriber.py"
    script.write_text(SUBSCRIBER)
    out = tmp_path / "received.json"
    proc = processes.start(
        "subscriber", [sys.executable, str(script), str(out), odom_topic, str(need), "1" if want_late else "0"]
    )
    assert processes.wait_for_log("subscriber", "ready", 60), processes.log("subscriber")
    return proc, out


def _wait(proc: subprocess.Popen[bytes], timeout: float) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{proc.args[0]} did not exit within {timeout} s")


def _wait_done(processes: Processes, timeout: float) -> bool:
    """The subscriber wrote its result file: it says "done" once the file is closed."""
    return processes.wait_for_log("subscriber", "done", timeout)


def test_replay_timing_order_qos_and_clock(processes: Processes, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _write_bag(bag)
    _, out = _subscriber(processes, tmp_path, "/odom", N, want_late=True)
    rep = processes.start(
        "replay", [executable("replay"), str(bag), "--rate", "2", "--wait-for-subscribers", "--wait-timeout", "30"]
    )
    assert _wait(rep, 90) == 0, processes.log("replay")
    assert f"replay finished: {N + 1} messages published" in processes.log("replay")
    assert _wait_done(processes, 60), processes.log("subscriber")
    got = json.loads(out.read_text())

    # Same messages, in order.
    arrivals = np.array([t for t, _ in got["odom"]]) * 1e-9
    assert [x for _, x in got["odom"]] == [float(k) for k in range(N)]
    # Recorded spacing 20 ms at rate 2 -> 10 ms; the whole run 99 * 10 ms = 0.99 s (at rate 1
    # it would be 1.98 s). Loose bounds: the machine is shared.
    gaps = np.diff(arrivals)
    assert 0.005 < float(np.median(gaps)) < 0.02, np.median(gaps)
    assert 0.75 < arrivals[-1] - arrivals[0] < 1.5, arrivals[-1] - arrivals[0]

    # Transient local stays transient local (see the module docstring), volatile stays volatile.
    assert got["status"] == ["tracking"]
    assert got["late_status"] == ["tracking"]
    transient_local, volatile = 1, 2  # rmw durability policy values
    assert got["durability"]["/controller/status"] == [transient_local]
    assert got["durability"]["/odom"] == [volatile]

    # /clock carries the bag time and advances at the rate: bag ns per wall ns ~ 2.
    clock = np.array(got["clock"], dtype=np.int64)
    assert len(clock) > 20
    assert np.all(np.diff(clock[:, 1]) >= 0)
    assert clock[0, 1] >= T0_NS - 1_000_000 and clock[-1, 1] <= T0_NS + N * SPACING_NS
    moving = (clock[:, 1] > T0_NS) & (clock[:, 1] < T0_NS + (N - 1) * SPACING_NS)
    c = clock[moving]
    speed = (c[-1, 1] - c[0, 1]) / (c[-1, 0] - c[0, 0])
    assert 1.5 < speed < 2.5, speed
    print(f"replay at rate 2: median gap {1e3 * np.median(gaps):.2f} ms (p95 {1e3 * np.percentile(gaps, 95):.2f} ms), "
          f"span {arrivals[-1] - arrivals[0]:.3f} s, clock speed {speed:.3f}")


def test_replay_filter_remap_offset_loop(processes: Processes, tmp_path: Path) -> None:
    # --start 1.0 s skips odometry 0..49 (and the status before them); --topics keeps /odom only,
    # published on /odom_replayed; --loop starts over at message 50 after 99.
    bag = tmp_path / "bag"
    _write_bag(bag)
    need = 120
    _, out = _subscriber(processes, tmp_path, "/odom_replayed", need, want_late=False)
    rep = processes.start(
        "replay",
        [
            executable("replay"),
            str(bag),
            "--topics",
            "/odom",
            "--remap",
            "/odom:=/odom_replayed",
            "--start",
            "1.0",
            "--loop",
            "--rate",
            "4",
            "--wait-for-subscribers",
            "--wait-timeout",
            "30",
            "--clock-rate",
            "0",
        ],
    )
    assert _wait_done(processes, 90), processes.log("subscriber")
    assert rep.poll() is None  # looping: still running
    assert processes.stop("replay", signal.SIGINT) == 0, processes.log("replay")
    got = json.loads(out.read_text())
    xs = [x for _, x in got["odom"]][:need]
    assert xs == [float(k) for k in [*range(50, 100), *range(50, 100), *range(50, 70)]]
    assert got["status"] == []  # filtered out
    assert got["clock"] == []  # --clock-rate 0: no /clock


@pytest.mark.parametrize(
    ("case", "code", "expected"),
    [
        ("missing", 1, "no such bag"),
        ("truncated", 1, "recorder --recover"),
        ("unknown_topic", 2, "/nope"),
    ],
)
def test_replay_errors(processes: Processes, tmp_path: Path, case: str, code: int, expected: str) -> None:
    bag = tmp_path / "bag"
    argv = [executable("replay"), str(bag)]
    if case != "missing":
        _write_bag(bag)
    if case == "truncated":
        f = bag / "bag_0.mcap"
        f.write_bytes(f.read_bytes()[:-100])
    if case == "unknown_topic":
        argv += ["--topics", "/nope"]
    proc = processes.start("replay", argv)
    assert _wait(proc, 30) == code, processes.log("replay")
    assert expected in processes.log("replay")
