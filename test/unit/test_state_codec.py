"""The raw decoders of /odom, /joint_states and the torque commands against rclpy's own serialization."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from asoc_ugv_sim.cdr_templates import float64_array_template, joint_state_template, odometry_template
from asoc_ugv_sim.state_codec import (
    JointSample,
    JointStateDecoder,
    StateDecodeError,
    decode_float64_array,
    decode_joint_state,
    decode_odometry,
)

RNG = np.random.default_rng(7)


def _odometry(frame: str, child: str) -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_123, 456_789_012
    msg.header.frame_id, msg.child_frame_id = frame, child
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = RNG.normal(size=7).tolist()
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = RNG.normal(size=6).tolist()
    msg.pose.covariance = RNG.normal(size=36).tolist()  # skipped, must not shift the twist
    msg.twist.covariance = RNG.normal(size=36).tolist()
    return msg


@pytest.mark.parametrize("frame", ["", "o", "odom", "odom_", "robot1/odom", "é/odom"])
@pytest.mark.parametrize("child", ["", "b", "base", "base_link", "robot1/base_link"])
def test_odometry_decodes_every_field_at_every_string_alignment(frame: str, child: str) -> None:
    msg = _odometry(frame, child)
    s = decode_odometry(serialize_message(msg))
    assert s.stamp_ns == 1_700_000_123_456_789_012
    assert (s.frame_id, s.child_frame_id) == (frame, child)
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    assert s.position == (p.x, p.y, p.z)
    assert s.orientation == (q.x, q.y, q.z, q.w)
    assert s.linear == (t.linear.x, t.linear.y, t.linear.z)
    assert s.angular == (t.angular.x, t.angular.y, t.angular.z)


@pytest.mark.parametrize("count", [0, 1, 3, 12, 13])
def test_joint_state_decodes_names_and_arrays_of_any_length(count: int) -> None:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 5
    msg.header.frame_id = "base" * (count % 3)
    msg.name = ["j" * (1 + i % 5) + str(i) for i in range(count)]
    msg.position = RNG.normal(size=count).tolist()
    msg.velocity = RNG.normal(size=count // 2).tolist()  # shorter arrays are legal JointStates
    msg.effort = []
    s = decode_joint_state(serialize_message(msg))
    assert s.stamp_ns == 3_000_000_005
    assert s.frame_id == msg.header.frame_id
    assert s.names() == tuple(msg.name)
    np.testing.assert_array_equal(s.position, msg.position)
    np.testing.assert_array_equal(s.velocity, msg.velocity)
    assert s.effort.shape == (0,)
    assert not s.position.flags.writeable


def test_known_names_skip_the_name_parse_and_give_the_same_sample() -> None:
    data = joint_state_template(4).fill(7_000_000_001, np.arange(36.0))
    full = decode_joint_state(data)
    fast = decode_joint_state(data, known_names=full.names_key)
    assert fast.names_key == full.names_key
    assert fast.names() == full.names()
    np.testing.assert_array_equal(fast.effort, np.arange(24.0, 36.0))
    other = decode_joint_state(joint_state_template(3).fill(1, np.arange(27.0)), known_names=full.names_key)
    assert len(other.names()) == 9  # another name list is parsed, not taken for the known one
    np.testing.assert_array_equal(other.position, np.arange(9.0))


def test_the_simulators_templates_decode_to_what_they_were_filled_with() -> None:
    s = decode_odometry(odometry_template("r/").fill(5_000_000_123, [1, 2, 0.1, 0.99, 3, 4, 5]))
    assert (s.stamp_ns, s.frame_id, s.child_frame_id) == (5_000_000_123, "r/odom", "r/base_link")
    assert s.position[:2] == (1.0, 2.0)
    assert s.orientation[2:] == (0.1, 0.99)
    assert (s.linear[:2], s.angular[2]) == ((3.0, 4.0), 5.0)
    tau = np.linspace(-2.0, 2.0, 8)
    np.testing.assert_array_equal(decode_float64_array(float64_array_template(8).fill(0, tau)), tau)


def test_float64_array_with_a_layout_decodes_its_data() -> None:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="wheels", size=8, stride=8), MultiArrayDimension(label="", size=1)]
    msg.layout.data_offset = 3
    msg.data = [0.5 * i for i in range(8)]
    np.testing.assert_array_equal(decode_float64_array(serialize_message(msg)), msg.data)
    assert decode_float64_array(serialize_message(Float64MultiArray())).shape == (0,)


def _big_endian_odometry(msg: Odometry) -> bytes:
    """The same message in big-endian CDR (encapsulation 0x0000), written by hand."""
    out = bytearray(b"\x00\x00\x00\x00")
    body = bytearray()

    def string(text: str) -> None:
        body.extend(b"\x00" * (-len(body) % 4))
        raw = text.encode() + b"\x00"
        body.extend(struct.pack(">I", len(raw)) + raw)

    body.extend(struct.pack(">iI", msg.header.stamp.sec, msg.header.stamp.nanosec))
    string(msg.header.frame_id)
    string(msg.child_frame_id)
    body.extend(b"\x00" * (-len(body) % 8))
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    body.extend(struct.pack(">7d", p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    body.extend(struct.pack(">36d", *msg.pose.covariance))
    body.extend(struct.pack(">6d", t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z))
    body.extend(struct.pack(">36d", *msg.twist.covariance))
    return bytes(out + body)


def test_big_endian_data_goes_through_rclpy_and_gives_the_same_sample() -> None:
    msg = _odometry("odom", "base_link")
    assert decode_odometry(_big_endian_odometry(msg)) == decode_odometry(serialize_message(msg))


@pytest.mark.parametrize("decode", [decode_odometry, decode_joint_state, decode_float64_array])
def test_every_truncation_is_a_decode_error_never_a_crash(decode) -> None:
    full = {decode_odometry: serialize_message(_odometry("odom", "base_link")),
            decode_joint_state: joint_state_template(4).fill(1, np.arange(36.0)),
            decode_float64_array: float64_array_template(8).fill(0, np.arange(8.0))}[decode]
    decode(full)
    for end in range(len(full)):
        with pytest.raises(StateDecodeError):
            decode(full[:end])


def test_garbage_is_a_decode_error_or_a_sample_never_another_exception() -> None:
    template = joint_state_template(4).fill(1, np.arange(36.0))
    outcomes = {"sample": 0, "error": 0}
    for _ in range(300):
        data = bytearray(template)
        for i in RNG.integers(4, len(data), size=4):
            data[i] = int(RNG.integers(0, 256))
        for decode in (decode_odometry, decode_joint_state, decode_float64_array):
            try:  # any other exception fails the test
                decode(bytes(data))
            except StateDecodeError:
                outcomes["error"] += 1
            else:
                outcomes["sample"] += 1
    assert outcomes["sample"] > 0
    assert outcomes["error"] > 0


def test_huge_counts_are_refused_before_any_allocation() -> None:
    data = bytearray(joint_state_template(4).fill(1, np.arange(36.0)))
    names_at = 4 + 8 + 4 + 1 + 3  # encapsulation, stamp, empty frame id (length 1, NUL), padding
    data[names_at : names_at + 4] = struct.pack("<I", 2**31)
    with pytest.raises(StateDecodeError, match="joint names do not fit"):
        decode_joint_state(bytes(data))
    cmd = bytearray(float64_array_template(8).fill(0, np.zeros(8)))
    cmd[4:8] = struct.pack("<I", 2**30)
    with pytest.raises(StateDecodeError, match="layout dimensions do not fit"):
        decode_float64_array(bytes(cmd))
    assert math.isfinite(decode_float64_array(float64_array_template(8).fill(0, np.ones(8)))[0])


def _same_sample(a: JointSample, b: JointSample) -> bool:
    arrays = all(np.array_equal(getattr(a, f), getattr(b, f)) and not getattr(a, f).flags.writeable
                 for f in ("position", "velocity", "effort"))
    return arrays and (a.stamp_ns, a.frame_id, a.names_key) == (b.stamp_ns, b.frame_id, b.names_key)


def _joint_state(frame: str, names: list[str], sizes: tuple[int, int, int], sec: int) -> bytes:
    msg = JointState()
    msg.header.frame_id, msg.header.stamp.sec, msg.name = frame, sec, names
    msg.position, msg.velocity, msg.effort = (RNG.normal(size=k).tolist() for k in sizes)
    return serialize_message(msg)


def test_the_layout_remembering_decoder_gives_decode_joint_states_samples() -> None:
    # The simulator's messages (one layout, new values each time), then layouts that change
    # between messages: other names, sizes, empty arrays, the same length with other counts;
    # every sample is decode_joint_state's, and the remembered layout is used where it holds.
    decoder = JointStateDecoder()
    template = joint_state_template(4)
    for k in range(5):
        data = template.fill(1_000_000_007 * k, RNG.normal(size=36))
        assert _same_sample(decoder(data), decode_joint_state(data))
    assert decoder._length == len(data)  # (the fast path's layout is the simulator's)
    cases = [("", ["a", "bb"], (2, 0, 2)), ("f", ["abc"], (1, 1, 0)), ("fr", ["x"], (0, 1, 2)),
             ("fr", ["x"], (2, 1, 0)), ("fr", ["x"], (1, 2, 0)), ("fr", ["x"], (1, 0, 2)),  # same length, other counts
             ("é", ["q", "rr", "sss"], (3, 3, 3)), ("é", ["q", "rr", "sst"], (3, 3, 3))]  # same length, other name
    for frame, names, sizes in cases:
        for sec in range(3):
            data = _joint_state(frame, names, sizes, sec)
            assert _same_sample(decoder(data), decode_joint_state(data)), (frame, names, sizes)
    for end in range(len(data)):  # a truncated copy of the remembered layout is an error, as for decode_joint_state
        with pytest.raises(StateDecodeError):
            decoder(data[:end])
    assert _same_sample(decoder(data), decode_joint_state(data))
