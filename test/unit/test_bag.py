"""The bag format layer (asoc_ugv_sim.bag), without ROS.

Round trips go through our writer and come back through three readers: ours, rosbags'
rosbag2 Reader (as ``ros2 bag`` tooling reads the directory), and, independently, the
``mcap`` reader with the ``mcap-ros2-support`` decoder (which parses the stored
``ros2msg`` schema itself, as Foxglove does). A crash of the writer is simulated by a
child process that SIGKILLs itself; cuts of a file at many offsets check the recovery.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_messages import float64_array_cdr, joint_state_cdr, odometry_cdr, string_cdr
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader as RosbagsReader

from asoc_ugv_sim.bag import (
    BagEmptyError,
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagReader,
    BagTopicError,
    BagTruncatedError,
    BagWriter,
    NotAnMcapError,
    UnknownMessageTypeError,
    make_qos,
    recover_bag,
)
from asoc_ugv_sim.bag.metadata import METADATA_NAME, typestore
from asoc_ugv_sim.bag.storage_mcap import COMPRESSIONS
from asoc_ugv_sim.bag.views import read_float64_arrays, read_joint_states, read_odometry, read_strings

T0_NS = 1_700_000_000_000_000_000  # first receive time [ns]
N_ODOM = 250  # 2.5 s at 100 Hz
N_TAU = 500  # 2.5 s at 200 Hz


def write_run(path: Path, compression: str = "none", **kw: object) -> None:
    """Odometry at 100 Hz, torques at 200 Hz, two latched status strings; content encodes the index."""
    with BagWriter(path, compression=compression, custom_data={"controller": "inverse_dynamics"}, **kw) as bag:  # type: ignore[arg-type]
        bag.add_topic("/odom", "nav_msgs/msg/Odometry", qos=[make_qos()])
        bag.add_topic("/wheel_torque_controller/commands", "std_msgs/msg/Float64MultiArray", qos=[make_qos()])
        bag.add_topic(
            "/controller/status", "std_msgs/msg/String", qos=[make_qos(durability="transient_local", depth=1)]
        )
        bag.write("/controller/status", T0_NS - 1, string_cdr("idle"), publish_time_ns=T0_NS - 2)
        for i in range(N_TAU):
            t = T0_NS + i * 5_000_000
            if i % 2 == 0:
                k = i // 2
                bag.write(
                    "/odom",
                    t + 7,
                    odometry_cdr(k * 10_000_000, (0.01 * k, -0.02 * k, 0.001 * k), (0.5, 0.0, 0.1)),
                    publish_time_ns=t,
                )
            bag.write(
                "/wheel_torque_controller/commands",
                t + 9,
                float64_array_cdr([i + j / 8 for j in range(8)]),
                publish_time_ns=t + 1,
            )
        bag.write("/controller/status", T0_NS + 3_000_000_000, string_cdr("complete"))


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_round_trip_three_readers(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "run"
    write_run(path, compression)
    expected = {"/odom": N_ODOM, "/wheel_torque_controller/commands": N_TAU, "/controller/status": 2}

    # metadata.yaml: rosbag2 version 9, MCAP storage, counts, QoS, custom data.
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    assert meta["message_count"] == sum(expected.values())
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == expected
    status_meta = next(
        t for t in meta["topics_with_message_count"] if t["topic_metadata"]["name"] == "/controller/status"
    )
    assert status_meta["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert status_meta["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["custom_data"]["controller"] == "inverse_dynamics"
    assert meta["custom_data"]["asoc_ugv.state"] == "complete"
    assert "asoc_ugv.version" in meta["custom_data"]

    # Ours, with the numpy views.
    with BagReader(path) as r:
        assert r.complete
        assert {n: t.message_count for n, t in r.topics.items()} == expected
        odom = read_odometry(r)
        k = np.arange(N_ODOM)
        np.testing.assert_allclose(odom.pose, np.column_stack([0.01 * k, -0.02 * k, 0.001 * k]), atol=1e-12)
        np.testing.assert_array_equal(odom.stamp_ns, k * 10_000_000)
        np.testing.assert_array_equal(odom.log_time_ns, T0_NS + k * 10_000_000 + 7)
        assert odom.frame_id == "odom" and odom.child_frame_id == "base_link"
        log, tau = read_float64_arrays(r)
        np.testing.assert_array_equal(tau, np.arange(N_TAU)[:, None] + np.arange(8)[None, :] / 8)
        np.testing.assert_array_equal(log, T0_NS + np.arange(N_TAU) * 5_000_000 + 9)
        assert read_strings(r)[1] == ["idle", "complete"]
        assert r.topics["/controller/status"].qos[0].durability == QosDurability.TRANSIENT_LOCAL
        assert r.metadata[METADATA_NAME]["controller"] == "inverse_dynamics"
        times = [m.log_time_ns for m in r.messages()]
        assert times == sorted(times)  # log-time order across topics
        first = next(r.messages(["/wheel_torque_controller/commands"]))
        assert (first.log_time_ns, first.publish_time_ns) == (T0_NS + 9, T0_NS + 1)

    # rosbags' rosbag2 reader: the directory as ros2 bag tooling sees it.
    store = typestore()
    with RosbagsReader(path) as rb:
        assert {c.topic: c.msgcount for c in rb.connections} == expected
        conn = {c.topic: c for c in rb.connections}
        assert conn["/odom"].ext.offered_qos_profiles[0].reliability == QosReliability.RELIABLE
        seen = dict.fromkeys(expected, 0)
        for c, timestamp, raw in rb.messages():
            msg = store.deserialize_cdr(raw, c.msgtype)
            if c.topic == "/odom":
                assert msg.pose.pose.position.x == pytest.approx(0.01 * seen["/odom"])
                assert timestamp == T0_NS + seen["/odom"] * 10_000_000 + 7
            elif c.topic == "/wheel_torque_controller/commands":
                assert msg.data[3] == seen[c.topic] + 3 / 8
            seen[c.topic] += 1
        assert seen == expected

    # mcap + mcap-ros2-support: decodes from the schema text alone, and sees the MCAP details.
    with (path / "run_0.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert reader.get_header().profile == "ros2"
        schemas = {s.name: s for s in summary.schemas.values()}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        # Full definitions with their dependencies (Foxglove needs them to decode).
        assert "MSG: geometry_msgs/Pose" in schemas["nav_msgs/msg/Odometry"].data.decode()
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert {ci.compression for ci in summary.chunk_indexes} == {"" if compression == "none" else compression}
        assert {m.name for m in reader.iter_metadata()} == {METADATA_NAME, "rosbag2"}
        seen = dict.fromkeys(expected, 0)
        statuses = []
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            if channel.topic == "/odom":
                assert decoded.pose.pose.position.y == pytest.approx(-0.02 * seen["/odom"])
                assert decoded.header.stamp.nanosec == (seen["/odom"] * 10_000_000) % 1_000_000_000
                assert message.publish_time == message.log_time - 7
            elif channel.topic == "/controller/status":
                statuses.append(decoded.data)
            else:
                assert list(decoded.data) == [seen[channel.topic] + j / 8 for j in range(8)]
            seen[channel.topic] += 1
        assert seen == expected
        assert statuses == ["idle", "complete"]


def test_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "run"
    write_run(path)
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    with pytest.raises(BagExistsError, match="exists already"):
        BagWriter(path).open()
    (tmp_path / "plain_file").write_text("x")
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path / "plain_file").open()
    assert {p.name: p.read_bytes() for p in path.iterdir()} == before  # untouched


def test_writer_validation(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "a", compression="gzip")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="custom_data"):
        BagWriter(tmp_path / "a", custom_data={"n": 3})  # type: ignore[dict-item]
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        with pytest.raises(BagError, match="added already"):
            bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        with pytest.raises(BagTopicError, match="/nope"):
            bag.write("/nope", 1, b"")
        with pytest.raises(UnknownMessageTypeError, match="no_such_msgs"):
            bag.add_topic("/x", "no_such_msgs/msg/Thing")
    assert not (tmp_path / "a").exists()  # nothing created by a rejected writer


def test_custom_type_decodes_from_the_stored_schema(tmp_path: Path) -> None:
    # A type the typestore does not know: its definition is given, stored as the schema,
    # and both decoders rebuild the type from the bag alone.
    msgdef = (
        "float64 x\nstring name\ngeometry_msgs/Point p\n"
        + "=" * 80
        + "\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    )
    # CDR by hand: 4-byte encapsulation header (little endian), x (8-aligned), string, Point.
    name = b"thing\x00"
    body = np.float64(2.5).tobytes() + len(name).to_bytes(4, "little") + name
    body += b"\x00" * (-len(body) % 8) + np.array([1.0, 2.0, 3.0]).tobytes()
    data = b"\x00\x01\x00\x00" + body
    with BagWriter(tmp_path / "c") as bag:
        bag.add_topic("/thing", "asoc_test_msgs/msg/Thing", msgdef=msgdef, type_hash="RIHS01_" + "0" * 64)
        bag.write("/thing", 5, data)
    with BagReader(tmp_path / "c") as r:
        msg = r.decode(next(r.messages()))
        assert (msg.x, msg.name, msg.p.z) == (2.5, "thing", 3.0)
    with (tmp_path / "c" / "c_0.mcap").open("rb") as f:
        decoded = next(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())[3]
        assert (decoded.x, decoded.name, decoded.p.y) == (2.5, "thing", 2.0)


def test_joint_states_are_matched_by_name(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "j") as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.write("/joint_states", 1, joint_state_cdr(1, ["a", "b", "c"], [1.0, 2.0, 3.0], [], [0.1, 0.2, 0.3]))
        bag.write("/joint_states", 2, joint_state_cdr(2, ["c", "a", "b"], [30.0, 10.0, 20.0]))
    with BagReader(tmp_path / "j") as r:
        js = read_joint_states(r)
    assert js.names == ("a", "b", "c")
    np.testing.assert_array_equal(js.position, [[1, 2, 3], [10, 20, 30]])
    np.testing.assert_array_equal(js.effort[0], [0.1, 0.2, 0.3])
    assert np.all(np.isnan(js.effort[1])) and np.all(np.isnan(js.velocity))  # empty fields -> NaN
    with pytest.raises(BagTopicError, match="'d'"):
        js.column("d")


def test_reader_errors_are_named(tmp_path: Path) -> None:
    with pytest.raises(BagNotFoundError, match="no such bag"):
        BagReader(tmp_path / "absent").open()
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(BagNotFoundError, match="not a bag"):
        BagReader(tmp_path / "emptydir").open()
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagEmptyError, match="0 bytes"):
        BagReader(tmp_path / "zero.mcap").open()
    (tmp_path / "text.mcap").write_text("hello, not a bag\n")
    with pytest.raises(NotAnMcapError, match="not an MCAP file"):
        BagReader(tmp_path / "text.mcap").open()
    write_run(tmp_path / "sq")
    meta = tmp_path / "sq" / "metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: mcap", "storage_identifier: sqlite3"))
    with pytest.raises(NotAnMcapError, match="sqlite3"):
        BagReader(tmp_path / "sq").open()
    write_run(tmp_path / "ok")
    with BagReader(tmp_path / "ok") as r, pytest.raises(BagTopicError, match="'/joint_states' is not in the bag"):
        read_joint_states(r)


_CRASH = """
import os, signal, sys
sys.path.insert(0, sys.argv[3])  # test/, for the serializers
from asoc_ugv_sim.bag import BagWriter
from bag_messages import odometry_cdr
w = BagWriter(sys.argv[1], compression=sys.argv[2])
w.open()
w.add_topic("/odom", "nav_msgs/msg/Odometry")
for i in range(300):
    w.write("/odom", 10**18 + i * 10**7, odometry_cdr(i, (i, 0, 0), (0, 0, 0)))
    if i % 100 == 99:
        w.flush()
for i in range(300, 350):  # in the open chunk, never flushed: lost by design
    w.write("/odom", 10**18 + i * 10**7, odometry_cdr(i, (i, 0, 0), (0, 0, 0)))
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_killed_writer_loses_only_what_was_not_flushed(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "crash"
    test_dir = str(Path(__file__).resolve().parents[1])
    proc = subprocess.run([sys.executable, "-c", _CRASH, str(path), compression, test_dir], check=False, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    # The directory is a bag whose metadata says it was still recording; readers refuse it
    # with an error that says how to fix it.
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["asoc_ugv.state"] == "recording"
    with pytest.raises(BagTruncatedError, match="recorder --recover"):
        BagReader(path).open()
    with pytest.raises(Exception, match="magic"):  # rosbags' own reader needs the footer
        RosbagsReader(path).open()
    # Tolerant reading: the 300 flushed messages, not the 50 that were only in memory.
    with BagReader(path, allow_truncated=True) as r:
        assert not r.complete
        assert r.topics["/odom"].message_count == 300
        np.testing.assert_array_equal(read_odometry(r).pose[:, 0], np.arange(300))
    report = recover_bag(path)
    assert report.recovered and report.message_count == 300
    assert report.backup is not None and report.backup.exists()
    with RosbagsReader(path) as rb:
        assert rb.message_count == 300
    with (path / "crash_0.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        xs = [d.pose.pose.position.x for *_, d in reader.iter_decoded_messages()]
        assert xs == list(range(300))
        assert {ci.compression for ci in reader.get_summary().chunk_indexes} == {
            "" if compression == "none" else compression
        }
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["asoc_ugv.state"] == "recovered"
    assert meta["message_count"] == 300
    assert not recover_bag(path).recovered  # complete now: nothing to do
    shutil.copy(report.backup, path / "crash_0.mcap")
    with pytest.raises(BagExistsError):  # a second recovery of a truncated copy keeps the first backup
        recover_bag(path)


def test_recovery_at_any_cut(tmp_path: Path) -> None:
    # A bag of 5 flushed chunks of 40 messages, cut at 40 offsets across the file: every cut
    # that keeps the magic recovers to a bag rosbags can read, holding exactly the messages of
    # the chunks that lie wholly before the cut (monotone in the cut position).
    src = tmp_path / "src"
    with BagWriter(src, compression="lz4") as bag:
        bag.add_topic("/odom", "nav_msgs/msg/Odometry")
        for i in range(200):
            bag.write("/odom", 10**18 + i, odometry_cdr(i, (i, 0, 0), (0, 0, 0)))
            if i % 40 == 39:
                bag.flush()
    data = (src / "src_0.mcap").read_bytes()
    with (src / "src_0.mcap").open("rb") as f:
        chunk_ends = sorted(
            ci.chunk_start_offset + ci.chunk_length for ci in make_reader(f).get_summary().chunk_indexes
        )
    previous = -1
    for cut in np.linspace(8, len(data) - 1, 40).astype(int):
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        shutil.copy(src / "metadata.yaml", bag / "metadata.yaml")
        (bag / "src_0.mcap").write_bytes(data[:cut])
        report = recover_bag(bag)
        expected = 40 * sum(end <= cut for end in chunk_ends)
        assert report.message_count == expected, cut
        assert report.message_count >= previous
        previous = report.message_count
        with RosbagsReader(bag) as rb:
            assert rb.message_count == expected
    assert previous == 200  # the last cut (all but the final magic byte) keeps every chunk


def test_unflushed_open_writer_is_readable_up_to_its_last_flush(tmp_path: Path) -> None:
    # The same bound without a crash: a writer still open; readers see what was flushed.
    w = BagWriter(tmp_path / "open", chunk_size=10**7)
    w.open()
    w.add_topic("/s", "std_msgs/msg/String")
    for i in range(10):
        w.write("/s", 10 + i, string_cdr(str(i)))
    w.flush()
    w.write("/s", 100, string_cdr("late"))
    with BagReader(tmp_path / "open", allow_truncated=True) as r:
        assert read_strings(r, "/s")[1] == [str(i) for i in range(10)]
    w.close()
    with BagReader(tmp_path / "open") as r:
        assert read_strings(r, "/s")[1][-1] == "late"
    assert os.path.getsize(tmp_path / "open" / "open_0.mcap") > 0
