"""A synthetic recorded run with known answers, as bags (our BagWriter, no ROS).

The run and what the analysis must find in it are described in test/unit/test_analyze.py;
test/unit/test_docs.py uses the same bags as the "tiny bags" of the documented commands.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from bag_messages import float64_array_cdr, joint_state_cdr, odometry_cdr, string_cdr, vector3_stamped_cdr

from asoc_ugv_sim.bag import BagWriter, make_qos

__all__ = [
    "DT", "LATENCY_NS", "LIMIT", "LOG0_NS", "STAMP0_NS", "SWING_DURATIONS", "T_C",
    "synthetic_run", "write_synthetic_bag",
]

T_C = 2.0  # corner time [s]
DT = 0.01  # odometry period [s]
STAMP0_NS = 100_000_000_000  # first header stamp: 100 s (sim time)
LOG0_NS = 1_800_000_000_000_000_000  # first receive time (wall clock)
LATENCY_NS = 2_000_000  # receive time - stamp [ns]
LIMIT = 0.9  # torque limit [N m]
SWING_DURATIONS = (0.3, 0.4, 0.5, 0.6)  # D_k [s]


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def synthetic_run(e: float = 0.05, dip: float = 0.6, heading: float = 0.1, ramp: float = 0.0) -> dict[str, np.ndarray]:
    """The arrays of the run described in the module docstring (``ramp`` [s]: a start ramp of the speeds)."""
    t = np.arange(401) * DT  # 0 .. 4 s
    before = t < T_C
    pos_d = np.where(before[:, None], np.column_stack([t, 0 * t]), np.column_stack([np.full_like(t, 2.0), t - T_C]))
    direction = np.where(before[:, None], [1.0, 0.0], [0.0, 1.0])
    vel_d = direction * 1.0
    beta = 0.7
    pos = pos_d + e * np.array([math.cos(beta), math.sin(beta)])
    speed = 1.0 - dip * np.maximum(0.0, 1.0 - np.abs(t - T_C) / 0.3)
    if ramp > 0:  # reference and vehicle speed up together from rest
        scale = np.minimum(1.0, t / ramp)
        vel_d = vel_d * scale[:, None]
        speed = speed * scale
    vel = direction * speed[:, None]
    alpha = np.empty((t.size, 4))
    for k, d in enumerate(SWING_DURATIONS):
        ramp = np.clip((t - (T_C - d / 2)) / d, 0.0, 1.0)
        alpha[:, k] = k * np.pi / 2 - 0.05 + (np.pi / 2) * ramp
    periods = np.tile([0.0045, 0.0055], 399)
    tau_t = 0.003 + np.concatenate([[0.0], np.cumsum(periods)])
    amp = 0.5 + 0.1 * np.arange(8)
    tau_raw = amp[None, :] * np.sin(2 * np.pi * tau_t[:, None] + np.arange(8)[None, :])
    return {
        "t": t,
        "pos_d": pos_d,
        "vel_d": vel_d,
        "pos": pos,
        "yaw": np.full_like(t, heading),
        "vel": vel,
        "speed": speed,
        "alpha": alpha,
        "tau_t": tau_t,
        "tau_raw": tau_raw,
        "tau": np.clip(tau_raw, -LIMIT, LIMIT),
        "e": np.array(e),
    }


def write_synthetic_bag(
    path: Path, run: dict[str, np.ndarray], *, custom: dict[str, str] | None = None, skip: tuple[str, ...] = ()
) -> None:
    """Write the run as the system would have recorded it (topics, types, QoS of docs/ros_interface.md)."""
    vol, latched = make_qos(), make_qos(durability="transient_local", depth=1)
    topics = {
        "/odom": ("nav_msgs/msg/Odometry", vol),
        "/controller/reference": ("nav_msgs/msg/Odometry", vol),
        "/controller/tracking_error": ("geometry_msgs/msg/Vector3Stamped", vol),
        "/joint_states": ("sensor_msgs/msg/JointState", vol),
        "/wheel_torque_controller/commands": ("std_msgs/msg/Float64MultiArray", vol),
        "/controller/status": ("std_msgs/msg/String", latched),
    }
    names = [f"caster{k}_swivel_joint" for k in range(4)] + [
        f"caster{k}_{s}_wheel_joint" for k in range(4) for s in ("right", "left")
    ]
    with BagWriter(path, compression="zstd", custom_data={"torque_limit": str(LIMIT), **(custom or {})}) as bag:
        for topic, (msgtype, qos) in topics.items():
            if topic not in skip:
                bag.add_topic(topic, msgtype, qos=[qos])

        def put(topic: str, log_ns: int, data: bytes, sent_ns: int | None = None) -> None:
            if topic not in skip:
                bag.write(topic, log_ns, data, publish_time_ns=sent_ns)

        # The latched status as a recorder that joined 1.5 s late receives it: logged late,
        # sent before the first odometry.
        put("/controller/status", LOG0_NS + 1_500_000_000, string_cdr("idle"), LOG0_NS - 50_000_000)
        put("/controller/status", LOG0_NS + 1_500_000_001, string_cdr("tracking"), LOG0_NS - 1_000_000)
        for k in range(run["t"].size):
            stamp = STAMP0_NS + k * 10_000_000
            log = LOG0_NS + k * 10_000_000 + LATENCY_NS + (300_000 if k % 2 else 0)
            yaw = float(run["yaw"][k])
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = run["vel"][k]
            body = (c * vx + s * vy, -s * vx + c * vy, 0.0)  # inertial -> body: R(-yaw)
            put("/odom", log, odometry_cdr(stamp, (*run["pos"][k], yaw), body))
            put(
                "/controller/reference",
                log + 1000,
                odometry_cdr(
                    stamp, (*run["pos_d"][k], 0.0), (*run["vel_d"][k], 0.0), child_frame_id="base_link_desired"
                ),
            )
            err = run["pos"][k] - run["pos_d"][k]
            put("/controller/tracking_error", log + 2000, vector3_stamped_cdr(stamp, (err[0], err[1], yaw)))
            swivel = _wrap(run["alpha"][k] - yaw)
            put("/joint_states", log + 3000, joint_state_cdr(stamp, names, [*swivel, *np.zeros(8)]))
        for tt, tau in zip(run["tau_t"], run["tau"], strict=True):
            sent = LOG0_NS + 3_000_000 + 5_000_000 * round((tt - 0.003) / 0.005)  # sent on a 5 ms grid
            put("/wheel_torque_controller/commands", LOG0_NS + round(tt * 1e9), float64_array_cdr(tau), sent)
        put("/controller/status", LOG0_NS + 4_100_000_000, string_cdr("complete"))
