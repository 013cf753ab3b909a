"""The simulator's command rules (``asoc_ugv_sim.command_gate``): checks, clamp, timeout and brake."""

from __future__ import annotations

import array

import numpy as np
import pytest

from asoc_ugv_sim.command_gate import BRAKE_HOLD_SPEED, CommandGate, CommandTimeout, brake_torques


def test_command_gate() -> None:
    gate = CommandGate(4, limit=2.0)
    assert gate.check([1.0, -1.0, 0.5, 0.0]) is None
    np.testing.assert_array_equal(gate.tau, [1.0, -1.0, 0.5, 0.0])
    assert gate.check([1.0, 2.0, 3.0]) == "expected 4 torques, got 3"
    assert gate.check([1.0, float("nan"), 0.0, 0.0]) == "torque 1 is nan"
    np.testing.assert_array_equal(gate.tau, [1.0, -1.0, 0.5, 0.0])  # rejected: the last good one stays
    assert gate.check([5.0, -1e300, 2.0, -2.0]) is None  # +-2 exactly is not clamped
    np.testing.assert_array_equal(gate.tau, [2.0, -2.0, 2.0, -2.0])
    assert (gate.accepted, gate.rejected_length, gate.rejected_nonfinite, gate.clamped_values) == (2, 1, 1, 2)


def test_clamp_counts_values_and_messages() -> None:
    gate = CommandGate(4, limit=1.5)
    tau = gate.tau
    data = array.array("d", [3.0, -0.5, -7.0, 1.5])  # what rclpy gives as msg.data
    assert gate.check(data) is None
    np.testing.assert_array_equal(gate.tau, [1.5, -0.5, -1.5, 1.5])
    assert gate.tau is tau  # filled in place: the node's step keeps a view of it
    assert list(data) == [3.0, -0.5, -7.0, 1.5]  # the message is not changed
    assert gate.last_clamped
    assert (gate.clamped_values, gate.clamped_messages) == (2, 1)
    assert gate.check(np.array([0.1, 0.2, 0.3, 0.4])) is None
    assert not gate.last_clamped
    assert gate.check([10.0] * 4) is None
    assert (gate.accepted, gate.clamped_values, gate.clamped_messages, gate.rejected) == (3, 6, 2, 0)


@pytest.mark.parametrize(
    ("bad", "index"),
    [(float("nan"), 0), (float("inf"), 2), (float("-inf"), 3)],
)
def test_non_finite_rejected_by_index(bad: float, index: int) -> None:
    gate = CommandGate(4, limit=2.0)
    assert gate.check([0.5, 0.5, 0.5, 0.5]) is None
    values = [1.0, 1.0, 1.0, 1.0]
    values[index] = bad
    assert gate.check(array.array("d", values)) == f"torque {index} is {bad!r}"
    np.testing.assert_array_equal(gate.tau, 0.5)  # the last accepted command stays
    assert (gate.accepted, gate.rejected_nonfinite, gate.rejected_length, gate.rejected) == (1, 1, 0, 1)
    assert not gate.last_clamped


@pytest.mark.parametrize(
    ("data", "size"),
    [([], 0), ([1.0] * 7, 7), ([1.0] * 9, 9), (np.ones((2, 4)), 8), (array.array("d", [0.0] * 16), 16)],
    ids=["empty", "short", "long", "two_dimensional", "array"],
)
def test_wrong_length_rejected(data: object, size: int) -> None:
    gate = CommandGate(8, limit=2.0)
    assert gate.check(data) == f"expected 8 torques, got {size}"
    np.testing.assert_array_equal(gate.tau, 0.0)  # zero until a command is accepted
    assert (gate.accepted, gate.rejected_length, gate.rejected_nonfinite, gate.rejected) == (0, 1, 0, 1)


def test_brake_torques_hold_clip_and_fade() -> None:
    omega = np.array([0.5 * BRAKE_HOLD_SPEED, -0.5 * BRAKE_HOLD_SPEED, 0.5, -0.5, 10.0, -10.0])
    out = brake_torques(omega, gain=2.0, limit=3.0)
    assert out is omega  # in place
    np.testing.assert_array_equal(out, [0.0, 0.0, -1.0, 1.0, -3.0, 3.0])


def test_timeout_chooses_command_then_brake() -> None:
    speeds = np.array([1.0, -1.0, 5.0, 0.0])
    calls: list[int] = []

    def wheel_speeds() -> np.ndarray:
        calls.append(1)
        return speeds.copy()

    timeout = CommandTimeout(4, timeout_steps=10.0, brake_torque=2.0, brake_gain=1.0)
    command = np.array([0.3, 0.3, 0.3, 0.3])
    # before any command: brake (counted as no timeout)
    np.testing.assert_array_equal(timeout.torque(0, command, wheel_speeds), [-1.0, 1.0, -2.0, 0.0])
    assert timeout.timed_out
    assert timeout.timeouts == 0
    timeout.arrived(5)
    calls.clear()
    for k in range(5, 15):  # fresh for timeout_steps steps from its arrival
        assert timeout.torque(k, command, wheel_speeds) is command
    assert not timeout.timed_out
    assert not calls  # the wheel speeds are only read to brake
    np.testing.assert_array_equal(timeout.torque(15, command, wheel_speeds), [-1.0, 1.0, -2.0, 0.0])
    assert timeout.timed_out
    assert timeout.timeouts == 1
    timeout.torque(16, command, wheel_speeds)
    assert timeout.timeouts == 1  # counted once per stale command
    timeout.arrived(20)
    assert timeout.torque(20, command, wheel_speeds) is command
    timeout.forget()  # a reset: no timeout counted
    timeout.torque(21, command, wheel_speeds)
    assert (timeout.timed_out, timeout.timeouts) == (True, 1)


def test_timeout_without_brake_coasts() -> None:
    timeout = CommandTimeout(4, timeout_steps=2.5, brake_torque=0.0, brake_gain=1.0)

    def never() -> np.ndarray:
        raise AssertionError("no brake: the wheel speeds are not needed")

    timeout.arrived(0)
    command = np.ones(4)
    assert timeout.torque(2, command, never) is command  # 2 < 2.5 steps
    np.testing.assert_array_equal(timeout.torque(3, command, never), 0.0)
    assert timeout.timeouts == 1
