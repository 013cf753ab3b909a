"""The simulator's wheel odometry sensor parameters, in-process (one node on a test's own context)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
import rclpy
from conftest import CONFIG
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from asoc_ugv_sim.params import ParameterError, load_params_section
from asoc_ugv_sim.simulator_node import SimulatorNode


def overrides(extra: dict[str, Any]) -> list[Parameter]:
    vehicle = load_params_section(CONFIG)["vehicle"]
    out = [Parameter(f"vehicle.{k}", value=v) for k, v in vehicle.items()]
    return out + [Parameter(k, value=v) for k, v in extra.items()]


def test_defaults_are_ideal_sensors(context: Context) -> None:
    sim = SimulatorNode(context=context, parameter_overrides=overrides({"time_mode": "lockstep", "log_period": 0.0}))
    try:
        assert sim.fleet.slots[0].odometry.encoders is None and sim.fleet.slots[0].odometry.output.period_ns == 0
        assert sim.describe_parameter("wheel_slip_noise").read_only
        assert "[1/sqrt(s)]" in sim.describe_parameter("wheel_slip_noise").description
    finally:
        sim.destroy_node()


def test_radius_error_rate_and_latency_reach_wheel_odom(context: Context) -> None:
    sim = SimulatorNode(context=context, parameter_overrides=overrides({
        "time_mode": "lockstep", "log_period": 0.0, "wheel_radius_error": [0.01] * 8, "encoder_counts_per_rev": 4096,
        "wheel_odom_rate": 100.0, "wheel_odom_latency": 0.02,
    }))
    probe = rclpy.create_node("probe", context=context)
    got: list[Odometry] = []
    probe.create_subscription(Odometry, "/wheel_odom", got.append, 100)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    executor.add_node(probe)
    try:
        slot = sim.fleet.slots[0]
        for _ in range(400):  # 0.4 s of equal torques: straight ahead
            slot.advance(np.full(8, 0.4), 1, sim.fleet.k)
            sim.fleet.k += 1
        sim._publish_states()
        deadline = time.monotonic() + 10.0
        while len(got) < 38 and time.monotonic() < deadline:  # samples at 10 .. 380 ms
            executor.spin_once(timeout_sec=0.05)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got]
        assert stamps == [10_000_000 * i for i in range(1, 39)]  # 390 and 400 ms are not due before 410, 420 ms
        # the odometry counts 1 % more distance than the plant rolled (to the encoder's count)
        true_x = float(slot.x[0])
        assert got[-1].pose.pose.position.x < sim.fleet.slots[0].odometry.pose[0]  # the last sample is 20 ms old
        assert sim.fleet.slots[0].odometry.pose[0] / true_x == pytest.approx(1.01, abs=2e-4)
    finally:
        executor.shutdown()
        probe.destroy_node()
        sim.destroy_node()


def test_radius_errors_must_be_one_per_wheel(context: Context) -> None:
    with pytest.raises(ParameterError, match="wheel_radius_error: must have one value per wheel"):
        SimulatorNode(context=context, parameter_overrides=overrides({"wheel_radius_error": [0.01, 0.02]}))
