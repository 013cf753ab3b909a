"""The ``recorder`` executable, live: real processes, real DDS, the bag read back afterwards.

A small rclpy publisher (written to the test's folder and run as its own process)
publishes the system's message types at realistic rates, with content that encodes a
message counter: /odom, /joint_states and /controller/tracking_error at 100 Hz,
/wheel_torque_controller/commands at 200 Hz, and /controller/status (transient local)
with "idle" before the recorder is matched, then "tracking" and "complete". It starts
only when every topic has a subscriber, so every message it sends after that must be in
the bag (no loss at these rates), and it writes what it sent to a JSON file.

The bag is read back with rosbags and, independently, with mcap + mcap-ros2-support.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import Processes, executable, wait_until
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader as RosbagsReader

from asoc_ugv_sim.bag import BagReader, BagTruncatedError
from asoc_ugv_sim.bag.metadata import typestore
from asoc_ugv_sim.bag.views import read_odometry

PUBLISHER = r'''
"""Test publisher: the system's message types at realistic rates, with known content."""
import json, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, DurabilityPolicy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from geometry_msgs.msg import Vector3Stamped

duration, out, ack_timeout, wait_for = float(sys.argv[1]), sys.argv[2], float(sys.argv[3]), sys.argv[4].split(",")
rclpy.init()
node = Node("test_publisher")
vol = QoSProfile(depth=10)
lat = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pubs = {
    "/odom": node.create_publisher(Odometry, "/odom", vol),
    "/joint_states": node.create_publisher(JointState, "/joint_states", vol),
    "/wheel_torque_controller/commands": node.create_publisher(
        Float64MultiArray, "/wheel_torque_controller/commands", vol),
    "/controller/tracking_error": node.create_publisher(Vector3Stamped, "/controller/tracking_error", vol),
    "/controller/status": node.create_publisher(String, "/controller/status", lat),
}
sent = {t: 0 for t in pubs}
odom_sent_ns = []
pubs["/controller/status"].publish(String(data="idle"))  # latched: reaches the recorder later
sent["/controller/status"] += 1
deadline = time.monotonic() + 45
while time.monotonic() < deadline and not all(pubs[t].get_subscription_count() > 0 for t in wait_for):
    rclpy.spin_once(node, timeout_sec=0.05)
if not all(pubs[t].get_subscription_count() > 0 for t in wait_for):
    print("no subscribers after 45 s", flush=True)
    sys.exit(3)
time.sleep(0.3)  # matched in the graph; let the reliable readers finish setting up
print("publishing", flush=True)
pubs["/controller/status"].publish(String(data="tracking"))
sent["/controller/status"] += 1
t_start = time.monotonic()

def stamp(msg, i):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(1_000_000_000 + i * 10_000_000, 1_000_000_000)

def fast():
    i = sent["/wheel_torque_controller/commands"]
    pubs["/wheel_torque_controller/commands"].publish(Float64MultiArray(data=[float(i) + k / 8 for k in range(8)]))
    sent["/wheel_torque_controller/commands"] += 1

def slow():
    i = sent["/odom"]
    o = Odometry()
    stamp(o, i)
    o.header.frame_id, o.child_frame_id = "odom", "base_link"
    o.pose.pose.position.x, o.pose.pose.position.y = i * 1e-3, -i * 2e-3
    o.twist.twist.linear.x = 0.5
    odom_sent_ns.append(time.time_ns())
    pubs["/odom"].publish(o)
    sent["/odom"] += 1
    j = JointState()
    stamp(j, i)
    j.name = [f"caster{k}_swivel_joint" for k in range(4)]
    j.position = [i * 1e-3 + k for k in range(4)]
    pubs["/joint_states"].publish(j)
    sent["/joint_states"] += 1
    e = Vector3Stamped()
    stamp(e, i)
    e.vector.x = float(i)
    pubs["/controller/tracking_error"].publish(e)
    sent["/controller/tracking_error"] += 1
    if time.monotonic() - t_start > duration:
        raise SystemExit

node.create_timer(0.005, fast)
node.create_timer(0.01, slow)
try:
    rclpy.spin(node)
except SystemExit:
    pass
elapsed = time.monotonic() - t_start
pubs["/controller/status"].publish(String(data="complete"))
sent["/controller/status"] += 1
for p in pubs.values():
    p.wait_for_all_acked(Duration(seconds=ack_timeout))
with open(out, "w") as f:
    json.dump({"sent": sent, "elapsed_s": elapsed, "odom_sent_ns": odom_sent_ns}, f)
print("done", json.dumps(sent), flush=True)
node.destroy_node()
rclpy.shutdown()
'''

SYSTEM_TOPICS = (
    "/odom",
    "/joint_states",
    "/wheel_torque_controller/commands",
    "/controller/tracking_error",
    "/controller/status",
)


def _publisher(
    processes: Processes,
    tmp_path: Path,
    duration: float,
    ack_timeout: float = 5.0,
    wait_for: tuple[str, ...] = SYSTEM_TOPICS,
) -> tuple[subprocess.Popen[bytes], Path]:
    """Start the publisher; it starts sending when the topics ``wait_for`` have a subscriber."""
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    out = tmp_path / "sent.json"
    argv = [sys.executable, str(script), str(duration), str(out), str(ack_timeout), ",".join(wait_for)]
    return processes.start("publisher", argv), out


def _wait_exit(proc: subprocess.Popen[bytes], timeout: float) -> int:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"process {proc.args} did not exit within {timeout} s")


def _rosbags_messages(path: Path) -> dict[str, list[Any]]:
    store = typestore()
    out: dict[str, list[Any]] = {}
    with RosbagsReader(path) as rb:
        for c, _t, raw in rb.messages():
            out.setdefault(c.topic, []).append(store.deserialize_cdr(raw, c.msgtype))
    return out


def _mcap_messages(path: Path) -> tuple[dict[str, list[Any]], dict[str, list[tuple[int, int]]]]:
    """Decoded messages and (log_time, publish_time) per topic, from mcap + mcap-ros2-support."""
    (mcap_file,) = path.glob("*.mcap")
    decoded: dict[str, list[Any]] = {}
    times: dict[str, list[tuple[int, int]]] = {}
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, message, msg in reader.iter_decoded_messages(log_time_order=True):
            decoded.setdefault(channel.topic, []).append(msg)
            times.setdefault(channel.topic, []).append((message.log_time, message.publish_time))
    return decoded, times


def _check_content(msgs: dict[str, list[Any]], sent: dict[str, int]) -> None:
    """Counts equal what was sent; the fields carry the counter, in order."""
    for topic in SYSTEM_TOPICS:
        assert len(msgs.get(topic, [])) == sent[topic], topic
    n = sent["/odom"]
    assert [m.pose.pose.position.x for m in msgs["/odom"]] == pytest.approx([i * 1e-3 for i in range(n)])
    assert [m.pose.pose.position.y for m in msgs["/odom"]] == pytest.approx([-i * 2e-3 for i in range(n)])
    assert msgs["/odom"][-1].header.stamp.sec == (1_000_000_000 + (n - 1) * 10_000_000) // 1_000_000_000
    assert msgs["/odom"][0].child_frame_id == "base_link"
    assert [m.vector.x for m in msgs["/controller/tracking_error"]] == [float(i) for i in range(n)]
    assert list(msgs["/joint_states"][7].name) == [f"caster{k}_swivel_joint" for k in range(4)]
    assert list(msgs["/joint_states"][7].position) == pytest.approx([7e-3 + k for k in range(4)])
    m = sent["/wheel_torque_controller/commands"]
    assert [list(x.data) for x in msgs["/wheel_torque_controller/commands"]] == [
        [float(i) + k / 8 for k in range(8)] for i in range(m)
    ]
    assert [x.data for x in msgs["/controller/status"]] == ["idle", "tracking", "complete"]


@pytest.mark.parametrize(
    ("compression", "stop_signal"),
    [
        pytest.param("none", signal.SIGINT, id="none-SIGINT"),
        pytest.param("lz4", signal.SIGTERM, id="lz4-SIGTERM"),
        pytest.param("zstd", signal.SIGINT, id="zstd-SIGINT"),
    ],
)
def test_live_recording_round_trip(processes: Processes, tmp_path: Path, compression: str, stop_signal: int) -> None:
    bag = tmp_path / "bag"
    t_begin_ns = time.time_ns()
    processes.start(
        "recorder",
        [
            executable("recorder"),
            "-o",
            str(bag),
            "--compression",
            compression,
            "--meta",
            "controller=test",
            "--status-period",
            "0",
        ],
    )
    pub, sent_file = _publisher(processes, tmp_path, duration=2.0)
    assert _wait_exit(pub, 90) == 0, processes.log("publisher")
    sent = json.loads(sent_file.read_text())["sent"]
    # It ran (at up to 100 and 200 Hz; fewer when its timers are starved on a loaded machine).
    assert sent["/odom"] >= 50 and sent["/wheel_torque_controller/commands"] >= 100
    time.sleep(0.5)  # the last messages were acknowledged; give the recorder a moment to write them
    # SIGINT and SIGTERM both close the bag cleanly: exit 0 and a complete bag.
    assert processes.stop("recorder", stop_signal) == 0, processes.log("recorder")
    assert "bag closed" in processes.log("recorder")
    t_end_ns = time.time_ns()

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"]) == (9, "mcap")
    custom = meta["custom_data"]
    assert custom["asoc_ugv.state"] == "complete"
    assert custom["asoc_ugv.recorder.compression"] == compression
    assert custom["controller"] == "test"  # --meta
    assert custom["asoc_ugv.version"]

    # Reader 1: rosbags (the rosbag2 directory layout, CDR via its typestore).
    _check_content(_rosbags_messages(bag), sent)
    with RosbagsReader(bag) as rb:
        qos = {c.topic: c.ext.offered_qos_profiles for c in rb.connections}
    assert qos["/controller/status"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert qos["/odom"][0].durability == QosDurability.VOLATILE

    # Reader 2: mcap + mcap-ros2-support, decoding from the stored schemas alone.
    decoded, times = _mcap_messages(bag)
    _check_content(decoded, sent)
    for topic in SYSTEM_TOPICS:
        log = np.array([lt for lt, _ in times[topic]])
        pub_t = np.array([pt for _, pt in times[topic]])
        # Receive times in integer ns within the test's wall-clock interval; each message
        # sent (publish time) before it was received (same host clock).
        assert np.all((log >= t_begin_ns) & (log <= t_end_ns)), topic
        assert np.all(pub_t <= log), topic
    with (bag / f"{bag.name}_0.mcap").open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {"" if compression == "none" else compression}


def test_sigkill_leaves_a_recoverable_bag_within_the_flush_bound(processes: Processes, tmp_path: Path) -> None:
    """SIGKILL mid-run, then ``recorder --recover``: at most the last flush period (plus delivery) is lost.

    The recorder writes out its open chunk every flush_period = 0.2 s, and the kernel keeps
    what was written when the process dies. So every message received more than 0.2 s before
    the kill is on disk. Messages are received within a delivery latency of being sent; we
    allow 0.8 s of it on a busy machine: every /odom sent more than 1.0 s before the kill
    must be in the recovered bag, and what is there is an unbroken prefix of what was sent.
    This run also records an explicit topic list (two topics).
    """
    bag = tmp_path / "bag"
    rec = processes.start(
        "recorder",
        [
            executable("recorder"),
            "-o",
            str(bag),
            "/odom",
            "/wheel_torque_controller/commands",
            "--flush-period",
            "0.2",
            "--status-period",
            "0",
        ],
    )
    recorded = ("/odom", "/wheel_torque_controller/commands")
    pub, sent_file = _publisher(processes, tmp_path, duration=4.0, ack_timeout=0.5, wait_for=recorded)
    assert processes.wait_for_log("publisher", "publishing", 60), processes.log("publisher")
    time.sleep(2.5)
    kill_ns = time.time_ns()
    rec.send_signal(signal.SIGKILL)
    assert _wait_exit(rec, 10) == -signal.SIGKILL
    assert _wait_exit(pub, 60) == 0, processes.log("publisher")
    odom_sent_ns = np.array(json.loads(sent_file.read_text())["odom_sent_ns"])

    with pytest.raises(BagTruncatedError, match="recorder --recover"):
        BagReader(bag).open()
    result = subprocess.run(
        [executable("recorder"), "--recover", str(bag)], capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 0, result.stderr
    assert "recovered" in result.stdout

    with BagReader(bag) as r:
        assert set(r.topics) == set(recorded)  # the list given, nothing else
        odom = read_odometry(r)
    n = len(odom.pose)
    np.testing.assert_allclose(odom.pose[:, 0], np.arange(n) * 1e-3)  # unbroken prefix, in order
    must_have = int(np.count_nonzero(odom_sent_ns < kill_ns - 1_000_000_000))
    sent_before_kill = int(np.count_nonzero(odom_sent_ns < kill_ns))
    # The run was long enough for the bound to mean something (1.5 s at up to 100 Hz; fewer
    # when the publisher's timer is starved on a loaded machine).
    assert must_have >= 50
    assert must_have <= n <= sent_before_kill, (must_have, n, sent_before_kill)
    print(f"SIGKILL: {sent_before_kill - n} of {sent_before_kill} /odom messages sent before the kill were lost")
    assert len(_rosbags_messages(bag)["/odom"]) == n  # and rosbags reads the recovered bag
    assert len(_mcap_messages(bag)[0]["/odom"]) == n  # and so does mcap


def test_refuses_to_overwrite_an_existing_bag(processes: Processes, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("precious")
    rec = processes.start("recorder", [executable("recorder"), "-o", str(bag)])
    assert _wait_exit(rec, 30) == 1
    assert "exists already" in processes.log("recorder")
    assert sorted(p.name for p in bag.iterdir()) == ["keep.txt"]
    assert (bag / "keep.txt").read_text() == "precious"


def test_help_and_bad_parameter(processes: Processes) -> None:
    for name in ("recorder", "replay"):
        result = subprocess.run([executable(name), "--help"], capture_output=True, text=True, timeout=30, check=False)
        assert result.returncode == 0
        assert result.stdout.startswith(f"usage: {name}")
    rec = processes.start(
        "bad",
        [executable("recorder"), "-o", "/tmp/never_created_bag",  # noqa: S108 (never created: the run is refused)
         "--compression", "none", "--flush-period", "0.001"],
    )
    assert _wait_exit(rec, 30) == 2
    assert "flush_period" in processes.log("bad")
    assert wait_until(lambda: not Path("/tmp/never_created_bag").exists(), 1.0)  # noqa: S108 (only checked for absence)
